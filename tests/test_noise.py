"""Closed-loop measurement noise (levtune.loop.noise): the stationary standard
deviations from the discrete Lyapunov equation against a long time-domain simulation of the
same loop with white noise, against python-control, and thesis 001 Sec. 4.2's claim that the
observer and the DOB suppress the noise.

The simulation is written here sample by sample at the current loop's rate, from the parts
rather than from the lifted model: the ZOH coil, the current PI reading the noisy current, one
sample of delay on its voltage; every M current samples the gap controllers (observer, PD/PID,
DOB, zero-current loop: ``assembly.gap_controller``) read the noisy gap (delayed where the
sensor is) and the noisy current of that same sample, and their command applies one gap sample
later. So it checks the lifting, where the noise enters and the Lyapunov solution at once.
"""

from __future__ import annotations

from dataclasses import replace

import control
import numpy as np
import pytest
import slow
from conftest import CONFIGS, PAPER_CONFIG
from numeric import assert_same_roots

from levtune.config import load_config
from levtune.loop import assembly, cascade
from levtune.loop import blocks as dsc
from levtune.loop.lti import c2d, external_signals, interconnect
from levtune.loop.noise import finite_gramian, noise_model, noise_std, stationary_covariance
from levtune.pipeline.run import design

pytestmark = pytest.mark.numeric

OBSERVER_DOB = CONFIGS / "ahmed2016-observer-dob.toml"
PD = CONFIGS / "ahmed2016-pd.toml"
STATE_FEEDBACK = CONFIGS / "ahmed2016-state-feedback.toml"
ZERO_POWER = CONFIGS / "ahmed2016-zero-power.toml"

SIGMA_X, SIGMA_I = 50e-6, 30e-3
"""Noise of the tests [m per gap sample, A per current sample] (thesis Fig. 4.28: current
noise variance 1e-3 A^2, sigma_i = 32 mA)."""


def _loop(path, delay=0, without=()):
    loop = design(load_config(path)).loop_parts
    return replace(loop, gap_delay=delay).without(*without)


# ---------------------------------------------------------------------------------------------
# The independent simulation


def _controller(p):
    """The gap-rate controllers of ``p`` as one discrete system: inputs (gap measured, current
    measured, i_applied), outputs (command, x_hat, v_hat / vel_est where they exist)."""
    if p.kind in assembly.CASCADES:
        blocks, wiring, command = assembly.gap_controller(p, p.dt)
        external = ["gap", "current", "i_applied", "gap_ref"]
    else:
        blocks, wiring = assembly.state_feedback_controller(p, p.dt)
        command, external = "v", ["gap", "current", "gap_ref", "i_set"]
    produced = {name for b in blocks for name in b.outputs}
    extra = [name for name in ("x_hat", "v_hat", "vel_est") if name in produced]
    sys = interconnect(blocks, wiring, external, [command, *extra])
    return sys, [command, *extra], external


