"""Skeletons and centre lines: crack lengths that do not depend on the pixel grid.

A crack's skeleton in a photo is thinned to an 8-connected chain (:func:`prune_corners`)
and measured with Kulpa's weights, step by step in 3-D after lifting; the views of a
crack longer than any photo are joined on its plane by :func:`crack_on_plane`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "KULPA_DIAGONAL",
    "KULPA_STRAIGHT",
    "chain_edges",
    "crack_on_plane",
    "order_points",
    "prune_corners",
]


# The 8 neighbours of a pixel as (dy, dx), in the order of the bits of a neighbourhood code.
_RING = ((-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1))


def _removable_table() -> np.ndarray:
    """For each of the 256 neighbourhoods: can the centre go without cutting or shortening
    the line? (At least two neighbours, and they stay one 8-connected group without it.)"""
    table = np.zeros(256, bool)
    for code in range(256):
        on = [_RING[k] for k in range(8) if code >> k & 1]
        if len(on) < 2:
            continue
        seen, todo = {on[0]}, [on[0]]
        while todo:
            y, x = todo.pop()
            for q in on:
                if q not in seen and max(abs(q[0] - y), abs(q[1] - x)) == 1:
                    seen.add(q)
                    todo.append(q)
        table[code] = len(seen) == len(on)
    return table


_REMOVABLE = _removable_table()


def prune_corners(skel: np.ndarray, *, max_passes: int = 4) -> np.ndarray:
    """Thin a skeleton to a minimal 8-connected chain: drop every pixel whose neighbours
    stay connected without it (the corners of 4-connected staircases, pixels of 2 x 2
    blocks); never an end point. Pixels are removed by checkerboard parity so that two
    neighbours are never removed together."""
    s = np.pad(np.asarray(skel, bool), 1)
    h, w = s.shape
    yy, xx = np.mgrid[1 : h - 1, 1 : w - 1]
    parity_of = (yy + xx) % 2
    for _ in range(max_passes):
        changed = False
        for parity in (0, 1):
            code = np.zeros((h - 2, w - 2), np.int32)
            for k, (dy, dx) in enumerate(_RING):
                code |= s[1 + dy : h - 1 + dy, 1 + dx : w - 1 + dx].astype(np.int32) << k
            drop = s[1:-1, 1:-1] & _REMOVABLE[code] & (parity_of == parity)
            if drop.any():
                s[1:-1, 1:-1] &= ~drop
                changed = True
        if not changed:
            break
    return s[1:-1, 1:-1]


def chain_edges(skel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Straight and diagonal steps of an 8-connected skeleton as pairs of flat indices;
    a diagonal only where no two straight steps join the same pixels."""
    s = np.asarray(skel, bool)
    h, w = s.shape
    idx = np.arange(h * w).reshape(h, w)
    right = s[:, 1:] & s[:, :-1]
    down = s[1:, :] & s[:-1, :]
    straight = np.concatenate(
        [
            np.stack([idx[:, :-1][right], idx[:, 1:][right]], 1),
            np.stack([idx[:-1, :][down], idx[1:, :][down]], 1),
        ]
    )
    d1 = s[1:, 1:] & s[:-1, :-1] & ~(s[1:, :-1] | s[:-1, 1:])
    d2 = s[1:, :-1] & s[:-1, 1:] & ~(s[1:, 1:] | s[:-1, :-1])
    diagonal = np.concatenate(
        [
            np.stack([idx[:-1, :-1][d1], idx[1:, 1:][d1]], 1),
            np.stack([idx[:-1, 1:][d2], idx[1:, :-1][d2]], 1),
        ]
    )
    return straight, diagonal


# Kulpa's weights for 8-connected chains (1 and sqrt(2) per step overestimate lines
# between the axes by up to 8 %): 0.948 per straight step, 1.343 per diagonal step.
KULPA_STRAIGHT = 0.948
KULPA_DIAGONAL = 1.343 / math.sqrt(2.0)


def crack_on_plane(
    points: np.ndarray, u: np.ndarray, v: np.ndarray, *, cell_m: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """Length (m), centre-line points and centroid (local) of a crack drawn by 3-D points.

    The points (lifted skeleton pixels of one or several photos) are binned on the
    crack's plane (axes ``u``, ``v``) in cells of ``cell_m``; the mean of each cell lies
    on the centre line whatever the staircase of the pixel skeletons or the small offset
    between photos. The length is that of the minimum spanning tree over the cell means
    (neighbours within two cells), which follows branches and keeps real gaps open, plus
    a quarter cell at each free end (a tip's cell mean sits inside the cell). The
    centroid is the tree's, weighted by length (edge midpoints times edge lengths): the
    cell means are not evenly spaced along a crack that runs across the grid (a cell it
    clips at a corner adds a mean beside its neighbours'), so their plain mean is not.
    """
    from scipy.sparse.csgraph import minimum_spanning_tree

    pts = np.asarray(points, float)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 2:
        return float("nan"), pts
    origin = pts.mean(axis=0)
    st = np.stack([(pts - origin) @ u, (pts - origin) @ v], axis=1)
    ij = np.floor(st / cell_m).astype(np.int64)
    _, inverse, counts = np.unique(ij, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    sums = np.zeros((len(counts), 2))
    np.add.at(sums, inverse, st)
    means = sums / counts[:, None]
    back = origin + np.outer(means[:, 0], u) + np.outer(means[:, 1], v)
    if len(means) == 1:
        return float(cell_m), back, back[0]
    tree = cKDTree(means)
    graph = tree.sparse_distance_matrix(tree, 2.01 * cell_m, output_type="coo_matrix")
    mst = minimum_spanning_tree(graph.tocsr()).tocoo()
    length = float(mst.sum())
    deg = np.bincount(mst.row, minlength=len(means)) + np.bincount(mst.col, minlength=len(means))
    if not mst.nnz:  # no two cells near each other: no tree to weigh
        return length, back, back.mean(axis=0)
    length += 0.25 * cell_m * int((deg == 1).sum())
    mids = 0.5 * (back[mst.row] + back[mst.col])
    return length, back, (mids * mst.data[:, None]).sum(axis=0) / mst.data.sum()


def order_points(xyz: np.ndarray, max_points: int = 200) -> np.ndarray:
    """Points of a crack in order along it: a greedy walk from one end of the longest
    axis (a polyline to draw and to match, not a measurement), thinned to ``max_points``."""
    p = np.asarray(xyz, float)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) <= 2:
        return p
    if len(p) > 4 * max_points:
        p = p[np.linspace(0, len(p) - 1, 4 * max_points).astype(int)]
    c = p - p.mean(axis=0)
    axis = np.linalg.svd(c, full_matrices=False)[2][0]
    t = c @ axis
    tree = cKDTree(p)
    seen = np.zeros(len(p), bool)
    cur = int(np.argmin(t))
    out = [cur]
    seen[cur] = True
    k = min(len(p), 16)
    for _ in range(len(p) - 1):
        _, nb = tree.query(p[cur], k=k)
        nb = [j for j in np.atleast_1d(nb) if not seen[j]]
        if not nb:
            rest = np.flatnonzero(~seen)
            nb = [int(rest[np.argmin(np.linalg.norm(p[rest] - p[cur], axis=1))])]
        cur = int(nb[0])
        seen[cur] = True
        out.append(cur)
    q = p[out]
    if len(q) > max_points:
        q = q[np.linspace(0, len(q) - 1, max_points).astype(int)]
    return q
