"""Fitting a similarity to GPS fixes whose errors are correlated along the flight.

A consumer GPS receiver's error is not independent from fix to fix. Besides a bias that
stays for the whole flight (a translation, which the fit absorbs), it wanders: the
satellite geometry, the atmosphere and the receiver's filter change slowly, so
consecutive fixes share most of their error. Weighted least squares treats every fix as
independent; it then reads the wander as shape and absorbs part of it into the scale and
rotation. A flight of a bridge is a few tens of metres across, so a few decimetres of
wander are a percent of scale.

Here the error of fix ``k`` (in capture order) on each axis is modelled as

    e_k = bias + d_k + w_k,    d_k = d_(k-1) + N(0, drift^2),    w_k ~ N(0, white^2 / f_k)

(a random walk over the sequence of fixes plus independent noise; ``f_k`` in (0, 1] is a
robust weight that lowers the trust in fixes with multipath). Its covariance is
``drift^2 min(k, l) + white^2 / f_k [k = l]`` plus the bias's constant, which the free
translation absorbs. The similarity is the generalised least-squares one: residuals are
whitened with the Cholesky factor of that covariance, per axis (horizontal and vertical
noise differ), and minimised over scale, rotation and translation with
:func:`scipy.optimize.least_squares`, from the weighted-least-squares solution.

Robust weights come from the *white* part of each residual (its best linear estimate
``white^2 / f_k (Sigma^-1 r)_k``): the wander is expected and must not make a fix look
like an outlier.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from bridge_pipeline.reconstruction.config import GpsNoiseConfig

Fitted = tuple[float, np.ndarray, np.ndarray]  # scale, rotation (3, 3), translation (3,)

__all__ = [
    "GpsCovariance",
    "gls_similarity",
    "gls_tilt_uncertainty_deg",
    "robust_gls_similarity",
    "rotation_about_z",
]


@dataclasses.dataclass(frozen=True)
class GpsCovariance:
    """The error covariance of a sequence of GPS fixes, per axis (east, north, up).

    Attributes
    ----------
    rank : ndarray of int, shape (n,)
        Each fix's position in capture order, 1-based.
    drift_m : ndarray, shape (3,)
        Standard deviation of the random walk's step from one fix to the next, per axis.
    white_m : ndarray, shape (3,)
        Standard deviation of the independent part, per axis.
    """

    rank: np.ndarray
    drift_m: np.ndarray
    white_m: np.ndarray

    @classmethod
    def for_flight(cls, rank: np.ndarray, noise: GpsNoiseConfig) -> GpsCovariance:
        """The covariance of fixes at capture positions ``rank`` (1-based) under ``noise``."""
        return cls(
            np.asarray(rank, dtype=int),
            np.array([noise.drift_h_m, noise.drift_h_m, noise.drift_v_m], dtype=float),
            np.array([noise.white_h_m, noise.white_h_m, noise.white_v_m], dtype=float),
        )

    def subset(self, keep: np.ndarray) -> GpsCovariance:
        return GpsCovariance(self.rank[keep], self.drift_m, self.white_m)

    def cholesky(self, white_factor: np.ndarray | None = None) -> list[np.ndarray]:
        """Lower Cholesky factor of the (n, n) covariance of each axis; ``white_factor``
        divides the white variance."""
        k = self.rank.astype(float)
        walk = np.minimum.outer(k, k)
        f = np.ones(len(k)) if white_factor is None else np.asarray(white_factor, dtype=float)
        white = np.maximum(f, 1e-6)
        return [
            np.linalg.cholesky(self.drift_m[a] ** 2 * walk + np.diag(self.white_m[a] ** 2 / white))
            for a in range(3)
        ]

    def white_part(
        self, residuals: np.ndarray, white_factor: np.ndarray, chol: list[np.ndarray]
    ) -> np.ndarray:
        """Best linear estimate of the independent part of each residual (n, 3), metres;
        ``chol``: :meth:`cholesky` of the same ``white_factor``."""
        out = np.empty_like(residuals)
        f = np.maximum(np.asarray(white_factor, dtype=float), 1e-6)
        for a in range(3):
            out[:, a] = self.white_m[a] ** 2 / f * cho_solve((chol[a], True), residuals[:, a])
        return out


def rotation_about_z(angle: float) -> np.ndarray:
    """The rotation by ``angle`` (radians) about the vertical axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def gls_similarity(
    src: np.ndarray,
    tgt: np.ndarray,
    cov: GpsCovariance,
    initial: Fitted,
    *,
    white_factor: np.ndarray | None = None,
    yaw_only: bool = False,
) -> Fitted:
    """Generalised least-squares similarity ``tgt ~ s R src + t`` under ``cov``.

    Parameters
    ----------
    src, tgt : ndarray, shape (n, 3)
        Camera centres (any frame) and their GPS fixes (local metric frame), in the order
        of ``cov.rank``.
    cov : GpsCovariance
    initial : (scale, rotation, translation)
        Starting point (e.g. the weighted least-squares fit); with ``yaw_only`` its
        rotation's tilt is held and only the heading about the vertical is refitted.
    white_factor : ndarray, shape (n,), optional
        Robust weights in (0, 1]; the white variance of fix ``k`` is divided by it.

    Returns
    -------
    scale, rotation (3, 3), translation (3,)
    """
    return _gls(src, tgt, cov.cholesky(white_factor), initial, yaw_only)


