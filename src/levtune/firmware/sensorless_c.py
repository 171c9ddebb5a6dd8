"""The C of the sensorless estimator (levtune.firmware.sensorless): its constants, state struct
and the four functions, float32, in the order the Python reference evaluates them."""

from __future__ import annotations

from levtune.firmware.c_writer import Writer, c_float
from levtune.firmware.sensorless import CURVATURE_VALID, Plan

_METHODS = ("single slope (w1 = 1 for duty >= 0.5, Sec. 4.1.1)", "double slope (w1 = 1/2)",
            "weighted slopes (w1 of Eq. 4.13)")


def emit(w: Writer, p: Plan, fixed=None) -> list[str]:
    """Write the estimator's section (``fixed``: a levtune.firmware.sensorless_q31.FixedPlan for
    the integer header); returns warnings for the header."""
    warnings = []
    x, u = w.prefix, w.up
    w.comment(
        "Sensorless air-gap estimator (thesis 001 Ch. 4): the gap from the current-ripple slopes.",
        f"Per PWM period: duty = {x}sensorless_begin_period(&es, duty_cmd); apply that duty; call\n"
        f"{x}sensorless_sample(&es, i) for each of the {p.samples} ADC samples from the rising edge; then\n"
        f"{x}sensorless_end_period(&es, est), est = {{gap [m], inductance [H], resistance [Ohm]}}.\n"
        "The estimate of period k feeds the gap loop at period k + 1 (one period of delay).",
        f"Method: {_METHODS[p.method]}. No sample buffers: per window its first sample and two sums.",
        "Every RESISTANCE_PERIODS periods begin_period forces duty 0.5 (a double-slope cycle) and\n"
        "end_period updates the resistance by Eq. 4.10 through the low pass (0 = no R estimate).",
        *(["Same float32 operations as `levtune trace --loop sensorless` (bit for bit with -ffp-contract=off)."]
          if fixed is None else _fixed_notes(fixed, x)))
    w.define("SL_SAMPLES", f"{p.samples}u", "ADC samples per PWM period")
    w.define("SL_BLANKING", f"{p.blanking}u", "samples dropped after each edge (eddy currents)")
    w.define("SL_METHOD", f"{p.method}", "0 single, 1 double, 2 weighted")
    w.define("SL_INV_DELTA_D", c_float(p.inv_delta_d), "1/delta D of Eq. 4.13")
    w.define("SL_VDC", c_float(p.dc_link), "V")
    w.define("SL_R_NOMINAL", c_float(p.resistance), "Ohm")
    w.define("SL_SLOPE_SCALE", c_float(p.slope_scale), "1/s, 6/T_s")
    w.define("SL_TS", c_float(p.sample_time), "s, ADC sample time")
    w.define("SL_CURVATURE", "1" if p.curvature else "0", "curvature correction (levtune)")
    for name, value, unit in zip("ABCD", p.inverse, ("m", "m H", "-", "H")):
        w.define(f"SL_INV_{name}", c_float(value), f"x = (A L + B)/(C L + D): {unit}")
    w.define("SL_RESISTANCE_PERIODS", f"{p.resistance_periods}u", "PWM periods per R update (T_R)")
    w.define("SL_R_BETA", c_float(p.beta), "1 - exp(-T_R/tau_R)")
    w.define("SL_R_MIN_CURRENT", c_float(p.min_current), "A, below: the update takes the nominal R")
    w.define("SL_GAP0", c_float(p.gap0), "m, estimate before the first period")
    w.define("SL_L0", c_float(p.inductance0), "H")
    if p.curvature and p.curvature_reach > CURVATURE_VALID:
        warnings.append(f"sensorless: the longest window is {p.curvature_reach:.3g} L/R long; the firmware's "
                        f"first-order curvature correction is exact to float32 below {CURVATURE_VALID}")
    if fixed is not None:
        _fixed_defines(w, fixed)
    w.line(float_functions(x, u, fixed is not None, fixed is not None and fixed.sum_shift > 0))
    if fixed is not None:
        w.line(_fixed_wrappers(x, u, fixed))
    w.line()
    return warnings


def _fixed_notes(f, x: str) -> list[str]:
    return [f"{f.fmt} header: {x}sensorless_sample takes the current as the integer q of this header's\n"
            f"current scaling (value = q * 2^{f.current_exp} A) and sums it exactly in int64 (no FPU work per\n"
            f"sample); begin_period takes and returns the Q{f.duty_bits} duty. The end of the period (once per\n"
            "PWM period) converts the exact sums to float32 and runs the float32 estimator: software\n"
            "float on parts without an FPU. est is float; sensorless_gap_q gives the gap as q of the header's\n"
            "gap scaling. The Python reference is levtune.firmware.sensorless_q31.IntEstimator."]


