"""Benchmark: the stale scan with a statewide registry.

Registers BRIDGES x DATES partition keys on a real (SQLite) Dagster instance, of which
INSPECTIONS are real: each real inspection gets one materialization of every stage of
the inspection job, with the data versions Dagster would record (code version plus the
inputs' versions), written as runless materialization events. Then it times
:func:`bridge_pipeline.orchestration.staleness.scan_stale`:

- with the current code: nothing is stale,
- with a new code version of dense reconstruction: dense and everything after it, for
  every real inspection,

and, side by side on the same instance, Dagster's own stale-status resolver
(``CachingStaleStatusResolver``, what the UI's "stale" badge uses) over a sample of the
real inspections, scaled to all of them. Prints a table.

    .venv/bin/python bench/bench_stale.py [--bridges 1000] [--dates 200] [--inspections 2000]
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.benchtable import Rows, print_table  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bridges", type=int, default=1000)
    ap.add_argument("--dates", type=int, default=200)
    ap.add_argument("--inspections", type=int, default=2000)
    ap.add_argument("--resolver-sample", type=int, default=50)
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench_stale_"))
    os.environ["DAGSTER_HOME"] = str(tmp / "home")
    (tmp / "home").mkdir()
    shutil.copy(ROOT / "dagster.yaml", tmp / "home" / "dagster.yaml")

    from dagster import AssetKey, AssetMaterialization, DagsterInstance, Definitions
    from dagster._core.events import DagsterEventType

    from bridge_pipeline.definitions import build_definitions
    from bridge_pipeline.orchestration.jobs import inspection_targets, previous_inspection_deps
    from bridge_pipeline.orchestration.staleness import (
        DATA_VERSION_TAG,
        INITIAL_INPUT_VERSION,
        ingest_data_version,
        logical_data_version,
        scan_stale,
    )

    defs = build_definitions()
    graph = defs.resolve_asset_graph()
    targets = inspection_targets(graph)
    topo = [k for k in graph.toposorted_asset_keys if k in targets]

    bridges = [f"BR-{i:05d}" for i in range(args.bridges)]
    start = dt.date(2000, 1, 1)
    dates = [(start + dt.timedelta(days=7 * j)).isoformat() for j in range(args.dates)]
    per_bridge = max(1, args.inspections // args.bridges)
    # each bridge's inspections processed in date order, as the backfill does
    real = sorted(
        {
            (b, dates[(i * 37 + 97 * n) % len(dates)])
            for i, b in enumerate(bridges)
            for n in range(per_bridge)
        }
    )[: args.inspections]

    instance = DagsterInstance.get()
    t0 = time.perf_counter()
    instance.add_dynamic_partitions("bridge", bridges)
    instance.add_dynamic_partitions("inspection_date", dates)
    t_parts = time.perf_counter() - t0

    def sha(s: str) -> str:
        return hashlib.sha256(s.encode()).hexdigest()

    t0 = time.perf_counter()
    n_events = 0
    for b, d in real:
        p = f"{b}|{d}"
        dv: dict[AssetKey, str] = {}
        ids: dict[AssetKey, int] = {}
        for k in topo:
            node = graph.get(k)
            inputs = {
                q: (sha(dv[q]) if q in dv else INITIAL_INPUT_VERSION) for q in node.parent_keys
            }
            if not node.parent_keys:
                dv[k] = ingest_data_version(sha(p), node.code_version)
            else:
                dv[k] = logical_data_version(node.code_version, inputs)
            # the provenance Dagster writes on a real materialization
            tags = {
                DATA_VERSION_TAG: dv[k],
                "dagster/code_version": node.code_version,
                **{
                    f"dagster/input_data_version/{q.to_user_string()}": v for q, v in inputs.items()
                },
                **{
                    f"dagster/input_event_pointer/{q.to_user_string()}": str(ids[q])
                    for q in node.parent_keys
                    if q in ids
                },
            }
            if not node.parent_keys:
                tags["dagster/data_version_is_user_provided"] = "true"
            instance.report_runless_asset_event(
                AssetMaterialization(asset_key=k, partition=p, tags=tags)
            )
            ids[k] = instance.event_log_storage.get_latest_storage_id_by_partition(
                k, DagsterEventType.ASSET_MATERIALIZATION, {p}
            )[p]
            n_events += 1
    t_events = time.perf_counter() - t0
    print(
        f"setup: {len(bridges)} x {len(dates)} keys in {t_parts:.1f} s; "
        f"{len(real)} real inspections, {n_events} materializations in {t_events:.0f} s",
        flush=True,
    )

    rows = Rows()

    def timed_scan(label: str, g, repeat: int = 3) -> None:
        best, scan = float("inf"), None
        for _ in range(repeat):
            scan = scan_stale(
                instance, g, targets=inspection_targets(g), previous_deps=previous_inspection_deps()
            )
            best = min(best, scan.seconds)
        rows.append(
            {
                "case": label,
                "inspections scanned": scan.inspections_scanned,
                "stale inspections": len(scan.stale),
                "stale pairs": len(scan.pairs()),
                "seconds": round(best, 2),
            }
        )
        return scan

    timed_scan("scan, current code", graph)
    from bridge_pipeline_tests.factories import stand_in_assets

    def stand_in(dense_version: str) -> Definitions:
        code = {"dense_reconstruction": dense_version}
        return Definitions(assets=stand_in_assets(graph, code_versions=code))

    new_dense = stand_in("2-new-stereo").resolve_asset_graph()
    timed_scan("scan, new dense code version", new_dense)

    from dagster._core.definitions.data_version import CachingStaleStatusResolver
    from dagster._core.definitions.partitions.definition.multi import MultiPartitionKey

    sample = real[: args.resolver_sample]
    t0 = time.perf_counter()
    n_stale = 0
    from dagster._core.loader import LoadingContextForTest

    resolver = CachingStaleStatusResolver(instance, new_dense, LoadingContextForTest(instance))
    for b, d in sample:
        pk = MultiPartitionKey({"bridge": b, "inspection_date": d})
        for k in topo:
            status = resolver.get_status(k, pk)
            n_stale += status.value == "STALE"
            if os.environ.get("BENCH_DEBUG") and status.value == "STALE" and b == sample[0][0]:
                print(k.to_user_string(), resolver.get_stale_causes(k, pk)[:2])
    t_res = time.perf_counter() - t0
    scale = len(real) / len(sample)
    rows.append(
        {
            "case": f"Dagster resolver, {len(sample)} inspections x {len(topo)} assets, "
            f"scaled x{scale:.0f}",
            "inspections scanned": len(real),
            "stale inspections": "",
            "stale pairs": f"{round(n_stale * scale)} (direct only)",
            "seconds": round(t_res * scale, 1),
        }
    )
    print()
    print(
        f"stale scan, {args.bridges} bridges x {args.dates} dates registered "
        f"({args.bridges * args.dates} cells), {len(real)} real inspections"
    )
    print_table(rows)
    print("floor: the stale scan <= 10 s")
    instance.dispose()
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
