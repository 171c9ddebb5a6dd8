"""The C of the scheduled controller in fixed point: the integer gain table, the integer lookup
and interpolation, and the step functions, exactly as ``schedule.fixedpoint`` computes them."""

from __future__ import annotations

from levtune.firmware.c_writer import (
    Writer,
    comment_text,
    emit_clamp,
    emit_return,
    emit_state,
    emit_state_update,
    step_opening,
)
from levtune.firmware.fixedpoint import FORMATS
from levtune.firmware.fixedpoint_c import ctype, emit_helpers, emit_signals, lit
from levtune.schedule.fixedpoint import FILTER_BITS, FRACTION_BITS, ONE, QScheduledBlock, QSchedule, QTable


def emit(w: Writer, qs: QSchedule) -> None:
    """Helpers, the table's lookup and the integer blocks into the header Writer ``w``."""
    sig_bits = FORMATS[qs.fmt][0]
    w.comment(
        f"FIXED POINT {qs.fmt}: every signal is an integer q with value = q * 2^E, signals and\n"
        f"multipliers {sig_bits}-bit, states int32, products and sums int64. A term is\n"
        "rshift_round(M * v, F) with M interpolated between breakpoints; rshift_round divides by 2^F\n"
        "rounding half away from zero (no right shift of a negative number).",
        "Scaling (LSB = 2^E):\n"
        + "".join(f"  {unit}: E = {e}, 1 LSB = {2.0 ** e:.6g} {unit}, full scale +-"
                  f"{(2 ** (sig_bits - 1) - 1) * 2.0 ** e:.6g} {unit}\n" for unit, e in qs.exponents.items()),
    )
    emit_helpers(w, qs.exponents, sig_bits)
    _lookup(w, qs)
    for q in qs.blocks.values():
        _block(w, qs, q)


def _array(ctype_name: str, name: str, values, note: str = "") -> str:
    text = f"static const {ctype_name} {name}[{len(values)}] = {{{', '.join(str(v) for v in values)}}};"
    return f"{text} /* {note} */" if note else text


