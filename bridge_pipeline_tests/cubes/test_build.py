"""build_damage_cubes on small tables: columns, states, quantities, condition record."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyproj
import pytest

from bridge_pipeline.cubes import (
    CUBES_PRESETS,
    DAMAGE_CUBE_COLUMNS,
    DAMAGE_CUBE_SCHEMA,
    ELEMENT_CONDITION_COLUMNS,
    FT_PER_M,
    SQFT_PER_M2,
    CubesConfig,
    build_damage_cubes,
)
from bridge_pipeline_tests.cubes.make import (
    EPSG,
    ORIGIN_A,
    at,
    crack_line,
    defect,
    defects_frame,
    elements_frame,
    georef,
    outline,
)

DECK = ("D1", "Deck", "deck", 12)
COLUMN = ("C1", "Pier 1 column 1", "column", 205)
UP, SIDE = (0.0, 0.0, -1.0), (0.0, -1.0, 0.0)


def build(rows, **kw):
    kw.setdefault("georeference", georef())
    kw.setdefault("elements", elements_frame())
    return build_damage_cubes(
        defects_frame(rows), bridge_id="B1", inspection_date="2024-05-01", **kw
    )


def sample_rows():
    return [
        defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.6), width_mm=0.29),
        defect("M0002", crack_line(at(5, 0, 4.2), (0, 0, 1), 0.2), width_mm=0.31),
        defect(
            "M0003", crack_line(at(2, 3, 5), (0, 1, 0), 1.0), width_mm=1.24, element=DECK, normal=UP
        ),
        defect(
            "M0004", outline(at(6, 4, 5), 0.2, normal=UP), type="spall", element=DECK, normal=UP
        ),
        defect("M0005", crack_line(at(10.2, 5, 1), (0, 0, 1), 0.5), width_mm=1.26, element=COLUMN),
        defect("M0006", outline(at(10.2, 5, 2), 0.05), type="other", element=COLUMN),
    ]


def test_columns_dtypes_and_measures():
    res = build(sample_rows())
    c = res.cubes
    assert tuple(c.columns) == DAMAGE_CUBE_COLUMNS
    kinds = dict(DAMAGE_CUBE_SCHEMA)
    for col in c.columns:
        want = {
            "f8": "float64",
            "i8": "int64",
            "Int64": "Int64",
            "bool": "bool",
            "str": "str",
            "list_str": "object",
            "list_list_f8": "object",
        }[kinds[col]]
        assert str(c[col].dtype) == want, col
    assert c["condition_state"].tolist() == [1, 2, 2, 3, 3, 2]
    assert c["aashto_defect"].tolist() == [1130, 1130, 1130, 1080, 1130, 1120]
    assert c["status"].eq("baseline").all()
    assert c["defect_uid"].tolist() == [f"B1-D{i:04d}" for i in range(1, 7)]
    assert c["previous_inspection_date"].isna().all()
    assert c["width_in"].iloc[0] == pytest.approx(0.29 / 25.4)
    assert np.isnan(c["width_in"].iloc[3])
    assert c["area_in2"].iloc[3] == pytest.approx(c["area_m2"].iloc[3] / 0.0254**2)
    assert c["cracking"].tolist() == [True, True, True, False, True, False]
    assert c["spalling"].tolist() == [False, False, False, True, False, False]
    assert not c["delamination"].any()
    assert c["aashto_element_name"].iloc[2] == "Reinforced Concrete Deck"
    assert "0.29 mm" in c["condition_basis"].iloc[0]
    assert c["general_comments"].iloc[0].startswith("Crack 0.60 m long, up to 0.29 mm wide (CS1)")
    # cube axes: orthonormal, w the normal; dims floored for a hairline crack
    for _, r in c.iterrows():
        R = np.array([[r[f"{a}_{x}"] for x in "xyz"] for a in "uvw"])
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.allclose(np.cross(R[2], R[0]), R[1])
    assert (c["dim_width_m"] >= 0.05).all() and (c["dim_depth_m"] == 0.02).all()
    assert c["dim_length_m"].iloc[0] == pytest.approx(0.6)


def test_coordinates_crs_and_wgs84():
    c = build(sample_rows()).cubes
    r = c.iloc[0]
    # centre of a straight crack is its midpoint
    assert (r["easting_m"], r["northing_m"], r["height_m"]) == pytest.approx(tuple(at(2.3, 0, 4.5)))
    assert r["x_local_m"] == pytest.approx(2.3) and r["epsg"] == EPSG
    lon, lat = pyproj.Transformer.from_crs(EPSG, 4326, always_xy=True).transform(
        r["easting_m"], r["northing_m"]
    )
    assert (r["lon_deg"], r["lat_deg"]) == pytest.approx((lon, lat), abs=1e-9)
    assert np.asarray(r["polyline_crs_m"])[0] == pytest.approx(at(2, 0, 4.5))


def test_crs_from_defects3d_without_georeference():
    a = build(sample_rows()).cubes
    b_res = build(sample_rows(), georeference=None)
    assert b_res.summary["crs"]["source"] == "defects3d"
    assert b_res.cubes["easting_m"].to_numpy() == pytest.approx(a["easting_m"].to_numpy())


def test_no_crs_at_all():
    df = defects_frame(sample_rows()).drop(columns=["easting_m", "northing_m", "height_m", "epsg"])
    res = build_damage_cubes(df, bridge_id="B1", inspection_date="2024-05-01")
    c = res.cubes
    assert (c["epsg"] == 0).all() and c["easting_m"].isna().all() and c["lat_deg"].isna().all()
    assert c["x_local_m"].notna().all()
    assert all(p == [] for p in c["polyline_crs_m"])
    assert res.summary["crs"]["source"] == "none"


def test_georeference_disagreeing_with_defects3d_is_refused():
    with pytest.raises(ValueError, match="easting_m"):
        build(sample_rows(), georeference=georef(origin=(500000.0, 5000000.0, 101.0)))
    with pytest.raises(ValueError, match="'epsg'"):
        build(sample_rows(), georeference=georef(epsg=32634))


def test_quantities_in_element_units():
    c = build(sample_rows()).cubes.set_index("defect_key")
    # girder (ft): extent along the girder's long axis (x), at least 1 ft
    assert c.loc["M0001", "quantity"] == pytest.approx(0.6 * FT_PER_M)
    assert c.loc["M0002", "quantity"] == pytest.approx(1.0)  # vertical crack: 1 ft floor
    assert c.loc["M0001", "quantity_unit"] == "ft"
    # deck (sq ft): a crack's length x a 1 ft band, a spall its area
    assert c.loc["M0003", "quantity"] == pytest.approx(1.0 * FT_PER_M * 1.0)
    assert c.loc["M0004", "quantity"] == pytest.approx(c.loc["M0004", "area_m2"] * SQFT_PER_M2)
    # column (each): one
    assert c.loc["M0005", "quantity"] == 1.0 and c.loc["M0005", "quantity_unit"] == "each"
    wide = build(sample_rows(), config=CubesConfig(crack_band_ft=2.0)).cubes
    assert wide["quantity"].iloc[2] == pytest.approx(2 * FT_PER_M)


def test_element_conditions_sum_to_totals():
    res = build(sample_rows())
    t = res.conditions
    assert tuple(t.columns) == ELEMENT_CONDITION_COLUMNS
    cs = t[[f"cs{k}_quantity" for k in range(1, 5)]].sum(axis=1)
    nbe = t["total_quantity"].notna()
    assert np.allclose(cs[nbe], t.loc[nbe, "total_quantity"])
    assert (t[[f"cs{k}_quantity" for k in range(1, 5)]][nbe] >= 0).all().all()
    el = t[t["aashto_defect"].isna()].set_index("element_id")
    assert list(el.index) == ["D1", "G1", "C1", "X1"]  # every element, in element_index order
    # girder: one CS1 crack (stays CS1), one CS2 crack of 1 ft
    assert el.loc["G1", "cs2_quantity"] == pytest.approx(1.0)
    assert el.loc["G1", "cs1_quantity"] == pytest.approx(65.6 - 1.0)
    assert el.loc["G1", "defect_count"] == 2
    # deck: CS2 crack band + CS3 spall area
    c = res.cubes.set_index("defect_key")
    assert el.loc["D1", "cs2_quantity"] == pytest.approx(c.loc["M0003", "quantity"])
    assert el.loc["D1", "cs3_quantity"] == pytest.approx(c.loc["M0004", "quantity"])
    # column (each): the whole column at its worst state
    assert el.loc["C1", ["cs1_quantity", "cs2_quantity", "cs3_quantity"]].tolist() == [0, 0, 1]
    # diaphragm: no NBE number, no quantities, said why
    assert np.isnan(el.loc["X1", "total_quantity"]) and "no NBE" in el.loc["X1", "note"]
    # element-defect rows: parent element, one per defect number
    d = t[t["aashto_defect"].notna()]
    deck = d[d["element_id"] == "D1"]
    assert deck["aashto_defect"].tolist() == [1080, 1130]
    assert (deck["parent_element"] == 12).all() and (deck["aashto_element"] == 12).all()
    col = d[(d["element_id"] == "C1")].set_index("aashto_defect")
    assert col.loc[1130, "cs3_quantity"] == 1 and col.loc[1120, "cs2_quantity"] == 1
    assert (col["total_quantity"] == 1).all()


def test_defects_above_total_are_capped_worst_first():
    els = elements_frame()
    els.loc[els["element_id"] == "D1", "quantity"] = 2.0  # sq ft
    rows = [
        defect(
            "M0001", outline(at(6, 4, 5), 0.3, normal=UP), type="spall", element=DECK, normal=UP
        ),
        defect("M0002", crack_line(at(2, 3, 5), (0, 1, 0), 1.0), element=DECK, normal=UP),
    ]
    res = build(rows, elements=els)
    row = res.conditions.iloc[0]
    assert row["element_id"] == "D1" and row["total_quantity"] == 2.0
    assert (row["cs1_quantity"], row["cs2_quantity"], row["cs3_quantity"]) == (0.0, 0.0, 2.0)
    assert "capped" in row["note"] and res.summary["capped_elements"] == ["D1"]
    d = res.conditions[res.conditions["aashto_defect"].notna()]
    assert (d["total_quantity"] <= 2.0 + 1e-12).all()


def test_unassigned_defect():
    rows = [defect("M0001", crack_line(at(30, 30, 0), (1, 0, 0), 0.3), element=None)]
    res = build(rows)
    r = res.cubes.iloc[0]
    assert r["component"] == "Unassigned" and r["element_id"] == ""
    assert pd.isna(r["aashto_element"]) and np.isnan(r["quantity"]) and r["quantity_unit"] == ""
    assert res.summary["unassigned"] == 1 and res.summary["defect_count"] == 1
    assert (res.conditions["defect_count"] == 0).all()


def test_element_missing_from_table_and_no_table():
    rows = [
        defect(
            "M0001",
            crack_line(at(2, 0, 4.5), (1, 0, 0), 0.6),
            element=("G9", "Girder 9", "girder", 110),
        )
    ]
    res = build(rows)
    g9 = res.conditions[res.conditions["element_id"] == "G9"].iloc[0]
    assert np.isnan(g9["total_quantity"]) and "not in the element table" in g9["note"]
    assert g9["cs2_quantity"] == pytest.approx(0.6 * FT_PER_M) and np.isnan(g9["cs1_quantity"])
    res2 = build(sample_rows(), elements=None)
    assert set(res2.conditions["element_id"]) == {"G1", "D1", "C1"}
    assert res2.cubes["quantity_unit"].tolist()[:3] == ["ft", "ft", "sq ft"]


def test_empty_defects():
    empty = defects_frame([defect("M0001", crack_line(at(0, 0, 0), (1, 0, 0), 0.1))]).iloc[:0]
    res = build_damage_cubes(
        empty,
        bridge_id="B1",
        inspection_date="2024-05-01",
        georeference=georef(),
        elements=elements_frame(),
    )
    assert len(res.cubes) == 0 and tuple(res.cubes.columns) == DAMAGE_CUBE_COLUMNS
    assert str(res.cubes["aashto_element"].dtype) == "Int64"
    assert str(res.cubes["condition_state"].dtype) == "int64"
    t = res.conditions
    nbe = t[t["total_quantity"].notna()]
    assert len(t) == 4 and t["aashto_defect"].isna().all()
    assert (nbe["cs1_quantity"] == nbe["total_quantity"]).all()
    assert (nbe[["cs2_quantity", "cs3_quantity", "cs4_quantity"]] == 0).all().all()
    assert res.summary["defect_count"] == 0 and res.summary["by_condition_state"]["CS2"] == 0


def test_nan_measures():
    rows = [
        defect("M0001", crack_line(at(2, 3, 5), (0, 1, 0), 1.0), element=DECK, normal=UP),
        defect("M0002", crack_line(at(4, 3, 5), (0, 1, 0), 1.0), element=DECK, normal=UP),
    ]
    rows[0]["max_width_mm"] = np.nan
    rows[1]["length_m"] = np.nan
    res = build(rows)
    c = res.cubes
    assert c["condition_state"].iloc[0] == 2 and "not measured" in c["condition_basis"].iloc[0]
    assert "width not measured" in c["general_comments"].iloc[0]
    assert np.isnan(c["quantity"].iloc[1]) and res.summary["unquantified"] == 1
    assert "without a quantity" in res.conditions.iloc[0]["note"]


def test_comments_never_show_a_small_area_as_zero():
    rows = [
        defect(
            "M0001",
            outline(at(6, 4, 5), 0.01, normal=UP),
            type="spall",
            element=DECK,
            normal=UP,
            area_m2=0.0003,
        ),
        defect(
            "M0002", outline(at(10.2, 5, 2), 0.005), type="other", element=COLUMN, area_m2=1.2e-5
        ),
        defect(
            "M0003",
            outline(at(6, 2, 5), 0.2, normal=UP),
            type="spall",
            element=DECK,
            normal=UP,
            area_m2=0.125,
        ),
    ]
    c = build(rows).cubes.set_index("defect_key")["general_comments"]
    assert c["M0001"].startswith("Spall 3 cm2, ")
    assert c["M0002"].startswith("Stain-like area 0.12 cm2, ")
    assert c["M0003"].startswith("Spall 0.125 m2, ")
    assert not any("0.000" in t for t in c)


def test_image_paths():
    res = build(sample_rows()[:1], image_suffix={"DJI_0004": "DJI_0004.jpeg"})
    r = res.cubes.iloc[0]
    assert r["original_image"] == "flight_images/images/DJI_0004.jpeg"
    assert r["detected_image"] == "defect_masks/overlays/DJI_0004.jpg"
    assert r["linked_report"] == "inspection_report/index.html" and r["images"] == ["DJI_0004"]
    assert build(sample_rows()[:1]).cubes["original_image"].iloc[0].endswith("DJI_0004.JPG")


@pytest.mark.parametrize(
    ("change", "column"),
    [
        (lambda df: df.drop(columns=["length_m"]), "length_m"),
        (lambda df: df.assign(type=["crack", "hole"]), "'type'"),
        (lambda df: df.assign(centroid_x_m=["a", "b"]), "'centroid_x_m'"),
        (lambda df: df.assign(defect_key=["M1", "M1"]), "'defect_key'"),
        (lambda df: df.assign(polyline_local_m=[[[0, 0]], [[0, 0, 0]]]), "'polyline_local_m'"),
        (lambda df: df.assign(aashto_element=[1.5, 2]), "'aashto_element'"),
        (lambda df: df.assign(images=[5, []]), "'images'"),
    ],
)
def test_bad_inputs_name_the_column(change, column):
    df = change(defects_frame(sample_rows()[:2]))
    with pytest.raises(ValueError, match=column):
        build_damage_cubes(df, bridge_id="B1", inspection_date="2024-05-01")


def test_bad_elements_and_ids():
    els = elements_frame().assign(unit=["sq ft", "m", "each", None])
    with pytest.raises(ValueError, match="'unit'"):
        build(sample_rows(), elements=els)
    with pytest.raises(ValueError, match="element_id"):
        build(sample_rows(), elements=elements_frame().assign(element_id="E"))
    with pytest.raises(ValueError, match="bridge id"):
        build_damage_cubes(
            defects_frame(sample_rows()), bridge_id="a|b", inspection_date="2024-05-01"
        )
    with pytest.raises(ValueError, match="inspection date"):
        build_damage_cubes(defects_frame(sample_rows()), bridge_id="B1", inspection_date="2024-5-1")


def test_config_presets_and_validation():
    assert CUBES_PRESETS["default"] == CubesConfig()
    assert len({c.hash for c in CUBES_PRESETS.values()}) == len(CUBES_PRESETS)
    with pytest.raises(ValueError, match="min_overlap"):
        CubesConfig(min_overlap=0.0)
    with pytest.raises(ValueError, match="match_tolerance_m"):
        CubesConfig(match_tolerance_m=-1)
    assert ORIGIN_A[0] == 500000.0
