"""The sensorless sections of ``levtune design`` (thesis 001 Ch. 4), for a config with
[sensorless]: the noise budget at the operating point, against the duty and across gap_range,
where the simplifications stop holding, and the suggested T_pwm, blanking and delta D."""

from __future__ import annotations

import numpy as np

from levtune.report.format import quantity_table, eng, jsonable
from levtune.synthesis import sensorless as est
from levtune.synthesis import sensorless_budget as nb
from levtune.synthesis import sensorless_limits as lim

DUTIES = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
"""The duties of the sigma_x-against-duty table (Sec. 4.1.7 sweeps 0.5 to 0.82)."""
GAP_POINTS = 5
DRIFT = 0.3
"""The resistance drift [Ohm] of thesis Fig. 4.10 (temperature rise levitating at 9.5 mm)."""
LABELS = {"single-slope": "single", "double-slope": "double", "weighted": "weighted"}


def summary(d) -> dict:
    """Every number of the sensorless sections, SI units (the JSON object)."""
    s = est.setup(d.config)
    op = d.operating_point
    x0, i0 = float(op.gap), float(op.bias_current)
    a0 = float(nb.operating_duty(s, i0))
    here = nb.budget(s, a0, i0, x0)
    methods = {m: nb.budget(s, a0, i0, x0, m) for m in est.METHODS}
    duties = np.array(DUTIES)
    low, high = d.config.actuator.gap_range
    gaps = np.linspace(low, high, GAP_POINTS)
    from levtune.plant.profile import holding_current

    currents = np.asarray(holding_current(s.plant_profile, op.weight, gaps), dtype=float)
    gap_duties = nb.operating_duty(s, currents)
    crossing = nb.crossing_duty(s, x0, i0)
    crossing_steady = nb.crossing_duty(s, x0)
    target = s.target_gap_noise
    period = nb.shortest_period(s, x0, i0, target)
    crossover = float(d.closed_loop.crossover)
    age = nb.estimate_age(s, op)
    age_suggested = nb.estimate_age(nb.with_period(s, period), op) if np.isfinite(period) else float("nan")
    line = lim.straight_line_bias(s, a0, i0, x0)
    r_noise = lim.resistance_noise(s, i0, x0)
    true_x = s.plant_profile.inverse(s.plant_profile.inductance(x0))
    return {
        "method": s.method, "delta_d": s.delta_d, "period": s.period, "adc_sample_time": s.sample_time,
        "samples_per_period": s.samples, "blanking": s.blanking_time, "blanking_samples": s.blanking,
        "current_noise": s.current_noise, "curvature_correction": s.curvature_correction,
        "operating_point": {
            "gap": x0, "current": i0, "duty": a0, "inductance": float(here.inductance),
            "samples": [int(here.n_rising), int(here.n_falling)],
            "slopes": [float(here.slope_rising), float(here.slope_falling)],
            "sigma_slope": [float(here.sigma_slope_rising), float(here.sigma_slope_falling)],
            "sigma_inductance_windows": [float(here.sigma_l_rising), float(here.sigma_l_falling)],
            "weight": float(here.weight), "sigma_inductance": float(here.sigma_l), "dl_dx": float(here.dl_dx),
            "sigma_gap": float(here.sigma_x), "sigma_gap_by_method": {m: float(b.sigma_x) for m, b in methods.items()},
            "inverse_offset": float(s.profile.inverse(s.plant_profile.inductance(x0)) - true_x),
        },
        "against_duty": {"duty": duties, "current": i0, "sigma_gap": {
            m: nb.budget(s, duties, i0, x0, m).sigma_x for m in est.METHODS}},
        "across_gaps": {"gap": gaps, "current": currents, "duty": gap_duties, "sigma_gap": {
            m: nb.budget(s, gap_duties, currents, gaps, m).sigma_x for m in est.METHODS}},
        "crossing_duty": crossing, "crossing_duty_steady_current": crossing_steady,
        "limits": {
            "motional_speed_1pct": {m: float(lim.motional_speed(s, a0, i0, x0, m)) for m in est.METHODS},
            "motional_lead": float(lim.motional_lead(s, a0, i0, x0)),
            "straight_line_bias": {"inductance": float(line.inductance), "gap": float(line.gap),
                                   "slope": float(line.slope)},
            "resistance_drift": DRIFT,
            "resistance_drift_gap_shift": {m: float(lim.resistance_shift(s, a0, i0, x0, DRIFT, m))
                                           for m in est.METHODS},
        },
        "resistance_estimate": None if not np.isfinite(s.resistance_period) else {
            "period": s.resistance_period, "filter": s.resistance_filter, "min_current": s.resistance_min_current,
            "sigma_single": float(r_noise.single), "sigma_filtered": float(r_noise.filtered),
            "cycle_current_dip": float(lim.resistance_cycle_dip(s, i0, x0)),
            "cycle_force_dip": float(lim.resistance_cycle_dip(s, i0, x0)) * float(op.k_i),
        },
        "suggestions": {
            "delta_d": nb.suggested_delta_d(crossing), "target_gap_noise": target, "period": period,
            "blanking": nb.longest_blanking(s, x0, i0, target), "gap_loop_crossover": crossover,
            "estimate_age": age, "delay_phase_deg": float(np.degrees(crossover * age)),
            "delay_phase_deg_suggested": float(np.degrees(crossover * age_suggested)) if np.isfinite(period) else None,
        },
    }


