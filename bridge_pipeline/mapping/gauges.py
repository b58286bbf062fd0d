"""Crack-width readings taken on site, and the calibration of photometric widths to them.

A photo shows a crack wider than its opening: the walls are in shadow and the edges are
moist, dirty or micro-spalled, and that margin darkens the photo as much as the opening
itself. How much it adds depends on the concrete, the weather and the light, so it is
measured, not assumed: the inspector reads a few cracks with a comparator card (or a
crack microscope) and marks on a photo where each reading was taken.

``crack_gauges.csv`` in the upload, one row per reading::

    image,x_px,y_px,width_mm
    DJI_0031.JPG,2210.5,1403.0,0.25
    DJI_0044.JPG,1875.0,912.5,0.60

- ``image``: the photo's file name as in the upload; ``x_px``/``y_px``: where on the crack
  the reading was taken, in that photo's full-resolution pixels (COLMAP's convention, as
  in ``gcps.csv``: the top-left pixel's centre is ``(0.5, 0.5)``);
- ``width_mm``: the crack's widest opening read on site, millimetres.

A reading is the crack's widest opening, as read for its condition state. The mapping
stage finds the crack each mark is on (:func:`widths_at_marks`), takes its photometric
maximum width (``max_width_quantile`` of the running median along the crack, from its
finest photos) and fits what the photos read beyond the opening: a margin in millimetres
on the surface (the same at any distance) plus a share of the pixel across the crack
(blur, texture and the maximum of a noisy profile add to a reading in pixels).

The share of the pixel is measured on the flight itself, without readings: one crack
photographed from several distances (or angles) has one opening, so how its width grows
from its finer to its coarser views is that share (:func:`view_slope`, the median over
every pair of complete views of one crack whose resolutions differ by 1.25x or more).
The readings then fix the margin (their median weighted by 1 / resolution^2: what one
crack reads beyond another scatters by a share of the pixel, so a reading from a photo
twice as coarse says a quarter as much). Where the flight has too few such
pairs, the margin alone, the share alone, or (with eight readings or more on cracks
photographed at resolutions 1.5x apart) both fitted to the readings, whichever fits them
best (:func:`fit_width_calibration`). Fewer than ``MIN_READINGS``
readings on mapped cracks are refused. Every reading, the width and GSD the photos gave
and the residual are
written to the stage's summary (``MappingLayout.summary``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge_pipeline.core.layout import UPLOAD_GAUGES_FILE, PhotoId
from bridge_pipeline.mapping.merge import crack_area_m2, width_resolution_mm

__all__ = [
    "GAUGE_COLUMNS",
    "MIN_READINGS",
    "GaugeError",
    "ViewSlope",
    "WidthCalibration",
    "calibrate_defects",
    "fit_width_calibration",
    "read_crack_gauges",
    "reading_rows",
    "view_slope",
    "width_gsd_mm",
    "widths_at_marks",
]


GAUGE_COLUMNS = ("image", "x_px", "y_px", "width_mm")
MIN_READINGS = 3
MIN_READINGS_FOR_SLOPE = 8
MIN_GSD_SPREAD = 1.5
# Calibration models whose median residuals differ by less than this (mm) are tied.
TIE_MM = 1e-6
# The flight's own estimate of the per-pixel part: pairs of complete views of one crack
# whose resolutions across it differ by this factor or more, from this many cracks.
VIEW_PAIR_RATIO = 1.25
MIN_VIEW_PAIRS = 10
MIN_VIEW_CRACKS = 3
# A reading belongs to the crack whose skeleton passes within this many pixels of the
# mark (a mark is placed by hand on a crack a few pixels wide).
MAX_MARK_DISTANCE_PX = 6.0


class GaugeError(ValueError):
    """``crack_gauges.csv`` cannot be used; the message says which row and why."""


def read_crack_gauges(path: Path) -> pd.DataFrame:
    """Read and check ``crack_gauges.csv``: columns :data:`GAUGE_COLUMNS`, one row per
    reading, ``reading`` numbering them from 1 in file order."""
    path = Path(path)
    try:
        df = pd.read_csv(path, dtype={"image": str})
    except (OSError, ValueError) as exc:
        raise GaugeError(f"{path}: cannot be read as CSV ({exc})") from exc
    df.columns = [str(c).strip().lower() for c in df.columns]
    missing = [c for c in GAUGE_COLUMNS if c not in df.columns]
    if missing:
        raise GaugeError(
            f"{path}: missing column(s) {', '.join(missing)}; expected "
            f"{','.join(GAUGE_COLUMNS)} (one row per comparator reading)"
        )
    if df.empty:
        raise GaugeError(f"{path} has no readings; remove the file or add readings")
    out = df[list(GAUGE_COLUMNS)].copy()
    out["image"] = out["image"].fillna("").astype(str).str.strip()
    for col in ("x_px", "y_px", "width_mm"):
        out[col] = pd.to_numeric(out[col], errors="coerce")
    for i, r in enumerate(out.itertuples(index=False), start=2):  # line 1 is the header
        if not r.image:
            raise GaugeError(f"{path} line {i}: no image name")
        for col in ("x_px", "y_px", "width_mm"):
            v = getattr(r, col)
            if not math.isfinite(v):
                raise GaugeError(f"{path} line {i}: {col} is not a number")
        if not 0.0 < r.width_mm < 50.0:
            raise GaugeError(
                f"{path} line {i}: width_mm {r.width_mm} is not a crack width in millimetres"
            )
    out.insert(0, "reading", np.arange(1, len(out) + 1))
    return out.reset_index(drop=True)


@dataclasses.dataclass(frozen=True)
class WidthCalibration:
    """``opening = photographed - (offset_mm + per_gsd * gsd_mm)``, fitted to the site
    readings: a physical margin in millimetres, and a part that grows with the pixel
    (blur, texture and the maximum of a noisy profile add to the reading in pixels)."""

    offset_mm: float
    per_gsd: float
    readings: int
    used: int
    residual_median_mm: float
    residual_max_mm: float
    model: str
    rows: tuple[dict[str, Any], ...]
    # where ``per_gsd`` comes from: "views" (the flight's views, :func:`view_slope`),
    # "readings", or "none" (the margin alone)
    per_gsd_source: str = "readings"
    view_pairs: int = 0
    view_cracks: int = 0

    def excess_mm(self, gsd_mm: float) -> float:
        """What the photos read beyond the opening at this GSD (mm)."""
        return self.offset_mm + self.per_gsd * (gsd_mm if math.isfinite(gsd_mm) else 0.0)

    def apply(self, width_mm: float, gsd_mm: float = float("nan")) -> float:
        """A photometric width (mm) read at ``gsd_mm`` as an opening; never below zero."""
        if not math.isfinite(width_mm):
            return width_mm
        return max(width_mm - self.excess_mm(gsd_mm), 0.0)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class ViewSlope:
    """How much a crack's photometric maximum width grows per mm of resolution across it
    (mm per mm), measured between the views of the same cracks."""

    per_gsd: float
    pairs: int
    cracks: int


def view_slope(defects: Sequence[Any]) -> ViewSlope | None:
    """The per-pixel part of the photographed excess, from the flight's own views.

    A crack has one opening, whichever photo shows it; what changes between a finer and a
    coarser photo of it is what the photos add per pixel. For every crack, every pair of
    its views that are not cut by the frame, have a width, and read it at resolutions
    (:func:`~bridge_pipeline.mapping.merge.width_resolution_mm`) at least
    ``VIEW_PAIR_RATIO`` apart gives a slope (width difference over resolution
    difference); the median over all pairs is returned, clipped at 0. None with fewer than
    ``MIN_VIEW_PAIRS`` pairs or ``MIN_VIEW_CRACKS`` cracks.
    """
    slopes: list[float] = []
    cracks = 0
    for d in defects:
        if d.type != "crack":
            continue
        views = [o for o in d.observations if not o.truncated and math.isfinite(o.max_width_mm)]
        x = np.array([width_resolution_mm(o) for o in views])
        y = np.array([o.max_width_mm for o in views])
        n_before = len(slopes)
        for i in range(len(views)):
            for j in range(i + 1, len(views)):
                lo, hi = sorted((x[i], x[j]))
                if lo > 0 and hi >= VIEW_PAIR_RATIO * lo:
                    slopes.append(float((y[j] - y[i]) / (x[j] - x[i])))
        cracks += int(len(slopes) > n_before)
    if len(slopes) < MIN_VIEW_PAIRS or cracks < MIN_VIEW_CRACKS:
        return None
    return ViewSlope(max(float(np.median(slopes)), 0.0), len(slopes), cracks)


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """The value below and above which half the weight lies (the lower one on a tie)."""
    order = np.argsort(values)
    v, w = np.asarray(values, float)[order], np.asarray(weights, float)[order]
    cum = np.cumsum(w)
    return float(v[int(np.searchsorted(cum, 0.5 * cum[-1]))])


def fit_width_calibration(
    gauges: pd.DataFrame,
    photo_mm: dict[int, tuple[float, float]],
    slope: ViewSlope | None = None,
) -> WidthCalibration:
    """Fit the calibration to the readings the photos measured (``photo_mm``: reading ->
    (photometric maximum width mm, resolution mm of the photos it came from)).

    With ``slope`` (:func:`view_slope` of the flight's cracks) the excess (photographed -
    read) is its share of the pixel plus a margin in mm, the median of what the readings
    leave, weighted by the inverse of each reading's variance (1 / resolution^2); with
    at least ``MIN_READINGS_FOR_SLOPE`` readings whose resolutions span a factor of
    ``MIN_GSD_SPREAD``, a Theil-Sen fit of both parts to the readings (kept only
    when both come out >= 0) replaces it if it leaves a smaller median residual.
    Without ``slope``: a margin in mm (the readings' median), a share of the pixel (the
    median of excess / resolution), or the Theil-Sen fit of both, whichever leaves the
    smallest median residual. A handful of readings cannot tell the margin from the
    share when they come from photos of similar resolution; the flight's views can.

    Raises
    ------
    GaugeError
        Fewer than :data:`MIN_READINGS` readings lie on a mapped crack.
    """
    from scipy.stats import theilslopes

    rows = reading_rows(gauges, photo_mm)
    diffs, gsds = [], []
    for row in rows:
        ok = row["photo_width_mm"] is not None
        row["status"] = "used" if ok else "no mapped crack at the mark"
        if ok:
            got = photo_mm[row["reading"]]
            diffs.append(float(got[0]) - row["width_mm"])
            gsds.append(float(got[1]))
    if len(diffs) < MIN_READINGS:
        raise GaugeError(
            f"{len(diffs)} of {len(gauges)} crack-width readings lie on a mapped crack "
            f"(their mark's ray within {MAX_MARK_DISTANCE_PX:g} px of a crack mapped in "
            "any photo; the marked photo must be registered); "
            f"at least {MIN_READINGS} are needed to calibrate the photometric widths. Check "
            f"the image names and pixel positions in {UPLOAD_GAUGES_FILE}, or map with mask "
            "widths (preset default)"
        )
    d, g = np.asarray(diffs), np.asarray(gsds)
    # Physically admissible models of the excess, each fitted robustly, with where their
    # share of the pixel comes from; the one that leaves the smallest median residual is
    # kept (the first, simpler one on a tie).
    if slope is not None:
        b = slope.per_gsd
        # each reading's margin, weighted by the inverse of its variance: what one crack
        # reads beyond another scatters by a share of the pixel, so a reading from a
        # photo twice as coarse says a quarter as much
        margin = _weighted_median(d - b * g, 1.0 / np.maximum(g, 1e-6) ** 2)
        models = [("offset + per_gsd x gsd (views)", margin, b, "views")]
    else:
        models = [
            ("offset", float(np.median(d)), 0.0, "none"),
            ("per_gsd x gsd", 0.0, float(np.median(d / g)), "readings"),
        ]
    if len(d) >= MIN_READINGS_FOR_SLOPE and g.max() >= MIN_GSD_SPREAD * g.min():
        slope_r, intercept, _, _ = theilslopes(d, g)
        if slope_r >= 0.0 and intercept >= 0.0:
            models.append(("offset + per_gsd x gsd", float(intercept), float(slope_r), "readings"))
    scores = [float(np.median(np.abs(d - (a + b * g)))) for _, a, b, _ in models]
    # a tie goes to the first model: "tie" within TIE_MM, as readings from photos of one
    # resolution give the margin and the share the same residual up to rounding
    best = min(scores)
    pick = next(i for i, sc in enumerate(scores) if sc <= best + TIE_MM)
    model, offset, per_gsd, source = models[pick]
    res = d - (offset + per_gsd * g)
    used = iter(res)
    for row in rows:
        if row["status"] == "used":
            row["residual_mm"] = round(float(next(used)), 3)
    return WidthCalibration(
        offset_mm=offset,
        per_gsd=per_gsd,
        readings=len(gauges),
        used=len(d),
        residual_median_mm=float(np.median(np.abs(res))),
        residual_max_mm=float(np.abs(res).max()),
        model=model,
        rows=tuple(rows),
        per_gsd_source=source,
        view_pairs=slope.pairs if slope is not None else 0,
        view_cracks=slope.cracks if slope is not None else 0,
    )


def reading_rows(
    gauges: pd.DataFrame, photo_mm: dict[int, tuple[float, float]]
) -> list[dict[str, Any]]:
    """One record per reading: where it was marked, what was read, and the width and GSD
    the photos gave for its crack (None where the mark found no mapped crack)."""
    rows = []
    for r in gauges.itertuples(index=False):
        got = photo_mm.get(int(r.reading))
        ok = got is not None and math.isfinite(got[0]) and math.isfinite(got[1])
        rows.append(
            {
                "reading": int(r.reading),
                "image": r.image,
                "x_px": float(r.x_px),
                "y_px": float(r.y_px),
                "width_mm": float(r.width_mm),
                "photo_width_mm": round(float(got[0]), 3) if ok else None,
                "gsd_mm": round(float(got[1]), 3) if ok else None,
            }
        )
    return rows


def _view_of(views: dict[str, Any], image: str) -> Any:
    """The view of a reading's photo (its path in the upload; ``views`` by
    ``PhotoId.name``), or None (not registered, or not a path in the upload)."""
    try:
        return views.get(PhotoId(image).name)
    except ValueError:
        return None


def widths_at_marks(
    gauges: pd.DataFrame, views: dict[str, Any], defects: Sequence[Any]
) -> dict[int, tuple[float, float]]:
    """Per reading: the photometric maximum width (mm) of the crack it was taken on, and
    the GSD (mm) of the photos that measured it.

    The mark's ray from its photo (``views``: name -> ``CameraView``) is followed to the
    first mapped crack (``defects``: merged, with their observations' lifted samples) it
    passes within ``MAX_MARK_DISTANCE_PX`` of: the marked photo need not be one that
    mapped the crack (it may see its surface edge-on).
    """
    cracks = [d for d in defects if d.type == "crack" and math.isfinite(d.max_width_mm)]
    samples = [np.concatenate([o.samples for o in d.observations]) for d in cracks]
    out: dict[int, tuple[float, float]] = {}
    for r in gauges.itertuples(index=False):
        view = _view_of(views, str(r.image))
        if view is None:
            continue
        c = view.centre_local
        ray = view.rays(np.array([[r.x_px, r.y_px]], float))[0] @ view.rotation
        ray = ray / np.linalg.norm(ray)
        best = None  # (depth, max width, gsd)
        for d, pts in zip(cracks, samples, strict=True):
            v = pts - c
            t = v @ ray
            perp = np.linalg.norm(v - t[:, None] * ray, axis=1)
            ok = (t > 0) & (perp <= np.maximum(MAX_MARK_DISTANCE_PX * t / view.focal_px, 0.002))
            if ok.any() and (best is None or t[ok].min() < best[0]):
                best = (float(t[ok].min()), float(d.max_width_mm), width_gsd_mm(d))
        if best is not None:
            out[int(r.reading)] = (best[1], best[2])
    return out


def width_gsd_mm(defect: Any) -> float:
    """The resolution (mm per pixel across the crack, on the surface) a merged crack's
    widths were read at (``MappedDefect.width_gsd_mm``, set by the merge from the views
    the widths come from; on an oblique view coarser than the GSD)."""
    return float(defect.width_gsd_mm)


def calibrate_defects(defects: Sequence[Any], cal: WidthCalibration) -> list[Any]:
    """The merged defects with every crack's widths calibrated (at the GSD its widths
    were read at), and its area with them; other defects unchanged."""
    out = []
    for d in defects:
        if d.type == "crack":
            g = width_gsd_mm(d)
            mean_w = cal.apply(d.mean_width_mm, g)
            d = dataclasses.replace(
                d,
                max_width_mm=cal.apply(d.max_width_mm, g),
                mean_width_mm=mean_w,
                area_m2=crack_area_m2(d.length_m, mean_w),
            )
        out.append(d)
    return out
