"""A tiny ray-cast scene with known geometry: textured ground plane and a vertical wall.

Frame: local metres, x east, y north, z up. The ground is ``z = 0``; the wall is the
plane ``y = WALL_Y`` for ``z`` in ``[0, WALL_HEIGHT]``. Cameras look down from
``HEIGHT`` m, tilted towards the wall, one metre apart along x.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pyproj

from bridge_pipeline.reconstruction import Georeference

WIDTH, HEIGHT_PX, FOCAL = 400, 300, 340.0
HEIGHT = 6.0
WALL_Y = 3.0
WALL_HEIGHT = 2.5
TEXEL_M = 0.02
ORIGIN = (492000.0, 4490000.0, 1500.0)
EPSG = 32613


def _texture(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    tex = rng.random((1024, 1024)).astype(np.float32)
    tex = cv2.GaussianBlur(tex, (0, 0), 1.0)
    coarse = cv2.resize(rng.random((32, 32)).astype(np.float32), (1024, 1024))
    tex = 0.6 * (tex - tex.min()) / (tex.max() - tex.min()) + 0.4 * coarse
    return (40 + 200 * tex).astype(np.float32)


def look_at(centre: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cam_from_world`` (R, t) of a camera at ``centre`` looking at ``target``."""
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    return r, -r @ centre


def cameras(n: int = 5, spacing_m: float = 1.0) -> list[tuple[str, np.ndarray, np.ndarray]]:
    out = []
    for i in range(n):
        c = np.array([(i - (n - 1) / 2) * spacing_m, -1.0, HEIGHT])
        r, t = look_at(c, np.array([c[0], 1.5, 0.8]))
        out.append((f"IMG_{i:02d}.png", r, t))
    return out


def K() -> np.ndarray:
    return np.array([[FOCAL, 0, WIDTH / 2], [0, FOCAL, HEIGHT_PX / 2], [0, 0, 1.0]])


