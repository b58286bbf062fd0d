"""Stage 1, ``flight_images``: an upload in, placed in the store and catalogued.

Input: a ready :class:`~bridge_pipeline.core.landing.Upload`. Output, in the stage folder
(:class:`~bridge_pipeline.core.layout.ImagesLayout`, normally the store's temporary
``flight_images`` folder):

- the usable images: read-only copies under their path in the upload, verified against
  the sha256 the upload was accepted with (the store never changes when the landing zone
  does);
- the files left out, kept so the record loses nothing;
- the catalogue: one row per usable image (file, sha256, size, camera, focal length,
  capture time, GPS, DJI gimbal angles; :data:`bridge_pipeline.core.contracts.CATALOGUE`);
- the exclusions: one row per file left out, with ``reason`` and ``detail``;
- a contact sheet for people, the upload's side files (``flight.json``, ``gcps.csv``, ...)
  and a summary (source, content hash, flight.json contents, counts).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

from bridge_pipeline.core.landing import Upload, is_image_name
from bridge_pipeline.core.layout import UPLOAD_FLIGHT_FILE, ImagesLayout
from bridge_pipeline.images.catalogue import (
    CatalogueResult,
    IngestError,
    build_catalogue,
    contact_sheet,
    copy_verified,
)

__all__ = ["ingest_upload"]

log = logging.getLogger("bridge_pipeline.images.catalogue")


def ingest_upload(
    upload: Upload,
    out_dir: ImagesLayout | Path,
    *,
    progress: Callable[[int, int, str], None] | None = None,
) -> CatalogueResult:
    """Catalogue ``upload`` and place its files under ``out_dir`` (see module docstring).

    Raises
    ------
    IngestError
        When no image is usable; the message lists why each file was left out.
    """
    if upload.state != "ready":
        raise IngestError(f"upload {upload.path} is {upload.state}: {upload.reason}")
    out = ImagesLayout.of(out_dir)
    images = [f for f in upload.files if is_image_name(f)]
    # Copy first, then read only the copies: what is catalogued is what is stored.
    hashes: dict[str, str] = {}
    unreadable: dict[str, str] = {}
    for rel in images:
        try:
            hashes[rel] = copy_verified(upload, rel, out.image(rel))
        except OSError as exc:
            unreadable[rel] = f"cannot read file: {exc.strerror or exc}"
    result = build_catalogue(
        out.images_dir, images, hashes, progress=progress, unreadable=unreadable
    )
    if result.n_images == 0:
        reasons = "; ".join(f"{r.file}: {r.detail}" for r in result.excluded.head(10).itertuples())
        raise IngestError(
            f"no usable image in {upload.path} ({len(images)} image files, all left out: "
            f"{reasons}). Fix the files and upload again."
        )
    for rel in result.excluded["file"]:
        if rel in unreadable:
            continue  # nothing could be read to keep
        dst = out.excluded_dir / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(out.image(rel), dst)
    for rel in upload.files:  # flight.json, gcps.csv and any other side files
        if not is_image_name(rel):
            copy_verified(upload, rel, out.dir / rel)
    result.catalogue.to_parquet(out.catalogue, index=False)
    result.excluded.to_parquet(out.excluded, index=False)
    contact_sheet([out.image(f) for f in result.catalogue["file"]]).save(
        out.contact_sheet, quality=85
    )
    summary = {
        "bridge": upload.bridge,
        "date": upload.date,
        "source": str(upload.path),
        "content_hash": upload.content_hash,
        "flight": upload.flight,
        "images": result.n_images,
        "excluded": len(result.excluded),
        "gps_coverage": result.gps_coverage,
        "camera": {"make": result.camera[0], "model": result.camera[1]},
        "has_flight_json": UPLOAD_FLIGHT_FILE in upload.files,
    }
    out.summary.write_text(json.dumps(summary, indent=2), encoding="utf-8")
    log.info(
        "%s/%s: %d images catalogued, %d left out, GPS on %.0f %%",
        upload.bridge,
        upload.date,
        result.n_images,
        len(result.excluded),
        100 * result.gps_coverage,
    )
    return result
