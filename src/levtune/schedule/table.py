"""The gain table: the config's closed-form design at every breakpoint of ``[schedule]``.

Each breakpoint g_k is an operating point of its own (``envelope.point.perturbed_config`` with a
gap set-point: the actuator linearised at g_k with the holding current there, the zero-current
loop off), and gets the design ``levtune design`` would give a config whose actuator.gap is g_k
and bias_current that holding current (``pipeline.parts.assemble``: same formulas, same keys).
Over the settled gap (``over = "settled-gap"``) g_k is where a zero-current loop settles under
the payload the magnets alone carry there: the design is that payload's, the coil at 0 A and
the zero-current loop on (``schedule.points``).

What the MCU interpolates is the discrete controller itself: the matrices of every block (the
current PI, the gap law) in one realisation, with each integrator's state kept in output units
(x' = c x where c is the state's weight in the output; c = 1 after), so that changing the
coefficients under a running integrator moves the output by nothing (bumpless). The blocks'
inputs keep one operating point for the whole table (the config's x0 and I_0: no measurement
offset moves with the schedule, hence no derivative kick), and each output carries a trim that
puts the block at rest at breakpoint k exactly where that point's own design rests
(``rest_trim``): the holding current, and R times it for the coil voltage.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from levtune.config import Config, required
from levtune.errors import ConfigError
from levtune.firmware import controllers
from levtune.firmware.reference import Block
from levtune.loop import assembly
from levtune.loop.assembly import LoopParts
from levtune.loop.lti import StateSpace
from levtune.pipeline.parts import DesignedParts, assemble
from levtune.schedule.points import breakpoint_gaps, own_gap, point_config, settled
from levtune.plant.operating_point import OperatingPoint


@dataclass(frozen=True)
class Exported:
    """What ``firmware.controllers.blocks`` reads of a design: enough to export one breakpoint's
    controllers without analysing its loop (``pipeline.run.design`` would, at ~60 ms a point)."""

    config: Config
    operating_point: OperatingPoint
    loop_parts: LoopParts
    gains: object
    zero_current: object = None
    kind: str = "paper-cascade"


@dataclass(frozen=True)
class Breakpoint:
    """One row of the table: the gap [m], its config and design, its loop with the gap law in the
    scheduled realisation (``LoopParts.law``), and its exported blocks in that realisation."""

    gap: float
    config: Config
    parts: DesignedParts
    loop: LoopParts
    blocks: dict[str, Block]


@dataclass(frozen=True)
class GainTable:
    """The breakpoints in increasing gap, and the operating point (x0 [m], I_0 [A]) the blocks'
    inputs are taken about (the config's own); tuned: with [tune], each breakpoint's tuned
    values (``schedule.tune.TunedPoint``), else empty (the closed-form design everywhere)."""

    points: tuple[Breakpoint, ...]
    x0: float
    i0: float
    tuned: tuple = ()

    @property
    def gaps(self) -> np.ndarray:
        return np.array([p.gap for p in self.points])


def integrator_scaling(law: StateSpace) -> np.ndarray:
    """The factor c_k of each state of a single-output discrete block: the state's weight
    C[0, k] for an accumulator (its row of A the unit row: x_k[n+1] = x_k[n] + ...), 1 for the
    others. Scaling x'_k = c_k x_k puts an integrator in output units (its C entry 1)."""
    n = law.A.shape[-1]
    factors = np.ones(n)
    for k in range(n):
        unit = np.zeros(n)
        unit[k] = 1.0
        if np.array_equal(law.A[k], unit) and law.C[0, k] != 0:
            factors[k] = law.C[0, k]
    return factors


def in_output_units(law: StateSpace) -> StateSpace:
    """``law`` in the scheduled realisation: x' = T x with T = diag(integrator_scaling): A' = T A
    T^-1, B' = T B, C' = C T^-1, D' = D (the same transfer function)."""
    t = integrator_scaling(law)
    if np.all(t == 1.0):
        return law
    return StateSpace(law.A * t[:, None] / t[None, :], law.B * t[:, None], law.C / t[None, :], law.D, law.dt,
                      law.inputs, law.outputs)


def gap_law(loop: LoopParts) -> StateSpace:
    """The cascade's discrete gap law (the oscillator PID or the CDM PD) at the gap-loop rate."""
    blocks, _, _ = assembly.gap_controller(replace(loop, law=None), loop.dt)
    return next(b for b in blocks if b.inputs[0].split(".")[0] in ("pid", "pd"))


def breakpoint(config: Config, gap: float, values: dict[str, float] | None = None) -> Breakpoint:
    """The design at one breakpoint (with ``values``: those config keys set, a tuned breakpoint),
    its gap law in the scheduled realisation."""
    cfg = point_config(config, gap)
    if values:
        from levtune.tuning.parameters import with_values

        cfg = with_values(cfg, values)
    try:
        parts = assemble(cfg)
    except ConfigError as exc:
        raise ConfigError(f"the breakpoint at {gap * 1e3:.4g} mm: {exc.message}", key="schedule.points") from None
    # a cascade's gap law in the scheduled realisation; the zero-power feedback is one block of
    # gains (k1, k2, k3, k_e) that its exported block is affine in
    loop = parts.loop if parts.kind == "zero-power" else replace(parts.loop, law=in_output_units(gap_law(parts.loop)))
    exported = Exported(cfg, parts.op, loop, parts.gains, kind=parts.kind)
    return Breakpoint(float(gap), cfg, parts, loop, controllers.blocks(exported))


def gain_table(config: Config) -> GainTable:
    """Every breakpoint of ``config.schedule`` designed (module docstring)."""
    a = config.actuator
    tuned: tuple = ()
    if config.tune is not None:
        from levtune.schedule.tune import tuned_points

        tuned = tuple(tuned_points(config))
        points = tuple(breakpoint(config, t.gap, t.values) for t in tuned)
    else:
        points = tuple(breakpoint(config, g) for g in breakpoint_gaps(config))
    i0 = a.bias_current if a.bias_current is not None else points[0].parts.op.bias_current
    # a zero-power loop runs where it settles, not at actuator.gap: its inputs about that gap
    x0 = own_gap(config) if settled(config) else float(a.gap)
    return GainTable(points, x0, float(i0), tuned)


def fixed_loop(config: Config) -> LoopParts:
    """The config's own design (at actuator.gap, without the zero-current loop; over the settled
    gap with it), the controller a schedule replaces: the fixed controller analysed over the
    same range."""
    update = {"schedule": None} if settled(config) else {"zero_current": None, "schedule": None}
    return assemble(config.model_copy(update=update)).loop


def current_gains(loop: LoopParts) -> tuple[float, float]:
    """(K_P [V/A], K_I [V/(A s)]) of the applied current PI: the discrete PI is affine in these
    two (``cascade.current_pi``: B = K_I T, D = K_P + K_I T/2 with Tustin, the state already in
    volts), so they are what a midpoint interpolates."""
    g = required(loop.cascade, "current_loop")
    return float(g.current_kp), float(g.current_kp / g.current_tn)


def interpolated_loop(lower: LoopParts, upper: LoopParts, w: float) -> LoopParts:
    """The controller at weight ``w`` between two breakpoints' loops (0: ``lower``, 1: ``upper``):
    every matrix of the gap law and the current PI's K_P, K_I taken a + w (b - a), the
    elementwise interpolation of the exported blocks' coefficients (``schedule.controller``).
    Its plant fields are ``lower``'s: the analysis puts the point's plant in
    (``loop.batch.with_plant``)."""
    if w == 0.0:
        return lower
    if w == 1.0:
        return upper
    if lower.kind == "zero-power":  # C and D of its block are linear in the gains, A and B fixed
        (a1, a2, a3), (b1, b2, b3) = required(lower.gain, "zero_power"), required(upper.gain, "zero_power")
        gain = (float(lerp(a1, b1, w)), float(lerp(a2, b2, w)), float(lerp(a3, b3, w)))
        return replace(lower, gain=gain, ke=lerp(required(lower.ke, "zero_power"), required(upper.ke, "zero_power"), w))
    a, b = required(lower.law, "gap_loop"), required(upper.law, "gap_loop")
    law = StateSpace(lerp(a.A, b.A, w), lerp(a.B, b.B, w), lerp(a.C, b.C, w), lerp(a.D, b.D, w), a.dt, a.inputs,
                     a.outputs)
    (kp_a, ki_a), (kp_b, ki_b) = current_gains(lower), current_gains(upper)
    kp, ki = lerp(kp_a, kp_b, w), lerp(ki_a, ki_b, w)
    cascade = required(lower.cascade, "current_loop")
    # the zero-current integrator (over the settled gap) is affine in K_r: its block's B = K_r T
    kr = lerp(lower.zero_current_gain, upper.zero_current_gain, w)
    return replace(lower, law=law, zero_current_gain=kr,
                   cascade=replace(cascade, current_kp=kp, current_tn=kp / ki, zero_current_gain=kr))


def lerp(a, b, w):
    """Linear interpolation a + w (b - a) [unit of a, b] in float64 (the analysis; the MCU's
    float32 form is ``schedule.controller.interpolate``); elementwise on arrays."""
    return a + w * (b - a)


def gain_columns(point: Breakpoint) -> dict[str, tuple[float, str]]:
    """The gains of one breakpoint as the report shows them, {name: (value, unit)}: the holding
    current (the trim), the gap law's gains (paper 000 Eq. 37's K_PID, T_N, T_V, or thesis
    Eq. 3.2's k_P, k_D, tau_D, k_ref) and the applied current PI (K_P, T_N)."""
    parts = point.parts
    out: dict[str, tuple[float, str]] = {"I_0": (parts.op.bias_current, "A")}
    if parts.gap is not None and parts.gap.pid is not None and parts.gains is not None:
        g = parts.gains
        out.update(K_PID=(g.k_pid, "A/m"), T_N=(g.tn, "s"), T_V=(g.tv, "s"))
    elif parts.gap is not None and parts.gap.pd is not None:
        pd = parts.gap.pd
        out.update(k_P=(pd.k_p, "A/m"), k_D=(pd.k_d, "A s/m"), tau_D=(pd.tau_d, "s"), k_ref=(pd.k_ref, "A/m"))
    if parts.gains is not None:
        out.update({"current K_P": (parts.gains.current_kp, "V/A"), "current T_N": (parts.gains.current_tn, "s")})
    if parts.zp is not None:  # thesis Eqs. 5.6-5.9
        k1, k2, k3 = parts.zp.k
        out.update(k1=(k1, "V/m"), k2=(k2, "V s/m"), k3=(k3, "V/A"), k_e=(parts.zp.ke, "V/(A s)"))
    return out
