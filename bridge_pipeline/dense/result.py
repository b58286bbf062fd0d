"""What the dense stage made: :class:`DenseResult` (its ``dense.json``), and the clock
that times its steps."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bridge_pipeline.core.layout import DenseLayout

__all__ = ["DenseResult", "StepClock", "read_dense_result"]


@dataclasses.dataclass(frozen=True)
class DenseResult:
    """What :func:`run_dense` made (also written as ``dense.json``).

    Attributes
    ----------
    config_name, config_hash : str
    method : str
        ``cpu`` or ``cuda``: what ran (``auto`` resolved).
    n_images : int
        Registered images in the sparse model.
    n_depth_maps : int
        Images with a non-empty depth map.
    images_without_neighbours : tuple of str
        Registered images for which no neighbour qualified (no depth map).
    image_size_px : (int, int)
        Largest undistorted image (width, height) at the working resolution.
    megapixels_per_image : float
        Mean working-resolution image size, megapixels.
    valid_depth_fraction : float
        Mean share of pixels with a depth, over the images with neighbours.
    n_points : int
        Points in ``fused.ply``.
    neighbours : dict
        Image name to its neighbours (name, shared points, angle, baseline).
    timings_s : dict
        Wall (``*_s``) and CPU seconds of all threads (``*_cpu_s``) per step, and
        ``cpu_per_image_s`` / ``cpu_per_megapixel_s`` for the depth maps plus fusion.
    files : dict
        Paths relative to the stage folder.
    planes : dict
        The plane step of the CPU method (``config.planes``): ``gsd_m``, ``n_planes``,
        ``plane_share`` (mean share of pixels that took a plane's depth) and the planes
        (normal, offset, centre, extent, support, rms); empty when it did not run.
    """

    config_name: str
    config_hash: str
    method: str
    n_images: int
    n_depth_maps: int
    images_without_neighbours: tuple[str, ...]
    image_size_px: tuple[int, int]
    megapixels_per_image: float
    valid_depth_fraction: float
    n_points: int
    neighbours: dict[str, list[dict[str, Any]]]
    timings_s: dict[str, float]
    files: dict[str, str]
    planes: dict[str, Any] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["images_without_neighbours"] = list(self.images_without_neighbours)
        d["image_size_px"] = list(self.image_size_px)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DenseResult:
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        kw["images_without_neighbours"] = tuple(kw["images_without_neighbours"])
        kw["image_size_px"] = tuple(kw["image_size_px"])
        return cls(**kw)


def read_dense_result(stage_dir: DenseLayout | Path) -> DenseResult:
    """Read ``dense.json`` of a finished dense stage folder."""
    path = DenseLayout.of(stage_dir).summary
    return DenseResult.from_dict(json.loads(path.read_text(encoding="utf-8")))


class StepClock:
    """Wall and CPU seconds (all threads of this process) per named step."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}

    def __call__(self, name: str) -> _Step:
        return _Step(self, name)


class _Step:
    def __init__(self, clock: StepClock, name: str) -> None:
        self.clock, self.name = clock, name

    def __enter__(self) -> None:
        self.t0, self.c0 = time.perf_counter(), time.process_time()

    def __exit__(self, *exc: object) -> None:
        self.clock.timings[f"{self.name}_s"] = time.perf_counter() - self.t0
        self.clock.timings[f"{self.name}_cpu_s"] = time.process_time() - self.c0
