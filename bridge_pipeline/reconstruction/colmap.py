"""A thin wrapper over pycolmap: features, matching, mapping, and COLMAP's log.

One ``database.db`` per stage folder; COLMAP writes its log (glog, on file descriptor 2)
to a file in that folder: :func:`colmap_log` points fd 2 at the file for the duration
of each call. While it does, anything else the process writes to stderr lands there
too, so run one reconstruction per process (Dagster's multiprocess executor does).
Importing this module makes glog write to stderr only (:func:`glog_to_stderr`), never
to log files of its own.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
import pycolmap
from PIL import Image

from bridge_pipeline.reconstruction.camera import KnownCamera
from bridge_pipeline.reconstruction.config import SparseConfig
from bridge_pipeline.reconstruction.priors import CameraPrior, camera_prior, prior_params

__all__ = [
    "camera_groups",
    "colmap_log",
    "extract_features",
    "glog_to_stderr",
    "map_images",
    "match_images",
    "pair_statistics",
    "write_camera",
    "write_position_priors",
]

log = logging.getLogger(__name__)

_EXIF_IFD, _FOCAL_MM = 0x8769, 0x920A


def glog_to_stderr() -> None:
    """Send COLMAP's glog messages to stderr only, with no log files.

    pycolmap's default also writes each process's messages to files
    ``<program>.<host>.<user>.log.<LEVEL>.<date>-<time>.<pid>`` in ``$TMPDIR`` (or
    ``/tmp``), a set per run that nothing removes. On stderr they reach the stage's
    ``colmap.log`` during :func:`colmap_log`, and Dagster's compute log of the step
    otherwise. glog opens its files at the first message of the process, so this must
    run before any pycolmap call: the module calls it when it is imported (importing
    ``bridge_pipeline.reconstruction`` or any of its modules does).
    """
    pycolmap.logging.logtostderr = True


glog_to_stderr()


@contextlib.contextmanager
def colmap_log(path: Path | None) -> Iterator[None]:
    """Send everything written to file descriptor 2 (glog) to ``path`` (appending)."""
    if path is None:
        yield
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stderr.flush()
    with open(path, "ab") as fh:
        saved = os.dup(2)
        os.dup2(fh.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)


def _device() -> pycolmap.Device:
    return pycolmap.Device.cuda if pycolmap.has_cuda else pycolmap.Device.cpu


def camera_groups(images_dir: Path, image_names: Sequence[str]) -> list[list[str]]:
    """Group images that come from one camera setting: same size and EXIF focal length.

    COLMAP's own default gives every image its own intrinsics, which makes a flight
    with one camera much harder to reconstruct; a zoom camera changes focal length and
    needs one set of intrinsics per setting.
    """
    groups: dict[tuple[int, int, float | None], list[str]] = {}
    for name in image_names:
        with Image.open(images_dir / name) as im:
            focal = im.getexif().get_ifd(_EXIF_IFD).get(_FOCAL_MM)
            size = im.size
        try:
            focal_mm = round(float(focal), 2) if focal is not None else None
        except (TypeError, ValueError, ZeroDivisionError):
            focal_mm = None
        groups.setdefault((size[0], size[1], focal_mm), []).append(name)
    return list(groups.values())


def extract_features(
    db_path: Path,
    images_dir: Path,
    image_names: Sequence[str],
    config: SparseConfig,
    known_camera: KnownCamera | None,
) -> dict[str, CameraPrior]:
    """SIFT features of ``image_names`` into ``db_path``; returns each image's camera prior.

    Intrinsics are shared per :func:`camera_groups` (``camera_mode="auto"``), by all
    images (``"single"``, or a calibration from ``flight.json``) or by none
    (``"per_image"``). Each shared camera starts from the prior of its first image
    (:func:`~.priors.camera_prior`: DJI XMP, EXIF focal length and sensor size); a
    calibration in ``flight.json`` is its own prior. Per-image cameras start from what
    COLMAP reads of each image's EXIF.
    """
    reader = pycolmap.ImageReaderOptions()
    priors: dict[str, CameraPrior] = {}
    if known_camera is not None:
        reader.camera_model = known_camera.model
        reader.camera_params = known_camera.params_string
        calls = [(list(image_names), pycolmap.CameraMode.SINGLE, reader)]
        cam = known_camera.to_pycolmap()
        prior = CameraPrior(
            float(cam.mean_focal_length()),
            float(cam.principal_point_x),
            float(cam.principal_point_y),
            "flight_json",
            "the calibration in flight.json" + (" (fixed)" if known_camera.fixed else ""),
        )
        priors = dict.fromkeys(image_names, prior)
    elif config.camera_mode == "per_image":
        reader.camera_model = config.camera_model
        calls = [(list(image_names), pycolmap.CameraMode.PER_IMAGE, reader)]
        priors = {n: camera_prior(images_dir / n) for n in image_names}
    else:
        groups = (
            [list(image_names)]
            if config.camera_mode == "single"
            else camera_groups(images_dir, image_names)
        )
        calls = []
        for group in groups:
            prior = camera_prior(images_dir / group[0])
            group_reader = pycolmap.ImageReaderOptions()
            group_reader.camera_model = config.camera_model
            params = prior_params(prior, config.camera_model)
            if params is not None:
                group_reader.camera_params = ",".join(repr(p) for p in params)
            calls.append((group, pycolmap.CameraMode.SINGLE, group_reader))
            priors.update(dict.fromkeys(group, prior))
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.max_image_size = int(config.max_image_size_px)
    extraction.num_threads = int(config.num_threads)
    extraction.sift.max_num_features = int(config.max_num_features)
    for names, mode, options in calls:
        pycolmap.extract_features(
            db_path,
            images_dir,
            image_names=names,
            camera_mode=mode,
            reader_options=options,
            extraction_options=extraction,
            device=_device(),
        )
    return priors


def write_camera(db_path: Path, camera: KnownCamera) -> None:
    """Give every camera of the database ``camera``'s parameters (one-camera models)."""
    db = pycolmap.Database.open(db_path)
    try:
        for cam in db.read_all_cameras():
            cam.params = list(camera.params)
            db.update_camera(cam)
    finally:
        db.close()