def _fixed_defines(w: Writer, f) -> None:
    w.define("SL_LSB", c_float(2.0 ** f.current_exp), "A per current q")
    w.define("SL_SUM_SHIFT", f"{f.sum_shift}u", "bits dropped from each difference before the sums")
    w.define("SL_LSB_SUM", c_float(2.0 ** (f.current_exp + f.sum_shift)), "A per summed q")
    w.define("SL_DUTY_LSB", c_float(2.0 ** -f.duty_bits), f"duty per Q{f.duty_bits} step")
    w.define("SL_GAP_SCALE", c_float(2.0 ** -f.gap_exp), "gap q per metre")
    w.define("SL_GAP_Q_MAX", c_float(f.gap_q_max), "largest gap q (saturation)")


def _fixed_wrappers(x: str, u: str, f) -> str:
    half = 1 << (f.duty_bits - 1)
    return f"""static inline int32_t {x}sensorless_begin_period({x}sensorless_state *s, int32_t duty)
{{
    (void){x}sensorless_plan_period(s, (float)duty * {u}SL_DUTY_LSB);
    if (s->r_cycle) {{
        return {half};
    }}
    return duty < 0 ? 0 : duty;
}}

static inline int32_t {x}sensorless_gap_q(const {x}sensorless_state *s)
{{
    float v = s->gap * {u}SL_GAP_SCALE;
    if (!(v < {u}SL_GAP_Q_MAX)) {{
        v = {u}SL_GAP_Q_MAX;
    }} else if (v < -{u}SL_GAP_Q_MAX) {{
        v = -{u}SL_GAP_Q_MAX;
    }}
    return (int32_t)(v >= 0.0f ? v + 0.5f : v - 0.5f);
}}"""


def float_functions(x: str, u: str, fixed: bool = False, shift: bool = False) -> str:
    """The state struct and functions (x: prefix, u: its upper case): float32 samples, or with
    ``fixed`` integer samples summed exactly in int64 and converted at the period's end (the
    float fields then hold the converted sums), see levtune.firmware.sensorless_q31."""
    begin = "plan_period" if fixed else "begin_period"
    ints = "    int32_t ref_q[2];   /* integer samples: first sample and exact sums */\n    int64_t sum_dq[2], sum_vdq[2];\n" \
        if fixed else ""
    reset = "        s->ref_q[i] = 0;\n        s->sum_dq[i] = 0;\n        s->sum_vdq[i] = 0;\n" if fixed else ""
    convert = ("    for (w = 0; w < 2; ++w) {{\n"
               f"        s->ref[w] = (float)s->ref_q[w] * {u}SL_LSB;\n"
               f"        s->sum_d[w] = (float)s->sum_dq[w] * {u}SL_LSB_SUM;\n"
               f"        s->sum_vd[w] = (float)s->sum_vdq[w] * {u}SL_LSB_SUM;\n"
               "    }}\n").replace("{{", "{").replace("}}", "}") if fixed else ""
    sample = _fixed_sample(x, u, shift) if fixed else _float_sample(x, u)
    return f"""typedef struct {{
    uint32_t k;         /* sample index in the period */
    uint32_t edge;      /* sample index of the falling edge */
    uint32_t n[2];      /* usable samples: rising, falling */
    uint32_t periods;   /* periods since the last resistance cycle */
    int r_cycle;        /* this period is a resistance cycle */
    float duty, w1;     /* the period's duty and the weight of L+ */
    float ref[2], sum_d[2], sum_vd[2];
    float r, gap, inductance;
{ints}}} {x}sensorless_state;

static inline float {x}sensorless_{begin}({x}sensorless_state *s, float duty)
{{
    float d = duty, w;
    int i;
    if (!(d >= 0.0f)) {{
        d = 0.0f;
    }} else if (d > 1.0f) {{
        d = 1.0f;
    }}
    s->r_cycle = 0;
#if {u}SL_RESISTANCE_PERIODS > 0u
    s->periods += 1u;
    if (s->periods >= {u}SL_RESISTANCE_PERIODS) {{
        s->periods = 0u;
        s->r_cycle = 1;
        d = 0.5f;
    }}
#endif
    s->duty = d;
    s->edge = (uint32_t)(d * (float){u}SL_SAMPLES + 0.5f);
    if (s->edge > {u}SL_SAMPLES) {{
        s->edge = {u}SL_SAMPLES;
    }}
    s->n[0] = s->edge > {u}SL_BLANKING ? s->edge - {u}SL_BLANKING : 0u;
    s->n[1] = {u}SL_SAMPLES - s->edge > {u}SL_BLANKING ? {u}SL_SAMPLES - s->edge - {u}SL_BLANKING : 0u;
#if {u}SL_METHOD == 0
    w = d >= 0.5f ? 1.0f : 0.0f;
#elif {u}SL_METHOD == 1
    w = 0.5f;
#else
    w = (d - 0.5f) * {u}SL_INV_DELTA_D + 0.5f;
    w = w > 1.0f ? 1.0f : (w < 0.0f ? 0.0f : w);
#endif
    if (s->n[0] < 2u) {{
        w = 0.0f;
    }} else if (s->n[1] < 2u) {{
        w = 1.0f;
    }}
    s->w1 = w;
    for (i = 0; i < 2; ++i) {{
        s->ref[i] = 0.0f;
        s->sum_d[i] = 0.0f;
        s->sum_vd[i] = 0.0f;
{reset}    }}
    s->k = 0u;
    return d;
}}

static inline void {x}sensorless_init({x}sensorless_state *s)
{{
    s->r = {u}SL_R_NOMINAL;
    s->gap = {u}SL_GAP0;
    s->inductance = {u}SL_L0;
    s->periods = 0u;
    (void){x}sensorless_{begin}(s, 0.5f);
    s->periods = 0u;
}}

{sample}static inline void {x}sensorless_end_period({x}sensorless_state *s, float est[3])
{{
    float ind[2] = {{0.0f, 0.0f}}, slope[2] = {{0.0f, 0.0f}}, mean[2] = {{0.0f, 0.0f}};
    float kappa[2] = {{1.0f, 1.0f}}, L;
    int w;
{convert}    for (w = 0; w < 2; ++w) {{
        float nf;
        if (s->n[w] < 2u) {{
            continue;
        }}
        nf = (float)s->n[w];
        slope[w] = s->sum_vd[w] * ({u}SL_SLOPE_SCALE / (nf * (nf * nf - 1.0f)));
        mean[w] = s->ref[w] + s->sum_d[w] / nf;
        ind[w] = ((w == 0 ? {u}SL_VDC : -{u}SL_VDC) - s->r * mean[w]) / slope[w];
#if {u}SL_CURVATURE
        {{
            float c = (nf * nf + 1.0f) * {c_float(1.0 / 60.0)};
            float line = ind[w];
            int it;
            for (it = 0; it < 2; ++it) {{
                float b = s->r * {u}SL_TS / ind[w];
                kappa[w] = 1.0f + b * b * c;
                ind[w] = line / kappa[w];
            }}
        }}
#endif
    }}
    if (s->w1 >= 1.0f) {{
        L = ind[0];
    }} else if (s->w1 <= 0.0f) {{
        L = ind[1];
    }} else {{
        L = s->w1 * ind[0] + (1.0f - s->w1) * ind[1];
    }}
    s->gap = ({u}SL_INV_A * L + {u}SL_INV_B) / ({u}SL_INV_C * L + {u}SL_INV_D);
    s->inductance = L;
    if (s->r_cycle && s->n[0] >= 2u && s->n[1] >= 2u) {{
        float up = slope[0] * kappa[0], down = slope[1] * kappa[1];
        float den = mean[0] * down - mean[1] * up;
        float spread = down - up;
        float limit = {u}SL_R_MIN_CURRENT * (spread < 0.0f ? -spread : spread);
        float target = ((den >= 0.0f ? den : -den) >= limit && den != 0.0f)
            ? {u}SL_VDC * (up + down) / den : {u}SL_R_NOMINAL;
        s->r = s->r + {u}SL_R_BETA * (target - s->r);
    }}
    est[0] = s->gap;
    est[1] = s->inductance;
    est[2] = s->r;
}}"""


