"""Fixed-point controllers (``export-header --fixed q15|q31``) for parts without an FPU.

Every signal is an integer q with value = q 2^E (a power-of-two LSB per quantity: metres,
amperes, volts), every state an int32 with its own exponent (from a bound on its range), every
coefficient an integer multiplier with a power-of-two divisor (a = M / 2^F, the form ST's MCSDK
uses for its PID gains). One term is  rshift_round(M * v, F)  in int64, rounded half away from
zero (portable: no right shift of a negative number). Outputs are clamped like the float blocks
(same conditional integration) and saturated to their type; states saturate to int32.

q15: int16 signals and multipliers; q31: int32 signals and multipliers; both: int32 states, int64
products and sums. The coefficients come from the same analysed matrices as the float header
(``reference.Block``); the gap loop with the quantised coefficients is analysed as run again.
:class:`IntController` is the exact Python reference of the integer C (Python ints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from levtune.errors import ConfigError
from levtune.firmware import controllers, reference

FORMATS = {"q15": (16, 16), "q31": (32, 32)}
"""format: (signal bits, multiplier bits); states are int32 in both."""
STATE_BITS = 32
STATE_HEADROOM = 4.0
"""Integrator states get this many times the range their output clamp needs."""


@dataclass(frozen=True)
class QTerm:
    multiplier: int
    shift: int
    variable: tuple[str, int]
    scaled: float
    """The exact coefficient in integer units (a 2^(E_source - E_dest)); the term is
    multiplier / 2^shift of it."""

    @property
    def identity(self) -> bool:
        return self.multiplier == 1 and self.shift == 0

    @property
    def error(self) -> float:
        """|coefficient rounding| in integer units per unit of the source."""
        return abs(self.multiplier / 2.0 ** self.shift - self.scaled)


@dataclass(frozen=True)
class QScaling:
    """The integer formats of a block in fixed point: exponents (value = q 2^E) of its arguments,
    signals, states and outputs, the signals' operating-point offsets in integer units and the
    states' bounds [state units] the exponents cover."""

    block: reference.Block
    fmt: str
    arg_exp: tuple[int, ...]
    signal_exp: tuple[int, ...]
    signal_offset: tuple[int, ...]
    state_exp: tuple[int, ...]
    state_bound: tuple[float, ...]
    output_exp: tuple[int, ...]


@dataclass(frozen=True)
class QBlock(QScaling):
    """A block in fixed point (see module docstring); exponents are value = q 2^E."""

    output_offset: tuple[int, ...]
    output_clamp: tuple[tuple[int, int] | None, ...]
    outputs: tuple[tuple[QTerm, ...], ...]
    states: tuple[tuple[QTerm, ...], ...]
    freeze: tuple[tuple[int, int, int], ...]
    output_error: tuple[float, ...]
    state_error: tuple[float, ...]
    max_relative_coefficient_error: float
    input_error: tuple[float, ...] = ()
    """Per output: half an LSB on every argument, through the block's feedthrough [unit]."""


@dataclass(frozen=True)
class Quantised:
    fmt: str
    exponents: dict
    blocks: dict
    duty: tuple
    gap_analysis: object
    warnings: tuple[str, ...] = field(default=())


def format_bits(fmt: str) -> tuple[int, int]:
    """(signal bits, multiplier bits) of the fixed-point format ``fmt`` (FORMATS); an unknown
    one is refused naming --fixed."""
    if fmt not in FORMATS:
        raise ConfigError(f"unknown fixed-point format {fmt!r}; valid: {', '.join(FORMATS)}", key="--fixed")
    return FORMATS[fmt]


def exponent_for(full_scale: float, bits: int) -> int:
    """Smallest E with full_scale <= (2^(bits-1) - 1) 2^E."""
    return int(math.ceil(math.log2(full_scale / (2 ** (bits - 1) - 1))))


def quantity_exponents(design, fmt: str) -> dict[str, int]:
    """LSB exponent per unit of ``design`` (``config_exponents`` of its config)."""
    return config_exponents(design.config, fmt)


def config_exponents(cfg, fmt: str) -> dict[str, int]:
    """LSB exponent per unit: "m" covers twice the largest gap, "A" twice the largest current
    limit, "V" the DC link (the clamp), "m/s" the gap range crossed in 10 ms."""
    bits, _ = format_bits(fmt)
    low, high = cfg.actuator.gap_range
    return {
        "m": exponent_for(2.0 * max(abs(low), abs(high)), bits),
        "A": exponent_for(2.0 * max(abs(v) for v in cfg.drive.current_limits), bits),
        "V": exponent_for(cfg.drive.dc_link, bits),
        "m/s": exponent_for(100.0 * (high - low), bits),
    }