def write_position_priors(
    db_path: Path, xyz_local: Mapping[str, Sequence[float]], sigma_m: float
) -> int:
    """Replace the database's pose priors with GPS positions in the local CRS frame.

    ``extract_features`` stores EXIF GPS as WGS 84 priors; the catalogue is the authority
    on GPS, and metric (CARTESIAN) priors let spatial matching measure distances in
    metres. The vertical standard deviation is taken as twice the horizontal one.

    Returns
    -------
    int
        Number of priors written.
    """
    db = pycolmap.Database.open(db_path)
    try:
        db.clear_pose_priors()
        cov = np.diag([sigma_m**2, sigma_m**2, (2.0 * sigma_m) ** 2])
        n = 0
        for image in db.read_all_images():
            xyz = xyz_local.get(image.name)
            if xyz is None:
                continue
            prior = pycolmap.PosePrior()
            prior.corr_data_id = image.data_id
            prior.position = np.asarray(xyz, dtype=float)
            prior.position_covariance = cov
            prior.coordinate_system = pycolmap.PosePriorCoordinateSystem.CARTESIAN
            db.write_pose_prior(prior)
            n += 1
        return n
    finally:
        db.close()


def _verification_options(config: SparseConfig) -> pycolmap.TwoViewGeometryOptions:
    opts = pycolmap.TwoViewGeometryOptions()
    opts.min_num_inliers = int(config.min_num_inliers)
    opts.ransac.random_seed = int(config.seed)
    return opts


