"""levtune.simulation.engine: the loop as it runs on the nonlinear plant.

Small signal: a 1 um step matches the closed form of the linear as-run model (linear_gap_step)
to 1e-3 relative; the controllers are the reference's, bit for bit (levtune trace); the
compiled kernel and the numpy path compute the same numbers; the tabulated plant is the
nonlinear plant of levtune.plant.nonlinear; the energy drawn balances.
"""

from __future__ import annotations

import numpy as np
import pytest
import slow
from conftest import CONFIGS, config_variant_of

from levtune.config import Scenario, load_config
from levtune.firmware import controllers, reference
from levtune.pipeline.run import design
from levtune.simulation import engine, kernel, linear, plant_table, scenarios, start, traces

# Configs whose operating point is an exact force balance, so that a small step is small signal:
# the paper's actuator at its holding current without the zero-current loop (which would move it
# to the magnets' gap), the thesis CDM designs with the bias current solved from the balance.
EQUILIBRIUM = {
    "paper-pid": ("rickwaertz2021.toml", {"zero_current": None}),
    "thesis-state-feedback": ("ahmed2016-state-feedback.toml", {"actuator.bias_current": None}),
    "thesis-pd": ("ahmed2016-pd.toml", {"actuator.bias_current": None}),
    "thesis-observer-dob": ("ahmed2016-observer-dob.toml", {"actuator.bias_current": None}),
    "zero-power": ("ahmed2016-zero-power.toml", {}),
}


def equilibrium_design(name):
    from levtune.plant.nonlinear import nonlinear_plant

    file, changes = EQUILIBRIUM[name]
    if name == "paper-pid":  # the bias current that holds the weight at x0
        cfg = config_variant_of(CONFIGS / file, **changes)
        plant = nonlinear_plant(cfg)
        changes = {**changes, "actuator.bias_current": float(plant.holding_current(cfg.actuator.gap))}
    return design(config_variant_of(CONFIGS / file, **changes))


@pytest.mark.parametrize("name", sorted(EQUILIBRIUM))
def test_small_step_on_the_nonlinear_plant_is_the_linear_as_run_step(name):
    d = equilibrium_design(name)
    op = d.operating_point
    assert abs(op.force - op.weight) <= 1e-9 * op.weight
    table = plant_table.design_table(d)
    # 1 um; on the thesis cascades' 8 mm gap one float32 ulp of gap_meas is 0.93 nm, ~1e-3 of a
    # 1 um step, so there the float32 rounding alone is that large: 3 um keeps it below 4e-4
    step = 3e-6 if name in ("thesis-pd", "thesis-observer-dob") else 1e-6
    inp = scenarios.inputs(d, table, Scenario(kind="step", step=step))
    simulated = engine.simulate(d, table, inp).gap[0] - op.gap
    closed_form = linear.linear_gap_step(d, step, duration=inp.duration).gap - op.gap
    assert inp.samples > 100
    assert np.max(np.abs(simulated - closed_form)) <= 1e-3 * step


# The gap measurement late by gap-loop samples (LoopParts.gap_delay: [sensors.gap] delay_samples,
# or one PWM period for the sensorless estimate) on the small-signal configs above; the sensor a
# 32-bit ADC of 10 pm counts, finer than the float32 of the gap (0.93 nm at 8 mm). name: (base
# of EQUILIBRIUM, delay [gap samples], small step [m]). 3 um on the thesis cascade as above.
LATE_GAP = {"paper-pid-late-1": ("paper-pid", 1, 1e-6), "thesis-observer-dob-late-1": ("thesis-observer-dob", 1, 3e-6),
            "thesis-state-feedback-late-1": ("thesis-state-feedback", 1, 1e-6)}
# the zero-power step starts at rest at x0 - step, where the engine's sensor has read x0 - step
# before t = 0, while the linear model's delayed measurement starts at x0: bit-for-bit test only
LATE_PATHS = {**LATE_GAP, "zero-power-late-1": ("zero-power", 1, 0.0), "thesis-pd-late-1": ("thesis-pd", 1, 0.0),
              "thesis-state-feedback-late-2": ("thesis-state-feedback", 2, 0.0)}


