"""Speed and memory of the batch engine (loop.batch) on the paper config's as-run loop, with the
controller varying along the batch: random controllers (K_PID, T_N, T_V, N, the current PI, the
zero-current gain) x random plants (mass, k_i, k_x, L0, R), each figure with its baseline measured
in the same run.

Goals: stability verdicts >= 10^6 loops/s with the gap loop's gains varying (baseline: the
closed-loop eigenvalues of the same loops; printed also with the current PI varying, which gives
every pair its own lifted inner loop); full as-run analysis (phase, gain and delay margins, Ms, disk margin) >= 50 000 loops/s
(baseline: python-control's feedback, stability_margins and frequency response for Ms on a few
loops); peak memory flat in the batch size (the peak RSS of 10^5 and 10^6 verdicts, each in a
fresh process). Prints medians of --repeat runs (the machines are shared and noisy).

    python benchmarks/bench_engine.py [--repeat 3] [--controllers 1000] [--plants 1000]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")  # as levtune.cli.main does

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER_CONFIG = ROOT / "configs" / "rickwaertz2021.toml"
GOALS = {"verdicts": 1e6, "full analysis": 5e4}


def paper_loop():
    from levtune.config import load_config
    from levtune.pipeline.run import design

    return design(load_config(PAPER_CONFIG), reference_models=False).loop_parts


def controllers(loop, n: int, rng, spread=0.3, current_loop=True):
    """n controllers drawn around the design (1-D arrays of every tunable gain; the current PI's
    too with ``current_loop``, which puts a lifted inner loop in every pair)."""
    g = loop.cascade

    def draw(v):
        return v * rng.uniform(1 - spread, 1 + spread, n)

    zc = draw(g.zero_current_gain)
    gains = replace(g, k_pid=draw(g.k_pid), tn=draw(g.tn), tv=draw(g.tv), filter_n=draw(g.filter_n),
                    zero_current_gain=zc)
    if current_loop:
        gains = replace(gains, current_kp=draw(g.current_kp), current_tn=draw(g.current_tn))
    return replace(loop, cascade=gains, zero_current_gain=zc)


def plants(loop, n: int, rng, spread=0.1):
    from levtune.loop.batch import PlantBatch

    f = rng.uniform(1 - spread, 1 + spread, (5, n))
    return PlantBatch(loop.mass * f[0], loop.k_i * f[1], loop.k_x * f[2], loop.inductance * f[3],
                      loop.resistance * f[4])


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def eigen_verdicts(loop, p):
    """The baseline: all |z| < 1 of the closed loop's state matrix, every pair of c x p."""
    from levtune.loop import batch

    out = []
    for _, column, row in batch.pair_chunks(loop, p, 2**15):
        matrix = batch.loop_polynomials(column, row).closed_matrix
        out.append(np.all(np.abs(np.linalg.eigvals(matrix)) < 1.0, axis=-1))
    return np.concatenate(out).ravel()


def control_analysis(c, p, count: int) -> float:
    """Loops/s of python-control on ``count`` pairs: the as-run loop gain as a control.ss, then
    feedback (poles), stability_margins and |S| on a 600-point grid for Ms."""
    import control

    from levtune.loop import analysis, assembly, batch

    start = time.perf_counter()
    for i in range(count):
        one = batch.with_plant(batch.take_controllers(c, i % batch.controller_count(c)), p.take(i % len(p)))
        open_loop = analysis.open_loop(*assembly.as_run_blocks(one), "apply.in")
        L = control.ss(open_loop.A, open_loop.B, open_loop.C, open_loop.D, open_loop.dt)
        control.poles(control.feedback(L, 1))
        control.stability_margins(L)
        w = np.geomspace(0.1, np.pi / open_loop.dt * 0.999, 600)
        np.max(np.abs(1.0 / (1.0 + L(np.exp(1j * w * open_loop.dt)))))
    return count / (time.perf_counter() - start)