def _gls(
    src: np.ndarray, tgt: np.ndarray, chol: list[np.ndarray], initial: Fitted, yaw_only: bool
) -> Fitted:
    """:func:`gls_similarity` with the covariance's Cholesky factors given."""
    src = np.asarray(src, dtype=float)
    tgt = np.asarray(tgt, dtype=float)
    s0, r0, t0 = initial
    centre = src.mean(axis=0)  # rotate about the centroid: better conditioned

    def unpack(p: np.ndarray) -> Fitted:
        if yaw_only:
            rot = rotation_about_z(p[1]) @ r0
            t = p[2:5]
        else:
            rot = Rotation.from_rotvec(p[1:4]).as_matrix() @ r0
            t = p[4:7]
        return float(np.exp(p[0])), rot, t

    t_init = s0 * r0 @ centre + t0

    def residuals(p: np.ndarray) -> np.ndarray:
        s, rot, t = unpack(p)
        r = s * (src - centre) @ rot.T + t - tgt
        return np.concatenate([solve_triangular(chol[a], r[:, a], lower=True) for a in range(3)])

    n_rot = 1 if yaw_only else 3
    p0 = np.concatenate([[np.log(s0)], np.zeros(n_rot), t_init])
    sol = least_squares(residuals, p0, method="lm", xtol=1e-12, ftol=1e-12)
    s, rot, t = unpack(sol.x)
    return s, rot, t - s * rot @ centre


def robust_gls_similarity(
    src: np.ndarray,
    tgt: np.ndarray,
    cov: GpsCovariance,
    initial: Fitted,
    weights: Callable[[np.ndarray], np.ndarray],
    *,
    iterations: int = 8,
    yaw_only: bool = False,
) -> tuple[Fitted, np.ndarray]:
    """:func:`gls_similarity` with iteratively reweighted fixes.

    ``weights`` maps the distances (n,) of the residuals' white parts (metres) to robust
    weights in (0, 1] (e.g. Cauchy's). Returns ``((scale, rotation, translation),
    white_factor)``.
    """
    src = np.asarray(src, dtype=float)
    tgt = np.asarray(tgt, dtype=float)
    factor = np.ones(len(src))
    chol = cov.cholesky(factor)
    fitted = _gls(src, tgt, chol, initial, yaw_only)
    for _ in range(iterations):
        s, rot, t = fitted
        r = s * src @ rot.T + t - tgt
        factor = weights(np.linalg.norm(cov.white_part(r, factor, chol), axis=1))
        chol = cov.cholesky(factor)
        fitted = _gls(src, tgt, chol, fitted, yaw_only)
    return fitted, factor


def gls_tilt_uncertainty_deg(
    positions: np.ndarray, cov: GpsCovariance, residuals: np.ndarray | None = None
) -> float:
    """How well GPS fixes with errors ``cov`` fix the tilt of a similarity fitted to them
    (1 sigma of the worse horizontal rotation axis, degrees).

    The covariance of the similarity's 7 parameters is ``(J^T S^-1 J)^-1``, ``J`` the
    Jacobian of the fixes' positions (``positions``, local metres, in ``cov.rank`` order)
    with respect to rotation, translation and scale about their centroid, ``S`` each axis'
    error covariance (random walk plus white noise). Errors shared along the flight tilt a
    short or straight flight far more than independent noise would: the independent
    estimate (noise over spread times the square root of the number of fixes) was 10 x too
    small on a 25-photo close-range scene. When ``residuals`` (the fit's, metres) are
    larger than ``cov`` expects, the uncertainty grows by their ratio (never shrinks).
    """
    q = np.asarray(positions, dtype=float)
    n = len(q)
    if n < 3:
        return 90.0
    q = q - q.mean(axis=0)
    # d position / d (omega_x, omega_y, omega_z, t_x, t_y, t_z, s), per axis
    jac = np.zeros((3, n, 7))
    jac[0, :, 1], jac[0, :, 2] = q[:, 2], -q[:, 1]  # (omega x q)_x = wy qz - wz qy
    jac[1, :, 0], jac[1, :, 2] = -q[:, 2], q[:, 0]  # (omega x q)_y = wz qx - wx qz
    jac[2, :, 0], jac[2, :, 1] = q[:, 1], -q[:, 0]  # (omega x q)_z = wx qy - wy qx
    for a in range(3):
        jac[a, :, 3 + a] = 1.0
        jac[a, :, 6] = q[:, a]
    info = np.zeros((7, 7))
    chi2 = 0.0
    for a, chol in enumerate(cov.cholesky()):
        w = solve_triangular(chol, jac[a], lower=True)
        info += w.T @ w
        if residuals is not None:
            r = solve_triangular(chol, np.asarray(residuals, dtype=float)[:, a], lower=True)
            chi2 += float(r @ r)
    try:
        tilt_cov = np.linalg.inv(info)[:2, :2]
    except np.linalg.LinAlgError:
        return 90.0
    sigma = float(np.sqrt(max(np.linalg.eigvalsh(tilt_cov).max(), 0.0)))
    if residuals is not None and 3 * n > 7:
        sigma *= math.sqrt(max(1.0, chi2 / (3 * n - 7)))
    return float(min(90.0, math.degrees(sigma)))