def simulate(p, sigma_x, sigma_i, periods, runs=64, seed=12):
    """Standard deviations of (gap, current, voltage) over every fast sample and of the
    controller outputs (x_hat, v_hat, vel_est) over the gap samples, from ``runs`` parallel
    realisations of ``periods`` gap samples each (the first fifth discarded as transient)."""
    rng = np.random.default_rng(seed)
    ctrl, names, external = _controller(p)
    cascade_loop = p.kind in assembly.CASCADES
    if cascade_loop:
        g = p.cascade
        m = round(g.gap_dt / g.current_dt)
        plant = c2d(dsc.coil_plant(p.mass, p.k_i, p.k_x, p.inductance, p.resistance), g.current_dt)
        pi = cascade.current_pi(g, g.current_kp, g.current_tn)
    else:
        m = 1
        plant = c2d(dsc.coil_plant(p.mass, p.k_i, p.k_x, p.inductance, p.resistance), p.dt)
    x = np.zeros((3, runs))
    xc = np.zeros((ctrl.n_states, runs))
    x_pi = np.zeros((1, runs))
    v_delayed = np.zeros(runs)  # the current PI's voltage, applied one current sample later
    applied = np.zeros(runs)    # the gap controller's command, applied one gap sample later
    gap_line = [np.zeros(runs) for _ in range(p.gap_delay)]  # measured gaps in the sensor's delay
    # a gap read between samples (the sensorless estimate's age): (1 - r) g[k - m] + r g[k - m - 1]
    # of the noise-free gaps, the estimate's white noise added after
    between = None if p.gap_age is None else (int(np.floor(p.gap_age + 1e-12)), p.gap_age % 1.0)
    raw_line = [np.zeros(runs) for _ in range(between[0] + 1)] if between else []
    skip = periods // 5
    fast = {k: [] for k in ("gap", "current", "voltage")}
    slow = {k: [] for k in names[1:]}
    ci, ca = external.index("current"), external.index("i_applied") if cascade_loop else None
    for k in range(periods):
        for j in range(m):
            gap, current = x[0], x[2]
            noise_i = sigma_i * rng.standard_normal(runs)
            if j == 0:
                measured = gap + sigma_x * rng.standard_normal(runs)
                if between:
                    late_m, r = between
                    newer = raw_line[1] if late_m else gap
                    measured = (1 - r) * newer + r * raw_line[0] + (measured - gap)
                    raw_line = raw_line[1:] + [gap]
                elif gap_line:
                    gap_line.append(measured)
                    measured = gap_line.pop(0)
                u = np.zeros((len(external), runs))
                u[external.index("gap")] = measured
                u[ci] = current + noise_i
                if cascade_loop:
                    u[ca] = applied
                y = ctrl.C @ xc + ctrl.D @ u
                xc = ctrl.A @ xc + ctrl.B @ u
                command = y[0]
                if k >= skip:
                    for i, name in enumerate(names[1:], 1):
                        slow[name].append(y[i])
            if cascade_loop:
                e = np.vstack([applied, current + noise_i])  # the PI reads (i_cmd, i measured)
                voltage = (pi.C @ x_pi + pi.D @ e)[0]
                x_pi = pi.A @ x_pi + pi.B @ e
            else:
                voltage = command
            if k >= skip:
                fast["gap"].append(gap), fast["current"].append(current), fast["voltage"].append(voltage)
            drive = v_delayed if cascade_loop else applied
            x = plant.A @ x + plant.B @ drive[None, :]
            v_delayed = voltage
        applied = command
    std = {k: float(np.std(np.concatenate(v))) for k, v in {**fast, **slow}.items()}
    return std


CASES = {  # path, gap delay, parts left out, gap samples, runs, sigma_x, sigma_i
    "observer-dob": (OBSERVER_DOB, 0, (), 6000, 64, SIGMA_X, SIGMA_I),
    "observer-dob-delay-1": (OBSERVER_DOB, 1, (), 6000, 64, SIGMA_X, SIGMA_I),
    "observer-dob-without": (OBSERVER_DOB, 0, ("observer", "dob"), 6000, 64, SIGMA_X, SIGMA_I),
    "state-feedback": (STATE_FEEDBACK, 0, (), 4000, 64, SIGMA_X, SIGMA_I),
    "zero-power-delay-1": (ZERO_POWER, 1, (), 4000, 64, SIGMA_X, SIGMA_I),
    # 20 current samples per gap sample; the paper's 1.1 mm gap: a 2 um sensor. The zero-current
    # loop's slow pole (0.48 s) sets the length. Current noise alone: 23 % of the current's
    # variance enters between the gap samples (the finite Gramian), which this case would miss.
    "paper-M20": (PAPER_CONFIG, 0, (), 4000, 128, 2e-6, SIGMA_I),
    "paper-M20-current-noise": (PAPER_CONFIG, 0, (), 4000, 128, 0.0, SIGMA_I),
}


# paper-M20 (~3 s) in the slow run: its current-noise twin runs the same 20-samples-per-gap-sample path
@pytest.mark.slow
@pytest.mark.parametrize("case", slow.split(CASES, set(CASES) - {"paper-M20"}))
def test_lyapunov_matches_long_simulation(case):
    """The noise analysis matches simulation within 5 % (statistical error of the
    simulation about 1 %)."""
    path, delay, without, periods, runs, sigma_x, sigma_i = CASES[case]
    p = _loop(path, delay, without)
    ours = noise_std(p, sigma_x, sigma_i)
    assert ours.stable
    sim = simulate(p, sigma_x, sigma_i, periods, runs)
    pairs = {"gap": ours.gap, "current": ours.current, "voltage": ours.voltage}
    if "x_hat" in sim:
        pairs["x_hat"] = ours.gap_estimate
    velocity = "v_hat" if "v_hat" in sim else "vel_est" if "vel_est" in sim else None
    if velocity:
        pairs[velocity] = ours.velocity_estimate
    for name, value in pairs.items():
        assert value == pytest.approx(sim[name], rel=0.05), (name, value, sim[name])


