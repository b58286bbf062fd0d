"""Stale-only reruns over the inspections that exist, not the bridge x date cross-product.

Dagster's declarative automation evaluates every bridge x date cell of the partition
space (a statewide registry has hundreds of thousands, nearly all phantom), so its cost
grows with the registry. This scan starts from the inspections that have data (the
partitions the root stage ``flight_images`` has materialized) and decides, per
inspection and per asset, whether the last materialization still matches what the code
and the upstream data would produce now.

It reads only Dagster's indexed data-version tags: one query per asset for the latest
data version of every partition, one for the latest storage id. Dagster derives an
asset's data version from its code version and its inputs' data versions (the asset's
"logical" version, ``sha256(code_version + input versions)``); the scan recomputes that
hash from the current code version and the parents' current data versions, so a
difference means a new code version or an upstream change since it ran. A parent that
re-runs makes its children re-run too (staleness is transitive here; in Dagster it is
not until the parent is materialized again).

The root's data version is the upload's content hash joined with the ingest code
version (:func:`ingest_data_version`), so a changed re-upload and a new ingest code
version both show, and an unchanged re-upload keeps every downstream version.

Changed defaults (detector parameters, presets) are code-version changes: each stage's
code version includes the hash of its default configuration.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Callable, Collection, Iterable, Mapping

from dagster import AssetKey, DagsterInstance
from dagster._core.definitions.assets.graph.base_asset_graph import BaseAssetGraph
from dagster._core.events import DagsterEventType

from bridge_pipeline.core.store import InspectionKey
from bridge_pipeline.orchestration.runs import in_flight_runs

__all__ = [
    "INITIAL_INPUT_VERSION",
    "InputCheck",
    "StaleAsset",
    "StaleInspection",
    "StaleScan",
    "ingest_data_version",
    "logical_data_version",
    "partition_inspection",
    "scan_stale",
]

DATA_VERSION_TAG = "dagster/data_version"
# Why an asset's materialization of an inspection no longer matches a file a person
# edits (not an asset), or None: see ``input_checks`` of :func:`scan_stale`.
InputCheck = Callable[[InspectionKey], str | None]
# Dagster's data version of an input that was never materialized in any partition.
INITIAL_INPUT_VERSION = "INITIAL"


def ingest_data_version(content_hash: str, code_version: str) -> str:
    """The root stage's data version: ``<upload sha256>@<ingest code version>``."""
    return f"{content_hash}@{code_version}"


def logical_data_version(code_version: str, input_versions: Mapping[AssetKey, str]) -> str:
    """Dagster's data version of an asset that does not provide its own: the sha256 of its
    code version followed by its inputs' versions in asset-key order."""
    ordered = [input_versions[k] for k in sorted(input_versions, key=str)]
    return hashlib.sha256("".join((code_version, *ordered)).encode("utf8")).hexdigest()


def _partition_input_version(dv: str | None) -> str:
    """How Dagster records a same-partition input: the sha256 of its data version (of
    nothing when that partition has none)."""
    return hashlib.sha256((dv or "").encode("utf8")).hexdigest()


def partition_inspection(partition: str) -> InspectionKey | None:
    """``"BR-1|2026-04-02"`` -> InspectionKey; None for a key that is not an inspection."""
    bridge, sep, date = partition.partition("|")
    if not sep:
        return None
    try:
        return InspectionKey(bridge, date)
    except ValueError:
        return None


@dataclasses.dataclass(frozen=True)
class StaleAsset:
    asset: str
    reason: str


@dataclasses.dataclass(frozen=True)
class StaleInspection:
    """The assets of one inspection that need to run again, in graph order."""

    key: InspectionKey
    assets: tuple[StaleAsset, ...]
    fingerprint: str  # what the scan saw; equal fingerprints mean nothing changed

    @property
    def partition(self) -> str:
        return f"{self.key.bridge}|{self.key.date}"

    @property
    def asset_keys(self) -> list[AssetKey]:
        return [AssetKey(a.asset) for a in self.assets]

    @property
    def run_key(self) -> str:
        """Stable for the same stale state: a failing rerun is not requested again until
        something changes (new code, new data)."""
        return f"stale|{self.partition}|{self.fingerprint[:16]}"


@dataclasses.dataclass
class StaleScan:
    inspections_scanned: int
    stale: list[StaleInspection]
    in_flight: list[InspectionKey]
    seconds: float
    # partition -> the run that keeps it busy (its id and status)
    busy_runs: dict[str, tuple[str, str]] = dataclasses.field(default_factory=dict)

    def pairs(self) -> set[tuple[str, str]]:
        """Every (asset, partition) the scan would re-run."""
        return {(a.asset, s.partition) for s in self.stale for a in s.assets}


