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
# Block builders: the paper's cascade (paper 000) and the thesis designs (thesis 001)


def cascade_gains(design):
    """The CascadeGains of a cascade design: the paper's, or the current loop and timing of a
    thesis CDM cascade (its ``loop_parts.cascade``); None otherwise."""
    if design.gains is not None:
        return design.gains
    loop = getattr(design, "loop_parts", None)
    return loop.cascade if loop is not None else None


def _ref_meas_block(name, title, analysed, method, ref, meas, offset, unit, outputs, integrators=(),
                    state_names=()):
    """A (ref, meas) controller block rewritten for signals e = ref - meas, y = meas - offset."""
    signals = (Signal("e", ref, meas, description=f"error {ref} - {meas} [{unit}]"),
               Signal("y", meas, offset=offset, description=f"{meas} minus the operating point [{unit}]"))
    B, D, keep = from_reference_form(analysed)
    return Block(name=name, title=title, dt=analysed.dt, method=method, args=((ref, unit), (meas, unit)),
                 signals=tuple(signals[j] for j in keep), outputs=outputs, A=analysed.A, B=B,
                 C=analysed.C, D=D, integrators=integrators, state_names=state_names, analysed=analysed)


def current_block(design) -> Block:
    """Current PI (paper 000 Eqs. 12, 14 or the CDM PI of thesis Table 4.3, with the applied
    gains) at the current-loop sample time, discretised exactly as ``cascade.inner_loop_discrete``.

    v = V_0 + PI(i_ref - i_meas), V_0 = R I_0 (the coil voltage at the operating point, so the
    zero state is the operating point), clamped to +-V_dc; conditional integration.
    """
    from levtune.loop import cascade

    g, cfg = cascade_gains(design), design.config
    analysed = cascade.current_pi(g, g.current_kp, g.current_tn)
    i0 = design.operating_point.bias_current
    vdc = cfg.drive.dc_link
    out = (Output("v", "V", "coil voltage command", offset=g.resistance * i0, clamp=(-vdc, vdc)),)
    return _ref_meas_block("current", "current loop: PI", analysed, g.current_method, "i_ref", "i_meas",
                           i0, "A", out, ((0, 0),), ("integral of K_I e [V]",))


def _current_reference_output(design) -> Output:
    return Output("i_ref", "A", "current reference", offset=design.operating_point.bias_current,
                  clamp=tuple(design.config.drive.current_limits))


def gap_block(design) -> Block:
    """The air-gap law of a cascade design (``cascade_blocks``)."""
    return cascade_blocks(design)["gap"]


def _pid_block(design, p, law) -> Block:
    """Air-gap PID (paper 000 Eq. 37 with the derivative filter and form of the config) at the
    gap-loop sample time: i_ref = I_0 + PID(gap_ref - gap_meas, gap_meas - x0), clamped to
    drive.current_limits; conditional integration of the integral state. Behind an observer
    (``discrete.pid_velocity_block``) the derivative path reads vel_est instead."""
    g, op = p.cascade, design.operating_point
    out = (_current_reference_output(design),)
    if p.observer is None:
        return _ref_meas_block(
            "gap", f"air-gap loop: PID, derivative on {g.derivative_on}", law, g.gap_method, "gap_ref",
            "gap_meas", op.gap, "m", out, ((0, 0),), ("integral of e [m s]", "derivative filter state [m]"))
    # inputs (ref, meas, vel) with B_meas = -B_ref: the error e and the velocity estimate
    B, D = law.B[:, [0, 2]], law.D[:, [0, 2]]
    return Block(
        name="gap", title="air-gap loop: PID, derivative from the observer's velocity estimate",
        dt=law.dt, method=g.gap_method, args=(("gap_ref", "m"), ("gap_meas", "m"), ("vel_est", "m/s")),
        signals=(Signal("e", "gap_ref", "gap_meas", description="error gap_ref - gap_meas [m]"),
                 Signal("v", "vel_est", description="estimated velocity [m/s]")),
        outputs=out, A=law.A, B=B, C=law.C, D=D, integrators=((0, 0),),
        state_names=("integral of e [m s]",), analysed=law,
    )


def _pd_block(design, p, pd) -> Block:
    """The CDM PD (thesis Eq. 3.2) on the measured gap or on the observer's estimates."""
    op = design.operating_point
    title = "air-gap loop: CDM PD, approximate derivative (thesis Eq. 3.2)"
    if pd.inputs == ("pd.ref", "pd.meas"):
        return _ref_meas_block("gap", title, pd, p.pd_method, "gap_ref", "gap_meas", op.gap, "m",
                               (_current_reference_output(design),), (), ("derivative filter state [m]",))
    return Block(  # on the observer's estimates (pd_velocity_block)
        name="gap", title=title + ", on the observer's estimates", dt=pd.dt, method=p.pd_method,
        args=(("gap_ref", "m"), ("gap_est", "m"), ("vel_est", "m/s")),
        signals=(Signal("r", "gap_ref", offset=op.gap, description="gap_ref - x0 [m]"),
                 Signal("p", "gap_est", offset=op.gap, description="gap_est - x0 [m]"),
                 Signal("v", "vel_est", description="estimated velocity [m/s]")),
        outputs=(_current_reference_output(design),), A=pd.A, B=pd.B, C=pd.C, D=pd.D,
        state_names=("filtered velocity [m/s]",), analysed=pd,
    )


