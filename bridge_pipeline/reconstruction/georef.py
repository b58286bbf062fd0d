"""Place and scale an SfM model in a projected CRS from GPS camera positions and GCPs.

An SfM model is determined up to a 3-D similarity (scale, rotation, translation). The
similarity ``local_from_sfm`` is estimated from two kinds of control:

- GPS: the camera projection centres against the images' GPS positions. Consumer GPS is
  noisy (metres) and sometimes wrong (tens of metres), so the first estimate is robust
  (LO-RANSAC, ``pycolmap.align_reconstruction_to_locations``); the outliers are then left
  out of a weighted least-squares refinement.
- Ground control points: surveyed points triangulated from the registered cameras
  (see :mod:`~bridge_pipeline.reconstruction.gcps`); centimetre-accurate, so each is
  weighted ``(gps_sigma / gcp_sigma)^2`` times a GPS position (2.25e4 with the defaults):
  with three or more well-spread GCPs they decide the fit, GPS only breaks ties.

Frames: ``xyz_sfm`` is the mapper's arbitrary frame; ``xyz_local`` is the projected CRS
minus the local origin (metres, x east, y north, z up; see :mod:`.crs`).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pycolmap

from bridge_pipeline.reconstruction.config import GpsNoiseConfig
from bridge_pipeline.reconstruction.crs import ProjectedCRS, lonlat_from_crs
from bridge_pipeline.reconstruction.gpsnoise import (
    GpsCovariance,
    gls_tilt_uncertainty_deg,
    robust_gls_similarity,
)

__all__ = [
    "ControlFit",
    "Georeference",
    "Similarity",
    "fit_control",
    "georeference_reconstruction",
    "gls_refit",
    "gps_track_step",
    "principal_spread",
    "residual_stats",
    "weighted_similarity",
]

GEOREFERENCE_FORMAT_VERSION = 1


@dataclasses.dataclass(frozen=True)
class Similarity:
    """``y = scale * rotation @ x + translation`` (``tgt_from_src``).

    Attributes
    ----------
    scale : float
        Target units per source unit (metres per SfM unit for ``local_from_sfm``).
    rotation : ndarray, shape (3, 3)
    translation : ndarray, shape (3,)
        In target units.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        xyz = np.asarray(xyz, dtype=float)
        return self.scale * xyz @ self.rotation.T + self.translation

    def inverse(self) -> Similarity:
        r_inv = self.rotation.T
        return Similarity(1.0 / self.scale, r_inv, -(r_inv @ self.translation) / self.scale)

    @property
    def matrix(self) -> np.ndarray:
        """3x4 ``[scale * R | t]``."""
        return np.column_stack([self.scale * self.rotation, self.translation])

    def to_pycolmap(self) -> pycolmap.Sim3d:
        return pycolmap.Sim3d(
            float(self.scale), pycolmap.Rotation3d(self.rotation), self.translation.copy()
        )

    @classmethod
    def from_pycolmap(cls, sim: pycolmap.Sim3d) -> Similarity:
        return cls(
            float(sim.scale),
            np.array(sim.rotation.matrix(), dtype=float),
            np.array(sim.translation, dtype=float).reshape(3),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "scale": float(self.scale),
            "rotation_matrix": self.rotation.tolist(),
            "translation_m": self.translation.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Similarity:
        return cls(
            float(d["scale"]),
            np.array(d["rotation_matrix"], dtype=float),
            np.array(d["translation_m"], dtype=float),
        )


def weighted_similarity(
    src: np.ndarray, tgt: np.ndarray, weights: np.ndarray | None = None
) -> Similarity:
    """Least-squares similarity ``tgt_from_src`` with per-point weights (Umeyama 1991).

    Minimises ``sum_i w_i * |s R src_i + t - tgt_i|^2``.

    Parameters
    ----------
    src, tgt : ndarray, shape (n, 3)
        Corresponding points, n >= 3 and not all on one line.
    weights : ndarray, shape (n,), optional
        Non-negative weights (e.g. ``1 / sigma_i^2``); equal when omitted.

    Raises
    ------
    ValueError
        Fewer than 3 points, mismatched shapes, or degenerate (collinear) source points.
    """
    src = np.asarray(src, dtype=float)
    tgt = np.asarray(tgt, dtype=float)
    if src.shape != tgt.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"src and tgt must both be (n, 3), got {src.shape} and {tgt.shape}")
    if len(src) < 3:
        raise ValueError(f"a similarity needs at least 3 points, got {len(src)}")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(src),) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be (n,), non-negative and not all zero")
    w = w / w.sum()
    mu_s = w @ src
    mu_t = w @ tgt
    xs = src - mu_s
    xt = tgt - mu_t
    var_s = float(w @ np.sum(xs * xs, axis=1))
    if var_s <= 1e-24:
        raise ValueError("the source points coincide; no similarity is defined")
    cov = (xt * w[:, None]).T @ xs
    u, d, vt = np.linalg.svd(cov)
    if d[1] <= 1e-12 * max(d[0], 1e-300):
        raise ValueError("the points are collinear; the rotation about their line is undefined")
    s_fix = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s_fix[2, 2] = -1.0
    rot = u @ s_fix @ vt
    scale = float(np.trace(np.diag(d) @ s_fix) / var_s)
    return Similarity(scale, rot, mu_t - scale * rot @ mu_s)


