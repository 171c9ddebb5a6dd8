"""levtune simulate with the sensorless estimator in the loop.

With [sensorless] and --pwm switched the controllers read the firmware estimator's gap
(firmware.sensorless.Estimator, the header's float32 plan) computed from the simulated current
ripple; with averaged PWM the analysed model of the estimate (gap + white sigma_x, one period
late). configs/ahmed2016-sensorless.toml levitates on it; its gap noise against the Lyapunov
figure of the loop-noise analysis; the +0.3 Ohm drift of thesis Fig. 4.10 with and without the
R estimate against synthesis.sensorless_limits.resistance_shift.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import CONFIGS, config_variant_of, run_cli

from levtune.config import Scenario, load_config
from levtune.loop.noise import noise_std
from levtune.pipeline.noise import noise_sigmas
from levtune.pipeline.run import design
from levtune.simulation import engine, linear, plant_table, scalar, scenarios
from levtune.synthesis import sensorless as est
from levtune.synthesis.sensorless_budget import operating_duty
from levtune.synthesis.sensorless_limits import resistance_shift

SENSORLESS = CONFIGS / "ahmed2016-sensorless.toml"
NO_R_ESTIMATE = {"sensorless.resistance_period": None, "sensorless.resistance_filter": None}
# thesis Fig. 4.10: levitating at 9.5 mm, single slope, Table 4.1's m = 0.965 kg at its holding current
FIG_4_10 = {"actuator.gap": 9.5e-3, "actuator.mass": 0.965, "actuator.bias_current": None,
            "sensorless.method": "single-slope", "sensorless.delta_d": None}


def _run(d, scenario, **options):
    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, scenario)
    return inp, engine.simulate(d, table, inp, engine.Options(**options))


def _lyapunov(d, gap_delay, gap_age=None):
    sigma_x, sigma_i = noise_sigmas(d.config, d.operating_point)
    return noise_std(replace(d.loop_parts, gap_delay=gap_delay, gap_age=gap_age), sigma_x, sigma_i).gap


def test_the_bundled_sensorless_config_holds_the_carrier_on_the_estimate_for_three_seconds():
    """The default run's share of the long runs below: the estimator in the loop with switched
    PWM, a 0.1 mm step, no end-stop contact, and the gap's scatter over the last second within
    twice the Lyapunov figure of the estimate a whole PWM period late (51.5 um)."""
    d = design(load_config(SENSORLESS))
    inp, t = _run(d, Scenario(kind="step", step=1e-4, duration=3.0), pwm="switched", seed=1)
    assert t.engine == "python-estimator"
    assert not t.contact[0].any()
    assert t.gap[0, -int(1.0 / inp.dt):].std() < 2 * 51.5e-6


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [Scenario(kind="step", step=1e-4, duration=12.0),
                                      Scenario(kind="payload", mass=0.1, at=0.5, duration=12.0)],
                         ids=lambda s: s.kind)
def test_the_bundled_sensorless_config_levitates_on_the_estimate(scenario):
    """The estimator in the loop, R estimate on: no end-stop contact, and the gap settles (the
    means of the last 4 s's two halves agree within 40 um; the noise's own scatter of such a
    mean is ~15 um, the step 100 um). Its steady-state noise has two parts: the estimate's
    noise, and the resistance cycles (duty 0.5 for one period every T_R = 0.4 s, Eq. 4.10),
    a deterministic kick the noise analysis leaves out, measured without noise. The noise part,
    sqrt(sigma^2 - sigma_cycles^2), lies between the Lyapunov figures of the loop with the
    estimate a whole PWM period late (51.5 um) and on time (41.0 um), within 5 % (measured:
    52.0 um, step and payload, 10 s each, the record's scatter ~4 %); the analysis, which reads
    the estimate 1.05 ms old, gives 45.5 um at 8 mm, but the carrier settles at 8.96 mm (the
    stated 4.4 A is no equilibrium), where the budget's sigma_x is 16 % larger."""
    d = design(load_config(SENSORLESS))
    inp, t = _run(d, scenario, pwm="switched", seed=1)
    assert t.engine == "python-estimator"
    assert not t.contact[0].any()
    last = t.gap[0, -int(4.0 / inp.dt):]
    half = last.size // 2
    assert abs(last[:half].mean() - last[half:].mean()) < 40e-6
    start = int(2.0 / inp.dt)
    sigma = t.gap[0, start:].std()
    cycles = _run(d, scenario, pwm="switched", noise=False)[1].gap[0, start:].std()
    late, on_time, analysed = _lyapunov(d, 1), _lyapunov(d, 0), _lyapunov(d, 1, d.loop_parts.gap_age)
    assert late == pytest.approx(51.5e-6, abs=0.05e-6) and on_time == pytest.approx(41.0e-6, abs=0.05e-6)
    assert analysed == d.noise.configured.gap == pytest.approx(45.5e-6, abs=0.05e-6)
    assert 0.95 * on_time <= np.sqrt(sigma ** 2 - cycles ** 2) <= 1.05 * late


def test_the_analysed_estimate_reproduces_the_lyapunov_figure():
    """Averaged PWM: the gap plus white sigma_x, read 1.05 ms old (the estimate's windows'
    centre, linear between the gap samples, the noise after), the current with sigma_i, as the
    analysis has them: on the config's equilibrium (the stated 4.4 A is not one, and the PD holds
    the loop 1 mm off x0 there) 60 s of gap noise equal the Lyapunov figure within 5 % (the
    record's ~300 correlation times of the 16.5 Hz pair give ~4 % scatter)."""
    d = design(config_variant_of(SENSORLESS, **{"actuator.bias_current": None}))
    inp, t = _run(d, Scenario(kind="step", step=1e-6, duration=60.0), pwm="averaged", seed=4)
    assert t.engine != "python-estimator"
    steady = t.gap[0, int(2.0 / inp.dt):]
    assert steady.std() == pytest.approx(d.noise.configured.gap, rel=0.05)
    assert d.noise.configured.gap == pytest.approx(_lyapunov(d, 1, d.loop_parts.gap_age), rel=1e-12)


def test_the_averaged_estimate_is_read_as_the_analysis_reads_it():
    """Averaged PWM reads the estimate as model (c) does, 1.05 ms old, linear between the gap
    samples: a 3 um step on the config's equilibrium (no R cycles) equals the closed form of
    model (c) to 1e-3 of the step, and differs from the loop that reads it a whole period late
    by far more; the compiled kernel, numpy and plain Python read it bit for bit alike, noise
    included (the noise after the interpolation)."""
    d = design(config_variant_of(SENSORLESS, **{"actuator.bias_current": None, **NO_R_ESTIMATE}))
    assert d.loop_parts.gap_age == pytest.approx(0.5297, abs=1e-4)
    table = plant_table.design_table(d)
    step = 3e-6
    inp = scenarios.inputs(d, table, Scenario(kind="step", step=step))
    simulated = engine.simulate(d, table, inp, engine.Options(noise=False)).gap[0] - d.operating_point.gap
    closed_form = linear.linear_gap_step(d, step, duration=inp.duration).gap - d.operating_point.gap
    assert np.max(np.abs(simulated - closed_form)) <= 1e-3 * step
    whole = replace(d, loop_parts=replace(d.loop_parts, gap_age=None))
    period_late = linear.linear_gap_step(whole, step, duration=inp.duration).gap - d.operating_point.gap
    assert np.max(np.abs(period_late - closed_form)) > 0.05 * step
    runs = {name: engine.simulate(d, table, inp, engine.Options(engine=name, seed=2)) for name in ("kernel", "numpy")}
    runs["python"] = scalar.simulate(d, table, inp, engine.Options(seed=2))
    for name in ("numpy", "python"):
        assert np.array_equal(runs["kernel"].gap_meas, runs[name].gap_meas), name
        assert np.array_equal(runs["kernel"].gap, runs[name].gap), name


def _estimate_error(inp, t):
    """The estimate read at n minus the gap at n - 1, per fast sample (NaN at 0)."""
    return np.r_[np.nan, t.gap_meas[0, 1:] - t.gap[0, :-1]]


def test_resistance_drift_moves_the_estimate_by_the_analytical_shift():
    """Fig. 4.10's conditions, +0.3 Ohm at 1 s, no R estimate, no noise: the estimate of the first
    period after the step (the gap has not moved yet) is off by resistance_shift (-1.20 mm, the
    thesis reads ~1.3 mm) within 5 %: the closed form takes the windows' means at the operating
    current and duty, which the step itself starts to lower within the period (measured:
    -1.171 mm, 2.4 %). On the estimate the loop then loses the carrier: it believes the gap
    1.2 mm smaller and opens it to the far end stop."""
    d = design(config_variant_of(SENSORLESS, **FIG_4_10, **NO_R_ESTIMATE))
    s, op = est.setup(d.config), d.operating_point
    analytic = float(resistance_shift(s, operating_duty(s, op.bias_current), op.bias_current, op.gap, 0.3))
    assert analytic == pytest.approx(-1.20e-3, abs=0.005e-3)
    inp, t = _run(d, Scenario(kind="step", step=1e-6, duration=4.0, resistance_step=(0.3, 1.0)), pwm="switched",
                  noise=False)
    error = _estimate_error(inp, t)
    k = int(round(1.0 / inp.dt))
    jump = error[k + 1] - error[k - 50:k].mean()
    assert jump == pytest.approx(analytic, rel=0.05)
    assert not t.contact[0, :k].any() and t.contact[0, k:].any()


@pytest.mark.slow  # 21 s simulated (~7 s); the R estimate in the loop runs by default in the step above
def test_the_resistance_estimate_removes_the_drift_at_its_filter_rate():
    """The same drift with the Eq. 4.10 estimate (T_R = 0.4 s, tau_R = 5 s): every T_R the R estimate
    moves by beta = 1 - exp(-T_R/tau_R) of what is left, so the estimate's error decays as
    shift (1 - beta)^k. 9 s after the step (k = 22 updates) the simulated error is that within
    40 %, 19 s after (k = 47: 3 % of the shift left) within 50 um: the first seconds' closed-loop
    transient (the carrier on the far stop, a different current in the windows) is not in the
    closed form; the gap is back within 0.1 mm of its place before the drift."""
    d = design(config_variant_of(SENSORLESS, **FIG_4_10))
    s, op = est.setup(d.config), d.operating_point
    shift = float(resistance_shift(s, operating_duty(s, op.bias_current), op.bias_current, op.gap, 0.3))
    beta = 1.0 - np.exp(-s.resistance_period / s.resistance_filter)
    inp, t = _run(d, Scenario(kind="step", step=1e-6, duration=21.0, resistance_step=(0.3, 1.0)), pwm="switched",
                  noise=False)
    error, gap = _estimate_error(inp, t), t.gap[0]
    time = np.arange(gap.size) * inp.dt
    before = (time > 0.5) & (time < 1.0)
    for after in (9.0, 19.0):
        window = (time > 1.0 + after) & (time < 2.0 + after)
        k = int((after + 0.5) / s.resistance_period)
        expected = shift * (1.0 - beta) ** k
        measured = error[window].mean() - error[before].mean()
        assert abs(measured - expected) <= (0.4 * abs(expected) if after < 10 else 50e-6), (after, measured, expected)
    assert abs(gap[time > 19.0].mean() - gap[before].mean()) < 0.1e-3


def test_resistance_step_key_and_option_are_validated(tmp_path):
    text = SENSORLESS.read_text(encoding="utf-8").split("[requirements]")[0]
    for scenario, key in [('kind = "step"\nstep = "1 um"\nduration = 1.0\nresistance_step = ["0.3 ohm", "2 s"]',
                           "simulate.scenario.0.resistance_step"),
                          ('kind = "step"\nstep = "1 um"\nresistance_step = ["0.3 ohm"]',
                           "simulate.scenario.0.resistance_step"),
                          ('kind = "step"\nstep = "1 um"\nresistance_step = ["-2 ohm", "0.1 s"]',
                           "simulate.scenario.0.resistance_step")]:
        path = tmp_path / "drift.toml"
        path.write_text(text + "\n[[simulate.scenario]]\n" + scenario + "\n", encoding="utf-8")
        result = run_cli("simulate", path, "--pwm", "switched")
        assert result.returncode == 2, scenario
        assert key in result.stdout + result.stderr and "Traceback" not in result.stdout + result.stderr
    result = run_cli("simulate", SENSORLESS, "--step", "1 um", "--duration", "2", "--resistance-step", "0.3 ohm", "1 s")
    assert result.returncode == 2 and "--resistance-step" in result.stderr and "--pwm switched" in result.stderr
    result = run_cli("simulate", SENSORLESS, "--step", "1 um", "--duration", "2", "--resistance-step", "0.3 ohm",
                     "1 s", "--pwm", "switched", "--engine", "kernel")
    assert result.returncode == 2 and "--engine" in result.stderr


def test_simulate_says_what_the_controllers_read():
    switched = run_cli("simulate", SENSORLESS, "--step", "0.1 mm", "--duration", "0.2", "--pwm", "switched")
    assert switched.returncode == 0 and "firmware estimator" in switched.stderr
    averaged = run_cli("simulate", SENSORLESS, "--step", "0.1 mm", "--duration", "0.2")
    assert averaged.returncode == 0 and "analysed model of the estimate" in averaged.stderr
    assert "46.3 um" in averaged.stderr


def test_the_adc_samples_interpolate_the_integrated_current_to_nanoamperes():
    """The current at the ADC instants (cubic Hermite between the RK4 steps of a phase) against
    RK4 stepped at every ADC instant (1.25 us): within 5 nA (measured 1.5 nA) over a 1 ms high
    phase at the bundled operating point, far below the float32 of the current (0.5 uA) and the
    noise (31.6 mA)."""
    from levtune.simulation import sensorless

    d = design(load_config(SENSORLESS))
    table = plant_table.design_table(d)
    rows = table.coefficients[0].tolist()
    low, high = table.gap_range
    plant = (table.gap0, table.dgap, len(rows), rows, float(table.resistance[0]), table.gravity, low, high)
    op = d.operating_point
    state, mass, volt = (op.gap, 0.0, op.bias_current, 0.0), float(table.mass[0]), d.config.drive.dc_link
    ts, n, k = d.config.sensorless.adc_sample_time, 800, sensorless.STEPS_PER_PERIOD // 2
    h = n * ts / k
    times, values, slopes, s = [0.0], [state[2]], [sensorless._slope(plant, state, volt, mass, 0.0)], state
    for j in range(k):
        s = sensorless._step(plant, s, volt, mass, 0.0, h)
        times.append((j + 1) * h)
        values.append(s[2])
        slopes.append(sensorless._slope(plant, s, volt, mass, 0.0))
    at = np.arange(n) * ts
    interpolated = sensorless.hermite(np.array(times), np.array(values), np.array(slopes), at)
    fine, s = [], state
    for _ in range(n):
        fine.append(s[2])
        s = sensorless._step(plant, s, volt, mass, 0.0, ts)
    assert np.ptp(fine) > 1.0  # the ripple's rise, ~1.6 A
    assert np.max(np.abs(interpolated - np.array(fine))) < 5e-9
