"""Cycle backfills: re-run what is stale (or never ran) for the real inspections in a scope.

``bridge-pipeline stale`` lists what the stale scan finds; ``bridge-pipeline backfill``
brings a scope (a date range and/or a list of bridges) up to date. Real inspections are
the uploads in the landing zone that are complete (``_READY``) and the inspections the
instance has ingested; a bridge x date cell with neither is never touched. Inspections
run in date order per bridge (growth diffs need the previous inspection first), each as
one run on the configured instance, so each shows in the UI.

Resumable by construction: what a finished run brought up to date is no longer stale,
so running the same command again after an interruption goes on where it stopped
(a stage killed half way left no finished artefact, so it runs again).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import sys
from collections.abc import Iterable
from pathlib import Path

from bridge_pipeline.core.ids import InvalidIdError, validate_bridge_id, validate_inspection_date
from bridge_pipeline.core.landing import READY_FILE, default_landing_root, iter_upload_dirs
from bridge_pipeline.core.store import (
    InspectionKey,
    LocalArtifactStore,
    StoreBusyError,
    default_store_root,
)

__all__ = ["BackfillPlan", "Scope", "plan_backfill", "register", "run_backfill"]


@dataclasses.dataclass(frozen=True)
class Scope:
    """Which inspections a backfill may touch: dates in [start, end], bridges in ``bridges``
    (None: every bridge)."""

    start: str | None = None
    end: str | None = None
    bridges: frozenset[str] | None = None

    @classmethod
    def checked(cls, start: str | None, end: str | None, bridges: Iterable[str] = ()) -> Scope:
        """A scope from user input, validated (ids, dates; a range end may lie ahead)."""
        bridges = frozenset(bridges)
        for b in bridges:
            validate_bridge_id(b)
        for d in (start, end):
            if d:
                validate_inspection_date(d, today=dt.date.max - dt.timedelta(days=2))
        if start and end and start > end:
            raise InvalidIdError(f"the scope starts on {start}, after it ends ({end})")
        return cls(start, end, bridges or None)

    def __contains__(self, key: InspectionKey) -> bool:
        if self.bridges is not None and key.bridge not in self.bridges:
            return False
        if self.start and key.date < self.start:
            return False
        return not (self.end and key.date > self.end)


@dataclasses.dataclass(frozen=True)
class Step:
    key: InspectionKey
    assets: tuple[str, ...]  # empty: the whole inspection job (not ingested yet)
    reasons: tuple[str, ...]

    @property
    def whole(self) -> bool:
        return not self.assets


@dataclasses.dataclass
class BackfillPlan:
    steps: list[Step]
    up_to_date: int
    in_flight: list[InspectionKey]
    busy_runs: dict[str, tuple[str, str]] = dataclasses.field(default_factory=dict)


def landing_inspections(landing: Path, scope: Scope) -> list[InspectionKey]:
    """Complete uploads (``_READY`` present) in scope; folders that are not valid
    inspection keys are skipped (the upload sensor reports them)."""
    out = []
    for d in iter_upload_dirs(landing):
        try:
            key = InspectionKey(d.parent.name, d.name)
        except ValueError:
            continue
        if key in scope and (d / READY_FILE).is_file():
            out.append(key)
    return out


def plan_backfill(instance, defs, landing: Path, scope: Scope) -> BackfillPlan:
    """What a backfill over ``scope`` would run, without running anything."""
    from dagster import AssetKey

    from bridge_pipeline.core.layout import ImagesLayout
    from bridge_pipeline.orchestration.jobs import (
        input_checks,
        inspection_targets,
        previous_inspection_deps,
    )
    from bridge_pipeline.orchestration.resources import StoreResource
    from bridge_pipeline.orchestration.staleness import partition_inspection, scan_stale

    graph = defs.resolve_asset_graph()
    targets = inspection_targets(graph)
    store = (defs.resources or {}).get("store")
    scan = scan_stale(
        instance,
        graph,
        targets=targets,
        previous_deps=previous_inspection_deps(),
        input_checks=input_checks(store.get()) if isinstance(store, StoreResource) else None,
    )
    ingested = set()
    for p in instance.get_materialized_partitions(AssetKey(ImagesLayout.stage)):
        key = partition_inspection(p)
        if key is not None:
            ingested.add(key)
    steps = [
        Step(s.key, tuple(a.asset for a in s.assets), tuple(a.reason for a in s.assets))
        for s in scan.stale
        if s.key in scope
    ]
    steps += [
        Step(k, (), ("not ingested yet",))
        for k in landing_inspections(landing, scope)
        if k not in ingested and k not in scan.in_flight
    ]
    steps.sort(key=lambda s: (s.key.bridge, s.key.date))
    in_scope = sum(1 for k in ingested if k in scope)
    busy = [k for k in scan.in_flight if k in scope]
    return BackfillPlan(
        steps=steps,
        up_to_date=in_scope - sum(1 for s in steps if not s.whole) - len(busy),
        in_flight=busy,
        busy_runs=scan.busy_runs,
    )


def run_backfill(
    plan: BackfillPlan,
    defs,
    instance,
    *,
    progress: bool = True,
    tags: dict[str, str] | None = None,
) -> list[tuple[Step, bool, str]]:
    """Run each step of ``plan`` in this process (one run each). Returns (step, ok, run id).

    Each step holds its inspection's lock (:meth:`LocalArtifactStore.inspection_lock`): an
    inspection another process is running is skipped with the reason, not run twice.
    """
    from tqdm import tqdm

    from bridge_pipeline.orchestration.partitions import inspection_tags, register_inspection
    from bridge_pipeline.orchestration.runs import process_tags

    resource = (defs.resources or {}).get("store")
    store = resource.get() if resource is not None else LocalArtifactStore(default_store_root())
    job = defs.resolve_job_def("inspection_job")
    assets_job = defs.resolve_implicit_global_asset_job_def()
    graph = defs.resolve_asset_graph()
    results = []
    bar = tqdm(plan.steps, unit="inspection", disable=not progress, file=sys.stderr)
    for step in bar:
        bar.set_postfix_str(str(step.key))
        register_inspection(instance, step.key.bridge, step.key.date)
        run_tags = {
            **inspection_tags(step.key),
            "bridge_pipeline/source": "backfill",
            **process_tags(),
            **(tags or {}),
        }
        try:
            with store.inspection_lock(step.key):
                result = _run_step(step, job, assets_job, graph, instance, run_tags)
        except StoreBusyError as exc:
            bar.write(f"{step.key}: skipped, {exc}")
            results.append((step, False, ""))
            continue
        results.append((step, result.success, result.run_id))
        if not result.success:
            bar.write(f"{step.key}: FAILED (run {result.run_id}; see its log in the UI)")
    bar.close()
    return results


def _run_step(step: Step, job, assets_job, graph, instance, run_tags: dict[str, str]):
    """One inspection's run: every stage, or just its stale assets."""
    from dagster import AssetKey

    from bridge_pipeline.orchestration.jobs import run_tags_for
    from bridge_pipeline.orchestration.partitions import partition_key

    if step.whole:
        return job.execute_in_process(
            partition_key=partition_key(step.key),
            instance=instance,
            tags=run_tags,
            raise_on_error=False,
        )
    keys = [AssetKey(a) for a in step.assets]
    return assets_job.execute_in_process(
        partition_key=partition_key(step.key),
        instance=instance,
        asset_selection=keys,
        tags={**run_tags_for(graph, keys), **run_tags},
        raise_on_error=False,
    )