def residual_stats(residuals_local: np.ndarray) -> dict[str, float | int | None]:
    """Horizontal / vertical statistics of residual vectors (n, 3) in metres (east, north, up)."""
    r = np.asarray(residuals_local, dtype=float).reshape(-1, 3)
    if len(r) == 0:
        return {
            "n": 0,
            "rms_horizontal_m": None,
            "rms_vertical_m": None,
            "rms_3d_m": None,
            "median_horizontal_m": None,
            "max_horizontal_m": None,
        }
    h = np.hypot(r[:, 0], r[:, 1])
    return {
        "n": len(r),
        "rms_horizontal_m": float(np.sqrt(np.mean(h**2))),
        "rms_vertical_m": float(np.sqrt(np.mean(r[:, 2] ** 2))),
        "rms_3d_m": float(np.sqrt(np.mean(np.sum(r**2, axis=1)))),
        "median_horizontal_m": float(np.median(h)),
        "max_horizontal_m": float(np.max(h)),
    }


GPS_STEP_WINDOW = 3


def gps_track_step(
    residuals_local: np.ndarray, *, window: int = GPS_STEP_WINDOW
) -> tuple[float | None, int | None, float | None]:
    """The largest shift of the horizontal GPS residual along the flight, metres, and where.

    ``residuals_local`` (n, 3) are the model-minus-GPS residuals of the inliers in capture
    order (east, north, up). At each point of the track, the median horizontal residual of
    the ``window`` fixes after it is compared with that of the ``window`` fixes before it.
    Consecutive fixes of one flight share most of their error (bias and slow drift), so in a
    right model the residual wanders by the receiver's short-term noise; a part of the
    model displaced from the rest (a fold: repetitive structure matched to the wrong place)
    shows as a step as large as the displacement.

    Returns ``(step_m, index, noise_m)``: ``index`` is the first fix after the step and
    ``noise_m`` the median horizontal change of the residual between consecutive fixes
    (the receiver's short-term noise, against which a step is judged); all None with fewer
    than ``2 * window`` fixes.
    """
    r = np.asarray(residuals_local, dtype=float).reshape(-1, 3)[:, :2]
    if len(r) < 2 * window:
        return None, None, None
    best, at = 0.0, window
    for i in range(window, len(r) - window + 1):
        shift = np.median(r[i : i + window], axis=0) - np.median(r[i - window : i], axis=0)
        step = float(np.hypot(shift[0], shift[1]))
        if step > best:
            best, at = step, i
    noise = float(np.median(np.hypot(*np.diff(r, axis=0).T)))
    return best, at, noise


