"""Whole-process wall time of `levtune identify` against one `levtune design` of the same config.

Goal: identifying 5 parameters (k_i, k_x, delay, gap_sensor, inductance) from 500 frequency
points, `levtune identify configs/rickwaertz2021.toml MEASURED.csv --what sensitivity --free
k_i,k_x,delay,gap_sensor,inductance`, takes <= 3x `levtune design configs/rickwaertz2021.toml`,
both measured in this run (interleaved repetitions, medians; the load average is printed, the
machines being shared and noisy). MEASURED.csv is model (c)'s sensitivity with k_i +10 %, k_x
-20 %, 150 us more gap delay, the gap sensor's gain +5 % and L +10 %, at 500 log-spaced
frequencies from 0.5 Hz to 450 Hz (coherence 0.9), written by levtune's canonical writer.
--log times `identify --log` on a logged step of 0.2 s instead (the linear replay of model (c)).

The commands run this checkout's levtune (its src/ first on PYTHONPATH).

    python benchmarks/bench_identify.py [--repeat 11] [--points 500]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from wholeprocess import median_walls, source_environment

ROOT = Path(__file__).resolve().parents[1]
PAPER_CONFIG = ROOT / "configs" / "rickwaertz2021.toml"
GOAL = 3.0
"""`levtune identify` over one `levtune design`, whole process."""
FREE = ("k_i", "k_x", "delay", "gap_sensor", "inductance")
TRUTH = (math.log(1.1), math.log(0.8), 0.15, math.log(1.05), math.log(1.1))
"""The measurement's parameters as identify fits them (ln p/p0; the delay in samples)."""


def measurement(path: Path, points: int) -> None:
    """The perturbed model's sensitivity at ``points`` frequencies, as levtune writes it."""
    sys.path.insert(0, str(ROOT / "src"))
    import numpy as np

    from levtune.commissioning.frf_data import write_frf
    from levtune.commissioning.identify import _model
    from levtune.config import load_config
    from levtune.pipeline.run import design

    d = design(load_config(PAPER_CONFIG), reference_models=False)
    f = np.geomspace(0.5, 450.0, points)
    h = _model(d.loop_parts, FREE, "sensitivity", 2 * np.pi * f)(np.array([TRUTH]))[0]
    write_frf(path, f, h, np.full(points, 0.9))


def step_log(path: Path) -> None:
    """The paper config's logged 0.05 mm step (``levtune simulate --step --csv``)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    subprocess.run([sys.executable, "-m", "levtune", "simulate", str(PAPER_CONFIG), "--step", "0.05 mm", "--csv",
                    str(path)], check=True, env=env, stdout=subprocess.DEVNULL)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=11)
    parser.add_argument("--points", type=int, default=500)
    parser.add_argument("--log", action="store_true", help="time identify --log on a logged step instead")
    args = parser.parse_args()
    env = source_environment()
    with tempfile.TemporaryDirectory() as folder:
        measured = Path(folder) / ("log.csv" if args.log else "measured.csv")
        if args.log:
            step_log(measured)
            what = ["--log", "--free", "k_i,k_x,delay"]
        else:
            measurement(measured, args.points)
            what = ["--what", "sensitivity", "--free", ",".join(FREE)]
        commands = {
            "levtune design": [sys.executable, "-m", "levtune", "design", str(PAPER_CONFIG)],
            "levtune identify": [sys.executable, "-m", "levtune", "identify", str(PAPER_CONFIG), str(measured), *what],
        }
        medians = median_walls(commands, args.repeat, env)
    design_s = medians["levtune design"]
    identify_s = medians["levtune identify"]
    ratio = identify_s / design_s
    print(f"levtune design: {design_s * 1e3:.0f} ms (median of {args.repeat})")
    shown = "--log (a 0.05 mm step, k_i, k_x, delay)" if args.log else f"({len(FREE)} parameters, {args.points} points)"
    print(f"levtune identify {shown}: {identify_s * 1e3:.0f} ms = {ratio:.2f}x design "
          f"({'meets' if ratio <= GOAL else 'MISSES'} the goal of <= {GOAL:g}x)")


if __name__ == "__main__":
    main()
