"""The scheduled controller in fixed point (``[export] fixed`` / ``--fixed q15|q31`` with
[schedule]): the gain table as integers and the interpolation in integer arithmetic, and
:class:`IntScheduledController`, the exact Python reference of the integer C (``levtune trace``).

Scalings are those of the unscheduled fixed-point header (``firmware.fixedpoint``): every
signal an integer q with value = q 2^E (one exponent per unit, ``config_exponents``), every
state an int32 with its own exponent, every coefficient an integer multiplier over a power of
two. Here one coefficient has a multiplier M_k at every breakpoint and one shift F for the whole
table (the largest at which every |M_k| fits the multiplier: 16 bits for q15, 32 for q31), so a
term is rshift_round(M * v, F) in int64 with M interpolated between breakpoints; the trims are
int32 tables in the output's format. A state's exponent covers its bound at every breakpoint
(``fixedpoint.state_bounds`` of each breakpoint's block); the integrators stay in output units
(bumpless, as in float32: ``schedule.controller``).

The lookup: the scheduling variable sigma is an integer in the gap format (E of "m"), the
breakpoints g_k are rounded to it, and the interpolation fraction w is Q30 (w_q = w 2^30, 0 to
2^30): w_q = rshift_round((sigma - g_k) R_k, S), R_k = round(2^(30 + S) / (g_(k+1) - g_k)) one
int32 reciprocal per interval with one shift S for the table, clamped to [0, 2^30]; "nearest"
takes 2^30 for w_q >= 2^29, else 0. A coefficient is then M = M_k + rshift_round(w_q (M_(k+1) -
M_k), 30) (products in int64, rounded half away from zero; M stays between M_k and M_(k+1)).
The measured variable's filter keeps its state z in int32 with G guard bits (value z 2^(E - G),
G = 15 for q15, 0 for q31): z = z + rshift_round(A (gap_meas 2^G - z), 30), A = round(a 2^30),
sigma = rshift_round(z, G).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from levtune.errors import ConfigError
from levtune.firmware import reference
from levtune.firmware.fixedpoint import (
    FORMATS,
    STATE_BITS,
    QScaling,
    config_exponents,
    exponent_for,
    format_bits,
    multipliers,
    rshift_round,
    saturate,
    signal_scaling,
    state_bounds,
    to_q,
)
from levtune.schedule.controller import Schedule, ScheduledBlock

FRACTION_BITS = 30
"""The interpolation fraction w is Q30: w_q = w 2^30."""
ONE = 1 << FRACTION_BITS
FILTER_BITS = 30
"""The measured gap's filter coefficient a is Q30: A = round(a 2^30)."""
GUARD_BITS = {"q15": 15, "q31": 0}
"""Fraction bits of the filter state z below the gap's LSB (z fits int32 either way)."""


@dataclass(frozen=True)
class QTable:
    """One coefficient over the breakpoints: multipliers M_k, one shift F, the variable it
    multiplies (("x", i) or ("s", j)) and the exact values in integer units (a_k 2^(E_source -
    E_dest)). ``constant``: the same M at every breakpoint (the C uses it as it is)."""

    multipliers: tuple[int, ...]
    shift: int
    variable: tuple[str, int]
    scaled: tuple[float, ...]

    @property
    def constant(self) -> bool:
        return len(set(self.multipliers)) == 1

    @property
    def identity(self) -> bool:
        return self.constant and self.multipliers[0] == 1 and self.shift == 0

    @property
    def relative_error(self) -> float:
        """The largest |M_k / 2^F - a_k| / |a_k| over the breakpoints where a_k is not 0."""
        return max([abs(m / 2.0 ** self.shift - s) / abs(s) for m, s in zip(self.multipliers, self.scaled) if s]
                   or [0.0])


@dataclass(frozen=True)
class QScheduledBlock(QScaling):
    """One scheduled block in fixed point (module docstring): the formats (``QScaling``), the
    output clamps in integer units, the trims and the coefficient tables."""

    output_clamp: tuple[tuple[int, int] | None, ...]
    trims: tuple[tuple[int, ...], ...]
    """Per output, its trim at every breakpoint in the output's format."""
    outputs: tuple[tuple[QTable, ...], ...]
    states: tuple[tuple[QTable, ...], ...]
    freeze: tuple[tuple[int, int, int], ...]

    @property
    def max_relative_coefficient_error(self) -> float:
        return max([t.relative_error for rows in (self.outputs, self.states) for r in rows for t in r] or [0.0])


