"""The C of the sensorless estimator (levtune.firmware.sensorless): its constants, state struct
and the four functions, float32, in the order the Python reference evaluates them."""

from __future__ import annotations

from levtune.firmware.c_writer import Writer, c_float
from levtune.firmware.sensorless import CURVATURE_VALID, Plan

_METHODS = ("single slope (w1 = 1 for duty >= 0.5, Sec. 4.1.1)", "double slope (w1 = 1/2)",
            "weighted slopes (w1 of Eq. 4.13)")


def emit(w: Writer, p: Plan, fixed: str | None = None) -> list[str]:
    """Write the estimator's section; returns warnings for the header."""
    if fixed is not None:
        from levtune.firmware import sensorless_q31

        return sensorless_q31.emit(w, p, fixed)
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
        "Same float32 operations as `levtune trace --loop sensorless` (bit for bit with -ffp-contract=off).")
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
    w.line(f"""typedef struct {{
    uint32_t k;         /* sample index in the period */
    uint32_t edge;      /* sample index of the falling edge */
    uint32_t n[2];      /* usable samples: rising, falling */
    uint32_t periods;   /* periods since the last resistance cycle */
    int r_cycle;        /* this period is a resistance cycle */
    float duty, w1;     /* the period's duty and the weight of L+ */
    float ref[2], sum_d[2], sum_vd[2];
    float r, gap, inductance;
}} {x}sensorless_state;

static inline float {x}sensorless_begin_period({x}sensorless_state *s, float duty)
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
    }}
    s->k = 0u;
    return d;
}}

static inline void {x}sensorless_init({x}sensorless_state *s)
{{
    s->r = {u}SL_R_NOMINAL;
    s->gap = {u}SL_GAP0;
    s->inductance = {u}SL_L0;
    s->periods = 0u;
    (void){x}sensorless_begin_period(s, 0.5f);
    s->periods = 0u;
}}

static inline void {x}sensorless_sample({x}sensorless_state *s, float i)
{{
    uint32_t k = s->k++, j;
    int w;
    float d;
    if (k >= {u}SL_BLANKING && k < s->edge) {{
        w = 0;
        j = k - {u}SL_BLANKING;
    }} else if (k >= s->edge + {u}SL_BLANKING && k < {u}SL_SAMPLES) {{
        w = 1;
        j = k - s->edge - {u}SL_BLANKING;
    }} else {{
        return;
    }}
    if (j == 0u) {{
        s->ref[w] = i;
    }}
    d = i - s->ref[w];
    s->sum_d[w] += d;
    s->sum_vd[w] += (float)((int32_t)(2u * j) - (int32_t)(s->n[w] - 1u)) * d;
}}

static inline void {x}sensorless_end_period({x}sensorless_state *s, float est[3])
{{
    float ind[2] = {{0.0f, 0.0f}}, slope[2] = {{0.0f, 0.0f}}, mean[2] = {{0.0f, 0.0f}};
    float kappa[2] = {{1.0f, 1.0f}}, L;
    int w;
    for (w = 0; w < 2; ++w) {{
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
}}""")
    w.line()
    return warnings
