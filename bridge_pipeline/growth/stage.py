"""The growth stage: two inspections of a bridge in, growth masks and a pair table out.

``run_growth(...)`` is what the Dagster asset ``growth_diffs`` calls. It pairs each
current photo with the previous photo that sees the same surface (from the georeferenced
poses, :mod:`~bridge_pipeline.growth.pairing`), aligns the pair with SIFT and RANSAC
(:mod:`~bridge_pipeline.growth.align`), differences the detector responses
(:mod:`~bridge_pipeline.growth.difference`) and builds the stage folder
(:class:`~bridge_pipeline.core.layout.GrowthLayout`) as a whole, atomically (a run that
dies leaves the previous complete result or nothing):

- per aligned pair, named by the current photo (:class:`~bridge_pipeline.core.layout.PhotoId`,
  its file-safe ``name``, as the defect stage names its masks):
  ``GrowthLayout.mask`` the growth mask (0 background, 255 grown crack, 128 grown area
  defect: spall, other), ``GrowthLayout.compared`` the pixels that were compared (255),
  ``GrowthLayout.planes`` which fitted transform each pixel was compared under
  (k + 1 for ``plane_matrices[k]``, 0 not compared), and ``GrowthLayout.overlay``
  (previous photo aligned | current photo | current photo with growth in red and the
  previous defects in cyan);
- ``GrowthLayout.pairs``: one row per current photo (PAIR_SCHEMA, photos by their path in
  the upload): its previous photo or null, pairing scores, status aligned / not_aligned /
  no_pair with the reason, transform, inliers, residual, compared fraction, grown area
  and length;
- ``GrowthLayout.regions``: one row per connected growth region (REGION_SCHEMA);
- ``GrowthLayout.summary``: the returned GrowthResult, for people and tools.

:func:`no_baseline_result` writes the same files with empty tables and status
``no_baseline`` when the bridge has no earlier inspection.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bridge_pipeline.core.atomic import atomic_dir, atomic_file
from bridge_pipeline.core.contracts import DEFECTS
from bridge_pipeline.core.imagefile import write_image_atomic
from bridge_pipeline.core.layout import (
    IMAGE_SUFFIXES,
    DefectsLayout,
    GrowthLayout,
    ImagesLayout,
    PhotoId,
    SparseLayout,
    photo_name,
)
from bridge_pipeline.defects.imageio import read_image, to_bgr8, to_gray8
from bridge_pipeline.growth.align import (
    Alignment,
    align_planes,
    plane_labels,
    sift_features,
    warp_planes,
)
from bridge_pipeline.growth.config import CODE_VERSION, GrowthConfig
from bridge_pipeline.growth.difference import (
    GrowthMap,
    blackhat_response,
    growth_mask,
    probability_response,
)
from bridge_pipeline.growth.pairing import ImagePair, pair_images

__all__ = [
    "PAIR_SCHEMA",
    "REGION_SCHEMA",
    "STATUSES",
    "GrowthResult",
    "PairComparison",
    "compare_pair",
    "draw_overlay",
    "no_baseline_result",
    "run_growth",
]

log = logging.getLogger("bridge_pipeline.growth")

STATUSES = ("aligned", "not_aligned", "no_pair")

PAIR_SCHEMA = pa.schema(
    [
        ("current_image", pa.string()),
        ("previous_image", pa.string()),
        ("status", pa.string()),
        ("reason", pa.string()),
        ("overlap", pa.float32()),
        ("view_angle_deg", pa.float32()),
        ("scale_ratio", pa.float32()),
        ("model", pa.string()),
        ("n_matches", pa.int32()),
        ("n_inliers", pa.int32()),
        ("residual_px_median", pa.float32()),
        ("residual_px_p90", pa.float32()),
        ("support_fraction", pa.float32()),
        ("compared_fraction", pa.float32()),
        ("grown_area_px", pa.int64()),
        ("grown_area_defect_px", pa.int64()),
        ("grown_length_px", pa.float32()),
        ("n_grown_regions", pa.int32()),
        ("current_from_previous", pa.list_(pa.float64(), 9)),
        ("n_planes", pa.int32()),
        ("plane_matrices", pa.list_(pa.list_(pa.float64(), 9))),
        ("plane_fractions", pa.list_(pa.float32())),
    ]
)

REGION_SCHEMA = pa.schema(
    [
        ("current_image", pa.string()),
        ("region_id", pa.int32()),
        ("kind", pa.string()),
        ("area_px", pa.int64()),
        ("length_px", pa.float32()),
        ("bbox_x_px", pa.int32()),
        ("bbox_y_px", pa.int32()),
        ("bbox_w_px", pa.int32()),
        ("bbox_h_px", pa.int32()),
        ("centroid_x_px", pa.float32()),
        ("centroid_y_px", pa.float32()),
    ]
)


@dataclasses.dataclass(frozen=True)
class GrowthResult:
    """What a run of the growth stage found, for metadata and logs.

    Attributes
    ----------
    status : {"compared", "no_baseline"}
    reason : str
        Why there is no baseline (empty when compared).
    previous_key : str or None
        The inspection compared with (e.g. ``"BR-1/2025-09-16"``), as the caller gave it.
    n_images, n_paired, n_aligned, n_not_aligned, n_no_pair : int
        Current photos; those with a previous photo; by status.
    residual_px_median : float or None
        Median over aligned pairs of their median inlier residual (px).
    grown_area_px : int
        All grown pixels; ``grown_area_defect_px`` of them on area defects (spalls, other).
    grown_length_px : float
        Grown crack length (px), summed over the aligned pairs.
    n_grown_regions : int
    alignment_model, response : str
    config_hash, code_version : str
    seconds : float
    out_dir : str
    """

    status: str
    reason: str
    previous_key: str | None
    n_images: int
    n_paired: int
    n_aligned: int
    n_not_aligned: int
    n_no_pair: int
    residual_px_median: float | None
    grown_area_px: int
    grown_length_px: float
    n_grown_regions: int
    alignment_model: str
    response: str
    config_hash: str
    code_version: str
    seconds: float
    out_dir: str
    grown_area_defect_px: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True, eq=False)
class PairComparison:
    """One aligned (or not) pair of photos.

    Attributes
    ----------
    alignment : Alignment
    growth : GrowthMap or None
        None when the pair did not align.
    valid : ndarray, shape (H, W), bool, or None
        Current-photo pixels that were compared.
    previous_aligned : ndarray, shape (H, W, 3), uint8, or None
        The previous photo warped into the current one (for overlays).
    previous_defect_aligned : ndarray, shape (H, W), bool, or None
    planes : tuple of Alignment
        Every transform fitted (``alignment`` first); empty when the pair did not align.
    plane_labels : ndarray, shape (H, W), int8, or None
        Index into ``planes`` under which each pixel was compared, -1 where it was not.
    previous_probability : ndarray, shape (H', W'), float32, or None
        The previous photo's crack probability, when the comparison used it (unwarped:
        a later pair with the same previous photo can reuse it).
    """

    alignment: Alignment
    growth: GrowthMap | None
    valid: np.ndarray | None
    previous_aligned: np.ndarray | None
    previous_defect_aligned: np.ndarray | None
    planes: tuple[Alignment, ...] = ()
    plane_labels: np.ndarray | None = None
    previous_probability: np.ndarray | None = None

    @property
    def compared_fraction(self) -> float:
        return 0.0 if self.valid is None else float(self.valid.mean())


def _response(gray: np.ndarray, mask: np.ndarray | None, config: GrowthConfig) -> np.ndarray:
    if config.response == "mask":
        if mask is None:
            raise ValueError("response 'mask' needs the defect masks of both photos")
        return (np.asarray(mask) != 0).astype(np.float32)
    if config.response == "probability":
        return probability_response(gray)
    return blackhat_response(gray)


def compare_pair(
    previous_image: np.ndarray,
    current_image: np.ndarray,
    config: GrowthConfig | None = None,
    *,
    previous_defect: np.ndarray | None = None,
    current_defect: np.ndarray | None = None,
    features: tuple | None = None,
    current_area_defect: np.ndarray | None = None,
    previous_probability: np.ndarray | None = None,
) -> PairComparison:
    """Align a previous photo to a current one and find the growth between them.

    Parameters
    ----------
    previous_image, current_image : ndarray
        Photos as :func:`~bridge_pipeline.defects.imageio.read_image` returns them.
    config : GrowthConfig, optional
    previous_defect, current_defect : ndarray, shape (H, W), optional
        Defect masks of the defect stage (nonzero: defect). Needed for ``response="mask"``;
        ``current_defect`` also gates growth when ``require_current_defect``.
    current_area_defect : ndarray, shape (H, W), bool, optional
        The current photo's area defects (spalls, other): growth there is area growth,
        not crack length (:func:`area_defect_mask`).
    features : tuple, optional
        Precomputed ``(sift_features(previous), sift_features(current))``.
    previous_probability : ndarray, shape (H', W'), float32, optional
        Precomputed crack probability of the previous photo (``response="probability"``
        or the previous-probability gate); the comparison keeps the one it used.

    Returns
    -------
    PairComparison
    """
    config = config or GrowthConfig()
    g_prev, g_cur = to_gray8(previous_image), to_gray8(current_image)
    for label, m, g in (("previous", previous_defect, g_prev), ("current", current_defect, g_cur)):
        if m is not None and np.asarray(m).shape[:2] != g.shape:
            raise ValueError(
                f"the {label} defect mask is {np.asarray(m).shape[:2]} but its photo is "
                f"{g.shape}; rerun defect_masks on these photos"
            )
    planes = align_planes(g_prev, g_cur, config, features=features)
    alignment = planes[0]
    if not alignment.ok:
        return PairComparison(alignment, None, None, None, None)
    labels = plane_labels(g_prev, g_cur, planes, config)
    valid = labels >= 0
    gate = config.response == "mask" and config.previous_probability_gate > 0
    if previous_probability is None and (gate or config.response == "probability"):
        previous_probability = probability_response(g_prev)
    if config.response == "probability":
        prev_response = previous_probability
    else:
        prev_response = _response(g_prev, previous_defect, config)
    if gate:
        # crack-like evidence in the previous photo that its mask missed by a margin
        weak = previous_probability >= config.previous_probability_gate
        prev_response = np.maximum(prev_response, weak.astype(np.float32))
    r_prev = warp_planes(prev_response, planes, labels)
    r_cur = _response(g_cur, current_defect, config)
    growth = growth_mask(
        r_cur,
        r_prev,
        valid,
        config,
        current_defect=current_defect,
        current_area_defect=current_area_defect,
    )
    prev_def = None
    if previous_defect is not None:
        prev_def = (
            warp_planes(
                (np.asarray(previous_defect) != 0).astype(np.uint8),
                planes,
                labels,
                interpolation=cv2.INTER_NEAREST,
            )
            > 0
        )
    prev_bgr = warp_planes(to_bgr8(previous_image), planes, labels)
    return PairComparison(
        alignment, growth, valid, prev_bgr, prev_def, tuple(planes), labels, previous_probability
    )


def draw_overlay(current_image: np.ndarray, comparison: PairComparison) -> np.ndarray:
    """Three panels: previous aligned, current, current with growth (red) and the
    previous defects (cyan) outlined; the compared region's edge in yellow.

    Returns
    -------
    ndarray, shape (H, 3 W, 3), uint8
    """
    cur = to_bgr8(current_image)
    h, w = cur.shape[:2]
    prev = (
        comparison.previous_aligned
        if comparison.previous_aligned is not None
        else np.zeros_like(cur)
    )
    hl = cur.copy()
    t = max(1, round(min(h, w) / 600))
    if comparison.valid is not None:
        cs, _ = cv2.findContours(
            comparison.valid.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        cv2.drawContours(hl, cs, -1, (0, 255, 255), t)
    if comparison.previous_defect_aligned is not None:
        cs, _ = cv2.findContours(
            comparison.previous_defect_aligned.view(np.uint8),
            cv2.RETR_EXTERNAL,
            cv2.CHAIN_APPROX_NONE,
        )
        cv2.drawContours(hl, cs, -1, (255, 255, 0), 1)
    if comparison.growth is not None and comparison.growth.mask.any():
        g = cv2.dilate(comparison.growth.mask.view(np.uint8), np.ones((3, 3), np.uint8)) > 0
        hl[g] = (0, 0, 255)
    return np.concatenate([prev, cur, hl], axis=1)


def _write_png(path: Path, mask: np.ndarray) -> None:
    write_image_atomic(path, np.where(mask, 255, 0).astype(np.uint8))


def _write_growth_png(path: Path, growth: GrowthMap) -> None:
    """255 grown crack, 128 grown area defect, 0 elsewhere."""
    out = np.where(growth.mask, 255, 0).astype(np.uint8)
    if growth.area_mask is not None:
        out[growth.area_mask] = 128
    write_image_atomic(path, out)


def _write_labels(path: Path, labels: np.ndarray) -> None:
    """Plane index + 1 per pixel (0: not compared), 8-bit PNG."""
    write_image_atomic(path, (labels.astype(np.int16) + 1).astype(np.uint8))


def _write_jpeg(path: Path, image: np.ndarray, max_width_px: int = 3600) -> None:
    if image.shape[1] > max_width_px:
        s = max_width_px / image.shape[1]
        image = cv2.resize(image, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    write_image_atomic(path, image, [cv2.IMWRITE_JPEG_QUALITY, 88])


def _write_table(path: Path, rows: list[dict[str, Any]], schema: pa.Schema) -> None:
    table = pa.table({n: [r[n] for r in rows] for n in schema.names}, schema=schema)
    with atomic_file(path) as tmp:
        pq.write_table(table, tmp)


def _regions(name: str, growth: GrowthMap) -> list[dict[str, Any]]:
    """One row per connected piece of crack growth (with its length) and of area-defect
    growth (length null)."""
    from bridge_pipeline.growth.difference import skeleton_length_px

    rows: list[dict[str, Any]] = []
    parts = [("crack", growth.crack_mask)]
    if growth.area_mask is not None:
        parts.append(("area", growth.area_mask))
    for kind, mask in parts:
        if not mask.any():
            continue
        n, labels, stats, cents = cv2.connectedComponentsWithStats(
            mask.view(np.uint8), connectivity=8
        )
        for k in range(1, n):
            x, y, w, h, area = (int(v) for v in stats[k])
            piece = labels[y : y + h, x : x + w] == k
            rows.append(
                {
                    "current_image": name,
                    "region_id": len(rows) + 1,
                    "kind": kind,
                    "area_px": area,
                    "length_px": skeleton_length_px(piece) if kind == "crack" else None,
                    "bbox_x_px": x,
                    "bbox_y_px": y,
                    "bbox_w_px": w,
                    "bbox_h_px": h,
                    "centroid_x_px": float(cents[k][0]),
                    "centroid_y_px": float(cents[k][1]),
                }
            )
    return rows


def area_defect_mask(
    rows: list[dict[str, Any]], defect_mask: np.ndarray | None, shape: tuple[int, int]
) -> np.ndarray | None:
    """Pixels of a photo's area defects: its defect-table rows whose type is not
    ``crack`` (outline filled), within the defect mask. None without rows or mask."""
    if defect_mask is None:
        return None
    out = np.zeros(shape[:2], np.uint8)
    for r in rows:
        if r.get("type") == "crack" or not r.get("contour_xy_px"):
            continue
        pts = np.asarray(r["contour_xy_px"], np.int32).reshape(-1, 1, 2)
        if len(pts) >= 3:
            cv2.fillPoly(out, [pts], 1)
    return (out > 0) & (np.asarray(defect_mask) != 0)


def _defect_rows(defects: DefectsLayout | None) -> dict[str, list[dict[str, Any]]]:
    """The defect table's rows per photo (by its file-safe name; empty without a table)."""
    if defects is None or not defects.table.is_file():
        return {}
    # the contract on the file's columns; three read with pyarrow (the contours stay lists)
    DEFECTS.check(pq.read_schema(defects.table).empty_table().to_pandas(), defects.table)
    cols = ["image", "type", "contour_xy_px"]
    out: dict[str, list[dict[str, Any]]] = {}
    for r in pq.read_table(defects.table, columns=cols).to_pylist():
        out.setdefault(photo_name(r["image"]), []).append(r)
    return out


