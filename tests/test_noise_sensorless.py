"""The loop as it runs on the sensorless estimate (thesis 001 Secs. 4.1-4.2): the gap
measurement is the estimate, with the estimator's sigma_x (its noise budget), available one PWM
period after the period it measures (k + 1), of the gap at its windows' centre (about 0.95 ms
into that period), so read 1.05 ms old."""

from __future__ import annotations

import numpy as np

import json
from dataclasses import replace

import pytest
from conftest import CONFIGS, run_cli
from test_noise import simulate
from numeric import assert_same_roots

from levtune.config import load_config
from levtune.loop import assembly
from levtune.loop.analysis import analyse
from levtune.loop.noise import noise_std
from levtune.pipeline.run import design
from levtune.loop import lti
from levtune.synthesis.sensorless_budget import estimate_age, gap_noise

pytestmark = pytest.mark.numeric

SENSORLESS = CONFIGS / "ahmed2016-sensorless.toml"
OBSERVER_DOB = CONFIGS / "ahmed2016-observer-dob.toml"


@pytest.fixture(scope="module")
def sensorless():
    config = load_config(SENSORLESS)
    return config, design(config)


def test_the_estimate_is_read_as_old_as_its_windows_centre(sensorless):
    """The same loop as Table 4.3's on the gap sensor, with the gap read T_pwm - t_c = 1.05 ms
    (0.525 samples) late, linear between the samples: the same as-run poles and margins as that
    loop with gap_age set. Its phase margin lies between the loop on time (13.1 deg) and the one
    that reads the gap a whole period late (9.9 deg); less than ω_c (T_pwm - t_c) = 3.3 deg below
    the first, as the observer's current input and the DOB are paths the delay does not reach."""
    config, d = sensorless
    dt = 1.0 / config.drive.pwm_frequency
    assert dt == pytest.approx(d.loop_parts.dt)
    assert d.loop_parts.gap_delay == 1
    age = estimate_age(config, d.operating_point)
    assert age == pytest.approx(1.0503e-3, abs=1e-7)
    assert d.loop_parts.gap_age == pytest.approx(age / dt, rel=1e-12)
    on_sensor = design(load_config(OBSERVER_DOB)).loop_parts
    expected = analyse(assembly.as_run_model(replace(on_sensor, gap_delay=1, gap_age=age / dt)))
    assert_same_roots(d.closed_loop.poles_z, expected.poles_z, atol=1e-12)
    assert d.closed_loop.phase_margin_deg == pytest.approx(expected.phase_margin_deg, abs=1e-9)
    plain = analyse(assembly.as_run_model(on_sensor)).phase_margin_deg
    period_late = analyse(assembly.as_run_model(replace(on_sensor, gap_delay=1))).phase_margin_deg
    assert period_late + 1 < d.closed_loop.phase_margin_deg < plain - 1  # 9.9 < 11.4 < 13.1 deg
    assert any("available at k + 1" in note and "1.05 ms old" in note for note in d.notes)
    # the estimate's noise is white where the controllers read it: their noise gain is the
    # gap-sensor loop's, not attenuated by the interpolation (|0.475 - 0.525| at Nyquist)
    assert d.closed_loop.noise_gain == pytest.approx(analyse(assembly.as_run_model(on_sensor)).noise_gain, rel=1e-9)


def test_the_late_gap_block_reads_between_samples():
    """late_gap: an integer age is the shift register of sample_delay; a fraction interpolates
    linearly, its phase -omega age dt to third order in omega dt."""
    dt, omega = 2e-3, np.array([1.0, 20.0, 55.0])
    for age in (0.0, 1.0, 3.0):
        whole = assembly.sample_delay(dt, int(age), ("u",), ("y",))
        np.testing.assert_allclose(lti.frequency_response(assembly.late_gap(dt, age, ("u",), ("y",)), omega),
                                   lti.frequency_response(whole, omega), rtol=1e-14)
    for age in (0.525, 1.25, 2.9):
        response = lti.frequency_response(assembly.late_gap(dt, age, ("u",), ("y",)), omega)
        np.testing.assert_allclose(np.angle(response), -omega * age * dt, atol=0.03 * (omega[-1] * dt) ** 3)
        r = age % 1.0
        np.testing.assert_allclose(np.abs(response), 1 - r * (1 - r) * (omega * dt) ** 2 / 2, rtol=1e-4)
    noisy = assembly.late_gap(dt, 0.4, ("u", "n"), ("y",))  # the noise enters after the interpolation
    assert noisy.D.tolist() == [[0.6, 1.0]] and not noisy.B[:, 1].any()