def rshift_round(v: int, s: int) -> int:
    """v / 2^s rounded half away from zero (the C helper, exactly)."""
    if s == 0:
        return v
    half = 1 << (s - 1)
    return (v + half) >> s if v >= 0 else -((half - v) >> s)


def saturate(v: int, bits: int) -> int:
    high = (1 << (bits - 1)) - 1
    return high if v > high else (-high - 1 if v < -high - 1 else v)


def to_q(value: float, exponent: int) -> int:
    """Round a value to its integer representation (half away from zero)."""
    x = value / 2.0 ** exponent
    return int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1)


def make_term(a: float, source_exp: int, dest_exp: int, variable, mult_bits: int, what: str) -> QTerm:
    scaled = a * 2.0 ** (source_exp - dest_exp)
    (m,), shift = multipliers([scaled], [a], mult_bits, what)
    return QTerm(m, shift, variable, scaled)


def multipliers(scaled, values, mult_bits: int, what: str) -> tuple[tuple[int, ...], int]:
    """Integer multipliers M_k and one shift F with M_k / 2^F = ``scaled`` (the coefficients in
    integer units; ``values`` the same in physical units, for the message): (1, ..., 0) where every
    one is exactly 1, else the largest F <= 62 at which every |M_k| fits ``mult_bits``."""
    if all(v == 1.0 for v in scaled):
        return tuple(1 for _ in scaled), 0
    limit = 2 ** (mult_bits - 1) - 1
    peak = max(abs(v) for v in scaled)
    if peak > limit:
        a = max(values, key=abs)
        raise ConfigError(f"fixed point: coefficient {what} = {a:.6g} does not fit the {mult_bits}-bit "
                          "multiplier at these signal scalings")
    shift = max(0, min(62, int(math.floor(math.log2(limit / peak))))) if peak else 0
    while True:
        ms = tuple(int(round(v * 2.0 ** shift)) for v in scaled)
        if max(abs(m) for m in ms) <= limit:
            return ms, shift
        shift -= 1


def state_bounds(block: reference.Block, signal_fs: list[float]) -> list[float]:
    """|x_i| bounds [state units]: integrators from their output clamp (x STATE_HEADROOM), other
    states from the l1 norm of their impulse response to the signals and integrators."""
    n = block.n_states
    bound = [math.nan] * n
    integ = {}
    for state, out in block.integrators:
        o = block.outputs[out]
        if o.clamp is None:
            raise ConfigError(f"fixed point: {block.title} has an integrator without an output clamp")
        span = max(abs(o.clamp[0] - o.offset), abs(o.clamp[1] - o.offset))
        integ[state] = STATE_HEADROOM * span / abs(block.C[out, state])
    for i, b in integ.items():
        bound[i] = b
    rest = [i for i in range(n) if i not in integ]
    if rest:
        A = block.A[np.ix_(rest, rest)]
        if rest and max(abs(np.linalg.eigvals(A))) >= 1.0:
            raise ConfigError(f"fixed point: cannot bound the states of {block.title}")
        src = np.column_stack([block.B[rest, :]] + ([block.A[np.ix_(rest, list(integ))]] if integ else []))
        fs = np.array(signal_fs + [integ[i] for i in integ])
        total = np.zeros(len(rest))
        power = src.copy()
        for _ in range(20000):
            total += np.abs(power) @ fs
            power = A @ power
            if np.max(np.abs(power) @ fs) < 1e-12 * max(np.max(total), 1e-300):
                break
        for k, i in enumerate(rest):
            bound[i] = 2.0 * max(total[k], 1e-30)
    return bound


def signal_scaling(block: reference.Block, fmt: str, exponents: dict[str, int]):
    """(argument exponents, signal exponents, signal offsets in integer units, signal full scales
    [unit]) of ``block``: each signal in its argument's unit, a difference of two arguments
    twice the full scale."""
    sig_bits, _ = format_bits(fmt)
    units = dict(block.args)
    arg_exp = tuple(exponents[u] for _, u in block.args)
    signal_exp, signal_offset, signal_fs = [], [], []
    for s in block.signals:
        e = exponents[units[s.plus]]
        signal_exp.append(e)
        signal_offset.append(to_q(s.offset, e))
        signal_fs.append((2 ** (sig_bits - 1)) * 2.0 ** e * (2 if s.minus else 1))
    return arg_exp, signal_exp, signal_offset, signal_fs


