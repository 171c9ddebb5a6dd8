"""levtune check: requirements on the as-run loop, exit codes, formats, TOML lines, header gate."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from conftest import CONFIGS, PAPER_CONFIG, run_cli

from levtune.commands import check, check_output
from levtune.config import Requirements, parse_config
from levtune.errors import ConfigError

PAPER_TEXT = PAPER_CONFIG.read_text(encoding="utf-8")
PAPER_NO_REQUIREMENTS = PAPER_TEXT.split("\n[requirements]")[0] + "\n"


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def with_requirements(body: str) -> str:
    return PAPER_NO_REQUIREMENTS + "\n[requirements]\n" + body


def results_by_key(report):
    return {r.key: r for r in report.results}


def line_of(text: str, start: str) -> int:
    return next(i for i, row in enumerate(text.splitlines(), 1) if row.startswith(start))


@pytest.fixture(scope="module")
def paper_defaults(tmp_path_factory):
    """The paper config without its [requirements] section: the defaults apply."""
    path = write(tmp_path_factory.mktemp("defaults"), "paper.toml", PAPER_NO_REQUIREMENTS)
    return path, check.check_file(str(path))


# ---------------------------------------------------------------------------------------------
# Requirements and defaults


def test_defaults_fail_the_paper_design_with_its_real_margins(paper_defaults, paper_design):
    path, report = paper_defaults
    assert report.status == "fail"
    r = results_by_key(report)
    assert set(r) == {"stability", "requirements.min_phase_margin", "requirements.min_gain_margin_lower",
                      "requirements.min_gain_margin_upper", "requirements.min_voltage_reserve",
                      "requirements.max_iso14839_zone", "requirements.step_gap"}
    assert r["requirements.step_gap"].passed and r["requirements.step_gap"].default
    a = paper_design.closed_loop  # the as-run model (c) decides
    pm = r["requirements.min_phase_margin"]
    assert pm.status == "fail" and pm.default and pm.required == 30.0
    assert pm.measured == pytest.approx(a.phase_margin_deg) and pm.measured == pytest.approx(21.08, abs=0.05)
    assert "phase margin 21.1°" in pm.message and "≥ 30°" in pm.message and "(default)" in pm.message
    zone = r["requirements.max_iso14839_zone"]
    assert zone.status == "fail" and zone.measured == "B" and zone.required == "A"
    assert r["requirements.min_gain_margin_lower"].measured == pytest.approx(a.gain_margin_lower_db)
    assert r["requirements.min_gain_margin_upper"].measured == pytest.approx(a.gain_margin_upper_db)
    assert r["requirements.min_gain_margin_lower"].passed and r["requirements.min_gain_margin_upper"].passed
    assert r["stability"].passed
    # Findings on defaults point at the gain that trades them: gap_loop.kc.
    assert pm.line == line_of(PAPER_TEXT, "kc = ")
    assert check.exit_code([report]) == 1


def test_defaults_are_the_documented_ones():
    req = Requirements()
    assert (req.min_phase_margin, req.min_gain_margin_lower, req.min_gain_margin_upper) == (30.0, 6.0, 6.0)
    assert req.max_iso14839_zone == "A"
    assert req.min_delay_margin is req.max_peak_sensitivity is req.min_damping is None
    assert req.min_bandwidth_separation is req.max_step_current is None
    assert req.min_voltage_reserve == 0.2 and req.step_gap == 1e-4


def paper_variant(kc: float) -> str:
    """The paper config without [requirements], at ``kc``, with the computed current gains."""
    text = PAPER_NO_REQUIREMENTS.replace("kc = 3.5 ", f"kc = {kc} ")
    return "\n".join(row for row in text.splitlines() if not row.startswith("applied_")) + "\n"


@pytest.mark.parametrize("kc, missed", [
    (3.5, None),  # PM 32.5 deg, gain margins 6.57 / 7.57 dB, Ms 2.20 (zone A): meets every default
    (3.0, "lower gain margin 4.68 dB (want >= 6)"),  # PM 34.4 deg, Ms 1.92, but 4.68 dB
])
def test_design_warns_exactly_when_check_fails_a_default(tmp_path, kc, missed):
    # One set of defaults: design's "marginal as run" is check's default requirements, not Ms > 2.
    from levtune.pipeline.run import design

    text = paper_variant(kc)
    warnings = [w for w in design(parse_config(text)).warnings if w.startswith("marginal as run")]
    report = check.check_file(str(write(tmp_path, "v.toml", text)))
    assert report.status == ("pass" if missed is None else "fail"), [r.message for r in report.failures]
    assert all(r.default for r in report.failures)
    if missed is None:
        assert warnings == []
    else:
        (warning,) = warnings
        assert missed in warning and "peak sensitivity" not in warning
        assert [r.key for r in report.failures] == ["requirements.min_gain_margin_lower"]


def test_design_and_check_print_the_same_defaults(tmp_path):
    from levtune.config.requirements import DEFAULT_MAX_ISO14839_ZONE, DEFAULT_MIN_GAIN_MARGIN, DEFAULT_MIN_PHASE_MARGIN
    from levtune.pipeline.defaults import defaults_text

    text = defaults_text()
    assert text == ("phase margin ≥ 30°, lower and upper gain margins ≥ 6 dB, ISO 14839-3 zone A (Ms < 3), "
                    "voltage reserve ≥ 20 % of drive.dc_link at a 0.1 mm gap step, and (check) that step on the "
                    "nonlinear plant without saturation or end-stop contact")
    req = Requirements()
    assert (req.min_phase_margin, req.min_gain_margin_lower, req.min_gain_margin_upper, req.max_iso14839_zone) == \
        (DEFAULT_MIN_PHASE_MARGIN, DEFAULT_MIN_GAIN_MARGIN, DEFAULT_MIN_GAIN_MARGIN, DEFAULT_MAX_ISO14839_ZONE)
    path = write(tmp_path, "v.toml", paper_variant(3.5))
    designed = run_cli("design", path)
    assert designed.returncode == 0 and " ".join(designed.stdout.split()).endswith(
        f"levtune's default requirements: {text}"), designed.stdout
    assert "but marginal" not in designed.stdout  # the computed gains meet the defaults
    checked = run_cli("check", path)
    assert checked.returncode == 0 and f"defaults (for the keys [requirements] leaves out): {text}\n" in checked.stdout
    data = json.loads(run_cli("design", path, "--json").stdout)
    assert data["default_requirements"] == {"min_phase_margin": 30.0, "min_gain_margin_lower": 6.0,
                                            "min_gain_margin_upper": 6.0, "max_iso14839_zone": "A",
                                            "min_voltage_reserve": 0.2, "step_gap": 1e-4}


@pytest.mark.slow
def test_every_bundled_config_passes_its_requirements():
    """.ci/run gates on this: every bundled config must pass (those that miss the defaults record
    their real margins in an explicit [requirements] section)."""
    result = run_cli("check", CONFIGS)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 failed, 0 invalid" in result.stdout
    assert result.stdout.count(": ok (") == len(list(CONFIGS.glob("*.toml")))


def test_the_paper_config_records_why_it_relaxes_the_defaults():
    section = PAPER_TEXT.split("\n[requirements]")[1]
    assert "does NOT meet levtune's default requirements" in section
    assert 'max_iso14839_zone = "B"' in section
    report = check.check_file(str(PAPER_CONFIG))
    assert report.status == "pass"
    assert not any(r.default for r in report.results if r.key != "stability"
                   and r.key.split(".")[1] in ("min_phase_margin", "max_iso14839_zone"))


def test_keys_not_set_keep_their_defaults(tmp_path):
    path = write(tmp_path, "c.toml", with_requirements('min_phase_margin = "20 deg"\n'))
    r = results_by_key(check.check_file(str(path)))
    assert r["requirements.min_phase_margin"].passed and not r["requirements.min_phase_margin"].default
    assert r["requirements.min_phase_margin"].line == line_of(path.read_text(), "min_phase_margin")
    zone = r["requirements.max_iso14839_zone"]
    assert zone.status == "fail" and zone.default  # zone A still required


def test_every_requirement_is_measured_on_model_c(tmp_path, paper_design):
    text = with_requirements(
        'min_phase_margin = "0.35 rad"\nmin_gain_margin_lower = "6 dB"\nmin_gain_margin_upper = 6\n'
        'min_delay_margin = "1.8 ms"\nmax_peak_sensitivity = 3.1\nmax_iso14839_zone = "B"\n'
        "min_damping = 0.3\nmin_bandwidth_separation = 2.5\n")
    report = check.check_file(str(write(tmp_path, "c.toml", text)))
    r = results_by_key(report)
    a = paper_design.closed_loop
    assert report.status == "pass", [x.message for x in report.failures]
    assert r["requirements.min_phase_margin"].required == pytest.approx(math.degrees(0.35))
    assert r["requirements.min_delay_margin"].measured == pytest.approx(a.delay_margin_s)
    assert r["requirements.max_peak_sensitivity"].measured == pytest.approx(a.peak_sensitivity)
    # Damping of the least-damped closed-loop pair, never the target oscillator's zeta (-0.65).
    damping = r["requirements.min_damping"]
    assert damping.measured == pytest.approx(a.dominant.zeta) == pytest.approx(0.339, abs=1e-3)
    assert abs(damping.measured) != pytest.approx(abs(paper_design.gap_loop.pid.target_zeta), abs=0.05)
    separation = r["requirements.min_bandwidth_separation"]
    assert separation.measured == pytest.approx(paper_design.current_loop_bandwidth / a.crossover)
    assert "current loop 82.4 Hz" in separation.message


@pytest.mark.parametrize("key, value, word", [
    ("min_phase_margin", "25 deg", "phase margin 21.1°"),
    ("min_gain_margin_upper", "7 dB", "upper gain margin 6.73 dB"),
    ("min_delay_margin", 2e-3, "delay margin 1.884 ms"),
    ("max_peak_sensitivity", 3.0, "Ms 3.07"),
    ("min_damping", 0.4, "damping 0.339"),
    ("min_bandwidth_separation", 5, "bandwidth separation 2.65"),
])
def test_each_requirement_can_fail(tmp_path, key, value, word):
    shown = f'"{value}"' if isinstance(value, str) else value
    base = 'max_iso14839_zone = "B"\n' + ("" if key == "min_phase_margin" else 'min_phase_margin = "20 deg"\n')
    text = with_requirements(f"{base}{key} = {shown}\n")
    report = check.check_file(str(write(tmp_path, "c.toml", text)))
    failures = {r.key: r for r in report.failures}
    assert list(failures) == [f"requirements.{key}"]
    assert word in failures[f"requirements.{key}"].message
    assert failures[f"requirements.{key}"].line == line_of(text, key)


def test_discrete_instability_is_a_failed_requirement_not_a_config_error(tmp_path):
    text = PAPER_NO_REQUIREMENTS.replace("sample_time = 1e-3 ", "sample_time = 4e-3 ")
    report = check.check_file(str(write(tmp_path, "slow.toml", text)))
    assert [r.key for r in report.results] == ["stability"]
    (r,) = report.results
    assert r.status == "fail" and "not stable as run" in r.message and "0.004 s" in r.message
    assert r.line == line_of(text, "kc = ")
    assert check.exit_code([report]) == 1


def test_stability_reports_the_largest_pole_magnitude(paper_defaults, paper_design):
    r = results_by_key(paper_defaults[1])["stability"]
    radius = max(np.abs(paper_design.closed_loop.poles_z).max(), np.abs(paper_design.current_loop_analysis.poles_z).max())
    assert f"largest |z| {radius:.4f} < 1" in r.message
    assert "gap loop 1 ms, current loop 50 µs" in r.message


# ---------------------------------------------------------------------------------------------
# Step current


def test_step_current_uses_the_simulated_gap_step_against_the_limits(tmp_path, paper_design):
    from levtune.commands.simulate import step_current
    from levtune.simulation.linear import gap_step

    full = step_current(paper_design, 0.1e-3)  # the nonlinear plant as run, the whole default duration
    path = write(tmp_path, "c.toml", with_requirements(
        'min_phase_margin = 20\nmax_iso14839_zone = "B"\nstep_gap = "0.1 mm"\n'))
    r = results_by_key(check.check_file(str(path)))["requirements.step_gap"]
    assert r.passed and r.unit == "A" and r.required == [-2.5, 5.0]  # drive.current_limits
    assert r.measured == [full.current.min(), full.current.max()]
    # the linearised plant peaks at 1.379 A; the actuator's force law, about 7 % lower
    assert gap_step(paper_design, 0.1e-3).current.max() == pytest.approx(1.379, abs=1e-3)
    assert r.measured[1] == pytest.approx(1.283, abs=1e-3)

    path = write(tmp_path, "d.toml", with_requirements(
        'min_phase_margin = 20\nmax_iso14839_zone = "B"\nstep_gap = 0.1e-3\nmax_step_current = "1.2 A"\n'))
    report = check.check_file(str(path))
    (failure,) = report.failures
    assert failure.key == "requirements.max_step_current" and failure.required == [-1.2, 1.2]
    assert "peak |i| 1.28 A" in failure.message and "within [-1.2 A, 1.2 A]" in failure.message
    assert failure.line == line_of(path.read_text(), "max_step_current")


def test_step_current_fails_when_the_current_command_saturates(tmp_path):
    path = write(tmp_path, "c.toml", with_requirements(
        'min_phase_margin = 20\nmax_iso14839_zone = "B"\nstep_gap = "0.3 mm"\n'))
    (failure,) = check.check_file(str(path)).failures
    assert failure.key == "requirements.step_gap"
    assert "hit drive.current_limits (saturated)" in failure.message


@pytest.mark.parametrize("name", ["rickwaertz2021", "ahmed2016-pd", "ahmed2016-state-feedback",
                                  "ahmed2016-zero-power", "ahmed2016-observer-dob"])
def test_the_step_current_is_levtune_simulates_step_over_the_whole_default_duration(name):
    from levtune.config import Scenario, load_config
    from levtune.pipeline.run import design
    from levtune.simulation import engine, linear, plant_table, scenarios

    d = design(load_config(CONFIGS / f"{name}.toml"), reference_models=False)
    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, Scenario(kind="step", step=0.1e-3))
    traces = engine.simulate(d, table, inp, engine.Options(noise=False))
    fast = check.step_response(d, 0.1e-3)
    assert fast.current.size == linear.gap_step(d, 0.1e-3).current.size  # the default duration
    assert np.array_equal(fast.current, traces.current[0])


def thesis_with_requirements(name: str, body: str, *edits) -> str:
    text = (CONFIGS / f"{name}.toml").read_text(encoding="utf-8").split("\n[requirements]")[0]
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text + "\n[requirements]\nmin_phase_margin = 5\nmin_gain_margin_lower = 1\n" \
        'min_gain_margin_upper = 1\nmax_iso14839_zone = "D"\n' + body


@pytest.mark.parametrize("name", ["ahmed2016-state-feedback", "ahmed2016-zero-power"])
def test_step_current_of_voltage_output_loops_checks_the_coil_current(tmp_path, name):
    # No current command: the peak |coil current| of the simulated step is checked against
    # drive.current_limits and max_step_current, and the finding says the saturation part is skipped.
    from levtune.commands.simulate import step_current
    from levtune.config import load_config
    from levtune.pipeline.run import design

    full = step_current(design(load_config(CONFIGS / f"{name}.toml"), reference_models=False), 0.1e-3)
    path = write(tmp_path, "c.toml", thesis_with_requirements(name, 'step_gap = "0.1 mm"\n'))
    r = results_by_key(check.check_file(str(path)))["requirements.step_gap"]
    assert r.passed and r.required == [-2.0, 9.0]  # drive.current_limits
    assert r.measured == [full.current.min(), full.current.max()]
    assert "commands the coil voltage, so there is no current command whose saturation could be checked" in r.message
    zero_power = name == "ahmed2016-zero-power"
    assert ("release 100 µm from equilibrium (zero power: no gap set point)" in r.message) == zero_power
    peak = max(abs(full.current.min()), abs(full.current.max()))
    path = write(tmp_path, "d.toml", thesis_with_requirements(
        name, f'step_gap = "0.1 mm"\nmax_step_current = {0.9 * peak:.6g}\n'))
    (failure,) = check.check_file(str(path)).failures
    assert failure.key == "requirements.max_step_current"
    low, high = max(-2.0, -0.9 * peak), min(9.0, 0.9 * peak)
    assert failure.required == [pytest.approx(low, rel=1e-5), pytest.approx(high, rel=1e-5)]
    assert "no current command" in failure.message


def test_step_current_of_a_thesis_cascade_checks_its_current_command(tmp_path):
    # The CDM cascade has a current command: a step that drives it into drive.current_limits
    # fails as saturated, a small one passes without the voltage-loop remark.
    limits = ("current_limits = [-2.0, 9.0]", "current_limits = [0.0, 5.0]")
    path = write(tmp_path, "c.toml", thesis_with_requirements("ahmed2016-pd", 'step_gap = "0.1 mm"\n', limits))
    r = results_by_key(check.check_file(str(path)))["requirements.step_gap"]
    assert r.passed and r.required == [0.0, 5.0] and "no current command" not in r.message
    path = write(tmp_path, "d.toml", thesis_with_requirements("ahmed2016-pd", 'step_gap = "1 mm"\n', limits))
    (failure,) = check.check_file(str(path)).failures
    assert failure.key == "requirements.step_gap"
    assert "hit drive.current_limits (saturated)" in failure.message


def test_the_default_step_runs_on_the_nonlinear_plant_and_names_the_voltage_limit_first(tmp_path):
    # No step_gap in the config: the default 0.1 mm step still runs. The heavy starter's link
    # saturates first (holding takes 29.2 of 30 V), then the gap controller's current command
    # runs into its limit, then the carrier falls onto its far stop.
    from test_voltage_headroom import heavy_starter

    path = write(tmp_path, "heavy.toml", heavy_starter())
    report = check.check_file(str(path))
    step = results_by_key(report)["requirements.step_gap"]
    assert step.status == "fail" and step.default and step.line == line_of(path.read_text(), "kc = ")
    message = step.message
    assert message.startswith("step of 100 µm on the nonlinear plant as run; the coil voltage reached ±drive.dc_link "
                              "(30 V) at "), message
    voltage, current = message.index("voltage reached"), message.index("the current reference hit drive.current_limits")
    assert voltage < current < message.index("the carrier touched an end stop") and ", then " in message
    assert message.endswith("without saturating or touching an end stop (default)")


def test_the_step_fails_on_an_end_stop_contact_without_saturation(tmp_path):
    # The paper design overshoots a 0.1 mm step by about 20 µm: a far stop at 1.22 mm is touched.
    text = PAPER_TEXT.replace("gap_range = [0.5e-3, 1.5e-3]", "gap_range = [0.5e-3, 1.22e-3]")
    assert text != PAPER_TEXT
    (failure,) = check.check_file(str(write(tmp_path, "near.toml", text))).failures
    assert failure.key == "requirements.step_gap" and not failure.default  # the paper config sets step_gap
    assert "the carrier touched an end stop of actuator.gap_range at" in failure.message
    assert "voltage reached" not in failure.message and "current reference hit" not in failure.message
    lower, upper = failure.measured
    assert -2.5 <= lower and upper <= 5.0  # within the current limits: the contact alone fails it


def test_step_requirement_keys_are_validated(tmp_path):
    # max_step_current alone limits the default 0.1 mm step
    path = write(tmp_path, "c.toml", with_requirements('min_phase_margin = 20\nmax_iso14839_zone = "B"\n'
                                                       'max_step_current = "1.2 A"\n'))
    (failure,) = check.check_file(str(path)).failures
    assert failure.key == "requirements.max_step_current" and "step of 100 µm" in failure.message
    with pytest.raises(ConfigError, match="must not be 0") as info:
        parse_config(with_requirements("step_gap = 0\n"))
    assert info.value.key == "requirements.step_gap"


# ---------------------------------------------------------------------------------------------
# Bad input and exit codes


@pytest.mark.parametrize("body, key, words", [
    ("min_phase_margn = 30\n", "requirements.min_phase_margn", "did you mean 'min_phase_margin'"),
    ('min_delay_margin = "2 mm"\n', "requirements.min_delay_margin", "is a length, expected a time"),
    ('min_phase_margin = "30 dB"\n', "requirements.min_phase_margin", "as an angle"),
    ('min_gain_margin_lower = "6 V"\n', "requirements.min_gain_margin_lower", "as a gain margin"),
    ('min_damping = "30 deg"\n', "requirements.min_damping", "valid number"),
    ('max_iso14839_zone = "E"\n', "requirements.max_iso14839_zone", "'A', 'B', 'C' or 'D'"),
])
def test_bad_requirements_are_config_errors(tmp_path, body, key, words):
    path = write(tmp_path, "bad.toml", with_requirements(body))
    report = check.check_file(str(path))
    (r,) = report.results
    assert r.status == "error" and r.key == key and words in r.message
    assert r.line == line_of(path.read_text(), key.split(".")[1])
    assert check.exit_code([report]) == 2


def test_mixed_valid_failing_and_invalid_configs_all_reported_exit_2(tmp_path):
    write(tmp_path, "a_ok.toml", PAPER_TEXT)
    write(tmp_path, "b_fails.toml", PAPER_NO_REQUIREMENTS)
    write(tmp_path, "c_invalid.toml", PAPER_NO_REQUIREMENTS.replace("mass = 5.3", 'mass = "5.3 m"'))
    write(tmp_path, "d_syntax.toml", "[actuator\nname = 1\n")
    result = run_cli("check", tmp_path)
    assert result.returncode == 2, result.stdout + result.stderr
    out = result.stdout
    assert f"{tmp_path / 'a_ok.toml'}: ok" in out
    assert f"{tmp_path / 'b_fails.toml'}:{line_of(PAPER_TEXT, 'kc = ')}: requirements.min_phase_margin:" in out
    mass_line = line_of(PAPER_TEXT, "mass = ")
    assert f"{tmp_path / 'c_invalid.toml'}:{mass_line}: actuator.mass: error:" in out
    assert "'5.3 m' is a length, expected a mass" in out
    assert f"{tmp_path / 'd_syntax.toml'}:1: error: TOML syntax error" in out
    assert "4 configs, 1 passed, 1 failed, 2 invalid" in out
    assert result.stderr == ""


def test_exit_codes_0_1_2():
    ok = check.ConfigReport("a", "x", (check.Result("k", "n", "pass", 1, 1, "", ">=", False, "m", "a", 1),))
    fail = check.ConfigReport("b", "x", (check.Result("k", "n", "fail", 0, 1, "", ">=", False, "m", "b", 1),))
    error = check.ConfigReport("c", None, (check.Result("k", "n", "error", None, None, "", "", False, "m", "c", 1),))
    assert check.exit_code([ok]) == 0
    assert check.exit_code([ok, fail]) == 1
    assert check.exit_code([fail, error, ok]) == 2
    assert check.exit_code([]) == 2


def test_missing_path_and_empty_directory(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("not a config")
    result = run_cli("check", PAPER_CONFIG, tmp_path / "nope.toml", empty)
    assert result.returncode == 2
    assert f"{tmp_path / 'nope.toml'}:1: error: no such file or directory" in result.stdout
    assert f"{empty}:1: error: no *.toml config under this directory" in result.stdout
    assert f"{PAPER_CONFIG}: ok" in result.stdout  # the others are still checked


def test_wrong_calls_exit_2(tmp_path):
    assert run_cli("check").returncode == 2
    result = run_cli("check", PAPER_CONFIG, "--format", "xml")
    assert result.returncode == 2 and "xml" in result.stderr
    result = run_cli("check", PAPER_CONFIG, "--headers", tmp_path / "missing")
    assert result.returncode == 2 and "--headers must be an existing directory" in result.stderr


def test_directory_mode_is_recursive_sorted_and_skips_hidden(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / ".git").mkdir()
    write(tmp_path, "b.toml", PAPER_TEXT)
    write(tmp_path / "sub", "a.toml", PAPER_TEXT)
    write(tmp_path / ".git", "x.toml", "broken")
    found = [f for f, _ in check.config_paths([tmp_path])]
    assert found == [str(tmp_path / "b.toml"), str(tmp_path / "sub" / "a.toml")]


# ---------------------------------------------------------------------------------------------
# Formats


@pytest.fixture(scope="module")
def mixed_reports(tmp_path_factory):
    root = tmp_path_factory.mktemp("mixed")
    write(root, "a.toml", PAPER_TEXT)
    write(root, "b.toml", PAPER_NO_REQUIREMENTS)
    write(root, "c.toml", with_requirements("min_phase_margn = 1\n"))
    return root, check.check_paths([root])


def test_github_annotations_point_at_the_toml_line(mixed_reports):
    root, reports = mixed_reports
    out = check_output.format_github(reports)
    kc = line_of(PAPER_TEXT, "kc = ")
    assert (f"::error file={root / 'b.toml'},line={kc},title=levtune check%3A requirements.min_phase_margin"
            f"::phase margin 21.1° as run (loop cut at i_ref), required ≥ 30° (default)") in out.splitlines()
    typo = line_of(with_requirements("min_phase_margn = 1\n"), "min_phase_margn")
    assert any(row.startswith(f"::error file={root / 'c.toml'},line={typo},title=levtune check%3A "
                              "requirements.min_phase_margn (invalid config)::unknown key")
               for row in out.splitlines())
    assert out.rstrip().endswith("3 configs, 1 passed, 1 failed, 1 invalid")


def test_github_escapes_workflow_command_syntax():
    r = check.Result("a,b", "n", "fail", 0, 1, "", ">=", False, "50% done\nnext", "x:y.toml", 3)
    out = check_output.format_github([check.ConfigReport("x:y.toml", "x", (r,))])
    assert out.splitlines()[0] == "::error file=x%3Ay.toml,line=3,title=levtune check%3A a%2Cb::50%25 done%0Anext"


def test_json_is_one_object_per_config(mixed_reports):
    root, reports = mixed_reports
    data = json.loads(check_output.format_json(reports))
    assert [d["file"] for d in data] == [str(root / n) for n in ("a.toml", "b.toml", "c.toml")]
    assert [d["status"] for d in data] == ["pass", "fail", "error"]
    pm = next(r for r in data[1]["results"] if r["key"] == "requirements.min_phase_margin")
    assert pm["status"] == "fail" and pm["unit"] == "deg" and pm["relation"] == ">=" and pm["default"]
    assert pm["measured"] == pytest.approx(21.08, abs=0.05) and pm["required"] == 30
    assert data[2]["actuator"] is None and data[2]["results"][0]["status"] == "error"


def test_junit_xml_counts_and_failures(mixed_reports):
    root, reports = mixed_reports
    tree = ET.fromstring(check_output.format_junit(reports))
    assert tree.tag == "testsuites"
    suites = tree.findall("testsuite")
    assert [s.get("name") for s in suites] == [str(root / n) for n in ("a.toml", "b.toml", "c.toml")]
    assert [(s.get("failures"), s.get("errors")) for s in suites] == [("0", "0"), ("2", "0"), ("0", "1")]
    assert int(tree.get("tests")) == sum(len(r.results) for r in reports)
    failure = suites[1].find("testcase[@name='requirements.min_phase_margin']/failure")
    assert failure is not None and "phase margin 21.1°" in failure.get("message")
    assert suites[2].find("testcase/error") is not None


def test_output_file_gets_the_format_and_stdout_the_text(tmp_path):
    report = tmp_path / "report.xml"
    result = run_cli("check", PAPER_CONFIG, "--format", "junit", "--output", report)
    assert result.returncode == 0
    assert ET.parse(report).getroot().get("failures") == "0"
    assert f"{PAPER_CONFIG}: ok" in result.stdout


def test_text_report_is_deterministic(mixed_reports):
    _, reports = mixed_reports
    assert check_output.format_text(reports) == check_output.format_text(reports)
    assert check_output.format_junit(reports) == check_output.format_junit(reports)


# ---------------------------------------------------------------------------------------------
# Header gate


def test_header_gate_passes_fails_with_a_diff_and_requires_the_header(tmp_path):
    config = write(tmp_path, "paper.toml", PAPER_TEXT)
    headers = tmp_path / "include"
    headers.mkdir()
    exported = run_cli("export-header", config, "-o", headers / "paper.h")
    assert exported.returncode == 0, exported.stderr
    ok = run_cli("check", config, "--headers", headers)
    assert ok.returncode == 0, ok.stdout
    assert "ok (12 checks passed)" in ok.stdout  # eleven requirements (step_gap is set) and the header

    # The config changes (K_r), the committed header does not: exit 1 with a unified diff.
    write(tmp_path, "paper.toml", PAPER_TEXT.replace("gain = 0.5e-3 ", "gain = 0.4e-3 "))
    stale = run_cli("check", config, "--headers", headers)
    assert stale.returncode == 1
    assert f"{headers / 'paper.h'}:" in stale.stdout and "differs from the one" in stale.stdout
    assert f"--- {headers / 'paper.h'} (committed)" in stale.stdout
    assert any(row.startswith("-") and "phase margin 21.1 deg" in row for row in stale.stdout.splitlines())
    assert any(row.startswith("+") and "phase margin 21.2 deg" in row for row in stale.stdout.splitlines())
    github = run_cli("check", config, "--headers", headers, "--format", "github")
    (annotation,) = [row for row in github.stdout.splitlines() if "title=levtune check%3A header" in row]
    assert annotation.startswith(f"::error file={headers / 'paper.h'},line=")

    (headers / "paper.h").unlink()
    missing = run_cli("check", config, "--headers", headers)
    assert missing.returncode == 1 and "is missing; run levtune export-header" in missing.stdout


REFORMATTED = [  # the same values written differently: comments, layout, key order, units, defaults
    ("# Rickwärtz, Kolb", "# A comment edited, and one added.\n# Rickwärtz, Kolb"),
    ("mass = 5.3                        # kg, effective moving mass (Table 1, lever included)",
     'mass = "5.3 kg"'),
    ("inductance = 389e-6               # H, measured (Table 1; ERRATA 000-9)", 'inductance = "389 uH"  # measured'),
    ("dc_link = 30.0                    # V (Table 1)\npwm_frequency = 10e3              # Hz (Table 1)",
     "pwm_frequency = 10_000.0\n\n   dc_link   =   30"),
    ("tn_over_tv = 9                    # T_N = 90 ms = 9 T_V (Sec. 4.1)\n", ""),  # 9 is the default
]


def _export_paper(tmp_path):
    config = write(tmp_path, "paper.toml", PAPER_TEXT)
    headers = tmp_path / "include"
    headers.mkdir()
    exported = run_cli("export-header", config, "-o", headers / "paper.h")
    assert exported.returncode == 0, exported.stderr
    return config, headers


def test_header_stays_valid_when_only_comments_and_layout_change(tmp_path):
    from levtune.config import parse_config
    from levtune.firmware import header

    config, headers = _export_paper(tmp_path)
    text = PAPER_TEXT
    for old, new in REFORMATTED:
        assert old in text, old
        text = text.replace(old, new, 1)
    assert text != PAPER_TEXT
    assert header.config_sha256(parse_config(text)) == header.config_sha256(parse_config(PAPER_TEXT))
    write(tmp_path, "paper.toml", text)
    ok = run_cli("check", config, "--headers", headers)
    assert ok.returncode == 0, ok.stdout
    assert "paper.toml: ok (" in ok.stdout


@pytest.mark.parametrize("old, new", [
    ('min_phase_margin = "20 deg"', 'min_phase_margin = "19 deg"'),  # no gain changes: the hash alone
    ("mass = 5.3 ", "mass = 5.31 "),
    ('name = "rwth-hybrid-actuator"', 'name = "rwth-hybrid-actuator-b"'),
    ("gain = 0.5e-3 ", 'gain = "0.5001 mm/(A*s)" '),
])
def test_any_value_change_invalidates_the_header(tmp_path, old, new):
    config, headers = _export_paper(tmp_path)
    assert old in PAPER_TEXT, old
    write(tmp_path, "paper.toml", PAPER_TEXT.replace(old, new, 1))
    stale = run_cli("check", config, "--headers", headers)
    assert stale.returncode == 1 and "differs from the one" in stale.stdout, stale.stdout
    changed = [row for row in stale.stdout.splitlines() if row.startswith(("-", "+")) and not row.startswith(("---", "+++"))]
    assert any(row.startswith("- * sha256") for row in changed) and any(row.startswith("+ * sha256") for row in changed)
    if "min_phase_margin" in old:
        assert len(changed) == 2, changed  # the design is the same: only the hash tells


@pytest.mark.parametrize("options", [["--target", "stm32"], ["--target", "c2000", "--fixed", "q15", "--prefix", "mag_"],
                                     ["--target", "stm32", "--timer-clock", "170 MHz", "--fixed", "q31"]])
def test_header_gate_regenerates_with_the_options_the_header_records(tmp_path, options):
    config = write(tmp_path, "paper.toml", PAPER_TEXT)  # no [export]: the generic header by default
    headers = tmp_path / "include"
    headers.mkdir()
    committed = headers / "paper.h"
    assert run_cli("export-header", config, *options, "-o", committed).returncode == 0
    ok = run_cli("check", config, "--headers", headers)
    assert ok.returncode == 0, ok.stdout

    # A stale header: the fix check suggests writes the same kind of header again, not a generic one.
    write(tmp_path, "paper.toml", PAPER_TEXT.replace("gain = 0.5e-3 ", "gain = 0.4e-3 "))  # K_r
    stale = run_cli("check", config, "--headers", headers)
    assert stale.returncode == 1
    (finding,) = [r for r in stale.stdout.splitlines() if "differs from the one" in r]
    fix = finding.split("; run levtune ", 1)[1].split()
    assert fix[:2] == ["export-header", str(config)] and fix[-2:] == ["-o", str(committed)]
    assert "--target" in fix and fix[fix.index("--target") + 1] == options[1]
    diff = [row for row in stale.stdout.splitlines() if row.startswith(("-", "+")) and not row.startswith(("---", "+++"))]
    assert not any(" * target " in row or " * options " in row for row in diff), diff  # same target and options
    assert run_cli(*fix[:-2], "-o", committed).returncode == 0
    assert run_cli("check", config, "--headers", headers).returncode == 0
    text = committed.read_text()
    assert f"target     {options[1]} " in text
    if "--fixed" in options:
        assert f"fixed point {options[options.index('--fixed') + 1]}" in text
    if "--prefix" in options:
        assert "mag_gap_step(" in text


def test_recorded_options_read_back_and_an_unreadable_line_falls_back_to_the_config(tmp_path):
    from levtune.firmware import settings as st

    for s in (st.Settings(), st.Settings("stm32", "abc_", "q31", 170e6), st.Settings("c2000", "x1", None, 216e6, True)):
        line = f"/*\n * options    {st.options_text(s, s.force)}\n */\n"
        back = st.recorded_settings(line)
        assert back == (s if s.target == "stm32" else st.Settings(s.target, s.prefix, s.fixed, force=s.force))
    for bad in ("", "/*\n * target     stm32\n */", " * options    --target avr --prefix a_",
                " * options    --target stm32 --prefix 1a", " * options    --target stm32 --prefix a_ --bogus",
                " * options    --target stm32 --prefix a_ --timer-clock -5"):
        assert st.recorded_settings(bad) is None, bad
    # A header without the line (hand-made, or from an older levtune) is judged by [export].
    config = write(tmp_path, "paper.toml", PAPER_TEXT + '\n[export]\ntarget = "c2000"\n')
    headers = tmp_path / "include"
    headers.mkdir()
    assert run_cli("export-header", config, "-o", headers / "paper.h").returncode == 0
    text = (headers / "paper.h").read_text()
    assert " * options    --target c2000 --prefix levtune_\n" in text
    (headers / "paper.h").write_text(text.replace(" * options    --target c2000 --prefix levtune_\n", ""))
    stale = run_cli("check", config, "--headers", headers)
    assert stale.returncode == 1 and f"; run levtune export-header {config} -o {headers / 'paper.h'}" in stale.stdout
    assert "+ * options    --target c2000 --prefix levtune_" in stale.stdout


def test_header_gate_renders_exactly_what_export_header_renders(tmp_path):
    """check renders with the design it already has; it must equal header.render_header."""
    from levtune.config import load_config
    from levtune.firmware import header

    config = write(tmp_path, "p.toml", PAPER_TEXT + '\n[export]\ntarget = "stm32"\nprefix = "mag_"\n'
                   'file = "../firmware/maglev.h"\n')
    cfg = load_config(config)
    headers = tmp_path / "inc"
    headers.mkdir()
    (headers / "maglev.h").write_text(header.render_header(cfg, config), encoding="utf-8")
    report = check.check_file(str(config), headers)
    r = results_by_key(report)["header"]
    assert r.passed and r.file == str(headers / "maglev.h")  # [export] file's name, in DIR


def test_header_gate_is_skipped_when_there_is_no_design(tmp_path):
    config = write(tmp_path, "slow.toml", PAPER_NO_REQUIREMENTS.replace("sample_time = 1e-3 ", "sample_time = 4e-3 "))
    headers = tmp_path / "inc"
    headers.mkdir()
    report = check.check_file(str(config), headers)
    assert [r.key for r in report.results] == ["stability"]


# ---------------------------------------------------------------------------------------------
# TOML key -> line scanner


def test_key_lines_follow_tables_dotted_keys_and_multiline_values():
    text = "\n".join([
        "# comment [not.a.table]",                  # 1
        "[actuator]",                               # 2
        'name = "a # b = c"',                       # 3
        '"quoted key" = 1',                         # 4
        "gap_range = [",                            # 5
        "  0.5e-3,  # ] not the end",               # 6
        "  1.5e-3,",                                # 7
        "]",                                        # 8
        'notes = """',                              # 9
        "kc = 5",                                   # 10 (inside a string)
        '"""',                                      # 11
        "coil.turns = 140",                         # 12
        "inline = { x = 1, y = [1,",                # 13
        "  2] }",                                   # 14
        "[ gap_loop ]   # spaced",                  # 15
        "kc = 3.5",                                 # 16
        "[[points]]",                               # 17
        "x = 1",                                    # 18
        "[requirements]",                           # 19
        "min_phase_margin = '20 deg'",              # 20
    ])
    lines = check_output.key_lines(text)
    assert lines["actuator"] == 2 and lines["actuator.name"] == 3
    assert lines["actuator.quoted key"] == 4 and lines["actuator.gap_range"] == 5
    assert lines["actuator.notes"] == 9 and "actuator.kc" not in lines
    assert lines["actuator.coil"] == lines["actuator.coil.turns"] == 12
    assert lines["actuator.inline"] == 13
    assert lines["gap_loop"] == 15 and lines["gap_loop.kc"] == 16
    assert lines["points.x"] == 18 and lines["requirements.min_phase_margin"] == 20
    assert check_output.lookup_line(lines, "actuator.inline.y") == 13  # inside an inline table: its key
    assert check_output.lookup_line(lines, "gap_loop.sample_time") == 15  # absent key: its table
    assert check_output.lookup_line(lines, "zero_current.gain") == 1 and check_output.lookup_line(lines, "") == 1