def _in_flight_partitions(instance: DagsterInstance) -> dict[str, tuple[str, str]]:
    runs = in_flight_runs(instance)
    return {
        r.tags["dagster/partition"]: (r.run_id, r.status.value)
        for r in runs
        if "dagster/partition" in r.tags
    }


def scan_stale(
    instance: DagsterInstance,
    asset_graph: BaseAssetGraph,
    *,
    targets: Collection[AssetKey],
    inspections: Iterable[InspectionKey] | None = None,
    previous_deps: Mapping[AssetKey, Collection[AssetKey]] | None = None,
    input_checks: Mapping[AssetKey, InputCheck] | None = None,
) -> StaleScan:
    """Find, among the inspections that have data, the assets that need to run again.

    Parameters
    ----------
    targets
        The assets an inspection is expected to have (the inspection job's selection).
        An asset outside it (on demand) is considered only where it was materialized.
    inspections
        Restrict the scan to these (a backfill's scope); default: every inspection whose
        root stage has materialized.
    previous_deps
        Assets that read the previous inspection of the same bridge (growth against the
        last photos, defect ids matched to the last cubes), and what they read of it. Such
        an asset is stale when that asset of the previous inspection (the bridge's latest
        earlier one that has it) was materialized after it: a re-run or a late upload of
        an earlier date changed its baseline. Dagster has no such dependency.
    input_checks
        Inputs that are files a person edits, not assets (a bridge's ``elements.yaml``):
        per asset, a function of the inspection that says why its materialization no
        longer matches that input, or None. Called only where the asset was materialized.

    Inspections with a run queued or in progress are left out (``in_flight``): that run
    will bring them up to date, or fail and be scanned next time. A run whose process is
    known to be gone (:mod:`bridge_pipeline.orchestration.runs`) does not count.
    """
    t0 = time.perf_counter()
    storage = instance.event_log_storage
    topo = [k for k in asset_graph.toposorted_asset_keys if asset_graph.get(k).is_materializable]
    versions: dict[AssetKey, dict[str, str]] = {}
    latest_id: dict[AssetKey, Mapping[str, int]] = {}
    for k in topo:
        tags = storage.get_latest_tags_by_partition(
            k, DagsterEventType.ASSET_MATERIALIZATION, [DATA_VERSION_TAG]
        )
        versions[k] = {p: t[DATA_VERSION_TAG] for p, t in tags.items() if DATA_VERSION_TAG in t}
        latest_id[k] = storage.get_latest_storage_id_by_partition(
            k, DagsterEventType.ASSET_MATERIALIZATION
        )
    roots = [k for k in topo if not asset_graph.get(k).parent_keys]
    partitions = sorted({p for r in roots for p in versions[r]})
    prev_deps = {k: tuple(v) for k, v in (previous_deps or {}).items() if k in latest_id}
    baselines = _baselines(partitions, prev_deps, latest_id)
    if inspections is not None:
        wanted = {f"{i.bridge}|{i.date}" for i in inspections}
        partitions = [p for p in partitions if p in wanted]
    busy = _in_flight_partitions(instance)
    targets = set(targets)

    stale: list[StaleInspection] = []
    in_flight: list[InspectionKey] = []
    for p in partitions:
        key = partition_inspection(p)
        if key is None:
            continue
        if p in busy:
            in_flight.append(key)
            continue
        rerun = _stale_in_partition(p, topo, asset_graph, versions, latest_id, targets)
        for k, deps in prev_deps.items():
            if k in rerun or versions[k].get(p) is None:
                continue
            mine = latest_id[k].get(p, 0)
            for dep in deps:
                prev = baselines.get((p, dep))
                if prev is not None and latest_id[dep].get(prev, 0) > mine:
                    pk = partition_inspection(prev)
                    rerun[k] = f"previous inspection {pk} has a newer {dep.to_user_string()}"
                    break
        for k, check in (input_checks or {}).items():
            if k in rerun or k not in versions or versions[k].get(p) is None:
                continue
            if (why := check(key)) is not None:
                rerun[k] = why
        if rerun:
            rerun = _with_downstream(rerun, topo, asset_graph, versions, targets, p)
        if rerun:
            seen = (
                "|".join(f"{k.to_user_string()}={versions[k].get(p, '-')}" for k in topo)
                + "|"
                + "|".join(f"{k.to_user_string()}:{asset_graph.get(k).code_version}" for k in topo)
            )
            stale.append(
                StaleInspection(
                    key=key,
                    assets=tuple(StaleAsset(k.to_user_string(), r) for k, r in rerun.items()),
                    fingerprint=hashlib.sha256(seen.encode()).hexdigest(),
                )
            )
    return StaleScan(
        inspections_scanned=len(partitions),
        stale=stale,
        in_flight=in_flight,
        seconds=time.perf_counter() - t0,
        busy_runs={p: busy[p] for p in (f"{k.bridge}|{k.date}" for k in in_flight)},
    )


