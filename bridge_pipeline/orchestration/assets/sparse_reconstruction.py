"""Asset ``sparse_reconstruction``: camera poses and sparse points, georeferenced.

A thin adapter over :func:`bridge_pipeline.reconstruction.stage.run_sparse_stage`
(:func:`~bridge_pipeline.reconstruction.run_sparse`, then the model anchored to the
latest earlier inspection of the same bridge that has a sparse model by
:func:`~bridge_pipeline.reconstruction.coregister.coregister_to_previous`, inside the
stage's atomic write; the previous inspection's key is in the metadata as
``anchored_to``); quality checks come from :func:`bridge_pipeline.reconstruction.assess`
(ERROR ones block downstream). A rerun of an earlier inspection does not mark this one stale by
itself (the stale scan reads ``orchestration.previous.PREVIOUS_READS``).
"""

from dagster import (
    AssetCheckSpec,
    AssetExecutionContext,
    Config,
    Failure,
    MaterializeResult,
    MetadataValue,
    asset,
)
from pydantic import Field

from bridge_pipeline.core.layout import SparseLayout
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.metadata import check_result, image_md
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.presets import preset_with_overrides
from bridge_pipeline.orchestration.previous import previous_inspection
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version
from bridge_pipeline.reconstruction import SPARSE_PRESETS, ReconstructionError, assess
from bridge_pipeline.reconstruction.stage import run_sparse_stage

# name: (blocking, description); ERROR results of a blocking check stop the stages
# downstream of this one for the partition.
_CHECKS = {
    "registered_images": (
        True,
        "Share of the flight's photos that COLMAP placed in the model (error below 80 %, "
        "warning below 95 %); a failure means parts of the structure are missing from the "
        "model, so defects there cannot be mapped or recorded.",
    ),
    "georeferenced": (
        True,
        "Whether the model was placed in a projected CRS from the GPS or ground control; a "
        "failure means the defects could get no CRS coordinates and could not be matched to "
        "the previous inspection, so the later stages do not run for this inspection.",
    ),
    "gps_residual": (
        False,
        "How far the model's camera centres lie from the photos' GPS positions (RMS and "
        "outliers); a failure means the georeference, and so every defect position in the "
        "record, may be off by metres or the model may be wrong.",
    ),
    "model_fits_gps": (
        True,
        "Whether part of the model is displaced from the rest, read from the photos' own GPS "
        "track: the GPS residual shifting along the flight by more than 6 m and 6 times the "
        "GPS's own fix-to-fix noise means a folded model (repetitive structure matched to "
        "the wrong place); the later stages do not run, since every position in the record "
        "would be wrong.",
    ),
    "gcp_residual": (
        False,
        "Residuals at the ground control points (warning above 0.10 m RMS or when GCPs could "
        "not be triangulated); a failure means the record's positions are less accurate "
        "than the control promises.",
    ),
    "control_geometry": (
        False,
        "Whether the GPS positions or GCPs spread enough (not nearly on one line) to fix the "
        "model's roll to 1 deg; a failure means the model may be tilted about that line, so "
        "the defects' positions in the record may be off away from it.",
    ),
    "focal_matches_prior": (
        False,
        "Whether the self-calibrated focal length is within 5 % of the camera's prior (DJI "
        "XMP calibration, EXIF focal length and sensor size, or flight.json); a failure "
        "means a wrong EXIF value or a focal length the flight could not determine, which "
        "scales every depth and height in the model.",
    ),
    "heights_match_flight": (
        False,
        "Whether the cameras' heights above the reconstructed ground agree with the "
        "drone's RelativeAltitude (within 5 % or 1 m) for the photos that look down; a "
        "failure means the model's heights and depths are off (a wrong focal length), or "
        "the drone took off from ground at another height.",
    ),
}


class SparseReconstructionConfig(Config):
    preset: str = Field(default="default", description=f"one of {sorted(SPARSE_PRESETS)}")
    max_image_size_px: int | None = Field(default=None, description="override the preset")
    pairing: str | None = Field(
        default=None, description="auto | spatial | sequential | exhaustive (override)"
    )
    mapper: str | None = Field(default=None, description="incremental | global (override)")
    coregister: bool | None = Field(
        default=None, description="anchor to the previous inspection of the bridge (override)"
    )

    def build(self):
        return preset_with_overrides(
            SPARSE_PRESETS,
            self.preset,
            max_image_size_px=self.max_image_size_px,
            pairing=self.pairing,
            mapper=self.mapper,
            coregister=self.coregister,
        )


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(SparseLayout.stage),
    deps=[flight_images],
    code_version=code_version("sparse_reconstruction"),
    group_name="reconstruction",
    kinds={"colmap"},
    tags={"bridge_pipeline/heavy": "cpu"},
    check_specs=[
        AssetCheckSpec(name, asset=SparseLayout.stage, blocking=blocking, description=description)
        for name, (blocking, description) in _CHECKS.items()
    ],
    description="COLMAP model (SIFT, GPS-guided matching, incremental mapping) in a "
    "projected CRS relative to a local origin; georeference.json holds EPSG and origin.",
)
def sparse_reconstruction(
    context: AssetExecutionContext, config: SparseReconstructionConfig, store: StoreResource
) -> MaterializeResult:
    lay = store.layout(inspection_key(context))
    cfg = config.build()
    prev = previous_inspection(SparseLayout.stage, lay)
    try:
        with lay.writing(SparseLayout) as out:
            result, coreg = run_sparse_stage(
                lay.images,
                out,
                cfg,
                previous=prev.sparse if prev else None,
                previous_key=str(prev.key) if prev else None,
            )
    except ReconstructionError as exc:
        raise Failure(str(exc), allow_retries=False) from exc
    folder = lay.sparse
    checks = [check_result(c) for c in assess(result) if c.name in _CHECKS]
    plot = folder.cameras_over_gps
    return MaterializeResult(
        metadata={
            "registered": f"{result.n_registered} of {result.n_images}",
            "registered_pct": round(100 * result.registered_fraction, 1),
            "points3d": result.n_points3d,
            "mean_reprojection_error_px": round(result.mean_reprojection_error_px, 3),
            "mean_track_length": round(result.mean_track_length, 2),
            "georeferenced": result.georeferenced,
            "epsg": result.epsg or 0,
            "scale": result.scale or 0.0,
            "gps_rms_horizontal_m": result.gps_rms_horizontal_m
            if result.gps_rms_horizontal_m is not None
            else float("nan"),
            "gps_rms_vertical_m": result.gps_rms_vertical_m
            if result.gps_rms_vertical_m is not None
            else float("nan"),
            "left_out": MetadataValue.json([x.__dict__ for x in result.left_out][:50]),
            "pairing": result.pairing,
            "tilt_uncertainty_deg": result.tilt_uncertainty_deg
            if result.tilt_uncertainty_deg is not None
            else float("nan"),
            "levelled_with_gimbal": bool((result.levelling or {}).get("applied")),
            "levelling": MetadataValue.json(result.levelling or {}),
            **coreg.summary(),
            "config": f"{result.config_name} ({result.config_hash[:8]})",
            "model": MetadataValue.path(str(folder.model_dir)),
            **({"cameras_over_gps": image_md(plot)} if plot.is_file() else {}),
        },
        check_results=checks,
    )
