"""C text for the headers: safe comments and identifiers, float32 literals, the line writer,
and the C of one controller block (state struct, init, step function), shared by the float
and the fixed-point emitters."""

from __future__ import annotations

import re
import unicodedata

import numpy as np

from levtune.errors import ConfigError
from levtune.firmware import reference

_COMMENT_SAFE = re.compile(r"[^A-Za-z0-9 .,:;_+=()<>#%&@!$^~|{}\[\]'\"-]")


_SPELLED = str.maketrans({"≥": ">=", "≤": "<=", "°": " deg", "µ": "u", "±": "+-", "α": "alpha", "ζ": "zeta"})
"""The symbols of levtune's own messages, spelled in ASCII (a check finding in a header)."""


def comment_text(text: str, limit: int = 80) -> str:
    """``text`` made safe inside a C block comment and a string literal: ASCII only (levtune's
    symbols spelled out, ``_SPELLED``; accents dropped), no '*', '/', '\\', '?' (trigraphs),
    quotes or control characters."""
    ascii_text = unicodedata.normalize("NFKD", str(text).translate(_SPELLED)).encode("ascii", "ignore").decode("ascii")
    safe = _COMMENT_SAFE.sub("_", ascii_text).replace('"', "_")
    return safe[:limit]


def c_identifier(text: str) -> str:
    """``text`` as a C identifier part: ASCII letters, digits and '_', never starting with a digit."""
    ascii_text = unicodedata.normalize("NFKD", str(text)).encode("ascii", "ignore").decode("ascii")
    ident = re.sub(r"[^A-Za-z0-9_]", "_", ascii_text).strip("_") or "config"
    return f"C_{ident}" if ident[0].isdigit() else ident


def c_float(value) -> str:
    """A float32 C literal: the shortest decimal that reads back as the same float32, 'f' suffix,
    parenthesised when negative."""
    v = np.float32(value)
    if not np.isfinite(v):
        raise ConfigError(f"value {float(value)!r} has no float32 representation")
    text = reference.float32_text(v)
    if "." not in text and "e" not in text:
        text += ".0"
    return f"({text}f)" if text.startswith("-") else f"{text}f"


