"""Stage ``element_labels``: the georeferenced cloud in, every point labelled with its
bridge element, and the element table (AASHTO element, quantity) out.

:func:`run_elements` is what the asset calls: the bridge's recipe (``elements.yaml``)
when there is one, else the automatic segmentation; labels carried over from the
previous labelled inspection; the labelled cloud (PLY in the local frame, LAS in the
CRS), the element table (:data:`bridge_pipeline.core.contracts.ELEMENTS`), a summary and
previews, written into the stage folder (:class:`~bridge_pipeline.core.layout.ElementsLayout`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from pathlib import Path
from typing import Any

import laspy
import numpy as np
import pandas as pd

from bridge_pipeline.core.atomic import atomic_file, write_text_atomic
from bridge_pipeline.core.contracts import ELEMENTS
from bridge_pipeline.core.layout import CloudLayout, ElementsLayout, SparseLayout
from bridge_pipeline.elements.auto import AutoSegmentError
from bridge_pipeline.elements.io import (
    _EMPTY_TABLE,
    ElementsResult,
    _colours,
    _georeference,
    _no_elements,
    _preview,
    _write_ply,
    previous_in_frame,
)
from bridge_pipeline.elements.recipe import (
    Recipe,
    load_recipe,
    parse_recipe,
)
from bridge_pipeline.elements.segment import (
    ElementsConfig,
    Segmentation,
    segment,
)

__all__ = ["run_elements"]


def run_elements(
    cloud_dir: CloudLayout | Path,
    sparse_dir: SparseLayout | Path | None,
    out_dir: ElementsLayout | Path,
    *,
    recipe_path: Path | None = None,
    recipe_override: dict[str, Any] | str | None = None,
    previous_dir: ElementsLayout | Path | None = None,
    previous_sparse_dir: SparseLayout | Path | None = None,
    config: ElementsConfig | None = None,
) -> ElementsResult:
    """Segment the georeferenced cloud of one inspection into elements and write outputs.

    Parameters
    ----------
    cloud_dir : CloudLayout or Path
        The ``georeferenced_cloud`` folder (its local-frame cloud).
    sparse_dir : SparseLayout, Path or None
        The sparse stage folder (its georeference); without it the LAS is written in the
        local frame without a CRS.
    out_dir : ElementsLayout or Path
        Empty folder to write into.
    recipe_path : Path, optional
        ``elements.yaml`` kept per bridge; used when it exists.
    recipe_override : dict or str, optional
        A whole recipe (e.g. from launchpad config); wins over ``recipe_path``.
    previous_dir, previous_sparse_dir : ElementsLayout / SparseLayout or Path, optional
        The previous inspection's element folder and sparse folder, for carry-over.
    config : ElementsConfig, optional
    """
    from bridge_pipeline.dense import read_ply

    config = config or ElementsConfig()
    cloud, out = CloudLayout.of(cloud_dir), ElementsLayout.of(out_dir)
    previous = ElementsLayout.of(previous_dir) if previous_dir is not None else None
    xyz, normals, rgb = read_ply(cloud.local_ply)
    recipe, recipe_source = _choose_recipe(recipe_override, recipe_path)
    geo = _georeference(sparse_dir)
    origin = np.asarray(geo.origin_crs_m, float) if geo and geo.origin_crs_m else None
    previous_labels = None
    if previous is not None:
        pgeo = _georeference(previous_sparse_dir)
        porigin = np.asarray(pgeo.origin_crs_m, float) if pgeo and pgeo.origin_crs_m else None
        previous_labels = previous_in_frame(previous, porigin, origin)
    no_bridge = None
    try:
        seg = segment(xyz, normals, recipe=recipe, previous=previous_labels, config=config)
    except AutoSegmentError as exc:
        no_bridge = f"no bridge found in the point cloud: {exc}"
        seg = _no_elements(len(xyz))

    out.dir.mkdir(parents=True, exist_ok=True)
    colours = _colours(seg.labels, len(seg.elements))
    files, georef = _write_clouds(out, xyz, normals, rgb, seg, geo, origin)
    files.update(_write_table(out, seg.table))
    files.update(_write_previews(out, xyz, normals, seg, colours))
    counts = (
        np.bincount(seg.labels[seg.labels >= 0], minlength=len(seg.elements))
        if seg.elements
        else np.zeros(0, int)
    )
    summary = {
        "method": seg.method,
        "bridge_found": no_bridge is None,
        "no_bridge_reason": no_bridge,
        "recipe_hash": recipe.hash if recipe else None,
        "recipe_source": recipe_source,
        "carry_over_share": round(seg.carry_over_share, 6),
        "previous_dir": str(previous.dir) if previous is not None else None,
        "point_count": len(xyz),
        "bridge_point_count": int((seg.labels >= 0).sum()),
        "element_count": len(seg.elements),
        "georeferenced": georef,
        "config": dataclasses.asdict(config),
        "elements": [
            {**dataclasses.asdict(e), "point_count": int(c)}
            for e, c in zip(seg.elements, counts, strict=True)
        ],
        "files": files,
    }
    write_text_atomic(out.summary, json.dumps(summary, indent=1))
    return ElementsResult(out_dir=out.dir, summary=summary, table=seg.table)


def _choose_recipe(
    recipe_override: dict[str, Any] | str | None, recipe_path: Path | None
) -> tuple[Recipe | None, str | None]:
    """The recipe to segment with and where it came from: the override (``"override"``),
    else the bridge's recipe file when it exists (its path), else none (automatic)."""
    if recipe_override:
        return parse_recipe(recipe_override, source="recipe_override"), "override"
    if recipe_path is not None and Path(recipe_path).exists():
        return load_recipe(recipe_path), str(recipe_path)
    return None, None


