"""Parametric concrete bridges and their surroundings.

Families
--------
``girder``
    Multi-girder bridge: RC deck on open RC girders (T-beams), diaphragms at the
    supports, multi-column piers with a pier cap, cantilever abutments with backwalls
    and wing walls, concrete parapets, approach embankments.
``box_girder``
    The same layout on spread RC box girders (closed web).
``slab``
    RC slab bridge on pier walls with chamfered ends, abutments, wing walls, parapets.

Dimensions are metres, drawn by the seed from ranges typical of short highway bridges
(spans 8-14 m, decks 8-11 m wide, 3-6 m clearance). The scene also holds ground (grass),
a creek with banks and water under one span, approach roads, trees and bushes, so that
point-cloud clean-up and segmentation have something to reject.

Frames: the bridge is built in a *bridge frame* (x along the bridge axis, y across, z up,
origin at the deck centre on the ground) and placed in the world frame (see
:mod:`bridge_pipeline.synthetic.geo`) by a rotation about z by the bridge's azimuth;
everything stored in a :class:`Scene` is in the world frame.

Element numbers follow the AASHTO Manual for Bridge Element Inspection (national bridge
elements for reinforced concrete); diaphragms and wing walls are not national elements and
carry no number.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np

from bridge_pipeline.core.aashto import AASHTO_ELEMENTS
from bridge_pipeline.core.units import FT_PER_M
from bridge_pipeline.synthetic.geometry import (
    Solid,
    Surface,
    box_vertices,
    make_prism,
    make_surface,
)
from bridge_pipeline.synthetic.raycast import PrimitiveTable

__all__ = [
    "AASHTO_ELEMENTS",
    "BRIDGE_FAMILIES",
    "LAS_CLASSES",
    "Element",
    "Scene",
    "build_scene",
]

BRIDGE_FAMILIES = ("girder", "box_girder", "slab")


# LAS 1.4 classification codes used for the labelled point sample
LAS_CLASSES: dict[str, int] = {
    "ground": 2,
    "low_vegetation": 3,
    "high_vegetation": 5,
    "water": 9,
    "road_surface": 11,
    "bridge_deck": 17,
}


@dataclasses.dataclass(frozen=True)
class Element:
    """A bridge element or a piece of the surroundings.

    ``element_id`` is a stable slug (``girder-s1-g2``); ``type`` is a key of
    :data:`AASHTO_ELEMENTS` for bridge elements, or ``ground``, ``water``, ``embankment``,
    ``road``, ``vegetation`` for the surroundings.
    """

    element_id: str
    name: str
    type: str
    solids: tuple[Solid, ...] = ()
    open_surfaces: tuple[Surface, ...] = ()
    length_m: float = 0.0  # along its main axis, for quantities in ft

    @property
    def is_bridge(self) -> bool:
        return self.type in AASHTO_ELEMENTS

    @property
    def aashto_element(self) -> int | None:
        return AASHTO_ELEMENTS.get(self.type, (None, None, None))[0]

    @property
    def aashto_name(self) -> str | None:
        return AASHTO_ELEMENTS.get(self.type, (None, None, None))[1]

    @property
    def class_code(self) -> int:
        if self.is_bridge:
            return LAS_CLASSES["bridge_deck"]
        return {
            "ground": LAS_CLASSES["ground"],
            "embankment": LAS_CLASSES["ground"],
            "water": LAS_CLASSES["water"],
            "road": LAS_CLASSES["road_surface"],
            "vegetation": LAS_CLASSES["high_vegetation"],
            "bush": LAS_CLASSES["low_vegetation"],
        }.get(self.type, 1)

    @property
    def surfaces(self) -> tuple[Surface, ...]:
        return tuple(s for so in self.solids for s in so.surfaces) + self.open_surfaces


@dataclasses.dataclass(frozen=True)
class Scene:
    """A bridge and its surroundings, ready to render (world frame, metres).

    Attributes
    ----------
    surfaces : tuple of Surface
        All surfaces, rendered or not; indices are the surface ids used everywhere.
    surface_element : (S,) int
        Element index of each surface.
    surface_hidden : (S,) float
        Fraction of each surface hidden inside other solids (1.0: never visible).
    prims : PrimitiveTable
        Render primitives of the surfaces that can be seen.
    layout : dict
        Bridge-frame key dimensions used by the flight planner (see :func:`build_scene`).
    bridge_from_world : (3, 3) float
        Rotation taking world vectors into the bridge frame (the origins coincide).
    """

    family: str
    bridge_name: str
    params: dict[str, Any]
    azimuth_deg: float
    elements: tuple[Element, ...]
    surfaces: tuple[Surface, ...]
    surface_element: np.ndarray
    surface_hidden: np.ndarray
    prims: PrimitiveTable
    layout: dict[str, float]
    bridge_from_world: np.ndarray

    def element_of_surface(self, surface_id: int) -> Element:
        return self.elements[int(self.surface_element[surface_id])]

    def solids_except(self, element_index: int) -> list[Solid]:
        return [so for i, e in enumerate(self.elements) if i != element_index for so in e.solids]

    @functools.cached_property
    def _solids(self) -> tuple[list, np.ndarray]:
        """All solids and their axis-aligned bounding boxes ``(n, 2, 3)``."""
        solids = [so for e in self.elements for so in e.solids]
        boxes = np.array(
            [[so.vertices_world_m.min(axis=0), so.vertices_world_m.max(axis=0)] for so in solids]
        )
        return solids, boxes

    def is_hidden(
        self, xyz_world: np.ndarray, normal: np.ndarray, *, offset_m: float = 0.003
    ) -> np.ndarray:
        """Whether surface points ``(n, 3)`` (with outward ``normal``) lie inside any solid
        or below the terrain."""
        probe = np.atleast_2d(xyz_world) + offset_m * np.asarray(normal)
        hidden = np.zeros(len(probe), dtype=bool)
        if len(probe) == 0:
            return hidden
        solids, boxes = self._solids
        lo, hi = probe.min(axis=0), probe.max(axis=0)
        near = np.flatnonzero(np.all(boxes[:, 0] <= hi, axis=1) & np.all(boxes[:, 1] >= lo, axis=1))
        for i in near:
            hidden |= solids[i].contains(probe, tol_m=1e-4)
        # below the terrain (a solid's bottom face sitting on the ground)
        hidden |= probe[:, 2] < self.terrain_height(probe) - 1e-4
        return hidden

    @functools.cached_property
    def surface_area_m2(self) -> np.ndarray:
        return np.array([s.area_m2 for s in self.surfaces])

    @functools.cached_property
    def caster_prims(self) -> PrimitiveTable:
        """Primitives that can cast shadows or cover: everything but open ground and water."""
        keep = np.array(
            [
                self.elements[self.surface_element[s]].type not in ("ground", "water")
                for s in self.prims.surface
            ]
        )
        p = self.prims
        return PrimitiveTable(
            p.p0[keep],
            p.e1[keep],
            p.e2[keep],
            p.triangle[keep],
            p.surface[keep],
            p.normal[keep],
            p.two_sided[keep],
        )

    def terrain_height(self, xyz_world: np.ndarray) -> np.ndarray:
        """Terrain height (m) under world points ``(n, 3)``, from the creek profile."""
        xb = np.atleast_2d(xyz_world) @ self.bridge_from_world[0]
        lay = self.layout
        xc, half, run, depth = (
            lay["creek_x_m"],
            lay["creek_half_width_m"],
            lay["bank_run_m"],
            lay["creek_depth_m"],
        )
        d = np.abs(xb - xc)
        return np.where(
            d <= half, -depth, np.where(d <= half + run, -depth * (half + run - d) / run, 0.0)
        )

    def to_bridge(self, xyz_world: np.ndarray) -> np.ndarray:
        return np.atleast_2d(xyz_world) @ self.bridge_from_world.T

    def to_world(self, xyz_bridge: np.ndarray) -> np.ndarray:
        return np.atleast_2d(xyz_bridge) @ self.bridge_from_world


class _Builder:
    """Accumulates elements built in the bridge frame, stored in the world frame."""

    def __init__(self, world_from_bridge: np.ndarray):
        self.R = world_from_bridge
        self.ux = world_from_bridge[:, 0]
        self.elements: list[Element] = []

    def w(self, p_bridge) -> np.ndarray:
        return np.atleast_2d(np.asarray(p_bridge, dtype=float)) @ self.R.T

    def box(self, lo, hi, material: str | dict[str, str] = "concrete") -> Solid:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        centre = (lo + hi) / 2
        base, h = box_vertices(self.w(centre)[0], (hi - lo) / 2, self.R.T)
        return make_prism(base, h, material=material, u_hint=self.ux)

    def prism(self, base_bridge, h_bridge, material: str | dict[str, str] = "concrete") -> Solid:
        return make_prism(
            self.w(base_bridge), self.w(h_bridge)[0], material=material, u_hint=self.ux
        )

    def add(self, element_id, name, etype, solids=(), open_surfaces=(), length_m=0.0):
        self.elements.append(
            Element(element_id, name, etype, tuple(solids), tuple(open_surfaces), float(length_m))
        )

    def quad(self, corners_bridge, material: str, role: str, up_hint=(0, 0, 1)) -> Surface:
        return make_surface(
            self.w(corners_bridge),
            material=material,
            role=role,
            u_hint=self.ux,
            outward_hint=self.w(up_hint)[0],
        )


def _u(rng: np.random.Generator, lo: float, hi: float, nd: int = 2) -> float:
    return round(float(rng.uniform(lo, hi)), nd)


def _draw_params(family: str, rng: np.random.Generator, spans: int | None) -> dict[str, Any]:
    if family in ("girder", "box_girder"):
        p: dict[str, Any] = {
            "spans": spans or 2,
            "span_m": _u(rng, 9.0, 12.5),
            "width_m": _u(rng, 8.4, 10.2),
            "deck_thickness_m": _u(rng, 0.19, 0.23, 3),
            "clearance_m": _u(rng, 4.2, 5.2),
            "parapet_height_m": _u(rng, 0.81, 1.0),
            "parapet_thickness_m": _u(rng, 0.3, 0.38),
            "pier_cap_depth_m": _u(rng, 0.75, 0.95),
            "pier_cap_width_m": _u(rng, 1.0, 1.25),
            "column_diameter_m": _u(rng, 0.65, 0.85),
            "abutment_thickness_m": _u(rng, 0.9, 1.2),
            "wingwall_length_m": _u(rng, 3.5, 5.0),
        }
        if family == "girder":
            p["girder_depth_m"] = _u(rng, 0.75, 0.95)
            p["girder_width_m"] = _u(rng, 0.34, 0.42)
            p["girders"] = 4 if p["width_m"] < 9.2 else 5
        else:
            p["girder_depth_m"] = _u(rng, 0.85, 1.05)
            p["girder_width_m"] = _u(rng, 0.95, 1.2)
            p["girders"] = 4
        p["columns"] = 3 if p["width_m"] > 8.8 else 2
        return p
    if family == "slab":
        return {
            "spans": spans or 3,
            "span_m": _u(rng, 7.0, 9.0),
            "width_m": _u(rng, 8.2, 10.0),
            "deck_thickness_m": _u(rng, 0.45, 0.6, 3),
            "clearance_m": _u(rng, 3.6, 4.4),
            "parapet_height_m": _u(rng, 0.81, 1.0),
            "parapet_thickness_m": _u(rng, 0.3, 0.38),
            "pier_wall_thickness_m": _u(rng, 0.5, 0.7),
            "abutment_thickness_m": _u(rng, 0.9, 1.2),
            "wingwall_length_m": _u(rng, 3.5, 5.0),
        }
    raise ValueError(
        f"unknown bridge family {family!r}; choose one of {', '.join(BRIDGE_FAMILIES)}"
    )


def build_scene(
    family: str,
    rng: np.random.Generator,
    *,
    spans: int | None = None,
    azimuth_deg: float | None = None,
    bridge_name: str | None = None,
    with_bridge: bool = True,
) -> Scene:
    """Draw a bridge of ``family`` and its surroundings.

    Parameters
    ----------
    family : {"girder", "box_girder", "slab"}
    rng : numpy.random.Generator
        The only source of randomness.
    spans : int, optional
        Number of spans (1-4); the family's default otherwise (2 girder, 3 slab).
    azimuth_deg : float, optional
        Azimuth of the bridge axis, degrees clockwise from grid north; random otherwise.
    with_bridge : bool
        False: the same site (banks, creek, embankments, roads, trees) with no structure
        on it; every draw is the same as with the bridge.
    """
    if spans is not None and not 1 <= spans <= 4:
        raise ValueError(f"spans must be 1-4, got {spans}")
    p = _draw_params(family, rng, spans)
    az = float(azimuth_deg) if azimuth_deg is not None else round(float(rng.uniform(0, 180)), 1)
    world_from_bridge = _world_from_bridge(az)
    b = _Builder(world_from_bridge)
    d = _deck_dims(family, p)

    # the order of the elements (and of the draws) fixes the surface ids and every later
    # random stream: keep it
    _add_deck_and_parapets(b, d)
    girder_ys = [] if d.slab else _add_girders(b, d, p)
    column_ys = _add_piers(b, d, p)
    wl = p["wingwall_length_m"]
    for ai, (xe, sgn) in enumerate(((d.x0, -1), (d.x1, 1))):
        xbk = _add_abutment(b, d, ai, xe, sgn, wl)
        _add_approach(b, d, ai, xbk, sgn, wl)
    creek = _add_terrain(b, d, rng)
    _add_trees(b, _place_trees(d, creek, rng), rng)
    _add_bushes(b, d, creek, rng)

    layout = _layout(d, p, creek, wl, girder_ys, column_ys)
    names = {"girder": "multi-girder", "box_girder": "box-girder", "slab": "slab"}
    default_name = f"Synthetic {names[family]} bridge, {d.n_sp} spans"
    if not with_bridge:
        b.elements = [e for e in b.elements if not e.is_bridge]
        default_name = "Synthetic creek crossing with no bridge"
    return _assemble_scene(
        b,
        family=family,
        bridge_name=bridge_name or default_name,
        params=p,
        azimuth_deg=az,
        layout=layout,
        world_from_bridge=world_from_bridge,
        rng=rng,
    )


def _world_from_bridge(az: float) -> np.ndarray:
    """Rotation ``(3, 3)`` whose columns are the bridge axes in the world frame, for a
    bridge axis at azimuth ``az`` (degrees clockwise from grid north, +y)."""
    a = math.radians(az)
    bx = np.array([math.sin(a), math.cos(a), 0.0])
    by = np.array([-math.cos(a), math.sin(a), 0.0])
    return np.stack([bx, by, [0.0, 0.0, 1.0]], axis=1)


@dataclasses.dataclass(frozen=True)
class _Deck:
    """Key dimensions of the bridge in the bridge frame (metres), from its parameters."""

    family: str
    slab: bool  # slab family: no girders, pier walls
    n_sp: int
    span: float
    W: float  # deck width
    L: float  # deck length
    x0: float  # deck ends along the axis
    x1: float
    hw: float  # half width
    z_soffit: float  # girder bottoms; the slab's underside for the slab family
    z_deck_bot: float
    z_top: float
    ab_t: float  # abutment stem thickness
    seat_len: float  # bearing seat: girders/slab rest this far onto the abutment
    ph: float  # parapet height
    pt: float  # parapet thickness
    pier_xs: list[float]


def _deck_dims(family: str, p: dict[str, Any]) -> _Deck:
    """Deck ends, heights and pier stations (bridge frame, metres) from the drawn ``p``."""
    n_sp, span, W = p["spans"], p["span_m"], p["width_m"]
    L = n_sp * span
    x0, x1 = -L / 2, L / 2
    slab = family == "slab"
    if slab:
        z_soffit = p["clearance_m"]
        z_deck_bot = z_soffit
        z_top = z_soffit + p["deck_thickness_m"]
    else:
        z_soffit = p["clearance_m"]  # girder bottoms
        z_deck_bot = z_soffit + p["girder_depth_m"]
        z_top = z_deck_bot + p["deck_thickness_m"]
    return _Deck(
        family=family,
        slab=slab,
        n_sp=n_sp,
        span=span,
        W=W,
        L=L,
        x0=x0,
        x1=x1,
        hw=W / 2,
        z_soffit=z_soffit,
        z_deck_bot=z_deck_bot,
        z_top=z_top,
        ab_t=p["abutment_thickness_m"],
        seat_len=0.45,
        ph=p["parapet_height_m"],
        pt=p["parapet_thickness_m"],
        pier_xs=[x0 + span * i for i in range(1, n_sp)],
    )


def _add_deck_and_parapets(b: _Builder, d: _Deck) -> None:
    """The deck (or slab) box and the two parapets on its edges."""
    slab = d.slab
    x0, x1, hw, z_top, L = d.x0, d.x1, d.hw, d.z_top, d.L
    deck = b.box(
        [x0, -hw, d.z_deck_bot],
        [x1, hw, z_top],
        {"side": "concrete", "base": "concrete", "cap": "concrete_deck"},
    )
    b.add(
        "deck" if not slab else "slab",
        "Deck slab" if slab else "Deck",
        "slab" if slab else "deck",
        [deck],
        length_m=L,
    )
    ph, pt = d.ph, d.pt
    for side, sgn in (("L", 1), ("R", -1)):
        y_in, y_out = sgn * (hw - pt), sgn * hw
        par = b.box([x0, min(y_in, y_out), z_top], [x1, max(y_in, y_out), z_top + ph])
        b.add(
            f"railing-{side}",
            f"Parapet {'left' if side == 'L' else 'right'}",
            "railing",
            [par],
            length_m=L,
        )


def _add_girders(b: _Builder, d: _Deck, p: dict[str, Any]) -> list[float]:
    """Girders of every span and the diaphragm lines between them; returns the girder
    centre lines ``y`` (bridge frame, metres)."""
    n_sp, hw, z_soffit, z_deck_bot = d.n_sp, d.hw, d.z_soffit, d.z_deck_bot
    x0, x1, pier_xs = d.x0, d.x1, d.pier_xs
    ng, gw, gd = p["girders"], p["girder_width_m"], p["girder_depth_m"]
    overhang = 0.8 if d.family == "girder" else 0.9
    gys = np.linspace(-hw + overhang, hw - overhang, ng)
    girder_ys = [round(float(g), 4) for g in gys]
    gtype = "girder" if d.family == "girder" else "box_girder"
    supports = [x0, *pier_xs, x1]
    for si in range(n_sp):
        xa = supports[si] + (0.0 if si == 0 else 0.03)
        xb = supports[si + 1] - (0.0 if si == n_sp - 1 else 0.03)
        for gi, gy in enumerate(gys):
            g = b.box([xa, gy - gw / 2, z_soffit], [xb, gy + gw / 2, z_deck_bot])
            b.add(
                f"girder-s{si + 1}-g{gi + 1}",
                f"Girder G{gi + 1}, span {si + 1}",
                gtype,
                [g],
                length_m=xb - xa,
            )
    # end and pier diaphragms between girders
    for di, xd in enumerate([x0 + 0.15, *pier_xs, x1 - 0.15]):
        sols = []
        for gi in range(ng - 1):
            ya, yb = gys[gi] + gw / 2, gys[gi + 1] - gw / 2
            if yb - ya < 0.2:
                continue
            sols.append(b.box([xd - 0.13, ya, z_soffit + 0.2 * gd], [xd + 0.13, yb, z_deck_bot]))
        if sols:
            b.add(f"diaphragm-{di + 1}", f"Diaphragm line {di + 1}", "diaphragm", sols)
    return girder_ys


def _add_piers(b: _Builder, d: _Deck, p: dict[str, Any]) -> list[float]:
    """Pier walls (slab family) or pier caps on columns; returns the column centre lines
    ``y`` (bridge frame, metres; empty for walls)."""
    column_ys: list[float] = []
    for pi, xp in enumerate(d.pier_xs):
        if d.slab:
            _add_pier_wall(b, d, p, pi, xp)
        else:
            column_ys = _add_pier_columns(b, d, p, pi, xp)
    return column_ys


def _add_pier_wall(b: _Builder, d: _Deck, p: dict[str, Any], pi: int, xp: float) -> None:
    """Pier ``pi`` of a slab bridge at ``x = xp``: a wall with chamfered ends."""
    t = p["pier_wall_thickness_m"]
    ly = d.hw - 0.35
    c = t / 2 * 0.6
    # chamfered wall: octagonal footprint
    base = [
        [xp - t / 2, -ly + c, 0],
        [xp - t / 2 + c, -ly, 0],
        [xp + t / 2 - c, -ly, 0],
        [xp + t / 2, -ly + c, 0],
        [xp + t / 2, ly - c, 0],
        [xp + t / 2 - c, ly, 0],
        [xp - t / 2 + c, ly, 0],
        [xp - t / 2, ly - c, 0],
    ]
    wall = b.prism(base, [0, 0, d.z_soffit])
    b.add(f"pier-{pi + 1}-wall", f"Pier {pi + 1} wall", "pier_wall", [wall], length_m=2 * ly)


def _add_pier_columns(b: _Builder, d: _Deck, p: dict[str, Any], pi: int, xp: float) -> list[float]:
    """Pier ``pi`` of a girder bridge at ``x = xp``: a cap on 12-sided columns; returns
    the column centre lines ``y`` (metres)."""
    z_soffit = d.z_soffit
    cd, cw = p["pier_cap_depth_m"], p["pier_cap_width_m"]
    ly = d.hw - 0.25
    cap = b.box([xp - cw / 2, -ly, z_soffit - cd], [xp + cw / 2, ly, z_soffit])
    b.add(f"pier-{pi + 1}-cap", f"Pier {pi + 1} cap", "pier_cap", [cap], length_m=2 * ly)
    nc, dia = p["columns"], p["column_diameter_m"]
    cys = np.linspace(-ly + 1.0, ly - 1.0, nc)
    for ci, cy in enumerate(cys):
        ang = np.linspace(0, 2 * np.pi, 13)[:-1] + np.pi / 12
        base = np.stack(
            [xp + dia / 2 * np.cos(ang), cy + dia / 2 * np.sin(ang), np.zeros_like(ang)],
            axis=1,
        )
        col = b.prism(base, [0, 0, z_soffit - cd])
        b.add(
            f"pier-{pi + 1}-column-{ci + 1}",
            f"Pier {pi + 1} column {ci + 1}",
            "column",
            [col],
            length_m=z_soffit - cd,
        )
    return [round(float(c), 4) for c in cys]


def _add_abutment(b: _Builder, d: _Deck, ai: int, xe: float, sgn: int, wl: float) -> float:
    """Abutment ``ai`` at deck end ``xe`` (``sgn`` points away from the bridge): stem,
    backwall and wing walls; returns the ``x`` of the stem's back face (metres)."""
    hw, z_soffit, z_top = d.hw, d.z_soffit, d.z_top
    # stem: front face at the deck end minus the seat, back face ab_t behind it
    xf = xe - sgn * d.seat_len
    xbk = xf + sgn * d.ab_t
    lo_x, hi_x = min(xf, xbk), max(xf, xbk)
    stem = b.box([lo_x, -hw - 0.1, 0.0], [hi_x, hw + 0.1, z_soffit])
    # backwall from the seat to the deck top, behind the deck end
    xw0 = xe
    xw1 = xbk
    backwall = b.box([min(xw0, xw1), -hw - 0.1, z_soffit], [max(xw0, xw1), hw + 0.1, z_top])
    b.add(
        f"abutment-{ai + 1}",
        f"Abutment {ai + 1}",
        "abutment",
        [stem, backwall],
        length_m=d.W + 0.2,
    )
    wsols = []
    for side in (1, -1):
        y_o = side * (hw + 0.1)
        y_i = side * (hw - 0.3)
        xa, xb_ = xbk, xbk + sgn * wl
        z_end = 1.2
        # wing wall: trapezoid in x-z (tall at the abutment, low at its tail), extruded in y
        base = [[xa, y_i, 0], [xb_, y_i, 0], [xb_, y_i, z_end], [xa, y_i, z_top + d.ph]]
        wsols.append(b.prism(base, [0, y_o - y_i, 0]))
    b.add(f"wingwall-{ai + 1}", f"Wing walls, abutment {ai + 1}", "wingwall", wsols, length_m=wl)
    return xbk


