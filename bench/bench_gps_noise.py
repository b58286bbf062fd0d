"""Benchmark: scale error of a GPS-only georeference, independent vs correlated GPS errors.

The sparse stage scales a model from its photos' GPS fixes. How well depends on the
flight's shape and on how the receiver errs, and one flight is one draw of its errors, so
this bench repeats the georeferencing fit (``fit_control``, as the stage calls it, 7
degrees of freedom) on many draws of GPS error for the same true camera centres, with
the errors taken as independent (weighted least squares) and as correlated along the
flight (generalised least squares under ``GpsNoiseConfig``), side by side on the same
draws. The camera model is exact here: what is measured is the GPS's share of the scale
error (the sparse bench measures the whole stage on one draw).

Flights: the default sample's 30 photos and a 60-photo flight of the same bridge (true
centres and capture order from ``bridge_pipeline.synthetic.plan_shots``), and a corridor:
30 photos out along one side of a 60 m bridge and back along the other, in order.
Error models (per axis, horizontal / vertical): a bias for the flight (1.2 / 2.5 m; the
fit absorbs it), a random walk over the fixes (``drift``) and independent noise
(``white``), plus 1.2 / 2.0 m more under the deck where the flight plan says so (the
sample's model); ``sample draw`` is the error the default sample actually recorded.

    .venv/bin/python bench/bench_gps_noise.py [--draws 200] [--seed 0] [--json rows.json]

A few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchtable import Rows, print_table  # noqa: E402

from bridge_pipeline.reconstruction.config import GpsNoiseConfig  # noqa: E402
from bridge_pipeline.reconstruction.georef import fit_control  # noqa: E402
from bridge_pipeline.reconstruction.gpsnoise import GpsCovariance  # noqa: E402
from bridge_pipeline.synthetic import plan_shots, sample_config  # noqa: E402

# (label, drift h, drift v, white h, white v) in metres
ERROR_MODELS = [
    ("as the synthetic flights (drift 0.12 / 0.25, white 0.3 / 0.6)", 0.12, 0.25, 0.3, 0.6),
    ("no wander (white 0.3 / 0.6)", 0.0, 0.0, 0.3, 0.6),
    ("more wander (drift 0.25 / 0.5, white 0.2 / 0.4)", 0.25, 0.5, 0.2, 0.4),
    ("less wander (drift 0.05 / 0.1, white 0.5 / 1.0)", 0.05, 0.1, 0.5, 1.0),
]
BIAS = np.array([1.2, 1.2, 2.5])
UNDER_DECK = np.array([1.2, 1.2, 2.0])


def sample_flight(n_images: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    shots = sorted(plan_shots(sample_config(n_images=n_images)), key=lambda s: s.time_s)
    centres = np.array([s.centre_world for s in shots])
    under = np.array([s.under_deck for s in shots])
    recorded = np.array([s.gps_error_world_m for s in shots])
    return centres, under, recorded


def corridor() -> tuple[np.ndarray, np.ndarray, None]:
    x = np.linspace(-30, 30, 15)
    out = np.column_stack([x, np.full(15, -6.0), np.full(15, 6.0)])
    back = np.column_stack([x[::-1], np.full(15, 6.0), np.full(15, 6.0)])
    return np.vstack([out, back]), np.zeros(30, dtype=bool), None


def draw(rng, n, under, drift_h, drift_v, white_h, white_v) -> np.ndarray:
    walk = np.cumsum(rng.normal(0, [drift_h, drift_h, drift_v], size=(n, 3)), axis=0)
    white = rng.normal(0, [white_h, white_h, white_v], size=(n, 3))
    white[under] += rng.normal(0, UNDER_DECK, size=(int(under.sum()), 3))
    return rng.normal(0, BIAS) + walk + white


def scale_errors(centres: np.ndarray, errors: list[np.ndarray]) -> dict[str, np.ndarray]:
    n = len(centres)
    noise = GpsNoiseConfig()
    cov = GpsCovariance.for_flight(np.arange(1, n + 1), noise)
    none = np.zeros((0, 3))
    out: dict[str, list[float]] = {"independent": [], "correlated": []}
    for e in errors:
        gps = centres + e
        for label, c in (("independent", None), ("correlated", cov)):
            fit = fit_control(centres, gps, none, none, gps_covariance=c)
            out[label].append(100 * abs(fit.local_from_sfm.scale - 1.0))
    return {k: np.array(v) for k, v in out.items()}


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--draws", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    flights = {
        "sample, 30 photos": sample_flight(30),
        "sample bridge, 60 photos": sample_flight(60),
        "corridor out and back, 30 photos": corridor(),
    }
    rows: list[dict] = Rows()
    for fname, (centres, under, recorded) in flights.items():
        n = len(centres)
        if recorded is not None and fname.startswith("sample,"):
            errs = scale_errors(centres, [recorded])
            rows.append(
                {
                    "flight": fname,
                    "gps errors": "sample draw (the one the default sample recorded)",
                    "independent median %": errs["independent"][0],
                    "correlated median %": errs["correlated"][0],
                }
            )
        for label, *params in ERROR_MODELS:
            rng = np.random.default_rng(args.seed)
            errs = scale_errors(centres, [draw(rng, n, under, *params) for _ in range(args.draws)])
            row = {"flight": fname, "gps errors": label}
            for k, v in errs.items():
                row[f"{k} median %"] = float(np.median(v))
                row[f"{k} p90 %"] = float(np.percentile(v, 90))
                row[f"{k} <= 1 %"] = f"{100 * np.mean(v <= 1.0):.0f} %"
            rows.append(row)
        print(f"... {fname} done", flush=True)
    print_table(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
