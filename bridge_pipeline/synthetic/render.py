"""Render one drone photo and its ground-truth defect mask.

Pipeline per image (all numpy/OpenCV, one pass over the pixels per step):

1. ray cast every pixel through the distorted pinhole camera (:mod:`.raycast`): surface id
   and depth;
2. surface point, texture coordinates (metres) and pixel footprint (for mip level choice);
3. albedo: the surface's material tiles (:mod:`.texture`), its stain map (efflorescence,
   water streaks, rust, dirt), formwork joints, tie holes and lane markings, computed in
   texture space with box-filtered coverage, so thin lines alias no more than a real lens;
4. defects: spalls and exposed bars in texture space; cracks projected into the image as
   polylines with their true width in pixels (anti-aliased, darker for wider cracks, with a
   thin moisture halo), kept only where the pixel sees the crack's own surface; the same
   projection writes the instance mask;
5. light: sun through the shadow map, sky light reduced under the deck by the sky-cover
   map, ground bounce; sky gradient where no surface is hit;
6. camera: auto-exposure with a jitter, vignetting, defocus/motion blur, shot and read
   noise, tone curve, 8-bit, then JPEG (written by the caller with EXIF).

Mask convention: value ``k > 0`` at a pixel marks the defect with ``mask_value == k`` in
the date's ``defects.json``. A crack pixel is one that the crack's centreline crosses (a
supercover of the projected polyline) or whose centre lies within half the crack's
projected width of it; a spall pixel is one whose centre's ray hits the spall's outline.
Either only where that surface is the first one hit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import cv2
import numpy as np
from scipy.spatial import cKDTree

from bridge_pipeline.synthetic.bridges import Scene
from bridge_pipeline.synthetic.camera import CameraIntrinsics
from bridge_pipeline.synthetic.defects import Defect, Distractors
from bridge_pipeline.synthetic.geometry import inside_polygon_2d
from bridge_pipeline.synthetic.lighting import Lighting
from bridge_pipeline.synthetic.raycast import cast_pinhole, pixel_rays
from bridge_pipeline.synthetic.texture import (
    MATERIALS,
    TextureBank,
    material_albedo,
    remap_flat,
)

__all__ = [
    "RenderContext",
    "SensorOptions",
    "ShotOptions",
    "StainAtlas",
    "build_stain_atlas",
    "render_image",
]

# A crack photographs wider and darker than its opening: its walls are in shadow and its
# edges are moist, dirty or micro-spalled. The darkened margin is drawn at half strength.
_HALO_MM = 2.0
_HALO_STRENGTH = 0.6
_CRACK_DARKNESS = 0.85


@dataclasses.dataclass(frozen=True)
class SensorOptions:
    """Camera effects (all dimensionless unless the name says otherwise)."""

    noise: float = 1.0  # scale on shot + read noise
    blur_sigma_px: tuple[float, float] = (0.3, 0.75)  # per-image Gaussian blur range
    vignetting: float = 0.25  # relative fall-off at the corners
    exposure_jitter_ev: float = 0.2
    jpeg_quality: int = 92

    def __post_init__(self) -> None:
        if not 50 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be 50-100, got {self.jpeg_quality}")
        if self.noise < 0 or self.vignetting < 0 or self.vignetting >= 1:
            raise ValueError("noise must be >= 0 and vignetting in [0, 1)")


@dataclasses.dataclass(frozen=True)
class ShotOptions:
    """Per-image randomness, drawn by the flight planner."""

    ev_offset: float = 0.0
    blur_sigma_px: float = 0.5
    time_s: float = 0.0  # seconds since the flight's start (moves the water)
    noise_seed: int = 0


@dataclasses.dataclass(frozen=True)
class StainAtlas:
    """Per-surface low-frequency RGB factor maps packed in one image.

    Surface ``s`` occupies columns ``x0[s] .. x0[s] + w[s] - 1`` and rows ``y0 .. y0 + h - 1``;
    its texel ``(i, j)`` lies at texture coordinates ``(j * texel_u_m[s], i * texel_v_m[s])``.
    """

    image: np.ndarray  # (H, W, 3) float32
    x0: np.ndarray
    y0: np.ndarray
    w: np.ndarray
    h: np.ndarray
    texel_u_m: np.ndarray
    texel_v_m: np.ndarray


def _value_noise(
    rng: np.random.Generator, h: int, w: int, extent_m: tuple[float, float], cell_m: float
) -> np.ndarray:
    """Smooth noise ``(h, w)`` over a surface of ``extent_m`` (u, v), features ``cell_m`` wide
    in both directions whatever the map's texel sizes."""
    nu = max(2, math.ceil(extent_m[0] / cell_m) + 2)
    nv = max(2, math.ceil(extent_m[1] / cell_m) + 2)
    small = rng.standard_normal((nv, nu)).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def build_stain_atlas(
    scene: Scene, distractors: Distractors, rng: np.random.Generator, *, width_px: int = 2048
) -> StainAtlas:
    """Stain maps of every surface: tone variation, streaks and the listed stains."""
    S = len(scene.surfaces)
    maps: list[np.ndarray | None] = []
    texel_u = np.ones(S)
    texel_v = np.ones(S)
    for sid, s in enumerate(scene.surfaces):
        if scene.surface_hidden[sid] > 0.999:
            maps.append(None)
            continue
        mat = MATERIALS[s.material]
        eu, ev = (float(x) for x in s.extent_m)
        # at most 160 texels a side, at least 3 cm each; u and v separately
        w = min(math.ceil(eu / max(0.03, eu / 160.0)) + 1, 161)
        h = min(math.ceil(ev / max(0.03, ev / 160.0)) + 1, 161)
        tu = max(eu / max(w - 1, 1), 1e-3)
        tv = max(ev / max(h - 1, 1), 1e-3)
        texel_u[sid], texel_v[sid] = tu, tv
        tone = 0.7 * _value_noise(rng, h, w, (eu, ev), 1.5) + 0.3 * _value_noise(
            rng, h, w, (eu, ev), 0.35
        )
        f = 1.0 + mat.stain_amplitude * np.clip(tone, -2.5, 2.5)
        rgb = np.repeat(f[..., None], 3, axis=2).astype(np.float32)
        uu = np.arange(w)[None, :] * tu
        vv = np.arange(h)[:, None] * tv
        for st in distractors.stains.get(sid, []):
            cu, cv_ = st["centre_uv_m"]
            su, sv = st["size_uv_m"]
            if st["kind"] == "water_streak":
                # from the top edge down, fading with length, soft sides
                side = np.exp(-(((uu - cu) / (0.5 * su)) ** 2))
                down = np.clip((vv - (cv_ - sv)) / max(sv, 1e-3), 0, 1) ** 1.5
                weight = side * down
                factor = np.array([0.70, 0.71, 0.72])
            elif st["kind"] == "efflorescence":
                r2 = ((uu - cu) / su) ** 2 + ((vv - cv_) / sv) ** 2
                weight = np.exp(-2.0 * r2) * (1 + 0.3 * _value_noise(rng, h, w, (eu, ev), 0.08))
                factor = np.array([1.55, 1.55, 1.5])
            elif st["kind"] == "rust_stain":
                side = np.exp(-(((uu - cu) / (0.5 * su)) ** 2))
                down = np.clip(1 - (cv_ - vv) / max(sv, 1e-3), 0, 1) * (vv <= cv_)
                weight = side * down
                factor = np.array([0.92, 0.66, 0.45])
            else:  # dirt near the ground
                side = np.exp(-(((uu - cu) / (0.5 * su)) ** 2))
                up = np.clip(1 - (vv - cv_) / max(sv, 1e-3), 0, 1)
                weight = side * up
                factor = np.array([0.72, 0.74, 0.62])
            weight = np.clip(weight, 0, 1)[..., None].astype(np.float32)
            rgb *= (1 - weight) + weight * factor.astype(np.float32)
        maps.append(rgb)
    # shelf packing
    # one extra (dummy) row for sky pixels
    x0 = np.zeros(S + 1, dtype=np.int32)
    y0 = np.zeros(S + 1, dtype=np.int32)
    ws = np.ones(S + 1, dtype=np.int32)
    hs = np.ones(S + 1, dtype=np.int32)
    texel_u = np.append(texel_u, 1.0)
    texel_v = np.append(texel_v, 1.0)
    order = sorted((i for i in range(S) if maps[i] is not None), key=lambda i: -maps[i].shape[0])
    cx = cy = shelf_h = 0
    for i in order:
        h, w = maps[i].shape[:2]
        if cx + w > width_px:
            cy += shelf_h
            cx = shelf_h = 0
        x0[i], y0[i], ws[i], hs[i] = cx, cy, w, h
        cx += w
        shelf_h = max(shelf_h, h)
    atlas = np.ones((max(cy + shelf_h, 1), width_px, 3), dtype=np.float32)
    for i in order:
        atlas[y0[i] : y0[i] + hs[i], x0[i] : x0[i] + ws[i]] = maps[i]
    return StainAtlas(atlas, x0, y0, ws, hs, texel_u, texel_v)


