"""The C of the fixed-point (q15/q31) controllers: integer coefficient macros, state structs and
step functions exactly as ``fixedpoint.IntController`` computes them, and the ADC conversions."""

from __future__ import annotations

from levtune.firmware.fixedpoint import FORMATS, QBlock, QTerm, Quantised, sensor_terms


def ctype(fmt: str) -> str:
    return "int16_t" if FORMATS[fmt][0] == 16 else "int32_t"


def lit(v: int) -> str:
    return f"((int64_t){v})" if v < 0 else f"(int64_t){v}"


def emit(w, quantised: Quantised) -> None:
    """Helpers, scaling macros and integer blocks into the header Writer ``w``."""
    fmt = quantised.fmt
    p = w.prefix
    t = ctype(fmt)
    sig_bits = FORMATS[fmt][0]
    exps = quantised.exponents
    w.comment(
        f"FIXED POINT {fmt}: integer controllers for parts without an FPU.",
        "Every signal is an integer q with value = q * 2^E; every coefficient M / 2^F; each term is\n"
        "rshift_round(M * v, F) in int64, rounded half away from zero (no right shift of a negative\n"
        f"number). Signals and multipliers {sig_bits}-bit, states int32, products and sums int64.",
        "Scaling (LSB = 2^E):\n"
        + "".join(f"  {unit}: E = {e}, 1 LSB = {2.0 ** e:.6g} {unit}, full scale +-{(2 ** (sig_bits - 1) - 1) * 2.0 ** e:.6g} {unit}\n"
                  for unit, e in exps.items()),
        "Worst-case rounding: see each block (coefficient rounding on the largest signal plus\n"
        "0.5 LSB per rounded term, per step).",
        (f"Gap loop with the quantised gap PID, as run: {margins_text(quantised.gap_analysis)}."
         if quantised.gap_analysis is not None else
         "The loop with quantised coefficients is not re-analysed for this design kind; the\n"
         "coefficient rounding of each block is stated with it."),
    )
    emit_helpers(w, exps, sig_bits)
    for q in quantised.blocks.values():
        _emit_block(w, q)
    term, half, top = quantised.duty
    w.comment(f"Bipolar H-bridge duty in Q{sig_bits - 1} (2^{sig_bits - 1} = 1): duty = 0.5 + v / (2 V_dc), "
              f"clamped to [0, {top}].")
    w.line(f"static inline {t} {p}duty_from_voltage({t} v)\n{{\n"
           f"    int64_t d = (int64_t){half} + {_term_c(w, term, 'v')};\n"
           f"    return ({t})(d > {top} ? {top} : (d < 0 ? 0 : d));\n}}")
    w.line()


def emit_helpers(w, exps: dict[str, int], sig_bits: int) -> None:
    """The exponent macros and the integer helpers: rounding right shift, saturation."""
    p = w.prefix
    for unit, e in exps.items():
        name = {"m": "GAP", "A": "CURRENT", "V": "VOLTAGE", "m/s": "VELOCITY"}[unit]
        w.define(f"Q_{name}_EXP", f"({e})", f"{unit} = q * 2^E")
    w.line(f"static inline int64_t {p}q_rshift(int64_t v, unsigned int s)\n{{\n"
           "    int64_t half;\n    if (s == 0u) {\n        return v;\n    }\n"
           "    half = (int64_t)1 << (s - 1u);\n"
           "    return v >= 0 ? (v + half) >> s : -((half - v) >> s);\n}")
    w.line(f"static inline int32_t {p}q_sat32(int64_t v)\n{{\n"
           "    return v > INT32_MAX ? INT32_MAX : (v < INT32_MIN ? INT32_MIN : (int32_t)v);\n}")
    if sig_bits == 16:
        w.line(f"static inline int16_t {p}q_sat16(int64_t v)\n{{\n"
               "    return v > INT16_MAX ? INT16_MAX : (v < INT16_MIN ? INT16_MIN : (int16_t)v);\n}")
    w.line()


def margins_text(a) -> str:
    from levtune.firmware.c_writer import margins_text as margins

    return margins(a)


def _term_c(w, term: QTerm, var: str) -> str:
    if term.identity:
        return f"(int64_t){var}"
    return f"{w.prefix}q_rshift({lit(term.multiplier)} * {var}, {term.shift}u)"


