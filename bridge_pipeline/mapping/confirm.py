"""Confirm defects across views: only what the photos that see a spot agree on is a defect.

A detector marks texture, stains and seams in one photo that the next photo of the same
spot does not mark. After the merge (:mod:`.merge`), every defect is checked against
every registered photo:

- the photo **sees** the defect when at least half of its sample points (the lifted
  skeleton of a crack, the footprint of an area; at most :data:`MAX_SAMPLES`) project
  into the photo, at least ``border_px`` from its edge, in front of the camera and not
  behind a nearer surface (no cloud point projecting within half ``occlusion_cells``
  cells of it is nearer by more than the depth tolerance: :func:`nearest_depth`), and it
  views the surface within
  ``max_incidence_deg`` of its normal;
- it **resolves** the defect when its ground sampling distance on the spot (depth /
  focal length) is fine enough to show it: a crack's widest point spans at least
  ``confirm_min_width_gsd`` pixels, an area at least ``confirm_min_area_px`` pixels;
- it **detects** the defect when it mapped an observation of it, or when its defect mask
  marks a pixel within ``confirm_radius_mm`` on the surface (``merge_distance_m``'s
  scale, at least 3 px) of at least ``confirm_mask_share`` of the projected samples.

The photos that see and resolve the defect, with those that detect it, are its
*looking* views. A defect is **confirmed** when at least ``confirm_min_views`` photos
detect it and they are at least ``confirm_min_share`` of its looking views. The others
are *candidates*: kept, with the reason, and shown as unconfirmed, but not part of the
record (damage cubes, condition states, exports).

On a labelled cloud (``element_labels``), a confirmed defect that lies on no bridge element
is a candidate too (``confirm_on_element``, :func:`require_element`): a bridge record holds
defects of bridge elements, and one on the terrain or a tree is a false detection, or sits
on a part of the bridge the labelling missed (the reason says which to check).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

from bridge_pipeline.core.layout import DefectsLayout
from bridge_pipeline.mapping.config import MappingConfig
from bridge_pipeline.mapping.merge import MappedDefect
from bridge_pipeline.mapping.observe import Cloud
from bridge_pipeline.mapping.project import CameraView, auto_cell_px, project_cloud

__all__ = [
    "MAX_SAMPLES",
    "NearestDepth",
    "Support",
    "confirm_defects",
    "defect_samples",
    "nearest_depth",
    "view_support",
]

# Sample points of a defect tested per photo (evenly spread over its lifted points).
MAX_SAMPLES = 48
# Share of a defect's samples a photo must show to see it.
SEEN_SHARE = 0.5


@dataclasses.dataclass(frozen=True)
class Support:
    """What the photos say about one defect."""

    looking: tuple[str, ...]  # photos that see and resolve it, or detect it
    detecting: tuple[str, ...]  # photos that detect it
    confirmed: bool
    reason: str  # why it is a candidate ("" when confirmed)
    kind: str = ""  # "too_few_views", "low_share", "off_element" ("" when confirmed)


def defect_samples(defect: MappedDefect, limit: int = MAX_SAMPLES) -> np.ndarray:
    """Up to ``limit`` of the defect's lifted points, spread evenly (local frame, m)."""
    pts = np.concatenate(
        [o.samples for o in defect.observations if len(o.samples)] or [defect.centroid[None]]
    )
    if len(pts) <= limit:
        return pts
    return pts[np.linspace(0, len(pts) - 1, limit).round().astype(np.int64)]


@dataclasses.dataclass(frozen=True)
class NearestDepth:
    """Per cell of ``cell_px`` pixels, the depth of the nearest cloud point projecting
    within ``reach`` cells (inf: none): whatever lies deeper there is hidden."""

    cell_px: int
    depth: np.ndarray  # (rows, cols) float32


