"""Defects in world coordinates on element surfaces, their growth over dates, and the
distractors that look like defects but are not.

Defects (AASHTO MBEI defect numbers in brackets)
-------------------------------------------------
``crack`` [1130]
    One or two polylines (a crack and maybe a branch) drawn as a correlated random walk on
    a surface, 5 mm steps, with a width per vertex between 0.1 and 3 mm, widest in the
    middle and tapering to the tips. Direction follows the element: flexural cracks rise
    from girder soffits, shear cracks run diagonally near supports, deck cracks are
    transverse, wall and column cracks vertical.
``pattern_cracking`` [1130]
    Map cracking: the edges of a jittered Voronoi tessellation inside a region, hairline to
    0.4 mm wide. Its ``area_m2`` is the region's.
``spall`` [1080, with exposed rebar 1090]
    An irregular area (a star-shaped polygon), 10-40 mm deep, with exposed bars when large.

A defect is stored in its surface's texture coordinates (metres) and converted to the
world frame for the truth files; ``defect_id`` stays the same across dates. Date index
``k`` is reached from the first date's defects by ``k`` growth steps, each drawn from its
own random stream: cracks lengthen at their tips (the earlier polyline stays an exact
prefix or infix) and widen, spalls enlarge about their centre, and new defects appear.

Distractors
-----------
Formwork joints and tie holes (straight thin lines and dots on cast-in-place faces),
contraction joints in parapets, lane markings, water streaks, efflorescence, rust and dirt
stains. They are rendered into the surface appearance and listed in the truth so that
false positives of a detector can be attributed.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import cv2
import numpy as np

from bridge_pipeline.core.aashto import CRACK_MODERATE_MIN_MM, crack_condition_state
from bridge_pipeline.synthetic.bridges import Scene
from bridge_pipeline.synthetic.geometry import Surface, inside_polygon_2d

__all__ = [
    "AASHTO_DEFECTS",
    "Defect",
    "Distractors",
    "condition_state",
    "defects_for_date",
    "defects_for_dates",
    "make_distractors",
]

AASHTO_DEFECTS = {"crack": 1130, "pattern_cracking": 1130, "spall": 1080, "exposed_rebar": 1090}

STEP_M = 0.005
MIN_WIDTH_MM = 0.1
MAX_WIDTH_MM = 3.0

# (element type, surface roles, weight) where cracks are drawn; the heading rule per role
_CRACK_SITES: list[tuple[str, tuple[str, ...], float]] = [
    ("girder", ("side",), 5.0),
    ("girder", ("bottom",), 1.0),
    ("box_girder", ("side",), 5.0),
    ("box_girder", ("bottom",), 2.0),
    ("deck", ("bottom",), 4.0),
    ("deck", ("top",), 2.0),
    ("slab", ("bottom",), 5.0),
    ("slab", ("top",), 2.0),
    ("slab", ("side",), 1.0),
    ("pier_cap", ("side",), 2.0),
    ("column", ("side",), 1.0),
    ("pier_wall", ("side",), 4.0),
    ("abutment", ("side",), 3.0),
    ("wingwall", ("side",), 1.5),
    ("railing", ("side",), 2.0),
]
_SPALL_SITES: list[tuple[str, tuple[str, ...], float]] = [
    ("girder", ("side", "bottom"), 2.0),
    ("box_girder", ("side", "bottom"), 2.0),
    ("deck", ("bottom",), 2.0),
    ("slab", ("bottom", "side"), 2.0),
    ("pier_cap", ("side", "bottom"), 2.0),
    ("column", ("side",), 1.0),
    ("pier_wall", ("side",), 2.0),
    ("abutment", ("side",), 2.0),
    ("railing", ("side",), 2.0),
]
_PATTERN_SITES: list[tuple[str, tuple[str, ...], float]] = [
    ("deck", ("bottom", "top"), 2.0),
    ("slab", ("bottom", "top"), 2.0),
    ("pier_wall", ("side",), 2.0),
    ("abutment", ("side",), 2.0),
    ("wingwall", ("side",), 1.0),
    ("pier_cap", ("side",), 1.0),
    ("railing", ("side",), 1.0),
]


@dataclasses.dataclass(frozen=True)
class Defect:
    """One defect at one date, in its surface's texture coordinates (metres)."""

    defect_id: str
    kind: str
    surface_id: int
    polylines_uv_m: tuple[np.ndarray, ...] = ()
    widths_mm: tuple[np.ndarray, ...] = ()
    polygon_uv_m: np.ndarray | None = None
    depth_mm: float = 0.0
    rebar_uv_m: tuple[np.ndarray, ...] = ()
    status: str = "existing"  # "new", "grown", "unchanged" or "existing" (first date)
    first_date_index: int = 0

    def polylines_world(self, surface: Surface) -> list[np.ndarray]:
        return [surface.from_uv_m(p) for p in self.polylines_uv_m]

    @property
    def length_m(self) -> float:
        return float(
            sum(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in self.polylines_uv_m)
        )

    @property
    def max_width_mm(self) -> float:
        return float(max((w.max() for w in self.widths_mm), default=0.0))

    @property
    def mean_width_mm(self) -> float:
        """Length-weighted mean width."""
        num = den = 0.0
        for p, w in zip(self.polylines_uv_m, self.widths_mm, strict=True):
            seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
            num += float(np.sum(seg * 0.5 * (w[1:] + w[:-1])))
            den += float(seg.sum())
        return num / den if den > 0 else 0.0

    @property
    def area_m2(self) -> float:
        """Crack: opening area (length x width); spall, pattern: the outlined area."""
        if self.polygon_uv_m is not None:
            x, y = self.polygon_uv_m[:, 0], self.polygon_uv_m[:, 1]
            return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
        return self.mean_width_mm * 1e-3 * self.length_m


