"""Co-register an inspection's sparse model to the previous inspection of the same bridge.

Each inspection is georeferenced from its own drone GPS (:mod:`.georef`), and consumer
GPS carries a bias of its own per flight: two inspections of one bridge land 1-3 m
apart, far more than the centimetres that tracking a crack over the years needs. This
module finds the similarity that puts the current model onto the previous one, from the
photos themselves, and replaces the current georeference by one anchored to the
previous inspection. The first inspection of a bridge stays GPS (or GCP) georeferenced;
each later one is anchored to its predecessor, so all share the first one's frame.

Method (:func:`estimate_coregistration`):

1. **Candidate pairs** from the two georeferenced camera models: a previous image whose
   centre lies within ``max(min_radius_m, radius_standoffs x standoff)`` of a current
   image's centre (the radius covers the GPS biases) and whose viewing direction is
   within ``max_view_angle_deg``; the ``max_pairs_per_image`` nearest (in position and
   angle) per current image.
2. **Matching** the SIFT descriptors already in both stages' ``database.db`` (no new
   extraction), restricted to the keypoints that have a 3-D point in their model (the
   database's keypoints are the model's ``points2D``, in the same order): nearest
   neighbour with Lowe's ratio test (OpenCV), then a fundamental matrix by RANSAC
   (MAGSAC) on the pair's undistorted keypoints.
3. **3-D/3-D correspondences**: each verified match links a current 3-D point to a
   previous one, both in the current inspection's local CRS frame (the two local origins
   differ by the difference of their ``origin_crs_m``).
4. **Robust similarity**: LO-RANSAC on 3-point samples (``pycolmap.estimate_sim3d_robust``,
   inlier threshold ``max_error_m``), refined by Umeyama's weighted least squares
   (:func:`~.georef.weighted_similarity`) with Cauchy weights, inliers re-selected once.
5. **Validity** before anything is applied: enough inliers, from several image pairs,
   spread over the flight (not one patch), a small residual, a plausible correction
   (shift, scale change, rotation). A failed test leaves the GPS georeference in place
   and the result says why.

:func:`coregister_to_previous` applies it to a sparse stage folder (the model in
``model/`` moved by the correction, ``georeference.json`` and ``summary.json`` updated,
``cameras_over_gps.png`` redrawn) and records the outcome in ``georeference.json``
(``anchored_to``, ``coregistration``) either way. A model georeferenced with ground
control points keeps its GCP georeference: the co-registration is computed and reported,
not applied.

Frames: ``xyz_local`` is the current inspection's local CRS frame (``xyz_crs -
origin_crs_m``, metres, x east, y north, z up); the correction is a similarity
``anchored_from_gps`` in that frame, ``xyz_local_anchored = s R xyz_local_gps + t``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sqlite3
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pycolmap

from bridge_pipeline.core.atomic import atomic_dir, write_text_atomic
from bridge_pipeline.core.layout import SparseLayout
from bridge_pipeline.reconstruction.config import SPARSE_PRESETS, CoregisterConfig, SparseConfig
from bridge_pipeline.reconstruction.georef import (
    Georeference,
    Similarity,
    principal_spread,
    residual_stats,
    weighted_similarity,
)
from bridge_pipeline.reconstruction.model import SparseModel, load_sparse_model
from bridge_pipeline.reconstruction.plot import plot_positions

__all__ = [
    "Coregistration",
    "ImageFeatures",
    "candidate_pairs",
    "coregister_to_previous",
    "estimate_coregistration",
    "read_image_features",
]

log = logging.getLogger(__name__)

ANCHORED_METHOD = "anchored"
_INVALID_POINT3D_ID = int(pycolmap.INVALID_POINT3D_ID)
_SIFT_TYPE = int(pycolmap.FeatureExtractorType.SIFT.value)
_MIN_TRIANGULATED = 8  # keypoints with 3-D points an image needs to take part
_IRLS_ITERATIONS = 5
_IRLS_C = 2.0


@dataclasses.dataclass(frozen=True)
class ImageFeatures:
    """One registered image's triangulated keypoints, ready to match.

    Attributes
    ----------
    name : str
    centre_local : ndarray, shape (3,)
        Projection centre, metres, in the frame the features were read into.
    viewing_direction : ndarray, shape (3,)
        Unit optical axis in that frame.
    standoff_m : float
        Median distance from the centre to the image's 3-D points.
    uv_ideal_px : ndarray, shape (k, 2)
        Undistorted keypoint positions (normalised coordinates x mean focal length, px).
    descriptors : ndarray, shape (k, d), float32
    point3d_ids : ndarray, shape (k,), int64
        The model's 3-D point of each keypoint.
    """

    name: str
    centre_local: np.ndarray
    viewing_direction: np.ndarray
    standoff_m: float
    uv_ideal_px: np.ndarray
    descriptors: np.ndarray
    point3d_ids: np.ndarray


@dataclasses.dataclass(frozen=True)
class Coregistration:
    """The outcome of co-registering the current model to the previous one.

    Attributes
    ----------
    applied : bool
        True when the current georeference was replaced by the anchored one.
    valid : bool
        True when the estimate passed every validity test (it may still not be applied:
        GCPs win, or ``apply=False``).
    reason : str
        Why it was not applied (empty when applied).
    previous : str or None
        The previous inspection's key (``bridge/date``) or stage folder.
    n_candidate_pairs, n_pairs_matched, n_pairs_used : int
        Image pairs tried; pairs with ``min_pair_matches`` verified matches; pairs that
        contribute ``min_pair_inliers`` inliers of the similarity.
    n_correspondences, n_inliers : int
        Distinct 3-D/3-D correspondences, and those within ``max_error_m`` of the fit.
    residual_rms_m, residual_median_m : float or None
        3-D residuals of the inliers after the fit, metres.
    inlier_spread_m : tuple of 3 float or None
        Standard deviations of the inlier points along their principal axes.
    camera_spread_m : float or None
        Standard deviation of the current camera centres along their long axis.
    images_with_inliers : int
        Current images that observe at least one inlier.
    correction : Similarity or None
        ``anchored_from_gps`` in the current local frame (metres).
    shift_m : tuple of 3 float or None
        Move of the current camera centroid (east, north, up), metres.
    scale, rotation_deg, tilt_deg : float or None
        Scale of the correction, its rotation angle, and the angle by which it tilts the
        vertical.
    failed_checks : tuple of str
        Each validity test that failed, in words.
    gps_before, gps_after : dict or None
        GPS residual statistics (inliers of the GPS fit) before and after anchoring.
    timings_s : dict
    """

    applied: bool
    valid: bool
    reason: str
    previous: str | None
    n_candidate_pairs: int = 0
    n_pairs_matched: int = 0
    n_pairs_used: int = 0
    n_correspondences: int = 0
    n_inliers: int = 0
    residual_rms_m: float | None = None
    residual_median_m: float | None = None
    inlier_spread_m: tuple[float, float, float] | None = None
    camera_spread_m: float | None = None
    images_with_inliers: int = 0
    correction: Similarity | None = None
    shift_m: tuple[float, float, float] | None = None
    scale: float | None = None
    rotation_deg: float | None = None
    tilt_deg: float | None = None
    failed_checks: tuple[str, ...] = ()
    gps_before: dict[str, Any] | None = None
    gps_after: dict[str, Any] | None = None
    timings_s: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def shift_norm_m(self) -> float | None:
        return None if self.shift_m is None else float(np.linalg.norm(self.shift_m))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["correction"] = self.correction.to_dict() if self.correction else None
        d["shift_norm_m"] = self.shift_norm_m
        d["scale_change_pct"] = None if self.scale is None else 100.0 * (self.scale - 1.0)
        d["failed_checks"] = list(self.failed_checks)
        return d

    def summary(self) -> dict[str, Any]:
        """Flat figures for a materialization's metadata (no ``None``: NaN or text)."""

        def num(v: float | None, digits: int) -> float:
            return float("nan") if v is None else round(float(v), digits)

        return {
            "anchored_to": self.previous if self.applied else f"not anchored: {self.reason}",
            "coregistration_applied": self.applied,
            "coregistration_inliers": self.n_inliers,
            "coregistration_pairs": f"{self.n_pairs_used} used of {self.n_candidate_pairs}",
            "coregistration_residual_rms_m": num(self.residual_rms_m, 4),
            "coregistration_shift_m": num(self.shift_norm_m, 3),
            "coregistration_scale": num(self.scale, 6),
            "coregistration_rotation_deg": num(self.rotation_deg, 3),
        }


