"""The nonlinear plant of every actuator model: the invariant (linearised at the
operating point it is exactly the linear plant the analysis uses), the force balance, the energy
function's consistency with the voltage equation, the end stops.

The cases are the five bundled configs and the actuator variants of tests/matrix.py (hybrid
circuit, inductance profile with and without magnet, C-core with and without magnet, the
linearised tables), each with the first valid combination of loops the matrix builds for it.
"""

from __future__ import annotations

from dataclasses import replace

import matrix as M  # before numpy: it keeps BLAS single-threaded (see tests/matrix.py)
import numpy as np
import pytest
import slow
from conftest import CONFIGS
from hypothesis import given, settings
from hypothesis import strategies as st

from levtune.config import load_config, parse_config
from levtune.errors import ConfigError
from levtune.loop.blocks import coil_plant
from levtune.pipeline.run import design
from levtune.plant import profile as ind
from levtune.plant.nonlinear import end_stop, linearise, nonlinear_plant
from levtune.plant.operating_point import actuator_profile

BUNDLED = sorted(p.name for p in CONFIGS.glob("*.toml"))


def _matrix_config(plant_name: str, zero_power: bool | None = None):
    """The first valid combination of the matrix on this actuator (with or without [zero_power]:
    the operating point moves to the force-balance gap with it)."""
    combo = next(c for c in M.combinations() if c.plant == plant_name and not M.violations(c)
                 and zero_power in (None, c.zero_power))
    return parse_config(M.config_text(combo), file=f"matrix:{combo.id}")


CASES = {**{name: (lambda name=name: load_config(CONFIGS / name)) for name in BUNDLED},
         **{f"matrix:{name}": (lambda name=name: _matrix_config(name, False)) for name in M.PLANTS},
         **{f"matrix:{name}/zero-power": (lambda name=name: _matrix_config(name, True))
            for name, plant in M.PLANTS.items() if plant.magnet}}
"""Every config the nonlinear plant is tested on, built lazily (name -> () -> Config)."""


def config_of(case: str):
    return CASES[case]()


def numeric_jacobian(plant, gap, velocity, current, voltage, mass=None):
    """Central differences of plant.derivatives in (gap, velocity, current) and voltage."""
    x = np.array([gap, velocity, current, voltage], dtype=float)
    steps = np.array([1e-8, 1e-5, 1e-5, 1e-4])

    def f(y):
        return np.array(plant.derivatives(*y, mass=mass), dtype=float)

    cols = []
    for k, h in enumerate(steps):
        e = np.zeros(4)
        e[k] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    jac = np.column_stack(cols)
    return jac[:, :3], jac[:, 3:]


def assert_close_rows(actual, expected, rtol):
    """Row-wise relative agreement (each row against its own largest entry)."""
    scale = np.maximum(np.max(np.abs(expected), axis=1, keepdims=True), 1e-300)
    assert np.all(np.abs(actual - expected) <= rtol * scale), (actual, expected)


# ---------------------------------------------------------------------------------------------
# (a) The invariant


@pytest.mark.parametrize("case", list(CASES))
def test_linearised_at_the_operating_point_is_the_analysed_plant(case):
    config = config_of(case)
    d = design(config, allow_unstable=True)
    op = d.operating_point
    parts = d.loop_parts
    analysed = coil_plant(parts.mass, parts.k_i, parts.k_x, parts.inductance, parts.resistance)
    plant = nonlinear_plant(config)
    assert plant.operating_point == op
    lin = linearise(plant, op.gap, op.bias_current)
    # the analytic Jacobian: the same coefficients and arithmetic as coil_plant, to the last bit
    np.testing.assert_array_equal(lin.A, analysed.A)
    np.testing.assert_array_equal(lin.B, analysed.B)
    np.testing.assert_allclose(lin.E[:, 0], [0.0, 1.0 / parts.mass, 0.0], rtol=1e-15)
    # numerically, by central differences of the derivatives at the steady coil voltage R i0
    a_num, b_num = numeric_jacobian(plant, op.gap, 0.0, op.bias_current, op.resistance * op.bias_current)
    assert_close_rows(a_num, analysed.A, rtol=1e-6)
    np.testing.assert_allclose(b_num, analysed.B, rtol=1e-6, atol=0)
    assert plant.linear_only == (config.actuator.model == "linearized")


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("coil", ["measured", "circuit"])
def test_the_analytic_jacobian_holds_away_from_the_operating_point(case, coil):
    # moving, off the force balance and with v != R i: every gradient of L, M and F is exercised
    config = config_of(case)
    plant = nonlinear_plant(config, coil=coil)
    low, high = plant.gap_range
    gap = low + 0.37 * (high - low)
    current = plant.operating_point.bias_current + 0.8
    velocity, voltage, mass = -0.03, 2.5, plant.mass * 1.3
    lin = linearise(plant, gap, current, voltage=voltage, velocity=velocity, mass=mass)
    a_num, b_num = numeric_jacobian(plant, gap, velocity, current, voltage, mass=mass)
    assert_close_rows(a_num, lin.A, rtol=1e-6)
    np.testing.assert_allclose(b_num, lin.B, rtol=1e-6)


