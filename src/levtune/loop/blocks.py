"""Controller blocks as the MCU runs them: continuous prototypes and their discretisation.

Each controller is written once as a continuous state-space block (signals named as in the step
functions of the exported header) and discretised by ``lti.c2d``; the analysis and the header use
the same discrete matrices, so what is exported is what was analysed.
"""

from __future__ import annotations

import numpy as np

from levtune.loop.lti import StateSpace, c2d, matrix, ss

METHODS = ("tustin", "backward-euler", "zoh")


def coil_plant(mass, k_i, k_x, inductance, resistance) -> StateSpace:
    """Linearised actuator with voltage input, states [dx, dx', di] (ERRATA common).

    m dx'' = -k_x dx - k_i di;  L di' = dv - R di + k_i dx' (thesis Eq. 2.19, motional voltage).
    Outputs [gap, current] (deviations).
    """
    A = [[0.0, 1.0, 0.0], [-k_x / mass, 0.0, -k_i / mass], [0.0, k_i / inductance, -resistance / inductance]]
    return ss(A, [[0.0], [0.0], [1.0 / inductance]], [[1, 0, 0], [0, 0, 1]], [[0], [0]],
              inputs=("plant.v",), outputs=("gap", "current"))


def with_force(coil: StateSpace, mass, name: str) -> StateSpace:
    """``coil_plant`` with a second input ``name``: an external force F [N] on the carrier,
    positive towards a wider gap (a load, as gravity): m dx'' = -k_x dx - k_i di + F."""
    B = np.hstack([np.asarray(coil.B, dtype=float), [[0.0], [1.0 / mass], [0.0]]])
    D = np.zeros((coil.C.shape[0], 2))
    return StateSpace(coil.A, B, coil.C, D, coil.dt, (*coil.inputs, name), coil.outputs)


def pi_block(kp, ki, name, out) -> StateSpace:
    """PI u = kp e + ki/s e with e = ref - meas; inputs (name.ref, name.meas), output ``out``.

    State: the integral of ki e [output unit].
    """
    return ss([[0.0]], [[ki, -ki]], [[1.0]], [[kp, -kp]],
              inputs=(f"{name}.ref", f"{name}.meas"), outputs=(out,))


def pid_block(k_pid, tn, tv, filter_n, derivative_on, name="pid", out="i_ref") -> StateSpace:
    """Air-gap PID as implemented (paper 000 Eq. 37 with a first-order filter on the derivative).

    u = K [(1 + 1/(T_N s)) e - T_V s/(T_f s + 1) y]   (derivative_on = "measurement"), or
    u = K [(1 + 1/(T_N s)) e + T_V s/(T_f s + 1) e]   (derivative_on = "error"),
    e = ref - meas, T_f = T_V/N. States: [integral of e, filtered derivative input].
    Written as T_V s/(T_f s + 1) = N (1 - 1/(T_f s + 1)).
    """
    tf = tv / filter_n
    w_ref, w_meas = (1.0, -1.0) if derivative_on == "error" else (0.0, -1.0)
    B = [[1.0, -1.0], [w_ref / tf, w_meas / tf]]
    C = [[k_pid / tn, -k_pid * filter_n]]
    D = [[k_pid * (1.0 + filter_n * w_ref), k_pid * (-1.0 + filter_n * w_meas)]]
    return ss([[0.0, 0.0], [0.0, -1.0 / tf]], B, C, D,
              inputs=(f"{name}.ref", f"{name}.meas"), outputs=(out,))


def pid_velocity_block(k_pid, tn, tv, name="pid", out="i_ref") -> StateSpace:
    """The air-gap PID of ``pid_block`` fed by an observer's velocity estimate:
    u = K [(1 + 1/(T_N s)) e - T_V vel], e = ref - meas; inputs (name.ref, name.meas, name.vel).

    With vel = dx' this is the PID with its derivative on the measurement and no derivative
    filter (T_V s y = T_V y'): the observer's estimate is the filtered derivative. State: the
    integral of e [m s].
    """
    return ss([[0.0]], [[1.0, -1.0, 0.0]], [[k_pid / tn]], [[k_pid, -k_pid, -k_pid * tv]],
              inputs=(f"{name}.ref", f"{name}.meas", f"{name}.vel"), outputs=(out,))


def integrator_block(gain, name, out) -> StateSpace:
    """Integrator u = gain/s * input; input ``name.in``."""
    return ss([[0.0]], [[gain]], [[1.0]], [[0.0]], inputs=(f"{name}.in",), outputs=(out,))


def zero_current_block(gain) -> StateSpace:
    """Zero-current integrator of paper 000 Fig. 5: gap_corr = -K_r/s i, added to the gap set
    point; K_r = ``gain`` [m/(A s)]. Input zc.in (the coil current), output gap_corr."""
    return integrator_block(-gain, "zc", "gap_corr")


