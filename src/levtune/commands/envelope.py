"""``levtune envelope``: run the operating envelope of one config (pipeline.envelope_run) with a
progress bar on stderr when it takes long, and write what was asked for (tables, JSON, CSV,
plot), all outputs or none."""

from __future__ import annotations

import sys
from pathlib import Path

from levtune.errors import ConfigError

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
    from levtune.pipeline.envelope_run import grid_sets

    e = config.envelope
    return sum(len(g[3]) for g in grid_sets(config)) + e.samples


def run(config_path: Path, *, json: bool = False, csv: str | None = None, plot: str | None = None,
        console=None, progress: bool | None = None) -> int:
    """Run the envelope and print or write its results; the exit code (0)."""
    from levtune.files import all_or_none, check_outputs, open_atomic
    from levtune.report import envelope as report

    if json and csv is not None:
        raise ConfigError("choose one of --json and --csv", key="--csv")
    csv_path, plot_path = check_outputs((csv, "--csv", "envelope.csv"), (plot, "--plot", "envelope.png"),
                                        inputs=(config_path,))
    if plot_path is not None:
        from levtune.report.plots import plot_format

        plot_format(plot_path)
    config = load_envelope_config(config_path)
    show = progress if progress is not None else (
        sys.stderr.isatty() and expected_points(config) / POINTS_PER_SECOND > PROGRESS_AFTER)
    try:
        result = _run(config, show)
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
            print(f"wrote {csv_path}: {rows} rows")
        else:
            from rich.console import Console

            report.print_tables(console or Console(highlight=False), result)
    if plot_path is not None:
        print(f"wrote {plot_path}", file=sys.stderr)
    return 0


def _run(config, show: bool):
    from levtune.pipeline.envelope_run import run_envelope

    if not show:
        return run_envelope(config)
    from rich.progress import Progress

    with Progress(transient=True) as bar:
        task = bar.add_task("envelope", total=expected_points(config))
        return run_envelope(config, progress=lambda done, total: bar.update(task, completed=done, total=total))
