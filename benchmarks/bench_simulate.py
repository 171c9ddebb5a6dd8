"""Benchmark: ``levtune simulate``, all figures from one run.

Run from the repository root:

    python benchmarks/bench_simulate.py [--runs 1000] [--repeat 3] [--engine auto|kernel|numpy]

Prints
- a 10 s lift-off-and-hold of the paper config (50 us current loop, 200 000 samples) as x real
  time, in-process after the imports (best of --repeat), and the whole-process wall time of
  ``levtune simulate configs/rickwaertz2021.toml --lift-off --duration 10 --json`` beside that of
  ``levtune design`` of the same config (goal: simulate <= design + 10 s / 100);
- a Monte Carlo batch of --runs runs of 1 s (a 0.1 mm step on variants from the config's
  [envelope] block, commented out in the config: 0 to 2 kg, 20 to 60 degC, R and L +/- 5 %) as
  simulated seconds per wall-clock second, the variants' plant tables included;
- both against python-control's ``input_output_response`` on the same loop: a discrete-time
  ``nlsys`` at the current-loop rate whose update runs the same float32 controllers and an RK4
  step of ``plant.nonlinear``'s equations (timed on 0.05 s and scaled; for the batch, one run
  repeated, as python-control has no batch axis).

Goals: >= 100x real time in-process, >= 1000 simulated s/s in the batch, >= 50x python-control.
No asserts (timing goals are not tests).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

# as levtune.cli.main does before numpy loads: BLAS threads only spin on levtune's small matrices
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "rickwaertz2021.toml"
ENVELOPE = """
[envelope]
payload = [0.0, 2.0]
temperature = [20.0, 60.0]

[envelope.tolerances]
resistance = 0.05
inductance = 0.05
"""


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def whole_process(args, repeat):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "levtune", *args], check=True, capture_output=True, env=env)
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--engine", default="auto", choices=("auto", "kernel", "numpy"))
    args = parser.parse_args()

    sys.path.insert(0, str(ROOT / "tests"))
    from test_simulate_control import python_control_loop

    from levtune.config import Scenario
    from levtune.pipeline.run import design
    from levtune.simulation import batch, engine, kernel, plant_table, scenarios

    from levtune.config import parse_config

    # the paper config's [envelope] (commented out there): 0 to 2 kg, 20 to 60 degC, R and L +/- 5 %
    text = PAPER.read_text(encoding="utf-8") + ENVELOPE
    config = parse_config(text, file=str(PAPER))
    d = design(config, reference_models=False)
    options = engine.Options(engine=args.engine)
    print(f"engine: {args.engine} (compiled kernel available: {kernel.available()})")

    table = plant_table.design_table(d)
    lift = scenarios.inputs(d, table, Scenario(kind="lift-off", duration=10.0))
    engine.simulate(d, table, scenarios.inputs(d, table, Scenario(kind="lift-off", duration=0.01)), options)  # warm
    single, median = best(lambda: engine.simulate(d, table, lift, options), args.repeat)
    print(f"single run: 10 s lift-off and hold, {lift.samples} samples: {single * 1e3:.1f} ms "
          f"(median {median * 1e3:.1f} ms) = {10.0 / single:.0f}x real time (goal >= 100x)")
    sim_wall = whole_process(["simulate", str(PAPER), "--lift-off", "--duration", "10", "--json"], args.repeat)
    design_wall = whole_process(["design", str(PAPER)], args.repeat)
    print(f"whole process: levtune simulate --lift-off --duration 10: {sim_wall:.3f} s; levtune design: "
          f"{design_wall:.3f} s; goal <= design + 0.1 s = {design_wall + 0.1:.3f} s")

    cpu = time.process_time()
    engine.simulate(d, table, lift, options)
    cpu = time.process_time() - cpu
    print(f"  CPU time of one run: {cpu * 1e3:.1f} ms = {10.0 / cpu:.0f}x real time per CPU second "
          f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")

    step = Scenario(kind="step", step=1e-4, duration=1.0)
    walls = []
    for label in ("first in the process", "again (malloc's heap warm)"):
        start, cpu = time.perf_counter(), time.process_time()
        found = batch.run(d, step, args.runs, seed=1, options=options)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
        walls.append(wall)
        print(f"Monte Carlo, {label}: {args.runs} runs of 1 s ({found.infeasible} infeasible), variants' tables "
              f"included: {wall:.2f} s wall ({found.wall:.2f} s simulating) = {found.simulated / wall:.0f} "
              f"simulated s/s (goal >= 1000); {cpu:.2f} s CPU on {kernel.threads(args.runs)} threads")
    wall = min(walls)

    import control

    loop = python_control_loop(d, 0.05)
    start = time.perf_counter()
    control.input_output_response(*loop)
    pc_wall = time.perf_counter() - start
    pc_rate = 0.05 / pc_wall
    print(f"python-control input_output_response, same loop: {pc_rate:.3f} simulated s/s "
          f"({pc_wall:.2f} s for 0.05 s)")
    print(f"  single run: {10.0 / single / pc_rate:.0f}x python-control (goal >= 50x)")
    print(f"  batch:      {found.simulated / wall / pc_rate:.0f}x python-control (goal >= 50x)")


if __name__ == "__main__":
    main()