def _add_approach(b: _Builder, d: _Deck, ai: int, xbk: float, sgn: int, wl: float) -> None:
    """Approach embankment and road behind abutment ``ai`` (from its back face ``xbk``,
    40 m outward along ``sgn``), between the wing walls, then widening with grass side
    slopes."""
    hw = d.hw
    xa = xbk
    xfar = xbk + sgn * 40.0
    fill_top = d.z_top
    emb_base = [
        [xa, -hw + 0.3, 0],
        [xfar, -hw + 0.3, 0],
        [xfar, -hw + 0.3, fill_top],
        [xa + sgn * 0.0, -hw + 0.3, fill_top],
    ]
    emb = b.prism(emb_base, [0, 2 * (hw - 0.3), 0], {"side": "soil", "base": "soil", "cap": "soil"})
    b.add(f"approach-{ai + 1}", f"Approach fill {ai + 1}", "embankment", [emb])
    # side slopes outside the wing walls: 1:2 from the top edge down to the ground
    slopes = []
    for side in (1, -1):
        y_top = side * (hw - 0.3)
        y_toe = side * (hw - 0.3 + 2.0 * fill_top)
        xs0 = xbk + sgn * wl
        corners = [
            [xs0, y_top, fill_top],
            [xfar, y_top, fill_top],
            [xfar, y_toe, 0.0],
            [xs0, y_toe, 0.0],
        ]
        slopes.append(b.quad(corners, "grass", "slope"))
    b.add(f"approach-slope-{ai + 1}", f"Approach slopes {ai + 1}", "ground", open_surfaces=slopes)
    # road surface on the fill (a thin box so it has an edge)
    road = b.box(
        [min(xa, xfar), -hw + 0.3, fill_top],
        [max(xa, xfar), hw - 0.3, fill_top + 0.03],
        {"side": "asphalt", "base": "asphalt", "cap": "asphalt"},
    )
    b.add(f"road-{ai + 1}", f"Approach road {ai + 1}", "road", [road])


