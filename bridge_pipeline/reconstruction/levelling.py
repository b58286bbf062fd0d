"""Levelling a GPS-georeferenced model with the gimbal's attitude.

GPS fixes the model's scale and heading well enough, but not its tilt: consumer GPS is
noisy by metres while a bridge flight spans a few tens of metres across, so the model may
lean by a degree or more (``ControlFit.tilt_uncertainty_deg``). Over a 22 m span, 1 deg
moves the far end by 0.4 m, more than a deck is deep, so "horizontal" and "vertical" in
the model stop meaning anything (the element rules look for a level deck soffit and
upright columns).

A drone's gimbal is stabilised against gravity and records its pitch and roll in every
photo (DJI: XMP ``drone-dji:GimbalPitchDegree`` / ``GimbalRollDegree``). Each photo thus
gives the world's up direction in its camera frame; rotated into the model with the
camera's reconstructed orientation, it says where up is in the model. The robust mean of
these directions over the flight is the model's true vertical, to a fraction of a degree.

:func:`level_fit` turns a GPS :class:`~bridge_pipeline.reconstruction.georef.ControlFit`
into a levelled one: the vertical is the inverse-variance combination of the GPS fit's
and the gimbal's, and scale, heading and position are then fitted to the GPS again with
the tilt held (4 degrees of freedom; generalised least squares when the GPS fit was).
Fits that rest on ground control points are left
alone: surveyed points fix the tilt far better than any gimbal.

Conventions (DJI's and aviation's): pitch is the optical axis' elevation above the
horizon (negative looking down, -90 nadir), roll a rotation about the optical axis,
positive with the image's right side down. The camera frame is COLMAP's (x right, y down,
z forward).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from bridge_pipeline.reconstruction.config import LevellingConfig
from bridge_pipeline.reconstruction.georef import (
    IRLS_ITERATIONS,
    ControlFit,
    Similarity,
    cauchy_weights,
    gls_refit,
)
from bridge_pipeline.reconstruction.gpsnoise import rotation_about_z

__all__ = ["LevellingResult", "level_fit", "up_in_camera"]


@dataclasses.dataclass(frozen=True)
class LevellingResult:
    """What the levelling did, for ``georeference.json``.

    Attributes
    ----------
    applied : bool
    reason : str
        Why not applied, or empty.
    n_images : int
        Photos with gimbal angles among the georeferenced ones.
    n_used : int
        Of those, the ones that agree with the flight's vertical (outliers dropped).
    gimbal_tilt_deg : float or None
        Angle between the GPS fit's vertical and the gimbal's.
    correction_deg : float or None
        Angle the model was turned by (the combination's share of ``gimbal_tilt_deg``).
    gimbal_uncertainty_deg : float or None
        1 sigma of the gimbal's vertical: the photos' spread over the square root of
        their number, with ``bias_deg`` added in quadrature.
    gps_tilt_uncertainty_deg : float
        The GPS fit's ``tilt_uncertainty_deg`` before levelling.
    tilt_uncertainty_deg : float
        1 sigma of the vertical after levelling (the combination's).
    residual_median_deg, residual_max_deg : float or None
        Per-photo disagreement with the levelled vertical (used photos).
    """

    applied: bool
    reason: str
    n_images: int
    n_used: int = 0
    gimbal_tilt_deg: float | None = None
    correction_deg: float | None = None
    gimbal_uncertainty_deg: float | None = None
    gps_tilt_uncertainty_deg: float = 90.0
    tilt_uncertainty_deg: float = 90.0
    residual_median_deg: float | None = None
    residual_max_deg: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            k: (round(v, 5) if isinstance(v, float) else v)
            for k, v in dataclasses.asdict(self).items()
        }


def up_in_camera(pitch_deg: np.ndarray, roll_deg: np.ndarray) -> np.ndarray:
    """The world's up direction in the camera frame (x right, y down, z forward), (n, 3)."""
    p = np.radians(np.asarray(pitch_deg, dtype=float))
    r = np.radians(np.asarray(roll_deg, dtype=float))
    return np.stack([-np.sin(r) * np.cos(p), -np.cos(r) * np.cos(p), np.sin(p)], axis=-1)


def _up_in_frame(cam_from_sfm: np.ndarray, frame_from_sfm: np.ndarray, up_cam: np.ndarray):
    """Camera-frame up directions (n, 3) in a frame: ``(R_cam R_frame^T)^T up``."""
    return np.einsum("nji,nj->ni", cam_from_sfm @ frame_from_sfm.T, up_cam)


def _angles_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(u @ v, -1.0, 1.0)))