def _row(
    name: str,
    pair: ImagePair | None,
    status: str,
    reason: str,
    config: GrowthConfig,
    comparison: PairComparison | None = None,
) -> dict[str, Any]:
    a = comparison.alignment if comparison else None
    g = comparison.growth if comparison else None

    def f(v: float | None) -> float | None:
        return None if v is None or not math.isfinite(v) else float(v)

    return {
        "current_image": name,
        "previous_image": pair.previous_image if pair else None,
        "status": status,
        "reason": reason,
        "overlap": f(pair.overlap) if pair else None,
        "view_angle_deg": f(pair.view_angle_deg) if pair else None,
        "scale_ratio": f(pair.scale_ratio) if pair else None,
        "model": a.model if a else None,
        "n_matches": a.n_matches if a else None,
        "n_inliers": a.n_inliers if a else None,
        "residual_px_median": f(a.residual_px_median) if a else None,
        "residual_px_p90": f(a.residual_px_p90) if a else None,
        "support_fraction": f(a.support_fraction) if a else None,
        "compared_fraction": comparison.compared_fraction if g is not None else None,
        "grown_area_px": g.grown_area_px if g else None,
        "grown_area_defect_px": g.grown_area_defect_px if g else None,
        "grown_length_px": g.grown_length_px if g else None,
        "n_grown_regions": g.n_regions if g else None,
        "current_from_previous": (
            a.matrix.ravel().tolist() if a is not None and a.matrix is not None else None
        ),
        "n_planes": len(comparison.planes) if g is not None else None,
        "plane_matrices": (
            [p.matrix.ravel().tolist() for p in comparison.planes] if g is not None else None
        ),
        "plane_fractions": (
            [float((comparison.plane_labels == k).mean()) for k in range(len(comparison.planes))]
            if g is not None
            else None
        ),
    }


