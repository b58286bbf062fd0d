"""The sparse stage of one inspection, from its ``flight_images`` folder: what the asset runs.

:func:`run_sparse_stage` reads the catalogue, ``flight.json`` and ``gcps.csv`` of the
ingested upload, runs :func:`~.pipeline.run_sparse` and anchors the model to the previous
inspection's (:func:`~.coregister.coregister_to_previous`), all into one stage folder.
"""

from __future__ import annotations

from pathlib import Path

from bridge_pipeline.core.contracts import CATALOGUE
from bridge_pipeline.core.landing import read_flight_json
from bridge_pipeline.core.layout import ImagesLayout, SparseLayout
from bridge_pipeline.reconstruction.config import SPARSE_PRESETS, SparseConfig
from bridge_pipeline.reconstruction.coregister import Coregistration, coregister_to_previous
from bridge_pipeline.reconstruction.pipeline import run_sparse
from bridge_pipeline.reconstruction.result import SparseResult, read_sparse_result

__all__ = ["run_sparse_stage"]


def run_sparse_stage(
    images: ImagesLayout | Path,
    out: SparseLayout | Path,
    config: SparseConfig = SPARSE_PRESETS["default"],
    *,
    previous: SparseLayout | Path | None = None,
    previous_key: str | None = None,
) -> tuple[SparseResult, Coregistration]:
    """Reconstruct the inspection's cameras into ``out`` and anchor them to ``previous``.

    Parameters
    ----------
    images : ImagesLayout or Path
        The inspection's finished ``flight_images`` folder.
    out : SparseLayout or Path
        The (temporary) sparse stage folder to write.
    config : SparseConfig
    previous : SparseLayout or Path, optional
        The previous inspection's sparse stage folder (read only); None for the first
        inspection of a bridge.
    previous_key : str, optional
        Its key (``bridge/date``), recorded as ``anchored_to``.

    Returns
    -------
    SparseResult
        As written, with the anchored figures (``summary.json``).
    Coregistration
        What co-registration did (fails soft: see ``reason``).

    Raises
    ------
    ReconstructionError
        As :func:`~.pipeline.run_sparse`.
    """
    images, out = ImagesLayout.of(images), SparseLayout.of(out)
    catalogue = CATALOGUE.read(images.catalogue)
    flight = read_flight_json(images.flight_json) if images.flight_json.is_file() else {}
    gcps = images.gcps_csv
    run_sparse(
        images.images_dir,
        list(catalogue["file"]),
        out,
        config,
        gps=catalogue,
        flight=flight,
        gcps_csv=gcps if gcps.is_file() else None,
        log_path=out.log,
    )
    coreg = coregister_to_previous(
        out.dir,
        SparseLayout.of(previous).dir if previous is not None else None,
        config,
        previous_key=previous_key,
    )
    return read_sparse_result(out), coreg  # with the anchored figures
