"""Energy balance of the nonlinear plant: with the
controller replaced by a prescribed voltage v(t), integrated by scipy's solve_ivp at tight
tolerance, the electrical input energy is the resistive loss plus the change of magnetic, kinetic
and potential energy:

    int v i dt = int R i^2 dt + Delta W + Delta (m x'^2 / 2) + Delta (-m g x)   (+ int D dt)

For every model whose flux linkage is a state function consistent with its force (inductance
profile, C-core, linearized, and the hybrid circuit with its own inductance, coil="circuit") D = 0
and the balance closes to the integrator's tolerance. The hybrid circuit as levtune analyses it
(measured L for di/dt, the circuit's k_i for the motional voltage, ERRATA 000-9) is not: the
balance misses D = 1/2 L_c'(x) i^2 x'. The test integrates D alongside, shows that it closes the
balance exactly, and measures its size (printed; see the report figures in the docstring of
test_hybrid_errata_coil_misses_a_measured_share).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS
from test_nonlinear_plant import CASES, config_of

from levtune.config import load_config
from levtune.plant.nonlinear import nonlinear_plant

RTOL = 1e-12
BALANCE_TOLERANCE = 1e-10
"""|residual| / (sum of |terms|): solve_ivp's DOP853 at rtol 1e-12 closes it to 1e-15..2e-13 here."""


def prescribed_voltage(plant):
    """v(t) = R i_hold + sqrt(2) R * 0.5 A sin(R/L t): about 0.5 A of current swing at the coil's
    corner frequency, from the force balance at the operating gap."""
    op = plant.operating_point
    hold = float(plant.holding_current(op.gap))
    inductance = float(plant.inductance(op.gap, hold))
    omega = plant.resistance / inductance
    amplitude = np.sqrt(2.0) * plant.resistance * 0.5
    return hold, (lambda t: plant.resistance * hold + amplitude * np.sin(omega * t))


def balance(plant, voltage, start, duration, mass=None):
    """Integrate the plant with the energy integrals as extra states. Returns the terms [J]."""
    m = plant.mass if mass is None else mass
    low, high = plant.gap_range
    x0 = start[0]
    reach = 0.4 * min(x0 - low, high - x0)

    def rhs(t, y):
        x, u, i = y[:3]
        v = voltage(t)
        dx, du, di = plant.derivatives(x, u, i, v, mass=m)
        return [float(dx), float(du), float(di), v * i, plant.resistance * i * i,
                float(plant.energy_defect(x, u, i))]

    def leaves(t, y):  # stop well before an end stop: the impact is no part of this balance
        return reach - abs(y[0] - x0)

    leaves.terminal = True
    from scipy.integrate import solve_ivp

    y0 = [*start, 0.0, 0.0, 0.0]
    atol = [1e-14, 1e-12, 1e-12, 1e-15, 1e-15, 1e-15]
    sol = solve_ivp(rhs, (0.0, duration), y0, method="DOP853", rtol=RTOL, atol=atol, events=leaves)
    assert sol.success, sol.message
    (x_a, u_a, i_a), (x_b, u_b, i_b) = sol.y[:3, 0], sol.y[:3, -1]
    terms = {
        "input": sol.y[3, -1],
        "resistive": sol.y[4, -1],
        "magnetic": float(plant.magnetic_energy(x_b, i_b) - plant.magnetic_energy(x_a, i_a)),
        "kinetic": float(plant.kinetic_energy(u_b, m) - plant.kinetic_energy(u_a, m)),
        "potential": float(plant.potential_energy(x_b, m) - plant.potential_energy(x_a, m)),
        "defect": sol.y[5, -1],
        "moved": abs(x_b - x_a), "t": sol.t[-1],
    }
    return terms


def residual(terms, with_defect=True):
    stored = terms["resistive"] + terms["magnetic"] + terms["kinetic"] + terms["potential"]
    missing = terms["input"] - stored - (terms["defect"] if with_defect else 0.0)
    scale = sum(abs(terms[k]) for k in ("input", "resistive", "magnetic", "kinetic", "potential"))
    return missing, scale


