"""The controllers as the MCU runs them: discrete blocks and their float32 difference equations.

A :class:`Block` is a named discrete state space: the matrices (Ad, Bd, Cd, Dd) that the as-run
analysis (``assembly.as_run_model``) discretised with ``discrete.discretize``, plus what the MCU
adds around them: how the block inputs are formed from the step function's absolute arguments
(errors e = ref - meas, measurements minus the operating point), a feed-forward on the output
(the bias current I_0, the coil voltage R I_0), an output clamp, and the states that
conditional integration freezes when the output saturates (anti-windup).

The only change of coordinates is on the inputs: the analysed blocks read (ref, meas); here they
read (e, meas - operating point), with B' = [B_ref, B_ref + B_meas], D' likewise (exact: a column
that becomes zero is dropped). The C header (``levtune.firmware.header``) prints the same
:func:`plan` that :class:`Controller` evaluates here in numpy float32, term by term in the same
order, so firmware compiled without FMA contraction reproduces this reference bit for bit.

Signs follow the documents (ERRATA common): e = ref - meas and K_PID < 0.
A new block type (state feedback, observer, DOB) is one builder function returning a Block.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from levtune.errors import ConfigError
from levtune.loop.lti import StateSpace

f32 = np.float32


@dataclass(frozen=True)
class Signal:
    """A block input formed from step-function arguments: ``plus - minus`` or ``plus - offset``.

    name: C identifier of the local variable; offset [unit of plus] (0: the argument itself).
    """

    name: str
    plus: str
    minus: str | None = None
    offset: float = 0.0
    description: str = ""


@dataclass(frozen=True)
class Output:
    """One block output: absolute value = block output + ``offset`` (feed-forward), then clamped
    to ``clamp`` = (low, high) when given [unit]."""

    name: str
    unit: str
    description: str
    offset: float = 0.0
    clamp: tuple[float, float] | None = None


@dataclass(frozen=True)
class Block:
    """A controller as the MCU runs it (see module docstring).

    name: C name part ("current", "gap", "zero_current"); args: step-function arguments with
    their units; A, B, C, D: the discrete matrices with B, D in ``signals`` coordinates;
    integrators: (state, output) pairs frozen by conditional integration when that output is
    clamped and the state's update would drive it further into the clamp; analysed: the block
    exactly as the as-run analysis discretised it.
    """

    name: str
    title: str
    dt: float
    method: str
    args: tuple[tuple[str, str], ...]
    signals: tuple[Signal, ...]
    outputs: tuple[Output, ...]
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    integrators: tuple[tuple[int, int], ...] = ()
    state_names: tuple[str, ...] = ()
    analysed: StateSpace | None = None
    notes: tuple[str, ...] = field(default=())

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def arg_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.args)


# ---------------------------------------------------------------------------------------------
# Block builders: the paper's cascade (paper 000) and the thesis designs (thesis 001)


# ---------------------------------------------------------------------------------------------
# The evaluation plan shared by the header and the reference


@dataclass(frozen=True)
class Term:
    """coefficient * variable; ``coefficient`` is the float32 value, ``key`` names the matrix
    entry it comes from (("C", 0, 1): C[0][1]); variable ("x", i) or ("s", j)."""

    coefficient: np.float32
    key: tuple[str, int, int]
    variable: tuple[str, int]


@dataclass(frozen=True)
class Plan:
    """Per output and per next state, the nonzero float32 terms, states first, then signals,
    summed left to right. A coefficient of exactly 1 multiplies nothing (exact either way)."""

    outputs: tuple[tuple[Term, ...], ...]
    states: tuple[tuple[Term, ...], ...]
    freeze: tuple[tuple[int, int, int], ...]
    """(state, output, sign of C[output, state]) of each conditionally integrated state."""


def coefficients32(block: Block) -> dict[str, np.ndarray]:
    """The float32 matrices the MCU runs (each entry rounded once from the analysed float64)."""
    out = {}
    for name in ("A", "B", "C", "D"):
        matrix = getattr(block, name)
        with np.errstate(over="raise"):
            try:
                out[name] = matrix.astype(np.float32)
            except FloatingPointError:
                raise ConfigError(f"{block.title}: a discrete coefficient overflows float32") from None
    return out


def plan(block: Block) -> Plan:
    """The evaluation order of ``block``'s difference equations (see :class:`Plan`)."""
    m = coefficients32(block)

    def row(state_matrix, input_matrix, state_key, input_key, i):
        terms = [Term(state_matrix[i, k], (state_key, i, k), ("x", k))
                 for k in range(block.n_states) if state_matrix[i, k] != 0]
        terms += [Term(input_matrix[i, j], (input_key, i, j), ("s", j))
                  for j in range(len(block.signals)) if input_matrix[i, j] != 0]
        return tuple(terms)

    outputs = tuple(row(m["C"], m["D"], "C", "D", i) for i in range(len(block.outputs)))
    states = tuple(row(m["A"], m["B"], "A", "B", i) for i in range(block.n_states))
    freeze = []
    for state, output in block.integrators:
        sign = int(np.sign(m["C"][output, state]))
        if sign and block.outputs[output].clamp is not None:
            freeze.append((state, output, sign))
    return Plan(outputs, states, tuple(freeze))


