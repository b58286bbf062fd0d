"""Per-pixel features of the pixel-classifier crack detector, on candidate pixels only.

A crack is a thin dark ridge that keeps going; texture pits are dark but short, stains are
dark but wide and smooth, formwork joints are dark, long and dead straight. The features
describe each of these at three image scales (full, 1/2 and 1/4 resolution, so widths of
about 1-16 px are seen by the same 3x3 operators):

- Hessian eigenvalues of the Gaussian-smoothed image (largest: dark-ridge strength,
  smallest: whether it is a line or a blob), as in Frangi-style vesselness filters;
- black-hat transforms (closing minus image) with 5 and 9 px discs: how much darker a
  pixel is than its surroundings at that width;
- oriented line integrals of the ridge strength (8 directions, 7-31 px long at 1/4
  resolution, so 28-124 px in the photo): the maximum over directions says how far the
  ridge continues straight, the minimum how isotropic the response is (texture);
- local intensity relative to the neighbourhood mean, and the neighbourhood contrast.

Every response is divided by the local standard deviation of the image (a 60-px window at
full resolution), so the features do not depend on exposure or contrast.

A second, "auto-context" set describes the first-stage crack probability around each pixel
(pooled, dilated and blurred at 1/2 and 1/4 resolution, line-integrated at 1/8): pixels in a
continuous chain of confident neighbours are cracks, isolated ones are texture.

Maps are computed with OpenCV; features are gathered only at candidate pixels (dark-ridge
response above a low threshold at any scale, a few per cent of the image), which keeps a
12 MP photo within the time budget. Detection (:func:`candidate_features`) computes the
full-resolution maps in bands of rows and keeps only their values at the candidates;
training (:func:`compute_maps`) keeps the whole maps; both give the same features.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

__all__ = [
    "FEATURE_SET",
    "CandidatePixels",
    "FeatureMaps",
    "FeatureParams",
    "candidate_features",
    "candidate_pixels",
    "compute_maps",
    "context_feature_names",
    "context_features",
    "pixel_feature_names",
    "pixel_features",
]

# Bumped whenever a feature's definition changes: a model trained on another feature set
# is refused at load time instead of silently giving garbage.
FEATURE_SET = "ridge-blackhat-line-ctx/4"

_N_LEVELS = 3
_N_DIRECTIONS = 8


@dataclasses.dataclass(frozen=True)
class FeatureParams:
    """Parameters of the feature maps (stored in the model file with the weights).

    Attributes
    ----------
    hessian_aperture_px : int
        Sobel aperture of the second derivatives at each pyramid level (3, 5 or 7 px).
    blackhat_disc_px : tuple of int
        Disc diameters of the black-hat transforms at 1/2 and 1/4 resolution (px of that
        level); full resolution uses the first only (the larger disc there costs a tenth
        of the time budget and is nearly what the first disc sees at 1/2 resolution).
    line_lengths_px : tuple of int
        Lengths of the oriented line integrals at 1/4 resolution (px of that level).
    context_line_lengths_px : tuple of int
        Lengths of the line integrals of the stage-1 probability at 1/8 resolution (px of
        that level, so 56 and 120 px in the photo by default).
    stats_window_px : int
        Side of the local mean/std window at 1/4 resolution (px of that level).
    sd_floor : float
        Added to the local standard deviation (grey levels) so flat areas do not blow up.
    candidate_ridge : float
        A pixel is a candidate when its normalised ridge strength exceeds this at full or
        1/2 resolution (units: Sobel-5 second derivative per grey level of local
        standard deviation). 36 keeps about 10 % of the pixels of the UAV75 concrete
        photos; 48 (5 %) is about 30 % faster but cost 0.02 F1 there.
    context_min_p1 : float
        Stage 2 re-scores only candidates whose stage-1 probability reaches this; the
        rest keep their stage-1 score (they are clear negatives; stage 2 and its
        context features then run on a fraction of the candidates).
    """

    hessian_aperture_px: int = 5
    blackhat_disc_px: tuple[int, ...] = (5, 9)
    line_lengths_px: tuple[int, ...] = (7, 15, 31)
    context_line_lengths_px: tuple[int, ...] = (7, 15)
    stats_window_px: int = 15
    sd_floor: float = 2.0
    candidate_ridge: float = 36.0
    context_min_p1: float = 0.1

    def __post_init__(self) -> None:
        if self.hessian_aperture_px not in (3, 5, 7):
            raise ValueError(
                f"hessian_aperture_px must be 3, 5 or 7, got {self.hessian_aperture_px}"
            )
        if not 0.0 <= self.context_min_p1 < 1.0:
            raise ValueError(f"context_min_p1 must be in [0, 1), got {self.context_min_p1}")
        for name in ("line_lengths_px", "context_line_lengths_px"):
            v = getattr(self, name)
            if not v or any(n < 3 for n in v):
                raise ValueError(f"{name} must be lengths >= 3, got {v}")
        if any(n < 3 for n in self.blackhat_disc_px) or not self.blackhat_disc_px:
            raise ValueError(f"blackhat_disc_px must be >= 3, got {self.blackhat_disc_px}")
        if self.stats_window_px < 3:
            raise ValueError(f"stats_window_px must be >= 3, got {self.stats_window_px}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> FeatureParams:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - fields
        if unknown:
            raise ValueError(f"unknown feature parameters {sorted(unknown)}")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**kw)

    def level_discs(self, level: int) -> tuple[int, ...]:
        return self.blackhat_disc_px[:1] if level == 0 else self.blackhat_disc_px

    def level_line_lengths(self, level: int) -> tuple[int, ...]:
        # Line integrals only at 1/4 resolution: they are the costliest maps.
        return self.line_lengths_px if level == _N_LEVELS - 1 else ()


# Directions of the line integrals as integer lattice steps (dx, dy), about 22.5 deg apart:
# sampling only lattice points exactly on each line makes every sum a handful of shifted
# array additions (binary doubling), much faster than 2-D convolution with line kernels.
_DIRECTIONS = ((1, 0), (2, 1), (1, 1), (1, 2), (0, 1), (-1, 2), (-1, 1), (-2, 1))


def _shift_slices(h: int, w: int, dy: int, dx: int) -> tuple[tuple[slice, slice], ...]:
    """(destination, source) slices so that ``dst[y, x] <- src[y + dy, x + dx]``."""
    dst = (slice(max(-dy, 0), h - max(dy, 0)), slice(max(-dx, 0), w - max(dx, 0)))
    src = (slice(max(dy, 0), h + min(dy, 0)), slice(max(dx, 0), w + min(dx, 0)))
    return dst, src


def _line_max_min(
    r: np.ndarray, lengths_px: tuple[int, ...]
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Max and min over 8 directions of the mean of ``r`` along centred straight lines.

    Parameters
    ----------
    r : ndarray, shape (H, W), float32
    lengths_px : tuple of int
        Approximate line lengths (px); each direction uses the odd number of lattice
        steps closest to the length.

    Returns
    -------
    dict
        ``{length: (max, min)}``, arrays of shape (H, W), float32.
    """
    h, w = r.shape
    plan = {
        v: [max(1, round(n / float(np.hypot(*v)))) | 1 for n in lengths_px] for v in _DIRECTIONS
    }
    margin = max(max(ns) * max(abs(v[0]), abs(v[1])) for v, ns in plan.items()) // 2 + 1
    padded = cv2.copyMakeBorder(r, margin, margin, margin, margin, cv2.BORDER_REFLECT)
    out = {n: (np.empty((h, w), np.float32), np.empty((h, w), np.float32)) for n in lengths_px}
    # In bands of rows, so that the blocks stay in cache. Every direction steps down
    # (dy >= 0) and each sample of a band's pixels lies within ``margin`` rows of it,
    # so a band of padded rows [y, y + band + 2 margin) gives its pixels exactly the
    # sums of the whole padded image.
    band = max(_LINE_BAND_ROWS, 2 * margin)
    for y in range(0, h, band):
        hb = min(band, h - y)
        _line_band(
            padded[y : y + hb + 2 * margin],
            hb,
            w,
            margin,
            plan,
            lengths_px,
            {n: (mx[y : y + hb], mn[y : y + hb]) for n, (mx, mn) in out.items()},
        )
    return out