def _zero_current(design, analysed, method) -> Block:
    low, high = design.config.actuator.gap_range
    op = design.operating_point
    return Block(
        name="zero_current", title="zero-current loop: integrator", dt=analysed.dt,
        method=method, args=(("i_meas", "A"),),
        signals=(Signal("u", "i_meas", description="measured coil current [A]"),),
        outputs=(Output("gap_corr", "m", "gap reference correction", clamp=(low - op.gap, high - op.gap)),),
        A=analysed.A, B=analysed.B, C=analysed.C, D=analysed.D, integrators=((0, 0),),
        state_names=("-K_r integral of i [m]",), analysed=analysed,
    )


def zero_current_block(design) -> Block | None:
    """Zero-current integrator of paper 000 Fig. 5 at the gap-loop sample time
    (``cascade_blocks``): gap_corr = -K_r * integral(i_meas dt), added to the gap reference. It
    drives the absolute coil current to 0 A (the analysis linearises at I_0; both agree when
    I_0 = 0). The correction is clamped so that x0 + gap_corr stays inside actuator.gap_range."""
    return cascade_blocks(design).get("zero_current")


def _observer_block(design, analysed, method) -> Block:
    op = design.operating_point
    return Block(
        name="observer", title="Luenberger observer of (dx, dx') (ZOH of its dynamics)" if method == "zoh"
        else f"Luenberger observer of (dx, dx') ({method})", dt=analysed.dt, method=method,
        args=(("i_meas", "A"), ("gap_meas", "m")),
        signals=(Signal("i", "i_meas", offset=op.bias_current, description="i_meas - I_0 [A]"),
                 Signal("y", "gap_meas", offset=op.gap, description="gap_meas - x0 [m]")),
        outputs=(Output("gap_est", "m", "estimated air gap", offset=op.gap),
                 Output("vel_est", "m/s", "estimated gap velocity")),
        A=analysed.A, B=analysed.B, C=analysed.C, D=analysed.D,
        state_names=("estimated dx [m]", "estimated dx' [m/s]"), analysed=analysed,
    )


def cascade_blocks(design) -> dict[str, Block]:
    """A cascade's controllers: the blocks of ``assembly.gap_controller`` (the analysed
    objects): the current PI, the observer, the gap law (oscillator PID or CDM PD), the
    zero-current integrator and the DOB with its compensation, those the design has."""
    from levtune.loop.assembly import gap_controller

    p = design.loop_parts
    ctrl, _, _ = gap_controller(p, p.dt)
    by_input = {b.inputs[0].split(".")[0]: b for b in ctrl}
    op = design.operating_point
    out = {"current": current_block(design)}
    if "obs" in by_input:
        out["observer"] = _observer_block(design, by_input["obs"], p.observer_method)
    if "pd" in by_input:
        out["gap"] = _pd_block(design, p, by_input["pd"])
    else:
        out["gap"] = _pid_block(design, p, by_input["pid"])
    if "zc" in by_input:
        out["zero_current"] = _zero_current(design, by_input["zc"], p.zero_current_method)
    if "dob" in by_input:
        dob = by_input["dob"]
        # the compensation i_comp = i_ref - d_hat (static block [1, -1] of the analysis) folded in
        B = np.column_stack([np.zeros(dob.n_states), dob.B])
        D = np.column_stack([np.ones(1), -dob.D])
        out["dob"] = Block(
            name="dob", title="disturbance observer (thesis Eq. 4.20), compensated current command",
            dt=dob.dt, method=p.dob_method, args=(("i_ref", "A"), ("i_applied", "A"), ("gap_meas", "m")),
            signals=(Signal("c", "i_ref", offset=op.bias_current, description="gap controller output - I_0 [A]"),
                     Signal("u", "i_applied", offset=op.bias_current,
                            description="command applied this sample (the previous output) - I_0 [A]"),
                     Signal("y", "gap_meas", offset=op.gap, description="gap_meas - x0 [m]")),
            outputs=(Output("i_cmd", "A", "compensated current command i_ref - d_hat",
                            offset=op.bias_current, clamp=tuple(design.config.drive.current_limits)),),
            A=dob.A, B=B, C=-dob.C, D=D, state_names=("Q filter state 1", "Q filter state 2"), analysed=dob,
        )
    return out


