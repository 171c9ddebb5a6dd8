"""Bad input never produces a traceback: one clear message naming the file and the key, exit 2,
and no partial output file."""

from __future__ import annotations

import json
import re

import pytest
from conftest import CONFIGS, PAPER_CONFIG, run_cli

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
     ["'389 uF' is a capacitance", "expected an inductance, e.g. '389 uH'"]),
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
        assert f": {key}: " in message or f"\n  {key}: " in message, message  # a line per problem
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


def design_error(tmp_path, *edits, source=SOURCE):
    """The stderr of ``levtune design`` on the paper config with (old, new) text edits, checked
    against the error contract: exit 2, nothing on stdout, no output file, no traceback."""
    text = source
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    config = tmp_path / "actuator.toml"
    config.write_text(text, encoding="utf-8")
    out = tmp_path / "design.toml"
    result = run_cli("design", config, "--output", out)
    assert result.returncode == 2 and result.stdout == "" and "Traceback" not in result.stderr, result
    assert not out.exists()
    assert result.stderr.startswith(f"error: {config}: "), result.stderr
    return result.stderr.removeprefix(f"error: {config}: ").rstrip("\n")


def test_several_problems_are_listed_each_on_its_line_with_its_key(tmp_path):
    message = design_error(tmp_path, ("mass = 5.3", "mass = -1"), ("resistance = 1.064", "resistance = 0"),
                           ("dc_link = 30.0", 'dc_link = "30 mm"'))
    assert message.splitlines() == [
        "3 problems:",
        "  actuator.mass: invalid value -1: Input should be greater than 0",
        "  actuator.coil.resistance: invalid value 0: Input should be greater than 0",
        "  drive.dc_link: '30 mm' is a length, expected a voltage, e.g. '30 V'",
    ]
    assert "more problem" not in message


def test_at_most_ten_problems_are_listed_then_a_count(tmp_path):
    from levtune.config import parse_config
    from levtune.errors import ConfigError

    keys = ["remanence", "relative_permeability", "thickness", "resistance", "inductance", "turns",
            "dc_link", "pwm_frequency", "mass", "gap", "applied_kp", "applied_tn"]
    text = SOURCE
    for key in keys:
        text = re.sub(rf"(?m)^{key} = \S+", f"{key} = -1", text, count=1)
    with pytest.raises(ConfigError) as raised:
        parse_config(text, file="a.toml")
    lines = str(raised.value).splitlines()
    assert lines[0] == "a.toml: 12 problems:" and len(lines) == 1 + 10 + 1
    assert lines[-1] == "  ... and 2 more"
    assert all(re.match(r"  [a-z_.]+: ", line) for line in lines[1:-1]), lines
    assert len(raised.value.problems) == 10 and raised.value.unlisted == 2


def test_cross_section_problems_are_all_listed(tmp_path):
    message = design_error(tmp_path, ("gap = 1.1e-3", "gap = 2e-3"), ("sample_time = 1e-3", "sample_time = 1.01e-3"))
    assert message.splitlines()[0] == "2 problems:"
    assert "\n  actuator.gap: gap 0.002 m lies outside gap_range" in message
    assert "\n  gap_loop.sample_time: 0.00101 s must be an integer multiple" in message


def test_a_typo_is_reported_once_not_as_an_unknown_and_a_missing_key(tmp_path):
    message = design_error(tmp_path, ("mass = 5.3", "mas = 5.3"))
    assert message.startswith("actuator.mas: unknown key; did you mean 'mass'?") and "\n" not in message


def test_a_missing_table_header_names_the_table_its_keys_belong_to(tmp_path):
    message = design_error(tmp_path, ("[actuator]\n", ""))
    assert message.splitlines()[0] == "6 problems:"
    assert "\n  mass: unknown key; mass is a key of [actuator]: is that table's header missing" in message
    assert "required key is missing" not in message  # explained by the keys found above their table


@pytest.mark.parametrize("edits, key, needs", [
    ([(SOURCE[SOURCE.index("[drive]"):SOURCE.index("[current_loop]")], "")], "drive",
     "required section [drive] is missing: it needs dc_link, pwm_frequency and current_limits"),
    ([(SOURCE[SOURCE.index("[actuator.coil]"):SOURCE.index("[drive]")], "")], "actuator.coil",
     "required section [actuator.coil] is missing: it needs resistance"),
    ([(SOURCE[SOURCE.index("[actuator.magnet]"):SOURCE.index("[actuator.coil]")], "")], "actuator.magnet",
     'model "hybrid-circuit" needs an [actuator.magnet] section: it needs remanence, '
     "relative_permeability, thickness and pole_area or pole_size"),
    ([(SOURCE[SOURCE.index("[gap_loop]"):SOURCE.index("[zero_current]")], "")], "gap_loop",
     "required section [gap_loop] is missing: it needs method and sample_time (or give [zero_power] "
     "with method, sample_time and tau)"),
    ([(SOURCE[SOURCE.index("[current_loop]"):SOURCE.index("[gap_loop]")], "")], "current_loop",
     'commands a current: it needs a [current_loop] section with method and sample_time'),
])
def test_a_missing_section_names_the_keys_it_needs(tmp_path, edits, key, needs):
    message = design_error(tmp_path, *edits)
    assert message.startswith(f"{key}: ") and needs in message, message