@dataclasses.dataclass(frozen=True)
class ControlFit:
    """The result of :func:`fit_control`.

    Attributes
    ----------
    local_from_sfm : Similarity or None
        ``None`` when the control could not determine a similarity (see ``message``).
    method : str
        ``"gps"``, ``"gcps"``, ``"gps+gcps"`` or ``"none"``.
    gps_inliers : ndarray of bool, shape (n_gps,)
    gps_residuals_local : ndarray, shape (n_gps, 3)
        Transformed camera centre minus GPS position, metres (NaN when no fit).
    gcp_residuals_local : ndarray, shape (n_gcp, 3)
        Transformed triangulated GCP minus surveyed position, metres.
    gcp_loo_error_m : ndarray, shape (n_gcp,)
        3-D error of each GCP when the fit is made without it (a check-point error; NaN
        where the others cannot determine a fit).
    spread_m : tuple of float
        Standard deviations of the control positions along their principal axes (m);
        a small second value means the control is nearly on a line.
    tilt_uncertainty_deg : float
        1-sigma uncertainty of the model's rotation about the control's long axis,
        estimated from the residuals and ``spread_m`` (see :func:`_tilt_uncertainty_deg`).
    message : str
        Why the fit failed, or a caution; empty when all is well.
    gps_covariance : GpsCovariance or None
        The error model of the GPS fixes (all of them, in this order) when the fit was
        generalised least squares under it; ``None`` for weighted least squares.
    """

    local_from_sfm: Similarity | None
    method: str
    gps_inliers: np.ndarray
    gps_residuals_local: np.ndarray
    gcp_residuals_local: np.ndarray
    gcp_loo_error_m: np.ndarray
    spread_m: tuple[float, float, float]
    tilt_uncertainty_deg: float = 90.0
    message: str = ""
    gps_covariance: GpsCovariance | None = None

    @property
    def gps_error_model(self) -> str:
        """``"correlated"`` (generalised least squares) or ``"independent"``."""
        return "independent" if self.gps_covariance is None else "correlated"


def principal_spread(xyz: np.ndarray) -> tuple[float, float, float]:
    """Standard deviations of points along their principal axes, descending (m)."""
    if len(xyz) < 2:
        return (0.0, 0.0, 0.0)
    s = np.linalg.svd(xyz - xyz.mean(axis=0), compute_uv=False) / np.sqrt(len(xyz))
    s = np.concatenate([s, np.zeros(3 - len(s))])
    return (float(s[0]), float(s[1]), float(s[2]))


# Iteratively reweighted least squares for the GPS fixes (Cauchy weights at
# ``_IRLS_C`` robust sigmas): fixes with multipath (under a deck, beside a pier) count
# less. Only with enough fixes to estimate the spread.
_IRLS_MIN_FIXES = 8
_IRLS_C = 2.0
IRLS_ITERATIONS = 8


def cauchy_weights(residuals_m: np.ndarray) -> np.ndarray:
    """Weights in (0, 1] of GPS fixes from their residual distances (metres): Cauchy at
    ``_IRLS_C`` robust sigmas (at least 5 cm)."""
    sigma = max(1.4826 * float(np.median(residuals_m)), 0.05)
    return 1.0 / (1.0 + (residuals_m / (_IRLS_C * sigma)) ** 2)


def _reweight_gps(sim, cam, gps, inliers, gps_w, w_gps, solve, all_gcp):
    """Refine ``sim`` by reweighting the GPS inliers; updates ``gps_w`` in place."""
    for _ in range(IRLS_ITERATIONS):
        r = np.linalg.norm(sim.apply(cam[inliers]) - gps[inliers], axis=1)
        gps_w[inliers] = w_gps * cauchy_weights(r)
        sim = solve(inliers, all_gcp)
    return sim


