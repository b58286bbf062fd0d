"""Sparse stage, step 2: camera poses by incremental (or global) structure from motion.

The largest model is kept; the images it lacks are listed with the reason
(:class:`~.result.LeftOutImage`). A flight that incremental mapping registers poorly is
mapped again globally when ``fallback_mapper`` is set (:func:`map_model`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import pycolmap

from bridge_pipeline.core.layout import SparseLayout
from bridge_pipeline.reconstruction import colmap
from bridge_pipeline.reconstruction.camera import KnownCamera
from bridge_pipeline.reconstruction.config import SparseConfig
from bridge_pipeline.reconstruction.errors import ReconstructionError
from bridge_pipeline.reconstruction.matching import Matches
from bridge_pipeline.reconstruction.result import LeftOutImage

__all__ = ["MappedModel", "map_model"]

# the stage's one logger (the name its log lines have always had)
log = logging.getLogger("bridge_pipeline.reconstruction.pipeline")


@dataclasses.dataclass(frozen=True)
class MappedModel:
    """The kept model and what became of the other images.

    Attributes
    ----------
    rec : pycolmap.Reconstruction
        The largest model, in the mapper's arbitrary frame and units.
    ranked : tuple of pycolmap.Reconstruction
        Every model found, largest first (``rec`` is the first).
    mapper : str
        ``incremental`` or ``global``: the mapper that made ``ranked``.
    left_out : tuple of LeftOutImage
        The input images not in ``rec``, in input order.
    """

    rec: pycolmap.Reconstruction
    ranked: tuple[pycolmap.Reconstruction, ...]
    mapper: str
    left_out: tuple[LeftOutImage, ...]


def map_model(
    out: SparseLayout,
    images_dir: Path,
    names: Sequence[str],
    matches: Matches,
    config: SparseConfig,
    *,
    known: KnownCamera | None,
    log_path: Path,
    timings: dict[str, float],
) -> MappedModel:
    """Map the matched images of ``out.database``; ``timings`` gets ``mapping_s``.

    Raises
    ------
    ReconstructionError
        No model could be started, or the largest registers fewer than
        ``max(min_model_images, min_model_fraction * n)`` images.
    """
    t = time.perf_counter()
    ranked, mapper = _ranked_models(out, images_dir, names, config, known, log_path)
    timings["mapping_s"] = time.perf_counter() - t
    shutil.rmtree(out.mapper_dir, ignore_errors=True)
    if not ranked:
        left = _left_out(names, pycolmap.Reconstruction(), [], matches.stats)
        raise ReconstructionError(
            f"no model could be started from the {len(names)} images ({matches.n_pairs} "
            "verified pairs, none good enough to initialise: too little parallax or too few "
            "matches). " + _too_few_message(0, len(names), left)
        )
    rec, others = ranked[0], ranked[1:]
    n_reg = rec.num_reg_images()
    left_out = _left_out(names, rec, others, matches.stats)
    needed = max(config.min_model_images, math.ceil(config.min_model_fraction * len(names)))
    if n_reg < needed:
        raise ReconstructionError(_too_few_message(n_reg, len(names), left_out))
    return MappedModel(rec, tuple(ranked), mapper, tuple(left_out))


def _ranked_models(
    out: SparseLayout,
    images_dir: Path,
    names: Sequence[str],
    config: SparseConfig,
    known: KnownCamera | None,
    log_path: Path,
) -> tuple[list[pycolmap.Reconstruction], str]:
    """The models of the configured mapper, largest first, and that mapper's name; the
    global mapper's instead when it registers more where the incremental one fell short
    (``fallback_below_fraction`` of the images)."""
    mapper_dir = out.mapper_dir
    mapper = config.mapper
    db_path = out.database
    with colmap.colmap_log(log_path):
        models = colmap.map_images(db_path, images_dir, mapper_dir, config, known)
    ranked = sorted(models.values(), key=lambda r: r.num_reg_images(), reverse=True)
    best = ranked[0].num_reg_images() if ranked else 0
    if (
        config.mapper == "incremental"
        and config.fallback_mapper
        and best < config.fallback_below_fraction * len(names)
    ):
        log.info("sparse: incremental mapping registered %d/%d; trying global", best, len(names))
        shutil.rmtree(mapper_dir, ignore_errors=True)
        with colmap.colmap_log(log_path):
            fallback = colmap.map_images(
                db_path, images_dir, mapper_dir, config, known, mapper="global"
            )
        ranked_g = sorted(fallback.values(), key=lambda r: r.num_reg_images(), reverse=True)
        if ranked_g and ranked_g[0].num_reg_images() > best:
            ranked, mapper = ranked_g, "global"
    return ranked, mapper


def _left_out(
    names: Sequence[str],
    kept: pycolmap.Reconstruction,
    others: Sequence[pycolmap.Reconstruction],
    stats: Mapping[str, Mapping[str, int]],
) -> list[LeftOutImage]:
    """The images of ``names`` not in ``kept``, each with why (``stats``: per image its
    ``keypoints`` and ``verified_pairs``; ``others``: the smaller models)."""
    in_kept = {kept.image(i).name for i in kept.reg_image_ids()}
    in_other: dict[str, int] = {}
    for rec in others:
        for i in rec.reg_image_ids():
            in_other.setdefault(rec.image(i).name, rec.num_reg_images())
    out = []
    for name in names:
        if name in in_kept:
            continue
        s = stats.get(name, {"keypoints": 0, "verified_pairs": 0})
        if name in in_other:
            out.append(
                LeftOutImage(
                    name,
                    "smaller_model",
                    f"registered in a separate model of {in_other[name]} images that shares no "
                    "geometry with the kept model; fly more overlap between the two parts",
                )
            )
        elif s["keypoints"] == 0:
            out.append(
                LeftOutImage(
                    name,
                    "no_features",
                    "no SIFT features found (blank, over-exposed or very blurred image?)",
                )
            )
        elif s["verified_pairs"] == 0:
            out.append(
                LeftOutImage(
                    name,
                    "no_verified_match",
                    f"{s['keypoints']} features, but no verified match with any other image; "
                    "check its overlap with its neighbours (>= 60 % recommended) and focus",
                )
            )
        else:
            out.append(
                LeftOutImage(
                    name,
                    "not_registered",
                    f"matched with {s['verified_pairs']} image(s), but its pose could not be "
                    "estimated from the model (too few matches to reconstructed points)",
                )
            )
    return out


def _too_few_message(n_reg: int, n: int, left_out: Sequence[LeftOutImage]) -> str:
    """Why only ``n_reg`` of ``n`` images registered, by reason, and what to check."""
    counts: dict[str, list[str]] = {}
    for item in left_out:
        counts.setdefault(item.reason, []).append(item.name)
    words = {
        "no_verified_match": "share no verified match with any other image",
        "no_features": "have no features",
        "smaller_model": "form separate smaller models",
        "not_registered": "were matched but could not be registered",
    }
    parts = []
    for reason, items in counts.items():
        example = ", ".join(items[:3]) + (", ..." if len(items) > 3 else "")
        parts.append(f"{len(items)} {words.get(reason, reason)} ({example})")
    return (
        f"only {n_reg} of {n} images registered in the largest model: {'; '.join(parts)}. "
        "Check that the images overlap (>= 60 % between neighbours), are sharp and show "
        "textured surfaces; a flight in separate parts needs linking images."
    )