def late_gap_design(name):
    base, delay, _ = LATE_PATHS[name]
    file, changes = EQUILIBRIUM[base]
    if base == "paper-pid":
        changes = {**changes, "actuator.bias_current": equilibrium_design(base).config.actuator.bias_current}
    return design(config_variant_of(CONFIGS / file, **changes, **{"sensors.adc_bits": 32,
                                                                "sensors.gap.counts_per_metre": 1e11,
                                                                "sensors.gap.delay_samples": delay}))


@pytest.mark.parametrize("name", sorted(LATE_GAP))
def test_small_step_with_the_gap_measurement_late_is_the_linear_as_run_step(name):
    """The engine delays the gap measurement as the as-run analysis does: a small step equals the
    closed form of the as-run model, which has the delay, to 1e-3 of the step (and differs from
    the step of the loop without the delay by far more)."""
    base, delay, step = LATE_GAP[name]
    d = late_gap_design(name)
    assert d.loop_parts.gap_delay == delay
    op = d.operating_point
    assert abs(op.force - op.weight) <= 1e-9 * op.weight
    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, Scenario(kind="step", step=step))
    simulated = engine.simulate(d, table, inp).gap[0] - op.gap
    closed_form = linear.linear_gap_step(d, step, duration=inp.duration).gap - op.gap
    assert inp.samples > 100
    assert np.max(np.abs(simulated - closed_form)) <= 1e-3 * step
    prompt = linear.linear_gap_step(equilibrium_design(base), step, duration=inp.duration).gap - op.gap
    assert np.max(np.abs(prompt - closed_form)) > 0.02 * step


# the paper's 10 kHz cascade in plain Python takes ~15 s: in the slow run (the thesis loops run
# the same code paths by default)
@pytest.mark.parametrize("name", slow.split(sorted(LATE_PATHS), sorted(set(LATE_PATHS) - {"paper-pid-late-1"})))
def test_the_three_paths_delay_the_gap_bit_for_bit(name):
    """numpy, plain-Python and compiled (one run, vector lanes) paths with the late gap, noise and
    the switched bridge: the same numbers bit for bit."""
    from levtune.simulation import scalar

    d = late_gap_design(name)
    table = plant_table.design_table(d, shape=33)
    inp = scenarios.inputs(d, table, Scenario(kind="payload", mass=0.2, at=0.01, duration=0.06))
    for pwm in ("averaged", "switched"):
        options = engine.Options(pwm=pwm, seed=3)
        a = engine.simulate_numpy(d, table, inp, options)
        paths = {"scalar": scalar.simulate(d, table, inp, options)}
        if kernel.available():
            paths["kernel"] = kernel.simulate(d, table, inp, options, lanes=False)
            paths["lanes"] = kernel.simulate(d, table, inp, options, lanes=True)
        for path, b in paths.items():
            for field in ("gap", "velocity", "current", "gap_meas", "i_meas", "command", "voltage", "energy",
                          "saturated", "contact"):
                assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), (pwm, path, field)
    m = linear.oversampling(d)
    delay = LATE_PATHS[name][1]
    on_time = engine.simulate_numpy(d, table, inp, engine.Options(noise=False))
    # what the gap controllers read at gap sample k is the gap measured at k - delay
    read = on_time.gap_meas[0, ::m]
    gap_sensor = traces.sensors(d.config, noise=False)[0]
    assert np.array_equal(read[delay:], gap_sensor.read(on_time.gap[0, ::m][:-delay]).astype(float))
    assert np.all(read[:delay] == read[delay])  # at rest before t = 0


