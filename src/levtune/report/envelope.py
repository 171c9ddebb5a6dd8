"""``levtune envelope`` output: the worst-case tables (over the operating grid with nominal parts,
and including the part tolerances), the shares (stable, meeting the requirements) and the yield
of the Monte Carlo units, JSON, one CSV row per point, and the maps and the units' histogram
(matplotlib imported only for --plot)."""

from __future__ import annotations

import csv as csv_module
import json
import math

import numpy as np

from levtune.config.envelope import Tolerances
from levtune.envelope.run import EnvelopeResult, PointSet, Worst
from levtune.report.format import eng, jsonable

FACTOR_COLUMNS = tuple(f"{name}_factor" for name in Tolerances.model_fields)
"""One column per tolerance: the point's factor 1 + e (1 where the parts are nominal)."""
CSV_COLUMNS = ("set", "unit", "payload_kg", "gap_setpoint_m", "temperature_degC", *FACTOR_COLUMNS, "zero_current",
               "feasible", "gap_m", "bias_current_A", "mass_kg", "k_i", "k_x", "inductance_H", "resistance_ohm",
               "stable", "spectral_radius", "phase_margin_deg", "crossover_rad_s", "gain_margin_lower_db",
               "gain_margin_upper_db", "delay_margin_s", "peak_sensitivity", "iso_peak_sensitivity", "iso14839_zone", "zeta",
               "disk_margin", "disk_gain_margin_db", "disk_phase_margin_deg", "meets_requirements", "failure")

TITLES = {"grid": "Worst case over the operating grid, nominal parts (loop as run, model (c))",
          "tolerances": "Worst case including part tolerances (tolerance corners and Monte Carlo units)"}


