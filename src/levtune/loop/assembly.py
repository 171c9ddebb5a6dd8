"""The closed loops of thesis 001's designs in the three models of the foundation.

(a) ideal: the thesis's design model: ideal current source and continuous PD (Eq. 3.3), or
    continuous state feedback on the three-state / four-state model (Eqs. 3.15, 5.7); its poles are
    the roots of the CDM target polynomial. Observers are left out (exact estimates).
(b) continuous: every block continuous: the CDM PD behind the applied current PI with one small
    lag (cascade.inner_loop_continuous), the observer and DOB in the loop, ideal velocity for
    state feedback without an observer.
(c) as run: the loop the MCU runs. Cascade: the current loop discrete at its sample time (ZOH,
    one sample of delay), the PD, observer, DOB and zero-current integrator discrete at the gap
    loop's, one sample of delay on the current command (cascade.inner_loop_discrete, lifted).
    State feedback / zero power: the coil with voltage input ZOH at the loop's sample time, the
    gains on the sampled gap, the velocity from the observer (ZOH of its dynamics) or, without
    one, the backward difference of the gap ("first order derivative", thesis Sec. 3.2), the
    current integral discrete, one sample of delay on the voltage. Model (c) decides.

Loops are broken for margins where the controller's command enters the plant: the current
command (cascade) or the coil voltage (state feedback). The DOB reads the command actually
applied (behind the break), so its path is part of the loop seen at the break. The peak
sensitivity of ISO 14839-3 is the one at the gap sensor instead (``sensor_break``): an injection
added to the gap measurement every controller reads, every other path (the current the
zero-current loop, the observer and the state feedback read) closed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from levtune.loop import blocks as dsc
from levtune.loop import cascade
from levtune.loop.analysis import LoopModel, open_loop, polynomial_loop, state_space_loop, with_sensor
from levtune.loop.lti import StateSpace, c2d, frequency_response, interconnect, unit_delay


@dataclass(frozen=True)
class LoopParts:
    """What the thesis loop models need (SI).

    kind: "paper-cascade" (the oscillator PID behind a current loop), "cdm-cascade" (the CDM PD
    behind one), "state-feedback" or "zero-power".
    dt: sample period of the outer loop (gap loop / zero-power loop) [s].
    cascade: the current loop and timing (CascadeGains) of a cascade; its PID fields are the gap
    law when ``pd`` is None (the paper cascade), else unused.
    pd: (k_P [A/m], k_D [A s/m], tau_D [s], k_ref [A/m]); gain: (k1 [V/m], k2 [V s/m], k3 [V/A]);
    k_ref: the state feedback's set-point gain [V/m] (thesis Eq. 3.14; the zero-power loop has no
    set point); ke: integral gain [V/(A s)] of the zero-power loop. observer, dob: their continuous blocks
    (inputs obs.i, obs.y -> x_hat, v_hat; dob.u, dob.y -> d_hat) or None; *_method: how each is
    discretised. zero_current_gain: K_r [m/(A s)] of paper 000 Fig. 5 on the PD's set point.
    """

    kind: str
    mass: float
    k_i: float
    k_x: float
    inductance: float
    resistance: float
    dt: float
    cascade: cascade.CascadeGains | None = None
    pd: tuple[float, float, float, float] | None = None
    pd_method: str = "tustin"
    gain: tuple[float, float, float] | None = None
    k_ref: float = 0.0
    ke: float | None = None
    ke_method: str = "tustin"
    observer: StateSpace | None = None
    observer_method: str = "zoh"
    dob: StateSpace | None = None
    dob_method: str = "tustin"
    zero_current_gain: float = 0.0
    zero_current_method: str = "tustin"
    law: StateSpace | None = None
    """law: a discrete block at ``dt`` run in place of the designed gap law of a cascade (the
    CMSIS arm_pid variant, the PID with quantised coefficients), same inputs and output."""
    gap_delay: int = 0
    """gap_delay: extra delay of the gap measurement in samples of ``dt`` (a sensor block, model
    (c) only): the controllers read the gap measured that many gap-loop samples earlier, e.g. the
    sensorless estimate of PWM period k, available at period k + 1 (thesis 001 Sec. 4.1)."""
    gap_age: float | None = None
    """gap_age: how old the gap the controllers read is, in samples of ``dt``, where that is not
    gap_delay: the sensorless estimate measures the gap at its windows' centre, T_pwm - t_c before
    it is read (``synthesis.sensorless_budget.estimate_age``); the sensor block then reads the
    gap that long ago, linear between the gap samples (``late_gap``). None: gap_delay."""

    def without(self, *parts: str) -> "LoopParts":
        """The same loop with "observer" and/or "dob" taken out."""
        changes: dict[str, Any] = {p: None for p in parts if p in ("observer", "dob")}
        return replace(self, **changes)


def _cascade_of(p: LoopParts) -> cascade.CascadeGains:
    """The current loop and timing of a cascade, which both cascade kinds carry."""
    if p.cascade is None:
        raise ValueError(f"a {p.kind!r} loop without its cascade (CascadeGains) has no current loop to model")
    return p.cascade


def _noise_gain(blocks, wiring, command: str, dt: float, measured: str = "gap") -> float:
    """|controller| from the gap measurement ``measured`` (the signal the controllers read) to
    the command at Nyquist (sampled) or at s -> inf (continuous) [command unit per m], with the
    current measurement and set points held."""
    controller = interconnect(blocks, wiring, [measured, "current", "velocity", "gap_ref", "i_set",
                                               "i_applied"], [command])
    if dt:
        return float(np.abs(frequency_response(controller, [np.pi / dt]))[0])
    return float(abs(controller.D[0, 0]))


def gap_controller(p: LoopParts, dt: float):
    """The CDM cascade's gap controller: the observer (when configured) and the PD on its
    estimates or on the measured gap, the zero-current integrator and the DOB with its
    compensation, discrete at ``dt`` (continuous when dt = 0). Reads gap, current, gap_ref and
    i_applied (the command the plant receives); returns (blocks, wiring, command signal). The
    analysis (models (b), (c)) and the exported blocks (``reference``) are built from it."""
    law, name = _gap_law(p, dt), "pd" if p.pd is not None else "pid"
    wiring = {}
    if p.observer is not None:
        blocks = [dsc.sampled(p.observer, dt, p.observer_method), law]
        wiring.update({"obs.i": [(1.0, "current")], "obs.y": [(1.0, "gap")],
                       f"{name}.vel": [(1.0, "v_hat")]})
        if p.pd is not None:
            wiring["pd.pos"] = [(1.0, "x_hat")]
        else:  # the oscillator PID: P and I on the measured gap, D on the estimated velocity
            wiring["pid.meas"] = [(1.0, "gap")]
    else:
        blocks = [law]
        wiring[f"{name}.meas"] = [(1.0, "gap")]
    wiring[f"{name}.ref"] = [(1.0, "gap_ref")]
    if np.any(np.asarray(p.zero_current_gain) != 0.0):  # a batch shares its structure: on for all
        blocks.append(dsc.sampled(dsc.zero_current_block(p.zero_current_gain), dt, p.zero_current_method))
        wiring["zc.in"] = [(1.0, "current")]
        wiring[f"{name}.ref"] = [(1.0, "gap_ref"), (1.0, "gap_corr")]
    command = "i_ref"
    if p.dob is not None:
        blocks += [dsc.sampled(p.dob, dt, p.dob_method),
                   dsc.static_block([[1.0, -1.0]], ("comp.uc", "comp.d"), ("i_comp",), dt)]
        wiring.update({"dob.u": [(1.0, "i_applied")], "dob.y": [(1.0, "gap")],
                       "comp.uc": [(1.0, "i_ref")], "comp.d": [(1.0, "d_hat")]})
        command = "i_comp"
    return blocks, wiring, command


def _gap_law(p: LoopParts, dt: float) -> StateSpace:
    """The cascade's gap law at ``dt``: the CDM PD (``pd``; on the observer's estimates when
    there is one) or the oscillator PID of ``cascade`` (paper 000 Eq. 37; with an observer its
    derivative path reads the estimated velocity, ``dsc.pid_velocity_block``)."""
    if p.law is not None and dt:
        return p.law
    if p.pd is not None:
        k_p, k_d, tau_d, k_ref = p.pd
        block = (dsc.pd_velocity_block if p.observer is not None else dsc.pd_block)(k_p, k_d, tau_d, k_ref)
        return dsc.sampled(block, dt, p.pd_method)
    g = _cascade_of(p)
    if p.observer is not None:
        block = dsc.pid_velocity_block(g.k_pid, g.tn, g.tv)
    else:
        block = dsc.pid_block(g.k_pid, g.tn, g.tv, g.filter_n, g.derivative_on)
    return dsc.sampled(block, dt, g.gap_method)


def _cascade_blocks(p: LoopParts, discrete: bool):
    g = _cascade_of(p)
    if discrete:
        inner = cascade.inner_loop_lifted(g)
        dt = inner.dt
        # one sample of computation delay: the command computed at k is applied from k + 1
        hold = unit_delay(dt, ("apply.in",), ("i_applied",))
    else:
        inner = cascade.inner_loop_continuous(g)
        dt = 0.0
        hold = dsc.static_block([[1.0]], ("apply.in",), ("i_applied",))
    ctrl_blocks, wiring, command = gap_controller(p, dt)
    wiring["apply.in"] = [(1.0, command)]
    wiring["inner.i_cmd"] = [(1.0, "i_applied")]
    # The block order only permutes the states; it is kept as each kind had it before the two
    # cascades shared this assembly, so their figures stay the same to the last bit.
    if p.kind == "paper-cascade":
        return [inner, *ctrl_blocks, hold], wiring, command
    return [inner, hold, *ctrl_blocks], wiring, command


def _state_plant(p: LoopParts) -> StateSpace:
    """The coil with voltage input, outputs (gap, velocity, current) (thesis Eq. 2.22)."""
    coil = dsc.coil_plant(p.mass, p.k_i, p.k_x, p.inductance, p.resistance)
    return StateSpace(coil.A, coil.B, np.eye(3), np.zeros((3, 1)), 0.0, coil.inputs,
                      ("gap", "velocity", "current"))


def state_feedback_controller(p: LoopParts, dt: float, with_observer: bool = True):
    """The state-feedback (zero power: four-state) controller at ``dt`` (continuous when dt = 0):
    the feedback law with its set-point gain k_ref on gap_ref (thesis Eq. 3.14) or, zero power,
    with the current integral x_e of i_set - current (Eq. 5.6), and the velocity from the
    observer's estimates (x_hat, v_hat), else, sampled, the backward difference of the gap, else
    the plant's velocity. Reads gap_ref, gap, current, velocity and i_set; writes v. Returns
    (blocks, wiring). The analysis (models (a)-(c)) and the exported block (``reference``) are
    built from it."""
    zero_power = p.kind == "zero-power"
    integral = p.ke if zero_power else None
    law = dsc.state_feedback_block(p.gain, integral_gain=integral, reference_gain=None if zero_power else p.k_ref)
    ctrl = [replace(law, dt=dt)]
    wiring = {"sf.i": [(1.0, "current")]}
    if not zero_power:
        wiring["sf.r"] = [(1.0, "gap_ref")]
    if integral is not None:
        ctrl.append(dsc.sampled(dsc.integrator_block(1.0, "xe", "x_e"), dt, p.ke_method))
        wiring.update({"xe.in": [(1.0, "i_set"), (-1.0, "current")], "sf.e": [(1.0, "x_e")]})
    if p.observer is not None and with_observer:
        ctrl.append(dsc.sampled(p.observer, dt, p.observer_method))
        wiring.update({"obs.i": [(1.0, "current")], "obs.y": [(1.0, "gap")],
                       "sf.x": [(1.0, "x_hat")], "sf.v": [(1.0, "v_hat")]})
    elif dt:
        ctrl.append(dsc.backward_difference(dt, "diff", "vel_est"))
        wiring.update({"diff.in": [(1.0, "gap")], "sf.x": [(1.0, "gap")], "sf.v": [(1.0, "vel_est")]})
    else:
        wiring.update({"sf.x": [(1.0, "gap")], "sf.v": [(1.0, "velocity")]})
    return ctrl, wiring


def _state_feedback_blocks(p: LoopParts, discrete: bool, with_observer: bool = True):
    dt = p.dt if discrete else 0.0
    plant = _state_plant(p)
    if discrete:
        plant = c2d(plant, dt)
        hold = unit_delay(dt, ("apply.in",), ("v_applied",))
    else:
        hold = dsc.static_block([[1.0]], ("apply.in",), ("v_applied",))
    ctrl, wiring = state_feedback_controller(p, dt, with_observer)
    wiring["apply.in"] = [(1.0, "v")]
    wiring["plant.v"] = [(1.0, "v_applied")]
    return [plant, hold, *ctrl], wiring, "v"


CASCADES = ("paper-cascade", "cdm-cascade")
"""Kinds whose gap controller commands the current of an inner current loop."""


def _blocks(p: LoopParts, discrete: bool, with_observer: bool = True, gap_noise: str | None = None):
    if p.kind in CASCADES:
        blocks, wiring, command = _cascade_blocks(p, discrete)
    else:
        blocks, wiring, command = _state_feedback_blocks(p, discrete, with_observer)
    if discrete and (p.gap_delay or p.gap_age is not None or gap_noise is not None):
        blocks, wiring = with_gap_sensor(blocks, wiring, p.gap_delay, p.gap_age, gap_noise)
    return blocks, wiring, command


GAP_SENSOR_INPUT = "gap_sensor.in"
"""The input of the gap-sensor block (``with_gap_sensor``): where the gap is measured (and where
its measurement noise enters, before the delay, unless the block reads the gap between samples)."""
GAP_SENSOR_NOISE = "gap_sensor.noise"
"""The noise input of a gap-sensor block that reads the gap between samples (``late_gap``): the
estimate's noise is white per estimate, so it enters after the interpolation."""


