"""Image files written the way every stage writes its outputs: encoded, then atomically."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from bridge_pipeline.core.atomic import write_bytes_atomic

__all__ = ["write_image_atomic"]


def write_image_atomic(
    path: str | os.PathLike[str], image: np.ndarray, params: Sequence[int] = ()
) -> Path:
    """Encode ``image`` (OpenCV channel order) by the file suffix and write it atomically.

    Parameters
    ----------
    path : path-like
        ``.png``, ``.jpg``, ... : the suffix picks the encoder.
    image : ndarray
    params : sequence of int
        OpenCV ``imencode`` flags, e.g. ``[cv2.IMWRITE_JPEG_QUALITY, 90]``.

    Raises
    ------
    RuntimeError
        When OpenCV cannot encode the image.
    """
    path = Path(path)
    ok, buf = cv2.imencode(path.suffix, image, list(params))
    if not ok:
        raise RuntimeError(f"{path.suffix.lstrip('.').upper()} encoding failed for {path}")
    return write_bytes_atomic(path, buf.tobytes())