def test_the_circuit_coil_linearises_to_the_circuit_inductance_not_the_measured_one():
    # ERRATA 000-9: the consistent variant replaces the measured 389 uH by L_c(x0) ~ 2.4 mH; only
    # the measured-L variant (the default) is the analysed plant.
    config = load_config(CONFIGS / "rickwaertz2021.toml")
    plant = nonlinear_plant(config, coil="circuit")
    op = plant.operating_point
    lin = linearise(plant, op.gap, op.bias_current)
    assert lin.B[2, 0] == pytest.approx(1.0 / op.circuit_inductance, rel=1e-13)
    assert op.circuit_inductance == pytest.approx(2.39e-3, rel=0.01)
    assert op.circuit_inductance / op.inductance == pytest.approx(6.1, rel=0.02)  # "about six times"
    assert lin.A[2, 1] == pytest.approx(op.k_i / op.circuit_inductance, rel=1e-13)
    assert nonlinear_plant(config).coil == "measured" and "ERRATA 000-9" in nonlinear_plant(config).notes[0]
    assert plant.coil == "circuit" and plant.energy_consistent and not nonlinear_plant(config).energy_consistent


def test_batch_axis_broadcasts():
    plant = nonlinear_plant(load_config(CONFIGS / "ahmed2016-zero-power.toml"))
    gaps = np.linspace(4e-3, 9e-3, 7)
    currents = np.array([[-1.0], [0.0], [2.0]])
    masses = np.array([[1.165], [1.5], [2.045]])
    out = plant.derivatives(gaps, 0.01, currents, 1.0, mass=masses, external_force=np.zeros(7))
    assert all(o.shape == (3, 7) for o in out)
    for r in range(3):
        for k in range(7):
            one = plant.derivatives(gaps[k], 0.01, currents[r, 0], 1.0, mass=masses[r, 0])
            assert [float(o[r, k]) for o in out] == [float(o) for o in one]
    lin = linearise(plant, gaps, currents)
    assert lin.A.shape == (3, 7, 3, 3) and lin.B.shape == (3, 7, 3, 1)


def test_a_linearized_actuator_is_flagged_and_needs_its_bias():
    config = _matrix_config("linearized")
    plant = nonlinear_plant(config)
    assert plant.linear_only and plant.coil == "linear" and "no nonlinear model" in plant.notes[0]
    op = plant.operating_point
    # the tangent of thesis Eq. 2.9: exactly affine
    assert plant.force(op.gap + 1e-4, op.bias_current + 0.5) == pytest.approx(
        op.weight + op.k_x * 1e-4 + op.k_i * 0.5, rel=1e-14)
    data = M.config_data(next(c for c in M.combinations() if c.plant == "linearized" and not M.violations(c)))
    data["actuator"] = {k: v for k, v in data["actuator"].items() if k != "bias_current"}
    import tomli_w

    with pytest.raises(ConfigError) as err:
        nonlinear_plant(parse_config(tomli_w.dumps(data)))
    assert err.value.key == "actuator.bias_current"


def test_an_unknown_coil_model_is_refused():
    with pytest.raises(ValueError, match="measured, circuit"):
        nonlinear_plant(load_config(CONFIGS / "rickwaertz2021.toml"), coil="ideal")


