"""Jobs: one run per inspection through the whole graph."""

from __future__ import annotations

from dagster import AssetKey, AssetSelection, define_asset_job

from bridge_pipeline.core.layout import ElementsLayout, InspectionLayout
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
from bridge_pipeline.orchestration.previous import previous_inspection_deps
from bridge_pipeline.orchestration.staleness import InputCheck

__all__ = [
    "HEAVY_TAG",
    "input_checks",
    "inspection_job",
    "inspection_targets",
    "previous_inspection_deps",
    "run_tags_for",
]

# Assets tagged with it (sparse and dense reconstruction) are CPU- and memory-heavy. Asset
# tags do not reach runs, and the run queue's tag_concurrency_limits (dagster.yaml) read
# run tags: every run that includes such an asset carries it (run_tags_for).
HEAVY_TAG = "bridge_pipeline/heavy"

inspection_job = define_asset_job(
    "inspection_job",
    selection=AssetSelection.all(),
    # partitioned by bridge x inspection date, inferred from the assets
    # run monitoring fails a run still going after a day (its worker died unnoticed)
    tags={"dagster/max_runtime": str(24 * 3600), HEAVY_TAG: "cpu"},
    description="Every stage for one inspection (bridge x date), from the upload to the exports.",
)


def inspection_targets(asset_graph) -> set[AssetKey]:
    """The assets every inspection is expected to have: the job's selection (all)."""
    return set(asset_graph.materializable_asset_keys)


def input_checks(store: LocalArtifactStore) -> dict[AssetKey, InputCheck]:
    """Per asset, the check of an input that is a file a person edits, not an asset
    (:func:`~bridge_pipeline.orchestration.staleness.scan_stale`): a bridge's
    ``elements.yaml`` for ``element_labels``."""
    from bridge_pipeline.elements import recipe_change

    def recipe(key: InspectionKey) -> str | None:
        lay = InspectionLayout(store, key)
        return recipe_change(lay.elements.dir, lay.recipe)

    return {AssetKey(ElementsLayout.stage): recipe}


def run_tags_for(asset_graph, keys) -> dict[str, str]:
    """Run tags for a run of ``keys``: the heavy tag when any of them is heavy."""
    values = sorted({v for k in keys if (v := asset_graph.get(k).tags.get(HEAVY_TAG))})
    return {HEAVY_TAG: ",".join(values)} if values else {}
