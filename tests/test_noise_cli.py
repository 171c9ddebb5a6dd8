"""The measurement noise and the gap sensor's delay through the CLI: ``levtune design`` reports
the noise table (and JSON) only when a noise sigma is configured, ``levtune check`` gains
max_gap_noise / max_current_noise, and bad input is one line naming the key, exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import CONFIGS, config_variant_of, run_cli

from levtune.config import load_config
from levtune.loop.noise import noise_std
from levtune.pipeline.run import design

OBSERVER_DOB = CONFIGS / "ahmed2016-observer-dob.toml"

SENSORS = """
[sensors]
adc_bits = 12

[sensors.gap]
counts_per_metre = 3e5
{gap}

[sensors.current]
counts_per_ampere = 372
{current}
"""

LENIENT = """
[requirements]
min_phase_margin = "5 deg"
min_gain_margin_lower = "0 dB"
min_gain_margin_upper = "0 dB"
max_iso14839_zone = "D"
"""


def _config(tmp_path, gap='noise = "50 um"', current='noise = "30 mA"', requirements="", name="noisy.toml"):
    """The Table 4.3 config (observer and DOB) with [sensors] and its own [requirements]."""
    text = OBSERVER_DOB.read_text(encoding="utf-8").split("[requirements]")[0]
    path = tmp_path / name
    path.write_text(text + SENSORS.format(gap=gap, current=current) + requirements, encoding="utf-8")
    return path


def test_design_reports_noise_only_when_configured(tmp_path):
    bundled = run_cli("design", OBSERVER_DOB, "--json")
    assert bundled.returncode == 0 and "noise" not in json.loads(bundled.stdout)
    assert "Measurement noise" not in run_cli("design", OBSERVER_DOB).stdout
    path = _config(tmp_path)
    table = run_cli("design", path)
    assert table.returncode == 0, table.stderr
    assert "Measurement noise as run" in table.stdout and "without observer" in table.stdout
    out = json.loads(run_cli("design", path, "--json").stdout)["noise"]
    d = design(load_config(path))
    ours = noise_std(d.loop_parts, 50e-6, 30e-3)
    assert out["sigma_gap"] == pytest.approx(50e-6) and out["sigma_current"] == pytest.approx(30e-3)
    assert out["as_run"]["gap"] == pytest.approx(ours.gap, rel=1e-12)
    assert out["as_run"]["current"] == pytest.approx(ours.current, rel=1e-12)
    assert out["without_observer_dob"]["gap"] > out["as_run"]["gap"]
    assert out["without_observer_dob"]["gap_estimate"] is None
    assert out["missing"] == [] and out["gap_delay_samples"] == 0


def test_design_names_a_noise_not_given(tmp_path):
    path = _config(tmp_path, current="")
    out = json.loads(run_cli("design", path, "--json").stdout)["noise"]
    assert out["missing"] == ["sensors.current.noise"] and out["sigma_current"] == 0
    assert "not given: 0" in run_cli("design", path).stdout


@pytest.mark.parametrize("delay", ['delay = "2 ms"', "delay_samples = 1"])
def test_gap_delay_enters_the_as_run_margins(tmp_path, delay):
    plain = json.loads(run_cli("design", _config(tmp_path, name="plain.toml"), "--json").stdout)
    path = _config(tmp_path, gap=f'noise = "50 um"\n{delay}')
    result = run_cli("design", path, "--json")
    assert result.returncode == 0, result.stderr
    delayed = json.loads(result.stdout)
    assert delayed["noise"]["gap_delay_samples"] == 1 and delayed["noise"]["gap_delay_s"] == pytest.approx(2e-3)
    assert delayed["closed_loop"]["phase_margin_deg"] < plain["closed_loop"]["phase_margin_deg"] - 2
    assert len(delayed["closed_loop"]["poles"]) == len(plain["closed_loop"]["poles"]) + 1
    assert any("1 gap-loop sample(s)" in note for note in delayed["notes"])


def test_check_noise_requirements(tmp_path):
    d = design(load_config(_config(tmp_path, name="probe.toml")))
    std = noise_std(d.loop_parts, 50e-6, 30e-3)
    passing = LENIENT + f"max_gap_noise = {std.gap * 1.01!r}\nmax_current_noise = {std.current * 1.01!r}\n"
    result = run_cli("check", _config(tmp_path, requirements=passing, name="pass.toml"), "--format", "json")
    assert result.returncode == 0, result.stdout
    found = {r["key"]: r for r in json.loads(result.stdout)[0]["results"]}
    assert found["requirements.max_gap_noise"]["measured"] == pytest.approx(std.gap, rel=1e-12)
    assert found["requirements.max_current_noise"]["status"] == "pass"
    failing = LENIENT + f"max_gap_noise = {std.gap * 0.99!r}\n"
    result = run_cli("check", _config(tmp_path, requirements=failing, name="fail.toml"))
    assert result.returncode == 1
    assert "requirements.max_gap_noise: gap noise std" in result.stdout


@pytest.mark.parametrize("requirement", ["max_gap_noise", "max_current_noise"])
@pytest.mark.parametrize("missing", ["gap", "current"])
def test_noise_requirement_without_its_noise_is_a_config_error(tmp_path, requirement, missing):
    sensors = {"gap": 'noise = "50 um"', "current": 'noise = "30 mA"', missing: ""}
    path = _config(tmp_path, **sensors, requirements=LENIENT + f'{requirement} = "1 m"\n'
                   if requirement == "max_gap_noise" else LENIENT + f'{requirement} = "1 A"\n')
    result = run_cli("check", path)
    assert result.returncode == 2
    assert f"sensors.{missing}.noise" in result.stdout and f"requirements.{requirement} needs" in result.stdout
    assert "Traceback" not in result.stdout + result.stderr


@pytest.mark.parametrize("gap, key", [
    ('noise = "-5 um"', "sensors.gap.noise"),
    ('noise = "5 um"\ndelay = "3 ms"', "sensors.gap.delay"),
    ('noise = "5 um"\ndelay = "1 s"', "sensors.gap.delay"),
    ('noise = "5 um"\ndelay = "2 ms"\ndelay_samples = 1', "sensors.gap.delay_samples"),
    ('noise = "5 um"\ndelay_samples = -1', "sensors.gap.delay_samples"),
    ('noise = "5 um"\ndelay = "-2 ms"', "sensors.gap.delay"),
])
def test_bad_noise_or_delay_is_one_line_naming_the_key(tmp_path, gap, key):
    result = run_cli("design", _config(tmp_path, gap=gap))
    assert result.returncode == 2
    assert key in result.stderr and "Traceback" not in result.stderr
    assert result.stdout == ""


def test_negative_current_noise_is_refused(tmp_path):
    result = run_cli("design", _config(tmp_path, current='noise = "-1 mA"'))
    assert result.returncode == 2 and "sensors.current.noise" in result.stderr


def test_a_delay_that_destabilises_is_refused_with_the_delay_named(tmp_path):
    """Two 2 ms samples of gap delay destabilise the Table 3.1 PD: refused as run, exit 2, the
    message names the delay among the causes."""
    text = (CONFIGS / "ahmed2016-pd.toml").read_text(encoding="utf-8").split("[requirements]")[0]
    path = tmp_path / "late.toml"
    path.write_text(text + SENSORS.format(gap="delay_samples = 2", current=""), encoding="utf-8")
    result = run_cli("design", path)
    assert result.returncode == 2 and "unstable as run" in result.stderr
    assert "2 gap-loop sample(s) late, sensors.gap.delay" in result.stderr


def test_step_current_check_simulates_the_late_gap_measurement(tmp_path):
    """check's step current runs the simulate engine with the gap measurement as late as the
    as-run analysis has it: on check's 0.1 mm step the late loop swings more than the prompt one,
    and on a small step (small signal) the engine's gap is the linear as-run model's, which has
    the delay, to 1e-3 of the step (as tests/test_simulate_engine.py)."""
    from levtune.config import Scenario
    from levtune.simulation import engine, plant_table, scenarios
    from levtune.simulation.linear import linear_gap_step

    def peak(gap, name):
        path = _config(tmp_path, gap=gap, requirements=LENIENT + 'step_gap = "0.1 mm"\n', name=name)
        found = {r["key"]: r for r in json.loads(run_cli("check", path, "--format", "json").stdout)[0]["results"]}
        return found["requirements.step_gap"]["measured"]

    late, plain = peak("delay_samples = 1", "late.toml"), peak("", "plain.toml")
    assert late[1] - late[0] > 1.1 * (plain[1] - plain[0])  # the late loop swings more
    # small signal: the bias current from the force balance, ADCs finer than the float32 signals
    d = design(config_variant_of(tmp_path / "late.toml", **{
        "actuator.bias_current": None, "sensors.adc_bits": 32, "sensors.gap.counts_per_metre": 1e11,
        "sensors.current.counts_per_ampere": 1e8}))
    assert d.loop_parts.gap_delay == 1
    step = 3e-6
    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, Scenario(kind="step", step=step))
    simulated = engine.simulate(d, table, inp, engine.Options(noise=False)).gap[0]
    linear = linear_gap_step(d, step, duration=inp.duration).gap
    assert np.max(np.abs(simulated - linear)) <= 1e-3 * step

NOISE_ONLY = '\n[sensors.gap]\nnoise = "50 um"\n\n[sensors.current]\nnoise = "30 mA"\n'


def _noise_only(tmp_path, extra=NOISE_ONLY, name="noise_only.toml"):
    """The Table 4.3 config with only the sensors' noise: no [sensors] ADC keys, no scaling."""
    text = OBSERVER_DOB.read_text(encoding="utf-8").split("[requirements]")[0]
    path = tmp_path / name
    path.write_text(text + extra, encoding="utf-8")
    return path