@dataclasses.dataclass(frozen=True)
class _CrackLine:
    defect_index: int
    surface_id: int
    xyz_world: np.ndarray  # (n, 3)
    width_mm: np.ndarray  # (n,)
    perp_world: np.ndarray  # (n, 3) in-plane unit vector across the crack


@dataclasses.dataclass(frozen=True)
class RenderContext:
    """Everything fixed during one date's flight (picklable, for worker processes)."""

    scene: Scene
    bank: TextureBank
    atlas: StainAtlas
    distractors: Distractors
    defects: tuple[Defect, ...]
    lighting: Lighting
    intr: CameraIntrinsics
    sensor: SensorOptions
    # per-surface tables, last row is a dummy for sky pixels
    normal: np.ndarray
    tex_origin: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    material_index: np.ndarray
    material_names: tuple[str, ...]
    cracks: tuple[_CrackLine, ...]
    crack_batches: dict[int, tuple]  # surface -> (xyz, half-width vectors, width, starts, values)
    sort_rank: np.ndarray  # (S,) int16 rank of each surface in (material, surface) order
    rank_surface: np.ndarray  # inverse of sort_rank
    spalls_by_surface: dict[int, tuple[int, ...]]

    @classmethod
    def build(
        cls,
        scene: Scene,
        bank: TextureBank,
        atlas: StainAtlas,
        distractors: Distractors,
        defects: list[Defect],
        lighting: Lighting,
        intr: CameraIntrinsics,
        sensor: SensorOptions,
    ) -> RenderContext:
        S = len(scene.surfaces)
        names = tuple(sorted({s.material for s in scene.surfaces}))
        normal = np.zeros((S + 1, 3), dtype=np.float32)
        org = np.zeros((S + 1, 3), dtype=np.float64)
        ua = np.zeros((S + 1, 3), dtype=np.float32)
        va = np.zeros((S + 1, 3), dtype=np.float32)
        mi = np.full(S + 1, -1, dtype=np.int16)
        for i, s in enumerate(scene.surfaces):
            normal[i] = s.normal_world
            org[i] = s.tex_origin_world_m
            ua[i] = s.u_axis_world
            va[i] = s.v_axis_world
            mi[i] = names.index(s.material)
        cracks = []
        for di, d in enumerate(defects):
            s = scene.surfaces[d.surface_id]
            for pl, w in zip(d.polylines_uv_m, d.widths_mm, strict=True):
                tan = np.gradient(pl, axis=0)
                tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)
                perp_uv = np.stack([-tan[:, 1], tan[:, 0]], axis=1)
                perp = perp_uv[:, :1] * s.u_axis_world + perp_uv[:, 1:] * s.v_axis_world
                cracks.append(_CrackLine(di, d.surface_id, s.from_uv_m(pl), np.asarray(w), perp))
        batches: dict[int, tuple] = {}
        by_surface: dict[int, list[_CrackLine]] = {}
        for cl in cracks:
            by_surface.setdefault(cl.surface_id, []).append(cl)
        for sid, lines in by_surface.items():
            xyz = np.concatenate([cl.xyz_world for cl in lines])
            half = np.concatenate([(cl.width_mm * 5e-4)[:, None] * cl.perp_world for cl in lines])
            width = np.concatenate([cl.width_mm for cl in lines])
            starts = np.cumsum([0] + [len(cl.xyz_world) for cl in lines])
            values = np.array([cl.defect_index + 1 for cl in lines])
            batches[sid] = (xyz, half, width, starts, values)
        order = sorted(range(S), key=lambda i: (int(mi[i]), i))
        sort_rank = np.zeros(S, dtype=np.int16)
        sort_rank[order] = np.arange(S, dtype=np.int16)
        spalls: dict[int, list[int]] = {}
        for di, d in enumerate(defects):
            if d.kind == "spall":
                spalls.setdefault(d.surface_id, []).append(di)
        return cls(
            scene,
            bank,
            atlas,
            distractors,
            tuple(defects),
            lighting,
            intr,
            sensor,
            normal,
            org,
            ua,
            va,
            mi,
            names,
            tuple(cracks),
            batches,
            sort_rank,
            np.array(order, dtype=np.int32),
            {k: tuple(v) for k, v in spalls.items()},
        )


