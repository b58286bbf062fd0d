"""Helpers that turn domain results into Dagster metadata a person can judge at a glance."""

from __future__ import annotations

import base64
import io
from pathlib import Path

from dagster import AssetCheckResult, AssetCheckSeverity, MetadataValue
from PIL import Image

__all__ = ["check_result", "image_md", "path_md"]


def image_md(path: Path, *, max_px: int = 640, title: str = "") -> MetadataValue:
    """Embed an image (downscaled, PNG) in the UI as markdown."""
    with Image.open(path) as im:
        im = im.convert("RGB")
        im.thumbnail((max_px, max_px))
        buf = io.BytesIO()
        im.save(buf, format="PNG", optimize=True)
    b64 = base64.b64encode(buf.getvalue()).decode("ascii")
    return MetadataValue.md(f"![{title or path.name}](data:image/png;base64,{b64})")


def path_md(path: Path) -> MetadataValue:
    return MetadataValue.path(str(path))


def check_result(outcome) -> AssetCheckResult:
    """A domain check (``name, passed, severity "ERROR"/"WARN", description, metadata``,
    e.g. :class:`~bridge_pipeline.reconstruction.CheckOutcome`) as Dagster's result."""
    return AssetCheckResult(
        check_name=outcome.name,
        passed=outcome.passed,
        severity=AssetCheckSeverity.ERROR
        if outcome.severity == "ERROR"
        else AssetCheckSeverity.WARN,
        description=outcome.description,
        metadata=outcome.metadata,
    )