@dataclasses.dataclass(frozen=True)
class _Creek:
    """The creek under one span (bridge frame, metres): centre ``x``, half width of the
    water, horizontal run of each bank and depth below the flat ground (``z = 0``)."""

    x: float
    half: float
    run: float
    depth: float


def _add_terrain(b: _Builder, d: _Deck, rng: np.random.Generator) -> _Creek:
    """Ground (grass, 300 m square) with a creek across the axis under the middle span."""
    creek_span = d.n_sp // 2 if d.n_sp > 1 else 0
    creek_x = d.x0 + d.span * (creek_span + 0.5)
    half = _u(rng, 1.4, 2.2)
    run = _u(rng, 1.5, 2.2)
    depth = _u(rng, 0.7, 1.0)
    big = 150.0
    prof_x = [-big, creek_x - half - run, creek_x - half, creek_x + half, creek_x + half + run, big]
    prof_z = [0.0, 0.0, -depth, -depth, 0.0, 0.0]
    mats = ["grass", "soil", "water", "soil", "grass"]
    roles = ["ground", "bank", "water", "bank", "ground"]
    ground_surfs, water_surfs = [], []
    for i in range(5):
        xa, xb_ = prof_x[i], prof_x[i + 1]
        za, zb = prof_z[i], prof_z[i + 1]
        if mats[i] == "water":
            za = zb = -depth + 0.25
        corners = [[xa, -big, za], [xb_, -big, zb], [xb_, big, zb], [xa, big, za]]
        s = b.quad(corners, mats[i], roles[i])
        (water_surfs if mats[i] == "water" else ground_surfs).append(s)
    b.add("ground", "Ground", "ground", open_surfaces=ground_surfs)
    b.add("water", "Creek", "water", open_surfaces=water_surfs)
    return _Creek(creek_x, half, run, depth)


