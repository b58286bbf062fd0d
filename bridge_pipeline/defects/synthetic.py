"""Synthetic concrete photos with labelled cracks, for the shipped model and for tests.

The shipped crack model must not be trained on third-party data whose licence forbids
it (CrackForest: non-commercial research only; UAV75: GPL-3.0, whose copyleft would
reach a model distributed inside this Apache-2.0 package). It is trained on these
generated photos instead, which this project owns.

Each photo is a concrete-like surface (uneven lighting, mottling, grain, pores and
aggregate spots; 40 % of them rough, with dense specks like exposed aggregate), with
the classic false alarms drawn in on purpose: smooth stains and long, dead-straight
formwork joints and planking edges (dark lines that are not cracks).
Cracks are tortuous random walks, 1-4 px wide and tapering, darker where wider, with
occasional branches. The label is the crack mask only.

:func:`flight_crops` cuts training crops out of a flight that
:mod:`bridge_pipeline.synthetic` rendered (also this project's own data): whole bridge
faces with the renderer's concrete, cracks thinner than a pixel shaded by the share of
each pixel they cover, stains and joints, with the truth masks as labels.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

__all__ = ["flight_crops", "synthetic_photo", "synthetic_training_set"]


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    n = rng.standard_normal(shape).astype(np.float32)
    n = cv2.GaussianBlur(n, (0, 0), sigma)
    return n / (n.std() + 1e-6)


def _draw_crack(
    rng: np.random.Generator, shape: tuple[int, int], depth: np.ndarray, label: np.ndarray
) -> None:
    h, w = shape
    x, y = rng.uniform(0, w), rng.uniform(0, h)
    theta = rng.uniform(0, 2 * math.pi)
    length = rng.uniform(0.3, 1.2) * max(h, w)
    width0 = rng.uniform(1.0, 4.0)
    dark0 = rng.uniform(25, 80)
    steps = int(length / 3)
    for i in range(steps):
        theta += rng.normal(0, 0.25)
        nx, ny = x + 3 * math.cos(theta), y + 3 * math.sin(theta)
        taper = 1.0 - 0.7 * (i / max(steps - 1, 1))
        width = max(1, round(width0 * taper * rng.uniform(0.8, 1.2)))
        p0, p1 = (round(x), round(y)), (round(nx), round(ny))
        cv2.line(depth, p0, p1, float(dark0 * (0.5 + 0.5 * taper)), width, cv2.LINE_AA)
        cv2.line(label, p0, p1, 1, width)
        if rng.random() < 0.004:  # a branch
            _branch(rng, (nx, ny), theta, width0 * taper, dark0 * taper, depth, label)
        x, y = nx, ny
        if not (-20 < x < w + 20 and -20 < y < h + 20):
            break


def _branch(rng, start, theta, width0, dark0, depth, label) -> None:
    x, y = start
    theta += rng.choice([-1, 1]) * rng.uniform(0.5, 1.2)
    for _ in range(int(rng.uniform(15, 60))):
        theta += rng.normal(0, 0.3)
        nx, ny = x + 3 * math.cos(theta), y + 3 * math.sin(theta)
        width = max(1, round(width0 * 0.6))
        p0, p1 = (round(x), round(y)), (round(nx), round(ny))
        cv2.line(depth, p0, p1, float(dark0 * 0.7), width, cv2.LINE_AA)
        cv2.line(label, p0, p1, 1, width)
        x, y = nx, ny


def synthetic_photo(
    rng: np.random.Generator, shape: tuple[int, int] = (512, 512), *, n_cracks: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One synthetic concrete photo and its crack mask.

    Parameters
    ----------
    rng : numpy.random.Generator
    shape : (H, W)
        Photo size (px).
    n_cracks : int, optional
        Number of cracks (default: 0-3 at random).

    Returns
    -------
    image : ndarray, shape (H, W, 3), uint8 (BGR)
    crack : ndarray, shape (H, W), bool
    """
    h, w = shape
    base = rng.uniform(110, 200)
    img = np.full(shape, base, np.float32)
    img += rng.uniform(5, 25) * _smooth_noise(rng, shape, max(h, w) / 6)  # lighting
    img += rng.uniform(3, 10) * _smooth_noise(rng, shape, rng.uniform(3, 8))  # mottling
    img += rng.uniform(2, 6) * _smooth_noise(rng, shape, 0.8)  # grain
    dark = np.zeros(shape, np.float32)
    # pores and aggregate
    for _ in range(int(rng.uniform(20, 200))):
        c = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
        axes = (int(rng.uniform(1, 5)), int(rng.uniform(1, 4)))
        cv2.ellipse(dark, c, axes, rng.uniform(0, 180), 0, 360, float(rng.uniform(15, 80)), -1)
    for _ in range(int(rng.uniform(0, 60))):
        c = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
        cv2.circle(dark, c, int(rng.uniform(1, 4)), float(-rng.uniform(10, 40)), -1)
    if rng.random() < 0.4:
        # rough, exposed-aggregate or asphalt-like surface: dense dark and bright specks
        # and short dark gaps between stones, the texture that fools local detectors
        density = rng.uniform(0.004, 0.02) * h * w
        for _ in range(int(density)):
            c = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
            axes = (int(rng.integers(1, 4)), int(rng.integers(1, 3)))
            v = float(rng.uniform(20, 70) * (1 if rng.random() < 0.6 else -0.6))
            cv2.ellipse(dark, c, axes, rng.uniform(0, 180), 0, 360, v, -1)
        img += rng.uniform(4, 12) * _smooth_noise(rng, shape, 1.2)
    # stains: smooth dark blobs
    for _ in range(int(rng.integers(0, 4))):
        blob = np.zeros(shape, np.float32)
        c = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
        cv2.circle(blob, c, int(rng.uniform(10, 60)), 1.0, -1)
        dark += rng.uniform(10, 40) * cv2.GaussianBlur(blob, (0, 0), rng.uniform(5, 20))
    # formwork joints and planking edges: long straight dark lines, often with a lit edge
    for _ in range(int(rng.integers(0, 4))):
        vertical = rng.random() < 0.5
        angle = rng.normal(0, 0.02) + (math.pi / 2 if vertical else 0.0)
        if rng.random() < 0.25:
            angle = rng.uniform(0, math.pi)
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        d = 2 * max(h, w)
        p0 = (round(cx - d * math.cos(angle)), round(cy - d * math.sin(angle)))
        p1 = (round(cx + d * math.cos(angle)), round(cy + d * math.sin(angle)))
        cv2.line(dark, p0, p1, float(rng.uniform(15, 50)), int(rng.integers(1, 4)), cv2.LINE_AA)
        if rng.random() < 0.5:
            off = (round(2 * math.sin(angle)), round(-2 * math.cos(angle)))
            q0, q1 = (p0[0] + off[0], p0[1] + off[1]), (p1[0] + off[0], p1[1] + off[1])
            cv2.line(dark, q0, q1, float(-rng.uniform(5, 20)), 1, cv2.LINE_AA)
        if rng.random() < 0.5:  # a planking band: a step in brightness along the joint
            band = np.zeros(shape, np.uint8)
            poly = np.array([p0, p1, (p1[0] + 4000, p1[1]), (p0[0] + 4000, p0[1])], np.int32)
            cv2.fillPoly(band, [poly], 1)
            img += rng.uniform(-8, 8) * band
    crack_depth = np.zeros(shape, np.float32)
    label = np.zeros(shape, np.uint8)
    n = int(rng.choice([0, 1, 1, 2, 2, 3])) if n_cracks is None else n_cracks
    for _ in range(n):
        _draw_crack(rng, shape, crack_depth, label)
    img -= cv2.GaussianBlur(dark, (0, 0), rng.uniform(0.5, 1.2))
    img -= cv2.GaussianBlur(crack_depth, (0, 0), rng.uniform(0.5, 1.0))
    img *= rng.uniform(0.6, 1.3)
    img += rng.normal(0, rng.uniform(1, 4), shape).astype(np.float32)
    gray = np.clip(img, 0, 255).astype(np.uint8)
    tint = np.array([rng.uniform(0.95, 1.05) for _ in range(3)], np.float32)
    bgr = np.clip(gray[:, :, None].astype(np.float32) * tint, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(60, 96))])
    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else bgr
    return bgr, label > 0