_LINE_BAND_ROWS = 64


def _line_band(padded, h, w, margin, plan, lengths_px, out) -> None:
    """:func:`_line_max_min` of the ``h`` rows centred in ``padded`` into ``out``.

    (OpenCV's add / max / min on float32 are IEEE operations like NumPy's, and faster
    on these strided views.)
    """
    hp, wp = padded.shape
    first = True
    for (vx, vy), steps in plan.items():
        # blocks[b][y, x] = sum of b samples starting at (y, x) along the direction
        # (where the b samples leave the padded rows, the shorter sum: never read)
        blocks = {1: padded}
        b = 1
        while 2 * b <= max(steps):
            prev = blocks[b]
            dst, src = _shift_slices(hp, wp, b * vy, b * vx)
            nxt = np.empty_like(prev)
            cv2.add(prev[dst], prev[src], nxt[dst])
            _copy_outside(nxt, prev, dst)
            blocks[2 * b] = nxt
            b *= 2
        for length, n in zip(lengths_px, steps, strict=True):
            # The mean over the n samples centred on each pixel: a sum of blocks,
            # largest first (the same additions, in the same order, as adding them one
            # by one to zeros), times 1 / n.
            off = -((n - 1) // 2)
            terms = []
            for size in sorted(blocks, reverse=True):
                if n & size:
                    y0, x0 = margin + off * vy, margin + off * vx
                    terms.append(blocks[size][y0 : y0 + h, x0 : x0 + w])
                    off += size
            mx, mn = out[length]
            mean = mx if first else np.empty((h, w), np.float32)
            if len(terms) == 1:
                mean[...] = terms[0]
            else:
                cv2.add(terms[0], terms[1], mean)
                for t in terms[2:]:
                    cv2.add(mean, t, mean)
            mean *= np.float32(1.0 / n)
            if first:
                mn[...] = mx
            else:
                cv2.max(mx, mean, mx)
                cv2.min(mn, mean, mn)
        first = False


def _copy_outside(dst_arr: np.ndarray, src_arr: np.ndarray, region) -> None:
    """Copy ``src_arr`` into ``dst_arr`` outside the rectangle ``region`` (two slices)."""
    rows, cols = region
    r0, r1 = rows.start, rows.stop
    c0, c1 = cols.start, cols.stop
    dst_arr[:r0] = src_arr[:r0]
    dst_arr[r1:] = src_arr[r1:]
    dst_arr[r0:r1, :c0] = src_arr[r0:r1, :c0]
    dst_arr[r0:r1, c1:] = src_arr[r0:r1, c1:]


def _downsample(a: np.ndarray) -> np.ndarray:
    h, w = a.shape
    return cv2.resize(a, ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA)


@dataclasses.dataclass
class FeatureMaps:
    """Whole-image maps at each pyramid level, from which features are gathered.

    Attributes
    ----------
    shape : (H, W)
        Full-resolution image shape.
    gray : ndarray, shape (H, W), uint8
    mean, sd : ndarray, shape (H2, W2), float32
        Local mean and standard deviation (+ floor) at 1/4 resolution (grey levels).
    levels : list of dict
        Per level: ``lam`` (largest Hessian eigenvalue) and ``trace`` (Hessian trace),
        float32; ``bh<d>`` (black-hat, uint8); at 1/4 resolution ``line<L>_max/min``
        (line integrals of ``lam / sd``). Division by ``sd`` happens when gathering.
    """

    shape: tuple[int, int]
    gray: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    levels: list[dict[str, np.ndarray]]


def _aligned_empty(shape: tuple[int, int], first: int = 0) -> np.ndarray:
    """An empty float32 array placed so that element ``i`` lies at 16 + 4 (first + i)
    mod 32 bytes.

    OpenCV's ``magnitude`` (Intel IPP inside) rounds the last bit of some results
    differently depending on where its output lies relative to 32-byte boundaries. A
    photo-sized array from ``malloc`` always starts at 16 mod 32 (a fresh memory mapping
    plus the allocator's 16-byte header), smaller ones wherever the heap puts them, so
    the Hessian of small images (and of the coarser levels) varied in the last bit from
    run to run. With this placement every Hessian is computed as for a photo-sized
    array, every time; ``first`` places a band of rows that starts at element ``first``
    of the whole map.
    """
    n = shape[0] * shape[1]
    buf = np.empty(n + 8, np.float32)
    skip = ((16 + 4 * first - buf.ctypes.data) % 32) // 4
    return buf[skip : skip + n].reshape(shape)


def _hessian(g8: np.ndarray, k: int, first: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Largest Hessian eigenvalue and trace of an 8-bit image (Sobel aperture ``k``).

    ``first``: index, in the whole image, of the first element of ``g8`` (see
    :func:`_aligned_empty`).
    """
    # Second derivatives straight from the 8-bit image: a 5x5 Sobel includes its own
    # smoothing, which saves a float conversion and a blur of the full photo. The values
    # are integers: up to 5 x 5, they and their sums and differences fit in 16 bits
    # (|xx - yy| <= 2 * 32 * 255), which is twice as fast to filter as float32 and gives
    # the same float32 values once converted.
    depth = cv2.CV_16S if k <= 5 else cv2.CV_32F
    xx = cv2.Sobel(g8, depth, 2, 0, ksize=k)
    yy = cv2.Sobel(g8, depth, 0, 2, ksize=k)
    xy2 = cv2.Sobel(g8, depth, 1, 1, ksize=k, scale=2.0)
    trace = cv2.add(xx, yy, dtype=cv2.CV_32F)
    diff = cv2.subtract(xx, yy, dtype=cv2.CV_32F)
    if xy2.dtype != np.float32:
        xy2 = xy2.astype(np.float32)
    # largest Hessian eigenvalue: (trace + sqrt((xx - yy)^2 + 4 xy^2)) / 2
    mag = cv2.magnitude(diff, xy2, _aligned_empty(diff.shape, first))
    lam = cv2.addWeighted(trace, 0.5, mag, 0.5, 0.0, diff)
    return lam, trace


def _blackhat(g8: np.ndarray, d: int) -> np.ndarray:
    se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))
    return cv2.morphologyEx(g8, cv2.MORPH_BLACKHAT, se)


def _pyramid_and_stats(
    gray: np.ndarray, params: FeatureParams
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"expected a 2-D uint8 image, got {gray.dtype} {gray.shape}")
    pyr8 = [gray]
    for _ in range(_N_LEVELS - 1):
        pyr8.append(_downsample(pyr8[-1]))
    q = pyr8[-1].astype(np.float32)
    win = (params.stats_window_px, params.stats_window_px)
    mean = cv2.blur(q, win, borderType=cv2.BORDER_REFLECT)
    var = cv2.blur(q * q, win, borderType=cv2.BORDER_REFLECT) - mean * mean
    sd = np.sqrt(np.maximum(var, 0.0)) + np.float32(params.sd_floor)
    return pyr8, mean, sd


def _level_maps(
    g8: np.ndarray, lvl: int, params: FeatureParams, sd: np.ndarray
) -> dict[str, np.ndarray]:
    lam, trace = _hessian(g8, params.hessian_aperture_px)
    maps = {"lam": lam, "trace": trace}
    for d in params.level_discs(lvl):
        maps[f"bh{d}"] = _blackhat(g8, d)
    lengths = params.level_line_lengths(lvl)
    if lengths:
        ridge = np.maximum(lam / sd, 0.0)
        for length, (mx, mn) in _line_max_min(ridge, lengths).items():
            maps[f"line{length}_max"], maps[f"line{length}_min"] = mx, mn
    return maps


def compute_maps(gray: np.ndarray, params: FeatureParams) -> FeatureMaps:
    """Compute the whole-image feature maps of one grayscale image.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    params : FeatureParams

    Returns
    -------
    FeatureMaps
    """
    pyr8, mean, sd = _pyramid_and_stats(gray, params)
    levels = [_level_maps(g8, lvl, params, sd) for lvl, g8 in enumerate(pyr8)]
    return FeatureMaps(gray.shape, gray, mean, sd, levels)


@dataclasses.dataclass(frozen=True)
class CandidatePixels:
    """Flat indices of candidate pixels at each pyramid level.

    Attributes
    ----------
    rows, cols : ndarray, shape (N,), int64
        Full-resolution pixel coordinates.
    flat : list of ndarray, shape (N,)
        Index of each candidate's pixel in the raveled map of each level.
    """

    rows: np.ndarray
    cols: np.ndarray
    flat: list[np.ndarray]

    def __len__(self) -> int:
        return int(self.rows.size)

    def subset(self, keep: np.ndarray) -> CandidatePixels:
        return CandidatePixels(self.rows[keep], self.cols[keep], [f[keep] for f in self.flat])


def candidate_pixels(maps: FeatureMaps, params: FeatureParams) -> CandidatePixels:
    """Pixels whose normalised dark-ridge strength exceeds the threshold at level 0 or 1.

    Parameters
    ----------
    maps : FeatureMaps
    params : FeatureParams

    Returns
    -------
    CandidatePixels
    """
    h, w = maps.shape
    thr = maps.sd * np.float32(params.candidate_ridge)
    cand = maps.levels[0]["lam"] > cv2.resize(thr, (w, h), interpolation=cv2.INTER_NEAREST)
    lam1 = maps.levels[1]["lam"]
    thr1 = cv2.resize(thr, (lam1.shape[1], lam1.shape[0]), interpolation=cv2.INTER_NEAREST)
    coarse = (lam1 > thr1).view(np.uint8)
    cand |= cv2.resize(coarse, (w, h), interpolation=cv2.INTER_NEAREST).view(bool)
    flat0 = np.flatnonzero(cand)
    rows, cols = np.divmod(flat0, w)
    flat = [flat0]
    for lvl in range(1, _N_LEVELS):
        hl, wl = maps.levels[lvl]["lam"].shape
        flat.append(np.minimum(rows >> lvl, hl - 1) * wl + np.minimum(cols >> lvl, wl - 1))
    return CandidatePixels(rows, cols, flat)


def pixel_feature_names(params: FeatureParams) -> list[str]:
    names = ["intensity", "contrast"]
    for lvl in range(_N_LEVELS):
        names += [f"ridge_L{lvl}", f"eigmin_L{lvl}"]
        names += [f"bh{d}_L{lvl}" for d in params.level_discs(lvl)]
        for length in params.level_line_lengths(lvl):
            names += [f"line{length}_max_L{lvl}", f"line{length}_min_L{lvl}"]
    return names


def pixel_features(maps: FeatureMaps, cand: CandidatePixels, params: FeatureParams) -> np.ndarray:
    """First-stage features at the candidate pixels.

    Returns
    -------
    ndarray, shape (len(pixel_feature_names(params)), N), float32
        Feature-major (one row per feature): gathering and the MLP are faster this way.
    """
    level0 = {k: v.ravel()[cand.flat[0]] for k, v in maps.levels[0].items()}
    return _pixel_features(maps, cand, params, level0)


def _pixel_features(
    maps: FeatureMaps, cand: CandidatePixels, params: FeatureParams, level0: dict[str, np.ndarray]
) -> np.ndarray:
    """:func:`pixel_features`, with the full-resolution values already gathered
    (``level0``: the level-0 maps at the candidates; ``maps.levels[0]`` is not used)."""
    # (written in place into the output rows: the same operations on the same values
    # as forming each expression and copying it in)
    top = _N_LEVELS - 1
    out = np.empty((len(pixel_feature_names(params)), len(cand)), np.float32)
    inv_sd = 1.0 / _take(maps.sd, cand.flat[top])
    np.subtract(_take(maps.gray, cand.flat[0]), _take(maps.mean, cand.flat[top]), out=out[0])
    out[0] *= inv_sd
    np.divide(1.0, inv_sd, out=out[1])
    j = 2
    for lvl in range(_N_LEVELS):
        if lvl == 0:
            m = level0
            lam = m["lam"]
            out[j + 1] = m["trace"]
        else:
            m, idx = maps.levels[lvl], cand.flat[lvl]
            lam = _take(m["lam"], idx)
            _take(m["trace"], idx, out[j + 1])
        np.multiply(lam, inv_sd, out=out[j])
        out[j + 1] -= lam
        out[j + 1] *= inv_sd
        j += 2
        for d in params.level_discs(lvl):
            bh = m[f"bh{d}"] if lvl == 0 else _take(m[f"bh{d}"], idx)
            np.multiply(bh, inv_sd, out=out[j])
            j += 1
        for length in params.level_line_lengths(lvl):
            for i, kind in enumerate(("max", "min")):
                name = f"line{length}_{kind}"
                if lvl == 0:
                    out[j + i] = m[name]
                else:
                    _take(m[name], idx, out[j + i])
            j += 2
    return out


def _take(a: np.ndarray, idx: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``a.ravel()[idx]`` (indices known to be valid; ``mode="clip"`` is the fast path
    of ``np.take`` that does not buffer ``out``)."""
    return np.take(a.reshape(-1), idx, out=out, mode="clip")


# Rows of full-resolution maps computed at a time by :func:`candidate_features`.
_BAND_ROWS = 64


def _nearest_index(n_src: int, n_dst: int) -> np.ndarray:
    """Source index of each destination index of ``cv2.resize(..., INTER_NEAREST)``."""
    idx = np.arange(n_src, dtype=np.float32).reshape(1, n_src)
    out = cv2.resize(idx, (n_dst, 1), interpolation=cv2.INTER_NEAREST)
    return out.reshape(n_dst).astype(np.intp)


def candidate_features(
    gray: np.ndarray, params: FeatureParams
) -> tuple[CandidatePixels, np.ndarray]:
    """Candidate pixels and their first-stage features, without full-resolution maps.

    Gives exactly ``cand = candidate_pixels(maps, params)`` and
    ``pixel_features(maps, cand, params)`` of ``maps = compute_maps(gray, params)``, but
    computes the full-resolution maps in bands of rows, finds the band's candidates and
    gathers their values at once, while the band is in cache: the photo-sized float maps
    (most of the time of :func:`compute_maps`) are never stored.

    Returns
    -------
    cand : CandidatePixels
    features : ndarray, shape (len(pixel_feature_names(params)), N), float32
    """
    pyr8, mean, sd = _pyramid_and_stats(gray, params)
    h, w = gray.shape
    levels = [{}] + [_level_maps(g8, lvl, params, sd) for lvl, g8 in enumerate(pyr8) if lvl]
    maps = FeatureMaps((h, w), gray, mean, sd, levels)
    thr = sd * np.float32(params.candidate_ridge)
    lam1 = levels[1]["lam"]
    thr1 = cv2.resize(thr, (lam1.shape[1], lam1.shape[0]), interpolation=cv2.INTER_NEAREST)
    coarse = (lam1 > thr1).view(np.uint8)
    # cv2.resize(thr / coarse, (w, h), INTER_NEAREST), one band of rows at a time
    # (the columns by resizing to full width only: the same column map)
    thr_rows = _nearest_index(thr.shape[0], h)
    thr_x = cv2.resize(thr, (w, thr.shape[0]), interpolation=cv2.INTER_NEAREST)
    coarse_rows = _nearest_index(coarse.shape[0], h)
    coarse_x = cv2.resize(coarse, (w, coarse.shape[0]), interpolation=cv2.INTER_NEAREST)
    coarse_x = coarse_x.view(bool)
    k = params.hessian_aperture_px
    discs = params.level_discs(0)
    # Rows beyond the band that its values depend on: the Sobel aperture's radius, and
    # the closing (dilation then erosion) of the black-hat transform: twice the disc's.
    context = max([k // 2] + [2 * (d // 2) for d in discs])
    # Index of each candidate's pixel at the coarser levels, as candidate_pixels computes
    # it; its clipping changes nothing when a level has a pixel for the last row / column
    # of the photo, as repeated halving ensures, and is then skipped.
    coarser = []
    for lvl in range(1, _N_LEVELS):
        hl, wl = levels[lvl]["lam"].shape
        coarser.append((lvl, hl, wl, (h - 1) >> lvl > hl - 1, (w - 1) >> lvl > wl - 1))
    names = ["lam", "trace"] + [f"bh{d}" for d in discs]
    parts: dict[str, list[np.ndarray]] = {n: [] for n in ["rows", "cols", *names]}
    flat_parts: list[list[np.ndarray]] = [[] for _ in range(_N_LEVELS)]
    thr_band = np.empty((_BAND_ROWS, w), np.float32)
    c_band = np.empty((_BAND_ROWS, w), bool)
    for r0 in range(0, h, _BAND_ROWS):
        r1 = min(r0 + _BAND_ROWS, h)
        a, b = max(r0 - context, 0), min(r1 + context, h)
        g = gray[a:b]
        lam, trace = _hessian(g, k, first=a * w)
        band = {"lam": lam[r0 - a : r1 - a], "trace": trace[r0 - a : r1 - a]}
        for d in discs:
            band[f"bh{d}"] = _blackhat(g, d)[r0 - a : r1 - a]
        n = r1 - r0
        np.take(thr_x, thr_rows[r0:r1], axis=0, out=thr_band[:n], mode="clip")
        np.take(coarse_x, coarse_rows[r0:r1], axis=0, out=c_band[:n], mode="clip")
        c = c_band[:n]
        c |= band["lam"] > thr_band[:n]
        idx = np.flatnonzero(c)
        for name, v in band.items():
            parts[name].append(_take(v, idx))
        rr = idx // w
        cc = idx - rr * w
        rr += r0
        parts["rows"].append(rr)
        parts["cols"].append(cc)
        flat_parts[0].append(idx + r0 * w)
        for lvl, hl, wl, clip_r, clip_c in coarser:
            rl, cl = rr >> lvl, cc >> lvl
            if clip_r:
                rl = np.minimum(rl, hl - 1)
            if clip_c:
                cl = np.minimum(cl, wl - 1)
            rl *= wl
            rl += cl
            flat_parts[lvl].append(rl)
    rows = np.concatenate(parts.pop("rows"))
    cols = np.concatenate(parts.pop("cols"))
    flat = [np.concatenate(f) for f in flat_parts]
    level0 = {name: np.concatenate(v) for name, v in parts.items()}
    cand = CandidatePixels(rows, cols, flat)
    return cand, _pixel_features(maps, cand, params, level0)


def context_feature_names(params: FeatureParams) -> list[str]:
    names = ["p", "p_mean_L1", "p_blur_L1", "p_mean_L2", "p_dilate_L2", "p_blur_L2"]
    for length in params.context_line_lengths_px:
        names += [f"p_line{length}_max_L3", f"p_line{length}_min_L3"]
    return names


def context_features(
    prob: np.ndarray,
    cand: CandidatePixels,
    params: FeatureParams,
    shape: tuple[int, int],
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """Second-stage (auto-context) features from first-stage probabilities.

    Parameters
    ----------
    prob : ndarray, shape (N,), float32
        First-stage crack probability of each candidate pixel.
    cand : CandidatePixels
    params : FeatureParams
    shape : (H, W)
        Full-resolution image shape.
    rows : ndarray of int, optional
        Only these candidates (indices into ``cand``) get features; default all.

    Returns
    -------
    ndarray, shape (len(context_feature_names(params)), len(rows)), float32
    """
    h, w = shape
    full = np.zeros((h, w), np.float32)
    full.reshape(-1)[cand.flat[0]] = prob
    n = len(cand) if rows is None else len(rows)
    out = np.empty((len(context_feature_names(params)), n), np.float32)
    return _context_features(full, prob, cand, params, rows, out)


def _context_features(
    full: np.ndarray,
    prob: np.ndarray,
    cand: CandidatePixels,
    params: FeatureParams,
    rows: np.ndarray | None,
    out: np.ndarray,
) -> np.ndarray:
    """:func:`context_features` into ``out``, from ``full``: the first-stage
    probabilities scattered into a zero image of the photo's shape."""
    sel = cand if rows is None else cand.subset(rows)
    out[0] = prob if rows is None else _take(prob, rows)
    l1 = _downsample(full)
    _take(l1, sel.flat[1], out[1])
    _take(cv2.GaussianBlur(l1, (0, 0), 3.0), sel.flat[1], out[2])
    l2 = _downsample(l1)
    idx = sel.flat[2]
    _take(l2, idx, out[3])
    _take(cv2.dilate(l2, np.ones((3, 3), np.uint8)), idx, out[4])
    _take(cv2.GaussianBlur(l2, (0, 0), 3.0), idx, out[5])
    # Line integrals at 1/8 resolution: a chain of confident pixels, seen from afar.
    l3 = _downsample(l2)
    h3, w3 = l3.shape
    idx3 = np.minimum(sel.rows >> 3, h3 - 1) * w3 + np.minimum(sel.cols >> 3, w3 - 1)
    j = 6
    for mx, mn in _line_max_min(l3, params.context_line_lengths_px).values():
        _take(mx, idx3, out[j])
        _take(mn, idx3, out[j + 1])
        j += 2
    return out