def test_the_table_is_the_nonlinear_plant_and_its_tangent_the_analysed_plant():
    from levtune.plant.nonlinear import nonlinear_plant

    for file in sorted(CONFIGS.glob("*.toml")):
        d = design(load_config(file))
        plant = nonlinear_plant(d.config, d.operating_point)
        table = plant_table.design_table(d)
        rng = np.random.default_rng(1)
        low, high = d.config.actuator.gap_range
        gaps = rng.uniform(low, high, 200)
        currents = rng.uniform(*d.config.drive.current_limits, 200)
        f, inductance, c = plant_table.interpolate(table, gaps, currents)
        np.testing.assert_allclose(f, plant.force(gaps, currents), rtol=2e-5, atol=1e-6 * plant.weight(), err_msg=file.name)
        np.testing.assert_allclose(inductance, plant.inductance(gaps, currents), rtol=2e-5, err_msg=file.name)
        np.testing.assert_allclose(c, -plant.motional(gaps, currents), rtol=2e-5, atol=1e-6, err_msg=file.name)
        # at the operating point: k_x, k_i, L0 of the analysis
        op, h = d.operating_point, 1e-7
        x = np.array([op.gap - h, op.gap + h, op.gap, op.gap])
        i = np.array([op.bias_current, op.bias_current, op.bias_current - 1e-4, op.bias_current + 1e-4])
        f = plant_table.interpolate(table, x, i)[0]
        assert (f[1] - f[0]) / (2 * h) == pytest.approx(op.k_x, rel=1e-4), file.name
        assert (f[3] - f[2]) / 2e-4 == pytest.approx(op.k_i, rel=1e-4), file.name


SCENARIOS = [Scenario(kind="step", step=1e-4, duration=0.02), Scenario(kind="lift-off", duration=0.02),
             Scenario(kind="payload", mass=0.3, at=0.004, duration=0.02),
             Scenario(kind="force", force=-2.0, at=0.004, duration=0.02)]


@pytest.mark.skipif(not kernel.available(), reason="no C compiler: the numpy path runs alone")
# the sensorless estimator and the schedule have code paths of their own
@pytest.mark.parametrize("file", slow.configs(sorted(CONFIGS.glob("*.toml")), also=("ahmed2016-sensorless", "rickwaertz2021-scheduled")))
def test_the_kernel_computes_what_the_numpy_path_computes(file):
    d = design(load_config(file))
    table = plant_table.design_table(d, shape=33)
    for scenario in SCENARIOS:
        for pwm in ("averaged", "switched"):
            inp = scenarios.inputs(d, table, scenario)
            inp = type(inp)(**{**inp.__dict__, "gap_ref": inp.gap_ref[:12], "payload": inp.payload[:12],
                               "force": inp.force[:12]})
            options = engine.Options(pwm=pwm)
            a = engine.simulate_numpy(d, table, inp, options)
            b = kernel.simulate(d, table, inp, options)
            for name in ("gap", "velocity", "current", "gap_meas", "i_meas", "command", "voltage", "energy",
                         "saturated", "contact"):
                assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), (scenario.kind, pwm, name)


def test_controllers_run_bit_for_bit_as_levtune_trace():
    # the paper cascade without the zero-current loop: gap PID at 1 ms, current PI at 50 us; the
    # current limited to 3 A, which the lift-off reaches
    d = design(config_variant_of(CONFIGS / "rickwaertz2021.toml", zero_current=None,
                                 **{"drive.current_limits": [-1.5, 3.0]}))
    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, Scenario(kind="lift-off", duration=0.05))
    tr = engine.simulate(d, table, inp)
    blocks = controllers.blocks(d)
    m = linear.oversampling(d)
    outer = np.arange(0, inp.samples, m)
    begin = start.start(d, inp)  # at rest on the stop: the bumpless start
    gap = reference.trace(blocks["gap"], {"gap_ref": inp.gap_ref[outer].astype(np.float32),
                                          "gap_meas": tr.gap_meas[0, outer].astype(np.float32)}, states=begin.states["gap"])
    assert np.array_equal(gap["i_ref"], tr.command[0, outer].astype(np.float32))
    # the current loop follows the command one gap sample later
    held = np.repeat(np.concatenate([[begin.command], gap["i_ref"][:-1]]), m)
    current = reference.trace(blocks["current"], {"i_ref": held[:inp.samples], "i_meas": tr.i_meas[0].astype(np.float32)},
                              states=begin.states["current"])
    assert np.array_equal(current["v"], tr.voltage[0].astype(np.float32))
    assert tr.saturated[0].any()  # lift-off saturates: the clamps and anti-windup are exercised too


