"""Stage entry point: read the georeferenced cloud, segment, write the labelled outputs.

When the automatic path finds no bridge in the cloud (no deck top above the terrain, or
nothing under it: a flight over terrain, a beach, a car park) and no recipe is given,
the stage still writes its outputs, with every point off the bridge and no element, and
its summary says ``"bridge_found": false`` and why (:func:`no_bridge_reason`). The later
stages read that: no defect enters the record and no condition state is given.

Outputs in ``out_dir`` (an empty folder the store swaps in): ``labelled_local.ply``,
``labelled.las`` (LAS 1.4, ASPRS classes, extra dimension ``element_id``, CRS as WKT),
``elements.parquet`` / ``elements.csv`` (element table), ``elements.json`` (summary),
``preview_top.png`` and ``preview_side.png`` (points coloured by element).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge_pipeline.core.atomic import atomic_file, write_text_atomic
from bridge_pipeline.core.imagefile import write_image_atomic
from bridge_pipeline.elements.auto import AutoSegmentError
from bridge_pipeline.elements.recipe import (
    ElementLabel,
    Recipe,
    RecipeError,
    load_recipe,
    parse_recipe,
)
from bridge_pipeline.elements.segment import (
    ElementsConfig,
    PreviousLabels,
    Segmentation,
    segment,
)

__all__ = [
    "ELEMENTS_SUMMARY_FILE",
    "EMPTY_ELEMENTS",
    "ElementsResult",
    "InspectionCloud",
    "no_bridge_reason",
    "previous_in_frame",
    "read_inspection_cloud",
    "read_labelled",
    "recipe_change",
    "run_elements",
]

LABELLED_PLY = "labelled_local.ply"
LABELLED_LAS = "labelled.las"
TABLE_PARQUET = "elements.parquet"
TABLE_CSV = "elements.csv"
ELEMENTS_SUMMARY_FILE = "elements.json"
PREVIEW_TOP = "preview_top.png"
PREVIEW_SIDE = "preview_side.png"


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


def _labelled_records(path: Path) -> np.ndarray:
    path = Path(path)
    if path.is_dir():
        path = path / LABELLED_PLY
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    n = int(next(ln.split()[-1] for ln in data[:end].decode().splitlines() if "vertex" in ln))
    return np.frombuffer(data, _PLY_DTYPE, count=n, offset=end)


def read_labelled(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``xyz`` (n, 3) and ``element index`` (n,) of a ``labelled_local.ply`` (or its folder)."""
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


def read_inspection_cloud(elements_dir: Path | None, cloud_dir: Path) -> InspectionCloud:
    """The labelled cloud of ``element_labels`` when there is one, else
    ``georeferenced_cloud``'s ``cloud_local.ply``.

    Raises
    ------
    FileNotFoundError
        When neither exists.
    """
    if elements_dir is not None and (Path(elements_dir) / LABELLED_PLY).is_file():
        rec = _labelled_records(Path(elements_dir))
        return InspectionCloud(
            xyz=np.stack([rec["x"], rec["y"], rec["z"]], axis=1),
            element_index=rec["element_id"].astype(np.int64),
            rgb=np.stack([rec["red"], rec["green"], rec["blue"]], axis=1),
            elements=pd.read_parquet(Path(elements_dir) / TABLE_PARQUET),
            source="element_labels",
        )
    path = Path(cloud_dir) / "cloud_local.ply"
    if not path.is_file():
        raise FileNotFoundError(f"no cloud at {path}: run georeferenced_cloud first")
    from bridge_pipeline.dense import read_ply

    xyz, _, rgb = read_ply(path)
    return InspectionCloud(
        xyz, np.full(len(xyz), -1, np.int64), rgb, EMPTY_ELEMENTS, "georeferenced_cloud"
    )


def _write_las(path, xyz_crs, rgb, labels, cls, crs_wkt, offset_m) -> None:
    import laspy
    import pyproj

    header = laspy.LasHeader(point_format=7, version="1.4")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.asarray(offset_m, float)
    if crs_wkt:
        header.add_crs(pyproj.CRS.from_wkt(crs_wkt))
    header.add_extra_dims([laspy.ExtraBytesParams(name="element_id", type=np.int32)])
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz_crs[:, 0], xyz_crs[:, 1], xyz_crs[:, 2]
    rgb16 = rgb.astype(np.uint16) * 257
    las.red, las.green, las.blue = rgb16[:, 0], rgb16[:, 1], rgb16[:, 2]
    las.classification = cls
    las.element_id = labels
    with atomic_file(path) as tmp, open(tmp, "wb") as fh:
        las.write(fh)


