"""The defect stage: photos in, masks, overlays and one defect table out.

``process_images(image_paths, out, config)`` is what the Dagster asset ``defect_masks``
calls. It builds the stage folder (:class:`~bridge_pipeline.core.layout.DefectsLayout`) as
a whole, atomically (a run that dies leaves the previous complete result or nothing,
never half a folder): a lossless mask per photo (0 background, 255 defect), an overlay
per photo (each defect outlined: crack red, spall orange, other area defect magenta),
the defect table (one row per connected defect, all photos; columns
:data:`bridge_pipeline.core.contracts.DEFECT_COLUMNS`) and the returned summary.

A photo's files and table rows are named by its file-safe name (the ``names`` given,
normally :attr:`PhotoId.name <bridge_pipeline.core.layout.PhotoId.name>` of its path in
the upload), or by its file stem when no names are given.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import logging
import multiprocessing
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bridge_pipeline.core import workers as core_workers
from bridge_pipeline.core.atomic import atomic_dir, atomic_file
from bridge_pipeline.core.contracts import DEFECT_COLUMNS
from bridge_pipeline.core.imagefile import write_image_atomic
from bridge_pipeline.core.layout import DefectsLayout
from bridge_pipeline.defects.config import CODE_VERSION, DetectorConfig
from bridge_pipeline.defects.detect import Detection, cached_model, detect_defects
from bridge_pipeline.defects.imageio import read_image, to_bgr8
from bridge_pipeline.defects.measure import DEFECT_TYPES
from bridge_pipeline.defects.model import file_sha256

__all__ = [
    "DEFECT_SCHEMA",
    "DefectRunSummary",
    "draw_overlay",
    "process_images",
    "write_defect_table",
    "write_mask_png",
]

log = logging.getLogger("bridge_pipeline.defects")

DEFECT_SCHEMA = pa.schema(
    [
        ("image", pa.string()),
        ("defect_id", pa.int32()),
        ("type", pa.string()),
        ("score", pa.float32()),
        ("area_px", pa.int64()),
        ("length_px", pa.float32()),
        ("max_width_px", pa.float32()),
        ("mean_width_px", pa.float32()),
        ("orientation_deg", pa.float32()),
        ("bbox_x_px", pa.int32()),
        ("bbox_y_px", pa.int32()),
        ("bbox_w_px", pa.int32()),
        ("bbox_h_px", pa.int32()),
        ("centroid_x_px", pa.float32()),
        ("centroid_y_px", pa.float32()),
        ("contour_xy_px", pa.list_(pa.list_(pa.int32(), 2))),
    ]
)
assert tuple(DEFECT_SCHEMA.names) == DEFECT_COLUMNS

# BGR outline colours per defect type.
_COLOURS = {"crack": (0, 0, 255), "spall": (0, 140, 255), "other": (255, 0, 255)}


@dataclasses.dataclass(frozen=True)
class DefectRunSummary:
    """What a run of the stage did, for metadata and logs.

    Attributes
    ----------
    images_processed : int
    images_with_defects : int
    defects_by_type : dict
        ``{type: count}`` for every type in :data:`~bridge_pipeline.defects.measure.DEFECT_TYPES`.
    defect_pixels : int
        Mask pixels over all photos.
    seconds : float
        Wall time of the run.
    detector : str
    config_hash : str
    code_version : str
    model_sha256 : str or None
        Content hash of the crack model (default detector).
    out_dir : str
    """

    images_processed: int
    images_with_defects: int
    defects_by_type: dict[str, int]
    defect_pixels: int
    seconds: float
    detector: str
    config_hash: str
    code_version: str
    model_sha256: str | None
    out_dir: str

    @property
    def n_defects(self) -> int:
        return sum(self.defects_by_type.values())

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["n_defects"] = self.n_defects
        return d


def write_mask_png(path: str | Path, mask: np.ndarray) -> Path:
    """Write a mask as a lossless 8-bit PNG (0 background, 255 defect), atomically."""
    return _write_png_0_255(path, (np.asarray(mask) != 0).view(np.uint8) * np.uint8(255))


def _write_png_0_255(path: str | Path, mask: np.ndarray) -> Path:
    """:func:`write_mask_png` of a mask that is already uint8 0 / 255."""
    return write_image_atomic(path, mask, [cv2.IMWRITE_PNG_COMPRESSION, 3])


def draw_overlay(image: np.ndarray, detection: Detection) -> np.ndarray:
    """The photo (8-bit BGR) with each defect's contour drawn in its type's colour.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8
    """
    return _draw_overlay(to_bgr8(image).copy(), detection)


def _draw_overlay(out: np.ndarray, detection: Detection) -> np.ndarray:
    """:func:`draw_overlay` onto ``out`` (8-bit BGR), in place."""
    thickness = max(1, round(min(out.shape[:2]) / 600))
    for row in detection.defects:
        pts = np.asarray(row["contour_xy_px"], np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], True, _COLOURS.get(row["type"], (0, 255, 0)), thickness)
    return out


def _write_jpeg(path: Path, image: np.ndarray) -> None:
    write_image_atomic(path, image, [cv2.IMWRITE_JPEG_QUALITY, 90])


def write_defect_table(path: str | Path, rows: Sequence[dict[str, Any]]) -> Path:
    """Write defect rows (any number, also none) as Parquet with :data:`DEFECT_SCHEMA`."""
    columns = {name: [r[name] for r in rows] for name in DEFECT_COLUMNS}
    table = pa.table(columns, schema=DEFECT_SCHEMA)
    with atomic_file(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def _output_names(paths: Sequence[Path], names: Sequence[str] | None) -> list[str]:
    out = list(names) if names is not None else [p.stem for p in paths]
    if len(out) != len(paths):
        raise ValueError(f"got {len(paths)} images but {len(out)} names")
    counts: dict[str, int] = {}
    for n in out:
        counts[n] = counts.get(n, 0) + 1
    dups = sorted(n for n, c in counts.items() if c > 1)
    if dups:
        raise ValueError(
            f"several images would write the same mask name: {dups[:5]}; pass unique "
            "names (e.g. the relative path with '/' replaced) for photos from different "
            "folders"
        )
    bad = [n for n in out if not n or "/" in n or "\\" in n or n.startswith(".")]
    if bad:
        raise ValueError(f"invalid output names {bad[:5]}: no separators, not empty or hidden")
    return out


def _detect_one(
    path: str,
    name: str,
    tmp: str,
    write_overlays: bool,
    config: DetectorConfig,
    *,
    model: Any = None,
) -> tuple[str, list[dict[str, Any]], int]:
    """Detect in one photo and write its mask (and overlay); return its table rows."""
    image = read_image(path)
    det = detect_defects(image, config, name=name, model=model)
    out = DefectsLayout(Path(tmp))
    _write_png_0_255(out.mask(name), det.mask)  # (0 / 255 already)
    if write_overlays:
        bgr = to_bgr8(image)
        # The photo was read here and is not used again: draw on it (or on to_bgr8's
        # conversion of it) instead of on a copy.
        overlay = _draw_overlay(bgr if bgr.flags.writeable else bgr.copy(), det)
        _write_jpeg(out.overlay(name), overlay)
    return name, det.defects, int(np.count_nonzero(det.mask))


def _detect_one_job(job: tuple) -> tuple[str, list[dict[str, Any]], int]:
    return _detect_one(*job)


def process_images(
    image_paths: Sequence[str | Path],
    out_dir: DefectsLayout | str | Path,
    config: DetectorConfig | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    *,
    names: Sequence[str] | None = None,
    write_overlays: bool = True,
    workers: int | None = None,
) -> DefectRunSummary:
    """Detect and measure defects in photos and write the stage's outputs.

    Parameters
    ----------
    image_paths : sequence of path-like
        Photos (JPEG, PNG, TIFF; 8/16-bit, grayscale, colour or RGBA).
    out_dir : DefectsLayout or path-like
        The stage's folder; replaced as a whole when the run succeeds (see module doc).
    config : DetectorConfig, optional
    progress : callable(done, total, image_name), optional
        Called after each photo.
    names : sequence of str, optional
        Output names (mask/overlay file stems and the ``image`` column); default the
        file stems, which must then be unique.
    write_overlays : bool
        Also write each photo's overlay.
    workers : int, optional
        Photos processed at the same time, each in its own process (one OpenCV thread
        each). Default: the CPU count, at most 4 and at most the number of photos; 1 runs
        everything in this process. The table's row order does not depend on it.

    Returns
    -------
    DefectRunSummary

    Raises
    ------
    FileNotFoundError
        A photo, or the crack model, does not exist.
    ValueError
        A photo cannot be decoded (the message names it), or output names collide.
    """
    t0 = time.perf_counter()
    config = config or DetectorConfig()
    paths = [Path(p) for p in image_paths]
    out_names = _output_names(paths, names)
    chash = config.config_hash()
    model = None
    model_sha = None
    if config.detector == "default":
        model = cached_model(config.resolved_model_path)
        model_sha = file_sha256(config.resolved_model_path)
    rows: list[dict[str, Any]] = []
    with_defects = 0
    defect_px = 0
    out_dir = DefectsLayout.of(out_dir).dir
    with atomic_dir(out_dir) as tmp:
        tmp_out = DefectsLayout(tmp)
        tmp_out.masks_dir.mkdir()
        if write_overlays:
            tmp_out.overlays_dir.mkdir()
        jobs = [
            (str(path), name, str(tmp), write_overlays, config)
            for path, name in zip(paths, out_names, strict=True)
        ]
        n_workers = core_workers.n_workers(workers, len(jobs))
        if n_workers <= 1:
            results = (_detect_one(*job, model=model) for job in jobs)
            pool = None
        else:
            pool = concurrent.futures.ProcessPoolExecutor(
                n_workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=core_workers.one_thread_per_process,
            )
            results = pool.map(_detect_one_job, jobs)
        try:
            for i, (name, det_rows, n_px) in enumerate(results):
                rows.extend(det_rows)
                with_defects += bool(det_rows)
                defect_px += n_px
                log.debug("%s: %d defects", name, len(det_rows))
                if progress:
                    progress(i + 1, len(paths), name)
        finally:
            if pool is not None:
                pool.shutdown(cancel_futures=True)
        write_defect_table(tmp_out.table, rows)
        by_type = {t: 0 for t in DEFECT_TYPES}
        for r in rows:
            by_type[r["type"]] += 1
        summary = DefectRunSummary(
            images_processed=len(paths),
            images_with_defects=with_defects,
            defects_by_type=by_type,
            defect_pixels=defect_px,
            seconds=round(time.perf_counter() - t0, 3),
            detector=config.detector,
            config_hash=chash,
            code_version=CODE_VERSION,
            model_sha256=model_sha,
            out_dir=str(out_dir),
        )
        # the file sits in the stage folder: no path of its own (the store may move, and
        # out_dir may be a temporary folder that is renamed when the stage completes)
        on_disk = {k: v for k, v in summary.to_dict().items() if k != "out_dir"}
        tmp_out.summary.write_text(json.dumps(on_disk, indent=2) + "\n")
    log.info(
        "defects: %d photos, %d defects (%s) in %.1f s",
        summary.images_processed,
        summary.n_defects,
        ", ".join(f"{k} {v}" for k, v in by_type.items()),
        summary.seconds,
    )
    return summary
