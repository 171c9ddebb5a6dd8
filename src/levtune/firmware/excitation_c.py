"""The C of the excitation generator (levtune.firmware.excitation): its constants, state struct,
init and step function, float32, the operations in the order the Python reference runs them."""

from __future__ import annotations

from levtune.firmware.c_writer import Writer, c_float
from levtune.firmware.excitation import SINE_COEFFICIENTS, Plan

_INJECTION = {
    "gap_sensor": "i_ref = {x}gap_step(&gs, gap_ref, gap_meas + e);   (every gap-loop reader: gap_meas + e)",
    "current_command": "i_cmd = {x}gap_step(&gs, gap_ref, gap_meas) + e;   (after the clamp; the current "
                       "loop follows i_cmd)",
}


def emit(w: Writer, p: Plan, injection: str) -> None:
    """Write the excitation section: one <prefix>excitation_step per gap-loop sample."""
    x = w.prefix
    what = (f"multisine of {len(p.harmonics)} lines, period {p.period} samples (Schroeder phases)"
            if p.kind == "multisine" else
            f"log chirp, {p.settle} samples at 0, then {p.measure} samples of sweep, then 0")
    w.comment(
        f"Excitation for the frequency-response measurement (levtune [excitation]):\n{what}.",
        f"Call e = {x}excitation_step(&xs) once per gap-loop sample (the gap loop's sample time) and add\n"
        f"it at the injection point, {injection}:\n  " + _INJECTION[injection].format(x=x),
        "Same float32 operations as `levtune trace --loop excitation` (bit for bit with -ffp-contract=off);\n"
        "the sine is a degree-9 polynomial on [-1/4, 1/4] cycles, not sinf.",
    )
    w.define("EXC_TS", c_float(p.dt), "s, call period of excitation_step: the gap loop's sample time")
    for name, value in zip(("S1", "S3", "S5", "S7", "S9"), SINE_COEFFICIENTS):
        w.define(f"EXC_{name}", c_float(value), "sin(2 pi u) polynomial coefficient")
    if p.kind == "multisine":
        _multisine(w, p)
    else:
        _chirp(w, p)
    w.line()


def _sine(x: str, u: str) -> str:
    return (f"static inline float {x}excitation_sine(float x)\n{{\n"
            "    float u2, p;\n"
            "    if (x >= 0.5f) {\n        x = x - 1.0f;\n    }\n"
            "    if (x > 0.25f) {\n        x = 0.5f - x;\n    } else if (x < -0.25f) {\n        x = -0.5f - x;\n    }\n"
            "    u2 = x * x;\n"
            f"    p = {u}EXC_S9 * u2 + {u}EXC_S7;\n"
            f"    p = p * u2 + {u}EXC_S5;\n"
            f"    p = p * u2 + {u}EXC_S3;\n"
            f"    p = p * u2 + {u}EXC_S1;\n"
            "    return p * x;\n}\n")


def _multisine(w: Writer, p: Plan) -> None:
    x, u = w.prefix, w.up
    k = len(p.harmonics)
    w.define("EXC_LINES", f"{k}u", "lines of the multisine")
    w.define("EXC_PERIOD", f"{p.period}u", "N, gap-loop samples per period")
    w.define("EXC_INV_PERIOD", c_float(p.inv_period), "1/N")
    w.define("EXC_LINE_AMPLITUDE", c_float(p.line_amplitude), "amplitude of each line (injection unit)")
    w.define("EXC_AMPLITUDE", c_float(p.amplitude), "peak of the signal (injection unit)")
    w.line(f"static const uint32_t {x}excitation_harmonics[{k}] = {{{', '.join(f'{h}u' for h in p.harmonics)}}};")
    w.line(f"static const uint32_t {x}excitation_phases[{k}] = {{{', '.join(f'{ph}u' for ph in p.phases)}}};")
    w.line(f"typedef struct {{\n    uint32_t m[{k}]; /* phase indices (h_k n + p_k) mod N */\n}} {x}excitation_state;")
    w.line(_sine(x, u))
    w.line(f"static inline void {x}excitation_init({x}excitation_state *s)\n{{\n    uint32_t k;\n"
           f"    for (k = 0; k < {u}EXC_LINES; ++k) {{\n        s->m[k] = {x}excitation_phases[k];\n    }}\n}}\n")
    w.line(f"static inline float {x}excitation_step({x}excitation_state *s)\n{{\n"
           "    float e = 0.0f;\n    uint32_t k;\n"
           f"    for (k = 0; k < {u}EXC_LINES; ++k) {{\n"
           f"        e = e + {u}EXC_LINE_AMPLITUDE * {x}excitation_sine((float)s->m[k] * {u}EXC_INV_PERIOD);\n"
           f"        s->m[k] += {x}excitation_harmonics[k];\n"
           f"        if (s->m[k] >= {u}EXC_PERIOD) {{\n            s->m[k] -= {u}EXC_PERIOD;\n        }}\n"
           "    }\n    return e;\n}")


def _chirp(w: Writer, p: Plan) -> None:
    x, u = w.prefix, w.up
    w.define("EXC_SETTLE", f"{p.settle}u", "gap-loop samples at 0 before the sweep")
    w.define("EXC_MEASURE", f"{p.measure}u", "gap-loop samples of the sweep")
    w.define("EXC_AMPLITUDE", c_float(p.amplitude), "amplitude (injection unit)")
    w.define("EXC_INCREMENT", c_float(p.increment), "cycles per sample at the start, f_min T_s")
    w.define("EXC_RATIO", c_float(p.ratio), "increment ratio per sample, (f_max/f_min)^(1/(M - 1))")
    w.line(f"typedef struct {{\n    uint32_t wait; /* settle samples left */\n    uint32_t left; /* sweep samples left */\n"
           f"    float phase; /* cycles, [0, 1) */\n    float increment; /* cycles per sample */\n}} {x}excitation_state;")
    w.line(_sine(x, u))
    w.line(f"static inline void {x}excitation_init({x}excitation_state *s)\n{{\n    s->wait = {u}EXC_SETTLE;\n"
           f"    s->left = {u}EXC_MEASURE;\n    s->phase = 0.0f;\n    s->increment = {u}EXC_INCREMENT;\n}}\n")
    w.line(f"static inline float {x}excitation_step({x}excitation_state *s)\n{{\n"
           "    float e = 0.0f;\n"
           "    if (s->wait > 0u) {\n        s->wait--;\n    } else if (s->left > 0u) {\n"
           f"        e = {u}EXC_AMPLITUDE * {x}excitation_sine(s->phase);\n"
           "        s->phase = s->phase + s->increment;\n"
           "        if (s->phase >= 1.0f) {\n            s->phase = s->phase - 1.0f;\n        }\n"
           f"        s->increment = s->increment * {u}EXC_RATIO;\n"
           "        s->left--;\n    }\n"
           "    return e;\n}")
