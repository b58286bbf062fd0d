"""write_report: header, element condition record, growth, worst defects, links, escaping."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from bridge_pipeline.report import make_thumbnail, worst_defects, write_report
from bridge_pipeline_tests.report.make import HOSTILE


def report(tmp_path, s, **kw):
    kw.setdefault("bridge_id", "B1")
    kw.setdefault("inspection_date", "2024-05-01")
    return write_report(
        tmp_path / "report" / "index.html", cubes=s.cubes, conditions=s.conditions, **kw
    )


def section(page: str, sid: str) -> str:
    m = re.search(rf'<section id="{sid}">(.*?)</section>', page, re.S)
    assert m, sid
    return m.group(1)


def rows(html_table: str) -> list[list[str]]:
    out = []
    for tr in re.findall(r"<tr[^>]*>(.*?)</tr>", html_table, re.S):
        cells = re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", tr, re.S)
        out.append([re.sub(r"<[^>]+>", " ", c).split() for c in cells])
    return [[" ".join(c) for c in r] for r in out]


@pytest.fixture
def overlay(tmp_path):
    img = np.zeros((600, 800, 3), np.uint8)
    cv2.circle(img, (400, 300), 100, (0, 0, 255), -1)
    path = tmp_path / "DJI_0004.jpg"
    cv2.imwrite(str(path), img)
    return path


def test_report_is_offline_and_escaped(tmp_path, inspection, overlay):
    page = report(
        tmp_path,
        inspection,
        thumbnails={"B1-D0001": overlay},
        viewer_href="viewer.html",
        files={"Damage cubes (CSV)": "../damage_cubes/damage_cubes.csv"},
    ).read_text(encoding="utf-8")
    assert not re.search(r"https?://", page, re.I)
    assert "<script" not in page and HOSTILE not in page
    assert "Girder &lt;script&gt;alert(1)&lt;/script&gt; &quot;1&quot; &amp; co" in page
    assert re.findall(r'<img src="([^"]{0,23})', page) == ["data:image/jpeg;base64,"]
    links = re.findall(r'<a href="([^"]*)">', page)
    assert links == ["viewer.html", "../damage_cubes/damage_cubes.csv"]
    assert [p.name for p in (tmp_path / "report").iterdir()] == ["index.html"]


def test_header(tmp_path, inspection):
    page = report(tmp_path, inspection).read_text(encoding="utf-8")
    head = dict(r for r in rows(page.split("</header>")[0]) if len(r) == 2)
    assert head["Bridge"] == "B1" and head["Inspection date"] == "2024-05-01"
    assert head["Previous inspection"] == "2023-05-01"  # from the cubes
    assert head["Coordinate reference"] == "EPSG:32633 (WGS 84 / UTM zone 33N)"
    assert head["Defects"] == "4 (2 crack, 1 spall, 1 other)"
    assert head["By condition state"] == "CS1 0 CS2 2 CS3 2 CS4 0"


def test_element_condition_table(tmp_path, inspection):
    page = report(tmp_path, inspection).read_text(encoding="utf-8")
    table = rows(section(page, "conditions"))
    assert table[0] == [
        "EN / defect",
        "Element",
        "Total qty",
        "Unit",
        "CS1",
        "CS2",
        "CS3",
        "CS4",
        "Defects",
    ]
    body = table[1:]
    # each element row, then its element-defect rows (defect numbers in order)
    assert [r[0] for r in body] == ["12", "1120", "1130", "110", "1130", "205", "1080"]
    cond = inspection.conditions
    deck = cond[(cond["element_id"] == "D1") & cond["aashto_defect"].isna()].iloc[0]
    assert body[0][2] == f"{deck['total_quantity']:,.1f}" and body[0][3] == "sq ft"
    pct = deck["cs1_quantity"] / deck["total_quantity"] * 100
    assert body[0][4] == f"{deck['cs1_quantity']:,.1f} {pct:.1f} %"
    column = body[5]
    assert column[1:4] == ["Pier 1 column 1", "1", "each"]
    assert column[6] == "1 100.0 %"  # the column is in CS3 (spall over 6 in)


def test_growth(tmp_path, inspection):
    page = report(tmp_path, inspection).read_text(encoding="utf-8")
    growth = section(page, "growth")
    text = re.sub(r"<[^>]+>", " ", growth)
    assert re.search(r"1\s+grown\s+2\s+new\s+1\s+unchanged\s+since 2023-05-01", text)
    grown = rows(growth.split("<h3>Grown defects</h3>")[1].split("<h3>")[0])
    assert len(grown) == 2
    uid, _, _, cs, length, d_length, width, d_width = grown[1][:8]
    assert (uid, cs, length, d_length, width, d_width) == (
        "B1-D0001",
        "CS2",
        "0.50",
        "+0.15",
        "0.35",
        "+0.00",
    )
    new = rows(growth.split("<h3>New defects</h3>")[1])
    assert [r[0] for r in new[1:]] == ["B1-D0004", "B1-D0005"]


def test_baseline(tmp_path, inspection):
    prev = inspection.previous
    page = write_report(
        tmp_path / "b.html",
        bridge_id="B1",
        inspection_date="2023-05-01",
        cubes=prev.cubes,
        conditions=prev.conditions,
    ).read_text(encoding="utf-8")
    assert "Baseline inspection" in section(page, "growth")
    assert "none (baseline)" in page


def test_worst_defects_order_and_cards(tmp_path, inspection, overlay):
    worst = worst_defects(inspection.cubes)
    # CS3 first (the wide crack before the spall: widest, then largest), then CS2
    assert worst["defect_uid"].tolist() == ["B1-D0002", "B1-D0004", "B1-D0001", "B1-D0005"]
    assert worst_defects(inspection.cubes, n=2)["defect_uid"].tolist() == ["B1-D0002", "B1-D0004"]
    page = report(
        tmp_path,
        inspection,
        thumbnails={"B1-D0001": overlay, "B1-D0004": tmp_path / "missing.jpg"},
        max_worst=3,
    ).read_text(encoding="utf-8")
    cards = re.findall(r'<div class="card">(.*?)</div>', section(page, "worst"), re.S)
    assert len(cards) == 3
    assert "Image not readable: missing.jpg" in cards[1]
    assert cards[2].startswith('<img src="data:image/jpeg;base64,')
    assert "All 4 defects" in page


@pytest.mark.parametrize(
    "href", ["https://example.org/x", "javascript:alert(1)", "//host/x", "C:\\x.csv", ""]
)
def test_links_must_be_relative(tmp_path, inspection, href):
    with pytest.raises(ValueError, match="not a relative path"):
        report(tmp_path, inspection, files={"x": href})


def test_missing_columns(tmp_path, inspection):
    with pytest.raises(ValueError, match="cs2_quantity"):
        write_report(
            tmp_path / "x.html",
            bridge_id="B1",
            inspection_date="2024-05-01",
            cubes=inspection.cubes,
            conditions=inspection.conditions.drop(columns=["cs2_quantity"]),
        )


def test_make_thumbnail(tmp_path, overlay):
    out = make_thumbnail(overlay, tmp_path / "t.jpg", bbox_px=(300, 200, 500, 400))
    img = cv2.imread(str(out))
    assert img.shape == (300, 300, 3)  # box 200 px + 25 % margin each side
    assert img[150, 150, 2] > 200  # the red disc in the middle
    small = cv2.imread(str(make_thumbnail(overlay, tmp_path / "w.jpg", size_px=200)))
    assert small.shape == (150, 200, 3)
    c = cv2.imread(str(make_thumbnail(overlay, tmp_path / "c.jpg", centre_px=(10, 10))))
    assert c.shape == (266, 266, 3)  # clipped at the corner
    # a thin 15 x 77 px box: shown with the surface around it, at most 2:1, inside the photo
    thin = cv2.imread(str(make_thumbnail(overlay, tmp_path / "s.jpg", bbox_px=(700, 10, 715, 87))))
    assert thin.shape == (256, 256, 3)
    long = make_thumbnail(overlay, tmp_path / "l.jpg", bbox_px=(10, 290, 790, 300), size_px=800)
    h, w = cv2.imread(str(long)).shape[:2]
    assert w == 800 and 400 <= h <= 600  # 1170 x 585 with the margins, clipped to the photo
    with pytest.raises(ValueError, match="cannot read"):
        make_thumbnail(tmp_path / "nope.jpg", tmp_path / "n.jpg")
    with pytest.raises(ValueError, match="outside"):
        make_thumbnail(overlay, tmp_path / "o.jpg", bbox_px=(900, 900, 950, 950))


def test_a_flight_with_no_bridge_says_so_at_the_top(tmp_path, inspection):
    why = "no bridge found in the point cloud: no deck soffit found <under> it"
    page = write_report(
        tmp_path / "nb.html", bridge_id="B1", inspection_date="2024-05-01",
        cubes=inspection.cubes.iloc[:0], conditions=inspection.conditions.iloc[:0],
        no_bridge=why,
    ).read_text()  # fmt: skip
    head = page.split("</header>")[0]
    assert 'id="no-bridge"' in head and "No bridge found in this flight." in head
    assert "no deck soffit found &lt;under&gt; it" in head and "<under>" not in page
    escaped = why.replace("<", "&lt;").replace(">", "&gt;")
    assert ["Bridge elements", f"none: {escaped}"] in rows(head)
    assert 'id="no-bridge"' not in report(tmp_path, inspection).read_text()


def test_the_title_names_the_bridge_and_falls_back_to_its_id(tmp_path, inspection):
    page = report(tmp_path, inspection, bridge_name="Main Street over Red River").read_text()
    title = "Bridge Main Street over Red River: inspection 2024-05-01"
    assert f"<title>{title}</title>" in page and f"<h1>{title}</h1>" in page
    head = dict(r for r in rows(page.split("</header>")[0]) if len(r) == 2)
    assert head["Bridge"] == "B1"  # the header keeps the bridge id
    plain = write_report(
        tmp_path / "plain.html",
        bridge_id="B1",
        inspection_date="2024-05-01",
        cubes=inspection.cubes,
        conditions=inspection.conditions,
    ).read_text()
    assert "<title>Bridge B1: inspection 2024-05-01</title>" in plain
    assert plain == report(tmp_path, inspection, bridge_name=None).read_text()


def _photo_table(images: list[str]):
    """A defect table (the DEFECTS contract) with one 40 x 30 px box per photo."""
    import pandas as pd

    from bridge_pipeline.core.contracts import DEFECTS

    rows = []
    for image in images:
        row = {c: 0 for c in DEFECTS.columns}
        row.update(image=image, defect_id=1, type="crack", contour_xy_px=[[0, 0]])
        row.update(bbox_x_px=380, bbox_y_px=285, bbox_w_px=40, bbox_h_px=30)
        rows.append(row)
    return pd.DataFrame(rows, columns=list(DEFECTS.columns))


def test_run_report_reads_the_stages_through_their_layouts(tmp_path, inspection):
    import open3d as o3d
    import pandas as pd

    from bridge_pipeline.core.layout import InspectionLayout, PhotoId
    from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
    from bridge_pipeline.report import export_links, run_report

    store = LocalArtifactStore(tmp_path / "store")
    lay = InspectionLayout(store, InspectionKey("B1", "2024-05-01"))
    # the cloud (no element labels), the export files, and overlays of photos in folders
    lay.cloud.dir.mkdir(parents=True)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(inspection.xyz))
    pcd.colors = o3d.utility.Vector3dVector(inspection.rgb / 255.0)
    o3d.io.write_point_cloud(str(lay.cloud.local_ply), pcd)
    for path in (lay.cubes.csv, lay.ifc.ifc(lay.key), lay.gis.gpkg(lay.key)):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("x")
    worst = worst_defects(inspection.cubes)["defect_key"].tolist()
    photos = [PhotoId(f"flight{i % 2}/DJI_0001.JPG") for i in range(len(worst))]
    lay.defects.overlays_dir.mkdir(parents=True)
    img = np.zeros((600, 800, 3), np.uint8)
    for photo in photos[:2]:  # the same file name in two folders: two overlays
        cv2.imwrite(str(lay.defects.overlay(photo)), img)
    _photo_table([p.name for p in photos[:2]]).to_parquet(lay.defects.table)
    mapped = pd.DataFrame(
        {
            "defect_key": worst,
            "best_image": [p.name for p in photos],
            "best_image_defect_id": [1] * len(worst),
        }
    )
    links = export_links(lay)
    assert links == export_links(lay.dir)  # the inspection's folder works too
    assert links == {
        "Damage cubes (CSV)": "../damage_cubes/damage_cubes.csv",
        "IFC 4.3 model": "../ifc_export/B1_2024-05-01.ifc",
        "GeoPackage": "../gis_layers/B1_2024-05-01.gpkg",
    }
    res = run_report(
        lay.report,
        bridge_id="B1",
        inspection_date="2024-05-01",
        cubes=inspection.cubes,
        conditions=inspection.conditions,
        mapped=mapped,
        defects_dir=lay.defects,
        cloud_dir=lay.cloud,
        files=links,
        bridge_name="Main Street over Red River",
    )
    assert res.report == lay.report.index and res.viewer == lay.report.viewer
    assert res.points == len(inspection.xyz)
    # every defect whose best photo has an overlay got a thumbnail (both folders' photos)
    assert res.thumbnails == len(worst)
    assert len(list(lay.report.thumbnails_dir.iterdir())) == len(worst)
    page = lay.report.index.read_text(encoding="utf-8")
    assert "<title>Bridge Main Street over Red River: inspection 2024-05-01</title>" in page
    assert re.findall(r'<a href="([^"]*)">', page) == ["viewer.html", *links.values()]