def _robust_up(u: np.ndarray, max_residual_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean direction of unit vectors ``u`` (n, 3) with outliers dropped; (up, used)."""
    used = np.ones(len(u), dtype=bool)
    for _ in range(4):
        up = u[used].mean(axis=0)
        up /= np.linalg.norm(up)
        a = _angles_deg(u, up)
        spread = 1.4826 * float(np.median(a[used]))
        new = a <= min(max(3.0 * spread, 1.0), max_residual_deg)
        if new.sum() < 3 or np.array_equal(new, used):
            break
        used = new
    return up, used


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    v = np.cross(a, b)
    s, c = float(np.linalg.norm(v)), float(a @ b)
    if s < 1e-15:
        return np.eye(3)
    k = v / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    ang = math.atan2(s, c)
    return np.eye(3) + math.sin(ang) * kx + (1 - math.cos(ang)) * kx @ kx


def _fit_scale_heading(p: np.ndarray, g: np.ndarray, w: np.ndarray) -> Similarity:
    """Weighted ``g ~ s Rz(theta) p + t``: a similarity that keeps the vertical."""
    w = w / w.sum()
    pc, gc = p - w @ p, g - w @ g
    sxx = float(w @ (pc[:, 0] * gc[:, 0] + pc[:, 1] * gc[:, 1]))
    sxy = float(w @ (pc[:, 0] * gc[:, 1] - pc[:, 1] * gc[:, 0]))
    rz = rotation_about_z(math.atan2(sxy, sxx))
    q = pc @ rz.T
    scale = float(w @ np.sum(q * gc, axis=1)) / float(w @ np.sum(pc * pc, axis=1))
    return Similarity(scale, rz, (w @ g) - scale * rz @ (w @ p))


def level_fit(
    fit: ControlFit,
    cam_xyz_sfm: np.ndarray,
    gps_xyz_local: np.ndarray,
    cam_from_sfm: np.ndarray,
    pitch_deg: np.ndarray,
    roll_deg: np.ndarray,
    params: LevellingConfig | None = None,
) -> tuple[ControlFit, LevellingResult]:
    """Level a GPS fit with the gimbal's pitch and roll (see the module docstring).

    Parameters
    ----------
    fit : ControlFit
        The fit of :func:`~bridge_pipeline.reconstruction.georef.fit_control`; returned
        unchanged unless its method is ``"gps"``.
    cam_xyz_sfm, gps_xyz_local : ndarray, shape (n, 3)
        The images of ``fit``, in its order: projection centres (SfM frame) and GPS
        positions (local frame).
    cam_from_sfm : ndarray, shape (n, 3, 3)
        Their rotations, SfM frame to camera.
    pitch_deg, roll_deg : ndarray, shape (n,)
        Their gimbal angles (NaN where the photo has none).
    params : LevellingConfig, optional

    Returns
    -------
    fit : ControlFit
        Levelled (new similarity, residuals and ``tilt_uncertainty_deg``), or ``fit``.
    result : LevellingResult
    """
    params = params or LevellingConfig()
    pitch = np.asarray(pitch_deg, dtype=float).reshape(-1)
    roll = np.asarray(roll_deg, dtype=float).reshape(-1)
    has = np.isfinite(pitch) & np.isfinite(roll)
    n_has = int(has.sum())
    gps_sigma = float(fit.tilt_uncertainty_deg)

    def skipped(reason: str, **kw: Any) -> tuple[ControlFit, LevellingResult]:
        return fit, LevellingResult(
            applied=False,
            reason=reason,
            n_images=n_has,
            gps_tilt_uncertainty_deg=gps_sigma,
            tilt_uncertainty_deg=gps_sigma,
            **kw,
        )

    sim = fit.local_from_sfm
    if sim is None:
        return skipped("the model is not georeferenced")
    if fit.method != "gps":
        return skipped(f"georeferenced with ground control ({fit.method}): its tilt is kept")
    if n_has < params.min_images:
        return skipped(f"{n_has} photo(s) record gimbal pitch and roll, {params.min_images} needed")
    # the gimbal's up, rotated into the GPS fit's local frame by each camera's orientation
    cam_rot = np.asarray(cam_from_sfm, dtype=float)[has]
    up_cam = up_in_camera(pitch[has], roll[has])
    u = _up_in_frame(cam_rot, sim.rotation, up_cam)
    up, used = _robust_up(u, params.max_residual_deg)
    a = _angles_deg(u[used], up)
    median_a = float(np.median(a))
    if median_a > params.max_residual_deg or used.sum() < params.min_images:
        return skipped(
            f"the gimbal angles disagree with the model's camera orientations (median "
            f"{median_a:.1f} deg, {int(used.sum())} of {n_has} photos within "
            f"{params.max_residual_deg:g} deg): they are probably not the camera's attitude",
            residual_median_deg=median_a,
        )
    n_used = int(used.sum())
    # spread per axis of the per-photo directions, over sqrt(n); the bias does not average
    per_photo = max(float(np.sqrt(np.mean(a**2) / 2.0)), params.sigma_deg)
    gimbal_sigma = math.hypot(per_photo / math.sqrt(n_used), params.bias_deg)
    z = np.array([0.0, 0.0, 1.0])
    tilt = float(_angles_deg(up[None, :], z)[0])
    g2, b2 = max(gps_sigma, 1e-9) ** 2, max(gimbal_sigma, 1e-9) ** 2  # (exact control)
    share = g2 / (g2 + b2)
    combined = math.sqrt(g2 * b2 / (g2 + b2))
    # turn the model so that its vertical moves ``share`` of the way to the gimbal's
    level = _rotation_between(up, _slerp(up, z, share))
    rot = level @ sim.rotation  # SfM frame to the levelled frame (heading still GPS's)

    # scale, heading and position again from the GPS, with the tilt held
    cam = np.asarray(cam_xyz_sfm, dtype=float)
    gps = np.asarray(gps_xyz_local, dtype=float)
    inl = fit.gps_inliers
    p = cam[inl] @ rot.T
    w = np.ones(int(inl.sum()))
    if len(p) < 2:
        return skipped("fewer than 2 GPS inliers to refit the heading")
    for _ in range(IRLS_ITERATIONS):  # the GPS fit's reweighting
        yaw_fit = _fit_scale_heading(p, gps[inl], w)
        w = cauchy_weights(np.linalg.norm(yaw_fit.apply(p) - gps[inl], axis=1))
    levelled = Similarity(yaw_fit.scale, yaw_fit.rotation @ rot, yaw_fit.translation)
    if fit.gps_covariance is not None:  # the GPS fit's error model, the tilt still held
        levelled = gls_refit(
            levelled, cam[inl], gps[inl], fit.gps_covariance.subset(inl), yaw_only=True
        )
    res_all = levelled.apply(cam) - gps
    a_after = _angles_deg(_up_in_frame(cam_rot, levelled.rotation, up_cam)[used], z)
    new_fit = dataclasses.replace(
        fit,
        local_from_sfm=levelled,
        gps_residuals_local=res_all,
        tilt_uncertainty_deg=combined,
    )
    return new_fit, LevellingResult(
        applied=True,
        reason="",
        n_images=n_has,
        n_used=n_used,
        gimbal_tilt_deg=tilt,
        correction_deg=tilt * share,
        gimbal_uncertainty_deg=gimbal_sigma,
        gps_tilt_uncertainty_deg=gps_sigma,
        tilt_uncertainty_deg=combined,
        residual_median_deg=float(np.median(a_after)),
        residual_max_deg=float(np.max(a_after)),
    )


def _slerp(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """The unit vector ``t`` of the way from unit vector ``a`` to ``b`` along the arc."""
    omega = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
    if omega < 1e-12:
        return a
    return (math.sin((1 - t) * omega) * a + math.sin(t * omega) * b) / math.sin(omega)