def gls_refit(
    sim: Similarity,
    cam: np.ndarray,
    gps: np.ndarray,
    cov: GpsCovariance,
    *,
    yaw_only: bool = False,
) -> Similarity:
    """``sim`` refitted by generalised least squares under the fixes' error model ``cov``
    (:mod:`~bridge_pipeline.reconstruction.gpsnoise`), reweighted like the GPS fit."""
    fitted, _ = robust_gls_similarity(
        cam,
        gps,
        cov,
        (sim.scale, sim.rotation, sim.translation),
        cauchy_weights,
        iterations=IRLS_ITERATIONS,
        yaw_only=yaw_only,
    )
    return Similarity(*fitted)


@dataclasses.dataclass(frozen=True, eq=False)
class _Control:
    """The control of one :func:`fit_control` call and its least-squares solve.

    ``cam`` (n, 3) SfM frame against ``gps`` (n, 3) local frame, metres; ``gcp_s`` (m, 3)
    SfM frame against ``gcp_t`` (m, 3) local frame, metres. ``gps_w`` (n,) holds the
    per-fix GPS weights (1 / m^2), lowered in place by the reweighting; ``w_gcp`` is the
    weight of every GCP (1 / m^2).
    """

    cam: np.ndarray
    gps: np.ndarray
    gcp_s: np.ndarray
    gcp_t: np.ndarray
    gps_w: np.ndarray
    w_gcp: float

    def solve(self, use_gps: np.ndarray, use_gcp: np.ndarray) -> Similarity:
        """Weighted similarity ``local_from_sfm`` from the selected fixes and GCPs."""
        src = np.vstack([self.cam[use_gps], self.gcp_s[use_gcp]])
        tgt = np.vstack([self.gps[use_gps], self.gcp_t[use_gcp]])
        w = np.concatenate([self.gps_w[use_gps], np.full(use_gcp.sum(), self.w_gcp)])
        return weighted_similarity(src, tgt, w)


def _failed_fit(inliers: np.ndarray, n: int, m: int, msg: str) -> ControlFit:
    """A :class:`ControlFit` without similarity (NaN residuals), saying why."""
    return ControlFit(
        local_from_sfm=None,
        method="none",
        gps_inliers=inliers,
        gps_residuals_local=np.full((n, 3), np.nan),
        gcp_residuals_local=np.full((m, 3), np.nan),
        gcp_loo_error_m=np.full(m, np.nan),
        spread_m=(0.0, 0.0, 0.0),
        message=msg,
    )


def _initial_gps_inliers(
    cam: np.ndarray,
    gps: np.ndarray,
    initial: Similarity | None,
    ransac_max_error_m: float,
    seed: int,
    notes: list[str],
) -> np.ndarray:
    """GPS fixes (n,) within ``ransac_max_error_m`` (metres) of the robust first estimate.

    All False (with a note appended to ``notes``) when fewer than 3 agree or fewer than
    3 fixes are given.
    """
    n = len(cam)
    inliers = np.zeros(n, dtype=bool)
    if n >= 3:
        if initial is None:
            opts = pycolmap.RANSACOptions()
            opts.max_error = float(ransac_max_error_m)
            opts.random_seed = int(seed)
            est = pycolmap.estimate_sim3d_robust(cam, gps, opts)
            initial = Similarity.from_pycolmap(est["tgt_from_src"]) if est else None
        if initial is not None:
            err = np.linalg.norm(initial.apply(cam) - gps, axis=1)
            inliers = err <= ransac_max_error_m
        if inliers.sum() < 3:
            notes.append(
                f"the GPS positions of the {n} registered images with GPS do not fit the model "
                f"within {ransac_max_error_m:g} m (fewer than 3 agree)"
            )
            inliers[:] = False
    elif n > 0:
        notes.append(f"only {n} registered image(s) have GPS (3 needed for GPS alone)")
    return inliers


@dataclasses.dataclass(frozen=True, eq=False)
class _Refined:
    """The refined fit: ``sim`` is None (and ``error`` says why) when it failed."""

    sim: Similarity | None
    inliers: np.ndarray
    gps_covariance: GpsCovariance | None
    error: str = ""