class Writer:
    """Lines of C with a macro helper that aligns comments."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.up = prefix.upper()
        self.lines: list[str] = []

    def line(self, text: str = "") -> None:
        self.lines.append(text.rstrip())

    def comment(self, *paragraphs: str) -> None:
        for p in paragraphs:  # levtune's own text; config strings pass comment_text first
            if "/*" in p or "*/" in p or "??" in p:
                raise ValueError(f"comment text would break the C comment: {p!r}")
        self.line("/*")
        for p in paragraphs:
            for row in p.splitlines() or [""]:
                self.line(f" * {row}" if row else " *")
        self.line(" */")

    def define(self, name: str, value: str, note: str = "") -> None:
        text = f"#define {self.up}{name} {value}"
        if note:
            text = f"{text:<48} /* {note} */"
        self.line(text)

    def text(self) -> str:
        out, blank = [], False
        for row in self.lines:  # no runs of blank lines
            if row == "" and blank:
                continue
            out.append(row)
            blank = row == ""
        return "\n".join(out).strip("\n") + "\n"


def margins_text(a) -> str:
    if not a.stable:
        return "UNSTABLE"
    def db(v):
        return "inf" if not np.isfinite(v) else f"{v:.2f}"

    return (f"stable; phase margin {a.phase_margin_deg:.1f} deg, gain margins {db(a.gain_margin_lower_db)} dB "
            f"down / {db(a.gain_margin_upper_db)} dB up,\ndelay margin {a.delay_margin_s * 1e3:.3g} ms, "
            f"Ms {a.peak_sensitivity:.2f} (ISO 14839-3 zone {a.iso14839_zone})")


def method_text(method: str) -> str:
    return f"discretised by {method}" if method in ("tustin", "backward-euler", "zoh") else method


def block_c(w: Writer, block: reference.Block) -> None:
    """Coefficient macros, state struct, init and step function of one block (float32)."""
    B = block.name.upper()
    plan = reference.plan(block)
    m32 = reference.coefficients32(block)
    w.comment(
        f"{block.title}, sample time {block.dt:g} s, {method_text(block.method)}.",
        "Block (deviations from the operating point):\n"
        "  out = C x + D s,  x <- A x + B s,  with signals s = ["
        + ", ".join(s.name for s in block.signals) + "]\n"
        + "".join(f"  {s.name}: {comment_text(s.description, 200)}\n" for s in block.signals)
        + "".join(f"  x[{i}]: {comment_text(n, 200)}\n" for i, n in enumerate(block.state_names))
        + "".join(
            f"  output {o.name}: {comment_text(o.description, 200)} [{o.unit}] = "
            + (f"{o.offset:.9g} + out" if o.offset else "out")
            + (f", clamped to [{o.clamp[0]:.9g}, {o.clamp[1]:.9g}]" if o.clamp else "") + "\n"
            for o in block.outputs)
        + (f"Anti-windup: conditional integration - x[{', '.join(str(f[0]) for f in plan.freeze)}] keeps its "
           "value while the output\nis clamped and its update would push the output further into the clamp.\n"
           if plan.freeze else ""),
    )
    for o in block.outputs:
        if o.clamp is not None:
            w.define(f"{B}_{o.name.upper()}_MIN", c_float(o.clamp[0]), o.unit)
            w.define(f"{B}_{o.name.upper()}_MAX", c_float(o.clamp[1]), o.unit)
        if np.float32(o.offset) != 0:
            w.define(f"{B}_{o.name.upper()}_OFFSET", c_float(o.offset), f"{o.unit}, feed-forward")
    for sig in block.signals:
        if sig.minus is None and np.float32(sig.offset) != 0:
            w.define(f"{B}_{sig.name.upper()}_OFFSET", c_float(sig.offset), "operating point")
    for mat in ("A", "B", "C", "D"):
        matrix = m32[mat]
        for i in range(matrix.shape[0]):
            for j in range(matrix.shape[1]):
                w.define(f"{B}_{mat}_{i}_{j}", c_float(matrix[i, j]))
    if block.name == "dob" and block.analysed is not None and block.analysed.n_states == 2:
        _dob_biquads(w, block)
    w.line()
    n = block.n_states
    state_type = emit_state(w, block.name, n, "float", "0.0f", "states (see above)")

    def macro(t):
        mat, i, j = t.key
        return f"{w.up}{B}_{mat}_{i}_{j}"

    used = {t.variable[1] for rows in (plan.outputs, plan.states) for r in rows for t in r if t.variable[0] == "s"}
    signals = [block.signals[j] for j in sorted(used)]
    used_args = {s.plus for s in signals} | {s.minus for s in signals if s.minus}
    single = len(block.outputs) == 1
    w.line(f"/* {block.title}: absolute {', '.join(block.arg_names)} -> "
           + ", ".join(f"{o.name} [{o.unit}]" for o in block.outputs) + " */")
    w.line(step_opening(w, block.name, state_type, "float", block.arg_names, len(block.outputs)))
    if not n:
        w.line("    (void)s; /* no states */")
    for a in block.arg_names:
        if a not in used_args:
            w.line(f"    (void){a};")
    for s in signals:
        if s.minus is not None:
            rhs = f"{s.plus} - {s.minus}"
        elif np.float32(s.offset) != 0:
            rhs = f"{s.plus} - {w.up}{B}_{s.name.upper()}_OFFSET"
        else:
            rhs = s.plus
        w.line(f"    const float {s.name} = {rhs};")

    def var(v):
        return f"s->x[{v[1]}]" if v[0] == "x" else block.signals[v[1]].name

    def expr(terms):
        parts = [var(t.variable) if t.coefficient == 1 else f"{macro(t)} * {var(t.variable)}" for t in terms]
        return " + ".join(parts) if parts else "0.0f"

    out_names = [f"y{i}" for i in range(len(block.outputs))]
    for i, (o, terms) in enumerate(zip(block.outputs, plan.outputs)):
        w.line(f"    float {out_names[i]} = {expr(terms)};")
        if np.float32(o.offset) != 0:
            w.line(f"    {out_names[i]} = {out_names[i]} + {w.up}{B}_{o.name.upper()}_OFFSET;")
    if n:
        w.line(f"    float x_next[{n}];")
    frozen_outputs = {out for _, out, _ in plan.freeze}
    for i, o in enumerate(block.outputs):
        if o.clamp is not None:
            emit_clamp(w, out_names[i], f"{w.up}{B}_{o.name.upper()}_MIN", f"{w.up}{B}_{o.name.upper()}_MAX",
                       f"sat{i}" if i in frozen_outputs else None)
    emit_state_update(w, [expr(terms) for terms in plan.states], plan.freeze, explain=True)
    emit_return(w, out_names, single)


def emit_state(w: Writer, name: str, n_states: int, ctype: str, zero: str, note: str = "") -> str:
    """The state struct of block ``name`` (at least one entry, ``ctype``; ``note`` a comment on
    it) and its init function (every state ``zero``); returns the struct's type name."""
    state_type = f"{w.prefix}{name}_state"
    n = max(n_states, 1)
    w.line(f"typedef struct {{\n    {ctype} x[{n}];{f' /* {note} */' if note else ''}\n}} {state_type};")
    w.line()
    w.line(f"static inline void {w.prefix}{name}_init({state_type} *s)\n{{")
    for i in range(n):
        w.line(f"    s->x[{i}] = {zero};")
    w.line("}")
    w.line()
    return state_type


