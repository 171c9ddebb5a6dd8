"""The output of ``levtune simulate``: the rich summary, the JSON object, the CSV of the traces
and the plot (gap, current and its command, voltage against time; matplotlib imported only there)."""

from __future__ import annotations

import itertools

import numpy as np

from levtune.engineering import prefixed
from levtune.report.format import eng, jsonable

ROWS = (
    ("overshoot", "overshoot", "%"), ("settling_time", "settling time (2 %)", "s"),
    ("steady_state_error", "steady-state error", "m"), ("final_gap", "final gap", "m"),
    ("peak_deviation", "peak deviation", "m"), ("sag", "sag under the load", "m"),
    ("peak_current", "peak |current|", "A"),
    ("rms_current", "RMS current", "A"), ("peak_voltage", "peak |voltage|", "V"), ("energy", "energy drawn", "J"),
    ("saturation_time", "clamped off the stops", "s"), ("contacts", "end-stop contacts", ""),
    ("last_contact", "last on an end stop", "s"), ("time_on_low_stop", "time on the low stop", "s"),
    ("time_on_high_stop", "time on the high stop", "s"), ("mean_current_settled", "mean current, settled", "A"),
)
INVALID_MARK = " (stop)"
"""Appended to a metric that is invalid because the run hit an end stop (metrics.ON_STOP_INVALID)."""
STOP_NOTE = "(stop): invalid, the carrier hit an end stop (it caps the overshoot: a lower bound)"


def _value(name, unit, value) -> str:
    if unit == "%":
        return "n/a" if not np.isfinite(value) else f"{100 * value:.3g} %"
    if name == "contacts":
        return f"{int(value)}"
    return eng(value, unit)


def summary_tables(result) -> list:
    """One rich table: a row per metric, a column per scenario."""
    from rich.table import Table

    d = result.design
    op = d.operating_point
    title = (f"levtune simulate: {d.config.actuator.name} ({d.kind}, {d.config.actuator.model} plant, "
             f"{result.options.pwm} PWM, {noise_text(result)}; x0 {eng(op.gap, 'm')}, "
             f"I_0 {eng(op.bias_current, 'A')})")
    table = Table(title=title, title_justify="left")
    table.add_column("metric")
    for run in result.runs:
        table.add_column(f"{run.inputs.name} ({eng(run.inputs.duration, 's')})", justify="right")
    for name, label, unit in ROWS:
        table.add_row(label, *[_value(name, unit, float(getattr(run.metrics, name)[0]))
                               + (INVALID_MARK if name in run.metrics.invalid(0) else "") for run in result.runs])
    if any(run.metrics.invalid(0) for run in result.runs):
        table.caption, table.caption_justify = STOP_NOTE, "left"
    tables = [table]
    if result.batch is not None:
        tables.append(batch_table(result.batch))
    return tables


def noise_text(result) -> str:
    """The noise the runs added: "no noise", or its sigma on the gap and current readings."""
    from levtune.simulation.traces import applied_noise

    gap, current = applied_noise(result.design, result.options)
    parts = [f"σ_{name} {eng(sigma, unit)}" for name, sigma, unit in (("x", gap, "m"), ("i", current, "A")) if sigma]
    return "noise " + ", ".join(parts) if parts else "no noise"


def noise_json(result) -> dict:
    """The noise the runs added: {"applied": any, "gap": sigma [m], "current": sigma [A]}."""
    from levtune.simulation.traces import applied_noise

    gap, current = applied_noise(result.design, result.options)
    return {"applied": bool(gap or current), "gap": gap, "current": current}


STATISTICS = (("mean", "mean"), ("std", "std"), ("p5", "p5"), ("p50", "median"), ("p95", "p95"),
              ("worst", "worst"))
"""(key of batch.statistics, column heading) of the Monte Carlo table, in order."""