def _place_trees(d: _Deck, creek: _Creek, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Tree positions ``(x, y)`` (bridge frame, metres) away from the flight corridor and
    the creek, at least 6 m apart."""
    trees: list[tuple[float, float]] = []
    n_trees = int(rng.integers(5, 9))
    tries = 0
    while len(trees) < n_trees and tries < 200:
        tries += 1
        tx = float(rng.uniform(d.x0 - 25, d.x1 + 25))
        ty = float(rng.choice([-1, 1]) * rng.uniform(d.hw + 15, d.hw + 32))
        if abs(tx - creek.x) < creek.half + creek.run + 1.0:
            continue
        if any(math.hypot(tx - ox, ty - oy) < 6 for ox, oy in trees):
            continue
        trees.append((tx, ty))
    return trees


def _add_trees(b: _Builder, trees: list[tuple[float, float]], rng: np.random.Generator) -> None:
    """A trunk and a convex crown at each of ``trees`` (bridge frame, metres)."""
    for ti, (tx, ty) in enumerate(trees):
        trunk_h = _u(rng, 1.8, 3.0)
        crown_r = _u(rng, 1.6, 2.8)
        crown_h = _u(rng, 3.0, 5.0)
        trunk = b.box([tx - 0.15, ty - 0.15, 0], [tx + 0.15, ty + 0.15, trunk_h], "bark")
        ang = np.linspace(0, 2 * np.pi, 9)[:-1] + rng.uniform(0, np.pi / 4)
        rad = crown_r * rng.uniform(0.8, 1.0, len(ang))
        base = np.stack(
            [tx + rad * np.cos(ang), ty + rad * np.sin(ang), np.full(len(ang), trunk_h)], 1
        )
        # keep the crown convex: use the convex hull order (angles are sorted, radii vary
        # a little, which can break convexity; flatten the radii if so)
        base = _convexify(base)
        crown = b.prism(base, [0, 0, crown_h], "foliage")
        b.add(f"tree-{ti + 1}", f"Tree {ti + 1}", "vegetation", [trunk, crown])


def _add_bushes(b: _Builder, d: _Deck, creek: _Creek, rng: np.random.Generator) -> None:
    """Bushes along the creek banks on both sides of the bridge, their bases sunk 0.3 m
    into the flat ground (``z = 0``)."""
    n_bush = int(rng.integers(4, 8))
    hw, half, run = d.hw, creek.half, creek.run
    for bi in range(n_bush):
        side = 1 if bi % 2 else -1
        bx_ = float(rng.uniform(creek.x - half - run - 1.5, creek.x + half + run + 1.5))
        by_ = float(side * rng.uniform(hw + 3.5, hw + 12))
        s = _u(rng, 0.6, 1.3)
        bush = b.box([bx_ - s, by_ - s * 0.8, -0.3], [bx_ + s, by_ + s * 0.8, s * 0.9], "foliage")
        b.add(f"bush-{bi + 1}", f"Bush {bi + 1}", "bush", [bush])


def _layout(
    d: _Deck,
    p: dict[str, Any],
    creek: _Creek,
    wl: float,
    girder_ys: list[float],
    column_ys: list[float],
) -> dict[str, Any]:
    """The bridge-frame key dimensions kept in :attr:`Scene.layout` (metres)."""
    x0, x1, seat_len, ab_t = d.x0, d.x1, d.seat_len, d.ab_t
    return {
        "x0_m": x0,
        "x1_m": x1,
        "half_width_m": d.hw,
        "z_top_m": d.z_top,
        "z_soffit_m": d.z_soffit,
        "z_deck_bottom_m": d.z_deck_bot,
        "parapet_height_m": d.ph,
        "abutment_front_x_m": [x0 + seat_len, x1 - seat_len],
        "abutment_back_x_m": [x0 + seat_len - ab_t, x1 - seat_len + ab_t],
        "wingwall_length_m": wl,
        "creek_x_m": creek.x,
        "creek_half_width_m": creek.half,
        "bank_run_m": creek.run,
        "creek_depth_m": creek.depth,
        "span_m": d.span,
        "pier_x_m": d.pier_xs,
        "pier_type": "wall" if d.slab else "columns",
        "pier_wall_thickness_m": p.get("pier_wall_thickness_m", 0.0),
        "column_y_m": column_ys,
        "girder_y_m": girder_ys,
        "girder_width_m": p.get("girder_width_m", 0.0),
    }


def _assemble_scene(
    b: _Builder,
    *,
    family: str,
    bridge_name: str,
    params: dict[str, Any],
    azimuth_deg: float,
    layout: dict[str, Any],
    world_from_bridge: np.ndarray,
    rng: np.random.Generator,
) -> Scene:
    """The :class:`Scene` of the built elements, with the hidden fraction of each surface
    and render primitives for the surfaces that can be seen."""
    elements = tuple(b.elements)
    surfaces: list[Surface] = []
    surface_element: list[int] = []
    for ei, e in enumerate(elements):
        for s in e.surfaces:
            surfaces.append(s)
            surface_element.append(ei)
    scene = Scene(
        family=family,
        bridge_name=bridge_name,
        params=params,
        azimuth_deg=azimuth_deg,
        elements=elements,
        surfaces=tuple(surfaces),
        surface_element=np.array(surface_element, dtype=np.int32),
        surface_hidden=np.zeros(len(surfaces)),
        prims=PrimitiveTable.from_surfaces(surfaces),  # replaced below
        layout=layout,
        bridge_from_world=world_from_bridge.T.copy(),
    )
    hidden = _hidden_fractions(scene, rng)
    visible = [i for i in range(len(surfaces)) if hidden[i] < 0.999]
    prims = PrimitiveTable.from_surfaces([surfaces[i] for i in visible])
    prims = dataclasses.replace(prims, surface=np.array(visible, dtype=np.int32)[prims.surface])
    return dataclasses.replace(scene, surface_hidden=hidden, prims=prims)


def _convexify(poly: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of points ``(n, 3)`` in x-y, monotone chain."""
    idx = sorted(range(len(poly)), key=lambda i: (poly[i, 0], poly[i, 1]))

    def cross(o, a, b):
        return (poly[a, 0] - poly[o, 0]) * (poly[b, 1] - poly[o, 1]) - (poly[a, 1] - poly[o, 1]) * (
            poly[b, 0] - poly[o, 0]
        )

    lower: list[int] = []
    for i in idx:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], i) <= 0:
            lower.pop()
        lower.append(i)
    upper: list[int] = []
    for i in reversed(idx):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], i) <= 0:
            upper.pop()
        upper.append(i)
    return poly[lower[:-1] + upper[:-1]]


