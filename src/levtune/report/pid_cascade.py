"""Human and machine output: engineering-notation values, rich tables, JSON-ready dicts."""

from __future__ import annotations

import numpy as np

from levtune.report.estimators import estimator_json, estimator_tables
from levtune.report.noise import noise_json, noise_tables
from levtune.report.format import (
    as_run_pole_table,
    eng,
    iso_clause,
    jsonable,
    loop_break,
    loop_figure_rows,
    loop_json,
)

# ---------------------------------------------------------------------------------------------
# levtune design


def design_json(d) -> dict:
    """``levtune design --json``: one object, SI units, NaN and infinities as null."""
    op, cur, gap, pid = d.operating_point, d.current_loop, d.gap_loop, d.gap_loop.pid
    out = {
        "kind": d.kind,
        "actuator": d.config.actuator.name,
        "operating_point": {
            "gap": op.gap, "bias_current": op.bias_current, "holding_current": op.holding_current,
            "force": op.force, "weight": op.weight, "k_i": op.k_i, "k_x": op.k_x,
            "inductance": op.inductance, "resistance": op.resistance,
            "open_loop_pole": op.open_loop_pole, "zero_current_gap": op.zero_current_gap,
            "circuit_inductance": op.circuit_inductance, "equilibrium": op.is_equilibrium,
        },
        "current_loop": {
            "method": cur.method, "kp": cur.kp, "tn": cur.tn, "ki": cur.ki,
            "small_time_constant": cur.small_time_constant, "sample_time": cur.sample_time,
            "applied": {"kp": cur.applied_kp, "tn": cur.applied_tn, "ki": cur.applied_ki},
            "as_run": {"phase_margin_deg": d.current_loop_analysis.phase_margin_deg,
                       "gain_margin_upper_db": d.current_loop_analysis.gain_margin_upper_db,
                       "disk_margin": d.current_loop_analysis.disk_margin,
                       "bandwidth_hz": d.current_loop_bandwidth / (2 * np.pi),
                       "step": vars(d.current_step_applied),
                       "step_computed_gains": vars(d.current_step_computed)},
        },
        "gap_loop": {
            "method": gap.method, "kc": pid.kc, "k_pid": pid.k_pid, "tn": pid.tn, "tv": pid.tv,
            "tf": pid.tv / gap.derivative_filter_n, "c": pid.c, "d": pid.d,
            "target_zeta": pid.target_zeta, "target_f0": pid.target_f0, "target_fd": pid.target_fd,
            "derivative_filter_n": gap.derivative_filter_n, "derivative_on": gap.derivative_on,
            "sample_time": gap.sample_time, "pd_double_pole": gap.pd_double_pole,
            "pd_static_error": gap.pd_static_error,
        },
        "zero_current": None if d.zero_current is None else {
            "gain": d.zero_current.gain, "pole_estimate": d.zero_current.pole_estimate,
        },
        "closed_loop": loop_json(d.closed_loop, d.kc_stability_limit, d.kc_stability_interval, loop_break(d)),
        "closed_loop_paper": loop_json(d.closed_loop_paper, d.kc_stability_limit,
                                       (d.kc_stability_limit, float("inf")), loop_break(d)),
        "closed_loop_continuous": loop_json(d.closed_loop_continuous, d.kc_stability_limit,
                                            d.kc_stability_interval_continuous, loop_break(d)),
        "warnings": list(d.warnings),
    }
    out.update(estimator_json(d))
    out.update(noise_json(d))
    if d.notes:
        out["notes"] = list(d.notes)
    return jsonable(out)


