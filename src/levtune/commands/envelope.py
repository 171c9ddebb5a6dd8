"""``levtune envelope``: run the operating envelope of one config (envelope.run) with a
progress bar on stderr when it takes long, and write what was asked for (tables, JSON, CSV,
plot), all outputs or none."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from levtune.errors import ConfigError
from levtune.commands.outputs import data_and_plot

PROGRESS_AFTER = 1.0
"""Seconds a run is expected to take (from its point count) above which a progress bar shows."""
POINTS_PER_SECOND = 5000.0
"""A conservative rate of fully analysed points, to decide on the progress bar in advance."""


def load_envelope_config(path: Path):
    """The config with its [envelope] (ConfigError naming the section when it has none)."""
    from levtune.config import load_config

    config = load_config(path)
    if config.envelope is None:
        raise ConfigError("has no [envelope] section: give at least one of payload, gap, temperature "
                          "or [envelope.tolerances] (see the config reference)", file=str(path), key="envelope")
    return config


def expected_points(config) -> int:
    from levtune.envelope.run import planned_points

    return planned_points(config)


def run(config_path: Path, *, json: bool = False, csv: str | None = None, plot: str | None = None,
        console=None, progress: bool | None = None, scheduler: str | None = None) -> int:
    """Run the envelope and print or write its results; the exit code (0). ``scheduler``: the
    address of a dask.distributed scheduler whose workers analyse the chunks (default:
    in-process; the same output)."""
    from levtune.chunks import check_scheduler
    from levtune.files import all_or_none, open_atomic
    from levtune.report import envelope as report

    if json and csv is not None:
        raise ConfigError("choose one of --json and --csv", key="--csv")
    csv_path, plot_path = data_and_plot((csv, "--csv", "envelope.csv"), plot, "envelope.png", inputs=(config_path,))
    scheduler = check_scheduler(scheduler)
    config = load_envelope_config(config_path)
    show = progress if progress is not None else (
        sys.stderr.isatty() and expected_points(config) / POINTS_PER_SECOND > PROGRESS_AFTER)
    try:
        result = _run(config, show, scheduler)
    except ConfigError as exc:
        raise exc.with_file(str(config_path)) from None
    with all_or_none():
        if plot_path is not None:
            report.plot(result, plot_path)
        if json:
            report.write_json(sys.stdout, result)
        elif csv_path is not None:
            with open_atomic(csv_path) as handle:
                rows = report.write_csv(handle, result)
            print(f"wrote {csv_path}: {rows} rows", file=sys.stderr)
        else:
            from levtune.commands.console import console as terminal

            report.print_tables(console or terminal(), result)
    if plot_path is not None:
        print(f"wrote {plot_path}", file=sys.stderr)
    return 0


def _run(config, show: bool, scheduler: str | None = None):
    from levtune.envelope.run import run_envelope

    if not show:
        return run_envelope(config, scheduler=scheduler)
    from rich.progress import Progress

    from levtune.commands.console import console

    with Progress(console=console(stderr=True), transient=True) as bar:
        task = bar.add_task("envelope", total=expected_points(config))
        return run_envelope(config, progress=lambda done, total: bar.update(task, completed=done, total=total),
                            scheduler=scheduler)


# ---------------------------------------------------------------------------------------------
# levtune check over the envelope


Finding = tuple[str, str, bool, object, object, str, str, str]


def check_findings(config, design, req) -> list[Finding]:
    """What ``levtune check`` reports of a config with [envelope], as (requirement name or
    "envelope", label, passed, measured, required, unit, relation, message): that every grid
    point and tolerance corner holds the load and is stable as run; each requirement at the
    worst point including the part tolerances (the message names it, e.g. "payload 2 kg, 60 °C,
    resistance +5 %", and gives the grid's worst with nominal parts beside it); min_yield against
    the share of Monte Carlo units that meet every requirement wherever they run."""
    from levtune.loop.figures import iso14839_zone
    from levtune.envelope.run import ZONES, run_envelope

    result = run_envelope(config, nominal=design)
    out: list[Finding] = []
    total, corners = result.grid_points, result.corner_points
    scope = f"{total} envelope points" + (f" and {corners} tolerance corners" if corners else "")
    bad = [(s, i) for s in result.grids + result.corners for i in np.flatnonzero(~s.feasible | ~s.stable)]
    if bad:
        s, i = bad[0]
        why = s.ops.reason[i] if not s.ops.feasible[i] else "not stable as run"
        message = f"{len(bad)} of {total + corners} envelope points and tolerance corners fail: at {s.label(int(i))}: {why}"
    else:
        message = f"all {scope} hold the load and are stable as run"
    out.append(("envelope", "envelope", not bad, len(bad), 0, "", "equal", message))
    texts = {"deg": lambda v: "n/a" if np.isnan(v) else f"{v:.1f}°", "dB": lambda v: "n/a" if np.isnan(v) else f"{v:.2f} dB",
             "s": lambda v: "n/a" if np.isnan(v) else f"{v * 1e3:.4g} ms", "": lambda v: "n/a" if np.isnan(v) else f"{v:.3g}"}
    with_parts = "with part tolerances" if corners or (result.units is not None and not result.units.identical) else "nominal parts"
    for w, grid in zip(result.worst_with_tolerances, result.worst):
        required = getattr(req, w.requirement)
        text = texts.get(w.unit, texts[""])
        beside = f"; over the grid with nominal parts {text(grid.value)}" if with_parts != "nominal parts" else ""
        if w.requirement == "max_peak_sensitivity_iso":
            zone = iso14839_zone(w.value) if np.isfinite(w.value) else "D"
            allowed = ZONES.index(zone) <= ZONES.index(req.max_iso14839_zone)
            out.append(("max_iso14839_zone", "ISO 14839-3 zone over the envelope", allowed, zone,
                        req.max_iso14839_zone, "", "<=",
                        f"ISO 14839-3 zone {zone} (Ms {texts[''](w.value)} at the gap sensor) at {w.where} (worst of {scope}, "
                        f"{with_parts}{beside}; nominal {result.nominal.iso14839_zone}), required ≤ zone "
                        f"{req.max_iso14839_zone}"))
        if required is None:
            continue
        relation = "<=" if w.requirement.startswith("max_") else ">="
        ok = bool(w.value <= required if relation == "<=" else w.value >= required) and not np.isnan(w.value)
        out.append((w.requirement, f"{w.label} over the envelope", ok, w.value, required, w.unit, relation,
                    f"{w.label} {text(w.value)} at {w.where} (worst of {scope}, {with_parts}{beside}; nominal "
                    f"{text(w.nominal)}), required {'≤' if relation == '<=' else '≥'} {text(required)}"))
    if req.min_yield is not None:
        units = result.units
        if units is None:
            out.append(("min_yield", "yield", False, None, req.min_yield, "", ">=",
                        "cannot be checked: envelope.samples = 0 draws no Monte Carlo units"))
        else:
            out.append(("min_yield", "yield", units.share >= req.min_yield, units.share, req.min_yield, "", ">=",
                        f"yield {100 * units.share:.1f} % of {units.count} Monte Carlo units meet every "
                        f"requirement at every operating point judged ({len(units.sites)}), required ≥ "
                        f"{100 * req.min_yield:g} %"))
    return out
