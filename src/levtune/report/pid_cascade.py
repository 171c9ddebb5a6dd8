"""Human and machine output: engineering-notation values, rich tables, JSON-ready dicts."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

_PREFIXES = {-15: "f", -12: "p", -9: "n", -6: "µ", -3: "m", 0: "", 3: "k", 6: "M", 9: "G"}


def eng(value, unit: str = "", digits: int = 4) -> str:
    """Engineering notation with an SI prefix: eng(389e-6, 'H') -> '389 µH', eng(-11532, 'A/m')
    -> '-11.53 kA/m'. NaN -> 'n/a', infinities -> '∞'."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or (
        isinstance(value, np.floating) and np.isnan(value)
    ):
        return "n/a"
    value = float(value)
    if math.isinf(value):
        return ("-∞" if value < 0 else "∞") + (f" {unit}" if unit else "")
    if value == 0:
        return f"0 {unit}".strip()
    exponent = int(math.floor(math.log10(abs(value)) / 3) * 3)
    exponent = max(min(exponent, 9), -15)
    if unit in ("", "-", "deg", "dB", "%") or unit.startswith("°"):
        exponent = 0 if -3 <= math.log10(abs(value)) < 6 else exponent
        if exponent == 0:
            return f"{_sig(value, digits)} {unit}".strip()
    scaled = value / 10**exponent
    text = _sig(scaled, digits)
    if text.lstrip("-") == "1000" and exponent < 9:  # rounding pushed it into the next prefix
        exponent += 3
        text = _sig(value / 10**exponent, digits)
    return f"{text} {_PREFIXES[exponent]}{unit}".strip()


def _sig(value: float, digits: int) -> str:
    text = f"{value:.{digits}g}"
    if "e" in text:
        text = f"{value:.{max(digits - 1, 0)}e}"
    return text


def jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays, complex numbers, tuples and dataclasses to JSON types;
    NaN and infinities become None."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, (complex, np.complexfloating)):
        return [jsonable(value.real), jsonable(value.imag)]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def pole_rows(poles_s, poles_z=None):
    """Rows for a damp() table: pole, z, damping ratio, natural frequency [Hz] (python-control's
    damp() layout); conjugate pairs shown once as re ± j·im. A negative real z maps to a single
    s-plane pole at the Nyquist frequency (re + j·pi/T), shown as such."""
    rows = []
    for i, p in enumerate(poles_s):
        if not np.isfinite(p) or p.imag < 0:
            continue
        magnitude = abs(p)
        zeta = -p.real / magnitude if magnitude else float("nan")
        z = None if poles_z is None else poles_z[i]
        if z is not None and abs(z.imag) < 1e-12 and z.real < 0:
            text = f"{p.real:.4g} + j{p.imag:.4g} (Nyquist)"
        elif abs(p.imag) < 1e-9 * max(magnitude, 1):
            text = f"{p.real:.4g}"
        else:
            text = f"{p.real:.4g} ± j{p.imag:.4g}"
        rows.append((text, "" if z is None else _z_text(z), f"{zeta:.3f}", eng(magnitude / (2 * np.pi), "Hz")))
    return rows


def _z_text(z) -> str:
    if abs(z.imag) < 1e-12:
        return f"{z.real:.5f}"
    return f"{z.real:.5f} ± j{abs(z.imag):.5f}"


# ---------------------------------------------------------------------------------------------
# levtune design


def loop_json(analysis, kc_limit, kc_interval) -> dict:
    """The closed_loop* object of ``levtune design --json`` (SI units)."""
    a = analysis
    return {
        "model": a.model,
        "sample_time": a.dt or None,
        "stable": a.stable,
        "poles": a.poles,
        "poles_z": a.poles_z,
        "dominant": {"zeta": a.dominant.zeta, "fn": a.dominant.fn, "fd": a.dominant.fd},
        "phase_margin_deg": a.phase_margin_deg,
        "crossover": a.crossover,
        "gain_margin_lower_db": a.gain_margin_lower_db,
        "gain_margin_upper_db": a.gain_margin_upper_db,
        "delay_margin_s": a.delay_margin_s,
        "peak_sensitivity": a.peak_sensitivity,
        "iso14839_zone": a.iso14839_zone or None,
        "noise_gain": a.noise_gain,
        "kc_stability_limit": kc_limit,
        "kc_stability_interval": list(kc_interval),
    }


