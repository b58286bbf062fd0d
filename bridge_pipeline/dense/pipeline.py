"""Stage 3: dense reconstruction. Registered photos to a coloured point cloud with normals.

Replaces the research report's Meshroom dense step (section 3.2; 4.3 h for 450 images on
a 12-core machine) with a stage that runs on CPU and uses COLMAP's PatchMatch stereo when
a CUDA build of pycolmap is installed.

Steps (:func:`run_dense`):

1. Undistort the registered images to pinhole cameras at the working resolution
   (``pycolmap.undistort_images``, COLMAP workspace layout).
2. Choose each image's neighbours from the sparse model (:mod:`.neighbours`: shared
   points, triangulation angle, baseline).
3. One depth map per image, one image at a time: ``cpu`` runs semi-global matching on the
   rectified pair with each neighbour (:mod:`.depth`) and keeps a depth only where two
   pairs agree; ``cuda`` runs ``pycolmap.patch_match_stereo`` with the same neighbours.
   Normal maps come from the depth maps (CPU) or from PatchMatch (CUDA).
4. Fusion across views with ``pycolmap.stereo_fusion`` (CPU): a point is kept where at
   least ``fusion_min_num_pixels`` depth maps agree in position, depth and normal.

Outputs in ``out_dir``::

    images/                      undistorted images (working resolution)
    sparse/                      the sparse model with the undistorted pinhole cameras
    stereo/depth_maps/NAME.geometric.bin    depth (metres along the camera z axis, 0 =
                                 unknown) as COLMAP Mat<float> (see depth.read_colmap_array)
    stereo/normal_maps/NAME.geometric.bin   unit normals in the camera frame (h, w, 3)
    stereo/patch-match.cfg, stereo/fusion.cfg  the neighbours used, the images fused
    fused.ply                    the fused cloud: x y z (model frame), normals, colour
    dense.json                   the DenseResult (counts, neighbours, timings)
    colmap.log                   COLMAP's log (undistortion, fusion)

Coordinates are those of the sparse model (the local CRS frame, metres, when the model
is georeferenced).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pycolmap

from bridge_pipeline.core.atomic import write_text_atomic
from bridge_pipeline.dense.config import DENSE_PRESETS, DenseConfig
from bridge_pipeline.dense.depth import (
    PinholeView,
    depth_from_pair,
    normals_from_depth,
    read_colmap_array,
    write_colmap_array,
)
from bridge_pipeline.dense.errors import DenseError
from bridge_pipeline.dense.neighbours import Neighbour, select_neighbours
from bridge_pipeline.dense.planes import coplanar_groups, detect_planes, plane_sweep_depth
from bridge_pipeline.reconstruction.colmap import colmap_log
from bridge_pipeline.reconstruction.model import load_sparse_model

__all__ = [
    "DENSE_SUMMARY_FILE",
    "FUSED_FILE",
    "DenseResult",
    "depth_map_path",
    "normal_map_path",
    "read_dense_result",
    "run_dense",
]

log = logging.getLogger(__name__)

FUSED_FILE = "fused.ply"
LOG_FILE = "colmap.log"
DENSE_SUMMARY_FILE = "dense.json"
MIN_FUSED_POINTS = 100


def depth_map_path(dense_dir: Path, image_name: str) -> Path:
    """Where the depth map of ``image_name`` lives in a dense stage folder."""
    return Path(dense_dir) / "stereo" / "depth_maps" / f"{image_name}.geometric.bin"


def normal_map_path(dense_dir: Path, image_name: str) -> Path:
    """Where the normal map of ``image_name`` lives in a dense stage folder."""
    return Path(dense_dir) / "stereo" / "normal_maps" / f"{image_name}.geometric.bin"


@dataclasses.dataclass(frozen=True)
class DenseResult:
    """What :func:`run_dense` made (also written as ``dense.json``).

    Attributes
    ----------
    config_name, config_hash : str
    method : str
        ``cpu`` or ``cuda``: what ran (``auto`` resolved).
    n_images : int
        Registered images in the sparse model.
    n_depth_maps : int
        Images with a non-empty depth map.
    images_without_neighbours : tuple of str
        Registered images for which no neighbour qualified (no depth map).
    image_size_px : (int, int)
        Largest undistorted image (width, height) at the working resolution.
    megapixels_per_image : float
        Mean working-resolution image size, megapixels.
    valid_depth_fraction : float
        Mean share of pixels with a depth, over the images with neighbours.
    n_points : int
        Points in ``fused.ply``.
    neighbours : dict
        Image name to its neighbours (name, shared points, angle, baseline).
    timings_s : dict
        Wall (``*_s``) and CPU seconds of all threads (``*_cpu_s``) per step, and
        ``cpu_per_image_s`` / ``cpu_per_megapixel_s`` for the depth maps plus fusion.
    files : dict
        Paths relative to the stage folder.
    planes : dict
        The plane step of the CPU method (``config.planes``): ``gsd_m``, ``n_planes``,
        ``plane_share`` (mean share of pixels that took a plane's depth) and the planes
        (normal, offset, centre, extent, support, rms); empty when it did not run.
    """

    config_name: str
    config_hash: str
    method: str
    n_images: int
    n_depth_maps: int
    images_without_neighbours: tuple[str, ...]
    image_size_px: tuple[int, int]
    megapixels_per_image: float
    valid_depth_fraction: float
    n_points: int
    neighbours: dict[str, list[dict[str, Any]]]
    timings_s: dict[str, float]
    files: dict[str, str]
    planes: dict[str, Any] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["images_without_neighbours"] = list(self.images_without_neighbours)
        d["image_size_px"] = list(self.image_size_px)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DenseResult:
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        kw["images_without_neighbours"] = tuple(kw["images_without_neighbours"])
        kw["image_size_px"] = tuple(kw["image_size_px"])
        return cls(**kw)


def read_dense_result(stage_dir: Path) -> DenseResult:
    """Read ``dense.json`` of a finished dense stage folder."""
    path = Path(stage_dir) / DENSE_SUMMARY_FILE
    return DenseResult.from_dict(json.loads(path.read_text(encoding="utf-8")))


class _Clock:
    """Wall and CPU seconds (all threads of this process) per named step."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}

    def __call__(self, name: str) -> _Step:
        return _Step(self, name)


class _Step:
    def __init__(self, clock: _Clock, name: str) -> None:
        self.clock, self.name = clock, name

    def __enter__(self) -> None:
        self.t0, self.c0 = time.perf_counter(), time.process_time()

    def __exit__(self, *exc: object) -> None:
        self.clock.timings[f"{self.name}_s"] = time.perf_counter() - self.t0
        self.clock.timings[f"{self.name}_cpu_s"] = time.process_time() - self.c0


def _resolve_method(method: str) -> str:
    if method == "auto":
        return "cuda" if pycolmap.has_cuda else "cpu"
    if method == "cuda" and not pycolmap.has_cuda:
        raise DenseError(
            "method 'cuda' was asked for but this pycolmap build has no CUDA "
            "(pycolmap.has_cuda is False); use method 'auto' or 'cpu', or install a CUDA "
            "build of pycolmap"
        )
    return method


def _view(rec: pycolmap.Reconstruction, image_id: int) -> PinholeView:
    im = rec.image(image_id)
    cam = rec.camera(im.camera_id)
    pose = im.cam_from_world()
    return PinholeView(
        K=np.asarray(cam.calibration_matrix(), float),
        R=np.asarray(pose.rotation.matrix(), float),
        t=np.asarray(pose.translation, float).reshape(3),
        width=int(cam.width),
        height=int(cam.height),
    )


def _point_depths(rec: pycolmap.Reconstruction, image_id: int) -> dict[int, float]:
    """Sparse point id to its depth in the image (positive depths only)."""
    im = rec.image(image_id)
    ids = [p.point3D_id for p in im.points2D if p.has_point3D()]
    if not ids:
        return {}
    xyz = np.array([rec.points3D[i].xyz for i in ids], dtype=float)
    view = _view(rec, image_id)
    z = (xyz @ view.R.T + view.t)[:, 2]
    return {i: float(d) for i, d in zip(ids, z, strict=True) if d > 0}


def _depth_range(depths: list[float], margin: float) -> tuple[float, float]:
    """2nd-98th percentile of sparse-point depths, widened by ``margin``; (0, 0) if too few."""
    if len(depths) < 5:
        return 0.0, 0.0
    lo, hi = np.percentile(depths, [2, 98])
    return float(lo * (1 - margin)), float(hi * (1 + margin))


def _combine(depths: list[np.ndarray], rel_tol: float) -> np.ndarray:
    """Keep a depth where at least two pairs agree (one pair: as is); 0 elsewhere."""
    if len(depths) == 1:
        return depths[0]
    stack = np.stack(depths)
    valid = stack > 0
    # median of the valid values per pixel: sort with the invalid ones last
    ordered = np.sort(np.where(valid, stack, np.inf), axis=0)
    n = valid.sum(axis=0)
    lo = np.take_along_axis(ordered, np.maximum(n - 1, 0)[None] // 2, axis=0)[0]
    hi = np.take_along_axis(ordered, (n // 2)[None], axis=0)[0]
    with np.errstate(invalid="ignore"):
        med = np.where(n > 0, 0.5 * (lo + hi), 0.0)
    agree = valid & (np.abs(stack - med[None]) <= rel_tol * med[None])
    n_agree = agree.sum(axis=0)
    mean = np.where(agree, stack, 0.0).sum(axis=0) / np.maximum(n_agree, 1)
    return np.where(n_agree >= 2, mean, 0.0).astype(np.float32)


def _write_cfgs(ws: Path, neighbours: Mapping[str, list[Neighbour]], fused: list[str]) -> None:
    lines = []
    for name, nbs in neighbours.items():
        if nbs:
            lines += [name, ", ".join(n.name for n in nbs)]
    (ws / "stereo" / "patch-match.cfg").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (ws / "stereo" / "fusion.cfg").write_text("\n".join(fused) + "\n", encoding="utf-8")


def _cpu_depth_maps(
    ws: Path,
    rec: pycolmap.Reconstruction,
    neighbours: Mapping[str, list[Neighbour]],
    config: DenseConfig,
) -> tuple[dict[str, float], dict[str, Any]]:
    """Depth and normal maps of every image with neighbours.

    Returns the valid-pixel share per image and a summary of the plane step (empty when
    ``config.planes`` is off).
    """
    by_name = {rec.image(i).name: i for i in rec.reg_image_ids()}
    gray_cache: dict[str, np.ndarray] = {}

    def gray(name: str) -> np.ndarray:
        if name not in gray_cache:
            if len(gray_cache) > 4 * (config.num_neighbours + 1):
                gray_cache.pop(next(iter(gray_cache)))
            img = cv2.imread(str(ws / "images" / name), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise DenseError(f"cannot read the undistorted image {ws / 'images' / name}")
            gray_cache[name] = img
        return gray_cache[name]

    shares: dict[str, float] = {}
    samples: list[np.ndarray] = []  # thinned back-projected points, for the planes
    todo = [n for n in sorted(neighbours) if neighbours[n]]
    for k, name in enumerate(todo, start=1):
        ref_id = by_name[name]
        ref = _view(rec, ref_id)
        ref_depths = _point_depths(rec, ref_id)
        pair_depths = []
        for nb in neighbours[name]:
            src_id = by_name[nb.name]
            shared = set(ref_depths) & set(_point_depths(rec, src_id))
            # The range of the points both images see: tighter than the image's own range.
            near, far = _depth_range([ref_depths[i] for i in shared], config.depth_margin)
            if not far > near > 0:
                continue
            pair = depth_from_pair(
                gray(name),
                gray(nb.name),
                ref,
                _view(rec, src_id),
                (near, far),
                block_size_px=config.sgbm_block_size_px,
                uniqueness_pct=config.sgbm_uniqueness_pct,
                max_disparities_px=config.max_disparities_px,
                speckle_window_px=config.sgbm_speckle_window_px,
            )
            pair_depths.append(pair)
        depth = (
            _combine(pair_depths, config.pair_consistency)
            if pair_depths
            else np.zeros((ref.height, ref.width), np.float32)
        )
        normals = normals_from_depth(depth, ref.K)
        depth[~np.any(normals != 0, axis=-1)] = 0.0
        _write_maps(ws, name, depth, normals)
        shares[name] = float(np.mean(depth > 0))
        if config.planes:
            samples.append(_back_project(depth, ref, step=4))
        log.info("depth map %d/%d %s: %.0f%% of pixels", k, len(todo), name, 100 * shares[name])
    if not config.planes:
        return shares, {}
    return _plane_pass(ws, rec, config, samples, gray, shares)


def _write_maps(ws: Path, name: str, depth: np.ndarray, normals: np.ndarray) -> None:
    for path, arr in ((depth_map_path(ws, name), depth), (normal_map_path(ws, name), normals)):
        path.parent.mkdir(parents=True, exist_ok=True)
        write_colmap_array(path, arr)


def _back_project(depth: np.ndarray, view: PinholeView, *, step: int) -> np.ndarray:
    """Model-frame points of every ``step``-th pixel (both ways) with a depth."""
    sub = depth[::step, ::step]
    ys, xs = np.nonzero(sub > 0)
    cam = view.rays(xs * step, ys * step) * sub[ys, xs][:, None]
    return (cam - view.t) @ view.R


def _gsd_m(rec: pycolmap.Reconstruction, point_depths: Mapping[int, Mapping[int, float]]) -> float:
    """Median sparse-point depth / focal length (pixels) over the images: metres/pixel.

    ``point_depths``: image id to :func:`_point_depths` of that image.
    """
    values = []
    for image_id, depths in point_depths.items():
        if depths:
            cam = rec.camera(rec.image(image_id).camera_id)
            values.append(float(np.median(list(depths.values()))) / cam.mean_focal_length())
    return float(np.median(values)) if values else 0.0


def _neighbours(
    rec: pycolmap.Reconstruction, config: DenseConfig, *, sweep: bool
) -> dict[str, list[Neighbour]]:
    """Matching neighbours, or (``sweep``) the plane sweep's: more of them, wider view
    angles, no baseline condition (a plane's homography needs no rectification)."""
    return select_neighbours(
        rec,
        num_neighbours=config.plane_num_neighbours if sweep else config.num_neighbours,
        min_shared_points=config.min_shared_points,
        min_angle_deg=config.min_triangulation_angle_deg,
        max_angle_deg=config.max_triangulation_angle_deg,
        best_angle_deg=config.best_triangulation_angle_deg,
        max_view_angle_deg=(
            config.plane_max_view_angle_deg if sweep else config.max_view_angle_deg
        ),
        min_baseline_axis_angle_deg=0.0 if sweep else config.min_baseline_axis_angle_deg,
    )


def _plane_pass(
    ws: Path,
    rec: pycolmap.Reconstruction,
    config: DenseConfig,
    samples: list[np.ndarray],
    gray,
    shares: dict[str, float],
) -> tuple[dict[str, float], dict[str, Any]]:
    """Planes from the first depth maps, swept in every view; rewrites the maps.

    With ``plane_iterations`` > 1 the planes are found again in the rewritten maps (which
    reach further along each face) and swept again.
    """
    by_name = {rec.image(i).name: i for i in rec.reg_image_ids()}
    point_depths = {i: _point_depths(rec, i) for i in by_name.values()}
    gsd = _gsd_m(rec, point_depths)
    summary: dict[str, Any] = {"gsd_m": gsd, "n_planes": 0, "plane_share": 0.0}
    if gsd <= 0:
        return shares, summary
    sweep_neighbours = _neighbours(rec, config, sweep=True)
    todo = [n for n in sorted(sweep_neighbours) if sweep_neighbours[n]]
    ranges = {
        n: _depth_range(list(point_depths[by_name[n]].values()), config.depth_margin) for n in todo
    }
    # Faces the matching missed entirely (the deck soffit seen from under the deck) still
    # have SIFT points: planes through them, with patches as wide as the points are apart.
    sparse_xyz = np.array(
        [p.xyz for p in rec.points3D.values() if p.track.length() >= 3], float
    ).reshape(-1, 3)
    sparse_planes = detect_planes(
        sparse_xyz,
        voxel_m=gsd,
        distance_m=config.plane_distance_gsd * gsd,
        min_support=config.plane_sparse_min_support,
        min_patch_support=config.plane_sparse_min_patch_support,
        max_planes=config.max_planes,
        margin_m=config.plane_margin_gsd * gsd,
        patch_radius_m=config.plane_sparse_patch_gsd * gsd,
        sample=config.plane_ransac_sample,
        seed=config.seed,
    )
    summary["n_sparse_planes"] = len(sparse_planes)
    on_plane: dict[str, np.ndarray] = {}
    for iteration in range(config.plane_iterations):
        points = np.concatenate(samples) if samples else np.zeros((0, 3))
        planes = detect_planes(
            points,
            voxel_m=config.plane_voxel_gsd * gsd,
            distance_m=config.plane_distance_gsd * gsd,
            min_support=config.plane_min_support,
            max_planes=config.max_planes,
            margin_m=config.plane_margin_gsd * gsd,
            sample=config.plane_ransac_sample,
            seed=config.seed,
        )
        planes += sparse_planes
        summary["n_planes"] = len(planes)
        summary["planes"] = [p.to_dict() for p in planes]
        if not planes:
            break
        # the same face found twice (in the maps and in the sparse points) is one surface
        # for the sweep's interior test
        surfaces = coplanar_groups(planes, config.plane_distance_gsd * gsd)
        summary["n_surfaces"] = len(set(surfaces.tolist()))
        samples = []
        for k, name in enumerate(todo, start=1):
            ref = _view(rec, by_name[name])
            near, far = ranges[name]
            if not far > near > 0:
                continue
            sources = [
                (gray(nb.name), _view(rec, by_name[nb.name])) for nb in sweep_neighbours[name]
            ]
            swept = plane_sweep_depth(
                gray(name),
                ref,
                sources,
                planes,
                (near, far),
                window_px=config.plane_window_px,
                min_ncc=config.plane_min_ncc,
                min_views=config.plane_min_views,
                score_scale=config.plane_score_scale,
                interior_px=config.plane_interior_px,
                surfaces=surfaces,
                single_view_ncc=config.plane_single_view_ncc,
            )
            won = swept.depth > 0
            if depth_map_path(ws, name).is_file():
                depth = np.array(read_colmap_array(depth_map_path(ws, name)))
                normals = np.array(read_colmap_array(normal_map_path(ws, name)))
            else:  # no semi-global neighbour, but sweep neighbours
                depth = np.zeros((ref.height, ref.width), np.float32)
                normals = np.zeros((ref.height, ref.width, 3), np.float32)
            depth[won] = swept.depth[won]
            normals[won] = swept.normals[won]
            _write_maps(ws, name, depth, normals)
            shares[name] = float(np.mean(depth > 0))
            on_plane[name] = on_plane.get(name, np.zeros_like(won)) | won
            samples.append(_back_project(depth, ref, step=4))
            log.info(
                "plane sweep %d, %d/%d %s: %.0f%% of pixels on a plane, %.0f%% with a depth",
                iteration + 1,
                k,
                len(todo),
                name,
                100 * float(np.mean(on_plane[name])),
                100 * shares[name],
            )
    if on_plane:
        summary["plane_share"] = float(np.mean([np.mean(m) for m in on_plane.values()]))
    return shares, summary


def _cuda_depth_maps(ws: Path, config: DenseConfig) -> None:
    opts = pycolmap.PatchMatchOptions()
    opts.max_image_size = config.max_image_size_px
    opts.geom_consistency = True
    opts.num_threads = config.num_threads
    pycolmap.patch_match_stereo(ws, workspace_format="COLMAP", options=opts)


def run_dense(
    sparse_stage_dir: Path,
    images_dir: Path,
    out_dir: Path,
    config: DenseConfig | str = "default",
) -> DenseResult:
    """Dense point cloud of a sparse-reconstruction stage; writes into ``out_dir``.

    Parameters
    ----------
    sparse_stage_dir : path
        A finished sparse stage folder (``model/``, ``georeference.json``).
    images_dir : path
        The photos the sparse model was made from (names as in the model).
    out_dir : path
        An empty folder (the store swaps it in whole when this returns).
    config : DenseConfig or str
        A config or the name of a preset in ``DENSE_PRESETS``.

    Returns
    -------
    DenseResult

    Raises
    ------
    DenseError
        Fewer than two registered images, no image with a usable neighbour (no overlap),
        all depth maps empty, or a fused cloud with almost no points; the message says
        what to check.
    """
    if isinstance(config, str):
        config = DENSE_PRESETS[config]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    clock = _Clock()
    method = _resolve_method(config.method)
    cv2.setNumThreads(config.num_threads if config.num_threads > 0 else (os.cpu_count() or 1))
    model = load_sparse_model(sparse_stage_dir)
    rec = model.reconstruction
    reg_names = sorted(rec.image(i).name for i in rec.reg_image_ids())
    if len(reg_names) < 2:
        raise DenseError(
            f"the sparse model has {len(reg_names)} registered image(s); dense stereo needs at "
            "least two overlapping images. Check the sparse stage (images left out and why)."
        )
    with clock("neighbours"):
        neighbours = _neighbours(rec, config, sweep=False)
    with_nb = [n for n in reg_names if neighbours[n]]
    without = tuple(n for n in reg_names if not neighbours[n])
    if len(with_nb) < 2:
        raise DenseError(
            f"only {len(with_nb)} of {len(reg_names)} registered images have a stereo neighbour "
            f"(>= {config.min_shared_points} shared sparse points seen at a triangulation angle "
            f"of {config.min_triangulation_angle_deg}-{config.max_triangulation_angle_deg} deg): "
            "the images do not overlap enough for depth maps. Fly with more overlap (60-80 %) "
            "and a sideways baseline between neighbouring photos."
        )
    if without:
        log.warning("%d images have no usable neighbour: %s", len(without), ", ".join(without))
    log_path = out_dir / LOG_FILE
    with clock("undistort"), colmap_log(log_path):
        uopts = pycolmap.UndistortCameraOptions()
        uopts.max_image_size = config.max_image_size_px
        pycolmap.undistort_images(
            out_dir,
            model.stage_dir / "model",
            images_dir,
            image_names=reg_names,
            output_type="COLMAP",
            undistort_options=uopts,
            num_threads=config.num_threads,
        )
    urec = pycolmap.Reconstruction(out_dir / "sparse")
    (out_dir / "stereo" / "depth_maps").mkdir(parents=True, exist_ok=True)
    (out_dir / "stereo" / "normal_maps").mkdir(parents=True, exist_ok=True)
    _write_cfgs(out_dir, {n: neighbours[n] for n in reg_names}, with_nb)
    with clock("depth"):
        if method == "cuda":
            with colmap_log(log_path):
                _cuda_depth_maps(out_dir, config)
            shares = {n: 1.0 for n in with_nb}
            plane_summary: dict[str, Any] = {}
        else:
            shares, plane_summary = _cpu_depth_maps(out_dir, urec, neighbours, config)
    n_depth = sum(1 for s in shares.values() if s > 0)
    if n_depth == 0:
        raise DenseError(
            f"all {len(with_nb)} depth maps are empty: no pixel matched between neighbouring "
            "images. Likely causes: textureless or overexposed surfaces, motion blur, or "
            "a sparse model whose poses are wrong (check its reprojection error)."
        )
    fused_list = [n for n in reg_names if shares.get(n, 0) > 0]
    _write_cfgs(out_dir, {n: neighbours[n] for n in reg_names}, fused_list)
    with clock("fusion"), colmap_log(log_path):
        fopts = pycolmap.StereoFusionOptions()
        fopts.num_threads = config.fusion_num_threads
        fopts.min_num_pixels = min(config.fusion_min_num_pixels, len(fused_list))
        fopts.max_reproj_error = config.fusion_max_reproj_error_px
        fopts.max_depth_error = config.fusion_max_depth_error
        fopts.max_normal_error = config.fusion_max_normal_error_deg
        fopts.max_image_size = config.max_image_size_px
        fused_tmp = out_dir / f".{FUSED_FILE}.partial"
        pycolmap.stereo_fusion(
            fused_tmp,
            out_dir,
            workspace_format="COLMAP",
            input_type="geometric",
            options=fopts,
            output_type="PLY",
        )
        n_points = _ply_vertex_count(fused_tmp)
    if n_points < MIN_FUSED_POINTS:
        raise DenseError(
            f"fusion kept {n_points} points from {n_depth} depth maps: the depth maps do not "
            "agree across views. Check the sparse model's poses and the image overlap; with "
            f"few images lower fusion_min_num_pixels (now {fopts.min_num_pixels})."
        )
    os.replace(fused_tmp, out_dir / FUSED_FILE)
    for script in out_dir.glob("run-colmap-*.sh"):
        script.unlink()
    sizes = [(urec.camera(urec.image(i).camera_id)) for i in urec.reg_image_ids()]
    mp = float(np.mean([c.width * c.height for c in sizes]) / 1e6)
    t = clock.timings
    cpu_dense = t["depth_cpu_s"] + t["fusion_cpu_s"]
    t["cpu_total_s"] = sum(v for k, v in t.items() if k.endswith("_cpu_s"))
    t["wall_total_s"] = sum(v for k, v in t.items() if k.endswith("_s") and "cpu" not in k)
    t["cpu_per_image_s"] = cpu_dense / len(fused_list)
    t["cpu_per_megapixel_s"] = cpu_dense / (len(fused_list) * mp)
    result = DenseResult(
        config_name=config.name,
        config_hash=config.hash,
        method=method,
        n_images=len(reg_names),
        n_depth_maps=n_depth,
        images_without_neighbours=without,
        image_size_px=(max(c.width for c in sizes), max(c.height for c in sizes)),
        megapixels_per_image=mp,
        valid_depth_fraction=float(np.mean(list(shares.values()))),
        n_points=n_points,
        neighbours={n: [dataclasses.asdict(nb) for nb in neighbours[n]] for n in reg_names},
        timings_s=t,
        planes=plane_summary,
        files={
            "fused": FUSED_FILE,
            "images": "images",
            "sparse": "sparse",
            "depth_maps": "stereo/depth_maps",
            "normal_maps": "stereo/normal_maps",
            "summary": DENSE_SUMMARY_FILE,
            "log": LOG_FILE,
        },
    )
    write_text_atomic(out_dir / DENSE_SUMMARY_FILE, json.dumps(result.to_dict(), indent=2))
    shutil.rmtree(out_dir / "stereo" / "consistency_graphs", ignore_errors=True)
    return result


def _ply_vertex_count(path: Path) -> int:
    if not path.is_file():
        return 0
    with open(path, "rb") as fh:
        for raw in fh:
            line = raw.decode("ascii", "replace").strip()
            if line.startswith("element vertex"):
                return int(line.split()[-1])
            if line == "end_header":
                break
    return 0