def pd_block(k_p, k_d, tau_d, k_ref, name="pd", out="i_ref") -> StateSpace:
    """Air-gap PD with approximate derivative in the feedback path (thesis 001 Fig. 3.1, Eq. 3.2).

    u = k_ref ref - (k_P + k_D s/(tau_D s + 1)) meas; inputs (name.ref, name.meas), output ``out``.
    State: w = meas/(tau_D s + 1), so k_D s/(tau_D s + 1) meas = (k_D/tau_D)(meas - w).
    k_p [A/m], k_d [A s/m], tau_d [s], k_ref [A/m] (signs as the thesis prints them, ERRATA common).
    """
    return ss([[-1.0 / tau_d]], [[0.0, 1.0 / tau_d]], [[k_d / tau_d]], [[k_ref, -k_p - k_d / tau_d]],
              inputs=(f"{name}.ref", f"{name}.meas"), outputs=(out,))


def pd_velocity_block(k_p, k_d, tau_d, k_ref, name="pd", out="i_ref") -> StateSpace:
    """The PD of ``pd_block`` fed by an observer's estimates (thesis 001 Sec. 4.2):
    u = k_ref ref - k_P pos - k_D vel/(tau_D s + 1); inputs (name.ref, name.pos, name.vel).

    With pos = dx and vel = dx' this is exactly ``pd_block`` (k_D s/(tau_D s + 1) dx =
    k_D dx'/(tau_D s + 1)), so the designed loop of Eq. 3.3 is kept when the estimate is exact.
    State: the filtered velocity.
    """
    return ss([[-1.0 / tau_d]], [[0.0, 0.0, 1.0 / tau_d]], [[-k_d]], [[k_ref, -k_p, 0.0]],
              inputs=(f"{name}.ref", f"{name}.pos", f"{name}.vel"), outputs=(out,))


def static_block(gains, inputs, outputs, dt=0.0) -> StateSpace:
    """A memoryless block y = gains u (no states), e.g. a state-feedback law or a summing point."""
    D = matrix(gains)
    D = D.reshape((1,) * (2 - D.ndim) + D.shape) if D.ndim < 2 else D
    batch, (p, m) = D.shape[:-2], D.shape[-2:]
    return ss(np.zeros(batch + (0, 0)), np.zeros(batch + (0, m)), np.zeros(batch + (p, 0)), D, dt, inputs, outputs)


def state_feedback_block(gain, name="sf", out="v", integral_gain=None, reference_gain=None) -> StateSpace:
    """State feedback dv = [k_ref x_ref] - (k1 dx + k2 dx' + k3 di) [+ k_e x_e] (thesis 001
    Eqs. 3.14, 5.6).

    gain (k1 [V/m], k2 [V s/m], k3 [V/A]); inputs ([name.r,] name.x, name.v, name.i[, name.e]);
    with ``reference_gain`` k_ref [V/m] the first input is the set point x_ref [m]; with
    ``integral_gain`` k_e [V/(A s)] the last input is the integral state x_e [A s].
    """
    row = [-np.asarray(g, dtype=float) for g in gain]
    inputs = [f"{name}.x", f"{name}.v", f"{name}.i"]
    if reference_gain is not None:
        row.insert(0, np.asarray(reference_gain, dtype=float))
        inputs.insert(0, f"{name}.r")
    if integral_gain is not None:
        row.append(np.asarray(integral_gain, dtype=float))
        inputs.append(f"{name}.e")
    return static_block([row], inputs, (out,))


def backward_difference(dt, name, out) -> StateSpace:
    """Discrete derivative y[k] = (u[k] - u[k-1])/T [input unit/s]: the velocity the MCU gets from
    the sampled gap without an observer (thesis 001 Sec. 3.2, "first order derivative")."""
    return ss([[0.0]], [[1.0]], [[-1.0 / dt]], [[1.0 / dt]], dt, inputs=(f"{name}.in",), outputs=(out,))


def first_order_lag(time_constant, name, out) -> StateSpace:
    """1/(T s + 1); input ``name.in``."""
    return ss([[-1.0 / time_constant]], [[1.0 / time_constant]], [[1.0]], [[0.0]],
              inputs=(f"{name}.in",), outputs=(out,))


def discretize(block: StateSpace, dt: float, method: str = "tustin") -> StateSpace:
    """A controller block at sample period ``dt`` [s] by ``method`` (see METHODS)."""
    if method not in METHODS:
        raise ValueError(f"unknown discretisation method {method!r}; valid: {', '.join(METHODS)}")
    return c2d(block, dt, method)


def sampled(block: StateSpace, dt: float, method: str) -> StateSpace:
    """``block`` discretised at ``dt`` [s] by ``method``, or unchanged when dt = 0 (the
    continuous models build the same controllers with dt = 0)."""
    return discretize(block, dt, method) if dt else block
