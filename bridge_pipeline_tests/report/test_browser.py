"""The viewer and the report in a real browser (Playwright driving Debian's Chromium).

Needs ``pip install playwright==1.66.0`` and ``apt-get install chromium``; skipped with
the reason otherwise (``playwright install`` cannot download browsers here). WebGL runs
on SwiftShader, Chromium's CPU renderer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bridge_pipeline.report import write_report, write_viewer
from bridge_pipeline_tests.report.make import HOSTILE, HOSTILE_COMMENT

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--no-sandbox",
    "--disable-background-networking",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
BACKGROUND = np.array([43, 36, 32])  # the viewer's background, BGR

sync_api = pytest.importorskip(
    "playwright.sync_api", reason="playwright is not installed (pip install playwright==1.66.0)"
)
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not CHROMIUM.exists(),
        reason=f"{CHROMIUM} not found (apt-get install chromium); "
        "playwright's own browsers cannot be downloaded here",
    ),
]


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


@pytest.fixture
def open_page(browser):
    """Open a file in a fresh page; returns (page, problems) with console errors and alerts."""
    pages = []

    def _open(path: Path):
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        problems: list[str] = []
        page.on("console", lambda m: m.type == "error" and problems.append(m.text))
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        page.on("dialog", lambda d: (problems.append(f"dialog: {d.message}"), d.dismiss()))
        page.on("request", lambda r: r.url.startswith("file:") or problems.append(r.url))
        page.goto(path.as_uri())
        pages.append(page)
        return page, problems

    yield _open
    for page in pages:
        page.close()


@pytest.fixture
def viewer_file(tmp_path, inspection):
    s = inspection
    return write_viewer(
        tmp_path / "viewer.html",
        points_xyz_local=s.xyz,
        point_element_index=s.labels,
        elements=s.elements,
        cubes=s.cubes,
        previous_cubes=s.previous.cubes,
        points_rgb=s.rgb,
        title=f"B1 {HOSTILE}",
    )


def _ready(page):
    page.wait_for_function(
        "window.bpViewer && window.bpViewer.ready && window.bpViewer.frames > 0", timeout=15000
    )


def _canvas_pixels(page) -> np.ndarray:
    import cv2

    png = page.locator("#bp-canvas").screenshot()
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)


def test_viewer_draws_the_cloud_and_the_cubes(open_page, viewer_file):
    page, problems = open_page(viewer_file)
    _ready(page)
    assert page.evaluate("window.bpViewer.webgl") is True
    assert page.evaluate("[bpViewer.cubeCount, bpViewer.previousCount, bpViewer.pointCount]") == [
        4,
        3,
        340,
    ]
    img = _canvas_pixels(page)
    drawn = np.abs(img.astype(int) - BACKGROUND).sum(axis=2) > 40
    assert drawn.sum() > 300, f"canvas looks blank: {drawn.sum()} non-background pixels"
    assert img.reshape(-1, 3).std(axis=0).max() > 5
    # close to cube 1 (the CS3 crack): its orange fills part of the view
    page.evaluate("bpViewer.focus(1)")
    b, g, r = np.moveaxis(_canvas_pixels(page).astype(float), 2, 0)
    # CS3 orange (240, 127, 26) at any shading; the cloud's colours are muted
    orange = (r > 80) & (g > 0.35 * r) & (g < 0.7 * r) & (b < 0.3 * r)
    assert orange.sum() > 500, f"the CS3 cube is not drawn ({orange.sum()} orange pixels)"
    assert problems == []


def _orange(img) -> int:
    b, g, r = np.moveaxis(img.astype(float), 2, 0)
    return int(((r > 80) & (g > 0.35 * r) & (g < 0.7 * r) & (b < 0.3 * r)).sum())


def test_small_cubes_stay_visible_at_true_size_and_focus_frames_the_defect(
    open_page, tmp_path, inspection
):
    s = inspection
    cubes = s.cubes.copy()
    cubes[["dim_length_m", "dim_width_m", "dim_depth_m"]] = 0.02  # 2 cm defects
    path = write_viewer(
        tmp_path / "small.html",
        points_xyz_local=s.xyz,
        point_element_index=s.labels,
        elements=s.elements,
        cubes=cubes,
        points_rgb=s.rgb,
        title="B1",
    )
    page, problems = open_page(path)
    _ready(page)
    # the whole 20 m scene at x1: the CS3 cube (2 cm, under a pixel) still shows
    page.evaluate("bpViewer.setCubeScale(1)")
    assert _orange(_canvas_pixels(page)) >= 30
    # focus frames the defect at its true size, whatever the display scale
    page.evaluate("bpViewer.focus(1)")
    at_1 = page.evaluate("bpViewer.cameraDistance()")
    page.evaluate("bpViewer.setCubeScale(20); bpViewer.focus(1)")
    assert page.evaluate("bpViewer.cameraDistance()") == at_1 == 1.5
    assert problems == []


def test_click_on_a_cube_shows_its_record(open_page, viewer_file, inspection):
    page, problems = open_page(viewer_file)
    _ready(page)
    assert page.locator("#bp-panel").is_hidden()
    for i, uid in enumerate(inspection.cubes["defect_uid"]):
        xy = page.evaluate(f"bpViewer.projectCube({i})")
        page.mouse.click(xy["x"], xy["y"])
        panel = page.locator("#bp-panel")
        panel.wait_for(state="visible", timeout=5000)
        assert page.locator("#bp-panel-title").text_content() == uid
        body = panel.inner_text()
        for col in ("condition_basis", "aashto_defect_name", "polyline_crs_m", "images"):
            assert col in body
    # the hostile comment of cube 0 is shown as text, and never ran
    page.evaluate("bpViewer.select(0)")
    assert HOSTILE_COMMENT in page.locator("#bp-panel").inner_text()
    assert HOSTILE in page.locator("#bp-f-element").inner_text()
    # a click on empty background clears the selection
    page.mouse.click(400, 790)
    assert page.evaluate("bpViewer.selected()") is None
    assert problems == []


def test_filters_and_previous_toggle(open_page, viewer_file):
    page, problems = open_page(viewer_file)
    _ready(page)
    count = page.locator("#bp-list-count")
    # this inspection's cubes; the previous inspection's (toggle on) counted apart
    assert count.text_content() == "4 shown of 4; previous inspection: 3 of 3"
    page.locator('#bp-f-type input[data-key="crack"]').uncheck()
    # the spall and the other area
    assert count.text_content() == "2 shown of 4; previous inspection: 0 of 3"
    # a hidden cube cannot be clicked
    xy = page.evaluate("bpViewer.projectCube(0)")
    page.mouse.click(xy["x"], xy["y"])
    assert page.evaluate("bpViewer.selected()") is None
    page.locator('#bp-f-type input[data-key="crack"]').check()
    page.locator('#bp-f-cs input[data-key="3"]').uncheck()
    # the CS3 cubes of both inspections hidden
    assert count.text_content() == "2 shown of 4; previous inspection: 2 of 3"
    page.locator('#bp-f-cs input[data-key="3"]').check()
    page.locator('#bp-f-element input[data-key="D1"]').uncheck()
    # the deck's 2 defects (and the previous inspection's 1) hidden
    assert count.text_content() == "2 shown of 4; previous inspection: 2 of 3"
    page.locator('#bp-f-element input[data-key="D1"]').check()
    page.locator("#bp-prev-toggle").uncheck()
    assert count.text_content() == "4 shown of 4"
    page.locator('input[name=bp-ptcol][value="rgb"]').check()
    page.locator('input[name=bp-cubecol][value="blue"]').check()
    page.evaluate("bpViewer.draw()")
    assert problems == []


def test_report_loads_without_errors(open_page, tmp_path, inspection):
    path = write_report(
        tmp_path / "index.html",
        bridge_id="B1",
        inspection_date="2024-05-01",
        cubes=inspection.cubes,
        conditions=inspection.conditions,
        viewer_href="viewer.html",
    )
    page, problems = open_page(path)
    assert "Element condition record" in page.inner_text("body")
    assert HOSTILE in page.inner_text("#conditions")
    assert problems == []