def _not_done(reason: str, previous: str | None, **kw: Any) -> Coregistration:
    return Coregistration(applied=False, valid=False, reason=reason, previous=previous, **kw)


# --------------------------------------------------------------------------- features


def _read_db(db_path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Image name -> (keypoints (n, c) float32 px, descriptors (n, d)) from ``database.db``.

    Opened read-only: the previous inspection's stage folder is finished and not ours.
    """
    db_path = Path(db_path)
    if not db_path.is_file():
        raise FileNotFoundError(f"no {db_path.name} in {db_path.parent}")
    con = sqlite3.connect(f"{db_path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        names = dict(con.execute("SELECT image_id, name FROM images"))
        kps = {i: (r, c, d) for i, r, c, d in con.execute("SELECT * FROM keypoints")}
        descs = {
            i: (t, r, c, d)
            for i, t, r, c, d in con.execute(
                "SELECT image_id, type, rows, cols, data FROM descriptors"
            )
        }
    finally:
        con.close()
    out = {}
    for image_id, name in names.items():
        if image_id not in kps or image_id not in descs:
            continue
        r, c, blob = kps[image_id]
        kp = np.frombuffer(blob or b"", dtype=np.float32).reshape(r, c)
        kind, r, c, blob = descs[image_id]
        blob = blob or b""
        # SIFT descriptors (type 0) are uint8; learned ones (ALIKED, ...) float32 bytes
        dtype = np.uint8 if kind == _SIFT_TYPE else np.float32
        desc = np.frombuffer(blob, dtype=dtype).reshape(r, -1) if r else np.zeros((0, c), dtype)
        out[name] = (kp, desc)
    return out


def read_image_features(
    rec: pycolmap.Reconstruction, db_path: Path, *, shift_m: np.ndarray | None = None
) -> tuple[dict[str, ImageFeatures], dict[int, np.ndarray]]:
    """The triangulated keypoints of every registered image, and the model's 3-D points.

    Parameters
    ----------
    rec : pycolmap.Reconstruction
        A sparse model; ``db_path`` is its stage's ``database.db``.
    db_path : Path
    shift_m : ndarray, shape (3,), optional
        Added to every position (to read a model into another inspection's local frame).

    Returns
    -------
    features : dict of image name to ImageFeatures
        Images with fewer than 8 triangulated keypoints, or whose keypoints in the
        database do not correspond to the model's points2D, are left out.
    points : dict of point3D id to ndarray (3,)
    """
    shift = np.zeros(3) if shift_m is None else np.asarray(shift_m, dtype=float)
    db = _read_db(db_path)
    points: dict[int, np.ndarray] = {}
    obs: dict[int, list[tuple[int, int]]] = {}
    for pid, pt in rec.points3D.items():
        points[int(pid)] = np.asarray(pt.xyz, dtype=float) + shift
        for el in pt.track.elements:
            obs.setdefault(int(el.image_id), []).append((int(el.point2D_idx), int(pid)))
    out: dict[str, ImageFeatures] = {}
    for image_id in sorted(rec.reg_image_ids()):
        im = rec.image(image_id)
        if im.name not in db or image_id not in obs:
            continue
        kp, desc = db[im.name]
        if len(kp) != im.num_points2D() or len(desc) != len(kp):
            log.warning(
                "coregister: %s: %d keypoints in the database, %d points2D in the model; "
                "image left out",
                im.name,
                len(kp),
                im.num_points2D(),
            )
            continue
        idx, pids = (np.array(v, dtype=np.int64) for v in zip(*sorted(obs[image_id]), strict=True))
        if len(idx) < _MIN_TRIANGULATED:
            continue
        cam = im.camera
        uv = cam.cam_from_img(kp[idx, :2].astype(float)) * cam.mean_focal_length()
        centre = np.asarray(im.projection_center(), dtype=float) + shift
        xyz = np.array([points[p] for p in pids])
        out[im.name] = ImageFeatures(
            name=im.name,
            centre_local=centre,
            viewing_direction=np.asarray(im.viewing_direction(), dtype=float),
            standoff_m=float(np.median(np.linalg.norm(xyz - centre, axis=1))),
            uv_ideal_px=np.asarray(uv, dtype=float),
            descriptors=np.ascontiguousarray(desc[idx], dtype=np.float32),
            point3d_ids=pids,
        )
    return out, points


# --------------------------------------------------------------------------- pairs, matches


def candidate_pairs(
    current: Mapping[str, ImageFeatures],
    previous: Mapping[str, ImageFeatures],
    config: CoregisterConfig,
) -> list[tuple[str, str]]:
    """(current, previous) image pairs likely to overlap, from the two camera models.

    Both mappings must be in one frame. Per current image at most
    ``config.max_pairs_per_image`` pairs, nearest first by ``(d / radius)^2 + (angle /
    max_angle)^2``.
    """
    if not current or not previous:
        return []
    names_b = sorted(previous)
    cb = np.array([previous[n].centre_local for n in names_b])
    vb = np.array([previous[n].viewing_direction for n in names_b])
    pairs = []
    for na in sorted(current):
        a = current[na]
        radius = max(config.min_radius_m, config.radius_standoffs * a.standoff_m)
        dist = np.linalg.norm(cb - a.centre_local, axis=1)
        angle = np.degrees(np.arccos(np.clip(vb @ a.viewing_direction, -1.0, 1.0)))
        ok = np.flatnonzero((dist <= radius) & (angle <= config.max_view_angle_deg))
        cost = (dist[ok] / radius) ** 2 + (angle[ok] / config.max_view_angle_deg) ** 2
        best = ok[np.argsort(cost, kind="stable")][: config.max_pairs_per_image]
        pairs += [(na, names_b[j]) for j in best]
    return pairs


def match_pair(a: ImageFeatures, b: ImageFeatures, config: CoregisterConfig) -> np.ndarray:
    """Verified matches between two images' triangulated keypoints.

    Returns
    -------
    ndarray, shape (m, 2), int64
        Row ``(i, j)``: keypoint ``i`` of ``a`` matches keypoint ``j`` of ``b`` (indices
        into their ``descriptors`` / ``point3d_ids``). Empty when the pair has fewer than
        ``config.min_pair_matches`` matches consistent with one fundamental matrix.
    """
    empty = np.zeros((0, 2), dtype=np.int64)
    if len(a.descriptors) < 2 or len(b.descriptors) < 2:
        return empty
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(a.descriptors, b.descriptors, k=2)
    good = [
        (m[0].queryIdx, m[0].trainIdx)
        for m in knn
        if len(m) == 2 and m[0].distance < config.ratio_test * m[1].distance
    ]
    if len(good) < max(config.min_pair_matches, 8):
        return empty
    idx = np.array(good, dtype=np.int64)
    f_mat, mask = cv2.findFundamentalMat(
        a.uv_ideal_px[idx[:, 0]],
        b.uv_ideal_px[idx[:, 1]],
        cv2.USAC_MAGSAC,
        config.max_epipolar_error_px,
        0.999,
        10000,
    )
    if f_mat is None or mask is None:
        return empty
    idx = idx[mask.ravel().astype(bool)]
    return idx if len(idx) >= config.min_pair_matches else empty


# --------------------------------------------------------------------------- similarity


def _robust_similarity(
    src: np.ndarray, tgt: np.ndarray, *, max_error_m: float, seed: int
) -> tuple[Similarity | None, np.ndarray]:
    """LO-RANSAC (3-point samples) then Cauchy-weighted Umeyama on the inliers."""
    inliers = np.zeros(len(src), dtype=bool)
    if len(src) < 3:
        return None, inliers
    opts = pycolmap.RANSACOptions()
    opts.max_error = float(max_error_m)
    opts.random_seed = int(seed)
    est = pycolmap.estimate_sim3d_robust(src, tgt, opts)
    if not est:
        return None, inliers
    sim = Similarity.from_pycolmap(est["tgt_from_src"])
    try:
        for _ in range(2):  # refine, re-select the inliers with the refined fit, refine
            inliers = np.linalg.norm(sim.apply(src) - tgt, axis=1) <= max_error_m
            if inliers.sum() < 3:
                return None, inliers
            s, t = src[inliers], tgt[inliers]
            for _ in range(_IRLS_ITERATIONS):
                r = np.linalg.norm(sim.apply(s) - t, axis=1)
                sigma = max(1.4826 * float(np.median(r)), 1e-4)
                sim = weighted_similarity(s, t, 1.0 / (1.0 + (r / (_IRLS_C * sigma)) ** 2))
    except ValueError:  # degenerate inliers (collinear)
        return None, inliers
    inliers = np.linalg.norm(sim.apply(src) - tgt, axis=1) <= max_error_m
    return sim, inliers


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation matrix, degrees."""
    c = (float(np.trace(rotation)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _frame_mismatch(cur_geo: Georeference, prev_geo: Georeference) -> str | None:
    """Why the two models cannot be compared (None when both share one georeferenced CRS)."""
    for which, geo in (("current", cur_geo), ("previous", prev_geo)):
        if not geo.georeferenced or geo.origin_crs_m is None:
            return f"the {which} model is not georeferenced ({geo.message})"
    if cur_geo.epsg != prev_geo.epsg:
        return (
            f"the two inspections are in different CRSs (EPSG:{cur_geo.epsg} and "
            f"EPSG:{prev_geo.epsg}); give both flights the same epsg in flight.json"
        )
    return None


def _match_candidates(
    feat_a: Mapping[str, ImageFeatures],
    feat_b: Mapping[str, ImageFeatures],
    pairs: list[tuple[str, str]],
    config: CoregisterConfig,
) -> tuple[dict[tuple[int, int], set[int]], int]:
    """Match every candidate pair.

    Returns ``(current point3D id, previous point3D id) -> indices of the pairs that
    link them``, and the number of pairs with at least one verified match.
    """
    corr: dict[tuple[int, int], set[int]] = {}
    n_matched = 0
    for k, (na, nb) in enumerate(pairs):
        idx = match_pair(feat_a[na], feat_b[nb], config)
        if len(idx):
            n_matched += 1
        ida = feat_a[na].point3d_ids[idx[:, 0]]
        idb = feat_b[nb].point3d_ids[idx[:, 1]]
        for key in zip(ida.tolist(), idb.tolist(), strict=True):
            corr.setdefault(key, set()).add(k)
        if (k + 1) % 50 == 0:
            log.info("coregister: matched %d of %d image pairs", k + 1, len(pairs))
    return corr, n_matched


@dataclasses.dataclass(frozen=True)
class _FitFigures:
    """What the validity tests judge of a fitted correction (current local frame, metres)."""

    n_used: int  # image pairs with >= min_pair_inliers inliers
    n_inliers: int
    res: np.ndarray  # (n_inliers,) 3-D residuals of the inliers after the fit
    rms: float  # NaN without inliers
    spread: tuple[float, float, float]  # of the inlier points, principal axes
    cam_spread: float  # of the current camera centres, along their long axis
    n_img: int  # current images observing an inlier
    shift: np.ndarray  # (3,) move of the current camera centroid
    rot: float  # rotation angle of the correction, degrees
    tilt: float  # tilt of the vertical by the correction, degrees


def _fit_figures(
    sim: Similarity,
    inl: np.ndarray,
    keys: list[tuple[int, int]],
    corr: dict[tuple[int, int], set[int]],
    src: np.ndarray,
    tgt: np.ndarray,
    feat_a: Mapping[str, ImageFeatures],
    n_pairs: int,
    config: CoregisterConfig,
) -> _FitFigures:
    """Residuals, spreads and size of the correction ``sim`` with inliers ``inl``."""
    per_pair = np.zeros(n_pairs, dtype=int)
    for key, ok in zip(keys, inl, strict=True):
        if ok:
            for k in corr[key]:
                per_pair[k] += 1
    n_used = int((per_pair >= config.min_pair_inliers).sum())
    res = np.linalg.norm(sim.apply(src[inl]) - tgt[inl], axis=1)
    rms = float(np.sqrt(np.mean(res**2))) if len(res) else float("nan")
    spread = principal_spread(src[inl])
    centres = np.array([f.centre_local for f in feat_a.values()])
    cam_spread = principal_spread(centres)[0]
    inlier_pids = {a for (a, _), ok in zip(keys, inl, strict=True) if ok}
    n_img = sum(bool(inlier_pids.intersection(f.point3d_ids.tolist())) for f in feat_a.values())
    centroid = centres.mean(axis=0)
    shift = sim.apply(centroid) - centroid
    rot = rotation_angle_deg(sim.rotation)
    tilt = float(np.degrees(np.arccos(np.clip(sim.rotation[2, 2], -1.0, 1.0))))
    return _FitFigures(
        n_used=n_used,
        n_inliers=int(inl.sum()),
        res=res,
        rms=rms,
        spread=spread,
        cam_spread=cam_spread,
        n_img=n_img,
        shift=shift,
        rot=rot,
        tilt=tilt,
    )


def _failed_checks(fig: _FitFigures, sim: Similarity, config: CoregisterConfig) -> list[str]:
    """Each validity test the fitted correction fails, in words."""
    failed = []
    n_inl = fig.n_inliers
    n_used = fig.n_used
    spread, cam_spread, rms, shift, rot = fig.spread, fig.cam_spread, fig.rms, fig.shift, fig.rot
    if n_inl < config.min_inliers:
        failed.append(f"{n_inl} inliers < {config.min_inliers}")
    if n_used < config.min_pairs:
        failed.append(
            f"inliers from {n_used} image pair(s) (>= {config.min_pair_inliers} each) "
            f"< {config.min_pairs}"
        )
    if spread[0] < config.min_spread_fraction * cam_spread or spread[1] < config.min_spread_m:
        failed.append(
            f"inliers on one patch (spread {spread[0]:.2f} x {spread[1]:.2f} m; the flight "
            f"spans {cam_spread:.2f} m (1 sigma), needed >= {config.min_spread_fraction:g} "
            f"of it and >= {config.min_spread_m:g} m across)"
        )
    if not rms <= config.max_rms_m:
        failed.append(f"residual RMS {rms:.3f} m > {config.max_rms_m:g} m")
    if np.linalg.norm(shift) > config.max_shift_m:
        failed.append(f"shift {np.linalg.norm(shift):.1f} m > {config.max_shift_m:g} m")
    if abs(sim.scale - 1.0) > config.max_scale_change:
        failed.append(
            f"scale change {100 * (sim.scale - 1):+.2f} % beyond "
            f"{100 * config.max_scale_change:g} %"
        )
    if rot > config.max_rotation_deg:
        failed.append(f"rotation {rot:.2f} deg > {config.max_rotation_deg:g} deg")
    return failed


def estimate_coregistration(
    current: SparseModel,
    previous: SparseModel,
    config: CoregisterConfig = SPARSE_PRESETS["default"].coregistration,
    *,
    previous_key: str | None = None,
    seed: int = 0,
) -> Coregistration:
    """Estimate the similarity that puts ``current`` onto ``previous`` (nothing written).

    Both models must be georeferenced in the same EPSG code and their stage folders must
    hold ``database.db``. The result is in the current model's local frame; ``valid``
    says whether it passed the validity tests (``reason`` / ``failed_checks`` say why
    not). ``applied`` is always False here.
    """
    t0 = time.perf_counter()
    label = previous_key or str(previous.stage_dir)
    cur_geo, prev_geo = current.georeference, previous.georeference
    mismatch = _frame_mismatch(cur_geo, prev_geo)
    if mismatch is not None:
        return _not_done(mismatch, label)
    # the previous model's local frame, expressed in the current one (origins differ)
    offset = np.asarray(prev_geo.origin_crs_m, float) - np.asarray(cur_geo.origin_crs_m, float)
    try:
        feat_a, pts_a = read_image_features(current.reconstruction, current.layout.database)
        feat_b, pts_b = read_image_features(
            previous.reconstruction, previous.layout.database, shift_m=offset
        )
    except (FileNotFoundError, sqlite3.DatabaseError) as exc:
        return _not_done(f"cannot read the features of both inspections: {exc}", label)
    t_read = time.perf_counter() - t0

    pairs = candidate_pairs(feat_a, feat_b, config)
    t = time.perf_counter()
    corr, n_matched = _match_candidates(feat_a, feat_b, pairs, config)
    t_match = time.perf_counter() - t
    keys = sorted(corr)
    src = np.array([pts_a[a] for a, _ in keys]).reshape(-1, 3)
    tgt = np.array([pts_b[b] for _, b in keys]).reshape(-1, 3)
    sim, inl = _robust_similarity(src, tgt, max_error_m=config.max_error_m, seed=seed)
    timings = {
        "read_s": round(t_read, 3),
        "match_s": round(t_match, 3),
        "total_s": round(time.perf_counter() - t0, 3),
    }
    base = {
        "n_candidate_pairs": len(pairs),
        "n_pairs_matched": n_matched,
        "n_correspondences": len(keys),
        "timings_s": timings,
    }
    if sim is None:
        return _not_done(
            f"no similarity found: {len(keys)} 3-D correspondences from {n_matched} of "
            f"{len(pairs)} image pairs (the two flights share too little of the structure, "
            "or it changed; fly the same passes as the previous inspection)",
            label,
            **base,
        )
    fig = _fit_figures(sim, inl, keys, corr, src, tgt, feat_a, len(pairs), config)
    failed = _failed_checks(fig, sim, config)
    timings["total_s"] = round(time.perf_counter() - t0, 3)
    reason = ""
    if failed:
        reason = (
            "the co-registration failed its validity test ("
            + "; ".join(failed)
            + "): the GPS georeference is kept"
        )
    res, shift = fig.res, fig.shift
    return Coregistration(
        applied=False,
        valid=not failed,
        reason=reason,
        previous=label,
        n_pairs_used=fig.n_used,
        n_inliers=fig.n_inliers,
        residual_rms_m=fig.rms,
        residual_median_m=float(np.median(res)) if len(res) else None,
        inlier_spread_m=fig.spread,
        camera_spread_m=fig.cam_spread,
        images_with_inliers=int(fig.n_img),
        correction=sim,
        shift_m=(float(shift[0]), float(shift[1]), float(shift[2])),
        scale=float(sim.scale),
        rotation_deg=fig.rot,
        tilt_deg=fig.tilt,
        failed_checks=tuple(failed),
        **base,
    )


# --------------------------------------------------------------------------- applying


def _compose(outer: Similarity, inner: Similarity) -> Similarity:
    """``outer(inner(x))``."""
    return Similarity(
        outer.scale * inner.scale,
        outer.rotation @ inner.rotation,
        outer.scale * outer.rotation @ inner.translation + outer.translation,
    )


def _anchored_gps(gps: Mapping[str, Any] | None, old: dict, new: dict) -> dict[str, Any] | None:
    """The ``gps`` block with residuals (camera centre - GPS) of the moved cameras."""
    if not gps or not gps.get("per_image"):
        return None
    per, inl_res = [], []
    for row in gps["per_image"]:
        row = dict(row)
        r = [row.get(k) for k in ("residual_east_m", "residual_north_m", "residual_up_m")]
        name = row["image"]
        if None not in r and name in old and name in new:
            fix = old[name] - np.asarray(r, dtype=float)
            r_new = new[name] - fix
            row.update(
                residual_east_m=float(r_new[0]),
                residual_north_m=float(r_new[1]),
                residual_up_m=float(r_new[2]),
            )
            if row.get("inlier"):
                inl_res.append(r_new)
        per.append(row)
    keep = {k: gps[k] for k in ("n_registered_with_gps", "n_outliers") if k in gps}
    return {**residual_stats(np.array(inl_res).reshape(-1, 3)), **keep, "per_image": per}


def _stats(gps: Mapping[str, Any] | None) -> dict[str, Any] | None:
    return None if not gps else {k: v for k, v in gps.items() if k != "per_image"}


def _centres(rec: pycolmap.Reconstruction) -> dict[str, np.ndarray]:
    return {
        rec.image(i).name: np.asarray(rec.image(i).projection_center(), dtype=float)
        for i in rec.reg_image_ids()
    }


def _apply(
    stage_dir: Path,
    current: SparseModel,
    previous: SparseModel,
    result: Coregistration,
    geo_json: dict[str, Any],
) -> Coregistration:
    """Move the model, rewrite the georeference; returns the result with GPS figures."""
    rec = current.reconstruction
    old = _centres(rec)
    rec.transform(result.correction.to_pycolmap())
    new = _centres(rec)
    with atomic_dir(SparseLayout(stage_dir).model_dir) as tmp:
        rec.write(tmp)
    geo = current.georeference
    gps_after = _anchored_gps(geo.gps, old, new)
    local_from_sfm = _compose(result.correction, geo.local_from_sfm) if geo.local_from_sfm else None
    geo_json.update(
        local_from_sfm=local_from_sfm.to_dict() if local_from_sfm else None,
        scale=float(local_from_sfm.scale) if local_from_sfm else None,
        method=ANCHORED_METHOD,
        gps=gps_after,
        # the frame is now the previous inspection's: so is its absolute accuracy
        control_spread_m=list(previous.georeference.control_spread_m or []) or None,
        tilt_uncertainty_deg=previous.georeference.tilt_uncertainty_deg,
    )
    return dataclasses.replace(
        result, applied=True, reason="", gps_before=_stats(geo.gps), gps_after=_stats(gps_after)
    )


def _redraw_plot(stage_dir: Path, rec: pycolmap.Reconstruction, geo: dict, n_images: int):
    centres = _centres(rec)
    rows = {r["image"]: r for r in (geo.get("gps") or {}).get("per_image", [])}
    names = sorted(centres)
    cam = np.array([centres[n] for n in names]).reshape(-1, 3)
    gps = np.full_like(cam, np.nan)
    inl = np.zeros(len(names), dtype=bool)
    for k, n in enumerate(names):
        r = rows.get(n)
        if r and r.get("residual_east_m") is not None:
            gps[k] = cam[k] - [r["residual_east_m"], r["residual_north_m"], r["residual_up_m"]]
            inl[k] = bool(r.get("inlier"))
    c = geo["coregistration"]
    g = geo.get("gps") or {}
    lines = [
        f"{len(names)}/{n_images} images registered  EPSG:{geo.get('epsg')}  "
        f"(anchored to {geo['anchored_to']})",
        f"co-registration: {c['n_inliers']} inliers in {c['n_pairs_used']} image pairs, "
        f"residual RMS {100 * c['residual_rms_m']:.1f} cm; shift {c['shift_norm_m']:.2f} m, "
        f"scale {c['scale']:.4f}, rotation {c['rotation_deg']:.2f} deg",
    ]
    if g.get("rms_horizontal_m") is not None:
        lines.append(
            f"GPS residual RMS after anchoring: horizontal {g['rms_horizontal_m']:.2f} m, "
            f"vertical {g['rms_vertical_m']:.2f} m"
        )
    plot_positions(
        SparseLayout(stage_dir).cameras_over_gps,
        cam[:, :2],
        gps_xy=gps[:, :2] if rows else None,
        gps_inliers=inl,
        title=lines,
    )


def coregister_to_previous(
    stage_dir: Path,
    previous_stage_dir: Path | None,
    config: SparseConfig = SPARSE_PRESETS["default"],
    *,
    previous_key: str | None = None,
    apply: bool = True,
) -> Coregistration:
    """Anchor a finished sparse stage folder to the previous inspection's, when valid.

    Call it on the folder ``run_sparse`` just wrote (the asset does, inside the stage's
    atomic write), once: a second call would anchor the anchored model again (a
    correction of ~identity) and record the anchored GPS figures as ``gps_before``.

    Parameters
    ----------
    stage_dir : Path
        The current inspection's sparse stage folder (``model/``, ``georeference.json``,
        ``summary.json``, ``database.db``); rewritten when the correction is applied.
    previous_stage_dir : Path or None
        The previous inspection's sparse stage folder (read only); None for the first
        inspection of a bridge.
    config : SparseConfig
        ``coregister`` switches it on; ``coregistration`` holds the thresholds; ``seed``.
    previous_key : str, optional
        The previous inspection's key (``bridge/date``), recorded as ``anchored_to``.
    apply : bool
        False: estimate and record, never change the georeference.

    Returns
    -------
    Coregistration
        Also recorded as ``coregistration`` (and ``anchored_to``) in ``georeference.json``
        and ``summary.json``. Fails soft: whatever prevents co-registration (no previous
        inspection, no valid fit, GCPs) is in ``reason``, never raised.
    """
    stage_dir = Path(stage_dir)
    label = previous_key or (str(previous_stage_dir) if previous_stage_dir else None)
    current = load_sparse_model(stage_dir)
    previous: SparseModel | None = None
    if not config.coregister:
        result = _not_done("co-registration is switched off (coregister=False)", label)
    elif previous_stage_dir is None:
        result = _not_done(
            "first inspection of this bridge: georeferenced from its own GPS/GCPs; later "
            "inspections are anchored to it",
            None,
        )
    else:
        try:
            previous = load_sparse_model(Path(previous_stage_dir))
        except FileNotFoundError as exc:
            previous = None
            result = _not_done(f"the previous inspection has no sparse model: {exc}", label)
        else:
            result = estimate_coregistration(
                current, previous, config.coregistration, previous_key=label, seed=config.seed
            )
        gcps = current.georeference.method in ("gcps", "gps+gcps")
        if result.valid and gcps:
            result = dataclasses.replace(
                result,
                reason=f"the current inspection is georeferenced with ground control points "
                f"({current.georeference.method}): the GCP georeference is kept, the "
                "co-registration is only reported",
            )
        elif result.valid and not apply:
            result = dataclasses.replace(result, reason="estimated only (apply=False)")
    geo_path = SparseLayout(stage_dir).georeference
    geo_json = json.loads(geo_path.read_text(encoding="utf-8"))
    if result.valid and not result.reason and previous is not None:
        result = _apply(stage_dir, current, previous, result, geo_json)
    record = result.to_dict()
    geo_json["anchored_to"] = result.previous if result.applied else None
    geo_json["coregistration"] = record
    Georeference.from_dict(geo_json)  # what later stages read must still parse
    write_text_atomic(geo_path, json.dumps(geo_json, indent=2))

    summary_path = SparseLayout(stage_dir).summary
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        if result.applied:
            gps = geo_json.get("gps") or {}
            summary.update(
                scale=geo_json["scale"],
                georeference_method=ANCHORED_METHOD,
                gps_rms_horizontal_m=gps.get("rms_horizontal_m"),
                gps_rms_vertical_m=gps.get("rms_vertical_m"),
                control_spread_m=geo_json["control_spread_m"],
                tilt_uncertainty_deg=geo_json["tilt_uncertainty_deg"],
            )
        summary["anchored_to"] = geo_json["anchored_to"]
        summary["coregistration"] = {
            k: record[k]
            for k in (
                "applied",
                "reason",
                "previous",
                "n_inliers",
                "n_pairs_used",
                "residual_rms_m",
                "shift_norm_m",
                "scale",
                "rotation_deg",
            )
        }
        summary.setdefault("timings_s", {})["coregister_s"] = result.timings_s.get("total_s", 0.0)
        write_text_atomic(summary_path, json.dumps(summary, indent=2))
        if result.applied:
            _redraw_plot(stage_dir, current.reconstruction, geo_json, int(summary["n_images"]))
    log.info(
        "coregister: %s",
        f"anchored to {result.previous}: {result.n_inliers} inliers, "
        f"{result.n_pairs_used} pairs, RMS {result.residual_rms_m:.3f} m, "
        f"shift {result.shift_norm_m:.2f} m"
        if result.applied
        else f"not anchored: {result.reason}",
    )
    return result
