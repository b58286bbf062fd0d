"""Stages 3 and 4: dense reconstruction (:func:`run_dense`: registered photos to a coloured
point cloud with normals) and the georeferenced cloud (:func:`clean_cloud`: the fused cloud
filtered and written as PLY / LAS / LAZ; the filters and writers are in :mod:`.cloud`).

Replaces the research report's Meshroom dense step (section 3.2; 4.3 h for 450 images on
a 12-core machine) with a stage that runs on CPU and uses COLMAP's PatchMatch stereo when
a CUDA build of pycolmap is installed.

Steps (:func:`run_dense`):

1. Undistort the registered images to pinhole cameras at the working resolution
   (``pycolmap.undistort_images``, COLMAP workspace layout).
2. Choose each image's neighbours from the sparse model (:mod:`.neighbours`: shared
   points, triangulation angle, baseline; :func:`.views.stereo_neighbours`).
3. One depth map per image, one image at a time: ``cpu`` runs semi-global matching on the
   rectified pair with each neighbour (:mod:`.stereo`, :mod:`.depth`) and keeps a depth
   only where two pairs agree, then sweeps bounded planes (:mod:`.sweep`); ``cuda`` runs
   ``pycolmap.patch_match_stereo`` with the same neighbours. Normal maps come from the
   depth maps (CPU) or from PatchMatch (CUDA).
4. Fusion across views with ``pycolmap.stereo_fusion`` (CPU, :mod:`.fusion`): a point is
   kept where at least ``fusion_min_num_pixels`` depth maps agree in position, depth and
   normal.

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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import laspy
import numpy as np
import pycolmap

from bridge_pipeline.core.atomic import write_text_atomic
from bridge_pipeline.core.layout import CloudLayout, DenseLayout, SparseLayout
from bridge_pipeline.dense.cloud import (
    MIN_CLEAN_POINTS,
    CloudResult,
    filter_cloud,
    point_classes,
    principal_horizontal,
    read_ply,
    render_view,
    surface_density_pts_per_m2,
    write_las,
    write_ply,
    write_png,
)
from bridge_pipeline.dense.config import DENSE_PRESETS, DenseConfig
from bridge_pipeline.dense.errors import DenseError
from bridge_pipeline.dense.fusion import MIN_FUSED_POINTS, fuse
from bridge_pipeline.dense.neighbours import Neighbour
from bridge_pipeline.dense.result import DenseResult, StepClock, read_dense_result
from bridge_pipeline.dense.stereo import cpu_depth_maps
from bridge_pipeline.dense.views import stereo_neighbours
from bridge_pipeline.reconstruction.colmap import colmap_log
from bridge_pipeline.reconstruction.georef import Georeference
from bridge_pipeline.reconstruction.model import load_sparse_model

__all__ = ["MIN_FUSED_POINTS", "DenseResult", "clean_cloud", "read_dense_result", "run_dense"]

log = logging.getLogger(__name__)


def run_dense(
    sparse_stage_dir: SparseLayout | Path,
    images_dir: Path,
    out_dir: DenseLayout | Path,
    config: DenseConfig | str = "default",
) -> DenseResult:
    """Dense point cloud of a sparse-reconstruction stage; writes into ``out_dir``.

    Parameters
    ----------
    sparse_stage_dir : SparseLayout or path
        A finished sparse stage folder (``model/``, ``georeference.json``).
    images_dir : path
        The photos the sparse model was made from (names as in the model).
    out_dir : DenseLayout or path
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
    ws = DenseLayout.of(out_dir)
    ws.dir.mkdir(parents=True, exist_ok=True)
    clock = StepClock()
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
        neighbours = stereo_neighbours(rec, config, sweep=False)
    with_nb, without = _with_neighbours(reg_names, neighbours, config)
    with clock("undistort"):
        _undistort(ws, model.layout, images_dir, reg_names, config)
    urec = pycolmap.Reconstruction(ws.undistorted_model_dir)
    ws.depth_maps_dir.mkdir(parents=True, exist_ok=True)
    ws.normal_maps_dir.mkdir(parents=True, exist_ok=True)
    ordered = {n: neighbours[n] for n in reg_names}
    _write_cfgs(ws, ordered, with_nb)
    with clock("depth"):
        shares, plane_summary = _depth_maps(ws, urec, neighbours, with_nb, method, config)
    n_depth = sum(1 for s in shares.values() if s > 0)
    if n_depth == 0:
        raise DenseError(
            f"all {len(with_nb)} depth maps are empty: no pixel matched between neighbouring "
            "images. Likely causes: textureless or overexposed surfaces, motion blur, or "
            "a sparse model whose poses are wrong (check its reprojection error)."
        )
    fused_list = [n for n in reg_names if shares.get(n, 0) > 0]
    _write_cfgs(ws, ordered, fused_list)
    with clock("fusion"):
        n_points = fuse(ws, fused_list, n_depth, config)
    for script in ws.dir.glob("run-colmap-*.sh"):  # COLMAP's undistortion writes these
        script.unlink()
    result = _result(
        ws,
        urec,
        config,
        method,
        reg_names,
        without,
        neighbours,
        shares,
        plane_summary,
        n_depth=n_depth,
        n_points=n_points,
        n_fused=len(fused_list),
        timings=clock.timings,
    )
    write_text_atomic(ws.summary, json.dumps(result.to_dict(), indent=2))
    shutil.rmtree(ws.consistency_graphs_dir, ignore_errors=True)
    return result


