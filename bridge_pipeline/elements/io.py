"""Stage entry point: read the georeferenced cloud, segment, write the labelled outputs.

When the automatic path finds no bridge in the cloud (no deck top above the terrain, or
nothing under it: a flight over terrain, a beach, a car park) and no recipe is given,
the stage still writes its outputs, with every point off the bridge and no element, and
its summary says ``"bridge_found": false`` and why (:func:`no_bridge_reason`). The later
stages read that: no defect enters the record and no condition state is given.

Outputs in ``out_dir`` (an empty folder the store swaps in; the file names are those of
:class:`~bridge_pipeline.core.layout.ElementsLayout`): the labelled cloud in the local frame
(PLY), the labelled cloud in the CRS (LAS 1.4, ASPRS classes, extra dimension
``element_id``, CRS as WKT), the element table (Parquet and CSV, columns of
:data:`~bridge_pipeline.core.contracts.ELEMENTS`), the summary (JSON) and two previews
(top and side, points coloured by element).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge_pipeline.core.atomic import atomic_file
from bridge_pipeline.core.contracts import ELEMENTS
from bridge_pipeline.core.imagefile import write_image_atomic
from bridge_pipeline.core.layout import CloudLayout, ElementsLayout, SparseLayout
from bridge_pipeline.elements.recipe import (
    ElementLabel,
    RecipeError,
    load_recipe,
)
from bridge_pipeline.elements.segment import (
    PreviousLabels,
    Segmentation,
)

__all__ = [
    "EMPTY_ELEMENTS",
    "ElementsResult",
    "InspectionCloud",
    "no_bridge_reason",
    "previous_in_frame",
    "read_inspection_cloud",
    "read_labelled",
    "recipe_change",
]

_PLY_DTYPE = np.dtype(
    [
        *[(c, "<f8") for c in ("x", "y", "z")],
        *[(c, "<f4") for c in ("nx", "ny", "nz")],
        *[(c, "u1") for c in ("red", "green", "blue")],
        ("element_id", "<i4"),
        ("classification", "u1"),
    ]
)


@dataclasses.dataclass(frozen=True)
class ElementsResult:
    """What :func:`run_elements` wrote (paths in ``out_dir``) and its summary figures."""

    out_dir: Path
    summary: dict[str, Any]
    table: list[dict]

    @property
    def files(self) -> dict[str, Path]:
        return {k: self.out_dir / v for k, v in self.summary["files"].items()}


def _palette(k: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.integers(40, 255, (max(k, 1), 3)).astype(np.uint8)


def _colours(labels: np.ndarray, k: int) -> np.ndarray:
    pal = _palette(k)
    rgb = np.full((len(labels), 3), 150, np.uint8)
    rgb[labels >= 0] = pal[labels[labels >= 0]]
    return rgb


def _preview(xy: np.ndarray, rgb: np.ndarray, path: Path, size: int = 800) -> None:
    import cv2

    lo, hi = xy.min(axis=0), xy.max(axis=0)
    scale = (size - 20) / max(float((hi - lo).max()), 1e-6)
    w, h = (np.ceil((hi - lo) * scale).astype(int) + 20).tolist()
    img = np.full((h, w, 3), 255, np.uint8)
    px = ((xy - lo) * scale).astype(int) + 10
    px[:, 1] = h - 1 - px[:, 1]
    img[px[:, 1], px[:, 0]] = rgb[:, ::-1]
    img = cv2.erode(img, np.ones((2, 2), np.uint8))
    write_image_atomic(path, img)


def _write_ply(path: Path, xyz, normals, rgb, labels, cls) -> None:
    n = len(xyz)
    dt = _PLY_DTYPE
    rec = np.empty(n, dt)
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["nx"], rec["ny"], rec["nz"] = normals.T
    rec["red"], rec["green"], rec["blue"] = rgb.T
    rec["element_id"], rec["classification"] = labels, cls
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {n}\n"
        "property double x\nproperty double y\nproperty double z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "property int element_id\nproperty uchar classification\nend_header\n"
    )
    with atomic_file(path) as tmp, open(tmp, "wb") as fh:
        fh.write(head.encode("ascii"))
        fh.write(rec.tobytes())


def _labelled_records(path: ElementsLayout | Path) -> np.ndarray:
    """The vertex records of a labelled PLY (the file, or the element stage's folder)."""
    if isinstance(path, ElementsLayout) or Path(path).is_dir():
        path = ElementsLayout.of(path).local_ply
    path = Path(path)
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    n = int(next(ln.split()[-1] for ln in data[:end].decode().splitlines() if "vertex" in ln))
    return np.frombuffer(data, _PLY_DTYPE, count=n, offset=end)


def read_labelled(path: ElementsLayout | Path) -> tuple[np.ndarray, np.ndarray]:
    """``xyz`` (n, 3) and ``element index`` (n,) of the labelled local-frame PLY (the file,
    or the element stage's folder or layout)."""
    rec = _labelled_records(path)
    return np.stack([rec["x"], rec["y"], rec["z"]], axis=1), rec["element_id"].astype(np.int32)


# The element table of an inspection without element labels: no rows, the key columns.
EMPTY_ELEMENTS = pd.DataFrame(
    {
        "element_index": pd.Series(dtype="int64"),
        **{c: pd.Series(dtype=str) for c in ("element_id", "name", "type")},
    }
)


@dataclasses.dataclass(frozen=True)
class InspectionCloud:
    """An inspection's cloud for the stages after the elements: labelled when
    ``element_labels`` ran (``source == "element_labels"``), else the plain cloud with
    every ``element_index`` -1 and an empty element table."""

    xyz: np.ndarray
    element_index: np.ndarray
    rgb: np.ndarray
    elements: pd.DataFrame
    source: str


def read_inspection_cloud(
    elements_dir: ElementsLayout | Path | None, cloud_dir: CloudLayout | Path
) -> InspectionCloud:
    """The labelled cloud of ``element_labels`` when there is one (its element table read
    through the :data:`~bridge_pipeline.core.contracts.ELEMENTS` contract), else
    ``georeferenced_cloud``'s local-frame cloud.

    Raises
    ------
    FileNotFoundError
        When neither exists.
    """
    elements = ElementsLayout.of(elements_dir) if elements_dir is not None else None
    if elements is not None and elements.local_ply.is_file():
        rec = _labelled_records(elements)
        return InspectionCloud(
            xyz=np.stack([rec["x"], rec["y"], rec["z"]], axis=1),
            element_index=rec["element_id"].astype(np.int64),
            rgb=np.stack([rec["red"], rec["green"], rec["blue"]], axis=1),
            elements=ELEMENTS.read(elements.table),
            source=ElementsLayout.stage,
        )
    path = CloudLayout.of(cloud_dir).local_ply
    if not path.is_file():
        raise FileNotFoundError(f"no cloud at {path}: run {CloudLayout.stage} first")
    from bridge_pipeline.dense import read_ply

    xyz, _, rgb = read_ply(path)
    return InspectionCloud(
        xyz, np.full(len(xyz), -1, np.int64), rgb, EMPTY_ELEMENTS, CloudLayout.stage
    )


def _georeference(sparse_dir: SparseLayout | Path | None):
    """The sparse stage's georeference, or None (no folder, or no georeference in it)."""
    if sparse_dir is None:
        return None
    from bridge_pipeline.reconstruction.model import read_georeference

    try:
        return read_georeference(SparseLayout.of(sparse_dir).dir)
    except FileNotFoundError:
        return None


def previous_in_frame(
    previous_dir: ElementsLayout | Path,
    previous_origin_crs_m: np.ndarray | None,
    current_origin_crs_m: np.ndarray | None,
) -> PreviousLabels:
    """Load a previous inspection's labelled cloud and move it into the current local frame.

    Both clouds are local frames of the same projected CRS, ``xyz_crs = xyz_local +
    origin``; the previous points become ``xyz + previous_origin - current_origin``.
    """
    previous = ElementsLayout.of(previous_dir)
    xyz, labels = read_labelled(previous.local_ply)
    summary = json.loads(previous.summary.read_text(encoding="utf-8"))
    elements = [
        ElementLabel(e["element_id"], e["name"], e["type"], e["aashto_element"])
        for e in summary["elements"]
    ]
    if previous_origin_crs_m is not None and current_origin_crs_m is not None:
        xyz = xyz + (np.asarray(previous_origin_crs_m, float) - np.asarray(current_origin_crs_m))
    return PreviousLabels(xyz=xyz, labels=labels, elements=elements)


def _no_elements(n: int) -> Segmentation:
    return Segmentation(
        labels=np.full(n, -1, np.int32),
        class_code=np.full(n, 1, np.uint8),
        elements=[],
        table=[],
        method="none",
        carry_over_share=0.0,
    )


# The element table with no rows: every column of the contract (segment.element_table
# writes them in the contract's order), each in the dtype a table with rows has.
_EMPTY_TABLE = pd.DataFrame(
    {
        "element_index": pd.Series(dtype="int64"),
        **{c: pd.Series(dtype=str) for c in ("element_id", "name", "type")},
        "aashto_element": pd.Series(dtype="Int64"),
        "unit": pd.Series(dtype=str),
        **{c: pd.Series(dtype=float) for c in ("quantity", "quantity_metric")},
        "metric_unit": pd.Series(dtype=str),
        "point_count": pd.Series(dtype="int64"),
        **{f"bbox_{end}_{ax}_m": pd.Series(dtype=float) for ax in "xyz" for end in ("min", "max")},
    }
)


def no_bridge_reason(elements_dir: ElementsLayout | str | Path | None) -> str | None:
    """Why the element stage found no bridge, or None (a bridge, or no such stage)."""
    if elements_dir is None:
        return None
    path = ElementsLayout.of(elements_dir).summary
    if not path.is_file():
        return None
    summary = json.loads(path.read_text(encoding="utf-8"))
    if summary.get("bridge_found", True):
        return None
    return str(summary.get("no_bridge_reason") or "no bridge found in the point cloud")


def recipe_change(labelled_dir: ElementsLayout | str | Path, recipe_path: str | Path) -> str | None:
    """Why a labelled inspection no longer matches the bridge's recipe file, or None.

    ``labelled_dir`` is the output of :func:`run_elements` (its summary records
    the recipe used and its hash); ``recipe_path`` the bridge's ``elements.yaml`` as it
    is now. A recipe written, removed, or edited so that it parses to other steps or
    names (not a comment or whitespace) changes the labels; a run whose recipe came from
    the launchpad (``recipe_override``) does not depend on the file. None also when the
    folder has no summary (never labelled: nothing to compare).
    """
    try:
        summary = json.loads(ElementsLayout.of(labelled_dir).summary.read_text("utf-8"))
    except (OSError, ValueError):
        return None
    if summary.get("recipe_source") == "override":
        return None
    used = summary.get("recipe_hash") if summary.get("recipe_source") else None
    path = Path(recipe_path)
    now = None
    if path.exists():
        try:
            now = load_recipe(path).hash
        except RecipeError as exc:
            return f"{path.name} was edited and no longer parses ({exc})"
    if now == used:
        return None
    if used is None:
        return f"{path.name} was written since (the labels were automatic)"
    if now is None:
        return f"{path.name} was removed since (the labels used recipe {used[:8]})"
    return f"{path.name} was edited since (recipe {used[:8]} -> {now[:8]})"
