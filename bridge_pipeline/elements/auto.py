"""Automatic element identification from bridge geometry (no person in the loop).

Beyond report section 3.4, which needs a user-picked seed and a person naming clusters,
this module finds the deck as the largest elevated near-horizontal top surface, sets up
a bridge frame (``s`` along the axis from the deck's principal direction, ``t`` across,
``z`` up) and names the parts from rules that hold for beam and slab bridges:

* deck: between the railings' ends, from the soffit (mode of down-facing points under
  the top) to the top;
* railings: above the deck top along its edges;
* girders: under the soffit, down to the girder bottoms, grouped by their bottom faces
  across the deck and split into spans at the piers; diaphragms: the same band between
  girders;
* piers: the substructure between the abutment faces, grouped along the axis; a pier
  cap where a down-facing face caps the group, columns (each) or a wall below it;
* abutments: from the front face (facing the span) to the back (the wing walls' start);
* wing walls: the walls beyond the abutments up to the railing band;
* everything else (terrain, water, road, vegetation) is "not bridge".

All functions take the cloud in a metric frame with z up (metres) and normals oriented
outwards (as the dense stage writes them).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bridge_pipeline.elements.recipe import AASHTO_BY_TYPE, ElementLabel

__all__ = ["BridgeFrame", "auto_segment", "estimate_frame"]

CLASS_UNCLASSIFIED, CLASS_GROUND, CLASS_VEGETATION, CLASS_ROAD = 1, 2, 5, 11

# No pier stands within this distance of an abutment face (metres along the axis).
PIER_CLEARANCE_M = 1.0
# A pier's extent along the axis is at least this (metres; walls and columns are 0.3 m
# thick or more, and their points spread a little).
PIER_MIN_LENGTH_M = 0.2
PIER_MIN_SHARE = 0.01
# ... and at most this (a pier wall or a row of columns with its cap).
PIER_MAX_LENGTH_M = 3.0


class AutoSegmentError(ValueError):
    """The cloud does not show the surfaces the automatic path relies on."""


@dataclasses.dataclass(frozen=True)
class BridgeFrame:
    """Bridge frame and key levels found in the cloud (metres, cloud frame).

    ``s = (xy - origin_xy) @ axis``, ``t = (xy - origin_xy) @ across``.
    """

    origin_xy: np.ndarray
    axis: np.ndarray
    across: np.ndarray
    z_ground_m: float
    z_top_m: float
    z_soffit_m: float
    half_width_m: float
    rail_inner_m: float
    deck_s_m: tuple[float, float]

    def to_frame(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = xyz[:, :2] - self.origin_xy
        return d @ self.axis, d @ self.across


def _mode(values: np.ndarray, bin_m: float) -> float:
    if len(values) == 0:
        return float("nan")
    lo = values.min()
    idx = np.floor((values - lo) / bin_m).astype(np.int64)
    c = np.bincount(idx)
    k = int(np.argmax(c))
    sel = values[(idx >= k - 1) & (idx <= k + 1)]
    return float(np.median(sel))


def _runs(values: np.ndarray, bin_m: float, max_gap_m: float) -> list[tuple[float, float, int]]:
    """Contiguous occupied runs of a 1-D sample: (min, max, count), gaps <= max_gap_m merged."""
    if len(values) == 0:
        return []
    v = np.sort(values)
    breaks = np.flatnonzero(np.diff(v) > max(max_gap_m, bin_m)) + 1
    return [(float(p[0]), float(p[-1]), len(p)) for p in np.split(v, breaks)]


def _dense_runs(
    values: np.ndarray, bin_m: float, max_gap_m: float, *, ratio: float = 5.0
) -> list[tuple[float, float, int]]:
    """Runs of a 1-D sample where it is much denser than its own background: (min, max,
    count). A ``bin_m`` bin counts when it holds more than ``ratio`` x the median count of
    all the bins over the sample's range; counted bins closer than ``max_gap_m`` merge.
    On a sample with no background (a median of 0) this is :func:`_runs`. A pier stands
    out of the substructure band this way even when scattered points (girder webs seen
    from the side, vegetation, noise) fill the band from one abutment to the other, which
    made every occupied run one run, and no pier was found."""
    if len(values) == 0:
        return []
    lo = float(values.min())
    idx = np.floor((values - lo) / bin_m).astype(np.int64)
    counts = np.bincount(idx)
    dense = counts > ratio * float(np.median(counts))
    return _runs(values[dense[idx]], bin_m, max_gap_m)


def _pier_runs(s_sub: np.ndarray) -> list[tuple[float, float, int]]:
    """Where piers may stand along the axis: the runs of the substructure band's points
    (``s``, metres). A pier is compact along the axis (a wall or a row of columns, at
    most :data:`PIER_MAX_LENGTH_M`), so a longer run is scattered points joining the
    piers (girder webs seen from the side, vegetation, noise) and the piers in it are
    its much denser parts (:func:`_dense_runs`)."""
    out: list[tuple[float, float, int]] = []
    for a, b, n in _runs(s_sub, 0.1, 0.5):
        if b - a <= PIER_MAX_LENGTH_M:
            out.append((a, b, n))
        else:
            out += _dense_runs(s_sub[(s_sub >= a) & (s_sub <= b)], 0.1, 0.5)
    return out


def estimate_frame(xyz: np.ndarray, normals: np.ndarray) -> BridgeFrame:
    """Find the deck top, the bridge axis and the key levels of a bridge cloud."""
    z = xyz[:, 2]
    nz = normals[:, 2]
    z_ground = float(np.percentile(z, 2))
    elev = (nz > 0.85) & (z > z_ground + 2.0)
    if elev.sum() < 50:
        raise AutoSegmentError(
            "no elevated near-horizontal surface (deck top) found: fewer than 50 up-facing "
            "points 2 m above the terrain; check that the cloud is z-up and has normals"
        )
    z_top = _mode(z[elev], 0.02)
    top = elev & (np.abs(z - z_top) < 0.05)
    xy = xyz[top, :2]
    c = np.median(xy, axis=0)
    w, v = np.linalg.eigh(np.cov((xy - c).T))
    axis = v[:, int(np.argmax(w))]
    # refine: bridge faces are parallel or perpendicular to the axis, so the 4-fold
    # circular mean of the vertical faces' normal azimuths snaps the PCA direction
    d0 = xyz[:, :2] - c
    t0 = d0 @ np.array([-axis[1], axis[0]])
    s0_ = d0 @ axis
    st = s0_[top]
    vert = (np.abs(nz) < 0.2) & (np.abs(t0) < np.percentile(np.abs(t0[top]), 99) + 1.0)
    vert &= (s0_ > np.percentile(st, 1)) & (s0_ < np.percentile(st, 99)) & (z > z_ground + 0.5)
    if vert.sum() > 50:
        theta = np.arctan2(normals[vert, 1], normals[vert, 0])
        phi = np.angle(np.exp(4j * theta).sum()) / 4.0
        a0 = np.arctan2(axis[1], axis[0])
        cands = phi + np.arange(-4, 5) * (np.pi / 2)
        diff = np.abs(np.angle(np.exp(1j * (cands - a0))))
        best = cands[int(np.argmin(diff))]
        if diff.min() < np.radians(10):
            axis = np.array([np.cos(best), np.sin(best)])
    if axis[0] < -1e-9 or (abs(axis[0]) <= 1e-9 and axis[1] < 0):
        axis = -axis
    across = np.array([-axis[1], axis[0]])
    d = xyz[:, :2] - c
    s, t = d @ axis, d @ across
    t_c = 0.5 * (np.percentile(t[top], 0.5) + np.percentile(t[top], 99.5))
    c = c + t_c * across
    t = t - t_c
    nt = normals[:, :2] @ across
    t_top = float(np.percentile(np.abs(t[top]), 99.5))
    band = (z > z_top + 0.1) & (z < z_top + 1.5) & (np.abs(t) < t_top + 1.0)
    band &= np.abs(t) > t_top - 0.5
    outward = band & (np.sign(t) * nt > 0.8)
    inward = band & (np.sign(t) * nt < -0.8)
    if (outward & (t > 0)).sum() > 20 and (outward & (t < 0)).sum() > 20:
        tp, tn = _mode(t[outward & (t > 0)], 0.01), _mode(t[outward & (t < 0)], 0.01)
        shift = 0.5 * (tp + tn)
        c, t = c + shift * across, t - shift
        half_width = 0.5 * (tp - tn)
    else:
        half_width = t_top
    inward = band & (np.sign(t) * nt < -0.8)
    rail_inner = _mode(np.abs(t[inward]), 0.01) if inward.sum() > 20 else half_width
    soff = (nz < -0.85) & (z < z_top - 0.05) & (z > z_top - 2.0) & (np.abs(t) < half_width)
    if soff.sum() < 20:
        raise AutoSegmentError(
            "no deck soffit found (down-facing points under the deck top); the cloud "
            "needs views from below the deck"
        )
    z_soffit = _mode(z[soff], 0.02)
    s_mid = float(np.median(s[soff]))
    # deck ends: the run of the railing band that holds the middle of the span
    rb = (z > z_top + 0.15) & (z < z_top + 0.6) & (np.abs(t) > rail_inner - 0.1)
    rb &= np.abs(t) < half_width + 0.1
    runs = _runs(s[rb], 0.1, 0.2)
    deck_s = (float(s[soff].min()), float(s[soff].max()))
    for a, b, _ in runs:
        if a - 0.2 <= s_mid <= b + 0.2:
            deck_s = (a, b)
            break
    return BridgeFrame(
        origin_xy=c,
        axis=axis,
        across=across,
        z_ground_m=z_ground,
        z_top_m=z_top,
        z_soffit_m=z_soffit,
        half_width_m=half_width,
        rail_inner_m=rail_inner,
        deck_s_m=deck_s,
    )


def _ground_height(xy: np.ndarray, z: np.ndarray, up: np.ndarray, cell_m: float = 1.0):
    """Lowest up-facing point per plan cell (terrain model), filled from neighbours."""
    from scipy.spatial import cKDTree

    key = np.floor(xy / cell_m).astype(np.int64)
    ku = key[up]
    if len(ku) == 0:
        return np.full(len(z), z.min())
    uniq, inv = np.unique(ku, axis=0, return_inverse=True)
    zmin = np.full(len(uniq), np.inf)
    np.minimum.at(zmin, inv.ravel(), z[up])
    tree = cKDTree(uniq.astype(float))
    _, j = tree.query(key.astype(float), k=1)
    return zmin[j]


@dataclasses.dataclass(frozen=True, eq=False)
class _Points:
    """Per-point quantities (all (n,)) the naming rules share.

    ``s``, ``t`` along and across the bridge, ``at = |t|``, ``z`` height (metres);
    ``nz`` the normal's up component, ``ns`` its component along the axis and ``nt``
    across it; ``ground_h`` the terrain height under each point (m), ``ground`` the terrain points;
    ``in_width`` within the deck's half width, ``in_deck_s`` between the deck ends.
    """

    xyz: np.ndarray
    s: np.ndarray
    t: np.ndarray
    at: np.ndarray
    z: np.ndarray
    nz: np.ndarray
    ns: np.ndarray
    ground_h: np.ndarray
    ground: np.ndarray
    in_width: np.ndarray
    in_deck_s: np.ndarray
    nt: np.ndarray


def _points(xyz: np.ndarray, normals: np.ndarray, fr: BridgeFrame) -> _Points:
    """The cloud in the bridge frame, with its terrain."""
    s, t = fr.to_frame(xyz)
    z = xyz[:, 2]
    nz = normals[:, 2]
    ns = normals[:, :2] @ fr.axis
    hw, zsf = fr.half_width_m, fr.z_soffit_m
    s0, s1 = fr.deck_s_m
    at = np.abs(t)
    ground_h = _ground_height(xyz[:, :2], z, (nz > 0.7) & (z < zsf - 1.0))
    ground = (z < ground_h + 0.4) & (nz > 0.6) & (z < zsf - 1.0)
    in_width = at <= hw + 0.05
    in_deck_s = (s >= s0 - 0.02) & (s <= s1 + 0.02)
    nt = normals[:, :2] @ fr.across
    return _Points(xyz, s, t, at, z, nz, ns, ground_h, ground, in_width, in_deck_s, nt)


@dataclasses.dataclass(frozen=True, eq=False)
class _Labels:
    """The element index per point (int32, -1: none) and the elements, filled in place."""

    lab: np.ndarray
    elements: list[ElementLabel]

    def add(self, eid: str, name: str, etype: str, mask: np.ndarray) -> None:
        """A new element of the still unlabelled points of ``mask`` (none if there are none)."""
        mask = mask & (self.lab < 0)
        if mask.sum() == 0:
            return
        self.lab[mask] = len(self.elements)
        self.elements.append(ElementLabel(eid, name, etype, AASHTO_BY_TYPE[etype][0]))


@dataclasses.dataclass(frozen=True)
class _Ends:
    """Where the abutments are along the axis (metres of ``s``).

    ``s_af1``, ``s_af2`` the front faces (facing the span), ``s_ab1``, ``s_ab2`` the backs
    (where the wing walls start); ``wing1``, ``wing2`` the wing walls' runs
    ``(s_min, s_max, count)`` beyond each end.
    """

    s_af1: float
    s_af2: float
    s_ab1: float
    s_ab2: float
    wing1: list[tuple[float, float, int]]
    wing2: list[tuple[float, float, int]]


def _abutment_ends(p: _Points, fr: BridgeFrame) -> _Ends:
    """Abutment front faces and the wing walls beyond the deck ends."""
    s, z, nz, ns, at, in_width = p.s, p.z, p.nz, p.ns, p.at, p.in_width
    hw, tr, zt, zsf = fr.half_width_m, fr.rail_inner_m, fr.z_top_m, fr.z_soffit_m
    s0, s1 = fr.deck_s_m
    lowband = (z > fr.z_ground_m + 0.3) & (z < fr.z_ground_m + 0.6 * (zsf - fr.z_ground_m))
    f1 = lowband & (ns > 0.85) & (s > s0 - 0.5) & (s < s0 + 3.0) & in_width
    f2 = lowband & (ns < -0.85) & (s < s1 + 0.5) & (s > s1 - 3.0) & in_width
    s_af1 = _mode(s[f1], 0.05) if f1.sum() > 20 else s0
    s_af2 = _mode(s[f2], 0.05) if f2.sum() > 20 else s1
    rb = (z > zt + 0.15) & (z < zt + 0.6) & (at > tr - 0.1) & (at < hw + 0.15)
    runs = _runs(s[rb], 0.1, 0.2)
    wing1 = [r for r in runs if r[1] < s0 - 0.05 and s0 - r[1] < 2.0 and r[2] > 20]
    wing2 = [r for r in runs if r[0] > s1 + 0.05 and r[0] - s1 < 2.0 and r[2] > 20]
    s_ab1 = wing1[-1][1] if wing1 else s0 - 0.5
    s_ab2 = wing2[0][0] if wing2 else s1 + 0.5
    # the wing walls run outwards from the abutment backs as long as walls go on
    walls = (np.abs(nz) < 0.4) & (at > tr - 0.5) & (at < hw + 0.15)
    walls &= z > fr.z_ground_m + 0.3
    if wing1:
        r = [x for x in _runs(s[walls & (s < s_ab1 + 0.05)], 0.1, 0.3) if x[1] >= s_ab1 - 0.1]
        wing1 = r[-1:] if r else wing1
    if wing2:
        r = [x for x in _runs(s[walls & (s > s_ab2 - 0.05)], 0.1, 0.3) if x[0] <= s_ab2 + 0.1]
        wing2 = r[:1] if r else wing2
    return _Ends(s_af1, s_af2, s_ab1, s_ab2, wing1, wing2)


@dataclasses.dataclass(frozen=True)
class _Girders:
    """The superstructure under the soffit: ``has_girders`` (else a slab); the girder
    bottoms' height ``z_gb`` (m, NaN for a slab) and their lines ``(t_min, t_max)``
    across the deck; ``z_sub_top`` the top of the substructure (m)."""

    has_girders: bool
    z_gb: float
    lines: list[tuple[float, float]]
    z_sub_top: float


def _label_deck(p: _Points, fr: BridgeFrame, labels: _Labels, ends: _Ends) -> _Girders:
    """Railings and the deck (or slab); whether girders stand under the soffit."""
    s, t, z, nz, at = p.s, p.t, p.z, p.nz, p.at
    in_width, in_deck_s = p.in_width, p.in_deck_s
    hw, tr, zt, zsf = fr.half_width_m, fr.rail_inner_m, fr.z_top_m, fr.z_soffit_m
    rail = in_deck_s & (z > zt + 0.003) & (at >= tr - 0.03) & in_width
    rail &= ~((nz > 0.8) & (z < zt + 0.02))
    labels.add("railing-L", "Railing left", "railing", rail & (t > 0))
    labels.add("railing-R", "Railing right", "railing", rail & (t < 0))
    deck_z = (z >= zsf - 0.02) & (z <= zt + 0.3)
    edge = (z > zsf + 0.03) | (nz < -0.5) | (at > hw - 0.05)
    deck_mask = in_deck_s & in_width & deck_z & edge
    sup_bot = (nz < -0.85) & (z < zsf - 0.1) & (z > zsf - 1.6) & (s > ends.s_af1)
    sup_bot &= s < ends.s_af2
    sup_bot &= at < hw
    has_girders = sup_bot.sum() > 0.05 * max(1, ((nz < -0.85) & (np.abs(z - zsf) < 0.03)).sum())
    webs = None if has_girders else _exterior_webs(p, fr, ends)
    has_girders = has_girders or webs is not None
    deck_type = "deck" if has_girders else "slab"
    labels.add("deck", "Deck" if has_girders else "Slab", deck_type, deck_mask)

    z_sub_top = zsf - 0.02
    lines: list[tuple[float, float]] = []
    z_gb = float("nan")
    if webs is not None:
        z_gb, lines = webs
        z_sub_top = z_gb - 0.03
    elif has_girders:
        z_gb = _mode(z[sup_bot], 0.02)
        gb = sup_bot & (np.abs(z - z_gb) < 0.03)
        lines = [(a, b) for a, b, c in _runs(t[gb], 0.02, 0.08) if c >= 10]
        z_sub_top = z_gb - 0.03
    return _Girders(has_girders, z_gb, lines, z_sub_top)


# The width given to an exterior girder seen only on its outer face (metres): RC girders
# of short highway spans are 0.3-0.6 m wide.
WEB_ONLY_GIRDER_WIDTH_M = 0.45
# Share of the span (0.5 m bins between the abutment faces) an exterior web must cover.
WEB_MIN_COVER = 0.5


def _exterior_webs(
    p: _Points, fr: BridgeFrame, ends: _Ends
) -> tuple[float, list[tuple[float, float]]] | None:
    """The exterior girders of a bridge whose girder bottoms the cloud lacks (the flight
    saw the girders from the sides only): an outward-facing vertical face under the deck
    edge, below the soffit along most of the span, on both sides. Returns the girder
    bottoms' height (the faces' lower edge, m) and the two girders' lines ``(t_min,
    t_max)`` (outer face and ``WEB_ONLY_GIRDER_WIDTH_M`` in), or None (a slab: nothing
    hangs under its edges between the piers)."""
    s, t, z, at, nt = p.s, p.t, p.z, p.at, p.nt
    hw, zsf = fr.half_width_m, fr.z_soffit_m
    face = (z < zsf - 0.1) & (z > zsf - 1.6) & (s > ends.s_af1) & (s < ends.s_af2)
    face &= (np.sign(t) * nt > 0.8) & (at > hw - 1.5) & (at < hw + 0.1)
    bins = np.arange(ends.s_af1, ends.s_af2 + 0.5, 0.5)
    if len(bins) < 3:
        return None
    sides, edges = [], []
    for side in (t < 0, t > 0):
        f = face & side
        counts, _ = np.histogram(s[f], bins=bins)
        if (counts >= 5).mean() < WEB_MIN_COVER:
            return None
        sides.append(_mode(t[f], 0.01))
        # the faces' lower edge, bin by bin along the span (a pier column's outer face
        # reaches lower in a few bins only)
        k = np.digitize(s[f], bins)
        zf = z[f]
        edges += [float(np.percentile(zf[k == i], 5)) for i in np.unique(k) if (k == i).sum() >= 5]
    z_gb = float(np.median(edges))
    w = WEB_ONLY_GIRDER_WIDTH_M
    return z_gb, [(sides[0] - 0.02, sides[0] + w), (sides[1] - w, sides[1] + 0.02)]


def _find_piers(
    p: _Points, fr: BridgeFrame, ends: _Ends, z_sub_top: float
) -> tuple[np.ndarray, list[tuple[float, float, int]]]:
    """The substructure points between the abutment faces, and its runs along the axis
    that stand clear of the abutments: the piers ``(s_min, s_max, count)``."""
    s, z, at = p.s, p.z, p.at
    sub = (s > ends.s_af1 + 0.05) & (s < ends.s_af2 - 0.05) & (at < fr.half_width_m + 0.3)
    sub &= z < z_sub_top
    sub &= ~p.ground & (z > p.ground_h + 0.02)
    # a pier stands clear of the abutments: a run of points that reaches into the band
    # in front of an abutment face is that face (seen a little off, or its footing)
    piers = [
        r
        for r in _pier_runs(s[sub])
        if r[2] >= 30
        and r[0] > ends.s_af1 + PIER_CLEARANCE_M
        and r[1] < ends.s_af2 - PIER_CLEARANCE_M
    ]
    # a pier wall or column is at least 0.3 m thick, and holds more than a few stray
    # points: a shorter clump, or one with under 1 % of the points of the best-seen pier
    # (piers of one flight are seen unequally: 19,512 and 520,231 points on a slab
    # bridge's two walls), is noise or a bush
    most = max((r[2] for r in piers), default=0)
    return sub, [
        r for r in piers if r[1] - r[0] >= PIER_MIN_LENGTH_M and r[2] >= PIER_MIN_SHARE * most
    ]


def _label_girders(
    p: _Points,
    fr: BridgeFrame,
    labels: _Labels,
    gir: _Girders,
    piers: list[tuple[float, float, int]],
) -> None:
    """Pier caps (the girders' seats), girders per line and span, and diaphragms."""
    s, t, z, nz, ns = p.s, p.t, p.z, p.nz, p.ns
    s0, s1 = fr.deck_s_m
    zsf = fr.z_soffit_m
    z_gb, lines = gir.z_gb, gir.lines
    supports = [0.5 * (a + b) for a, b, _ in piers]
    span_edges = [s0 - 1.0, *supports, s1 + 1.0]
    band = p.in_deck_s & p.in_width & (z >= z_gb - 0.03) & (z < zsf + 0.03) & (labels.lab < 0)
    seat = band & (nz > 0.85) & (z < z_gb + 0.04)
    for pi, (a, b, _) in enumerate(piers):
        labels.add(
            f"pier-{pi + 1}-cap",
            f"Pier {pi + 1} cap",
            "pier_cap",
            seat & (s >= a - 0.05) & (s <= b + 0.05),
        )
    # the abutment back walls face the span at the deck ends
    back = ((s < s0 + 0.03) & (ns > 0.85)) | ((s > s1 - 0.03) & (ns < -0.85))
    band &= ~seat & ~back
    in_line = np.zeros(len(s), bool)
    for a, b in lines:
        in_line |= (t >= a - 0.02) & (t <= b + 0.02)
    for k in range(len(span_edges) - 1):
        sk = (s >= span_edges[k]) & (s < span_edges[k + 1])
        for j, (a, b) in enumerate(lines):
            m = band & sk & (t >= a - 0.02) & (t <= b + 0.02)
            labels.add(f"girder-s{k + 1}-g{j + 1}", f"Girder G{j + 1}, span {k + 1}", "girder", m)
    dia = band & ~in_line & (s >= s0) & (s <= s1)
    dia &= (t > lines[0][0]) & (t < lines[-1][1])
    dbot = dia & (nz < -0.85)
    if dbot.sum() > 20:
        dia &= z > _mode(z[dbot], 0.02) - 0.02
    druns = [r for r in _runs(s[dia & (labels.lab < 0)], 0.05, 0.5) if r[2] >= 30]
    for di, (a, b, _) in enumerate(druns):
        labels.add(
            f"diaphragm-{di + 1}", f"Diaphragm {di + 1}", "diaphragm", dia & (s >= a) & (s <= b)
        )


def _label_piers(
    p: _Points,
    fr: BridgeFrame,
    labels: _Labels,
    sub: np.ndarray,
    piers: list[tuple[float, float, int]],
    z_sub_top: float,
) -> None:
    """Each pier: a cap where a down-facing face caps it, then one wall or its columns."""
    s, t, z, nz = p.s, p.t, p.z, p.nz
    lab, elements = labels.lab, labels.elements
    for pi, (a, b, _) in enumerate(piers):
        g = sub & (s >= a - 0.05) & (s <= b + 0.05) & (lab < 0)
        caps = g & (nz < -0.85) & (z > 0.5 * (fr.z_ground_m + z_sub_top))
        cap_done = any(e.element_id == f"pier-{pi + 1}-cap" for e in elements)
        if caps.sum() >= 20:
            z_cb = _mode(z[caps], 0.02)
            cap_mask = g & (z >= z_cb - 0.02)
            if cap_done:
                ci = next(i for i, e in enumerate(elements) if e.element_id == f"pier-{pi + 1}-cap")
                lab[cap_mask & (lab < 0)] = ci
            else:
                labels.add(f"pier-{pi + 1}-cap", f"Pier {pi + 1} cap", "pier_cap", cap_mask)
            g = g & (z < z_cb - 0.02)
        cols = [r for r in _runs(t[g], 0.05, 0.3) if r[2] >= 20]
        occ = sum(r[1] - r[0] for r in cols) / max(1e-6, cols[-1][1] - cols[0][0]) if cols else 0
        wide = occ > 0.7 and (cols[-1][1] - cols[0][0]) > 3 * max(b - a, 0.3)
        if wide:
            labels.add(f"pier-{pi + 1}-wall", f"Pier {pi + 1} wall", "pier_wall", g)
        else:
            for cj, (ta, tb, _) in enumerate(cols):
                labels.add(
                    f"pier-{pi + 1}-column-{cj + 1}",
                    f"Pier {pi + 1} column {cj + 1}",
                    "column",
                    g & (t >= ta - 0.02) & (t <= tb + 0.02),
                )


def _label_abutments(p: _Points, fr: BridgeFrame, labels: _Labels, ends: _Ends) -> None:
    """The abutments (front face to back) and the wing walls beyond them."""
    s, z, nz, ns = p.s, p.z, p.nz, p.ns
    zt = fr.z_top_m
    not_ground = ~p.ground
    abut_w = p.at <= fr.half_width_m + 0.15
    labels.add(
        "abutment-1",
        "Abutment 1",
        "abutment",
        not_ground & abut_w & (s >= ends.s_ab1 - 0.03) & (s <= ends.s_af1 + 0.03) & (z <= zt + 0.1),
    )
    labels.add(
        "abutment-2",
        "Abutment 2",
        "abutment",
        not_ground & abut_w & (s <= ends.s_ab2 + 0.03) & (s >= ends.s_af2 - 0.03) & (z <= zt + 0.1),
    )
    wall_like = (np.abs(nz) < 0.4) | ((nz > 0.85) & (z > zt + 0.3)) | (np.abs(ns) > 0.5)
    for wi, runs_w in ((1, ends.wing1), (2, ends.wing2)):
        if runs_w:
            a, b = (runs_w[-1][0], runs_w[-1][1]) if wi == 1 else (runs_w[0][0], runs_w[0][1])
            m = not_ground & wall_like & abut_w & (s >= a - 0.05) & (s <= b + 0.05)
            labels.add(f"wingwall-{wi}", f"Wing walls, abutment {wi}", "wingwall", m)


def _fill_envelope(p: _Points, fr: BridgeFrame, labels: _Labels, ends: _Ends) -> None:
    """Leftovers inside the bridge envelope take their nearest labelled neighbour
    (within 0.15 m)."""
    s, z, lab = p.s, p.z, labels.lab
    s0, s1 = fr.deck_s_m
    lo_s = ends.wing1[-1][0] if ends.wing1 else ends.s_ab1
    hi_s = ends.wing2[0][1] if ends.wing2 else ends.s_ab2
    road_like = (p.nz > 0.85) & (np.abs(z - fr.z_top_m) < 0.15) & ((s < s0) | (s > s1))
    env = (lab < 0) & ~p.ground & ~road_like & (p.at < fr.half_width_m + 0.15)
    env &= (s > lo_s) & (s < hi_s)
    if env.any() and (lab >= 0).any():
        from scipy.spatial import cKDTree

        have = np.flatnonzero(lab >= 0)
        dist, j = cKDTree(p.xyz[have]).query(p.xyz[env], k=1, distance_upper_bound=0.15)
        hit = np.isfinite(dist)
        idx = np.flatnonzero(env)[hit]
        lab[idx] = lab[have[j[hit]]]


def _class_codes(p: _Points, fr: BridgeFrame, lab: np.ndarray) -> np.ndarray:
    """ASPRS class per point (uint8): ground, road, vegetation, other; 17 on the bridge."""
    z, nz = p.z, p.nz
    cls = np.full(len(lab), CLASS_UNCLASSIFIED, np.uint8)
    cls[p.ground] = CLASS_GROUND
    road = (lab < 0) & (nz > 0.85) & (np.abs(z - fr.z_top_m) < 0.15)
    cls[road] = CLASS_ROAD
    veg = (lab < 0) & ~p.ground & ~road & (z > p.ground_h + 0.3)
    cls[veg] = CLASS_VEGETATION
    cls[lab >= 0] = 17
    return cls


def auto_segment(
    xyz: np.ndarray, normals: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[ElementLabel], BridgeFrame]:
    """Label every point with an element (or ``-1``, not bridge) from geometry alone.

    Parameters
    ----------
    xyz : (n, 3) float
        Points, metres, z up.
    normals : (n, 3) float
        Unit outward normals.

    Returns
    -------
    labels : (n,) int32
        Index into ``elements``; -1 for points that are not part of the bridge.
    class_code : (n,) uint8
        ASPRS class for the not-bridge points (2 ground, 5 vegetation, 11 road, 1 other).
    elements : list of ElementLabel
    frame : BridgeFrame
    """
    fr = estimate_frame(xyz, normals)
    p = _points(xyz, normals, fr)
    labels = _Labels(np.full(len(xyz), -1, np.int32), [])
    ends = _abutment_ends(p, fr)
    gir = _label_deck(p, fr, labels, ends)
    sub, piers = _find_piers(p, fr, ends, gir.z_sub_top)
    if gir.has_girders:
        _label_girders(p, fr, labels, gir, piers)
    _label_piers(p, fr, labels, sub, piers, gir.z_sub_top)
    _label_abutments(p, fr, labels, ends)
    _fill_envelope(p, fr, labels, ends)
    cls = _class_codes(p, fr, labels.lab)
    return labels.lab, cls, labels.elements, fr