def test_noise_alone_needs_no_adc_keys_and_gives_the_same_figures(tmp_path):
    # docs/noise.md's "Give [sensors.gap] noise and/or [sensors.current] noise", as written
    alone = run_cli("design", _noise_only(tmp_path), "--json")
    assert alone.returncode == 0, alone.stderr
    scaled = run_cli("design", _config(tmp_path), "--json")  # the same noise with the ADC scaling
    assert scaled.returncode == 0, scaled.stderr
    assert json.loads(alone.stdout)["noise"] == json.loads(scaled.stdout)["noise"]
    header = run_cli("export-header", _noise_only(tmp_path, NOISE_ONLY + LENIENT), "-o", "-")  # Table 4.3 misses the defaults
    assert header.returncode == 0, header.stderr
    assert "SENSOR_SCALE" not in header.stdout and "_from_counts" not in header.stdout  # no scaling to export
    simulated = run_cli("simulate", _noise_only(tmp_path), "--step", "0.1 mm", "--duration", "0.1", "--json")
    assert simulated.returncode == 0, simulated.stderr


def test_a_gap_delay_alone_needs_no_adc_keys(tmp_path):
    delayed = run_cli("design", _noise_only(tmp_path, "\n[sensors.gap]\ndelay_samples = 1\n"), "--json")
    assert delayed.returncode == 0, delayed.stderr
    assert "sensors.gap.delay" in delayed.stderr  # the note that model (c) includes the delay


def test_a_scaling_without_adc_bits_says_what_it_needs(tmp_path):
    path = _noise_only(tmp_path, '\n[sensors.gap]\ncounts_per_metre = 1e6\nnoise = "50 um"\n')
    result = run_cli("design", path)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr == (f"error: {path}: sensors.adc_bits: a sensor given with its ADC scaling needs "
                             "adc_bits (the ADC resolution); a sensor given only its noise or delay needs neither\n")
