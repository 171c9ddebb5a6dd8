"""Vendor controller libraries: CMSIS-DSP arm_pid (STM32) and TI C2000 DCL, against levtune's blocks.

CMSIS-DSP ``arm_pid_f32`` is a *different controller* from the one levtune analyses: incremental
(velocity) form y[n] = y[n-1] + A0 e[n] + A1 e[n-1] + A2 e[n-2] with A0 = Kp + Ki Ts + Kd/Ts,
A1 = -Kp - 2 Kd/Ts, A2 = Kd/Ts (backward-Euler integral, backward-difference derivative), no
derivative filter, no anti-windup, derivative on the error. :func:`arm_pid` builds it as a block
and analyses the as-run loop with it in place of the PID (``assembly.as_run_model``). The
coefficients are those ``arm_pid_init_f32`` computes in float32 from the float32 instance gains
(:func:`arm_pid_init_f32`), and the analysis uses exactly them; :func:`arm_pid_f32` runs the
controller sample by sample in float32 in CMSIS's operation order.

TI DCL's PI and PID are exact rewritings of levtune's discrete blocks (the same transfer
functions for any discretisation method, derived here from the analysed matrices):

- ``DCL_runPI_C3`` (parallel PI): u = Kp e + i10, i10 += Ki e. With levtune's one-state PI
  (x+ = x + B e, u = C x + D e): Ki = C B, Kp = D - C B.
- ``DCL_runPID_C2`` (ideal/series PID, derivative on the feedback yk, set-point weight Kr = 1):
  u = Kp (e - v4) + i10, i10 += Kp Ki e, v4 = Kd c1 (1 - z^-1)/(1 + c2 z^-1) yk.
- ``DCL_runPID_C3`` (parallel PID, derivative on the error): u = Kp e + i10 + v4, i10 += Ki e,
  v4 = Kd c1 (1 - z^-1)/(1 + c2 z^-1) e.
  c2 = -a (the discrete derivative-filter pole), c1 = (1 + c2)/T (the relation DCL_updatePID
  checks), Kd absorbs the rest.

DCL's update functions reject negative gains, so for the air-gap loop (K_PID < 0) the DCL values
are sign-normalised: the controller is fed rk = x0 - gap_ref, yk = x0 - gap_meas (displacement
towards the stator), so e_DCL = rk - yk = gap_meas - gap_ref and every gain is positive; its
output is the current-reference deviation, unchanged in sign. The current PI's gains are already
positive with e = i_ref - i_meas. DCL's saturation logic (integration stops while the output is
clamped, either direction) and float32 operation order differ from levtune's reference; in the
linear range the difference equations are the same.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from levtune.loop.lti import StateSpace, ss

if TYPE_CHECKING:  # arm_pid imports it when it analyses
    from levtune.loop.analysis import LoopAnalysis

DCL_VERSION = "TI C2000Ware DCL v3.4 (DCL_VERSION 3040000, DCLF32.h)"
"""The DCL release whose DCL_PI / DCL_PID layout the c2000 initialisers follow."""


# ---------------------------------------------------------------------------------------------
# CMSIS-DSP arm_pid_f32


@dataclass(frozen=True)
class ArmPid:
    """CMSIS-DSP arm_pid coefficients of the air-gap PID and the as-run analysis of that variant.

    kp [A/m], ki [A/(m s)], kd [A s/m]: parallel-form gains of the designed PID (K_PID,
    K_PID/T_N, K_PID T_V); ts [s]; instance_ki = ki ts and instance_kd = kd/ts are the per-sample
    gains ``arm_pid_init_f32`` expects in the instance's Ki, Kd fields; a0, a1, a2 [A/m]: what
    ``arm_pid_init_f32`` computes from the float32 instance gains (float32 values held as
    floats), the coefficients ``block`` and ``analysis`` use.
    """

    kp: float
    ki: float
    kd: float
    ts: float
    a0: float
    a1: float
    a2: float
    analysis: LoopAnalysis
    block: StateSpace

    @property
    def instance_ki(self) -> float:
        return self.ki * self.ts

    @property
    def instance_kd(self) -> float:
        return self.kd / self.ts

    @property
    def instance(self) -> tuple[np.float32, np.float32, np.float32]:
        """The instance's Kp, Ki, Kd fields as float32 (what the header prints)."""
        return np.float32(self.kp), np.float32(self.instance_ki), np.float32(self.instance_kd)


def arm_pid_init_f32(kp, ki, kd) -> tuple[np.float32, np.float32, np.float32]:
    """A0, A1, A2 as CMSIS-DSP ``arm_pid_init_f32`` computes them from the instance fields Kp,
    Ki, Kd (per-sample gains), every operation rounded to float32 in CMSIS's order:
    A0 = (Kp + Ki) + Kd, A1 = (-Kp) - (2.0f * Kd), A2 = Kd."""
    kp, ki, kd = np.float32(kp), np.float32(ki), np.float32(kd)
    return (kp + ki) + kd, (-kp) - (np.float32(2.0) * kd), kd