def _read_mask(defects: DefectsLayout | None, photo: PhotoId) -> np.ndarray | None:
    """The photo's defect mask, or None without a defect stage."""
    if defects is None:
        return None
    path = defects.mask(photo)
    if not path.is_file():
        raise FileNotFoundError(
            f"defect mask {path} not found; rerun defect_masks for this inspection"
        )
    return read_image(path)


def _summary(
    rows: list[dict[str, Any]],
    n_regions: int,
    config: GrowthConfig,
    *,
    status: str,
    reason: str,
    previous_key: str | None,
    seconds: float,
    out_dir: Path,
) -> GrowthResult:
    aligned = [r for r in rows if r["status"] == "aligned"]
    res = [r["residual_px_median"] for r in aligned if r["residual_px_median"] is not None]
    return GrowthResult(
        status=status,
        reason=reason,
        previous_key=previous_key,
        n_images=len(rows),
        n_paired=sum(r["previous_image"] is not None for r in rows),
        n_aligned=len(aligned),
        n_not_aligned=sum(r["status"] == "not_aligned" for r in rows),
        n_no_pair=sum(r["status"] == "no_pair" for r in rows),
        residual_px_median=float(np.median(res)) if res else None,
        grown_area_px=int(sum(r["grown_area_px"] for r in aligned)),
        grown_area_defect_px=int(sum(r["grown_area_defect_px"] or 0 for r in aligned)),
        grown_length_px=round(float(sum(r["grown_length_px"] for r in aligned)), 2),
        n_grown_regions=n_regions,
        alignment_model=config.alignment_model,
        response=config.response,
        config_hash=config.hash,
        code_version=CODE_VERSION,
        seconds=round(seconds, 3),
        out_dir=str(out_dir),
    )


