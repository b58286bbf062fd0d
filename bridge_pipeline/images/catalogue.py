"""The image catalogue: every photo of an upload read, checked and described.

:func:`build_catalogue` reads each image (EXIF, GPS, DJI gimbal angles), decides which are
usable and why the others are not; :func:`contact_sheet` draws the thumbnails people
look at; the stage that places an upload in the store is :mod:`bridge_pipeline.images.stage`.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from PIL import Image, ImageOps

from bridge_pipeline.core.landing import (
    UnsafeFileError,
    Upload,
    open_upload_file,
    sha256_file,
)
from bridge_pipeline.core.layout import PhotoId
from bridge_pipeline.images.exif import ImageReadError, read_image_info

__all__ = ["CODE_VERSION", "CatalogueResult", "IngestError", "build_catalogue", "contact_sheet"]

log = logging.getLogger(__name__)

# Version of what ingest writes; part of the flight_images asset's code version and of
# its data version (a change re-ingests and marks everything downstream stale).
CODE_VERSION = "1"
EXCLUDED_COLUMNS = ["file", "sha256", "bytes", "reason", "detail"]
# Reasons a file is left out, with what the operator can do about it.
EXCLUSION_REASONS = {
    "unreadable": "the file could not be read; check permissions and upload it again",
    "truncated": "the file is cut short (partial transfer); upload it again",
    "not_an_image": "not a JPEG, PNG or TIFF image; remove it from the upload",
    "duplicate": "same content as another image of this upload",
    "same_name": "another image of this upload has the same path but for its suffix "
    "(a.jpg, a.png): their masks would share a name; rename one and upload it again",
    "different_camera": "taken with another camera than the rest of the flight",
    "too_large": "more pixels than one image may have ($BRIDGE_PIPELINE_MAX_IMAGE_MP); "
    "check the file",
}


class IngestError(ValueError):
    """An upload that yields no usable images."""


@dataclasses.dataclass(frozen=True)
class CatalogueResult:
    catalogue: pd.DataFrame
    excluded: pd.DataFrame
    camera: tuple[str | None, str | None]

    @property
    def n_images(self) -> int:
        return len(self.catalogue)

    @property
    def gps_coverage(self) -> float:
        return float(self.catalogue["has_gps"].mean()) if len(self.catalogue) else 0.0


def build_catalogue(
    upload_dir: Path,
    image_files: list[str],
    file_hashes: dict[str, str] | None = None,
    *,
    progress: Callable[[int, int, str], None] | None = None,
    unreadable: dict[str, str] | None = None,
) -> CatalogueResult:
    """Read every image of an upload; decide which are usable and why others are not.

    ``unreadable`` maps files already known to be unreadable to the reason.
    """
    file_hashes = file_hashes or {}
    unreadable = unreadable or {}
    rows: list[dict[str, Any]] = []
    excluded: list[dict[str, Any]] = [
        {"file": rel, "sha256": None, "bytes": None, "reason": "unreadable", "detail": why}
        for rel, why in unreadable.items()
    ]
    seen: dict[str, str] = {}  # content hash -> photo
    names: dict[str, str] = {}  # file-safe photo name -> photo
    todo = sorted(f for f in image_files if f not in unreadable)
    for i, rel in enumerate(todo):
        path = upload_dir / rel
        if progress:
            progress(i, len(todo), rel)
        try:
            digest = file_hashes.get(rel) or sha256_file(path)
            nbytes = path.stat().st_size
        except OSError as exc:
            excluded.append(
                {
                    "file": rel,
                    "sha256": None,
                    "bytes": None,
                    "reason": "unreadable",
                    "detail": f"cannot read file: {exc.strerror}",
                }
            )
            continue
        base = {"file": rel, "sha256": digest, "bytes": nbytes}
        if digest in seen:
            excluded.append(
                {**base, "reason": "duplicate", "detail": f"same content as {seen[digest]}"}
            )
            continue
        try:
            info = read_image_info(path)
        except ImageReadError as exc:
            excluded.append({**base, "reason": exc.reason, "detail": exc.detail})
            continue
        except Exception as exc:  # a malformed file must not stop the others
            detail = f"cannot decode image ({type(exc).__name__}: {str(exc)[:200]})"
            excluded.append({**base, "reason": "unreadable", "detail": detail})
            continue
        name = PhotoId(rel).name
        if name in names:
            detail = f"same name as {names[name]} but for the suffix"
            excluded.append({**base, "reason": "same_name", "detail": detail})
            continue
        seen[digest] = rel
        names[name] = rel
        rows.append({**base, **info.as_row()})

    cameras = collections.Counter(
        (r["camera_make"], r["camera_model"]) for r in rows if r["camera_make"] or r["camera_model"]
    )
    camera: tuple[str | None, str | None] = (None, None)
    if cameras:
        camera = cameras.most_common(1)[0][0]
        kept = []
        for r in rows:
            cam = (r["camera_make"], r["camera_model"])
            if any(cam) and cam != camera:
                excluded.append(
                    {
                        "file": r["file"],
                        "sha256": r["sha256"],
                        "bytes": r["bytes"],
                        "reason": "different_camera",
                        "detail": f"camera {cam[0]} {cam[1]}, "
                        f"flight camera is {camera[0]} {camera[1]}",
                    }
                )
            else:
                kept.append(r)
        rows = kept
    catalogue = pd.DataFrame(rows)
    if not rows:
        catalogue = pd.DataFrame(columns=["file", "sha256", "bytes", "has_gps"])
    else:
        catalogue["capture_time"] = pd.to_datetime(catalogue["capture_time"])
    return CatalogueResult(
        catalogue=catalogue.reset_index(drop=True),
        excluded=pd.DataFrame(excluded, columns=EXCLUDED_COLUMNS)
        .sort_values("file")
        .reset_index(drop=True),
        camera=camera,
    )


def copy_verified(upload: Upload, rel: str, dst: Path) -> str:
    """Copy one upload file to ``dst`` (read-only) without following links; return its
    sha256, checked against the one the upload was accepted with.

    Raises
    ------
    IngestError
        The file became a link or special file, or its content changed, after the upload
        was accepted: the landing zone changed under the run.
    OSError
        The file cannot be read (the caller records it as unreadable).
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    h = hashlib.sha256()
    try:
        with open_upload_file(upload.path, rel) as (fd, st):
            with os.fdopen(os.dup(fd), "rb") as src, open(dst, "xb") as out:
                while block := src.read(1 << 20):
                    h.update(block)
                    out.write(block)
            os.utime(dst, ns=(st.st_atime_ns, st.st_mtime_ns))
    except UnsafeFileError as exc:
        raise IngestError(
            f"{upload.path}: {exc} since the upload was accepted; the landing zone changed "
            "during the run. Fix the upload and write _READY again."
        ) from None
    os.chmod(dst, 0o444)
    digest = h.hexdigest()
    expected = upload.file_hashes.get(rel)
    if expected and digest != expected:
        raise IngestError(
            f"{upload.path / rel} changed since the upload was accepted (sha256 "
            f"{expected[:12]}... then, {digest[:12]}... now): it is being rewritten. "
            "Write _READY again once the upload is complete; it will be processed again."
        )
    return digest