def arm_pid_f32(a0, a1, a2, errors, state=(0.0, 0.0, 0.0)) -> np.ndarray:
    """CMSIS-DSP ``arm_pid_f32`` over a sequence of errors, in float32 and CMSIS's order:
    out = ((A0 in + A1 state[0]) + A2 state[1]) + state[2], then state = (in, state[0], out).
    ``state`` = (e[n-1], e[n-2], y[n-1]) at the start (zeros after arm_pid_init_f32(S, 1));
    returns the outputs as float32 (the same bits as the C code without fused multiply-adds)."""
    a0, a1, a2 = np.float32(a0), np.float32(a1), np.float32(a2)
    s0, s1, s2 = (np.float32(v) for v in state)
    errors = np.asarray(errors, dtype=np.float32)
    out = np.empty(errors.shape, dtype=np.float32)
    for n, e in enumerate(errors):
        y = ((a0 * e + a1 * s0) + a2 * s1) + s2
        s1, s0, s2 = s0, e, y
        out[n] = y
    return out


def arm_pid_block(a0, a1, a2, ts, name="pid", out="i_ref") -> StateSpace:
    """arm_pid_f32 as a discrete block: states (y[n-1], e[n-1], e[n-2]), e = ref - meas,
    inputs (name.ref, name.meas), output ``out``."""
    b = np.array([a0, 1.0, 0.0])
    return ss([[1.0, a1, a2], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0]], np.column_stack([b, -b]),
              [[1.0, a1, a2]], [[a0, -a0]], ts, inputs=(f"{name}.ref", f"{name}.meas"), outputs=(out,))


def arm_pid(design) -> ArmPid:
    """The arm_pid variant of ``design``'s air-gap PID with the float32 coefficients
    arm_pid_init_f32 computes, analysed as run (loops.analyse)."""
    from levtune.loop.analysis import analyse
    from levtune.loop.assembly import as_run_model

    g = design.gains
    kp, ki, kd, ts = g.k_pid, g.k_pid / g.tn, g.k_pid * g.tv, g.gap_dt
    a0, a1, a2 = (float(v) for v in arm_pid_init_f32(kp, ki * ts, kd / ts))
    block = arm_pid_block(a0, a1, a2, ts)
    analysis = analyse(as_run_model(replace(design.loop_parts, law=block), name="as-run with arm_pid"))
    return ArmPid(kp, ki, kd, ts, a0, a1, a2, analysis, block)


def timer_arr(timer_clock: float, pwm_frequency: float) -> tuple[int, float]:
    """Auto-reload value of a centre-aligned (up-down) timer, ARR = f_clk / (2 f_pwm), rounded
    to the nearest integer; returns (ARR, the PWM frequency it gives [Hz])."""
    arr = int(round(timer_clock / (2.0 * pwm_frequency)))
    return arr, (timer_clock / (2.0 * arr) if arr > 0 else float("nan"))


# ---------------------------------------------------------------------------------------------
# TI C2000 DCL


@dataclass(frozen=True)
class DclController:
    """DCL_PI or DCL_PID values for one levtune block (see module docstring).

    kind: "DCL_PI" or "DCL_PID"; run: the DCL function they are meant for; fields: struct member
    -> value (gains, filter coefficients, limits); rk, yk: what to pass (C expressions of the
    step-function arguments, with the prefix's macros); offset: feed-forward to add to the DCL
    output; reason: why the block is not representable ('' when it is).
    """

    kind: str
    run: str
    form: str
    fields: dict
    rk: str
    yk: str
    offset_macro: str
    normalised: bool
    reason: str = ""


def dcl_pi(block) -> DclController:
    """DCL_PI (DCL_runPI_C3, parallel form) for a one-state PI block reading e only."""
    A, B, C, D = block.A, block.B, block.C, block.D
    if A.shape != (1, 1) or A[0, 0] != 1.0 or B.shape[1] != 1 or block.signals[0].minus is None:
        return DclController("DCL_PI", "DCL_runPI_C3", "parallel", {}, "", "", "", False,
                             "not a one-state PI on the error")
    ki = float(C[0, 0] * B[0, 0])
    kp = float(D[0, 0] - ki)
    lo, hi = block.outputs[0].clamp
    off = block.outputs[0].offset
    fields = {"Kp": kp, "Ki": ki, "Umax": hi - off, "Umin": lo - off, "Imax": hi - off, "Imin": lo - off}
    reason = "" if kp > 0 and ki >= 0 else f"DCL needs Kp > 0 and Ki >= 0 (Kp = {kp:.6g}, Ki = {ki:.6g})"
    sig = block.signals[0]
    return DclController("DCL_PI", "DCL_runPI_C3", "parallel", fields, sig.plus, sig.minus, "", False, reason)


