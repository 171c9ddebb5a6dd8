"""Whole-process timings for the benchmarks: commands run as a user runs them, each in a fresh
interpreter, interleaved so that a change of load weighs on all of them alike."""

from __future__ import annotations

import os
import statistics
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def source_environment() -> dict:
    """This process's environment with the checkout's src/ first on PYTHONPATH."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    return env


def wall(argv, env=None) -> float:
    """Seconds of wall clock for one run of ``argv``, its output discarded; a failure stops."""
    start = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True, env=env)
    return time.perf_counter() - start


def median_walls(commands: dict[str, list], repeat: int, env) -> dict[str, float]:
    """The median wall clock of each command over ``repeat`` rounds, each round running every
    command once after a warm-up run of each (the file cache, any bytecode, an early failure),
    and the 1-minute load average's range over the rounds printed."""
    for argv in commands.values():
        wall(argv, env)
    times: dict[str, list[float]] = {name: [] for name in commands}
    load = [os.getloadavg()[0]]
    for _ in range(repeat):
        for name, argv in commands.items():
            times[name].append(wall(argv, env))
        load.append(os.getloadavg()[0])
    print(f"load average (1 min) during the run: {min(load):.2f} to {max(load):.2f} on {os.cpu_count()} CPUs")
    return {name: statistics.median(t) for name, t in times.items()}
