"""``levtune sweep-kc``: the table beside the as-run model, its boundaries, output and bad input.

Oracles: numpy.roots of corrected Eq. (40) (ERRATA 000-1) for the poles, brute-force scans for the
boundaries, assembly.cascade_model built per row (and ``levtune design`` at each K_c) for the
as-run columns, report.jsonable for the JSON encoding.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest
from conftest import PAPER_CONFIG, config_variant, run_cli
from numeric import assert_same_roots

from levtune.errors import ConfigError
from levtune.loop import assembly
from levtune.pipeline import kc_sweep
from levtune.pipeline.run import design
from levtune.report import sweep as sr
from levtune.report.format import jsonable
from levtune.synthesis.oscillator_pid import eq40_polynomials, pid_gain

RNG_SEED = 20260214
REL = 1e-9


def _strict_json(text):
    """json.loads that refuses NaN/Infinity (the output must carry null instead)."""
    def refuse(name):
        raise ValueError(f"non-JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


def _numpy_roots(den):
    return np.array([np.roots(row) for row in den])


def _rel_err(ours, ref):
    """max over roots of min |ours - ref| / |ref| (roots matched by nearest neighbour)."""
    err = np.abs(ours[:, :, None] - ref[:, None, :]).min(axis=2) / np.abs(ours)
    return err.max(axis=1)


@pytest.fixture(scope="module")
def sweeper(paper_design):
    return kc_sweep.Sweeper(paper_design)


@pytest.fixture(scope="module")
def retuned(paper_design):
    return kc_sweep.Sweeper(paper_design, retune=True)


@pytest.fixture(scope="module")
def default_json():
    result = run_cli("sweep-kc", PAPER_CONFIG, "--json")
    assert result.returncode == 0, result.stderr
    return _strict_json(result.stdout)


# ------------------------------------------------------------------------------- the command


def test_default_sweep_is_fig11(default_json, paper_design):
    data = default_json
    rows = data["rows"]
    assert [r["kc"] for r in rows] == [2.5, 3.0, 3.5, 4.0, 4.5]  # Fig. 11's K_c values
    # Sec. 4.2: one real pole and a complex pair up to 3.5, all real from 4.0 on; all stable
    assert [r["all_real"] for r in rows] == [False, False, False, True, True]
    assert all(r["stable"] and r["stable_as_run"] for r in rows)
    assert all(r["cl_zeta"] is None for r in rows[3:])  # "real": no pair, null not NaN
    assert data["timing"] == "held" and data["points"] == 5
    assert data["kc_stability_limit"] == pytest.approx(paper_design.kc_stability_limit, abs=0)
    assert data["kc_stability_interval_as_run"] == list(paper_design.kc_stability_interval)
    assert data["kc_real_pair"] == pytest.approx(3.5857774, abs=1e-6)


def test_json_key_names_match_design_json(default_json):
    result = run_cli("design", PAPER_CONFIG, "--json")
    design_json = json.loads(result.stdout)
    row = default_json["rows"][2]  # K_c = 3.5, the configured design
    gap = design_json["gap_loop"]
    for key in ("kc", "c", "d", "k_pid", "tv", "tn", "target_zeta", "target_f0", "target_fd"):
        assert row[key] == pytest.approx(gap[key], rel=1e-12), key
    closed = design_json["closed_loop"]
    assert row["stable_as_run"] == closed["stable"]
    # the row's poles are roots of the delta-variable polynomial (roots_along), design's are
    # eigenvalues: equal to 1e-9 of each pole, or to 1e-11 of the largest |z| for a pole near
    # z = 0, where w = z - 1 carries ~1e-11 absolute (its s = ln(z)/T still agrees to 1e-9)
    assert_same_roots([complex(*p) for p in row["poles_as_run_z"]], [complex(*p) for p in closed["poles_z"]],
                      rtol=1e-9, rtol_largest=1e-11)
    ours = np.array([p if p[0] is not None else [-np.inf, 0] for p in row["poles_as_run"]])
    theirs = np.array([p if p[0] is not None else [-np.inf, 0] for p in closed["poles"]])
    np.testing.assert_allclose(ours, theirs, rtol=1e-9)
    assert row["cl_zeta_as_run"] == pytest.approx(closed["dominant"]["zeta"], rel=1e-9)
    assert row["cl_fn_as_run"] == pytest.approx(closed["dominant"]["fn"], rel=1e-9)
    assert set(sr.ROW_KEYS) == set(row)
    for key in ("kc_stability_limit", "kc_stability_interval_as_run", "kc_real_pair", "rows"):
        assert key in default_json


def test_text_output_lists_boundaries_beside_the_paper():
    result = run_cli("sweep-kc", PAPER_CONFIG)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "Eq. 40 stable for K_c > 2.115741" in out
    assert "as run (c) stable for K_c in [2.207376, 6.427051]" in out
    assert "turns real at K_c = 3.585777" in out and "K_c = 4.0" in out
    assert "target" in out and "least-damped" in out


def test_summary_prints_only_the_boundaries():
    result = run_cli("sweep-kc", PAPER_CONFIG, "--points", "200001", "--summary")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert lines[0].startswith("K_c = 2.5 … 4.5 in 200001 points: Eq. 40 stable in 200001")
    assert any("turns real at K_c = 3.585777" in line for line in lines)
    assert "real pole" not in result.stdout and "least-damped" not in result.stdout  # no table
    data = _strict_json(run_cli("sweep-kc", PAPER_CONFIG, "--points", "2001", "--summary",
                                "--json").stdout)
    assert "rows" not in data and data["points"] == 2001 and data["stable_rows"] == 2001
    assert any("--summary" in note for note in data["notes"])


def test_kc_at_or_below_two_is_not_an_error():
    result = run_cli("sweep-kc", PAPER_CONFIG, "--kc", "1,2,2.1", "--json")
    assert result.returncode == 0, result.stderr
    rows = _strict_json(result.stdout)["rows"]
    assert [r["stable"] for r in rows] == [False, False, False]  # 2.1 < 2.1157 (ERRATA 000-6)
    assert rows[0]["d"] is None and rows[0]["target_fd"] is None  # no real d below K_c = 2
    assert all(r["stable_as_run"] is False for r in rows)
    retuned = _strict_json(run_cli("sweep-kc", PAPER_CONFIG, "--kc", "1.5,2", "--retune", "--json").stdout)
    assert all(r["poles"][0] == [None, None] and r["stable"] is False for r in retuned["rows"])


# ------------------------------------------------------------------------------- the grid


def test_grid_values():
    np.testing.assert_array_equal(kc_sweep.kc_grid().block(0, 10), [2.5, 3.0, 3.5, 4.0, 4.5])
    np.testing.assert_array_equal(kc_sweep.kc_grid(2.5, 4.4, 0.5).block(0, 10), [2.5, 3.0, 3.5, 4.0])
    np.testing.assert_array_equal(kc_sweep.kc_grid(2.0, 3.0, points=11).block(0, 20), np.linspace(2, 3, 11))
    g = kc_sweep.kc_grid(2.0, 3.0, 0.1)
    assert len(g) == 11 and g.at(10) == 3.0
    assert kc_sweep.kc_grid(kc_list="3.5, 2.5 4").values == (3.5, 2.5, 4.0)
    big = kc_sweep.kc_grid(2.0, 12.0, points=kc_sweep.MAX_POINTS)  # accepted, never materialised
    assert len(big) == kc_sweep.MAX_POINTS and big.at(kc_sweep.MAX_POINTS - 1) == 12.0
    assert big.block(5 * 10**7, 5 * 10**7 + 3).shape == (3,)


@pytest.mark.parametrize("args, message", [
    (["--from", "5", "--to", "3"], "reversed range"),
    (["--from", "3", "--to", "3"], "empty range"),
    (["--step", "0"], "positive"),
    (["--step", "-0.5"], "positive"),
    (["--step", "nan"], "positive"),
    (["--from", "inf"], "finite"),
    (["--points", "1"], "at least 2"),
    (["--points", "100000001"], "refused (memory"),
    (["--from", "2", "--to", "12", "--step", "1e-9"], "refused (memory"),
    (["--kc", "2.5,abc"], "'abc' is not a number"),
    (["--kc", " , "], "empty list"),
    (["--kc", "3,nan"], "not a finite number"),
    (["--kc", "3", "--from", "2"], "--kc gives the K_c values itself"),
    (["--step", "0.1", "--points", "5"], "either --step or --points"),
    (["--json", "--csv", "x.csv"], "one of --json and --csv"),
    (["--summary", "--csv", "x.csv"], "leave out --csv"),
    (["--plot", "x.pdf"], ".png or .svg"),
    (["--step", "abc"], "Invalid value for '--step'"),  # typer's own message, exit 2
])
def test_bad_input_is_a_clear_message_and_exit_2(args, message, tmp_path):
    result = run_cli("sweep-kc", PAPER_CONFIG, *args, cwd=tmp_path)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert message in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    assert not list(tmp_path.iterdir())  # nothing written


def test_bad_config_is_exit_2():
    result = run_cli("sweep-kc", "no-such-file.toml")
    assert result.returncode == 2 and "no such file" in result.stderr


def test_a_gap_loop_without_kc_is_refused():
    others = [p for p in sorted(PAPER_CONFIG.parent.glob("*.toml")) if p != PAPER_CONFIG]
    if not others:
        pytest.skip(reason="no thesis config bundled")
    result = run_cli("sweep-kc", others[0])
    assert result.returncode == 2, result.stderr
    assert "gap_loop.method" in result.stderr and "no K_c" in result.stderr
    assert others[0].name in result.stderr and "Traceback" not in result.stderr


# ------------------------------------------------------------------------ Eq. 40 columns


def test_poles_equal_numpy_roots_of_corrected_eq40(sweeper, retuned, paper_design):
    op = paper_design.operating_point
    kc = np.random.default_rng(RNG_SEED).uniform(-3.0, 60.0, 3000)
    for s in (sweeper, retuned):
        rows = s.rows(kc, as_run=False)
        t = rows.eq40
        ok = np.isfinite(t.tv)
        _, den = eq40_polynomials(op.mass, op.k_i, op.k_x, pid_gain(op.k_i, op.k_x, kc * op.k_x), t.tn, t.tv)
        assert np.max(_rel_err(t.poles[ok], _numpy_roots(den[ok]))) < REL


def test_cli_poles_equal_numpy_roots(paper_design):
    op, pid = paper_design.operating_point, paper_design.gap_loop.pid
    kc = np.random.default_rng(RNG_SEED + 1).uniform(2.0, 20.0, 25)
    result = run_cli("sweep-kc", PAPER_CONFIG, "--kc", ",".join(map(repr, kc.tolist())), "--json")
    rows = _strict_json(result.stdout)["rows"]
    poles = np.array([[complex(*p) for p in r["poles"]] for r in rows])
    _, den = eq40_polynomials(op.mass, op.k_i, op.k_x, pid_gain(op.k_i, op.k_x, kc * op.k_x), pid.tn, pid.tv)
    np.testing.assert_array_equal([r["kc"] for r in rows], kc)  # repr round-trips exactly
    assert np.max(_rel_err(poles, _numpy_roots(den))) < REL


def test_held_timing_zeros_do_not_move(default_json):
    zeros = np.array([r["zeros"] for r in default_json["rows"]])
    # T_V, T_N held: the zeros of T_N T_V s^2 + T_N s + 1 stay put (to rounding of the K_PID factor)
    np.testing.assert_allclose(zeros, np.broadcast_to(zeros[0], zeros.shape), rtol=1e-13, atol=0)
    np.testing.assert_allclose(zeros[0, :, 0], [-12.728, -87.241], rtol=1e-4)
    result = run_cli("sweep-kc", PAPER_CONFIG, "--retune", "--json")
    moved = np.array([r["zeros"] for r in _strict_json(result.stdout)["rows"]])
    assert np.ptp(moved[:, 0, 0]) > 0.5


# ------------------------------------------------------------------------ as-run columns


def test_held_as_run_rows_equal_the_model_built_per_row(sweeper, paper_design):
    kc = np.array([1.5, 2.3, 3.0, 3.5, 5.0, 6.5])
    rows = sweeper.rows(kc)
    op = paper_design.operating_point
    for i, k in enumerate(kc):
        gains = dataclasses.replace(paper_design.gains, k_pid=float(pid_gain(op.k_i, op.k_x, k * op.k_x)))
        ref = assembly.cascade_model(gains).closed_poles(np.array([1.0]))[0]
        assert_same_roots(rows.poles_as_run_z[i], ref, rtol=1e-9, atol=1e-12, rtol_largest=1e-11)  # see above
        assert rows.stable_as_run[i] == bool(np.all(np.abs(ref) < 1))
    assert rows.stable_as_run.tolist() == [False, True, True, True, True, False]


@pytest.mark.parametrize("grid", ["even", "scattered"])
def test_held_as_run_rows_compiled_equal_the_numpy_path(paper_design, monkeypatch, grid):
    """The compiled pass of the held as-run columns (loop.roots.affine_path) against the numpy
    steps it stands for (roots_along without the kernel: eigenvalues, then poles_to_s,
    pole_order, least_damped_mode, schur_stable), over stable and unstable rows and K_c <= 2;
    on an even grid and on K_c in no order with repeats and uneven steps (the path sorts them)."""
    from levtune.loop import roots
    from levtune.loop.lti import poles_to_s

    if grid == "even":
        kc = np.linspace(1.5, 8.0, 2_000)
    else:
        rng = np.random.default_rng(RNG_SEED)
        kc = np.concatenate([rng.uniform(1.5, 8.0, 1_500), rng.uniform(3.0, 3.001, 200), [4.0] * 20])
        kc = rng.permutation(kc)
    if not roots._library():
        pytest.skip("no C compiler here: the numpy path only")
    sweeper = kc_sweep.Sweeper(paper_design)
    fused = sweeper.rows(kc)
    monkeypatch.setenv("LEVTUNE_NO_KERNEL", "1")
    roots._library.cache_clear()
    try:
        plain = kc_sweep.Sweeper(paper_design).rows(kc)
    finally:
        roots._library.cache_clear()
    assert plain.stable_as_run.tolist() == fused.stable_as_run.tolist()
    assert 0 < fused.stable_as_run.sum() < kc.size
    # w = z - 1 carries ~1e-11 absolute near z = 0 (see above), so the poles compare in z, and
    # each row's s is ln(z)/T of its own z
    np.testing.assert_allclose(fused.poles_as_run_z, plain.poles_as_run_z, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(fused.poles_as_run, poles_to_s(fused.poles_as_run_z, sweeper.model.dt), rtol=1e-12)
    for name in ("zeta_as_run", "fn_as_run", "fd_as_run"):
        np.testing.assert_allclose(getattr(fused, name), getattr(plain, name), rtol=1e-9, err_msg=name)


def test_retuned_as_run_rows_are_what_design_says_at_that_kc(retuned):
    kc = np.array([2.5, 4.0, 6.0])
    rows = retuned.rows(kc)
    for i, k in enumerate(kc):
        d = design(config_variant(**{"gap_loop.kc": float(k)}))
        assert_same_roots(rows.poles_as_run_z[i], d.closed_loop.poles_z, rtol=1e-9, atol=1e-12)
        assert rows.stable_as_run[i] == d.closed_loop.stable
        assert rows.zeta_as_run[i] == pytest.approx(d.closed_loop.dominant.zeta, rel=1e-9)
        assert rows.fd_as_run[i] == pytest.approx(d.closed_loop.dominant.fd, rel=1e-9)


def test_least_damped_mode_matches_loops_dominant_mode(sweeper):
    from levtune.loop.analysis import dominant_mode

    rows = sweeper.rows(np.linspace(0.5, 8.0, 40))
    for i in range(len(rows)):
        ref = dominant_mode(rows.poles_as_run[i])
        np.testing.assert_allclose([rows.zeta_as_run[i], rows.fn_as_run[i], rows.fd_as_run[i]],
                                   [ref.zeta, ref.fn, ref.fd], rtol=1e-12)


def test_retuned_as_run_rows_have_no_cap(retuned):
    """Every retuned row is a controller on the engine's K_c axis: 20 000 rows get their as-run
    columns, and a row equals the design retuned at that K_c."""
    kc = np.linspace(2.5, 6.0, 20_000)
    rows = retuned.rows(kc)
    assert retuned.as_run_available(len(kc))
    assert np.isfinite(rows.poles_as_run_z).all()
    d = design(config_variant(**{"gap_loop.kc": float(kc[-1])}))
    np.testing.assert_allclose(rows.poles_as_run_z[-1], d.closed_loop.poles_z, rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------------------ boundaries


def _edge(kc, flags):
    (i,) = np.nonzero(flags[1:] != flags[:-1])
    return 0.5 * (kc[i] + kc[i + 1])


def test_held_boundaries_agree_with_brute_force(sweeper):
    b = sweeper.boundaries()
    coarse = np.linspace(1.0, 12.0, 11001)
    rows = sweeper.rows(coarse)
    # one change each: Eq. 40 stable above its limit, as run stable on one interval, pair real once
    assert _edge(coarse, rows.eq40.stable).size == 1
    assert _edge(coarse, rows.stable_as_run).size == 2
    assert _edge(coarse[coarse > 2.2], rows.eq40.all_real[coarse > 2.2]).size == 1
    for value, column in ((b.kc_stability_limit, "stable"), (b.kc_real_pair, "all_real")):
        fine = np.linspace(value - 1e-3, value + 1e-3, 20001)
        flags = getattr(sweeper.eq40(fine), column)
        assert abs(_edge(fine, flags)[0] - value) < 1e-6, column
    for value in b.kc_stability_interval_as_run:
        fine = np.linspace(value - 1e-3, value + 1e-3, 20001)
        assert abs(_edge(fine, sweeper.rows(fine).stable_as_run)[0] - value) < 1e-6


def test_retuned_boundaries_agree_with_brute_force(retuned):
    b = retuned.boundaries()
    assert b.timing == "retuned" and b.kc_stability_limit == pytest.approx(2.2, rel=1e-15)
    coarse = np.linspace(2.05, 10.0, 160)
    ok = retuned.rows(coarse).stable_as_run
    edges = _edge(coarse, ok)
    assert edges.size == 2
    np.testing.assert_allclose(edges, b.kc_stability_interval_as_run, atol=0.03)
    for value in b.kc_stability_interval_as_run:
        fine = value + np.linspace(-2e-6, 2e-6, 41)
        assert abs(_edge(fine, retuned.rows(fine).stable_as_run)[0] - value) < 1e-6
    fine = np.linspace(b.kc_real_pair - 1e-3, b.kc_real_pair + 1e-3, 20001)
    assert abs(_edge(fine, retuned.eq40(fine).all_real)[0] - b.kc_real_pair) < 1e-6


def test_boundaries_on_another_actuator():
    d = design(config_variant(**{"actuator.mass": 2.0, "gap_loop.kc": 3.0, "gap_loop.tn_over_tv": 6,
                                 "zero_current": None}))
    s = kc_sweep.Sweeper(d)
    b = s.boundaries()
    lo, hi = b.kc_stability_interval_as_run
    assert lo < 3.0 < hi
    for value in (lo, hi):
        if np.isfinite(value):
            fine = np.linspace(value - 1e-3, value + 1e-3, 20001)
            assert abs(_edge(fine, s.rows(fine).stable_as_run)[0] - value) < 1e-6
    fine = np.linspace(b.kc_stability_limit - 1e-3, b.kc_stability_limit + 1e-3, 20001)
    assert abs(_edge(fine, s.eq40(fine).stable)[0] - b.kc_stability_limit) < 1e-6


# ------------------------------------------------------------------------------- output


def test_json_rows_encode_like_report_jsonable(sweeper, retuned):
    for s in (sweeper, retuned):
        rows = s.rows(np.array([1.0, 2.0, 2.5, 3.9, 4.0]))
        lines = sr.json_lines(rows)
        cols = sr._columns(rows)
        for i, line in enumerate(lines):
            ref = jsonable({k: (None if cols[k] is None else cols[k][i]) for k in sr.ROW_KEYS})
            assert line == json.dumps(ref, allow_nan=False)  # the same text, byte for byte


def test_csv_rows_match_json(tmp_path):
    path = tmp_path / "sweep.csv"
    result = run_cli("sweep-kc", PAPER_CONFIG, "--from", "2", "--to", "5", "--points", "31", "--csv", path)
    assert result.returncode == 0, result.stderr
    assert "turns real at K_c" in result.stdout and f"wrote {path}: 31 rows" in result.stderr
    assert "wrote" not in result.stdout  # stdout is for the data asked for
    rows = list(csv.DictReader(path.open()))
    data = _strict_json(run_cli("sweep-kc", PAPER_CONFIG, "--from", "2", "--to", "5", "--points", "31",
                                "--json").stdout)["rows"]
    assert len(rows) == 31
    header = list(rows[0])
    assert header[:3] == ["kc", "c", "d"] and "pole_as_run9_im" in header and "stable_as_run" in header
    for r, j in zip(rows, data):
        assert float(r["kc"]) == j["kc"]
        assert float(r["pole2_re"]) == j["poles"][1][0] and float(r["pole2_im"]) == j["poles"][1][1]
        assert float(r["zero1_re"]) == j["zeros"][0][0]
        assert r["stable"] == ("true" if j["stable"] else "false")
        assert r["stable_as_run"] == ("true" if j["stable_as_run"] else "false")
        assert (r["cl_zeta"] == "nan") == (j["cl_zeta"] is None)
    again = tmp_path / "again.csv"
    run_cli("sweep-kc", PAPER_CONFIG, "--from", "2", "--to", "5", "--points", "31", "--csv", again)
    assert again.read_bytes() == path.read_bytes()  # byte-identical for the same input


def test_table_shows_evenly_spaced_rows_of_a_long_sweep():
    idx = sr.shown_indices(10**6)
    assert idx.size == sr.TABLE_ROWS_MAX and idx[0] == 0 and idx[-1] == 10**6 - 1
    np.testing.assert_array_equal(sr.shown_indices(7), np.arange(7))


def test_summary_memory_does_not_grow_with_the_sweep(sweeper):
    grid = kc_sweep.kc_grid(2.0, 12.0, points=2_000_000)  # 2e6 rows would be ~400 MB held at once
    tracemalloc.start()
    counts = sr.summary_counts(sweeper, grid)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert counts["stable_rows"] > 0
    assert peak < 150e6, peak


@pytest.mark.slow  # writes 15 MB of JSON twice (~7 s); the streamed JSON itself is tested above
def test_streamed_json_memory_is_bounded(sweeper):
    class Sink:
        size = 0

        def write(self, text):
            self.size += len(text)

    bounds = sweeper.boundaries()

    def peak(blocks):
        grid = kc_sweep.kc_grid(2.0, 8.0, points=blocks * sr.OUTPUT_BLOCK)
        sink = Sink()
        tracemalloc.start()
        sr.write_json(sink, sweeper, grid, bounds)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top, sink.size

    small, _ = peak(2)
    large, written = peak(12)
    assert written > 15e6  # the text written is large ...
    assert large < 1.5 * small  # ... but memory is set by the block, not by the sweep
    assert large < written / 2


# -------------------------------------------------------------------------- import hygiene


@pytest.mark.parametrize("extra", [[], ["--json"], ["--summary"], ["--retune", "--kc", "3,4"]])
def test_sweep_kc_does_not_import_heavy_modules(extra):
    probe = (
        "import sys, runpy; sys.argv = ['levtune'] + sys.argv[1:]\n"
        "try:\n    runpy.run_module('levtune', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        "heavy = [m for m in ('control', 'scipy.signal', 'scipy.optimize', 'matplotlib')"
        " if m in sys.modules]\n"
        "print('HEAVY', heavy, file=sys.stderr)"
    )
    result = subprocess.run([sys.executable, "-c", probe, "sweep-kc", str(PAPER_CONFIG), *extra],
                            capture_output=True, text=True, timeout=120)
    assert "HEAVY []" in result.stderr, result.stderr[-500:]


def test_module_errors_name_the_option():
    with pytest.raises(ConfigError) as info:
        kc_sweep.kc_grid(3.0, 2.0)
    assert info.value.key == "--from" and "swap" in str(info.value)