@dataclass(frozen=True)
class QSchedule:
    """The scheduled controller in fixed point: the format, the exponents per unit, the
    breakpoints in the gap format, the reciprocal spans R_k with their shift S, interpolation and
    variable, the filter's A (0 without a filter) and the blocks in the order the loop runs them."""

    fmt: str
    exponents: dict[str, int]
    gaps: tuple[int, ...]
    inverse_spans: tuple[int, ...]
    inverse_shift: int
    interpolation: str
    variable: str
    filter_coefficient: int
    blocks: dict[str, QScheduledBlock]

    @property
    def gap_exp(self) -> int:
        return self.exponents["m"]

    @property
    def guard_bits(self) -> int:
        return GUARD_BITS[self.fmt]


def quantise(sched: Schedule, config, fmt: str) -> QSchedule:
    """``sched`` in ``fmt`` with the scalings of ``config`` (module docstring); ConfigError naming
    export.fixed (--fixed when the format is not the config's) where the table does not fit it."""
    key = "export.fixed" if config.export is not None and config.export.fixed == fmt else "--fixed"
    sig_bits, _ = format_bits(fmt)
    exps = config_exponents(config, fmt)
    e = exps["m"]
    gaps = tuple(to_q(float(g), e) for g in sched.gaps)
    if any(abs(g) > (1 << (sig_bits - 1)) - 1 for g in gaps) or any(b <= a for a, b in zip(gaps, gaps[1:])):
        raise ConfigError(f"fixed point {fmt}: the breakpoints do not stay apart in the gap format (1 LSB = "
                          f"{2.0 ** e:.3g} m); use fewer points or q31", key=key)
    spans = [b - a for a, b in zip(gaps, gaps[1:])]
    shift = _reciprocal_shift(min(spans), key)
    inverse = tuple(int(round(2.0 ** (FRACTION_BITS + shift) / d)) for d in spans)
    a = 0 if sched.variable != "measured" else int(round(float(sched.filter_coefficient) * 2.0 ** FILTER_BITS))
    if sched.variable == "measured" and a == 0:
        raise ConfigError(f"fixed point: filter coefficient a = {float(sched.filter_coefficient):.3g} is 0 in "
                          f"Q{FILTER_BITS} (the filter would never move); shorten filter_tau",
                          key="schedule.filter_tau")
    blocks = {name: quantise_block(sb, fmt, exps, key) for name, sb in sched.blocks.items()}
    return QSchedule(fmt, exps, gaps, inverse, shift, sched.interpolation, sched.variable, a, blocks)


def _reciprocal_shift(smallest_span: int, key: str) -> int:
    """The largest S <= 32 at which round(2^(30 + S) / span) fits int32 for every span."""
    for s in range(32, -1, -1):
        if round(2.0 ** (FRACTION_BITS + s) / smallest_span) <= 2 ** 31 - 1:
            return s
    raise ConfigError("fixed point: the breakpoints are too close for the interpolation's reciprocal", key=key)


def _at(sb: ScheduledBlock, k: int) -> reference.Block:
    """Breakpoint k's block (its matrices, its trims as output offsets)."""
    outputs = tuple(replace(o, offset=float(t)) for o, t in zip(sb.block.outputs, sb.trim[k]))
    return replace(sb.block, A=sb.A[k], B=sb.B[k], C=sb.C[k], D=sb.D[k], outputs=outputs)