def _baselines(
    partitions: list[str],
    prev_deps: Mapping[AssetKey, tuple[AssetKey, ...]],
    latest_id: Mapping[AssetKey, Mapping[str, int]],
) -> dict[tuple[str, AssetKey], str]:
    """(partition, dep) -> the same bridge's latest earlier partition that has ``dep``."""
    deps = {d for ds in prev_deps.values() for d in ds}
    out: dict[tuple[str, AssetKey], str] = {}
    by_bridge: dict[str, list[str]] = {}
    for p in partitions:  # sorted: dates ascend within a bridge
        by_bridge.setdefault(p.partition("|")[0], []).append(p)
    for ps in by_bridge.values():
        for dep in deps:
            last = None
            for p in ps:
                if last is not None:
                    out[(p, dep)] = last
                if p in latest_id[dep]:
                    last = p
    return out


def _with_downstream(
    rerun: dict[AssetKey, str],
    topo: list[AssetKey],
    graph: BaseAssetGraph,
    versions: Mapping[AssetKey, Mapping[str, str]],
    targets: set[AssetKey],
    p: str,
) -> dict[AssetKey, str]:
    """Add every materialized (or expected) descendant of a re-running asset, in order."""
    out: dict[AssetKey, str] = {}
    for k in topo:
        if k in rerun:
            out[k] = rerun[k]
            continue
        upstream = [q for q in sorted(graph.get(k).parent_keys, key=str) if q in out]
        if upstream and (versions[k].get(p) is not None or k in targets):
            out[k] = f"upstream {_names(upstream)} re-runs"
    return out


def _names(keys: Iterable[AssetKey]) -> str:
    return ", ".join(k.to_user_string() for k in keys)


def _stale_in_partition(
    p: str,
    topo: list[AssetKey],
    graph: BaseAssetGraph,
    versions: Mapping[AssetKey, Mapping[str, str]],
    latest_id: Mapping[AssetKey, Mapping[str, int]],
    targets: set[AssetKey],
) -> dict[AssetKey, str]:
    rerun: dict[AssetKey, str] = {}
    for k in topo:
        node = graph.get(k)
        code = node.code_version or ""
        parents = sorted(node.parent_keys, key=str)
        dv = versions[k].get(p)
        upstream = [q for q in parents if q in rerun]
        if not parents:
            if dv is not None:
                if "@" not in dv:
                    rerun[k] = "ingested before its code version was recorded"
                elif (recorded := dv.rpartition("@")[2]) != code:
                    rerun[k] = f"code version {recorded} -> {code}"
            continue
        if dv is None:
            if k not in targets:
                continue  # on demand and never built for this inspection
            if upstream:
                rerun[k] = f"upstream {_names(upstream)} re-runs"
            elif all(versions[q].get(p) is not None for q in parents if q in targets):
                rerun[k] = "never materialized"
            continue
        if upstream:
            rerun[k] = f"upstream {_names(upstream)} re-runs"
            continue
        if not _matches(dv, code, parents, versions, p):
            mine = latest_id[k].get(p, 0)
            newer = [q for q in parents if latest_id[q].get(p, 0) > mine]
            rerun[k] = (
                f"upstream {_names(newer)} materialized again since"
                if newer
                else f"code version now {code}"
            )
    return rerun


def _matches(
    dv: str,
    code: str,
    parents: list[AssetKey],
    versions: Mapping[AssetKey, Mapping[str, str]],
    p: str,
) -> bool:
    """Would the asset's recorded data version be produced again from the current code
    version and its parents' current versions?"""
    choices: list[list[str]] = []
    for q in parents:
        pv = versions[q].get(p)
        if pv is not None:
            choices.append([_partition_input_version(pv)])
        else:
            # never materialized here: Dagster records INITIAL when the parent has no
            # materialization anywhere, else the hash of nothing; accept either, since
            # another inspection materializing it later must not mark this one stale
            choices.append([INITIAL_INPUT_VERSION, _partition_input_version(None)])
    combos: list[dict[AssetKey, str]] = [{}]
    for q, opts in zip(parents, choices, strict=True):
        combos = [{**c, q: o} for c in combos for o in opts]
    return any(logical_data_version(code, c) == dv for c in combos)