# ---------------------------------------------------------------------------------------------
# The energy function against the voltage equation (the integrated balance: test_nonlinear_energy)


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("coil", ["measured", "circuit"])
def test_energy_gradient_is_the_voltage_equations_power(case, coil):
    # dW = i dpsi + F dx - D dt: dW/di = i L and dW/dx = i M + F - D/x' (D = 0 when consistent)
    plant = nonlinear_plant(config_of(case), coil=coil)
    low, high = plant.gap_range
    gap = np.linspace(low + 0.1 * (high - low), high - 0.1 * (high - low), 5)
    current = np.array([[-1.0], [0.3], [2.0]]) + plant.operating_point.bias_current
    hx, hi, vel = 1e-8, 1e-5, 0.7
    dw_dx = (plant.magnetic_energy(gap + hx, current) - plant.magnetic_energy(gap - hx, current)) / (2 * hx)
    dw_di = (plant.magnetic_energy(gap, current + hi) - plant.magnetic_energy(gap, current - hi)) / (2 * hi)
    power_x = current * plant.motional(gap, current) + plant.force(gap, current)
    defect = plant.energy_defect(gap, vel, current) / vel
    np.testing.assert_allclose(dw_di, current * plant.inductance(gap, current), rtol=1e-6,
                               atol=1e-6 * np.max(np.abs(dw_di)))
    np.testing.assert_allclose(dw_dx, power_x - defect, rtol=1e-6, atol=1e-6 * np.max(np.abs(power_x)))
    assert np.all(defect == 0) == plant.energy_consistent