class Controller:
    """One block running in float32 exactly as the header's step function does."""

    def __init__(self, block: Block):
        self.block = block
        self.plan = plan(block)
        self.arg_index = {name: i for i, name in enumerate(block.arg_names)}
        self._signals = [
            (self.arg_index[s.plus], None if s.minus is None else self.arg_index[s.minus], f32(s.offset))
            for s in block.signals
        ]
        self._offsets = [f32(o.offset) for o in block.outputs]
        self._clamps = [None if o.clamp is None else (f32(o.clamp[0]), f32(o.clamp[1])) for o in block.outputs]
        self.arg_names = block.arg_names
        # the plan's rows as (from a state, index, coefficient or None for exactly 1)
        self._outputs = [_row(terms) for terms in self.plan.outputs]
        self._states = [_row(terms) for terms in self.plan.states]
        self.reset()

    def reset(self, states=None) -> None:
        """The init function: every state 0 (the operating point), or ``states`` (float32 values
        in the block's state order: the simulation's bumpless start, simulation.start; the
        header's init and ``levtune trace`` start at 0)."""
        if states is None:
            self.x = [f32(0.0)] * self.block.n_states
        else:
            self.x = [f32(v) for v in states]

    def step(self, *args) -> np.ndarray:
        """One sample: absolute arguments in ``block.args`` order -> absolute outputs (float32)."""
        return np.array(self.update(*args), dtype=np.float32)

    def update(self, *args) -> list:
        """:meth:`step` with the outputs as a list of float32 scalars."""
        return self.sample(*args)[0]

    def sample(self, *args) -> tuple[list, bool]:
        """:meth:`update` and whether an output was clamped this sample (the simulation counts
        the time in saturation)."""
        values = [f32(a) for a in args]
        s = []
        for plus, minus, offset in self._signals:
            if minus is not None:
                s.append(values[plus] - values[minus])
            elif offset != 0:
                s.append(values[plus] - offset)
            else:
                s.append(values[plus])
        x = self.x
        y, saturation = [], []
        for i, row in enumerate(self._outputs):
            v = _evaluate(row, x, s)
            if self._offsets[i] != 0:
                v = v + self._offsets[i]
            v, sat = clamp(v, self._clamps[i])
            y.append(v)
            saturation.append(sat)
        self.x = conditional_integration(self.plan.freeze, [_evaluate(row, x, s) for row in self._states], x,
                                         saturation)
        return y, any(saturation)

    def run(self, columns: dict[str, np.ndarray], states=None) -> np.ndarray:
        """Step through input columns named like the step function's arguments, from the states
        of :meth:`reset`; outputs shape (samples, n_outputs), float32."""
        self.reset(states)
        data = [np.asarray(columns[name], dtype=np.float32) for name in self.block.arg_names]
        n = len(data[0]) if data else 0
        out = np.empty((n, len(self.block.outputs)), dtype=np.float32)
        for k in range(n):
            out[k] = self.step(*(d[k] for d in data))
        return out


def clamp(value, limits):
    """(``value`` clamped to ``limits`` = (low, high), or unchanged for None; 1 / -1 when the
    upper / lower limit acted, else 0). The same in float32 and in the fixed-point integers."""
    if limits is not None:
        low, high = limits
        if value > high:
            return high, 1
        if value < low:
            return low, -1
    return value, 0


def conditional_integration(freeze, nxt: list, x: list, saturation: list) -> list:
    """The next states ``nxt`` with conditional integration (anti-windup): each (state, output,
    sign) of ``freeze`` keeps its value ``x[state]`` while its output is clamped (saturation
    +-1, from :func:`clamp`) and the update would drive the output further into the clamp
    (sign: of C[output, state])."""
    for state, output, sign in freeze:
        sat = saturation[output]
        if sat and sat * sign * _direction(nxt[state], x[state]) > 0:
            nxt[state] = x[state]
    return nxt


def _direction(new, old) -> int:
    return 1 if new > old else (-1 if new < old else 0)


def _row(terms):
    return tuple((term.variable[0] == "x", term.variable[1], None if term.coefficient == 1 else term.coefficient)
                 for term in terms)


def _evaluate(row, x, s):
    """A plan row summed left to right in float32 (:class:`Plan`)."""
    total = None
    for from_state, index, coefficient in row:
        v = x[index] if from_state else s[index]
        product = v if coefficient is None else coefficient * v
        total = product if total is None else total + product
    return f32(0.0) if total is None else total


def duty_from_voltage(v, dc_link: float):
    """Bipolar H-bridge duty cycle 0.5 + v/(2 V_dc), clamped to [0, 1], in float32 as the header
    computes it (multiplication by the float32 constant 1/(2 V_dc)); ``v`` a number (np.float32
    back) or an array (elementwise, the same float32 operations)."""
    d = f32(0.5) + np.asarray(v, dtype=np.float32) * duty_scale(dc_link)
    d = np.where(d > f32(1.0), f32(1.0), np.where(d < f32(0.0), f32(0.0), d))
    return d if d.ndim else f32(d)


