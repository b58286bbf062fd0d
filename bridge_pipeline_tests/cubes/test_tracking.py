"""Stable defect ids over inspections: matching, growth, new and not-found defects."""

from __future__ import annotations

import numpy as np
import pyproj
import pytest

from bridge_pipeline.cubes import CubesConfig, PreviousCubes, build_damage_cubes
from bridge_pipeline_tests.cubes.make import (
    EPSG,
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

DECK = ("D1", "Deck", "deck", 12)
COLUMN = ("C1", "Pier 1 column 1", "column", 205)
UP = (0.0, 0.0, -1.0)


def inspect(rows, date, origin, previous=None, **kw):
    return build_damage_cubes(
        defects_frame(rows),
        bridge_id="B1",
        inspection_date=date,
        georeference=georef(origin),
        elements=elements_frame(origin),
        previous=previous,
        **kw,
    )


def prev(result):
    return PreviousCubes(result.cubes, uid_high_water=result.summary["uid_high_water"])


def test_three_inspections_keep_ids():
    # 1: crack A and B on girder 1, spall S and crack C on the deck
    first = inspect(
        [
            defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0.2), 0.5), width_mm=0.35),
            defect("M0002", crack_line(at(2, 0, 4.2), (1, 0, 0), 0.4)),
            defect(
                "M0003", outline(at(6, 4, 5), 0.1, normal=UP), type="spall", element=DECK, normal=UP
            ),
            defect("M0004", crack_line(at(2, 6, 5), (0, 1, 0), 0.7), element=DECK, normal=UP),
        ],
        "2022-05-01",
        ORIGIN_A,
    )
    c1 = first.cubes.set_index("defect_key")
    assert c1["defect_uid"].tolist() == ["B1-D0001", "B1-D0002", "B1-D0003", "B1-D0004"]
    assert (c1["status"] == "baseline").all() and first.summary["uid_high_water"] == 4

    # 2 (another local origin): A grew in length and width, B and S as before (B seen a
    # little shorter), C not found again, N new on the column; keys are per inspection
    second = inspect(
        [
            defect(
                "M0001", crack_line(at(10.2, 5, 1), (0, 0, 1), 0.5), element=COLUMN, origin=ORIGIN_B
            ),
            defect(
                "M0002", crack_line(at(2, 0, 4.5), (1, 0, 0.2), 0.8), width_mm=0.55, origin=ORIGIN_B
            ),
            defect("M0003", crack_line(at(2.02, 0, 4.21), (1, 0, 0), 0.37), origin=ORIGIN_B),
            defect(
                "M0004",
                outline(at(6.01, 4, 5), 0.1, normal=UP),
                type="spall",
                element=DECK,
                normal=UP,
                origin=ORIGIN_B,
            ),
        ],
        "2023-05-01",
        ORIGIN_B,
        previous=prev(first),
    )
    c2 = second.cubes.set_index("defect_key")
    assert c2.loc["M0002", "defect_uid"] == "B1-D0001"
    assert c2.loc["M0002", "status"] == "grown"
    assert c2.loc["M0002", "previous_defect_key"] == "M0001"
    assert c2.loc["M0002", "previous_inspection_date"] == "2022-05-01"
    length_1 = c1.loc["M0001", "length_m"]
    assert c2.loc["M0002", "length_change_m"] == pytest.approx(
        c2.loc["M0002", "length_m"] - length_1
    )
    assert c2.loc["M0002", "length_change_m"] == pytest.approx(0.3)
    assert c2.loc["M0002", "max_width_change_mm"] == pytest.approx(0.2)
    assert (
        "grown since 2022-05-01: length +0.30 m, width +0.20 mm"
        in (c2.loc["M0002", "general_comments"])
    )
    assert (c2.loc["M0003", "defect_uid"], c2.loc["M0003", "status"]) == ("B1-D0002", "unchanged")
    assert c2.loc["M0003", "length_change_m"] < 0
    assert (c2.loc["M0004", "defect_uid"], c2.loc["M0004", "status"]) == ("B1-D0003", "unchanged")
    assert (c2.loc["M0001", "defect_uid"], c2.loc["M0001", "status"]) == ("B1-D0005", "new")
    assert np.isnan(c2.loc["M0001", "length_change_m"])
    assert second.summary["not_found_again"] == [
        {
            "defect_uid": "B1-D0004",
            "defect_key": "M0004",
            "aashto_defect": 1130,
            "component": "Deck",
            "condition_state": 2,
        }
    ]
    assert second.not_found_again["defect_uid"].tolist() == ["B1-D0004"]
    assert (second.summary["matched"], second.summary["new"], second.summary["grown"]) == (3, 1, 1)

    # 3 (back at origin A): A grew again, N and B as before, S not found, M new
    third = inspect(
        [
            defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0.2), 1.1), width_mm=0.6),
            defect("M0002", crack_line(at(2, 0, 4.2), (1, 0, 0), 0.4)),
            defect("M0003", crack_line(at(10.2, 5, 1), (0, 0, 1), 0.52), element=COLUMN),
            defect("M0004", crack_line(at(15, 0, 4.5), (1, 0, 0), 0.3)),
        ],
        "2024-05-01",
        ORIGIN_A,
        previous=prev(second),
    )
    c3 = third.cubes.set_index("defect_key")
    assert c3["defect_uid"].tolist() == ["B1-D0001", "B1-D0002", "B1-D0005", "B1-D0006"]
    assert c3["status"].tolist() == ["grown", "unchanged", "unchanged", "new"]
    assert c3.loc["M0001", "length_change_m"] == pytest.approx(0.3)
    assert third.summary["not_found_again"][0]["defect_uid"] == "B1-D0003"
    assert third.summary["uid_high_water"] == 6


