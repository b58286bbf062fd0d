"""Synthetic drone flights over parametric concrete bridges, with full ground truth.

The bundled sample and the test oracle of every later stage: a parametric bridge
(:mod:`.bridges`) with procedural concrete (:mod:`.texture`), defects in world coordinates
that grow between dates (:mod:`.defects`), a flight plan with GPS noise (:mod:`.flight`),
a vectorised ray-casting renderer (:mod:`.raycast`, :mod:`.render`), real EXIF
(:mod:`.exif`, :mod:`.geo`) and the ground truth files (:mod:`.truth`), assembled by
:mod:`.generator` and the ``bridge-pipeline synth`` command (:mod:`.cli`).

Pure domain code: nothing here imports dagster. Names are imported lazily so that
importing the package (the CLI does) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "AASHTO_ELEMENTS",
    "BRIDGE_FAMILIES",
    "CAMERA_PRESETS",
    "DEFAULT_ORIGIN",
    "GENERATOR_VERSION",
    "SAMPLE_DATES",
    "TRUTH_DIR",
    "CameraIntrinsics",
    "GeodeticOrigin",
    "SensorOptions",
    "SynthConfig",
    "generate",
    "generate_sample",
    "geodetic_to_world",
    "load_truth",
    "plan_shots",
    "read_gps",
    "read_mask",
    "sample_config",
    "utm_epsg",
    "world_to_geodetic",
]

_WHERE = {
    "AASHTO_ELEMENTS": "bridges",
    "BRIDGE_FAMILIES": "bridges",
    "CAMERA_PRESETS": "camera",
    "CameraIntrinsics": "camera",
    "DEFAULT_ORIGIN": "geo",
    "GeodeticOrigin": "geo",
    "geodetic_to_world": "geo",
    "utm_epsg": "geo",
    "world_to_geodetic": "geo",
    "GENERATOR_VERSION": "generator",
    "SAMPLE_DATES": "generator",
    "SynthConfig": "generator",
    "generate": "generator",
    "generate_sample": "generator",
    "plan_shots": "generator",
    "sample_config": "generator",
    "SensorOptions": "render",
    "TRUTH_DIR": "truth",
    "load_truth": "truth",
    "read_mask": "truth",
    "read_gps": "exif",
}


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'bridge_pipeline.synthetic' has no attribute {name!r}")
    return getattr(importlib.import_module(f"bridge_pipeline.synthetic.{module}"), name)


def __dir__() -> list[str]:
    return sorted(__all__)