def sensorless_json(d) -> dict:
    """The "sensorless" object of ``levtune design --json`` (only with [sensorless])."""
    return jsonable(summary(d))


def _pair(values, unit, digits=4) -> str:
    return " / ".join(eng(v, unit, digits) for v in values)


def sensorless_tables(d, data: dict | None = None) -> list:
    """The sensorless tables of ``levtune design`` (only with [sensorless])."""
    data = summary(d) if data is None else data
    o, lm, sg = data["operating_point"], data["limits"], data["suggestions"]
    method = data["method"] + (f", δD = {data['delta_d']:g}" if data["method"] == "weighted" else "")
    t = quantity_table("Sensorless gap estimate (thesis 001 Ch. 4): noise budget at the operating point")
    t.add_row("method", method, "L = w1 L⁺ + (1 − w1) L⁻ (Eqs. 4.11-4.13)")
    t.add_row("PWM period / ADC sample time", f"{eng(data['period'], 's')} / {eng(data['adc_sample_time'], 's')}",
              f"{data['samples_per_period']} samples a period; blanking {eng(data['blanking'], 's')} "
              f"({data['blanking_samples']} samples) after each edge")
    t.add_row("current noise σ_i", eng(data["current_noise"], "A"), "white, per ADC sample")
    t.add_row("duty α0", f"{o['duty']:.4f}", f"Eq. 4.9 with V_av = R I0 (I0 = {eng(o['current'], 'A')})")
    t.add_row("usable samples N⁺ / N⁻", f"{o['samples'][0]} / {o['samples'][1]}", "rising / falling window")
    t.add_row("slopes s⁺ / s⁻", _pair(o["slopes"], "A/s"), "(±V_dc − R ī)/L0, noise-free")
    t.add_row("σ_slope⁺ / σ_slope⁻", _pair(o["sigma_slope"], "A/s"), "σ_i √(12/(N(N²−1)))/T_s (Eq. 4.7)")
    t.add_row("σ_L⁺ / σ_L⁻", _pair(o["sigma_inductance_windows"], "H"), "Eqs. 4.6, 4.8, first order")
    t.add_row("weight w1", f"{o['weight']:.3f}", "of L⁺")
    t.add_row("σ_L", eng(o["sigma_inductance"], "H"), f"{o['sigma_inductance'] / o['inductance']:.2e} of L0")
    t.add_row("dL/dx at the gap", eng(o["dl_dx"], "H/m"), "of the inverted profile x = f(L)")
    t.add_row("σ_x, gap estimate", eng(o["sigma_gap"], "m"), "available one PWM period later")
    t.add_row("age of the estimate when read", eng(data["suggestions"]["estimate_age"], "s"),
              f"T_pwm − t_c: it measures the gap at its windows' centre, {eng(data['period'] - data['suggestions']['estimate_age'], 's')} "
              "into its period (model (c) reads the gap that long ago)")
    by = o["sigma_gap_by_method"]
    t.add_row("σ_x single / double / weighted", " / ".join(eng(by[m], "m", 3) for m in est.METHODS),
              "the three methods here")
    if abs(o["inverse_offset"]) > 0:
        t.add_row("offset of the given inverse", eng(o["inverse_offset"], "m"), "x = f(L(x0)) − x0 ([sensorless.inverse])")
    r = data["resistance_estimate"]
    if r is not None:
        t.add_row("R estimate (Eq. 4.10)", f"every {eng(r['period'], 's')}, τ_R {eng(r['filter'], 's')}",
                  f"nominal R below |ī| = {eng(r['min_current'], 'A')}")
        t.add_row("  each cycle: current / force drop", f"{eng(r['cycle_current_dip'], 'A')} / "
                  f"{eng(r['cycle_force_dip'], 'N')}", f"by the end of its period at duty 0.5 (before the current loop acts); "
                  f"{abs(r['cycle_force_dip']) / d.operating_point.weight:.0%} of m g")
        if abs(o["current"]) < r["min_current"]:
            t.add_row("  at I0", "nominal R", "|I0| below resistance_min_current: Eq. 4.10 is not used here")
        else:
            t.add_row("  σ_R one cycle / filtered", f"{eng(r['sigma_single'], 'Ω')} / {eng(r['sigma_filtered'], 'Ω')}",
                      "duty 0.5 cycle at I0; low pass sqrt(β/(2−β))")
    tables = [t]

    t = quantity_table(f"Sensorless σ_x against the duty (I0 {eng(o['current'], 'A')} held, x0 {eng(o['gap'], 'm')})")
    t.columns[0].header, t.columns[1].header, t.columns[2].header = "duty α", "σ_x single / double / weighted", "best"
    sig = data["against_duty"]["sigma_gap"]
    for k, a in enumerate(data["against_duty"]["duty"]):
        values = [float(sig[m][k]) for m in est.METHODS]
        best = " = ".join(LABELS[m] for m, v in zip(est.METHODS, values) if v <= 1.001 * min(values))
        t.add_row(f"{a:g}", " / ".join(eng(v, "m", 3) for v in values), best)
    for key, where in (("crossing_duty", "at I0 held"), ("crossing_duty_steady_current",
                                                          "at each duty's steady current V_dc(2α−1)/R, the conditions "
                                                          "of thesis Sec. 4.1.7 (Fig. 4.18: about 0.7)")):
        crossing = data[key]
        t.add_row("single beats double above", f"{crossing:.3f}" if np.isfinite(crossing) else "never", where)
    tables.append(t)

    t = quantity_table("Sensorless σ_x across gap_range (holding current, its steady duty)")
    t.columns[0].header, t.columns[1].header, t.columns[2].header = "gap", "σ_x single / double / weighted", "current, duty"
    g = data["across_gaps"]
    for k, x in enumerate(g["gap"]):
        values = [float(g["sigma_gap"][m][k]) for m in est.METHODS]
        t.add_row(eng(x, "m"), " / ".join(eng(v, "m", 3) for v in values), f"{eng(g['current'][k], 'A')}, α {g['duty'][k]:.3f}")
    tables.append(t)

    t = quantity_table("Sensorless simplifications and where they stop holding")
    speeds = lm["motional_speed_1pct"]
    t.add_row("motional term i L′ ẋ dropped (Eq. 4.3)", " / ".join(eng(speeds[m], "m/s", 3) for m in est.METHODS),
              "speed for a 1 % L error, single / double / weighted (thesis: |ẋ| ≈ 0.05 m/s)")
    t.add_row("  the same as a lead", eng(lm["motional_lead"], "s"),
              "x̂ ≈ x + τ ẋ: reads the gap that far ahead (against its age; not in model (c))")
    b = lm["straight_line_bias"]
    done = "corrected (curvature_correction)" if data["curvature_correction"] else "NOT corrected"
    t.add_row("straight line through the R-L ripple (Eq. 4.7)", f"L {b['inductance']:+.2e}, x {eng(b['gap'], 'm', 3)}",
              f"slope low by {b['slope']:.2e}; {done}")
    shift = lm["resistance_drift_gap_shift"]
    t.add_row(f"R drift +{lm['resistance_drift']:g} Ω, R not estimated", " / ".join(eng(shift[m], "m", 3) for m in est.METHODS),
              "gap error, single / double / weighted (thesis Fig. 4.10: 9.3 → 8 mm)")
    t.add_row("white noise per sample", "assumed", "a sensor slower than the ADC correlates samples: σ falls slower than N^-3/2")
    t.add_row("eddy currents", "blanked", "their effect on the effective L (frequency dependent) is not modelled")
    tables.append(t)

    t = quantity_table("Sensorless suggestions for this hardware")
    t.add_row("δD", f"{sg['delta_d']:.3f}", f"2 (α_cross − 0.5) at I0; configured {data['delta_d']:g}")
    period = sg["period"]
    t.add_row("shortest T_pwm for σ_x ≤ target", eng(period, "s") if np.isfinite(period) else "none up to 1 s",
              f"target {eng(sg['target_gap_noise'], 'm')} (sensorless.target_gap_noise); same T_s, blanking")
    cost = sg["delay_phase_deg_suggested"]
    t.add_row("the estimate's age at the gap-loop crossover", f"{sg['delay_phase_deg']:.1f}°"
              + (f" → {cost:.1f}°" if cost is not None else ""),
              f"ω_c (T_pwm − t_c) at {eng(sg['gap_loop_crossover'] / (2 * np.pi), 'Hz')}: configured → suggested "
              "(longer periods: less noise, less bandwidth)")
    blank = sg["blanking"]
    t.add_row("longest blanking for σ_x ≤ target", eng(blank, "s") if np.isfinite(blank) else "none",
              "at the configured T_pwm; must still cover the eddy-current decay (Sec. 4.1.4: ~150 µs)")
    tables.append(t)
    return tables


