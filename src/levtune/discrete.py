"""Controller blocks as the MCU runs them: continuous prototypes and their discretisation.

Each controller is written once as a continuous state-space block (signals named as in the step
functions of the exported header) and discretised by ``lti.c2d``; the analysis and the header use
the same discrete matrices, so what is exported is what was analysed.
"""

from __future__ import annotations

import numpy as np

from levtune.lti import StateSpace, c2d, ss

METHODS = ("tustin", "backward-euler", "zoh")


def coil_plant(mass, k_i, k_x, inductance, resistance) -> StateSpace:
    """Linearised actuator with voltage input, states [dx, dx', di] (ERRATA common).

    m dx'' = -k_x dx - k_i di;  L di' = dv - R di + k_i dx' (thesis Eq. 2.19, motional voltage).
    Outputs [gap, current] (deviations).
    """
    A = [[0.0, 1.0, 0.0], [-k_x / mass, 0.0, -k_i / mass], [0.0, k_i / inductance, -resistance / inductance]]
    return ss(A, [[0.0], [0.0], [1.0 / inductance]], [[1, 0, 0], [0, 0, 1]], [[0], [0]],
              inputs=("plant.v",), outputs=("gap", "current"))


def current_plant(mass, k_i, k_x) -> StateSpace:
    """Linearised actuator with an ideal current source, states [dx, dx'] (paper 000 Eq. 22)."""
    return ss([[0.0, 1.0], [-k_x / mass, 0.0]], [[0.0], [-k_i / mass]], [[1.0, 0.0]], [[0.0]],
              inputs=("plant.i",), outputs=("gap",))


def pi_block(kp, ki, name, out) -> StateSpace:
    """PI u = kp e + ki/s e with e = ref - meas; inputs (name.ref, name.meas), output ``out``.

    State: the integral of ki e [output unit].
    """
    return ss([[0.0]], [[ki, -ki]], [[1.0]], [[kp, -kp]],
              inputs=(f"{name}.ref", f"{name}.meas"), outputs=(out,))


def pid_block(k_pid, tn, tv, filter_n, derivative_on, name="pid", out="i_ref") -> StateSpace:
    """Air-gap PID as implemented (issue contract, paper 000 Eq. 37 with a derivative filter).

    u = K [(1 + 1/(T_N s)) e - T_V s/(T_f s + 1) y]   (derivative_on = "measurement"), or
    u = K [(1 + 1/(T_N s)) e + T_V s/(T_f s + 1) e]   (derivative_on = "error"),
    e = ref - meas, T_f = T_V/N. States: [integral of e, filtered derivative input].
    Written as T_V s/(T_f s + 1) = N (1 - 1/(T_f s + 1)).
    """
    tf = tv / filter_n
    w_gain = np.array([1.0, -1.0]) if derivative_on == "error" else np.array([0.0, -1.0])
    B = np.vstack([[1.0, -1.0], w_gain / tf])
    C = [[k_pid / tn, -k_pid * filter_n]]
    D = k_pid * (np.array([1.0, -1.0]) + filter_n * w_gain)
    return ss([[0.0, 0.0], [0.0, -1.0 / tf]], B, C, D[None, :],
              inputs=(f"{name}.ref", f"{name}.meas"), outputs=(out,))


def integrator_block(gain, name, out) -> StateSpace:
    """Integrator u = gain/s * input; input ``name.in``."""
    return ss([[0.0]], [[gain]], [[1.0]], [[0.0]], inputs=(f"{name}.in",), outputs=(out,))


def first_order_lag(time_constant, name, out) -> StateSpace:
    """1/(T s + 1); input ``name.in``."""
    return ss([[-1.0 / time_constant]], [[1.0 / time_constant]], [[1.0]], [[0.0]],
              inputs=(f"{name}.in",), outputs=(out,))


def discretize(block: StateSpace, dt: float, method: str = "tustin") -> StateSpace:
    """A controller block at sample period ``dt`` [s] by ``method`` (see METHODS)."""
    if method not in METHODS:
        raise ValueError(f"unknown discretisation method {method!r}; valid: {', '.join(METHODS)}")
    return c2d(block, dt, method)
