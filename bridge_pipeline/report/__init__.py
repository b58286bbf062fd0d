"""Stage: the inspection's offline 3-D viewer and its summary page (pure domain code).

Two self-contained HTML files that open by double-click, with no network:

* :func:`write_viewer`: the segmented point cloud coloured by element with the damage
  cubes on it (the research report's Figure 5.1), orbit/zoom/pan, click a cube for its
  damage-cube record, filters by element, defect type and condition state, and the
  previous inspection's cubes behind a toggle. Plain WebGL written here, data embedded.
* :func:`write_report`: the inspection summary: header (bridge, date, CRS), the element
  condition table in the shape of the national element record (AASHTO MBEI condition
  states CS1-CS4), growth since the last inspection, the worst defects with thumbnails,
  and links to the viewer and the export files.

Inputs are the tables of ``damage_cubes/`` (``docs/cubes.md``) and ``element_labels/``
(``docs/elements.md``). See ``docs/viewer.md``.
"""

from bridge_pipeline.report.stage import ReportResult, export_links, run_report
from bridge_pipeline.report.summary import (
    CONDITIONS_REQUIRED,
    REPORT_CUBES_REQUIRED,
    make_thumbnail,
    worst_defects,
    write_report,
)
from bridge_pipeline.report.viewer import (
    CUBE_BLUE,
    CUBE_REQUIRED,
    PREVIOUS_COLOUR,
    element_colours,
    viewer_data,
    write_viewer,
)

__all__ = [
    "CONDITIONS_REQUIRED",
    "CUBE_BLUE",
    "CUBE_REQUIRED",
    "PREVIOUS_COLOUR",
    "REPORT_CUBES_REQUIRED",
    "ReportResult",
    "element_colours",
    "export_links",
    "make_thumbnail",
    "run_report",
    "viewer_data",
    "worst_defects",
    "write_report",
    "write_viewer",
]