def sample_delay(dt: float, samples: int, inputs, outputs) -> StateSpace:
    """``samples`` samples of pure delay y[k] = u[k - samples] (a shift register, z^-samples;
    samples = 0: y = u, no state)."""
    n = int(samples)
    A = np.eye(n, k=-1)
    B, C = np.eye(n, 1), np.eye(1, n, n - 1)
    return StateSpace(A, B, C, np.full((1, 1), 0.0 if n else 1.0), dt, tuple(inputs), tuple(outputs))


def late_taps(age: float) -> tuple[int, float]:
    """(m, r) of a gap read ``age`` samples ago between samples: (1 - r) u[k - m] + r u[k - m - 1]."""
    m = int(np.floor(age + 1e-12))
    return m, max(float(age) - m, 0.0)


def late_gap(dt: float, age: float, inputs, outputs) -> StateSpace:
    """The gap ``age`` samples ago, linear between the samples around it: y[k] = (1 - r) u[k - m]
    + r u[k - m - 1], m = floor(age), r = age - m (first-order Lagrange interpolation, exact for
    a gap linear in time over a sample; its phase is -omega age dt to third order in omega dt, its
    gain 1 - r (1 - r) (omega dt)^2 / 2). A second input, when ``inputs`` names one, is added to y
    as it is (the estimate's white noise). States u[k - 1] .. u[k - m - 1]."""
    m, r = late_taps(age)
    n = m + 1
    A, B = np.eye(n, k=-1), np.eye(n, 1)
    C = np.zeros((1, n))
    C[0, m] = r
    D = np.zeros((1, len(inputs)))
    if m:
        C[0, m - 1] = 1.0 - r
    else:
        D[0, 0] = 1.0 - r
    if len(inputs) > 1:
        D[0, 1] = 1.0
        B = np.hstack([B, np.zeros((n, 1))])
    return StateSpace(A, B, C, D, dt, tuple(inputs), tuple(outputs))