def _value(value: float, unit: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if math.isinf(value):
        return "∞"
    if unit == "deg":
        return f"{value:.2f}°"
    if unit == "dB":
        return f"{value:.2f} dB"
    if unit == "s":
        return eng(value, "s", 4)
    return f"{value:.4g}"


def worst_table(result: EnvelopeResult, which: str = "grid"):
    """The rich table of the worst case of each figure, where it occurs, and the nominal value:
    over the operating grid with nominal parts (``which`` "grid") or including the part
    tolerances ("tolerances")."""
    from rich.table import Table

    worst = result.worst if which == "grid" else result.worst_with_tolerances
    table = Table(title=TITLES[which])
    for name in ("figure", "worst", "where", "nominal"):
        table.add_column(name)
    zone = worst_zone(worst)
    for w in worst:
        table.add_row(w.label, _value(w.value, w.unit), w.where or "no stable point", _value(w.nominal, w.unit))
        if w.figure == "iso_peak_sensitivity":
            table.add_row("ISO 14839-3 zone", zone, w.where or "no stable point", result.nominal.iso14839_zone)
    return table


def worst_zone(worst: tuple[Worst, ...]) -> str:
    """The ISO 14839-3 zone of the worst Ms at the gap sensor among ``worst``."""
    ms = next(w for w in worst if w.figure == "iso_peak_sensitivity").value
    from levtune.loop.figures import iso14839_zone

    return iso14839_zone(ms) if not math.isnan(ms) else "n/a"


def share_lines(result: EnvelopeResult) -> list[str]:
    """One line per set (points, how many hold the load, are stable, meet the requirements),
    then the yield of the units."""
    lines = []
    for s in result.sets:
        n = len(s.points)
        infeasible = int(np.sum(~s.feasible))
        text = f"{s.title}: {n} points, stable {100 * s.share(s.stable):.1f} %, meet [requirements] {100 * s.share(s.meets):.1f} %"
        if infeasible:
            first = int(np.flatnonzero(~s.feasible)[0])
            text += f"; {infeasible} cannot hold the load, e.g. {s.label(first)}: {s.ops.reason[first]}"
        unstable = np.flatnonzero(s.feasible & ~s.stable)
        if unstable.size:
            text += f"; {unstable.size} unstable as run, e.g. {s.label(int(unstable[0]))}"
        lines.append(text)
    units = result.units
    if units is not None:
        lines.append(yield_line(result))
    return lines


def yield_line(result: EnvelopeResult) -> str:
    """The yield: units that meet every requirement wherever they run, and what the others fail."""
    units = result.units
    assert units is not None
    text = (f"yield: {100 * units.share:.1f} % of {units.count} Monte Carlo units meet [requirements] at every "
            f"operating point judged ({len(units.sites)})")
    failed = units.failure[units.failure != ""]
    if failed.size:
        keys, counts = np.unique(failed.astype(str), return_counts=True)
        order = np.argsort(-counts, kind="stable")
        text += "; the others fail " + ", ".join(f"{keys[i]} ({counts[i]})" for i in order)
    return text


def summary_markdown(result: EnvelopeResult, figures: tuple[str, ...] | None = None) -> str:
    """The worst cases (nominal, over the grid with nominal parts, including part tolerances,
    each where it occurs) and the yield as the Markdown docs/envelope.md embeds; ``figures``
    (Worst.figure names) keeps those rows only, as the README's excerpt does."""
    lines = ["| figure | nominal | grid, nominal parts | where | including part tolerances | where |",
             "| --- | --- | --- | --- | --- | --- |"]
    for grid, parts in zip(result.worst, result.worst_with_tolerances):
        if figures is not None and grid.figure not in figures:
            continue
        lines.append(f"| {grid.label} | {_value(grid.nominal, grid.unit)} | {_value(grid.value, grid.unit)} | "
                     f"{grid.where} | {_value(parts.value, parts.unit)} | {parts.where} |")
    zones = (result.nominal.iso14839_zone, worst_zone(result.worst), worst_zone(result.worst_with_tolerances))
    lines.append(f"| ISO 14839-3 zone (at the gap sensor) | {zones[0]} | {zones[1]} | | {zones[2]} | |")
    text = "\n".join(lines) + "\n"
    if result.units is not None:
        text += f"\n{yield_line(result)}.\n"
    return text


def print_tables(console, result: EnvelopeResult) -> None:
    console.print(worst_table(result, "grid"))
    if result.corners or (result.units is not None and not result.units.identical):
        console.print(worst_table(result, "tolerances"))
    for line in share_lines(result):
        console.print(line, soft_wrap=True, highlight=False, markup=False)
    for note in result.notes:
        console.print(f"note: {note}", soft_wrap=True, highlight=False, markup=False)


def _worst_json(worst: tuple[Worst, ...]) -> dict:
    return {w.figure: {"value": w.value, "nominal": w.nominal, "set": w.set_name, "point": w.where,
                       "requirement": f"requirements.{w.requirement}"} for w in worst}


def as_json(result: EnvelopeResult) -> dict:
    """The result as JSON types (SI units; NaN and infinities as null)."""
    sets = []
    for s in result.sets:
        sets.append({
            "name": s.name, "title": s.title, "axes": list(s.axes), "shape": list(s.shape) if s.shape else None,
            "points": len(s.points), "feasible_share": s.share(s.feasible), "stable_share": s.share(s.stable),
            "meets_requirements_share": s.share(s.meets),
            "infeasible": [{"point": s.label(int(i)), "reason": s.ops.reason[int(i)]}
                           for i in np.flatnonzero(~s.feasible)[:100]],
        })
    units = result.units
    return jsonable({
        "actuator": result.config.actuator.name,
        "nominal": {"phase_margin_deg": result.nominal.phase_margin_deg,
                    "gain_margin_lower_db": result.nominal.gain_margin_lower_db,
                    "gain_margin_upper_db": result.nominal.gain_margin_upper_db,
                    "delay_margin_s": result.nominal.delay_margin_s,
                    "peak_sensitivity": result.nominal.peak_sensitivity,
                    "iso_peak_sensitivity": result.nominal.iso_peak_sensitivity,
                    "disk_margin": result.nominal.disk_margin,
                    "disk_gain_margin_db": result.nominal.disk_gain_margin_db,
                    "disk_phase_margin_deg": result.nominal.disk_phase_margin_deg,
                    "iso14839_zone": result.nominal.iso14839_zone, "zeta": result.nominal.dominant.zeta},
        "worst": _worst_json(result.worst),
        "worst_iso14839_zone": worst_zone(result.worst),
        "worst_with_tolerances": _worst_json(result.worst_with_tolerances),
        "worst_iso14839_zone_with_tolerances": worst_zone(result.worst_with_tolerances),
        "tolerance_corners": {"corners": result.corner_count, "points": result.corner_points,
                              "at": "every grid point" if result.corner_scope is None else
                              f"the {result.corner_scope} worst grid points of each judged figure"},
        "sets": sets,
        "yield": units.share if units is not None else None,
        "units": None if units is None else {
            "count": units.count, "identical": units.identical, "sites": list(units.sites),
            "meets_requirements": int(np.sum(units.meets)),
            "failures": {str(k): int(v) for k, v in zip(*np.unique(units.failure[units.failure != ""].astype(str),
                                                                     return_counts=True))}},
        "notes": list(result.notes),
    })


def write_json(out, result: EnvelopeResult) -> None:
    json.dump(as_json(result), out, indent=2, allow_nan=False)
    out.write("\n")


def _rows(s: PointSet):
    f, ops, p = s.figures, s.ops, s.points
    factors = [p.factor(column[:-len("_factor")]) for column in FACTOR_COLUMNS]
    zero_current = p.zero_current  # whether that loop runs at these points (Points)
    for i in range(len(p)):
        unit = int(s.variant[i]) if s.name.endswith("units") and s.variant is not None else ""
        cells = [s.name, unit, p.payload[i], p.gap[i], p.temperature[i], *(v[i] for v in factors), zero_current,
                 bool(ops.feasible[i]), ops.gap[i], ops.bias_current[i], ops.plant.mass[i], ops.plant.k_i[i],
                 ops.plant.k_x[i], ops.plant.inductance[i], ops.plant.resistance[i], bool(s.stable[i])]
        if f is not None:
            cells += [f.spectral_radius[i], f.phase_margin_deg[i], f.crossover[i], f.gain_margin_lower_db[i],
                      f.gain_margin_upper_db[i], f.delay_margin_s[i], f.peak_sensitivity[i],
                      f.iso_peak_sensitivity[i], f.zone[i], f.zeta[i],
                      f.disk_margin[i], f.disk_gain_margin_db[i], f.disk_phase_margin_deg[i]]
        else:
            cells += [float("nan")] * 8 + ["", float("nan")] + [float("nan")] * 3
        cells += [bool(s.meets[i]), s.failure[i] or (ops.reason[i] if not ops.feasible[i] else "")]
        yield [repr(float(c)) if isinstance(c, (float, np.floating)) else
               ("true" if c is True else "false" if c is False else str(c)) for c in cells]


def write_csv(handle, result: EnvelopeResult) -> int:
    """One row per grid point, tolerance corner and unit at each of its operating points (SI
    units, 'nan' where not applicable); the row count."""
    writer = csv_module.writer(handle, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    count = 0
    for s in result.sets:
        for row in _rows(s):
            writer.writerow(row)
            count += 1
    return count


def plot(result: EnvelopeResult, path) -> None:
    """Maps of the phase margin and Ms over payload x gap (the hottest temperature of the gap
    grid, else payload x temperature) and the histogram of the Monte Carlo units' worst phase
    margin with the requirement marked, to PNG or SVG."""
    from levtune.report.plots import agg_pyplot, save_figure

    plt = agg_pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15.0, 4.8))
    grid = next((s for s in result.grids if s.name == "gap grid"), result.grids[0])
    shape = grid.shape or (len(grid.points),)
    for ax, figure, label in ((axes[0], "phase_margin_deg", "phase margin [deg]"),
                              (axes[1], "iso_peak_sensitivity", "Ms at the gap sensor [-]")):
        values = np.asarray(getattr(grid.figures, figure), dtype=float).reshape(shape)
        if grid.name == "gap grid":
            hot = int(np.nanargmax(grid.points.temperature.reshape(shape)[0, 0])) if shape[2] > 1 else 0
            field = values[:, :, hot]
            x = grid.points.payload.reshape(shape)[:, 0, 0]
            y = grid.points.gap.reshape(shape)[0, :, 0] * 1e3
            ax.set_ylabel("gap set-point [mm]")
            t = grid.points.temperature.reshape(shape)[0, 0, hot]
            ax.set_title(f"{label}, {'' if np.isnan(t) else f'{t:.4g} °C, '}zero-current loop off")
        else:
            field = values.reshape(shape)
            x = grid.points.payload.reshape(shape)[:, 0]
            y = grid.points.temperature.reshape(shape)[0, :]
            ax.set_ylabel("temperature [°C]")
            ax.set_title(label)
        if field.shape[0] > 1 and field.shape[1] > 1:
            mesh = ax.pcolormesh(x, y, field.T, shading="auto")
            fig.colorbar(mesh, ax=ax)
        else:
            ax.plot(x if field.shape[0] > 1 else y, field.ravel(), marker="o")
        ax.set_xlabel("payload [kg]")
    ax = axes[2]
    units = result.units
    if units is not None:
        pm = units.worst("phase_margin_deg", "min")
        pm = pm[np.isfinite(pm)]
        if pm.size:
            ax.hist(pm, bins=40)
        ax.axvline(result.requirements.min_phase_margin, color="k", linestyle="--", label="required")
        ax.set_title(f"Monte Carlo units: yield {100 * units.share:.1f} % of {units.count}")
        ax.set_xlabel("worst phase margin of the unit [deg]")
        ax.set_ylabel("units")
        ax.legend()
    else:
        ax.set_axis_off()
        ax.set_title("no Monte Carlo units")
    fig.tight_layout()
    save_figure(fig, path)
