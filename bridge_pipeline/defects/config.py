"""Configuration of the defect stage: which detector, its parameters, and their hash.

A :class:`DetectorConfig` is a frozen dataclass. Its :meth:`~DetectorConfig.config_hash`
covers every parameter, the crack model file's content (so a retrained model re-runs the
stage) and :data:`CODE_VERSION` (bumped when the stage's code changes its results): the
Dagster asset uses it as its code version, so changing any of them re-runs this stage and
what follows it, nothing upstream.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any, Literal

from bridge_pipeline.defects.blackhat import ReportParams
from bridge_pipeline.defects.classifier import ClassifierParams
from bridge_pipeline.defects.measure import MeasureParams
from bridge_pipeline.defects.model import DEFAULT_MODEL_PATH, file_sha256
from bridge_pipeline.defects.spall import SpallParams

__all__ = ["CODE_VERSION", "DETECTORS", "DetectorConfig", "preset"]

# Bump when a change of code (not of parameters) changes masks or measurements.
CODE_VERSION = "defects-1"

DETECTORS = ("default", "report")


@dataclasses.dataclass(frozen=True)
class DetectorConfig:
    """Everything that decides the output of the defect stage.

    Attributes
    ----------
    detector : {"default", "report"}
        ``default``: the trained pixel classifier (:mod:`~bridge_pipeline.defects.classifier`);
        ``report``: the section 4.1 morphological chain (:mod:`~bridge_pipeline.defects.blackhat`).
    model_path : str or None
        Crack model file of the default detector; None is the model shipped in the package.
    classifier, report, spall, measure
        Parameters of each part.
    tile_px, tile_overlap_px : int
        Photos larger than ``tile_px`` on a side are processed in overlapping tiles (px),
        which bounds memory on huge images without changing results elsewhere.
    """

    detector: Literal["default", "report"] = "default"
    model_path: str | None = None
    classifier: ClassifierParams = dataclasses.field(default_factory=ClassifierParams)
    report: ReportParams = dataclasses.field(default_factory=ReportParams)
    spall: SpallParams = dataclasses.field(default_factory=SpallParams)
    measure: MeasureParams = dataclasses.field(default_factory=MeasureParams)
    tile_px: int = 4096
    tile_overlap_px: int = 256

    def __post_init__(self) -> None:
        if self.detector not in DETECTORS:
            raise ValueError(f"unknown detector {self.detector!r}; choose one of {DETECTORS}")
        if self.tile_overlap_px < 0 or self.tile_px < 4 * self.tile_overlap_px:
            raise ValueError(
                f"need tile_px >= 4 * tile_overlap_px >= 0, got {self.tile_px}, "
                f"{self.tile_overlap_px}"
            )

    @property
    def resolved_model_path(self) -> Path:
        return Path(self.model_path) if self.model_path else DEFAULT_MODEL_PATH

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def config_hash(self) -> str:
        """16 hex digits over parameters, code version and (default detector) model bytes.

        Raises
        ------
        FileNotFoundError
            When the default detector's model file is missing.
        """
        payload: dict[str, Any] = {"code_version": CODE_VERSION, "config": self.to_dict()}
        if self.detector == "default":
            path = self.resolved_model_path
            if not path.is_file():
                raise FileNotFoundError(f"crack model file not found: {path}")
            payload["config"]["model_path"] = None  # where it lies does not matter
            payload["model_sha256"] = file_sha256(path)
        else:
            # Parameters of the unused detector do not change the output.
            payload["config"].pop("classifier")
            payload["config"].pop("model_path")
        blob = json.dumps(payload, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def preset(name: str) -> DetectorConfig:
    """The named detector with its default parameters (``default`` or ``report``)."""
    if name not in DETECTORS:
        raise ValueError(f"unknown detector {name!r}; choose one of {DETECTORS}")
    return DetectorConfig(detector=name)  # type: ignore[arg-type]
