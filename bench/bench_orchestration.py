"""Benchmark: orchestration overhead per inspection (time not spent in stage code).

For each inspection run on a Dagster instance, from its event log:

- run wall: first run event (starting) to the run's end event,
- stage code: per step, from STEP_START to the step's first output / materialization
  (the asset function's body; resource set-up and event writing come before and after),
- overhead = run wall - stage code, and its share of the run.

With ``--run`` it first processes the bundled sample flight (both inspections) on a fresh
temporary instance, timing each ``process_upload`` call from outside too (the command's
own set-up: instance, definitions, partition registration), so the overhead includes
everything a user waits for except interpreter start-up and imports. Without it, it reads
the runs already on ``--home`` (default: the project's .dagster_home after ``make demo``).

    .venv/bin/python bench/bench_orchestration.py --run [--work /tmp/bench_orch]
    .venv/bin/python bench/bench_orchestration.py --home .dagster_home
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.benchtable import print_table  # noqa: E402

_END = ("RUN_SUCCESS", "RUN_FAILURE", "PIPELINE_SUCCESS", "PIPELINE_FAILURE")
_BODY_END = ("STEP_OUTPUT", "ASSET_MATERIALIZATION", "STEP_FAILURE")


def run_breakdown(instance, run_id: str) -> dict:
    events = list(instance.all_logs(run_id))
    events = [e for e in events if e.dagster_event is not None]
    ends = [e.timestamp for e in events if e.dagster_event.event_type_value in _END]
    if not ends:
        return {}  # never finished (killed): nothing to measure
    t_start = min(e.timestamp for e in events)
    t_end = max(ends)
    stage = 0.0
    starts: dict[str, float] = {}
    for e in events:
        kind, step = e.dagster_event.event_type_value, e.step_key
        if kind == "STEP_START":
            starts[step] = e.timestamp
        elif kind in _BODY_END and step in starts:
            stage += e.timestamp - starts.pop(step)
    return {"wall": t_end - t_start, "stage": stage}


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--run", action="store_true", help="process the sample flight first")
    ap.add_argument("--work", type=Path, default=Path("/tmp/bench_orch"))
    ap.add_argument("--home", type=Path, default=ROOT / ".dagster_home")
    args = ap.parse_args()

    outer: dict[str, float] = {}
    if args.run:
        from bridge_pipeline.orchestration.commands import SAMPLE_BRIDGE, process_upload
        from bridge_pipeline.synthetic import generate_sample

        home = args.work / "home"
        shutil.rmtree(home, ignore_errors=True)
        shutil.rmtree(args.work / "store", ignore_errors=True)
        home.mkdir(parents=True)
        shutil.copy(ROOT / "dagster.yaml", home / "dagster.yaml")
        os.environ["DAGSTER_HOME"] = str(home)
        landing = Path(os.environ.get("BRIDGE_PIPELINE_LANDING", ROOT / "data" / "landing"))
        uploads = generate_sample(landing, bridge_id=SAMPLE_BRIDGE)
        from dagster import DagsterInstance

        with DagsterInstance.get() as inst:
            for up in sorted(uploads):
                t0 = time.perf_counter()
                summary = process_upload(up, store_root=args.work / "store", instance=inst)
                outer[summary["run_id"]] = time.perf_counter() - t0
        args.home = home

    os.environ["DAGSTER_HOME"] = str(args.home.absolute())
    from dagster import DagsterInstance

    rows = []
    tot = {"wall": 0.0, "stage": 0.0}
    with DagsterInstance.get() as inst:
        for run in reversed(inst.get_runs()):
            if run.job_name != "inspection_job":
                continue
            b = run_breakdown(inst, run.run_id)
            if not b:
                continue
            wall = outer.get(run.run_id, b["wall"])
            over = wall - b["stage"]
            tot["wall"] += wall
            tot["stage"] += b["stage"]
            rows.append(
                {
                    "inspection": run.tags.get("dagster/partition", "?"),
                    "status": run.status.value,
                    "wall s": round(wall, 1),
                    "stage code s": round(b["stage"], 1),
                    "overhead s": round(over, 1),
                    "overhead %": round(100 * over / wall, 1),
                }
            )
    if not rows:
        print(f"no inspection_job runs on {args.home}; run `make demo` or pass --run")
        return 1
    over = tot["wall"] - tot["stage"]
    rows.append(
        {
            "inspection": "all",
            "status": "",
            "wall s": round(tot["wall"], 1),
            "stage code s": round(tot["stage"], 1),
            "overhead s": round(over, 1),
            "overhead %": round(100 * over / tot["wall"], 1),
        }
    )
    print(f"orchestration overhead ({'timed from outside the run' if outer else 'run events'})")
    print_table(rows)
    print("floor: overhead <= 10 % of the demo's total")
    return 0


if __name__ == "__main__":
    sys.exit(main())
