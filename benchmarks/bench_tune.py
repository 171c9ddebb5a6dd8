"""Speed of ``levtune tune`` on the paper config over its envelope: 5 free parameters (K_c,
T_N/T_V, the derivative filter N, the current PI's applied kp and tn), the 21 x 21 x 3 grid of the
config's [envelope] (uncommented), the yield verified on 10 000 fresh samples (min_yield 0.9).

Goals: whole-process time <= 20x one `levtune design` measured in the same run; the candidate
rate of the search (candidate loops made, designed and judged per second, timed in process) >=
100x a python-control baseline that evaluates the same objective for one candidate at a time
(feedback for the poles, stability_margins, |S| on a frequency grid for Ms); the rate over the
whole process is printed beside it. Prints medians of --repeat runs (the machines are shared
and noisy).

    python benchmarks/bench_tune.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_envelope import uncommented  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER_CONFIG = ROOT / "configs" / "rickwaertz2021.toml"
BOUNDS = """
[tune.bounds]
"gap_loop.kc" = [2.2, 10.5]
"gap_loop.tn_over_tv" = [2.25, 36.0]
"gap_loop.derivative_filter_n" = [2.5, 40.0]
"current_loop.applied_kp" = [0.3333, 3.0]
"current_loop.applied_tn" = [0.0005, 0.0045]
"""
GOALS = {"whole process": 20.0, "against python-control": 100.0}


def config_text() -> str:
    text = uncommented(PAPER_CONFIG.read_text(encoding="utf-8"))
    return text.replace("[requirements]", "[requirements]\nmin_yield = 0.9", 1) + BOUNDS


def wall(argv) -> tuple[float, str]:
    start = time.perf_counter()
    out = subprocess.run(argv, capture_output=True, text=True)
    if out.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(map(str, argv))} failed: {out.stderr}")
    return time.perf_counter() - start, out.stdout


def control_rate(count: int = 20) -> float:
    """python-control: the same objective (poles, margins, Ms) of one candidate at a time."""
    import control

    from levtune.config import load_config
    from levtune.loop.analysis import open_loop
    from levtune.loop.assembly import as_run_blocks
    from levtune.pipeline.parts import assemble

    loop = assemble(load_config(PAPER_CONFIG)).loop
    w = None
    start = time.perf_counter()
    for _ in range(count):
        ol = open_loop(*as_run_blocks(loop), "apply.in")
        L = control.ss(ol.A, ol.B, ol.C, ol.D, ol.dt)
        control.poles(control.feedback(L, 1))
        control.stability_margins(L)
        w = np.geomspace(0.1, np.pi / ol.dt * 0.999, 600) if w is None else w
        np.max(np.abs(1.0 / (1.0 + L(np.exp(1j * w * ol.dt)))))
    return count / (time.perf_counter() - start)


def search_rate(path: Path) -> tuple[int, float, float]:
    """(candidate loops judged, seconds spent making, designing and judging them, seconds of the
    whole tune) of one in-process ``tune`` of the config at ``path``: the candidate rate the
    search runs at, beside the yield verification, the time-domain goals and the imports that
    the whole process also holds. Timed by wrapping the three steps of a candidate (its config
    with the values, tuning.judge.designs, tuning.judge.judge)."""
    from levtune.config import load_config
    from levtune.tuning import judge as jd
    from levtune.tuning import search

    spent = [0.0]

    def timed(fn):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[0] += time.perf_counter() - start
        return wrapper

    originals = jd.designs, jd.judge, search.with_values
    jd.designs, jd.judge, search.with_values = (timed(f) for f in originals)
    try:
        config = load_config(path)
        start = time.perf_counter()
        result = search.tune(config, 0)
        total = time.perf_counter() - start
    finally:
        jd.designs, jd.judge, search.with_values = originals
    return sum(r.loops for r in result.runs), spent[0], total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    levtune = [sys.executable, "-m", "levtune"]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "rickwaertz2021-envelope-tune.toml"
        path.write_text(config_text(), encoding="utf-8")
        design_s, tune_s, loops = [], [], 0
        for _ in range(args.repeat):
            design_s.append(wall([*levtune, "design", str(PAPER_CONFIG)])[0])
            seconds, out = wall([*levtune, "tune", str(path), "--json"])
            tune_s.append(seconds)
            data = json.loads(out)
            loops = sum(r["loops"] for r in data["runs"])
        searched = [search_rate(path) for _ in range(args.repeat)]
    one_design, whole = statistics.median(design_s), statistics.median(tune_s)
    rate = loops / whole
    search_loops = searched[0][0]
    search_s = statistics.median(s for _, s, _ in searched)
    in_process = statistics.median(t for _, _, t in searched)
    baseline = control_rate()
    after = data["after"]
    print(f"levtune design (whole process): {one_design * 1e3:.0f} ms")
    print(f"levtune tune (whole process): {whole:.2f} s = {whole / one_design:.1f} levtune designs "
          f"(goal <= {GOALS['whole process']:.0f}); feasible: {data['feasible']}")
    print(f"  worst Ms {data['before']['worst']['peak_sensitivity']:.3f} -> {after['worst']['peak_sensitivity']:.3f}, "
          f"worst PM {data['before']['worst']['phase_margin_deg']:.1f} -> {after['worst']['phase_margin_deg']:.1f} deg, "
          f"yield {data['before']['yield']:.1%} -> {after['yield']:.1%}")
    search_rate_ = search_loops / search_s
    print(f"python-control, the same figures one candidate at a time: {baseline:.3g} loops/s")
    print(f"candidate rate of the search: {search_loops} candidate loops made, designed and judged in "
          f"{search_s:.2f} s (of the in-process tune's {in_process:.2f} s) = {search_rate_:.3g} loops/s = "
          f"{search_rate_ / baseline:.0f}x python-control (goal >= {GOALS['against python-control']:.0f}x)")
    print(f"  over the whole process (imports, the yield on fresh samples, the time-domain goals and "
          f"the closing check included): {loops} loops / {whole:.2f} s = {rate:.3g} loops/s = "
          f"{rate / baseline:.0f}x")
    ok = whole / one_design <= GOALS["whole process"] and search_rate_ / baseline >= GOALS["against python-control"]
    print("goals met" if ok else "goals NOT met")


if __name__ == "__main__":
    main()