class _Clock:
    """Accumulates CPU seconds per stage into a dict (or does nothing)."""

    def __init__(self, out: dict[str, float] | None):
        import time

        self._time = time.process_time
        self.out = out
        self.t = self._time() if out is not None else 0.0

    def __call__(self, label: str) -> None:
        if self.out is None:
            return
        now = self._time()
        self.out[label] = self.out.get(label, 0.0) + now - self.t
        self.t = now


def _box_coverage(dist: np.ndarray, width: np.ndarray | float, fp: np.ndarray) -> np.ndarray:
    """Fraction of a pixel (footprint ``fp``) covered by a stripe of ``width`` at ``dist``."""
    hi = np.minimum(dist + fp / 2, width / 2)
    lo = np.maximum(dist - fp / 2, -width / 2)
    return np.clip((hi - lo) / fp, 0.0, 1.0)


_VIGNETTE_CACHE: dict[tuple[int, int, float], np.ndarray] = {}


def _vignette(intr: CameraIntrinsics, strength: float) -> np.ndarray:
    key = (intr.width_px, intr.height_px, strength)
    v = _VIGNETTE_CACHE.get(key)
    if v is None:
        yy, xx = np.mgrid[0 : intr.height_px, 0 : intr.width_px].astype(np.float32)
        r2 = ((xx + 0.5 - intr.cx_px) ** 2 + (yy + 0.5 - intr.cy_px) ** 2) / (
            intr.cx_px**2 + intr.cy_px**2
        )
        v = (1.0 - strength * r2**1.5).astype(np.float32)
        _VIGNETTE_CACHE.clear()
        _VIGNETTE_CACHE[key] = v
    return v


def _tone_lut() -> np.ndarray:
    x = np.linspace(0.0, 1.6, 4096)
    # sRGB-like gamma with a soft shoulder above 0.8 (cameras roll highlights off)
    y = np.where(
        x <= 0.0031308, 12.92 * x, 1.055 * np.power(np.maximum(x, 0.0031308), 1 / 2.4) - 0.055
    )
    y = np.where(y > 0.85, 0.85 + 0.15 * np.tanh((y - 0.85) / 0.15), y)
    return np.clip(np.round(y * 255), 0, 255).astype(np.uint8)


_LUT = _tone_lut()