def _to_rgb8(im: Image.Image) -> Image.Image:
    """8-bit RGB for display; 16-bit and float images are scaled, not clipped."""
    if im.mode.startswith(("I", "F")):
        a = np.asarray(im, dtype=np.float64)
        hi = float(a.max()) or 1.0
        return Image.fromarray((a * (255.0 / hi)).astype(np.uint8)).convert("RGB")
    return im.convert("RGB")


def contact_sheet(
    paths: list[Path], *, thumb_px: int = 160, columns: int = 6, limit: int = 24
) -> Image.Image:
    """A grid of thumbnails (at most ``limit``, spread over the flight)."""
    if len(paths) > limit:
        step = len(paths) / limit
        paths = [paths[int(i * step)] for i in range(limit)]
    thumbs = []
    for p in paths:
        with Image.open(p) as im:
            im.draft("RGB", (thumb_px * 2, thumb_px * 2))
            im = _to_rgb8(ImageOps.exif_transpose(im))
            im.thumbnail((thumb_px, thumb_px))
            thumbs.append(im)
    cols = max(1, min(columns, len(thumbs)))
    rows = max(1, -(-len(thumbs) // cols))
    sheet = Image.new("RGB", (cols * thumb_px, rows * thumb_px), (32, 32, 32))
    for i, t in enumerate(thumbs):
        x = (i % cols) * thumb_px + (thumb_px - t.width) // 2
        y = (i // cols) * thumb_px + (thumb_px - t.height) // 2
        sheet.paste(t, (x, y))
    return sheet