def batch_table(batch):
    """The Monte Carlo distribution of every metric (mean, standard deviation, 5 %, 50 %, 95 %,
    worst), one row per metric with its unit in the label and one prefix for the row (see
    :func:`row_scale`), so that the table fits 80 columns; then the share of the runs that meet
    the simulation requirements (or that none is set), the runs that cannot hold the load and
    those that hit an end stop."""
    from rich import box
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=f"Monte Carlo: {batch.runs} runs of {batch.inputs.name} (seed {batch.seed})",
                  title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False, caption_justify="left")
    table.add_column("metric", no_wrap=True)
    for _, heading in STATISTICS:
        table.add_column(heading, justify="right", no_wrap=True)
    for name, label, unit in ROWS:
        stats = batch.statistics[name]
        values = [stats[key] for key, _ in STATISTICS]
        scale, shown, decimals = row_scale(values, unit)
        table.add_row(escape(f"{label} [{shown}]" if shown else label),
                      *["n/a" if not np.isfinite(v) else f"{v / scale:.{decimals}f}" for v in values])
    table.caption = escape("\n".join(batch_notes(batch)))
    return table


def row_scale(values, unit: str) -> tuple[float, str, int]:
    """(scale, unit shown, decimals) for a row of ``values`` [unit]: the SI prefix of the largest
    finite |value| (engineering steps of 10^3; % for the dimensionless overshoot), and enough
    decimals for 4 significant digits of it."""
    finite = [abs(v) for v in values if np.isfinite(v)]
    largest = max(finite, default=0.0)
    if unit == "%":
        scale, shown = 0.01, "%"
    elif unit == "":
        scale, shown = 1.0, ""
    else:
        exponent = 0 if largest == 0 else min(max(int(np.floor(np.log10(largest) / 3) * 3), -15), 9)
        scale, shown = 10.0**exponent, prefixed(exponent, unit)
    digits = 0 if largest == 0 else int(np.floor(np.log10(largest / scale)))
    return scale, shown, max(0, 3 - digits)


def batch_notes(batch) -> list[str]:
    """The lines under the Monte Carlo table: the share of the runs meeting the simulation
    requirements, the runs not simulated, the runs that hit an end stop."""
    if batch.passed is not None:
        lines = [f"{100 * batch.passed:.1f} % of the {batch.runs} runs meet the requirements "
                 f"({batch.requirement_text})"]
    else:
        lines = ["no share of runs meeting the requirements: [requirements] sets none that a simulation "
                 "measures (max_overshoot, max_settling_time, max_energy)"]
    if batch.infeasible:
        lines.append(f"{batch.infeasible} runs cannot hold the load: not simulated, counted as failing")
    if batch.hit_stop:
        lines.append(f"{batch.hit_stop} runs hit an end stop: their overshoot and settling time are left out")
    return lines


def result_json(result, config_name: str = "") -> dict:
    """``levtune simulate --json``: one object, SI units (overshoot as a fraction), NaN as null."""
    d = result.design
    data = {
        "config": config_name, "actuator": d.config.actuator.name, "kind": d.kind,
        "model": d.config.actuator.model, "linear_only": bool(result.table.linear_only),
        "engine": result.runs[0].traces.engine if result.runs else None,
        "pwm": result.options.pwm, "noise": noise_json(result), "seed": result.options.seed,
        "operating_point": {"gap": d.operating_point.gap, "bias_current": d.operating_point.bias_current},
        "scenarios": [{"name": r.inputs.name, "kind": r.inputs.kind, "key": r.inputs.key,
                       "duration": r.inputs.duration, "dt": r.inputs.dt, "samples": r.inputs.samples,
                       "target_gap": r.inputs.target, "metrics": r.metrics.run(0),
                       "invalid": r.metrics.invalid(0)} for r in result.runs],
        "notes": list(result.notes),
    }
    if result.batch is not None:
        b = result.batch
        data["monte_carlo"] = {"runs": b.runs, "seed": b.seed, "scenario": b.inputs.name,
                               "statistics": b.statistics, "passed": b.passed,
                               "requirements": b.requirement_text, "infeasible": b.infeasible,
                               "hit_stop": b.hit_stop}
    return jsonable(data)


CSV_COLUMNS = ("t", "gap", "gap_ref", "gap_meas", "velocity", "current", "i_meas", "command", "voltage", "energy",
               "saturated", "contact", "payload", "force")
CSV_CHUNK = 8192
"""Rows formatted at once: the CSV is written in such chunks, its memory flat in the duration."""


