"""Job ``cycle_backfill``: :mod:`bridge_pipeline.orchestration.backfill` from the UI.

Its one op plans the scope and runs each inspection as its own run on the instance (they
show in the run list, tagged ``bridge_pipeline/backfill_run`` with this run's id); the
op's log shows progress. Launch it again to resume.
"""

from dagster import Config, Failure, OpExecutionContext, job, op
from pydantic import Field

from bridge_pipeline.orchestration.backfill import BackfillPlan, Scope, plan_backfill, run_backfill
from bridge_pipeline.orchestration.graph import inspection_definitions
from bridge_pipeline.orchestration.resources import LandingZone, StoreResource

__all__ = ["cycle_backfill"]


class BackfillConfig(Config):
    start: str | None = Field(default=None, description="first inspection date (YYYY-MM-DD)")
    end: str | None = Field(default=None, description="last inspection date (YYYY-MM-DD)")
    bridges: list[str] = Field(default=[], description="bridge ids; empty: every bridge")
    dry_run: bool = Field(default=False, description="plan and log only")


@op(description="Plan the scope's stale and new inspections and run each one.")
def backfill_inspections(
    context: OpExecutionContext,
    config: BackfillConfig,
    landing: LandingZone,
    store: StoreResource,
) -> dict:
    scope = Scope.checked(config.start, config.end, config.bridges)
    # the graph the code location is built from, with this run's resources
    defs = inspection_definitions({"landing": landing, "store": store})
    plan = plan_backfill(context.instance, defs, landing.path(), scope)
    context.log.info(
        f"{len(plan.steps)} inspection(s) to run, {plan.up_to_date} up to date, "
        f"{len(plan.in_flight)} busy"
    )
    for s in plan.steps:
        what = "every stage" if s.whole else ", ".join(s.assets)
        context.log.info(f"plan: {s.key}: {what}")
    if config.dry_run:
        return {"planned": len(plan.steps), "ok": 0, "failed": 0}
    ok = failed = 0
    for i, step in enumerate(plan.steps, 1):
        ((_, success, run_id),) = run_backfill(
            BackfillPlan([step], 0, []),
            defs,
            context.instance,
            progress=False,
            tags={"bridge_pipeline/backfill_run": context.run_id},
        )
        ok += success
        failed += not success
        context.log.info(
            f"{i}/{len(plan.steps)} {step.key}: {'ok' if success else 'FAILED'} (run {run_id})"
        )
    if failed:
        raise Failure(
            f"{failed} of {len(plan.steps)} inspection(s) failed; launch again to retry",
            metadata={"ok": ok, "failed": failed},
        )
    return {"planned": len(plan.steps), "ok": ok, "failed": failed}


@job(
    description="Bring a date range and/or a list of bridges up to date: runs the stale and "
    "new inspections only (never phantom bridge x date cells), one run each. Launch again "
    "to resume. Same as `bridge-pipeline backfill`.",
)
def cycle_backfill() -> None:
    backfill_inspections()
