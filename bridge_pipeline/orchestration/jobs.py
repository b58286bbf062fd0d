"""Jobs: one run per inspection through the whole graph."""

from __future__ import annotations

from dagster import AssetSelection, define_asset_job

# Materialized on demand (launchpad, backfills), not by the per-upload job: the automatic
# element path needs the deck top and soffit in the cloud, and the CPU dense stage does
# not yet cover them on the sample flight (see docs/dense.md and docs/elements.md).
ON_DEMAND = ("element_labels",)

inspection_job = define_asset_job(
    "inspection_job",
    selection=AssetSelection.all() - AssetSelection.assets(*ON_DEMAND),
    # partitioned by bridge x inspection date, inferred from the assets
    description="Every stage for one inspection (bridge x date), from the upload to the "
    f"exports, except {', '.join(ON_DEMAND)} (on demand).",
)