def test_retired_numbers_are_not_reused():
    first = inspect(
        [defect(f"M000{i}", crack_line(at(2 * i, 0, 4.5), (1, 0, 0), 0.3)) for i in range(1, 4)],
        "2022-05-01",
        ORIGIN_A,
    )
    second = inspect(
        [defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.3))],
        "2023-05-01",
        ORIGIN_A,
        previous=prev(first),
    )
    assert second.summary["uid_high_water"] == 3  # B1-D0002 and -D0003 not found again
    third = inspect(
        [
            defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.3)),
            defect("M0002", crack_line(at(12, 0, 4.5), (1, 0, 0), 0.3)),
        ],
        "2024-05-01",
        ORIGIN_A,
        previous=prev(second),
    )
    assert third.cubes["defect_uid"].tolist() == ["B1-D0001", "B1-D0004"]


def test_two_nearby_cracks_one_to_one():
    # P1 and P2 8 cm apart; C1 lies between them (a candidate for both, a little closer to
    # P1), C2 only near P1: a greedy nearest match would give C1 P1 and leave C2 new
    d = (1, 0, 0)
    first = inspect(
        [
            defect("M0001", crack_line(at(2, 0, 4.50), d, 1.0)),
            defect("M0002", crack_line(at(2, 0, 4.58), d, 1.0)),
        ],
        "2022-05-01",
        ORIGIN_A,
    )
    second = inspect(
        [
            defect("M0001", crack_line(at(2, 0, 4.535), d, 1.0), origin=ORIGIN_B),
            defect("M0002", crack_line(at(2, 0, 4.46), d, 1.0), origin=ORIGIN_B),
        ],
        "2023-05-01",
        ORIGIN_B,
        previous=prev(first),
    )
    c = second.cubes.set_index("defect_key")
    assert c.loc["M0001", "defect_uid"] == "B1-D0002"
    assert c.loc["M0002", "defect_uid"] == "B1-D0001"
    assert second.summary["not_found_again_count"] == 0


def test_one_previous_defect_goes_to_one_current_defect():
    first = inspect(
        [defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 1.0))], "2022-05-01", ORIGIN_A
    )
    second = inspect(
        [
            # a partial re-detection, and a crack 5 cm away that covers the old one
            defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.5), origin=ORIGIN_B),
            defect("M0002", crack_line(at(2, 0, 4.55), (1, 0, 0), 1.0), origin=ORIGIN_B),
        ],
        "2023-05-01",
        ORIGIN_B,
        previous=prev(first),
    )
    c = second.cubes.set_index("defect_key")
    assert c.loc["M0002", "defect_uid"] == "B1-D0001"  # covers it fully, closer centre
    assert (c.loc["M0001", "defect_uid"], c.loc["M0001", "status"]) == ("B1-D0002", "new")