def _write_summary(out: GrowthLayout, result: GrowthResult, config: GrowthConfig) -> None:
    # no out_dir on disk: the file sits in the stage folder, which may be renamed or moved
    body = {**result.to_dict(), "config": config.to_dict()}
    body.pop("out_dir", None)
    out.summary.write_text(json.dumps(body, indent=2) + "\n", encoding="utf-8")


def no_baseline_result(
    out_dir: GrowthLayout | str | Path,
    reason: str,
    config: GrowthConfig | None = None,
    *,
    current_images: list[str] | None = None,
) -> GrowthResult:
    """Write the explicit "no baseline" result: same files, empty tables, a status.

    Parameters
    ----------
    out_dir : GrowthLayout or path-like
        The stage's folder; replaced as a whole.
    reason : str
        Why there is nothing to compare with (e.g. "first inspection of BR-1").
    config : GrowthConfig, optional
        Recorded in the summary (its hash too).
    current_images : list of str, optional
        Current photos (paths in the upload), listed as ``no_pair`` rows with ``reason``;
        default none (an empty table with the columns).

    Returns
    -------
    GrowthResult
        ``status == "no_baseline"``.
    """
    config = config or GrowthConfig()
    out_dir = GrowthLayout.of(out_dir).dir
    rows = [_row(n, None, "no_pair", reason, config) for n in (current_images or [])]
    with atomic_dir(out_dir) as tmp:
        out = GrowthLayout(tmp)
        out.make_dirs()
        _write_table(out.pairs, rows, PAIR_SCHEMA)
        _write_table(out.regions, [], REGION_SCHEMA)
        result = _summary(
            rows,
            0,
            config,
            status="no_baseline",
            reason=reason,
            previous_key=None,
            seconds=0.0,
            out_dir=out_dir,
        )
        _write_summary(out, result, config)
    return result


