"""Inspection partitions: bridge x inspection date, both dynamic.

Every stage asset uses :data:`inspection_partitions`. Keys are validated by
:func:`bridge_pipeline.core.ids.validate_inspection_key` before they are added: Dagster
accepts a dynamic key containing ``|`` and it then breaks every multi-partition key.
"""

from __future__ import annotations

from dagster import (
    AssetExecutionContext,
    DagsterInstance,
    DynamicPartitionsDefinition,
    MultiPartitionKey,
    MultiPartitionsDefinition,
)

from bridge_pipeline.core.ids import validate_inspection_key
from bridge_pipeline.core.store import InspectionKey

__all__ = [
    "BRIDGE_DIM",
    "DATE_DIM",
    "INSPECTION_TAG",
    "UPLOAD_HASH_TAG",
    "bridge_partitions",
    "date_partitions",
    "inspection_key",
    "inspection_partitions",
    "inspection_tags",
    "partition_key",
    "register_inspection",
]

BRIDGE_DIM = "bridge"
DATE_DIM = "inspection_date"

bridge_partitions = DynamicPartitionsDefinition(name=BRIDGE_DIM)
date_partitions = DynamicPartitionsDefinition(name=DATE_DIM)
inspection_partitions = MultiPartitionsDefinition(
    {BRIDGE_DIM: bridge_partitions, DATE_DIM: date_partitions}
)


# Every run of an inspection carries it: the run queue (dagster.yaml) runs at most one run
# per value at a time, and `bridge-pipeline process` refuses while one is in progress.
INSPECTION_TAG = "bridge_pipeline/inspection"
# The content hash of the upload a run processes (sensor and `bridge-pipeline process`).
UPLOAD_HASH_TAG = "bridge_pipeline/upload_hash"


def inspection_tags(key: InspectionKey) -> dict[str, str]:
    """Run tags naming the inspection a run is for (the run queue limits them per value)."""
    return {
        "bridge_pipeline/bridge": key.bridge,
        "bridge_pipeline/date": key.date,
        INSPECTION_TAG: str(key),
    }


def partition_key(key: InspectionKey) -> MultiPartitionKey:
    return MultiPartitionKey({BRIDGE_DIM: key.bridge, DATE_DIM: key.date})


def inspection_key(context: AssetExecutionContext) -> InspectionKey:
    """The (validated) inspection an asset run is for."""
    dims = context.partition_key.keys_by_dimension
    return InspectionKey(dims[BRIDGE_DIM], dims[DATE_DIM])


def missing_partition_keys(
    instance: DagsterInstance, bridge: str, date: str
) -> dict[str, list[str]]:
    """The dynamic keys of this inspection not registered yet, by dimension name."""
    validate_inspection_key(bridge, date)
    out: dict[str, list[str]] = {}
    for name, key in ((BRIDGE_DIM, bridge), (DATE_DIM, date)):
        if not instance.has_dynamic_partition(name, key):
            out[name] = [key]
    return out


def register_inspection(instance: DagsterInstance, bridge: str, date: str) -> InspectionKey:
    """Validate and add both dynamic keys (only those missing). Returns the key."""
    for name, keys in missing_partition_keys(instance, bridge, date).items():
        instance.add_dynamic_partitions(name, keys)
    return InspectionKey(bridge, date)
