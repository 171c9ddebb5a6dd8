"""``levtune schedule`` output: the gain table with each breakpoint's margins as run, the worst
case over the breakpoints and midpoints beside the fixed controllers, the runs while the gap
moves (ramps and staircases), the slowness of the scheduling variable, and the same as JSON."""

from __future__ import annotations

import json
import math

import numpy as np

from levtune.config import required
from levtune.report.format import eng, jsonable
from levtune.schedule.analysis import FIGURES, ScheduleAnalysis
from levtune.schedule.simulate import SLOW, Motion
from levtune.schedule.table import gain_columns

LABELS = {"phase_margin_deg": ("phase margin", "deg"), "gain_margin_lower_db": ("lower gain margin", "dB"),
          "gain_margin_upper_db": ("upper gain margin", "dB"), "delay_margin_s": ("delay margin", "s"),
          "peak_sensitivity": ("peak sensitivity Ms", ""), "disk_margin": ("disk margin α", ""),
          "zeta": ("least damping", "")}
RUN_FIELDS = (("saturation_time", "clamped [ms]", "ms"), ("time_on_low_stop", "low stop [ms]", "ms"),
              ("time_on_high_stop", "high stop [ms]", "ms"), ("contacts", "contacts", ""),
              ("overshoot", "overshoot", "%"), ("peak_current", "peak |i| [A]", "A"))


