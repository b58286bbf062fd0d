"""Asset ``damage_cubes``: the report's damage cubes, AASHTO states, ids kept over years.

A thin adapter over :func:`bridge_pipeline.cubes.stage.run_damage_cubes`. Defects are matched
to the latest earlier inspection of the same bridge that has damage cubes (found through
the store; its key is in the metadata): a matched defect keeps its id and reports its
growth. A rerun of an earlier inspection does not mark this one stale by itself
(rematerialize it, or backfill the bridge's later dates).
"""

import pandas as pd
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

from bridge_pipeline.core.layout import CubesLayout, ElementsLayout
from bridge_pipeline.cubes import (
    CUBES_PRESETS,
)
from bridge_pipeline.cubes.plausibility import check_record
from bridge_pipeline.cubes.stage import run_damage_cubes
from bridge_pipeline.orchestration.assets.element_labels import element_labels
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.mapped_defects import mapped_defects
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.presets import preset_with_overrides
from bridge_pipeline.orchestration.previous import previous_inspection
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version


class DamageCubesConfig(Config):
    preset: str = Field(default="default", description=f"one of {sorted(CUBES_PRESETS)}")


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(CubesLayout.stage),
    deps=[mapped_defects, element_labels, sparse_reconstruction, flight_images],
    code_version=code_version("damage_cubes"),
    group_name="damage",
    kinds={"parquet", "csv"},
    check_specs=[
        AssetCheckSpec(
            "defects_on_elements",
            asset=CubesLayout.stage,
            blocking=False,
            description="At least half the defects lie on a bridge element; a failure means "
            "the record's defects are on no element (element_labels not run, or no bridge in "
            "the flight), so no element condition state reflects them.",
        ),
        AssetCheckSpec(
            "crack_widths_plausible",
            asset=CubesLayout.stage,
            blocking=False,
            description="At most 5 % of the cracks read wider than 25 mm or finer than half "
            "the photos' resolution across them; a failure means widths, and the condition "
            "states set from them, are not those of cracks and need review.",
        ),
        AssetCheckSpec(
            "defect_density_plausible",
            asset=CubesLayout.stage,
            blocking=False,
            description="No element carries more than 2 separate defects per m2 of its area "
            "(or per m of a girder's length); a failure means the detector is probably "
            "reading texture, formwork marks or stains as cracks on that element, and its "
            "condition states need review.",
        ),
    ],
    description="One damage cube per defect (report Table 5.1 fields, AASHTO element, defect "
    "and condition state, id kept across inspections, growth) and the element condition "
    "record (quantity per CS1-CS4).",
)
def damage_cubes(
    context: AssetExecutionContext, config: DamageCubesConfig, store: StoreResource
) -> MaterializeResult:
    cfg = preset_with_overrides(CUBES_PRESETS, config.preset)
    lay = store.layout(inspection_key(context))
    prev = previous_inspection("damage_cubes", lay)
    try:
        with lay.writing(CubesLayout) as out:
            run = run_damage_cubes(lay, out, cfg, previous=prev)
    except ValueError as exc:
        raise Failure(f"damage cubes: {exc}", allow_retries=False) from exc
    result, defects = run.result, run.defects3d
    s = result.summary
    c = result.cubes
    worst = c.sort_values(["condition_state", "max_width_mm"], ascending=False).head(10)
    checks = [
        AssetCheckResult(
            check_name=f.name,
            passed=f.passed,
            severity=AssetCheckSeverity.WARN,
            description=f.description,
            metadata=f.metadata,
        )
        for f in check_record(c, defects, run.elements)
    ]
    return MaterializeResult(
        check_results=checks,
        metadata={
            "defects": len(c),
            "previous_inspection": str(prev.key) if prev else "none (baseline)",
            "status": MetadataValue.json(
                {k: int(v) for k, v in c["status"].value_counts().items()}
            ),
            "condition_states": MetadataValue.json(
                {
                    f"CS{k}": int(v)
                    for k, v in c["condition_state"].value_counts().sort_index().items()
                }
            ),
            "not_found_again": len(result.not_found_again),
            "elements_in_record": int(result.conditions["aashto_defect"].isna().sum()),
            "worst": MetadataValue.md(_worst_md(worst)),
            "config": f"{config.preset} ({cfg.hash[:8]})",
            "damage_cubes": MetadataValue.path(str(lay.cubes.table)),
            "element_conditions": MetadataValue.path(str(lay.cubes.conditions)),
            "unassigned": int(s.get("unassigned", 0)),
            "bridge": s.get("no_bridge") or f"found ({ElementsLayout.stage})",
        },
    )


def _worst_md(rows: pd.DataFrame) -> str:
    head = (
        "| id | component | defect | CS | length m | max width mm | area m2 |\n"
        "|---|---|---|---|---|---|---|\n"
    )
    body = "".join(
        f"| {r.defect_uid} | {r.component} | {r.aashto_defect} | CS{r.condition_state} | "
        f"{r.length_m:.2f} | {r.max_width_mm:.2f} | {r.area_m2:.4f} |\n"
        for r in rows.itertuples()
    )
    return head + body
