"""Stage 5: structural elements of the bridge (AASHTO elements) in the dense cloud.

Pure domain code (no Dagster). :func:`run_elements` reads the georeferenced cloud and
writes the labelled cloud (PLY, LAS with ``element_id``), the element table with AASHTO
quantities and previews; :func:`segment` does the work on arrays. A person-editable
recipe (report section 3.4: normal region from a seed, GMM, agglomerative clustering,
label map) wins over the automatic geometric path; a previous inspection's labels win
where the clouds overlap. See ``docs/elements.md``.
"""

from bridge_pipeline.elements.auto import BridgeFrame, auto_segment, estimate_frame
from bridge_pipeline.elements.io import (
    ElementsResult,
    previous_in_frame,
    read_labelled,
    recipe_change,
)
from bridge_pipeline.elements.recipe import (
    AASHTO_BY_TYPE,
    ElementLabel,
    Recipe,
    RecipeError,
    Step,
    load_recipe,
    parse_recipe,
)
from bridge_pipeline.elements.segment import (
    ElementsConfig,
    PreviousLabels,
    Segmentation,
    element_table,
    segment,
)
from bridge_pipeline.elements.stage import run_elements

__all__ = [
    "AASHTO_BY_TYPE",
    "BridgeFrame",
    "ElementLabel",
    "ElementsConfig",
    "ElementsResult",
    "PreviousLabels",
    "Recipe",
    "RecipeError",
    "Segmentation",
    "Step",
    "auto_segment",
    "element_table",
    "estimate_frame",
    "load_recipe",
    "parse_recipe",
    "previous_in_frame",
    "read_labelled",
    "recipe_change",
    "run_elements",
    "segment",
]