def match_images(
    db_path: Path,
    pairing: str,
    config: SparseConfig,
    *,
    extra_pairs: Sequence[tuple[str, str]] = (),
    pairs_path: Path | None = None,
) -> None:
    """Match features and verify pairs geometrically (two-view geometry).

    Parameters
    ----------
    pairing : {"spatial", "sequential", "exhaustive"}
    extra_pairs : sequence of (name, name)
        Pairs matched in addition (e.g. the sequential neighbours of images without GPS,
        which spatial matching skips); pairs already matched are skipped by COLMAP.
    pairs_path : Path
        Where the extra pairs are written for COLMAP (one ``name1 name2`` per line);
        required with ``extra_pairs``.
    """
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = int(config.num_threads)
    verification = _verification_options(config)
    device = _device()
    if pairing == "exhaustive":
        pycolmap.match_exhaustive(
            db_path, matching, pycolmap.ExhaustivePairingOptions(), verification, device
        )
        return
    sequential = pycolmap.SequentialPairingOptions()
    sequential.overlap = int(config.sequential_overlap)
    if pairing == "spatial":
        spatial = pycolmap.SpatialPairingOptions()
        spatial.max_num_neighbors = int(config.spatial_max_neighbors)
        spatial.max_distance = float(config.spatial_max_distance_m)
        spatial.ignore_z = bool(config.spatial_ignore_z)
        pycolmap.match_spatial(db_path, matching, spatial, verification, device)
        if extra_pairs:
            if pairs_path is None:
                raise ValueError("pairs_path is needed with extra_pairs")
            pairs_path.write_text("".join(f"{a} {b}\n" for a, b in extra_pairs), "utf-8")
            imported = pycolmap.ImportedPairingOptions()
            imported.match_list_path = pairs_path
            pycolmap.match_image_pairs(db_path, matching, imported, verification, device)
        return
    if pairing == "sequential":
        pycolmap.match_sequential(db_path, matching, sequential, verification, device)
        return
    raise ValueError(f"unknown pairing {pairing!r}")


def pair_statistics(db_path: Path, min_num_inliers: int) -> dict[str, dict[str, int]]:
    """Per image: keypoints and the number of other images it shares verified matches with."""
    db = pycolmap.Database.open(db_path)
    try:
        images = {im.image_id: im.name for im in db.read_all_images()}
        stats = {
            name: {"keypoints": db.num_keypoints_for_image(i), "verified_pairs": 0}
            for i, name in images.items()
        }
        pair_ids, geometries = db.read_two_view_geometries()
        for pair_id, geom in zip(pair_ids, geometries, strict=True):
            if len(geom.inlier_matches) < min_num_inliers:
                continue
            a, b = pycolmap.pair_id_to_image_pair(pair_id)
            for image_id in (a, b):
                if image_id in images:
                    stats[images[image_id]]["verified_pairs"] += 1
        return stats
    finally:
        db.close()


def map_images(
    db_path: Path,
    images_dir: Path,
    output_dir: Path,
    config: SparseConfig,
    known_camera: KnownCamera | None,
    mapper: str | None = None,
) -> dict[int, pycolmap.Reconstruction]:
    """Incremental or global mapping (``mapper``, default ``config.mapper``).

    Returns every model found (possibly none).
    """
    mapper = mapper or config.mapper
    fixed = known_camera is not None and known_camera.fixed
    refine_f = config.refine_focal_length and not fixed
    refine_pp = config.refine_principal_point and not fixed
    refine_extra = config.refine_extra_params and not fixed
    output_dir.mkdir(parents=True, exist_ok=True)
    if mapper == "global":
        opts = pycolmap.GlobalPipelineOptions()
        opts.random_seed = int(config.seed)
        opts.num_threads = int(config.num_threads)
        opts.min_model_size = 3
        ba = opts.mapper.bundle_adjustment
        ba.refine_focal_length = refine_f
        ba.refine_principal_point = refine_pp
        ba.refine_extra_params = refine_extra
        return dict(pycolmap.global_mapping(db_path, images_dir, output_dir, opts))
    opts = pycolmap.IncrementalPipelineOptions()
    opts.random_seed = int(config.seed)
    opts.num_threads = int(config.num_threads)
    opts.min_model_size = 3  # keep small side models so that their images can be reported
    opts.ba_refine_focal_length = refine_f
    opts.ba_refine_principal_point = refine_pp
    opts.ba_refine_extra_params = refine_extra
    opts.mapper.abs_pose_refine_focal_length = refine_f
    opts.mapper.abs_pose_refine_extra_params = refine_extra
    return dict(pycolmap.incremental_mapping(db_path, images_dir, output_dir, opts))