def peak_rss(loops: int) -> float:
    """Peak resident memory [MB] of a fresh process that computes ``loops`` verdicts."""
    code = (f"import sys; sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); import bench_engine as b; "
            f"b._verdicts_only({loops})")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def _verdicts_only(loops: int) -> None:
    from levtune.loop import batch

    rng = np.random.default_rng(0)
    loop = paper_loop()
    n_plants = 1000
    batch.verdict_table(controllers(loop, max(1, loops // n_plants), rng), plants(loop, n_plants, rng))
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--controllers", type=int, default=1000)
    parser.add_argument("--plants", type=int, default=1000)
    parser.add_argument("--analysed", type=int, default=50_000, help="loops of the full-analysis figure")
    args = parser.parse_args()
    from levtune import compiled
    from levtune.loop import batch, figures_kernel
    from levtune.loop.figures import analyse_batch

    rng = np.random.default_rng(1)
    loop = paper_loop()
    loops = args.controllers * args.plants
    p = plants(loop, args.plants, rng)
    verdict_rate = {}
    for name, current_loop in (("gap-loop gains", False), ("gap-loop and current-loop gains", True)):
        c = controllers(loop, args.controllers, rng, current_loop=current_loop)
        batch.verdict_table(batch.take_controllers(c, slice(0, 4)), p)  # warm-up
        t, table = best(lambda: batch.verdict_table(c, p), args.repeat)
        verdict_rate[name] = loops / t
        sub = batch.take_controllers(c, slice(0, max(1, args.controllers // 50)))
        t_eig, eig = best(lambda: eigen_verdicts(sub, p), 1)
        agree = bool(np.array_equal(eig, table[: batch.controller_count(sub)].ravel()))
        print(f"verdicts, {name} varying: {loops:.0e} loops ({args.controllers} controllers x {args.plants} "
              f"plants) in {t:.2f} s = {verdict_rate[name]:.3g} loops/s; closed-loop eigenvalues "
              f"{eig.size / t_eig:.3g} loops/s: {verdict_rate[name] * t_eig / eig.size:.1f}x "
              f"(same verdicts on {eig.size}: {agree}; {table.mean():.1%} stable)")

    n_c = max(1, args.analysed // 50)
    ca, pa = controllers(loop, n_c, rng, spread=0.1, current_loop=False), plants(loop, 50, rng)

    def analysed(compiled=None):
        figures = []
        for _, column, row in batch.pair_chunks(ca, pa, 2**13):
            polys = batch.loop_polynomials(column, row)
            flat = polys.take(np.arange(int(np.prod(polys.batch_shape))))
            figures.append(analyse_batch(flat, damping=False, compiled=compiled).disk_margin)
        return np.concatenate(figures)

    analysed()
    cpu = time.process_time()
    t_full, alpha = best(analysed, args.repeat)
    cpu = (time.process_time() - cpu) / args.repeat
    full_rate = alpha.size / t_full
    t_numpy, _ = best(lambda: analysed(compiled=False), 1)
    control_rate = control_analysis(ca, pa, 20)
    path = "compiled figures (loop/figures.c)" if figures_kernel.available() else "numpy path (no C compiler)"
    print(f"full analysis (margins, Ms, delay and disk margin), {path}: {alpha.size} loops in {t_full:.2f} s = "
          f"{full_rate:.3g} loops/s ({alpha.size / cpu:.3g} loops per CPU-second, {compiled.threads(alpha.size)} "
          f"threads); numpy path {alpha.size / t_numpy:.3g} loops/s: {t_numpy / t_full:.1f}x; python-control "
          f"{control_rate:.3g} loops/s: {full_rate / control_rate:.0f}x")

    small, large = peak_rss(10**5), peak_rss(10**6)
    print(f"peak RSS: {small:.0f} MB at 1e5 verdicts, {large:.0f} MB at 1e6 ({large / small:.2f}x for 10x the loops)")
    ok = verdict_rate["gap-loop gains"] >= GOALS["verdicts"] and full_rate >= GOALS["full analysis"]
    print("goals met" if ok else "goals NOT met")


if __name__ == "__main__":
    main()
