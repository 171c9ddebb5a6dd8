"""Thesis 001 (Ahmed 2016) design mathematics: tables reproduced from the thesis inputs.

Every asserted number is computed by levtune from the thesis inputs and compared with the value the
thesis prints (or, where the print is a typo, the value docs/errata.md gives), within 1 % unless a test
says why not. python-control is the independent oracle for poles, gains and transfer functions.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numeric import assert_same_roots

from levtune.plant.hybrid import MU0
from levtune.plant.profile import (
    CCore,
    RationalInductance,
    balance_gap,
    check_profile,
    fit_rational_inductance,
    holding_current,
    linearise,
    magnet_current_from_release_gap,
    profile_force,
    profile_k_i,
    profile_k_x,
    zero_power_gap,
)
from levtune.synthesis.cdm import (
    cdm_current_pi,
    cdm_pd,
    check_stability_limits,
    default_stability_indices,
    equivalent_time_constant,
    polynomial_roots,
    stability_indices,
    stability_limits,
    target_polynomial,
)
from levtune.synthesis.observer import disturbance_observer, luenberger_observer, mechanical_model, q_filter
from levtune.synthesis.state_feedback import (
    three_state_feedback,
    three_state_model,
    zero_power_feedback,
    zero_power_model,
)

pytestmark = pytest.mark.numeric

REL = 0.01  # "within 1 %"
G = 9.80665

# ---- thesis inputs ----------------------------------------------------------------------------
# Eq. (2.23) with ERRATA 001-1 (p2 = 9.267e-5, printed 9.267e-3).
FIT = RationalInductance(p1=0.0151, p2=9.267e-5, q1=0.0008391)
R = 1.7  # [Ohm], Tables 3.1, 4.1, 4.3, 5.1
M = 1.165  # [kg], Tables 3.1, 4.3, 5.1 (Table 4.1 uses 0.965 kg)
X0 = 8e-3  # [m], Tables 3.1, 4.1, 4.3
I0_TABLE_3_1 = 4.7  # [A] Table 3.1 (ERRATA 001-2)
I0_TABLE_4_3 = 4.4  # [A] Table 4.3, stated bias (ERRATA 001-9: not an equilibrium)
TAU = 0.05  # [s] Table 3.1 / 4.3 gap loop
TAU_C = 0.01  # [s] Table 4.3 current loop
TAU_O = 0.012  # [s] Table 4.3 (ERRATA 001-7: the text says 0.01)
TAU_Q = 0.01  # [s] Table 4.3
TAU_3 = 0.035  # [s] Sec. 3.2
TAU_Z = 0.075  # [s] Table 5.1
I_M = 4.24  # [A] Table 5.1 magnet equivalent current


def close(value, printed, rel=REL):
    return float(value) == pytest.approx(printed, rel=rel)


def plant_table_3_1():
    """Table 3.1 plant: the fit at 8 mm / 4.7 A, m = 1.165 kg (ERRATA 001-2)."""
    return linearise(FIT, M, R, X0, I0_TABLE_3_1)


def plant_table_4_3():
    """Table 4.3 plant: the fit at 8 mm and the stated 4.4 A, m = 1.165 kg (ERRATA 001-9)."""
    return linearise(FIT, M, R, X0, I0_TABLE_4_3)


def plant_table_5_1():
    """Table 5.1 plant: the fit with i_m = 4.24 A at the zero-power gap (ERRATA 001-8)."""
    profile = RationalInductance(FIT.p1, FIT.p2, FIT.q1, magnet_current=I_M)
    return linearise(profile, M, R, zero_power_gap(profile, M * G), 0.0)


# ---- Chapter 2: inductance profile ------------------------------------------------------------


def test_fit_inductance_at_8mm():
    # Sec. 4.1.7 / Tables 3.1, 4.1, 4.3: L(8 mm) = 24.1 mH, with ERRATA 001-1's p2.
    assert close(FIT.inductance(X0), 24.1e-3)
    # The printed p2 = 9.267e-3 gives about 1.06 H (ERRATA 001-1), far from 24.1 mH.
    printed = RationalInductance(FIT.p1, 9.267e-3, FIT.q1)
    assert close(printed.inductance(X0), 1.06, rel=0.01)


def test_inverse_profile_is_x_of_L():
    # Sec. 4.1: x_est = f(L_est), the inverse of Eq. (2.23).
    x = np.linspace(1e-3, 12e-3, 12)
    np.testing.assert_allclose(FIT.inverse(FIT.inductance(x)), x, rtol=1e-10)


def test_derivatives_match_finite_differences():
    x, h = np.array([2e-3, 8e-3, 11e-3]), 1e-7
    np.testing.assert_allclose(
        FIT.derivative(x), (FIT.inductance(x + h) - FIT.inductance(x - h)) / (2 * h), rtol=1e-6
    )
    np.testing.assert_allclose(
        FIT.second_derivative(x), (FIT.derivative(x + h) - FIT.derivative(x - h)) / (2 * h),
        rtol=1e-6,
    )


def test_table_3_1_coefficients_from_fit():
    # Table 3.1 plant at 8 mm / 4.7 A. ERRATA 001-2: the fit gives k_i = 4.81 N/A and
    # k_x = -2559 N/m; the table prints 4.84 and -2590 (rounded from another evaluation, 0.6 % and
    # 1.2 % apart), so those are held to 1.5 %.
    p = plant_table_3_1()
    assert close(p.k_i, 4.81)
    assert close(p.k_x, -2559)
    assert close(p.k_i, 4.84, rel=0.015)
    assert close(p.k_x, -2.59e3, rel=0.015)
    assert close(p.inductance, 24.1e-3)


def test_force_balance_currents_errata_9():
    # ERRATA 001-9: the fit's force balance at 8 mm needs 4.72 A for 1.165 kg (Tables 3.1, 4.3)
    # and 4.30 A for 0.965 kg (Table 4.1); the tables' 4.4 A and 4.04 A are not equilibria.
    assert close(holding_current(FIT, 1.165 * G, X0), 4.72)
    assert close(holding_current(FIT, 0.965 * G, X0), 4.30)
    # Round trip: the force at the holding current is the weight; balance_gap inverts it.
    i = holding_current(FIT, M * G, X0)
    assert close(profile_force(FIT, X0, i), M * G, rel=1e-12)
    assert close(balance_gap(FIT, M * G, i), X0, rel=1e-12)


def test_table_5_1_zero_power_point():
    # Sec. 5.2 / Table 5.1, ERRATA 001-8: with i_m = 4.24 A and m = 1.165 kg the zero-power gap
    # of the fit is 7.09 mm, where L_0 = 25.2 mH (Table 5.1).
    p = plant_table_5_1()
    assert close(p.gap, 7.09e-3)
    assert close(p.inductance, 25.2e-3)
    # Table 5.1 prints k_i = 5.35 N/A and k_x = -2850 N/m; the fit at 7.09 mm gives 5.39 and
    # -2880 (0.7 % and 1.1 %): the printed pair matches the fit at about 7.12 mm instead, where the
    # force balance is off by 0.7 %. Held to 1.5 %; the gains below reproduce within 1 %.
    assert close(p.k_i, 5.35, rel=0.015)
    assert close(p.k_x, -2.85e3, rel=0.015)
    # At the zero-power point k_i = 2 m g / i_m exactly (f = m g = k_i i_m / 2 at i = 0).
    assert close(p.k_i, 2 * M * G / I_M, rel=1e-12)
    # Sec. 5.2's identification of i_m from the release gap returns 4.24 A at that gap.
    assert close(magnet_current_from_release_gap(FIT, M * G, p.gap), I_M, rel=1e-12)


def test_ccore_matches_eqs_2_10_2_11_and_5_3():
    # Eq. (2.6) C-core (illustrative geometry; the thesis gives no pole area): k_x, k_i by the
    # printed closed forms Eqs. (2.10), (2.11); with magnets Eq. (5.3) and i_m = 2 H_c l_m / N
    # (ERRATA 001-6).
    N, A, lc, mur = 400, 1.2e-3, 0.25, 2000.0
    core = CCore(N, A, lc, mur)
    x, i = np.array([0.5e-3, 1e-3, 2e-3]), 3.0
    den = 2 * x + lc / mur
    np.testing.assert_allclose(core.inductance(x), N**2 * MU0 * A / den)
    np.testing.assert_allclose(profile_k_x(core, x, i), -4 * i**2 * N**2 * MU0 * A / den**3)
    np.testing.assert_allclose(profile_k_i(core, x, i), 2 * i * N**2 * MU0 * A / den**2)
    lm, hc = 2e-3, 9e5
    pm = CCore(N, A, lc, mur, magnet_thickness=lm, coercivity=hc)
    assert close(pm.magnet_current, 2 * hc * lm / N, rel=1e-12)
    eq53 = MU0 * A * (N * i + 2 * hc * lm) ** 2 / (2 * x + 2 * lm + lc / mur) ** 2
    np.testing.assert_allclose(profile_force(pm, x, i), eq53)
    np.testing.assert_allclose(pm.inverse(pm.inductance(x)), x)
    weight = 40.0
    xb = zero_power_gap(pm, weight)
    assert close(profile_force(pm, xb, 0.0), weight, rel=1e-12)


# ---- L(x) fit ---------------------------------------------------------------------------------


def test_fit_recovers_known_profile_from_noisy_points():
    rng = np.random.default_rng(2016)
    x = np.linspace(1e-3, 12e-3, 40)
    data = FIT.inductance(x) * (1 + 2e-4 * rng.standard_normal(x.size))
    fit = fit_rational_inductance(x, data)
    assert close(fit.p1, FIT.p1, rel=2e-3)
    assert close(fit.p2, FIT.p2, rel=2e-3)
    assert close(fit.q1, FIT.q1, rel=5e-3)
    assert fit.rms_residual < 1e-5 and fit.max_residual < 3e-5
    assert close(fit.inductance(X0), 24.1e-3)
    np.testing.assert_allclose(fit.inverse(fit.inductance(x)), x, rtol=1e-9)
    # The Gauss-Newton refinement never worsens the true least-squares residual.
    linear = fit_rational_inductance(x, data, refine_steps=0)
    assert fit.rms_residual <= linear.rms_residual


def test_fit_exact_data_is_exact():
    x = np.array([1e-3, 4e-3, 8e-3, 12e-3])
    fit = fit_rational_inductance(x[::-1], FIT.inductance(x[::-1]))  # order does not matter
    assert fit.points == 4
    np.testing.assert_allclose([fit.p1, fit.p2, fit.q1], [FIT.p1, FIT.p2, FIT.q1], rtol=1e-8)


def test_fit_refuses_too_few_points():
    with pytest.raises(ValueError, match="3 parameters"):
        fit_rational_inductance([1e-3, 2e-3], [0.05, 0.04])


def test_fit_refuses_non_monotonic_data():
    x = np.array([1e-3, 2e-3, 3e-3, 4e-3])
    with pytest.raises(ValueError, match="non-monotonic"):
        fit_rational_inductance(x, [0.05, 0.04, 0.045, 0.03])


def test_fit_refuses_bad_input():
    with pytest.raises(ValueError, match="positive"):
        fit_rational_inductance([1e-3, 2e-3, 3e-3], [0.05, 0.0, -0.01])
    with pytest.raises(ValueError, match="distinct"):
        fit_rational_inductance([1e-3, 1e-3, 3e-3], [0.05, 0.04, 0.03])
    with pytest.raises(ValueError, match="equal length"):
        fit_rational_inductance([1e-3, 2e-3, 3e-3], [0.05, 0.04])
    with pytest.raises(ValueError, match="finite"):
        fit_rational_inductance([1e-3, 2e-3, np.nan], [0.05, 0.04, 0.03])


def test_fit_refuses_non_positive_inductance_over_range():
    x = np.array([2e-3, 4e-3, 8e-3, 12e-3])
    # L goes through its pole at x = -q1 = -0.84 mm; asking for validity down to -1 mm fails.
    with pytest.raises(ValueError, match="pole"):
        fit_rational_inductance(x, FIT.inductance(x), gap_range=(-1e-3, 12e-3))
    # A profile that crosses zero inside the range is refused.
    falling = RationalInductance(p1=-0.01, p2=FIT.p2, q1=FIT.q1)
    with pytest.raises(ValueError, match="positive"):
        check_profile(falling, 1e-3, 12e-3)
    check_profile(FIT, 0.0, 12e-3)  # the thesis fit is fine over its 0-12 mm data base


# ---- CDM --------------------------------------------------------------------------------------


@pytest.mark.parametrize("order", [2, 3, 4, 5, 6])
def test_cdm_target_round_trip(order):
    # Eqs. (3.6)-(3.12): the target polynomial has the requested gamma_i and tau = a_1/a_0.
    gammas = default_stability_indices(order)
    poly = target_polynomial(0.05, order)
    assert poly[0] == 1.0
    np.testing.assert_allclose(stability_indices(poly), gammas, rtol=1e-12)
    assert close(equivalent_time_constant(poly), 0.05, rel=1e-12)


def test_cdm_third_order_matches_eq_3_17_and_fourth_eq_5_9():
    t = 0.035
    np.testing.assert_allclose(
        target_polynomial(t, 3), [1, 2.5 * 2 / t, 2.5**2 * 2 / t**2, 2.5**2 * 2 / t**3]
    )
    t = 0.075  # ERRATA 001-5: constant term without the stray s
    np.testing.assert_allclose(
        target_polynomial(t, 4), [1, 10 / t, 50 / t**2, 125 / t**3, 125 / t**4], rtol=1e-12
    )


def test_cdm_stability_limits_sec_3_1_2():
    # Sec. 3.1.2: third order, gamma_1 = 2.5 -> gamma_2* = 1/inf + 1/2.5 = 0.4.
    np.testing.assert_allclose(stability_limits([2.5, 2.0]), [0.5, 0.4])
    assert check_stability_limits([2.5, 2.0]).ok
    assert check_stability_limits(default_stability_indices(4)).ok
    at_limit = check_stability_limits([2.5, 0.4])
    assert not at_limit.ok and 2 in at_limit.indices
    # ... which is where the PD loses its damping: tau_D = tau = 0.05 s and k_D = 0 (Sec. 3.1.2),
    # and the closed loop sits on the Hurwitz boundary (gamma_1 gamma_2 = 1).
    p = plant_table_3_1()
    pd = cdm_pd(p.mass, p.k_i, p.k_x, TAU, [2.5, 0.4])
    assert close(pd.tau_d, 0.05, rel=1e-12)
    assert abs(pd.k_d) < 1e-9 * abs(pd.k_p)
    assert np.max(pd.closed_loop_poles.real) == pytest.approx(0.0, abs=1e-6)
    # Sec. 3.1.2: gamma_2 = 1 gives tau_D = 0.02 s.
    assert close(cdm_pd(p.mass, p.k_i, p.k_x, TAU, [2.5, 1.0]).tau_d, 0.02)


# ---- Chapter 3: PD (Table 3.1) and three-state feedback (Sec. 3.2) ----------------------------


def test_table_3_1_pd_gains():
    # Table 3.1 plant (fit at 8 mm / 4.7 A, ERRATA 001-2), tau = 0.05 s, Eq. (3.5):
    # k_P = -773 A/m, k_D = -9.68 A s/m, tau_D = 0.01 s.
    p = plant_table_3_1()
    pd = cdm_pd(p.mass, p.k_i, p.k_x, TAU)
    assert close(pd.k_p, -773)
    assert close(pd.k_d, -9.68)
    assert close(pd.tau_d, 0.01)


def test_table_3_1_pd_loop_against_python_control():
    # Independent check: plant -k_i/(m s^2 + k_x), PD in the feedback path (Fig. 3.1), reference
    # gain k_ref (ERRATA 001-10 numerator). Poles equal the CDM target roots; DC gain is 1.
    p = plant_table_3_1()
    pd = cdm_pd(p.mass, p.k_i, p.k_x, TAU)
    plant = control.tf([-p.k_i], [p.mass, 0, p.k_x])
    ctrl = control.tf([pd.k_p * pd.tau_d + pd.k_d, pd.k_p], [pd.tau_d, 1])
    loop = float(pd.k_ref) * control.feedback(plant, ctrl)
    assert_same_roots(control.poles(loop), pd.target_poles, rtol=0, rtol_largest=1e-8)
    assert_same_roots(pd.closed_loop_poles, pd.target_poles, rtol=0, rtol_largest=1e-8)
    assert control.dcgain(loop) == pytest.approx(1.0, rel=1e-9)
    for w in (1.0, 30.0, 300.0):
        s = 1j * w
        expect = np.polyval(pd.closed_loop_num, s) / np.polyval(pd.closed_loop_den, s)
        assert loop(s) == pytest.approx(expect, rel=1e-9)


def test_sec_3_2_state_feedback_gains():
    # Sec. 3.2, Table 3.1 plant (k_i, k_x from the fit at 8 mm / 4.7 A, L_0 = L(8 mm)),
    # tau_3 = 0.035 s, Eqs. (3.18)-(3.20): k1 = -3539 V/m, k2 = -67.3 V s/m, k3 = 1.75 V/A.
    # (k2 comes out -67.7, 0.6 % off; the printed k_i = 4.84, k_x = -2590 would give -67.4.)
    p = plant_table_3_1()
    sf = three_state_feedback(p.mass, p.k_i, p.k_x, p.inductance, p.resistance, TAU_3)
    assert close(sf.k1, -3539)
    assert close(sf.k2, -67.3)
    assert close(sf.k3, 1.75)


def test_sec_3_2_state_feedback_against_python_control():
    # Independent checks: python-control's pole placement returns the same K for the CDM roots,
    # and control.feedback of the thesis model (Eq. 3.13, motional voltage included) has those
    # roots as poles; k_ref gives unit DC gain.
    p = plant_table_3_1()
    sf = three_state_feedback(p.mass, p.k_i, p.k_x, p.inductance, p.resistance, TAU_3)
    A, B = three_state_model(p.mass, p.k_i, p.k_x, p.inductance, p.resistance)
    np.testing.assert_allclose(control.acker(A, B, sf.target_poles), sf.gain, rtol=1e-7)
    plant = control.ss(A, B, np.eye(3), np.zeros((3, 1)))
    cl = control.feedback(plant, sf.gain[None, :])
    assert_same_roots(control.poles(cl), sf.target_poles, rtol=0, rtol_largest=1e-8)
    assert_same_roots(sf.closed_loop_poles, sf.target_poles, rtol=0, rtol_largest=1e-8)
    ref = control.ss(A - B @ sf.gain[None, :], B * sf.k_ref, [[1, 0, 0]], [[0]])
    assert control.dcgain(ref) == pytest.approx(1.0, rel=1e-9)


# ---- Chapter 4: Table 4.3 ----------------------------------------------------------------------


def test_table_4_3_plant_and_pd():
    # Table 4.3: fit at 8 mm with the stated bias 4.4 A (ERRATA 001-9), m = 1.165 kg, tau = 0.05 s:
    # k_i = 4.50 N/A, k_x = -2.24e3 N/m, k_P = -756 A/m, k_D = -10.34 A s/m.
    p = plant_table_4_3()
    assert close(p.k_i, 4.50)
    assert close(p.k_x, -2.24e3)
    pd = cdm_pd(p.mass, p.k_i, p.k_x, TAU)
    assert close(pd.k_p, -756)
    assert close(pd.k_d, -10.34)


def test_table_4_3_current_pi():
    # Table 4.3, tau_c = 0.01 s, L_0 = L(8 mm), R = 1.7 Ohm: K_P = 4.33 V/A and
    # K_I = 603.7 V/(A s) (ERRATA 001-3: printed 6.037).
    p = plant_table_4_3()
    pi = cdm_current_pi(p.inductance, p.resistance, TAU_C)
    assert close(pi.kp, 4.33)
    assert close(pi.ki, 603.7)
    # Independent check: PI * 1/(L_0 s + R) in unity feedback has the CDM roots of tau_c.
    loop = control.feedback(control.tf([pi.kp, pi.ki], [1, 0]) * control.tf([1], [p.inductance, R]))
    roots = polynomial_roots(target_polynomial(TAU_C, 2))
    assert_same_roots(control.poles(loop), roots, rtol=0, rtol_largest=1e-9)
    assert_same_roots(pi.closed_loop_poles, roots, rtol=0, rtol_largest=1e-9)


def test_table_4_3_luenberger_observer():
    # Eqs. (4.17)-(4.18), Table 4.3 plant, tau_O = 0.012 s (ERRATA 001-7). The thesis prints no
    # observer gains; l1 = 2.5/tau_O and l2 = 2.5/tau_O^2 - k_x/m are checked against
    # python-control's pole placement on the dual system and its poles.
    p = plant_table_4_3()
    ob = luenberger_observer(p.mass, p.k_i, p.k_x, TAU_O)
    A, B, C = mechanical_model(p.mass, p.k_i, p.k_x)
    roots = polynomial_roots(ob.target)
    gains = control.acker(A.T, C.T, roots)
    np.testing.assert_allclose([ob.l1, ob.l2], np.ravel(gains), rtol=1e-9)
    assert_same_roots(control.poles(control.ss(ob.a, ob.b, ob.c, ob.d)), roots, rtol=0, rtol_largest=1e-9)
    assert_same_roots(ob.poles, roots, rtol=0, rtol_largest=1e-9)
    # The observer reproduces the states of the nominal plant: x_hat/i equals G_po and
    # x_hat/y is 0 once y is fed from the plant (error dynamics are autonomous).
    plant = control.ss(A, B, np.eye(2), np.zeros((2, 1)))
    for w in (3.0, 50.0):
        s = 1j * w
        h = control.ss(ob.a, ob.b, ob.c, ob.d)(s)
        gx = plant(s)[:, 0]
        np.testing.assert_allclose(h[:, 0] + h[:, 1] * gx[0], gx, rtol=1e-9)


def test_table_4_3_disturbance_observer():
    # Eq. (4.20) with tau_Q = 0.01 s on the Table 4.3 nominal plant (Eq. 2.15).
    p = plant_table_4_3()
    dob = disturbance_observer(p.mass, p.k_i, p.k_x, TAU_Q)
    num, den = q_filter(TAU_Q)
    np.testing.assert_allclose(den, [TAU_Q**2 / 2.5, TAU_Q, 1.0])
    np.testing.assert_allclose(dob.q_den, den)
    np.testing.assert_allclose(dob.q_num, num)
    # Independent check of the realisation: python-control evaluates the block; it must equal
    # -Q from u and Q G_po^-1 from y. In a loop with the nominal plant y = G_po (u + d),
    # d_hat = Q d and u does not leak into d_hat (Eq. 4.19 with G_p = G_po).
    block = control.ss(dob.a, dob.b, dob.c, dob.d)
    gpo = control.tf([-p.k_i], [p.mass, 0, p.k_x])
    q = control.tf(dob.q_num, dob.q_den)
    for w in (1.0, 40.0, 400.0):
        s = 1j * w
        h = block(s).ravel()
        assert h[0] == pytest.approx(-q(s), rel=1e-9)
        expect = np.polyval(dob.qinv_num, s) / np.polyval(dob.qinv_den, s)
        assert h[1] == pytest.approx(expect, rel=1e-9)
        assert h[1] * gpo(s) == pytest.approx(q(s), rel=1e-9)
        assert h[0] + h[1] * gpo(s) == pytest.approx(0.0, abs=1e-9)
    assert np.all(dob.poles.real < 0)


# ---- Chapter 5: zero power (Table 5.1) -------------------------------------------------------


def test_table_5_1_zero_power_gains():
    # Table 5.1: m = 1.165 kg, R = 1.7 Ohm, i_m = 4.24 A, tau_z = 0.075 s, plant linearised at the
    # zero-power gap 7.09 mm of the fit (ERRATA 001-8). Printed k1 = -3407, k2 = -65.5, k3 = 1.65
    # (units V/m, V s/m, V/A per ERRATA 001-4).
    p = plant_table_5_1()
    zp = zero_power_feedback(p.mass, p.k_i, p.k_x, p.inductance, p.resistance, TAU_Z)
    assert close(zp.k1, -3407)
    assert close(zp.k2, -65.5)
    assert close(zp.k3, 1.65)
    # ERRATA 001-4: the Sec. 5.3 formula gives k_e about -40.7 (printed -5, hand-tuned). The fit
    # plant gives -40.2 (1.1 %, held to 1.5 %); the printed plant of Table 5.1 gives -40.7.
    assert close(zp.k_e_formula, -40.7, rel=0.015)
    printed = zero_power_feedback(M, 5.35, -2.85e3, 25.2e-3, R, TAU_Z)
    assert close(printed.k_e_formula, -40.7, rel=0.002)
    # ERRATA 001-4: the printed k2 implies k_e about -39.7 (k2 depends on k_e through k_e m/k_i).
    implied = printed.k_e_formula + (-65.5 - printed.k2) * 5.35 / M
    assert close(implied, -39.7, rel=0.005)


def test_table_5_1_zero_power_against_python_control():
    # Independent checks on the augmented model of Eq. (5.7): pole placement by python-control
    # gives K_aug = [k1, k2, k3, -k_e], and the closed loop's poles are the CDM roots of Eq. (5.9).
    p = plant_table_5_1()
    zp = zero_power_feedback(p.mass, p.k_i, p.k_x, p.inductance, p.resistance, TAU_Z)
    A, B, E = zero_power_model(p.mass, p.k_i, p.k_x, p.inductance, p.resistance)
    np.testing.assert_allclose(control.acker(A, B, zp.target_poles), zp.gain, rtol=1e-7)
    cl = control.feedback(control.ss(A, B, np.eye(4), np.zeros((4, 1))), zp.gain[None, :])
    assert_same_roots(control.poles(cl), zp.target_poles, rtol=0, rtol_largest=1e-8)
    assert_same_roots(zp.closed_loop_poles, zp.target_poles, rtol=0, rtol_largest=1e-8)
    # Zero power: with the integral, a step in i_ref settles the coil current at i_ref.
    ref = control.ss(A - B @ zp.gain[None, :], E, [[0, 0, 1, 0]], [[0]])
    assert control.dcgain(ref) == pytest.approx(1.0, rel=1e-9)


def test_table_5_1_printed_k_e_override_is_stable_but_slow():
    # ERRATA 001-4: with the printed k_e = -5 and the designed k1..k3 the loop is stable, with a
    # slow real pole; the override only changes the applied k_e and the poles.
    p = plant_table_5_1()
    zp = zero_power_feedback(p.mass, p.k_i, p.k_x, p.inductance, p.resistance, TAU_Z, k_e=-5.0)
    base = zero_power_feedback(p.mass, p.k_i, p.k_x, p.inductance, p.resistance, TAU_Z)
    assert zp.k_e == -5.0 and zp.k_e_formula == base.k_e_formula and zp.k2 == base.k2
    A, B, _ = zero_power_model(p.mass, p.k_i, p.k_x, p.inductance, p.resistance)
    oracle = control.poles(control.ss(A - B @ zp.gain[None, :], B, np.eye(4), np.zeros((4, 1))))
    assert_same_roots(zp.closed_loop_poles, oracle, rtol=0, rtol_largest=1e-8)
    assert np.all(zp.closed_loop_poles.real < 0)
    assert np.max(zp.closed_loop_poles.real) > -5.0


# ---- broadcasting and properties --------------------------------------------------------------


def test_designs_broadcast_over_arrays():
    gaps = np.array([6e-3, 8e-3, 10e-3])
    taus = np.array([0.03, 0.035, 0.04])
    currents = holding_current(FIT, M * G, gaps)
    ki, kx = profile_k_i(FIT, gaps, currents), profile_k_x(FIT, gaps, currents)
    L0 = FIT.inductance(gaps)
    sf = three_state_feedback(M, ki, kx, L0, R, taus)
    pd = cdm_pd(M, ki, kx, taus[:, None] + np.zeros(3))  # (3, 3) against (3,)
    assert sf.k1.shape == (3,) and sf.closed_loop_poles.shape == (3, 3)
    assert pd.k_p.shape == (3, 3) and pd.closed_loop_poles.shape == (3, 3, 3)
    for j in range(3):
        one = three_state_feedback(M, ki[j], kx[j], L0[j], R, taus[j])
        assert sf.k2[j] == pytest.approx(float(one.k2), rel=1e-12)
    obs = luenberger_observer(M, ki, kx, taus)
    dob = disturbance_observer(M, ki, kx, taus)
    assert obs.a.shape == (3, 2, 2) and dob.b.shape == (3, 2, 2)


plants = st.fixed_dictionaries(
    {
        "mass": st.floats(0.1, 20.0),
        "k_i": st.floats(0.5, 50.0),
        "k_x": st.floats(-2e5, -10.0),
        "inductance": st.floats(1e-3, 0.5),
        "resistance": st.floats(0.1, 10.0),
        "tau": st.floats(0.005, 0.2),
    }
)


@settings(max_examples=60, deadline=None)
@given(plants)
def test_state_feedback_places_cdm_roots(pl):
    sf = three_state_feedback(**pl)
    assert_same_roots(sf.closed_loop_poles, sf.target_poles, rtol=0, rtol_largest=1e-6)
    zp = zero_power_feedback(**pl)
    assert_same_roots(zp.closed_loop_poles, zp.target_poles, rtol=0, rtol_largest=1e-6)
    assert np.all(zp.closed_loop_poles.real < 0)
    assert sf.k1 < 0 and zp.k1 < 0  # negative-feedback convention (ERRATA common)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.001, 1.0), st.integers(2, 6), st.floats(1.6, 4.0))
def test_cdm_polynomial_has_requested_indices(tau, order, gamma1):
    gammas = [gamma1] + [2.0] * (order - 2)
    poly = target_polynomial(tau, order, gammas)
    np.testing.assert_allclose(stability_indices(poly), gammas, rtol=1e-9)
    assert equivalent_time_constant(poly) == pytest.approx(tau, rel=1e-9)
    assert np.all(polynomial_roots(poly).real < 0)
