"""Segmentation recipes: an ordered list of clustering steps and a label map.

A recipe is the person-editable half of element identification (report section 3.4):
the inspector picks a seed point on the deck, chooses the order of the tools (surface
normal region, Gaussian mixture, agglomerative clustering, normal region again) and
names the clusters they produce. It is kept per bridge as ``elements.yaml``::

    steps:
      - {op: normal_region, name: deck, seed_xyz: [0.0, 0.0, 5.85], angle_deg: 10}
      - {op: gmm, name: part, k: 2, covariance_type: full}
      - {op: agglomerative, name: sup, on: part.0, n: 6, linkage: ward}
      - {op: normal_region, name: pier, on: part.1, seed_xyz: [0, 0, 2], angle_deg: 15}
    labels:
      deck: {element_id: deck, name: Deck, type: deck}
      sup.0: {element_id: girder-1, name: Girder 1, type: girder}

Clusters are named ``<step name>`` (normal region) or ``<step name>.<i>`` (GMM and
agglomerative, numbered by decreasing mean height, then by position along the first
horizontal axis). ``on`` restricts a step to the points of one cluster (which it then
splits) or to ``remaining`` (points no earlier step took; the default).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import yaml

from bridge_pipeline.core.aashto import AASHTO_ELEMENTS

__all__ = [
    "AASHTO_BY_TYPE",
    "ElementLabel",
    "Recipe",
    "RecipeError",
    "Step",
    "load_recipe",
    "parse_recipe",
]

# element type -> (AASHTO element number, name, unit); one table for every stage
AASHTO_BY_TYPE = AASHTO_ELEMENTS

STEP_OPS = ("normal_region", "gmm", "agglomerative")
_COVARIANCE = ("full", "tied", "diag", "spherical")
_LINKAGE = ("ward", "complete", "average", "single")
_STEP_KEYS = {
    "normal_region": {"op", "name", "on", "seed_xyz", "angle_deg", "radius_m", "absolute"},
    "gmm": {"op", "name", "on", "k", "covariance_type", "seed"},
    "agglomerative": {"op", "name", "on", "n", "linkage"},
}


class RecipeError(ValueError):
    """A recipe (or its use on a cloud) is invalid; the message names the bad entry."""


@dataclasses.dataclass(frozen=True)
class Step:
    """One clustering step.

    Attributes
    ----------
    op : {"normal_region", "gmm", "agglomerative"}
    name : str
        Prefix of the clusters this step makes.
    on : str
        ``"remaining"`` or the name of an earlier cluster to split.
    params : dict
        ``seed_xyz`` (3 floats, m, cloud frame), ``angle_deg``, ``radius_m``,
        ``absolute`` for normal_region; ``k``, ``covariance_type``, ``seed`` for gmm;
        ``n``, ``linkage`` for agglomerative.
    """

    op: str
    name: str
    on: str = "remaining"
    params: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ElementLabel:
    """What a person calls a cluster: id, display name, type and AASHTO element."""

    element_id: str
    name: str
    type: str
    aashto_element: int | None = None

    @property
    def unit(self) -> str | None:
        return AASHTO_BY_TYPE.get(self.type, (None, None, None))[2]


@dataclasses.dataclass(frozen=True)
class Recipe:
    """Ordered steps plus the label map from cluster names to elements."""

    steps: tuple[Step, ...]
    labels: dict[str, ElementLabel]
    source: str = "<dict>"

    def to_dict(self) -> dict[str, Any]:
        return {
            "steps": [{"op": s.op, "name": s.name, "on": s.on, **s.params} for s in self.steps],
            "labels": {
                k: {
                    "element_id": v.element_id,
                    "name": v.name,
                    "type": v.type,
                    "aashto_element": v.aashto_element,
                }
                for k, v in self.labels.items()
            },
        }

    @property
    def hash(self) -> str:
        """Short SHA-256 of the canonical recipe (goes into the artefact metadata)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _num(entry: str, key: str, value: Any, *, integer: bool = False, lo: float = 0.0) -> Any:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if integer:
        ok = ok and float(value).is_integer()
    if not ok or value < lo:
        kind = "an integer" if integer else "a number"
        raise RecipeError(f"{entry}: {key} must be {kind} >= {lo:g}, got {value!r}")
    return int(value) if integer else float(value)


