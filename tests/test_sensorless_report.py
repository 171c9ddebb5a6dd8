"""The sensorless sections of levtune design: present only with [sensorless], the same
numbers as the budget, the documented comparisons with thesis 001 (Table 4.2, Figs. 4.10 and
4.18, the motional term), and the simplifications' figures against the estimator itself."""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest
from conftest import CONFIGS, docs_page, run_cli

from levtune.config import load_config
from levtune.plant.operating_point import operating_point
from levtune.plant.profile import holding_current
from levtune.report import sensorless as rep
from levtune.synthesis import sensorless as est
from levtune.synthesis import sensorless_budget as nb
from levtune.synthesis import sensorless_limits as lim

CONFIG = CONFIGS / "ahmed2016-sensorless.toml"


@pytest.fixture(scope="module")
def config():
    return load_config(CONFIG)


@pytest.fixture(scope="module")
def setup(config):
    return est.setup(config)


def test_design_prints_the_sensorless_tables_only_with_the_section():
    result = run_cli("design", CONFIG)
    assert result.returncode == 0, result.stderr
    for title in ("noise budget at the operating point", "against the duty", "across gap_range",
                  "where they stop holding", "suggestions"):
        assert title in result.stdout, title
    plain = run_cli("design", CONFIGS / "ahmed2016-observer-dob.toml")
    assert plain.returncode == 0 and "Sensorless" not in plain.stdout
    assert "sensorless" not in json.loads(run_cli("design", CONFIGS / "ahmed2016-pd.toml", "--json").stdout)


