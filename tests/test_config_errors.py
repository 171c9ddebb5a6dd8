"""Bad input never produces a traceback: one clear message naming the file and the key, exit 2,
and no partial output file (issue 2, section 6)."""

from __future__ import annotations

import json

import pytest
from conftest import PAPER_CONFIG, run_cli

SOURCE = PAPER_CONFIG.read_text(encoding="utf-8")


def variant_file(tmp_path, old, new, name="actuator.toml"):
    assert old in SOURCE, old
    path = tmp_path / name
    path.write_text(SOURCE.replace(old, new, 1), encoding="utf-8")
    return path


CASES = [
    # (id, old text, new text, key named in the message, words the message must contain)
    ("toml-syntax", "kc = 3.5", "kc = = 3.5", "", ["TOML syntax error", "line 43", "column"]),
    ("unknown-key", "kc = 3.5", "kcc = 3.5", "gap_loop.kcc", ["unknown key", "did you mean 'kc'"]),
    ("missing-key", "mass = 5.3 ", "# mass removed ", "actuator.mass", ["required key is missing"]),
    ("unparseable-unit", "inductance = 389e-6", 'inductance = "389 mm2"', "actuator.coil.inductance",
     ["cannot read '389 mm2'", "'^' for powers"]),
    ("wrong-dimension", "inductance = 389e-6", 'inductance = "389 uF"', "actuator.coil.inductance",
     ["dimension", "expected H"]),
    ("area-without-caret", "pole_size = [0.02, 0.02]", 'pole_area = "400 mm2"', "actuator.magnet.pole_area",
     ["mm^2"]),
    ("nan", "mass = 5.3", "mass = nan", "actuator.mass", ["finite"]),
    ("inf", "dc_link = 30.0", "dc_link = inf", "drive.dc_link", ["finite"]),
    ("negative", "mass = 5.3", "mass = -5.3", "actuator.mass", ["greater than 0"]),
    ("zero", "resistance = 1.064", "resistance = 0", "actuator.coil.resistance", ["greater than 0"]),
    ("inverted-limits", "current_limits = [-2.5, 5.0]", "current_limits = [5.0, -2.5]",
     "drive.current_limits", ["min < max"]),
    ("inverted-gap-range", "gap_range = [0.5e-3, 1.5e-3]", "gap_range = [1.5e-3, 0.5e-3]",
     "actuator.gap_range", ["min < max"]),
    ("gap-outside-range", "gap = 1.1e-3", "gap = 2e-3", "actuator.gap", ["outside gap_range"]),
    ("sample-time-not-multiple", "sample_time = 1e-3", "sample_time = 1.01e-3", "gap_loop.sample_time",
     ["integer multiple"]),
    ("sample-time-shorter", "sample_time = 1e-3", "sample_time = 25e-6", "gap_loop.sample_time",
     ["integer multiple"]),
    ("kc-at-most-2", "kc = 3.5", "kc = 1.9", "gap_loop.kc", ["exists only for kc > 2"]),
    ("kc-unstable-as-run", "kc = 3.5", "kc = 30", "gap_loop.kc", ["unstable at kc = 30", "2.3 < kc < 8.5", "stable as run"]),
    ("zero-current-cannot-hold", "mass = 5.3", "mass = 15", "zero_current", ["nowhere to settle"]),
    ("bad-literal", 'method = "oscillator-pid"', 'method = "oscilator-pid"', "gap_loop.method",
     ["'oscillator-pid'"]),
    ("bias-outside-limits", "bias_current = 0.0", "bias_current = 6.0", "actuator.bias_current",
     ["outside drive.current_limits"]),
    ("pole-area-twice", "pole_size = [0.02, 0.02]", "pole_size = [0.02, 0.02]\npole_area = 4e-4",
     "actuator.magnet", ["exactly one of pole_area"]),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_message(tmp_path, case):
    _, old, new, key, words = case
    config = variant_file(tmp_path, old, new)
    out = tmp_path / "design.toml"
    result = run_cli("design", config, "--output", out)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert result.stdout == ""
    message = result.stderr.strip()
    assert message.startswith(f"error: {config}"), message
    if key:
        assert f": {key}: " in message, message
    for word in words:
        assert word in message, message
    assert len(message.splitlines()) <= 2 or len(message) < 400, message
    assert not out.exists()
    assert not list(tmp_path.glob(".design.toml.*"))


def test_missing_file(tmp_path):
    result = run_cli("design", tmp_path / "nope.toml")
    assert result.returncode == 2
    assert "no such file" in result.stderr and "Traceback" not in result.stderr


UNIT_CASES = [
    ("inductance = 389e-6", 'inductance = "389 uH"'),
    ("inductance = 389e-6", 'inductance = "389 µH"'),
    ("gap = 1.1e-3 ", 'gap = "1.1 mm" '),
    ("pwm_frequency = 10e3", 'pwm_frequency = "10 kHz"'),
    ("remanence = 0.87", 'remanence = "0.87 T"'),
    ("pole_size = [0.02, 0.02]", 'pole_area = "400 mm^2"'),
    ("gain = 0.5e-3", 'gain = "0.5 mm/(A*s)"'),
    ("sample_time = 50e-6", 'sample_time = "50 us"'),
    ("mass = 5.3", 'mass = "5300 g"'),
]


@pytest.mark.parametrize("old, new", UNIT_CASES, ids=[n for _, n in UNIT_CASES])
def test_unit_strings_give_the_same_design(tmp_path, old, new, paper_design):
    from levtune.config import load_config
    from levtune.pipeline.run import design

    d = design(load_config(variant_file(tmp_path, old, new)))
    assert d.gap_loop.pid.k_pid == pytest.approx(paper_design.gap_loop.pid.k_pid, rel=1e-12)
    assert d.current_loop.kp == pytest.approx(paper_design.current_loop.kp, rel=1e-12)
    assert d.closed_loop.phase_margin_deg == pytest.approx(paper_design.closed_loop.phase_margin_deg, rel=1e-9)


def test_pint_is_imported_only_for_units_outside_units_txt(tmp_path):
    import subprocess
    import sys

    probe = ("import sys; from levtune.config import load_config; c = load_config(sys.argv[1]); "
             "print('pint' in sys.modules, c.actuator.coil.inductance)")

    def run(path):
        return subprocess.run([sys.executable, "-c", probe, str(path)], capture_output=True, text=True).stdout.split()

    units = variant_file(tmp_path, "inductance = 389e-6", 'inductance = "389 uH"')
    inches = variant_file(tmp_path, "inductance = 389e-6", 'inductance = "389 uH*inch/inch"', "inches.toml")
    assert run(PAPER_CONFIG) == ["False", "0.000389"]
    assert run(units) == ["False", "0.000389"]  # read exactly, without pint (config.exact_units)
    assert run(inches) == ["True", "0.00038899999999999997"]  # pint, with its float rounding


def test_marginal_design_warns_and_exits_zero():
    # The paper's own applied design is marginal as run (PM ~21 deg, Ms ~3): warning, exit 0.
    result = run_cli("design", PAPER_CONFIG, "--json")
    assert result.returncode == 0
    assert "warning: marginal as run" in result.stderr
    assert json.loads(result.stdout)["closed_loop"]["stable"] is True


def test_non_equilibrium_bias_warns(tmp_path):
    config = variant_file(tmp_path, "bias_current = 0.0", "bias_current = 1.0")
    result = run_cli("design", config, "--json")
    assert result.returncode == 0, result.stderr
    assert "is not an equilibrium" in result.stderr
    assert json.loads(result.stdout)["operating_point"]["equilibrium"] is False
