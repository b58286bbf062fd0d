"""CLI sub-commands that drive Dagster: ``process`` and ``demo``.

``process`` validates an upload, registers its partition keys on the configured
instance (``$DAGSTER_HOME``) and materializes the inspection graph for it in this
process, so the run shows in the UI like any other.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import time
from collections.abc import Iterator
from pathlib import Path

from bridge_pipeline.core.landing import default_landing_root, inspect_upload
from bridge_pipeline.core.layout import InspectionLayout
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore, default_store_root

log = logging.getLogger(__name__)

__all__ = ["process_upload", "register"]


@contextlib.contextmanager
def home_lock() -> Iterator[None]:
    """Hold an exclusive lock on ``$DAGSTER_HOME`` (other ``bridge-pipeline`` commands on
    the same home wait): around creating the instance's storage and registering keys,
    which SQLite does not make safe to race."""
    import fcntl

    home = os.environ.get("DAGSTER_HOME")
    if not home:
        raise RuntimeError(
            "DAGSTER_HOME is not set: point it at a folder holding dagster.yaml "
            "(the Makefile uses .dagster_home/ in the project), e.g. "
            "`export DAGSTER_HOME=$PWD/.dagster_home`"
        )
    if not Path(home).is_dir():
        raise RuntimeError(f"DAGSTER_HOME={home} is not a folder (it should hold dagster.yaml)")
    with open(Path(home) / ".bridge_pipeline.lock", "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _instance():
    """The instance in ``$DAGSTER_HOME``, its storage created once even when several
    commands start at the same moment on a fresh home (a second process creating the
    SQLite schema at the same time fails with "table ... already exists")."""
    from dagster import DagsterInstance

    with home_lock():
        instance = DagsterInstance.get()
        # touch each storage so that its tables exist before the lock is released
        instance.get_runs(limit=1)
        instance.get_dynamic_partitions("bridge")
        instance.all_instigator_state()
    return instance


def step_error_text(err) -> str:
    """What went wrong in a failed step, for an operator: the underlying error (not
    Dagster's "Error occurred while executing op") and what to do about it."""
    if err is None:
        return "see the run log"
    chain = [err]
    while chain[-1].cause is not None or chain[-1].context is not None:
        chain.append(chain[-1].cause or chain[-1].context)
    inner = next((e for e in reversed(chain) if not e.cls_name.startswith("Dagster")), chain[-1])
    message = inner.message.strip()
    if inner.cls_name in ("Failure", "StoreError", "StoreBusyError"):
        return message  # written for the operator, with what to do
    return f"{message}\n    what to do: {_hint(inner.cls_name, message)}"


def _hint(cls_name: str, message: str) -> str:
    text = message.lower()
    if "no space left" in text or "disk quota" in text:
        return "free space in the store ($BRIDGE_PIPELINE_STORE) and run the command again"
    if "read-only file system" in text or "permission denied" in text:
        return "make the store ($BRIDGE_PIPELINE_STORE) writable and run the command again"
    if cls_name == "MemoryError" or "cannot allocate memory" in text:
        return "the machine ran out of memory: run one inspection at a time or use a larger one"
    return (
        "this is not a known upload problem; the traceback is in the run's log in the "
        "Dagster UI (`make ui`). Run the command again with -v to see it here"
    )


def process_upload(upload_dir: Path, *, store_root: Path | None = None, instance=None) -> dict:
    """Run every stage for one upload; return a summary (run id, success, store folder).

    Raises
    ------
    ValueError
        The upload is not ready, or a run of the same inspection is already queued or
        running on the instance.
    StoreBusyError
        Another ``bridge-pipeline`` process holds the same inspection.
    """
    from bridge_pipeline.orchestration.partitions import register_inspection
    from bridge_pipeline.orchestration.runs import inspection_runs_in_flight, reap_dead_runs

    upload_dir = Path(upload_dir).absolute()
    upload = inspect_upload(upload_dir)
    if upload.state != "ready":
        raise ValueError(f"upload {upload_dir} is {upload.state}: {upload.reason}")
    instance = instance or _instance()
    for run in reap_dead_runs(instance):
        print(f"run {run.run_id} of an earlier process was killed; marked failed")
    if os.environ.get("DAGSTER_HOME"):
        with home_lock():
            key = register_inspection(instance, upload.bridge, upload.date)
    else:
        key = register_inspection(instance, upload.bridge, upload.date)
    store_root = Path(store_root or default_store_root()).absolute()
    busy = inspection_runs_in_flight(instance, key.bridge, key.date)
    if busy:
        raise ValueError(
            f"inspection {key} already has a run in progress ({busy[0].run_id}, "
            f"{busy[0].status.value}); wait for it to finish or cancel it in the Dagster UI, "
            "then run this again"
        )
    with LocalArtifactStore(store_root).inspection_lock(key):
        return _execute(upload, key, store_root, instance)


def _execute(upload, key, store_root: Path, instance) -> dict:
    from bridge_pipeline.elements.io import no_bridge_reason
    from bridge_pipeline.orchestration.graph import inspection_definitions
    from bridge_pipeline.orchestration.partitions import (
        UPLOAD_HASH_TAG,
        inspection_tags,
        partition_key,
    )
    from bridge_pipeline.orchestration.resources import LandingZone, StoreResource
    from bridge_pipeline.orchestration.runs import process_tags

    upload_dir = upload.path
    defs = inspection_definitions(
        {
            "landing": LandingZone(root=str(upload_dir.parent.parent)),
            "store": StoreResource(root=str(store_root)),
        }
    )
    print(
        f"processing {key} ({len(upload.images)} images) into {store_root / key.bridge / key.date}"
    )
    t0 = time.perf_counter()
    result = defs.resolve_job_def("inspection_job").execute_in_process(
        partition_key=partition_key(key),
        instance=instance,
        run_config={"loggers": {"console": {"config": {"log_level": "INFO"}}}},
        tags={
            **inspection_tags(key),
            UPLOAD_HASH_TAG: upload.content_hash,
            "bridge_pipeline/source": "cli",
            **process_tags(),
        },
        raise_on_error=False,
    )
    steps = [e for e in result.all_events if e.event_type_value in ("STEP_SUCCESS", "STEP_FAILURE")]
    for e in steps:
        status = "ok" if e.event_type_value == "STEP_SUCCESS" else "FAILED"
        print(f"  {e.step_key:<40} {status}")
    failures = [e for e in result.all_events if e.event_type_value == "STEP_FAILURE"]
    for e in failures:
        err = e.step_failure_data.error if e.step_failure_data else None
        print(f"  error in {e.step_key}: {step_error_text(err)}")
    for check in failed_error_checks(result.all_events):
        print(f"  check {check}")
    lay = InspectionLayout(LocalArtifactStore(store_root), key)
    no_bridge = no_bridge_reason(lay.elements)
    if no_bridge:
        print(
            f"  {no_bridge}.\n  The inspection has no damage cubes and no condition states; "
            "check that the upload is of a bridge and that the flight looked under the deck, "
            f"or name the elements in {lay.recipe}"
        )
    return {
        "run_id": result.run_id,
        "success": result.success,
        "inspection": str(key),
        "folder": str(lay.dir),
        "seconds": round(time.perf_counter() - t0, 1),
        "no_bridge": no_bridge,
    }


def failed_error_checks(events) -> list[str]:
    """``asset.check failed: description`` of each ERROR-severity asset check that failed,
    with what followed: a blocking check stops the stages after it."""
    out = []
    for e in events:
        if e.event_type_value != "ASSET_CHECK_EVALUATION":
            continue
        ev = e.event_specific_data
        if ev.passed or getattr(ev.severity, "value", ev.severity) != "ERROR":
            continue
        text = f"{ev.asset_key.to_user_string()}.{ev.check_name} failed: {ev.description or ''}"
        if ev.blocking:
            text += "; the stages after it did not run"
        out.append(text)
    return out


def _check_in_landing(upload: Path, anywhere: bool) -> None:
    landing = default_landing_root()
    if anywhere or os.path.realpath(upload.absolute().parent.parent) == os.path.realpath(landing):
        return
    raise ValueError(
        f"{upload} is not an upload folder of the landing zone {landing} "
        "($BRIDGE_PIPELINE_LANDING): the sensor never sees it and a later change to it is "
        "not tracked. Move it to <landing>/<bridge_id>/<YYYY-MM-DD>/, point "
        "BRIDGE_PIPELINE_LANDING at its landing zone, or pass --anywhere to process it "
        "where it is"
    )


def _cmd_process(args: argparse.Namespace) -> int:
    _check_in_landing(Path(args.upload), args.anywhere)
    summary = process_upload(Path(args.upload), store_root=args.store)
    state = "done" if summary["success"] else "FAILED"
    print(f"{summary['inspection']}: {state} in {summary['seconds']} s (run {summary['run_id']})")
    print(f"results: {summary['folder']}")
    return 0 if summary["success"] else 1


SAMPLE_BRIDGE = "SAMPLE-001"


def _cmd_demo(args: argparse.Namespace) -> int:
    from bridge_pipeline.core.landing import default_landing_root
    from bridge_pipeline.synthetic import generate_sample

    landing = Path(args.landing or default_landing_root())
    store = Path(args.store or default_store_root())
    print(f"sample flight: {landing / SAMPLE_BRIDGE} (generated once, then reused)")
    uploads = generate_sample(landing, bridge_id=SAMPLE_BRIDGE)
    ok = True
    for up in sorted(uploads):
        summary = process_upload(up, store_root=store)
        ok &= summary["success"]
        state = "done" if summary["success"] else "FAILED"
        print(f"{summary['inspection']}: {state} in {summary['seconds']} s")
    print("\nresults:")
    for up in sorted(uploads):
        lay = InspectionLayout(LocalArtifactStore(store), InspectionKey(up.parent.name, up.name))
        print(f"  {lay.dir}")
        for label, path in lay.deliverables():
            if path.is_file():
                print(f"    {label:<26} {path}")
    print(f"Dagster instance: {os.environ.get('DAGSTER_HOME')}  (browse it with `make ui`)")
    return 0 if ok else 1


def _register_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="generate the bundled sample flight (once) and process every inspection of it",
    )
    p.add_argument(
        "--landing", type=Path, default=None, help="landing zone (default $BRIDGE_PIPELINE_LANDING)"
    )
    p.add_argument(
        "--store", type=Path, default=None, help="artefact store (default $BRIDGE_PIPELINE_STORE)"
    )
    p.set_defaults(func=_cmd_demo)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "process",
        help="validate an upload and run every stage for it",
        description="Validate <landing>/<bridge>/<date>, register its partition and "
        "materialize the inspection graph on the instance in $DAGSTER_HOME.",
    )
    p.add_argument("upload", help="upload folder <landing>/<bridge_id>/<YYYY-MM-DD>")
    p.add_argument(
        "--store",
        type=Path,
        default=None,
        help="artefact store root (default $BRIDGE_PIPELINE_STORE or data/store)",
    )
    p.add_argument(
        "--anywhere",
        action="store_true",
        help="process an upload folder outside the landing zone ($BRIDGE_PIPELINE_LANDING)",
    )
    p.set_defaults(func=_cmd_process)
    _register_demo(sub)