def step_opening(w: Writer, name: str, state_type: str, ctype: str, arg_names, n_outputs: int, lead: str = "") -> str:
    """The first lines of block ``name``'s step function: arguments and outputs of ``ctype``, a
    single output returned, several written to out[] (``emit_return``); ``lead``: parameters
    before the arguments (a schedule's ``at``)."""
    single = n_outputs == 1
    args = ", ".join(f"{ctype} {a}" for a in arg_names)
    extra = "" if single else f", {ctype} out[{n_outputs}]"
    return f"static inline {ctype if single else 'void'} {w.prefix}{name}_step({state_type} *s, {lead}{args}{extra})\n{{"


def emit_return(w: Writer, values, single: bool) -> None:
    """The end of a step function: a single output is returned, several go to out[] (the
    prototypes the step functions are declared with)."""
    if single:
        w.line(f"    return {values[0]};")
    else:
        for i, value in enumerate(values):
            w.line(f"    out[{i}] = {value};")
    w.line("}")
    w.line()


def emit_clamp(w: Writer, value: str, low: str, high: str, flag: str | None = None) -> None:
    """C that clamps the variable ``value`` to [low, high] (C expressions); ``flag``: an int it
    declares, set to 1 / -1 when the upper / lower limit acts (for the conditional integration)."""
    if flag is None:
        w.line(f"    if ({value} > {high}) {{\n        {value} = {high};\n"
               f"    }} else if ({value} < {low}) {{\n        {value} = {low};\n    }}")
        return
    w.line(f"    int {flag} = 0;")
    w.line(f"    if ({value} > {high}) {{\n        {value} = {high};\n        {flag} = 1;\n"
           f"    }} else if ({value} < {low}) {{\n        {value} = {low};\n        {flag} = -1;\n    }}")


def emit_state_update(w: Writer, next_values, freeze, explain: bool = False) -> None:
    """C of the state update: x_next[i] = next_values[i]; conditional integration (the Plan's
    freeze: a state keeps its value while its output is clamped and the update would drive it
    further into the clamp, reference.Controller.step); then s->x = x_next. ``explain``: a
    comment on each frozen state's sign."""
    for i, value in enumerate(next_values):
        w.line(f"    x_next[{i}] = {value};")
    for state, out, sign in freeze:
        rising, falling = (">", "<") if sign > 0 else ("<", ">")
        if explain:
            w.line(f"    /* C[{out}][{state}] {'>' if sign > 0 else '<'} 0: x[{state}] moving "
                   f"{'up' if sign > 0 else 'down'} raises the output */")
        w.line(f"    if ((sat{out} > 0 && x_next[{state}] {rising} s->x[{state}]) || "
               f"(sat{out} < 0 && x_next[{state}] {falling} s->x[{state}])) {{")
        w.line(f"        x_next[{state}] = s->x[{state}];")
        w.line("    }")
    for i in range(len(next_values)):
        w.line(f"    s->x[{i}] = x_next[{i}];")


def biquad(A, b, c, d) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of c (zI - A)^-1 b + d for a two-state discrete block:
    H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)."""
    a1 = -(A[0, 0] + A[1, 1])
    a2 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    # c adj(zI - A) b = c0 (b0 (z - a11) + a01 b1) + c1 (a10 b0 + b1 (z - a00))
    n1 = c[0] * b[0] + c[1] * b[1]
    n0 = (c[0] * (-A[1, 1] * b[0] + A[0, 1] * b[1]) + c[1] * (A[1, 0] * b[0] - A[0, 0] * b[1]))
    return (d, d * a1 + n1, d * a2 + n0, a1, a2)


def _dob_biquads(w: Writer, block) -> None:
    """The DOB's two paths as biquads, derived from its discrete matrices (documentation for
    biquad-based firmware; the step function below runs the state-space form)."""
    dob = block.analysed
    w.comment("DOB as biquads (from the same discrete matrices): d_hat = H_y(z) gap - H_u(z) i_applied,",
              "H(z) = (B0 + B1 z^-1 + B2 z^-2) / (1 + A1 z^-1 + A2 z^-2); H_u = Q(z), H_y = Q(z) G_po^-1(z)\n"
              "(CMSIS arm_biquad_cascade_df1_f32 expects {B0, B1, B2, -A1, -A2}).")
    for tag, col, sign in (("U", 0, -1.0), ("Y", 1, 1.0)):
        b0, b1, b2, a1, a2 = biquad(dob.A, dob.B[:, col], dob.C[0], dob.D[0, col])
        coeffs = (sign * b0, sign * b1, sign * b2, a1, a2)
        unit = "-" if tag == "U" else "A/m"
        for name, v in zip(("B0", "B1", "B2", "A1", "A2"), coeffs):
            w.define(f"DOB_{tag}_{name}", c_float(v), unit if name.startswith("B") else "-")