def with_gap_sensor(blocks, wiring, samples: int, age: float | None = None, noise: str | None = None):
    """The loop with its gap measurement ``samples`` gap-loop samples late (or ``age`` samples
    old, ``late_gap``): a sensor block (the last block, input GAP_SENSOR_INPUT) reads the plant's
    gap, every controller reads its output gap_meas instead (samples = 0: the same loop with the
    measurement made explicit). noise: a signal added to the measurement (white noise): before
    the delay, or after the interpolation of a block that reads between samples."""
    wiring = {name: [(gain, "gap_meas" if signal == "gap" else signal) for gain, signal in feeds]
              for name, feeds in wiring.items()}
    wiring[GAP_SENSOR_INPUT] = [(1.0, "gap")]
    # at the plant's dt: the lifted inner loop's is M current samples, equal to the gap loop's
    if age is None:
        sensor = sample_delay(blocks[0].dt, samples, (GAP_SENSOR_INPUT,), ("gap_meas",))
        if noise is not None:
            wiring[GAP_SENSOR_INPUT] = wiring[GAP_SENSOR_INPUT] + [(1.0, noise)]
    else:
        inputs = (GAP_SENSOR_INPUT,) if noise is None else (GAP_SENSOR_INPUT, GAP_SENSOR_NOISE)
        sensor = late_gap(blocks[0].dt, age, inputs, ("gap_meas",))
        if noise is not None:
            wiring[GAP_SENSOR_NOISE] = [(1.0, noise)]
    return [*blocks, sensor], wiring