def csv_rows(result, decimate: int = 1) -> int:
    """Data rows :func:`write_traces_csv` writes (every ``decimate``-th sample of every scenario)."""
    return sum(-(-run.inputs.samples // decimate) for run in result.runs)


def write_traces_csv(handle, result, decimate: int = 1, progress=None) -> int:
    """Every ``decimate``-th fast sample of every scenario (from t = 0) to the text file ``handle``:
    a header row, then one row per sample (SI units; 9 significant digits, an empty cell for NaN),
    formatted and written CSV_CHUNK rows at a time; ``progress(rows written)`` after each chunk.
    Returns the data rows written."""
    handle.write("scenario," + ",".join(CSV_COLUMNS) + "\n")
    written = 0
    for run in result.runs:
        tr, n = run.traces, run.inputs.samples
        prefix = run.inputs.name.replace(",", " ") + ","
        columns = [None, tr.gap[0], tr.gap_ref, tr.gap_meas[0], tr.velocity[0], tr.current[0], tr.i_meas[0],
                   tr.command[0], tr.voltage[0], tr.energy[0], tr.saturated[0], tr.contact[0], tr.payload, tr.force]
        for first in range(0, n, CSV_CHUNK * decimate):
            rows = slice(first, min(first + CSV_CHUNK * decimate, n), decimate)
            t = np.arange(rows.start, rows.stop, decimate) * tr.dt  # = Traces.t at those samples
            cells = [_cells(t if c is None else c[rows]) for c in columns]
            handle.write("".join([prefix + ",".join(row) + "\n" for row in zip(*cells)]))
            written += len(cells[0])
            if progress is not None:
                progress(written)
    return written


def traces_csv(result, decimate: int = 1) -> str:
    """:func:`write_traces_csv` as one string (small runs, tests)."""
    import io

    out = io.StringIO()
    write_traces_csv(out, result, decimate)
    return out.getvalue()


def _cells(values) -> list[str]:
    """The CSV texts of one column: a bool as 0/1, a float with 9 significant digits (format .9g),
    a NaN or infinity empty; a value held over samples (a command, a set point, a payload)
    formatted once per run of equal samples."""
    values = np.asarray(values)
    if values.dtype == bool:
        return np.where(values, "1", "0").tolist()
    values = values.astype(float, copy=False)
    if not values.size:
        return []
    starts = np.flatnonzero(np.concatenate(([True], values[1:] != values[:-1])))
    if 2 * starts.size > values.size:
        return _formatted(values)
    lengths = np.diff(np.append(starts, values.size))
    return np.repeat(np.array(_formatted(values[starts]), dtype=object), lengths).tolist()


def _formatted(values) -> list[str]:
    cells = list(map(format, values.tolist(), itertools.repeat(".9g")))
    for j in np.flatnonzero(~np.isfinite(values)).tolist():
        cells[j] = ""
    return cells


def plot(result, path) -> None:
    """Gap with its set point, coil current with the current command, and voltage against time,
    one line per scenario, to ``path`` (.png or .svg)."""
    from levtune.report.plots import DESIGN_SIZE, agg_pyplot, save_figure

    plt = agg_pyplot()
    fig, axes = plt.subplots(3, 1, figsize=DESIGN_SIZE, sharex=True)
    for run in result.runs:
        tr, name = run.traces, run.inputs.name
        line = axes[0].plot(tr.t, tr.gap[0] * 1e3, label=name)[0]
        if np.any(np.isfinite(run.inputs.gap_ref)) and run.inputs.kind in ("step", "ramp", "lift-off"):
            axes[0].plot(tr.t, tr.gap_ref * 1e3, "--", color=line.get_color(), linewidth=0.8)
        axes[1].plot(tr.t, tr.current[0], color=line.get_color(), label=f"{name}: current")
        if np.any(np.isfinite(tr.command[0])):
            axes[1].plot(tr.t, tr.command[0], ":", color=line.get_color(), label=f"{name}: command")
        axes[2].plot(tr.t, tr.voltage[0], color=line.get_color(), label=name)
    axes[0].set_ylabel("gap [mm]")
    axes[1].set_ylabel("current [A]")
    axes[2].set_ylabel("voltage [V]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[0].set_title(f"{result.design.config.actuator.name}: simulated as run ({result.options.pwm} PWM)")
    save_figure(fig, path)
