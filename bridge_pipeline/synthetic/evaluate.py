"""Score an inspection's damage record against the ground truth of a synthetic flight.

What a bridge owner receives is the record at the end of the chain (damage cubes, the
element condition record, the tracking against the previous inspection), so this module
scores exactly that, read back from the store folders the pipeline wrote, against the
upload's ``_truth/`` folder (:mod:`bridge_pipeline.synthetic.truth`).

The frame. The record is in a projected CRS; the truth in its world frame (the CRS minus
``frame.origin_projected_m``). The reconstructed camera centres are fitted to the true
ones by a similarity (:func:`fit_to_truth`), so that a GPS bias common to the flight does
not count against the record; the fit's residuals are reported, and a model that does not
fit its own cameras shows there (and, through it, in every figure below).

The figures (:func:`score_inspection`), each over what it names:

- ``precision``: damage cubes *on* a truth defect / damage cubes. A cube is on truth
  defect T when at least half of its polyline (resampled every 1 cm, mapped through the
  fit) lies within :data:`MATCH_TOLERANCE_M` of T's geometry: a crack's centre lines, an
  area defect's outline and inside. Each cube is assigned the truth defect it overlaps
  most.
- ``recall``: truth defects with at least one cube on them / truth defects of the date.
  ``recall_resolvable``: the same over the *resolvable* ones: a crack whose widest point
  is at least :data:`RESOLVE_FRACTION` of the ground sample distance (depth / focal,
  along the optical axis) in at least two photos that show it (>= :data:`MIN_VIEW_PX`
  mask pixels); an area defect shown by at least two photos with >= :data:`MIN_AREA_PX`
  mask pixels.
- ``element_right``: cubes on a truth defect whose element is the truth's element. The
  pipeline names its own elements; each is identified with the truth element most of its
  labelled points (``element_labels``) lie on. A cube without an element is wrong.
- ``aashto_right``: cubes on a truth defect with the truth's AASHTO defect number (or one
  the truth also lists: a spall with exposed rebar is 1080 and 1090).
- ``cs_right``: cubes on a truth defect with the truth's condition state.
- ``cs_quantity_within``: element-defect rows of the truth (every truth element with an
  NBE number and a defect) whose CS2-CS4 quantities the record gives within
  :data:`QUANTITY_TOLERANCE` (sum of absolute differences over the truth's CS2-CS4 sum).
  The truth's quantities follow the record's own rule
  (:func:`bridge_pipeline.cubes.conditions.defect_quantity`) on the true geometry.
- ``elements_found``: of the truth elements that carry a defect on the date, the share
  that some element the record names is identified with (as for ``element_right``);
  ``elements_missed`` lists the others. It measures the element stage on the pipeline's
  own cloud whatever the detector found.

Tracking (:func:`score_tracking`), for a later date against the earlier one: a matched
pair (a cube with a ``previous_defect_key``) is *right* when both cubes are on the same
truth defect and *mistracked* when they are on two different ones. ``tracked`` is the
share of the truth defects present on both dates, and found on both, that have a right
pair; ``false_not_found`` the share of the earlier date's cubes on a truth defect that the
later record lists as "not found again" although the defect is still there (a synthetic
defect never disappears).

Pure domain code: nothing here imports dagster.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from bridge_pipeline.cubes.geometry import inside_polygon_2d

__all__ = [
    "MATCH_TOLERANCE_M",
    "InspectionScore",
    "Record",
    "Truth",
    "TruthDefect",
    "fit_to_truth",
    "load_truth",
    "read_record",
    "score_inspection",
    "score_tracking",
]

MATCH_TOLERANCE_M = 0.10
RESOLVE_FRACTION = 0.5
MIN_VIEW_PX = 20
MIN_AREA_PX = 64
QUANTITY_TOLERANCE = 0.20
_SAMPLE_M = 0.01
_CRACK_SAMPLE_M = 0.005
_ELEMENT_SAMPLES = 200_000
_ELEMENT_NEAR_M = 0.20
_AREA_KINDS = ("pattern_cracking", "spall")


# ------------------------------------------------------------------- the truth


@dataclasses.dataclass(frozen=True)
class TruthDefect:
    """One truth defect at one date, with its geometry sampled in the world frame."""

    defect_id: str
    kind: str
    aashto_defects: tuple[int, ...]
    condition_state: int
    element_id: str
    samples: np.ndarray
    length_m: float
    area_m2: float
    max_width_mm: float
    resolvable: bool
    n_views: int

    @property
    def crack(self) -> bool:
        return self.kind == "crack"


@dataclasses.dataclass(frozen=True)
class TruthElement:
    element_id: str
    type: str
    aashto_element: int | None
    unit: str
    quantity: float
    axis: np.ndarray | None


@dataclasses.dataclass(frozen=True)
class Truth:
    """The truth of one upload: defects, bridge elements, true camera centres."""

    date: str
    epsg: int
    origin_crs_m: np.ndarray
    defects: list[TruthDefect]
    elements: dict[str, TruthElement]
    element_samples: np.ndarray
    element_sample_ids: np.ndarray
    camera_centres_world: dict[str, np.ndarray]


def _read_json(path: Path) -> Any:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def _densify(polyline: np.ndarray, step: float) -> np.ndarray:
    p = np.asarray(polyline, float).reshape(-1, 3)
    if len(p) < 2:
        return p
    out = [p[:1]]
    for a, b in itertools.pairwise(p):
        n = max(1, math.ceil(np.linalg.norm(b - a) / step))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out)


def _plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.asarray(normal, float)
    n = n / (np.linalg.norm(n) or 1.0)
    ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(n, ref)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def _polygon_samples(polygon: np.ndarray, normal: np.ndarray, step: float) -> np.ndarray:
    """The outline every ``step`` and a ``step`` grid inside it, in its plane."""
    poly = np.asarray(polygon, float).reshape(-1, 3)
    outline = _densify(np.vstack([poly, poly[:1]]), step)
    u, v = _plane_basis(normal)
    c = poly.mean(axis=0)
    uv = np.stack([(poly - c) @ u, (poly - c) @ v], axis=1)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    gu, gv = np.meshgrid(np.arange(lo[0], hi[0] + step, step), np.arange(lo[1], hi[1] + step, step))
    grid = np.stack([gu.ravel(), gv.ravel()], axis=1)
    grid = grid[inside_polygon_2d(grid, uv)]
    inside = c + grid[:, :1] * u + grid[:, 1:] * v
    return np.concatenate([outline, inside])


def _intrinsics(truth_dir: Path) -> dict[int, float]:
    """Camera id to focal length (px) from the truth's COLMAP ``cameras.txt``."""
    focal = {}
    for line in (truth_dir / "colmap" / "cameras.txt").read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            f = line.split()
            focal[int(f[0])] = float(f[4])
    return focal