TABLE_4_2 = {  # thesis 001 Table 4.2: T_pwm [s] -> (slope_avg [A/s], sigma_slope [A/s], x_avg [m], sigma_x [m])
    1e-3: (1861.0, 10.4268, 0.0083, 1.3993e-4),
    1.5e-3: (1832.0, 5.0670, 0.0079, 4.7512e-5),
    2e-3: (1813.0, 3.2584, 0.0076, 3.9861e-5),
}
"""Mover held at 8 mm, duty 0.5, T_s = 1.25 us, 1000 periods each, single slope (Sec. 4.1.5)."""


def table_4_2_comparison(config) -> list[dict]:
    """levtune's budget beside thesis Table 4.2 (Sec. 4.1.5), a documented comparison: the
    hardware of ``config`` (the bundled ahmed2016-sensorless: Table 4.1) at the table's conditions
    (gap 8 mm held, duty 0.5, so no mean current; single slope, the thesis's straight line), sigma_i
    fitted to the 2 ms column's sigma_slope; per T_pwm the table's and levtune's mean slope,
    sigma_slope, mean x and sigma_x."""
    from dataclasses import replace

    base = est.setup(config, method="single-slope", curvature_correction=False)
    fit = nb.with_period(base, 2e-3)
    n = int(fit.counts(0.5)[1])
    noise = TABLE_4_2[2e-3][1] / float(nb.slope_sigma(n, fit.sample_time, 1.0))
    gap = 8e-3
    rows = []
    for period, (slope, sigma_slope, x_avg, sigma_x) in TABLE_4_2.items():
        s = replace(nb.with_period(base, period), current_noise=noise)
        ind = s.plant_profile.inductance(gap)
        e = est.estimate_period(s, est.ripple(s, 0.5, ind), 0.5)
        b = nb.budget(s, 0.5, 0.0, gap)
        # the table's sigma_x as its own sigma_slope implies it (single slope, duty 0.5, no mean
        # current): sigma_L = (L/s) sigma_s with L = V_dc/s, sigma_x = sigma_L/|dL/dx| at x_avg
        implied = s.dc_link / slope ** 2 * sigma_slope / abs(float(s.profile.derivative(x_avg)))
        rows.append({"period": period, "current_noise": noise, "samples": int(b.n_rising),
                     "table": {"slope": slope, "sigma_slope": sigma_slope, "gap": x_avg, "sigma_gap": sigma_x,
                               "sigma_gap_from_sigma_slope": implied},
                     "levtune": {"slope": float(e.rising_slope), "sigma_slope": float(b.sigma_slope_rising),
                                 "gap": float(e.gap), "sigma_gap": float(b.sigma_x)}})
    return rows


