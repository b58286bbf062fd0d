"""The viewer's own script run without a browser: Node.js with a minimal stand-in DOM.

No WebGL (the page then keeps the defect list and the panel working), so this covers
the side bar's logic where Chromium is missing; ``test_browser.py`` covers the drawing.
Skipped with the reason when ``node`` is not on the PATH.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from bridge_pipeline.report import write_viewer

NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None, reason="node (Node.js) is not on the PATH")

# A stand-in for the few DOM calls the viewer makes; canvas.getContext gives no WebGL.
# It runs the page's script, then the steps given as JSON ({"uncheck": [box, key]}, with
# box an element id and key the checkbox's data-key or "" for the box's own input) and
# prints, after each step, the list count and the labels listed.
_HARNESS = r"""
const fs = require("fs");
const [dataText, script, steps] = process.argv.slice(2, 5).map((f) => fs.readFileSync(f, "utf8"));
class El {
  constructor(tag) {
    this.tagName = String(tag).toUpperCase(); this.children = []; this.listeners = {};
    this.style = {}; this.dataset = {}; this.hidden = false; this.checked = false;
    this._text = ""; this.clientWidth = 800; this.clientHeight = 600;
  }
  get textContent() { return this._text + this.children.map((c) => c.textContent).join(""); }
  set textContent(v) { this._text = String(v); this.children = []; }
  append(...n) { this.children.push(...n); }
  prepend(...n) { this.children.unshift(...n); }
  replaceChildren(...n) { this.children = n; }
  addEventListener(t, f) { (this.listeners[t] = this.listeners[t] || []).push(f); }
  fire(t) { (this.listeners[t] || []).forEach((f) => f({ target: this })); }
  getContext() { return null; }
  getBoundingClientRect() { return { left: 0, top: 0, width: 800, height: 600 }; }
  setPointerCapture() {}
}
const byId = {};
global.document = {
  getElementById(id) {
    if (!byId[id]) { byId[id] = new El("div"); if (id === "bp-data") byId[id]._text = dataText; }
    return byId[id];
  },
  createElement: (t) => new El(t),
  createTextNode: (t) => ({ textContent: String(t) }),
  querySelectorAll: () => [],
};
global.window = global;
global.addEventListener = () => {};
global.requestAnimationFrame = () => {};
const inputs = (e) => [e, ...(e.children || []).flatMap(inputs)].filter((x) => x instanceof El);
const state = () => ({
  count: byId["bp-list-count"].textContent,
  listed: byId["bp-list"].children.map((li) => li.textContent),
});
new Function(script)();
const out = [state()];
for (const step of JSON.parse(steps)) {
  const [box, key] = step.uncheck || step.check;
  const cb = key === "" ? byId[box]
    : inputs(byId[box]).find((e) => e.tagName === "INPUT" && e.dataset.key === key);
  cb.checked = !!step.check;
  cb.fire("change");
  out.push(state());
}
console.log(JSON.stringify(out));
"""


def run_viewer_script(path: Path, steps: list[dict], tmp_path: Path) -> list[dict]:
    page = path.read_text(encoding="utf-8")
    data = re.search(r'<script type="application/json" id="bp-data">(.*?)</script>', page, re.S)
    scripts = re.findall(r"<script>(.*?)</script>", page, re.S)
    assert data and len(scripts) == 1
    files = []
    for name, body in (
        ("harness.js", _HARNESS),
        ("data.json", data.group(1)),
        ("viewer.js", scripts[0]),
        ("steps.json", json.dumps(steps)),
    ):
        (tmp_path / name).write_text(body, encoding="utf-8")
        files.append(str(tmp_path / name))
    proc = subprocess.run([NODE, *files], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def test_the_list_counts_this_inspections_cubes(tmp_path, inspection):
    s = inspection
    path = write_viewer(
        tmp_path / "viewer.html",
        points_xyz_local=s.xyz,
        point_element_index=s.labels,
        elements=s.elements,
        cubes=s.cubes,
        previous_cubes=s.previous.cubes,
        title="B1 2024-05-01",
    )
    shown = run_viewer_script(
        path,
        [
            {"uncheck": ["bp-prev-toggle", ""]},
            {"uncheck": ["bp-f-type", "crack"]},
            {"check": ["bp-prev-toggle", ""]},
        ],
        tmp_path,
    )
    n, n_prev = len(s.cubes), len(s.previous.cubes)
    assert (n, n_prev) == (4, 3)
    start, no_prev, no_cracks, prev_again = shown
    # the previous inspection's cubes are on by default: counted apart, listed after
    assert start["count"] == "4 shown of 4; previous inspection: 3 of 3"
    assert len(start["listed"]) == n + n_prev
    assert [t.startswith("[prev ") for t in start["listed"]] == [False] * n + [True] * n_prev
    # toggle off: the list and the count are this inspection's alone
    assert no_prev["count"] == "4 shown of 4"
    assert len(no_prev["listed"]) == n
    assert not any(t.startswith("[prev ") for t in no_prev["listed"])
    # filters narrow both; the totals stay those of each inspection (the previous
    # inspection has only cracks)
    assert no_cracks["count"] == "2 shown of 4"
    assert prev_again["count"] == "2 shown of 4; previous inspection: 0 of 3"
    assert len(prev_again["listed"]) == 2
