"""The controllers as the MCU runs them: discrete blocks and their float32 difference equations.

A :class:`Block` is a named discrete state space: the matrices (Ad, Bd, Cd, Dd) that the as-run
analysis (``cascade.as_run_model``) discretised with ``discrete.discretize``, plus what the MCU
adds around them: how the block inputs are formed from the step function's absolute arguments
(errors e = ref - meas, measurements minus the operating point), a feed-forward on the output
(the bias current I_0, the coil voltage R I_0), an output clamp, and the states that
conditional integration freezes when the output saturates (anti-windup).

The only change of coordinates is on the inputs: the analysed blocks read (ref, meas); here they
read (e, meas - operating point), with B' = [B_ref, B_ref + B_meas], D' likewise (exact: a column
that becomes zero is dropped). The C header (``levtune.header``) prints the same
:func:`plan` that :class:`Controller` evaluates here in numpy float32, term by term in the same
order, so firmware compiled without FMA contraction reproduces this reference bit for bit.

Signs follow the documents (ERRATA common): e = ref - meas and K_PID < 0.
A new block type (state feedback, observer, DOB) is one builder function returning a Block.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from levtune import discrete as dsc
from levtune.errors import ConfigError
from levtune.lti import StateSpace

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


def from_reference_form(ss: StateSpace) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """B, D of a (ref, meas) block rewritten for inputs (e, meas): since ref = e + meas,
    B' = [B_ref, B_ref + B_meas] (one float64 addition per entry), D' likewise.

    Returns (B', D', kept column indices); an all-zero column (the measurement of a PI, whose
    columns are exact negatives) is dropped.
    """
    B = np.column_stack([ss.B[:, 0], ss.B[:, 0] + ss.B[:, 1]])
    D = np.column_stack([ss.D[:, 0], ss.D[:, 0] + ss.D[:, 1]])
    keep = tuple(j for j in range(2) if np.any(B[:, j]) or np.any(D[:, j]))
    return B[:, keep], D[:, keep], keep


# ---------------------------------------------------------------------------------------------
# The paper's cascade


def current_block(design) -> Block:
    """Current PI (paper 000 Eqs. 12, 14 with the applied gains) at the current-loop sample time.

    v = V_0 + PI(i_ref - i_meas), V_0 = R I_0 (the coil voltage at the operating point, so the
    zero state is the operating point), clamped to +-V_dc; conditional integration.
    """
    g, cfg = design.gains, design.config
    analysed = dsc.discretize(dsc.pi_block(g.current_kp, g.current_kp / g.current_tn, "pi", "v"),
                              g.current_dt, g.current_method)
    i0 = design.operating_point.bias_current
    signals = (Signal("e", "i_ref", "i_meas", description="current error i_ref - i_meas [A]"),
               Signal("y", "i_meas", offset=i0, description="i_meas - I_0 [A]"))
    B, D, keep = from_reference_form(analysed)
    vdc = cfg.drive.dc_link
    return Block(
        name="current", title="current loop: PI", dt=g.current_dt, method=g.current_method,
        args=(("i_ref", "A"), ("i_meas", "A")), signals=tuple(signals[j] for j in keep),
        outputs=(Output("v", "V", "coil voltage command", offset=g.resistance * i0, clamp=(-vdc, vdc)),),
        A=analysed.A, B=B, C=analysed.C, D=D, integrators=((0, 0),),
        state_names=("integral of K_I e [V]",), analysed=analysed,
    )


def gap_block(design) -> Block:
    """Air-gap PID (paper 000 Eq. 37 with the derivative filter and form of the config) at the
    gap-loop sample time: i_ref = I_0 + PID(gap_ref - gap_meas, gap_meas - x0), clamped to
    drive.current_limits; conditional integration of the integral state."""
    g, cfg, op = design.gains, design.config, design.operating_point
    analysed = dsc.discretize(dsc.pid_block(g.k_pid, g.tn, g.tv, g.filter_n, g.derivative_on),
                              g.gap_dt, g.gap_method)
    signals = (Signal("e", "gap_ref", "gap_meas", description="gap error gap_ref - gap_meas [m]"),
               Signal("y", "gap_meas", offset=op.gap, description="gap_meas - x0 [m]"))
    B, D, keep = from_reference_form(analysed)
    return Block(
        name="gap", title=f"air-gap loop: PID, derivative on {g.derivative_on}", dt=g.gap_dt,
        method=g.gap_method, args=(("gap_ref", "m"), ("gap_meas", "m")),
        signals=tuple(signals[j] for j in keep),
        outputs=(Output("i_ref", "A", "current reference", offset=op.bias_current,
                        clamp=tuple(cfg.drive.current_limits)),),
        A=analysed.A, B=B, C=analysed.C, D=D, integrators=((0, 0),),
        state_names=("integral of e [m s]", "derivative filter state [m]"), analysed=analysed,
    )


def zero_current_block(design) -> Block | None:
    """Zero-current integrator of paper 000 Fig. 5 at the gap-loop sample time:
    gap_corr = -K_r * integral(i_meas dt), added to the gap reference. It drives the absolute
    coil current to 0 A (the analysis linearises at I_0; both agree when I_0 = 0). The correction
    is clamped so that x0 + gap_corr stays inside actuator.gap_range."""
    if design.zero_current is None:
        return None
    g, cfg, op = design.gains, design.config, design.operating_point
    analysed = dsc.discretize(dsc.integrator_block(-g.zero_current_gain, "zc", "gap_corr"),
                              g.gap_dt, g.zero_current_method)
    low, high = cfg.actuator.gap_range
    return Block(
        name="zero_current", title="zero-current loop: integrator", dt=g.gap_dt,
        method=g.zero_current_method, args=(("i_meas", "A"),),
        signals=(Signal("u", "i_meas", description="measured coil current [A]"),),
        outputs=(Output("gap_corr", "m", "gap reference correction", clamp=(low - op.gap, high - op.gap)),),
        A=analysed.A, B=analysed.B, C=analysed.C, D=analysed.D, integrators=((0, 0),),
        state_names=("-K_r integral of i [m]",), analysed=analysed,
    )


def blocks(design) -> dict[str, Block]:
    """Every controller of a design, by name, in the order the header lists them."""
    out = {"current": current_block(design), "gap": gap_block(design)}
    zc = zero_current_block(design)
    if zc is not None:
        out["zero_current"] = zc
    return out


def as_run_blocks(gains, gap_controller: StateSpace | None = None):
    """The blocks and wiring of ``cascade.as_run_model`` (model (c)), built from its own pieces
    (``inner_loop_discrete``, ``_outer_blocks``), with the discrete gap controller optionally
    replaced by another block reading pid.ref, pid.meas and writing i_ref (the CMSIS arm_pid
    variant, quantised coefficients). Returns (blocks, wiring); blocks[1] is the gap controller."""
    from levtune import cascade
    from levtune.lti import lift, unit_delay

    factor = round(gains.gap_dt / gains.current_dt)
    inner = lift(cascade.inner_loop_discrete(gains), factor).named(("inner.i_cmd",), ("gap", "current"))
    blocks, wiring, _ = cascade._outer_blocks(gains, inner.dt, inner)
    if gap_controller is not None:
        blocks[1] = gap_controller
    blocks.append(unit_delay(inner.dt, ("delay_i.in",), ("i_cmd",)))
    wiring["inner.i_cmd"] = [(1.0, "i_cmd")]
    wiring["delay_i.in"] = [(1.0, "i_ref")]
    return blocks, wiring


def as_run_variant(gains, gap_controller: StateSpace, name: str):
    """The as-run LoopModel with ``gap_controller`` in place of the analysed PID (analyse it with
    ``loops.analyse``)."""
    from levtune.loops import controller_high_frequency_gain, state_space_loop

    blocks, wiring = as_run_blocks(gains, gap_controller)
    return state_space_loop(name, blocks, wiring, "i_ref", "delay_i.in",
                            controller_high_frequency_gain(blocks[1]))


LOOPS = {"current": "current", "gap": "gap", "zero-current": "zero_current",
         "state-feedback": "state_feedback", "observer": "observer", "dob": "dob"}
"""``levtune trace --loop`` names and the blocks they run."""


def block_for_loop(design, loop: str) -> Block:
    """The block ``levtune trace --loop LOOP`` runs; ConfigError for an unknown or absent loop."""
    if loop not in LOOPS:
        raise ConfigError(f"unknown loop {loop!r}; valid: {', '.join(LOOPS)}", key="--loop")
    found = blocks(design)
    name = LOOPS[loop]
    if name not in found:
        have = ", ".join(k for k, v in LOOPS.items() if v in found)
        raise ConfigError(f"this config has no {loop} loop (it has: {have})", key="--loop")
    return found[name]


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
        self.reset()

    def reset(self) -> None:
        """The init function: every state 0 (the operating point)."""
        self.x = [f32(0.0)] * self.block.n_states

    def step(self, *args) -> np.ndarray:
        """One sample: absolute arguments in ``block.args`` order -> absolute outputs (float32)."""
        args = [f32(a) for a in args]
        s = []
        for plus, minus, offset in self._signals:
            if minus is not None:
                s.append(args[plus] - args[minus])
            elif offset != 0:
                s.append(args[plus] - offset)
            else:
                s.append(args[plus])
        values = {"x": self.x, "s": s}
        y, saturation = [], []
        for i, terms in enumerate(self.plan.outputs):
            v = _sum(terms, values)
            if self._offsets[i] != 0:
                v = v + self._offsets[i]
            sat = 0
            if self._clamps[i] is not None:
                low, high = self._clamps[i]
                if v > high:
                    v, sat = high, 1
                elif v < low:
                    v, sat = low, -1
            y.append(v)
            saturation.append(sat)
        nxt = [_sum(terms, values) for terms in self.plan.states]
        for state, output, sign in self.plan.freeze:
            sat = saturation[output]
            if sat and sat * sign * _direction(nxt[state], self.x[state]) > 0:
                nxt[state] = self.x[state]
        self.x = nxt
        return np.array(y, dtype=np.float32)

    def run(self, columns: dict[str, np.ndarray]) -> np.ndarray:
        """Step through input columns named like the step function's arguments; outputs
        shape (samples, n_outputs), float32."""
        self.reset()
        data = [np.asarray(columns[name], dtype=np.float32) for name in self.block.arg_names]
        n = len(data[0]) if data else 0
        out = np.empty((n, len(self.block.outputs)), dtype=np.float32)
        for k in range(n):
            out[k] = self.step(*(d[k] for d in data))
        return out


def _direction(new, old) -> int:
    return 1 if new > old else (-1 if new < old else 0)


def _sum(terms, values):
    total = None
    for term in terms:
        v = values[term.variable[0]][term.variable[1]]
        product = v if term.coefficient == 1 else term.coefficient * v
        total = product if total is None else total + product
    return f32(0.0) if total is None else total


def duty_from_voltage(v, dc_link: float) -> np.float32:
    """Bipolar H-bridge duty cycle 0.5 + v/(2 V_dc), clamped to [0, 1], in float32 as the header
    computes it (multiplication by the float32 constant 1/(2 V_dc))."""
    d = f32(0.5) + f32(v) * duty_scale(dc_link)
    if d > f32(1.0):
        return f32(1.0)
    if d < f32(0.0):
        return f32(0.0)
    return d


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


def parse_trace_csv(text: str, block: Block, file: str) -> dict[str, np.ndarray]:
    """Read the input columns of ``block`` from CSV text (a header row naming the columns; extra
    columns are ignored). Raises ConfigError naming the file, line and column."""
    import csv

    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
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
    data = {name: [] for name in needed}
    for line, row in enumerate(rows[1:], start=2):
        for name, j in index.items():
            text_value = row[j].strip() if j < len(row) else ""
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
    return {name: np.array(values, dtype=np.float32) for name, values in data.items()}


def trace(block: Block, columns: dict[str, np.ndarray], dc_link: float | None = None) -> dict[str, np.ndarray]:
    """Run ``block``'s reference on input columns; returns the output columns (float32)."""
    out = Controller(block).run(columns)
    result = {o.name: out[:, i] for i, o in enumerate(block.outputs)}
    if block.name == "current" and dc_link is not None:
        result["duty"] = np.array([duty_from_voltage(v, dc_link) for v in out[:, 0]], dtype=np.float32)
    return result


def format_trace_csv(columns: dict[str, np.ndarray], outputs: dict[str, np.ndarray]) -> str:
    """Inputs then outputs, one row per sample; each float32 in its shortest round-trip form."""
    names = list(columns) + list(outputs)
    data = list(columns.values()) + list(outputs.values())
    lines = [",".join(names)]
    for k in range(len(data[0]) if data else 0):
        lines.append(",".join(float32_text(d[k]) for d in data))
    return "\n".join(lines) + "\n"


def float32_text(value) -> str:
    """Shortest decimal that reads back as the same float32 ("0.1", "-11530.5", "1e-30")."""
    return str(np.float32(value))