def table_4_2_white_fit(config) -> dict:
    """White noise fitted to all three of Table 4.2's sigma_slope at once, with the blanking
    free: for each blanking n_b (whole ADC samples) the rising window of duty 0.5 holds
    N = M/2 - n_b samples and sigma_s = sigma_i sqrt(12/(N (N^2 - 1)))/T_s (Eq. 4.7, white noise);
    sigma_i is the geometric-mean fit, n_b the one with the smallest largest relative error.
    Returns blanking [s], samples (n_b), current_noise [A], errors [-] per T_pwm, and the same
    errors with the configured blanking."""
    base = est.setup(config, method="single-slope", curvature_correction=False)
    periods = list(TABLE_4_2)
    table = np.array([TABLE_4_2[p][1] for p in periods])

    def fit(blanking: int):
        n = np.array([nb.with_period(base, p).samples // 2 - blanking for p in periods], dtype=float)
        unit = np.asarray(nb.slope_sigma(n, base.sample_time, 1.0), dtype=float)
        noise = float(np.exp(np.mean(np.log(table / unit))))
        return noise, noise * unit / table - 1.0

    shortest = min(nb.with_period(base, p).samples for p in periods) // 2 - 2
    errors = {b: fit(b) for b in range(shortest + 1)}
    best = min(errors, key=lambda b: float(np.max(np.abs(errors[b][1]))))
    within = [b for b in errors if np.max(np.abs(errors[b][1])) <= WHITE_FIT_TOLERANCE]
    return {"blanking": best * base.sample_time, "samples": best, "current_noise": errors[best][0],
            "errors": [float(e) for e in errors[best][1]],
            "within_tolerance": (min(within) * base.sample_time, max(within) * base.sample_time) if within else None,
            "errors_configured_blanking": [float(e) for e in fit(base.blanking)[1]]}


WHITE_FIT_TOLERANCE = 0.02
"""The relative error within which white noise "fits" Table 4.2's sigma_slope (docs/documents.md)."""


def table_4_2_markdown(config) -> str:
    """The Table 4.2 comparison as the Markdown table docs/documents.md embeds."""
    rows = table_4_2_comparison(config)
    lines = [f"σ_i fitted to the 2 ms column: {rows[0]['current_noise'] * 1e3:.2f} mA per sample.", "",
             "| T_pwm | N | slope_avg table / levtune [A/s] | σ_slope table / levtune [A/s] | "
             "x_avg table / levtune [mm] | σ_x table / from the table's σ_slope / levtune [µm] |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        t, lv = r["table"], r["levtune"]
        lines.append(f"| {r['period'] * 1e3:g} ms | {r['samples']} | {t['slope']:.0f} / {lv['slope']:.0f} | "
                     f"{t['sigma_slope']:.2f} / {lv['sigma_slope']:.2f} | {t['gap'] * 1e3:.1f} / {lv['gap'] * 1e3:.4f} | "
                     f"{t['sigma_gap'] * 1e6:.1f} / {t['sigma_gap_from_sigma_slope'] * 1e6:.1f} / "
                     f"{lv['sigma_gap'] * 1e6:.1f} |")
    white = table_4_2_white_fit(config)
    low, high = white["within_tolerance"]
    lines += ["", f"White noise with the blanking fitted too: {white['blanking'] * 1e6:.1f} µs "
              f"({white['samples']} samples) and σ_i = {white['current_noise'] * 1e3:.2f} mA fit the three σ_slope "
              "to " + ", ".join(f"{100 * e:+.1f} %" for e in white["errors"]) + f" (any blanking from {low * 1e6:.1f} "
              f"to {high * 1e6:.1f} µs to {100 * WHITE_FIT_TOLERANCE:g} %); with the configured blanking the best σ_i "
              "leaves " + ", ".join(f"{100 * e:+.1f} %" for e in white["errors_configured_blanking"]) + "."]
    return "\n".join(lines) + "\n"