@dataclasses.dataclass(frozen=True)
class _Side:
    """One inspection's inputs to the comparison: its photos and its defect stage."""

    photos_dir: Path  # holds the photos under their paths in the upload
    defects: DefectsLayout | None

    @classmethod
    def of(
        cls, images: ImagesLayout | str | Path, defects: DefectsLayout | str | Path | None
    ) -> _Side:
        """``images``: the ``flight_images`` stage (its photos), or a folder of photos."""
        photos = images.images_dir if isinstance(images, ImagesLayout) else Path(images)
        return cls(photos, None if defects is None else DefectsLayout.of(defects))

    def image(self, photo: PhotoId) -> np.ndarray:
        return read_image(self.photos_dir / photo.path)

    def mask(self, photo: PhotoId) -> np.ndarray | None:
        return _read_mask(self.defects, photo)


def _photos_on_disk(photos_dir: Path) -> list[str]:
    """The photos under ``photos_dir`` by their path in it (POSIX, sub-folders included;
    hidden and ``_`` files and folders left out), sorted."""
    out: list[str] = []

    def walk(folder: Path, prefix: str) -> None:
        for p in folder.iterdir():
            if p.name.startswith((".", "_")):
                continue
            if p.is_dir() and not p.is_symlink():
                walk(p, f"{prefix}{p.name}/")
            elif p.suffix.lower() in IMAGE_SUFFIXES and p.is_file():
                out.append(prefix + p.name)

    walk(photos_dir, "")
    return sorted(out)


