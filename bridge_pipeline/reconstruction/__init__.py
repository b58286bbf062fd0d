"""Stage 2: sparse reconstruction and georeferencing (pycolmap + pyproj).

Pure domain code (no Dagster). Entry point :func:`run_sparse`; quality checks
:func:`assess`; later stages read the result with :func:`load_sparse_model`.
See ``docs/reconstruction.md``.
"""

from bridge_pipeline.reconstruction.camera import KnownCamera, camera_from_flight
from bridge_pipeline.reconstruction.checks import (
    CheckOutcome,
    CheckThresholds,
    assess,
    assess_record_tilt,
)
from bridge_pipeline.reconstruction.config import SPARSE_PRESETS, SparseConfig
from bridge_pipeline.reconstruction.crs import ProjectedCRS, choose_crs, utm_epsg, wgs84_to_crs
from bridge_pipeline.reconstruction.errors import ReconstructionError
from bridge_pipeline.reconstruction.gcps import TriangulatedGCP, read_gcps_csv, triangulate_gcps
from bridge_pipeline.reconstruction.georef import (
    ControlFit,
    Georeference,
    Similarity,
    fit_control,
    georeference_reconstruction,
    weighted_similarity,
)
from bridge_pipeline.reconstruction.model import SparseModel, load_sparse_model, read_georeference
from bridge_pipeline.reconstruction.pipeline import (
    LeftOutImage,
    SparseResult,
    read_sparse_result,
    run_sparse,
)

__all__ = [
    "SPARSE_PRESETS",
    "CheckOutcome",
    "CheckThresholds",
    "ControlFit",
    "Georeference",
    "KnownCamera",
    "LeftOutImage",
    "ProjectedCRS",
    "ReconstructionError",
    "Similarity",
    "SparseConfig",
    "SparseModel",
    "SparseResult",
    "TriangulatedGCP",
    "assess",
    "assess_record_tilt",
    "camera_from_flight",
    "choose_crs",
    "fit_control",
    "georeference_reconstruction",
    "load_sparse_model",
    "read_gcps_csv",
    "read_georeference",
    "read_sparse_result",
    "run_sparse",
    "triangulate_gcps",
    "utm_epsg",
    "weighted_similarity",
    "wgs84_to_crs",
]
