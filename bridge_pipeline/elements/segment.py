"""Element segmentation: recipe (report section 3.4), automatic path, carry-over.

:func:`segment` labels every point of a cloud with a structural element and builds the
element table with AASHTO quantities. A recipe, when given, wins over the automatic path;
labels of a previous inspection (same frame) win over both where the clouds overlap.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from scipy.spatial import cKDTree

from bridge_pipeline.core.config import HashedConfig
from bridge_pipeline.core.units import FT_PER_M
from bridge_pipeline.elements.auto import (
    CLASS_GROUND,
    CLASS_UNCLASSIFIED,
    auto_segment,
    estimate_frame,
)
from bridge_pipeline.elements.recipe import AASHTO_BY_TYPE, ElementLabel, Recipe, RecipeError

__all__ = [
    "CODE_VERSION",
    "ElementsConfig",
    "PreviousLabels",
    "Segmentation",
    "element_table",
    "segment",
]

# Bumped when a change of code changes the element labels and the element table: part of the
# asset's code version (orchestration/versions.py).
CODE_VERSION = "elements-4"  # 4: labelled.laz

log = logging.getLogger("bridge_pipeline.elements")

CLASS_BRIDGE_DECK = 17  # ASPRS LAS 1.4 "bridge deck" (used for every bridge element)


@dataclasses.dataclass(frozen=True)
class ElementsConfig(HashedConfig):
    """Options of the element stage.

    Attributes
    ----------
    max_fit_points : int
        GMM and agglomerative clustering are fitted on at most this many points; the rest
        take the label of their nearest fitted neighbour.
    carry_over_max_dist_m : float
        A point takes the previous inspection's label when a labelled previous point lies
        within this distance.
    seed_max_dist_m : float
        A recipe's seed point must lie within this distance of the cloud.
    grid_m : float
        Cell size of the plan occupancy grid used for the deck area.
    seed : int
        Random seed for subsampling.
    """

    max_fit_points: int = 6000
    carry_over_max_dist_m: float = 0.10
    seed_max_dist_m: float = 0.5
    grid_m: float = 0.1
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class PreviousLabels:
    """A previous inspection's labelled cloud, already in the current cloud's frame."""

    xyz: np.ndarray
    labels: np.ndarray
    elements: list[ElementLabel]


@dataclasses.dataclass
class Segmentation:
    """Per-point labels and the element table.

    Attributes
    ----------
    labels : (n,) int32
        Index into ``elements``; -1 where the point is not part of the bridge.
    class_code : (n,) uint8
        ASPRS class (17 bridge, 2 ground, 5 vegetation, 11 road, 1 unclassified).
    elements : list of ElementLabel
    table : list of dict
        One row per element (see :func:`element_table`).
    method : {"auto", "recipe", "none"}
        ``"none"``: no bridge found (written by :func:`~bridge_pipeline.elements.run_elements`).
    carry_over_share : float
        Share of points whose label came from the previous inspection.
    """

    labels: np.ndarray
    class_code: np.ndarray
    elements: list[ElementLabel]
    table: list[dict]
    method: str
    carry_over_share: float = 0.0


def _subsample(n: int, k: int, seed: int) -> np.ndarray:
    if n <= k:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, k, replace=False))


def _order(xyz: np.ndarray, lab: np.ndarray, k: int) -> np.ndarray:
    """Renumber clusters by decreasing mean height, then by x (deterministic names)."""
    keys = []
    for j in range(k):
        m = lab == j
        c = xyz[m].mean(axis=0) if m.any() else np.array([np.inf, 0, -np.inf])
        keys.append((-round(float(c[2]), 2), round(float(c[0]), 2)))
    order = sorted(range(k), key=lambda j: keys[j])
    remap = np.empty(k, int)
    remap[order] = np.arange(k)
    return remap[lab]


def _fit_propagate(xyz: np.ndarray, idx: np.ndarray, fit, config: ElementsConfig) -> np.ndarray:
    sub = idx[_subsample(len(idx), config.max_fit_points, config.seed)]
    lab_sub = fit(xyz[sub])
    if len(sub) == len(idx):
        return lab_sub
    _, j = cKDTree(xyz[sub]).query(xyz[idx], k=1)
    return lab_sub[j]


def _run_recipe(
    xyz: np.ndarray, normals: np.ndarray, recipe: Recipe, config: ElementsConfig
) -> tuple[np.ndarray, list[str]]:
    """Cluster name index per point (into the order clusters were made), -1 none."""
    from sklearn.cluster import AgglomerativeClustering
    from sklearn.mixture import GaussianMixture

    n = len(xyz)
    cluster = np.full(n, -1, np.int32)
    names: list[str] = []
    tree = None
    for i, step in enumerate(recipe.steps):
        entry = f"steps[{i}] ({step.op} {step.name!r})"
        if step.on == "remaining":
            idx = np.flatnonzero(cluster < 0)
        else:
            idx = np.flatnonzero(cluster == names.index(step.on))
        p = step.params
        if step.op == "normal_region":
            tree = tree or cKDTree(xyz)
            dist, seed = tree.query(p["seed_xyz"], k=1)
            if dist > config.seed_max_dist_m:
                raise RecipeError(
                    f"{entry}: seed_xyz {p['seed_xyz']} is {dist:.2f} m from the nearest "
                    f"point (limit {config.seed_max_dist_m} m); pick a point on the cloud"
                )
            if len(idx) == 0 or not np.isin(seed, idx):
                if len(idx) == 0:
                    raise RecipeError(f"{entry}: no points left to grow a region in")
                dist, js = cKDTree(xyz[idx]).query(p["seed_xyz"], k=1)
                if dist > config.seed_max_dist_m:
                    # the clicked point went to another cluster: growing from whatever
                    # point of this step's set lies nearest would segment another surface
                    owner = names[cluster[seed]] if cluster[seed] >= 0 else "remaining"
                    raise RecipeError(
                        f"{entry}: the point nearest seed_xyz {p['seed_xyz']} belongs to "
                        f"cluster {owner!r}, and the nearest point this step may take "
                        f"({step.on}) is {dist:.2f} m away (limit {config.seed_max_dist_m} m); "
                        "pick the seed on a surface no earlier step took, or reorder the steps"
                    )
                seed = idx[js]
            nref = normals[seed]
            cosang = normals[idx] @ nref
            if p["absolute"]:
                cosang = np.abs(cosang)
            ok = idx[cosang >= np.cos(np.radians(p["angle_deg"]))]
            region = _grow(xyz, ok, seed, p["radius_m"])
            names.append(step.name)
            cluster[region] = len(names) - 1
            continue
        k = p["k"] if step.op == "gmm" else p["n"]
        if k > len(idx):
            key = "k" if step.op == "gmm" else "n"
            raise RecipeError(
                f"{entry}: {key}={k} is larger than the {len(idx)} points it clusters"
            )
        if step.op == "gmm":

            def fit(x, p=p, k=k):
                gm = GaussianMixture(
                    k, covariance_type=p["covariance_type"], random_state=p["seed"]
                )
                return gm.fit_predict(x)
        else:

            def fit(x, p=p, k=k):
                return AgglomerativeClustering(n_clusters=k, linkage=p["linkage"]).fit_predict(x)

        lab = _order(xyz[idx], _fit_propagate(xyz, idx, fit, config), k)
        base = len(names)
        names.extend(f"{step.name}.{j}" for j in range(k))
        cluster[idx] = base + lab
    return cluster, names


def _grow(xyz: np.ndarray, candidates: np.ndarray, seed: int, radius_m: float) -> np.ndarray:
    """Points of ``candidates`` connected to ``seed`` through neighbours within radius."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if seed not in set(candidates.tolist()):
        candidates = np.union1d(candidates, [seed])
    pts = xyz[candidates]
    pairs = cKDTree(pts).query_pairs(radius_m, output_type="ndarray")
    m = len(pts)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    _, comp = connected_components(g, directed=False)
    s = int(np.flatnonzero(candidates == seed)[0])
    return candidates[comp == comp[s]]


