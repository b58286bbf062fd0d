"""Jobs: one run per inspection through the whole graph."""

from __future__ import annotations

from dagster import AssetKey, AssetSelection, define_asset_job

from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
from bridge_pipeline.orchestration.staleness import InputCheck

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
    description="Every stage for one inspection (bridge x date), from the upload to the "
    "exports.",
)


def inspection_targets(asset_graph) -> set[AssetKey]:
    """The assets every inspection is expected to have: the job's selection (all)."""
    return set(asset_graph.materializable_asset_keys)


# What each asset reads of the previous inspection of the same bridge (outside Dagster's
# dependency graph; the stale scan checks it): see the assets' modules.
PREVIOUS_INSPECTION_DEPS: dict[str, tuple[str, ...]] = {
    "growth_diffs": ("flight_images", "sparse_reconstruction", "defect_masks"),
    "sparse_reconstruction": ("sparse_reconstruction",),
    "damage_cubes": ("damage_cubes",),
    "inspection_report": ("damage_cubes",),
    "element_labels": ("element_labels",),
}


def previous_inspection_deps() -> dict[AssetKey, tuple[AssetKey, ...]]:
    return {
        AssetKey(k): tuple(AssetKey(d) for d in deps)
        for k, deps in PREVIOUS_INSPECTION_DEPS.items()
    }


def input_checks(store: LocalArtifactStore) -> dict[AssetKey, InputCheck]:
    """Per asset, the check of an input that is a file a person edits, not an asset
    (:func:`~bridge_pipeline.orchestration.staleness.scan_stale`): a bridge's
    ``elements.yaml`` for ``element_labels``."""
    from bridge_pipeline.elements import recipe_change
    from bridge_pipeline.orchestration.assets.element_labels import RECIPE_FILE
    from bridge_pipeline.orchestration.assets.element_labels import STAGE as ELEMENTS

    def recipe(key: InspectionKey) -> str | None:
        return recipe_change(store.stage_dir(key, ELEMENTS), store.root / key.bridge / RECIPE_FILE)

    return {AssetKey(ELEMENTS): recipe}


def run_tags_for(asset_graph, keys) -> dict[str, str]:
    """Run tags for a run of ``keys``: the heavy tag when any of them is heavy."""
    values = sorted({v for k in keys if (v := asset_graph.get(k).tags.get(HEAVY_TAG))})
    return {HEAVY_TAG: ",".join(values)} if values else {}
