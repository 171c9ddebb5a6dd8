"""Report of the thesis 001 designs (levtune.pipeline.parts): rich tables, JSON-ready dict, verdict.

Same conventions as ``report``: SI in JSON (NaN and infinities as null), engineering prefixes in
tables, the as-run model (c) decides and is shown beside the ideal (a) and continuous (b) ones.
"""

from __future__ import annotations

import numpy as np

from levtune.report.estimators import estimator_json, estimator_tables
from levtune.report.noise import noise_json, noise_tables
from levtune.report.format import (
    cdm_rows,
    quantity_table,
    as_run_pole_table,
    cdm_json,
    eng,
    iso_clause,
    jsonable,
    loop_break,
    loop_figure_rows,
    loop_json,
    pole_rows,
)

_NAN2 = (float("nan"), float("nan"))

KIND_TITLES = {
    "cdm-cascade": "CDM PD behind a current loop (thesis Ch. 3-4)",
    "state-feedback": "three-state feedback, voltage output (thesis Sec. 3.2)",
    "zero-power": "zero-power four-state feedback (thesis Sec. 5.3)",
}


def _profile(d):
    """(profile, fit) of the actuator, or (None, None) for "linearized" / "hybrid-circuit"."""
    if d.config.actuator.model in ("inductance-profile", "c-core"):
        from levtune.plant.operating_point import actuator_profile

        return actuator_profile(d.config)
    return None, None


def design_json(d) -> dict:
    """``levtune design --json`` for a thesis design: the operating point with its inductance profile
    (and fit), each part's gains with its CDM design, the loop of each of the three models (as
    run, continuous, the thesis's) and the noise figures."""
    op, cfg = d.operating_point, d.config
    profile, fit = _profile(d)
    profile_json = None
    if profile is not None and hasattr(profile, "p1"):
        profile_json = {"p1": profile.p1, "p2": profile.p2, "q1": profile.q1,
                        "fit": None if fit is None else {
                            "points": fit.points, "rms_residual": fit.rms_residual,
                            "max_residual": fit.max_residual, "gauss_newton_steps": fit.steps}}
    out = {
        "kind": d.kind,
        "actuator": cfg.actuator.name,
        "operating_point": {
            "model": op.model, "gap": op.gap, "configured_gap": op.configured_gap,
            "bias_current": op.bias_current, "bias_current_source": op.bias_source,
            "holding_current": op.holding_current, "force": op.force, "weight": op.weight,
            "k_i": op.k_i, "k_x": op.k_x, "inductance": op.inductance, "resistance": op.resistance,
            "open_loop_pole": op.open_loop_pole, "magnet_current": op.magnet_current,
            "zero_current_gap": op.zero_current_gap, "zero_power_gap": op.zero_current_gap,
            "circuit_inductance": op.circuit_inductance,
            "equilibrium": op.is_equilibrium if np.isfinite(op.force) else None,
            "inductance_profile": profile_json,
        },
        "current_loop": None,
        "gap_loop": None,
        "zero_current": None if d.zero_current is None else {
            "gain": d.zero_current.gain, "pole_estimate": d.zero_current.pole_estimate},
        "zero_power": None,
        "observer": None,
        "dob": None,
        "closed_loop": loop_json(d.closed_loop, np.nan, _NAN2, loop_break(d)),
        "closed_loop_paper": None if d.closed_loop_paper is None else loop_json(
            d.closed_loop_paper, np.nan, _NAN2, loop_break(d)),
        "closed_loop_continuous": None if d.closed_loop_continuous is None else loop_json(
            d.closed_loop_continuous, np.nan, _NAN2, loop_break(d)),
        "warnings": list(d.warnings),
        "notes": list(d.notes),
    }
    cur = d.current_loop
    if cur is not None:
        ca = d.current_loop_analysis
        out["current_loop"] = {
            "method": cur.method, "kp": cur.kp, "ki": cur.ki, "tn": cur.tn, "tau": cur.tau,
            "small_time_constant": cur.small_time_constant, "sample_time": cur.sample_time,
            "discretization": cfg.current_loop.discretization,
            "applied": {"kp": cur.applied_kp, "tn": cur.applied_tn, "ki": cur.applied_ki},
            "as_run": {"phase_margin_deg": ca.phase_margin_deg,
                       "gain_margin_upper_db": ca.gain_margin_upper_db, "disk_margin": ca.disk_margin,
                       "peak_sensitivity": ca.peak_sensitivity, "dominant_zeta": ca.dominant.zeta,
                       "poles": ca.poles, "poles_z": ca.poles_z,
                       "bandwidth_hz": d.current_loop_bandwidth / (2 * np.pi),
                       "step": vars(d.current_step_applied),
                       "step_computed_gains": vars(d.current_step_computed)},
            "cdm": cdm_json(cur.cdm),
        }
    gap = d.gap_loop
    if gap is not None:
        g = {"method": gap.method, "sample_time": gap.sample_time, "tau": gap.tau,
             "discretization": cfg.gap_loop.discretization}
        if gap.pd is not None:
            g.update({"kp": gap.pd.k_p, "kd": gap.pd.k_d, "tau_d": gap.pd.tau_d, "k_ref": gap.pd.k_ref,
                      "derivative_on": "measurement",
                      "velocity": "observer" if d.observer is not None else "filtered derivative"})
        if d.state_feedback is not None:
            sf = d.state_feedback
            g.update({"k": list(sf.k), "k_ref": sf.k_ref, "velocity": sf.velocity})
        g["cdm"] = cdm_json(gap.cdm)
        out["gap_loop"] = g
    zp = d.zero_power
    if zp is not None:
        out["zero_power"] = {
            "method": zp.method, "k": list(zp.k), "ke": zp.ke, "ke_formula": zp.ke_formula,
            "ke_override": zp.ke_override, "gap": zp.gap, "tau": zp.tau, "sample_time": zp.sample_time,
            "discretization": cfg.zero_power.discretization, "velocity": zp.velocity,
            "cdm": cdm_json(d.cdm.get("zero_power")),
        }
    out.update(estimator_json(d))
    out.update(noise_json(d))
    return jsonable(out)