# ---------------------------------------------------------------------------- CLI


def _date(value: str) -> str:
    try:
        return Scope.checked(value, None).start or value
    except InvalidIdError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _scope(args: argparse.Namespace) -> Scope:
    bridges: set[str] = set(args.bridge or [])
    if args.bridges_file:
        for line in Path(args.bridges_file).read_text(encoding="utf-8").splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                bridges.add(line)
    return Scope.checked(args.start, args.end, bridges)


def _setup(args: argparse.Namespace):
    from bridge_pipeline.orchestration.commands import _instance
    from bridge_pipeline.orchestration.graph import inspection_definitions
    from bridge_pipeline.orchestration.resources import LandingZone, StoreResource

    landing = Path(args.landing or default_landing_root()).absolute()
    store = Path(args.store or default_store_root()).absolute()
    defs = inspection_definitions(
        {"landing": LandingZone(root=str(landing)), "store": StoreResource(root=str(store))}
    )
    return _instance(), defs, landing


def _print_plan(plan: BackfillPlan, out=sys.stdout) -> None:
    for s in plan.steps:
        what = "every stage" if s.whole else ", ".join(s.assets)
        # the causes; "upstream X re-runs" follows from them
        causes = [r for r in dict.fromkeys(s.reasons) if not r.endswith(" re-runs")]
        why = "; ".join(
            f"{a}: {r}" for a, r in zip(s.assets, s.reasons, strict=False) if r in causes
        ) or "; ".join(causes)
        print(f"  {s.key!s:<32} {what}  ({why})", file=out)
    for k in plan.in_flight:
        run_id, status = plan.busy_runs.get(f"{k.bridge}|{k.date}", ("?", "?"))
        print(
            f"  {k!s:<32} skipped: run {run_id} is {status}. If its process was killed, "
            "terminate it in the UI (Runs, Terminate, force) and run this again",
            file=out,
        )