def _parse_step(i: int, raw: Any, known: set[str]) -> Step:
    entry = f"steps[{i}]"
    if not isinstance(raw, dict):
        raise RecipeError(f"{entry}: expected a mapping, got {type(raw).__name__}")
    op = raw.get("op")
    if op not in STEP_OPS:
        raise RecipeError(f"{entry}: unknown step {op!r}; choose one of {', '.join(STEP_OPS)}")
    name = raw.get("name", f"{op}{i}")
    entry = f"steps[{i}] ({op} {name!r})"
    if not isinstance(name, str) or not name or "." in name:
        raise RecipeError(f"{entry}: name must be a non-empty string without '.'")
    extra = set(raw) - _STEP_KEYS[op]
    if extra:
        raise RecipeError(
            f"{entry}: unknown key(s) {', '.join(sorted(extra))}; "
            f"allowed: {', '.join(sorted(_STEP_KEYS[op]))}"
        )
    on = raw.get("on", "remaining")
    if on != "remaining" and on not in known:
        raise RecipeError(
            f"{entry}: on={on!r} names no cluster made by an earlier step "
            f"(known: {', '.join(sorted(known)) or 'none'})"
        )
    p: dict[str, Any] = {}
    if op == "normal_region":
        seed = raw.get("seed_xyz")
        if not (isinstance(seed, list | tuple) and len(seed) == 3):
            raise RecipeError(f"{entry}: seed_xyz must be three numbers [x, y, z] in metres")
        p["seed_xyz"] = [_num(entry, "seed_xyz", v, lo=-1e12) for v in seed]
        p["angle_deg"] = _num(entry, "angle_deg", raw.get("angle_deg", 10.0))
        if not 0 < p["angle_deg"] <= 180:
            raise RecipeError(f"{entry}: angle_deg must be in (0, 180], got {p['angle_deg']}")
        p["radius_m"] = _num(entry, "radius_m", raw.get("radius_m", 0.3))
        p["absolute"] = bool(raw.get("absolute", False))
    elif op == "gmm":
        p["k"] = _num(entry, "k", raw.get("k"), integer=True, lo=1)
        cov = raw.get("covariance_type", "full")
        if cov not in _COVARIANCE:
            raise RecipeError(
                f"{entry}: covariance_type {cov!r}; choose one of {', '.join(_COVARIANCE)}"
            )
        p["covariance_type"] = cov
        p["seed"] = _num(entry, "seed", raw.get("seed", 0), integer=True)
    else:
        p["n"] = _num(entry, "n", raw.get("n"), integer=True, lo=1)
        link = raw.get("linkage", "ward")
        if link not in _LINKAGE:
            raise RecipeError(f"{entry}: linkage {link!r}; choose one of {', '.join(_LINKAGE)}")
        p["linkage"] = link
    return Step(op=op, name=name, on=on, params=p)


def _cluster_names(step: Step) -> list[str]:
    if step.op == "normal_region":
        return [step.name]
    n = step.params["k"] if step.op == "gmm" else step.params["n"]
    return [f"{step.name}.{j}" for j in range(n)]


def parse_recipe(data: str | dict[str, Any], *, source: str = "<dict>") -> Recipe:
    """Validate a recipe given as YAML text or a mapping.

    Raises
    ------
    RecipeError
        Naming the bad entry (``steps[2] (gmm 'part'): k must be ...``).
    """
    if isinstance(data, str):
        try:
            data = yaml.safe_load(data)
        except yaml.YAMLError as exc:
            raise RecipeError(f"{source}: not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise RecipeError(f"{source}: a recipe is a mapping with 'steps' and 'labels'")
    unknown = set(data) - {"steps", "labels"}
    if unknown:
        raise RecipeError(f"{source}: unknown top-level key(s) {', '.join(sorted(unknown))}")
    raw_steps = data.get("steps")
    if not isinstance(raw_steps, list) or not raw_steps:
        raise RecipeError(f"{source}: 'steps' must be a non-empty list")
    steps: list[Step] = []
    known: set[str] = set()
    for i, raw in enumerate(raw_steps):
        step = _parse_step(i, raw, known)
        names = _cluster_names(step)
        clash = known.intersection(names)
        if clash:
            raise RecipeError(f"steps[{i}]: cluster name(s) {', '.join(sorted(clash))} reused")
        known.update(names)
        steps.append(step)
    labels: dict[str, ElementLabel] = {}
    raw_labels = data.get("labels") or {}
    if not isinstance(raw_labels, dict):
        raise RecipeError(f"{source}: 'labels' must map cluster names to elements")
    ids: set[str] = set()
    for key, v in raw_labels.items():
        entry = f"labels[{key!r}]"
        if key not in known:
            raise RecipeError(
                f"{entry}: no step makes a cluster of that name "
                f"(clusters: {', '.join(sorted(known))})"
            )
        if not isinstance(v, dict) or "type" not in v:
            raise RecipeError(f"{entry}: expected a mapping with at least 'type'")
        etype = v["type"]
        if etype not in AASHTO_BY_TYPE:
            raise RecipeError(
                f"{entry}: unknown element type {etype!r}; "
                f"choose one of {', '.join(AASHTO_BY_TYPE)}"
            )
        eid = str(v.get("element_id", key))
        aashto = v.get("aashto_element", AASHTO_BY_TYPE[etype][0])
        if aashto is not None:
            aashto = _num(entry, "aashto_element", aashto, integer=True, lo=1)
        labels[str(key)] = ElementLabel(eid, str(v.get("name", eid)), etype, aashto)
        ids.add(eid)
    return Recipe(steps=tuple(steps), labels=labels, source=source)


def load_recipe(path: str | Path) -> Recipe:
    """Read and validate ``elements.yaml``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise RecipeError(f"{path}: cannot read the recipe: {exc}") from exc
    return parse_recipe(text, source=str(path))