def raycast(r: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hit points (h, w, 3) and surface id (h, w): 0 ground, 1 wall, -1 none."""
    u, v = np.meshgrid(np.arange(WIDTH) + 0.5 - 0.5, np.arange(HEIGHT_PX) + 0.5 - 0.5)
    rays_cam = np.stack([(u - WIDTH / 2) / FOCAL, (v - HEIGHT_PX / 2) / FOCAL, np.ones_like(u)], -1)
    d = rays_cam @ r  # world directions
    c = -r.T @ t
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = -c[2] / d[..., 2]
        t_wall = (WALL_Y - c[1]) / d[..., 1]
    p_wall = c + t_wall[..., None] * d
    wall_ok = (t_wall > 0) & (p_wall[..., 2] >= 0) & (p_wall[..., 2] <= WALL_HEIGHT)
    ground_ok = (t_ground > 0) & ((c + t_ground[..., None] * d)[..., 1] <= WALL_Y)
    t_hit = np.where(wall_ok, t_wall, np.where(ground_ok, t_ground, np.inf))
    sid = np.where(wall_ok, 1, np.where(ground_ok, 0, -1))
    return c + np.where(np.isfinite(t_hit), t_hit, 0)[..., None] * d, sid


def render(r: np.ndarray, t: np.ndarray, textures: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    p, sid = raycast(r, t)
    img = np.full((HEIGHT_PX, WIDTH), 200.0, np.float32)
    for s, (a, b) in enumerate(((0, 1), (0, 2))):
        tu = (p[..., a] / TEXEL_M + 512).astype(np.float32)
        tv = (p[..., b] / TEXEL_M + 512).astype(np.float32)
        val = cv2.remap(textures[s], tu, tv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        img = np.where(sid == s, val, img)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_scene(
    root: Path,
    *,
    n_images: int = 5,
    spacing_m: float = 1.0,
    georeferenced: bool = True,
    n_points: int = 400,
    seed: int = 0,
) -> tuple[Path, Path]:
    """Write ``images/`` and a sparse stage folder ``sparse/``; return both paths."""
    rng = np.random.default_rng(seed)
    textures = (_texture(seed), _texture(seed + 1))
    images = root / "images"
    images.mkdir(parents=True, exist_ok=True)
    cams = cameras(n_images, spacing_m)
    for name, r, t in cams:
        gray = render(r, t, textures)
        cv2.imwrite(str(images / name), cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    # sparse points: random surface points seen (in front, inside) by at least 2 cameras
    ground = np.column_stack(
        [rng.uniform(-4, 4, n_points), rng.uniform(-1, WALL_Y, n_points), np.zeros(n_points)]
    )
    wall = np.column_stack(
        [
            rng.uniform(-4, 4, n_points // 2),
            np.full(n_points // 2, WALL_Y),
            rng.uniform(0, WALL_HEIGHT, n_points // 2),
        ]
    )
    xyz = np.vstack([ground, wall])
    obs: list[list[tuple[int, float, float]]] = [[] for _ in xyz]
    for ci, (_, r, t) in enumerate(cams):
        xc = xyz @ r.T + t
        uv = xc[:, :2] / xc[:, 2:3] * FOCAL + [WIDTH / 2, HEIGHT_PX / 2]
        inside = (xc[:, 2] > 0) & (uv[:, 0] > 2) & (uv[:, 0] < WIDTH - 2)
        inside &= (uv[:, 1] > 2) & (uv[:, 1] < HEIGHT_PX - 2)
        for i in np.flatnonzero(inside):
            obs[i].append((ci, float(uv[i, 0]), float(uv[i, 1])))
    text = root / "_text"
    text.mkdir(exist_ok=True)
    (text / "cameras.txt").write_text(
        f"1 PINHOLE {WIDTH} {HEIGHT_PX} {FOCAL} {FOCAL} {WIDTH / 2} {HEIGHT_PX / 2}\n"
    )
    points2d: list[list[str]] = [[] for _ in cams]
    pt_lines = []
    pid = 0
    for i, o in enumerate(obs):
        if len(o) < 2:
            continue
        pid += 1
        track = []
        for ci, u, v in o:
            track += [str(ci + 1), str(len(points2d[ci]))]
            points2d[ci].append(f"{u} {v} {pid}")
        x, y, z = xyz[i]
        pt_lines.append(f"{pid} {x} {y} {z} 128 128 128 0.5 " + " ".join(track))
    (text / "points3D.txt").write_text("\n".join(pt_lines) + "\n")
    img_lines = []
    for ci, (name, r, t) in enumerate(cams):
        q = pycolmap.Rotation3d(r).quat  # xyzw
        img_lines.append(f"{ci + 1} {q[3]} {q[0]} {q[1]} {q[2]} {t[0]} {t[1]} {t[2]} 1 {name}")
        img_lines.append(" ".join(points2d[ci]))
    (text / "images.txt").write_text("\n".join(img_lines) + "\n")
    rec = pycolmap.Reconstruction(text)
    sparse = root / "sparse"
    (sparse / "model").mkdir(parents=True, exist_ok=True)
    rec.write(sparse / "model")
    if georeferenced:
        crs = pyproj.CRS.from_epsg(EPSG)
        geo = Georeference(
            georeferenced=True,
            epsg=EPSG,
            crs_name=crs.name,
            crs_wkt=crs.to_wkt(),
            crs_source="test",
            origin_crs_m=ORIGIN,
            method="gps",
        )
    else:
        geo = Georeference(georeferenced=False, message="no GPS and no GCPs (test)")
    (sparse / "georeference.json").write_text(json.dumps(geo.to_dict()))
    return images, sparse


def distance_to_surface(xyz: np.ndarray) -> np.ndarray:
    """Distance (m) of points to the nearer of the ground and the wall."""
    d_ground = np.abs(xyz[:, 2])
    d_wall = np.abs(xyz[:, 1] - WALL_Y)
    return np.minimum(d_ground, d_wall)