def test_key_lines_of_every_bundled_config_match_tomllib():
    """Every scalar key tomllib reads is found, on a line that starts with that key."""
    import tomllib

    def leaves(data, prefix=()):
        for key, value in data.items():
            if isinstance(value, dict):
                yield from leaves(value, prefix + (key,))
            elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
                yield from leaves(value[0], prefix + (key,))  # an array of tables: key_lines names its first
            else:
                yield prefix + (key,)

    for path in CONFIGS.glob("*.toml"):
        text = path.read_text(encoding="utf-8")
        rows = text.splitlines()
        lines = check_output.key_lines(text)
        for parts in leaves(tomllib.loads(text)):
            line = lines[".".join(parts)]
            assert rows[line - 1].lstrip().startswith(parts[-1]), (path.name, parts, line)


# ---------------------------------------------------------------------------------------------
# Fast start


def test_check_does_not_import_heavy_modules():
    probe = (
        "import sys, runpy; sys.argv = ['levtune', 'check', sys.argv[1]]\n"
        "try:\n    runpy.run_module('levtune', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        "heavy = [m for m in ('control', 'scipy.signal', 'scipy.optimize', 'matplotlib') if m in sys.modules]\n"
        "print('HEAVY', heavy, file=sys.stderr)"
    )
    result = subprocess.run([sys.executable, "-c", probe, str(PAPER_CONFIG)], capture_output=True, text=True)
    assert "HEAVY []" in result.stderr, result.stderr[-500:]