def test_a_config_without_actuator_names_what_actuator_needs(tmp_path):
    start, end = SOURCE.index("[actuator]"), SOURCE.index("[drive]")
    message = design_error(tmp_path, (SOURCE[start:end], ""))
    assert message == ("actuator: required section [actuator] is missing: it needs name, model, mass, gap, "
                       "gap_range and [actuator.coil]")


@pytest.mark.parametrize("edits, key, hint", [
    # the number read in SI is out of range, the same number in a prefixed unit is in it
    ([("gap = 1.1e-3", "gap = 1.2")], "actuator.gap", '; if you meant 1.2 mm, write gap = "1.2 mm"'),
    ([("gap_range = [0.5e-3, 1.5e-3]", "gap_range = [0.5, 1.5]")], "actuator.gap",
     '; if gap_range is in mm, write gap_range = ["0.5 mm", "1.5 mm"]'),
    ([("sample_time = 50e-6", "sample_time = 50")], "current_loop.sample_time",
     '; if you meant 50 ms or 50 us, write sample_time = "50 ms" or "50 us"'),
    ([("mass = 5.3", "mass = 5300")], "zero_current", '; if you meant 5300 g, write mass = "5300 g"'),
])
def test_a_number_out_of_range_by_a_prefix_suggests_the_unit(tmp_path, edits, key, hint):
    message = design_error(tmp_path, *edits)
    assert message.startswith(f"{key}: ") and message.endswith(hint), message


@pytest.mark.parametrize("edits", [
    [("gap = 1.1e-3", "gap = 2")],  # 2 mm and 2 um are outside gap_range [0.5, 1.5] mm as well
    [("sample_time = 50e-6", "sample_time = 5e6")],  # 5e6 us = 5 s > 1 s
    [("mass = 5.3", "mass = 53")],  # as 53 g or 53 mg the magnets would hold it only beyond gap_range
    [("mass = 5.3", "mass = -1")],
])
def test_no_unit_is_suggested_where_it_would_not_be_valid_either(tmp_path, edits):
    message = design_error(tmp_path, *edits)
    assert "if you meant" not in message and "write " not in message.split(";")[-1], message


def test_a_time_constant_out_of_range_suggests_ms(tmp_path):
    source = (CONFIGS / "ahmed2016-observer-dob.toml").read_text(encoding="utf-8")
    message = design_error(tmp_path, ("tau = 0.012 ", "tau = 500 "), source=source)
    assert message.startswith("observer.tau: 500 s is 2.5e+05 sample periods")
    assert message.endswith('; if you meant 500 ms or 500 us, write tau = "500 ms" or "500 us"')


def test_a_word_without_a_number_asks_for_a_number_with_a_unit(tmp_path):
    message = design_error(tmp_path, ("mass = 5.3", 'mass = "heavy"'))
    assert message == "actuator.mass: 'heavy' has no number: the value needs a number with a unit, e.g. '5.3 kg'"
    assert "1 heavy" not in message
    assert design_error(tmp_path, ("mass = 5.3", 'mass = "kg"')) == "actuator.mass: 'kg' has no number: write e.g. '1 kg'"


@pytest.mark.parametrize("edits, message", [
    ([("gap = 1.1e-3", 'gap = "1.1 kg"')], "actuator.gap: '1.1 kg' is a mass, expected a length, e.g. '1.1 mm'"),
    ([("inductance = 389e-6", 'inductance = "389 mm"')],
     "actuator.coil.inductance: '389 mm' is a length, expected an inductance, e.g. '389 uH'"),
    ([("sample_time = 50e-6", 'sample_time = "50 mm"')],
     "current_loop.sample_time: '50 mm' is a length, expected a time, e.g. '50 us'"),
    ([("gain = 0.5e-3", 'gain = "0.5 mm"')],
     "zero_current.gain: '0.5 mm' is a length, expected a value in m/(A*s), e.g. '0.5 mm/(A*s)'"),
    ([("gap = 1.1e-3", 'gap = "1.1 lbs"')], "actuator.gap: '1.1 lbs' is a mass, expected a length, e.g. '1.1 mm'"),
])
def test_a_wrong_unit_names_both_dimensions_in_words(tmp_path, edits, message):
    got = design_error(tmp_path, *edits)
    assert got == message
    assert "[length]" not in got and "meter" not in got
