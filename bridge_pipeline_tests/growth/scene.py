"""A tiny scene for the growth tests: a textured concrete plane photographed from above.

Photos are exact homographies of a texture lying on the plane ``z = 0`` (world frame,
metres), so poses, pixels and cracks are known exactly and nothing needs rendering.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pycolmap

from bridge_pipeline.reconstruction.georef import Georeference

TEX_PX = 900
TEX_M_PER_PX = 0.002  # the texture covers 1.8 m x 1.8 m, centred on the origin
W, H, F = 480, 360, 420.0
EPSG = 32613
BASE_ORIGIN = np.array([492000.0, 4490000.0, 1500.0])


def texture(seed: int = 0) -> np.ndarray:
    """Concrete-like grey texture (uint8, TEX_PX x TEX_PX): noise at several scales."""
    rng = np.random.default_rng(seed)
    out = np.zeros((TEX_PX, TEX_PX), np.float32)
    for sigma, amp in ((1.0, 25.0), (3.0, 30.0), (9.0, 35.0), (25.0, 30.0)):
        out += amp * cv2.GaussianBlur(rng.standard_normal(out.shape).astype(np.float32),
                                      (0, 0), sigma) * sigma  # fmt: skip
    return np.clip(128 + out, 0, 255).astype(np.uint8)


def tex_from_world(xy_m: np.ndarray) -> np.ndarray:
    return np.asarray(xy_m, float) / TEX_M_PER_PX + TEX_PX / 2


def crack_polyline(length_m: float) -> np.ndarray:
    """A wavy crack starting at (-0.3, -0.1) m, running along +x, world metres (n, 2)."""
    x = np.linspace(-0.3, -0.3 + length_m, max(2, int(length_m / 0.005)))
    return np.c_[x, -0.1 + 0.03 * np.sin(x * 12.0)]


def draw_crack(tex: np.ndarray, line_m: np.ndarray, width_px: int = 3) -> tuple:
    """Darken a crack into a copy of ``tex``; return (texture, crack mask on the texture)."""
    pts = np.round(tex_from_world(line_m) * 8).astype(np.int32).reshape(-1, 1, 2)
    mask = np.zeros(tex.shape, np.uint8)
    cv2.polylines(mask, [pts], False, 255, width_px, cv2.LINE_AA, shift=3)
    out = tex.astype(np.float32) * (1.0 - 0.7 * mask / 255.0)
    return out.astype(np.uint8), mask > 96


def look_down(centre_m, yaw_deg: float = 0.0, tilt_deg: float = 0.0) -> tuple:
    """``cam_from_world`` (R, t) of a camera at ``centre_m`` looking down (z forward)."""
    down = np.diag([1.0, -1.0, -1.0])
    cy, sy = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    ct, st = np.cos(np.radians(tilt_deg)), np.sin(np.radians(tilt_deg))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, ct, -st], [0, st, ct]])
    r = rx @ down @ rz.T
    return r, -r @ np.asarray(centre_m, float)


def k_matrix() -> np.ndarray:
    return np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])


def image_from_tex(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homography mapping texture pixels to image pixels (plane z = 0)."""
    a = np.array([[TEX_M_PER_PX, 0, -TEX_PX / 2 * TEX_M_PER_PX],
                  [0, TEX_M_PER_PX, -TEX_PX / 2 * TEX_M_PER_PX], [0, 0, 1.0]])  # fmt: skip
    return k_matrix() @ np.c_[r[:, 0], r[:, 1], t] @ a


def photo(tex: np.ndarray, r: np.ndarray, t: np.ndarray) -> np.ndarray:
    # OpenCV maps integer positions; COLMAP pixel centres are at +0.5: shift by half a pixel
    shift = np.array([[1, 0, -0.5], [0, 1, -0.5], [0, 0, 1.0]])
    m = shift @ image_from_tex(r, t) @ np.linalg.inv(shift)
    flags = cv2.INTER_LINEAR if tex.dtype == np.uint8 else cv2.INTER_NEAREST
    return cv2.warpPerspective(tex, m, (W, H), flags=flags)


def write_sparse(stage: Path, cams: dict[str, tuple], origin_crs_m: np.ndarray) -> Path:
    """A georeferenced sparse stage folder: ``cams`` {name: (R, t)} in the world frame,
    a grid of points on the plane; the local frame is the world minus ``origin_crs_m -
    BASE_ORIGIN``."""
    shift = np.asarray(origin_crs_m, float) - BASE_ORIGIN
    text = stage / "text"
    text.mkdir(parents=True)
    (text / "cameras.txt").write_text(f"1 SIMPLE_PINHOLE {W} {H} {F} {W / 2} {H / 2}\n")
    lines = []
    for i, (name, (r, t)) in enumerate(sorted(cams.items()), start=1):
        t_local = t + r @ shift  # x_cam = R (x_local + shift) + t
        q = pycolmap.Rotation3d(r).quat  # xyzw
        lines.append(
            f"{i} {q[3]} {q[0]} {q[1]} {q[2]} {t_local[0]} {t_local[1]} {t_local[2]} 1 {name}\n\n"
        )
    (text / "images.txt").write_text("".join(lines))
    g = np.linspace(-0.9, 0.9, 40)
    xy = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    pts = np.c_[xy, np.zeros(len(xy))] - shift
    (text / "points3D.txt").write_text(
        "".join(f"{k + 1} {p[0]} {p[1]} {p[2]} 128 128 128 0\n" for k, p in enumerate(pts))
    )
    rec = pycolmap.Reconstruction(text)
    (stage / "model").mkdir()
    rec.write(stage / "model")
    origin = tuple(float(v) for v in origin_crs_m)
    geo = Georeference(georeferenced=True, epsg=EPSG, origin_crs_m=origin, method="gps")
    (stage / "georeference.json").write_text(json.dumps(geo.to_dict()))
    return stage