def _compare_photo(
    name: str,
    pair: ImagePair,
    cur: _Side,
    prev: _Side,
    cur_rows: dict[str, list[dict[str, Any]]],
    prev_cache: dict[str, dict[str, Any]],
    config: GrowthConfig,
) -> tuple[np.ndarray, PairComparison]:
    """Read a paired current photo and its previous photo (with their masks) and compare
    them; ``prev_cache`` keeps the last previous photo's SIFT features and crack
    probability (pairs come in flight order: one entry is enough)."""
    photo, prev_photo = PhotoId(name), PhotoId(pair.previous_image)
    cur_img = cur.image(photo)
    prev_img = prev.image(prev_photo)
    if pair.previous_image not in prev_cache:
        prev_cache.clear()
        prev_cache[pair.previous_image] = {"features": sift_features(to_gray8(prev_img), config)}
    cached = prev_cache[pair.previous_image]
    feats = (cached["features"], sift_features(to_gray8(cur_img), config))
    cur_mask = cur.mask(photo)
    cmp = compare_pair(
        prev_img,
        cur_img,
        config,
        previous_defect=prev.mask(prev_photo),
        current_defect=cur_mask,
        features=feats,
        current_area_defect=area_defect_mask(cur_rows.get(photo.name, []), cur_mask, cur_img.shape),
        previous_probability=cached.get("probability"),
    )
    if cmp.previous_probability is not None:
        cached["probability"] = cmp.previous_probability
    return cur_img, cmp


def _write_pair(
    out: GrowthLayout, photo: PhotoId, cmp: PairComparison, cur_img: np.ndarray, overlay: bool
) -> None:
    """The per-photo images of a compared pair (maps only when it aligned)."""
    if cmp.growth is not None:
        _write_growth_png(out.mask(photo), cmp.growth)
        _write_png(out.compared(photo), cmp.valid)
        _write_labels(out.planes(photo), cmp.plane_labels)
    if overlay:
        _write_jpeg(out.overlay(photo), draw_overlay(cur_img, cmp))


