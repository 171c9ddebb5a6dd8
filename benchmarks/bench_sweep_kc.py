"""Benchmark: K_c sweep of corrected paper 000 Eq. (40) against python-control.

Run from the repository root:

    python benchmarks/bench_sweep_kc.py [--points 1000000] [--control-points 2000]

levtune side: sweep_eq40 over 10^6 K_c values (poles, zeros, damping/frequency classification,
stability), best of --repeat runs. python-control side: control.tf(num, den).poles() per point on a
subsample, scaled to points per second. Both measured in the same run; prints the ratio.
Goals: >= 2e6 points/s and >= 500x python-control. No asserts (timing goals are not tests).

As-run model (c) of configs/rickwaertz2021.toml, as ``levtune sweep-kc`` computes it, the whole
``Sweeper.rows`` call (the Eq. 40 columns included): at held timing the characteristic polynomial
is affine in K_PID, and one compiled pass (loop.roots.affine_path) takes every row along the K_c
path: its 9 roots (Newton from each root's extrapolated path, Aberth-Ehrlich where that does not
settle, eigenvalues at the start of every segment of loop.roots.SEGMENT rows), z and s in their
canonical order, the least-damped mode and the Routh verdict; --as-run-points rows. Goal: >= 1e6
rows/s; measured on the development machine (2 cores shared with other work) 2.0e6 rows/s with 2
threads at load average 1.7 (1.3e6 with LEVTUNE_THREADS=1; 1.2e6 at load average 2.8, where other
work held a core), about 800x python-control; before the compiled pass (numpy steps, roots along
the path in C) 5.1e5 rows/s at load average 1.7 and 3.6-3.8e5 at 2.8. Baseline: python-control's tf(1, char).poles() per row (the roots alone, no ordering, mode
or verdict) on --control-points rows. And --retune (T_V, T_N per row, --retune-points rows, the
engine batch, poles by eigenvalues).

Threads: OPENBLAS/OMP/MKL_NUM_THREADS are set to 1 and OMP_WAIT_POLICY to PASSIVE below, as
levtune.cli.main sets them (BLAS threads only add synchronisation on levtune's small matrices;
OpenMP threads sleep between the kernels' parallel regions). The compiled kernels take their
threads from levtune.compiled.threads instead, as in the CLI: $LEVTUNE_THREADS, else one per CPU
(an OpenMP num_threads clause, which OMP_NUM_THREADS does not override); the numbers do not
depend on it. The machine's load average is printed with the figures: on a machine shared with
other work the as-run figure follows the cores it gets.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")  # as levtune.cli.main does: measure what the CLI runs
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as levtune.cli.main does too

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from levtune.synthesis.oscillator_pid import eq40_polynomials, oscillator_pid  # noqa: E402
from levtune.plant.hybrid import HybridCircuit, hybrid_k_i, hybrid_k_x  # noqa: E402
from levtune.synthesis.kc_sweep import sweep_eq40  # noqa: E402

PAPER = HybridCircuit(remanence=0.87, relative_permeability=1.04, thickness=1e-3,
                      pole_area=4e-4, turns=140)
MASS, GAP, RATIO, KC_DESIGN = 5.3, 1.1e-3, 9.0, 3.5


def _best_of(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10**6)
    parser.add_argument("--control-points", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--as-run-points", type=int, default=10**5)
    parser.add_argument("--retune-points", type=int, default=20000)
    args = parser.parse_args(argv)

    k_i = float(hybrid_k_i(PAPER, 0.0, GAP))
    k_x = float(hybrid_k_x(PAPER, 0.0, GAP))
    design = oscillator_pid(MASS, k_i, k_x, KC_DESIGN, RATIO)
    held = dict(tv_held=float(design.tv), tn_held=float(design.tn))
    kc = np.linspace(1.5, 10.0, args.points)

    figures = {}
    for label, timing in (("held", held), ("retuned", {})):
        sweep_eq40(MASS, k_i, k_x, kc[:1000], RATIO, **timing)  # warm-up
        t, table = _best_of(lambda: sweep_eq40(MASS, k_i, k_x, kc, RATIO, **timing), args.repeat)
        figures[label] = args.points / t
        print(f"eq40 rows ({label} timing): {args.points:.0e} K_c in {t * 1e3:.0f} ms = "
              f"{figures[label]:.2e} points/s  [{int(table.stable.sum())} stable, "
              f"{int(table.all_real.sum())} all-real]")

    import control  # noqa: E402  (import cost not counted)

    sub = kc[:: max(1, args.points // args.control_points)][: args.control_points]
    num, den = eq40_polynomials(MASS, k_i, k_x, sweep_eq40(MASS, k_i, k_x, sub, RATIO, **held).k_pid,
                                held["tn_held"], held["tv_held"])

    def run_control():
        return [control.tf(n, d).poles() for n, d in zip(num, den)]

    control.tf(num[0], den[0]).poles()  # warm-up
    t_ctrl, ref = _best_of(run_control, max(1, args.repeat // 2))
    ctrl_rate = sub.size / t_ctrl
    ours = sweep_eq40(MASS, k_i, k_x, sub, RATIO, **held).poles
    worst = max(np.max(np.min(np.abs(o[:, None] - np.asarray(r)[None, :]), axis=1) / np.abs(o))
                for o, r in zip(ours, ref))
    print(f"python-control (tf + poles() per point, {sub.size} points): {ctrl_rate:.2e} points/s"
          f"  [max rel. pole difference {worst:.1e}]")
    for label, rate in figures.items():
        print(f"eq40 rows ({label}): {rate:.2e} points/s; python-control: {ctrl_rate:.2e} "
              f"points/s; ratio {rate / ctrl_rate:.0f}x  (goals: 2e6 points/s, 500x)")
    as_run(args)
    return 0


def as_run(args) -> None:
    """Rows per second of the as-run columns of levtune sweep-kc (model (c), 9 states here)."""
    from levtune import compiled
    from levtune.config import load_config
    from levtune.loop import roots
    from levtune.pipeline.run import design as run_design
    from levtune.report.sweep import Sweeper

    d = run_design(load_config(Path(__file__).resolve().parents[1] / "configs" / "rickwaertz2021.toml"))
    held, retuned = Sweeper(d), Sweeper(d, retune=True)
    kc = np.linspace(1.5, 10.0, args.as_run_points)
    held.rows(kc[:100])  # warm-up, builds the model and the kernels
    t, rows = _best_of(lambda: held.rows(kc), args.repeat)
    n = rows.poles_as_run.shape[1]
    threads = compiled.threads(kc.size // roots.SEGMENT + 1)
    kernel = "one compiled pass (loop.roots.affine_path)" if roots._library() else "numpy (no C compiler)"
    rate = kc.size / t
    print(f"as-run rows (held timing ... the characteristic polynomial affine in K_PID, {kernel}: its {n} "
          f"poles along the K_c path, z and s in order, least-damped mode, Routh verdict; + Eq. 40): "
          f"{kc.size:.0e} K_c in {t * 1e3:.0f} ms = {rate:.2e} rows/s  [{int(rows.stable_as_run.sum())} "
          f"stable as run; {threads} thread(s); load average {_load()}] (goal 1e6 rows/s)")

    import control  # noqa: E402  (import cost not counted)

    a, b = held._affine_in_k_pid()
    sub = held.eq40(kc[:: max(1, kc.size // args.control_points)][: args.control_points]).k_pid
    chars = a[None, :] + b[None, :] * sub[:, None]
    control.tf([1.0], chars[0]).poles()  # warm-up
    t_ctrl, _ = _best_of(lambda: [control.tf([1.0], c).poles() for c in chars], max(1, args.repeat // 2))
    ctrl_rate = sub.size / t_ctrl
    print(f"python-control (tf(1, char).poles() per as-run row, the roots alone, {sub.size} rows): "
          f"{ctrl_rate:.2e} rows/s; as-run rows {rate:.2e} rows/s; ratio {rate / ctrl_rate:.0f}x")
    sub = np.linspace(2.3, 8.0, args.retune_points)
    t, rows = _best_of(lambda: retuned.rows(sub), 1)
    print(f"as-run rows (--retune, the same engine batch with T_V, T_N per row): {sub.size} K_c in "
          f"{t * 1e3:.0f} ms = {sub.size / t:.2e} rows/s")


def _load() -> str:
    """The 1-, 5- and 15-minute load averages (the cores other work takes)."""
    try:
        return "{:.2f}, {:.2f}, {:.2f}".format(*os.getloadavg())
    except OSError:
        return "unknown"


if __name__ == "__main__":
    raise SystemExit(main())