def test_no_match_across_family_element_or_distance():
    first = inspect(
        [
            defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.5)),
            defect(
                "M0002", outline(at(6, 4, 5), 0.1, normal=UP), type="spall", element=DECK, normal=UP
            ),
        ],
        "2022-05-01",
        ORIGIN_A,
    )
    second = inspect(
        [
            defect("M0001", outline(at(2.25, 0, 4.5), 0.2), type="spall"),  # crack -> spall
            defect(
                "M0002",
                outline(at(6, 4, 5), 0.1, normal=UP),
                type="other",
                normal=UP,
                element=("D2", "Deck 2", "deck", 12),
            ),  # another element
            defect("M0003", crack_line(at(2, 0, 4.8), (1, 0, 0), 0.5)),
        ],  # 0.3 m away
        "2023-05-01",
        ORIGIN_A,
        previous=prev(first),
    )
    assert (second.cubes["status"] == "new").all()
    assert second.summary["not_found_again_count"] == 2
    # an area defect that grew is matched across spall/other (both "area" defects)
    third = inspect(
        [
            defect(
                "M0001",
                outline(at(6, 4, 5), 0.15, normal=UP),
                type="other",
                normal=UP,
                element=DECK,
            )
        ],
        "2023-05-01",
        ORIGIN_A,
        previous=prev(first),
    )
    r = third.cubes.iloc[0]
    assert (r["defect_uid"], r["status"]) == ("B1-D0002", "grown")
    assert r["area_change_m2"] > 0


def test_previous_in_another_epsg_is_reprojected():
    first = inspect(
        [defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.5))], "2022-05-01", ORIGIN_A
    )
    to34 = pyproj.Transformer.from_crs(EPSG, 32634, always_xy=True)
    pts = crack_line(at(2, 0, 4.5), (1, 0, 0), 0.5)
    x, y = to34.transform(pts[:, 0], pts[:, 1])
    pts34 = np.column_stack([x, y, pts[:, 2]])
    origin34 = tuple(float(v) for v in np.round(pts34[0]))
    row = defect("M0001", pts34, origin=origin34, epsg=32634)
    second = build_damage_cubes(
        defects_frame([row]),
        bridge_id="B1",
        inspection_date="2023-05-01",
        georeference=georef(origin34, epsg=32634),
        previous=prev(first),
    )
    assert second.cubes["defect_uid"].tolist() == ["B1-D0001"]
    assert second.cubes["epsg"].tolist() == [32634]


def test_previous_checks():
    first = inspect(
        [defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.5))], "2022-05-01", ORIGIN_A
    )
    rows = [defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.5))]
    with pytest.raises(ValueError, match="'inspection_date'"):
        inspect(rows, "2022-05-01", ORIGIN_A, previous=prev(first))
    other = PreviousCubes(first.cubes.assign(bridge_id="B2"))
    with pytest.raises(ValueError, match="'bridge_id'"):
        inspect(rows, "2023-05-01", ORIGIN_A, previous=other)
    no_crs = defects_frame(rows).drop(columns=["easting_m", "northing_m", "height_m", "epsg"])
    with pytest.raises(ValueError, match="no CRS coordinates"):
        build_damage_cubes(
            no_crs, bridge_id="B1", inspection_date="2023-05-01", previous=prev(first)
        )
    with pytest.raises(ValueError, match="missing column"):
        PreviousCubes(first.cubes.drop(columns=["easting_m"]))
    # a previous inspection without defects: everything is "new", numbered from 1
    empty = PreviousCubes(first.cubes.iloc[:0])
    res = inspect(rows, "2023-05-01", ORIGIN_A, previous=empty)
    assert res.cubes["status"].tolist() == ["new"] and res.cubes["defect_uid"][0] == "B1-D0001"


def test_growth_tolerances():
    first = inspect(
        [defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 1.0), width_mm=0.4)],
        "2022-05-01",
        ORIGIN_A,
    )

    def again(length, width, **kw):
        r = inspect(
            [defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), length), width_mm=width)],
            "2023-05-01",
            ORIGIN_A,
            previous=prev(first),
            **kw,
        )
        return r.cubes["status"].iloc[0]

    assert again(1.05, 0.4) == "unchanged"  # +5 % < 10 %
    assert again(1.15, 0.4) == "grown"
    assert again(1.0, 0.48) == "unchanged"  # +0.08 mm < 0.1 mm
    assert again(1.0, 0.55) == "grown"
    assert again(1.05, 0.4, config=CubesConfig(grown_length_fraction=0.02)) == "grown"
    assert ORIGIN_B != ORIGIN_A