def quantise_block(sb: ScheduledBlock, fmt: str, exponents: dict[str, int], key: str = "--fixed") -> QScheduledBlock:
    block = sb.block
    _, mult_bits = format_bits(fmt)
    arg_exp, signal_exp, signal_offset, signal_fs = signal_scaling(block, fmt, exponents)
    bounds = np.max([state_bounds(_at(sb, k), signal_fs) for k in range(sb.A.shape[0])], axis=0) \
        if block.n_states else np.zeros(0)
    state_exp = tuple(exponent_for(float(b), STATE_BITS) for b in bounds)
    output_exp = tuple(exponents[o.unit] for o in block.outputs)

    def row(Cm, Dm, i, dest, tag):
        tables = [_table(Cm[:, i, k], state_exp[k], dest, ("x", k), mult_bits, f"{tag}[{i}][x{k}]")
                  for k in range(block.n_states) if np.any(Cm[:, i, k] != 0)]
        tables += [_table(Dm[:, i, j], signal_exp[j], dest, ("s", j), mult_bits,
                          f"{tag}[{i}][{block.signals[j].name}]")
                   for j in range(len(block.signals)) if np.any(Dm[:, i, j] != 0)]
        return tuple(tables)

    outputs = tuple(row(sb.C, sb.D, i, output_exp[i], f"{block.name} C/D") for i in range(len(block.outputs)))
    states = tuple(row(sb.A, sb.B, i, state_exp[i], f"{block.name} A/B") for i in range(block.n_states))
    clamps = tuple(None if o.clamp is None else (to_q(o.clamp[0], e), to_q(o.clamp[1], e))
                   for o, e in zip(block.outputs, output_exp))
    trims = tuple(tuple(to_q(float(t), e) for t in sb.trim[:, i]) for i, e in enumerate(output_exp))
    for o, t in zip(block.outputs, trims):
        if max(abs(v) for v in t) > 2 ** 31 - 1:
            raise ConfigError(f"fixed point: the {block.name} trim of {o.name} does not fit int32", key=key)
    freeze = []
    for state, output in block.integrators:
        signs = set(np.sign(sb.C[:, output, state]).tolist())
        if len(signs) == 1 and signs != {0.0} and block.outputs[output].clamp is not None:
            freeze.append((state, output, int(signs.pop())))
    return QScheduledBlock(block, fmt, arg_exp, tuple(signal_exp), tuple(signal_offset), state_exp,
                           tuple(float(b) for b in bounds), output_exp, clamps, trims, outputs, states, tuple(freeze))


def _table(values: np.ndarray, source_exp: int, dest_exp: int, variable, mult_bits: int, what: str) -> QTable:
    scaled = tuple(float(v) * 2.0 ** (source_exp - dest_exp) for v in values)
    ms, shift = multipliers(scaled, [float(v) for v in values], mult_bits, what)
    return QTable(ms, shift, variable, scaled)


# ---------------------------------------------------------------------------------------------
# Python reference of the integer C


def interval(qs: QSchedule, sigma: int) -> tuple[int, int]:
    """(k, w_q) of the integer scheduling variable ``sigma`` (the C lookup, step for step)."""
    g, last = qs.gaps, len(qs.gaps) - 2
    if not sigma > g[0]:
        return 0, 0
    if not sigma < g[-1]:
        return last, ONE
    k = last
    while k > 0 and g[k] > sigma:
        k -= 1
    w = rshift_round((sigma - g[k]) * qs.inverse_spans[k], qs.inverse_shift)
    w = min(max(w, 0), ONE)
    if qs.interpolation == "nearest":
        w = ONE if w >= ONE // 2 else 0
    return k, w


def coefficient(values: tuple[int, ...], k: int, w: int, nearest: bool) -> int:
    """One table between breakpoints k and k + 1 at the Q30 fraction ``w``."""
    if nearest:
        return values[k + 1] if w == ONE else values[k]
    return values[k] + rshift_round(w * (values[k + 1] - values[k]), FRACTION_BITS)


class IntScheduler:
    """The integer scheduling variable and its (k, w_q), updated at each gap-loop sample (the
    measured variable through the filter, its state z)."""

    def __init__(self, qs: QSchedule, start_sigma: int):
        self.qs = qs
        self.z = int(start_sigma) << qs.guard_bits
        self.at(int(start_sigma))

    def update(self, gap_ref: int, gap_meas: int) -> None:
        qs = self.qs
        if qs.variable == "measured":
            g = qs.guard_bits
            self.z = saturate(self.z + rshift_round(qs.filter_coefficient * ((gap_meas << g) - self.z), FILTER_BITS),
                              STATE_BITS)
            self.at(saturate(rshift_round(self.z, g), FORMATS[qs.fmt][0]))
        else:
            self.at(gap_ref)

    def at(self, sigma: int) -> None:
        self.sigma = int(sigma)
        self.k, self.w = interval(self.qs, self.sigma)


