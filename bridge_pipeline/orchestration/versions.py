"""Each asset's code version: its own domain code version and its own config hash.

A domain package states the version of what it writes (``CODE_VERSION``, bumped when a
change of code changes its output) and its stage config has a hash over every default
setting. An asset's Dagster code version joins the two, so changing the code or a default
of one stage makes exactly that asset and what follows it stale; no two assets share a
version or a hash (dense stereo and the cloud's cleaning hash their settings apart).

The versions are computed when the assets are defined (import time); the functions here
read the domain modules' current values, so a test can change one and see which assets
it touches.
"""

from __future__ import annotations

import importlib

__all__ = ["code_version", "code_versions"]


def code_versions() -> dict[str, str]:
    """Asset name -> code version, from the domain packages as they are now."""
    # by module path: a package may export a function of a submodule's name
    m = importlib.import_module
    cubes = m("bridge_pipeline.cubes.config")
    defects = m("bridge_pipeline.defects.config")
    dense = m("bridge_pipeline.dense.config")
    elements = m("bridge_pipeline.elements.segment")
    gis, ifc, revit = (m(f"bridge_pipeline.export.{n}") for n in ("gis", "ifc", "revit"))
    growth = m("bridge_pipeline.growth.config")
    catalogue = m("bridge_pipeline.images.catalogue")
    mapping = m("bridge_pipeline.mapping.config")
    sparse = m("bridge_pipeline.reconstruction.config")
    report = m("bridge_pipeline.report.stage")

    d = dense.DENSE_PRESETS["default"]
    sparse_hash = sparse.SPARSE_PRESETS["default"].hash[:8]
    return {
        "flight_images": catalogue.CODE_VERSION,
        # the detector's config hash covers its code version and the shipped model's bytes
        "defect_masks": f"{defects.CODE_VERSION}-{defects.preset('default').config_hash()}",
        "sparse_reconstruction": f"{sparse.CODE_VERSION}-{sparse_hash}",
        "dense_reconstruction": f"{dense.DENSE_CODE_VERSION}-{d.stereo_hash[:8]}",
        "georeferenced_cloud": f"{dense.CLOUD_CODE_VERSION}-{d.cloud_hash[:8]}",
        "element_labels": f"{elements.CODE_VERSION}-{elements.ElementsConfig().hash[:8]}",
        # these config hashes include the stage's CODE_VERSION
        "growth_diffs": f"{growth.CODE_VERSION}-{growth.GROWTH_PRESETS['default'].hash[:8]}",
        "mapped_defects": f"{mapping.CODE_VERSION}-{mapping.MAPPING_PRESETS['default'].hash[:8]}",
        "damage_cubes": f"{cubes.CODE_VERSION}-{cubes.CUBES_PRESETS['default'].hash[:8]}",
        "ifc_export": ifc.CODE_VERSION,
        "revit_csv": revit.CODE_VERSION,
        "gis_layers": gis.CODE_VERSION,
        "inspection_report": report.CODE_VERSION,
    }


def code_version(asset: str) -> str:
    """The code version of one asset (:func:`code_versions`)."""
    return code_versions()[asset]
