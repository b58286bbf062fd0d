"""The previous inspection of the same bridge: the one rule, and what each asset reads.

Some assets read the bridge's previous inspection besides their own inspection's stages
(growth against the last photos, co-registration to the last model, tracking against
the last cubes). Which inspection that is, is decided here for all of them: the latest
earlier inspection of the bridge whose stages the asset reads all finished
(:meth:`InspectionLayout.previous <bridge_pipeline.core.layout.InspectionLayout.previous>`).
The same table tells the stale scan what each asset depends on outside Dagster's graph.
"""

from __future__ import annotations

from dagster import AssetKey

from bridge_pipeline.core.layout import (
    CubesLayout,
    DefectsLayout,
    ElementsLayout,
    ImagesLayout,
    InspectionLayout,
    SparseLayout,
    StageLayout,
)
from bridge_pipeline.core.store import InspectionKey

__all__ = ["PREVIOUS_READS", "previous_inspection", "previous_inspection_deps"]

# asset -> the stages of the previous inspection it reads
PREVIOUS_READS: dict[str, tuple[type[StageLayout], ...]] = {
    "growth_diffs": (ImagesLayout, SparseLayout, DefectsLayout),
    "sparse_reconstruction": (SparseLayout,),
    "element_labels": (ElementsLayout, SparseLayout),
    "damage_cubes": (CubesLayout,),
    "inspection_report": (CubesLayout,),
}


def previous_inspection(
    asset: str, layout: InspectionLayout, date: str | None = None
) -> InspectionLayout | None:
    """The previous inspection ``asset`` reads for ``layout``'s inspection; None for the
    first inspection of a bridge (or one whose earlier inspections lack those stages).

    ``date`` names it instead (an operator's override); it must be an earlier inspection
    of the same bridge with those stages finished.

    Raises
    ------
    ValueError
        ``date`` is not a valid date, not earlier, or its inspection lacks the stages.
    """
    stages = PREVIOUS_READS[asset]
    if not date:
        return layout.previous(*stages)
    key = layout.key
    prev = InspectionLayout(layout.store, InspectionKey(key.bridge, date))
    missing = [c.stage for c in stages if not prev.has(c)]
    if prev.key.date >= key.date or missing:
        raise ValueError(
            f"{prev.key} cannot be the baseline of {key}: "
            + ("it is not earlier" if prev.key.date >= key.date else f"{missing} not finished")
        )
    return prev


def previous_inspection_deps() -> dict[AssetKey, tuple[AssetKey, ...]]:
    """:data:`PREVIOUS_READS` as asset keys, for the stale scan."""
    return {
        AssetKey(asset): tuple(AssetKey(s.stage) for s in stages)
        for asset, stages in PREVIOUS_READS.items()
    }
