"""Whole-process wall time of the fast commands against `python -c "import numpy"`.

Goals (issue 2, section 7): `levtune --help` <= 3x and `levtune design configs/rickwaertz2021.toml`
<= 5x the numpy import, measured in the same run; the same <= 5x for `levtune design` on a copy
of that config with values written as unit strings ("389 uH", "0.87 T", "1.1 mm", "50 us", ...),
which makes levtune import pint and build its unit registry. Prints medians of interleaved
repetitions (the machines are shared and noisy: run it twice before drawing conclusions).

    python benchmarks/bench_startup.py [--repeat 15]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER_CONFIG = ROOT / "configs" / "rickwaertz2021.toml"
# (SI text in the paper config, the same value as a unit string): same design, through pint.
UNIT_STRINGS = [
    ("mass = 5.3 ", 'mass = "5300 g" '),
    ("gap = 1.1e-3 ", 'gap = "1.1 mm" '),
    ("remanence = 0.87 ", 'remanence = "0.87 T" '),
    ("resistance = 1.064 ", 'resistance = "1.064 ohm" '),
    ("inductance = 389e-6 ", 'inductance = "389 uH" '),
    ("pwm_frequency = 10e3 ", 'pwm_frequency = "10 kHz" '),
    ("sample_time = 50e-6 ", 'sample_time = "50 us" '),
    ("gain = 0.5e-3 ", 'gain = "0.5 mm/(A*s)" '),
]
GOALS = {"levtune --help": 3.0, "levtune design": 5.0, "levtune design (unit strings)": 5.0}


def unit_string_config(folder: Path) -> Path:
    """A copy of the paper config with some values rewritten as unit strings."""
    text = PAPER_CONFIG.read_text(encoding="utf-8")
    for old, new in UNIT_STRINGS:
        if old not in text:
            raise SystemExit(f"{PAPER_CONFIG} no longer contains {old!r}: update UNIT_STRINGS")
        text = text.replace(old, new, 1)
    path = folder / "rickwaertz2021-units.toml"
    path.write_text(text, encoding="utf-8")
    return path


def wall(argv) -> float:
    start = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        commands = {
            "import numpy": [sys.executable, "-c", "import numpy"],
            "levtune --help": [sys.executable, "-m", "levtune", "--help"],
            "levtune design": [sys.executable, "-m", "levtune", "design", str(PAPER_CONFIG)],
            "levtune design (unit strings)": [sys.executable, "-m", "levtune", "design",
                                              str(unit_string_config(Path(folder)))],
        }
        for argv in commands.values():  # warm the file cache (and fail early on a bad config)
            wall(argv)
        times = {name: [] for name in commands}
        for _ in range(args.repeat):
            for name, argv in commands.items():
                times[name].append(wall(argv))
    base = statistics.median(times["import numpy"])
    print(f"baseline `python -c \"import numpy\"`: {base * 1e3:.0f} ms (median of {args.repeat})")
    for name, goal in GOALS.items():
        t = statistics.median(times[name])
        verdict = "meets" if t / base <= goal else "MISSES"
        print(f"{name}: {t * 1e3:.0f} ms = {t / base:.2f}x numpy ({verdict} the goal of <= {goal:g}x)")


if __name__ == "__main__":
    main()
