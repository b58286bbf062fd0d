"""Asset ``element_labels``: every point of the cloud on a named AASHTO element.

A thin adapter over :func:`bridge_pipeline.elements.run_elements`. The recipe (the
report's ordered segmentation steps and the cluster names) is the bridge's
``<store>/<bridge>/elements.yaml`` when a person has written one, or YAML pasted into the
launchpad config (which wins); without either the automatic path names the elements from
geometry. Labels carry over from the bridge's previous labelled inspection. Writing,
editing (so that it parses to other steps or names) or removing ``elements.yaml`` makes
the bridge's labelled partitions stale for the stale-rerun sensor and the backfill
command (:func:`bridge_pipeline.elements.recipe_change`; the recipe's hash is in each
materialization's metadata). Dagster's own staleness view does not see the file.
"""

from dagster import (
    AssetCheckResult,
    AssetCheckSeverity,
    AssetCheckSpec,
    AssetExecutionContext,
    Config,
    Failure,
    MaterializeResult,
    MetadataValue,
    asset,
)
from pydantic import Field

from bridge_pipeline.core.layout import (
    ElementsLayout,
)
from bridge_pipeline.elements import ElementsConfig, RecipeError, run_elements
from bridge_pipeline.orchestration.assets.georeferenced_cloud import georeferenced_cloud
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.metadata import image_md
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.previous import previous_inspection
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version

# kept for importers of these names (orchestration/jobs.py used them)


class ElementLabelsConfig(Config):
    recipe_yaml: str = Field(
        default="",
        description="a whole segmentation recipe (YAML); wins over the bridge's elements.yaml",
    )
    carry_over: bool = Field(
        default=True, description="take labels from the bridge's previous labelled inspection"
    )


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(ElementsLayout.stage),
    deps=[georeferenced_cloud, sparse_reconstruction],
    code_version=code_version("element_labels"),
    group_name="elements",
    kinds={"las", "parquet"},
    check_specs=[
        AssetCheckSpec(
            "bridge_found",
            asset=ElementsLayout.stage,
            blocking=False,
            description="The cloud shows a bridge: a deck top above the terrain with its "
            "soffit under it, or a recipe (elements.yaml) names the elements. A failure means "
            "no bridge was found (a flight over terrain, or one that never looked under the "
            "deck): the inspection gets no damage cubes and no condition states.",
        ),
    ],
    description="Cloud labelled by element (LAS classification + element_id, PLY) and the "
    "element table with AASHTO numbers and quantities (m2 / sq ft, m / ft, each).",
)
def element_labels(
    context: AssetExecutionContext, config: ElementLabelsConfig, store: StoreResource
) -> MaterializeResult:
    lay = store.layout(inspection_key(context))
    prev = previous_inspection("element_labels", lay) if config.carry_over else None
    try:
        with lay.writing(ElementsLayout) as out:
            result = run_elements(
                lay.cloud,
                lay.sparse,
                out,
                recipe_path=lay.recipe,
                recipe_override=config.recipe_yaml or None,
                previous_dir=prev.elements if prev else None,
                previous_sparse_dir=prev.sparse if prev else None,
                config=ElementsConfig(),
            )
    except RecipeError as exc:
        raise Failure(f"element recipe: {exc}", allow_retries=False) from exc
    s = result.summary
    previews = {
        name: image_md(path, title=name)
        for name, path in (
            ("preview_top", lay.elements.preview_top),
            ("preview_side", lay.elements.preview_side),
        )
        if path.is_file()
    }
    reason = s.get("no_bridge_reason")
    found = AssetCheckResult(
        check_name="bridge_found",
        passed=bool(s.get("bridge_found", True)),
        severity=AssetCheckSeverity.ERROR,
        description=reason or f"{int(s.get('element_count', 0))} elements named",
    )
    return MaterializeResult(
        check_results=[found],
        metadata={
            "bridge_found": reason or "yes",
            "method": s.get("method", ""),
            "recipe_source": s.get("recipe_source") or "none (automatic)",
            "recipe_hash": s.get("recipe_hash") or "",
            "recipe_file": str(lay.recipe),
            "previous_inspection": str(prev.key) if prev else "none",
            "carry_over_share": float(s.get("carry_over_share") or 0.0),
            "points": int(s.get("point_count", 0)),
            "bridge_points": int(s.get("bridge_point_count", 0)),
            "elements": int(s.get("element_count", 0)),
            "element_table": MetadataValue.md(_table_md(result.table)),
            **previews,
        },
    )


def _table_md(rows: list[dict]) -> str:
    head = "| id | name | AASHTO | quantity | points |\n|---|---|---|---|---|\n"
    body = "".join(
        f"| {r.get('element_id', '')} | {r.get('name', '')} | {r.get('aashto_element', '') or ''}"
        f" | {r.get('quantity', '')} {r.get('unit', '')} | {r.get('point_count', '')} |\n"
        for r in rows[:60]
    )
    return head + body
