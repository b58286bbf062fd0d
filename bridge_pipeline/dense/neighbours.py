"""Choose each image's stereo neighbours from the sparse model.

A good neighbour sees many of the same sparse points (overlap) from a different enough
direction (parallax): score = shared points x min(1, angle / best_angle)^2, where angle
is the median triangulation angle of the shared points, and neighbours with an angle
outside ``[min_angle, max_angle]`` or too few shared points are not used. Two more
conditions keep pairs that rectify well: the optical axes differ by at most
``max_view_angle`` (else the surfaces look too different), and the baseline is at least
``min_baseline_axis_angle`` away from the reference's optical axis (moving along the
viewing direction puts the epipole inside the image, where rectified stereo fails).
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict

import numpy as np
import pycolmap

__all__ = ["Neighbour", "select_neighbours"]


@dataclasses.dataclass(frozen=True)
class Neighbour:
    """A chosen source image of a reference image.

    Attributes
    ----------
    name : str
    shared_points : int
        Sparse points seen by both images.
    triangulation_angle_deg : float
        Median angle between the two viewing rays of the shared points.
    baseline_m : float
        Distance between the projection centres (model units: metres when georeferenced).
    score : float
    """

    name: str
    shared_points: int
    triangulation_angle_deg: float
    baseline_m: float
    score: float


def select_neighbours(
    rec: pycolmap.Reconstruction,
    *,
    num_neighbours: int,
    min_shared_points: int,
    min_angle_deg: float,
    max_angle_deg: float,
    best_angle_deg: float,
    max_view_angle_deg: float = 40.0,
    min_baseline_axis_angle_deg: float = 50.0,
) -> dict[str, list[Neighbour]]:
    """Best neighbours of every registered image, best first (possibly none).

    Parameters
    ----------
    rec : pycolmap.Reconstruction
        Registered images and sparse points with tracks.
    num_neighbours, min_shared_points, min_angle_deg, max_angle_deg, best_angle_deg
    max_view_angle_deg, min_baseline_axis_angle_deg
        See :class:`~bridge_pipeline.dense.DenseConfig`.

    Returns
    -------
    dict
        Image name to its neighbours (a list, empty when none qualifies).
    """
    ids = sorted(rec.reg_image_ids())
    centres = {i: np.asarray(rec.image(i).projection_center(), float) for i in ids}
    axes = {i: np.asarray(rec.image(i).cam_from_world().rotation.matrix())[2] for i in ids}
    cos_view = np.cos(np.radians(max_view_angle_deg))
    cos_axis = np.cos(np.radians(min_baseline_axis_angle_deg))
    angles: dict[tuple[int, int], list[float]] = defaultdict(list)
    reg = set(ids)
    for point in rec.points3D.values():
        track = sorted({el.image_id for el in point.track.elements} & reg)
        if len(track) < 2:
            continue
        xyz = np.asarray(point.xyz, float)
        rays = np.array([xyz - centres[i] for i in track])
        rays /= np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-12)
        cos = np.clip(rays @ rays.T, -1.0, 1.0)
        ang = np.degrees(np.arccos(cos))
        for a in range(len(track)):
            for b in range(a + 1, len(track)):
                angles[(track[a], track[b])].append(float(ang[a, b]))
    candidates: dict[int, list[Neighbour]] = {i: [] for i in ids}
    for (a, b), values in angles.items():
        shared = len(values)
        angle = float(np.median(values))
        if shared < min_shared_points or not min_angle_deg <= angle <= max_angle_deg:
            continue
        score = shared * min(1.0, angle / best_angle_deg) ** 2
        base = centres[b] - centres[a]
        baseline = float(np.linalg.norm(base))
        if baseline <= 0 or axes[a] @ axes[b] < cos_view:
            continue
        for ref, src in ((a, b), (b, a)):
            if abs(axes[ref] @ base) / baseline > cos_axis:
                continue
            candidates[ref].append(
                Neighbour(rec.image(src).name, shared, angle, baseline, float(score))
            )
    return {
        rec.image(i).name: sorted(candidates[i], key=lambda n: -n.score)[:num_neighbours]
        for i in ids
    }