def test_zero_power_state_feedback_runs_bit_for_bit_as_levtune_trace():
    d = design(load_config(CONFIGS / "ahmed2016-zero-power.toml"))
    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, Scenario(kind="payload", mass=0.88, at=0.1, duration=1.0))
    tr = engine.simulate(d, table, inp)
    block = controllers.blocks(d)["state_feedback"]
    out = reference.trace(block, {"gap_meas": tr.gap_meas[0].astype(np.float32), "i_meas": tr.i_meas[0].astype(np.float32)})
    assert np.array_equal(out["v"], tr.voltage[0].astype(np.float32))


def test_switched_pwm_shows_the_ripple_the_average_hides():
    # current loop at 25 us, PWM at 10 kHz: the samples fall on the carrier's troughs and peaks
    # (the pulse centres, where the ripple passes its mean) and half-way between (its extremes)
    d = design(config_variant_of(CONFIGS / "rickwaertz2021.toml", **{"current_loop.sample_time": 25e-6}))
    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, Scenario(kind="step", step=1e-4, duration=0.02))
    averaged = engine.simulate(d, table, inp)
    switched = engine.simulate(d, table, inp, engine.Options(pwm="switched"))
    # near 50 % duty the triangle's half swing is V_dc T / (4 L): 1.93 A
    ripple = d.config.drive.dc_link / (4 * d.config.drive.pwm_frequency * d.operating_point.inductance)
    difference = switched.current[0] - averaged.current[0]
    assert np.mean(np.abs(difference[1::2])) == pytest.approx(ripple, rel=0.1)
    assert np.mean(np.abs(difference[0::2])) < 0.2 * ripple
    from levtune.simulation.engine import high_time

    period = 1 / d.config.drive.pwm_frequency
    t = np.linspace(0, 3 * period, 7)
    assert np.allclose(high_time(t, 0.5, period), t / 2)  # 50 % duty: high half the time
    assert high_time(np.array([period]), 0.2, period)[0] == pytest.approx(0.2 * period)


def test_energy_drawn_balances_losses_and_stored_energy():
    # prescribed voltage, no controller: v i = R i^2 + dW/dt + d(KE + PE)/dt (inductance profile:
    # an energy-consistent model), integrated by the engine's RK4 on the tabulated plant
    from levtune.plant.nonlinear import nonlinear_plant

    d = design(load_config(CONFIGS / "ahmed2016-zero-power.toml"))
    plant = nonlinear_plant(d.config, d.operating_point)
    assert plant.energy_consistent
    table = plant_table.design_table(d)
    h, n = 2e-5, 2000
    gap, vel, cur, energy = (np.array([v]) for v in (d.operating_point.gap, 0.0, 0.0, 0.0))
    mass = np.array([plant.mass])
    loss, i_prev = 0.0, cur.copy()
    start = (gap.copy(), vel.copy(), cur.copy())
    for k in range(n):
        v = np.array([5.0 * np.sin(2 * np.pi * 50 * k * h)])
        gap, vel, cur, energy = engine.rk4(table, gap, vel, cur, energy, v, mass, 0.0, h)
        loss += 0.5 * h * plant.resistance * float(i_prev[0] ** 2 + cur[0] ** 2)
        i_prev = cur.copy()
    low, high = d.config.actuator.gap_range
    assert low < gap[0] < high  # no end-stop impact (which dissipates)
    stored = (plant.magnetic_energy(gap, cur) - plant.magnetic_energy(start[0], start[2])
              + plant.kinetic_energy(vel) - plant.kinetic_energy(start[1])
              + plant.potential_energy(gap) - plant.potential_energy(start[0]))
    assert float(energy[0]) == pytest.approx(loss + float(stored[0]), rel=1e-4)


SENSORS = {"sensors": {"adc_bits": 12, "adc_reference": 3.3,
                       "gap": {"gain": 2000.0, "noise": 2e-7},
                       "current": {"sensitivity": 0.206, "offset": 1.65, "noise": 0.01}}}