def condition_state(defect: Defect) -> int:
    """AASHTO condition state (1-4) of a defect for RC elements (MBEI defect 1130/1080).

    Cracks: CS1 below 0.3 mm (0.012 in), CS2 up to 1.25 mm (0.05 in), CS3 wider (the
    shared rule :func:`bridge_pipeline.core.aashto.crack_condition_state`); pattern
    cracking wider than 0.3 mm is taken as heavy (CS3), else CS2; spalls CS2, CS3 with
    exposed rebar.
    """
    if defect.kind == "crack":
        return crack_condition_state(defect.max_width_mm).state
    if defect.kind == "pattern_cracking":
        return 3 if defect.max_width_mm > CRACK_MODERATE_MIN_MM else 2
    if defect.kind == "spall":
        return 3 if defect.rebar_uv_m else 2
    return 1


def _pick_site(scene: Scene, rng, sites) -> tuple[int, Surface]:
    cands: list[tuple[int, float]] = []
    for etype, roles, weight in sites:
        for sid, s in enumerate(scene.surfaces):
            e = scene.element_of_surface(sid)
            if e.type != etype or s.role not in roles or scene.surface_hidden[sid] > 0.9:
                continue
            area = scene.surface_area_m2[sid] * (1.0 - scene.surface_hidden[sid])
            if min(s.extent_m) < 0.15:
                continue
            cands.append((sid, weight * math.sqrt(area)))
    if not cands:
        raise ValueError(f"the {scene.family} scene has no surface for these defects")
    w = np.array([c[1] for c in cands])
    k = int(rng.choice(len(cands), p=w / w.sum()))
    sid = cands[k][0]
    return sid, scene.surfaces[sid]


def _valid_mask(scene: Scene, sid: int, uv: np.ndarray, margin_m: float = 0.02) -> np.ndarray:
    s = scene.surfaces[sid]
    ok = s.contains_uv(uv, margin_m=margin_m)
    if ok.any():
        idx = np.nonzero(ok)[0]
        ok[idx] = ~scene.is_hidden(s.from_uv_m(uv[idx]), s.normal_world, offset_m=0.003)
    return ok


