"""The cascaded loop of paper 000 Fig. 2/5 in its three models.

(a) paper: ideal current loop, ideal PID with the derivative on the error (corrected Eq. 40);
(b) continuous: the applied current PI on the coil with one small lag 1/(T_s s + 1) and the
    motional voltage, the PID with its derivative filter, the zero-current integrator;
(c) as run: the current loop discrete at its sample time (ZOH of coil and mechanics, one sample
    of computation delay), the gap loop discrete at its own (lifted inner loop, the discrete PID,
    one sample of delay), the zero-current integrator discrete. Model (c) decides every verdict.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.loop import blocks as dsc
from levtune.loop.analysis import LoopModel, analyse, polynomial_loop, state_space_loop
from levtune.loop.frequency import closed_loop_bandwidth, closed_loop_bandwidths
from levtune.loop.lti import c2d, interconnect, lift, ss, step_states, unit_delay
from levtune.synthesis.oscillator_pid import eq40_polynomials


@dataclass(frozen=True)
class CascadeGains:
    """Everything the cascade needs (SI). zero_current_gain = 0 leaves that loop out."""

    mass: float
    k_i: float
    k_x: float
    inductance: float
    resistance: float
    current_kp: float
    current_tn: float
    small_time_constant: float
    k_pid: float
    tn: float
    tv: float
    filter_n: float
    derivative_on: str
    zero_current_gain: float
    current_dt: float
    gap_dt: float
    current_method: str = "tustin"
    gap_method: str = "tustin"
    zero_current_method: str = "tustin"


def paper_model(g: CascadeGains) -> LoopModel:
    """Model (a): L(s) = K(1 + 1/(T_N s) + T_V s) (-k_I)/(m s^2 + k_delta); its closed loop is the
    corrected Eq. (40) (ERRATA 000-1). The ideal derivative has unbounded noise gain."""
    num, den = eq40_polynomials(g.mass, g.k_i, g.k_x, g.k_pid, g.tn, g.tv)
    open_den = np.array([g.tn * g.mass, 0.0, g.tn * g.k_x, 0.0])
    return polynomial_loop("paper", num, open_den, np.inf)


def inner_loop_continuous(g: CascadeGains):
    """Current loop of model (b): applied PI on the coil with one small lag 1/(T_s s + 1) and
    the motional voltage. Input inner.i_cmd, outputs gap, current."""
    plant = dsc.coil_plant(g.mass, g.k_i, g.k_x, g.inductance, g.resistance)
    pi = dsc.pi_block(g.current_kp, g.current_kp / g.current_tn, "pi", "v")
    lag = dsc.first_order_lag(g.small_time_constant, "lag", "v_coil")
    return interconnect(
        [plant, pi, lag],
        {"plant.v": [(1.0, "v_coil")], "lag.in": [(1.0, "v")], "pi.meas": [(1.0, "current")],
         "pi.ref": [(1.0, "inner.i_cmd")]},
        ["inner.i_cmd"], ["gap", "current"],
    )


def inner_loop_discrete(g: CascadeGains, outputs=("gap", "current"), force: str | None = None):
    """Current loop with mechanics at the current-loop rate: ZOH plant, discrete PI, one sample
    of computation delay on the voltage. Input inner.i_cmd (and, named ``force``, an external
    force on the carrier: blocks.with_force), outputs ``outputs`` (gap, current, and v, the PI's
    voltage command, if asked). States: the plant's (dx, dx', di) first."""
    coil = dsc.coil_plant(g.mass, g.k_i, g.k_x, g.inductance, g.resistance)
    plant = c2d(coil if force is None else dsc.with_force(coil, g.mass, force), g.current_dt)
    pi = current_pi(g, g.current_kp, g.current_tn)
    delay = unit_delay(g.current_dt, ("delay_v.in",), ("v_applied",))
    return interconnect(
        [plant, pi, delay],
        {"plant.v": [(1.0, "v_applied")], "delay_v.in": [(1.0, "v")], "pi.meas": [(1.0, "current")],
         "pi.ref": [(1.0, "inner.i_cmd")]},
        ["inner.i_cmd"] + ([force] if force is not None else []), list(outputs),
    )


def current_pi(g: CascadeGains, kp: float, tn: float):
    """The current PI with gains (kp [V/A], tn [s]) discrete at the current-loop sample time
    (inputs pi.ref, pi.meas; output v)."""
    return dsc.discretize(dsc.pi_block(kp, kp / tn, "pi", "v"), g.current_dt, g.current_method)


def inner_loop_lifted(g: CascadeGains, force: str | None = None):
    """``inner_loop_discrete`` seen at the gap-loop sample time, its command held over each
    gap sample (lti.lift; a force held too: exact for a step force). Input inner.i_cmd (and
    ``force``), outputs gap, current."""
    factor = round(g.gap_dt / g.current_dt)
    inputs = ("inner.i_cmd",) + ((force,) if force is not None else ())
    return lift(inner_loop_discrete(g, force=force), factor).named(inputs, ("gap", "current"))


@dataclass(frozen=True)
class CurrentStep:
    """Unit step of the discrete current loop as run: overshoot [-], 2 % settling time [s],
    peak voltage per ampere of step [V/A]."""

    overshoot: float
    settling_time: float
    peak_voltage: float


def _current_loop_blocks(g: CascadeGains, kp: float, tn: float):
    """Coil 1/(L s + R) (gap held, ZOH), discrete PI and one sample of delay, wired."""
    coil = c2d(ss([[-g.resistance / g.inductance]], [[1.0 / g.inductance]], [[1.0]], [[0.0]],
                  inputs=("coil.v",), outputs=("current",)), g.current_dt)
    pi = current_pi(g, kp, tn)
    delay = unit_delay(g.current_dt, ("delay_v.in",), ("v_applied",))
    wiring = {"coil.v": [(1.0, "v_applied")], "delay_v.in": [(1.0, "v")],
              "pi.meas": [(1.0, "current")], "pi.ref": [(1.0, "i_ref")]}
    return [coil, pi, delay], wiring


def current_loop_model(g: CascadeGains) -> LoopModel:
    """The discrete current loop alone with the applied gains, broken at the PI output."""
    blocks, wiring = _current_loop_blocks(g, g.current_kp, g.current_tn)
    return state_space_loop("current", blocks, wiring, "v", "delay_v.in", np.nan)


def current_loop_bandwidths(g: CascadeGains) -> np.ndarray:
    """``current_loop_bandwidth`` of every current PI of a batch (``g.current_kp``,
    ``g.current_tn`` arrays; the plant's fields too) [rad/s], NaN where unstable."""
    blocks, wiring = _current_loop_blocks(g, g.current_kp, g.current_tn)
    return closed_loop_bandwidths(interconnect(blocks, wiring, ["i_ref"], ["current"]))


def current_loop_bandwidth(g: CascadeGains) -> float:
    """The closed-loop bandwidth [rad/s] of the discrete current loop alone with the applied gains
    (``frequency.closed_loop_bandwidth``: |T| 3 dB below its value at 0)."""
    blocks, wiring = _current_loop_blocks(g, g.current_kp, g.current_tn)
    return closed_loop_bandwidth(interconnect(blocks, wiring, ["i_ref"], ["current"]))


def current_loop_analysis(g: CascadeGains):
    """The discrete current loop alone with the applied gains: its LoopAnalysis (broken at the
    PI output) and closed-loop bandwidth [rad/s]."""
    return analyse(current_loop_model(g)), current_loop_bandwidth(g)


def current_step(g: CascadeGains, kp: float, tn: float, duration: float = 0.05) -> CurrentStep:
    """Unit current-reference step of the discrete current loop with gains (kp, tn), simulated
    sample by sample (linear: the voltage limit is not reached for steps below V_dc/peak)."""
    blocks, wiring = _current_loop_blocks(g, kp, tn)
    closed = interconnect(blocks, wiring, ["i_ref"], ["current", "v"])
    states = step_states(closed.A, closed.B[:, 0], int(round(duration / g.current_dt)))
    outputs = (closed.C @ states + closed.D[:, :1]).T
    current = outputs[:, 0]
    outside = np.flatnonzero(np.abs(current - 1.0) > 0.02)
    settling = (outside[-1] + 1) * g.current_dt if outside.size else 0.0
    if outside.size and outside[-1] == current.size - 1:
        settling = np.inf
    return CurrentStep(max(current.max() - 1.0, 0.0), float(settling), float(np.abs(outputs[:, 1]).max()))