def _state_feedback_blocks(design, p) -> dict[str, Block]:
    """Three-state / zero-power feedback: the blocks of ``assembly.state_feedback_controller``
    (the analysed objects), the observer exported on its own, the rest joined into one
    controller by ``lti.interconnect`` (the current set point i_set is I_0: deviation 0), with
    the set point gap_ref first (three-state feedback, thesis Eq. 3.14)."""
    from levtune.loop.assembly import state_feedback_controller
    from levtune.loop.lti import interconnect

    dt, op, cfg = p.dt, design.operating_point, design.config
    zero_power = p.kind == "zero-power"
    ctrl, wiring = state_feedback_controller(p, dt)
    out = {}
    observer = next((b for b in ctrl if b.inputs[0].startswith("obs.")), None)
    if observer is not None:
        # by identity: list.remove compares with ==, which a StateSpace (numpy fields) cannot do
        ctrl = [b for b in ctrl if b is not observer]
        out["observer"] = _observer_block(design, observer, p.observer_method)
        inputs = ["x_hat", "v_hat", "current"]
        args = [("gap_est", "m"), ("vel_est", "m/s"), ("i_meas", "A")]
        signals = [Signal("p", "gap_est", offset=op.gap, description="gap_est - x0 [m]"),
                   Signal("v", "vel_est", description="estimated velocity [m/s]")]
    else:
        inputs = ["gap", "current"]
        args = [("gap_meas", "m"), ("i_meas", "A")]
        signals = [Signal("y", "gap_meas", offset=op.gap, description="gap_meas - x0 [m]")]
    signals.append(Signal("i", "i_meas", offset=op.bias_current, description="i_meas - I_0 [A]"))
    integrators = ()
    states = []
    if zero_power:
        integrators = ((0, 0),)
        states.append("x_e, integral of (I_0 - i_meas) [A s]")
    if observer is None:
        states.append("previous gap_meas - x0 (backward difference) [m]")
    if not zero_power:
        inputs.insert(0, "gap_ref")
        args.insert(0, ("gap_ref", "m"))
        signals.insert(0, Signal("r", "gap_ref", offset=op.gap, description="gap_ref - x0 [m]"))
    joined = interconnect(ctrl, wiring, [*inputs, "i_set"], ["v"])
    joined = StateSpace(joined.A, joined.B[:, :-1], joined.C, joined.D[:, :-1], dt, tuple(inputs), joined.outputs)
    title = ("zero-power loop: four-state feedback with the current integral (thesis Eqs. 5.6-5.9)"
             if zero_power else "state feedback: three states (thesis Eq. 3.14)")
    vdc = cfg.drive.dc_link
    out["state_feedback"] = Block(
        name="state_feedback", title=title, dt=dt,
        method=(f"{p.ke_method} (current integral), " if zero_power else "")
        + ("velocity from the observer" if p.observer is not None else "velocity by backward difference"),
        args=tuple(args), signals=tuple(signals),
        outputs=(Output("v", "V", "coil voltage command", offset=op.resistance * op.bias_current,
                        clamp=(-vdc, vdc)),),
        A=joined.A, B=joined.B, C=joined.C, D=joined.D, integrators=integrators, state_names=tuple(states),
        analysed=joined,
    )
    return out


def blocks(design) -> dict[str, Block]:
    """Every controller of a design, by name, in the order the header lists them."""
    p = design.loop_parts
    if p.kind in ("paper-cascade", "cdm-cascade"):
        return cascade_blocks(design)
    if p.kind in ("state-feedback", "zero-power"):
        return _state_feedback_blocks(design, p)
    raise ConfigError(f"levtune cannot export a {p.kind!r} design yet")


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
        self.arg_names = block.arg_names
        # the plan's rows as (from a state, index, coefficient or None for exactly 1)
        self._outputs = [_row(terms) for terms in self.plan.outputs]
        self._states = [_row(terms) for terms in self.plan.states]
        self.reset()

    def reset(self) -> None:
        """The init function: every state 0 (the operating point)."""
        self.x = [f32(0.0)] * self.block.n_states

    def step(self, *args) -> np.ndarray:
        """One sample: absolute arguments in ``block.args`` order -> absolute outputs (float32)."""
        return np.array(self.update(*args), dtype=np.float32)

    def update(self, *args) -> list:
        """:meth:`step` with the outputs as a list of float32 scalars."""
        args = [f32(a) for a in args]
        s = []
        for plus, minus, offset in self._signals:
            if minus is not None:
                s.append(args[plus] - args[minus])
            elif offset != 0:
                s.append(args[plus] - offset)
            else:
                s.append(args[plus])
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
        return y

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
        result["duty"] = duty_from_voltage(out[:, 0], dc_link)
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
