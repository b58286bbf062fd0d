"""Domain errors of the dense-reconstruction stage."""

from __future__ import annotations

__all__ = ["DenseError"]


class DenseError(ValueError):
    """The sparse model or the images do not give a usable dense cloud; says why and what to do."""
