"""Whole-process wall time of the fast commands against `python -c "import numpy"`.

Goals (issue 2, section 7): `levtune --help` <= 3x and `levtune design configs/rickwaertz2021.toml`
<= 5x the numpy import, measured in the same run. Prints medians of interleaved repetitions
(the machines are shared and noisy: run it twice before drawing conclusions).

    python benchmarks/bench_startup.py [--repeat 15]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {
    "import numpy": [sys.executable, "-c", "import numpy"],
    "levtune --help": [sys.executable, "-m", "levtune", "--help"],
    "levtune design": [sys.executable, "-m", "levtune", "design", str(ROOT / "configs" / "rickwaertz2021.toml")],
}
GOALS = {"levtune --help": 3.0, "levtune design": 5.0}


def wall(argv) -> float:
    start = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    for argv in COMMANDS.values():  # warm the file cache
        wall(argv)
    times = {name: [] for name in COMMANDS}
    for _ in range(args.repeat):
        for name, argv in COMMANDS.items():
            times[name].append(wall(argv))
    base = statistics.median(times["import numpy"])
    print(f"baseline `python -c \"import numpy\"`: {base * 1e3:.0f} ms (median of {args.repeat})")
    for name, goal in GOALS.items():
        t = statistics.median(times[name])
        verdict = "meets" if t / base <= goal else "MISSES"
        print(f"{name}: {t * 1e3:.0f} ms = {t / base:.2f}x numpy ({verdict} the goal of <= {goal:g}x)")


if __name__ == "__main__":
    main()