def design_tables(d):
    """The rich tables of ``levtune design``."""
    from rich.table import Table

    op, cur, gap, pid = d.operating_point, d.current_loop, d.gap_loop, d.gap_loop.pid
    tables = []

    t = Table(title=f"Operating point — {d.config.actuator.name}", title_justify="left")
    t.add_column("quantity"), t.add_column("value", justify="right"), t.add_column("note")
    t.add_row("air gap x0", eng(op.gap, "m"), "design gap")
    t.add_row("bias current I0", eng(op.bias_current, "A"),
              "equilibrium" if op.is_equilibrium else "NOT an equilibrium (see warning)")
    t.add_row("holding current", eng(op.holding_current, "A"), "F(I, x0) = m g (closed form)")
    t.add_row("force F(I0, x0)", eng(op.force, "N"), f"weight m g = {eng(op.weight, 'N')}")
    t.add_row("k_i", eng(op.k_i, "N/A"), "dF/dI, paper Eq. 20")
    t.add_row("k_x", eng(op.k_x, "N/m"), "dF/dx, paper Eq. 21 (negative stiffness)")
    t.add_row("open-loop pole", eng(op.open_loop_pole, "rad/s"),
              f"±sqrt(-k_x/m), {eng(op.open_loop_pole / (2 * np.pi), 'Hz')}")
    if np.isfinite(op.zero_current_gap):
        t.add_row("zero-current gap", eng(op.zero_current_gap, "m"), "F(0, x) = m g (closed form)")
    t.add_row("coil L (measured)", eng(op.inductance, "H"),
              f"magnetic circuit implies {eng(op.circuit_inductance, 'H')} (ERRATA 000-9)")
    tables.append(t)

    t = Table(title="Current loop (PI, magnitude optimum)", title_justify="left")
    for col in ("quantity", "computed", "applied (runs on the MCU)"):
        t.add_column(col, justify="left" if col == "quantity" else "right")
    t.add_row("K_P,el", eng(cur.kp, "Ω"), eng(cur.applied_kp, "Ω"))
    t.add_row("T_N,el", eng(cur.tn, "s"), eng(cur.applied_tn, "s"))
    t.add_row("K_I,el = K_P/T_N", eng(cur.ki, "V/(A·s)"), eng(cur.applied_ki, "V/(A·s)"))
    t.add_row("small time constant T_s", eng(cur.small_time_constant, "s"), "")
    t.add_row("sample time", "", eng(cur.sample_time, "s"))
    ca = d.current_loop_analysis
    t.add_row("as run: phase margin / bandwidth", "",
              f"{ca.phase_margin_deg:.1f}° / {eng(d.current_loop_bandwidth / (2 * np.pi), 'Hz')}")
    steps = (d.current_step_computed, d.current_step_applied)
    t.add_row("as run: unit step overshoot", *(f"{s.overshoot * 100:.1f} %" for s in steps))
    t.add_row("as run: 2 % settling time", *(eng(s.settling_time, "s") for s in steps))
    t.add_row("as run: peak voltage per A of step", *(eng(s.peak_voltage, "V/A") for s in steps))
    tables.append(t)

    t = Table(title="Air-gap loop (oscillator PID)", title_justify="left")
    t.add_column("quantity"), t.add_column("value", justify="right"), t.add_column("note")
    t.add_row("K_c", f"{pid.kc:g}", "c = K_c k_x")
    t.add_row("spring constant c", eng(pid.c, "N/m"), "")
    t.add_row("damping constant d", eng(pid.d, "N·s/m"), "Eq. 32")
    t.add_row("K_PID", eng(pid.k_pid, "A/m"), "Eq. 38 (negative: negative feedback)")
    t.add_row("T_V", eng(pid.tv, "s"), "Eq. 28")
    t.add_row("T_N", eng(pid.tn, "s"), f"{d.config.gap_loop.tn_over_tv:g} T_V")
    if d.observer is None:
        t.add_row("T_f", eng(pid.tv / gap.derivative_filter_n, "s"),
                  f"T_V/{gap.derivative_filter_n:g}, derivative on {gap.derivative_on}")
    else:
        t.add_row("derivative path", "observer", "K_PID T_V × the observer's velocity estimate (no T_f)")
    t.add_row("sample time", eng(gap.sample_time, "s"), "")
    t.add_row("target oscillator ζ", f"{pid.target_zeta:.4f}", "Eq. 35 — target, NOT a closed-loop pole")
    t.add_row("target oscillator f0", eng(pid.target_f0, "Hz"), "Eq. 33 — target")
    t.add_row("target oscillator f_d", eng(pid.target_fd, "Hz"), "Eq. 34 — target")
    t.add_row("PD closed loop (Eq. 30)", eng(gap.pd_double_pole, "rad/s"),
              "critically damped double pole d/(2m) (ERRATA 000-4)")
    tables.append(t)

    if d.zero_current is not None:
        t = Table(title="Zero-current loop (paper Fig. 5)", title_justify="left")
        t.add_column("quantity"), t.add_column("value", justify="right"), t.add_column("note")
        t.add_row("K_r", eng(d.zero_current.gain, "m/(A·s)"), "gap_ref -= K_r ∫ i dt")
        t.add_row("slow pole", eng(d.zero_current.pole_estimate, "rad/s"), "-K_r |k_x| / k_i (estimate)")
        t.add_row("settles at", eng(op.zero_current_gap, "m"), "zero-current gap")
        tables.append(t)

    tables += estimator_tables(d)
    t = Table(title="Closed loop — model (c) as run decides", title_justify="left")
    t.add_column("")
    for name in ("(a) paper, ideal", "(b) continuous", "(c) as run"):
        t.add_column(name, justify="right")
    loops = (d.closed_loop_paper, d.closed_loop_continuous, d.closed_loop)
    intervals = ((d.kc_stability_limit, np.inf), d.kc_stability_interval_continuous, d.kc_stability_interval)
    loop_figure_rows(t, loops, loop_break(d))
    t.add_row("noise gain gap → i_ref", *(eng(a.noise_gain * 1e-6, "A/µm", 3) for a in loops))
    t.add_row("K_c stable interval (T_N, T_V held)", *(f"[{lo:.4g}, {eng(hi, '', 4)}]" for lo, hi in intervals))
    tables.append(t)

    tables += noise_tables(d)
    tables.append(as_run_pole_table(d.closed_loop, "the gap-loop sample time"))
    return tables


def design_verdict(d) -> str:
    """One line: the as-run verdict ("but marginal": it misses a default requirement)."""
    from levtune.pipeline.defaults import loop_shortfalls

    a = d.closed_loop
    state = "stable" if a.stable else "UNSTABLE"
    marginal = " but marginal" if a.stable and loop_shortfalls(a) else ""
    return (f"verdict (model (c), as run): {state}{marginal} — phase margin {a.phase_margin_deg:.1f}°, "
            f"{iso_clause(a, loop_break(d))}, K_c stable in "
            f"[{d.kc_stability_interval[0]:.4g}, {d.kc_stability_interval[1]:.4g}]")
