"""mapped_defects (and what follows it) on a temporary instance: a crack drawn on a girder
of a synthetic bridge, seen by two cameras, lands on that girder in the CRS."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pandas as pd
import pytest

from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
from bridge_pipeline_tests.orchestration.test_stage_assets import _materialize, _store_with_cloud

W, H, F = 1000, 750, 900.0


def _look_at(centre, target):
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def _quat_wxyz(r):
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return w, x, y, z


def _add_sparse_model(store: LocalArtifactStore, key: InspectionKey, cams) -> None:
    import pycolmap

    folder = store.stage_dir(key, "sparse_reconstruction")
    text = folder.parent / ".colmap_text"
    text.mkdir(exist_ok=True)
    (text / "cameras.txt").write_text(f"1 SIMPLE_PINHOLE {W} {H} {F} {W / 2} {H / 2}\n")
    lines = []
    for i, (name, r, c) in enumerate(cams, start=1):
        t = -r @ c
        lines += [
            f"{i} " + " ".join(f"{v:.12g}" for v in (*_quat_wxyz(r), *t)) + f" 1 {name}.JPG",
            "",
        ]
    (text / "images.txt").write_text("\n".join(lines) + "\n")
    (text / "points3D.txt").write_text("")
    rec = pycolmap.Reconstruction(text)
    (folder / "model").mkdir(exist_ok=True)
    rec.write(folder / "model")


def _defect_stage(store, key, cams, p0, p1, width_m=0.004):
    from bridge_pipeline.defects.measure import measure_defects
    from bridge_pipeline.defects.stage import write_defect_table, write_mask_png

    rows = []
    with store.write_stage(key, "defect_masks") as out:
        (out / "masks").mkdir()
        for name, r, c in cams:
            t = np.linspace(0, 1, 3000)[:, None]
            pts = np.asarray(p0) * (1 - t) + np.asarray(p1) * t
            across = np.linspace(-width_m / 2, width_m / 2, 9)
            pts = (pts[:, None, :] + across[None, :, None] * np.array([0, 0, 1.0])).reshape(-1, 3)
            xc = (pts - c) @ r.T
            uv = F * xc[:, :2] / xc[:, 2:] + [W / 2, H / 2]
            mask = np.zeros((H, W), np.uint8)
            ij = np.floor(uv).astype(int)
            ok = (ij[:, 0] >= 0) & (ij[:, 0] < W) & (ij[:, 1] >= 0) & (ij[:, 1] < H)
            mask[ij[ok, 1], ij[ok, 0]] = 255
            mask = cv2.dilate(mask, np.ones((2, 2), np.uint8))
            write_mask_png(out / "masks" / f"{name}.png", mask)
            found = measure_defects(mask, image=name)
            for f in found:
                f["type"] = "crack"
            rows += found
        write_defect_table(out / "defects.parquet", rows)
    return rows


@pytest.fixture()
def damage_store(instance, tmp_path):
    from bridge_pipeline.orchestration.assets import element_labels

    _store_with_cloud(tmp_path)
    assert _materialize(instance, tmp_path, [element_labels]).success
    store = LocalArtifactStore(tmp_path / "store")
    key = InspectionKey("BR-0001", "2026-05-01")
    table = pd.read_parquet(store.stage_dir(key, "element_labels") / "elements.parquet")
    from bridge_pipeline.elements.io import read_labelled

    xyz, lab = read_labelled(store.stage_dir(key, "element_labels"))
    bridge_centre = np.median(xyz[lab >= 0], axis=0)
    # An outer girder, seen from outside the bridge (an inner one is hidden by its
    # neighbours from 3 m away: the mapping rightly puts the crack on the neighbour).
    girders = table[table["type"] == "girder"]
    span = np.linalg.svd(xyz[lab >= 0][:, :2] - bridge_centre[:2], full_matrices=False)[2][0]
    side = np.array([-span[1], span[0], 0.0])
    offs = [
        float((np.median(xyz[lab == int(i)], axis=0) - bridge_centre) @ side)
        for i in girders["element_index"]
    ]
    k = int(np.argmax(np.abs(offs)))
    girder = girders.iloc[k]
    side = side * np.sign(offs[k])
    g = xyz[lab == int(girder["element_index"])]
    centre = np.median(g, axis=0)
    off = (g - centre) @ side
    face = g[off > np.percentile(off, 95)]
    p_mid = np.median(face, axis=0)
    p0 = p_mid - 0.25 * np.r_[span, 0] - [0, 0, 0.1]
    p1 = p_mid + 0.25 * np.r_[span, 0] + [0, 0, 0.1]
    cams = []
    for name, shift in (("DJI_0001", -0.4), ("DJI_0002", 0.4)):
        c = p_mid + 3.0 * side + shift * np.r_[span, 0]
        cams.append((name, _look_at(c, p_mid), c))
    _add_sparse_model(store, key, cams)
    _defect_stage(store, key, cams, p0, p1)
    return store, key, girder, (p0, p1)


def test_mapped_defects_lands_the_crack_on_its_girder(instance, tmp_path, damage_store):
    from bridge_pipeline.orchestration.assets import mapped_defects

    store, key, girder, (p0, p1) = damage_store
    result = _materialize(instance, tmp_path, [mapped_defects])
    assert result.success
    folder = store.stage_dir(key, "mapped_defects")
    table = pd.read_parquet(folder / "defects3d.parquet")
    cracks = table[table["type"] == "crack"]
    assert len(cracks) == 1, table[["defect_key", "type", "element_id", "n_views"]]
    row = cracks.iloc[0]
    assert row["element_id"] == girder["element_id"]
    assert row["n_views"] == 2
    mid = (np.asarray(p0) + np.asarray(p1)) / 2
    c = np.array([row["centroid_x_m"], row["centroid_y_m"], row["centroid_z_m"]])
    assert np.linalg.norm(c - mid) < 0.02
    assert abs(row["length_m"] - np.linalg.norm(np.asarray(p1) - p0)) < 0.05
    assert row["epsg"] == 32613
    assert abs(row["easting_m"] - (500000.0 + row["centroid_x_m"])) < 1e-6
    meta = result.asset_materializations_for_node("mapped_defects")[0].metadata
    assert meta["defects"].value == 1
    summary = json.loads((folder / "mapping.json").read_text())
    assert summary["cloud_source"] == "element_labels"
    assert summary["width_calibration"] == {
        "applied": False,
        "why": "no crack_gauges.csv in the upload",
    }
    assert meta["width_method"].value == "mask"
    checks = {c.check_name: c for c in result.get_asset_check_evaluations()}
    assert checks["width_calibration"].passed


def test_a_broken_gauge_file_does_not_stop_mask_widths(instance, tmp_path, damage_store):
    from bridge_pipeline.orchestration.assets import mapped_defects

    store, key, _, _ = damage_store
    upload = store.stage_dir(key, "flight_images")
    upload.mkdir(parents=True, exist_ok=True)
    (upload / "crack_gauges.csv").write_text("image,width_mm\nDJI_0001.JPG,0.3\n")
    result = _materialize(instance, tmp_path, [mapped_defects])
    assert result.success
    summary = json.loads((store.stage_dir(key, "mapped_defects") / "mapping.json").read_text())
    why = summary["width_calibration"]["why"]
    assert why.startswith("crack_gauges.csv not read") and "missing column(s) x_px, y_px" in why


def test_damage_cubes_and_exports_from_the_mapped_crack(instance, tmp_path, damage_store):
    import ifcopenshell

    store, key, girder, _ = damage_store
    result = _materialize(
        instance,
        tmp_path,
        _record_assets(),
    )
    assert result.success
    cubes = pd.read_parquet(store.stage_dir(key, "damage_cubes") / "damage_cubes.parquet")
    assert len(cubes) == 1
    cube = cubes.iloc[0]
    checks = {c.check_name: c for c in result.get_asset_check_evaluations()}
    assert checks["defects_on_elements"].passed and checks["crack_widths_plausible"].passed
    assert checks["defects_on_elements"].description.startswith("1 of 1 defects lie on")
    assert cube["status"] == "baseline" and cube["aashto_defect"] == 1130
    assert cube["component"] == girder["name"] and cube["aashto_element"] == 110
    assert cube["condition_state"] in (1, 2, 3)
    assert cube["original_image"].startswith("flight_images/images/DJI_000")
    cond = pd.read_parquet(store.stage_dir(key, "damage_cubes") / "element_conditions.parquet")
    el = cond[(cond["element_id"] == girder["element_id"]) & cond["aashto_defect"].isna()].iloc[0]
    total = el[["cs1_quantity", "cs2_quantity", "cs3_quantity", "cs4_quantity"]].sum()
    assert abs(total - el["total_quantity"]) < 1e-6
    ifc_file = next(store.stage_dir(key, "ifc_export").glob("*.ifc"))
    model = ifcopenshell.open(str(ifc_file))
    features = model.by_type("IfcSurfaceFeature")
    assert len(features) == 1 and features[0].PredefinedType == "DEFECT"
    csv = (store.stage_dir(key, "revit_csv") / "damage_cubes_revit.csv").read_text()
    assert cube["defect_uid"] in csv
    gpkg = next(store.stage_dir(key, "gis_layers").glob("*.gpkg"))
    assert gpkg.read_bytes()[:16].startswith(b"SQLite format 3")
    report = store.stage_dir(key, "inspection_report")
    page = (report / "index.html").read_text()
    assert cube["defect_uid"] in page and "../ifc_export/" in page
    assert (report / "viewer.html").stat().st_size > 10_000
    assert cube["linked_report"] == "inspection_report/index.html"


def test_uncalibrated_photometric_widths_warn(instance, tmp_path, damage_store):
    from bridge_pipeline.orchestration.assets import mapped_defects

    result = _materialize(
        instance,
        tmp_path,
        [mapped_defects],
        run_config={"ops": {"mapped_defects": {"config": {"preset": "photometric"}}}},
    )
    assert result.success
    checks = {c.check_name: c for c in result.get_asset_check_evaluations()}
    check = checks["width_calibration"]
    assert not check.passed
    assert "crack_gauges.csv" in check.description
    # this store has no photos: the widths say so
    meta = result.asset_materializations_for_node("mapped_defects")[0].metadata
    assert meta["width_method"].value == "photometric (2 photos not found: mask widths there)"


def test_the_crack_both_photos_show_is_confirmed_by_both(instance, tmp_path, damage_store):
    from bridge_pipeline.orchestration.assets import mapped_defects

    store, key, _, _ = damage_store
    assert _materialize(instance, tmp_path, [mapped_defects]).success
    folder = store.stage_dir(key, "mapped_defects")
    row = pd.read_parquet(folder / "defects3d.parquet").iloc[0]
    assert (row["views_looking"], row["views_detecting"]) == (2, 2)
    assert pd.read_parquet(folder / "candidates.parquet").empty
    summary = json.loads((folder / "mapping.json").read_text())
    assert summary["confirmation"]["confirmed"] == 1 and summary["candidates"] == 0


def test_a_crack_one_of_two_photos_shows_is_a_candidate_not_in_the_record(
    instance, tmp_path, damage_store
):

    store, key, _, (p0, p1) = damage_store
    # Rewrite the defect stage: the same two photos, the crack marked in the first only
    # (the second sees the same spot as closely and marks nothing there).
    rows = _defect_stage(store, key, _cams(store, key)[:1], p0, p1)
    with store.write_stage(key, "defect_masks") as out:
        from bridge_pipeline.defects.stage import write_defect_table, write_mask_png

        (out / "masks").mkdir()
        write_mask_png(out / "masks" / "DJI_0001.png", _mask_of(store, key))
        write_mask_png(out / "masks" / "DJI_0002.png", np.zeros((H, W), np.uint8))
        write_defect_table(out / "defects.parquet", rows)
    result = _materialize(
        instance,
        tmp_path,
        _record_assets(),
    )
    assert result.success
    folder = store.stage_dir(key, "mapped_defects")
    assert pd.read_parquet(folder / "defects3d.parquet").empty
    (cand,) = pd.read_parquet(folder / "candidates.parquet").to_dict("records")
    assert cand["defect_key"] == "C0001" and cand["type"] == "crack"
    assert (cand["views_looking"], cand["views_detecting"]) == (2, 1)
    assert cand["confirm_reason"].startswith("detected in 1 photo(s), 2 needed")
    # Nothing of it in the record: cubes, condition states, exports.
    cubes = pd.read_parquet(store.stage_dir(key, "damage_cubes") / "damage_cubes.parquet")
    assert cubes.empty
    cond = pd.read_parquet(store.stage_dir(key, "damage_cubes") / "element_conditions.parquet")
    assert (cond[["cs2_quantity", "cs3_quantity", "cs4_quantity"]].fillna(0) == 0).all().all()
    csv = (store.stage_dir(key, "revit_csv") / "damage_cubes_revit.csv").read_text()
    assert "C0001" not in csv
    page = (store.stage_dir(key, "inspection_report") / "index.html").read_text()
    assert "1 unconfirmed candidates" in page and "C0001" in page
    assert "detected in 1 photo(s), 2 needed" in page


def _record_assets():
    """mapped_defects and every asset of the record after it."""
    from bridge_pipeline.orchestration.assets import (
        damage_cubes,
        gis_layers,
        ifc_export,
        inspection_report,
        mapped_defects,
        revit_csv,
    )

    return [mapped_defects, damage_cubes, ifc_export, revit_csv, gis_layers, inspection_report]


def _cams(store, key):
    """The fixture's two cameras, read back from its model."""
    import pycolmap

    rec = pycolmap.Reconstruction(store.stage_dir(key, "sparse_reconstruction") / "model")
    out = []
    for iid in sorted(rec.reg_image_ids()):
        im = rec.image(iid)
        pose = im.cam_from_world()
        r = np.asarray(pose.rotation.matrix(), float)
        c = -r.T @ np.asarray(pose.translation, float)
        out.append((im.name.rsplit(".", 1)[0], r, c))
    return out


def _mask_of(store, key):
    return cv2.imread(
        str(store.stage_dir(key, "defect_masks") / "masks" / "DJI_0001.png"), cv2.IMREAD_GRAYSCALE
    )