def _carry_over(
    xyz: np.ndarray,
    labels: np.ndarray,
    elements: list[ElementLabel],
    previous: PreviousLabels,
    config: ElementsConfig,
) -> tuple[np.ndarray, list[ElementLabel], np.ndarray]:
    """Previous labels where the clouds overlap; this run's elsewhere (ids reconciled)."""
    prev_ok = previous.labels >= 0
    out_elements = list(previous.elements)
    by_id = {e.element_id: i for i, e in enumerate(out_elements)}
    dist, j = cKDTree(previous.xyz).query(
        xyz, k=1, distance_upper_bound=config.carry_over_max_dist_m
    )
    near = np.isfinite(dist)
    carried = np.zeros(len(xyz), bool)
    new = np.full(len(xyz), -1, np.int32)
    jj = np.where(near, j, 0)
    carried[near] = True
    new[near] = np.where(prev_ok[jj[near]], previous.labels[jj[near]], -1)
    # this run's elements: the previous element they overlap most, else a new row
    remap = np.full(len(elements) + 1, -1, np.int32)
    for i, e in enumerate(elements):
        m = (labels == i) & near
        votes = new[m]
        votes = votes[votes >= 0]
        if len(votes) and np.bincount(votes).max() > 0.5 * m.sum():
            remap[i] = int(np.bincount(votes).argmax())
        elif e.element_id in by_id:
            remap[i] = by_id[e.element_id]
        else:
            out_elements.append(e)
            by_id[e.element_id] = remap[i] = len(out_elements) - 1
    far = ~near
    new[far] = np.where(labels[far] >= 0, remap[labels[far]], -1)
    return new, out_elements, carried