def _lookup(w: Writer, qs: QSchedule) -> None:
    p, up = w.prefix, w.up
    t = ctype(qs.fmt)
    nearest = qs.interpolation == "nearest"
    w.define("SCHEDULE_POINTS", str(len(qs.gaps)), "breakpoints")
    w.define("SCHEDULE_W_ONE", f"({ONE})", f"w = 1 in Q{FRACTION_BITS}")
    w.define("SCHEDULE_INV_SHIFT", f"{qs.inverse_shift}u", f"S: inv_span[k] = round(2^({FRACTION_BITS} + S) / span)")
    w.line(_array(t, f"{p}schedule_gap", qs.gaps, f"m as q * 2^{qs.gap_exp}"))
    w.line(_array("int32_t", f"{p}schedule_inv_span", qs.inverse_spans, "1 / (g[k+1] - g[k]) in LSB, times 2^(30 + S)"))
    w.line()
    w.line(f"typedef struct {{\n    int k;     /* interval: between breakpoints k and k + 1 */\n"
           f"    int32_t w; /* weight toward k + 1, Q{FRACTION_BITS}: 0..{up}SCHEDULE_W_ONE */\n}} {p}schedule_at_t;")
    w.line()
    w.line(f"/* The interval and Q{FRACTION_BITS} weight of the scheduling variable sigma (m as q * 2^{qs.gap_exp}). */\n"
           f"static inline {p}schedule_at_t {p}schedule_at({t} sigma)\n{{")
    w.line(f"    {p}schedule_at_t at;\n    int k;\n    int64_t w;")
    w.line(f"    if (!(sigma > {p}schedule_gap[0])) {{\n        at.k = 0;\n        at.w = 0;\n        return at;\n    }}")
    w.line(f"    if (!(sigma < {p}schedule_gap[{up}SCHEDULE_POINTS - 1])) {{\n        at.k = {up}SCHEDULE_POINTS - 2;\n"
           f"        at.w = {up}SCHEDULE_W_ONE;\n        return at;\n    }}")
    w.line(f"    k = {up}SCHEDULE_POINTS - 2;")
    w.line(f"    while (k > 0 && {p}schedule_gap[k] > sigma) {{\n        k = k - 1;\n    }}")
    w.line(f"    w = {p}q_rshift(((int64_t)sigma - (int64_t){p}schedule_gap[k]) * (int64_t){p}schedule_inv_span[k], "
           f"{up}SCHEDULE_INV_SHIFT);")
    w.line(f"    if (w < 0) {{\n        w = 0;\n    }}\n    if (w > {up}SCHEDULE_W_ONE) {{\n"
           f"        w = {up}SCHEDULE_W_ONE;\n    }}")
    if nearest:
        w.line(f"    w = (w >= {up}SCHEDULE_W_ONE / 2) ? {up}SCHEDULE_W_ONE : 0; /* nearest breakpoint */")
    w.line("    at.k = k;\n    at.w = (int32_t)w;\n    return at;\n}")
    w.line()
    for bits in sorted({16 if FORMATS[qs.fmt][1] == 16 else 32, 32}):
        w.line(f"/* One table between breakpoints at.k and at.k + 1: t[k] + rshift_round(w (t[k+1] - t[k]), "
               f"{FRACTION_BITS}). */\n"
               f"static inline int64_t {p}schedule_q{bits}(const int{bits}_t *t, {p}schedule_at_t at)\n{{")
        if nearest:
            w.line(f"    return (int64_t)((at.w == {up}SCHEDULE_W_ONE) ? t[at.k + 1] : t[at.k]);\n}}")
        else:
            w.line(f"    return (int64_t)t[at.k] + {p}q_rshift((int64_t)at.w * ((int64_t)t[at.k + 1] - (int64_t)t[at.k]), "
                   f"{FRACTION_BITS}u);\n}}")
        w.line()
    if qs.variable == "measured":
        g = qs.guard_bits
        w.define("SCHEDULE_FILTER_A", f"({qs.filter_coefficient})", f"a = A / 2^{FILTER_BITS}, a = 1 - exp(-T/filter_tau)")
        w.define("SCHEDULE_FILTER_ONE", f"((int64_t){1 << g})", f"2^G, G = {g} guard bits of the filter state")
        w.line(f"/* The filtered measured gap: z, value z * 2^({qs.gap_exp} - G), moves as\n"
               f"   z = z + rshift_round(A (gap_meas 2^G - z), {FILTER_BITS}); sigma = rshift_round(z, G). Start z with\n"
               f"   {p}schedule_filter_start(gap at rest); call once per gap-loop sample, before {p}schedule_at. */\n"
               f"static inline int32_t {p}schedule_filter_start({t} gap)\n{{\n"
               f"    return (int32_t)((int64_t)gap * {up}SCHEDULE_FILTER_ONE);\n}}\n")
        sat = f"{p}q_sat16" if FORMATS[qs.fmt][0] == 16 else f"{p}q_sat32"
        w.line(f"static inline {t} {p}schedule_filter(int32_t *z, {t} gap_meas)\n{{\n"
               f"    *z = {p}q_sat32((int64_t)*z + {p}q_rshift({up}SCHEDULE_FILTER_A * ((int64_t)gap_meas * "
               f"{up}SCHEDULE_FILTER_ONE - (int64_t)*z), {FILTER_BITS}u));\n"
               f"    return {sat}({p}q_rshift((int64_t)*z, {g}u));\n}}")
        w.line()


def _table_name(w: Writer, name: str, kind: str, row: int, t: QTable) -> str:
    """The array of table ``t`` in ``row`` of the output (kind "out") or state update rows."""
    mat = ("C" if t.variable[0] == "x" else "D") if kind == "out" else ("A" if t.variable[0] == "x" else "B")
    return f"{w.prefix}{name}_{mat}_{row}_{t.variable[1]}"