def _window(u: str) -> str:
    """The C that picks a sample's window (0: rising, 1: falling, after the blanking of each
    edge) and its index j in it, or returns for a sample outside both."""
    return f"""    if (k >= {u}SL_BLANKING && k < s->edge) {{
        w = 0;
        j = k - {u}SL_BLANKING;
    }} else if (k >= s->edge + {u}SL_BLANKING && k < {u}SL_SAMPLES) {{
        w = 1;
        j = k - s->edge - {u}SL_BLANKING;
    }} else {{
        return;
    }}
"""


def _float_sample(x: str, u: str) -> str:
    return f"""static inline void {x}sensorless_sample({x}sensorless_state *s, float i)
{{
    uint32_t k = s->k++, j;
    int w;
    float d;
{_window(u)}    if (j == 0u) {{
        s->ref[w] = i;
    }}
    d = i - s->ref[w];
    s->sum_d[w] += d;
    s->sum_vd[w] += (float)((int32_t)(2u * j) - (int32_t)(s->n[w] - 1u)) * d;
}}

"""


def _fixed_sample(x: str, u: str, shift: bool = False) -> str:
    rounding = f"    d = {x}q_rshift(d, {u}SL_SUM_SHIFT);\n" if shift else ""
    return f"""static inline void {x}sensorless_sample({x}sensorless_state *s, int32_t i)
{{
    uint32_t k = s->k++, j;
    int w;
    int64_t d;
{_window(u)}    if (j == 0u) {{
        s->ref_q[w] = i;
    }}
    d = (int64_t)i - (int64_t)s->ref_q[w];
{rounding}    s->sum_dq[w] += d;
    s->sum_vdq[w] += (int64_t)((int32_t)(2u * j) - (int32_t)(s->n[w] - 1u)) * d;
}}

"""