def _write_clouds(
    out: ElementsLayout, xyz, normals, rgb, seg: Segmentation, geo, origin
) -> tuple[dict[str, str], bool]:
    """The labelled cloud as PLY (local frame, m), LAS and LAZ (the CRS when the
    georeference places the model, else the local frame); the summary's file entries and
    whether the LAS is georeferenced."""
    _write_ply(out.local_ply, xyz, normals, rgb, seg.labels, seg.class_code)
    georef = bool(geo and geo.georeferenced and geo.crs_wkt and origin is not None)
    xyz_crs = geo.to_crs(xyz) if georef else xyz
    offset = np.round(origin) if georef else np.round(xyz.min(axis=0))
    from bridge_pipeline.dense import write_las

    laz = bool(laspy.LazBackend.detect_available())  # lazrs is a dependency; a custom
    # install may lack it
    write_las(
        out.las,
        xyz_crs,
        rgb,
        geo.crs_wkt if georef else None,
        offset_m=offset,
        classification=seg.class_code,
        extra={"element_id": np.asarray(seg.labels, np.int32)},
        laz_path=out.laz if laz else None,
    )
    files = {"ply_local": out.local_ply.name, "las": out.las.name}
    if laz:
        files["laz"] = out.laz.name
    return files, georef


def _element_frame(rows: list[dict]) -> pd.DataFrame:
    """The element table in the columns and order of the ELEMENTS contract."""
    df = pd.DataFrame(rows) if rows else _EMPTY_TABLE
    missing = [c for c in ELEMENTS.columns if c not in df.columns]
    if missing:
        raise ValueError(f"{ELEMENTS.name}: the segmentation gave no column(s) {missing}")
    return df.loc[:, list(ELEMENTS.columns)]


def _write_table(out: ElementsLayout, rows: list[dict]) -> dict[str, str]:
    """The element table as Parquet and CSV; the summary's file entries."""
    df = _element_frame(rows)
    with atomic_file(out.table) as tmp:
        df.to_parquet(tmp, index=False)
    with atomic_file(out.csv) as tmp:
        df.to_csv(tmp, index=False)
    return {"table_parquet": out.table.name, "table_csv": out.csv.name}


def _write_previews(
    out: ElementsLayout, xyz, normals, seg: Segmentation, colours
) -> dict[str, str]:
    """Top view (x, y) and side view (along the bridge axis, z) of the points coloured by
    element; the summary's file entries."""
    _preview(xyz[:, :2], colours, out.preview_top)
    side_axis = np.array([1.0, 0.0])
    if seg.method == "auto" or seg.elements:
        from bridge_pipeline.elements.auto import estimate_frame

        with contextlib.suppress(ValueError):
            side_axis = estimate_frame(xyz, normals).axis
    _preview(np.stack([xyz[:, :2] @ side_axis, xyz[:, 2]], axis=1), colours, out.preview_side)
    return {"preview_top": out.preview_top.name, "preview_side": out.preview_side.name}
