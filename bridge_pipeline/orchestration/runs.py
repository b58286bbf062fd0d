"""Runs started from the command line: who runs them, and what a killed one leaves.

A run executed in a CLI process (``process``, ``demo``, ``backfill``) that is killed
(SIGKILL, power loss, an OOM kill) stays STARTED in the instance forever: nothing is left
to report its end. Such runs carry the host and process id that ran them
(:func:`process_tags`); :func:`dead_runs` finds the ones whose process is gone and
:func:`reap_dead_runs` marks them failed, so the UI tells the truth and the stale scan
does not wait for them. (Runs launched by the daemon are watched by Dagster's run
monitoring; see dagster.yaml.) What a killed stage wrote is never taken for a result:
the store only exposes a stage's folder once it is complete.
"""

from __future__ import annotations

import os
import socket

from dagster import DagsterInstance, DagsterRun, DagsterRunStatus, RunsFilter

__all__ = [
    "RUN_HOST_TAG",
    "RUN_PID_TAG",
    "dead_runs",
    "inspection_runs_in_flight",
    "process_tags",
    "reap_dead_runs",
]

RUN_HOST_TAG = "bridge_pipeline/host"
RUN_PID_TAG = "bridge_pipeline/pid"
IN_FLIGHT = (
    DagsterRunStatus.QUEUED,
    DagsterRunStatus.NOT_STARTED,
    DagsterRunStatus.STARTING,
    DagsterRunStatus.STARTED,
)


def inspection_runs_in_flight(
    instance: DagsterInstance,
    bridge: str,
    date: str,
    *,
    tags: dict[str, str] | None = None,
    limit: int | None = None,
) -> list[DagsterRun]:
    """Queued or running runs (any launcher) of the inspection's partition, with ``tags``."""
    partition = {"dagster/partition/bridge": bridge, "dagster/partition/inspection_date": date}
    return list(
        instance.get_runs(
            filters=RunsFilter(statuses=list(IN_FLIGHT), tags={**partition, **(tags or {})}),
            limit=limit,
        )
    )


def process_tags() -> dict[str, str]:
    """Tags that say which process on which host executes a run."""
    return {RUN_HOST_TAG: socket.gethostname(), RUN_PID_TAG: str(os.getpid())}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process: alive
    return True


def is_dead(run: DagsterRun) -> bool:
    """True when ``run`` was executed by a process of this host that no longer exists."""
    if run.tags.get(RUN_HOST_TAG) != socket.gethostname():
        return False
    try:
        pid = int(run.tags.get(RUN_PID_TAG, ""))
    except ValueError:
        return False
    return not _alive(pid)


def in_flight_runs(instance: DagsterInstance) -> list[DagsterRun]:
    """Runs queued or in progress, without the dead ones."""
    runs = instance.get_runs(filters=RunsFilter(statuses=list(IN_FLIGHT)))
    return [r for r in runs if not is_dead(r)]


def dead_runs(instance: DagsterInstance) -> list[DagsterRun]:
    runs = instance.get_runs(filters=RunsFilter(statuses=list(IN_FLIGHT)))
    return [r for r in runs if is_dead(r)]


def reap_dead_runs(instance: DagsterInstance) -> list[DagsterRun]:
    """Mark the runs whose process is gone as failed; return them."""
    dead = dead_runs(instance)
    for run in dead:
        instance.report_run_failed(
            run,
            message=f"the process that executed this run ({run.tags[RUN_PID_TAG]} on "
            f"{run.tags[RUN_HOST_TAG]}) is gone (killed?); what it finished is kept, "
            "the rest runs again on the next run",
        )
    return dead
