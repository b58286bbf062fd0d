"""Element identification on a small synthetic bridge cloud (no rendering)."""

from __future__ import annotations

import json

import laspy
import numpy as np
import pytest

from bridge_pipeline.elements import (
    ElementsConfig,
    PreviousLabels,
    RecipeError,
    parse_recipe,
    read_labelled,
    run_elements,
    segment,
)
from bridge_pipeline.synthetic.bridges import build_scene
from bridge_pipeline.synthetic.truth import surface_points


def _cloud(family: str, seed: int = 3, density: float = 100.0):
    scene = build_scene(family, np.random.default_rng(seed))
    sp = surface_points(scene, np.random.default_rng(0), density_per_m2=density)
    return scene, sp["xyz_world_m"], sp["normal_world"].astype(float), sp["element_index"]


def _accuracy(scene, truth, labels, n_elements):
    is_bridge = np.array([e.is_bridge for e in scene.elements])[truth]
    mapped = np.full(n_elements, -2)
    for i in range(n_elements):
        m = labels == i
        if m.any():
            mapped[i] = np.bincount(truth[m]).argmax()
    pred = np.where(labels >= 0, mapped[np.maximum(labels, 0)], -1)
    return float(np.where(is_bridge, pred == truth, labels < 0).mean())


@pytest.mark.parametrize("family", ["girder", "slab"])
def test_auto_path_accuracy_and_quantities(family):
    scene, xyz, nrm, truth = _cloud(family)
    seg = segment(xyz, nrm)
    assert seg.method == "auto"
    assert _accuracy(scene, truth, seg.labels, len(seg.elements)) > 0.99
    rows = {r["type"]: r for r in seg.table}
    deck = scene.elements[0]
    true_area = sum(s.area_m2 for s in deck.surfaces if s.role == "top")
    got = rows["deck" if family == "girder" else "slab"]["quantity_metric"]
    assert got == pytest.approx(true_area, rel=0.03)
    rail = next(e for e in scene.elements if e.type == "railing")
    assert rows["railing"]["quantity_metric"] == pytest.approx(rail.length_m, rel=0.03)


def _piers(elements) -> set[str]:
    return {e.element_id.split("-")[1] for e in elements if e.element_id.startswith("pier-")}


def test_points_in_front_of_an_abutment_face_are_not_a_pier():
    """A dense cloud shows an abutment's face a little off (or its footing): a band of
    points just in front of it must not become a pier of its own."""
    scene, xyz, nrm, truth = _cloud("girder")
    clean = segment(xyz, nrm)
    ab = next(i for i, e in enumerate(scene.elements) if e.element_id == "abutment-1")
    face = (truth == ab) & (np.abs(nrm[:, 2]) < 0.2)
    ghost = xyz[face] + 0.3 * nrm[face]  # 0.3 m in front of the face, towards the span
    noisy = segment(np.vstack([xyz, ghost]), np.vstack([nrm, nrm[face]]))
    assert face.sum() > 100
    assert _piers(clean.elements) == _piers(scene.elements)
    assert _piers(noisy.elements) == _piers(clean.elements)


def test_piers_stand_out_of_points_scattered_along_the_whole_span():
    """A dense cloud fills the band under the girders with scattered points from one
    abutment to the other (webs seen from the side, vegetation, noise); the piers must
    still be found, as the much denser parts of it (before: one run, no pier). In the
    pipeline's own clouds a pier holds 50-500 x the scattered points' density per 0.1 m
    of the axis; here about 15 x."""
    scene, xyz, nrm, _ = _cloud("girder")
    lay = scene.layout
    rng = np.random.default_rng(1)
    n = 4000
    xb = rng.uniform(lay["x0_m"], lay["x1_m"], n)  # bridge frame: x along the axis
    yb = rng.uniform(-lay["half_width_m"], lay["half_width_m"], n)
    zb = rng.uniform(1.0, lay["z_soffit_m"] - 0.3, n)
    scatter = scene.to_world(np.column_stack([xb, yb, zb]))
    seg = segment(np.vstack([xyz, scatter]), np.vstack([nrm, np.tile([1.0, 0, 0], (n, 1))]))
    assert _piers(seg.elements) == _piers(scene.elements) == {"1"}