def test_a_batch_of_variants_with_adc_and_noise_is_the_numpy_path_run_by_run():
    # 5 Monte Carlo variants (payload, temperature, R, L and sensor gain tolerances), 12-bit ADC and
    # sensor noise:
    # the kernel's vector lanes, its one-run path and the numpy path agree bit for bit
    import tomllib

    from levtune.config import Config
    from levtune.simulation import batch

    data = tomllib.loads((CONFIGS / "rickwaertz2021.toml").read_text(encoding="utf-8"))
    data.update(SENSORS)
    data["envelope"] = {"payload": [0.0, 2.0], "temperature": [20.0, 60.0],
                        "tolerances": {"resistance": 0.05, "inductance": 0.05, "gap_sensor_gain": 0.02,
                                       "current_sensor_gain": 0.03}}
    d = design(Config.model_validate(data))
    tables, infeasible = batch.variants(d.config, 5, seed=2)
    table = plant_table.stack(tables)
    assert table.runs == 5 and not infeasible
    assert np.all(np.abs(table.gains - 1) > 1e-4) and np.all(np.abs(table.gains - 1) <= 0.03)
    inp = scenarios.inputs(d, table, Scenario(kind="step", step=1e-4, duration=0.004))
    options = engine.Options(seed=7)
    a = engine.simulate_numpy(d, table, inp, options)
    assert np.ptp(a.gap_meas[:, :10]) > 0  # the noise and the ADC act
    lsb = 3.3 / 2 ** 12 / 2000.0
    assert np.allclose(np.round((a.gap_meas - a.gap_meas[0, 0]) / lsb, 3) % 1, 0, atol=2e-3)  # on the ADC's grid
    # each run reads its gap through its own sensor gain: 2 % reads 20 um on 1.1 mm
    assert np.allclose(a.gap_meas[:, 0] / a.gap[:, 0], table.gains[:, 0], atol=2 * lsb / 1.1e-3 + 3e-6)
    if not kernel.available():
        pytest.skip("no C compiler: the numpy path runs alone")
    for lanes in (True, False):
        b = kernel.simulate(d, table, inp, options, lanes=lanes)
        for name in ("gap", "velocity", "current", "gap_meas", "i_meas", "command", "voltage", "energy",
                     "saturated", "contact"):
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), (lanes, name)
    # the same runs split into chunks draw the same noise (batch.run simulates in chunks)
    tail = plant_table.stack(tables[3:])
    c = engine.simulate_numpy(d, tail, inp, options, first_run=3)
    assert np.array_equal(c.gap, a.gap[3:])


# the sensorless estimator and the schedule have code paths of their own
@pytest.mark.parametrize("file", slow.configs(sorted(CONFIGS.glob("*.toml")), also=("ahmed2016-sensorless", "rickwaertz2021-scheduled")))
def test_the_python_float_path_of_one_run_computes_what_the_numpy_path_computes(file):
    from levtune.simulation import scalar

    d = design(load_config(file))
    table = plant_table.design_table(d, shape=33)
    for scenario in SCENARIOS:
        for pwm in ("averaged", "switched"):
            inp = scenarios.inputs(d, table, scenario)
            inp = type(inp)(**{**inp.__dict__, "gap_ref": inp.gap_ref[:12], "payload": inp.payload[:12],
                               "force": inp.force[:12]})
            options = engine.Options(pwm=pwm)
            a = engine.simulate_numpy(d, table, inp, options)
            b = scalar.simulate(d, table, inp, options)
            for name in ("gap", "velocity", "current", "gap_meas", "i_meas", "command", "voltage", "energy",
                         "saturated", "contact"):
                assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), (scenario.kind, pwm, name)


@pytest.mark.parametrize("file", ["rickwaertz2021.toml", "ahmed2016-zero-power.toml"])
def test_balance_gap_is_where_the_tabulated_magnets_carry_the_load(file):
    """scenarios.balance_gap (the plant's closed form) against the table the engine integrates:
    F(x, 0 A) = (m + payload) g + force there, to the table's 2e-5; NaN without magnets."""
    d = design(load_config(CONFIGS / file))
    table = plant_table.design_table(d)
    for payload, force in ((0.0, 0.0), (0.5, 0.0), (0.0, -2.0)):
        gap = scenarios.balance_gap(d, table, payload, force)
        load = (float(table.mass[0]) + payload) * table.gravity + force
        f = plant_table.interpolate(table, np.array([gap]), np.array([0.0]))[0][0]
        assert f == pytest.approx(load, rel=2e-5)
    pd = design(load_config(CONFIGS / "ahmed2016-pd.toml"))
    assert np.isnan(scenarios.balance_gap(pd, plant_table.design_table(pd)))