def _georeference(sparse_dir: Path | None):
    if sparse_dir is None:
        return None
    from bridge_pipeline.reconstruction.model import read_georeference

    try:
        return read_georeference(Path(sparse_dir))
    except FileNotFoundError:
        return None


def previous_in_frame(
    previous_dir: Path,
    previous_origin_crs_m: np.ndarray | None,
    current_origin_crs_m: np.ndarray | None,
) -> PreviousLabels:
    """Load a previous inspection's labelled cloud and move it into the current local frame.

    Both clouds are local frames of the same projected CRS, ``xyz_crs = xyz_local +
    origin``; the previous points become ``xyz + previous_origin - current_origin``.
    """
    previous_dir = Path(previous_dir)
    xyz, labels = read_labelled(previous_dir / LABELLED_PLY)
    summary = json.loads((previous_dir / ELEMENTS_SUMMARY_FILE).read_text(encoding="utf-8"))
    elements = [
        ElementLabel(e["element_id"], e["name"], e["type"], e["aashto_element"])
        for e in summary["elements"]
    ]
    if previous_origin_crs_m is not None and current_origin_crs_m is not None:
        xyz = xyz + (np.asarray(previous_origin_crs_m, float) - np.asarray(current_origin_crs_m))
    return PreviousLabels(xyz=xyz, labels=labels, elements=elements)


def run_elements(
    cloud_dir: Path,
    sparse_dir: Path | None,
    out_dir: Path,
    *,
    recipe_path: Path | None = None,
    recipe_override: dict[str, Any] | str | None = None,
    previous_dir: Path | None = None,
    previous_sparse_dir: Path | None = None,
    config: ElementsConfig | None = None,
) -> ElementsResult:
    """Segment the georeferenced cloud of one inspection into elements and write outputs.

    Parameters
    ----------
    cloud_dir : Path
        The ``georeferenced_cloud`` folder (``cloud_local.ply``).
    sparse_dir : Path or None
        The sparse stage folder (``georeference.json``); without it the LAS is written in
        the local frame without a CRS.
    out_dir : Path
        Empty folder to write into.
    recipe_path : Path, optional
        ``elements.yaml`` kept per bridge; used when it exists.
    recipe_override : dict or str, optional
        A whole recipe (e.g. from launchpad config); wins over ``recipe_path``.
    previous_dir, previous_sparse_dir : Path, optional
        The previous inspection's element folder and sparse folder, for carry-over.
    config : ElementsConfig, optional
    """
    from bridge_pipeline.dense import read_ply

    config = config or ElementsConfig()
    cloud_dir, out_dir = Path(cloud_dir), Path(out_dir)
    xyz, normals, rgb = read_ply(cloud_dir / "cloud_local.ply")
    recipe: Recipe | None = None
    recipe_source = None
    if recipe_override:
        recipe = parse_recipe(recipe_override, source="recipe_override")
        recipe_source = "override"
    elif recipe_path is not None and Path(recipe_path).exists():
        recipe = load_recipe(recipe_path)
        recipe_source = str(recipe_path)
    geo = _georeference(sparse_dir)
    origin = np.asarray(geo.origin_crs_m, float) if geo and geo.origin_crs_m else None
    previous = None
    if previous_dir is not None:
        pgeo = _georeference(previous_sparse_dir)
        porigin = np.asarray(pgeo.origin_crs_m, float) if pgeo and pgeo.origin_crs_m else None
        previous = previous_in_frame(Path(previous_dir), porigin, origin)
    no_bridge = None
    try:
        seg = segment(xyz, normals, recipe=recipe, previous=previous, config=config)
    except AutoSegmentError as exc:
        no_bridge = f"no bridge found in the point cloud: {exc}"
        seg = _no_elements(len(xyz))

    out_dir.mkdir(parents=True, exist_ok=True)
    k = len(seg.elements)
    colours = _colours(seg.labels, k)
    _write_ply(out_dir / LABELLED_PLY, xyz, normals, rgb, seg.labels, seg.class_code)
    files = {"ply_local": LABELLED_PLY}
    georef = bool(geo and geo.georeferenced and geo.crs_wkt and origin is not None)
    xyz_crs = geo.to_crs(xyz) if georef else xyz
    offset = np.round(origin) if georef else np.round(xyz.min(axis=0))
    _write_las(
        out_dir / LABELLED_LAS,
        xyz_crs,
        rgb,
        seg.labels,
        seg.class_code,
        geo.crs_wkt if georef else None,
        offset,
    )
    files["las"] = LABELLED_LAS
    df = pd.DataFrame(seg.table) if seg.table else _EMPTY_TABLE
    with atomic_file(out_dir / TABLE_PARQUET) as tmp:
        df.to_parquet(tmp, index=False)
    with atomic_file(out_dir / TABLE_CSV) as tmp:
        df.to_csv(tmp, index=False)
    files.update(table_parquet=TABLE_PARQUET, table_csv=TABLE_CSV)
    _preview(xyz[:, :2], colours, out_dir / PREVIEW_TOP)
    side_axis = np.array([1.0, 0.0])
    if seg.method == "auto" or k:
        from bridge_pipeline.elements.auto import estimate_frame

        with contextlib.suppress(ValueError):
            side_axis = estimate_frame(xyz, normals).axis
    _preview(np.stack([xyz[:, :2] @ side_axis, xyz[:, 2]], axis=1), colours, out_dir / PREVIEW_SIDE)
    files.update(preview_top=PREVIEW_TOP, preview_side=PREVIEW_SIDE)
    counts = np.bincount(seg.labels[seg.labels >= 0], minlength=k) if k else np.zeros(0, int)
    summary = {
        "method": seg.method,
        "bridge_found": no_bridge is None,
        "no_bridge_reason": no_bridge,
        "recipe_hash": recipe.hash if recipe else None,
        "recipe_source": recipe_source,
        "carry_over_share": round(seg.carry_over_share, 6),
        "previous_dir": str(previous_dir) if previous_dir else None,
        "point_count": len(xyz),
        "bridge_point_count": int((seg.labels >= 0).sum()),
        "element_count": k,
        "georeferenced": georef,
        "config": dataclasses.asdict(config),
        "elements": [
            {**dataclasses.asdict(e), "point_count": int(c)}
            for e, c in zip(seg.elements, counts, strict=True)
        ],
        "files": files,
    }
    write_text_atomic(out_dir / ELEMENTS_SUMMARY_FILE, json.dumps(summary, indent=1))
    return ElementsResult(out_dir=out_dir, summary=summary, table=seg.table)