SENSOR_INJECTION = "iso.in"
"""The input of the unit block (``sensor_break``) between the gap measurement gap_meas and what
the controllers read (gap_read = gap_meas + d): where ISO 14839-3 injects."""


def sensor_break(blocks, wiring):
    """(blocks, wiring, signal, consumer) of the loop broken at the gap sensor (ISO 14839-3):
    the measurement made explicit (``with_gap_sensor`` with no delay where the loop has no sensor
    block), a unit block SENSOR_INJECTION -> gap_read that every controller reads in its place;
    the loop is broken where that block reads gap_meas, so that L = -gap_meas/gap_read and
    S = 1/(1 + L) = (gap_meas + d)/d."""
    if not any(GAP_SENSOR_INPUT in b.inputs for b in blocks):
        blocks, wiring = with_gap_sensor(blocks, wiring, 0)
    wiring = {name: [(gain, "gap_read" if signal == "gap_meas" else signal) for gain, signal in feeds]
              for name, feeds in wiring.items()}
    wiring[SENSOR_INJECTION] = [(1.0, "gap_meas")]
    unit = dsc.static_block([[1.0]], (SENSOR_INJECTION,), ("gap_read",), blocks[0].dt)
    return [*blocks, unit], wiring, "gap_meas", SENSOR_INJECTION


