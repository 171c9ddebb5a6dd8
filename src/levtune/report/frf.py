"""``levtune frf``'s output: the reader's choices, the measured figures beside model (c)'s, the
bands where the two differ, the low-coherence points; the same as JSON; the Bode overlay."""

from __future__ import annotations

import math

import numpy as np

from levtune.report.format import eng, jsonable


def _hz(value: float) -> str:
    return "n/a" if value is None or not math.isfinite(value) else eng(value, "Hz", 4)


def _peak_text(p) -> str:
    return "n/a" if p is None else f"{p.value:.4g} ({p.zone}) @ {_hz(p.frequency_hz)}"


def _number(value: float, unit: str, digits: int = 2) -> str:
    if value is None or math.isnan(value):
        return "n/a (no crossing in the band)"
    if math.isinf(value):
        return "∞"
    return f"{value:.{digits}f}{unit}"


def figure_table(c):
    """Measured against model (c): Ms (where a sensitivity is measured or follows from a
    loop gain), the margins of a measured loop gain; None when neither applies."""
    from rich.table import Table

    rows = []
    if c.measured_ms is not None or c.model_ms is not None:
        rows.append(("Ms at the gap sensor (ISO 14839-3)", _peak_text(c.measured_ms), _peak_text(c.model_ms_at_points),
                     _peak_text(c.model_ms)))
    for name, field, unit in (("phase margin, loop cut at the gap sensor", "phase_margin_deg", "°"),
                              ("  crossover", "crossover_hz", None),
                              ("gain margin lower, cut at the gap sensor", "gain_margin_lower_db", " dB"),
                              ("gain margin upper, cut at the gap sensor", "gain_margin_upper_db", " dB")):
        if c.measured_margins is None:
            break
        values = [getattr(m, field) for m in (c.measured_margins, c.model_margins_at_points, c.model_margins)]
        rows.append((name, *(_hz(v) if unit is None else _number(v, unit) for v in values)))
    if not rows:
        return None
    t = Table(title=f"Measured {c.model.what} against model (c) as run", title_justify="left")
    for name in ("figure", "measured", "model (c) at the measured frequencies", "model (c)"):
        t.add_column(name, justify="left" if name == "figure" else "right")
    for row in rows:
        t.add_row(*row)
    return t


def band_lines(c) -> list[str]:
    """The bands where model and measurement differ beyond the tolerance, one line each (or one
    line saying there is none), and the low-coherence points."""
    tol = f"{c.tolerance_db:g} dB / {c.tolerance_deg:g}°"
    if not c.bands:
        lines = [f"no band where model (c) and the measurement differ by more than {tol} "
                 f"({c.data.frequency_hz.size - c.low_coherence.size} points of full weight)"]
    else:
        lines = [f"{len(c.bands)} band{'s' if len(c.bands) > 1 else ''} where the measurement differs from model (c) "
                 f"by more than {tol} (measured over model):"]
        lines += [f"  {_hz(b.low_hz)} to {_hz(b.high_hz)}: {b.points} point{'s' if b.points > 1 else ''}, up to "
                  f"{b.worst_db:+.2f} dB, {b.worst_deg:+.1f}°" for b in c.bands]
    if c.low_coherence.size:
        shown = ", ".join(f"{_hz(c.data.frequency_hz[i])} (γ² {c.data.coherence[i]:.2f})" for i in c.low_coherence[:12])
        more = f" and {c.low_coherence.size - 12} more" if c.low_coherence.size > 12 else ""
        lines.append(f"{c.low_coherence.size} point{'s' if c.low_coherence.size > 1 else ''} with coherence below "
                     f"{c.min_coherence:g}, weighted down (they flag no band and set no measured Ms): {shown}{more}")
    return lines


def print_report(console, c) -> None:
    for line in c.data.choices:
        console.print(f"read {c.data.file}: {line}", soft_wrap=True, highlight=False, markup=False)
    console.print(f"measured: {c.model.description}; model (c) as run, sampled at {eng(c.model.dt, 's')}",
                  soft_wrap=True, highlight=False, markup=False)
    table = figure_table(c)
    if table is not None:
        console.print(table)
    for line in band_lines(c):
        console.print(line, soft_wrap=True, highlight=False, markup=False)