def test_girders_seen_only_from_the_sides_are_girders_not_a_slab():
    """A flight that never reconstructs the girder bottoms (side passes only) still shows
    the exterior girders' outer faces under the deck edges: the bridge is a girder bridge,
    with its two exterior girders named (before: a "Slab" and no girder)."""
    scene, xyz, nrm, truth = _cloud("girder")
    lay = scene.layout
    xb = scene.to_bridge(xyz)
    below = xb[:, 2] < lay["z_top_m"] - 0.4  # under the deck slab
    gone = below & (nrm[:, 2] < -0.5)  # every down-facing face under it
    types = {i for i, e in enumerate(scene.elements) if e.type == "girder"}
    interior = np.isin(truth, list(types)) & (np.abs(xb[:, 1]) < max(lay["girder_y_m"]) - 0.3)
    keep = ~gone & ~interior
    seg = segment(xyz[keep], nrm[keep])
    deck = next(r for r in seg.table if r["element_id"] == "deck")
    assert deck["type"] == "deck"
    girders = sorted(e.element_id for e in seg.elements if e.type == "girder")
    spans = int(lay.get("n_spans", len(lay["pier_x_m"]) + 1))
    assert {g.rsplit("-", 1)[1] for g in girders} == {"g1", "g2"} and len(girders) == 2 * spans
    # each named girder is a true exterior girder
    for i, e in enumerate(seg.elements):
        if e.type == "girder":
            votes = np.bincount(truth[keep][seg.labels == i])
            assert scene.elements[int(votes.argmax())].type == "girder"


@pytest.mark.parametrize(
    ("recipe", "match"),
    [
        ({"steps": [{"op": "kmeans", "k": 2}]}, r"steps\[0\]: unknown step 'kmeans'"),
        ({"steps": [{"op": "gmm", "name": "p", "k": 0}]}, r"steps\[0\] \(gmm 'p'\): k must"),
        ({"steps": [{"op": "gmm", "k": 2, "on": "deck"}]}, r"on='deck' names no cluster"),
        (
            {"steps": [{"op": "gmm", "name": "p", "k": 2}], "labels": {"q.0": {"type": "deck"}}},
            r"labels\['q.0'\]: no step makes",
        ),
        ("steps: [", "not valid YAML"),
    ],
)
def test_recipe_errors_name_the_entry(recipe, match):
    with pytest.raises(RecipeError, match=match):
        parse_recipe(recipe)


def test_recipe_runtime_errors():
    _, xyz, nrm, _ = _cloud("girder", density=5.0)
    far = parse_recipe(
        {"steps": [{"op": "normal_region", "name": "deck", "seed_xyz": [500, 0, 0]}]}
    )
    with pytest.raises(RecipeError, match=r"steps\[0\] \(normal_region 'deck'\): seed_xyz"):
        segment(xyz, nrm, recipe=far)
    big = parse_recipe({"steps": [{"op": "gmm", "name": "p", "k": len(xyz) + 1}]})
    with pytest.raises(RecipeError, match=r"steps\[0\] \(gmm 'p'\): k=\d+ is larger"):
        segment(xyz, nrm, recipe=big)


def test_normal_region_seed_taken_by_an_earlier_step_is_an_error():
    # two flat patches 3 m apart; the second step's click lies on the first patch, which
    # the first step took: growing from the nearest free point (on the other patch)
    # would label a surface the person never clicked
    g = np.stack(np.meshgrid(np.arange(0, 2, 0.1), np.arange(0, 2, 0.1)), -1).reshape(-1, 2)
    xyz = np.concatenate(
        [np.c_[g, np.zeros(len(g))], np.c_[g + np.array([5.0, 0.0]), np.full(len(g), 3)]]
    )
    nrm = np.tile([0.0, 0.0, 1.0], (len(xyz), 1))
    ok = parse_recipe(
        {
            "steps": [
                {"op": "normal_region", "name": "a", "seed_xyz": [1, 1, 0]},
                {"op": "normal_region", "name": "b", "seed_xyz": [6, 1, 3]},
            ],
            "labels": {"a": {"type": "deck"}, "b": {"type": "slab"}},
        }
    )
    seg = segment(xyz, nrm, recipe=ok)
    assert (seg.labels[: len(g)] == 0).all() and (seg.labels[len(g) :] == 1).all()
    twice = parse_recipe(
        {
            "steps": [
                {"op": "normal_region", "name": "a", "seed_xyz": [1, 1, 0]},
                {"op": "normal_region", "name": "b", "seed_xyz": [1.5, 1, 0]},
            ],
            "labels": {"a": {"type": "deck"}, "b": {"type": "slab"}},
        }
    )
    with pytest.raises(RecipeError, match=r"steps\[1\] \(normal_region 'b'\).*cluster 'a'"):
        segment(xyz, nrm, recipe=twice)


