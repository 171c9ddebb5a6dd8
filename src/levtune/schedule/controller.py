"""The scheduled controller as the MCU runs it: every block's coefficients tabulated over the
breakpoints in float32 and interpolated at each gap-loop sample.

Per block (``table.Breakpoint.blocks``, the exported blocks of each breakpoint's design) the
table holds the float32 matrices A_k, B_k, C_k, D_k (integrators in output units, see
``table``), the float32 trim of each output t_k (``rest_trim``) and the breakpoint gaps g_k.
At every gap-loop sample the scheduling variable sigma (the gap reference, or the measured gap
through the filter s[n] = s[n-1] + a (gap_meas - s[n-1]), a = 1 - e^(-T/filter_tau)) selects the
interval k (g_k <= sigma < g_(k+1), sigma held to the table's ends outside it) and the weight
w = (sigma - g_k) * (1 / (g_(k+1) - g_k)), and every coefficient is c = c_k + w * (c_(k+1) - c_k)
in float32, the difference taken in float32 from the stored values; "nearest" takes c_k or
c_(k+1), whichever breakpoint is nearer (w >= 1/2: the upper). The blocks sampled faster (the
current PI) use the coefficients of the last gap-loop sample. Each output is then
trim + C x + D s, summed left to right as ``firmware.reference.plan`` orders it (states, then
signals), clamped, with conditional integration of the integrators.

Over the settled gap the zero-current integrator has the same coefficients at every breakpoint
(``held_block``): it runs unscheduled, ``firmware.reference.Controller`` as the unscheduled
header's step function, the same float32 numbers as the interpolation of equal values.

Bumpless: an integrator's state is the output it contributes (C = 1), so a change of its
coefficients under a running integrator moves nothing but the proportional and derivative
terms, which vanish at rest; the inputs keep one operating point for the whole table (no
measurement offset moves with sigma: no derivative kick on a staircase).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from levtune.firmware.reference import Block, Controller, Signal, clamp, conditional_integration
from levtune.schedule.table import GainTable
from levtune.simulation.start import Start

f32 = np.float32
CURRENT_SIGNALS = ("i_meas", "i_ref", "i_applied")
"""Block inputs in amperes: their operating-point offset is the table's I_0."""
GAP_SIGNALS = ("gap_meas", "gap_ref", "gap_est")
"""Block inputs in metres: their operating-point offset is the table's x0."""


@dataclass(frozen=True)
class ScheduledBlock:
    """One block over the breakpoints: ``block`` (breakpoint 0's, for its arguments, outputs,
    clamps and integrators) with the table's input offsets, and per breakpoint (first axis) the
    float64 matrices and trims (the analysis's) and their float32 values (the MCU's)."""

    block: Block
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    trim: np.ndarray

    def coefficients32(self) -> dict[str, np.ndarray]:
        """The float32 tables the MCU stores: A, B, C, D (K, ...) and trim (K, outputs)."""
        return {name: getattr(self, name).astype(np.float32) for name in ("A", "B", "C", "D", "trim")}


@dataclass(frozen=True)
class Schedule:
    """The scheduled controller: breakpoints g_k [m] (float64 and float32), the blocks in the order
    the loop runs them, interpolation ("linear" or "nearest"), the scheduling variable
    ("set-point" or "measured") and the measured gap's filter coefficient a (float32, 1 without
    a filter)."""

    gaps: np.ndarray
    blocks: dict[str, ScheduledBlock]
    interpolation: str
    variable: str
    filter_coefficient: np.float32

    @property
    def gaps32(self) -> np.ndarray:
        return self.gaps.astype(np.float32)

    @property
    def inverse_spans32(self) -> np.ndarray:
        """1 / (g_(k+1) - g_k) in float32, from the float32 breakpoints (the MCU's table)."""
        g = self.gaps32
        return (f32(1.0) / (g[1:] - g[:-1])).astype(np.float32)


