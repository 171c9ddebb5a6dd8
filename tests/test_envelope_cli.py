"""``levtune envelope`` and ``levtune check`` over the envelope from the command line:
outputs, bad input, the bundled design unchanged, and the fuzz contract for [envelope]."""

from __future__ import annotations

import csv
import io
import json
import random
import subprocess
import sys
import tomllib

import numpy as np
import pytest
import slow
from hypothesis import strategies as st

import fuzz
from conftest import DOCS, PAPER_CONFIG, ROOT, run_cli
from test_envelope_config import PAPER_TEXT

SMALL = PAPER_TEXT.replace("grid = [21, 21, 3]", "grid = [5, 4, 3]").replace("samples = 10000", "samples = 500")


@pytest.fixture()
def paper_path(tmp_path):
    path = tmp_path / "paper.toml"
    path.write_text(SMALL, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def small_json(tmp_path_factory):
    path = tmp_path_factory.mktemp("env") / "paper.toml"
    path.write_text(SMALL, encoding="utf-8")
    result = run_cli("envelope", path, "--json")
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_tables_name_the_worst_points_and_the_nominal(paper_path):
    result = run_cli("envelope", paper_path)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    for label in ("phase margin", "lower gain margin", "upper gain margin", "delay margin",
                  "peak sensitivity Ms", "ISO 14839-3 zone", "least damping"):
        assert label in out
    assert "21.08°" in out  # the nominal phase margin as run (design: 21.1 deg)
    assert "Worst case over the operating grid, nominal parts" in out
    assert "Worst case including part tolerances" in out
    assert "payload x gap set-point x temperature, zero-current loop off: 60 points" in out
    assert "payload x temperature, zero-current loop on: 15 points" in out
    assert "payload x temperature, zero-current loop on, tolerance corners: 60 points" in out
    assert "yield: 0.0 % of 500 Monte Carlo units meet [requirements] at every operating point judged" in out
    assert "the 4 corners of the tolerance box at all 75 grid points" in out
    assert "switched off (paper 000 Fig. 13 ramps)" in out


def test_json_worst_case_is_the_worst_csv_row(paper_path, small_json, tmp_path):
    """The worst case over the grid is the worst grid row with nominal parts; including the part
    tolerances, the worst of every row (grid, tolerance corners, units); the yield is the share
    of units whose every row meets the requirements."""
    out = tmp_path / "points.csv"
    result = run_cli("envelope", paper_path, "--csv", out)
    sites = len(small_json["units"]["sites"])
    assert result.returncode == 0 and f"wrote {out}: {(15 + 60) * 5 + 500 * sites} rows" in result.stderr
    assert result.stdout == ""  # stdout is for the data asked for: here it went to the file
    rows = list(csv.DictReader(io.StringIO(out.read_text(encoding="utf-8"))))
    grid = [r for r in rows if r["set"] in ("grid", "gap grid")]
    assert {r["resistance_factor"] for r in grid} == {"1.0"}
    for which, chosen in (("worst", grid), ("worst_with_tolerances", rows)):
        worst = small_json[which]
        assert worst["phase_margin_deg"]["value"] == min(float(r["phase_margin_deg"]) for r in chosen)
        assert worst["peak_sensitivity"]["value"] == max(float(r["peak_sensitivity"]) for r in chosen)
        assert worst["gain_margin_lower_db"]["value"] == min(float(r["gain_margin_lower_db"]) for r in chosen)
        assert worst["phase_margin_deg"]["nominal"] == pytest.approx(21.0794, abs=1e-4)
    corners = [r for r in rows if r["set"].endswith("corners")]
    assert {(r["resistance_factor"], r["inductance_factor"]) for r in corners} == {
        (a, b) for a in ("0.95", "1.05") for b in ("0.95", "1.05")}
    units = {}
    for r in rows:
        if r["set"].endswith("units"):
            units.setdefault(int(r["unit"]), []).append(r["meets_requirements"] == "true")
    assert sorted(units) == list(range(500)) and {len(v) for v in units.values()} == {sites}
    assert small_json["yield"] == np.mean([all(v) for v in units.values()])
    assert {s["name"] for s in small_json["sets"]} == {"grid", "gap grid", "grid corners", "gap grid corners",
                                                       "grid units", "gap grid units"}


def _csv_rows(path, tmp_path, name="points.csv"):
    out = tmp_path / name
    result = run_cli("envelope", path, "--csv", out)
    assert result.returncode == 0, result.stderr
    return list(csv.DictReader(io.StringIO(out.read_text(encoding="utf-8"))))


def test_csv_zero_current_column_says_whether_that_loop_runs(tmp_path):
    """Without [zero_current] no row runs it, Monte Carlo rows included; with it, only the rows
    without a gap set-point do."""
    without = tmp_path / "without.toml"
    start, end = SMALL.index("[zero_current]"), SMALL.index("[requirements]")
    without.write_text(SMALL[:start] + SMALL[end:], encoding="utf-8")
    rows = _csv_rows(without, tmp_path)
    assert rows and {r["zero_current"] for r in rows} == {"false"}
    path = tmp_path / "with.toml"
    path.write_text(SMALL, encoding="utf-8")
    for r in _csv_rows(path, tmp_path, "with.csv"):
        assert r["zero_current"] == ("true" if r["gap_setpoint_m"] == "nan" else "false"), r["set"]


def test_csv_rows_that_cannot_hold_the_load_carry_no_linearisation(tmp_path):
    """Where the actuator cannot hold the load there is no equilibrium: k_i, k_x and L0 are NaN,
    not the nominal point's."""
    path = tmp_path / "heavy.toml"
    path.write_text(SMALL.replace("payload = [0.0, 2.0]", "payload = [0.0, 20.0]"), encoding="utf-8")
    rows = _csv_rows(path, tmp_path)
    infeasible = [r for r in rows if r["feasible"] == "false"]
    assert infeasible and all(r["failure"] for r in infeasible)
    for r in infeasible:
        assert (r["k_i"], r["k_x"], r["inductance_H"]) == ("nan", "nan", "nan"), r
        assert float(r["mass_kg"]) > 0 and float(r["resistance_ohm"]) > 0
    assert all(np.isfinite(float(r["k_x"])) for r in rows if r["feasible"] == "true")


@pytest.mark.parametrize("suffix", ["png", "svg"])
def test_plot_is_written(paper_path, tmp_path, suffix):
    out = tmp_path / f"envelope.{suffix}"
    result = run_cli("envelope", paper_path, "--plot", out)
    assert result.returncode == 0, result.stderr
    assert out.stat().st_size > 1000 and f"wrote {out}" in result.stderr


def test_progress_bar_goes_to_stderr(paper_path, capsys):
    from levtune.commands import envelope

    assert envelope.run(paper_path, json=True, progress=True) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["actuator"] == "rwth-hybrid-actuator"


@pytest.mark.parametrize("args, key", [
    (("--json", "--csv", "{tmp}/a.csv"), "--csv"),
    (("--plot", "{tmp}/a.pdf"), "--plot"),
    (("--csv", "{tmp}/missing/a.csv"), "--csv"),
])
def test_bad_options_write_nothing(paper_path, tmp_path, args, key):
    args = [a.format(tmp=tmp_path) for a in args]
    result = run_cli("envelope", paper_path, *args)
    assert result.returncode == 2 and key in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper.toml"]


def test_documented_paper_envelope_is_the_run():
    """The paper-envelope table of docs/envelope.md is `levtune envelope` of the paper config's commented
    envelope, uncommented (the whole 21 x 21 x 3 grid, its corners and 10 000 units)."""
    import re

    from levtune.config import parse_config
    from levtune.envelope.run import run_envelope
    from levtune.report.envelope import summary_markdown

    result = run_envelope(parse_config(PAPER_TEXT))
    page = (DOCS / "envelope.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- envelope-paper:start -->\n(.*?)<!-- envelope-paper:end -->", page, re.S)
    assert block, "docs/envelope.md lost its envelope-paper markers"
    assert block.group(1) == summary_markdown(result)
    # the README's excerpt: the phase margin, the lower gain margin and Ms at the gap sensor
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- envelope-readme:start -->\n(.*?)<!-- envelope-readme:end -->", readme, re.S)
    assert block, "README.md lost its envelope-readme markers"
    assert block.group(1) == summary_markdown(result, ("phase_margin_deg", "gain_margin_lower_db",
                                                       "iso_peak_sensitivity"))


def test_a_config_without_envelope_is_refused():
    result = run_cli("envelope", PAPER_CONFIG)
    assert result.returncode == 2 and "envelope: has no [envelope] section" in result.stderr


@pytest.mark.parametrize("old, new, key", [
    ("payload = [0.0, 2.0]", "payload = [2.0, 0.0]", "envelope.payload"),
    ("gap = [0.8e-3, 1.3e-3]", "gap = [0.8e-3, 1.6e-3]", "envelope.gap"),
    ("payload = [0.0, 2.0]", "payload = [-5.3, 2.0]", "envelope.payload"),
    ("resistance = 0.05", "resistence = 0.05", "envelope.tolerances.resistence"),
])
def test_bad_envelope_is_one_line_exit_2_nothing_written(tmp_path, old, new, key):
    path = tmp_path / "bad.toml"
    path.write_text(SMALL.replace(old, new), encoding="utf-8")
    out = tmp_path / "out.csv"
    for args in (("envelope", path, "--csv", out), ("check", path)):
        result = run_cli(*args)
        assert result.returncode == 2, result.stdout + result.stderr
        assert key in result.stderr + result.stdout
    assert not out.exists()


def test_design_is_the_same_with_the_envelope(tmp_path):
    path = tmp_path / "paper.toml"
    path.write_text(PAPER_TEXT, encoding="utf-8")
    for args in (("--json",), ()):
        assert run_cli("design", path, *args).stdout == run_cli("design", PAPER_CONFIG, *args).stdout


def test_check_judges_the_worst_point(paper_path):
    """Including the part tolerances: the worst is the corner R +5 %, L +5 % of the grid's worst
    point, and the grid's own worst with nominal parts is named beside it."""
    result = run_cli("check", paper_path)
    assert result.returncode == 1
    assert ("requirements.min_phase_margin: phase margin 17.3° at payload 0 kg, gap 0.8 mm, 60 °C, "
            "resistance +5 %, inductance +5 % (worst of 75 envelope points and 300 tolerance corners, with "
            "part tolerances; over the grid with nominal parts 17.9°; nominal 21.1°), required ≥ 20.0°") in result.stdout
    lines = [line for line in result.stdout.splitlines() if "over the envelope" in line or "worst of" in line]
    assert all(":" in line.split(" requirements.")[0] for line in lines)


def test_check_passes_requirements_the_envelope_meets(tmp_path):
    text = SMALL.split("\n[requirements]")[0] + (
        '\n[requirements]\nmin_phase_margin = "17 deg"\nmin_gain_margin_lower = "5 dB"\n'
        'min_gain_margin_upper = "5 dB"\nmax_iso14839_zone = "B"\nmin_yield = 0.9\n'
        + SMALL[SMALL.index("# The operating envelope"):])
    path = tmp_path / "ok.toml"
    path.write_text(text, encoding="utf-8")
    result = run_cli("check", path, "--format", "json")
    report = json.loads(result.stdout)[0]
    by_name = {r["name"]: r for r in report["results"]}
    assert result.returncode == 0, [r["message"] for r in report["results"] if r["status"] != "pass"]
    assert by_name["phase margin over the envelope"]["measured"] == pytest.approx(17.27, abs=0.01)
    assert by_name["yield"]["measured"] == 1.0
    assert by_name["envelope"]["message"] == ("all 75 envelope points and 300 tolerance corners hold the load "
                                              "and are stable as run")
    failing = text.replace("min_yield = 0.9", "min_yield = 0.9\nmin_delay_margin = 1.8e-3")
    path.write_text(failing, encoding="utf-8")
    report = json.loads(run_cli("check", path, "--format", "json").stdout)[0]
    yield_result = next(r for r in report["results"] if r["name"] == "yield")
    assert yield_result["status"] == "fail" and yield_result["measured"] < 0.9


def test_min_yield_without_envelope_cannot_be_checked(tmp_path):
    text = PAPER_CONFIG.read_text(encoding="utf-8").replace("min_damping = 0.3", "min_damping = 0.3\nmin_yield = 0.5")
    path = tmp_path / "c.toml"
    path.write_text(text, encoding="utf-8")
    result = run_cli("check", path)
    assert result.returncode == 2 and "requirements.min_yield" in result.stdout and "no [envelope]" in result.stdout


def test_envelope_without_plot_does_not_import_matplotlib(paper_path):
    code = ("import sys; from levtune import cli; cli.run(['envelope', sys.argv[1], '--json']); "
            "print('matplotlib' in sys.modules, file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", code, str(paper_path)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert done.returncode == 0 and done.stderr.strip().endswith("False"), done.stderr


# --- the fuzz contract (tests/fuzz.py) for the [envelope] keys ------------------------------

ENVELOPE_LEAVES = [(path, value) for path, value in fuzz.leaves(tomllib.loads(SMALL)) if path[0] == "envelope"]


@pytest.mark.parametrize("examples", slow.examples(10, 40))
def test_mutated_envelopes_keep_the_fuzz_contract(examples, tmp_path_factory):
    slow.run_examples(_mutated_envelopes_keep_the_fuzz_contract, examples, {"seed": st.integers(0, 2**32 - 1)},
                      fixed={"tmp_path_factory": tmp_path_factory})


def _mutated_envelopes_keep_the_fuzz_contract(seed, tmp_path_factory):
    rng = random.Random(seed)
    folder = tmp_path_factory.mktemp("fuzz")
    config = folder / "paper.toml"
    config.write_text(SMALL, encoding="utf-8")
    path, original = rng.choice(ENVELOPE_LEAVES)
    numeric = isinstance(original, (int, float)) and not isinstance(original, bool)
    # As fuzz.make_case: a value that is never a number only where a number belongs ([1, 2] is
    # a valid temperature range)
    kind = rng.choice(["delete", "extreme", "unit", "unknown-key"] + (["never-a-number"] if numeric else []))
    value = {"delete": None, "extreme": rng.choice(fuzz.EXTREME), "unit": rng.choice(fuzz.UNIT_STRINGS),
             "never-a-number": rng.choice(fuzz.NEVER_A_NUMBER), "unknown-key": 1}[kind]
    command = rng.choice([("envelope", "--csv", "{out}/e.csv"), ("check",), ("envelope", "--json")])
    case = fuzz.Case(config, path, kind, value, command)
    run = folder / "run"
    run.mkdir()
    outcome = fuzz.run_case(case, run)
    assert not outcome.problem, (outcome.problem, case, outcome.stderr[-2000:])