def test_hybrid_energy_defect_is_half_the_circuit_inductance_slope():
    # ERRATA 000-9: D = 1/2 L_c'(x) i^2 x'; a consistent model has dL/dx = dM/di (reciprocity),
    # the measured-L mix has dL/dx = 0 but dM/di = L_c'(x): the same half of it goes missing.
    plant = nonlinear_plant(load_config(CONFIGS / "rickwaertz2021.toml"))
    gap, current, vel = 1.2e-3, 1.5, 0.02
    slope = plant.magnetics.circuit_inductance_slope(gap)
    h = 1e-9
    from levtune.plant.hybrid import hybrid_coil_inductance

    numeric = (hybrid_coil_inductance(plant.magnetics.circuit, gap + h)
               - hybrid_coil_inductance(plant.magnetics.circuit, gap - h)) / (2 * h)
    assert slope == pytest.approx(numeric, rel=1e-6)
    assert plant.energy_defect(gap, vel, current) == pytest.approx(0.5 * slope * current**2 * vel, rel=1e-14)
    _, dm_di = plant.magnetics.motional_gradient(gap, current)
    assert dm_di == pytest.approx(slope, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# (c) Equilibrium


@pytest.mark.parametrize("case", list(CASES))
def test_derivatives_vanish_at_the_force_balance(case):
    plant = nonlinear_plant(config_of(case))
    op = plant.operating_point
    hold = float(plant.holding_current(op.gap))
    d = plant.derivatives(op.gap, 0.0, hold, op.resistance * hold)
    assert d[0] == 0.0 and d[2] == pytest.approx(0.0, abs=1e-9)
    assert abs(d[1]) <= 1e-12 * plant.gravity
    assert plant.force(op.gap, hold) == pytest.approx(op.weight, rel=1e-12)
    if np.isfinite(op.holding_current):
        assert hold == pytest.approx(op.holding_current, rel=1e-12, abs=1e-15)
    if op.is_equilibrium and np.isfinite(op.force):  # the configured bias: within 1 % of m g
        assert abs(plant.derivatives(op.gap, 0.0, op.bias_current, op.resistance * op.bias_current)[1]) <= (
            0.01 * plant.gravity)


def test_holding_currents_of_the_documents():
    # ERRATA 001-9: the fit holds 1.165 kg at 8 mm with 4.72 A (Table 3.1 states 4.7 A)
    plant = nonlinear_plant(load_config(CONFIGS / "ahmed2016-pd.toml"))
    assert plant.holding_current(8e-3) == pytest.approx(4.72, abs=0.005)
    assert plant.holding_current(8e-3, mass=0.965) == pytest.approx(4.30, abs=0.005)
    # ERRATA 000-8: with mu_r = 1.04 the magnets alone hold 5.3 kg at 1.109 mm (Fig. 6: 1.11 mm)
    paper = nonlinear_plant(load_config(CONFIGS / "rickwaertz2021.toml"))
    assert paper.balance_gap(0.0) == pytest.approx(1.11e-3, abs=0.005e-3)
    assert paper.balance_gap(0.0) == pytest.approx(paper.operating_point.zero_current_gap, rel=1e-14)


def test_zero_power_gap_and_the_payload_of_fig_5_6():
    # Table 5.1 / ERRATA 001-8: the magnets (i_m = 4.24 A) hold 1.165 kg at i = 0 at 7.09 mm.
    config = load_config(CONFIGS / "ahmed2016-zero-power.toml")
    plant = nonlinear_plant(config)
    op = plant.operating_point
    assert op.gap == pytest.approx(7.09e-3, abs=0.01e-3)
    assert plant.holding_current(op.gap) == pytest.approx(0.0, abs=1e-12)
    d = plant.derivatives(op.gap, 0.0, 0.0, 0.0)
    assert d[0] == 0.0 and d[2] == 0.0 and abs(d[1]) <= 1e-12 * plant.gravity
    # thesis Fig. 5.6: +0.88 kg. The zero-power loop drives the mean current to zero, so the
    # carrier settles where the magnets alone hold 2.045 kg: profile.balance_gap, and a root of
    # F(x, 0) = m g found independently by bisection lies there too. (Fig. 5.6 prints the
    # trace, no number to assert.)
    loaded = 1.165 + 0.88
    profile, _ = actuator_profile(config)
    expected = float(ind.balance_gap(profile, loaded * config.environment.gravity, 0.0))
    gap = float(plant.balance_gap(0.0, mass=loaded))
    assert gap == expected
    from scipy.optimize import brentq

    root = brentq(lambda x: plant.force(x, 0.0) - loaded * plant.gravity, *plant.gap_range, xtol=1e-15)
    assert gap == pytest.approx(root, rel=1e-10)
    assert plant.gap_range[0] < gap < op.gap  # heavier: closer to the stator, still in range
    d = plant.derivatives(gap, 0.0, 0.0, 0.0, mass=loaded)
    assert abs(d[1]) <= 1e-12 * plant.gravity and d[2] == 0.0
    # an external force of 0.88 kg-weight is the same load
    assert plant.balance_gap(0.0, external_force=0.88 * plant.gravity) == pytest.approx(gap, rel=1e-13)


# ---------------------------------------------------------------------------------------------
# (e) End stops


def test_end_stop_rule_is_inelastic_and_lets_the_force_lift_off():
    low, high = 1e-3, 2e-3
    gap = np.array([0.5e-3, 1e-3, 1e-3, 1e-3, 1.5e-3, 2e-3, 2e-3, 2.5e-3])
    vel = np.array([-0.1, -0.1, 0.0, 0.2, -0.3, 0.0, 0.0, 0.1])
    net = np.array([-5.0, 3.0, -1.0, -1.0, 7.0, 2.0, -2.0, 1.0])
    s = end_stop(gap, vel, net, (low, high))
    np.testing.assert_array_equal(s.gap, [1e-3, 1e-3, 1e-3, 1e-3, 1.5e-3, 2e-3, 2e-3, 2e-3])
    np.testing.assert_array_equal(s.velocity, [0.0, 0.0, 0.0, 0.2, -0.3, 0.0, 0.0, 0.0])
    # pressed on: taken by the stop; pulling away: passes (lift-off); moving away or free: passes
    np.testing.assert_array_equal(s.net_force, [0.0, 3.0, 0.0, -1.0, 7.0, 0.0, -2.0, 0.0])
    np.testing.assert_array_equal(s.contact, [True, True, True, True, False, True, True, True])


def _settle_at_far_stop(plant, current, duration=0.02, dt=2e-6):
    """RK4 with the end-stop projection after each step, the coil current held at ``current`` by
    its steady voltage R i (the carrier starts at rest on the far stop, so no motional voltage
    until it moves)."""
    high = plant.gap_range[1]
    y = np.array([high, 0.0, current])
    voltage = plant.resistance * current
    lifted = False

    def f(y):
        return np.array(plant.derivatives(y[0], y[1], y[2], voltage), dtype=float)

    for _ in range(int(duration / dt)):
        k1 = f(y)
        k2 = f(y + dt / 2 * k1)
        k3 = f(y + dt / 2 * k2)
        k4 = f(y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        stop = plant.end_stop(y[0], y[1], 0.0)
        y[0], y[1] = float(stop.gap), float(stop.velocity)
        lifted |= y[0] < high
    return y, lifted


# RK4 in plain Python, 4-7 s a case: the paper's actuator by default, the thesis's in the slow run
@pytest.mark.parametrize("case", slow.split(["rickwaertz2021.toml", "ahmed2016-zero-power.toml", "ahmed2016-pd.toml"],
                                            ["rickwaertz2021.toml"]))
@pytest.mark.slow
def test_carrier_on_the_far_stop_stays_until_the_force_lifts_it(case):
    plant = nonlinear_plant(config_of(case))
    high = plant.gap_range[1]
    hold = float(plant.holding_current(high))
    # too little force: 2 % below the holding current's force, it rests on the stop
    weak = float(plant.holding_current(high, mass=0.98 * plant.mass))
    assert weak < hold
    d = plant.derivatives(high, 0.0, weak, plant.resistance * weak)
    assert d[0] == 0.0 and d[1] == 0.0
    y, lifted = _settle_at_far_stop(plant, weak)
    assert not lifted and y[0] == high and y[1] == 0.0
    # enough force: 2 % above, the carrier lifts off towards the stator
    strong = float(plant.holding_current(high, mass=1.02 * plant.mass))
    d = plant.derivatives(high, 0.0, strong, plant.resistance * strong)
    assert d[1] == pytest.approx(-0.02 * plant.gravity, rel=1e-6)
    y, lifted = _settle_at_far_stop(plant, strong, duration=0.005)
    assert lifted and y[0] < high and y[1] < 0


def test_impact_on_the_near_stop_loses_the_velocity():
    plant = nonlinear_plant(load_config(CONFIGS / "rickwaertz2021.toml"))
    low = plant.gap_range[0]
    # arriving fast with a strong pull: held at the stop, no velocity, no acceleration into it
    d = plant.derivatives(low - 1e-6, -0.2, 3.0, 0.0)
    assert d[0] == 0.0 and d[1] == 0.0
    s = plant.end_stop(low - 1e-6, -0.2, plant.net_force(low, 3.0))
    assert s.gap == low and s.velocity == 0.0 and s.net_force == 0.0 and s.contact
    # the coil still sees its voltage, the motional term of a carrier at rest is 0
    assert d[2] == pytest.approx((0.0 - plant.resistance * 3.0) / plant.inductance(low, 3.0), rel=1e-14)


_finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(gap=st.floats(-1.0, 3.0, **_finite), velocity=st.floats(-5.0, 5.0, **_finite),
       net=st.floats(-100.0, 100.0, **_finite))
def test_end_stop_rule_properties(gap, velocity, net):
    low, high = 0.5, 2.0
    s = end_stop(gap, velocity, net, (low, high))
    assert low <= s.gap <= high
    if low < gap < high:  # off the stops nothing changes
        assert (s.gap, s.velocity, s.net_force, bool(s.contact)) == (gap, velocity, net, False)
        return
    assert s.contact
    at_low = gap <= low
    # never into the stop: neither moving nor accelerated into it
    assert (s.velocity >= 0) if at_low else (s.velocity <= 0)
    if s.velocity == 0:
        assert (s.net_force >= 0) if at_low else (s.net_force <= 0)
    # a force away from the stop always passes (it lifts the carrier off)
    if (net > 0) == at_low and net != 0:
        assert s.net_force == net
    # the rule is a projection: applying it twice changes nothing more
    again = end_stop(s.gap, s.velocity, s.net_force, (low, high))
    assert tuple(map(float, again[:3])) == tuple(map(float, s[:3]))


def test_plant_parameters_may_be_arrays_along_the_batch_axis():
    # a Monte Carlo batch of tolerances: the coil resistance and the magnets' remanence per run
    config = load_config(CONFIGS / "rickwaertz2021.toml")
    plant = nonlinear_plant(config)
    resistance = np.array([1.0, 1.064, 1.2])
    remanence = np.array([0.85, 0.87, 0.9])
    circuit = plant.magnetics.circuit
    batch = replace(plant, resistance=resistance,
                    magnetics=replace(plant.magnetics, circuit=replace(circuit, remanence=remanence)))
    out = batch.derivatives(1.2e-3, 0.01, 0.5, 2.0, mass=np.array([5.3, 5.3, 6.0]))
    assert all(o.shape == (3,) for o in out)
    for k in range(3):
        one = replace(plant, resistance=float(resistance[k]),
                      magnetics=replace(plant.magnetics, circuit=replace(circuit, remanence=float(remanence[k]))))
        expected = one.derivatives(1.2e-3, 0.01, 0.5, 2.0, mass=[5.3, 5.3, 6.0][k])
        assert [float(o[k]) for o in out] == pytest.approx([float(e) for e in expected], rel=1e-15)