def _compare_all(
    names: list[str],
    pairs: dict[str, ImagePair],
    cur: _Side,
    prev: _Side,
    out: GrowthLayout,
    config: GrowthConfig,
    progress: Callable[[int, int, str], None] | None,
    write_overlays: bool,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Every current photo compared with its pair (if any), images written into ``out``;
    the pair rows and the growth regions."""
    rows: list[dict[str, Any]] = []
    regions: list[dict[str, Any]] = []
    # the previous photo of the last pair: its SIFT features and crack probability
    prev_cache: dict[str, dict[str, Any]] = {}
    cur_rows = _defect_rows(cur.defects)
    out.make_dirs()
    for i, name in enumerate(names):
        pair = pairs.get(name)
        if pair is None:
            rows.append(_row(name, None, "no_pair", "not registered in the sparse model", config))
        elif pair.previous_image is None:
            rows.append(_row(name, pair, "no_pair", pair.reason, config))
        else:
            cur_img, cmp = _compare_photo(name, pair, cur, prev, cur_rows, prev_cache, config)
            if cmp.growth is None:
                rows.append(_row(name, pair, "not_aligned", cmp.alignment.reason, config, cmp))
            else:
                rows.append(_row(name, pair, "aligned", "", config, cmp))
                regions.extend(_regions(name, cmp.growth))
            _write_pair(out, PhotoId(name), cmp, cur_img, write_overlays)
            log.debug("%s: %s %s", name, rows[-1]["status"], rows[-1]["reason"])
        if progress:
            progress(i + 1, len(names), name)
    return rows, regions


def run_growth(
    current_images_dir: ImagesLayout | str | Path,
    current_sparse_dir: SparseLayout | str | Path,
    current_defects_dir: DefectsLayout | str | Path | None,
    previous_images_dir: ImagesLayout | str | Path,
    previous_sparse_dir: SparseLayout | str | Path,
    previous_defects_dir: DefectsLayout | str | Path | None,
    out_dir: GrowthLayout | str | Path,
    config: GrowthConfig | None = None,
    *,
    previous_key: str | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    write_overlays: bool = True,
) -> GrowthResult:
    """Compare a current inspection with a previous one and write the stage's outputs.

    Parameters
    ----------
    current_images_dir, previous_images_dir : ImagesLayout or path-like
        The ``flight_images`` stages (their photos), or folders holding the photos under
        the names the sparse models use (their paths in the upload).
    current_sparse_dir, previous_sparse_dir : SparseLayout or path-like
        Finished sparse-reconstruction stages (model and georeference), georeferenced in
        the same projected CRS.
    current_defects_dir, previous_defects_dir : DefectsLayout, path-like or None
        Finished defect stages (a mask per photo, by ``PhotoId.name``). Required for
        ``response="mask"``; otherwise optional (the current mask gates growth).
    out_dir : GrowthLayout or path-like
        The stage's folder; replaced as a whole when the run succeeds (module doc).
    config : GrowthConfig, optional
    previous_key : str, optional
        The previous inspection's key, recorded in the summary.
    progress : callable(done, total, image_name), optional
    write_overlays : bool

    Returns
    -------
    GrowthResult

    Raises
    ------
    FileNotFoundError
        A sparse model, photo or defect mask is missing.
    GrowthError
        A model is not georeferenced, or the two use different CRSs.
    """
    t0 = time.perf_counter()
    config = config or GrowthConfig()
    if config.response == "mask" and (current_defects_dir is None or previous_defects_dir is None):
        raise ValueError("response 'mask' needs both inspections' defect stage folders")
    cur = _Side.of(current_images_dir, current_defects_dir)
    prev = _Side.of(previous_images_dir, previous_defects_dir)
    pairs = {
        p.current_image: p for p in pair_images(current_sparse_dir, previous_sparse_dir, config)
    }
    names = sorted(set(_photos_on_disk(cur.photos_dir)) | set(pairs))
    out_dir = GrowthLayout.of(out_dir).dir
    with atomic_dir(out_dir) as tmp:
        out = GrowthLayout(tmp)
        rows, regions = _compare_all(names, pairs, cur, prev, out, config, progress, write_overlays)
        _write_table(out.pairs, rows, PAIR_SCHEMA)
        _write_table(out.regions, regions, REGION_SCHEMA)
        result = _summary(
            rows,
            len(regions),
            config,
            status="compared",
            reason="",
            previous_key=previous_key,
            seconds=time.perf_counter() - t0,
            out_dir=out_dir,
        )
        _write_summary(out, result, config)
    log.info(
        "growth: %d photos, %d aligned, %d not aligned, %d without a pair; %.0f px grown",
        result.n_images,
        result.n_aligned,
        result.n_not_aligned,
        result.n_no_pair,
        result.grown_length_px,
    )
    return result