# ---------------------------------------------------------------------------------------------
# Independent computations


@pytest.mark.parametrize("path", [OBSERVER_DOB, STATE_FEEDBACK, ZERO_POWER], ids=lambda p: p.stem)
def test_variances_match_the_h2_norm_of_the_noise_transfer_functions(path):
    """var y = sum over the noise inputs of sigma^2 ||H||_2^2, the H2 norm of the discrete
    noise-to-output transfer function, here by its frequency-domain integral
    (1/2pi) int |H(e^jw)|^2 dw on python-control's frequency response (the thesis loops run
    every loop at 2 ms: one current sample per gap sample, no noise between gap samples)."""
    p = _loop(path)
    model = noise_model(p)
    closed = model.closed
    assert model.factor == 1 and not model.rest.any()
    ours = noise_std(p, SIGMA_X, SIGMA_I)
    theta = np.linspace(-np.pi, np.pi, 8192, endpoint=False)
    expected = {"gap": ours.gap, "gap_meas": ours.gap_measured, "current": ours.current}
    if "x_hat" in closed.outputs:
        expected["x_hat"] = ours.gap_estimate
    if "voltage" in closed.outputs:
        expected["voltage"] = ours.voltage
    for name, std in expected.items():
        row = closed.outputs.index(name)
        variance = 0.0
        for column, sigma in enumerate((SIGMA_X, SIGMA_I)):
            sys = control.ss(closed.A, closed.B[:, [column]], closed.C[[row]], closed.D[[row]][:, [column]], closed.dt)
            response = control.frequency_response(sys, theta[theta > 0] / closed.dt)
            magnitude = np.abs(np.asarray(response.complex).ravel())
            dc = abs(complex(control.evalfr(sys, 1.0)))
            nyquist = abs(complex(control.evalfr(sys, -1.0)))
            # the mean of |H|^2 over the unit circle, |H(e^-jw)| = |H(e^jw)|
            variance += sigma**2 * (2 * np.sum(magnitude**2) + dc**2 + nyquist**2) / theta.size
        assert std == pytest.approx(np.sqrt(variance), rel=1e-6), name


@pytest.mark.parametrize("path", [OBSERVER_DOB, PAPER_CONFIG], ids=lambda p: p.stem)
def test_covariance_solves_the_lyapunov_equation_as_python_control_does(path):
    """P against python-control's dlyap on the same closed loop (balanced, as levtune solves
    it) and the residual of P = A P A^T + W in levtune's unbalanced coordinates."""
    from scipy.linalg import matrix_balance

    model = noise_model(_loop(path))
    q = np.array([SIGMA_X, SIGMA_I]) ** 2
    P = stationary_covariance(model, q)
    A = model.closed.A
    W = model.closed.B @ np.diag(q) @ model.closed.B.T
    n = model.rest.shape[0]
    W[:n, :n] += q[1] * model.rest
    scale = np.sqrt(np.outer(np.diag(P), np.diag(P)))
    assert np.max(np.abs(A @ P @ A.T + W - P) / scale) < 1e-9
    balanced, T = matrix_balance(A, permute=False)
    t = np.diag(T)
    theirs = control.dlyap(balanced, W / np.outer(t, t)) * np.outer(t, t)
    assert np.max(np.abs(theirs - P) / scale) < 1e-8


def test_noise_between_gap_samples_is_the_finite_gramian():
    """The current noise of the M - 1 current samples between two gap samples, summed term by
    term, is the repeated-squaring Gramian (paper config: M = 20)."""
    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(5, 5)) / 3, rng.normal(size=(5, 1))
    for count in (0, 1, 2, 7, 19, 64):
        brute = sum((np.linalg.matrix_power(A, j) @ b @ b.T @ np.linalg.matrix_power(A, j).T
                     for j in range(count)), np.zeros((5, 5)))
        np.testing.assert_allclose(finite_gramian(A, b @ b.T, count), brute, rtol=1e-12, atol=1e-14)
    model = noise_model(_loop(PAPER_CONFIG))
    assert model.factor == 20 and model.rest.any()