def rest_trim(block: Block, own: Block, offsets: dict[str, float]) -> np.ndarray:
    """The output trims of ``block`` (the matrices of breakpoint k, inputs about the table's
    operating point ``offsets`` = {signal name: offset}) that make it rest where ``own`` (the
    same breakpoint's block about its own operating point) rests: at rest every input of ``own``
    minus its offset is 0, so the inputs here are s = own offset - table offset (0 for an error
    e = ref - meas), the states solve (I - A) x = B s (least squares: an integrator, fed by the
    error only, has any value and takes 0), and trim = own output offset - (C x + D s)."""
    s = np.array([0.0 if sig.minus is not None else own_sig.offset - offsets[sig.name]
                  for sig, own_sig in zip(block.signals, own.signals)])
    n = block.n_states
    x = np.linalg.lstsq(np.eye(n) - block.A, block.B @ s, rcond=None)[0] if n else np.zeros(0)
    rest = (block.C @ x if n else 0.0) + block.D @ s
    return np.array([o.offset for o in own.outputs]) - rest


def _scaled(block: Block) -> Block:
    """``block`` with each integrator's state in output units (x' = c x, c its C entry)."""
    t = np.ones(block.n_states)
    for state, output in block.integrators:
        if block.C[output, state] != 0:
            t[state] = block.C[output, state]
    if np.all(t == 1.0):
        return block
    return replace(block, A=block.A * t[:, None] / t[None, :], B=block.B * t[:, None], C=block.C / t[None, :])


def _zero_current_about(block: Block, table: GainTable) -> Block:
    """The zero-current integrator (paper 000 Fig. 5) as the table runs it: it drives the absolute
    coil current to 0 A (its input keeps no offset), and its correction of the gap reference is
    clamped so that the table's reference x0 plus the correction stays inside actuator.gap_range
    (each breakpoint's own block clamps about its own gap)."""
    low, high = table.points[0].config.actuator.gap_range
    outputs = tuple(replace(o, clamp=(low - table.x0, high - table.x0)) for o in block.outputs)
    return replace(block, outputs=outputs)


def _about(block: Block, x0: float, i0: float) -> Block:
    """``block`` with its inputs' offsets at the table's operating point: a measured current
    about I_0 [A], a gap about x0 [m]; errors (ref - meas) and velocities as they are."""
    def moved(s: Signal) -> Signal:
        if s.minus is not None:
            return s
        if s.plus in CURRENT_SIGNALS:
            return replace(s, offset=i0)
        if s.plus in GAP_SIGNALS:
            return replace(s, offset=x0)
        return s

    return replace(block, signals=tuple(moved(s) for s in block.signals))


def schedule(table: GainTable, interpolation: str = "linear", variable: str = "set-point",
             filter_tau: float | None = None, trim: bool = True) -> Schedule:
    """The scheduled controller of ``table`` (module docstring); ``trim`` False holds every trim at
    its (linear) value at the table's x0, so that the gains alone are scheduled."""
    names = list(table.points[0].blocks)
    blocks = {}
    for name in names:
        own = [p.blocks[name] for p in table.points]
        if name == "zero_current":  # over the settled gap: its input is the absolute current
            scaled = [_zero_current_about(_scaled(b), table) for b in own]
        else:
            scaled = [_about(_scaled(b), table.x0, table.i0) for b in own]
        offsets = {s.name: s.offset for s in scaled[0].signals}
        shapes = {tuple(getattr(b, m).shape for m in "ABCD") for b in scaled}
        if len(shapes) > 1:
            raise ValueError(f"the {name} block changes its structure over the breakpoints")
        trims = np.array([rest_trim(b, o, offsets) for b, o in zip(scaled, own)])
        first = replace(scaled[0], outputs=tuple(replace(o, offset=0.0) for o in scaled[0].outputs))
        A, B, C, D = (np.stack([getattr(b, m) for b in scaled]) + 0.0 for m in "ABCD")  # + 0.0: no -0.0
        blocks[name] = ScheduledBlock(first, A, B, C, D, trims)
    dt = table.points[0].loop.dt
    a = f32(1.0) if filter_tau is None else f32(-math.expm1(-dt / filter_tau))
    out = Schedule(table.gaps, blocks, interpolation, variable, a)
    if trim:
        return out
    held = {name: replace(b, trim=np.broadcast_to(_linear_at(out.gaps, b.trim, table.x0), b.trim.shape).copy())
            for name, b in blocks.items()}
    return replace(out, blocks=held)