def _peak_json(p) -> dict | None:
    return None if p is None else {"value": p.value, "frequency_hz": p.frequency_hz, "iso14839_zone": p.zone}


def _margins_json(m) -> dict | None:
    return None if m is None else {"phase_margin_deg": m.phase_margin_deg, "crossover_hz": m.crossover_hz,
                                   "gain_margin_lower_db": m.gain_margin_lower_db,
                                   "gain_margin_upper_db": m.gain_margin_upper_db,
                                   "loop_broken_at": "gap sensor"}


def as_json(c) -> dict:
    """The report as JSON types (SI units but frequencies in Hz, as the CSV; NaN as null)."""
    d = c.data
    return jsonable({
        "file": d.file, "what": c.model.what, "measured": c.model.description, "model_sample_time": c.model.dt,
        "read": list(d.choices),
        "tolerance_db": c.tolerance_db, "tolerance_deg": c.tolerance_deg, "min_coherence": c.min_coherence,
        "ms": None if c.model_ms is None else {
            "point": "gap sensor (ISO 14839-3)", "measured": _peak_json(c.measured_ms),
            "model_at_measured_frequencies": _peak_json(c.model_ms_at_points), "model": _peak_json(c.model_ms)},
        "margins": None if c.measured_margins is None else {
            "measured": _margins_json(c.measured_margins),
            "model_at_measured_frequencies": _margins_json(c.model_margins_at_points),
            "model": _margins_json(c.model_margins)},
        "bands": [{"low_hz": b.low_hz, "high_hz": b.high_hz, "points": b.points, "worst_db": b.worst_db,
                   "worst_deg": b.worst_deg} for b in c.bands],
        "low_coherence": [{"frequency_hz": float(d.frequency_hz[i]), "coherence": float(d.coherence[i]),
                           "line": int(d.lines[i])} for i in c.low_coherence],
        "points": [{"frequency_hz": float(f), "difference_db": float(db), "difference_deg": float(deg),
                    "weight": float(w)}
                   for f, db, deg, w in zip(d.frequency_hz, c.difference_db, c.difference_deg, c.weight)],
    })


def frf_plot(c, path) -> None:
    """Bode overlay: the measurement (low-coherence points hollow) on model (c) (a dense line and
    its values at the measured frequencies), the flagged bands shaded; PNG or SVG."""
    from levtune.report.plots import agg_pyplot, save_figure

    plt = agg_pyplot()
    d = c.data
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(10.0, 7.5), sharex=True)
    f = np.geomspace(d.frequency_hz[0], min(d.frequency_hz[-1], c.model.nyquist_hz * (1 - 1e-9)), 600)
    dense = c.model.evaluate(2 * np.pi * f)
    ax_m.semilogx(f, 20 * np.log10(np.abs(dense)), color="tab:blue", label="model (c) as run")
    ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(dense))), color="tab:blue")
    good = c.weight >= 1.0
    measured_deg = np.degrees(np.unwrap(np.angle(d.response)))
    # the measured phase drawn on the model's branch at the first point
    shift = 360.0 * np.round((np.degrees(np.angle(c.model_at[0])) - measured_deg[0]) / 360.0)
    for mask, style in ((good, dict(color="tab:orange", label="measured")),
                        (~good, dict(facecolors="none", edgecolors="0.5", label=f"coherence < {c.min_coherence:g}"))):
        if mask.any():
            ax_m.scatter(d.frequency_hz[mask], 20 * np.log10(np.abs(d.response[mask])), s=12, **style)
            ax_p.scatter(d.frequency_hz[mask], (measured_deg + shift)[mask], s=12,
                         **{k: v for k, v in style.items() if k != "label"})
    for b in c.bands:
        for ax in (ax_m, ax_p):
            ax.axvspan(b.low_hz, b.high_hz, color="tab:red", alpha=0.15)
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_m.set_title(f"{c.model.what}: measured against model (c) (bands beyond ±{c.tolerance_db:g} dB / "
                   f"±{c.tolerance_deg:g}° shaded)", fontsize=10)
    ax_m.legend(fontsize=8)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", linewidth=0.3)
    save_figure(fig, path)