def _with_neighbours(
    reg_names: list[str], neighbours: Mapping[str, list[Neighbour]], config: DenseConfig
) -> tuple[list[str], tuple[str, ...]]:
    """The registered images with a stereo neighbour, and those without (warned about).

    Raises
    ------
    DenseError
        Fewer than two images have a neighbour.
    """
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
    return with_nb, without


def _undistort(
    ws: DenseLayout,
    sparse: SparseLayout,
    images_dir: Path,
    reg_names: list[str],
    config: DenseConfig,
) -> None:
    """The registered images undistorted to pinhole cameras at the working resolution,
    with their model, into COLMAP's dense workspace layout (``ws``)."""
    with colmap_log(ws.log):
        uopts = pycolmap.UndistortCameraOptions()
        uopts.max_image_size = config.max_image_size_px
        pycolmap.undistort_images(
            ws.dir,
            sparse.model_dir,
            images_dir,
            image_names=reg_names,
            output_type="COLMAP",
            undistort_options=uopts,
            num_threads=config.num_threads,
        )


def _depth_maps(
    ws: DenseLayout,
    urec: pycolmap.Reconstruction,
    neighbours: Mapping[str, list[Neighbour]],
    with_nb: list[str],
    method: str,
    config: DenseConfig,
) -> tuple[dict[str, float], dict[str, Any]]:
    """Depth and normal maps by ``method``: the valid-pixel share per image (1 for CUDA's
    PatchMatch, which does not report it) and the plane step's summary (CPU only)."""
    if method == "cuda":
        with colmap_log(ws.log):
            _cuda_depth_maps(ws, config)
        return {n: 1.0 for n in with_nb}, {}
    return cpu_depth_maps(ws, urec, neighbours, config)


def _result(
    ws: DenseLayout,
    urec: pycolmap.Reconstruction,
    config: DenseConfig,
    method: str,
    reg_names: list[str],
    without: tuple[str, ...],
    neighbours: Mapping[str, list[Neighbour]],
    shares: Mapping[str, float],
    plane_summary: dict[str, Any],
    *,
    n_depth: int,
    n_points: int,
    n_fused: int,
    timings: dict[str, float],
) -> DenseResult:
    """The run's :class:`DenseResult`; ``timings`` gets the totals and the CPU seconds
    per fused image and per fused megapixel (depth maps plus fusion)."""
    sizes = [(urec.camera(urec.image(i).camera_id)) for i in urec.reg_image_ids()]
    mp = float(np.mean([c.width * c.height for c in sizes]) / 1e6)
    t = timings
    cpu_dense = t["depth_cpu_s"] + t["fusion_cpu_s"]
    t["cpu_total_s"] = sum(v for k, v in t.items() if k.endswith("_cpu_s"))
    t["wall_total_s"] = sum(v for k, v in t.items() if k.endswith("_s") and "cpu" not in k)
    t["cpu_per_image_s"] = cpu_dense / n_fused
    t["cpu_per_megapixel_s"] = cpu_dense / (n_fused * mp)
    return DenseResult(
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
        files=_files(ws),
    )


