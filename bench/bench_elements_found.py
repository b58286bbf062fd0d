"""Bench: the element stage on the pipeline's own clouds, scored against the truth.

For each inspection of a store that ``bench/bench_e2e.py`` filled (generated flights, so
the truth is known), runs ``element_labels``' domain entry (:func:`run_elements`, with the
previous inspection's labels for carry-over, as the asset does) on the stored
``georeferenced_cloud`` into a scratch copy of the inspection, and scores
``elements_found``: of the truth elements that carry a defect on that date, the share that
some element the run names is identified with
(:func:`bridge_pipeline.synthetic.evaluate.element_identity`). It measures the element
stage alone, whatever the detector found, in seconds per inspection instead of the whole
graph's minutes. The issue's floor is 1.0 on every flight.

    .venv/bin/python bench/bench_elements_found.py --work /tmp/bench_e2e \\
        --bridges SAMPLE-001,E2E-GIRDER-23,E2E-SLAB-47,E2E-BOX-31

``--work`` is the bench_e2e work folder (``store/`` and ``landing/`` in it); the scratch
inspections go to ``--scratch`` (default ``<work>/elements_found``).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.benchtable import Rows, print_table  # noqa: E402


def _shadow(src: Path, dst: Path) -> Path:
    """``dst``: the inspection ``src`` with every stage linked but element_labels."""
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for stage in src.iterdir():
        if stage.name != "element_labels":
            (dst / stage.name).symlink_to(stage.resolve())
    return dst


def bench_bridge(work: Path, scratch: Path, bridge: str, rows: Rows) -> None:
    from bridge_pipeline.core.layout import ElementsLayout, InspectionLayout, SparseLayout
    from bridge_pipeline.core.store import COMPLETE_MARK, InspectionKey, LocalArtifactStore
    from bridge_pipeline.elements import run_elements
    from bridge_pipeline.synthetic.evaluate import (
        element_identity,
        fit_to_truth,
        load_truth,
        read_record,
        score_inspection,
    )

    store = LocalArtifactStore(work / "store")
    dates = sorted(p.name for p in (work / "store" / bridge).iterdir() if p.name[:1].isdigit())
    prev: Path | None = None
    for date in dates:
        lay = InspectionLayout(store, InspectionKey(bridge, date))
        if not lay.has(ElementsLayout):
            rows.append({"bridge": bridge, "date": date, "error": "no element_labels stored"})
            continue
        sh = _shadow(lay.dir, scratch / bridge / date)
        out = ElementsLayout(sh / ElementsLayout.stage)
        t0 = time.perf_counter()
        res = run_elements(
            lay.cloud,
            lay.sparse,
            out,
            previous_dir=ElementsLayout(prev / ElementsLayout.stage) if prev else None,
            previous_sparse_dir=SparseLayout(prev / SparseLayout.stage) if prev else None,
        )
        secs = time.perf_counter() - t0
        (out.dir / COMPLETE_MARK).write_text("")
        record, truth = read_record(sh), load_truth(work / "landing" / bridge / date)
        fit = fit_to_truth(record, truth)
        f = score_inspection(record, truth, fit).figures
        stored = element_identity(read_record(lay.dir), truth, fit)
        carrying = {d.element_id for d in truth.defects}
        rows.append(
            {
                "bridge": bridge,
                "date": date,
                "with_defects": f["elements_with_defects"],
                "found_stored": round(
                    len(carrying & {v for v in stored.values() if v}) / max(1, len(carrying)), 3
                ),
                "found": f["elements_found"],
                "named": res.summary["element_count"],
                "s": round(secs, 1),
                "missed": " ".join(f["elements_missed"]),
            }
        )
        prev = sh


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, required=True, help="bench_e2e's work folder")
    ap.add_argument("--bridges", required=True, help="comma-separated bridge ids")
    ap.add_argument("--scratch", type=Path, default=None)
    args = ap.parse_args(argv)
    scratch = args.scratch or args.work / "elements_found"
    rows = Rows()
    for bridge in args.bridges.split(","):
        bench_bridge(args.work, scratch, bridge.strip(), rows)
    print()
    print_table(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
