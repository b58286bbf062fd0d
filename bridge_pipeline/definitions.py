"""The code location: the inspection graph and its control plane.

The graph (every asset, check and ``inspection_job``) is built by
:func:`bridge_pipeline.orchestration.graph.inspection_definitions`; this module adds the
``cycle_backfill`` job and the sensors. Nothing in the package imports this module.

The executor is chosen per deployment by ``$BRIDGE_PIPELINE_EXECUTOR`` (or the
``executor`` argument): unset or ``default``, Dagster's default (a process per step, or
in-process for one step); ``k8s``, ``dagster_k8s.k8s_job_executor`` (a Kubernetes Job
per step, sized by the op tags in :mod:`bridge_pipeline.orchestration.k8s`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dagster import Definitions

from bridge_pipeline.orchestration.backfill_job import cycle_backfill
from bridge_pipeline.orchestration.graph import (
    EXECUTOR_ENV,
    EXECUTORS,
    inspection_definitions,
    select_executor,
)
from bridge_pipeline.orchestration.sensors import flight_upload_sensor, stale_rerun_sensor

__all__ = ["EXECUTORS", "EXECUTOR_ENV", "build_definitions", "defs", "select_executor"]


def build_definitions(
    resources: Mapping[str, Any] | None = None, *, executor: str | None = None
) -> Definitions:
    """All definitions, with ``resources`` overriding the environment's defaults and
    ``executor`` (``default`` or ``k8s``) overriding ``$BRIDGE_PIPELINE_EXECUTOR``."""
    return inspection_definitions(
        resources,
        executor=executor,
        jobs=[cycle_backfill],
        sensors=[flight_upload_sensor, stale_rerun_sensor],
    )


defs = build_definitions()
