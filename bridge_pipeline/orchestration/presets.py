"""Launchpad config to a stage config: a named preset with the fields a user overrode."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dagster import Failure

__all__ = ["preset_with_overrides"]


def preset_with_overrides(presets: Mapping[str, Any], name: str, **overrides: Any) -> Any:
    """``presets[name]`` with every override that is not None applied (``.replace``).

    Raises
    ------
    dagster.Failure
        An unknown preset, or an override the stage config refuses (no retries: the run
        config has to change).
    """
    if name not in presets:
        raise Failure(f"unknown preset {name!r}; choose one of {sorted(presets)}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    try:
        return presets[name].replace(**changes)
    except ValueError as exc:
        raise Failure(str(exc), allow_retries=False) from exc