def _texture_offsets_m(surface_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-surface shift (metres) of the material texture: a low-discrepancy sequence of
    the surface index (golden-ratio multiples), so no two surfaces share a tile region."""
    k = np.asarray(surface_ids, dtype=np.float64) + 1.0
    off_u = np.mod(k * 0.6180339887498949, 1.0) * 997.0
    off_v = np.mod(k * 0.7548776662466927, 1.0) * 991.0
    return off_u.astype(np.float32), off_v.astype(np.float32)


@dataclasses.dataclass(frozen=True)
class _Hits:
    """The pixels that hit a surface, sorted by (material, surface): per-surface parameters
    become scalars and per-material work runs on contiguous slices.

    ``pix`` (N,) are flat pixel indices in that order; group ``g`` (one surface,
    ``group_surf[g]``) is ``pix[starts[g] : starts[g] + counts[g]]``.
    """

    pix: np.ndarray
    starts: np.ndarray
    counts: np.ndarray
    group_surf: np.ndarray

    @property
    def n(self) -> int:
        return len(self.pix)

    def groups(self) -> Iterator[tuple[int, int, int]]:
        """``(surface id, start, count)`` of each group, as Python ints."""
        return zip(
            self.group_surf.tolist(), self.starts.tolist(), self.counts.tolist(), strict=True
        )


@dataclasses.dataclass(frozen=True)
class _HitGeometry:
    """Per hit pixel (in :class:`_Hits` order): the hit point in the camera frame (metres,
    structure of arrays: no (N, 3) temporaries), its texture coordinates (metres), the
    cosine of the incidence angle, the sun's ``n . l`` and the pixel footprint on the
    surface (metres, for the mip level). ``C`` is the camera centre (world, metres) and
    ``rx, ry, rl`` the ray components of every pixel (see :func:`_ray_components`)."""

    C: np.ndarray
    rx: np.ndarray
    ry: np.ndarray
    rl: np.ndarray
    z: np.ndarray
    xc: np.ndarray
    yc: np.ndarray
    u: np.ndarray
    v: np.ndarray
    cos_inc: np.ndarray
    ndl: np.ndarray
    fp: np.ndarray


def render_image(
    ctx: RenderContext,
    R: np.ndarray,
    t: np.ndarray,
    shot: ShotOptions,
    *,
    timings: dict[str, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Render one image.

    ``timings``, if given, receives the CPU seconds of each stage (for benchmarks).

    Returns
    -------
    rgb : (H, W, 3) uint8
    mask : (H, W) uint16
        Defect instance mask (0 = none, else the defect's 1-based index at this date).
    info : dict
        ``defect_pixels`` {defect index: mask pixel count}, ``element_pixels`` {element
        id: pixel count}, ``sky_fraction``, ``exposure_gain``.
    """
    clock = _Clock(timings)
    H, W = ctx.intr.height_px, ctx.intr.width_px
    surf2d, depth2d = cast_pinhole(ctx.scene.prims, ctx.intr, R, t)
    clock("raycast")
    surf_flat = surf2d.ravel()
    hits = _sort_hits(ctx, surf_flat)
    geo = _hit_geometry(ctx, R, t, depth2d, hits)
    clock("geometry")
    albedo, mat_of_group = _material_albedo(ctx, hits, geo, shot)
    clock("materials")
    mask_flat = np.zeros(H * W, dtype=np.uint16)
    defect_px: dict[int, int] = {}
    _apply_stains_decor_spalls(ctx, hits, geo, albedo, mask_flat, defect_px)
    clock("stains_decor_spalls")
    dark = _draw_cracks(
        ctx, R, t, surf2d, set(hits.group_surf.tolist()), mask_flat.reshape(H, W), defect_px
    )
    if dark is not None:
        dk = dark.ravel()[hits.pix]
        nz_ = np.flatnonzero(dk)
        albedo[nz_] *= (1.0 - np.float32(_CRACK_DARKNESS / 255.0) * dk[nz_])[:, None]
    clock("cracks")
    radiance = _radiance(ctx, R, hits, geo, albedo, mat_of_group)
    clock("light")
    sky = np.flatnonzero(surf_flat < 0)
    img = _assemble_image(ctx, R, hits, geo, radiance, sky)
    rgb, gain = _camera_response(ctx, shot, img, radiance)
    clock("camera")
    info = _image_info(ctx.scene, hits, defect_px, len(sky) / (H * W), gain)
    return rgb, mask_flat.reshape(H, W), info


def _sort_hits(ctx: RenderContext, surf_flat: np.ndarray) -> _Hits:
    """Group the pixels that hit a surface (``surf_flat >= 0``) by (material, surface)."""
    hit_idx = np.flatnonzero(surf_flat >= 0)
    key = ctx.sort_rank[surf_flat[hit_idx]]
    order = np.argsort(key, kind="stable")
    pix = hit_idx[order]
    key = key[order]
    N = len(pix)
    if N:
        cut = np.flatnonzero(key[1:] != key[:-1]) + 1
        starts = np.concatenate([[0], cut])
        counts = np.diff(np.concatenate([starts, [N]]))
        group_surf = ctx.rank_surface[key[starts]]
    else:
        starts = counts = group_surf = np.zeros(0, dtype=np.int64)
    return _Hits(pix, starts, counts, group_surf)


def _hit_geometry(
    ctx: RenderContext, R: np.ndarray, t: np.ndarray, depth2d: np.ndarray, hits: _Hits
) -> _HitGeometry:
    """Hit points, texture coordinates, incidence, sun ``n . l`` and footprints of the hit
    pixels, one surface group at a time."""
    intr, scene, pix = ctx.intr, ctx.scene, hits.pix
    N = hits.n
    C = (-R.T @ t).astype(np.float64)
    rx, ry, rl = _ray_components(intr)
    z = depth2d.ravel()[pix]
    # hit points in the camera frame (structure of arrays: no (N, 3) temporaries)
    xc = rx[pix] * z
    yc = ry[pix] * z
    ray_len = rl[pix]
    u = np.empty(N, np.float32)
    v = np.empty(N, np.float32)
    cos_inc = np.empty(N, np.float32)
    ndl = np.empty(N, np.float32)
    sun = ctx.lighting.sun_dir_world
    for s, a, c in hits.groups():
        b = a + c
        srf = scene.surfaces[s]
        co = C - srf.tex_origin_world_m
        # (P_world - o) . axis = (C - o) . axis + P_cam . (R axis)
        ua = R @ srf.u_axis_world
        va = R @ srf.v_axis_world
        nc = R @ srf.normal_world
        zz, xx, yy = z[a:b], xc[a:b], yc[a:b]
        u[a:b] = (
            np.float32(co @ srf.u_axis_world + 0.0)
            + xx * np.float32(ua[0])
            + yy * np.float32(ua[1])
            + zz * np.float32(ua[2])
        )
        v[a:b] = (
            np.float32(co @ srf.v_axis_world)
            + xx * np.float32(va[0])
            + yy * np.float32(va[1])
            + zz * np.float32(va[2])
        )
        dn = (xx * np.float32(nc[0]) + yy * np.float32(nc[1]) + zz * np.float32(nc[2])) / zz
        cos_inc[a:b] = np.abs(dn) / ray_len[a:b]
        ndl[a:b] = max(float(srf.normal_world @ sun), 0.0)
    # footprint for the mip level: the geometric mean of the footprint's two axes (1 and
    # 1/cos), a compromise between blur and aliasing on surfaces seen at grazing angles
    fp = z * ray_len / np.float32(intr.focal_px) / np.sqrt(np.maximum(cos_inc, np.float32(0.05)))
    fp = np.maximum(fp, np.float32(1e-4))
    return _HitGeometry(C, rx, ry, rl, z, xc, yc, u, v, cos_inc, ndl, fp)


def _material_albedo(
    ctx: RenderContext, hits: _Hits, geo: _HitGeometry, shot: ShotOptions
) -> tuple[np.ndarray, np.ndarray]:
    """Albedo ``(N, 3)`` of the hit pixels from their materials' tiles, one material (a
    contiguous slice) at a time; also returns the material index of each group."""
    starts, counts, group_surf = hits.starts, hits.counts, hits.group_surf
    albedo = np.empty((hits.n, 3), dtype=np.float32)
    mat_of_group = ctx.material_index[group_surf]
    for mi in np.unique(mat_of_group).tolist():
        gsel = np.flatnonzero(mat_of_group == mi)
        a = int(starts[gsel[0]])
        b = int(starts[gsel[-1]] + counts[gsel[-1]])
        m = MATERIALS[ctx.material_names[mi]]
        # each surface samples its own region of the material's tiles: same-sized
        # surfaces (girders side by side, columns) would otherwise look identical
        off_u, off_v = _texture_offsets_m(group_surf[gsel])
        uu = geo.u[a:b] + np.repeat(off_u, counts[gsel])
        vv = geo.v[a:b] + np.repeat(off_v, counts[gsel])
        if m.flows:
            uu = uu + np.float32(0.35 * shot.time_s)
            vv = vv + np.float32(0.11 * shot.time_s)
        albedo[a:b] = material_albedo(ctx.bank, m, uu, vv, geo.fp[a:b])
    return albedo, mat_of_group


def _apply_stains_decor_spalls(
    ctx: RenderContext,
    hits: _Hits,
    geo: _HitGeometry,
    albedo: np.ndarray,
    mask_flat: np.ndarray,
    defect_px: dict[int, int],
) -> None:
    """Formwork joints, tie holes, markings and spalls per surface, then the stain atlas
    factor, into ``albedo`` (in place); spalls also write ``mask_flat`` and
    ``defect_px``."""
    at = ctx.atlas
    u, v, fp, pix = geo.u, geo.v, geo.fp, hits.pix
    ax = np.empty(hits.n, np.float32)
    ay = np.empty(hits.n, np.float32)
    dist = ctx.distractors
    spall_mat = MATERIALS["spall"]
    spalls_by_surface = ctx.spalls_by_surface
    for s, a, c in hits.groups():
        b = a + c
        ax[a:b] = at.x0[s] + np.clip(u[a:b] * np.float32(1.0 / at.texel_u_m[s]), 0, at.w[s] - 1)
        ay[a:b] = at.y0[s] + np.clip(v[a:b] * np.float32(1.0 / at.texel_v_m[s]), 0, at.h[s] - 1)
        if s in dist.joints or s in dist.tie_holes or s in dist.markings:
            _apply_decor(dist, s, u[a:b], v[a:b], fp[a:b], albedo[a:b])
        for di in spalls_by_surface.get(s, ()):
            n_px = _apply_spall(
                ctx,
                ctx.defects[di],
                di,
                spall_mat,
                u[a:b],
                v[a:b],
                fp[a:b],
                albedo[a:b],
                mask_flat,
                pix[a:b],
            )
            if n_px:
                defect_px[di] = n_px
    albedo *= remap_flat(at.image, ax, ay)


@dataclasses.dataclass(frozen=True)
class _MapLookup:
    """Looks the hit points up in the light maps (shadow depth, sky cover).

    ``R`` is the camera's cam_from_world rotation, ``rel0`` the camera centre relative to
    the maps' origin (world, metres), ``normals_w`` the world normal of each hit group.
    """

    R: np.ndarray
    geo: _HitGeometry
    normals_w: np.ndarray
    counts: np.ndarray
    rel0: np.ndarray

    def coords(self, axes, texel, size, offset_m, sel=None) -> list[np.ndarray]:
        """Texel coordinates (and depth along the rays) of hit points in a light map.

        The points are looked up ``offset_m`` out along their surface normal ("normal
        offset"): no self-shadowing acne, and faces at the edge of an occluder's footprint
        do not flicker between covered and open from one map texel to the next. Along a
        map axis the offset is a per-surface constant.
        """
        g = self.geo
        xs, ys, zs = (g.xc, g.yc, g.z) if sel is None else (g.xc[sel], g.yc[sel], g.z[sel])
        out = []
        for k, ax_w in enumerate(axes):
            ac = (self.R @ ax_w).astype(np.float32)
            per_surface = np.repeat(
                (offset_m * (self.normals_w @ ax_w)).astype(np.float32), self.counts
            )
            if sel is not None:
                per_surface = per_surface[sel]
            val = xs * ac[0] + ys * ac[1] + zs * ac[2] + per_surface + np.float32(self.rel0 @ ax_w)
            if k < 2:
                val = val * np.float32(1.0 / texel) + np.float32(size / 2 - 0.5)
            out.append(val)
        return out


def _sun_visibility(lt: Lighting, look: _MapLookup, ndl: np.ndarray) -> np.ndarray:
    """Fraction (0, 0.5 or 1) of each hit point the sun reaches, from two taps of the
    shadow map; 0 where the surface faces away from the sun."""
    N = len(ndl)
    lit = np.zeros(N, dtype=np.float32)
    sunlit = ndl > 0
    n_sun = int(np.count_nonzero(sunlit))
    if not n_sun:
        return lit
    # mostly sunlit: skip the gathers and look every pixel up
    need = None if n_sun > 0.6 * N else np.flatnonzero(sunlit)
    size_s = lt.shadow_depth.shape[0]
    sx, sy, sd = look.coords(
        lt.shadow_axes, lt.shadow_texel_m, size_s, 1.5 * lt.shadow_texel_m, need
    )
    nd = ndl if need is None else ndl[need]
    sd -= 0.03 + 2.0 * lt.shadow_texel_m * np.sqrt(np.clip(1 - nd * nd, 0, 1)) / np.maximum(nd, 0.2)
    # two diagonal percentage-closer taps: soft enough at 4-5 cm texels
    acc = np.zeros(len(sd), np.float32)
    for o in (-0.5, 0.5):
        occ = remap_flat(
            lt.shadow_depth,
            sx + np.float32(o),
            sy + np.float32(o),
            nearest=True,
            border=cv2.BORDER_CONSTANT,
            border_value=1e9,
        )
        acc += sd <= occ
    if need is None:
        lit = np.where(sunlit, np.float32(0.5) * acc, np.float32(0.0))
    else:
        lit[need] = 0.5 * acc
    return lit


def _sky_openness(lt: Lighting, look: _MapLookup) -> np.ndarray:
    """Ambient factor of each hit point: 1 in the open, down to 0.22 where the sky-cover
    map says a surface above covers it (under the deck)."""
    size_c = lt.cover_height_m.shape[0]
    cxm, cym, cd = look.coords(lt.cover_axes, lt.cover_texel_m, size_c, 1.5 * lt.cover_texel_m)
    over_h = remap_flat(
        lt.cover_height_m, cxm, cym, nearest=True, border=cv2.BORDER_CONSTANT, border_value=-1e9
    )
    frac = remap_flat(lt.cover_fraction, cxm, cym)
    # cover rays travel along -z: the point is covered where it is lower than the first
    # surface seen from above
    covered = (np.float32(lt.map_origin_world[2] + 0.08) - cd) < over_h
    return 1.0 - 0.78 * frac * covered


def _radiance(
    ctx: RenderContext,
    R: np.ndarray,
    hits: _Hits,
    geo: _HitGeometry,
    albedo: np.ndarray,
    mat_of_group: np.ndarray,
) -> np.ndarray:
    """Radiance ``(N, 3)`` of the hit pixels: sun through the shadow map, sky light reduced
    by the sky-cover map, ground bounce, and the sky's reflection on water."""
    lt = ctx.lighting
    scene, counts, starts = ctx.scene, hits.counts, hits.starts
    normals_w = np.array([scene.surfaces[s].normal_world for s in hits.group_surf.tolist()])
    look = _MapLookup(R, geo, normals_w, counts, geo.C - lt.map_origin_world)
    lit = _sun_visibility(lt, look, geo.ndl)
    ao = _sky_openness(lt, look)
    sun_level = float(lt.sun_rgb.mean()) * max(math.sin(math.radians(lt.sun_elevation_deg)), 0.1)
    k_b = 0.3 * (sun_level + float(lt.sky_rgb.mean()))
    nz_g = normals_w[:, 2] if len(normals_w) else np.zeros(0)
    sky_f = np.repeat((0.5 + 0.5 * nz_g).astype(np.float32), counts) * ao
    bounce = np.repeat(((0.5 - 0.5 * nz_g) * k_b).astype(np.float32), counts) * (0.45 + 0.55 * ao)
    direct = geo.ndl * lit
    bounce_rgb = (0.95, 0.97, 0.85)
    light = np.empty((3, hits.n), dtype=np.float32)  # per channel, contiguous (faster)
    for ch in range(3):
        np.multiply(direct, lt.sun_rgb[ch], out=light[ch])
        light[ch] += sky_f * lt.sky_rgb[ch]
        light[ch] += bounce * np.float32(bounce_rgb[ch])
    radiance = albedo * light.T
    if "water" in ctx.material_names:
        wi = ctx.material_names.index("water")
        gsel = np.flatnonzero(mat_of_group == wi)
        if len(gsel):
            a = int(starts[gsel[0]])
            b = int(starts[gsel[-1]] + counts[gsel[-1]])
            # Schlick's Fresnel term; a creek reflects its banks as much as the sky, so
            # only part of it is sky light
            fres = 0.02 + 0.98 * (1 - geo.cos_inc[a:b]) ** 5
            refl = (MATERIALS["water"].specular * 0.3 + 0.5 * fres) * ao[a:b]
            radiance[a:b] += refl[:, None] * lt.sky_rgb * np.float32(0.8)
    return radiance


def _assemble_image(
    ctx: RenderContext,
    R: np.ndarray,
    hits: _Hits,
    geo: _HitGeometry,
    radiance: np.ndarray,
    sky: np.ndarray,
) -> np.ndarray:
    """The linear image ``(H, W, 3)`` float32: ``radiance`` at the hit pixels, a sky
    gradient (horizon to zenith, by the ray's elevation) at the ``sky`` pixels."""
    H, W = ctx.intr.height_px, ctx.intr.width_px
    lt = ctx.lighting
    rx, ry, rl = geo.rx, geo.ry, geo.rl
    N = hits.n
    # assemble the image with one row gather (np.take is much faster than fancy indexing)
    rows = np.empty((N + len(sky), 3), dtype=np.float32)
    rows[:N] = radiance
    inv = np.empty(H * W, dtype=np.int64)
    inv[hits.pix] = np.arange(N)
    if len(sky):
        inv[sky] = np.arange(N, N + len(sky))
        # world z of the unit ray: (R^T d)_z = d . R[:, 2]
        el = (
            rx[sky] * np.float32(R[0, 2]) + ry[sky] * np.float32(R[1, 2]) + np.float32(R[2, 2])
        ) / rl[sky]
        t_ = np.clip(el, 0, 1)[:, None] ** 0.6
        horizon = np.array([0.95, 0.97, 1.0], dtype=np.float32)
        if lt.cloud_cover < 0.4:
            zenith = np.array([0.45, 0.62, 0.95], dtype=np.float32)
        else:
            zenith = np.array([0.8, 0.82, 0.86], dtype=np.float32)
        rows[N:] = (horizon + (zenith - horizon) * t_) * np.float32(1.4 + 0.6 * lt.cloud_cover)
    return np.take(rows, inv, axis=0).reshape(H, W, 3)


def _camera_response(
    ctx: RenderContext, shot: ShotOptions, img: np.ndarray, radiance: np.ndarray
) -> tuple[np.ndarray, float]:
    """Auto-exposure (on the median luminance of ``radiance``, with the shot's EV offset),
    vignetting, blur, shot and read noise and the tone curve: the 8-bit image and the
    exposure gain. ``img`` is modified."""
    intr = ctx.intr
    step = max(1, len(radiance) // 20000)
    lum = radiance[::step] @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
    med = float(np.median(lum)) if len(lum) else 0.2
    gain = float(np.clip(0.17 / max(med, 1e-4), 0.25, 16.0)) * 2.0**shot.ev_offset
    # exposure, vignetting and the tone curve's 12-bit input scale in one multiply
    q_scale = np.float32(4095 / 1.6)
    img *= (np.float32(gain) * q_scale * _vignette(intr, ctx.sensor.vignetting))[..., None]
    if shot.blur_sigma_px > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), shot.blur_sigma_px)
    k = ctx.sensor.noise
    if k > 0:
        rng = np.random.default_rng(shot.noise_seed)
        iso = max(1.0, gain / 2.0)
        # shot + read noise (in 12-bit units), its level from the green channel
        luma = img[..., 1]
        sigma = np.sqrt(
            np.maximum(luma, 0) * np.float32(0.0006 * iso * k * k * q_scale)
            + np.float32((0.0025 * iso * k * q_scale) ** 2)
        ) * np.float32(1.0 / 104.51)
        # triangular noise of unit variance from two random bytes: cheaper than normals
        b = np.frombuffer(rng.bytes(2 * img.size), dtype=np.uint8).reshape(2, *img.shape)
        noise = b[0].astype(np.float32)
        noise += b[1]
        noise -= np.float32(255.0)
        noise *= sigma[..., None]
        img += noise
    np.clip(img, 0, 4095, out=img)
    return _LUT[img.astype(np.uint16)], gain