class IntScheduledController:
    """One scheduled block in exact integer arithmetic, as the emitted C computes it; the gap
    block updates the scheduler first (``sample``), or the variable is given (``sample_at``)."""

    def __init__(self, qs: QSchedule, name: str, scheduler: IntScheduler, states=None):
        self.q = qs.blocks[name]
        self.name, self.scheduler = name, scheduler
        self.nearest = qs.interpolation == "nearest"
        self.sig_bits = FORMATS[qs.fmt][0]
        self.index = {a: i for i, a in enumerate(self.q.block.arg_names)}
        self.reset(states)

    def reset(self, states=None) -> None:
        self.x = [0] * self.q.block.n_states if states is None else [int(v) for v in states]

    def sample(self, *args: int) -> list[int]:
        if self.name == "gap":
            self.scheduler.update(int(args[0]), int(args[1]))
        return self.evaluate([int(a) for a in args])

    def sample_at(self, sigma: int, *args: int) -> list[int]:
        self.scheduler.at(int(sigma))
        return self.evaluate([int(a) for a in args])

    def evaluate(self, args: list[int]) -> list[int]:
        q, b = self.q, self.q.block
        k, w = self.scheduler.k, self.scheduler.w
        s = []
        for sig, off in zip(b.signals, q.signal_offset):
            v = args[self.index[sig.plus]]
            s.append(v - args[self.index[sig.minus]] if sig.minus is not None else v - off)
        values = {"x": self.x, "s": s}

        def total(tables) -> int:
            out = 0
            for t in tables:
                v = values[t.variable[0]][t.variable[1]]
                m = t.multipliers[0] if t.constant else coefficient(t.multipliers, k, w, self.nearest)
                out += v if t.identity else rshift_round(m * v, t.shift)
            return out

        y, sat = [], []
        for i, tables in enumerate(q.outputs):
            trim = coefficient(q.trims[i], k, w, self.nearest)
            v, flag = reference.clamp(total(tables) + trim, q.output_clamp[i])
            y.append(saturate(v, self.sig_bits))
            sat.append(flag)
        nxt = [saturate(total(tables), STATE_BITS) for tables in q.states]
        self.x = reference.conditional_integration(q.freeze, nxt, self.x, sat)
        return y


def trace(qs: QSchedule, name: str, columns: dict[str, np.ndarray], states=None) -> dict[str, np.ndarray]:
    """The integer block ``name`` on integer input columns (its arguments and ``sigma``, the
    value passed to the lookup), from zero states (the header's init) or ``states``: the output
    columns (int64)."""
    block = qs.blocks[name].block
    data = [np.asarray(columns[a]).astype(np.int64) for a in block.arg_names]
    sigma = np.asarray(columns["sigma"]).astype(np.int64)
    scheduler = IntScheduler(qs, int(sigma[0]) if sigma.size else qs.gaps[0])
    ctrl = IntScheduledController(qs, name, scheduler, states)
    out = np.array([ctrl.sample_at(int(sigma[n]), *(int(d[n]) for d in data)) for n in range(sigma.size)],
                   dtype=np.int64).reshape(sigma.size, len(block.outputs))
    return {o.name: out[:, i] for i, o in enumerate(block.outputs)}


def to_q_columns(qs: QSchedule, name: str, columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """SI input columns (the block's arguments and sigma) as the integers the step function and
    the lookup take: rounded half away from zero, saturated to the signal type."""
    b = qs.blocks[name]
    bits = FORMATS[qs.fmt][0]
    exps = dict(zip(b.block.arg_names, b.arg_exp)) | {"sigma": qs.gap_exp}
    return {c: np.array([saturate(to_q(float(v), exps[c]), bits) for v in columns[c]], dtype=np.int64)
            for c in ("sigma", *b.block.arg_names)}