def duty_scale(dc_link: float) -> np.float32:
    """1/(2 V_dc) [1/V] in float32."""
    return f32(1.0 / (2.0 * dc_link))


# ---------------------------------------------------------------------------------------------
# levtune trace: CSV in, CSV out


def trace_columns(block: Block) -> tuple[list[str], list[str]]:
    """(input columns, output columns) of ``levtune trace`` for ``block``."""
    outputs = [o.name for o in block.outputs]
    if block.name == "current":
        outputs.append("duty")
    return list(block.arg_names), outputs


def parse_trace_csv(text: str, block: Block, file: str, bits: int | None = None) -> dict[str, np.ndarray]:
    """Read the input columns of ``block`` from CSV text (a header row naming the columns; extra
    columns are ignored): float32, or with ``bits`` the integers of a fixed-point step function
    (int64 arrays, each value in the signed ``bits``-bit range). Raises ConfigError naming the
    file, line and column."""
    import csv

    reader = csv.reader(text.splitlines())
    rows = []
    while True:
        try:
            r = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:  # e.g. a cell over the field limit (128 KiB): not a number
            reason = str(exc)
            if "field larger than field limit" in reason:
                reason = f"a cell is longer than {csv.field_size_limit()} characters; a cell holds one number"
            raise ConfigError(f"line {reader.line_num}: not a valid CSV record ({reason})", file=file) from None
        if r and any(c.strip() for c in r):
            rows.append(r)
    needed, _ = trace_columns(block)
    if not rows:
        raise ConfigError(f"empty CSV; expected a header row with columns {', '.join(needed)}", file=file)
    header = [c.strip() for c in rows[0]]
    missing = [c for c in needed if c not in header]
    if missing:
        raise ConfigError(
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; the {block.name.replace('_', '-')} "
            f"loop reads columns {', '.join(needed)} (header found: {', '.join(header) or 'none'})",
            file=file,
        )
    index = {name: header.index(name) for name in needed}
    data: dict[str, list] = {name: [] for name in needed}
    for line, row in enumerate(rows[1:], start=2):
        for name, j in index.items():
            text_value = row[j].strip() if j < len(row) else ""
            if bits is not None:
                data[name].append(_integer_cell(text_value, bits, line, name, file))
                continue
            try:
                value = float(text_value)
            except ValueError:
                raise ConfigError(f"line {line}, column {name}: {text_value!r} is not a number",
                                  file=file) from None
            if not math.isfinite(value):
                raise ConfigError(f"line {line}, column {name}: {text_value!r} is not finite", file=file)
            data[name].append(value)
    if len(rows) < 2:
        raise ConfigError("the CSV has a header but no data rows", file=file)
    dtype = np.float32 if bits is None else np.int64
    return {name: np.array(values, dtype=dtype) for name, values in data.items()}


def _integer_cell(text: str, bits: int, line: int, name: str, file: str) -> int:
    """One cell of a fixed-point trace: a decimal integer in the signed ``bits``-bit range."""
    low, high = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    value = int(text) if re.fullmatch(r"[+-]?[0-9]{1,20}", text) else None
    if value is None or not low <= value <= high:
        raise ConfigError(f"line {line}, column {name}: {text[:40]!r} is not an integer from {low} to {high} (the "
                          f"int{bits}_t the fixed-point step function takes)", file=file)
    return value


def trace(block: Block, columns: dict[str, np.ndarray], dc_link: float | None = None,
          states=None) -> dict[str, np.ndarray]:
    """Run ``block``'s reference on input columns from the init function's zero states (or
    ``states``, see Controller.reset); returns the output columns (float32)."""
    out = Controller(block).run(columns, states)
    result = {o.name: out[:, i] for i, o in enumerate(block.outputs)}
    if block.name == "current" and dc_link is not None:
        result["duty"] = duty_from_voltage(out[:, 0], dc_link)
    return result


def format_trace_csv(columns: dict[str, np.ndarray], outputs: dict[str, np.ndarray]) -> str:
    """Inputs then outputs, one row per sample; each float32 in its shortest round-trip form, each
    integer (a fixed-point trace) as it is."""
    names = list(columns) + list(outputs)
    data = list(columns.values()) + list(outputs.values())
    lines = [",".join(names)]
    text = [_integer_text if np.issubdtype(d.dtype, np.integer) else float32_text for d in data]
    for k in range(len(data[0]) if data else 0):
        lines.append(",".join(t(d[k]) for t, d in zip(text, data)))
    return "\n".join(lines) + "\n"


def _integer_text(value) -> str:
    return str(int(value))


def float32_text(value) -> str:
    """Shortest decimal that reads back as the same float32 ("0.1", "-11530.5", "1e-30")."""
    return str(np.float32(value))