def quantise_block(block: reference.Block, fmt: str, exponents: dict[str, int]) -> QBlock:
    _, mult_bits = format_bits(fmt)
    arg_exp, signal_exp, signal_offset, signal_fs = signal_scaling(block, fmt, exponents)
    bounds = state_bounds(block, signal_fs)
    state_exp = tuple(exponent_for(b, STATE_BITS) for b in bounds)
    output_exp = tuple(exponents[o.unit] for o in block.outputs)

    def row(Cm, Dm, i, dest, tag):
        terms = [make_term(Cm[i, k], state_exp[k], dest, ("x", k), mult_bits, f"{tag}[{i}][x{k}]")
                 for k in range(block.n_states) if Cm[i, k] != 0]
        terms += [make_term(Dm[i, j], signal_exp[j], dest, ("s", j), mult_bits, f"{tag}[{i}][{block.signals[j].name}]")
                  for j in range(len(block.signals)) if Dm[i, j] != 0]
        return tuple(terms)

    outputs = tuple(row(block.C, block.D, i, output_exp[i], f"{block.name} C/D") for i in range(len(block.outputs)))
    states = tuple(row(block.A, block.B, i, state_exp[i], f"{block.name} A/B") for i in range(block.n_states))
    clamps = tuple(None if o.clamp is None else (to_q(o.clamp[0], e), to_q(o.clamp[1], e))
                   for o, e in zip(block.outputs, output_exp))
    freeze = tuple((st, out, int(np.sign(block.C[out, st]))) for st, out in block.integrators
                   if block.outputs[out].clamp is not None and block.C[out, st] != 0)
    src_max = {("s", j): signal_fs[j] / 2.0 ** signal_exp[j] for j in range(len(block.signals))}
    src_max.update({("x", k): bounds[k] / 2.0 ** state_exp[k] for k in range(block.n_states)})

    def worst(terms, dest):
        units_err = sum(t.error * src_max[t.variable] + (0.5 if t.shift else 0.0) for t in terms)
        return units_err * 2.0 ** dest

    rel = max([t.error / abs(t.scaled) for rows in (outputs, states) for r in rows for t in r] or [0.0])
    half_lsb = [0.5 * 2.0 ** e * (2 if s.minus else 1) for s, e in zip(block.signals, signal_exp)]
    input_error = tuple(float(np.sum(np.abs(block.D[i]) * half_lsb)) for i in range(len(block.outputs)))
    return QBlock(
        block, fmt, arg_exp, tuple(signal_exp), tuple(signal_offset), state_exp, tuple(bounds), output_exp,
        tuple(to_q(o.offset, e) for o, e in zip(block.outputs, output_exp)), clamps, outputs, states, freeze,
        tuple(worst(r, e) for r, e in zip(outputs, output_exp)),
        tuple(worst(r, e) for r, e in zip(states, state_exp)), rel, input_error,
    )


def dequantised(q: QBlock) -> reference.Block:
    """The block with the quantised coefficients, back in float64 (for the as-run analysis)."""
    from dataclasses import replace

    b = q.block
    C, D = _dequantised_rows(q.outputs, q.output_exp, q, b.C, b.D)
    A, B = _dequantised_rows(q.states, q.state_exp, q, b.A, b.B)
    return replace(b, A=A, B=B, C=C, D=D)


def _dequantised_rows(rows, row_exp, q: QBlock, on_states, on_signals):
    """The float64 matrices (on the states, on the signals; shaped like ``on_states``,
    ``on_signals``) of quantised rows whose values have exponents ``row_exp``: each term is
    M / 2^F in integer units, times 2^(E_row - E_source)."""
    X, S = np.zeros_like(on_states), np.zeros_like(on_signals)
    for i, terms in enumerate(rows):
        for t in terms:
            value = t.multiplier / 2.0 ** t.shift
            kind, k = t.variable
            if kind == "x":
                X[i, k] = value * 2.0 ** (row_exp[i] - q.state_exp[k])
            else:
                S[i, k] = value * 2.0 ** (row_exp[i] - q.signal_exp[k])
    return X, S