# ---------------------------------------------------------------------------------------------
# Tables


def _state_gain_rows(t, k, note: str) -> None:
    """Rows k1 [V/m], k2 [V·s/m], k3 [V/A] of a state-feedback gain (thesis Eq. 3.14)."""
    for name, value, unit in zip(("k1", "k2", "k3"), k, ("V/m", "V·s/m", "V/A")):
        t.add_row(name, eng(value, unit), note)


def design_tables(d):
    """The rich tables of ``levtune design`` for a thesis design."""
    from rich.table import Table

    op, cfg = d.operating_point, d.config
    tables = []
    t = quantity_table(f"Operating point — {cfg.actuator.name} ({op.model})")
    differs = abs(op.gap - op.configured_gap) > 1e-9 * max(op.gap, 1e-12) if np.isfinite(op.configured_gap) else False
    t.add_row("air gap x0 (linearised)", eng(op.gap, "m"),
              f"configured {eng(op.configured_gap, 'm')}: the zero-power loop settles here (ERRATA 001-8)"
              if differs else "design gap")
    bias_note = {"force balance": "solved: F(I0, x0) = m g (bias_current omitted)",
                 "zero power": "zero-power loop: i0 = 0", "not given": "not given (linearized model)"}
    t.add_row("bias current I0", eng(op.bias_current, "A"), bias_note.get(op.bias_source, "configured")
              + ("" if not np.isfinite(op.force) or op.is_equilibrium else " — NOT an equilibrium (see warning)"))
    if np.isfinite(op.force):
        t.add_row("holding current", eng(op.holding_current, "A"), "F(I, x0) = m g (closed form)")
        t.add_row("force F(I0, x0)", eng(op.force, "N"), f"weight m g = {eng(op.weight, 'N')}")
    if np.isfinite(op.magnet_current) and op.magnet_current > 0:
        t.add_row("magnet current i_m", eng(op.magnet_current, "A"), "thesis Sec. 5.2")
    if np.isfinite(op.zero_current_gap):
        t.add_row("zero-power gap", eng(op.zero_current_gap, "m"), "F(0, x) = m g (closed form)")
    t.add_row("k_i", eng(op.k_i, "N/A"), "-L'(x0)(i0 + i_m), thesis Eq. 2.11" if op.model != "linearized" else "given")
    t.add_row("k_x", eng(op.k_x, "N/m"), "-L''(x0)(i0 + i_m)²/2, Eq. 2.10 (negative stiffness)"
              if op.model != "linearized" else "given")
    t.add_row("L0", eng(op.inductance, "H"), "L(x0)" if op.model != "linearized" else "given")
    t.add_row("R", eng(op.resistance, "Ω"), "")
    t.add_row("open-loop pole", eng(op.open_loop_pole, "rad/s"),
              f"±sqrt(-k_x/m), {eng(op.open_loop_pole / (2 * np.pi), 'Hz')}")
    profile, fit = _profile(d)
    if profile is not None and hasattr(profile, "p1"):
        t.add_row("L(x) = (p1 x + p2)/(x + q1)", f"{profile.p1:.5g} H, {profile.p2:.5g} H·m, {profile.q1:.5g} m",
                  "p1, p2, q1 (thesis Eq. 2.23)" + ("" if fit is None else
                  f"; fitted to {fit.points} points, rms residual {eng(fit.rms_residual, 'H')}"))
    tables.append(t)

    cur = d.current_loop
    if cur is not None:
        title = ("Current loop (PI, coefficient diagram, thesis Table 4.3)" if cur.method == "cdm"
                 else "Current loop (PI, magnitude optimum)")
        t = quantity_table(title)
        t.add_row("K_P", eng(cur.kp, "V/A"), "2.5 L0/τ_c − R" if cur.method == "cdm" else "Eq. 14")
        t.add_row("K_I", eng(cur.ki, "V/(A·s)"), "2.5 L0/τ_c² (ERRATA 001-3)" if cur.method == "cdm" else "")
        if (cur.applied_kp, cur.applied_tn) != (cur.kp, cur.tn):
            t.add_row("applied K_P / K_I", f"{eng(cur.applied_kp, 'V/A')} / {eng(cur.applied_ki, 'V/(A·s)')}",
                      "what the MCU runs")
        cdm_rows(t, cur.cdm)
        t.add_row("sample time", eng(cur.sample_time, "s"), f"{cfg.current_loop.discretization}, one sample of delay")
        ca = d.current_loop_analysis
        t.add_row("as run: phase margin / ζ", f"{ca.phase_margin_deg:.1f}° / {ca.dominant.zeta:.3f}",
                  f"Ms {ca.peak_sensitivity:.2f}, bandwidth {eng(d.current_loop_bandwidth / (2 * np.pi), 'Hz')}")
        s = d.current_step_applied
        t.add_row("as run: unit step", f"{s.overshoot * 100:.1f} % overshoot",
                  f"2 % settling {eng(s.settling_time, 's')}, peak {eng(s.peak_voltage, 'V/A')}")
        tables.append(t)

    gap = d.gap_loop
    if gap is not None and gap.pd is not None:
        t = quantity_table("Air-gap loop (PD with approximate derivative, thesis Eqs. 3.2-3.5)")
        t.add_row("k_P", eng(gap.pd.k_p, "A/m"), "Eq. 3.5 (negative: negative feedback)")
        t.add_row("k_D", eng(gap.pd.k_d, "A·s/m"), "Eq. 3.5")
        t.add_row("τ_D", eng(gap.pd.tau_d, "s"), "1/a_2")
        t.add_row("k_ref", eng(gap.pd.k_ref, "A/m"), "inverse DC gain of the loop")
        cdm_rows(t, gap.cdm)
        t.add_row("sample time", eng(gap.sample_time, "s"),
                  f"{cfg.gap_loop.discretization}; derivative from "
                  + ("the observer's velocity" if d.observer is not None else "the measured gap"))
        tables.append(t)
    sf = d.state_feedback
    if sf is not None:
        t = quantity_table("State feedback (three states, voltage output, thesis Eqs. 3.16-3.20)")
        _state_gain_rows(t, sf.k, "")
        t.add_row("k_ref", eng(sf.k_ref, "V/m"), "unit DC gain x/x_ref")
        cdm_rows(t, gap.cdm)
        t.add_row("sample time", eng(sf.sample_time, "s"), f"velocity by {sf.velocity}")
        tables.append(t)
    zp = d.zero_power
    if zp is not None:
        t = quantity_table("Zero-power loop (four states with the current integral, thesis Sec. 5.3)")
        _state_gain_rows(t, zp.k, "units per ERRATA 001-4")
        t.add_row("k_e (applied)", eng(zp.ke, "V/(A·s)"),
                  f"override; the formula gives {eng(zp.ke_formula, 'V/(A·s)')} (ERRATA 001-4)"
                  if zp.ke_override else "Sec. 5.3 formula (ERRATA 001-4: Table 5.1 prints -5)")
        t.add_row("settles at", eng(zp.gap, "m"), "force balance at i = i_ref (linearised there)")
        cdm_rows(t, d.cdm.get("zero_power"))
        t.add_row("sample time", eng(zp.sample_time, "s"),
                  f"integrator {cfg.zero_power.discretization}; velocity by {zp.velocity}")
        tables.append(t)
    tables += estimator_tables(d)

    t = Table(title=f"Closed loop — {KIND_TITLES[d.kind]}; model (c) as run decides", title_justify="left")
    t.add_column("")
    loops = [(n, a) for n, a in (("(a) ideal CDM design", d.closed_loop_paper),
                                 ("(b) continuous", d.closed_loop_continuous), ("(c) as run", d.closed_loop))
             if a is not None]
    for name, _ in loops:
        t.add_column(name, justify="right")
    loops = [a for _, a in loops]
    unit = "V/µm" if d.kind != "cdm-cascade" else "A/µm"
    loop_figure_rows(t, loops, loop_break(d))
    t.add_row("noise gain gap → command", *(eng(a.noise_gain * 1e-6, unit, 3) for a in loops))
    tables.append(t)

    info = d.cdm.get("zero_power") or (gap.cdm if gap is not None else None)
    if info is not None:
        t = Table(title="CDM target roots beside the achieved continuous poles (b) [rad/s]", title_justify="left")
        for col in ("target root", "ζ", "f_n", "(b) continuous pole", "ζ ", "f_n "):
            t.add_column(col, justify="right")
        target = pole_rows(np.sort_complex(info.target_poles)[::-1])
        achieved = pole_rows(d.closed_loop_continuous.poles) if d.closed_loop_continuous is not None else []
        for i in range(max(len(target), len(achieved))):
            left = target[i][0:1] + target[i][2:] if i < len(target) else ("", "", "")
            right = achieved[i][0:1] + achieved[i][2:] if i < len(achieved) else ("", "", "")
            t.add_row(*left, *right)
        tables.append(t)

    tables += noise_tables(d)
    tables.append(as_run_pole_table(d.closed_loop, eng(d.closed_loop.dt, "s")))
    return tables


def design_verdict(d) -> str:
    """One line: the as-run verdict ("but marginal": it misses a default requirement)."""
    from levtune.pipeline.defaults import loop_shortfalls

    a = d.closed_loop
    state = "stable" if a.stable else "UNSTABLE"
    marginal = " but marginal" if a.stable and loop_shortfalls(a) else ""
    return (f"verdict (model (c), as run): {state}{marginal} — phase margin {a.phase_margin_deg:.1f}°, "
            f"gain margins {a.gain_margin_lower_db:.2f} / {a.gain_margin_upper_db:.2f} dB (loop cut at "
            f"{loop_break(d)}), {iso_clause(a, loop_break(d))}, least-damped ζ "
            f"{a.dominant.zeta:.3f} at {eng(a.dominant.fn, 'Hz', 3)}")
