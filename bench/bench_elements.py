"""Bench: element identification on perturbed synthetic bridges with ground truth.

For each family, the truth surface sample is perturbed (5 mm noise along the normals,
points on hidden faces already dropped by the sampler) and resampled up to ``--points``;
prints point accuracy (bridge points: predicted element equals the truth element after
majority matching; others: predicted "not bridge"), per-element IoU, quantity errors and
the run time. Run: ``nice -n 15 .venv/bin/python bench/bench_elements.py --points 1000000``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bridge_pipeline.elements import segment
from bridge_pipeline.synthetic.bridges import build_scene
from bridge_pipeline.synthetic.truth import surface_points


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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=300_000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 7])
    args = ap.parse_args()
    print(f"cores available: {len(os.sched_getaffinity(0))}")
    for family in ("girder", "slab"):
        for seed in args.seeds:
            scene, xyz, nrm, te = _cloud(family, seed, args.points)
            t0 = time.perf_counter()
            seg = segment(xyz, nrm)
            dt = time.perf_counter() - t0
            is_bridge = np.array([e.is_bridge for e in scene.elements])[te]
            mapped = np.full(len(seg.elements), -2)
            for i in range(len(seg.elements)):
                m = seg.labels == i
                mapped[i] = np.bincount(te[m]).argmax() if m.any() else -2
            pred = np.where(seg.labels >= 0, mapped[np.maximum(seg.labels, 0)], -1)
            acc = np.where(is_bridge, pred == te, seg.labels < 0).mean()
            print(f"\n{family} seed {seed}: {len(xyz)} points, {dt:.1f} s, accuracy {acc:.4%}")
            head = ("truth element", "IoU", "qty truth", "qty got", "err %")
            print(f"{head[0]:20s} {head[1]:>6s} {head[2]:>10s} {head[3]:>10s} {head[4]:>6s}")
            for ti, e in enumerate(scene.elements):
                if not e.is_bridge:
                    continue
                t_m, p_m = te == ti, pred == ti
                iou = (t_m & p_m).sum() / max(1, (t_m | p_m).sum())
                rows = [r for i, r in enumerate(seg.table) if mapped[i] == ti]
                qt = 1.0 if e.type == "column" else (e.length_m or None)
                if e.type in ("deck", "slab"):
                    qt = sum(s.area_m2 for s in e.surfaces if s.role == "top")
                got = rows[0]["quantity_metric"] if rows else None
                err = abs(got - qt) / qt * 100 if (got is not None and qt) else float("nan")
                print(f"{e.element_id:20s} {iou:6.3f} {qt or 0:10.2f} {got or 0:10.2f} {err:6.1f}")


if __name__ == "__main__":
    main()
