"""Native libraries of the wheels the package loads together must not clash."""

import subprocess
import sys


def test_png_write_after_importing_reconstruction_first(tmp_path):
    # A fresh interpreter whose first import is the reconstruction package (pycolmap),
    # then an OpenCV PNG write: this aborted (SIGABRT in deflateEnd) until the package
    # loaded Python's zlib before pycolmap's bundled copy.
    out = tmp_path / "x.png"
    code = (
        "import sys, bridge_pipeline.reconstruction, cv2, numpy as np; "
        f"sys.exit(0 if cv2.imwrite({str(out)!r}, np.zeros((64, 64), np.uint8)) else 3)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.stat().st_size > 0
