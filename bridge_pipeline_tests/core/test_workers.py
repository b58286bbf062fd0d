"""Worker-process helpers: how many workers, and the allocator setting they run with."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from bridge_pipeline.core import workers

# A child process that allocates, touches and frees a 64 MB array twice and reports the
# page faults of the second round (a fresh process, so nothing else has set mallopt;
# NumPy's transparent huge pages off, so that a fault is one 4 KiB page).
_CHILD = """
import json, resource, sys
import numpy as np
from bridge_pipeline.core import workers
kept = workers.keep_freed_memory() if sys.argv[1] == "keep" else None
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
def touch():
    a = np.empty(64 * 2**20, np.uint8)
    a[::4096] = 1
    del a
touch()
f0 = faults()
touch()
print(json.dumps({"kept": kept, "faults": faults() - f0}))
"""


def _second_round_faults(mode: str) -> dict:
    env = {**os.environ, "NUMPY_MADVISE_HUGEPAGE": "0"}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, mode], capture_output=True, text=True, check=True, env=env
    )
    return json.loads(out.stdout)


def test_n_workers_bounds():
    assert workers.n_workers(None, 1) == 1
    assert workers.n_workers(8, 3) == 3
    assert workers.n_workers(2, 10) == 2
    with pytest.raises(ValueError, match="workers must be >= 1"):
        workers.n_workers(0, 4)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_keep_freed_memory_reuses_pages():
    """16,384 pages are faulted in again by default; with the setting, almost none."""
    default = _second_round_faults("default")
    kept = _second_round_faults("keep")
    assert default["faults"] > 10_000, default
    assert kept["kept"] is True
    assert kept["faults"] < 1_000, kept


def test_worker_init_honours_release_env(monkeypatch):
    import cv2

    calls = []
    monkeypatch.setattr(workers, "keep_freed_memory", lambda: calls.append(1) or True)
    threads = cv2.getNumThreads()
    try:
        monkeypatch.setenv(workers.RELEASE_MEMORY_ENV, "1")
        workers.one_thread_per_process()
        assert calls == []
        monkeypatch.delenv(workers.RELEASE_MEMORY_ENV)
        workers.one_thread_per_process()
        assert calls == [1]
    finally:  # this is the test process, not a worker: undo the thread limits
        cv2.setNumThreads(threads)
        if workers._LIMIT is not None:
            workers._LIMIT.restore_original_limits()
            workers._LIMIT = None
