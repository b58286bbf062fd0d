"""Bench: element identification on perturbed synthetic bridges with ground truth.

For each family, the truth surface sample is perturbed (5 mm noise along the normals,
points on hidden faces already dropped by the sampler) and resampled up to ``--points``.
Each cloud is segmented by

* ``auto``: the automatic path (:func:`segment` without a recipe);
* ``recipe``: the report's human-in-the-loop recipe (section 3.4), run through
  ``segment(..., recipe=...)``. The person's two inputs are simulated: the seed clicks are
  taken from the truth (the deck-top point nearest the middle of the deck, and likewise a
  soffit point, a terrain point 10 m beside the bridge and a point on each pier wall's
  face), and the naming of the clusters is an *oracle*: each cluster gets the truth
  element that holds most of its points, or no name ("not bridge") when that element is
  not part of the bridge. Steps and their k / n are a fixed template per family built
  from counts a person sees (spans, girders per span, columns per pier), see
  :func:`recipe_steps`; nothing is tuned on the truth labels;
* ``recipe-gmm``: the same clicks and oracle naming, then one GMM over the rest instead
  of the report's GMM k=2 + agglomerative steps;
* ``gmm`` / ``agglomerative`` / ``normal_region``: one method alone with the same oracle
  naming (a GMM or agglomerative clustering of the whole cloud with one cluster per bridge
  element plus one for the surroundings; the deck normal region alone).

Printed per cloud: one row per truth element with its IoU under every method and the
quantity error of ``auto`` and the recipes; then one row per cloud and method with the point
accuracy (bridge points: predicted element equals the truth element after majority
matching; others: predicted "not bridge") and the run time (for ``recipe`` the run of the
named recipe; the oracle's first, unnamed pass is not timed).
Run: ``nice -n 15 .venv/bin/python bench/bench_elements.py --points 1000000``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchtable import Rows, print_table

from bridge_pipeline.elements import parse_recipe, segment
from bridge_pipeline.synthetic.bridges import build_scene
from bridge_pipeline.synthetic.truth import surface_points

METHODS = ("auto", "recipe", "recipe-gmm", "gmm", "agglomerative", "normal_region")


def _cloud(family: str, seed: int, points: int):
    scene = build_scene(family, np.random.default_rng(seed))
    # the sampler gives about 1e5 points at 100 per m2 on these bridges
    dens = max(100.0, 100.0 * points / 1.0e5)
    sp = surface_points(scene, np.random.default_rng(seed), density_per_m2=dens)
    xyz, nrm, te = sp["xyz_world_m"], sp["normal_world"].astype(float), sp["element_index"]
    if len(xyz) > points:
        k = np.random.default_rng(1).choice(len(xyz), points, replace=False)
        xyz, nrm, te = xyz[k], nrm[k], te[k]
    xyz = xyz + nrm * np.random.default_rng(2).normal(0, 0.005, (len(xyz), 1))
    return scene, xyz, nrm, te


def _click(xyz: np.ndarray, mask: np.ndarray, target: np.ndarray) -> list[float]:
    """The point of ``mask`` nearest ``target``: where a person would click."""
    pts = xyz[mask]
    return pts[np.argmin(((pts - target) ** 2).sum(axis=1))].round(3).tolist()


def _counts(scene) -> dict[str, int]:
    """What a person counts on the bridge: spans, girders per span, columns per pier."""
    p = scene.params
    return {
        "spans": int(p["spans"]),
        "piers": int(p["spans"]) - 1,
        "girders": int(p.get("girders", 0)),
        "columns": int(p.get("columns", 0)),
    }


def recipe_steps(
    scene, xyz: np.ndarray, nrm: np.ndarray, te: np.ndarray, template: str = "report"
) -> list[dict]:
    """The recipe a person builds for this bridge (report section 3.4).

    Fixed template per family; only the clicks (seed points) and the counts change.

    * ``deck``: normal region from a click on the deck top (10 degrees);
    * ``soffit``: normal region from a click on the deck underside (10 degrees, 0.5 m
      neighbourhood so that it reaches across the girders and diaphragms);
    * ``ground``: normal region from a click on the terrain beside the bridge (30 degrees,
      1 m: the surroundings are sampled sparser);
    * slab bridges: ``pier<i>``, one normal region per pier wall from a click on its face
      (any orientation, ``absolute``: the wall stands alone once deck, soffit and ground
      are taken);
    * ``part``: GMM with k=2 over the rest (superstructure vs substructure, full
      covariance);
    * ``sup``: agglomerative (Ward) on ``part.0`` (the higher part), n = the elements of
      the superstructure a person counts (railings, girders of every span, diaphragm
      lines; for slab bridges the railings and the slab edges);
    * ``sub``: agglomerative (Ward) on ``part.1``, n = pier caps and columns, abutments
      and the four wing walls.

    ``template="clicks+gmm"`` keeps the clicks and replaces ``part``, ``sup`` and ``sub``
    by one GMM (full covariance) with a component per remaining element plus one for
    the surroundings (the report lets the user change the order of the tools).
    """
    c = _counts(scene)
    ids = [e.element_id for e in scene.elements]
    deck_i = 0
    top = (te == deck_i) & (nrm[:, 2] > 0.9)
    mid = np.median(xyz[top], axis=0)
    under = (te == deck_i) & (nrm[:, 2] < -0.9)
    across = scene.bridge_from_world[1]  # bridge y axis in the world frame
    beside = mid + 10.0 * across
    beside[2] = 0.0
    terrain = (te == ids.index("ground")) & (nrm[:, 2] > 0.9)
    steps: list[dict] = [
        {"op": "normal_region", "name": "deck", "seed_xyz": _click(xyz, top, mid)},
        {
            "op": "normal_region",
            "name": "soffit",
            "seed_xyz": _click(xyz, under, np.median(xyz[under], axis=0)),
            "radius_m": 0.5,
        },
        {
            "op": "normal_region",
            "name": "ground",
            "seed_xyz": _click(xyz, terrain, beside),
            "angle_deg": 30,
            "radius_m": 1.0,
        },
    ]
    if scene.family == "slab":
        axis = scene.bridge_from_world[0]
        for pi in range(c["piers"]):
            face = (te == ids.index(f"pier-{pi + 1}-wall")) & (np.abs(nrm @ axis) > 0.9)
            steps.append(
                {
                    "op": "normal_region",
                    "name": f"pier{pi + 1}",
                    "seed_xyz": _click(xyz, face, np.median(xyz[face], axis=0)),
                    "angle_deg": 90,
                    "absolute": True,
                }
            )
        n_sup = 2 + 1
        n_sub = 2 + 4
    else:
        n_sup = 2 + c["girders"] * c["spans"] + c["spans"] + 1
        n_sub = c["piers"] * (1 + c["columns"]) + 2 + 4
    if template == "clicks+gmm":
        # the same clicks, then one GMM over the rest: a component per element left
        # (the superstructure's and the substructure's) plus one for the surroundings
        return [*steps, {"op": "gmm", "name": "rest", "k": n_sup + n_sub + 1}]
    steps += [
        {"op": "gmm", "name": "part", "k": 2, "covariance_type": "full"},
        {"op": "agglomerative", "name": "sup", "on": "part.0", "n": n_sup, "linkage": "ward"},
        {"op": "agglomerative", "name": "sub", "on": "part.1", "n": n_sub, "linkage": "ward"},
    ]
    return steps


def single_method_steps(method: str, scene, xyz, nrm, te) -> list[dict]:
    """One method alone: a cluster per bridge element plus one for the surroundings."""
    k = sum(e.is_bridge for e in scene.elements if (te == scene.elements.index(e)).any()) + 1
    if method == "gmm":
        return [{"op": "gmm", "name": "c", "k": k, "covariance_type": "full"}]
    if method == "agglomerative":
        return [{"op": "agglomerative", "name": "c", "n": k, "linkage": "ward"}]
    return recipe_steps(scene, xyz, nrm, te)[:1]  # normal region: the deck click only


def _clusters(steps: list[dict]) -> list[str]:
    out = []
    for s in steps:
        if s["op"] == "normal_region":
            out.append(s["name"])
        else:
            out += [f"{s['name']}.{j}" for j in range(s.get("k", s.get("n", 0)))]
    return out


def run_recipe_with_oracle(scene, xyz, nrm, te, steps: list[dict]):
    """Run ``steps`` through :func:`segment`, name the clusters by the truth, run again.

    The first pass names every cluster after itself (what a person sees: one colour per
    cluster); the oracle then gives each cluster the truth element holding most of its
    points, or no name when that element is not part of the bridge. The second pass is the
    named recipe, as a person would save it; its segmentation and time are returned.
    """
    names = _clusters(steps)
    probe = parse_recipe(
        {"steps": steps, "labels": {n: {"element_id": n, "type": "deck"} for n in names}}
    )
    seg0 = segment(xyz, nrm, recipe=probe)
    labels = {}
    for i, e in enumerate(seg0.elements):
        m = seg0.labels == i
        if not m.any():
            continue
        t = scene.elements[int(np.bincount(te[m]).argmax())]
        if t.is_bridge:
            labels[e.element_id] = {"element_id": t.element_id, "name": t.name, "type": t.type}
    recipe = parse_recipe({"steps": steps, "labels": labels})
    t0 = time.perf_counter()
    seg = segment(xyz, nrm, recipe=recipe)
    return seg, time.perf_counter() - t0


def _score(scene, te, seg):
    """Point accuracy, predicted truth index per point, truth index per element."""
    is_bridge = np.array([e.is_bridge for e in scene.elements])[te]
    mapped = np.full(len(seg.elements), -2)
    for i in range(len(seg.elements)):
        m = seg.labels == i
        mapped[i] = np.bincount(te[m]).argmax() if m.any() else -2
    pred = np.where(seg.labels >= 0, mapped[np.maximum(seg.labels, 0)], -1)
    acc = float(np.where(is_bridge, pred == te, seg.labels < 0).mean())
    return acc, pred, mapped


def _true_quantity(e) -> float | None:
    if e.type in ("deck", "slab"):
        return sum(s.area_m2 for s in e.surfaces if s.role == "top")
    return 1.0 if e.type == "column" else (e.length_m or None)


def _qty_err(seg, mapped, ti: int, qt: float | None) -> float:
    rows = [r for i, r in enumerate(seg.table) if mapped[i] == ti]
    got = rows[0]["quantity_metric"] if rows else None
    return abs(got - qt) / qt * 100 if (got is not None and qt) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=300_000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 7])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    args = ap.parse_args()
    print(f"cores available: {len(os.sched_getaffinity(0))}")
    summary = Rows()
    for family in ("girder", "slab"):
        for seed in args.seeds:
            scene, xyz, nrm, te = _cloud(family, seed, args.points)
            segs, acc, secs = {}, {}, {}
            for method in args.methods:
                if method == "auto":
                    t0 = time.perf_counter()
                    seg = segment(xyz, nrm)
                    dt = time.perf_counter() - t0
                else:
                    if method.startswith("recipe"):
                        template = "report" if method == "recipe" else "clicks+gmm"
                        steps = recipe_steps(scene, xyz, nrm, te, template)
                    else:
                        steps = single_method_steps(method, scene, xyz, nrm, te)
                    seg, dt = run_recipe_with_oracle(scene, xyz, nrm, te, steps)
                segs[method] = (seg, *_score(scene, te, seg)[1:])
                acc[method], secs[method] = _score(scene, te, seg)[0], dt
                summary.append(
                    {
                        "cloud": f"{family} {seed}",
                        "points": len(xyz),
                        "method": method,
                        "accuracy %": round(100 * acc[method], 2),
                        "seconds": round(dt, 1),
                    }
                )
            print(f"\n{family} seed {seed}: {len(xyz)} points; IoU per truth element")
            rows = []
            for ti, e in enumerate(scene.elements):
                if not e.is_bridge:
                    continue
                t_m = te == ti
                row = {"truth element": e.element_id, "points": int(t_m.sum())}
                for method, (_seg, pred, _mapped) in segs.items():
                    p_m = pred == ti
                    row[f"IoU {method}"] = round((t_m & p_m).sum() / max(1, (t_m | p_m).sum()), 3)
                qt = _true_quantity(e)
                row["qty truth"] = round(qt, 2) if qt else ""
                for method in ("auto", "recipe", "recipe-gmm"):
                    if method in segs:
                        seg, _, mapped = segs[method]
                        row[f"qty err % {method}"] = round(_qty_err(seg, mapped, ti, qt), 2)
                rows.append(row)
            rows.append(
                {
                    "truth element": "accuracy %",
                    **{f"IoU {m}": round(100 * a, 2) for m, a in acc.items()},
                }
            )
            print_table(rows)
    print("\nper cloud and method")
    print_table(summary)


if __name__ == "__main__":
    main()
