"""Whole-process wall time of the fast commands against `python -c "import numpy"`.

Goals, each as a ratio to the numpy import measured in the same run: `levtune --help` <= 3x,
`levtune design configs/rickwaertz2021.toml` <= 3x, and `levtune design` <= 3x on a copy of that
config with values written as unit strings ("389 uH", "0.87 T", "1.1 mm", "50 us", ...), which
makes levtune read units. Prints medians of interleaved repetitions and the load average (the
machines are shared and noisy: run it twice before drawing conclusions).

The commands run this checkout's levtune (its src/ first on PYTHONPATH). Where
PYTHONDONTWRITEBYTECODE is set and src/ holds no bytecode, every run compiles levtune's modules
while numpy loads its own bytecode; the script says so. --bytecode-cache gives every command a
fresh bytecode cache, written by the warm-up run, as a pip install does.

    python benchmarks/bench_startup.py [--repeat 15] [--bytecode-cache]
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
from pathlib import Path

from wholeprocess import median_walls, source_environment

ROOT = Path(__file__).resolve().parents[1]
PAPER_CONFIG = ROOT / "configs" / "rickwaertz2021.toml"
# (SI text in the paper config, the same value as a unit string): the same design, read by config.units.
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
GOALS = {"levtune --help": 3.0, "levtune design": 3.0, "levtune design (unit strings)": 3.0}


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


def environment(folder: Path, bytecode_cache: bool) -> tuple[dict, str]:
    """The commands' environment (this checkout's src/ first on PYTHONPATH) and a line saying
    where levtune's bytecode comes from."""
    env = source_environment()
    if bytecode_cache:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(folder / "pycache")
        return env, "bytecode: a fresh cache for every module, written by the warm-up run (as installed)"
    cached = Path(importlib.util.cache_from_source(str(ROOT / "src" / "levtune" / "cli.py"))).exists()
    if env.get("PYTHONDONTWRITEBYTECODE") and not cached and not env.get("PYTHONPYCACHEPREFIX"):
        return env, ("bytecode: none for levtune, which is compiled on every run (PYTHONDONTWRITEBYTECODE "
                     "is set; --bytecode-cache measures it as installed)")
    return env, "bytecode: as Python finds it"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--bytecode-cache", action="store_true",
                        help="run every command with a fresh bytecode cache, written by the warm-up run")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        env, bytecode = environment(Path(folder), args.bytecode_cache)
        commands = {
            "import numpy": [sys.executable, "-c", "import numpy"],
            "levtune --help": [sys.executable, "-m", "levtune", "--help"],
            "levtune design": [sys.executable, "-m", "levtune", "design", str(PAPER_CONFIG)],
            "levtune design (unit strings)": [sys.executable, "-m", "levtune", "design",
                                              str(unit_string_config(Path(folder)))],
        }
        print(bytecode)
        medians = median_walls(commands, args.repeat, env)
    base = medians["import numpy"]
    print(f"baseline `python -c \"import numpy\"`: {base * 1e3:.0f} ms (median of {args.repeat})")
    for name, goal in GOALS.items():
        t = medians[name]
        verdict = "meets" if t / base <= goal else "MISSES"
        print(f"{name}: {t * 1e3:.0f} ms = {t / base:.2f}x numpy ({verdict} the goal of <= {goal:g}x)")


if __name__ == "__main__":
    main()