def _hidden_fractions(scene: Scene, rng: np.random.Generator, n: int = 64) -> np.ndarray:
    """Fraction of each surface inside other solids, from a fixed grid of sample points."""
    out = np.zeros(len(scene.surfaces))
    g = (np.arange(8) + 0.5) / 8
    gu, gv = np.meshgrid(g, g)
    grid = np.stack([gu.ravel(), gv.ravel()], axis=1)
    for i, s in enumerate(scene.surfaces):
        if scene.elements[scene.surface_element[i]].type in ("ground", "water"):
            continue
        uv = grid * s.extent_m
        inside = s.contains_uv(uv, margin_m=-1e-6)
        if not inside.any():
            continue
        pts = s.from_uv_m(uv[inside])
        out[i] = float(scene.is_hidden(pts, s.normal_world).mean())
    return out


def element_quantity(element: Element) -> dict[str, float | str | None]:
    """AASHTO quantity of an element: area (sq ft), length (ft) or count (each)."""
    unit = AASHTO_ELEMENTS.get(element.type, (None, None, None))[2]
    if unit == "sq ft":
        top = [s for s in element.surfaces if s.role == "top"]
        area_m2 = sum(s.area_m2 for s in top)
        return {
            "unit": unit,
            "value": round(area_m2 * FT_PER_M**2, 1),
            "metric": round(area_m2, 3),
            "metric_unit": "m2",
        }
    if unit == "ft":
        return {
            "unit": unit,
            "value": round(element.length_m * FT_PER_M, 1),
            "metric": round(element.length_m, 3),
            "metric_unit": "m",
        }
    if unit == "each":
        return {"unit": unit, "value": 1, "metric": 1, "metric_unit": "each"}
    return {"unit": None, "value": None, "metric": None, "metric_unit": None}