def _value(value: float, unit: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if unit == "deg":
        return f"{value:.2f}°"
    if unit == "deg1":
        return f"{value:.1f}°"
    if unit == "dB":
        return f"{value:.2f} dB"
    if unit == "%":
        return f"{100 * value:.1f} %"
    if unit == "ms":
        return f"{value * 1e3:.1f}"
    if unit == "A":
        return f"{value:.3f}"
    if unit == "um":
        return f"{value * 1e6:.1f}"
    if unit == "s":
        return eng(value, unit, 4)
    return f"{value:.4g}"


def _mm(gap: float) -> str:
    return f"{gap * 1e3:.4g} mm"


def title(a: ScheduleAnalysis) -> str:
    s = required(a.config.schedule, "schedule")
    from levtune.schedule.simulate import filter_tau, trims_scheduled

    tau = filter_tau(a.config, a.table)
    variable = s.variable if tau is None else f"{s.variable} gap, filter_tau {eng(tau, 's')}"
    return (f"levtune schedule: {a.config.actuator.name} over the {s.over} ({variable}, {s.interpolation}, "
            f"{len(a.table.points)} breakpoints {_mm(a.table.gaps[0])} to {_mm(a.table.gaps[-1])}, trims "
            f"{'scheduled' if trims_scheduled(a.config) else 'held at actuator.gap'})")


SCALE = {"s": (1e3, "ms"), "A": (1.0, "A"), "A/m": (1.0, "A/m"), "A s/m": (1.0, "A s/m"), "V/A": (1.0, "V/A")}
"""How a gain column is shown: (factor, unit in the header)."""


def gain_table(a: ScheduleAnalysis):
    """The breakpoints: gap, trim and gains (a column left out where every breakpoint has the
    same value, e.g. the applied current PI), and the margins as run there (model (c))."""
    from rich.table import Table

    s = required(a.config.schedule, "schedule")
    how = (f"tuned at each breakpoint, smoothness {s.smoothness:g}" if a.table.tuned else
           "the closed-form design at each breakpoint")
    table = Table(title=f"Gain table: {how}, as run (model (c))")
    rows = [gain_columns(p) for p in a.table.points]
    varying = [name for name in rows[0] if len({r[name][0] for r in rows}) > 1]
    table.add_column("gap mm", justify="right")
    payload = a.frozen.payload
    if payload is not None:  # over the settled gap: the payload that settles there
        table.add_column("payload kg", justify="right")
    for name in varying:
        factor, unit = SCALE.get(rows[0][name][1], (1.0, rows[0][name][1]))
        table.add_column(f"{name} {unit}", justify="right")
    for name in ("PM", "GM dB", "Ms", "ζ"):
        table.add_column(name, justify="right")
    f = a.frozen.figures
    for k, (p, row) in enumerate(zip(a.table.points, rows)):
        gains = [_gain(row[name][0] * SCALE.get(row[name][1], (1.0, ""))[0]) for name in varying]
        load = [] if payload is None else [f"{payload[k]:.4g}"]
        table.add_row(f"{p.gap * 1e3:.4g}", *load, *gains, _value(f.phase_margin_deg[k], "deg1"),
                      f"{f.gain_margin_lower_db[k]:.1f}/{f.gain_margin_upper_db[k]:.1f}",
                      f"{f.peak_sensitivity[k]:.2f}{f.zone[k]}", f"{f.zeta[k]:.3f}")
    return table, [name for name in rows[0] if name not in varying]


def _gain(value: float) -> str:
    """A gain in a table cell: four significant digits, without an exponent up to 10^6."""
    return f"{value:.0f}" if 1e4 <= abs(value) < 1e6 else f"{value:.4g}"


def worst_rows(a: ScheduleAnalysis) -> list[tuple[str, str, str, str, str]]:
    """(figure, scheduled, where, config's design fixed, best single fixed) of every figure."""
    f = a.frozen
    rows = []
    for figure, _ in FIGURES:
        label, unit = LABELS[figure]
        value, i = f.worst(figure)
        rows.append((label, _value(value, unit) if f.figures.stable.all() else "unstable", _point(a, i),
                     _fixed(a, a.nominal, figure, unit), _fixed(a, a.best_fixed, figure, unit)))
    return rows


def _fixed(a: ScheduleAnalysis, fixed, figure: str, unit: str) -> str:
    """A fixed controller's worst value, or where it is unstable."""
    unstable = np.flatnonzero(~fixed.figures.stable)
    if unstable.size:
        gaps = a.frozen.gap[unstable]
        return f"unstable {_mm(gaps.min())}" + (f"-{_mm(gaps.max())}" if gaps.size > 1 else "")
    return _value(fixed.worst(figure), unit)


def _point(a: ScheduleAnalysis, i: int) -> str:
    f = a.frozen
    kind = "breakpoint" if f.at_breakpoint[i] else "midpoint"
    load = "" if f.payload is None else f", {f.payload[i]:.3g} kg"
    return f"{_mm(f.gap[i])}{load} ({kind})"


def worst_table(a: ScheduleAnalysis):
    from rich.table import Table

    table = Table(title="Worst case over the breakpoints and midpoints, frozen (model (c))")
    for name in ("figure", "scheduled", "where", f"fixed {_mm(a.nominal.designed_at)}",
                 f"fixed {_mm(a.best_fixed.designed_at)}"):
        table.add_column(name)
    for row in worst_rows(a):
        table.add_row(*row)
    return table


def motion_table(m: Motion):
    from rich.table import Table

    table = Table(title="While the gap moves: the nonlinear plant as run, no noise (clamped: a controller output "
                  "clamped off the stops)")
    table.add_column("run")
    table.add_column("controller")
    fields: tuple[tuple[str, str, str], ...] = RUN_FIELDS
    if any("away" in run.values for row in m.runs.values() for run in row.values()):
        fields = RUN_FIELDS + (("away", "away [µm]", "um"),)  # payload runs: the push against the travel
    for _, label, _ in fields:
        table.add_column(label, justify="right")
    for name, row in m.runs.items():
        for k, (controller, run) in enumerate(row.items()):
            values = run.values
            cells = [_cell(values, field, unit, bool(run.metrics.hit_stop[0])) for field, _, unit in fields]
            table.add_row(_short(name) if k == 0 else "", controller, *cells)
    return table


def _short(name: str) -> str:
    """"ramp 1.3 -> 0.8 mm at 10 mm/s" -> "ramp 1.3->0.8"; "payload 0 -> 2 kg ramp in ..." ->
    "payload 0->2 kg ramp"."""
    kind, rest = name.split(" ", 1)
    start, _, end = rest.split(" ")[:3]
    if kind == "payload":
        return f"{kind} {start}->{end} kg {rest.split(' ')[4]}"
    return f"{kind} {start}->{end}"


def _cell(values: dict, field: str, unit: str, hit_stop: bool) -> str:
    if field not in values:
        return "n/a"
    if field == "contacts":
        return str(int(values[field]))
    text = _value(values[field], unit)
    return f"{text} (stop)" if field == "overshoot" and hit_stop else text


def rate_line(m: Motion) -> str:
    r = m.rate
    verdict = ("slow against the loop" if r.slow else
               f"TOO FAST for the schedule (ratio above {SLOW:g}): the frozen-point analysis does not cover it")
    return (f"scheduling variable at {r.rate * 1e3:.3g} mm/s: {verdict}; ratio {r.ratio:.3g} (rate x max |d ln p/dx| "
            f"/ smallest crossover, p = sqrt(-k_x/m)); the range takes {eng(r.crossing, 's')} against the loop's "
            f"time constant 1/w_c = {eng(r.loop_time, 's')}")


def print_report(console, a: ScheduleAnalysis, m: Motion | None) -> None:
    console.print(title(a), soft_wrap=True, highlight=False, markup=False)
    table, constant = gain_table(a)
    console.print(table)
    if constant:
        same = ", ".join(f"{name} {eng(v, unit, 4)}" for name, (v, unit) in gain_columns(a.table.points[0]).items()
                         if name in constant)
        console.print(f"the same at every breakpoint: {same}", soft_wrap=True, highlight=False, markup=False)
    console.print(worst_table(a))
    if m is not None:
        console.print(motion_table(m))
        console.print(rate_line(m), soft_wrap=True, highlight=False, markup=False)
    for note in notes(a, m):
        console.print(f"note: {note}", soft_wrap=True, highlight=False, markup=False)


def notes(a: ScheduleAnalysis, m: Motion | None) -> list[str]:
    out = [f"the best single fixed controller is the design at {_mm(a.best_fixed.designed_at)} (the largest "
           "worst-case phase margin over the points); the config's own design is at "
           f"{_mm(a.nominal.designed_at)}"]
    out += [f"{_mm(t.gap)}: {t.note}" for t in a.table.tuned if t.note]
    if m is None:
        out.append("simulation skipped (--no-simulate)")
    return out


def as_json(a: ScheduleAnalysis, m: Motion | None) -> dict:
    s = required(a.config.schedule, "schedule")
    f = a.frozen.figures
    points = []
    for i in np.argsort(a.frozen.gap, kind="stable"):
        points.append({"gap": a.frozen.gap[i], "breakpoint": bool(a.frozen.at_breakpoint[i]),
                       "lower": int(a.frozen.lower[i]), "weight": a.frozen.weight[i], "stable": bool(f.stable[i]),
                       **{name: getattr(f, name)[i] for name, _ in FIGURES}, "iso14839_zone": f.zone[i]})
        if a.frozen.payload is not None:
            points[-1]["payload"] = a.frozen.payload[i]
    from levtune.schedule.simulate import filter_tau, trims_scheduled

    loads = a.frozen.payload
    out: dict = {
        "over": s.over, "variable": s.variable, "interpolation": s.interpolation, "trim": trims_scheduled(a.config),
        "filter_tau": filter_tau(a.config, a.table),
        "breakpoints": [{"gap": p.gap, **({} if loads is None else {"payload": loads[k]}),
                         **{_key(name): v for name, (v, _) in gain_columns(p).items()}}
                        for k, p in enumerate(a.table.points)],
        "points": points,
        "worst": {name: {"value": a.frozen.worst(name)[0], "gap": a.frozen.gap[a.frozen.worst(name)[1]]}
                  for name, _ in FIGURES},
        "fixed": {"config": {"designed_at": a.nominal.designed_at,
                             "worst": {name: a.nominal.worst(name) for name, _ in FIGURES}},
                  "best": {"designed_at": a.best_fixed.designed_at,
                           "worst": {name: a.best_fixed.worst(name) for name, _ in FIGURES}}},
    }
    if m is not None:
        out["runs"] = {name: {c: run.values for c, run in row.items()} for name, row in m.runs.items()}
        out["rate"] = {"rate": m.rate.rate, "ratio": m.rate.ratio, "slow": m.rate.slow, "crossing": m.rate.crossing,
                       "loop_time": m.rate.loop_time}
    return jsonable(out)


def _key(label: str) -> str:
    """The JSON key of a gain column: "I_0" -> "bias_current", "current K_P" -> "current_kp"."""
    return "bias_current" if label == "I_0" else label.lower().replace(" ", "_")


def write_json(out, a: ScheduleAnalysis, m: Motion | None) -> None:
    json.dump(as_json(a, m), out, indent=2, allow_nan=False)
    out.write("\n")