def test_recipe_path_runs_and_names_clusters():
    _, xyz, nrm, _ = _cloud("girder", density=30.0)
    top = xyz[np.argmax(xyz[:, 2] * (nrm[:, 2] > 0.9) * (np.abs(xyz[:, :2]).sum(1) < 3))]
    r = parse_recipe(
        {
            "steps": [
                {"op": "normal_region", "name": "deck", "seed_xyz": top.tolist(), "radius_m": 0.5},
                {"op": "gmm", "name": "part", "k": 2, "covariance_type": "full"},
                {"op": "agglomerative", "name": "sup", "on": "part.0", "n": 3},
            ],
            "labels": {"deck": {"element_id": "deck", "name": "Deck", "type": "deck"}},
        }
    )
    seg = segment(xyz, nrm, recipe=r, config=ElementsConfig(max_fit_points=2000))
    assert seg.method == "recipe" and [e.element_id for e in seg.elements] == ["deck"]
    assert (seg.labels == 0).sum() > 0.1 * len(xyz)


def test_carry_over_keeps_ids(tmp_path):
    _, xyz, nrm, _ = _cloud("girder")
    first = segment(xyz, nrm)
    prev = PreviousLabels(xyz=xyz + 0.01, labels=first.labels, elements=first.elements)
    again = segment(xyz, nrm, previous=prev)
    assert again.carry_over_share == pytest.approx(1.0)
    assert [e.element_id for e in again.elements] == [e.element_id for e in first.elements]
    assert (again.labels == first.labels).mean() > 0.999
    half = xyz[:, 0] < 0
    part = PreviousLabels(xyz=xyz[half], labels=first.labels[half], elements=first.elements)
    assert segment(xyz, nrm, previous=part).carry_over_share == pytest.approx(half.mean(), abs=0.02)


def _write_cloud(folder, xyz, nrm):
    import open3d as o3d

    folder.mkdir(parents=True)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pcd.normals = o3d.utility.Vector3dVector(nrm)
    pcd.colors = o3d.utility.Vector3dVector(np.full_like(xyz, 0.5))
    o3d.io.write_point_cloud(str(folder / "cloud_local.ply"), pcd)


def test_run_elements_outputs(tmp_path):
    _, xyz, nrm, _ = _cloud("girder")
    _write_cloud(tmp_path / "cloud", xyz, nrm)
    sparse = tmp_path / "sparse"
    sparse.mkdir()
    geo = {
        "georeferenced": True,
        "epsg": 32613,
        "crs_wkt": __import__("pyproj").CRS.from_epsg(32613).to_wkt(),
        "origin_crs_m": [500000.0, 4400000.0, 1500.0],
    }
    (sparse / "georeference.json").write_text(json.dumps(geo))
    out = tmp_path / "out"
    res = run_elements(tmp_path / "cloud", sparse, out)
    names = {p.name for p in out.iterdir()}
    assert not [n for n in names if n.startswith(".partial-")]
    assert set(res.summary["files"].values()) <= names and "elements.json" in names
    las = laspy.read(out / "labelled.las")
    assert las.header.parse_crs().to_epsg() == 32613
    assert np.asarray(las.x).min() > 499000
    assert set(np.unique(las.classification)) >= {17}
    _, lab2 = read_labelled(out)
    assert np.array_equal(np.asarray(las.element_id), lab2)
    # and compressed (lazrs is a dependency): the same points, classes and element ids
    laz = laspy.read(out / "labelled.laz")
    assert laz.header.are_points_compressed and res.summary["files"]["laz"] == "labelled.laz"
    assert np.array_equal(np.asarray(laz.X), np.asarray(las.X))
    assert np.array_equal(np.asarray(laz.classification), np.asarray(las.classification))
    assert np.array_equal(np.asarray(laz.element_id), lab2)
    assert res.summary["method"] == "auto"
    # the element table is written in the contract's columns and order
    from bridge_pipeline.core.contracts import ELEMENTS

    table = ELEMENTS.read(out / "elements.parquet")
    assert tuple(table.columns) == ELEMENTS.columns and len(table) == len(res.table)
    assert tuple(__import__("pandas").read_csv(out / "elements.csv").columns) == ELEMENTS.columns
    # an edited recipe file wins and its hash goes into the summary
    (tmp_path / "elements.yaml").write_text(
        "steps:\n  - {op: gmm, name: part, k: 2}\nlabels:\n  part.0: {type: deck}\n"
    )
    res2 = run_elements(
        tmp_path / "cloud", sparse, tmp_path / "out2", recipe_path=tmp_path / "elements.yaml"
    )
    assert res2.summary["method"] == "recipe" and len(res2.summary["recipe_hash"]) == 16


RECIPE_A = """
steps:
  - {op: normal_region, name: deck, seed_xyz: [0.0, 0.0, 5.85], angle_deg: 10}
labels:
  deck: {element_id: deck, name: Deck, type: deck}
"""


