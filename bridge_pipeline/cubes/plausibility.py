"""Checks that a damage record is plausible for a concrete bridge (pure, no dagster).

Each check looks at the record as a whole and says, in one line an inspector can act
on, what is implausible about it. They flag a record to review; none changes it:

- ``defects_on_elements``: at least half the defects lie on a bridge element. A record
  whose defects lie on no element comes from a cloud with no elements labelled
  (``element_labels`` not run) or from a flight with no bridge in it.
- ``crack_widths_plausible``: at most 5 % of the cracks read wider than
  :data:`MAX_CRACK_WIDTH_MM` (beyond any crack the AASHTO condition states describe: a
  joint, a spall's edge, a seam, or not concrete) or narrower than half the resolution
  across the crack their width was read at (a width finer than the photos can show).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pandas as pd

from bridge_pipeline.core.layout import BRIDGE_RECIPE_FILE, ElementsLayout

__all__ = ["MAX_CRACK_WIDTH_MM", "Finding", "check_record"]

MAX_CRACK_WIDTH_MM = 25.0
MIN_ON_ELEMENTS = 0.5
MAX_IMPLAUSIBLE_WIDTHS = 0.05


@dataclasses.dataclass(frozen=True)
class Finding:
    name: str
    passed: bool
    description: str
    metadata: dict[str, Any]


def _on_element(cubes: pd.DataFrame) -> Finding:
    n = len(cubes)
    ids = cubes["element_id"].astype(str).str.strip() if n else pd.Series([], dtype=str)
    on = int((~ids.isin(["", "nan", "None"])).sum()) if n else 0
    share = on / n if n else 1.0
    passed = share >= MIN_ON_ELEMENTS
    text = (
        f"{on} of {n} defects lie on a bridge element ({100 * share:.0f} %)"
        if n
        else "no defects in the record"
    )
    if not passed:
        text += (
            f"; the others are on no element: run {ElementsLayout.stage} (or add "
            f"{BRIDGE_RECIPE_FILE}), and check that the flight shows a bridge"
        )
    return Finding("defects_on_elements", passed, text, {"on_element": on, "defects": n})


def _widths(cubes: pd.DataFrame, mapped: pd.DataFrame | None) -> Finding:
    # the Table 5.1 "cracking" box marks a crack's cube
    cracks = cubes[cubes["cracking"].fillna(False).astype(bool)] if len(cubes) else cubes
    res: dict[str, float] = {}
    if mapped is not None and len(mapped) and "width_gsd_mm" in mapped.columns:
        res = dict(zip(mapped["defect_key"], mapped["width_gsd_mm"], strict=True))
    wide = fine = 0
    for r in cracks.itertuples():
        w = float(r.max_width_mm)
        if not math.isfinite(w):
            continue
        if w > MAX_CRACK_WIDTH_MM:
            wide += 1
        g = float(res.get(r.defect_key, math.nan))
        if math.isfinite(g) and w < 0.5 * g:
            fine += 1
    n = len(cracks)
    bad = wide + fine
    share = bad / n if n else 0.0
    passed = share <= MAX_IMPLAUSIBLE_WIDTHS
    text = (
        f"{wide} of {n} cracks read wider than {MAX_CRACK_WIDTH_MM:.0f} mm and {fine} narrower "
        "than half the resolution their width was read at"
    )
    if not passed:
        text += (
            " (more than 5 %): such widths are joints, seams, spall edges or texture, or "
            "claim more than the photos show; review them before the condition states"
        )
    return Finding(
        "crack_widths_plausible",
        passed,
        text,
        {"cracks": n, "wider_than_max": wide, "finer_than_resolution": fine},
    )


def check_record(cubes: pd.DataFrame, mapped: pd.DataFrame | None = None) -> list[Finding]:
    """The plausibility findings of one inspection's damage cubes (``mapped``: its
    ``defects3d.parquet``, for the resolution each crack's width was read at)."""
    return [_on_element(cubes), _widths(cubes, mapped)]
