"""write_cubes / read_damage_cubes: files, CSV columns, round trip."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bridge_pipeline.core.atomic import TMP_MARK
from bridge_pipeline.cubes import (
    DAMAGE_CUBE_COLUMNS,
    DAMAGE_CUBE_SCHEMA,
    ELEMENT_CONDITION_COLUMNS,
    build_damage_cubes,
    read_damage_cubes,
    read_element_conditions,
    write_cubes,
)
from bridge_pipeline_tests.cubes.make import (
    ORIGIN_A,
    ORIGIN_B,
    at,
    crack_line,
    defect,
    defects_frame,
    elements_frame,
    georef,
    outline,
)

UP = (0.0, 0.0, -1.0)


def _result(date="2024-05-01", origin=ORIGIN_A, previous=None, rows=None):
    rows = rows or [
        defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.6), origin=origin),
        defect(
            "M0002",
            outline(at(6, 4, 5), 0.1, normal=UP),
            type="spall",
            normal=UP,
            element=("D1", "Deck", "deck", 12),
            origin=origin,
            images=("DJI_0007", "DJI_0008"),
        ),
    ]
    return build_damage_cubes(
        defects_frame(rows),
        bridge_id="B1",
        inspection_date=date,
        georeference=georef(origin),
        elements=elements_frame(origin),
        previous=previous,
    )


def test_write_files_and_csv_columns(tmp_path):
    res = _result()
    files = write_cubes(res, tmp_path / "damage_cubes")
    names = sorted(p.name for p in (tmp_path / "damage_cubes").iterdir())
    assert names == sorted(
        [
            "damage_cubes.parquet",
            "damage_cubes.csv",
            "element_conditions.parquet",
            "element_conditions.csv",
            "cubes.json",
        ]
    )
    assert not any(TMP_MARK in n for n in names)
    csv = pd.read_csv(files["cubes_csv"])
    assert tuple(csv.columns) == DAMAGE_CUBE_COLUMNS
    assert json.loads(csv["images"][1]) == ["DJI_0007", "DJI_0008"]
    poly = json.loads(csv["polyline_crs_m"][0])
    assert np.asarray(poly)[0] == pytest.approx(at(2, 0, 4.5))
    cond = pd.read_csv(files["conditions_csv"])
    assert tuple(cond.columns) == ELEMENT_CONDITION_COLUMNS
    summary = json.loads(files["summary"].read_text())
    assert summary["defect_count"] == 2 and summary["files"]["cubes_csv"] == "damage_cubes.csv"
    schema = pq.read_schema(files["cubes_parquet"])
    poly_t = schema.field("polyline_crs_m").type
    assert pa.types.is_list(poly_t) and pa.types.is_list(poly_t.value_type)
    assert poly_t.value_type.value_type == pa.float64()
    assert str(schema.field("aashto_element").type) == "int64"


def test_round_trip_and_next_inspection(tmp_path):
    res = _result("2023-05-01")
    write_cubes(res, tmp_path)
    back = read_damage_cubes(tmp_path)
    assert back.uid_high_water == 2 and back.inspection_date == "2023-05-01"
    pd.testing.assert_frame_equal(back.damage_cubes, res.cubes)
    assert isinstance(back.damage_cubes["images"][1], list)
    pd.testing.assert_frame_equal(read_element_conditions(tmp_path), res.conditions)
    # the next inspection (another origin) matches against what was read back
    nxt = _result(
        "2024-05-01",
        ORIGIN_B,
        previous=back,
        rows=[defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.9), origin=ORIGIN_B)],
    )
    r = nxt.cubes.iloc[0]
    assert (r["defect_uid"], r["status"]) == ("B1-D0001", "grown")
    assert r["length_change_m"] == pytest.approx(0.3)
    assert nxt.summary["not_found_again"][0]["defect_uid"] == "B1-D0002"


def test_empty_tables_keep_types(tmp_path):
    empty = defects_frame([defect("M0001", crack_line(at(0, 0, 0), (1, 0, 0), 0.1))]).iloc[:0]
    res = build_damage_cubes(
        empty, bridge_id="B1", inspection_date="2024-05-01", elements=elements_frame()
    )
    files = write_cubes(res, tmp_path)
    schema = pq.read_schema(files["cubes_parquet"])
    assert [f.name for f in schema] == list(DAMAGE_CUBE_COLUMNS)
    img_t = schema.field("images").type
    assert pa.types.is_list(img_t) and img_t.value_type == pa.string()
    back = read_damage_cubes(tmp_path)
    assert len(back.damage_cubes) == 0
    assert dict(back.damage_cubes.dtypes.astype(str)) == dict(res.cubes.dtypes.astype(str))
    assert len(pd.read_csv(files["conditions_csv"])) == 4
    assert len(DAMAGE_CUBE_SCHEMA) == len(DAMAGE_CUBE_COLUMNS)


def test_read_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="damage-cube stage"):
        read_damage_cubes(tmp_path)


def test_defects3d_read_back_from_parquet(tmp_path):
    # parquet gives numpy arrays for list cells and pandas' str dtype for text
    rows = [
        defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.6), images=("A", "B")),
        defect("M0002", crack_line(at(8, 0, 4.5), (1, 0, 0), 0.3), element=None),
    ]
    defects_frame(rows).to_parquet(tmp_path / "defects3d.parquet", index=False)
    df = pd.read_parquet(tmp_path / "defects3d.parquet")
    assert isinstance(df["polyline_local_m"][0], np.ndarray)
    res = build_damage_cubes(
        df,
        bridge_id="B1",
        inspection_date="2024-05-01",
        georeference=georef(),
        elements=elements_frame(),
    )
    direct = build_damage_cubes(
        defects_frame(rows),
        bridge_id="B1",
        inspection_date="2024-05-01",
        georeference=georef(),
        elements=elements_frame(),
    )
    pd.testing.assert_frame_equal(res.cubes, direct.cubes)
    assert res.cubes["images"][0] == ["A", "B"]


def test_tables_follow_their_contracts_through_layouts(tmp_path):
    from bridge_pipeline.core.contracts import DAMAGE_CUBES, ELEMENT_CONDITIONS
    from bridge_pipeline.core.layout import CubesLayout

    lay = CubesLayout(tmp_path / "damage_cubes")
    files = write_cubes(_result(), lay)
    assert files["cubes_parquet"] == lay.table and files["summary"] == lay.summary
    # the writer's columns are the contracts', in order, in Parquet and CSV alike
    assert DAMAGE_CUBES.columns == DAMAGE_CUBE_COLUMNS
    assert ELEMENT_CONDITIONS.columns == ELEMENT_CONDITION_COLUMNS
    assert tuple(pq.read_schema(lay.table).names) == DAMAGE_CUBES.columns
    assert tuple(pq.read_schema(lay.conditions).names) == ELEMENT_CONDITIONS.columns
    assert tuple(pd.read_csv(lay.csv).columns) == DAMAGE_CUBES.columns
    assert tuple(pd.read_csv(lay.conditions_csv).columns) == ELEMENT_CONDITIONS.columns
    assert read_damage_cubes(lay).uid_high_water == 2
    assert len(read_element_conditions(lay)) == len(read_element_conditions(lay.dir))
    # a table that does not follow its contract fails where it is read, naming the column
    pd.read_parquet(lay.table).drop(columns=["condition_state"]).to_parquet(lay.table)
    with pytest.raises(ValueError, match="condition_state"):
        read_damage_cubes(lay)


def test_photo_files_by_name_maps_the_defect_stage_names_to_catalogue_paths(tmp_path):
    from bridge_pipeline.core.layout import ImagesLayout, PhotoId
    from bridge_pipeline.cubes import photo_files_by_name

    images = ImagesLayout(tmp_path / "flight_images")
    assert photo_files_by_name(images) == {}  # no catalogue: no photo known
    images.dir.mkdir()
    # two photos of the same file name in two folders, and one at the top
    files = ["a/DJI_0001.JPG", "b/DJI_0001.JPG", "DJI_0002.jpeg"]
    pd.DataFrame({"file": files, "sha256": ["0"] * 3}).to_parquet(images.catalogue)
    got = photo_files_by_name(images.dir)
    assert got == {"a__DJI_0001": "a/DJI_0001.JPG", "b__DJI_0001": "b/DJI_0001.JPG",
                   "DJI_0002": "DJI_0002.jpeg"}  # fmt: skip
    assert all(PhotoId(f).name in got for f in files)
    # build_damage_cubes links each defect's best image to its photo with it
    rows = [
        defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.6), images=("b__DJI_0001",)),
        defect("M0002", crack_line(at(8, 0, 4.5), (1, 0, 0), 0.3), images=("DJI_0009",)),
    ]
    res = build_damage_cubes(
        defects_frame(rows),
        bridge_id="B1",
        inspection_date="2024-05-01",
        georeference=georef(),
        elements=elements_frame(),
        image_suffix=got,
    )
    assert list(res.cubes["original_image"]) == [
        "flight_images/images/b/DJI_0001.JPG",
        "flight_images/images/DJI_0009.JPG",  # not in the catalogue: the default suffix
    ]
    assert res.cubes["detected_image"][0] == "defect_masks/overlays/b__DJI_0001.jpg"