def _views(defect: Mapping, cameras: Sequence[Mapping], focal: Mapping[int, float]) -> int:
    """Photos that resolve ``defect`` (see the module docstring)."""
    did = defect["defect_id"]
    if defect["kind"] != "crack":
        return sum(1 for c in cameras if c.get("visible_defects", {}).get(did, 0) >= MIN_AREA_PX)
    best, where = -1.0, None
    for line, widths in zip(defect["polylines_world_m"], defect["widths_mm"], strict=True):
        if widths:
            i = int(np.argmax(widths))
            if widths[i] > best:
                best, where = float(widths[i]), np.asarray(line[i], float)
    if where is None:
        return 0
    n = 0
    for c in cameras:
        if c.get("visible_defects", {}).get(did, 0) < MIN_VIEW_PX:
            continue
        pose = c["cam_from_world"]
        depth = (np.asarray(pose["rotation_matrix"]) @ where + np.asarray(pose["translation"]))[2]
        gsd_mm = 1000.0 * depth / focal[int(c.get("camera_id", 1))]
        if depth > 0 and best >= RESOLVE_FRACTION * gsd_mm:
            n += 1
    return n


def _defect_samples(d: Mapping) -> np.ndarray:
    if d["kind"] in _AREA_KINDS and d.get("polygon_world_m"):
        return _polygon_samples(d["polygon_world_m"], d["surface_normal_world"], _SAMPLE_M)
    return np.concatenate([_densify(p, _CRACK_SAMPLE_M) for p in d["polylines_world_m"]])