def design_json(d) -> dict:
    """``levtune design --json``: one object, SI units, NaN and infinities as null."""
    if d.kind != "paper-cascade":
        from levtune.report import cdm_designs as report_thesis

        return report_thesis.design_json(d)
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
        "closed_loop": loop_json(d.closed_loop, d.kc_stability_limit, d.kc_stability_interval),
        "closed_loop_paper": loop_json(d.closed_loop_paper, d.kc_stability_limit,
                                       (d.kc_stability_limit, float("inf"))),
        "closed_loop_continuous": loop_json(d.closed_loop_continuous, d.kc_stability_limit,
                                            d.kc_stability_interval_continuous),
        "warnings": list(d.warnings),
    }
    from levtune.report.cdm_designs import estimator_json

    out.update(estimator_json(d))
    if d.notes:
        out["notes"] = list(d.notes)
    return jsonable(out)


def design_tables(d):
    """The rich tables of ``levtune design``."""
    from rich.table import Table

    if d.kind != "paper-cascade":
        from levtune.report import cdm_designs as report_thesis

        return report_thesis.design_tables(d)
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

    from levtune.report.cdm_designs import estimator_tables

    tables += estimator_tables(d)
    t = Table(title="Closed loop — model (c) as run decides", title_justify="left")
    t.add_column("")
    for name in ("(a) paper, ideal", "(b) continuous", "(c) as run"):
        t.add_column(name, justify="right")
    loops = (d.closed_loop_paper, d.closed_loop_continuous, d.closed_loop)
    intervals = ((d.kc_stability_limit, np.inf), d.kc_stability_interval_continuous, d.kc_stability_interval)
    loop_figure_rows(t, loops)
    t.add_row("noise gain gap → i_ref", *(eng(a.noise_gain * 1e-6, "A/µm", 3) for a in loops))
    t.add_row("K_c stable interval (T_N, T_V held)", *(f"[{lo:.4g}, {eng(hi, '', 4)}]" for lo, hi in intervals))
    tables.append(t)

    tables.append(as_run_pole_table(d.closed_loop, "the gap-loop sample time"))
    return tables


def loop_figure_rows(t, loops) -> None:
    """The rows of a closed-loop table shared by every design kind, one column per LoopAnalysis
    of ``loops``: stability, least-damped pair, phase, gain and delay margins, Ms."""
    t.add_row("stable", *("yes" if a.stable else "NO" for a in loops))
    t.add_row("least-damped pair ζ", *(f"{a.dominant.zeta:.3f}" for a in loops))
    t.add_row("  natural / damped freq.", *(f"{eng(a.dominant.fn, 'Hz', 3)} / {eng(a.dominant.fd, 'Hz', 3)}" for a in loops))
    t.add_row("phase margin", *(f"{a.phase_margin_deg:.1f}° @ {eng(a.crossover / (2 * np.pi), 'Hz', 3)}" for a in loops))
    t.add_row("gain margin lower / upper", *(f"{a.gain_margin_lower_db:.2f} / {a.gain_margin_upper_db:.2f} dB" for a in loops))
    t.add_row("delay margin", *(eng(a.delay_margin_s, "s", 3) for a in loops))
    t.add_row("peak sensitivity Ms (ISO 14839-3)", *(f"{a.peak_sensitivity:.2f} ({a.iso14839_zone})" for a in loops))


def as_run_pole_table(analysis, sampled_at: str):
    """The damp() table of model (c)'s closed-loop poles (``analysis``: its LoopAnalysis), z at
    ``sampled_at`` (words or a time)."""
    from rich.table import Table

    t = Table(title=f"Closed-loop poles, model (c) as run (z at {sampled_at}, s = ln z / T)",
              title_justify="left")
    for col in ("pole s [rad/s]", "z", "ζ", "f_n"):
        t.add_column(col, justify="right")
    for row in pole_rows(analysis.poles, analysis.poles_z):
        t.add_row(*row)
    return t


def design_verdict(d) -> str:
    """One line: the as-run verdict."""
    if d.kind != "paper-cascade":
        from levtune.report import cdm_designs as report_thesis

        return report_thesis.design_verdict(d)
    a = d.closed_loop
    state = "stable" if a.stable else "UNSTABLE"
    marginal = " but marginal" if d.warnings and a.stable else ""
    return (f"verdict (model (c), as run): {state}{marginal} — phase margin {a.phase_margin_deg:.1f}°, "
            f"Ms {a.peak_sensitivity:.2f} (ISO 14839-3 zone {a.iso14839_zone}), K_c stable in "
            f"[{d.kc_stability_interval[0]:.4g}, {d.kc_stability_interval[1]:.4g}]")