def test_a_defect_seen_smaller_beyond_the_tolerance_has_not_grown():
    first = inspect(
        [
            defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.25), width_mm=0.4),
            defect("M0002", crack_line(at(2, 0, 4.0), (1, 0, 0), 1.0), width_mm=0.4),
            defect("M0003", crack_line(at(2, 0, 3.5), (1, 0, 0), 0.5), width_mm=0.8),
        ],
        "2022-05-01",
        ORIGIN_A,
    )
    second = inspect(
        [
            # 0.03 m (12 %) shorter, 0.2 mm wider: the measures disagree
            defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.22), width_mm=0.6),
            # 0.03 m (3 %, within the 10 %) shorter, 0.2 mm wider: grown in width
            defect("M0002", crack_line(at(2, 0, 4.0), (1, 0, 0), 0.97), width_mm=0.6),
            # 20 % longer and 0.3 mm narrower: the length decides (widths scatter)
            defect("M0003", crack_line(at(2, 0, 3.5), (1, 0, 0), 0.6), width_mm=0.5),
        ],
        "2023-05-01",
        ORIGIN_A,
        previous=prev(first),
    )
    c = second.cubes.set_index("defect_key")
    assert c["defect_uid"].tolist() == ["B1-D0001", "B1-D0002", "B1-D0003"]
    assert c.loc["M0001", "status"] == "unchanged"
    assert c.loc["M0001", "length_change_m"] == pytest.approx(-0.03)
    assert c.loc["M0001", "general_comments"].endswith(
        "; unchanged since 2022-05-01, seen smaller: length -0.03 m (a partial "
        "re-detection?); width +0.20 mm not counted as growth"
    )
    assert c.loc["M0002", "status"] == "grown"
    assert c.loc["M0002", "general_comments"].endswith(
        "; grown since 2022-05-01: width +0.20 mm (length -0.03 m: within the tolerance)"
    )
    assert c.loc["M0003", "status"] == "grown"
    assert second.summary["grown"] == 2 and second.summary["unchanged"] == 1


def test_small_area_growth_is_written_in_cm2():
    spot = dict(type="other", element=DECK, normal=UP)
    first = inspect(
        [defect("M0001", outline(at(6, 4, 5), 0.03, normal=UP), area_m2=0.002, **spot)],
        "2022-05-01",
        ORIGIN_A,
    )
    again = inspect(
        [defect("M0001", outline(at(6, 4, 5), 0.03, normal=UP), area_m2=0.0026, **spot)],
        "2023-05-01",
        ORIGIN_A,
        previous=prev(first),
    )
    r = again.cubes.iloc[0]
    assert r["status"] == "grown"
    assert r["general_comments"] == (
        "Stain-like area 26 cm2, efflorescence/rust? (CS2) on Deck; "
        "grown since 2022-05-01: area +6 cm2"
    )


def test_a_flight_with_no_bridge_declares_no_defect_lost():
    first = inspect(
        [defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0.2), 0.5), width_mm=0.35)],
        "2022-05-01",
        ORIGIN_A,
    )
    why = "no bridge found in the point cloud: no deck soffit found"
    none = defects_frame([defect("M0001", crack_line(at(2, 0, 4.5), (1, 0, 0), 0.5))]).iloc[:0]

    def empty(date, origin, previous=None, **kw):  # an inspection with no defect at all
        return build_damage_cubes(
            none, bridge_id="B1", inspection_date=date, georeference=georef(origin),
            elements=elements_frame(origin), previous=previous, **kw,
        )  # fmt: skip

    second = empty("2023-05-01", ORIGIN_A, previous=prev(first), no_bridge=why)
    assert second.cubes.empty and second.summary["no_bridge"] == why
    assert second.summary["not_found_again"] == [] and second.not_found_again.empty
    # the same empty record from a flight that did see the bridge: the defect is lost
    third = empty("2023-05-01", ORIGIN_A, previous=prev(first))
    assert third.summary["no_bridge"] is None
    assert [d["defect_key"] for d in third.summary["not_found_again"]] == ["M0001"]
