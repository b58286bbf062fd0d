"""Stage: damage cubes and the element condition record (pure domain code, no dagster).

Turns the mapped defects of one inspection (the ``mapped_defects`` stage's table) into

* the damage cube table: one oriented box per defect with the research report's Table
  5.1 fields, the AASHTO element, defect number and condition state (with its reason),
  quantities in the element's NBE unit, and a defect id that stays the same over
  inspections (defects are matched to the previous inspection's in CRS coordinates);
* the element condition record: per element, and per element and defect number, the
  total quantity and its share in CS1-CS4 (the SNBI element data).

Condition states follow the AASHTO Manual for Bridge Element Inspection (2nd ed., 2019),
encoded in :mod:`bridge_pipeline.core.aashto`. Entry points: :func:`build_damage_cubes`,
:func:`write_cubes`, :func:`read_damage_cubes` (and :func:`photo_files_by_name`, the
photo of each defect's best image). See ``docs/cubes.md``.
"""

from bridge_pipeline.cubes.build import (
    DEFECT_BY_TYPE,
    STATUSES,
    TYPES,
    UNASSIGNED,
    CubesResult,
    build_damage_cubes,
)
from bridge_pipeline.cubes.conditions import (
    FT_PER_M,
    SQFT_PER_M2,
    ElementInfo,
    defect_quantity,
    element_conditions,
    element_infos,
)
from bridge_pipeline.cubes.config import CODE_VERSION, CUBES_PRESETS, CubesConfig
from bridge_pipeline.cubes.io import (
    photo_files_by_name,
    read_damage_cubes,
    read_element_conditions,
    write_cubes,
)
from bridge_pipeline.cubes.schema import (
    DAMAGE_CUBE_COLUMNS,
    DAMAGE_CUBE_SCHEMA,
    ELEMENT_CONDITION_COLUMNS,
    ELEMENT_CONDITION_SCHEMA,
)
from bridge_pipeline.cubes.tracking import PreviousCubes, match_tracks

__all__ = [
    "CODE_VERSION",
    "CUBES_PRESETS",
    "DAMAGE_CUBE_COLUMNS",
    "DAMAGE_CUBE_SCHEMA",
    "DEFECT_BY_TYPE",
    "ELEMENT_CONDITION_COLUMNS",
    "ELEMENT_CONDITION_SCHEMA",
    "FT_PER_M",
    "SQFT_PER_M2",
    "STATUSES",
    "TYPES",
    "UNASSIGNED",
    "CubesConfig",
    "CubesResult",
    "ElementInfo",
    "PreviousCubes",
    "build_damage_cubes",
    "defect_quantity",
    "element_conditions",
    "element_infos",
    "match_tracks",
    "photo_files_by_name",
    "read_damage_cubes",
    "read_element_conditions",
    "write_cubes",
]
