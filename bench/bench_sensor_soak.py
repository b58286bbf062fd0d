"""Benchmark: sensor ticks over a landing zone with hostile uploads in it.

Lays out UPLOADS uploads (2 small photos each), HOSTILE of them hostile (every kind the
sensor must refuse, bridge_pipeline_tests/fixtures/hostile.py, cycled), on a real
(SQLite) Dagster instance, and runs ``flight_upload_sensor`` tick after tick until it is
quiet. Prints each tick's time, runs requested and uploads refused, and the slowest tick
against the 2 s floor. (The soak test checks the outcomes; this script times them.)

    .venv/bin/python bench/bench_sensor_soak.py [--uploads 200] [--hostile 20]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--uploads", type=int, default=200)
    ap.add_argument("--hostile", type=int, default=20)
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    os.environ["DAGSTER_HOME"] = str(tmp / "home")
    (tmp / "home").mkdir()
    shutil.copy(ROOT / "dagster.yaml", tmp / "home" / "dagster.yaml")

    from dagster import DagsterInstance, build_sensor_context

    import bridge_pipeline.definitions  # noqa: F401  (the code location loads it all first)
    from bridge_pipeline.orchestration.resources import LandingZone
    from bridge_pipeline.orchestration.sensors import flight_upload_sensor
    from bridge_pipeline_tests.factories import make_upload
    from bridge_pipeline_tests.fixtures.hostile import CASES, build_case, outside_world

    outside = outside_world(tmp)
    landing = tmp / "landing"
    kinds = [c for c in CASES if c.refused_by == "sensor"]
    for i in range(args.hostile):
        c = kinds[i % len(kinds)]
        build_case(
            c, landing, outside, f"HOSTILE-{i:02d}", f"2025-{1 + i % 12:02d}-{1 + i % 28:02d}"
        )
    for i in range(args.uploads - args.hostile):
        make_upload(landing, f"BR-{i // 6:03d}", f"2025-{1 + i % 6:02d}-15", n_images=2, seed=i)

    instance = DagsterInstance.get()
    resources = {"landing": LandingZone(root=str(landing))}
    cursor, rows, quiet = None, [], 0
    for n in range(1, 100):
        ctx = build_sensor_context(instance=instance, cursor=cursor, resources=resources)
        t = time.perf_counter()
        res = flight_upload_sensor(ctx)
        sec = time.perf_counter() - t
        for req in res.dynamic_partitions_requests:
            instance.add_dynamic_partitions(req.partitions_def_name, list(req.partition_keys))
        cursor = res.cursor
        refused = res.skip_reason.skip_message.count("refused") if res.skip_reason else 0
        rows.append((n, sec, len(res.run_requests), refused))
        quiet = quiet + 1 if not res.run_requests else 0
        if quiet >= 3 and not json.loads(cursor)["pending"]:
            break
    runs = sum(r[2] for r in rows)
    print(
        f"\nflight_upload_sensor over {args.uploads} uploads, {args.hostile} hostile "
        f"({len(kinds)} kinds)\n"
    )
    print(f"{'tick':>5} {'seconds':>9} {'runs requested':>15}")
    for n, sec, nruns, _ in rows:
        print(f"{n:>5} {sec:>9.3f} {nruns:>15}")
    slowest = max(r[1] for r in rows)
    good = args.uploads - args.hostile
    print(f"\nruns requested: {runs} for {good} good uploads")
    print(
        f"slowest tick {slowest:.3f} s; floor <= 2 s and one run per good upload -> "
        f"{'PASS' if slowest <= 2.0 and runs == good else 'FAIL'}"
    )
    instance.dispose()
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
