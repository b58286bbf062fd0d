"""What the export assets share: their inputs, read from the inspection's layout."""

import numpy as np

from bridge_pipeline.core.contracts import ELEMENTS
from bridge_pipeline.core.layout import (
    ElementsLayout,
    InspectionLayout,
)
from bridge_pipeline.cubes import read_damage_cubes, read_element_conditions
from bridge_pipeline.elements.io import EMPTY_ELEMENTS, read_labelled
from bridge_pipeline.reconstruction import read_georeference


def export_inputs(lay: InspectionLayout):
    """Cubes, conditions, georeference, element table and labelled points (or empty)."""
    cubes = read_damage_cubes(lay.cubes).damage_cubes
    conditions = read_element_conditions(lay.cubes)
    geo = read_georeference(lay.sparse)
    if lay.has(ElementsLayout):
        elements = ELEMENTS.read(lay.elements.table)
        xyz, index = read_labelled(lay.elements)
    else:
        elements, xyz, index = EMPTY_ELEMENTS, np.zeros((0, 3)), np.zeros(0, np.int32)
    return cubes, conditions, geo, elements, xyz, index


def elements_note(lay: InspectionLayout) -> str:
    if lay.has(ElementsLayout):
        return ElementsLayout.stage
    return f"none: {ElementsLayout.stage} not materialized (defects only)"
