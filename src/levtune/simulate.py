"""Closed-loop time simulation: the reference controllers on the linearised actuator.

The plant is the configured actuator linearised at its operating point
(``discrete.coil_plant``: mechanics, coil, motional voltage), held by a zero-order hold at the
current-loop sample time (the same discrete plant as ``cascade.inner_loop_discrete``). The
controllers are the float32 reference difference equations of ``levtune.reference`` (the ones
the exported header runs), with their clamps and anti-windup, at their own rates:

    every current sample n:       v[n]      = current_step(i_cmd, i_meas[n])   applied at n + 1
    every M-th sample (n = kM):   corr[k]   = zero_current_step(i_meas[kM])
                                  i_ref[k]  = gap_step(gap_ref + corr[k], gap_meas[kM])
                                  i_cmd     = i_ref[k - 1]   (held for the next M samples)

i.e. one sample of computation delay on each loop, exactly the timing of ``cascade.as_run_model``
(model (c)); without saturation the simulation is that model's step response to float32
rounding. The plant update is written out term by term (no BLAS), so a C port with the same
order reproduces it bit for bit (tests/test_simulate.py).

Signals are absolute: gap = x0 + dx [m], current = I_0 + di [A], voltage [V].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune import discrete as dsc
from levtune import reference
from levtune.lti import c2d

f32 = np.float32


@dataclass(frozen=True)
class StepResponse:
    """A simulated gap step, one row per current-loop sample (absolute SI units).

    t [s]; gap, gap_ref [m] (gap_ref: the set point, before the zero-current correction);
    current [A] (the coil current); i_ref [A] (the gap controller's clamped output, held from
    the gap sample that computed it; the current loop follows it one gap sample later);
    voltage [V] (the current controller's clamped output, applied one sample later);
    gap_correction [m] (zero-current loop output, 0 without one); duty [-] (H-bridge duty of
    ``voltage``). step_gap [m]: the step size; x0 [m], i0 [A]: the operating point.
    """

    t: np.ndarray
    gap: np.ndarray
    gap_ref: np.ndarray
    current: np.ndarray
    i_ref: np.ndarray
    voltage: np.ndarray
    gap_correction: np.ndarray
    duty: np.ndarray
    step_gap: float
    x0: float
    i0: float
    oversampling: int

    @property
    def max_current(self) -> float:
        """Largest |coil current| during the response [A]."""
        return float(np.max(np.abs(self.current)))

    @property
    def max_i_ref(self) -> float:
        """Largest |current reference| during the response [A]."""
        return float(np.max(np.abs(self.i_ref)))

    @property
    def overshoot(self) -> float:
        """Largest excursion of the gap beyond the step target, relative to |step_gap| [-]."""
        if not self.step_gap:
            return 0.0
        beyond = (self.gap - (self.x0 + self.step_gap)) * np.sign(self.step_gap)
        return float(max(np.max(beyond), 0.0) / abs(self.step_gap))


@dataclass(frozen=True)
class Plant:
    """The discrete linearised plant: x[n+1] = A x[n] + B dv[n], gap = x0 + x[0], current =
    I_0 + x[2] (states dx [m], dx' [m/s], di [A]); dv = v - V_0, V_0 = R I_0."""

    A: np.ndarray
    B: np.ndarray
    dt: float
    x0: float
    i0: float
    v0: float


def plant(design) -> Plant:
    """The ZOH plant of ``design`` at the current-loop sample time."""
    g, op = design.gains, design.operating_point
    sys = c2d(dsc.coil_plant(g.mass, g.k_i, g.k_x, g.inductance, g.resistance), g.current_dt)
    return Plant(sys.A, sys.B[:, 0], g.current_dt, op.gap, op.bias_current, g.resistance * op.bias_current)


def default_duration(design) -> float:
    """Long enough for the gap loop to settle: 8 / |Re s| of its slowest pole, the zero-current
    loop's slow pole left out [s]; at least 50 gap samples, at most 20 s."""
    poles = np.asarray(design.closed_loop.poles, dtype=complex)
    poles = poles[np.isfinite(poles)]
    if design.zero_current is not None:
        slow = abs(design.zero_current.pole_estimate)
        fast = poles[np.abs(poles) > 5.0 * slow]
        poles = fast if fast.size else poles
    sigma = np.min(np.abs(poles.real)) if poles.size else 0.0
    gap_dt = design.gains.gap_dt
    duration = 8.0 / sigma if sigma > 0 else 20.0
    return float(min(max(duration, 50 * gap_dt), 20.0))


def gap_step(design, step_gap: float, duration: float | None = None) -> StepResponse:
    """Step the gap set point from x0 to x0 + step_gap [m] at t = 0, from rest at the operating
    point; simulate ``duration`` [s] (default :func:`default_duration`)."""
    duration = default_duration(design) if duration is None else float(duration)
    m = round(design.gains.gap_dt / design.gains.current_dt)
    samples = max(int(np.ceil(duration / design.gains.current_dt - 1e-9)), 1)
    gap_ref = np.full(samples, design.operating_point.gap + step_gap)
    return run(design, gap_ref, step_gap=step_gap, oversampling=m)


def run(design, gap_ref, *, step_gap: float = 0.0, oversampling: int | None = None) -> StepResponse:
    """Simulate with the absolute gap set point ``gap_ref`` [m] given per current sample (read at
    the gap samples)."""
    p = plant(design)
    ctrl = reference.blocks(design)
    current = reference.Controller(ctrl["current"])
    gap = reference.Controller(ctrl["gap"])
    zc = reference.Controller(ctrl["zero_current"]) if "zero_current" in ctrl else None
    m = oversampling or round(design.gains.gap_dt / design.gains.current_dt)
    dc_link = design.config.drive.dc_link
    gap_ref = np.asarray(gap_ref, dtype=float)
    n_samples = gap_ref.size
    A = [[float(v) for v in row] for row in p.A]
    B = [float(v) for v in p.B]
    x = [0.0, 0.0, 0.0]
    out = {k: np.empty(n_samples) for k in ("gap", "current", "i_ref", "voltage", "corr", "duty")}
    i_ref = f32(p.i0)
    i_cmd = f32(p.i0)
    v_prev = f32(p.v0)
    corr = f32(0.0)
    for n in range(n_samples):
        gap_abs = p.x0 + x[0]
        cur_abs = p.i0 + x[2]
        gap_meas, i_meas = f32(gap_abs), f32(cur_abs)
        if n % m == 0:
            i_cmd = i_ref
            corr = zc.step(i_meas)[0] if zc is not None else f32(0.0)
            i_ref = gap.step(f32(gap_ref[n]) + corr, gap_meas)[0]
        v = current.step(i_cmd, i_meas)[0]
        out["gap"][n], out["current"][n] = gap_abs, cur_abs
        out["i_ref"][n], out["voltage"][n], out["corr"][n] = i_ref, v, corr
        out["duty"][n] = reference.duty_from_voltage(v, dc_link)
        dv = float(v_prev) - p.v0
        v_prev = v
        x = [A[i][0] * x[0] + A[i][1] * x[1] + A[i][2] * x[2] + B[i] * dv for i in range(3)]
    return StepResponse(
        t=np.arange(n_samples) * p.dt, gap=out["gap"], gap_ref=gap_ref.copy(), current=out["current"],
        i_ref=out["i_ref"], voltage=out["voltage"], gap_correction=out["corr"], duty=out["duty"],
        step_gap=float(step_gap), x0=p.x0, i0=p.i0, oversampling=m,
    )