def test_recipe_change_says_when_the_labels_no_longer_match_the_file(tmp_path):
    from bridge_pipeline.core.layout import ElementsLayout
    from bridge_pipeline.elements import parse_recipe, recipe_change

    out, recipe = tmp_path / "element_labels", tmp_path / "elements.yaml"
    out.mkdir()

    def labelled(source, rhash):
        summary = {"recipe_source": source, "recipe_hash": rhash}
        ElementsLayout(out).summary.write_text(json.dumps(summary))

    assert recipe_change(tmp_path / "never", recipe) is None  # never labelled
    labelled(None, None)  # automatic labels, no file
    assert recipe_change(out, recipe) is None
    recipe.write_text(RECIPE_A)
    assert "written since" in recipe_change(out, recipe)
    labelled(str(recipe), parse_recipe(RECIPE_A).hash)
    assert recipe_change(out, recipe) is None
    recipe.write_text("# checked by R. Lee\n" + RECIPE_A + "\n\n")  # same recipe
    assert recipe_change(out, recipe) is None
    recipe.write_text(RECIPE_A.replace("angle_deg: 10", "angle_deg: 12"))
    assert "edited since" in recipe_change(out, recipe)
    recipe.write_text("steps: [{op: kmeans}]")
    assert "no longer parses" in recipe_change(out, recipe)
    recipe.unlink()
    assert "removed since" in recipe_change(out, recipe)
    labelled("override", "abc")  # the launchpad's recipe does not read the file
    recipe.write_text(RECIPE_A)
    assert recipe_change(out, recipe) is None


def test_a_flight_over_terrain_finds_no_bridge_and_says_why(tmp_path):
    """A car park on a slope with a kerb and a parked van: no deck over a soffit."""
    from bridge_pipeline.elements.io import no_bridge_reason

    rng = np.random.default_rng(5)
    xy = rng.uniform(-20, 20, (40000, 2))
    z = 0.08 * xy[:, 0] + rng.normal(0, 0.01, len(xy))  # 8 % slope: 3 m of relief
    van = rng.uniform([-2, -1, 0], [2, 1, 2.2], (3000, 3))
    van[:, 2] = 2.2 + 0.08 * van[:, 0]  # its roof, up-facing, 2.2 m above the ground
    xyz = np.concatenate([np.column_stack([xy, z]), van])
    nrm = np.tile([0.0, 0.0, 1.0], (len(xyz), 1))
    _write_cloud(tmp_path / "cloud", xyz, nrm)
    out = tmp_path / "out"
    res = run_elements(tmp_path / "cloud", None, out)
    assert res.summary["bridge_found"] is False and res.summary["element_count"] == 0
    assert res.summary["method"] == "none"
    reason = no_bridge_reason(out)
    assert reason.startswith("no bridge found in the point cloud: ")
    _, labels = read_labelled(out)
    assert (labels == -1).all() and len(labels) == len(xyz)
    table = __import__("pandas").read_parquet(out / "elements.parquet")
    assert table.empty and {"element_index", "element_id", "aashto_element"} <= set(table)
    from bridge_pipeline.core.contracts import ELEMENTS

    assert tuple(table.columns) == ELEMENTS.columns  # an empty table follows the contract too
    assert table["bbox_min_x_m"].dtype == float and table["point_count"].dtype == "int64"


def test_a_bridge_cloud_is_a_bridge(tmp_path):
    from bridge_pipeline.core.layout import CloudLayout, ElementsLayout
    from bridge_pipeline.elements.io import no_bridge_reason, read_inspection_cloud

    _, xyz, nrm, _ = _cloud("slab")
    _write_cloud(tmp_path / "cloud", xyz, nrm)
    # the entry point takes the stages' layouts as well as their folders
    out = ElementsLayout(tmp_path / "out")
    res = run_elements(CloudLayout(tmp_path / "cloud"), None, out)
    assert res.out_dir == out.dir and res.files["las"] == out.las
    assert res.summary["bridge_found"] is True and res.summary["no_bridge_reason"] is None
    assert no_bridge_reason(tmp_path / "out") is None and no_bridge_reason(None) is None
    assert no_bridge_reason(out) is None
    cloud = read_inspection_cloud(out, CloudLayout(tmp_path / "cloud"))
    assert cloud.source == "element_labels" and len(cloud.xyz) == len(xyz)
    assert list(cloud.elements["element_id"]) == [r["element_id"] for r in res.table]
    plain = read_inspection_cloud(None, tmp_path / "cloud")
    assert plain.source == "georeferenced_cloud" and (plain.element_index == -1).all()