def _files(ws: DenseLayout) -> dict[str, str]:
    """The outputs, relative to the stage folder."""

    def rel(path: Path) -> str:
        return path.relative_to(ws.dir).as_posix()

    return {
        "fused": rel(ws.fused),
        "images": rel(ws.undistorted_images_dir),
        "sparse": rel(ws.undistorted_model_dir),
        "depth_maps": rel(ws.depth_maps_dir),
        "normal_maps": rel(ws.normal_maps_dir),
        "summary": rel(ws.summary),
        "log": rel(ws.log),
    }


def _write_cfgs(
    ws: DenseLayout, neighbours: Mapping[str, list[Neighbour]], fused: list[str]
) -> None:
    """COLMAP's ``patch-match.cfg`` (each image and its neighbours) and ``fusion.cfg``
    (the images fused)."""
    lines = []
    for name, nbs in neighbours.items():
        if nbs:
            lines += [name, ", ".join(n.name for n in nbs)]
    ws.patch_match_cfg.write_text("\n".join(lines) + "\n", encoding="utf-8")
    ws.fusion_cfg.write_text("\n".join(fused) + "\n", encoding="utf-8")


def _resolve_method(method: str) -> str:
    """``auto`` as ``cuda`` when pycolmap has CUDA, else ``cpu``; refuses ``cuda`` without."""
    if method == "auto":
        return "cuda" if pycolmap.has_cuda else "cpu"
    if method == "cuda" and not pycolmap.has_cuda:
        raise DenseError(
            "method 'cuda' was asked for but this pycolmap build has no CUDA "
            "(pycolmap.has_cuda is False); use method 'auto' or 'cpu', or install a CUDA "
            "build of pycolmap"
        )
    return method


def _cuda_depth_maps(ws: DenseLayout, config: DenseConfig) -> None:
    """COLMAP's PatchMatch stereo (geometric consistency) over the workspace."""
    opts = pycolmap.PatchMatchOptions()
    opts.max_image_size = config.max_image_size_px
    opts.geom_consistency = True
    opts.num_threads = config.num_threads
    pycolmap.patch_match_stereo(ws.dir, workspace_format="COLMAP", options=opts)


def clean_cloud(
    dense_stage_dir: DenseLayout | Path,
    sparse_stage_dir: SparseLayout | Path,
    out_dir: CloudLayout | Path,
    config: DenseConfig | str = "default",
    *,
    require_georeference: bool = False,
) -> CloudResult:
    """Filter the fused cloud of a dense stage and write it as PLY and (georeferenced) LAS.

    Parameters
    ----------
    dense_stage_dir : DenseLayout or path
        A finished dense stage folder (``fused.ply``).
    sparse_stage_dir : SparseLayout or path
        The sparse stage it came from (``georeference.json``, camera centres).
    out_dir : CloudLayout or path
        An empty folder (the store swaps it in whole when this returns).
    config : DenseConfig or str
    require_georeference : bool
        Raise instead of writing a local-frame-only result when the model has no CRS.

    Raises
    ------
    DenseError
        No fused cloud, too few points left after filtering, or (with
        ``require_georeference``) a model that is not georeferenced.
    """
    if isinstance(config, str):
        config = DENSE_PRESETS[config]
    dense, out = DenseLayout.of(dense_stage_dir), CloudLayout.of(out_dir)
    if not dense.fused.is_file():
        raise DenseError(f"no {dense.fused.name} in {dense.dir}; run the dense stage first")
    model = load_sparse_model(sparse_stage_dir)
    geo = model.georeference
    if require_georeference and not geo.georeferenced:
        raise DenseError(
            "the sparse model is not georeferenced, so the cloud cannot be written in a map "
            f"CRS (LAS): {geo.message}"
        )
    out.dir.mkdir(parents=True, exist_ok=True)
    xyz, normals, rgb = read_ply(dense.fused)
    centres = np.array(list(model.camera_centres_local().values()))
    keep, steps, removed_by = filter_cloud(
        xyz, config, camera_centres=centres, z_up_metres=geo.georeferenced
    )
    for s in steps:
        log.info("filter %s removed %d points (%d left)", s.name, s.removed, s.remaining)
    if len(keep) < MIN_CLEAN_POINTS:
        raise DenseError(
            f"only {len(keep)} of {len(xyz)} fused points survive the filters "
            f"({', '.join(f'{s.name}: -{s.removed}' for s in steps)}); the dense cloud is "
            "mostly noise or the thresholds are too strict for this flight"
        )
    # the deliverable keeps every fused point, classified; the later stages read the kept
    fused = (xyz, rgb, normals, point_classes(steps, removed_by))
    xyz, normals, rgb = xyz[keep], normals[keep], rgb[keep]
    write_ply(out.local_ply, xyz, normals, rgb)
    files = {
        "ply_local": _rel(out, out.local_ply),
        "top": _rel(out, out.top_png),
        "side": _rel(out, out.side_png),
    }
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    message, extent_crs, laz_written = _write_crs_files(out, files, geo, lo, hi, fused)
    _write_renders(out, xyz, rgb, config)
    result = CloudResult(
        config_name=config.name,
        config_hash=config.hash,
        n_points_in=int(len(keep) + sum(s.removed for s in steps)),
        n_points=len(xyz),
        filters=tuple(steps),
        density_pts_per_m2=surface_density_pts_per_m2(xyz),
        extent_local_m={"min": lo.tolist(), "max": hi.tolist()},
        georeferenced=bool(geo.georeferenced),
        epsg=geo.epsg,
        extent_crs_m=extent_crs,
        message=message,
        laz_written=laz_written,
        files={**files, "summary": _rel(out, out.summary)},
    )
    write_text_atomic(out.summary, json.dumps(result.to_dict(), indent=2))
    return result