def synthetic_training_set(
    n: int, *, seed: int = 0, shape: tuple[int, int] = (512, 512)
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` synthetic (photo, crack mask) pairs, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    return [synthetic_photo(rng, shape) for _ in range(n)]


def flight_crops(
    upload_dir: str | Path,
    *,
    per_photo: int = 4,
    size: int = 512,
    seed: int = 0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(crop, crack mask) pairs cut from a synthetic flight's photos, for training.

    Parameters
    ----------
    upload_dir : path
        One inspection date of a flight written by :func:`bridge_pipeline.synthetic.generate`
        (or ``bridge-pipeline synth``): the photos and ``_truth/`` (``defects.json``,
        ``masks/``).
    per_photo : int
        Crops per photo: half centred on a random crack pixel (when the photo shows one),
        the rest anywhere. Crops that are mostly black (more than 30 % of pixels below 5
        in every channel) are skipped.
    size : int
        Side of a crop (px).
    seed : int
        Where the crops fall.

    Returns
    -------
    list of (image (size, size, 3) uint8 BGR, crack (size, size) bool)
        Crack = truth mask pixels of cracks and pattern cracking; spalls and everything
        else are background.
    """
    up = Path(upload_dir)
    truth = up / "_truth"
    if not (truth / "defects.json").is_file() or not (truth / "masks").is_dir():
        raise ValueError(
            f"{up} has no _truth/defects.json and _truth/masks/: pass one date folder of a "
            "flight made by bridge-pipeline synth"
        )
    if per_photo < 1 or size < 32:
        raise ValueError(f"per_photo must be >= 1 and size >= 32, got {per_photo}, {size}")
    defects = json.loads((truth / "defects.json").read_text(encoding="utf-8"))
    values = [d["mask_value"] for d in defects if d["kind"] in ("crack", "pattern_cracking")]
    photos = sorted(p for p in up.iterdir() if p.suffix.lower() in (".jpg", ".jpeg"))
    if not photos:
        raise ValueError(f"{up} holds no JPEG photos")
    rng = np.random.default_rng(seed)
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for photo in photos:
        img = cv2.imread(str(photo), cv2.IMREAD_COLOR)
        truth_mask = cv2.imread(str(truth / "masks" / f"{photo.stem}.png"), cv2.IMREAD_UNCHANGED)
        if img is None or truth_mask is None:
            raise ValueError(f"cannot read {photo.name} or its truth mask in {truth / 'masks'}")
        h, w = truth_mask.shape[:2]
        if h < size or w < size:
            raise ValueError(f"{photo.name} is {w}x{h} px, smaller than a {size} px crop")
        crack = np.isin(truth_mask, values)
        ys, xs = np.nonzero(crack)
        centres = []
        for k in range(per_photo):
            if k < per_photo // 2 and len(ys):
                i = int(rng.integers(len(ys)))
                centres.append((int(ys[i]), int(xs[i])))
            else:
                centres.append(
                    (int(rng.integers(size // 2, h - size // 2 + 1)),
                     int(rng.integers(size // 2, w - size // 2 + 1)))
                )  # fmt: skip
        for cy, cx in centres:
            y0 = int(np.clip(cy - size // 2, 0, h - size))
            x0 = int(np.clip(cx - size // 2, 0, w - size))
            c = img[y0 : y0 + size, x0 : x0 + size]
            if (c.max(axis=2) < 5).mean() > 0.3:
                continue
            out.append((c.copy(), crack[y0 : y0 + size, x0 : x0 + size].copy()))
    return out
