"""Benchmark: a 16-point schedule analysed with its midpoints against one ``levtune design``.

Run from the repository root:

    python benchmarks/bench_schedule.py [--points 16] [--repeat 5]

Times, as a user runs them (whole process: interpreter start, imports, the work), ``python -m
levtune design configs/rickwaertz2021.toml`` and ``python -m levtune schedule CONFIG --no-simulate
--json`` on configs/rickwaertz2021-scheduled.toml with ``points`` set to --points (16
breakpoints, 15 midpoints: the designs, the frozen analysis of the 31 points in one batch, and the
fixed controllers over them, 17 x 31 loops in a second batch). Then, in this process, the
analysis alone (``schedule.analysis.analyse_schedule``) against ``pipeline.run.design``. Prints the
best and median of --repeat runs and the ratios. Goal: the schedule within 2x one design
(whole process). No asserts (timing goals are not tests).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL = 2.0


def wall(args: list[str], repeat: int) -> list[float]:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "levtune", *args], capture_output=True, text=True, env=env)
        times.append(time.perf_counter() - start)
        if done.returncode != 0:
            raise SystemExit(f"levtune {' '.join(args)} failed: {done.stderr}")
    return times


def in_process(fn, repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=16)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT / "src"))
    from levtune.config import parse_config
    from levtune.pipeline.run import design
    from levtune.schedule.analysis import analyse_schedule

    text = (ROOT / "configs" / "rickwaertz2021-scheduled.toml").read_text(encoding="utf-8")
    text = text.replace("points = 11 ", f"points = {args.points} ", 1)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "scheduled.toml"
        path.write_text(text, encoding="utf-8")
        d = wall(["design", str(ROOT / "configs" / "rickwaertz2021.toml")], args.repeat)
        s = wall(["schedule", str(path), "--no-simulate", "--json"], args.repeat)
    config = parse_config(text)
    paper = parse_config((ROOT / "configs" / "rickwaertz2021.toml").read_text(encoding="utf-8"))
    analyse_schedule(config)  # warm: imports, the first design's caches
    a = in_process(lambda: analyse_schedule(config), args.repeat)
    b = in_process(lambda: design(paper), args.repeat)
    points = 2 * args.points - 1
    print(f"whole process, best / median of {args.repeat}:")
    print(f"  levtune design                         {min(d):.3f} s / {statistics.median(d):.3f} s")
    print(f"  levtune schedule --no-simulate ({args.points} + {args.points - 1} points) "
          f"{min(s):.3f} s / {statistics.median(s):.3f} s")
    ratio = min(s) / min(d)
    print(f"  ratio {ratio:.2f}x (goal <= {GOAL:g}x): {'met' if ratio <= GOAL else 'NOT met'}")
    print("in process, best:")
    print(f"  design()            {min(b) * 1e3:.1f} ms")
    print(f"  analyse_schedule()  {min(a) * 1e3:.1f} ms ({points} frozen points, {(args.points + 1) * points} "
          f"fixed-controller loops; ratio {min(a) / min(b):.2f}x)")


if __name__ == "__main__":
    main()