def _emit_block(w, q: QBlock) -> None:
    from levtune.firmware.c_writer import emit_clamp, emit_return, emit_state, emit_state_update, step_opening

    b = q.block
    p, up = w.prefix, w.up
    B = b.name.upper()
    t = ctype(q.fmt)
    sig_bits = FORMATS[q.fmt][0]
    sat = f"{p}q_sat16" if sig_bits == 16 else f"{p}q_sat32"
    w.comment(
        f"{b.title} in {q.fmt}, sample time {b.dt:g} s ({b.method}): same block as the float header.",
        "Arguments: " + ", ".join(f"{a} [{u}] as q * 2^{e}" for (a, u), e in zip(b.args, q.arg_exp)),
        "Outputs: " + ", ".join(f"{o.name} [{o.unit}] as q * 2^{e}" for o, e in zip(b.outputs, q.output_exp)),
        "States: " + ", ".join(f"x[{i}] * 2^{e} (|x| <= {bd:.3g})" for i, (e, bd) in enumerate(zip(q.state_exp, q.state_bound))),
        f"Coefficient rounding: at most {q.max_relative_coefficient_error:.3g} relative.",
        "Worst-case rounding per step: "
        + ", ".join(f"{o.name} {err:.3g} {o.unit}" for o, err in zip(b.outputs, q.output_error))
        + "; " + ", ".join(f"x[{i}] {err:.3g}" for i, err in enumerate(q.state_error)) + " (state units).",
        "Input quantisation (half an LSB on each argument, through the feedthrough): "
        + ", ".join(f"{o.name} {err:.3g} {o.unit}" for o, err in zip(b.outputs, q.input_error)) + ".",
    )
    for i, (o, c) in enumerate(zip(b.outputs, q.output_clamp)):
        if c is not None and o.clamp is not None:  # c is o.clamp in integer units: both or neither
            w.define(f"{B}_{o.name.upper()}_QMIN", f"({c[0]})", f"{o.clamp[0]:.6g} {o.unit}")
            w.define(f"{B}_{o.name.upper()}_QMAX", f"({c[1]})", f"{o.clamp[1]:.6g} {o.unit}")
    n = b.n_states
    state_type = emit_state(w, b.name, n, "int32_t", "0")
    single = len(b.outputs) == 1
    w.line(step_opening(w, b.name, state_type, t, b.arg_names, len(b.outputs)))
    if not n:
        w.line("    (void)s; /* no states */")
    used = {tt.variable[1] for rows in (q.outputs, q.states) for r in rows for tt in r if tt.variable[0] == "s"}
    emit_signals(w, b, q.signal_offset, used)

    def var(v):
        return f"(int64_t)s->x[{v[1]}]" if v[0] == "x" else b.signals[v[1]].name

    def expr(terms):
        parts = [(var(tt.variable) if tt.identity else
                  f"{p}q_rshift({lit(tt.multiplier)} * {var(tt.variable)}, {tt.shift}u)") for tt in terms]
        return " + ".join(parts) if parts else "0"

    frozen = {out for _, out, _ in q.freeze}
    for i, terms in enumerate(q.outputs):
        o = b.outputs[i]
        w.line(f"    int64_t y{i} = {expr(terms)}" + (f" + {lit(q.output_offset[i])};" if q.output_offset[i] else ";"))
        if q.output_clamp[i] is not None:
            emit_clamp(w, f"y{i}", f"{up}{B}_{o.name.upper()}_QMIN", f"{up}{B}_{o.name.upper()}_QMAX",
                       f"sat{i}" if i in frozen else None)
    if n:
        w.line(f"    int32_t x_next[{n}];")
    emit_state_update(w, [f"{p}q_sat32({expr(terms)})" for terms in q.states], q.freeze)
    emit_return(w, [f"{sat}(y{i})" for i in range(len(b.outputs))], single)


def emit_signals(w, b, signal_offset, used) -> None:
    """The step function's int64 signals (those in ``used``, by index) from its integer
    arguments, then a (void) for each argument none of them reads."""
    used_args = set()
    for j, (sig, off) in enumerate(zip(b.signals, signal_offset)):
        if j not in used:
            continue
        if sig.minus is not None:
            rhs = f"(int64_t){sig.plus} - (int64_t){sig.minus}"
            used_args |= {sig.plus, sig.minus}
        elif off:
            rhs = f"(int64_t){sig.plus} - {lit(off)}"
            used_args.add(sig.plus)
        else:
            rhs = f"(int64_t){sig.plus}"
            used_args.add(sig.plus)
        w.line(f"    const int64_t {sig.name} = {rhs};")
    for a in b.arg_names:
        if a not in used_args:
            w.line(f"    (void){a};")


def emit_sensors(w, scales: dict, fmt: str, design) -> None:
    t = ctype(fmt)
    sat = f"{w.prefix}q_sat16" if FORMATS[fmt][0] == 16 else f"{w.prefix}q_sat32"
    for name, (term, off, e) in sensor_terms(scales, fmt, design).items():
        w.line(f"/* {name}: ADC counts -> q * 2^{e} */")
        w.line(f"static inline {t} {w.prefix}{name}_from_counts(uint32_t counts)\n{{\n"
               f"    return {sat}({_term_c(w, term, '(int64_t)counts')} + {lit(off)});\n}}")
        w.line()
