"""Plausibility checks of a damage record (cubes/plausibility.py)."""

import pandas as pd

from bridge_pipeline.cubes.plausibility import check_record


def _cubes(rows):
    df = pd.DataFrame(rows, columns=["defect_key", "type", "element_id", "max_width_mm"])
    df["cracking"] = df["type"] == "crack"  # as the cubes mark a crack (Table 5.1)
    return df.drop(columns="type")


def test_a_record_on_elements_with_crack_widths_passes():
    cubes = _cubes([("M0001", "crack", "G1", 0.6), ("M0002", "spall", "D1", float("nan"))])
    mapped = pd.DataFrame({"defect_key": ["M0001", "M0002"], "width_gsd_mm": [1.0, float("nan")]})
    found = {f.name: f for f in check_record(cubes, mapped)}
    assert found["defects_on_elements"].passed
    assert (
        found["defects_on_elements"].description == "2 of 2 defects lie on a bridge element (100 %)"
    )
    assert found["crack_widths_plausible"].passed


def test_defects_on_no_element_and_joint_wide_cracks_are_flagged():
    # What a flight over terrain gave: every defect off an element, cracks "91 mm wide".
    rows = [(f"M{i:04d}", "crack", "", 91.0 if i % 2 else 0.4) for i in range(1, 11)]
    mapped = pd.DataFrame({"defect_key": [r[0] for r in rows], "width_gsd_mm": [2.0] * 10})
    found = {f.name: f for f in check_record(_cubes(rows), mapped)}
    on = found["defects_on_elements"]
    assert not on.passed and on.description.startswith("0 of 10 defects lie on a bridge element")
    assert "run element_labels" in on.description
    w = found["crack_widths_plausible"]
    assert not w.passed
    # 5 read 91 mm; the 0.4 mm ones were read at 2 mm per pixel: finer than half of it
    assert w.metadata == {"cracks": 10, "wider_than_max": 5, "finer_than_resolution": 5}


def test_an_empty_record_is_not_implausible():
    found = check_record(_cubes([]), None)
    assert all(f.passed for f in found)


def _elements(rows):
    return pd.DataFrame(rows, columns=["element_id", "quantity_metric", "metric_unit"])


def test_more_separate_defects_than_an_element_can_hold_are_flagged():
    elements = _elements([("D1", 50.0, "m2"), ("G1", 10.0, "m"), ("C1", 1, "each")])
    # 40 cracks on a 50 m2 deck (0.8 per m2) and 12 on a 10 m girder: plausible
    rows = [(f"M{i:04d}", "crack", "D1", 0.4) for i in range(40)]
    rows += [(f"N{i:04d}", "crack", "G1", 0.4) for i in range(12)]
    rows += [(f"P{i:04d}", "crack", "C1", 0.4) for i in range(9)]  # a column: not judged
    found = {f.name: f for f in check_record(_cubes(rows), None, elements)}
    assert found["defect_density_plausible"].passed
    # 300 on the deck (6 per m2) and 25 on the girder: texture read as cracks
    rows += [(f"Q{i:04d}", "crack", "D1", 0.4) for i in range(260)]
    rows += [(f"R{i:04d}", "crack", "G1", 0.4) for i in range(13)]
    found = {f.name: f for f in check_record(_cubes(rows), None, elements)}
    d = found["defect_density_plausible"]
    assert not d.passed
    assert [e["element_id"] for e in d.metadata["elements_over"]] == ["D1", "G1"]
    assert "D1: 300 on 50.0 m2" in d.description and "G1: 25 on 10.0 m" in d.description
    # no element table (element_labels not run): nothing to judge here
    assert {f.name: f for f in check_record(_cubes(rows), None, None)}[
        "defect_density_plausible"
    ].passed
