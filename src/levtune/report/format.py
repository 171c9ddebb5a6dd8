"""Number formatting, JSON conversion and the table rows every design kind's report shares."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from levtune.engineering import eng  # noqa: F401  (the reports' formatter, defined below the layers)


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


CASCADE_KINDS = ("paper-cascade", "cdm-cascade")
"""Design kinds whose gap controller commands a current (loop.assembly.CASCADES)."""


def loop_break(d) -> str:
    """The signal where the analysed loops of design ``d`` are broken (loop.assembly: the
    controller's command entering the plant, ``levtune.loop_gain``'s output): the gap
    controller's current command i_ref (i_comp behind a DOB) of a cascade, else the voltage
    command v."""
    if d.kind in CASCADE_KINDS:
        return "i_comp" if d.dob is not None else "i_ref"
    return "v"


ISO_POINT = "gap sensor: (gap_meas + d)/d, d added to the gap measurement the controllers read"
"""Where the ISO 14839-3 sensitivity is taken (``assembly.sensor_break``), as JSON states it."""


def iso_clause(a, broken_at: str | None = None) -> str:
    """"Ms 3.11 at the gap sensor (ISO 14839-3 zone B; 3.07 with the loop cut at i_ref)": the
    ISO figure, and the one at the break (``broken_at``) beside it where the two differ."""
    text = f"Ms {a.iso_peak_sensitivity:.2f} at the gap sensor (ISO 14839-3 zone {a.iso14839_zone}"
    if broken_at is not None and f"{a.peak_sensitivity:.2f}" != f"{a.iso_peak_sensitivity:.2f}":
        text += f"; {a.peak_sensitivity:.2f} with the loop cut at {broken_at}"
    return text + ")"


def loop_json(analysis, kc_limit, kc_interval, broken_at: str | None = None) -> dict:
    """The closed_loop* object of ``levtune design --json`` (SI units); ``broken_at``: where
    the loop is broken (``loop_break``), shown as loop_broken_at."""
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
        "peak_sensitivity_freq": a.peak_sensitivity_freq,
        "iso_peak_sensitivity": a.iso_peak_sensitivity,
        "iso_peak_sensitivity_freq": a.iso_peak_sensitivity_freq,
        "iso_sensitivity_at": ISO_POINT,
        "iso14839_zone": a.iso14839_zone or None,
        "disk_margin": a.disk_margin,
        "disk_margin_freq": a.disk_margin_freq,
        "disk_gain_margin_db": a.disk_gain_margin_db,
        "disk_phase_margin_deg": a.disk_phase_margin_deg,
        "noise_gain": a.noise_gain,
        "kc_stability_limit": kc_limit,
        "kc_stability_interval": list(kc_interval),
        **({"loop_broken_at": broken_at} if broken_at is not None else {}),
    }


def loop_figure_rows(t, loops, broken_at: str) -> None:
    """The rows of a closed-loop table shared by every design kind, one column per LoopAnalysis
    of ``loops``: stability, least-damped pair, phase, gain and delay margins, Ms, the disk
    margin with where the loop is broken (``broken_at``, ``loop_break``) beside each figure taken
    there; the ISO 14839-3 Ms at the gap sensor, where the standard injects."""
    t.add_row("stable", *("yes" if a.stable else "NO" for a in loops))
    t.add_row("least-damped pair ζ", *(f"{a.dominant.zeta:.3f}" for a in loops))
    t.add_row("  natural / damped freq.", *(f"{eng(a.dominant.fn, 'Hz', 3)} / {eng(a.dominant.fd, 'Hz', 3)}" for a in loops))
    t.add_row(f"phase margin, loop cut at {broken_at}", *(f"{a.phase_margin_deg:.1f}° @ {eng(a.crossover / (2 * np.pi), 'Hz', 3)}" for a in loops))
    t.add_row(f"gain margin lower / upper, cut at {broken_at}", *(f"{a.gain_margin_lower_db:.2f} / {a.gain_margin_upper_db:.2f} dB" for a in loops))
    t.add_row(f"delay margin, cut at {broken_at}", *(eng(a.delay_margin_s, "s", 3) for a in loops))
    t.add_row(f"peak sensitivity Ms, loop cut at {broken_at}",
              *(f"{a.peak_sensitivity:.2f} @ {eng(a.peak_sensitivity_freq / (2 * np.pi), 'Hz', 3)}" for a in loops))
    t.add_row("Ms at the gap sensor (ISO 14839-3)",
              *(f"{a.iso_peak_sensitivity:.3f} ({a.iso14839_zone}) @ {eng(a.iso_peak_sensitivity_freq / (2 * np.pi), 'Hz', 3)}"
                for a in loops))
    t.add_row(f"disk margin α, loop cut at {broken_at}",
              *(f"{a.disk_margin:.3f} @ {eng(a.disk_margin_freq / (2 * np.pi), 'Hz', 3)}" for a in loops))
    t.add_row("  disk gain margin (with phase)", *(f"±{a.disk_gain_margin_db:.2f} dB" for a in loops))
    t.add_row("  disk phase margin (with gain)", *(f"±{a.disk_phase_margin_deg:.1f}°" for a in loops))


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


def cdm_json(info) -> dict | None:
    """The ``cdm`` object of a loop designed by the coefficient diagram method."""
    if info is None:
        return None
    return {"tau": info.tau, "gammas": list(info.gammas), "coefficients": list(info.coefficients),
            "stability_limits": list(info.stability_limits), "target_poles": info.target_poles}


def brief_json(a) -> dict:
    return {"stable": a.stable, "phase_margin_deg": a.phase_margin_deg,
            "gain_margin_lower_db": a.gain_margin_lower_db, "gain_margin_upper_db": a.gain_margin_upper_db,
            "peak_sensitivity": a.peak_sensitivity, "iso_peak_sensitivity": a.iso_peak_sensitivity,
            "iso14839_zone": a.iso14839_zone or None,
            "disk_margin": a.disk_margin, "dominant_zeta": a.dominant.zeta, "dominant_fn": a.dominant.fn}


def quantity_table(title):
    from rich.table import Table

    t = Table(title=title, title_justify="left")
    t.add_column("quantity"), t.add_column("value", justify="right"), t.add_column("note")
    return t


def poly_text(coefficients) -> str:
    return "[" + ", ".join(f"{c + 0.0:.4g}" for c in coefficients) + "]"  # + 0.0: no "-0"


def cdm_rows(t, info, what="target"):
    if info is None:
        return
    gammas = ", ".join(f"{g:g}" for g in info.gammas)
    limits = ", ".join(f"{g:.3g}" for g in info.stability_limits)
    t.add_row("CDM tau", eng(info.tau, "s"), f"stability indices [{gammas}], limits γ* [{limits}] (Eq. 3.8)")
    t.add_row(f"CDM {what} polynomial", poly_text(info.coefficients), "highest power first")
