"""Worker processes for the stages that spread photos over the cores."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from typing import Any

__all__ = ["RELEASE_MEMORY_ENV", "keep_freed_memory", "n_workers", "one_thread_per_process"]

_LIMIT: Any = None

# Set to 1 to let workers hand freed memory back to the system after every photo (the
# C library's default; slower, see keep_freed_memory).
RELEASE_MEMORY_ENV = "BRIDGE_PIPELINE_WORKER_RELEASE_MEMORY"

# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4


def n_workers(workers: int | None, n_jobs: int) -> int:
    """How many processes to start: ``workers`` (default the cores, at most 4), never more
    than there are jobs, at least 1."""
    if workers is None:
        workers = min(os.cpu_count() or 1, 4)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    return max(1, min(workers, n_jobs))


def one_thread_per_process() -> None:
    """In a worker: one OpenCV and one BLAS thread, so the processes, not their threads,
    use the cores (threadpoolctl comes with scikit-learn); freed memory is kept for the
    next photo (:func:`keep_freed_memory`) unless ``BRIDGE_PIPELINE_WORKER_RELEASE_MEMORY=1``."""
    import cv2
    from threadpoolctl import threadpool_limits

    global _LIMIT
    cv2.setNumThreads(1)
    _LIMIT = threadpool_limits(1)  # kept: the limit lasts while the object lives
    if os.environ.get(RELEASE_MEMORY_ENV, "").strip() not in ("1", "true", "yes"):
        keep_freed_memory()


def keep_freed_memory() -> bool:
    """Keep memory that this process frees for its next allocations (glibc only).

    A worker allocates the same few dozen full-size arrays for every photo (a 12 MP float
    map is 50 MB). glibc serves blocks that large with ``mmap`` and unmaps them when they
    are freed, so each photo maps them afresh and the kernel zero-fills every page on
    first touch: about 30,000 page faults per 12 MP photo, and on a virtual machine whose
    host is reclaiming memory, seconds of system time. With ``mmap`` off for large blocks
    and no trimming of the heap, freed blocks are reused by the next photo with no fault.
    The cost is that the process keeps its peak memory until it exits, which a worker
    that lives for one stage does anyway.

    Returns
    -------
    bool
        True when the allocator took the settings; False on other C libraries (musl,
        macOS, Windows), where nothing changes.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, 2**31 - 1))