def test_noise_scales_with_sigma_and_vanishes_without_noise():
    p = _loop(OBSERVER_DOB)
    zero = noise_std(p, 0.0, 0.0)
    assert zero.stable and zero.gap == 0.0 and zero.current == 0.0 and zero.voltage == 0.0
    x, i, both = noise_std(p, SIGMA_X, 0.0), noise_std(p, 0.0, SIGMA_I), noise_std(p, SIGMA_X, SIGMA_I)
    assert noise_std(p, 2 * SIGMA_X, 0.0).gap == pytest.approx(2 * x.gap, rel=1e-12)
    # independent noise sources: variances add
    assert both.gap**2 == pytest.approx(x.gap**2 + i.gap**2, rel=1e-12)
    assert both.current**2 == pytest.approx(x.current**2 + i.current**2, rel=1e-12)
    # the measured gap carries the sensor noise on top of the gap (no delay: the same sample)
    assert x.gap_measured**2 == pytest.approx(x.gap**2 + SIGMA_X**2, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# The gap sensor's delay in the as-run loop


def _pm(p):
    from levtune.loop.analysis import analyse

    return analyse(assembly.as_run_model(p))


@pytest.mark.parametrize("case", ["pd", "paper-pid"])
def test_delay_lowers_the_phase_margin_by_crossover_times_delay(case):
    """The PD of thesis Table 3.1, and the paper's PID without its zero-current loop, read
    nothing but the gap: the delay multiplies the loop gain by z^-d, so |L| and the crossover
    stay, and the phase margin falls by w_c d T. python-control with the delay as the transfer
    function z^-d on the undelayed loop gives the same margin. (Two samples destabilise both.)"""
    delay = 1
    p = _loop(PD) if case == "pd" else replace(_loop(PAPER_CONFIG), zero_current_gain=0.0)
    plain, delayed = _pm(p), _pm(replace(p, gap_delay=delay))
    assert delayed.crossover == pytest.approx(plain.crossover, rel=1e-6)
    drop = np.degrees(plain.crossover * delay * p.dt)
    assert delayed.phase_margin_deg == pytest.approx(plain.phase_margin_deg - drop, abs=1e-4)
    from levtune.loop.analysis import open_loop

    blocks, wiring, command, consumer = assembly.model_blocks(p, discrete=True)
    loop = open_loop(blocks, wiring, command, consumer)
    L = control.ss(loop.A, loop.B, loop.C, loop.D, loop.dt) * control.tf([1], [1] + [0] * delay, loop.dt)
    _, pm, _, wc = control.margin(L)  # python-control's 'frd' fallback: about 1e-4 accurate
    assert wc == pytest.approx(plain.crossover, rel=1e-3)
    assert pm == pytest.approx(delayed.phase_margin_deg, abs=0.02)


@pytest.mark.parametrize("path", [OBSERVER_DOB, STATE_FEEDBACK, PAPER_CONFIG], ids=lambda p: p.stem)
def test_delayed_loop_poles_match_python_control_feedback(path):
    """Loops that also read the current (the observer, the state feedback's k3, the zero-current
    loop) or the applied command (the DOB) have paths the gap delay does not touch, so their
    phase margin does not fall by exactly w_c d T. Their poles: the loop cut at the gap
    measurement (every other path closed), closed again by python-control through z^-1."""
    p = _loop(path)
    blocks, wiring, _ = assembly.as_run_blocks(p)
    blocks, wiring = assembly.with_gap_sensor(blocks, wiring, 0)
    wiring = dict(wiring, **{assembly.GAP_SENSOR_INPUT: [(1.0, "cut")]})
    others = [s for s in external_signals(blocks, wiring) if s != "cut"]
    cut = interconnect(blocks, wiring, ["cut", *others], ["gap"])
    G = control.ss(cut.A, cut.B[:, :1], cut.C, cut.D[:, :1], cut.dt)
    closed = control.feedback(G, control.tf([1], [1, 0], cut.dt), sign=1)
    ours = assembly.as_run_model(replace(p, gap_delay=1)).closed_poles(np.array([1.0]))[0]
    theirs = control.poles(closed)
    assert len(ours) == len(theirs)
    assert_same_roots(ours, theirs, atol=1e-7)


def test_no_delay_leaves_the_as_run_loop_unchanged():
    """gap_delay = 0 assembles exactly the loop of before (the golden outputs rely on it); an
    explicit zero-delay sensor block gives the same closed loop."""
    p = _loop(OBSERVER_DOB)
    blocks, wiring, command = assembly.as_run_blocks(p)
    assert assembly.GAP_SENSOR_INPUT not in wiring and all("gap_meas" not in b.outputs for b in blocks)
    explicit = assembly.with_gap_sensor(blocks, wiring, 0)
    external = external_signals(blocks, wiring)
    a = interconnect(blocks, wiring, external, ["gap", command])
    b = interconnect(*explicit, external, ["gap", command])
    np.testing.assert_allclose(a.A, b.A, rtol=1e-13, atol=1e-13 * np.abs(a.A).max())
    np.testing.assert_allclose(a.C, b.C, rtol=1e-13, atol=1e-13 * np.abs(a.C).max())


# ---------------------------------------------------------------------------------------------
# Thesis 001 Sec. 4.2: the noise-suppression strategy


@pytest.mark.parametrize("sigmas", [(SIGMA_X, 0.0), (0.0, SIGMA_I), (SIGMA_X, SIGMA_I)],
                         ids=["gap-noise", "current-noise", "both"])
def test_observer_and_dob_suppress_the_gap_noise(sigmas):
    """Thesis 001 Sec. 4.2 (Table 4.3 design, observer and DOB on the noisy estimate): the gap
    moves less with observer and DOB than with the PD differentiating the raw measurement, and
    the observer's x_hat is quieter than the measurement it reads (Sec. 4.2.4 measured 52.4 um
    against 97.8 um on the bench). The price, which the thesis does not mention: the coil
    current and the voltage command are noisier (the DOB's Q G_po^-1 differentiates the gap
    twice); the test records that too, so a change that reverses it is seen."""
    with_both = noise_std(_loop(OBSERVER_DOB), *sigmas)
    without = noise_std(_loop(OBSERVER_DOB, without=("observer", "dob")), *sigmas)
    assert with_both.gap < 0.9 * without.gap
    assert with_both.gap_estimate < with_both.gap_measured
    assert with_both.current > without.current
    assert with_both.voltage > without.voltage


def test_unstable_loop_has_no_stationary_noise():
    p = replace(_loop(ZERO_POWER), gap_delay=2)
    assert not _pm(p).stable
    s = noise_std(p, SIGMA_X, SIGMA_I)
    assert not s.stable and np.isnan(s.gap) and np.isnan(s.current)


def test_readme_figures():
    """The figures docs/noise.md prints (sigma_x 50 um, sigma_i 30 mA,
    the Table 4.3 design), to their printed digits."""
    p = _loop(OBSERVER_DOB)
    both = noise_std(p, SIGMA_X, SIGMA_I)
    neither = noise_std(p.without("observer", "dob"), SIGMA_X, SIGMA_I)
    assert round(both.gap * 1e6, 1) == 43.3 and round(neither.gap * 1e6, 1) == 55.7
    assert round(both.gap_estimate * 1e6, 1) == 51.1 and round(both.gap_measured * 1e6, 1) == 66.2
    assert round(neither.current * 1e3) == 87 and round(both.current * 1e3) == 190
    assert round(neither.voltage, 2) == 0.53 and round(both.voltage, 2) == 1.54
    assert round(noise_std(p.without("dob"), SIGMA_X, SIGMA_I).gap * 1e6) == 93
    assert round(noise_std(p.without("observer"), SIGMA_X, SIGMA_I).gap * 1e6) == 72
    assert round(_pm(p).phase_margin_deg, 1) == 13.1
    assert round(_pm(replace(p, gap_delay=1)).phase_margin_deg, 1) == 9.9


@pytest.mark.slow
@pytest.mark.parametrize("path", [OBSERVER_DOB, STATE_FEEDBACK], ids=lambda p: p.stem)
def test_float32_reference_simulation_has_the_lyapunov_noise(path):
    """The exported float32 controllers (simulation.linear.run, the reference of the header) on
    the linearised actuator with white measurement noise: the gap, current and voltage spread
    as the Lyapunov equation says, within 5 % (one long record: statistical error about 2 %)."""
    from levtune.simulation import linear as simulate

    d = design(load_config(path))
    samples, skip = 50_000, 1000
    rng = np.random.default_rng(2016)
    gap = SIGMA_X * rng.standard_normal(samples)
    current = SIGMA_I * rng.standard_normal(samples)
    sim = simulate.run(d, np.full(samples, d.operating_point.gap), gap_noise=gap, current_noise=current)
    ours = noise_std(d.loop_parts, SIGMA_X, SIGMA_I)
    assert not simulate.reaches_clamp(d, sim, 0.0)
    for name in ("gap", "current", "voltage"):
        assert np.std(getattr(sim, name)[skip:]) == pytest.approx(getattr(ours, name), rel=0.05), name
