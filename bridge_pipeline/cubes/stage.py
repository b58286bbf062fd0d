"""Stage ``damage_cubes``: the 3-D defects in, the damage cubes and the element condition
record out.

:func:`run_damage_cubes` reads what the stage needs from the inspection's layout (the
mapped defects, the element table and whether a bridge was found, the georeference, the
photo behind each mask name) and the previous inspection's cubes to match against,
builds the record (:func:`~bridge_pipeline.cubes.build.build_damage_cubes`) and writes it
into the stage folder (:func:`~bridge_pipeline.cubes.io.write_cubes`).
"""

from __future__ import annotations

import dataclasses

import pandas as pd

from bridge_pipeline.core.contracts import ELEMENTS
from bridge_pipeline.core.layout import CubesLayout, ElementsLayout, InspectionLayout
from bridge_pipeline.cubes.build import CubesResult, build_damage_cubes
from bridge_pipeline.cubes.config import CubesConfig
from bridge_pipeline.cubes.io import photo_files_by_name, read_damage_cubes, write_cubes
from bridge_pipeline.elements.io import no_bridge_reason
from bridge_pipeline.mapping import read_defects3d
from bridge_pipeline.reconstruction import read_georeference

__all__ = ["CubesRun", "run_damage_cubes"]


@dataclasses.dataclass(frozen=True)
class CubesRun:
    """The record built, and the mapped defects and elements it was built from (for the
    checks)."""

    result: CubesResult
    defects3d: pd.DataFrame
    elements: pd.DataFrame | None = None


def run_damage_cubes(
    lay: InspectionLayout,
    out: CubesLayout,
    config: CubesConfig,
    *,
    previous: InspectionLayout | None = None,
) -> CubesRun:
    """Build the inspection's damage cubes and condition record and write them to ``out``.

    ``previous``: the bridge's previous inspection with cubes (matched against: a matched
    defect keeps its id and reports its growth), None for a baseline.

    Raises
    ------
    ValueError
        An input does not follow its contract (the message says which and why).
    """
    defects = read_defects3d(lay.mapping)
    labelled = lay.has(ElementsLayout)
    elements = ELEMENTS.read(lay.elements.table) if labelled else None
    result = build_damage_cubes(
        defects,
        bridge_id=lay.key.bridge,
        inspection_date=lay.key.date,
        georeference=read_georeference(lay.sparse),
        elements=elements,
        previous=read_damage_cubes(previous.cubes) if previous else None,
        config=config,
        image_suffix=photo_files_by_name(lay.images),
        no_bridge=no_bridge_reason(lay.elements) if labelled else None,
    )
    write_cubes(result, out)
    return CubesRun(result=result, defects3d=defects, elements=elements)
