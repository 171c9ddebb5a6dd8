"""Whole-process wall time of `levtune frf` against one `levtune design` of the same config.

Goal: `levtune frf configs/rickwaertz2021.toml MEASURED.csv --what sensitivity` <= 2x
`levtune design configs/rickwaertz2021.toml`, both measured in this run (interleaved repetitions,
medians; the load average is printed, the machines being shared and noisy). MEASURED.csv is the
model's own sensitivity at --points log-spaced frequencies from 0.5 Hz to 450 Hz, written by
levtune's canonical writer (commissioning.frf_data.write_frf). --what loop, plant or
current-loop measures those instead (the loop gain adds the margins read from the samples).

The commands run this checkout's levtune (its src/ first on PYTHONPATH).

    python benchmarks/bench_frf.py [--repeat 15] [--points 400] [--what sensitivity]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from wholeprocess import median_walls, source_environment

ROOT = Path(__file__).resolve().parents[1]
PAPER_CONFIG = ROOT / "configs" / "rickwaertz2021.toml"
GOAL = 2.0
"""`levtune frf` over one `levtune design`, whole process."""


def measurement(path: Path, what: str, points: int) -> None:
    """The model's own response ``what`` at ``points`` frequencies, as levtune writes it."""
    sys.path.insert(0, str(ROOT / "src"))
    import numpy as np

    from levtune.commissioning.frf import model_response
    from levtune.commissioning.frf_data import write_frf
    from levtune.config import load_config
    from levtune.pipeline.run import design

    model = model_response(design(load_config(PAPER_CONFIG), reference_models=False), what)
    f = np.geomspace(0.5, min(450.0, 0.9 * model.nyquist_hz), points)
    write_frf(path, f, model.evaluate(2 * np.pi * f), np.full(points, 0.9))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--points", type=int, default=400)
    parser.add_argument("--what", default="sensitivity", choices=("sensitivity", "loop", "plant", "current-loop"))
    args = parser.parse_args()
    env = source_environment()
    with tempfile.TemporaryDirectory() as folder:
        measured = Path(folder) / "measured.csv"
        measurement(measured, args.what, args.points)
        commands = {
            "levtune design": [sys.executable, "-m", "levtune", "design", str(PAPER_CONFIG)],
            "levtune frf": [sys.executable, "-m", "levtune", "frf", str(PAPER_CONFIG), str(measured),
                            "--what", args.what],
        }
        medians = median_walls(commands, args.repeat, env)
    design_s = medians["levtune design"]
    frf_s = medians["levtune frf"]
    ratio = frf_s / design_s
    print(f"levtune design: {design_s * 1e3:.0f} ms (median of {args.repeat})")
    print(f"levtune frf --what {args.what} ({args.points} points): {frf_s * 1e3:.0f} ms = {ratio:.2f}x design "
          f"({'meets' if ratio <= GOAL else 'MISSES'} the goal of <= {GOAL:g}x)")


if __name__ == "__main__":
    main()