def _image_info(
    scene: Scene, hits: _Hits, defect_px: dict[int, int], sky_fraction: float, gain: float
) -> dict:
    """The ``info`` dict of :func:`render_image` (pixel counts per defect and element)."""
    elem_px: dict[str, int] = {}
    for s, c in zip(hits.group_surf.tolist(), hits.counts.tolist(), strict=True):
        eid = scene.element_of_surface(s).element_id
        elem_px[eid] = elem_px.get(eid, 0) + int(c)
    return {
        "defect_pixels": {int(k_): int(v_) for k_, v_ in sorted(defect_px.items())},
        "element_pixels": dict(sorted(elem_px.items())),
        "sky_fraction": float(sky_fraction),
        "exposure_gain": gain,
    }


def _fmod(x: np.ndarray, p: float) -> np.ndarray:
    """``x mod p`` in [0, p) for float32 arrays (np.mod is several times slower)."""
    return x - np.float32(p) * np.floor(x * np.float32(1.0 / p))


def _apply_decor(dist: Distractors, s: int, us, vs, fs, albedo) -> None:
    """Formwork joints, tie holes and lane markings of surface ``s`` (in place)."""
    if s in dist.joints:
        pu, pv, ou, ov, wj, contrast = dist.joints[s]
        cov = np.zeros(len(us), dtype=np.float32)
        if pu > 0:
            d = np.abs(_fmod(us - np.float32(ou), pu) - np.float32(pu / 2))
            cov = np.maximum(cov, _box_coverage(pu / 2 - d, wj, fs))
        if pv > 0:
            d = np.abs(_fmod(vs - np.float32(ov), pv) - np.float32(pv / 2))
            cov = np.maximum(cov, _box_coverage(pv / 2 - d, wj, fs))
        albedo *= (1.0 + np.float32(contrast) * cov)[:, None]
        if pu > 0 and pv > 0:
            # panel-to-panel tone differences of the formwork
            ku = np.floor((us - ou) / pu)
            kv = np.floor((vs - ov) / pv)
            hsh = np.sin(ku * 12.9898 + kv * 78.233 + float(s)) * 43758.5453
            albedo *= (1.0 + 0.05 * (hsh - np.floor(hsh) - 0.5)).astype(np.float32)[:, None]
    if s in dist.tie_holes:
        pu, pv, ou, ov, rad = dist.tie_holes[s]
        du = _fmod(us - np.float32(ou), pu) - np.float32(pu / 2)
        dv = _fmod(vs - np.float32(ov), pv) - np.float32(pv / 2)
        r = np.sqrt(du * du + dv * dv)
        cov = np.clip((rad + fs / 2 - r) / fs, 0, 1) * np.minimum(1.0, 2 * rad / fs) ** 2
        albedo *= (1.0 - 0.55 * cov).astype(np.float32)[:, None]
    for vc, wm, rgb, period, dash in dist.markings.get(s, ()):
        cov = _box_coverage(np.abs(vs - vc), wm, fs)
        if period > 0:
            cov = cov * (_fmod(us, period) < dash)
        cov = cov.astype(np.float32)[:, None]
        albedo[:] = albedo * (1 - cov) + np.asarray(rgb, dtype=np.float32) * cov