def _run(plant):
    hold, voltage = prescribed_voltage(plant)
    op = plant.operating_point
    pole = float(op.open_loop_pole)
    return balance(plant, voltage, (op.gap, 0.0, hold), duration=6.0 / pole)


@pytest.mark.parametrize("case", list(CASES))
def test_energy_balance_closes_for_consistent_models(case):
    config = config_of(case)
    plant = nonlinear_plant(config, coil="circuit")  # the consistent coil where there is a choice
    assert plant.energy_consistent
    terms = _run(plant)
    missing, scale = residual(terms)
    assert terms["defect"] == 0.0
    # the carrier moved and every term is in play, so a wrong term cannot hide
    low, high = plant.gap_range
    assert terms["moved"] > 1e-3 * (high - low)
    for k in ("resistive", "kinetic", "potential"):
        assert abs(terms[k]) > 1e-6 * scale, (k, terms)
    assert abs(missing) <= BALANCE_TOLERANCE * scale, (missing / scale, terms)


def test_hybrid_errata_coil_misses_a_measured_share():
    """The hybrid circuit with the measured L and the circuit's k_i (ERRATA 000-9), from the force
    balance at 1.1 mm under the prescribed voltage (0.5 A swing) until the gap has closed by 0.16 mm
    (44 ms): the balance without D misses 1.5e-5 J of 6.1e-3 J in (2.5e-3 of the input energy,
    1.7e-3 of the mechanical work m g dx + m x'^2/2), and D closes it to 1e-13 of the terms. The
    consistent coil (the circuit's own L_c = 2.4 mH) closes it without any D, on its own trajectory
    (test_energy_balance_closes_for_consistent_models)."""
    plant = nonlinear_plant(load_config(CONFIGS / "rickwaertz2021.toml"))
    assert plant.coil == "measured" and not plant.energy_consistent
    terms = _run(plant)
    missing_without, scale = residual(terms, with_defect=False)
    missing_with, _ = residual(terms, with_defect=True)
    assert abs(missing_with) <= BALANCE_TOLERANCE * scale, (missing_with / scale, terms)
    # the mismatch is real: far above the integrator's tolerance, and it is exactly D
    assert abs(missing_without) > 1e4 * BALANCE_TOLERANCE * scale
    assert missing_without == pytest.approx(terms["defect"], rel=1e-6)
    field_work = terms["kinetic"] + terms["potential"]
    share = terms["defect"] / terms["input"]
    print(f"\nhybrid-circuit, measured L (ERRATA 000-9): energy in {terms['input']:.4e} J, "
          f"missed {terms['defect']:.3e} J = {share:.2e} of the input, "
          f"{terms['defect'] / field_work:.2e} of the mechanical work; gap moved {terms['moved'] * 1e3:.3f} mm "
          f"in {terms['t'] * 1e3:.1f} ms")
    assert 1e-4 < abs(share) < 1e-1  # 2.5e-3, documented above
    # D = 1/2 L_c'(x) i^2 x' with L_c' < 0: positive while the gap closes
    assert terms["defect"] > 0


def test_energy_balance_with_a_payload_and_a_zero_power_magnet():
    # thesis Fig. 5.6: +0.88 kg on the zero-power actuator, released from its new force balance
    # plus 0.2 mm, no coil current at the start: the magnet's energy -1/2 L(x) i_m^2 changes with
    # the gap and must be counted.
    plant = nonlinear_plant(load_config(CONFIGS / "ahmed2016-zero-power.toml"))
    mass = plant.mass + 0.88
    gap = float(plant.balance_gap(0.0, mass=mass)) + 0.2e-3
    terms = balance(plant, lambda t: 0.0, (gap, 0.0, 0.0), duration=0.05, mass=mass)
    missing, scale = residual(terms)
    assert terms["moved"] > 0.1e-3
    assert abs(missing) <= BALANCE_TOLERANCE * scale, (missing / scale, terms)
