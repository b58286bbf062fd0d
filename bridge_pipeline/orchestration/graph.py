"""The inspection graph: every stage asset and check, and ``inspection_job``.

One function builds it, with the resources (and executor) it runs with. The code location
(:mod:`bridge_pipeline.definitions`) is this graph plus its control plane (the
``cycle_backfill`` job and the sensors); ``bridge-pipeline process`` / ``backfill`` and the
``cycle_backfill`` op run inspections on the same graph, built by the same function with
their resources. Nothing here imports the code location, so the layers import one way:
graph <- control plane <- code location.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

from dagster import Definitions, ExecutorDefinition, JobDefinition, SensorDefinition

from bridge_pipeline.orchestration.assets import ALL_ASSETS
from bridge_pipeline.orchestration.jobs import inspection_job
from bridge_pipeline.orchestration.resources import default_resources

__all__ = ["EXECUTORS", "EXECUTOR_ENV", "inspection_definitions", "select_executor"]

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


def inspection_definitions(
    resources: Mapping[str, Any] | None = None,
    *,
    executor: str | None = None,
    jobs: Sequence[JobDefinition] = (),
    sensors: Sequence[SensorDefinition] = (),
) -> Definitions:
    """The inspection graph with ``resources`` overriding the environment's defaults,
    ``executor`` (``default`` or ``k8s``) overriding ``$BRIDGE_PIPELINE_EXECUTOR``, and
    ``jobs`` / ``sensors`` added beside ``inspection_job`` (the code location's control
    plane)."""
    return Definitions(
        assets=ALL_ASSETS,
        jobs=[inspection_job, *jobs],
        sensors=list(sensors),
        resources={**default_resources(), **(resources or {})},
        executor=select_executor(executor),
    )