def _linear_at(gaps: np.ndarray, values: np.ndarray, x: float) -> np.ndarray:
    """``values`` (K, n) linearly interpolated at ``x`` [m] (held at the ends)."""
    return np.array([np.interp(x, gaps, values[:, j]) for j in range(values.shape[1])])


def interval(sched: Schedule, sigma) -> tuple[int, np.float32]:
    """(k, w) for the float32 scheduling variable ``sigma``: the interval and the float32 weight
    (module docstring); outside the table the end breakpoint (w 0 at the first, 1 at the last)."""
    g = sched.gaps32
    sigma = f32(sigma)
    last = g.size - 2
    if not sigma > g[0]:
        return 0, f32(0.0)
    if not sigma < g[-1]:
        return last, f32(1.0)
    k = min(int(np.searchsorted(g, sigma, side="right")) - 1, last)
    w = f32((sigma - g[k]) * sched.inverse_spans32[k])
    w = min(max(w, f32(0.0)), f32(1.0))
    if sched.interpolation == "nearest":
        w = f32(1.0) if w >= f32(0.5) else f32(0.0)
    return k, f32(w)


def interpolate(table32: np.ndarray, k: int, w: np.float32, nearest: bool = False) -> np.ndarray:
    """Float32 coefficients between breakpoints k and k + 1: c_k + w (c_(k+1) - c_k), each
    operation in float32 ("nearest": c_k or c_(k+1) themselves)."""
    lower, upper = table32[k], table32[k + 1]
    if nearest:
        return upper if w == f32(1.0) else lower
    return (lower + w * (upper - lower)).astype(np.float32)


HELD = ("zero_current",)
"""Blocks run unscheduled where the table holds them fixed (``held_block``)."""


def held_block(sched: Schedule, name: str) -> Block | None:
    """Block ``name`` as the unscheduled header runs it (``firmware.reference.Controller``, no
    lookup) when the table holds it fixed: the zero-current integrator over the settled gap,
    whose K_r, clamp and zero trim are the same at every breakpoint (the config's, unless [tune]
    moves them); None for any other block, or where its float32 coefficients move."""
    if name not in HELD:
        return None
    sb = sched.blocks[name]
    table = sb.coefficients32()
    if any(np.any(t != t[0]) for t in table.values()) or np.any(table["trim"] != 0):
        return None
    return sb.block


def frozen_block(sched: Schedule, name: str, sigma: float) -> Block:
    """Block ``name`` frozen at the float64 gap ``sigma`` [m] (float64 interpolation of the
    analysis, its trims as output offsets): what ``simulation.start`` puts at rest."""
    sb = sched.blocks[name]
    g = sched.gaps
    k = int(np.clip(np.searchsorted(g, sigma, side="right") - 1, 0, g.size - 2))
    w = float(np.clip((sigma - g[k]) / (g[k + 1] - g[k]), 0.0, 1.0))
    if sched.interpolation == "nearest":
        w = 1.0 if w >= 0.5 else 0.0
    value = {m: getattr(sb, m)[k] + w * (getattr(sb, m)[k + 1] - getattr(sb, m)[k]) for m in ("A", "B", "C", "D", "trim")}
    outputs = tuple(replace(o, offset=float(t)) for o, t in zip(sb.block.outputs, value["trim"]))
    return replace(sb.block, A=value["A"], B=value["B"], C=value["C"], D=value["D"], outputs=outputs)


