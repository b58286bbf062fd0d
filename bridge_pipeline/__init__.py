"""bridge_pipeline: UAV photos of a concrete bridge to an element-wise, georeferenced
record of its damage.

The package splits into pure domain stages (``core``, ``images``, ``synthetic``,
``defects``, ...), which never import dagster, and the orchestration layer
(``orchestration`` and ``definitions``), which wraps them as partitioned assets.
"""

# pycolmap's wheel bundles its own zlib; when it is loaded before the interpreter's zlib
# module, OpenCV's PNG writer later frees memory with the wrong zlib and the process
# aborts ("free(): invalid pointer" in deflateEnd). Loading zlib first avoids it.
import zlib  # noqa: F401

__version__ = "0.1.0"
