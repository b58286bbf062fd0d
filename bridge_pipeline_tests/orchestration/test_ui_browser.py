"""The Dagster UI in a real browser: a real ``dagster-webserver`` (the project's
``workspace.yaml``, a temporary instance with one materialized inspection) driven by
Playwright on Debian's Chromium.

Needs ``pip install playwright==1.66.0`` and ``apt-get install chromium``; skipped with
the reason otherwise (``playwright install`` cannot download browsers here).
"""

from __future__ import annotations

import shutil
from collections import defaultdict
from pathlib import Path
from urllib.parse import quote

import pytest
from dagster import DagsterInstance, materialize

from bridge_pipeline.core.store import InspectionKey
from bridge_pipeline.definitions import defs
from bridge_pipeline.orchestration.assets import flight_images
from bridge_pipeline.orchestration.partitions import (
    BRIDGE_DIM,
    DATE_DIM,
    partition_key,
    register_inspection,
)
from bridge_pipeline.orchestration.resources import LandingZone, StoreResource
from bridge_pipeline_tests.conftest import PROJECT_ROOT
from bridge_pipeline_tests.factories import make_upload
from bridge_pipeline_tests.webserver import WEBSERVER, Webserver, running_webserver

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--no-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-gpu",
    "--no-first-run",
]
MATERIALIZED = InspectionKey("BR-7", "2026-04-02")  # has an upload and a flight_images run
REGISTERED = InspectionKey("BR-9", "2026-05-10")  # a partition only
WAIT_MS = 30_000  # the UI is slow on a busy 2-core machine (expect's default is 5 s)

sync_api = pytest.importorskip(
    "playwright.sync_api", reason="playwright is not installed (pip install playwright==1.66.0)"
)
expect = sync_api.expect

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not CHROMIUM.exists(),
        reason=f"{CHROMIUM} not found (apt-get install chromium); "
        "playwright's own browsers cannot be downloaded here",
    ),
    pytest.mark.skipif(not WEBSERVER.exists(), reason=f"{WEBSERVER} not found"),
]


@pytest.fixture(scope="module")
def ui(tmp_path_factory) -> Webserver:
    """A webserver on a fresh instance: flight_images materialized for one inspection, a
    second inspection registered."""
    root = tmp_path_factory.mktemp("ui")
    home, landing, store = root / "dagster_home", root / "landing", root / "store"
    home.mkdir()
    shutil.copy(PROJECT_ROOT / "dagster.yaml", home / "dagster.yaml")
    env = {
        "DAGSTER_HOME": str(home),
        "BRIDGE_PIPELINE_LANDING": str(landing),
        "BRIDGE_PIPELINE_STORE": str(store),
    }
    make_upload(landing, MATERIALIZED.bridge, MATERIALIZED.date, n_images=2)
    with pytest.MonkeyPatch.context() as mp:
        for name, value in env.items():
            mp.setenv(name, value)
        with DagsterInstance.get() as instance:
            key = register_inspection(instance, MATERIALIZED.bridge, MATERIALIZED.date)
            register_inspection(instance, REGISTERED.bridge, REGISTERED.date)
            result = materialize(
                [flight_images],
                partition_key=partition_key(key),
                instance=instance,
                resources={
                    "landing": LandingZone(root=str(landing)),
                    "store": StoreResource(root=str(store)),
                },
            )
            assert result.success
    with running_webserver(env, root / "webserver.log") as server:
        yield server


@pytest.fixture(scope="module")
def browser(ui):
    # after ``ui``: while Playwright's event loop is open, the in-process materialization
    # finds it "running" and leaves an un-awaited loop.shutdown_asyncgens() behind
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, ui):
    """A page in a fresh context (empty storage, so the UI's first-visit dialog comes up:
    it is skipped whenever it appears); page errors must stay empty."""
    context = browser.new_context(viewport={"width": 1600, "height": 1000}, base_url=ui.url)
    context.set_default_timeout(WAIT_MS)
    pg = context.new_page()
    skip = pg.get_by_role("button", name="Skip")
    pg.add_locator_handler(pg.get_by_text("Join the Dagster community"), lambda: skip.click())
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    context.close()
    assert errors == [], f"page errors in the UI: {errors}"


def _stage_assets_by_group() -> dict[str, set[str]]:
    graph = defs.resolve_asset_graph()
    groups: dict[str, set[str]] = defaultdict(set)
    for key in graph.get_all_asset_keys():
        groups[graph.get(key).group_name].add(key.to_user_string())
    return dict(groups)


def test_lineage_shows_every_stage_asset(page, ui):
    groups = _stage_assets_by_group()
    assert sum(map(len, groups.values())) > 1
    for group, names in sorted(groups.items()):
        # a group is small enough for the graph to draw full nodes, whose title carries
        # the whole name (zoomed out to the global graph, names are cut in the middle)
        page.goto(f"/locations/{ui.location}/asset-groups/{group}")
        nodes = page.locator("svg foreignObject [data-tooltip]")
        for name in sorted(names):
            node = nodes.and_(page.locator(f'[data-tooltip="{name}"]'))
            expect(node).to_be_visible(timeout=WAIT_MS)
        shown = set(nodes.evaluate_all("els => els.map(e => e.dataset.tooltip)"))
        assert shown == names, f"group {group}: the graph shows {sorted(shown)}"


def test_materialized_partition_shows_the_contact_sheet(page):
    key = str(partition_key(MATERIALIZED))
    page.goto(f"/assets/flight_images?view=partitions&partition={quote(key)}")
    expect(page.get_by_text(key, exact=True).first).to_be_visible(timeout=WAIT_MS)
    row = page.locator("tr").filter(has=page.get_by_text("contact_sheet", exact=True))
    # the markdown value is rendered in a dialog
    row.get_by_text("[Show Markdown]").click()
    dialog = page.get_by_role("dialog").filter(has_text="contact_sheet")
    img = dialog.locator('img[src^="data:image/png;base64,"]')
    expect(img).to_be_visible(timeout=WAIT_MS)
    page.wait_for_function("i => i.complete", arg=img.element_handle())
    assert img.evaluate("i => i.naturalWidth") > 0, "the contact sheet did not decode"


def test_partitions_tab_lists_bridges_and_dates(page):
    page.goto("/assets/flight_images?view=partitions")
    for dim, keys in (
        (BRIDGE_DIM, [MATERIALIZED.bridge, REGISTERED.bridge]),
        (DATE_DIM, [MATERIALIZED.date, REGISTERED.date]),
    ):
        # the dimension's column: the innermost block with its filter box and its keys
        column = (
            page.locator("div")
            .filter(has=page.get_by_placeholder(f"Filter by {dim}…"))
            .filter(has=page.locator(f'[title="{keys[0]}"]'))
            .last
        )
        for k in keys:
            expect(column.locator(f'[title="{k}"]')).to_be_visible(timeout=WAIT_MS)
    # the full bridge x date cross-product, one of them materialized
    expect(page.get_by_text("Materialized (1)")).to_be_visible(timeout=WAIT_MS)
    expect(page.get_by_text("Missing (3)")).to_be_visible(timeout=WAIT_MS)
