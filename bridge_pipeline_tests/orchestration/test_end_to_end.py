"""The whole inspection graph on a small generated two-date flight, as ``process`` runs it,
with the record read back and scored against the truth (slow: a few minutes).

The figures of the record on this small flight are the bench's business
(``bench/bench_e2e.py``); here: every stage runs, the same upload gives the same record
bit for bit, the record is scored through a camera fit that holds, and a record either
has its defects on elements or says why it has none.
"""

from __future__ import annotations

import contextlib
import filecmp
import json
import multiprocessing

import pytest

from bridge_pipeline.core import contracts as C
from bridge_pipeline.core.layout import InspectionLayout
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
from bridge_pipeline.orchestration.commands import process_upload
from bridge_pipeline.synthetic.evaluate import (
    load_truth,
    read_record,
    score_inspection,
    score_tracking,
)
from bridge_pipeline_tests.factories import small_flight

# every file the record and its inputs are read from, stage by stage
SAME_FILES = (
    "sparse_reconstruction/model/images.bin",
    "sparse_reconstruction/model/points3D.bin",
    "dense_reconstruction/fused.ply",
    "georeferenced_cloud/cloud_local.ply",
    "element_labels/labelled_local.ply",
    "element_labels/elements.parquet",
    "defect_masks/defects.parquet",
    "mapped_defects/defects3d.parquet",
    "mapped_defects/candidates.parquet",
    "damage_cubes/damage_cubes.parquet",
    "damage_cubes/element_conditions.parquet",
)


def _spin(stop) -> None:
    while not stop.is_set():
        pass


@contextlib.contextmanager
def _busy_cpus(n: int):
    """``n`` processes that keep a core busy each, for the duration."""
    ctx = multiprocessing.get_context("spawn")
    stop = ctx.Event()
    procs = [ctx.Process(target=_spin, args=(stop,), daemon=True) for _ in range(n)]
    for proc in procs:
        proc.start()
    try:
        yield
    finally:
        stop.set()
        for proc in procs:
            proc.join(10)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    return small_flight(tmp_path_factory.mktemp("landing"), "T-E2E-1")


@pytest.mark.slow
def test_the_record_end_to_end_same_upload_same_record(flight, instance, tmp_path):
    first, second = flight
    a, b = tmp_path / "a", tmp_path / "b"
    for up, store in ((first, a), (first, b), (second, a)):
        # the second processing of the same upload runs on a loaded machine: thread
        # timing must not change the record (open3d's early-stopping RANSAC once did)
        with _busy_cpus(2 if store == b else 0):
            summary = process_upload(up, store_root=store, instance=instance)
        assert summary["success"], summary
    # the same upload, processed twice: the same files, bit for bit
    one, two = a / "T-E2E-1" / "2024-05-02", b / "T-E2E-1" / "2024-05-02"
    differ = [f for f in SAME_FILES if not filecmp.cmp(one / f, two / f, shallow=False)]
    assert differ == []

    # every table that crosses stages, as the stages wrote it, follows its contract
    for up in flight:
        lay = InspectionLayout(LocalArtifactStore(a), InspectionKey(up.parent.name, up.name))
        tables = {
            C.CATALOGUE: lay.images.catalogue,
            C.DEFECTS: lay.defects.table,
            C.ELEMENTS: lay.elements.table,
            C.DEFECTS3D: lay.mapping.table,
            C.CANDIDATES: lay.mapping.candidates,
            C.DAMAGE_CUBES: lay.cubes.table,
            C.ELEMENT_CONDITIONS: lay.cubes.conditions,
        }
        assert set(tables) == set(C.TABLE_CONTRACTS)
        for contract, path in tables.items():
            assert tuple(contract.read(path).columns) == contract.columns, contract.name

    scores, truths = [], []
    for up in flight:
        folder = a / up.parent.name / up.name
        record, truth = read_record(folder), load_truth(up)
        score = score_inspection(record, truth)
        f = score.figures
        # the model is the bridge's: the cameras fit the true ones
        assert f["camera_fit_m"] < 0.5 and 0.9 < f["fit_scale"] < 1.1
        assert f["cubes"] == len(record.cubes) and f["truth"] == len(truth.defects)
        cubes_json = json.loads((folder / "damage_cubes" / "cubes.json").read_text())
        if cubes_json["no_bridge"]:
            assert f["cubes"] == 0 and record.conditions["aashto_defect"].notna().sum() == 0
            assert cubes_json["no_bridge"].startswith("no bridge found in the point cloud")
        else:
            assert (record.cubes["element_id"].astype(str) != "").all()
        mapping = json.loads((folder / "mapped_defects" / "mapping.json").read_text())
        assert mapping["candidates"] == record.candidates
        assert mapping["defects"] == f["cubes"]
        scores.append(score)
        truths.append(truth)
    later = read_record(a / "T-E2E-1" / "2025-05-06")
    t = score_tracking(scores[0], scores[1], later, *truths)
    both = {d.defect_id for d in truths[0].defects} & {d.defect_id for d in truths[1].defects}
    assert t["present_both"] == len(both)
    pairs = int(later.cubes["previous_defect_key"].notna().sum())
    right = round(t["tracked"] * t["found_both"]) if t["found_both"] else 0
    assert right + t["mistracked"] + t["false_pairs"] <= pairs


@pytest.mark.slow
def test_a_flight_with_no_bridge_in_it_files_no_record_and_says_why(instance, tmp_path, capsys):
    """A survey over a creek crossing with no structure on it (generated): every stage
    runs, the element stage says "no bridge found", and the inspection has no cubes and no
    condition states; the CLI and the report say why."""
    (upload,) = small_flight(
        tmp_path / "landing",
        "T-NOBRIDGE",
        dates=("2024-05-02",),
        seed=11,
        n_images=12,
        width_px=800,
        height_px=600,
        bridge=False,
    )
    assert len(load_truth(upload).defects) == 0
    summary = process_upload(upload, store_root=tmp_path / "store", instance=instance)
    out = capsys.readouterr().out
    assert summary["success"], summary
    assert summary["no_bridge"].startswith("no bridge found in the point cloud")
    assert "element_labels.bridge_found failed: no bridge found" in out
    assert "The inspection has no damage cubes and no condition states" in out
    key = InspectionKey("T-NOBRIDGE", "2024-05-02")
    lay = InspectionLayout(LocalArtifactStore(tmp_path / "store"), key)
    assert len(C.DAMAGE_CUBES.read(lay.cubes.table)) == 0
    conditions = C.ELEMENT_CONDITIONS.read(lay.cubes.conditions)
    assert len(conditions) == 0
    assert len(C.ELEMENTS.read(lay.elements.table)) == 0
    cubes_json = json.loads(lay.cubes.summary.read_text())
    assert cubes_json["no_bridge"] == summary["no_bridge"]
    assert summary["no_bridge"] in lay.report.index.read_text(encoding="utf-8")