def _walk(
    rng: np.random.Generator,
    scene: Scene,
    sid: int,
    start_uv: np.ndarray,
    heading: float,
    length_m: float,
    *,
    meander: float = 0.045,
) -> np.ndarray:
    """Correlated random walk from ``start_uv``; stops at the surface edge or a hidden area."""
    n = max(2, int(length_m / STEP_M))
    # slowly varying heading (AR(1) meander) plus rare kinks
    ar = np.zeros(n)
    noise = rng.normal(0.0, meander, n)
    for i in range(1, n):
        ar[i] = 0.97 * ar[i - 1] + noise[i]
    kinks = np.where(rng.random(n) < 0.008, rng.normal(0.0, 0.45, n), 0.0)
    theta = heading + ar + np.cumsum(kinks) + rng.normal(0.0, 0.12, n)
    steps = STEP_M * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    pts = np.concatenate([start_uv[None, :], start_uv + np.cumsum(steps, axis=0)])
    ok = _valid_mask(scene, sid, pts)
    bad = np.nonzero(~ok)[0]
    end = int(bad[0]) if len(bad) else len(pts)
    return pts[:end]


def _width_profile(rng, n: int, w_max: float) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    base = 0.12 + 0.88 * np.sin(np.pi * s) ** 0.7
    wob = np.convolve(rng.normal(0, 1, n + 40), np.ones(41) / 41, mode="valid")[:n]
    w = w_max * base * (1.0 + 0.9 * wob)
    return np.clip(w, MIN_WIDTH_MM, MAX_WIDTH_MM)


def _crack_heading(scene: Scene, sid: int, uv: np.ndarray, rng) -> tuple[float, np.ndarray]:
    """Heading (radians in the surface's (u, v)) and maybe a moved start for a crack."""
    s = scene.surfaces[sid]
    e = scene.element_of_surface(sid)
    eu, ev = s.extent_m
    if e.type in ("girder", "box_girder") and s.role == "side":
        frac = uv[0] / max(eu, 1e-6)
        start = np.array([uv[0], 0.03])  # from the soffit edge up
        if frac < 0.2 or frac > 0.8:  # shear cracks near supports lean toward the support
            lean = 1.0 if frac < 0.5 else -1.0
            return math.pi / 2 + lean * rng.uniform(0.45, 0.8), start
        return math.pi / 2 + rng.normal(0, 0.12), start
    if s.role in ("bottom", "top") and e.type in ("deck", "slab", "girder", "box_girder"):
        # transverse cracks: across the bridge axis (u runs along the axis)
        return math.pi / 2 + rng.normal(0, 0.2) + (math.pi if rng.random() < 0.5 else 0), uv
    if e.type == "railing":
        return math.pi / 2 + rng.normal(0, 0.08), np.array([uv[0], 0.03])
    if e.type in ("pier_wall", "abutment", "column", "wingwall", "pier_cap"):
        if rng.random() < 0.7:
            return math.pi / 2 + rng.normal(0, 0.15), np.array([uv[0], min(uv[1], 0.25 * ev)])
        return rng.uniform(0, 2 * math.pi), uv
    return rng.uniform(0, 2 * math.pi), uv