def as_run_blocks(p: LoopParts, gap_noise: str | None = None):
    """Model (c) as blocks and wiring for ``lti.interconnect``: [the plant (the cascade's lifted
    inner loop, input inner.i_cmd; or the ZOH coil, input plant.v), the hold (one sample of
    delay, input apply.in), the controllers]; returns (blocks, wiring, command), command: the
    controller output the hold delays (where the loop is broken). gap_noise: an external signal
    added to the gap measurement (``with_gap_sensor``)."""
    return _blocks(p, discrete=True, gap_noise=gap_noise)


def model_blocks(p: LoopParts, discrete: bool):
    """Model (c) (discrete) or (b) as (blocks, wiring, command, consumer): the loop is broken
    where ``consumer`` (the hold) reads ``command``."""
    blocks, wiring, command = _blocks(p, discrete)
    return blocks, wiring, command, "apply.in"


def _model(p: LoopParts, name: str, discrete: bool, with_observer: bool = True) -> LoopModel:
    blocks, wiring, command = _blocks(p, discrete, with_observer)
    # the controllers behind the gap sensor: its noise is white where they read it (gap_meas)
    sensed = any(GAP_SENSOR_INPUT in b.inputs for b in blocks)
    controllers = [b for b in blocks[1:] if "apply.in" not in b.inputs and GAP_SENSOR_INPUT not in b.inputs]
    noise = _noise_gain(controllers, wiring, command, blocks[0].dt, "gap_meas" if sensed else "gap")
    return with_sensor(state_space_loop(name, blocks, wiring, command, "apply.in", noise),
                       open_loop(*sensor_break(blocks, wiring)))


