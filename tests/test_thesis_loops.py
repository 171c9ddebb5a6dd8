"""Thesis 001 closed loops as run, cross-checked against python-control.

Each as-run loop is rebuilt independently: the plant of thesis Eq. 2.22 written out here, every
controller discretised by python-control's c2d (zoh / tustin), the observer from its printed
gains (Eq. 4.17), the DOB from its transfer functions (Eq. 4.20, realised by control.minreal),
and the loop stepped sample by sample over one period as the MCU runs it (one sample of delay
per loop). The eigenvalues of that one-period map are the as-run closed-loop poles; the loop
gain at the break point, built from python-control transfer functions, gives the phase margin.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from conftest import CONFIGS, config_variant_of, run_cli
from numeric import assert_same_roots, largest_pair_distance

from levtune.config import load_config
from levtune.errors import UnstableDesignError
from levtune.loop.lti import poles_to_s
from levtune.pipeline.run import design

pytestmark = pytest.mark.numeric

PD = CONFIGS / "ahmed2016-pd.toml"
OBSERVER_DOB = CONFIGS / "ahmed2016-observer-dob.toml"
STATE_FEEDBACK = CONFIGS / "ahmed2016-state-feedback.toml"
ZERO_POWER = CONFIGS / "ahmed2016-zero-power.toml"


class Block:
    """A discrete python-control system stepped by hand: y = C x + D u, x <- A x + B u."""

    def __init__(self, sys):
        self.A, self.B, self.C, self.D = (np.atleast_2d(np.asarray(m, dtype=float))
                                          for m in (sys.A, sys.B, sys.C, sys.D))
        self.n = self.A.shape[0]

    def out(self, x, u):
        return self.C @ x + self.D @ np.atleast_1d(u)

    def step(self, x, u):
        return self.A @ x + self.B @ np.atleast_1d(u)


def _plant(op):
    """Thesis Eq. 2.22: states (dx, dx', di), input dv, outputs (dx, di)."""
    m, ki, kx, L, R = op.mass, op.k_i, op.k_x, op.inductance, op.resistance
    A = [[0, 1, 0], [-kx / m, 0, -ki / m], [0, ki / L, -R / L]]
    return control.ss(A, [[0], [0], [1 / L]], [[1, 0, 0], [0, 0, 1]], [[0], [0]])


def _c2d(sys, dt, method):
    return Block(control.c2d(control.ss(sys), dt, {"backward-euler": "backward_diff"}.get(method, method)))


def _observer(d, op, dt):
    """Eq. 4.17 from the designed l1, l2: inputs (di, y), outputs (x_hat, v_hat)."""
    l1, l2 = d.observer.l1, d.observer.l2
    A = [[-l1, 1.0], [-op.k_x / op.mass - l2, 0.0]]
    B = [[0.0, l1], [-op.k_i / op.mass, l2]]
    return _c2d(control.ss(A, B, np.eye(2), np.zeros((2, 2))), dt, d.observer.discretization)


def _dob(d, op, dt):
    """d_hat = -Q u + Q G_po^-1 y (Eq. 4.19-4.20) from transfer functions, minimal realisation."""
    return _c2d(_dob_continuous(d), dt, d.dob.discretization)


def _miso(numerators, den):
    """Observable canonical realisation of [n_1(s), ..., n_k(s)]/den(s) (common denominator,
    proper numerators): x1' = -a1 x1 + x2 + beta_1 u, ..., y = x1 + b0 u."""
    den = np.asarray(den, dtype=float)
    a = den[1:] / den[0]
    n = a.size
    A = np.zeros((n, n))
    A[:, 0] = -a
    A[:-1, 1:] = np.eye(n - 1)
    B, D = np.zeros((n, len(numerators))), np.zeros((1, len(numerators)))
    for j, num in enumerate(numerators):
        b = np.concatenate([np.zeros(n + 1 - len(num)), np.asarray(num, dtype=float)]) / den[0]
        D[0, j] = b[0]
        B[:, j] = b[1:] - a * b[0]
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return control.ss(A, B, C, D)


def _dob_continuous(d):
    q = d.dob
    np.testing.assert_allclose(q.qinv_den, q.q_den)
    sys = _miso([[-1.0], list(q.qinv_num)], q.q_den)
    # the realisation is the transfer functions of Eq. 4.19-4.20
    for w in (3.0, 300.0):
        s = 1j * w
        np.testing.assert_allclose(sys(s).ravel(), [-1 / np.polyval(q.q_den, s),
                                                    np.polyval(q.qinv_num, s) / np.polyval(q.q_den, s)])
    return sys


def _one_period(period, n):
    """Columns: the state map over one outer period, from unit initial states."""
    return np.column_stack([period(col) for col in np.eye(n)])


def cascade_monodromy(d):
    """Independent as-run model of the CDM cascade (PD, optional observer and DOB)."""
    op, cur, pd = d.operating_point, d.current_loop, d.gap_loop.pd
    cfg = d.config
    dt_c, dt = cur.sample_time, d.gap_loop.sample_time
    m = round(dt / dt_c)
    plant = _c2d(_plant(op), dt_c, "zoh")
    pi = _c2d(control.tf([cur.applied_kp, cur.applied_kp / cur.applied_tn], [1, 0]), dt_c,
              cfg.current_loop.discretization)
    obs = _observer(d, op, dt) if d.observer is not None else None
    if obs is None:  # i = k_ref r - (k_P + k_D s/(tau_D s + 1)) y
        ctrl = _c2d(control.tf([pd.k_p * pd.tau_d + pd.k_d, pd.k_p], [pd.tau_d, 1]), dt,
                    cfg.gap_loop.discretization)
    else:  # i = k_ref r - k_P x_hat - k_D/(tau_D s + 1) v_hat
        ctrl = _c2d(control.tf([pd.k_d], [pd.tau_d, 1]), dt, cfg.gap_loop.discretization)
    dob = _dob(d, op, dt) if d.dob is not None else None
    sizes = [3, pi.n, 1, ctrl.n, 1, obs.n if obs else 0, dob.n if dob else 0]
    cuts = np.cumsum([0] + sizes)

    def period(state):
        xp, xpi, dv, xc, di, xo, xd = (state[cuts[i]:cuts[i + 1]].copy() for i in range(7))
        gap, current = plant.C @ xp
        applied = di[0]
        if obs is None:
            u = -ctrl.out(xc, gap)[0]
            xc = ctrl.step(xc, gap)
        else:
            x_hat, v_hat = obs.out(xo, [current, gap])
            u = -pd.k_p * x_hat - ctrl.out(xc, v_hat)[0]
            xc = ctrl.step(xc, v_hat)
            xo = obs.step(xo, [current, gap])
        if dob is not None:
            u = u - dob.out(xd, [applied, gap])[0]
            xd = dob.step(xd, [applied, gap])
        di = np.array([u])
        for _ in range(m):
            current = (plant.C @ xp)[1]
            e = applied - current
            v = pi.out(xpi, e)[0]
            xpi = pi.step(xpi, e)
            xp = plant.step(xp, dv[0])
            dv = np.array([v])
        return np.concatenate([xp, xpi, dv, xc, di, xo, xd])

    return _one_period(period, cuts[-1])


def state_feedback_monodromy(d):
    """Independent as-run model of three-state / zero-power feedback."""
    op, cfg = d.operating_point, d.config
    sf = d.state_feedback or d.zero_power
    k1, k2, k3 = sf.k
    dt = sf.sample_time
    plant = _c2d(_plant(op), dt, "zoh")
    obs = _observer(d, op, dt) if d.observer is not None else None
    integ = None
    if d.zero_power is not None:
        integ = _c2d(control.tf([1.0], [1.0, 0.0]), dt, cfg.zero_power.discretization)
    sizes = [3, 1, obs.n if obs else 1, integ.n if integ else 0]
    cuts = np.cumsum([0] + sizes)

    def period(state):
        xp, dv, xv, xe = (state[cuts[i]:cuts[i + 1]].copy() for i in range(4))
        gap, current = plant.C @ xp
        if obs is None:  # backward difference of the sampled gap
            pos, vel = gap, (gap - xv[0]) / dt
            xv = np.array([gap])
        else:
            pos, vel = obs.out(xv, [current, gap])
            xv = obs.step(xv, [current, gap])
        v = -k1 * pos - k2 * vel - k3 * current
        if integ is not None:
            e = 0.0 - current
            v += d.zero_power.ke * integ.out(xe, e)[0]
            xe = integ.step(xe, e)
        xp = plant.step(xp, dv[0])
        return np.concatenate([xp, np.array([v]), xv, xe])

    return _one_period(period, cuts[-1])


CASES = {
    "pd": (PD, {}),
    "pd-observer": (PD, {"observer": {"tau": 0.012}}),
    "pd-dob": (PD, {"dob": {"tau": 0.01}}),
    "observer-dob": (OBSERVER_DOB, {}),
    "observer-dob-backward-euler": (OBSERVER_DOB, {"gap_loop.discretization": "backward-euler",
                                                   "current_loop.discretization": "backward-euler"}),
    "pd-current-1ms": (PD, {"current_loop.sample_time": 1e-3, "current_loop.tau": 0.008}),
    "state-feedback": (STATE_FEEDBACK, {}),
    "state-feedback-observer": (STATE_FEEDBACK, {"observer": {"tau": 0.01}}),
    "zero-power": (ZERO_POWER, {}),
    "zero-power-ke-5": (ZERO_POWER, {"zero_power.ke": -5.0}),
    "zero-power-observer": (ZERO_POWER, {"observer": {"tau": 0.02}}),
}


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    path, changes = CASES[request.param]
    return design(config_variant_of(path, **changes))


def test_as_run_poles_match_independent_simulation(case):
    monodromy = cascade_monodromy(case) if case.kind == "cdm-cascade" else state_feedback_monodromy(case)
    theirs = np.linalg.eigvals(monodromy)
    ours = case.closed_loop.poles_z
    # Tustin/ZOH blocks of the independent model may carry states that are exactly 0 (no
    # dynamics): compare the non-trivial poles.
    theirs = theirs[np.abs(theirs) > 1e-12] if ours.size < theirs.size else theirs
    assert_same_roots(ours, theirs, atol=1e-8)
    assert case.closed_loop.stable and np.max(np.abs(theirs)) < 1


def test_ideal_model_poles_are_the_cdm_target_roots(case):
    # Model (a) is the thesis design model: its poles are the roots of the CDM target polynomial
    # (Eq. 3.3 / 3.16 / 5.8 matched to Eq. 3.12); python-control's roots as the oracle.
    info = case.cdm.get("zero_power") or case.gap_loop.cdm
    theirs = control.tf([1], list(info.coefficients)).poles()
    if case.zero_power is not None and case.zero_power.ke_override:
        # ERRATA 001-4: with Table 5.1's hand-tuned k_e the poles leave the CDM roots.
        assert largest_pair_distance(case.closed_loop_paper.poles, theirs) > 1.0
        return
    assert_same_roots(case.closed_loop_paper.poles, theirs, atol=1e-6 * np.max(np.abs(theirs)))


def test_continuous_state_feedback_poles_are_the_target_roots():
    # Sec. 3.2 / 5.3: without an observer the continuous loop (b) is the design loop; its poles,
    # computed by python-control's feedback on the thesis model, are the CDM roots.
    for path in (STATE_FEEDBACK, ZERO_POWER):
        d = design(load_config(path))
        op = d.operating_point
        m, ki, kx, L, R = op.mass, op.k_i, op.k_x, op.inductance, op.resistance
        A = np.array([[0, 1, 0, 0], [-kx / m, 0, -ki / m, 0], [0, ki / L, -R / L, 0], [0, 0, -1, 0]])
        B = np.array([[0], [0], [1 / L], [0]])
        sf = d.state_feedback or d.zero_power
        K = list(sf.k) + ([-d.zero_power.ke] if d.zero_power else [])
        n = len(K)
        closed = control.feedback(control.ss(A[:n, :n], B[:n], np.eye(n), np.zeros((n, 1))), np.array([K]))
        assert_same_roots(d.closed_loop_continuous.poles, closed.poles(), atol=1e-6)
        info = d.cdm.get("zero_power") or d.gap_loop.cdm
        assert_same_roots(closed.poles(), info.target_poles, atol=1e-6)


def _pd_loop_gain(d):
    """L(z) at the current command of the CDM cascade (no observer/DOB), python-control only."""
    op, cur, pd = d.operating_point, d.current_loop, d.gap_loop.pd
    dt = cur.sample_time
    plant = control.c2d(control.ss(_plant(op).A, _plant(op).B, _plant(op).C, _plant(op).D), dt, "zoh")
    plant = control.ss(plant, inputs=["v_applied"], outputs=["gap", "current"], name="plant")
    z1 = control.tf([1], [1, 0], dt)
    dv = control.ss(z1, inputs="v", outputs="v_applied", name="dv")
    pi = control.ss(control.c2d(control.tf([cur.applied_kp, cur.applied_kp / cur.applied_tn], [1, 0]), dt,
                                "tustin"), inputs="e", outputs="v", name="pi")
    err = control.summing_junction(["i_cmd", "-current"], "e")
    inner = control.interconnect([plant, dv, pi, err], inplist=["i_cmd"], outlist=["gap"])
    ctrl = control.c2d(control.tf([pd.k_p * pd.tau_d + pd.k_d, pd.k_p], [pd.tau_d, 1]), dt, "tustin")
    return control.minreal(ctrl * control.ss2tf(inner) * z1, verbose=False)


def _dense_phase_margin(loop, dt):
    w = np.geomspace(0.5, np.pi / dt * (1 - 1e-9), 200_001)
    L = loop(np.exp(1j * w * dt))
    i = np.flatnonzero(np.diff(np.sign(np.abs(L) - 1.0)))
    return np.degrees(np.angle(-L[i])), w[i]


def test_pd_phase_margin_matches_control():
    # Table 3.1 PD as run: the phase margin at the current command from python-control's
    # stability_margins on its frequency response (one gain crossover, so unambiguous) and from
    # a dense frequency grid.
    d = design(load_config(PD))
    loop = _pd_loop_gain(d)
    pm_grid, wc = _dense_phase_margin(loop, 2e-3)
    assert pm_grid.size == 1
    frd = control.frd(loop, np.geomspace(0.5, np.pi / 2e-3 * (1 - 1e-9), 20_000))
    _, pm, _, _, _, _ = control.stability_margins(frd, returnall=True)
    assert pm.size == 1
    assert d.closed_loop.phase_margin_deg == pytest.approx(pm[0], abs=0.01)
    assert d.closed_loop.phase_margin_deg == pytest.approx(pm_grid[0], abs=0.01)
    assert d.closed_loop.crossover == pytest.approx(wc[0], rel=1e-3)
    # The published PD comes out lightly damped as run at 2 ms (about 10 deg).
    assert 5.0 < d.closed_loop.phase_margin_deg < 15.0
    assert d.closed_loop.phase_margin_deg < d.closed_loop_paper.phase_margin_deg
    assert any(w.startswith("marginal as run") for w in d.warnings)


@pytest.mark.slow
def test_state_feedback_phase_margin_matches_control():
    # Sec. 3.2 as run, broken at the coil voltage: L = K x(z)/v(z) with the backward-difference
    # velocity and one sample of delay, python-control transfer functions.
    d = design(load_config(STATE_FEEDBACK))
    op, (k1, k2, k3) = d.operating_point, d.state_feedback.k
    dt = 2e-3
    p = _plant(op)
    plant = control.c2d(control.ss(p.A, p.B, p.C, p.D), dt, "zoh")
    z1 = control.tf([1], [1, 0], dt)
    gap, current = control.ss2tf(plant[0, 0]), control.ss2tf(plant[1, 0])
    diff = control.tf([1, -1], [dt, 0], dt)
    loop = control.minreal((k1 * gap + k2 * diff * gap + k3 * current) * z1, verbose=False)
    # stability_margins' polynomial method finds spurious crossovers on this loop; on python-
    # control's own frequency response data it finds the single one.
    frd = control.frd(loop, np.geomspace(1.0, np.pi / dt * (1 - 1e-9), 20_000))
    _, pm, _, _, _, _ = control.stability_margins(frd, returnall=True)
    assert pm.size == 1
    assert d.closed_loop.phase_margin_deg == pytest.approx(pm[0], abs=0.01)
    pm_grid, _ = _dense_phase_margin(loop, dt)
    assert d.closed_loop.phase_margin_deg == pytest.approx(pm_grid.min(), abs=0.01)
    assert d.closed_loop.peak_sensitivity == pytest.approx(
        np.max(np.abs(1 / (1 + loop(np.exp(1j * np.linspace(0.1, np.pi / dt, 100_001) * dt))))), rel=1e-3)


def test_gain_margins_bracket_the_stability_boundary(case):
    # Scaling the loop gain by the reported margins puts a pole on the stability boundary.
    from levtune.loop.assembly import as_run_model

    lo, hi = case.closed_loop.gain_interval
    model = as_run_model(case.loop_parts)
    checked = 0
    for k, inside in ((lo * 1.001, True), (lo * 0.999, False), (hi * 0.999, True), (hi * 1.001, False)):
        if k == 0 or not np.isfinite(k):
            continue
        poles = model.closed_poles(np.array([k]))[0]
        assert (np.abs(poles).max() < 1) == inside, (k, np.abs(poles).max())
        checked += 1
    assert checked >= 2


# ---- the current loop: tau_c at 2 ms -----------------------------------------------------------


def _current_loop_poles(kp, ki, L, R, dt):
    """Discrete PI (tustin) on the ZOH coil 1/(L s + R) with one sample of delay, python-control."""
    coil = control.c2d(control.tf([1], [L, R]), dt, "zoh")
    pi = control.c2d(control.tf([kp, ki], [1, 0]), dt, "tustin")
    z1 = control.tf([1], [1, 0], dt)
    return control.feedback(pi * z1 * coil, 1).poles()


def test_cdm_current_pi_5ms_is_unstable_at_2ms_and_refused(tmp_path):
    # Table 4.3 rule: tau_c >= 4.5 T; with tau_c = 5 ms at T = 2 ms the discrete current loop is
    # unstable (python-control's poles), so levtune refuses it naming current_loop.tau.
    cfg = config_variant_of(PD, **{"current_loop.tau": 0.005})
    from levtune.plant.profile import RationalInductance

    R = 1.7
    L = float(RationalInductance(0.0151, 9.267e-5, 0.0008391).inductance(8e-3))
    kp, ki = 2.5 * L / 0.005 - R, 2.5 * L / 0.005**2
    assert np.max(np.abs(_current_loop_poles(kp, ki, L, R, 2e-3))) > 1.0
    with pytest.raises(UnstableDesignError) as err:
        design(cfg)
    assert err.value.key == "current_loop.tau"
    assert "unstable" in err.value.message and "4.5 T" in err.value.message
    source = PD.read_text(encoding="utf-8").replace("tau = 0.01  ", "tau = 0.005 ", 1)
    path = tmp_path / "tc5.toml"
    path.write_text(source, encoding="utf-8")
    result = run_cli("design", path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert ": current_loop.tau: " in result.stderr


def test_cdm_current_pi_10ms_is_stable_but_lightly_damped():
    # Table 4.3's tau_c = 10 ms at 2 ms: stable (python-control agrees on the poles), but the
    # damping falls from the CDM target's sqrt(2.5)/2 = 0.79 to about 0.6: a warning, exit 0.
    d = design(load_config(OBSERVER_DOB))
    cur, op = d.current_loop, d.operating_point
    theirs = _current_loop_poles(cur.kp, cur.ki, op.inductance, op.resistance, 2e-3)
    assert_same_roots(d.current_loop_analysis.poles_z, theirs, atol=1e-9)
    assert np.max(np.abs(theirs)) < 1
    zeta = d.current_loop_analysis.dominant.zeta
    s = poles_to_s(theirs, 2e-3)
    pair = s[np.abs(s.imag) > 1e-6]
    assert zeta == pytest.approx(np.min(-pair.real / np.abs(pair)), rel=1e-9)
    assert zeta < 0.8 * np.sqrt(2.5) / 2
    assert any("current loop lightly damped" in w for w in d.warnings)


# ---- observer and DOB --------------------------------------------------------------------------


def test_dob_effect_is_the_loop_without_the_dob():
    # The DOB's effect is reported as the as-run loop without it: that must be the design of the
    # same config without [dob] (independently, the simulation above covers both loops).
    d = design(load_config(OBSERVER_DOB))
    without = design(config_variant_of(OBSERVER_DOB, dob=None))
    assert_same_roots(d.dob.without_dob.poles_z, without.closed_loop.poles_z, atol=1e-10)
    assert d.dob.without_dob.phase_margin_deg == pytest.approx(without.closed_loop.phase_margin_deg, abs=1e-9)
    # With the DOB the loop gains phase (it compensates the current loop's lag seen as a
    # disturbance), at the cost of upper gain margin.
    assert d.closed_loop.phase_margin_deg > without.closed_loop.phase_margin_deg
    assert d.closed_loop.gain_margin_upper_db < without.closed_loop.gain_margin_upper_db


def test_q_filter_bandwidth_against_control():
    d = design(load_config(OBSERVER_DOB))
    q = control.tf(list(d.dob.q_num), list(d.dob.q_den))
    assert abs(q(1j * d.dob.bandwidth)) == pytest.approx(1 / np.sqrt(2), rel=1e-9)
    np.testing.assert_allclose(d.dob.q_den, [0.01**2 / 2.5, 0.01, 1.0])


def test_observer_poles_and_continuous_loop_against_control():
    # Eq. 4.18 observer poles, and the continuous loop (b) of the Table 4.3 cascade with the
    # observer and the DOB, built with python-control's named interconnect.
    d = design(load_config(OBSERVER_DOB))
    op, cur, pd = d.operating_point, d.current_loop, d.gap_loop.pd
    target = control.tf([1], [0.012**2 / 2.5, 0.012, 1]).poles()
    assert_same_roots(d.observer.poles, target, atol=1e-8)
    p = _plant(op)
    plant = control.ss(p.A, p.B, p.C, p.D, inputs=["v_coil"], outputs=["gap", "current"], name="plant")
    lag = control.ss(control.tf([1], [cur.small_time_constant, 1]), inputs="v", outputs="v_coil", name="lag")
    pi = control.ss(control.tf([cur.kp, cur.ki], [1, 0]), inputs="e", outputs="v", name="pi")
    l1, l2 = d.observer.l1, d.observer.l2
    obs = control.ss([[-l1, 1], [-op.k_x / op.mass - l2, 0]], [[0, l1], [-op.k_i / op.mass, l2]],
                     np.eye(2), np.zeros((2, 2)), inputs=["current", "gap"], outputs=["x_hat", "v_hat"],
                     name="obs")
    vel = control.ss(control.tf([pd.k_d], [pd.tau_d, 1]), inputs="v_hat", outputs="u_d", name="vel")
    dob = control.ss(_dob_continuous(d), inputs=["i_cmd", "gap"], outputs=["d_hat"], name="dob")
    pos = control.ss(control.tf([pd.k_p], [1]), inputs="x_hat", outputs="u_p", name="pos")
    sums = [control.summing_junction(["i_cmd", "-current"], "e"),
            control.summing_junction(["r", "-u_p", "-u_d", "-d_hat"], "i_cmd")]
    closed = control.interconnect([plant, lag, pi, obs, vel, dob, pos, *sums], inplist=["r"], outlist=["gap"])
    assert_same_roots(d.closed_loop_continuous.poles, closed.poles(), atol=1e-6 * np.max(np.abs(closed.poles())))