def quantise(design, fmt: str) -> Quantised:
    """Every block of ``design`` in ``fmt``, the duty conversion, and the as-run analysis of the
    gap loop with the quantised gap PID."""
    from levtune.loop.analysis import analyse
    from levtune.loop.assembly import as_run_model
    from levtune.loop.lti import StateSpace

    sig_bits, mult_bits = format_bits(fmt)
    exps = quantity_exponents(design, fmt)
    blocks = {name: quantise_block(b, fmt, exps) for name, b in controllers.blocks(design).items()}
    duty_exp = -(sig_bits - 1)
    duty = (make_term(1.0 / (2.0 * design.config.drive.dc_link), exps["V"], duty_exp, ("s", 0), mult_bits,
                      "duty scale"), 1 << (sig_bits - 2), (1 << (sig_bits - 1)) - 1)
    warnings = []
    gap_analysis = None
    if design.gains is not None:  # the paper cascade: re-analyse with the quantised gap PID
        gap = dequantised(blocks["gap"])
        # back to the analysed (ref, meas) input form: B_ref = B'_e, B_meas = B'_y - B'_e
        if design.observer is not None:  # signals (e, v): inputs (ref, meas, vel) of pid_velocity_block
            Bq = np.column_stack([gap.B[:, 0], -gap.B[:, 0], gap.B[:, 1]])
            Dq = np.column_stack([gap.D[:, 0], -gap.D[:, 0], gap.D[:, 1]])
        elif gap.B.shape[1] == 2:
            Bq = np.column_stack([gap.B[:, 0], gap.B[:, 1] - gap.B[:, 0]])
            Dq = np.column_stack([gap.D[:, 0], gap.D[:, 1] - gap.D[:, 0]])
        else:
            Bq = np.column_stack([gap.B[:, 0], -gap.B[:, 0]])
            Dq = np.column_stack([gap.D[:, 0], -gap.D[:, 0]])
        analysed = gap.analysed
        assert analysed is not None  # controllers exports every block with the StateSpace it analysed
        variant = StateSpace(gap.A, Bq, gap.C, Dq, analysed.dt, analysed.inputs, analysed.outputs)
        gap_analysis = analyse(as_run_model(replace(design.loop_parts, law=variant),
                                            name=f"as-run with {fmt} gap PID"))
        if not gap_analysis.stable:
            warnings.append(f"fixed point {fmt}: the loop with the quantised gap PID is UNSTABLE as run")
    return Quantised(fmt, exps, blocks, duty, gap_analysis, tuple(warnings))


# ---------------------------------------------------------------------------------------------
# Python reference of the integer C


class IntController:
    """One QBlock in exact integer arithmetic, as the emitted C computes it."""

    def __init__(self, q: QBlock):
        self.q = q
        self.sig_bits = FORMATS[q.fmt][0]
        self.index = {name: i for i, name in enumerate(q.block.arg_names)}
        self.reset()

    def reset(self) -> None:
        self.x = [0] * self.q.block.n_states

    def step(self, *args: int) -> list[int]:
        q, b = self.q, self.q.block
        s = []
        for sig, off in zip(b.signals, q.signal_offset):
            v = int(args[self.index[sig.plus]])
            if sig.minus is not None:
                v -= int(args[self.index[sig.minus]])
            elif off:
                v -= off
            s.append(v)
        values = {"x": self.x, "s": s}
        y, sat = [], []
        for i, terms in enumerate(q.outputs):
            v, flag = reference.clamp(_sum(terms, values) + q.output_offset[i], q.output_clamp[i])
            y.append(saturate(v, self.sig_bits))
            sat.append(flag)
        nxt = [saturate(_sum(terms, values), STATE_BITS) for terms in q.states]
        self.x = reference.conditional_integration(q.freeze, nxt, self.x, sat)
        return y

    def run(self, columns: dict) -> np.ndarray:
        self.reset()
        data = [np.asarray(columns[name]).astype(np.int64) for name in self.q.block.arg_names]
        n = len(data[0]) if data else 0
        return np.array([self.step(*(int(d[k]) for d in data)) for k in range(n)], dtype=np.int64).reshape(n, -1)


def trace(quantised: Quantised, name: str, columns: dict) -> dict[str, np.ndarray]:
    """``levtune trace --fixed`` of block ``name``: integer input columns (its arguments) to the
    integer output columns, from zero states (the header's init); the current loop's with its
    duty cycle (``duty_q``)."""
    q = quantised.blocks[name]
    out = IntController(q).run(columns)
    result = {o.name: out[:, i] for i, o in enumerate(q.block.outputs)}
    if name == "current":
        result["duty"] = np.array([duty_q(quantised, int(v)) for v in out[:, 0]], dtype=np.int64)
    return result


def _sum(terms, values) -> int:
    total = 0
    for t in terms:
        v = values[t.variable[0]][t.variable[1]]
        total += v if t.identity else rshift_round(t.multiplier * v, t.shift)
    return total


def duty_q(quantised: Quantised, v: int) -> int:
    term, half, top = quantised.duty
    d = half + rshift_round(term.multiplier * int(v), term.shift)
    return top if d > top else (0 if d < 0 else d)


# ---------------------------------------------------------------------------------------------
# C emission


def sensor_terms(scales: dict, fmt: str, design) -> dict:
    """counts -> q per sensor: (term, offset_q, exponent)."""
    sig_bits, mult_bits = format_bits(fmt)
    exps = quantity_exponents(design, fmt)
    out = {}
    for name, (scale, offset, unit) in scales.items():
        e = exps[unit]
        out[name] = (make_term(scale, 0, e, ("s", 0), mult_bits, f"{name} sensor scale"), to_q(offset, e), e)
    return out


def sensor_q(term_off, counts: int, fmt: str) -> int:
    term, off, _ = term_off
    v = (counts if term.identity else rshift_round(term.multiplier * counts, term.shift)) + off
    return saturate(v, FORMATS[fmt][0])