def nearest_depth(view: CameraView, cloud: Cloud, cfg: MappingConfig) -> NearestDepth:
    """The photo's z-buffer, its minimum spread over half ``occlusion_cells`` cells so the
    gaps between a near surface's points hide what lies behind them."""
    idx, uv, depth = project_cloud(view, cloud.xyz, chunks=cloud.chunks)
    cell = cfg.cell_px or auto_cell_px(len(idx), view.width, view.height)
    gw, gh = -(-view.width // cell), -(-view.height // cell)
    zbuf = np.full(gw * gh, np.inf, np.float32)
    if len(idx):
        flat = (uv[:, 1] // cell).astype(np.int64) * gw + (uv[:, 0] // cell).astype(np.int64)
        np.minimum.at(zbuf, flat, depth.astype(np.float32))
    reach = max(1, cfg.occlusion_cells // 2)
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * reach + 1, 2 * reach + 1))
    zmin = cv2.erode(zbuf.reshape(gh, gw), k, borderType=cv2.BORDER_REPLICATE)
    return NearestDepth(cell, zmin)


def view_support(
    view: CameraView,
    front: NearestDepth,
    mask: np.ndarray | None,
    defects: Sequence[MappedDefect],
    samples: Sequence[np.ndarray],
    cfg: MappingConfig,
) -> list[tuple[bool, bool]]:
    """Per defect, whether this photo sees and resolves it, and whether its mask marks it.

    ``mask`` is the photo's defect mask (None: the photo has none; it marks nothing).
    """
    out: list[tuple[bool, bool]] = []
    centre = view.centre_local
    tan = math.tan(math.radians(min(cfg.max_incidence_deg, 89.0)))
    cos_max = 1.0 / math.sqrt(1.0 + tan * tan)
    b = cfg.border_px
    dist: np.ndarray | None = None
    for d, pts in zip(defects, samples, strict=True):
        xc = view.to_camera(pts)
        z = xc[:, 2]
        ok = z > 0.05
        uv = np.full((len(pts), 2), -1.0)
        if ok.any():
            uv[ok] = np.asarray(view.camera.img_from_cam(xc[ok]), float).reshape(-1, 2)
        u, v = uv[:, 0], uv[:, 1]
        ok &= (u >= b) & (v >= b) & (u < view.width - b) & (v < view.height - b)
        if ok.sum() < SEEN_SHARE * len(pts):
            out.append((False, False))
            continue
        ray = d.centroid - centre
        range_m = float(np.linalg.norm(ray))
        if range_m <= 0 or abs(float(np.dot(d.normal, ray))) / range_m < cos_max:
            out.append((False, False))
            continue
        cell = front.cell_px
        r = (v[ok] // cell).astype(np.int64).clip(0, front.depth.shape[0] - 1)
        c = (u[ok] // cell).astype(np.int64).clip(0, front.depth.shape[1] - 1)
        surf = front.depth[r, c]
        tol = cfg.depth_tolerance_rel * z[ok] + cfg.depth_tolerance_m
        # hidden where a cloud point projecting near it is nearer by more than the tolerance
        visible = z[ok] <= surf + tol
        if visible.sum() < SEEN_SHARE * len(pts):
            out.append((False, False))
            continue
        gsd_mm = 1000.0 * float(np.median(z[ok][visible])) / max(view.focal_px, 1.0)
        if d.type == "crack":
            resolves = math.isfinite(d.max_width_mm) and (
                d.max_width_mm >= cfg.confirm_min_width_gsd * gsd_mm
            )
        else:
            resolves = d.area_m2 * 1e6 >= cfg.confirm_min_area_px * gsd_mm**2
        marks = False
        if mask is not None:
            if dist is None:  # pixels to the nearest marked pixel, once per photo
                dist = cv2.distanceTransform((mask == 0).astype(np.uint8), cv2.DIST_L2, 3)
            radius = max(3.0, cfg.confirm_radius_mm / max(gsd_mm, 1e-6))
            near = dist[
                v[ok][visible].astype(np.int64).clip(0, mask.shape[0] - 1),
                u[ok][visible].astype(np.int64).clip(0, mask.shape[1] - 1),
            ]
            marks = bool((near <= radius).mean() >= cfg.confirm_mask_share)
        out.append((resolves, marks))
    return out


def _any_in_frame(view: CameraView, pts: np.ndarray) -> bool:
    xc = view.to_camera(pts)
    front = xc[:, 2] > 0.05
    if not front.any():
        return False
    uv = np.asarray(view.camera.img_from_cam(xc[front]), float).reshape(-1, 2)
    return bool(
        (
            (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] < view.width) & (uv[:, 1] < view.height)
        ).any()
    )


def confirm_defects(
    defects: Sequence[MappedDefect],
    views: dict[str, CameraView],
    cloud: Cloud,
    cfg: MappingConfig,
    read_mask: Callable[[str], np.ndarray | None],
) -> list[Support]:
    """The support of every defect over every registered photo (see the module docstring).

    ``read_mask(name)`` returns the defect mask of a photo (None when it has none).
    """
    samples = [defect_samples(d) for d in defects]
    every = np.concatenate(samples) if samples else np.zeros((0, 3))
    looking: list[set[str]] = [set() for _ in defects]
    detecting: list[set[str]] = [{o.image for o in d.observations} for d in defects]
    for name in sorted(views) if defects else ():
        view = views[name]
        if not _any_in_frame(view, every):
            continue  # shows none of them: no z-buffer to build
        front = nearest_depth(view, cloud, cfg)
        mask = read_mask(name)
        if mask is not None and mask.shape != (view.height, view.width):
            mask = None  # not this camera's mask (the mapping itself refuses such masks)
        for i, (resolves, marks) in enumerate(
            view_support(view, front, mask, defects, samples, cfg)
        ):
            if resolves:
                looking[i].add(name)
                if marks:
                    detecting[i].add(name)
    out = []
    for look, det in zip(looking, detecting, strict=True):
        look = look | det
        share = len(det) / len(look) if look else 0.0
        kind = ""
        if len(det) < cfg.confirm_min_views:
            kind = "too_few_views"
            reason = (
                f"detected in {len(det)} photo(s), {cfg.confirm_min_views} needed; "
                f"{len(look)} photo(s) see it at adequate resolution"
            )
        elif share < cfg.confirm_min_share:
            kind = "low_share"
            reason = (
                f"detected in {len(det)} of the {len(look)} photos that see it at adequate "
                f"resolution ({100 * share:.0f} %, {100 * cfg.confirm_min_share:.0f} % needed)"
            )
        else:
            reason = ""
        out.append(Support(tuple(sorted(look)), tuple(sorted(det)), not reason, reason, kind))
    return out


def require_element(
    defects: Sequence[MappedDefect], support: Sequence[Support], no_bridge: str | None
) -> list[Support]:
    """Confirmed defects on no element become candidates (``no_bridge``: the element
    stage found no bridge, and says why)."""
    out = []
    for d, s in zip(defects, support, strict=True):
        if s.confirmed and d.element_index < 0:
            reason = (
                f"{no_bridge}: no defect enters the record"
                if no_bridge
                else "on no bridge element (terrain, vegetation, or a part of the bridge the "
                "element labelling left out: check element_labels or add elements.yaml)"
            )
            s = dataclasses.replace(s, confirmed=False, reason=reason, kind="off_element")
        out.append(s)
    return out


def mask_reader(defects_dir: DefectsLayout | Path) -> Callable[[str], np.ndarray | None]:
    """Read a photo's defect mask by its file-safe name (``DefectsLayout.mask``; None when
    the photo has no mask)."""
    defects = DefectsLayout.of(defects_dir)

    def read(name: str) -> np.ndarray | None:
        path = defects.mask(name)
        if not path.is_file():
            return None
        return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)

    return read