def _mesh_samples(mesh: Mapping, n: int, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    v = np.asarray(mesh["vertices_world_m"], float)
    t = v[np.asarray(mesh["triangles"], int)]
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    if area.sum() <= 0:
        return np.zeros((0, 3)), 0.0
    pick = rng.choice(len(t), n, p=area / area.sum())
    a, b = rng.random((2, n))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    tt = t[pick]
    pts = tt[:, 0] + a[:, None] * (tt[:, 1] - tt[:, 0]) + b[:, None] * (tt[:, 2] - tt[:, 0])
    return pts, float(area.sum())


def _long_axis(vertices: np.ndarray) -> np.ndarray:
    """The grid axis of the larger plan extent (the record's rule for "ft" elements)."""
    ext = np.ptp(vertices[:, :2], axis=0)
    return np.array([1.0, 0.0, 0.0]) if ext[0] >= ext[1] else np.array([0.0, 1.0, 0.0])


def load_truth(upload: str | Path) -> Truth:
    """Read ``<upload>/_truth``: defects (with resolvability), bridge elements, cameras."""
    truth_dir = Path(upload) / "_truth"
    meta = _read_json(truth_dir / "truth.json")
    cameras = _read_json(truth_dir / "cameras.json")
    focal = _intrinsics(truth_dir)
    defects = []
    for d in _read_json(truth_dir / "defects.json"):
        views = _views(d, cameras, focal)
        codes = (int(d["aashto_defect"]), *(int(x) for x in d.get("aashto_defects_also") or ()))
        defects.append(
            TruthDefect(
                defect_id=d["defect_id"],
                kind=d["kind"],
                aashto_defects=codes,
                condition_state=int(d["condition_state"]),
                element_id=d["element_id"],
                samples=_defect_samples(d),
                length_m=float(d.get("length_m") or math.nan),
                area_m2=float(d.get("area_m2") or math.nan),
                max_width_mm=float(d.get("max_width_mm") or math.nan),
                resolvable=views >= 2,
                n_views=views,
            )
        )
    rng = np.random.default_rng(0)
    bridge = [e for e in _read_json(truth_dir / "elements.json") if e.get("is_bridge")]
    areas = []
    for e in bridge:
        _, a = _mesh_samples(e["mesh"], 1, rng)
        areas.append(a)
    total = sum(areas) or 1.0
    elements, samples, ids = {}, [], []
    for e, a in zip(bridge, areas, strict=True):
        v = np.asarray(e["mesh"]["vertices_world_m"], float)
        q = e.get("quantity") or {}
        unit = q.get("unit") or ""
        elements[e["element_id"]] = TruthElement(
            element_id=e["element_id"],
            type=e["type"],
            aashto_element=e.get("aashto_element"),
            unit=unit,
            quantity=float(q.get("value") or math.nan),
            axis=_long_axis(v) if unit == "ft" else None,
        )
        pts, _ = _mesh_samples(e["mesh"], max(200, int(_ELEMENT_SAMPLES * a / total)), rng)
        samples.append(pts)
        ids.extend([e["element_id"]] * len(pts))
    return Truth(
        date=meta["date"],
        epsg=int(meta["frame"]["epsg"]),
        origin_crs_m=np.asarray(meta["frame"]["origin_projected_m"], float),
        defects=defects,
        elements=elements,
        element_samples=np.concatenate(samples) if samples else np.zeros((0, 3)),
        element_sample_ids=np.asarray(ids, dtype=object),
        camera_centres_world={
            c["name"]: np.asarray(c["projection_center_world_m"], float) for c in cameras
        },
    )


# ------------------------------------------------------------------- the record


@dataclasses.dataclass(frozen=True)
class Record:
    """What the pipeline delivered for one inspection, read from its store folder."""

    cubes: pd.DataFrame
    conditions: pd.DataFrame
    not_found_again: list[dict]
    candidates: int
    camera_centres_crs: dict[str, np.ndarray]
    element_points_crs: np.ndarray | None
    element_point_ids: np.ndarray | None
    summary: dict


def _cameras_crs(sparse_dir: Path) -> dict[str, np.ndarray]:
    from bridge_pipeline.reconstruction.model import load_sparse_model

    model = load_sparse_model(sparse_dir)
    origin = np.asarray(model.georeference.origin_crs_m, float)
    return {name: c + origin for name, c in model.camera_centres_local().items()}


def _element_points(elements_dir: Path, origin: np.ndarray, per_element: int = 3000):
    from bridge_pipeline.elements.io import read_labelled

    xyz, index = read_labelled(elements_dir)
    table = pd.read_parquet(elements_dir / "elements.parquet")
    names = dict(
        zip(table["element_index"].astype(int), table["element_id"].astype(str), strict=True)
    )
    rng = np.random.default_rng(0)
    keep = []
    for k in np.unique(index):
        if k < 0 or int(k) not in names:
            continue
        idx = np.flatnonzero(index == k)
        keep.append(idx if len(idx) <= per_element else rng.choice(idx, per_element, False))
    if not keep:
        return None, None
    idx = np.concatenate(keep)
    return xyz[idx] + origin, np.array([names[int(k)] for k in index[idx]], dtype=object)


def read_record(inspection_dir: str | Path) -> Record:
    """Read one inspection's record from ``<store>/<bridge>/<date>``.

    Raises
    ------
    FileNotFoundError
        When the inspection has no damage cubes or no sparse model.
    """
    root = Path(inspection_dir)
    cubes_dir = root / "damage_cubes"
    if not (cubes_dir / "_COMPLETE").is_file():
        raise FileNotFoundError(f"{root} has no finished damage_cubes stage")
    summary = _read_json(cubes_dir / "cubes.json")
    cand = root / "mapped_defects" / "candidates.parquet"
    sparse = root / "sparse_reconstruction"
    geo = _read_json(sparse / "georeference.json")
    origin = np.asarray(geo["origin_crs_m"], float)
    elements_dir = root / "element_labels"
    pts, ids = (None, None)
    if (elements_dir / "_COMPLETE").is_file() and (elements_dir / "elements.parquet").is_file():
        pts, ids = _element_points(elements_dir, origin)
    return Record(
        cubes=pd.read_parquet(cubes_dir / "damage_cubes.parquet"),
        conditions=pd.read_parquet(cubes_dir / "element_conditions.parquet"),
        not_found_again=list(summary.get("not_found_again") or []),
        candidates=len(pd.read_parquet(cand, columns=["defect_key"])) if cand.is_file() else 0,
        camera_centres_crs=_cameras_crs(sparse),
        element_points_crs=pts,
        element_point_ids=ids,
        summary=summary,
    )


# ------------------------------------------------------------------- the fit


@dataclasses.dataclass(frozen=True)
class Fit:
    """World-from-CRS similarity fitted on the camera centres, and how well it fits."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    n_cameras: int
    residual_median_m: float
    residual_max_m: float
    georef_error_median_m: float

    def apply(self, xyz_crs: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(xyz_crs, float) @ self.rotation.T + self.translation


def fit_to_truth(record: Record, truth: Truth) -> Fit:
    """Similarity from the record's CRS to the truth's world frame, on camera centres.

    ``georef_error_median_m`` is the median distance between the reconstructed and the
    true camera centres *before* the fit (the record's absolute georeferencing error).

    Raises
    ------
    ValueError
        When fewer than three registered photos have a true camera.
    """
    from bridge_pipeline.reconstruction.georef import weighted_similarity

    names = sorted(set(record.camera_centres_crs) & set(truth.camera_centres_world))
    if len(names) < 3:
        raise ValueError(f"only {len(names)} registered photos have a true camera; need 3")
    src = np.array([record.camera_centres_crs[n] for n in names])
    tgt = np.array([truth.camera_centres_world[n] for n in names])
    origin = src.mean(axis=0)
    sim = weighted_similarity(src - origin, tgt)
    t = sim.translation - sim.scale * sim.rotation @ origin
    res = np.linalg.norm(sim.apply(src - origin) - tgt, axis=1)
    absolute = np.linalg.norm(src - truth.origin_crs_m - tgt, axis=1)
    return Fit(
        scale=float(sim.scale),
        rotation=sim.rotation,
        translation=t,
        n_cameras=len(names),
        residual_median_m=float(np.median(res)),
        residual_max_m=float(res.max()),
        georef_error_median_m=float(np.median(absolute)),
    )


# ------------------------------------------------------------------- scoring


@dataclasses.dataclass(frozen=True)
class InspectionScore:
    """Figures of one inspection (see the module docstring) and the cube assignment."""

    figures: dict[str, Any]
    assignment: dict[str, str | None]
    found: frozenset[str]


def _share(num: int, den: int) -> float:
    return num / den if den else math.nan


def _assign(cubes: pd.DataFrame, truth: Truth, fit: Fit) -> dict[str, str | None]:
    if not truth.defects:
        return {str(k): None for k in cubes["defect_key"]}
    samples = np.concatenate([d.samples for d in truth.defects])
    labels = np.concatenate([np.full(len(d.samples), i) for i, d in enumerate(truth.defects)])
    tree = cKDTree(samples)
    out: dict[str, str | None] = {}
    for key, poly in zip(cubes["defect_key"], cubes["polyline_crs_m"], strict=True):
        pts = np.asarray([np.asarray(p, float) for p in poly]).reshape(-1, 3)
        if len(pts) == 0:
            out[str(key)] = None
            continue
        world = fit.apply(_densify(pts, _SAMPLE_M) if len(pts) > 1 else pts)
        dist, idx = tree.query(world, distance_upper_bound=MATCH_TOLERANCE_M)
        hit = labels[idx[np.isfinite(dist)]]
        counts = Counter(hit.tolist())
        best = counts.most_common(1)
        out[str(key)] = (
            truth.defects[best[0][0]].defect_id if best and best[0][1] >= 0.5 * len(world) else None
        )
    return out


def element_identity(record: Record, truth: Truth, fit: Fit) -> dict[str, str | None]:
    """The pipeline's element ids to the truth element most of their points lie on."""
    if record.element_points_crs is None or len(truth.element_samples) == 0:
        return {}
    tree = cKDTree(truth.element_samples)
    dist, idx = tree.query(
        fit.apply(record.element_points_crs), distance_upper_bound=_ELEMENT_NEAR_M
    )
    out: dict[str, str | None] = {}
    for name in np.unique(record.element_point_ids):
        sel = (record.element_point_ids == name) & np.isfinite(dist)
        votes = Counter(truth.element_sample_ids[idx[sel]].tolist())
        top = votes.most_common(1)
        n = int((record.element_point_ids == name).sum())
        out[str(name)] = top[0][0] if top and top[0][1] >= 0.5 * n else None
    return out


def _truth_quantities(truth: Truth, fit_axis_crs: Any = None) -> dict[tuple[str, int], dict]:
    """Per truth (element, AASHTO defect): CS2-CS4 quantities by the record's rule."""
    from bridge_pipeline.cubes.conditions import defect_quantity
    from bridge_pipeline.cubes.config import CubesConfig

    config = CubesConfig()
    out: dict[tuple[str, int], dict] = defaultdict(lambda: {2: 0.0, 3: 0.0, 4: 0.0})
    for d in truth.defects:
        e = truth.elements.get(d.element_id)
        if e is None or e.aashto_element is None or not e.unit:
            continue
        extent = float(np.ptp(d.samples @ e.axis)) if e.axis is not None else math.nan
        q = defect_quantity(
            e.unit,
            crack=d.crack,
            length_m=d.length_m,
            area_m2=d.area_m2,
            extent_along_axis_m=extent,
            config=config,
        )
        if math.isfinite(q) and d.condition_state >= 2:
            row = out[(d.element_id, d.aashto_defects[0])]
            row[d.condition_state] += q
    # "each" elements are in their worst state once, as the record keeps them
    for (eid, _), row in out.items():
        if truth.elements[eid].unit == "each":
            worst = max(k for k in (2, 3, 4) if row[k] > 0)
            for k in (2, 3, 4):
                row[k] = 1.0 if k == worst else 0.0
    return dict(out)


def _record_quantities(conditions: pd.DataFrame, identity: Mapping[str, str | None]):
    out: dict[tuple[str, int], dict] = defaultdict(lambda: {2: 0.0, 3: 0.0, 4: 0.0})
    if conditions.empty:
        return out
    rows = conditions[conditions["aashto_defect"].notna()]
    for _, r in rows.iterrows():
        eid = identity.get(str(r["element_id"]))
        if eid is None:
            continue
        row = out[(eid, int(r["aashto_defect"]))]
        for k in (2, 3, 4):
            v = r[f"cs{k}_quantity"]
            row[k] += float(v) if pd.notna(v) else 0.0
    return out


def _quantity_figures(truth: Truth, record: Record, identity) -> dict[str, Any]:
    true_q = _truth_quantities(truth)
    rec_q = _record_quantities(record.conditions, identity)
    errors = []
    for key, t in true_q.items():
        r = rec_q.get(key, {2: 0.0, 3: 0.0, 4: 0.0})
        den = sum(t.values())
        if den > 0:
            errors.append(sum(abs(r[k] - t[k]) for k in (2, 3, 4)) / den)
    spurious = sum(1 for k, r in rec_q.items() if k not in true_q and sum(r.values()) > 0)
    return {
        "cs_rows": len(errors),
        "cs_quantity_within": _share(sum(e <= QUANTITY_TOLERANCE for e in errors), len(errors)),
        "cs_quantity_error_median": float(np.median(errors)) if errors else math.nan,
        "cs_rows_spurious": spurious,
    }


def _elements_found(truth: Truth, identity: Mapping[str, str | None]) -> dict[str, Any]:
    carrying = {d.element_id for d in truth.defects}
    named = {v for v in identity.values() if v}
    return {
        "elements_with_defects": len(carrying),
        "elements_found": _share(len(carrying & named), len(carrying)),
        "elements_missed": sorted(carrying - named),
    }


def score_inspection(record: Record, truth: Truth, fit: Fit | None = None) -> InspectionScore:
    """Score one inspection's record against its truth (see the module docstring)."""
    fit = fit or fit_to_truth(record, truth)
    cubes = record.cubes
    assignment = _assign(cubes, truth, fit)
    by_id = {d.defect_id: d for d in truth.defects}
    identity = element_identity(record, truth, fit)
    on = [(r, by_id[assignment[str(r.defect_key)]]) for r in cubes.itertuples()
          if assignment.get(str(r.defect_key))]  # fmt: skip
    found = frozenset(d.defect_id for _, d in on)
    resolvable = [d for d in truth.defects if d.resolvable]
    found_resolvable = found & {d.defect_id for d in resolvable}
    element_ok = sum(1 for r, d in on if identity.get(str(r.element_id or "")) == d.element_id)
    aashto_ok = sum(1 for r, d in on if int(r.aashto_defect) in d.aashto_defects)
    cs_ok = sum(1 for r, d in on if int(r.condition_state) == d.condition_state)
    width_err = [
        abs(float(r.max_width_mm) - d.max_width_mm)
        for r, d in on
        if d.crack and pd.notna(r.max_width_mm) and math.isfinite(d.max_width_mm)
    ]
    figures = {
        "date": truth.date,
        "cubes": len(cubes),
        "candidates": record.candidates,
        "truth": len(truth.defects),
        "resolvable": len(resolvable),
        "precision": _share(len(on), len(cubes)),
        "recall": _share(len(found), len(truth.defects)),
        "recall_resolvable": _share(len(found_resolvable), len(resolvable)),
        "element_right": _share(element_ok, len(on)),
        "aashto_right": _share(aashto_ok, len(on)),
        "cs_right": _share(cs_ok, len(on)),
        **_quantity_figures(truth, record, identity),
        "elements_named": sum(1 for v in identity.values() if v),
        # the truth elements that carry a defect on this date, and the share of them the
        # record names (some pipeline element identified with each): whatever the detector
        **_elements_found(truth, identity),
        "cubes_on_element": int((cubes["element_id"].fillna("").astype(str) != "").sum()),
        "width_error_mm": float(np.median(width_err)) if width_err else math.nan,
        "camera_fit_m": fit.residual_median_m,
        "camera_fit_max_m": fit.residual_max_m,
        "georef_error_m": fit.georef_error_median_m,
        "fit_scale": fit.scale,
    }
    return InspectionScore(figures=figures, assignment=assignment, found=found)


def score_tracking(
    earlier: InspectionScore,
    later: InspectionScore,
    later_record: Record,
    earlier_truth: Truth,
    later_truth: Truth,
) -> dict[str, Any]:
    """Tracking figures of ``later`` against ``earlier`` (see the module docstring)."""
    right, wrong, false_pairs = set(), 0, 0
    for r in later_record.cubes.itertuples():
        prev = r.previous_defect_key
        if not isinstance(prev, str) or not prev:
            continue
        a = earlier.assignment.get(prev)
        b = later.assignment.get(str(r.defect_key))
        if a and b and a == b:
            right.add(a)
        elif a and b:
            wrong += 1
        else:
            false_pairs += 1
    both = {d.defect_id for d in earlier_truth.defects} & {d.defect_id for d in later_truth.defects}
    found_both = both & earlier.found & later.found
    earlier_true = [k for k, v in earlier.assignment.items() if v in both]
    lost = [
        e["defect_key"]
        for e in later_record.not_found_again
        if earlier.assignment.get(str(e.get("defect_key"))) in both
    ]
    return {
        "present_both": len(both),
        "found_both": len(found_both),
        "tracked": _share(len(right & found_both), len(found_both)),
        "tracked_of_present": _share(len(right & both), len(both)),
        "mistracked": wrong,
        "false_pairs": false_pairs,
        "false_not_found": _share(len(lost), len(earlier_true)),
    }