def _refine_fit(
    ctrl: _Control,
    inliers: np.ndarray,
    all_gcp: np.ndarray,
    *,
    w_gps: float,
    ransac_max_error_m: float,
    gps_covariance: GpsCovariance | None,
) -> _Refined:
    """Weighted least squares, GPS inliers re-selected once, reweighted, maybe GLS."""
    n, m = len(ctrl.cam), len(ctrl.gcp_s)
    cam, gps = ctrl.cam, ctrl.gps
    try:
        sim = ctrl.solve(inliers, all_gcp)
        if n >= 3 and inliers.any():  # re-select GPS inliers with the refined fit, once
            err = np.linalg.norm(sim.apply(cam) - gps, axis=1)
            new_inliers = err <= ransac_max_error_m
            if new_inliers.sum() >= 3 and not np.array_equal(new_inliers, inliers):
                inliers = new_inliers
                sim = ctrl.solve(inliers, all_gcp)
        if inliers.sum() >= _IRLS_MIN_FIXES:
            sim = _reweight_gps(sim, cam, gps, inliers, ctrl.gps_w, w_gps, ctrl.solve, all_gcp)
        if inliers.sum() < _IRLS_MIN_FIXES or m:  # GCPs decide, or too few fixes
            gps_covariance = None
        if gps_covariance is not None:
            sim = gls_refit(sim, cam[inliers], gps[inliers], gps_covariance.subset(inliers))
    except ValueError as exc:
        return _Refined(
            None, inliers, None, f"the control points cannot determine a similarity: {exc}"
        )
    return _Refined(sim, inliers, gps_covariance)


def _gcp_loo_errors(ctrl: _Control, inliers: np.ndarray, all_gcp: np.ndarray) -> np.ndarray:
    """3-D error (metres) of each GCP under the fit made without it (NaN where undefined)."""
    m = len(ctrl.gcp_s)
    loo = np.full(m, np.nan)
    for j in range(m):
        keep = all_gcp.copy()
        keep[j] = False
        if inliers.sum() + keep.sum() >= 3 and (inliers.any() or keep.sum() >= 3):
            with contextlib.suppress(ValueError):
                loo[j] = float(
                    np.linalg.norm(ctrl.solve(inliers, keep).apply(ctrl.gcp_s[j]) - ctrl.gcp_t[j])
                )
    return loo


