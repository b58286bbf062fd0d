"""The viewer's CSS and JavaScript (plain WebGL 1, no library), inlined into each page.

Kept as Python strings (not package data files) so an installed wheel always has them.
The script reads its data from ``<script type="application/json" id="bp-data">`` and
puts data on the page only through ``textContent`` / ``createTextNode``.
"""

from __future__ import annotations

__all__ = ["VIEWER_CSS", "VIEWER_JS"]

VIEWER_CSS = """
* { box-sizing: border-box; }
html, body { margin: 0; height: 100%; font: 13px/1.35 system-ui, sans-serif; color: #1b1f24; }
#bp-app { display: flex; height: 100vh; }
#bp-side { width: 330px; flex: none; overflow: auto; padding: 10px 12px;
  background: #f5f6f8; border-right: 1px solid #c9ced6; }
#bp-side h1 { font-size: 16px; margin: 0 0 6px; }
#bp-side h2 { font-size: 13px; margin: 12px 0 4px; text-transform: uppercase;
  letter-spacing: .04em; color: #4a5261; }
#bp-side label { display: block; white-space: nowrap; overflow: hidden; text-overflow: ellipsis; }
#bp-side label.bp-wrap { white-space: normal; }
#bp-info, .bp-note { color: #4a5261; }
.bp-note { font-size: 12px; margin: 4px 0; }
.bp-sw { display: inline-block; width: 11px; height: 11px; margin: 0 4px -1px 2px;
  border: 1px solid #0004; border-radius: 2px; }
#bp-list { list-style: none; margin: 0; padding: 0; max-height: 260px; overflow: auto;
  border: 1px solid #d6dae0; background: #fff; }
#bp-list button { display: block; width: 100%; text-align: left; border: 0;
  border-bottom: 1px solid #eef0f3; background: none; padding: 3px 6px; font: inherit;
  cursor: pointer; white-space: nowrap; overflow: hidden; text-overflow: ellipsis; }
#bp-list button:hover, #bp-list button.bp-on { background: #dfe9fb; }
#bp-main { position: relative; flex: 1; min-width: 0; background: #20242b; }
#bp-canvas { display: block; width: 100%; height: 100%; cursor: grab; }
#bp-help { position: absolute; left: 8px; bottom: 6px; color: #c9ced6; font-size: 12px;
  pointer-events: none; }
#bp-nogl { position: absolute; inset: 40px; color: #fff; font-size: 15px; }
#bp-panel { position: absolute; top: 8px; right: 8px; width: 380px; max-height: calc(100% - 16px);
  overflow: auto; background: #fffffff2; border-radius: 6px; padding: 8px 10px;
  box-shadow: 0 2px 10px #0006; }
#bp-panel h2 { font-size: 14px; margin: 0 24px 4px 0; word-break: break-all; }
#bp-panel table { border-collapse: collapse; width: 100%; font-size: 12px; }
#bp-panel th { text-align: left; vertical-align: top; padding: 1px 6px 1px 0; color: #4a5261;
  font-weight: 500; white-space: nowrap; }
#bp-panel td { padding: 1px 0; word-break: break-word; }
#bp-panel pre { white-space: pre-wrap; word-break: break-all; margin: 2px 0; font-size: 11px; }
#bp-close { position: absolute; top: 4px; right: 6px; border: 0; background: none;
  font-size: 18px; cursor: pointer; }
.bp-row { display: flex; gap: 6px; align-items: center; margin: 3px 0; }
.bp-row input[type=range] { flex: 1; }
button.bp-btn { font: inherit; padding: 2px 8px; }
"""

