"""A :class:`~bridge_pipeline.reconstruction.SparseResult` for tests, with plausible values."""

from __future__ import annotations

from bridge_pipeline.reconstruction import SparseResult


def make_result(**kw) -> SparseResult:
    base = dict(
        n_images=100,
        n_registered=100,
        n_points3d=5000,
        mean_reprojection_error_px=0.7,
        mean_track_length=4.5,
        georeferenced=True,
        georeference_method="gps",
        message="",
        epsg=32614,
        scale=12.0,
        n_images_with_gps=100,
        gps_n_used=98,
        gps_n_outliers=2,
        gps_rms_horizontal_m=1.8,
        gps_rms_vertical_m=3.0,
        gcp_n_given=0,
        gcp_n_used=0,
        gcp_rms_horizontal_m=None,
        gcp_rms_vertical_m=None,
        gcp_max_check_error_m=None,
        control_spread_m=(40.0, 12.0, 5.0),
        tilt_uncertainty_deg=0.4,
        model_sizes=(100,),
        left_out=(),
        pairing="spatial",
        mapper="incremental",
        known_camera=False,
        cameras=(),
        timings_s={},
        config_name="default",
        config_hash="0" * 12,
        files={},
    )
    base.update(kw)
    return SparseResult(**base)