def _apply_spall(ctx, d, di, spall_mat, us, vs, fs, albedo, mask_flat, pix) -> int:
    """Spall appearance and mask on one surface's pixels (in place); returns pixel count."""
    poly = d.polygon_uv_m
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    cand = np.flatnonzero((us >= lo[0]) & (us <= hi[0]) & (vs >= lo[1]) & (vs <= hi[1]))
    if len(cand) == 0:
        return 0
    uv = np.stack([us[cand], vs[cand]], axis=1).astype(np.float64)
    inside = inside_polygon_2d(uv, poly)
    sel = cand[inside]
    if len(sel) == 0:
        return 0
    c = poly.mean(axis=0)
    rim = ~inside_polygon_2d(uv[inside], c + 0.86 * (poly - c))
    alb = material_albedo(ctx.bank, spall_mat, us[sel], vs[sel], fs[sel])
    # the broken surface lies in its own shadow: darker toward the rim
    alb *= 0.75
    alb[rim] *= 0.5
    for bar in d.rebar_uv_m:
        dy = np.abs(vs[sel] - bar[0, 1])
        onbar = (dy < 0.008) & (us[sel] >= bar[:, 0].min()) & (us[sel] <= bar[:, 0].max())
        shade = (1.0 + 0.6 * (0.008 - dy[onbar]) / 0.008).astype(np.float32)
        alb[onbar] = np.array([0.20, 0.09, 0.04], dtype=np.float32) * shade[:, None]
    albedo[sel] = alb
    mask_flat[pix[sel]] = di + 1
    return len(sel)


