"""write_viewer: embedded data, escaping, offline, subsampling, previous cubes, errors."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

from bridge_pipeline.report import viewer_data, write_viewer
from bridge_pipeline.report._html import script_json
from bridge_pipeline.report.viewer import _current_origin
from bridge_pipeline_tests.report.conftest import embedded
from bridge_pipeline_tests.report.make import GIRDER_NAME, HOSTILE, HOSTILE_COMMENT

NET = re.compile(r"https?://", re.I)  # also none from user data: it is escaped


def viewer(tmp_path, s, **kw):
    kw.setdefault("previous_cubes", s.previous.cubes)
    kw.setdefault("title", f"B1 2024-05-01 {HOSTILE}")
    return write_viewer(
        tmp_path / "viewer.html",
        points_xyz_local=s.xyz,
        point_element_index=s.labels,
        elements=s.elements,
        cubes=s.cubes,
        **kw,
    )


def test_viewer_is_one_offline_file(tmp_path, inspection):
    path = viewer(tmp_path, inspection)
    page = path.read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>")
    assert not NET.search(page), NET.search(page)
    # no external resources of any kind, and a policy that forbids them
    assert not re.search(r"<(script|link|img|iframe)[^>]*\s(src|href)=", page)
    assert "default-src 'none'" in page
    assert "innerHTML" not in page and "eval(" not in page
    assert [p.name for p in tmp_path.iterdir()] == ["viewer.html"]  # atomic, nothing left


def test_hostile_text_is_escaped(tmp_path, inspection):
    page = viewer(tmp_path, inspection).read_text(encoding="utf-8")
    # exactly the page's own two script blocks; the data cannot close one
    assert page.count("<script") == 2 and page.count("</script>") == 2
    assert HOSTILE not in page and "<!--" not in page
    assert "<title>B1 2024-05-01 &lt;script&gt;alert(1)&lt;/script&gt;</title>" in page
    data = embedded(tmp_path / "viewer.html")
    labels = [e["label"] for e in data["filters"]["elements"]]
    assert GIRDER_NAME in labels  # round-trips exactly
    comments = [c["props"]["general_comments"] for c in data["cubes"]]
    assert HOSTILE_COMMENT in comments


def test_cubes_and_points_embedded(tmp_path, inspection):
    s = inspection
    data = embedded(viewer(tmp_path, s))
    assert len(data["cubes"]) == 4 and len(data["previous"]["cubes"]) == 3
    assert [c["props"]["defect_uid"] for c in data["cubes"]] == s.cubes["defect_uid"].tolist()
    # every column of the damage cube table is shown, in order
    assert list(data["cubes"][0]["props"]) == list(s.cubes.columns)
    pts = data["points"]
    assert pts["count"] == len(s.xyz) and pts["id_bytes"] == 1
    pos = np.frombuffer(base64.b64decode(pts["positions"]), "<f4").reshape(-1, 3)
    ids = np.frombuffer(base64.b64decode(pts["ids"]), np.uint8)
    centre = np.asarray(data["centre_local_m"])
    np.testing.assert_allclose(pos + centre, s.xyz, atol=1e-4)
    np.testing.assert_array_equal(ids, np.where(s.labels < 0, 255, s.labels))
    assert pts["n_not_bridge"] == 30
    # cube geometry: centre relative to the cloud centre, axes and sizes of the table
    c0, row = data["cubes"][0], s.cubes.iloc[0]
    np.testing.assert_allclose(
        np.asarray(c0["g"]["c"]) + centre,
        row[["x_local_m", "y_local_m", "z_local_m"]].to_numpy(float),
        atol=1e-3,
    )
    np.testing.assert_allclose(c0["g"]["u"], row[["u_x", "u_y", "u_z"]].to_numpy(float), atol=1e-5)
    np.testing.assert_allclose(
        c0["g"]["d"], row[["dim_length_m", "dim_width_m", "dim_depth_m"]].to_numpy(float), atol=1e-4
    )
    assert {c["f"]["type"] for c in data["cubes"]} == {"crack", "spall", "other"}
    assert [f["key"] for f in data["filters"]["states"]] == ["2", "3"]
    by_key = {e["key"]: e for e in data["filters"]["elements"]}
    assert by_key["D1"]["n_cubes"] == 2 and by_key["G1"]["n_points"] == 100


def test_previous_cubes_placed_by_crs(tmp_path, inspection):
    """The two inspections have different local origins: the previous cubes move."""
    s = inspection
    data = embedded(viewer(tmp_path, s))
    cur = {c["props"]["defect_uid"]: np.asarray(c["g"]["c"]) for c in data["cubes"]}
    prev = {c["props"]["defect_uid"]: np.asarray(c["g"]["c"]) for c in data["previous"]["cubes"]}
    np.testing.assert_allclose(prev["B1-D0002"], cur["B1-D0002"], atol=1e-3)  # unchanged
    # the grown crack starts at the same place and is longer: centres within its growth
    assert np.linalg.norm(prev["B1-D0001"] - cur["B1-D0001"]) < 0.1
    assert "CRS" in data["previous"]["note"]
    # without CRS on the current side: own local coordinates, said in the note
    no_crs = s.cubes.drop(columns=["easting_m"])
    data = viewer_data(
        points_xyz_local=s.xyz,
        point_element_index=s.labels,
        elements=s.elements,
        cubes=no_crs,
        previous_cubes=s.previous.cubes,
    )
    assert "own local coordinates" in data["previous"]["note"]


def test_subsample_is_seeded(tmp_path, inspection):
    s = inspection
    kw = dict(
        points_xyz_local=s.xyz,
        point_element_index=s.labels,
        elements=s.elements,
        cubes=s.cubes,
        max_points=100,
    )
    a, b = viewer_data(**kw), viewer_data(**kw)
    assert a["points"]["count"] == 100 and a["points"]["count_total"] == len(s.xyz)
    assert a["points"]["positions"] == b["points"]["positions"]
    assert viewer_data(**kw, seed=1)["points"]["positions"] != a["points"]["positions"]
    assert "100 of 340 points" in a["info"]


def test_rgb_and_empty_inputs(tmp_path, inspection):
    s = inspection
    data = embedded(viewer(tmp_path, s, points_rgb=s.rgb, previous_cubes=None))
    assert data["previous"] is None
    rgb = np.frombuffer(base64.b64decode(data["points"]["rgb"]), np.uint8).reshape(-1, 3)
    np.testing.assert_array_equal(rgb, s.rgb)
    empty = write_viewer(
        tmp_path / "empty.html",
        points_xyz_local=np.zeros((0, 3)),
        point_element_index=np.zeros(0, np.int32),
        elements=s.elements,
        cubes=s.cubes.iloc[:0],
        title="empty",
    )
    d = embedded(empty)
    assert d["points"]["count"] == 0 and d["cubes"] == []


def test_cube_without_position_is_listed_not_drawn(inspection):
    cubes = inspection.cubes.copy()
    cubes.loc[1, "x_local_m"] = np.nan
    data = viewer_data(
        points_xyz_local=inspection.xyz,
        point_element_index=inspection.labels,
        elements=inspection.elements,
        cubes=cubes,
    )
    assert [c["placed"] for c in data["cubes"]] == [True, False, True, True]
    assert "1 without a position" in data["info"]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(points_xyz_local=np.zeros((5, 2))), "shape"),
        (dict(point_element_index=np.zeros(3, int)), "point_element_index"),
        (dict(point_element_index=np.full(340, 7)), r"\[7\] which are not in"),
        (dict(point_element_index=np.zeros(340)), "integers"),
        (dict(max_points=-1), "max_points"),
        (dict(points_rgb=np.zeros((2, 3))), "points_rgb"),
    ],
)
def test_bad_inputs_raise(inspection, change, message):
    s = inspection
    kw = dict(
        points_xyz_local=s.xyz, point_element_index=s.labels, elements=s.elements, cubes=s.cubes
    )
    kw.update(change)
    with pytest.raises(ValueError, match=message):
        viewer_data(**kw)


def test_missing_cube_column_and_nan_points(inspection):
    s = inspection
    kw = dict(points_xyz_local=s.xyz, point_element_index=s.labels, elements=s.elements)
    with pytest.raises(ValueError, match="dim_length_m"):
        viewer_data(**kw, cubes=s.cubes.drop(columns=["dim_length_m"]))
    xyz = s.xyz.copy()
    xyz[3, 0] = np.nan
    with pytest.raises(ValueError, match="1 rows with NaN"):
        viewer_data(**{**kw, "points_xyz_local": xyz}, cubes=s.cubes)


def test_script_json_is_safe():
    obj = {"a": "</script><!--x-->", "b": "http://h/x", "c": "\u2028", "d": [1.5, None]}
    s = script_json(obj)
    assert "<" not in s and ">" not in s and "://" not in s and "\u2028" not in s
    assert json.loads(s) == obj


def test_an_inspection_with_no_cubes_still_shows_the_previous_ones(inspection):
    """Nothing confirmed (or no bridge found) this time: the current cubes name no CRS,
    the georeference's origin does, and the previous record is in the bridge's CRS."""
    s = inspection
    origin, _ = _current_origin(s.cubes)
    data = viewer_data(
        points_xyz_local=s.xyz,
        point_element_index=s.labels,
        elements=s.elements,
        cubes=s.cubes.iloc[:0],
        previous_cubes=s.previous.cubes,
        origin_crs_m=tuple(origin),
    )
    assert data["cubes"] == [] and len(data["previous"]["cubes"]) == len(s.previous.cubes)
    assert "placed by their CRS coordinates" in data["previous"]["note"]
