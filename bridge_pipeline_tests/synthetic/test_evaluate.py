"""The end-to-end scorer: a record drawn from the truth scores perfect, a wrong one does not."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from bridge_pipeline.synthetic.evaluate import (
    Record,
    load_truth,
    read_record,
    score_inspection,
    score_tracking,
)


def _truth_defects(upload):
    return json.loads((upload / "_truth" / "defects.json").read_text())


def _record(upload, truth, *, move=lambda x: x, off_m=0.0, previous=None, **edit):
    """A record whose cubes are the truth's defects (in the CRS), moved by ``move``, and
    ``off_m`` off their surface."""
    rows = []
    for i, d in enumerate(_truth_defects(upload)):
        if d["kind"] == "crack":
            line = np.asarray(max(d["polylines_world_m"], key=len), float)
        else:
            line = np.asarray(d["polygon_world_m"], float)
        off = off_m * np.asarray(d["surface_normal_world"], float)
        crs = move(line + truth.origin_crs_m + off)
        rows.append({
            "defect_key": f"M{i + 1:04d}", "polyline_crs_m": crs.tolist(),
            "element_id": "", "aashto_defect": d["aashto_defect"],
            "condition_state": d["condition_state"], "max_width_mm": d.get("max_width_mm"),
            "previous_defect_key": (previous or {}).get(d["defect_id"]),
        })  # fmt: skip
    cubes = pd.DataFrame(rows)
    for col, fn in edit.items():
        cubes[col] = fn(cubes)
    cams = {n: move(c + truth.origin_crs_m) for n, c in truth.camera_centres_world.items()}
    return Record(
        cubes=cubes,
        conditions=pd.DataFrame(),
        not_found_again=[],
        candidates=0,
        camera_centres_crs=cams,
        element_points_crs=None,
        element_point_ids=None,
        summary={},
    )


@pytest.fixture(scope="module")
def truths(small_sample):
    return [load_truth(up) for up in small_sample]


def test_a_record_drawn_from_the_truth_scores_perfect(small_sample, truths):
    up, truth = small_sample[0], truths[0]
    f = score_inspection(_record(up, truth), truth).figures
    assert f["cubes"] == f["truth"] == len(truth.defects) > 5
    assert f["precision"] == 1.0 and f["recall"] == 1.0
    assert f["aashto_right"] == 1.0 and f["cs_right"] == 1.0
    assert f["camera_fit_m"] < 1e-6 and f["georef_error_m"] < 1e-6
    # no element labels: every cube is on the wrong element
    assert f["element_right"] == 0.0 and f["cs_quantity_within"] == 0.0


def test_the_fit_takes_out_a_common_error_and_reports_it(small_sample, truths):
    up, truth = small_sample[0], truths[0]
    rot = Rotation.from_euler("z", 7, degrees=True).as_matrix()
    centre = truth.origin_crs_m

    def move(x):
        return 1.02 * (np.asarray(x) - centre) @ rot.T + centre + np.array([3.0, -2.0, 1.5])

    f = score_inspection(_record(up, truth, move=move), truth).figures
    assert f["precision"] == 1.0 and f["recall"] == 1.0
    assert f["camera_fit_m"] < 1e-6 and f["georef_error_m"] > 2.0
    assert f["fit_scale"] == pytest.approx(1 / 1.02)


def test_misplaced_or_mislabelled_cubes_count_against_the_record(small_sample, truths):
    up, truth = small_sample[0], truths[0]
    f = score_inspection(_record(up, truth, off_m=0.3), truth).figures
    assert f["precision"] == 0.0 and f["recall"] == 0.0
    worse = {"condition_state": lambda c: (c["condition_state"] % 4) + 1,
             "aashto_defect": lambda c: c["aashto_defect"] + 1}  # fmt: skip
    f = score_inspection(_record(up, truth, **worse), truth).figures
    assert f["precision"] == 1.0 and f["aashto_right"] == 0.0 and f["cs_right"] == 0.0


def test_only_resolvable_defects_count_in_the_resolvable_recall(small_sample, truths):
    truth = truths[0]
    res = [d for d in truth.defects if d.resolvable]
    assert all(d.n_views >= 2 for d in res)
    assert all(d.n_views < 2 for d in truth.defects if not d.resolvable)


def test_tracking_right_wrong_and_lost(small_sample, truths):
    (up1, up2), (t1, t2) = small_sample, truths
    first = _record(up1, t1)
    s1 = score_inspection(first, t1)
    key_of = {v: k for k, v in s1.assignment.items() if v}
    both = sorted({d.defect_id for d in t1.defects} & {d.defect_id for d in t2.defects})
    later = _record(up2, t2, previous=key_of)
    s2 = score_inspection(later, t2)
    t = score_tracking(s1, s2, later, t1, t2)
    assert t["present_both"] == len(both) and t["tracked"] == 1.0 and t["mistracked"] == 0
    assert t["false_not_found"] == 0.0
    # swap two links, and declare one defect lost although it is still there
    swapped = dict(key_of)
    swapped[both[0]], swapped[both[1]] = key_of[both[1]], key_of[both[0]]
    later = _record(up2, t2, previous=swapped)
    later.not_found_again.append({"defect_key": key_of[both[2]]})
    t = score_tracking(s1, score_inspection(later, t2), later, t1, t2)
    assert t["mistracked"] == 2 and t["tracked"] < 1.0
    assert t["false_not_found"] == pytest.approx(1 / len(both))


def test_read_record_refuses_an_inspection_without_cubes(tmp_path):
    with pytest.raises(FileNotFoundError, match="no finished damage_cubes"):
        read_record(tmp_path)
