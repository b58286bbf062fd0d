"""Sensors: drone uploads become partitions and runs by themselves; stale stages re-run.

``flight_upload_sensor``: the scan itself is :func:`bridge_pipeline.core.scan.poll_landing`;
its state is the cursor, so a tick costs the same with ten or ten thousand bridges
registered.

``stale_rerun_sensor``: :func:`bridge_pipeline.orchestration.staleness.scan_stale` over the
inspections that have data; one run per stale inspection with just its stale assets.
"""

import json

from dagster import (
    AssetKey,
    AssetRecordsFilter,
    AssetSelection,
    DefaultSensorStatus,
    RunRequest,
    SensorEvaluationContext,
    SensorResult,
    sensor,
)

from bridge_pipeline.core.scan import ScanState, poll_landing
from bridge_pipeline.core.store import InspectionKey
from bridge_pipeline.images.catalogue import CODE_VERSION as INGEST_CODE_VERSION
from bridge_pipeline.orchestration.jobs import (
    input_checks,
    inspection_job,
    inspection_targets,
    previous_inspection_deps,
    run_tags_for,
)
from bridge_pipeline.orchestration.partitions import (
    BRIDGE_DIM,
    DATE_DIM,
    UPLOAD_HASH_TAG,
    bridge_partitions,
    date_partitions,
    inspection_tags,
    missing_partition_keys,
    partition_key,
)
from bridge_pipeline.orchestration.resources import LandingZone, StoreResource
from bridge_pipeline.orchestration.runs import inspection_runs_in_flight
from bridge_pipeline.orchestration.staleness import scan_stale

MAX_RUNS_PER_TICK = 20


def already_ingested(instance, key: InspectionKey, content_hash: str) -> str | None:
    """Why there is nothing to run for this upload content, or None.

    ``flight_images`` of the inspection was materialized from exactly this content (by
    `bridge-pipeline process`, a backfill or an earlier run), or a run of it is queued or
    in progress. Run keys only deduplicate the sensor's own requests: without this, a new
    daemon's first tick re-ran every upload the command line had processed. What is stale
    downstream is the stale-rerun sensor's to run.
    """
    from bridge_pipeline.orchestration.staleness import ingest_data_version

    records = instance.fetch_materializations(
        AssetRecordsFilter(
            asset_key=AssetKey("flight_images"), asset_partitions=[str(partition_key(key))]
        ),
        limit=1,
    ).records
    if records:
        mat = records[0].asset_materialization
        version = (mat.tags or {}).get("dagster/data_version", "") if mat else ""
        if version == ingest_data_version(content_hash, INGEST_CODE_VERSION):
            return f"ingested by run {records[0].run_id}"
    going = inspection_runs_in_flight(
        instance, key.bridge, key.date, tags={UPLOAD_HASH_TAG: content_hash}, limit=1
    )
    return f"run {going[0].run_id} is processing it" if going else None


@sensor(
    job=inspection_job,
    minimum_interval_seconds=30,
    default_status=DefaultSensorStatus.RUNNING,
    description="Finds complete uploads (<bridge>/<date>/ with _READY) in the landing zone, "
    "registers the bridge and date partitions and runs the inspection. A re-upload with "
    "changed content runs again; an unchanged one never does.",
)
def flight_upload_sensor(context: SensorEvaluationContext, landing: LandingZone) -> SensorResult:
    state = ScanState.from_json(json.loads(context.cursor) if context.cursor else None)
    poll = poll_landing(landing.path(), state, max_inspect=MAX_RUNS_PER_TICK)

    new_keys: dict[str, set[str]] = {BRIDGE_DIM: set(), DATE_DIM: set()}
    run_requests = []
    already: list[str] = []
    for upload in poll.ready:
        key = InspectionKey(upload.bridge, upload.date)
        if why := already_ingested(context.instance, key, upload.content_hash):
            already.append(f"{key} ({why})")
            context.log.info(f"upload {key} unchanged: {why}; nothing to run")
            continue
        for dim, keys in missing_partition_keys(context.instance, key.bridge, key.date).items():
            new_keys[dim].update(keys)
        run_requests.append(
            RunRequest(
                partition_key=partition_key(key),
                run_key=upload.run_key,
                tags={
                    **inspection_tags(key),
                    UPLOAD_HASH_TAG: upload.content_hash,
                },
            )
        )
        context.log.info(f"upload {key} ready ({len(upload.images)} images): run {upload.run_key}")
    for upload in poll.invalid:
        context.log.warning(f"upload {upload.bridge}/{upload.date} refused: {upload.reason}")
    for upload in poll.incomplete:
        context.log.debug(f"upload {upload.bridge}/{upload.date} waiting: {upload.reason}")

    dynamic_requests = [
        defn.build_add_request(sorted(new_keys[dim]))
        for dim, defn in ((BRIDGE_DIM, bridge_partitions), (DATE_DIM, date_partitions))
        if new_keys[dim]
    ]
    skip = None
    if not run_requests:
        parts = []
        if poll.invalid:
            parts.append(
                "refused: "
                + "; ".join(f"{u.bridge}/{u.date}: {u.reason}" for u in poll.invalid[:5])
            )
        if poll.incomplete:
            parts.append(f"{len(poll.incomplete)} upload(s) still incomplete (no _READY)")
        if already:
            parts.append("already processed with the same content: " + ", ".join(already[:5]))
        skip = " | ".join(parts) or "no new or changed uploads"
    return SensorResult(
        run_requests=run_requests,
        dynamic_partitions_requests=dynamic_requests,
        cursor=json.dumps(state.to_json()),
        skip_reason=skip,
    )


MAX_STALE_RUNS_PER_TICK = 50


@sensor(
    target=AssetSelection.all(),
    minimum_interval_seconds=300,
    default_status=DefaultSensorStatus.RUNNING,
    description="Finds, among the inspections that have data, the stages whose code version "
    "or upstream data changed since they ran, and re-runs just those (one run per "
    "inspection). Phantom bridge x date cells are never evaluated.",
)
def stale_rerun_sensor(context: SensorEvaluationContext, store: StoreResource) -> SensorResult:
    graph = context.repository_def.asset_graph
    scan = scan_stale(
        context.instance,
        graph,
        targets=inspection_targets(graph),
        previous_deps=previous_inspection_deps(),
        input_checks=input_checks(store.get()),
    )
    requests = [
        RunRequest(
            partition_key=partition_key(s.key),
            asset_selection=s.asset_keys,
            run_key=s.run_key,
            tags={
                **inspection_tags(s.key),
                "bridge_pipeline/source": "stale_rerun_sensor",
                **run_tags_for(graph, s.asset_keys),
            },
        )
        for s in scan.stale[:MAX_STALE_RUNS_PER_TICK]
    ]
    context.log.info(
        f"stale scan: {scan.inspections_scanned} inspections in {scan.seconds:.2f} s, "
        f"{len(scan.stale)} stale, {len(scan.in_flight)} busy"
    )
    skip = None
    if not requests:
        skip = f"{scan.inspections_scanned} inspection(s) scanned, none stale"
    return SensorResult(run_requests=requests, skip_reason=skip)
