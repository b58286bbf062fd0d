"""Join the views of one physical defect: :class:`MappedDefect` from :class:`Observation`.

Two observations are the same defect when they are of the same family (cracks; area
defects: spalls and others), lie on the same element (or either has none) and their 3-D
samples come within ``merge_distance_m``. Groups are the connected components of that
relation. A crack's length is measured on the union of its views
(:func:`crack_on_plane`): the lifted skeletons are averaged in cells on the crack's plane
and the centre line through the cell means is measured.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from bridge_pipeline.mapping.config import MappingConfig
from bridge_pipeline.mapping.observe import Observation
from bridge_pipeline.mapping.skeleton import crack_on_plane, order_points

__all__ = ["MappedDefect", "merge_observations"]


@dataclasses.dataclass
class MappedDefect:
    """One physical defect, measured over all the photos that show it (local frame)."""

    type: str
    element_index: int
    centroid: np.ndarray
    normal: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    extent_u_m: float
    extent_v_m: float
    length_m: float
    max_width_mm: float
    mean_width_mm: float
    area_m2: float
    polyline: np.ndarray
    box_centre: np.ndarray
    observations: list[Observation]
    # cracks: the photos whose median is the length (0: the union of the views)
    length_views: int = 0
    # cracks: the resolution across the crack its widths were read at (the finest of the
    # views they come from, :func:`width_resolution_mm`); NaN without a width
    width_gsd_mm: float = math.nan

    @property
    def best(self) -> Observation:
        full = [o for o in self.observations if not o.truncated] or self.observations
        return min(full, key=lambda o: o.gsd_mm)


def _family(kind: str) -> str:
    return "crack" if kind == "crack" else "area"


def _groups(obs: Sequence[Observation], config: MappingConfig) -> list[list[int]]:
    n = len(obs)
    if n == 0:
        return []
    cen = np.array([o.centroid for o in obs])
    rad = np.array(
        [
            np.max(np.linalg.norm(o.samples - o.centroid, axis=1)) if len(o.samples) else 0.0
            for o in obs
        ]
    )
    trees = [cKDTree(o.samples) if len(o.samples) else None for o in obs]
    ctree = cKDTree(cen)
    # Candidate pairs by centre distance; a defect wider than 5 m is not one defect (and a
    # bound keeps a few scattered observations from making every pair a candidate).
    reach = float(2.0 * min(rad.max(), 2.5) + config.merge_distance_m) if n else 0.0
    rows, cols = [], []
    for i, j in ctree.query_pairs(reach, output_type="ndarray"):
        a, b = obs[i], obs[j]
        if _family(a.type) != _family(b.type):
            continue
        if a.element_index >= 0 and b.element_index >= 0 and a.element_index != b.element_index:
            continue
        if np.linalg.norm(cen[i] - cen[j]) > rad[i] + rad[j] + config.merge_distance_m:
            continue
        ta, tb = trees[i], trees[j]
        if ta is None or tb is None:
            continue
        small, big = (a, tb) if len(a.samples) <= len(b.samples) else (b, ta)
        d, _ = big.query(small.samples, k=1, distance_upper_bound=config.merge_distance_m)
        if np.isfinite(d).any():
            rows.append(i)
            cols.append(j)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    groups: dict[int, list[int]] = {}
    for i, g in enumerate(label):
        groups.setdefault(int(g), []).append(i)
    return list(groups.values())


def _plane_basis(
    points: np.ndarray, normal: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = normal / max(np.linalg.norm(normal), 1e-12)
    c = points - points.mean(axis=0)
    flat = c - np.outer(c @ n, n)
    if len(points) >= 2 and np.linalg.norm(flat) > 0:
        u = np.linalg.svd(flat, full_matrices=False)[2][0]
    else:
        u = np.cross(n, [0.0, 0.0, 1.0])
        if np.linalg.norm(u) < 1e-6:
            u = np.cross(n, [1.0, 0.0, 0.0])
    u = u - (u @ n) * n
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return u, v, n


def _median(values: Sequence[float]) -> float:
    a = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    return float(np.median(a)) if len(a) else float("nan")


# A width is read to about a pixel: the widths of a crack come from its finest views,
# those within this factor of the finest view's resolution across the crack.
WIDTH_GSD_RATIO = 1.25


def width_resolution_mm(o: Observation) -> float:
    """What one pixel of the view spans on the surface across the crack (mm): the
    resolution its widths were read at. An oblique view reads coarser than its GSD
    (depth x pixel pitch / focal length) says; without a crack direction, the GSD."""
    return o.width_gsd_mm if math.isfinite(o.width_gsd_mm) else o.gsd_mm


def _finest(views: Sequence[Observation]) -> list[Observation]:
    """The views with a width whose resolution across the crack is within
    ``WIDTH_GSD_RATIO`` of the finest one's."""
    measured = [o for o in views if math.isfinite(o.max_width_mm)]
    if not measured:
        return list(views)
    best = min(width_resolution_mm(o) for o in measured)
    return [o for o in measured if width_resolution_mm(o) <= WIDTH_GSD_RATIO * best]


# A photo shows the whole crack when its centre line comes within reach of all of the
# union of the views but a tenth of it (or one cell, on a short crack).
COMPLETE_SHARE = 0.9


