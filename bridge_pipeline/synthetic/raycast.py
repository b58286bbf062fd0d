"""Vectorised ray casting against planar primitives (parallelograms and triangles).

Two casters share one primitive table:

- :func:`cast_pinhole` casts one ray per pixel of a (distorted) pinhole camera. Each
  primitive is first bounded in the image (its corners clipped to the near plane and
  projected); only pixels in that box are tested, exactly, against the primitive, so the
  cost is the sum of the primitives' on-screen boxes rather than pixels x primitives.
- :func:`cast_parallel` casts a grid of parallel rays (a shadow map from the sun, or the
  sky-cover map straight down).
- :func:`cast_rays` intersects arbitrary rays (a few thousand) with every primitive, for
  tests and visibility queries.

The hit stored per pixel is the primitive's *surface* index and the depth (camera z for
pinhole rays, distance along the ray for parallel rays).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bridge_pipeline.synthetic.camera import CameraIntrinsics
from bridge_pipeline.synthetic.geometry import Surface

__all__ = ["PrimitiveTable", "cast_parallel", "cast_pinhole", "cast_rays"]

_NEAR_M = 0.05


@dataclasses.dataclass(frozen=True)
class PrimitiveTable:
    """Render primitives of a scene (world frame, metres).

    ``p0 + a * e1 + b * e2`` with ``0 <= a, b <= 1`` (and ``a + b <= 1`` for triangles).
    """

    p0: np.ndarray  # (P, 3)
    e1: np.ndarray  # (P, 3)
    e2: np.ndarray  # (P, 3)
    triangle: np.ndarray  # (P,) bool
    surface: np.ndarray  # (P,) int32 surface index
    normal: np.ndarray  # (P, 3) outward unit normal of the surface
    two_sided: np.ndarray  # (P,) bool: never culled

    @classmethod
    def from_surfaces(
        cls, surfaces: list[Surface], *, two_sided: list[bool] | None = None
    ) -> PrimitiveTable:
        rows = []
        for si, s in enumerate(surfaces):
            for p0, e1, e2, tri in s.primitives():
                ts = bool(two_sided[si]) if two_sided is not None else False
                rows.append((p0, e1, e2, tri, si, s.normal_world, ts))
        if not rows:
            raise ValueError("a scene needs at least one surface")
        p0, e1, e2, tri, si, n, ts = zip(*rows, strict=True)
        return cls(
            p0=np.array(p0),
            e1=np.array(e1),
            e2=np.array(e2),
            triangle=np.array(tri, dtype=bool),
            surface=np.array(si, dtype=np.int32),
            normal=np.array(n),
            two_sided=np.array(ts, dtype=bool),
        )

    def __len__(self) -> int:
        return len(self.p0)

    @property
    def corners(self) -> np.ndarray:
        """``(P, 4, 3)`` corners; a triangle repeats its third vertex."""
        c3 = np.where(self.triangle[:, None], self.p0 + self.e2, self.p0 + self.e1 + self.e2)
        return np.stack([self.p0, self.p0 + self.e1, c3, self.p0 + self.e2], axis=1)


def _dual_basis(n: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectors g1, g2 with ``(a e1 + b e2) . g1 = a`` and ``. g2 = b`` in the plane of n."""
    c1 = np.cross(e2, n)
    c2 = np.cross(n, e1)
    g1 = c1 / np.einsum("ij,ij->i", e1, c1)[:, None]
    g2 = c2 / np.einsum("ij,ij->i", e2, c2)[:, None]
    return g1, g2


def _clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon ``(n, 3)`` to ``z >= near``."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


class _PinholeGrid:
    """Per-camera cache: pixel rays and the undistorted field of view."""

    def __init__(self, intr: CameraIntrinsics):
        self.intr = intr
        self.rays = intr.pixel_rays()
        self.flat = self.rays.reshape(-1, 3)
        xy = self.rays[..., :2]
        self.x_lo, self.x_hi = float(xy[..., 0].min()), float(xy[..., 0].max())
        self.y_lo, self.y_hi = float(xy[..., 1].min()), float(xy[..., 1].max())
        t = np.linspace(0.0, 1.0, 9)
        self._edge_t = t

    def pixel_box(self, x0: float, x1: float, y0: float, y1: float) -> tuple[int, int, int, int]:
        """Pixel box ``(c0, c1, r0, r1)`` (exclusive ends) of an undistorted normalised box."""
        intr = self.intr
        x0, x1 = max(x0, self.x_lo), min(x1, self.x_hi)
        y0, y1 = max(y0, self.y_lo), min(y1, self.y_hi)
        if x0 > x1 or y0 > y1:
            return 0, 0, 0, 0
        t = self._edge_t
        xs = np.concatenate(
            [x0 + (x1 - x0) * t, x0 + (x1 - x0) * t, np.full(9, x0), np.full(9, x1)]
        )
        ys = np.concatenate(
            [np.full(9, y0), np.full(9, y1), y0 + (y1 - y0) * t, y0 + (y1 - y0) * t]
        )
        xy = intr.distort(np.stack([xs, ys], axis=1))
        u = xy[:, 0] * intr.focal_px + intr.cx_px
        v = xy[:, 1] * intr.focal_px + intr.cy_px
        c0 = max(int(np.floor(u.min() - 2.5)), 0)
        c1 = min(int(np.ceil(u.max() + 2.5)), intr.width_px)
        r0 = max(int(np.floor(v.min() - 2.5)), 0)
        r1 = min(int(np.ceil(v.max() + 2.5)), intr.height_px)
        return c0, c1, r0, r1


