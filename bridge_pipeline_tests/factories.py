"""Small files made in tests: JPEGs with real EXIF (camera, time, GPS) and uploads."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
from PIL import Image
from PIL.TiffImagePlugin import IFDRational

from bridge_pipeline.core.landing import write_ready


def _dms(value: float) -> tuple[IFDRational, IFDRational, IFDRational]:
    value = abs(value)
    d = int(value)
    m = int((value - d) * 60)
    s = IFDRational(round((value - d - m / 60) * 3600 * 10000), 10000)
    return (IFDRational(d, 1), IFDRational(m, 1), s)


def write_jpeg(
    path: Path,
    *,
    size: tuple[int, int] = (64, 48),
    seed: int = 0,
    make: str | None = "DJI",
    model: str | None = "FC6310",
    gps: tuple[float, float, float] | None = (46.8772, -96.7898, 280.0),
    when: dt.datetime | None = dt.datetime(2026, 5, 1, 10, 30, 0),
    focal_mm: float | None = 8.8,
    focal35: int | None = 24,
) -> Path:
    """A small noisy JPEG with the EXIF a drone writes."""
    rng = np.random.default_rng(seed)
    arr = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    im = Image.fromarray(arr)
    exif = Image.Exif()
    if make:
        exif[0x010F] = make
    if model:
        exif[0x0110] = model
    ifd = exif.get_ifd(0x8769)
    if when:
        ifd[0x9003] = when.strftime("%Y:%m:%d %H:%M:%S")
    if focal_mm:
        ifd[0x920A] = IFDRational(round(focal_mm * 100), 100)
    if focal35:
        ifd[0xA405] = focal35
    if gps:
        lat, lon, alt = gps
        g = exif.get_ifd(0x8825)
        g[1] = "N" if lat >= 0 else "S"
        g[2] = _dms(lat)
        g[3] = "E" if lon >= 0 else "W"
        g[4] = _dms(lon)
        g[5] = b"\x00" if alt >= 0 else b"\x01"
        g[6] = IFDRational(round(abs(alt) * 100), 100)
    path.parent.mkdir(parents=True, exist_ok=True)
    im.save(path, format="JPEG", quality=90, exif=exif)
    return path


def make_upload(
    landing: Path,
    bridge: str = "BR-0001",
    date: str = "2026-05-01",
    *,
    n_images: int = 3,
    ready: bool = True,
    manifest: bool = False,
    flight: str | None = '{"bridge_name": "Test bridge", "epsg": 32614}',
    seed: int = 0,
) -> Path:
    """An upload folder ``<landing>/<bridge>/<date>`` with ``n_images`` JPEGs."""
    up = Path(landing) / bridge / date
    up.mkdir(parents=True, exist_ok=True)
    for i in range(n_images):
        write_jpeg(
            up / f"DJI_{i:04d}.JPG", seed=seed + i, gps=(46.8772 + i * 1e-5, -96.7898, 280.0)
        )
    if flight is not None:
        (up / "flight.json").write_text(flight, encoding="utf-8")
    if ready:
        write_ready(up, manifest=manifest)
    return up


def stand_in_assets(graph, *, code_versions=None, keep=()):
    """Assets with the shape of ``graph`` (keys, dependencies, code versions, tags; bridge x
    date partitions) whose bodies do nothing, for orchestration tests and benches that
    need real Dagster runs and provenance without the stages' cost. ``keep``: real
    assets used as they are in place of their stand-ins; ``code_versions``: overrides by
    asset name."""
    from dagster import asset

    from bridge_pipeline.orchestration.partitions import inspection_partitions

    code_versions = code_versions or {}
    kept = {a.key: a for a in keep}
    out = list(keep)
    for key in graph.toposorted_asset_keys:
        if key in kept:
            continue
        node = graph.get(key)
        name = key.to_user_string()

        @asset(
            key=key,
            deps=sorted(node.parent_keys, key=str),
            code_version=code_versions.get(name, node.code_version),
            partitions_def=inspection_partitions,
            tags={k: v for k, v in node.tags.items() if not k.startswith("dagster/")},
        )
        def _stage() -> None:
            return None

        out.append(_stage)
    return out


def small_flight(landing: Path, bridge_id: str, **options) -> list[Path]:
    """The orchestration tests' generated two-date flight (16 photos of 1024 x 768 per
    date, seed 5), written under ``landing``; ``options`` override SynthConfig fields."""
    from bridge_pipeline.synthetic import SynthConfig, generate

    config = SynthConfig(
        **{
            "bridge_id": bridge_id,
            "dates": ("2024-05-02", "2025-05-06"),
            "seed": 5,
            "n_images": 16,
            "width_px": 1024,
            "height_px": 768,
            **options,
        }
    )
    return generate(config, landing, workers=2)