def _cmd_stale(args: argparse.Namespace) -> int:
    scope = _scope(args)
    instance, defs, landing = _setup(args)
    with instance:
        plan = plan_backfill(instance, defs, landing, scope)
    _print_plan(plan)
    print(f"{len(plan.steps)} inspection(s) to run, {plan.up_to_date} up to date")
    return 0


def _cmd_backfill(args: argparse.Namespace) -> int:
    scope = _scope(args)
    instance, defs, landing = _setup(args)
    with instance:
        from bridge_pipeline.orchestration.runs import reap_dead_runs

        for run in reap_dead_runs(instance):
            print(f"run {run.run_id} of an earlier process was killed; marked failed")
        plan = plan_backfill(instance, defs, landing, scope)
        print(
            f"backfill: {len(plan.steps)} inspection(s) to run, {plan.up_to_date} up to date"
            + (f", {len(plan.in_flight)} busy" if plan.in_flight else "")
        )
        if args.dry_run or not plan.steps:
            _print_plan(plan)
            return 0
        results = run_backfill(plan, defs, instance, progress=not args.no_progress)
    failed = [s for s, ok, _ in results if not ok]
    print(f"done: {len(results) - len(failed)} ok, {len(failed)} failed")
    for s in failed:
        print(f"  failed: {s.key}")
    if failed:
        print("run the same command again to retry the failed ones once fixed")
    return 1 if failed else 0


def _add_scope_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--from", dest="start", type=_date, help="first inspection date (YYYY-MM-DD)")
    p.add_argument("--to", dest="end", type=_date, help="last inspection date (YYYY-MM-DD)")
    p.add_argument("--bridge", action="append", help="a bridge id (repeat for several)")
    p.add_argument("--bridges-file", help="a file of bridge ids, one per line (# comments)")
    p.add_argument("--landing", type=Path, help="landing zone (default $BRIDGE_PIPELINE_LANDING)")
    p.add_argument("--store", type=Path, help="artefact store (default $BRIDGE_PIPELINE_STORE)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stale",
        help="list the real inspections whose stages need to run again, and why",
    )
    _add_scope_args(p)
    p.set_defaults(func=_cmd_stale)
    p = sub.add_parser(
        "backfill",
        help="bring a date range and/or bridge list up to date (stale and new only)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_scope_args(p)
    p.add_argument("--dry-run", action="store_true", help="list what would run, run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_backfill)