_GRID_CACHE: dict[CameraIntrinsics, _PinholeGrid] = {}


def _grid(intr: CameraIntrinsics) -> _PinholeGrid:
    g = _GRID_CACHE.get(intr)
    if g is None:
        if len(_GRID_CACHE) > 4:
            _GRID_CACHE.clear()
        g = _GRID_CACHE[intr] = _PinholeGrid(intr)
    return g


def pixel_rays(intr: CameraIntrinsics) -> np.ndarray:
    """Cached undistorted pixel rays ``(H, W, 3)`` (do not modify)."""
    return _grid(intr).rays


def cast_pinhole(
    prims: PrimitiveTable,
    intr: CameraIntrinsics,
    R: np.ndarray,
    t: np.ndarray,
    *,
    near_m: float = _NEAR_M,
) -> tuple[np.ndarray, np.ndarray]:
    """First hit of every pixel's ray.

    Parameters
    ----------
    prims : PrimitiveTable
    intr : CameraIntrinsics
    R, t : ndarray
        ``cam_from_world`` rotation ``(3, 3)`` and translation ``(3,)``.

    Returns
    -------
    surface : (H, W) int32
        Surface index of the first hit, -1 where the ray hits nothing (sky).
    depth_m : (H, W) float32
        Camera-frame z of the hit in metres, ``inf`` where nothing is hit.
    """
    g = _grid(intr)
    H, W = intr.height_px, intr.width_px
    centre = -R.T @ t
    # cull primitives facing away (closed solids) before any per-pixel work
    facing = np.einsum("ij,ij->i", prims.normal, centre - prims.p0) > 0
    keep = np.nonzero(facing | prims.two_sided)[0]
    p0c = prims.p0[keep] @ R.T + t
    e1c = prims.e1[keep] @ R.T
    e2c = prims.e2[keep] @ R.T
    nc = prims.normal[keep] @ R.T
    g1, g2 = _dual_basis(nc, e1c, e2c)
    cn = np.einsum("ij,ij->i", nc, p0c)
    c1 = np.einsum("ij,ij->i", g1, p0c)
    c2 = np.einsum("ij,ij->i", g2, p0c)
    tri = prims.triangle[keep]
    c3 = np.where(tri[:, None], p0c + e2c, p0c + e1c + e2c)
    corners = np.stack([p0c, p0c + e1c, c3, p0c + e2c], axis=1)  # (k, 4, 3)

    # vectorised frustum culling: drop primitives wholly behind the camera or wholly to
    # one side of the (undistorted) field of view before the per-primitive loop
    zc = corners[:, :, 2]
    front = zc > near_m
    zs = np.where(front, zc, 1.0)
    xs = corners[:, :, 0] / zs
    ys = corners[:, :, 1] / zs
    # only primitives with every corner in front can be judged from their corners
    outside = front.all(axis=1) & (
        (xs.max(axis=1) < g.x_lo)
        | (xs.min(axis=1) > g.x_hi)
        | (ys.max(axis=1) < g.y_lo)
        | (ys.min(axis=1) > g.y_hi)
    )
    todo = np.flatnonzero(front.any(axis=1) & ~outside)
    depth = np.full((H, W), np.inf, dtype=np.float32)
    surface = np.full((H, W), -1, dtype=np.int32)
    for k in todo.tolist():
        z = corners[k, :, 2]
        if z.max() < near_m:
            continue
        if z.min() >= near_m:
            xy = corners[k, :, :2] / z[:, None]
        else:
            clipped = _clip_near(corners[k], near_m)
            if len(clipped) < 3:
                continue
            xy = clipped[:, :2] / clipped[:, 2:3]
        c0, c1_, r0, r1 = g.pixel_box(
            xy[:, 0].min(), xy[:, 0].max(), xy[:, 1].min(), xy[:, 1].max()
        )
        if c1_ <= c0 or r1 <= r0:
            continue
        rays = g.rays[r0:r1, c0:c1_]
        M = np.stack([nc[k], g1[k], g2[k]], axis=1).astype(np.float32)
        proj = rays @ M  # (h, w, 3): d.n, d.g1, d.g2
        dn = proj[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.float32(cn[k]) / dn
        a = s * proj[..., 1] - np.float32(c1[k])
        b = s * proj[..., 2] - np.float32(c2[k])
        zreg = depth[r0:r1, c0:c1_]
        hit = (s > near_m) & (s < zreg) & (a >= 0) & (b >= 0)
        if tri[k]:
            hit &= (a + b) <= 1
        else:
            hit &= (a <= 1) & (b <= 1)
        if not hit.any():
            continue
        zreg[hit] = s[hit]
        surface[r0:r1, c0:c1_][hit] = prims.surface[keep[k]]
    return surface, depth


def cast_parallel(
    prims: PrimitiveTable,
    direction: np.ndarray,
    origin_world: np.ndarray,
    extent_m: float,
    size_px: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cast a square grid of parallel rays travelling along ``direction``.

    The grid is centred on ``origin_world``, ``extent_m`` wide, ``size_px`` texels a side, in
    the plane through the origin perpendicular to ``direction``. Rays start far behind
    that plane.

    Returns
    -------
    depth_m : (size, size) float32
        Signed distance along ``direction`` from the grid plane to the first hit, ``inf``
        where nothing is hit.
    axes : (3, 3) float
        Rows ``a``, ``b``, ``direction``: texel ``(row i, col j)`` is at
        ``origin + (j + 0.5 - size/2) * texel * a + (i + 0.5 - size/2) * texel * b``.
    surface : (size, size) int32
    """
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a_ax = np.cross(helper, d)
    a_ax /= np.linalg.norm(a_ax)
    b_ax = np.cross(d, a_ax)
    texel = extent_m / size_px
    o = np.asarray(origin_world, dtype=float)
    depth = np.full((size_px, size_px), np.inf, dtype=np.float32)
    surface = np.full((size_px, size_px), -1, dtype=np.int32)
    front = np.einsum("ij,j->i", prims.normal, d) < 0
    keep = np.nonzero(front | prims.two_sided)[0]
    g1, g2 = _dual_basis(prims.normal[keep], prims.e1[keep], prims.e2[keep])
    corners = prims.corners[keep] - o
    coord = np.arange(size_px) + 0.5 - size_px / 2
    for k, pk in enumerate(keep):
        cx = corners[k] @ a_ax / texel + size_px / 2
        cy = corners[k] @ b_ax / texel + size_px / 2
        c0, c1 = max(int(cx.min()) - 1, 0), min(int(np.ceil(cx.max())) + 1, size_px)
        r0, r1 = max(int(cy.min()) - 1, 0), min(int(np.ceil(cy.max())) + 1, size_px)
        if c1 <= c0 or r1 <= r0:
            continue
        n = prims.normal[pk]
        nd = float(n @ d)
        if abs(nd) < 1e-9:
            continue
        p0 = prims.p0[pk] - o
        xs = coord[c0:c1][None, :] * texel
        ys = coord[r0:r1][:, None] * texel
        # X = xs a + ys b + s d  on the plane n . (X - p0) = 0
        s = (float(n @ p0) - xs * float(n @ a_ax) - ys * float(n @ b_ax)) / nd
        rel_a = xs * float(a_ax @ g1[k]) + ys * float(b_ax @ g1[k]) + s * float(d @ g1[k])
        rel_b = xs * float(a_ax @ g2[k]) + ys * float(b_ax @ g2[k]) + s * float(d @ g2[k])
        aa = rel_a - float(p0 @ g1[k])
        bb = rel_b - float(p0 @ g2[k])
        zreg = depth[r0:r1, c0:c1]
        hit = (s < zreg) & (aa >= 0) & (bb >= 0)
        hit &= (aa + bb <= 1) if prims.triangle[pk] else ((aa <= 1) & (bb <= 1))
        zreg[hit] = s[hit].astype(np.float32)
        surface[r0:r1, c0:c1][hit] = prims.surface[pk]
    return depth, np.stack([a_ax, b_ax, d]), surface


def cast_rays(
    prims: PrimitiveTable,
    origins_world: np.ndarray,
    directions_world: np.ndarray,
    *,
    cull: bool = False,
    t_min: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray]:
    """First hit of arbitrary rays ``(n, 3)``; returns ``(t, surface)`` with ``t`` in units of
    ``|direction|`` (``inf`` and -1 for a miss). Cost is rays x primitives; keep n small.
    """
    o = np.atleast_2d(origins_world).astype(float)
    d = np.atleast_2d(directions_world).astype(float)
    g1, g2 = _dual_basis(prims.normal, prims.e1, prims.e2)
    best_t = np.full(len(o), np.inf)
    best_s = np.full(len(o), -1, dtype=np.int32)
    for k in range(len(prims)):
        n = prims.normal[k]
        dn = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            tk = ((prims.p0[k] - o) @ n) / dn
        if cull and not prims.two_sided[k]:
            tk = np.where(dn < 0, tk, np.inf)
        x = o + tk[:, None] * d - prims.p0[k]
        a = x @ g1[k]
        b = x @ g2[k]
        ok = (tk > t_min) & (tk < best_t) & (a >= 0) & (b >= 0)
        ok &= (a + b <= 1) if prims.triangle[k] else ((a <= 1) & (b <= 1))
        best_t = np.where(ok, tk, best_t)
        best_s = np.where(ok, prims.surface[k], best_s)
    return best_t, best_s