class Scheduler:
    """The scheduling variable and the current coefficients of every block, updated at each
    gap-loop sample (the gap block's ``sample`` calls :meth:`update`; ``levtune trace`` gives
    the variable itself, :meth:`at`)."""

    def __init__(self, sched: Schedule, start_gap: float):
        self.sched = sched
        self.tables = {name: b.coefficients32() for name, b in sched.blocks.items()}
        self.at(f32(start_gap))

    def update(self, gap_ref, gap_meas) -> None:
        """The variable of this gap sample: the reference, or the filter's next value
        s = s + a (gap_meas - s) in float32."""
        s = self.sched
        if s.variable == "measured":
            self.at(f32(self.sigma + s.filter_coefficient * (f32(gap_meas) - self.sigma)))
        else:
            self.at(f32(gap_ref))

    def at(self, sigma) -> None:
        """The coefficients at the float32 variable ``sigma`` (``interval``, ``interpolate``)."""
        self.sigma = f32(sigma)
        k, w = interval(self.sched, self.sigma)
        nearest = self.sched.interpolation == "nearest"
        self.k, self.w = k, w
        self.values = {name: {m: interpolate(t[m], k, w, nearest) for m in t} for name, t in self.tables.items()}


class ScheduledController:
    """One scheduled block in float32 (``firmware.reference.Controller``'s evaluation with the
    coefficients of the ``Scheduler``); the gap block updates the scheduler first."""

    def __init__(self, sched: Schedule, name: str, scheduler: Scheduler, states=None):
        self.name, self.scheduler = name, scheduler
        block = sched.blocks[name].block
        self.block = block
        self.arg_names = block.arg_names
        index = {a: i for i, a in enumerate(block.arg_names)}
        self._signals = [(index[s.plus], None if s.minus is None else index[s.minus], f32(s.offset))
                         for s in block.signals]
        self._clamps = [None if o.clamp is None else (f32(o.clamp[0]), f32(o.clamp[1])) for o in block.outputs]
        t = sched.blocks[name]
        used = {m: np.any(getattr(t, m) != 0, axis=0) for m in "ABCD"}
        self._out_terms = [_terms(used["C"][i], used["D"][i]) for i in range(len(block.outputs))]
        self._state_terms = [_terms(used["A"][i], used["B"][i]) for i in range(block.n_states)]
        freeze = []
        for state, output in block.integrators:
            signs = set(np.sign(t.C[:, output, state]).tolist())
            if len(signs) == 1 and signs != {0.0} and block.outputs[output].clamp is not None:
                freeze.append((state, output, int(signs.pop())))
        self._freeze = tuple(freeze)
        self.reset(states)

    def reset(self, states=None) -> None:
        self.x = [f32(0.0)] * self.block.n_states if states is None else [f32(v) for v in states]

    def sample(self, *args) -> tuple[list, bool]:
        """One sample: absolute arguments -> (outputs, whether one was clamped); the gap block
        updates the scheduling variable first."""
        values = [f32(a) for a in args]
        if self.name == "gap":
            self.scheduler.update(values[0], values[1])
        elif self.name == "state_feedback":  # the zero-power loop: (gap_meas, i_meas), no reference
            self.scheduler.update(None, values[0])
        return self.evaluate(values)

    def sample_at(self, sigma, *args) -> tuple[list, bool]:
        """One sample with the scheduling variable given (``levtune trace``: the value the firmware
        passes to the schedule lookup)."""
        self.scheduler.at(sigma)
        return self.evaluate([f32(a) for a in args])

    def evaluate(self, values: list) -> tuple[list, bool]:
        """The block's difference equations with the scheduler's current coefficients."""
        c = self.scheduler.values[self.name]
        s = []
        for plus, minus, offset in self._signals:
            s.append(values[plus] - values[minus] if minus is not None else
                     (values[plus] - offset if offset != 0 else values[plus]))
        x = self.x
        y, saturation = [], []
        for i, (states, signals) in enumerate(self._out_terms):
            v = _sum(c["C"][i], c["D"][i], states, signals, x, s)
            v = v + c["trim"][i]
            v, sat = clamp(v, self._clamps[i])
            y.append(v)
            saturation.append(sat)
        nxt = [_sum(c["A"][i], c["B"][i], states, signals, x, s) for i, (states, signals) in enumerate(self._state_terms)]
        self.x = conditional_integration(self._freeze, nxt, x, saturation)
        return y, any(saturation)


def _terms(state_used: np.ndarray, signal_used: np.ndarray) -> tuple[tuple[int, ...], tuple[int, ...]]:
    return tuple(int(k) for k in np.flatnonzero(state_used)), tuple(int(j) for j in np.flatnonzero(signal_used))


