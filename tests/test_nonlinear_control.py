"""The nonlinear plant against an independent model: python-control's
``nlsys`` of each actuator, written here from the config's numbers and the documents' equations
(paper 000 Eqs. 6-8 and 9; thesis 001 Eqs. 2.3, 2.6, 2.16, 2.23, 5.3-5.4; the derivatives by
complex step, not by levtune's closed forms), under the same prescribed voltage, simulated by
``control.input_output_response``, agrees with levtune's plant integrated by scipy's solve_ivp.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_nonlinear_plant import config_of

from levtune.plant.nonlinear import nonlinear_plant

MU0 = 4e-7 * np.pi
AGREEMENT = 1e-9
"""Largest difference of each state, relative to its swing over the run (both integrators at
rtol 1e-11; measured 2e-15 .. 6e-11)."""


def d_dz(f, z):
    """df/dz of a real-analytic f by the complex step: exact to rounding (no subtraction)."""
    h = 1e-30 * max(abs(z), 1.0)
    return np.imag(f(z + 1j * h)) / h


def independent_model(config):
    """(F(x, i), L(x, i), M(x, i)) of the actuator, from the config alone."""
    a = config.actuator
    if a.model == "hybrid-circuit":
        mag, n = a.magnet, a.coil.turns

        def force(x, i):  # paper 000 Eqs. (6)-(8)
            b = (n * i * MU0 * mag.relative_permeability + 2 * mag.remanence * mag.thickness) / (
                2 * (mag.thickness + x * mag.relative_permeability))
            return b * b * mag.area / MU0

        # ERRATA 000-9: the measured L, the motional coefficient -dF/dI (reciprocity, Eq. 10)
        return force, (lambda x, i: a.coil.inductance), (lambda x, i: -d_dz(lambda c: force(x, c), i))
    if a.model == "linearized":
        lin, x0, i0 = a.linearized, a.gap, a.bias_current
        weight = a.mass * config.environment.gravity
        return ((lambda x, i: weight + lin.k_x * (x - x0) + lin.k_i * (i - i0)),
                (lambda x, i: lin.inductance), (lambda x, i: -lin.k_i))
    if a.model == "inductance-profile":
        p = a.inductance
        i_m = p.magnet_current

        def inductance(x):  # thesis Eq. (2.23), ERRATA 001-1
            return (p.p1 * x + p.p2) / (x + p.q1)
    else:
        c, n = a.c_core, a.coil.turns
        i_m = (c.magnet_current if c.magnet_current is not None
               else 2 * (c.coercivity or 0.0) * c.magnet_thickness / n)  # ERRATA 001-6

        def inductance(x):  # thesis Eq. (2.6), magnets in the path as in Eq. (5.3)
            return n * n * MU0 * c.pole_area / (2 * x + 2 * c.magnet_thickness + c.core_length / c.core_permeability)

    def force(x, i):  # thesis Eqs. (2.3), (5.4)
        return -0.5 * d_dz(inductance, x) * (i + i_m) ** 2

    # v = R i + d/dt[L(x)(i + i_m)] (thesis Eq. 2.16 with the magnet current of Sec. 5.2)
    return force, (lambda x, i: inductance(x)), (lambda x, i: d_dz(inductance, x) * (i + i_m))


def python_control_response(config, times, voltage, start):
    """The independent model as a control.nlsys whose input is the voltage source's time: the
    prescribed v(t) is evaluated at the solver's times (a sampled input would be interpolated
    linearly, with a kink at every sample that the adaptive solver must step through)."""
    import control

    force, inductance, motional = independent_model(config)
    a = config.actuator
    m, g, r = a.mass, config.environment.gravity, a.coil.resistance

    def update(t, x, u, params):
        gap, vel, cur = x
        return [vel, g - force(gap, cur) / m,
                (voltage(t) - r * cur - motional(gap, cur) * vel) / inductance(gap, cur)]

    sys = control.nlsys(update, None, inputs=0, states=["gap", "velocity", "current"], name="actuator")
    res = control.input_output_response(sys, times, 0.0, start, solve_ivp_method="DOP853",
                                        solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-15})
    return res.states


def levtune_response(plant, times, voltage, start):
    from scipy.integrate import solve_ivp

    def rhs(t, y):
        return [float(d) for d in plant.derivatives(*y, voltage(t))]

    sol = solve_ivp(rhs, (times[0], times[-1]), start, method="DOP853", t_eval=times, rtol=1e-11, atol=1e-15)
    assert sol.success, sol.message
    return sol.y


@pytest.mark.parametrize("case", ["rickwaertz2021.toml", "ahmed2016-pd.toml", "ahmed2016-zero-power.toml",
                                  "matrix:c-core+magnet", "matrix:linearized"])
def test_python_control_nlsys_agrees_with_the_plant(case):
    config = config_of(case)
    plant = nonlinear_plant(config)
    op = plant.operating_point
    hold = float(plant.holding_current(op.gap))
    inductance = float(plant.inductance(op.gap, hold))
    omega = plant.resistance / inductance
    # from the force balance, a voltage swing of about 0.5 A at the coil's corner frequency for
    # 3 / (open-loop pole): the carrier departs from the unstable equilibrium, well inside the stops
    times = np.linspace(0.0, 3.0 / op.open_loop_pole, 1501)

    def voltage(t):
        return plant.resistance * hold + np.sqrt(2.0) * plant.resistance * 0.5 * np.sin(omega * t)

    start = [op.gap, 0.0, hold]
    ours = levtune_response(plant, times, voltage, start)
    theirs = python_control_response(config, times, voltage, start)
    swing = np.ptp(ours, axis=1)
    low, high = plant.gap_range
    assert swing[0] > 1e-3 * (high - low) and np.all((ours[0] > low) & (ours[0] < high))
    worst = np.max(np.abs(ours - theirs), axis=1) / swing
    assert np.all(worst < AGREEMENT), worst