VIEWER_JS = r"""
"use strict";
(() => {
  const DATA = JSON.parse(document.getElementById("bp-data").textContent);
  const $ = (id) => document.getElementById(id);
  const canvas = $("bp-canvas");
  const CS_COLOURS = DATA.colours.cs;
  const BLUE = DATA.colours.blue;
  const PREV = DATA.colours.previous;
  const hook = { ready: false, webgl: false, frames: 0, errors: [] };
  window.bpViewer = hook;

  function bytes(b64) {
    if (!b64) return new Uint8Array(0);
    const bin = atob(b64);
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }
  function node(tag, txt, cls) {
    const e = document.createElement(tag);
    if (txt !== undefined && txt !== null) e.textContent = String(txt);
    if (cls) e.className = cls;
    return e;
  }
  function swatch(rgb, alpha) {
    const s = node("span", null, "bp-sw");
    s.style.background = "rgba(" + rgb.map(Number).join(",") + "," + (alpha || 1) + ")";
    return s;
  }

  // ---- data -------------------------------------------------------------------------
  const P = DATA.points;
  const nPts = P.count;
  const pos = new Float32Array(bytes(P.positions).buffer);
  const ids = P.id_bytes === 2 ? new Uint16Array(bytes(P.ids).buffer) : bytes(P.ids);
  const rgb = P.rgb ? bytes(P.rgb) : null;
  const CUBES = DATA.cubes;
  const PREVS = DATA.previous ? DATA.previous.cubes : [];
  const F = DATA.filters;
  const state = {
    element: {}, type: {}, cs: {}, notBridge: true, showPrev: PREVS.length > 0,
    cubeColour: "cs", pointColour: "element", pointSize: 2.0, cubeScale: 1.0, selected: null,
  };
  F.elements.forEach((e) => { state.element[e.key] = true; });
  F.types.forEach((e) => { state.type[e.key] = true; });
  F.states.forEach((e) => { state.cs[e.key] = true; });

  function cubeVisible(c) {
    return c.placed && state.element[c.f.element] !== false && state.type[c.f.type] !== false
      && state.cs[c.f.cs] !== false;
  }
  function cubeSet(set) { return set === "previous" ? PREVS : CUBES; }

  // ---- side bar ---------------------------------------------------------------------
  $("bp-info").textContent = DATA.info;
  if (DATA.previous && DATA.previous.note) $("bp-prev-note").textContent = DATA.previous.note;

  function checkboxes(box, items, onChange, extra) {
    for (const it of items) {
      const lab = node("label");
      lab.title = it.label;
      const cb = node("input");
      cb.type = "checkbox";
      cb.checked = true;
      cb.dataset.key = it.key;
      cb.addEventListener("change", () => { onChange(it.key, cb.checked); update(); });
      lab.append(cb);
      if (it.colour) lab.append(swatch(it.colour));
      lab.append(document.createTextNode(" " + it.label + (extra ? extra(it) : "")));
      box.append(lab);
    }
  }
  checkboxes($("bp-f-element"), F.elements, (k, v) => { state.element[k] = v; },
    (it) => " (" + it.n_points + " pts, " + it.n_cubes + " defects)");
  if (P.n_not_bridge > 0) {
    checkboxes($("bp-f-element"), [{ key: "nb", label: "Not bridge (unlabelled points)",
      colour: DATA.colours.not_bridge }], (k, v) => { state.notBridge = v; },
      () => " (" + P.n_not_bridge + " pts)");
  }
  checkboxes($("bp-f-type"), F.types, (k, v) => { state.type[k] = v; },
    (it) => " (" + it.n + ")");
  checkboxes($("bp-f-cs"), F.states.map((s) => Object.assign({}, s,
    { colour: CS_COLOURS[s.key] || null })), (k, v) => { state.cs[k] = v; },
    (it) => " (" + it.n + ")");

  const prevBox = $("bp-prev");
  if (PREVS.length > 0) {
    const cb = $("bp-prev-toggle");
    cb.checked = true;
    cb.addEventListener("change", () => { state.showPrev = cb.checked; update(); });
    $("bp-prev-label").textContent = " Show previous inspection (" + DATA.previous.date
      + "): " + PREVS.length + " cubes";
    $("bp-prev-label").prepend(swatch(PREV, 0.5));
  } else {
    prevBox.hidden = true;
  }
  for (const r of document.querySelectorAll("input[name=bp-cubecol]")) {
    r.addEventListener("change", () => { state.cubeColour = r.value; update(); });
  }
  for (const r of document.querySelectorAll("input[name=bp-ptcol]")) {
    r.disabled = r.value === "rgb" && !rgb;
    r.addEventListener("change", () => { state.pointColour = r.value; colourPoints(); redraw(); });
  }
  $("bp-ptsize").addEventListener("input", (e) => {
    state.pointSize = Number(e.target.value); redraw(); });
  $("bp-cubescale").addEventListener("input", (e) => {
    state.cubeScale = Number(e.target.value);
    $("bp-cubescale-v").textContent = "x" + state.cubeScale; redraw(); });
  $("bp-reset").addEventListener("click", () => { fit(); redraw(); });

  const cubeLegend = $("bp-cube-legend");
  function legendCubes() {
    cubeLegend.replaceChildren();
    if (state.cubeColour === "cs") {
      for (const k of ["1", "2", "3", "4"]) {
        const d = node("div");
        d.append(swatch(CS_COLOURS[k]), document.createTextNode(" CS" + k + " "
          + DATA.cs_names[k]));
        cubeLegend.append(d);
      }
    } else {
      const d = node("div");
      d.append(swatch(BLUE), document.createTextNode(" damage cube (this inspection)"));
      cubeLegend.append(d);
    }
    if (PREVS.length > 0) {
      const d = node("div");
      d.append(swatch(PREV, 0.5), document.createTextNode(" previous inspection"));
      cubeLegend.append(d);
    }
  }

  function cubeLabel(c) {
    const p = c.props;
    return (p.defect_uid || "?") + " · CS" + (p.condition_state ?? "?") + " · "
      + c.f.type + " · " + (p.component || "");
  }
  const list = $("bp-list");
  // The count is of this inspection's cubes; the previous ones, listed only while their
  // toggle is on, are counted apart.
  function fillList() {
    list.replaceChildren();
    const add = (set, cubes) => {
      let shown = 0;
      cubes.forEach((c, i) => {
        if (!cubeVisible(c)) return;
        shown++;
        const li = node("li");
        const b = node("button", (set === "previous" ? "[prev " + DATA.previous.date + "] " : "")
          + cubeLabel(c));
        b.title = b.textContent;
        if (state.selected && state.selected.set === set && state.selected.index === i) {
          b.className = "bp-on";
        }
        b.addEventListener("click", () => select(set, i));
        li.append(b);
        list.append(li);
      });
      return shown;
    };
    let count = add("current", CUBES) + " shown of " + CUBES.length;
    if (state.showPrev && PREVS.length > 0) {
      count += "; previous inspection: " + add("previous", PREVS) + " of " + PREVS.length;
    }
    $("bp-list-count").textContent = count;
  }

  function fmt(k, v) {
    if (v === null || v === undefined) return "—";
    if (typeof v === "number") {
      if (Number.isInteger(v)) return String(v);
      if (k.endsWith("_deg")) return v.toFixed(8);
      if (Math.abs(v) >= 1000) return v.toFixed(3);
      return String(Number(v.toPrecision(6)));
    }
    if (typeof v === "boolean") return v ? "yes" : "no";
    return String(v);
  }
  function showPanel() {
    const panel = $("bp-panel");
    const body = $("bp-panel-body");
    body.replaceChildren();
    const sel = state.selected;
    if (!sel) { panel.hidden = true; return; }
    const c = cubeSet(sel.set)[sel.index];
    $("bp-panel-title").textContent = (sel.set === "previous" ? "Previous inspection: " : "")
      + (c.props.defect_uid || "defect");
    if (c.props.general_comments) body.append(node("p", c.props.general_comments));
    if (!c.placed) body.append(node("p", "Not drawn: " + c.why, "bp-note"));
    const go = node("button", "Centre view on this defect", "bp-btn");
    go.disabled = !c.placed;
    go.addEventListener("click", () => { focusCube(c); redraw(); });
    body.append(go);
    const t = node("table");
    for (const [k, v] of Object.entries(c.props)) {
      const tr = node("tr");
      tr.append(node("th", k));
      const td = node("td");
      if (Array.isArray(v) && v.length > 0 && Array.isArray(v[0])) {
        const d = node("details");
        d.append(node("summary", v.length + " points"), node("pre", JSON.stringify(v)));
        td.append(d);
      } else if (Array.isArray(v)) {
        td.textContent = v.length ? v.join(", ") : "—";
      } else {
        td.textContent = fmt(k, v);
      }
      tr.append(td);
      t.append(tr);
    }
    body.append(t);
    panel.hidden = false;
  }
  $("bp-close").addEventListener("click", () => select(null, null));

  function select(set, i) {
    state.selected = i === null || i === undefined ? null : { set: set, index: i };
    fillList();
    showPanel();
    redraw();
  }

  // ---- math (column-major 4x4) -------------------------------------------------------
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add3 = (a, b, s) => [a[0] + b[0] * s, a[1] + b[1] * s, a[2] + b[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
    a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1;
    return [a[0] / l, a[1] / l, a[2] / l]; };
  function perspective(fovy, aspect, near, far) {
    const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1,
      0, 0, 2 * far * near * nf, 0]);
  }
  function lookAt(e, t, up) {
    const z = norm(sub(e, t)), x = norm(cross(up, z)), y = cross(z, x);
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
      -dot(x, e), -dot(y, e), -dot(z, e), 1]);
  }
  function mul(a, b) {
    const o = new Float32Array(16);
    for (let c = 0; c < 4; c++) {
      for (let r = 0; r < 4; r++) {
        let s = 0;
        for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
    }
    return o;
  }

  // ---- camera (z up, orbit about a target) --------------------------------------------
  const FOV = 45 * Math.PI / 180;
  const UP = [0, 0, 1];
  const cam = { target: [0, 0, 0], dist: 10, yaw: -Math.PI / 3, pitch: 0.45 };
  function fit() {
    cam.target = DATA.view.target.slice();
    cam.dist = Math.max(DATA.view.radius / Math.tan(FOV / 2), 0.5);
    cam.yaw = -Math.PI / 3;
    cam.pitch = 0.45;
  }
  function eye() {
    const cp = Math.cos(cam.pitch);
    return [cam.target[0] + cam.dist * cp * Math.cos(cam.yaw),
      cam.target[1] + cam.dist * cp * Math.sin(cam.yaw),
      cam.target[2] + cam.dist * Math.sin(cam.pitch)];
  }
  function basis() {
    const f = norm(sub(cam.target, eye()));
    const r = norm(cross(f, UP));
    return { f: f, r: r, u: cross(r, f) };
  }
  function matrices() {
    const w = canvas.clientWidth || 1, h = canvas.clientHeight || 1;
    const near = Math.max(cam.dist / 1000, 1e-3);
    const far = cam.dist + DATA.view.radius * 4 + 10;
    return mul(perspective(FOV, w / h, near, far), lookAt(eye(), cam.target, UP));
  }
  function focusCube(c) {
    // frame the defect itself (its true size), whatever the cubes' display scale
    cam.target = c.g.c.slice();
    cam.dist = Math.max(Math.max(...c.g.d) * 4, 1.5);
  }
  // A cube is drawn (and picked) at least MIN_CUBE_PX on screen: a 5 cm defect on a 30 m
  // bridge is a fraction of a pixel at x1.
  const MIN_CUBE_PX = 8;
  function dims(c) {
    const e = eye(), p = c.g.c, h = canvas.clientHeight || 1;
    const dist = Math.hypot(p[0] - e[0], p[1] - e[1], p[2] - e[2]);
    const least = MIN_CUBE_PX * 2 * dist * Math.tan(FOV / 2) / h;
    return c.g.d.map((x) => Math.max(x * state.cubeScale, least));
  }

  // ---- WebGL -------------------------------------------------------------------------
  const gl = canvas.getContext("webgl", { antialias: true, preserveDrawingBuffer: true })
    || canvas.getContext("experimental-webgl", { preserveDrawingBuffer: true });
  hook.webgl = !!gl;
  let progPts = null, progBox = null, bufPos = null, bufCol = null;
  let bufCube = null, bufCubeN = null, bufEdge = null, bufEdgeN = null;
  const colours = new Uint8Array(nPts * 4);

  function shader(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  function program(vs, fs) {
    const p = gl.createProgram();
    gl.attachShader(p, shader(gl.VERTEX_SHADER, vs));
    gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    const loc = {};
    const na = gl.getProgramParameter(p, gl.ACTIVE_ATTRIBUTES);
    for (let i = 0; i < na; i++) {
      const n = gl.getActiveAttrib(p, i).name; loc[n] = gl.getAttribLocation(p, n);
    }
    const nu = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < nu; i++) {
      const n = gl.getActiveUniform(p, i).name; loc[n] = gl.getUniformLocation(p, n);
    }
    return { p: p, loc: loc };
  }
  function buffer(data) {
    const b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    return b;
  }
  function unitCube() {
    const p = [], n = [], e = [], en = [];
    const quad = [[-1, -1], [1, -1], [1, 1], [-1, -1], [1, 1], [-1, 1]];
    for (let a = 0; a < 3; a++) {
      const b = (a + 1) % 3, c = (a + 2) % 3;
      for (const s of [-1, 1]) {
        for (const [x, y] of quad) {
          const q = [0, 0, 0], m = [0, 0, 0];
          q[a] = 0.5 * s; q[b] = 0.5 * x; q[c] = 0.5 * y; m[a] = s;
          p.push(...q); n.push(...m);
        }
      }
      for (const y of [-0.5, 0.5]) {
        for (const z of [-0.5, 0.5]) {
          const q0 = [0, 0, 0], q1 = [0, 0, 0];
          q0[a] = -0.5; q1[a] = 0.5; q0[b] = q1[b] = y; q0[c] = q1[c] = z;
          e.push(...q0, ...q1); en.push(0, 0, 1, 0, 0, 1);
        }
      }
    }
    return [new Float32Array(p), new Float32Array(n), new Float32Array(e), new Float32Array(en)];
  }

  function initGL() {
    progPts = program(
      "attribute vec3 aPos; attribute vec4 aCol; uniform mat4 uMVP; uniform float uSize;"
      + "uniform float uRef; varying vec3 vCol;"
      + "void main() { vCol = aCol.rgb;"
      + " if (aCol.a < 0.5) { gl_Position = vec4(2.0, 2.0, 2.0, 1.0); gl_PointSize = 1.0; }"
      + " else { gl_Position = uMVP * vec4(aPos, 1.0);"
      + "  gl_PointSize = clamp(uSize * uRef / max(gl_Position.w, 1e-3), 1.0, 16.0); } }",
      "precision mediump float; varying vec3 vCol;"
      + "void main() { gl_FragColor = vec4(vCol, 1.0); }");
    progBox = program(
      "attribute vec3 aPos; attribute vec3 aNrm; uniform mat4 uMVP; uniform mat4 uModel;"
      + "uniform mat3 uRot; varying vec3 vN;"
      + "void main() { vN = uRot * aNrm; gl_Position = uMVP * uModel * vec4(aPos, 1.0); }",
      "precision mediump float; varying vec3 vN; uniform vec4 uColor; uniform vec3 uLight;"
      + "uniform float uShade; void main() {"
      + " float l = mix(1.0, 0.45 + 0.55 * abs(dot(normalize(vN), uLight)), uShade);"
      + " gl_FragColor = vec4(uColor.rgb * l, uColor.a); }");
    bufPos = buffer(pos);
    bufCol = buffer(colours);
    const [cp, cn, ep, en] = unitCube();
    bufCube = buffer(cp); bufCubeN = buffer(cn); bufEdge = buffer(ep); bufEdgeN = buffer(en);
    gl.enable(gl.DEPTH_TEST);
    gl.clearColor(DATA.colours.background[0] / 255, DATA.colours.background[1] / 255,
      DATA.colours.background[2] / 255, 1);
  }

  function colourPoints() {
    const lut = new Uint8Array((P.not_bridge_id + 1) * 4);
    for (const e of DATA.elements) {
      lut.set([...e.colour, state.element[e.key] !== false ? 255 : 0], e.id * 4);
    }
    lut.set([...DATA.colours.not_bridge, state.notBridge ? 255 : 0], P.not_bridge_id * 4);
    const useRgb = state.pointColour === "rgb" && rgb;
    for (let i = 0; i < nPts; i++) {
      const k = ids[i] * 4, o = i * 4;
      if (useRgb) {
        colours[o] = rgb[i * 3]; colours[o + 1] = rgb[i * 3 + 1]; colours[o + 2] = rgb[i * 3 + 2];
      } else {
        colours[o] = lut[k]; colours[o + 1] = lut[k + 1]; colours[o + 2] = lut[k + 2];
      }
      colours[o + 3] = lut[k + 3];
    }
    if (gl && bufCol) {
      gl.bindBuffer(gl.ARRAY_BUFFER, bufCol);
      gl.bufferData(gl.ARRAY_BUFFER, colours, gl.STATIC_DRAW);
    }
  }

  function attrib(loc, buf, size, type, normalized) {
    if (loc === undefined || loc < 0) return;
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, size, type, normalized, 0, 0);
  }
  function model(c, grow) {
    const g = c.g, s = grow, d = dims(c);
    const u = g.u, v = g.v, w = g.w;
    return new Float32Array([u[0] * d[0] * s, u[1] * d[0] * s, u[2] * d[0] * s, 0,
      v[0] * d[1] * s, v[1] * d[1] * s, v[2] * d[1] * s, 0,
      w[0] * d[2] * s, w[1] * d[2] * s, w[2] * d[2] * s, 0, g.c[0], g.c[1], g.c[2], 1]);
  }
  function cubeColour(c, set) {
    if (set === "previous") return PREV;
    if (state.cubeColour === "blue") return BLUE;
    return CS_COLOURS[c.f.cs] || [160, 160, 160];
  }
  function drawBoxes(set, cubes, mvp, light, alpha) {
    const L = progBox.loc;
    gl.useProgram(progBox.p);
    gl.uniformMatrix4fv(L.uMVP, false, mvp);
    gl.uniform3fv(L.uLight, light);
    for (let pass = 0; pass < 2; pass++) {
      const edges = pass === 1;
      attrib(L.aPos, edges ? bufEdge : bufCube, 3, gl.FLOAT, false);
      attrib(L.aNrm, edges ? bufEdgeN : bufCubeN, 3, gl.FLOAT, false);
      gl.uniform1f(L.uShade, edges ? 0 : 1);
      cubes.forEach((c, i) => {
        if (!cubeVisible(c)) return;
        const sel = state.selected && state.selected.set === set && state.selected.index === i;
        const col = cubeColour(c, set);
        const g = c.g;
        gl.uniformMatrix3fv(L.uRot, false, new Float32Array([...g.u, ...g.v, ...g.w]));
        gl.uniformMatrix4fv(L.uModel, false, model(c, 1));
        if (edges) {
          const k = sel ? [1, 1, 1] : col.map((x) => x / 255 * 0.45);
          gl.uniform4f(L.uColor, k[0], k[1], k[2], Math.min(1, alpha + 0.4));
          gl.drawArrays(gl.LINES, 0, 24);
          if (sel) {
            gl.uniformMatrix4fv(L.uModel, false, model(c, 1.25));
            gl.drawArrays(gl.LINES, 0, 24);
          }
        } else {
          const k = col.map((x) => Math.min(1, x / 255 * (sel ? 1.3 : 1)));
          gl.uniform4f(L.uColor, k[0], k[1], k[2], alpha);
          gl.drawArrays(gl.TRIANGLES, 0, 36);
        }
      });
    }
    gl.disableVertexAttribArray(L.aPos);
    gl.disableVertexAttribArray(L.aNrm);
  }

  function resize() {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
    const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    return dpr;
  }
  function draw() {
    if (!gl) return;
    const dpr = resize();
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    const mvp = matrices();
    if (nPts > 0) {
      const L = progPts.loc;
      gl.useProgram(progPts.p);
      attrib(L.aPos, bufPos, 3, gl.FLOAT, false);
      attrib(L.aCol, bufCol, 4, gl.UNSIGNED_BYTE, true);
      gl.uniformMatrix4fv(L.uMVP, false, mvp);
      gl.uniform1f(L.uSize, state.pointSize * dpr);
      gl.uniform1f(L.uRef, cam.dist);
      gl.drawArrays(gl.POINTS, 0, nPts);
      gl.disableVertexAttribArray(L.aPos);
      gl.disableVertexAttribArray(L.aCol);
    }
    const light = basis().f.map((x) => -x);
    gl.enable(gl.POLYGON_OFFSET_FILL);
    gl.polygonOffset(1, 1);
    drawBoxes("current", CUBES, mvp, light, 1);
    if (state.showPrev && PREVS.length > 0) {
      gl.enable(gl.BLEND);
      gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
      gl.depthMask(false);
      drawBoxes("previous", PREVS, mvp, light, 0.35);
      gl.depthMask(true);
      gl.disable(gl.BLEND);
    }
    gl.disable(gl.POLYGON_OFFSET_FILL);
    hook.frames++;
  }
  let pending = false;
  function redraw() {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => { pending = false; draw(); });
  }
  function update() {
    colourPoints();
    legendCubes();
    fillList();
    showPanel();
    redraw();
  }

  // ---- picking: ray against each visible box (slab test in the box's frame) ----------
  function ray(clientX, clientY) {
    const rect = canvas.getBoundingClientRect();
    const nx = 2 * (clientX - rect.left) / rect.width - 1;
    const ny = 1 - 2 * (clientY - rect.top) / rect.height;
    const b = basis(), t = Math.tan(FOV / 2), a = rect.width / rect.height;
    const d = norm(add3(add3(b.f, b.r, nx * t * a), b.u, ny * t));
    return { o: eye(), d: d };
  }
  function hitBox(r, c) {
    const g = c.g, o = sub(r.o, g.c);
    let t0 = -Infinity, t1 = Infinity;
    const ax = [g.u, g.v, g.w], d = dims(c);
    for (let i = 0; i < 3; i++) {
      const h = d[i] / 2, e = dot(ax[i], o), f = dot(ax[i], r.d);
      if (Math.abs(f) < 1e-12) {
        if (Math.abs(e) > h) return null;
      } else {
        let a = (-h - e) / f, b = (h - e) / f;
        if (a > b) [a, b] = [b, a];
        t0 = Math.max(t0, a); t1 = Math.min(t1, b);
        if (t0 > t1) return null;
      }
    }
    if (t1 < 0) return null;
    return t0 > 0 ? t0 : t1;
  }
  function pick(clientX, clientY) {
    const r = ray(clientX, clientY);
    let best = null;
    const test = (set, cubes) => cubes.forEach((c, i) => {
      if (!cubeVisible(c)) return;
      const t = hitBox(r, c);
      if (t !== null && (!best || t < best.t)) best = { set: set, index: i, t: t };
    });
    test("current", CUBES);
    if (state.showPrev) test("previous", PREVS);
    return best;
  }

  // ---- mouse: left drag orbit, right/shift drag pan, wheel zoom, click select ---------
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY, x0: e.clientX, y0: e.clientY, moved: false,
      pan: e.button !== 0 || e.shiftKey || e.ctrlKey || e.metaKey, button: e.button };
    try { canvas.setPointerCapture(e.pointerId); } catch (err) { /* synthetic events */ }
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    if (Math.abs(e.clientX - drag.x0) + Math.abs(e.clientY - drag.y0) > 4) drag.moved = true;
    if (!drag.moved) return;
    if (drag.pan) {
      const b = basis();
      const s = 2 * cam.dist * Math.tan(FOV / 2) / (canvas.clientHeight || 1);
      cam.target = add3(add3(cam.target, b.r, -dx * s), b.u, dy * s);
    } else {
      cam.yaw -= dx * 0.006;
      cam.pitch = Math.max(-1.5, Math.min(1.5, cam.pitch + dy * 0.006));
    }
    redraw();
  });
  canvas.addEventListener("pointerup", (e) => {
    if (drag && !drag.moved && drag.button === 0) {
      const hit = pick(e.clientX, e.clientY);
      select(hit ? hit.set : null, hit ? hit.index : null);
    }
    drag = null;
  });
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    const k = e.deltaMode === 1 ? 40 : 1;
    cam.dist = Math.max(0.05, Math.min(cam.dist * Math.exp(e.deltaY * k * 0.0015),
      DATA.view.radius * 50 + 100));
    redraw();
  }, { passive: false });
  window.addEventListener("keydown", (e) => {
    if (e.target && e.target.tagName === "INPUT" && e.target.type !== "checkbox") return;
    if (e.key === "r" || e.key === "R") { fit(); redraw(); }
    if ((e.key === "f" || e.key === "F") && state.selected) {
      const c = cubeSet(state.selected.set)[state.selected.index];
      if (c.placed) { focusCube(c); redraw(); }
    }
    if (e.key === "Escape") select(null, null);
  });
  window.addEventListener("resize", redraw);

  // ---- test hook ----------------------------------------------------------------------
  hook.cubeCount = CUBES.length;
  hook.previousCount = PREVS.length;
  hook.pointCount = nPts;
  hook.projectCube = (i, set) => {
    const c = cubeSet(set || "current")[i];
    if (!c || !c.placed) return null;
    const m = matrices(), p = c.g.c;
    const x = m[0] * p[0] + m[4] * p[1] + m[8] * p[2] + m[12];
    const y = m[1] * p[0] + m[5] * p[1] + m[9] * p[2] + m[13];
    const w = m[3] * p[0] + m[7] * p[1] + m[11] * p[2] + m[15];
    if (w <= 0) return null;
    const rect = canvas.getBoundingClientRect();
    return { x: rect.left + (x / w + 1) / 2 * rect.width,
      y: rect.top + (1 - y / w) / 2 * rect.height };
  };
  hook.select = (i, set) => select(set || "current", i);
  hook.selected = () => (state.selected ? Object.assign({}, state.selected,
    { defect_uid: cubeSet(state.selected.set)[state.selected.index].props.defect_uid }) : null);
  hook.focus = (i, set) => { focusCube(cubeSet(set || "current")[i]); draw(); };
  hook.setCubeScale = (s) => { state.cubeScale = s; draw(); };
  hook.cameraDistance = () => cam.dist;
  hook.draw = draw;

  fit();
  if (gl) {
    try {
      initGL();
    } catch (err) {
      hook.errors.push(String(err));
      throw err;
    }
  } else {
    const m = $("bp-nogl");
    m.hidden = false;
    m.textContent = "WebGL is not available in this browser, so the 3-D view cannot be drawn. "
      + "The defect list and properties still work; try another browser or enable "
      + "hardware acceleration.";
  }
  update();
  draw();
  hook.ready = true;
})();
"""