def _block(w: Writer, qs: QSchedule, q: QScheduledBlock) -> None:
    p, up = w.prefix, w.up
    b = q.block
    B = b.name.upper()
    t = ctype(q.fmt)
    sig_bits, mult_bits = FORMATS[q.fmt]
    mtype = f"int{16 if mult_bits == 16 else 32}_t"
    sat = f"{p}q_sat16" if sig_bits == 16 else f"{p}q_sat32"
    w.comment(
        f"{b.title} in {q.fmt}, scheduled over {len(qs.gaps)} breakpoints, sample time {b.dt:g} s.",
        "out = trim + C x + D s,  x <- A x + B s,  signals s = [" + ", ".join(sg.name for sg in b.signals) + "]",
        "Arguments: " + ", ".join(f"{a} [{u}] as q * 2^{e}" for (a, u), e in zip(b.args, q.arg_exp)),
        "Outputs: " + ", ".join(f"{o.name} [{o.unit}] as q * 2^{e}" for o, e in zip(b.outputs, q.output_exp)),
        "States: " + (", ".join(f"x[{i}] * 2^{e} (|x| <= {bd:.3g})"
                                for i, (e, bd) in enumerate(zip(q.state_exp, q.state_bound))) or "none"),
        f"Each table `{p}{b.name}_<matrix>_<row>_<column>` holds the multipliers M_k of one coefficient\n"
        "over the breakpoints with its shift F in the step function: coefficient = M / 2^F in\n"
        "integer units (destination LSB per source LSB); a coefficient equal at every breakpoint\n"
        "is written as a constant. The trims are int32 tables in the output's format.",
        f"Coefficient rounding: at most {q.max_relative_coefficient_error:.3g} relative (over every breakpoint).",
    )
    for o, c in zip(b.outputs, q.output_clamp):
        if c is not None and o.clamp is not None:
            w.define(f"{B}_{o.name.upper()}_QMIN", f"({c[0]})", f"{o.clamp[0]:.6g} {o.unit}")
            w.define(f"{B}_{o.name.upper()}_QMAX", f"({c[1]})", f"{o.clamp[1]:.6g} {o.unit}")
    for kind, rows in (("out", q.outputs), ("state", q.states)):
        for i, tables in enumerate(rows):
            for tt in tables:
                if not tt.constant:
                    w.line(_array(mtype, _table_name(w, b.name, kind, i, tt), tt.multipliers, f"/ 2^{tt.shift}"))
    for i, (o, trims) in enumerate(zip(b.outputs, q.trims)):
        w.line(_array("int32_t", f"{p}{b.name}_trim_{i}", trims, f"{comment_text(o.name)} as q * 2^{q.output_exp[i]}"))
    w.line()
    n = b.n_states
    state_type = emit_state(w, b.name, n, "int32_t", "0")
    single = len(b.outputs) == 1
    w.line(step_opening(w, b.name, state_type, t, b.arg_names, len(b.outputs), f"{p}schedule_at_t at, "))
    if not n:
        w.line("    (void)s; /* no states */")
    used = {tt.variable[1] for rows in (q.outputs, q.states) for r in rows for tt in r if tt.variable[0] == "s"}
    emit_signals(w, b, q.signal_offset, used)
    bits = 16 if mult_bits == 16 else 32

    def var(v):
        return f"(int64_t)s->x[{v[1]}]" if v[0] == "x" else b.signals[v[1]].name

    def expr(kind: str, row: int, tables) -> str:
        parts = []
        for tt in tables:
            if tt.identity:
                parts.append(var(tt.variable))
                continue
            m = lit(tt.multipliers[0]) if tt.constant else \
                f"{p}schedule_q{bits}({_table_name(w, b.name, kind, row, tt)}, at)"
            parts.append(f"{p}q_rshift({m} * {var(tt.variable)}, {tt.shift}u)")
        return " + ".join(parts) if parts else "0"

    frozen = {out for _, out, _ in q.freeze}
    for i, tables in enumerate(q.outputs):
        o = b.outputs[i]
        w.line(f"    int64_t y{i} = {expr('out', i, tables)} + {p}schedule_q32({p}{b.name}_trim_{i}, at);")
        if q.output_clamp[i] is not None:
            emit_clamp(w, f"y{i}", f"{up}{B}_{o.name.upper()}_QMIN", f"{up}{B}_{o.name.upper()}_QMAX",
                       f"sat{i}" if i in frozen else None)
    if n:
        w.line(f"    int32_t x_next[{n}];")
    emit_state_update(w, [f"{p}q_sat32({expr('state', i, tables)})" for i, tables in enumerate(q.states)], q.freeze)
    emit_return(w, [f"{sat}(y{i})" for i in range(len(b.outputs))], single)