def test_every_problem_of_an_invalid_config_is_a_finding_at_its_line(tmp_path):
    text = PAPER_TEXT.replace("mass = 5.3", "mass = -1").replace("dc_link = 30.0", 'dc_link = "30 mm"')
    path = write(tmp_path, "bad.toml", text)
    result = run_cli("check", path)
    assert result.returncode == 2
    errors = [line for line in result.stdout.splitlines() if ": error: " in line]
    assert errors == [
        f"{path}:{line_of(text, 'mass = ')}: actuator.mass: error: invalid value -1: Input should be greater than 0",
        f"{path}:{line_of(text, 'dc_link = ')}: drive.dc_link: error: '30 mm' is a length, expected a voltage, "
        "e.g. '30 V'",
    ]
    github = run_cli("check", path, "--format", "github").stdout
    assert github.count("::error file=") == 2 and f"line={line_of(text, 'dc_link = ')}," in github


def test_directory_mode_skips_toml_files_that_are_not_configs_and_says_so(tmp_path):
    from levtune.files import starter_config

    write(tmp_path, "pyproject.toml", '[project]\nname = "x"\n[tool.ruff]\nline-length = 120\n')
    (tmp_path / "src" / "pkg").mkdir(parents=True)
    write(tmp_path / "src" / "pkg", "starter.toml", starter_config())  # the package's own template
    write(tmp_path, "broken_other.toml", "[tool\nx = 1\n")  # not TOML, and no levtune table either
    ok = write(tmp_path, "ok.toml", PAPER_TEXT)
    no_drive = write(tmp_path, "no_drive.toml", PAPER_TEXT.replace("[drive]", "[drive_x]"))  # still a config
    broken = write(tmp_path, "broken.toml", "[actuator\nname = 1\n")  # a config with a syntax error
    edited = write(tmp_path, "edited.toml", starter_config().replace("mass = 5.3", "mass = 5.4"))
    result = run_cli("check", tmp_path)
    assert result.returncode == 2
    checked = {line.split(":")[0] for line in result.stdout.splitlines()[:-2]}  # not the defaults and summary lines
    assert checked == {str(ok), str(no_drive), str(broken), str(edited)}
    assert f"{no_drive}:{line_of(PAPER_TEXT, '[drive]')}: drive_x: error: unknown key; did you mean 'drive'?" \
        in result.stdout
    assert "5 configs" not in result.stdout and "levtune check: 4 configs" in result.stdout
    assert result.stderr.count("\n") == 1  # one line: how many and why
    assert result.stderr == (
        f"note: skipped 3 *.toml files that are not levtune configs: {tmp_path / 'broken_other.toml'}, "
        f"{tmp_path / 'pyproject.toml'} (no [actuator] or [drive] table); {tmp_path / 'src/pkg/starter.toml'} "
        "(the unedited starter config of levtune init)\n")


def test_a_named_file_is_checked_whatever_it_holds_and_a_dir_of_others_is_an_error(tmp_path):
    pyproject = write(tmp_path, "pyproject.toml", '[project]\nname = "x"\n')
    result = run_cli("check", pyproject)
    assert result.returncode == 2 and f"{pyproject}:1: project: error: unknown key" in result.stdout
    result = run_cli("check", tmp_path)
    assert result.returncode == 2
    assert f"{tmp_path}:1: error: no *.toml config under this directory (1 *.toml skipped" in result.stdout
    assert result.stderr.startswith("note: skipped 1 *.toml file that is not a levtune config: ")
