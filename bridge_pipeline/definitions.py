"""The code location: every asset, check, job and sensor of bridge_pipeline.

The executor is chosen per deployment by ``$BRIDGE_PIPELINE_EXECUTOR`` (or the
``executor`` argument): unset or ``default``, Dagster's default (a process per step, or
in-process for one step); ``k8s``, ``dagster_k8s.k8s_job_executor`` (a Kubernetes Job
per step, sized by the op tags in :mod:`bridge_pipeline.orchestration.k8s`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from dagster import Definitions, ExecutorDefinition

from bridge_pipeline.orchestration.assets import ALL_ASSETS
from bridge_pipeline.orchestration.backfill_job import cycle_backfill
from bridge_pipeline.orchestration.jobs import inspection_job
from bridge_pipeline.orchestration.resources import default_resources
from bridge_pipeline.orchestration.sensors import flight_upload_sensor, stale_rerun_sensor

EXECUTOR_ENV = "BRIDGE_PIPELINE_EXECUTOR"
EXECUTORS = ("default", "k8s")


def select_executor(choice: str | None = None) -> ExecutorDefinition | None:
    """The executor for ``choice`` (default ``$BRIDGE_PIPELINE_EXECUTOR``); ``None`` keeps
    Dagster's default."""
    raw = choice if choice is not None else os.environ.get(EXECUTOR_ENV, "")
    name = raw.strip().lower() or "default"
    if name == "default":
        return None
    if name == "k8s":
        # imported only here: the Kubernetes client is not needed by a local instance
        from dagster_k8s import k8s_job_executor

        return k8s_job_executor
    raise ValueError(f"{EXECUTOR_ENV} / executor must be one of {EXECUTORS}, got {raw!r}")


def build_definitions(
    resources: Mapping[str, Any] | None = None, *, executor: str | None = None
) -> Definitions:
    """All definitions, with ``resources`` overriding the environment's defaults and
    ``executor`` (``default`` or ``k8s``) overriding ``$BRIDGE_PIPELINE_EXECUTOR``."""
    return Definitions(
        assets=ALL_ASSETS,
        jobs=[inspection_job, cycle_backfill],
        sensors=[flight_upload_sensor, stale_rerun_sensor],
        resources={**default_resources(), **(resources or {})},
        executor=select_executor(executor),
    )


defs = build_definitions()
