"""The observer and disturbance-observer sections of levtune design (tables and JSON), for any design that has them."""

from __future__ import annotations

import numpy as np

from levtune.report.format import brief_json, cdm_rows, poly_text, quantity_table, cdm_json, eng, jsonable, pole_rows


def estimator_json(d) -> dict:
    """The "observer" and "dob" objects of ``levtune design --json`` (those the design has)."""
    cfg, out = d.config, {}
    ob = d.observer
    if ob is not None:
        out["observer"] = {"method": cfg.observer.method, "l1": ob.l1, "l2": ob.l2, "poles": ob.poles,
                           "tau": ob.tau, "sample_time": ob.sample_time,
                           "discretization": ob.discretization, "cdm": cdm_json(d.cdm.get("observer"))}
    dob = d.dob
    if dob is not None:
        out["dob"] = {
            "tau": dob.tau, "q_num": list(dob.q_num), "q_den": list(dob.q_den),
            "qinv_num": list(dob.qinv_num), "qinv_den": list(dob.qinv_den), "poles": dob.poles,
            "bandwidth_hz": dob.bandwidth / (2 * np.pi), "sample_time": dob.sample_time,
            "discretization": dob.discretization, "cdm": cdm_json(d.cdm.get("dob")),
            "effect": {"with_dob": brief_json(d.closed_loop), "without_dob": brief_json(dob.without_dob)},
        }
    return jsonable(out)


def estimator_tables(d) -> list:
    """The observer and DOB tables of ``levtune design`` (those the design has)."""
    tables = []
    ob = d.observer
    if ob is not None:
        t = quantity_table("Luenberger observer (thesis Eqs. 4.17-4.18)")
        t.add_row("l1", f"{ob.l1:.5g} 1/s", "γ1/τ_O")
        t.add_row("l2", f"{ob.l2:.5g} 1/s²", "γ1/τ_O² − k_x/m")
        t.add_row("poles", ", ".join(r[0] for r in pole_rows(ob.poles)), "rad/s, eig(A − L C)")
        cdm_rows(t, d.cdm.get("observer"))
        t.add_row("runs at", eng(ob.sample_time, "s"), f"{ob.discretization} of its dynamics; inputs Δi, gap")
        tables.append(t)
    dob = d.dob
    if dob is not None:
        t = quantity_table("Disturbance observer (Q filter of thesis Eq. 4.20, nominal plant Eq. 2.15)")
        t.add_row("Q(s)", f"1 / {poly_text(dob.q_den)}", "denominator highest power first")
        t.add_row("Q G_po⁻¹", f"{poly_text(dob.qinv_num)} / {poly_text(dob.qinv_den)}", "A/m, proper")
        t.add_row("Q bandwidth", eng(dob.bandwidth / (2 * np.pi), "Hz"), "−3 dB")
        t.add_row("runs at", eng(dob.sample_time, "s"), f"{dob.discretization}; u = u_c − d̂ on the current command")
        w, a = dob.without_dob, d.closed_loop
        t.add_row("as run without → with DOB: PM", f"{w.phase_margin_deg:.1f}° → {a.phase_margin_deg:.1f}°", "")
        t.add_row("  upper gain margin", f"{w.gain_margin_upper_db:.2f} → {a.gain_margin_upper_db:.2f} dB", "")
        t.add_row("  peak sensitivity Ms", f"{w.peak_sensitivity:.2f} → {a.peak_sensitivity:.2f}", "loop cut at i_comp")
        t.add_row("  Ms at the gap sensor (ISO 14839-3)", f"{w.iso_peak_sensitivity:.2f} → {a.iso_peak_sensitivity:.2f}", "")
        t.add_row("  disk margin α", f"{w.disk_margin:.3f} → {a.disk_margin:.3f}", "")
        t.add_row("  least-damped ζ", f"{w.dominant.zeta:.3f} → {a.dominant.zeta:.3f}", "")
        tables.append(t)
    return tables