def _sum(state_row, signal_row, states, signals, x, s):
    """A row summed left to right in float32: states, then signals (``reference.Plan``)."""
    total = None
    for k in states:
        product = state_row[k] * x[k]
        total = product if total is None else total + product
    for j in signals:
        product = signal_row[j] * s[j]
        total = product if total is None else total + product
    return f32(0.0) if total is None else total


def controllers(sched: Schedule, start_gap: float, start_current: float,
                resistance: float) -> tuple[dict[str, ScheduledController | Controller], Start]:
    """The scheduled controllers at rest with the carrier at ``start_gap`` [m] and the coil at
    ``start_current`` [A] (``simulation.start``'s rule: every state at the fixed point of its
    difference equation, each integrator where its output holds the rest; the coil's voltage
    R i), with their Start (states, command, voltage). A ``held_block`` runs unscheduled
    (``firmware.reference.Controller``), as the header prints it."""
    from levtune.simulation.start import at_rest_states

    scheduler = Scheduler(sched, start_gap)
    args = {"gap_meas": start_gap, "i_meas": start_current, "gap_ref": start_gap, "i_ref": start_current,
            "i_applied": start_current}
    held = {"current": {"v": resistance * start_current}, "gap": {"i_ref": start_current},
            "state_feedback": {"v": resistance * start_current}}
    out: dict[str, ScheduledController | Controller] = {}
    states = {}
    for name in sched.blocks:
        block = frozen_block(sched, name, start_gap)
        signals = np.array([args[sig.plus] - (args[sig.minus] if sig.minus is not None else sig.offset)
                            for sig in block.signals])
        deviations = {o.name: held.get(name, {}).get(o.name, 0.0) - o.offset for o in block.outputs
                      if o.name in held.get(name, {})}
        x = (np.asarray(at_rest_states(block, signals, deviations), dtype=float) + 0.0).astype(np.float32)
        states[name] = x
        fixed = held_block(sched, name)
        if fixed is None:
            out[name] = ScheduledController(sched, name, scheduler, x)
        else:
            out[name] = Controller(fixed)
            out[name].reset(x)
    return out, Start(states, f32(start_current), f32(resistance * start_current))




SIGMA = ("sigma", "m")
"""The extra input column of a scheduled block's trace: the value passed to the lookup."""


def trace_block(sched: Schedule, name: str) -> Block:
    """Block ``name`` as ``levtune trace`` reads it: its arguments and the scheduling variable
    (a ``held_block``: its arguments only, as the unscheduled trace)."""
    held = held_block(sched, name)
    if held is not None:
        return held
    block = sched.blocks[name].block
    return replace(block, args=block.args + (SIGMA,))


def trace(sched: Schedule, name: str, columns: dict[str, np.ndarray], dc_link: float | None = None,
          states=None) -> dict[str, np.ndarray]:
    """The scheduled block ``name`` on input columns (its arguments and ``sigma``), from zero
    states (the header's init) or ``states``: the output columns in float32 (the current loop's
    with its duty cycle, as ``firmware.reference.trace``)."""
    from levtune.firmware.reference import duty_from_voltage

    held = held_block(sched, name)
    if held is not None:
        from levtune.firmware import reference

        return reference.trace(held, columns, states=states)
    block = sched.blocks[name].block
    data = [np.asarray(columns[a], dtype=np.float32) for a in block.arg_names]
    sigma = np.asarray(columns[SIGMA[0]], dtype=np.float32)
    scheduler = Scheduler(sched, float(sigma[0]) if sigma.size else float(sched.gaps[0]))
    ctrl = ScheduledController(sched, name, scheduler, states)
    out = np.empty((sigma.size, len(block.outputs)), dtype=np.float32)
    for n in range(sigma.size):
        out[n] = ctrl.sample_at(sigma[n], *(d[n] for d in data))[0]
    result = {o.name: out[:, i] for i, o in enumerate(block.outputs)}
    if name == "current" and dc_link is not None:
        result["duty"] = duty_from_voltage(out[:, 0], dc_link)
    return result
