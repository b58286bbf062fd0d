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


def _m(package: str, module: str):
    # by module path: a package may export a function of a submodule's name
    return importlib.import_module(f"bridge_pipeline.{package}.{module}")


def _hashed(module: tuple[str, str], presets: str) -> str:
    """``<CODE_VERSION>-<default preset's hash>`` of a stage config module."""
    mod = _m(*module)
    return f"{mod.CODE_VERSION}-{getattr(mod, presets)['default'].hash[:8]}"


def _detector() -> str:
    d = _m("defects", "config")
    return f"{d.CODE_VERSION}-{d.preset('default').config_hash()}"


def _elements() -> str:
    e = _m("elements", "segment")
    return f"{e.CODE_VERSION}-{e.ElementsConfig().hash[:8]}"


def _dense():
    return _m("dense", "config").DENSE_PRESETS["default"]


# asset -> how its version is made now (each reads only its own stage's modules: the
# detector's hash reads the shipped model's bytes, once, for defect_masks alone)
_VERSIONS = {
    "flight_images": lambda: _m("images", "catalogue").CODE_VERSION,
    # the detector's config hash covers its code version and the shipped model's bytes
    "defect_masks": _detector,
    "sparse_reconstruction": lambda: _hashed(("reconstruction", "config"), "SPARSE_PRESETS"),
    "dense_reconstruction": lambda: (
        f"{_m('dense', 'config').DENSE_CODE_VERSION}-{_dense().stereo_hash[:8]}"
    ),
    "georeferenced_cloud": lambda: (
        f"{_m('dense', 'config').CLOUD_CODE_VERSION}-{_dense().cloud_hash[:8]}"
    ),
    "element_labels": _elements,
    # these config hashes include the stage's CODE_VERSION
    "growth_diffs": lambda: _hashed(("growth", "config"), "GROWTH_PRESETS"),
    "mapped_defects": lambda: _hashed(("mapping", "config"), "MAPPING_PRESETS"),
    "damage_cubes": lambda: _hashed(("cubes", "config"), "CUBES_PRESETS"),
    "ifc_export": lambda: _m("export", "ifc").CODE_VERSION,
    "revit_csv": lambda: _m("export", "revit").CODE_VERSION,
    "gis_layers": lambda: _m("export", "gis").CODE_VERSION,
    "inspection_report": lambda: _m("report", "stage").CODE_VERSION,
}


def code_versions() -> dict[str, str]:
    """Asset name -> code version, from the domain packages as they are now."""
    return {asset: make() for asset, make in _VERSIONS.items()}


def code_version(asset: str) -> str:
    """The code version of one asset, from its domain package as it is now."""
    return _VERSIONS[asset]()