def _crack_length_centroid(
    obs: Sequence[Observation], union: float, centre: np.ndarray, reach_m: float
) -> tuple[float, int, np.ndarray | None]:
    """A crack's length and centroid over its views.

    A photo that shows the whole crack measures it best (its pieces summed): the length is
    the median over those photos, and the centroid the median (per coordinate) of their
    length-weighted centroids. A photo shows the whole crack when it is not cut by the
    frame and its lifted centre line comes near every part of the union of the views
    (``centre``, cell means); a photo in which part of the crack is hidden (behind a
    girder, a pipe, in shadow) measures a part only and is left out. When no photo shows
    it all (a crack longer than the photos, or partly hidden in each), the length is that
    of the union and the centroid None (the caller takes the union's). Returns the
    length, how many photos showed the crack whole, and their centroid.
    """
    per_image: dict[str, list[Observation]] = {}
    cut = {o.image for o in obs if o.truncated}
    for o in obs:
        if o.image not in cut:
            per_image.setdefault(o.image, []).append(o)
    whole: list[float] = []
    centroids: list[np.ndarray] = []
    if len(centre) and math.isfinite(union):
        allowed = max(1.0 - COMPLETE_SHARE, 1.0 / len(centre))
        for views in per_image.values():
            pts = np.concatenate([o.samples for o in views], axis=0)
            if not len(pts):
                continue
            d, _ = cKDTree(pts).query(centre, k=1, distance_upper_bound=reach_m)
            if float(np.mean(~np.isfinite(d))) <= allowed:
                lengths = np.array([o.length_m for o in views])
                cents = np.array([o.centroid for o in views])
                whole.append(lengths.sum())
                centroids.append((cents * lengths[:, None]).sum(axis=0) / lengths.sum())
    if whole:
        return float(np.median(whole)), len(whole), np.median(np.array(centroids), axis=0)
    if math.isfinite(union):
        return float(union), 0, None
    return max(o.length_m for o in obs), 0, None


def crack_area_m2(length_m: float, mean_width_mm: float) -> float:
    """A crack's area on the surface: its length times its mean width."""
    return length_m * mean_width_mm / 1000.0 if math.isfinite(mean_width_mm) else float("nan")


def merge_observations(
    observations: Sequence[Observation], config: MappingConfig | None = None
) -> list[MappedDefect]:
    """Group observations into physical defects and measure each over its views."""
    cfg = config or MappingConfig()
    out: list[MappedDefect] = []
    for group in _groups(observations, cfg):
        obs = [observations[i] for i in group]
        full = [o for o in obs if not o.truncated] or obs
        w = np.array([max(o.score, 1e-3) * max(o.element_share, 1e-3) for o in obs])
        votes: dict[int, float] = {}
        for o, wi in zip(obs, w, strict=True):
            votes[o.element_index] = votes.get(o.element_index, 0.0) + wi
        labelled = {k: x for k, x in votes.items() if k >= 0}
        element = max(labelled, key=labelled.get) if labelled else -1
        types: dict[str, float] = {}
        for o in obs:
            types[o.type] = types.get(o.type, 0.0) + o.score
        kind = max(types, key=types.get)
        normals = np.array([o.normal for o in obs])
        normal = normals.mean(axis=0)
        normal /= max(np.linalg.norm(normal), 1e-12)
        samples = np.concatenate([o.samples for o in obs], axis=0)
        u, v, normal = _plane_basis(samples, normal)
        if kind == "crack":
            gsd_m = min(o.gsd_mm for o in obs) / 1000.0
            cell = max(cfg.merge_cell_mm / 1000.0, 4.0 * gsd_m)
            union, skel_pts, union_centroid = crack_on_plane(samples, u, v, cell_m=cell)
            length, whole_views, centroid = _crack_length_centroid(
                obs, union, skel_pts, max(cfg.merge_distance_m, cell)
            )
            if centroid is None:
                centroid = union_centroid
            polyline = order_points(skel_pts)
            fine = _finest(full)
            max_w = _median([o.max_width_mm for o in fine])
            mean_w = _median([o.mean_width_mm for o in fine])
            read = [width_resolution_mm(o) for o in fine if math.isfinite(o.max_width_mm)]
            width_gsd = min(read) if read else math.nan
            area = crack_area_m2(length, mean_w)
            extent_pts = skel_pts
        else:
            whole_views = 0
            width_gsd = math.nan
            centroid = np.median(np.array([o.centroid for o in full]), axis=0)
            best = min(full, key=lambda o: o.gsd_mm)
            polyline = best.outline if len(best.outline) else best.samples
            area = _median([o.area_m2 for o in full])
            max_w = mean_w = float("nan")
            extent_pts = np.concatenate([o.outline for o in full if len(o.outline)] or [samples])
            length = float("nan")
        t_u = (extent_pts - centroid) @ u
        t_v = (extent_pts - centroid) @ v
        ext_u = float(t_u.max() - t_u.min()) if len(t_u) else 0.0
        ext_v = float(t_v.max() - t_v.min()) if len(t_v) else 0.0
        if kind != "crack":
            length = ext_u
        # The box is centred on the middle of the extents, not on the centroid.
        centre = centroid + u * 0.5 * (t_u.max() + t_u.min()) + v * 0.5 * (t_v.max() + t_v.min())
        out.append(
            MappedDefect(
                type=kind,
                element_index=int(element),
                centroid=np.asarray(centroid, float),
                normal=normal,
                axis_u=u,
                axis_v=v,
                extent_u_m=ext_u,
                extent_v_m=ext_v,
                length_m=float(length),
                max_width_mm=max_w,
                mean_width_mm=mean_w,
                area_m2=float(area),
                polyline=np.asarray(polyline, float),
                box_centre=np.asarray(centre, float),
                observations=obs,
                length_views=whole_views,
                width_gsd_mm=width_gsd,
            )
        )
    out.sort(key=lambda d: (d.element_index, tuple(np.round(d.centroid, 3))))
    return out