def element_table(
    xyz: np.ndarray,
    labels: np.ndarray,
    elements: list[ElementLabel],
    axis_xy: np.ndarray,
    *,
    grid_m: float = 0.1,
) -> list[dict]:
    """One row per element: id, name, type, AASHTO number and unit, quantity, bbox, count.

    Quantities: deck/slab area of the top surface in plan (m2 and sq ft, plan extents in
    the bridge frame); girders and railings their extent along ``axis_xy`` (m, ft);
    pier caps, pier walls and abutments their extent across the axis (m, ft); columns 1
    each.
    """
    across = np.array([-axis_xy[1], axis_xy[0]])
    rows = []
    for i, e in enumerate(elements):
        m = labels == i
        pts = xyz[m]
        aashto, _, unit = AASHTO_BY_TYPE.get(e.type, (None, None, None))
        row = {
            "element_index": i,
            "element_id": e.element_id,
            "name": e.name,
            "type": e.type,
            "aashto_element": e.aashto_element if e.aashto_element is not None else aashto,
            "unit": unit,
            "quantity": None,
            "quantity_metric": None,
            "metric_unit": None,
            "point_count": int(m.sum()),
        }
        lo = pts.min(axis=0) if len(pts) else np.full(3, np.nan)
        hi = pts.max(axis=0) if len(pts) else np.full(3, np.nan)
        for ax, a, b in zip("xyz", lo, hi, strict=True):
            row[f"bbox_min_{ax}_m"], row[f"bbox_max_{ax}_m"] = float(a), float(b)
        if len(pts) >= 3:
            s, t = pts[:, :2] @ axis_xy, pts[:, :2] @ across
            ext_s = float(np.percentile(s, 99.9) - np.percentile(s, 0.1))
            ext_t = float(np.percentile(t, 99.9) - np.percentile(t, 0.1))
            if unit == "sq ft":
                area = ext_s * ext_t
                row.update(
                    quantity=round(area * FT_PER_M**2, 1),
                    quantity_metric=round(area, 3),
                    metric_unit="m2",
                )
            elif unit == "ft":
                length = ext_s if e.type in ("girder", "box_girder", "railing") else ext_t
                row.update(
                    quantity=round(length * FT_PER_M, 1),
                    quantity_metric=round(length, 3),
                    metric_unit="m",
                )
            elif unit == "each":
                row.update(quantity=1, quantity_metric=1, metric_unit="each")
        rows.append(row)
    return rows


def segment(
    xyz: np.ndarray,
    normals: np.ndarray,
    *,
    recipe: Recipe | None = None,
    previous: PreviousLabels | None = None,
    config: ElementsConfig | None = None,
) -> Segmentation:
    """Label the points of a bridge cloud with structural elements.

    Parameters
    ----------
    xyz : (n, 3) float
        Points in a metric frame with z up (metres), e.g. the dense stage's local frame.
    normals : (n, 3) float
        Unit outward normals.
    recipe : Recipe, optional
        Steps and label map; wins over the automatic path. Clusters the label map does
        not name are "not bridge".
    previous : PreviousLabels, optional
        The previous inspection's labelled cloud in the same frame; its labels win where
        the clouds overlap (see :func:`previous_in_frame` in ``bridge_pipeline.elements``).
    config : ElementsConfig, optional

    Raises
    ------
    RecipeError
        A bad recipe entry (seed point off the cloud, k larger than the points, ...).
    """
    config = config or ElementsConfig()
    xyz = np.asarray(xyz, float)
    normals = np.asarray(normals, float)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or normals.shape != xyz.shape:
        raise ValueError(f"xyz and normals must both be (n, 3); got {xyz.shape}, {normals.shape}")
    if len(xyz) == 0:
        raise ValueError("the cloud is empty: nothing to segment")
    if recipe is not None:
        cluster, names = _run_recipe(xyz, normals, recipe, config)
        elements: list[ElementLabel] = []
        ids: dict[str, int] = {}
        cmap = np.full(len(names) + 1, -1, np.int32)
        for ci, name in enumerate(names):
            lab = recipe.labels.get(name)
            if lab is None:
                continue
            if lab.element_id not in ids:
                ids[lab.element_id] = len(elements)
                elements.append(lab)
            cmap[ci] = ids[lab.element_id]
        labels = cmap[cluster]
        cls = np.where(labels >= 0, CLASS_BRIDGE_DECK, CLASS_UNCLASSIFIED).astype(np.uint8)
        try:
            axis = estimate_frame(xyz, normals).axis
        except ValueError:
            axis = np.array([1.0, 0.0])
        method = "recipe"
    else:
        labels, cls, elements, frame = auto_segment(xyz, normals)
        axis = frame.axis
        method = "auto"
    share = 0.0
    if previous is not None and len(previous.xyz):
        labels, elements, carried = _carry_over(xyz, labels, elements, previous, config)
        share = float(carried.mean())
        cls = np.where(labels >= 0, CLASS_BRIDGE_DECK, np.where(cls == 17, CLASS_GROUND, cls))
        cls = cls.astype(np.uint8)
    table = element_table(xyz, labels, elements, axis, grid_m=config.grid_m)
    log.info("%s segmentation: %d elements, carry-over %.1f %%", method, len(elements), 100 * share)
    return Segmentation(labels.astype(np.int32), cls, elements, table, method, share)