def _new_crack(scene: Scene, rng, defect_id: str, date_index: int) -> Defect | None:
    for _ in range(30):
        sid, s = _pick_site(scene, rng, _CRACK_SITES)
        uv0 = rng.uniform(0.05, 0.95, 2) * s.extent_m
        heading, start = _crack_heading(scene, sid, uv0, rng)
        if not _valid_mask(scene, sid, start[None, :])[0]:
            continue
        length = float(rng.uniform(0.35, 2.2))
        pts = _walk(rng, scene, sid, start, heading, length)
        if len(pts) * STEP_M < 0.25:
            continue
        w_max = float(np.exp(rng.uniform(np.log(0.3), np.log(3.0))))
        polylines = [pts]
        widths = [_width_profile(rng, len(pts), w_max)]
        if rng.random() < 0.3 and len(pts) > 60:
            k = int(rng.integers(len(pts) // 4, 3 * len(pts) // 4))
            d = pts[k + 1] - pts[k]
            h = math.atan2(d[1], d[0]) + rng.choice([-1, 1]) * rng.uniform(0.4, 0.9)
            br = _walk(rng, scene, sid, pts[k], h, float(rng.uniform(0.15, 0.5) * length))
            if len(br) > 20:
                wb = _width_profile(rng, len(br), 0.5 * widths[0][k])
                polylines.append(br)
                widths.append(wb)
        return Defect(
            defect_id=defect_id,
            kind="crack",
            surface_id=sid,
            polylines_uv_m=tuple(polylines),
            widths_mm=tuple(widths),
            status="new" if date_index else "existing",
            first_date_index=date_index,
        )
    return None


def _star_polygon(rng, centre: np.ndarray, radius_m: float, n: int = 72) -> np.ndarray:
    th = np.linspace(0, 2 * math.pi, n, endpoint=False)
    r = np.ones(n)
    for k in range(2, 7):
        r += rng.normal(0, 0.22 / k**0.7) * np.cos(k * th + rng.uniform(0, 2 * math.pi))
    r += np.convolve(rng.normal(0, 0.06, n + 6), np.ones(7) / 7, mode="valid")[:n]
    r = np.clip(r, 0.45, 1.6) * radius_m
    return centre + np.stack([r * np.cos(th), r * np.sin(th)], axis=1)


def _rebar(rng, poly: np.ndarray) -> tuple[np.ndarray, ...]:
    """Exposed bars: lines along u through the spall, clipped to its inner part."""
    c = poly.mean(axis=0)
    span = poly.max(axis=0) - poly.min(axis=0)
    bars = []
    for off in rng.choice([-0.3, 0.0, 0.3], size=int(rng.integers(1, 3)), replace=False):
        y = c[1] + off * span[1]
        xs = np.linspace(poly[:, 0].min(), poly[:, 0].max(), 200)
        pts = np.stack([xs, np.full_like(xs, y)], axis=1)
        inside = inside_polygon_2d(pts, _shrink(poly, 0.7))
        if inside.sum() > 10:
            sel = np.nonzero(inside)[0]
            bars.append(pts[sel[0] : sel[-1] + 1])
    return tuple(bars)


def _shrink(poly: np.ndarray, f: float) -> np.ndarray:
    c = poly.mean(axis=0)
    return c + f * (poly - c)


def _new_spall(scene: Scene, rng, defect_id: str, date_index: int) -> Defect | None:
    for _ in range(40):
        sid, s = _pick_site(scene, rng, _SPALL_SITES)
        radius = float(rng.uniform(0.07, 0.3))
        radius = min(radius, 0.3 * float(min(s.extent_m)))
        if radius < 0.05:
            continue
        c = rng.uniform(0, 1, 2) * (s.extent_m - 2.4 * radius) + 1.2 * radius
        poly = _star_polygon(rng, c, radius)
        if not _valid_mask(scene, sid, np.concatenate([poly, c[None, :]]), margin_m=0.02).all():
            continue
        rebar = _rebar(rng, poly) if radius > 0.16 else ()
        return Defect(
            defect_id=defect_id,
            kind="spall",
            surface_id=sid,
            polygon_uv_m=poly,
            depth_mm=round(float(rng.uniform(10, 40)), 1),
            rebar_uv_m=rebar,
            status="new" if date_index else "existing",
            first_date_index=date_index,
        )
    return None


def _voronoi_edges(
    seeds: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Voronoi edges of 2-D ``seeds`` (metres) lying inside the box ``[lo, hi]``."""
    scale = 1000.0  # Subdiv2D works in an integer rectangle: use millimetres
    pad = 1.0
    x0, y0 = (seeds.min(axis=0) - pad) * scale
    x1, y1 = (seeds.max(axis=0) + pad) * scale
    sub = cv2.Subdiv2D((math.floor(x0), math.floor(y0), math.ceil(x1 - x0), math.ceil(y1 - y0)))
    sub.insert([(float(x), float(y)) for x, y in seeds * scale])
    facets, _ = sub.getVoronoiFacetList([])
    seen: set[tuple] = set()
    edges = []
    for f in facets:
        f = np.asarray(f, dtype=float) / scale
        for i in range(len(f)):
            a, b = f[i], f[(i + 1) % len(f)]
            key = tuple(sorted([tuple(np.round(a, 6)), tuple(np.round(b, 6))]))
            if key in seen:
                continue
            seen.add(key)
            inside = np.all(a >= lo) and np.all(a <= hi) and np.all(b >= lo) and np.all(b <= hi)
            if inside and np.linalg.norm(b - a) > 1e-4:
                edges.append((a, b))
    return edges


def _new_pattern(scene: Scene, rng, defect_id: str, date_index: int) -> Defect | None:
    for _ in range(40):
        sid, s = _pick_site(scene, rng, _PATTERN_SITES)
        size = np.minimum(rng.uniform(0.6, 1.5, 2), 0.8 * s.extent_m)
        if size.min() < 0.3:
            continue
        lo = rng.uniform(0, 1, 2) * (s.extent_m - size)
        hi = lo + size
        rect = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
        if not _valid_mask(
            scene, sid, np.concatenate([rect, [(lo + hi) / 2]]), margin_m=0.01
        ).all():
            continue
        cell = float(rng.uniform(0.12, 0.25))
        n_pts = max(8, int(np.prod(size + 2 * cell) / cell**2))
        seeds = rng.uniform(lo - cell, hi + cell, (n_pts, 2))
        polylines, widths = [], []
        for pa, pb in _voronoi_edges(seeds, lo, hi):
            seg = np.linalg.norm(pb - pa)
            m = max(2, int(seg / STEP_M))
            t = np.linspace(0, 1, m)[:, None]
            normal = np.array([-(pb - pa)[1], (pb - pa)[0]]) / max(seg, 1e-9)
            jit = np.cumsum(rng.normal(0, 0.0008, m))
            jit -= np.linspace(jit[0], jit[-1], m)  # endpoints stay on the Voronoi vertices
            pts = pa + t * (pb - pa) + jit[:, None] * normal
            polylines.append(pts)
            widths.append(np.clip(rng.uniform(0.1, 0.35) * (0.7 + 0.3 * rng.random(m)), 0.1, 0.4))
        if len(polylines) < 5:
            continue
        return Defect(
            defect_id=defect_id,
            kind="pattern_cracking",
            surface_id=sid,
            polylines_uv_m=tuple(polylines),
            widths_mm=tuple(widths),
            polygon_uv_m=rect,
            status="new" if date_index else "existing",
            first_date_index=date_index,
        )
    return None


def _grow_crack(scene: Scene, d: Defect, rng) -> Defect:
    main = d.polylines_uv_m[0]
    factor = float(rng.uniform(1.15, 1.6))
    new_lines = [p for p in d.polylines_uv_m]
    new_widths = [np.clip(ww * factor, MIN_WIDTH_MM, MAX_WIDTH_MM) for ww in d.widths_mm]
    length = float(np.linalg.norm(np.diff(main, axis=0), axis=1).sum())
    for end in ("tail", "head"):
        if end == "head" and rng.random() > 0.35:
            continue
        pts = new_lines[0]
        if end == "tail":
            tip, prev = pts[-1], pts[-6] if len(pts) > 6 else pts[0]
        else:
            tip, prev = pts[0], pts[5] if len(pts) > 6 else pts[-1]
        h = math.atan2(tip[1] - prev[1], tip[0] - prev[0])
        ext = _walk(rng, scene, d.surface_id, tip, h, length * float(rng.uniform(0.12, 0.45)))
        if len(ext) < 3:
            continue
        ext = ext[1:]
        tip_w = float(new_widths[0][-1] if end == "tail" else new_widths[0][0])
        ext_w = np.clip(np.linspace(tip_w, MIN_WIDTH_MM, len(ext)), MIN_WIDTH_MM, MAX_WIDTH_MM)
        if end == "tail":
            new_lines[0] = np.concatenate([pts, ext])
            new_widths[0] = np.concatenate([new_widths[0], ext_w])
        else:
            new_lines[0] = np.concatenate([ext[::-1], pts])
            new_widths[0] = np.concatenate([ext_w[::-1], new_widths[0]])
    return dataclasses.replace(
        d, polylines_uv_m=tuple(new_lines), widths_mm=tuple(new_widths), status="grown"
    )


def _grow_spall(scene: Scene, d: Defect, rng) -> Defect:
    assert d.polygon_uv_m is not None
    c = d.polygon_uv_m.mean(axis=0)
    for f in (float(rng.uniform(1.1, 1.3)), 1.08):
        poly = c + f * (d.polygon_uv_m - c)
        if _valid_mask(scene, d.surface_id, poly, margin_m=0.01).all():
            rebar = tuple(c + f * (r - c) for r in d.rebar_uv_m)
            return dataclasses.replace(
                d,
                polygon_uv_m=poly,
                rebar_uv_m=rebar,
                depth_mm=round(min(d.depth_mm * 1.15, 60.0), 1),
                status="grown",
            )
    return dataclasses.replace(d, status="unchanged")


def _base_defects(scene: Scene, rng, counts: dict[str, int]) -> list[Defect]:
    out: list[Defect] = []
    makers = {"crack": _new_crack, "pattern_cracking": _new_pattern, "spall": _new_spall}
    for kind in ("crack", "pattern_cracking", "spall"):
        for _ in range(counts.get(kind, 0)):
            d = makers[kind](scene, rng, f"D-{len(out) + 1:04d}", 0)
            if d is not None:
                out.append(d)
    return out


def defects_for_dates(
    scene: Scene,
    seed_seq: np.random.SeedSequence,
    n_dates: int,
    *,
    cracks: int = 14,
    pattern_areas: int = 2,
    spalls: int = 3,
    new_cracks_per_date: int = 3,
) -> list[list[Defect]]:
    """Defects at date indices ``0 .. n_dates - 1`` (0 = first date).

    Deterministic for ``seed_seq``: the first date's defects come from one stream and
    each later step from its own, so date ``k`` is the same whichever later dates exist.
    """
    if n_dates < 1:
        raise ValueError(f"n_dates must be >= 1, got {n_dates}")
    base_rng = np.random.default_rng(_child(seed_seq, 0))
    defects = _base_defects(
        scene, base_rng, {"crack": cracks, "pattern_cracking": pattern_areas, "spall": spalls}
    )
    history = [defects]
    for step in range(1, n_dates):
        rng = np.random.default_rng(_child(seed_seq, step))
        grown: list[Defect] = []
        for d in defects:
            if d.kind == "crack" and rng.random() < 0.65:
                grown.append(_grow_crack(scene, d, rng))
            elif d.kind == "pattern_cracking" and rng.random() < 0.5:
                f = float(rng.uniform(1.05, 1.25))
                ws = tuple(np.clip(w * f, MIN_WIDTH_MM, 0.6) for w in d.widths_mm)
                grown.append(dataclasses.replace(d, widths_mm=ws, status="grown"))
            elif d.kind == "spall" and rng.random() < 0.4:
                grown.append(_grow_spall(scene, d, rng))
            else:
                grown.append(dataclasses.replace(d, status="unchanged"))
        n_next = len(grown)
        for _ in range(new_cracks_per_date):
            nd = _new_crack(scene, rng, f"D-{n_next + 1:04d}", step)
            if nd is not None:
                grown.append(nd)
                n_next += 1
        if rng.random() < 0.5:
            nd = _new_spall(scene, rng, f"D-{n_next + 1:04d}", step)
            if nd is not None:
                grown.append(nd)
        defects = grown
        history.append(defects)
    return history


def defects_for_date(
    scene: Scene, seed_seq: np.random.SeedSequence, date_index: int, **counts: int
) -> list[Defect]:
    """Defects at one date index; see :func:`defects_for_dates`."""
    if date_index < 0:
        raise ValueError(f"date_index must be >= 0, got {date_index}")
    return defects_for_dates(scene, seed_seq, date_index + 1, **counts)[-1]


def _child(seed_seq: np.random.SeedSequence, k: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(
        entropy=seed_seq.entropy, spawn_key=(*seed_seq.spawn_key, 7001, k)
    )


# ----------------------------------------------------------------------------- distractors


@dataclasses.dataclass(frozen=True)
class Distractors:
    """Defect look-alikes per surface (texture coordinates in metres).

    ``joints[sid]`` = (period_u_m, period_v_m, offset_u_m, offset_v_m, width_m, contrast)
    with a period of 0 for no joints in that direction; ``tie_holes[sid]`` = (period_u_m,
    period_v_m, offset_u_m, offset_v_m, radius_m); ``markings[sid]`` = list of
    (v_centre_m, width_m, rgb, dash_period_m, dash_length_m) stripes along u;
    ``stains[sid]`` = list of dicts (kind, centre_uv_m, size_uv_m, rgb factor).
    """

    joints: dict[int, tuple[float, float, float, float, float, float]]
    tie_holes: dict[int, tuple[float, float, float, float, float]]
    markings: dict[int, list[tuple[float, float, tuple[float, float, float], float, float]]]
    stains: dict[int, list[dict[str, Any]]]


def make_distractors(scene: Scene, rng: np.random.Generator) -> Distractors:
    """Draw the defect look-alikes of every visible surface (texture coordinates, metres).

    Per surface, in surface order: formwork or contraction joints (and tie holes), lane
    markings on the deck top, then stains on bridge elements.
    """
    joints: dict[int, tuple[float, float, float, float, float, float]] = {}
    ties: dict[int, tuple[float, float, float, float, float]] = {}
    markings: dict[int, list] = {}
    stains: dict[int, list[dict[str, Any]]] = {}
    for sid, s in enumerate(scene.surfaces):
        if scene.surface_hidden[sid] > 0.999:
            continue
        e = scene.element_of_surface(sid)
        joint, tie = _joints(e.type, s.role, rng)
        if joint is not None:
            joints[sid] = joint
        if tie is not None:
            ties[sid] = tie
        if e.type in ("deck", "slab") and s.role == "top":
            markings[sid] = _lane_markings(scene, s.extent_m[1])
        if not e.is_bridge:
            continue
        lst = _stains(e.type, s, rng)
        if lst:
            stains[sid] = lst
    return Distractors(joints, ties, markings, stains)


def _joints(
    etype: str, role: str, rng: np.random.Generator
) -> tuple[
    tuple[float, float, float, float, float, float] | None,
    tuple[float, float, float, float, float] | None,
]:
    """Joints (and tie holes) of a surface of an ``etype`` element with ``role``, or None:
    formwork panels on cast-in-place substructure faces and deck soffits, contraction
    joints in parapets (periods, offsets, widths in metres; see :class:`Distractors`)."""
    if etype in ("pier_wall", "abutment", "wingwall", "pier_cap", "column") and role == "side":
        # plywood form panels 1.22 x 2.44 m; joints 3-5 mm, lighter or darker than the face
        pu, pv = (2.44, 1.22) if rng.random() < 0.5 else (1.22, 2.44)
        if etype == "column":
            pu = 0.0
        joint = (
            pu,
            pv,
            float(rng.uniform(0, pu or 1)),
            float(rng.uniform(0, pv)),
            float(rng.uniform(0.003, 0.005)),
            float(rng.choice([-1, 1]) * rng.uniform(0.08, 0.16)),
        )
        if etype == "column":
            return joint, None
        tie = (
            0.61,
            0.61,
            float(rng.uniform(0, 0.61)),
            float(rng.uniform(0, 0.61)),
            float(rng.uniform(0.011, 0.016)),
        )
        return joint, tie
    if etype == "railing" and role == "side":
        # contraction (V-groove) joints every 3-4.5 m: crack-like vertical lines
        return (
            float(rng.uniform(3.0, 4.5)),
            0.0,
            float(rng.uniform(0, 3)),
            0.0,
            0.012,
            -0.35,
        ), None
    if etype in ("deck", "slab") and role == "bottom":
        return (
            2.44,
            1.22,
            float(rng.uniform(0, 2.44)),
            float(rng.uniform(0, 1.22)),
            0.004,
            float(rng.choice([-1, 1]) * rng.uniform(0.06, 0.12)),
        ), None
    return None, None


def _lane_markings(
    scene: Scene, ev: float
) -> list[tuple[float, float, tuple[float, float, float], float, float]]:
    """Lane lines along the axis of a deck top ``ev`` metres wide (in v): edge lines 0.6 m
    in from the parapets and a dashed centre line."""
    hw = scene.layout["half_width_m"]
    w_in = 2 * (hw - scene.params["parapet_thickness_m"])
    v0 = (ev - w_in) / 2
    white, yellow = (0.75, 0.75, 0.72), (0.75, 0.55, 0.08)
    return [
        (v0 + 0.6, 0.12, white, 0.0, 0.0),
        (ev - v0 - 0.6, 0.12, white, 0.0, 0.0),
        (ev / 2, 0.12, yellow, 12.0, 3.0),
    ]


def _stains(etype: str, s: Surface, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Stains of a bridge element's surface (texture coordinates, metres): water streaks
    and dirt on sides, efflorescence on soffits, and sometimes a rust stain."""
    eu, ev = s.extent_m
    lst = []
    if s.role == "side" and etype in (
        "girder",
        "box_girder",
        "pier_cap",
        "abutment",
        "pier_wall",
        "wingwall",
        "railing",
        "slab",
        "deck",
    ):
        for _ in range(int(rng.integers(0, 4))):
            # water streaks run down from the top edge
            lst.append(
                {
                    "kind": "water_streak",
                    "centre_uv_m": [float(rng.uniform(0, eu)), ev],
                    "size_uv_m": [
                        float(rng.uniform(0.1, 0.5)),
                        float(rng.uniform(0.3, 0.9) * ev),
                    ],
                    "factor": 0.72,
                }
            )
        if rng.random() < 0.5:
            lst.append(
                {
                    "kind": "dirt",
                    "centre_uv_m": [float(rng.uniform(0, eu)), 0.0],
                    "size_uv_m": [float(rng.uniform(0.5, 3.0)), float(rng.uniform(0.2, 0.8))],
                    "factor": 0.75,
                }
            )
    if s.role == "bottom" and etype in ("deck", "slab", "pier_cap"):
        for _ in range(int(rng.integers(1, 4))):
            lst.append(
                {
                    "kind": "efflorescence",
                    "centre_uv_m": [float(rng.uniform(0, eu)), float(rng.uniform(0, ev))],
                    "size_uv_m": [float(rng.uniform(0.15, 0.6))] * 2,
                    "factor": 1.45,
                }
            )
    if rng.random() < 0.25:
        lst.append(
            {
                "kind": "rust_stain",
                "centre_uv_m": [float(rng.uniform(0, eu)), float(rng.uniform(0, ev))],
                "size_uv_m": [float(rng.uniform(0.05, 0.2)), float(rng.uniform(0.2, 0.6))],
                "factor": 0.8,
            }
        )
    return lst
