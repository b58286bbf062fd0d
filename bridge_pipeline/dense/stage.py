"""Stage 3: dense reconstruction. Registered photos to a coloured point cloud with normals.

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
import numpy as np
import pycolmap

from bridge_pipeline.core.atomic import write_text_atomic
from bridge_pipeline.core.layout import DenseLayout, SparseLayout
from bridge_pipeline.dense.config import DENSE_PRESETS, DenseConfig
from bridge_pipeline.dense.errors import DenseError
from bridge_pipeline.dense.fusion import MIN_FUSED_POINTS, fuse
from bridge_pipeline.dense.neighbours import Neighbour
from bridge_pipeline.dense.result import DenseResult, StepClock, read_dense_result
from bridge_pipeline.dense.stereo import cpu_depth_maps
from bridge_pipeline.dense.views import stereo_neighbours
from bridge_pipeline.reconstruction.colmap import colmap_log
from bridge_pipeline.reconstruction.model import load_sparse_model

__all__ = ["MIN_FUSED_POINTS", "DenseResult", "read_dense_result", "run_dense"]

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