_RAY_CACHE: dict[CameraIntrinsics, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _ray_components(intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat ``(x, y, |(x, y, 1)|)`` of the undistorted pixel rays (camera frame, z = 1)."""
    r = _RAY_CACHE.get(intr)
    if r is None:
        rays = pixel_rays(intr)
        rx = np.ascontiguousarray(rays[..., 0].ravel())
        ry = np.ascontiguousarray(rays[..., 1].ravel())
        rl = np.sqrt(rx * rx + ry * ry + 1.0).astype(np.float32)
        _RAY_CACHE.clear()
        r = _RAY_CACHE[intr] = (rx, ry, rl)
    return r


def _lookup_nearest(img: np.ndarray, x: np.ndarray, y: np.ndarray, outside: float) -> np.ndarray:
    h, w = img.shape
    xi = np.rint(x).astype(np.int64)
    yi = np.rint(y).astype(np.int64)
    ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    out = np.full(len(x), outside, dtype=np.float32)
    out[ok] = img[yi[ok], xi[ok]]
    return out


def project_polyline(
    intr: CameraIntrinsics, R: np.ndarray, t: np.ndarray, xyz_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project world points: ``(uv_px, valid, z_cam_m)``."""
    pc = xyz_world @ R.T + t
    uv, ok = intr.project(pc)
    return uv, ok, pc[:, 2]


def _runs(ok: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs ``[a, b)`` of True."""
    if not ok.any():
        return []
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0]
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _resample(p: np.ndarray, step_px: float, *values: np.ndarray) -> tuple[np.ndarray, ...]:
    """A polyline resampled at most ``step_px`` apart (its vertices kept), and per-vertex
    ``values`` interpolated linearly at the new points."""
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    n = np.maximum(1, np.ceil(seg / step_px)).astype(np.int64)
    idx = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    out = [np.concatenate([p[idx] + (p[idx + 1] - p[idx]) * frac[:, None], p[-1:]])]
    for v in values:
        out.append(np.concatenate([v[idx] + (v[idx + 1] - v[idx]) * frac, v[-1:]]))
    return tuple(out)


# Crack pixels are shaded by the share of their area the crack covers, from a 4 x 4 grid
# of samples each, against centre lines resampled every 0.1 px.
_COVER_SAMPLES = 4
_COVER_STEP_PX = 0.1


def _cover_crack(
    layer_d: np.ndarray,
    layer_m: np.ndarray,
    p: np.ndarray,
    w_px: np.ndarray,
    halo_px: np.ndarray,
    val: int,
) -> None:
    """Shade one projected crack polyline into the darkness layer and mark its mask.

    A pixel's darkness is the share of it covered by the opening (``w_px`` wide, full
    darkness) plus ``_HALO_STRENGTH`` times the share covered by the darkened margin only
    (``w_px + halo_px`` wide), so that across the crack the darkening integrates to
    ``w_px + _HALO_STRENGTH * halo_px`` pixels. The mask marks the pixels whose centre lies
    within half the opening of the centre line. Both keep their larger value where lines
    meet.
    """
    H, W = layer_d.shape
    line, w_line, halo_line = _resample(p, _COVER_STEP_PX, w_px, halo_px)
    core = w_line / 2
    outer = core + halo_line / 2
    reach = int(np.ceil(outer.max())) + 1
    # candidate pixels: every pixel within reach of a resampled point
    step = max(1, int(0.5 / _COVER_STEP_PX))
    base = np.floor(line[::step]).astype(np.int64)
    off = np.arange(-reach, reach + 1)
    cand = (
        base[:, None, None, :] + np.stack(np.meshgrid(off, off, indexing="ij"), -1)[None]
    ).reshape(-1, 2)
    inb = (cand[:, 0] >= 0) & (cand[:, 0] < W) & (cand[:, 1] >= 0) & (cand[:, 1] < H)
    cand = np.unique(cand[inb], axis=0)
    if not len(cand):
        return
    tree = cKDTree(line)
    g = (np.arange(_COVER_SAMPLES) + 0.5) / _COVER_SAMPLES
    sub = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    q = (cand[:, None, :] + sub[None, :, :]).reshape(-1, 2)
    d, j = tree.query(q, distance_upper_bound=reach + 1.0)
    j = np.minimum(j, len(line) - 1)
    d = d.reshape(len(cand), -1)
    j = j.reshape(len(cand), -1)
    cov_core = (d < core[j]).mean(axis=1)
    cov_outer = (d < outer[j]).mean(axis=1)
    dark = cov_core + _HALO_STRENGTH * (cov_outer - cov_core)
    keep = dark > 0
    cx, cy = cand[keep, 0], cand[keep, 1]
    value = np.round(255 * np.clip(dark[keep], 0, 1)).astype(np.uint8)
    layer_d[cy, cx] = np.maximum(layer_d[cy, cx], value)
    dc, jc = tree.query(cand + 0.5, distance_upper_bound=reach + 1.0)
    inside = np.isfinite(dc) & (dc < core[np.minimum(jc, len(line) - 1)])
    layer_m[cand[inside, 1], cand[inside, 0]] = val


def _draw_cracks(ctx, R, t, surf2d, present, mask2d, defect_px) -> np.ndarray | None:
    """Draw every visible crack polyline; returns the darkness image (uint8) or None."""
    intr = ctx.intr
    H, W = intr.height_px, intr.width_px
    dark = None
    scratch_d = scratch_m = None
    for sid, batch in ctx.crack_batches.items():
        if sid not in present:
            continue
        xyz, half, width_mm, starts, values = batch
        # one projection for all of the surface's crack vertices (and their edges)
        uv_all, ok_all, _ = project_polyline(intr, R, t, xyz)
        ok_all &= (uv_all[:, 0] > -50) & (uv_all[:, 0] < W + 50)
        ok_all &= (uv_all[:, 1] > -50) & (uv_all[:, 1] < H + 50)
        if ok_all.sum() < 2:
            continue
        uva, oka, _ = project_polyline(intr, R, t, xyz + half)
        uvb, okb, _ = project_polyline(intr, R, t, xyz - half)
        ok_all &= oka & okb
        w_all = np.linalg.norm(uva - uvb, axis=1)
        halo_all = w_all * (_HALO_MM / width_mm)
        if scratch_d is None:
            scratch_d = np.zeros((H, W), dtype=np.uint8)
            scratch_m = np.zeros((H, W), dtype=np.uint16)
        layer_d, layer_m = scratch_d, scratch_m
        drawn = False
        box = [W, H, 0, 0]
        for li in range(len(values)):
            a_l, b_l = int(starts[li]), int(starts[li + 1])
            uv, ok = uv_all[a_l:b_l], ok_all[a_l:b_l]
            w_px, halo_px = w_all[a_l:b_l], halo_all[a_l:b_l]
            val = int(values[li])
            for a, b in _runs(ok):
                if b - a < 2:
                    continue
                p = uv[a:b]
                wp = w_px[a:b]
                hp = halo_px[a:b]
                box = [
                    min(box[0], int(p[:, 0].min()) - 4),
                    min(box[1], int(p[:, 1].min()) - 4),
                    max(box[2], int(p[:, 0].max()) + 5),
                    max(box[3], int(p[:, 1].max()) + 5),
                ]
                drawn = True
                # mask: supercover of the centreline (a crack below a pixel still marks the
                # pixels it crosses); the rest of the mask and the darkness by coverage below
                (pts,) = _resample(p, 0.25)
                cols = np.floor(pts[:, 0]).astype(np.int64)
                rows = np.floor(pts[:, 1]).astype(np.int64)
                inb = (cols >= 0) & (cols < W) & (rows >= 0) & (rows < H)
                layer_m[rows[inb], cols[inb]] = val
                _cover_crack(layer_d, layer_m, p, wp, hp, val)
        if not drawn:
            continue
        # lines are drawn up to their thickness beyond their vertices
        grow = int(np.ceil(np.max(np.where(ok_all, w_all + halo_all, 0.0)))) + 1
        c0, r0 = max(box[0] - grow, 0), max(box[1] - grow, 0)
        c1, r1 = min(box[2] + grow, W), min(box[3] + grow, H)
        if c1 <= c0 or r1 <= r0:
            layer_d.fill(0)
            layer_m.fill(0)
            continue
        own = surf2d[r0:r1, c0:c1] == sid
        ld = layer_d[r0:r1, c0:c1]
        lm = layer_m[r0:r1, c0:c1]
        if dark is None:
            dark = np.zeros((H, W), dtype=np.uint8)
        dreg = dark[r0:r1, c0:c1]
        np.maximum(dreg, np.where(own, ld, 0).astype(np.uint8), out=dreg)
        mreg = mask2d[r0:r1, c0:c1]
        put = own & (lm > 0)
        mreg[put] = lm[put]
        vals, cnts = np.unique(lm[put], return_counts=True)
        for val, cnt in zip(vals.tolist(), cnts.tolist(), strict=True):
            defect_px[val - 1] = defect_px.get(val - 1, 0) + int(cnt)
        ld[:] = 0  # the scratch layers are reused for the next surface
        lm[:] = 0
    return dark