def ideal_model(p: LoopParts) -> LoopModel:
    """Model (a), the thesis's design model (see module docstring)."""
    if p.kind == "paper-cascade":
        return cascade.paper_model(_cascade_of(p))
    if p.kind == "cdm-cascade":
        if p.pd is None:
            raise ValueError("a 'cdm-cascade' loop without its PD gains (pd)")
        k_p, k_d, tau_d, _ = p.pd
        # L(s) = PD(s) G(s), G = -k_i/(m s^2 + k_x), PD = (k_P (tau_D s + 1) + k_D s)/(tau_D s + 1);
        # 1 + L = 0 is the denominator of Eq. (3.3) (ERRATA 001-10).
        num = -p.k_i * np.array([k_p * tau_d + k_d, k_p])
        den = np.array([p.mass * tau_d, p.mass, p.k_x * tau_d, p.k_x])
        return polynomial_loop("ideal", num, den, abs(k_p + k_d / tau_d))
    return _model(p, "ideal", discrete=False, with_observer=False)


def continuous_model(p: LoopParts) -> LoopModel:
    """Model (b), continuous (see module docstring)."""
    return _model(p, "continuous", discrete=False)


def as_run_model(p: LoopParts, name: str = "as-run") -> LoopModel:
    """Model (c), sampled as the MCU runs it (see module docstring). It decides every verdict."""
    return _model(p, name, discrete=True)


def pid_cascade_loop(g: cascade.CascadeGains, **parts) -> LoopParts:
    """The paper cascade of ``g`` (oscillator PID, zero-current loop of g.zero_current_gain)
    with optional ``parts`` (observer, dob, law and their methods)."""
    return LoopParts(kind="paper-cascade", mass=g.mass, k_i=g.k_i, k_x=g.k_x, inductance=g.inductance,
                      resistance=g.resistance, dt=g.gap_dt, cascade=g, zero_current_gain=g.zero_current_gain,
                      zero_current_method=g.zero_current_method, **parts)


def q_bandwidth(q_den) -> float:
    """-3 dB frequency [rad/s] of Q(s) = 1/(a s^2 + b s + 1) (thesis Eq. 4.20), closed form of
    (1 - a w^2)^2 + (b w)^2 = 2."""
    a, b, _ = (float(v) for v in q_den)
    c = b * b - 2.0 * a
    return float(np.sqrt((-c + np.sqrt(c * c + 4.0 * a * a)) / (2.0 * a * a)))


def cascade_model(g: cascade.CascadeGains, law=None, name: str = "as-run") -> LoopModel:
    """Model (c) of the oscillator-PID cascade of ``g`` alone (no observer, no DOB).

    law: a discrete block at the gap-loop sample time to analyse in place of the configured PID
    (inputs pid.ref, pid.meas; output i_ref), e.g. the CMSIS arm_pid variant or the PID with
    quantised coefficients; None: the configured PID.
    """
    return as_run_model(pid_cascade_loop(g, law=law), name)


def cascade_controllers(g: cascade.CascadeGains, dt: float, law=None):
    """The gap loop's controllers of the oscillator-PID cascade of ``g`` (``gap_controller``):
    the PID (or ``law`` in its place) and the zero-current integrator, discrete at ``dt``
    (continuous when dt = 0); returns (blocks, wiring), the PID first."""
    blocks, wiring, _ = gap_controller(pid_cascade_loop(g, law=law), dt)
    return blocks, wiring