def _no_elements(n: int) -> Segmentation:
    return Segmentation(
        labels=np.full(n, -1, np.int32),
        class_code=np.full(n, 1, np.uint8),
        elements=[],
        table=[],
        method="none",
        carry_over_share=0.0,
    )


# The element table's columns (segment.element_table), for a table with no rows.
_EMPTY_TABLE = pd.DataFrame(
    {
        "element_index": pd.Series(dtype="int64"),
        **{c: pd.Series(dtype=str) for c in ("element_id", "name", "type")},
        "aashto_element": pd.Series(dtype="Int64"),
        "unit": pd.Series(dtype=str),
        **{c: pd.Series(dtype=float) for c in ("quantity", "quantity_metric")},
        "metric_unit": pd.Series(dtype=str),
        "point_count": pd.Series(dtype="int64"),
    }
)


def no_bridge_reason(elements_dir: str | Path | None) -> str | None:
    """Why the element stage found no bridge, or None (a bridge, or no such stage)."""
    if elements_dir is None:
        return None
    path = Path(elements_dir) / ELEMENTS_SUMMARY_FILE
    if not path.is_file():
        return None
    summary = json.loads(path.read_text(encoding="utf-8"))
    if summary.get("bridge_found", True):
        return None
    return str(summary.get("no_bridge_reason") or "no bridge found in the point cloud")


def recipe_change(labelled_dir: str | Path, recipe_path: str | Path) -> str | None:
    """Why a labelled inspection no longer matches the bridge's recipe file, or None.

    ``labelled_dir`` is the output of :func:`run_elements` (its ``elements.json`` records
    the recipe used and its hash); ``recipe_path`` the bridge's ``elements.yaml`` as it
    is now. A recipe written, removed, or edited so that it parses to other steps or
    names (not a comment or whitespace) changes the labels; a run whose recipe came from
    the launchpad (``recipe_override``) does not depend on the file. None also when the
    folder has no summary (never labelled: nothing to compare).
    """
    try:
        summary = json.loads((Path(labelled_dir) / ELEMENTS_SUMMARY_FILE).read_text("utf-8"))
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