def dcl_pid(block) -> DclController:
    """DCL_PID for an air-gap PID or PD block, sign-normalised (see module docstring):
    DCL_runPID_C2 (ideal form, derivative on the feedback, set-point weight Kr) for signals
    (e, y) - the PID with the derivative on the measurement, the CDM PD (Kr = k_ref/k_P, Ki = 0);
    DCL_runPID_C3 (parallel, derivative on the error) for a PID on e alone.

    C2 with rk = x0 - ref, yk = x0 - meas: u = -Kp Kr e + Kp (1 - Kr) y - Kp Ki sum(e)
    + Kp Kd c1 H(z) y, H = (1 - z^-1)/(1 + c2 z^-1); matched to the block's e path (feedthrough
    and integral) and y path (DC gain T_y(1) plus a zero-DC first-order part with pole -c2).
    """
    A, B, C, D, T = block.A, block.B, block.C, block.D, block.dt
    names = [s.name for s in block.signals]
    lo, hi = block.outputs[0].clamp
    off = block.outputs[0].offset
    limits = {"Umax": hi - off, "Umin": lo - off}
    on_measurement = names == ["e", "y"]
    run = "DCL_runPID_C2" if on_measurement else "DCL_runPID_C3"
    form = "ideal (series): Ki and Kd are multiplied by Kp" if on_measurement else "parallel"
    integ = [st for st, _ in block.integrators]
    filt = [i for i in range(block.n_states) if i not in integ]
    ok_shape = (names in (["e", "y"], ["e"]) and len(filt) == 1 and len(integ) <= 1
                and np.count_nonzero(A - np.diag(np.diag(A))) == 0 and all(A[i, i] == 1.0 for i in integ))
    if not ok_shape:
        return DclController("DCL_PID", run, form, {}, "", "", "", True,
                             "the gap controller is not a PID/PD with one derivative filter on (e, y)")
    f = filt[0]
    a = float(A[f, f])
    c2 = -a
    c1 = (1.0 + c2) / T
    ki_total = float(C[0, integ[0]] * B[integ[0], 0]) if integ else 0.0  # integral per sample on e
    if on_measurement:
        if B[f, 0] != 0 or (integ and B[integ[0], 1] != 0):
            return DclController("DCL_PID", run, form, {}, "", "", "", True, "derivative path mixes e and y")
        t_y1 = float(D[0, 1] + C[0, f] * B[f, 1] / (1.0 - a))  # DC gain of the y path
        kp = t_y1 - float(D[0, 0] - ki_total)
        fields = {"Kp": kp, "Ki": -ki_total / kp, "Kd": float(D[0, 1] - t_y1) / (kp * c1),
                  "Kr": -float(D[0, 0] - ki_total) / kp, "c1": c1, "c2": c2}
    else:
        kd_c1 = float(-C[0, f] * B[f, 0] / (1.0 - a))
        kp = float(D[0, 0] - ki_total - kd_c1)
        fields = {"Kp": -kp, "Ki": -ki_total, "Kd": -kd_c1 / c1, "Kr": 1.0, "c1": c1, "c2": c2}
    fields.update(limits)
    bad = [k for k in ("Kp", "Kd", "Kr") if not fields[k] > 0] + [k for k in ("Ki",) if fields[k] < 0]
    reason = (f"DCL needs non-negative gains (Kp, Kd, Kr > 0); {', '.join(bad)} come out "
              f"{', '.join(f'{fields[k]:.6g}' for k in bad)}") if bad else ""
    if not -1.0 < c2 < 1.0:
        reason = reason or f"derivative filter pole {a:.6g} outside (-1, 1)"
    return DclController("DCL_PID", run, form, fields, "X0 - gap_ref", "X0 - gap_meas", "I0", True, reason)


def dcl_units(dcl: DclController) -> dict[str, str]:
    """Units of the DCL fields, for the header's comments."""
    if dcl.kind == "DCL_PI":
        return {"Kp": "V/A", "Ki": "V/A per sample", "Umax": "V", "Umin": "V", "Imax": "V", "Imin": "V"}
    if dcl.run == "DCL_runPID_C2":
        return {"Kp": "A/m", "Ki": "per sample (times Kp)", "Kd": "s (times Kp c1)", "Kr": "-",
                "c1": "1/s", "c2": "-", "Umax": "A", "Umin": "A"}
    return {"Kp": "A/m", "Ki": "A/m per sample", "Kd": "A s/m (times c1)", "Kr": "-",
            "c1": "1/s", "c2": "-", "Umax": "A", "Umin": "A"}