def _judging_control(
    ctrl: _Control, sim: Similarity, inliers: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Control positions that decide the fit (local frame, m) and their residuals (m).

    The GCPs alone with three or more of them, else the GPS inliers and the GCPs.
    """
    cam, gps, gcp_s, gcp_t = ctrl.cam, ctrl.gps, ctrl.gcp_s, ctrl.gcp_t
    if len(gcp_s) >= 3:
        return gcp_t, sim.apply(gcp_s) - gcp_t
    ctrl_xyz = np.vstack([gps[inliers], gcp_t])
    res = np.vstack([sim.apply(cam[inliers]) - gps[inliers], sim.apply(gcp_s) - gcp_t])
    return ctrl_xyz, res


def fit_control(
    cam_xyz_sfm: np.ndarray,
    gps_xyz_local: np.ndarray,
    gcp_xyz_sfm: np.ndarray,
    gcp_xyz_local: np.ndarray,
    *,
    gps_sigma_m: float = 3.0,
    gcp_sigma_m: float = 0.02,
    ransac_max_error_m: float = 10.0,
    initial: Similarity | None = None,
    seed: int = 0,
    gps_covariance: GpsCovariance | None = None,
) -> ControlFit:
    """Estimate ``local_from_sfm`` from GPS camera positions and/or GCPs.

    Parameters
    ----------
    cam_xyz_sfm : ndarray, shape (n, 3)
        Projection centres of the registered images that have GPS, SfM frame.
    gps_xyz_local : ndarray, shape (n, 3)
        Their GPS positions in the local CRS frame, metres.
    gcp_xyz_sfm : ndarray, shape (m, 3)
        Ground control points triangulated in the SfM frame.
    gcp_xyz_local : ndarray, shape (m, 3)
        Their surveyed positions in the local CRS frame, metres.
    gps_sigma_m, gcp_sigma_m : float
        Standard deviations that weight the two kinds of control (``1 / sigma^2``).
    ransac_max_error_m : float
        GPS positions farther than this from the transformed camera centre are outliers.
    initial : Similarity, optional
        A robust first estimate (e.g. from ``pycolmap.align_reconstruction_to_locations``);
        computed here with ``pycolmap.estimate_sim3d_robust`` when omitted.
    seed : int
        RANSAC seed.
    gps_covariance : GpsCovariance, optional
        The error model of the GPS fixes (in their order). Given, a fit from GPS alone
        with at least ``_IRLS_MIN_FIXES`` inliers is refined by generalised least squares
        under it; fits with GCPs stay weighted least squares.
    """
    cam = np.asarray(cam_xyz_sfm, dtype=float).reshape(-1, 3)
    gps = np.asarray(gps_xyz_local, dtype=float).reshape(-1, 3)
    gcp_s = np.asarray(gcp_xyz_sfm, dtype=float).reshape(-1, 3)
    gcp_t = np.asarray(gcp_xyz_local, dtype=float).reshape(-1, 3)
    n, m = len(cam), len(gcp_s)
    if len(gps) != n or len(gcp_t) != m:
        raise ValueError("control arrays do not correspond (lengths differ)")

    w_gps, w_gcp = 1.0 / gps_sigma_m**2, 1.0 / gcp_sigma_m**2
    notes: list[str] = []
    inliers = _initial_gps_inliers(cam, gps, initial, ransac_max_error_m, seed, notes)

    # per-fix GPS weights, lowered by reweighting for fixes that disagree with the rest
    ctrl = _Control(cam, gps, gcp_s, gcp_t, np.full(n, w_gps), w_gcp)
    all_gcp = np.ones(m, dtype=bool)
    n_ctrl = int(inliers.sum()) + m
    if n_ctrl < 3 or (inliers.sum() == 0 and m < 3):
        if m:
            notes.append(f"{m} GCP(s) triangulated, 3 needed without GPS")
        return _failed_fit(inliers, n, m, "; ".join(notes) or "no control")
    refined = _refine_fit(
        ctrl,
        inliers,
        all_gcp,
        w_gps=w_gps,
        ransac_max_error_m=ransac_max_error_m,
        gps_covariance=gps_covariance,
    )
    inliers, sim = refined.inliers, refined.sim
    if sim is None:
        return _failed_fit(inliers, n, m, refined.error)

    method = "gps+gcps" if inliers.any() and m else "gps" if inliers.any() else "gcps"
    loo = _gcp_loo_errors(ctrl, inliers, all_gcp)
    ctrl_xyz, res = _judging_control(ctrl, sim, inliers)
    spread = principal_spread(ctrl_xyz)
    if refined.gps_covariance is not None and len(gcp_s) < 3 and inliers.sum() >= 3:
        # GPS errors shared along the flight: the independent estimate would be too small
        tilt = gls_tilt_uncertainty_deg(
            gps[inliers],
            refined.gps_covariance.subset(inliers),
            sim.apply(cam[inliers]) - gps[inliers],
        )
    else:
        tilt = _tilt_uncertainty_deg(res, spread)
    return ControlFit(
        local_from_sfm=sim,
        method=method,
        gps_inliers=inliers,
        gps_residuals_local=sim.apply(cam) - gps if n else np.full((n, 3), np.nan),
        gcp_residuals_local=sim.apply(gcp_s) - gcp_t if m else np.full((m, 3), np.nan),
        gcp_loo_error_m=loo,
        spread_m=spread,
        tilt_uncertainty_deg=tilt,
        message="; ".join(notes),
        gps_covariance=refined.gps_covariance,
    )


def _tilt_uncertainty_deg(residuals: np.ndarray, spread: tuple[float, float, float]) -> float:
    """How well the control fixes the rotation about its long axis (1 sigma, degrees).

    The control's noise, estimated from the fit's own residuals (with the 7 degrees of
    freedom of a similarity taken out), over the control's extent across that axis: GPS
    positions along one straight line leave the model free to roll about it.
    """
    n = len(residuals)
    if n < 3:
        return 90.0
    dof = max(3 * n - 7, 1)
    sigma = float(np.sqrt(np.sum(residuals**2) / dof))
    across = spread[1] * np.sqrt(n)
    return 90.0 if across <= 0 else float(np.degrees(np.arctan2(sigma, across)))


@dataclasses.dataclass(frozen=True)
class Georeference:
    """Where the model sits on Earth: the contents of ``georeference.json``.

    ``xyz_crs = xyz_local + origin_crs_m``; the stored model is in ``xyz_local``;
    ``xyz_local = local_from_sfm.apply(xyz_sfm)`` records how the mapper's frame was moved.

    Attributes
    ----------
    georeferenced : bool
        False when the model could not be placed or scaled (then its units are arbitrary
        and every CRS field is ``None``); ``message`` says why.
    message : str
    epsg, crs_name, crs_wkt, crs_source
        The projected CRS (see :class:`~bridge_pipeline.reconstruction.crs.ProjectedCRS`).
    origin_crs_m : tuple of 3 float or None
        Local origin in CRS coordinates (easting, northing, height), metres.
    local_from_sfm : Similarity or None
    scale : float or None
        Metres per SfM unit.
    grid_scale_factor : float or None
        Projection scale factor at the origin (map metres per ellipsoid metre, e.g.
        0.9996 on a UTM central meridian): the model is metric in *map* metres.
    method : str
        ``"gps"``, ``"gcps"``, ``"gps+gcps"`` or ``"none"``.
    gps : dict or None
        GPS residual statistics (inliers) and per-image residuals.
    gcps : dict or None
        GCP residual statistics and per-GCP residuals and check-point errors.
    control_spread_m : tuple of 3 float or None
        Principal standard deviations of the control positions (m).
    tilt_uncertainty_deg : float or None
        How well the model's vertical is known (1 sigma, degrees): the control's roll
        uncertainty about its long axis, or after levelling the combination's.
    levelling : dict or None
        What levelling with the gimbal angles did
        (:class:`~bridge_pipeline.reconstruction.levelling.LevellingResult`).
    """

    georeferenced: bool
    message: str = ""
    epsg: int | None = None
    crs_name: str | None = None
    crs_wkt: str | None = None
    crs_source: str | None = None
    origin_crs_m: tuple[float, float, float] | None = None
    local_from_sfm: Similarity | None = None
    scale: float | None = None
    grid_scale_factor: float | None = None
    method: str = "none"
    gps: dict[str, Any] | None = None
    gcps: dict[str, Any] | None = None
    control_spread_m: tuple[float, float, float] | None = None
    tilt_uncertainty_deg: float | None = None
    levelling: dict[str, Any] | None = None
    vertical_reference: str = "heights as recorded by GPS (EXIF) and gcps.csv, not transformed"
    format_version: int = GEOREFERENCE_FORMAT_VERSION

    @property
    def projected_crs(self) -> ProjectedCRS | None:
        if self.epsg is None:
            return None
        return ProjectedCRS(
            self.epsg, self.crs_name or "", self.crs_wkt or "", self.crs_source or ""
        )

    def _require(self) -> tuple[ProjectedCRS, np.ndarray]:
        crs = self.projected_crs
        if not self.georeferenced or crs is None or self.origin_crs_m is None:
            raise ValueError(f"the model is not georeferenced: {self.message}")
        return crs, np.asarray(self.origin_crs_m, dtype=float)

    def to_crs(self, xyz_local: np.ndarray) -> np.ndarray:
        """Model coordinates (n, 3) to CRS coordinates (n, 3), metres (float64)."""
        _, origin = self._require()
        return np.asarray(xyz_local, dtype=float) + origin

    def from_crs(self, xyz_crs: np.ndarray) -> np.ndarray:
        _, origin = self._require()
        return np.asarray(xyz_crs, dtype=float) - origin

    def to_lonlat(self, xyz_local: np.ndarray) -> np.ndarray:
        """Model coordinates (n, 3) to WGS 84 longitude, latitude (deg) and height (m)."""
        crs, _ = self._require()
        return lonlat_from_crs(self.to_crs(xyz_local), crs)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["local_from_sfm"] = self.local_from_sfm.to_dict() if self.local_from_sfm else None
        d["origin_crs_m"] = list(self.origin_crs_m) if self.origin_crs_m else None
        d["control_spread_m"] = list(self.control_spread_m) if self.control_spread_m else None
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Georeference:
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        if kw.get("local_from_sfm"):
            kw["local_from_sfm"] = Similarity.from_dict(kw["local_from_sfm"])
        for key in ("origin_crs_m", "control_spread_m"):
            if kw.get(key) is not None:
                kw[key] = tuple(float(v) for v in kw[key])
        return cls(**kw)


def georeference_reconstruction(
    rec: pycolmap.Reconstruction,
    gps_xyz_local: Mapping[str, Sequence[float]],
    gcp_xyz_sfm: np.ndarray,
    gcp_xyz_local: np.ndarray,
    *,
    gps_sigma_m: float = 3.0,
    gcp_sigma_m: float = 0.02,
    ransac_max_error_m: float = 10.0,
    seed: int = 0,
    gps_order: Mapping[str, int] | None = None,
    gps_noise: GpsNoiseConfig | None = None,
) -> tuple[ControlFit, list[str]]:
    """Fit ``local_from_sfm`` for a reconstruction (it is *not* applied here).

    Parameters
    ----------
    rec : pycolmap.Reconstruction
        Model in its SfM frame.
    gps_xyz_local : mapping of image name to (3,) metres
        GPS positions in the local CRS frame (images without GPS are simply absent).
    gcp_xyz_sfm, gcp_xyz_local : ndarray, shape (m, 3)
        Triangulated GCPs (SfM frame) and their surveyed positions (local frame).
    gps_order : mapping of image name to int, optional
        Each image's position in capture order (every image in ``gps_xyz_local``).
    gps_noise : GpsNoiseConfig, optional
        With ``gps_order`` and ``gps_noise.correlated``, the fixes' errors are modelled
        as correlated along the flight (see :func:`fit_control`).

    Returns
    -------
    fit : ControlFit
    names : list of str
        The image names, in the order of ``fit.gps_inliers`` / ``fit.gps_residuals_local``.
    """
    names: list[str] = []
    cams: list[np.ndarray] = []
    for image_id in sorted(rec.reg_image_ids()):
        image = rec.image(image_id)
        if image.name in gps_xyz_local:
            names.append(image.name)
            cams.append(np.asarray(image.projection_center(), dtype=float))
    cam = np.array(cams).reshape(-1, 3)
    gps = np.array([gps_xyz_local[n] for n in names], dtype=float).reshape(-1, 3)
    cov = None
    if gps_order is not None and gps_noise is not None and gps_noise.correlated and names:
        cov = GpsCovariance.for_flight(np.array([gps_order[n] for n in names]) + 1, gps_noise)
    initial = None
    if len(names) >= 3:
        opts = pycolmap.RANSACOptions()
        opts.max_error = float(ransac_max_error_m)
        opts.random_seed = int(seed)
        sim = pycolmap.align_reconstruction_to_locations(rec, names, gps, 3, opts)
        initial = Similarity.from_pycolmap(sim) if sim is not None else None
    fit = fit_control(
        cam,
        gps,
        gcp_xyz_sfm,
        gcp_xyz_local,
        gps_sigma_m=gps_sigma_m,
        gcp_sigma_m=gcp_sigma_m,
        ransac_max_error_m=ransac_max_error_m,
        initial=initial,
        seed=seed,
        gps_covariance=cov,
    )
    return fit, names