def test_design_json_carries_the_budget(config):
    result = run_cli("design", CONFIG, "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)["sensorless"]
    op = operating_point(config)
    g = nb.gap_noise(config, op)
    o = data["operating_point"]
    assert o["sigma_gap"] == pytest.approx(float(g.sigma_x), rel=1e-12)
    assert o["samples"] == [int(g.n_rising), int(g.n_falling)]
    assert o["sigma_gap_by_method"]["weighted"] == o["sigma_gap"]
    assert data["samples_per_period"] == 1600 and data["blanking_samples"] == 120
    assert len(data["against_duty"]["duty"]) == len(rep.DUTIES)
    assert data["suggestions"]["delta_d"] == pytest.approx(2 * (data["crossing_duty"] - 0.5))
    assert data["resistance_estimate"]["period"] == 0.4 and data["resistance_estimate"]["filter"] == 5.0
    # the delay row: the estimate's age, T_pwm - t_c, at the as-run gap-loop crossover
    age = data["suggestions"]["estimate_age"]
    assert age == pytest.approx(2e-3 - float(nb.estimate_instant(est.setup(config), o["duty"])), rel=1e-12)
    assert data["suggestions"]["delay_phase_deg"] == pytest.approx(np.degrees(data["suggestions"]["gap_loop_crossover"] * age))


def test_documents_table_4_2_is_the_comparison(config):
    page = docs_page("documents.md")
    block = re.search(r"<!-- table-4-2:start -->\n(.*?)<!-- table-4-2:end -->", page, re.S)
    assert block, "docs/documents.md lost its table-4-2 markers"
    assert block.group(1) == rep.table_4_2_markdown(config)


def test_table_4_2_comparison_is_what_the_documents_page_says(config):
    """A report, not a tuned assertion: the fit pins the 2 ms sigma_slope; the rest follows."""
    rows = rep.table_4_2_comparison(config)
    by = {round(r["period"] * 1e4): r for r in rows}
    assert by[20]["levtune"]["sigma_slope"] == pytest.approx(3.2584, rel=1e-9)  # the fit itself
    assert by[20]["current_noise"] == pytest.approx(0.02085, rel=1e-3)
    # white noise: sigma_slope ~ (N (N^2 - 1))^-1/2, the table falls slower (docs/documents.md, point 1)
    for r in rows:
        n = r["samples"]
        assert r["levtune"]["sigma_slope"] == pytest.approx(
            3.2584 * np.sqrt(680 * (680**2 - 1) / (n * (n * n - 1))), rel=1e-9)
    table_exponent = np.log(by[10]["table"]["sigma_slope"] / by[20]["table"]["sigma_slope"]) / np.log(680 / 280)
    assert table_exponent == pytest.approx(1.31, abs=0.01)
    assert by[10]["levtune"]["sigma_slope"] / by[10]["table"]["sigma_slope"] == pytest.approx(1.18, abs=0.01)
    # the blanking: white noise fits the three sigma_slope to 2 % with ~80 us of it, not with
    # the configured 150 us (docs/documents.md, point 1)
    white = rep.table_4_2_white_fit(config)
    assert white["samples"] == 66 and max(abs(e) for e in white["errors"]) < 0.02
    assert white["within_tolerance"] == pytest.approx((75e-6, 85e-6))
    assert max(abs(e) for e in white["errors_configured_blanking"]) > 0.07
    # sigma_x from the table's own sigma_slope at its x_avg and slope_avg: only the 1.5 ms entry
    # does not follow (docs/documents.md, point 2); levtune's sigma_x / sigma_slope is one value
    ratios = [r["levtune"]["sigma_gap"] / r["levtune"]["sigma_slope"] for r in rows]
    assert max(ratios) / min(ratios) == pytest.approx(1.0, abs=2e-3)
    follows = [r["table"]["sigma_gap"] / r["table"]["sigma_gap_from_sigma_slope"] - 1 for r in rows]
    assert abs(follows[0]) < 0.015 and abs(follows[2]) < 0.015 and follows[1] < -0.25
    assert by[15]["table"]["sigma_gap_from_sigma_slope"] == pytest.approx(64.9e-6, abs=0.1e-6)
    # the mean slope: levtune's falls with T_pwm, by 0.04 % (docs/documents.md, point 3); its straight-line
    # x is low by ~1.4 um at 2 ms; the table's slope falls 2.6 % and its x 0.7 mm
    slopes = [r["levtune"]["slope"] for r in rows]
    assert slopes[0] > slopes[1] > slopes[2]
    assert 1 - slopes[2] / slopes[0] == pytest.approx(4e-4, rel=0.1)
    assert by[20]["levtune"]["gap"] - 8e-3 == pytest.approx(-1.4e-6, abs=0.1e-6)
    assert 1 - by[20]["table"]["slope"] / by[10]["table"]["slope"] == pytest.approx(0.026, abs=0.001)


def test_resistance_drift_against_fig_4_10(config):
    """Fig. 4.10: levitating at 9.5 mm, R up 0.3 Ohm, no R estimate: x_est 9.3 -> 8 mm (read off
    the figure; single slope, Table 4.1's m = 0.965 kg at its holding current). levtune: 1.20 mm."""
    s = est.setup(config)
    current = float(holding_current(s.plant_profile, 0.965 * 9.80665, 9.5e-3))
    alpha = nb.operating_duty(s, current)
    shift = float(lim.resistance_shift(s, alpha, current, 9.5e-3, 0.3, "single-slope"))
    assert shift == pytest.approx(-1.3e-3, rel=0.1)
    # and the estimator itself, on the exact ripple of the drifted coil, read with the nominal R
    sv = replace(s, method="single-slope")
    ind = s.plant_profile.inductance(9.5e-3)
    samples = est.ripple(sv, float(alpha), ind, resistance=2.0)
    e = est.estimate_period(sv, samples, float(alpha))
    predicted = lim.resistance_shift(s, alpha, samples.mean(), 9.5e-3, 0.3, "single-slope")
    assert float(e.gap) - 9.5e-3 == pytest.approx(float(predicted), rel=0.02)


@pytest.mark.parametrize("method", est.METHODS)
def test_motional_speed_against_the_estimator(config, setup, method):
    """The motional term i L' x' of Eq. 4.3 with a frozen L is an R-L circuit with resistance
    R + L' x': its exact ripple read by the estimator (which drops the term) is off by the
    predicted error, and at motional_speed that error is 1 %."""
    op = operating_point(config)
    alpha = float(nb.operating_duty(setup, op.bias_current))
    speed = float(lim.motional_speed(setup, alpha, op.bias_current, op.gap, method))
    errors = [lim.motional_error(setup, alpha, op.bias_current, op.gap, v, method) for v in (speed, -speed)]
    assert max(abs(float(e)) for e in errors) == pytest.approx(0.01, rel=1e-9)
    assert all(abs(float(e)) <= 0.01 + 1e-12 for e in errors)
    s = replace(setup, method=method)
    ind, slope = s.plant_profile.inductance(op.gap), s.plant_profile.derivative(op.gap)
    for v in (speed, -speed, 0.05):
        samples = est.ripple(s, alpha, ind, resistance=s.resistance + slope * v)
        measured = float(est.estimate_period(s, samples, alpha).inductance / ind - 1)
        predicted = float(lim.motional_error(s, alpha, samples.mean(), op.gap, v, method))
        assert measured == pytest.approx(predicted, rel=0.03), (v, measured, predicted)
    assert speed > 0.05  # the thesis's 0.05 m/s is within the 1 % bound for every method


def test_straight_line_bias_is_the_estimators(config, setup):
    op = operating_point(config)
    alpha = float(nb.operating_duty(setup, op.bias_current))
    s = replace(setup, curvature_correction=False)
    ind = s.plant_profile.inductance(op.gap)
    samples = est.ripple(s, alpha, ind)
    e = est.estimate_period(s, samples, alpha)
    bias = lim.straight_line_bias(s, alpha, samples.mean(), op.gap)
    assert float(e.inductance / ind - 1) == pytest.approx(float(bias.inductance), rel=1e-6)
    assert float(e.gap - op.gap) == pytest.approx(float(bias.gap), rel=1e-4)


def test_resistance_noise_against_monte_carlo(setup):
    """sigma of one Eq. 4.10 estimate (duty 0.5 cycle at 4.4 A), 4000 periods."""
    ind = setup.plant_profile.inductance(8e-3)
    # a duty-0.5 period centred on 4.4 A: start half a ripple below it
    ripple_pp = (setup.dc_link - setup.resistance * 4.4) / ind * 800 * setup.sample_time
    clean = est.ripple(setup, 0.5, ind, start=np.array(4.4 - ripple_pp / 2))
    rng = np.random.default_rng(4)
    noisy = clean + rng.normal(0, setup.current_noise, (4000, setup.samples))
    r, usable = est.resistance_update(setup, noisy)
    assert np.all(usable)
    predicted = lim.resistance_noise(setup, clean.mean(), 8e-3)
    assert np.std(r) == pytest.approx(float(predicted.single), rel=0.05)
    beta = est.resistance_filter_gain(0.4, 5.0)
    assert float(predicted.filtered) == pytest.approx(float(predicted.single) * np.sqrt(beta / (2 - beta)))


def test_zero_power_with_sensorless(tmp_path):
    """Thesis Sec. 5.4: zero power with the estimator. The loop settles at i = 0, so the duty is
    0.5 (double and weighted slopes alike, better than the single slope) and Eq. 4.10 has no
    current to work with: the R update takes the nominal R, and the report says so."""
    zero_power = (CONFIGS / "ahmed2016-zero-power.toml").read_text(encoding="utf-8")
    section = CONFIG.read_text(encoding="utf-8")
    section = section[section.index("[sensorless]"):section.index("[requirements]")]
    path = tmp_path / "zp.toml"
    path.write_text(zero_power[:zero_power.index("[requirements]")] + section, encoding="utf-8")
    result = run_cli("design", path, "--json")
    assert result.returncode == 0, result.stderr
    o = json.loads(result.stdout)["sensorless"]["operating_point"]
    assert o["duty"] == 0.5 and o["current"] == 0.0
    by = o["sigma_gap_by_method"]
    assert by["double-slope"] == by["weighted"] < by["single-slope"]
    assert "nominal R" in run_cli("design", path).stdout


def test_resistance_cycle_disturbs_the_current(config, setup):
    """Sec. 4.1.2 says the control proceeds unaffected by the duty-0.5 cycles; levtune states the
    current they take away: against the exact ripple of a normal period from the same start."""
    op = operating_point(config)
    alpha = float(nb.operating_duty(setup, op.bias_current))
    ind = setup.plant_profile.inductance(op.gap)
    normal = est.ripple(setup, alpha, ind)
    cycle = est.ripple(setup, 0.5, ind, start=np.array(normal[0]))
    period_end = setup.period  # one more step of the exponential past the last sample
    tau = ind / setup.resistance
    last = setup.samples - 1
    def end(i):
        return -setup.dc_link / setup.resistance + (i[last] + setup.dc_link / setup.resistance) * np.exp(
            -(period_end - last * setup.sample_time) / tau)
    dip = float(lim.resistance_cycle_dip(setup, op.bias_current, op.gap))
    assert end(cycle) - end(normal) == pytest.approx(dip, rel=0.03)
    assert dip == pytest.approx(-0.578, abs=0.002)  # 13 % of I0 = 4.4 A, a 2.6 N (23 % of m g) force dip
