"""COLMAP's glog writes to stderr only: no log files left in $TMPDIR or /tmp.

pycolmap's default writes every process's messages also to
``<program>.<host>.<user>.log.<LEVEL>.<date>-<time>.<pid>`` files (and ``<program>.<LEVEL>``
links) in ``$TMPDIR``, else ``/tmp``; one set per run piled up there. glog decides at the
process's first message, so the check runs a real pycolmap call in a fresh interpreter.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

# <program>.<host>.<user>.log.<LEVEL>.<date>-<time>.<pid>, and the <program>.<LEVEL> links
# (the program name is empty for ``python -c``, which makes the files hidden ones).
_GLOG_FILE = re.compile(r"\.log\.(INFO|WARNING|ERROR|FATAL)\.\d{8}-\d{6}\.(\d+)$")
_GLOG_LINK = re.compile(r"\.(INFO|WARNING|ERROR|FATAL)$")

_SCRIPT = textwrap.dedent(
    """
    import sys
    from pathlib import Path

    import numpy as np
    import pycolmap
    from PIL import Image

    from bridge_pipeline.reconstruction import colmap
    from bridge_pipeline.reconstruction.config import SparseConfig

    work = Path(sys.argv[1])
    images = work / "images"
    images.mkdir(parents=True)
    rng = np.random.default_rng(0)
    names = []
    for i in range(2):
        pixels = rng.integers(0, 256, (96, 128), dtype=np.uint8)
        Image.fromarray(pixels).save(images / f"{i}.png")
        names.append(f"{i}.png")
    config = SparseConfig(num_threads=1)
    colmap.extract_features(work / "database.db", images, names, config, None)
    db = pycolmap.Database.open(work / "database.db")
    print("cameras", db.num_cameras())
    db.close()
    """
)


def _glog_entries(folder: Path) -> list[str]:
    return sorted(
        p.name for p in folder.iterdir() if _GLOG_FILE.search(p.name) or _GLOG_LINK.search(p.name)
    )


def test_pycolmap_leaves_no_glog_files(tmp_path: Path) -> None:
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    # glog's log folder: $GLOG_log_dir / $GOOGLE_LOG_DIR, else $TEST_TMPDIR, $TMPDIR, $TMP,
    # /tmp. Only TMPDIR is set here, to a folder of this test's own.
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("GLOG_", "GOOGLE_LOG")) and k not in ("TEST_TMPDIR", "TMP")
    }
    env["TMPDIR"] = str(tmpdir)

    proc = subprocess.Popen(
        [sys.executable, "-c", _SCRIPT, str(tmp_path / "work")],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "cameras 1" in out, out

    # The messages are still there, on stderr (the stage's colmap.log, the compute log).
    assert re.search(r"^I\d{8} [\d:.]+ +\d+ feature_extraction\.cc:\d+\]", err, re.M), err
    # ... and nowhere else.
    assert _glog_entries(tmpdir) == []
    leftovers = [
        name
        for name in _glog_entries(Path("/tmp"))
        if (m := _GLOG_FILE.search(name)) and int(m.group(2)) == proc.pid
    ]
    assert leftovers == []