def _rel(out: CloudLayout, path: Path) -> str:
    """``path`` relative to the stage folder (what ``files`` records)."""
    return path.relative_to(out.dir).as_posix()


def _write_crs_files(
    out: CloudLayout,
    files: dict[str, str],
    geo: Georeference,
    lo: np.ndarray,
    hi: np.ndarray,
    fused: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> tuple[str, dict[str, list[float]] | None, bool]:
    """The LAS (and LAZ, with a backend) of every ``fused`` point (xyz, rgb, normals,
    ASPRS class) in the CRS when the model is georeferenced; ``files`` gets them. Returns
    the message (why a file is missing), the CRS extent of the kept points' local box
    ``lo``-``hi`` (metres) and whether the LAZ was written."""
    message, extent_crs, laz_written = "", None, False
    if geo.georeferenced and geo.crs_wkt:
        xyz, rgb, normals, classes = fused
        xyz_crs = geo.to_crs(xyz)
        offset = np.round(np.asarray(geo.origin_crs_m, float))
        laz_written = bool(laspy.LazBackend.detect_available())
        write_las(
            out.las,
            xyz_crs,
            rgb,
            geo.crs_wkt,
            offset_m=offset,
            classification=classes,
            extra={f"Normal{a}": normals[:, i].astype(np.float32) for i, a in enumerate("XYZ")},
            laz_path=out.laz if laz_written else None,
        )
        files["las"] = _rel(out, out.las)
        if laz_written:
            files["laz"] = _rel(out, out.laz)
        extent_crs = {
            "min": geo.to_crs(lo[None])[0].tolist(),
            "max": geo.to_crs(hi[None])[0].tolist(),
        }
    else:
        message = (
            "no LAS written: the sparse model is not georeferenced (no CRS), so the cloud "
            f"exists only in the model's local frame ({out.local_ply.name}). {geo.message}"
        )
    if not laz_written and geo.georeferenced:
        message = "no LAZ written: laspy has no LAZ backend installed (lazrs or laszip)"
    return message, extent_crs, laz_written


def _write_renders(out: CloudLayout, xyz: np.ndarray, rgb: np.ndarray, config: DenseConfig) -> None:
    """Orthographic top and side views, along the cloud's principal horizontal axis."""
    d = principal_horizontal(xyz)
    z = np.array([0.0, 0.0, 1.0])
    side = np.cross(z, d)
    write_png(
        out.top_png,
        render_view(xyz, rgb, (d, np.cross(z, d), z), size_px=config.render_size_px),
    )
    write_png(out.side_png, render_view(xyz, rgb, (d, z, -side), size_px=config.render_size_px))