def test_noise_is_the_budget_of_the_estimate(sensorless):
    config, d = sensorless
    n = d.noise
    assert n is not None
    assert n.sigma_gap == gap_noise(config, d.operating_point).sigma_x
    assert n.sigma_current == config.sensorless.current_noise
    assert n.sources == ("sensorless budget", "sensorless.current_noise") and n.missing == ()
    assert n.configured == noise_std(d.loop_parts, n.sigma_gap, n.sigma_current)
    # thesis Sec. 4.2: observer and DOB make the loop on the noisy estimate quieter (45.5 um
    # against 63.6 um)
    assert n.configured.gap < 0.75 * n.without_estimators.gap
    assert n.configured.gap_estimate < n.configured.gap_measured


def test_the_loop_on_the_estimate_matches_simulation(sensorless):
    """The noise analysis matches a sample-by-sample simulation on the estimate (its age
    included: tests/test_noise.simulate reads the gap between samples as the estimate does)."""
    _, d = sensorless
    n = d.noise
    sim = simulate(d.loop_parts, n.sigma_gap, n.sigma_current, 6000)
    assert n.configured.gap == pytest.approx(sim["gap"], rel=0.05)
    assert n.configured.gap_estimate == pytest.approx(sim["x_hat"], rel=0.05)
    assert n.configured.current == pytest.approx(sim["current"], rel=0.05)
    assert n.configured.voltage == pytest.approx(sim["voltage"], rel=0.05)


def _variant(tmp_path, extra="", replace_text=None):
    text = SENSORLESS.read_text(encoding="utf-8").split("[requirements]")[0]
    if replace_text:
        text = text.replace(*replace_text)
    path = tmp_path / "variant.toml"
    path.write_text(text + extra, encoding="utf-8")
    return path


def test_current_sensor_noise_is_the_loops_when_given(tmp_path):
    extra = '\n[sensors]\nadc_bits = 12\n[sensors.current]\ncounts_per_ampere = 372\nnoise = "10 mA"\n'
    out = json.loads(run_cli("design", _variant(tmp_path, extra), "--json").stdout)["noise"]
    assert out["sigma_current"] == pytest.approx(0.01)
    assert out["sources"] == {"gap": "sensorless budget", "current": "sensors.current.noise"}


@pytest.mark.parametrize("gap, key", [('noise = "5 um"', "sensors.gap.noise"),
                                      ('delay = "2 ms"', "sensors.gap.delay"),
                                      ("delay_samples = 1", "sensors.gap.delay_samples")])
def test_a_gap_sensor_beside_the_estimate_is_refused(tmp_path, gap, key):
    extra = f"\n[sensors]\nadc_bits = 12\n[sensors.gap]\ncounts_per_metre = 1e6\n{gap}\n"
    result = run_cli("design", _variant(tmp_path, extra))
    assert result.returncode == 2 and key in result.stderr and "[sensorless]" in result.stderr
    assert result.stdout == ""


def test_a_gap_loop_slower_than_the_pwm_period_is_refused(tmp_path):
    """One PWM period (2 ms) is half a 4 ms gap sample: no whole number of samples."""
    path = _variant(tmp_path, replace_text=("[gap_loop]\nmethod = \"cdm-pd\"\nsample_time = 2e-3",
                                            "[gap_loop]\nmethod = \"cdm-pd\"\nsample_time = 4e-3"))
    assert "sample_time = 4e-3" in path.read_text()
    result = run_cli("design", path)
    assert result.returncode == 2 and "gap_loop.sample_time" in result.stderr
    assert "one PWM period" in result.stderr


def test_readme_figures(sensorless):
    """The documented figures (docs/noise.md, docs/simulate.md) of configs/ahmed2016-sensorless.toml, to their printed digits."""
    _, d = sensorless
    n = d.noise
    assert round(n.sigma_gap * 1e6, 1) == 46.3 and round(n.sigma_current * 1e3, 1) == 31.6
    assert round(d.closed_loop.phase_margin_deg, 1) == 11.4
    assert round(n.configured.gap * 1e6, 1) == 45.5 and round(n.without_estimators.gap * 1e6, 1) == 63.6
