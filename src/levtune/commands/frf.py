"""``levtune frf``: a measured frequency response (CSV) against model (c), the loop as run, at
the measured frequencies (``commissioning.frf``); tables or JSON, and the Bode overlay."""

from __future__ import annotations

from pathlib import Path

from levtune.commands.console import console, echo
from levtune.errors import ConfigError, in_file


def _tolerance(value: float, option: str) -> float:
    import math

    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{value:g} must be a positive number", key=option)
    return value


def run(config: Path, measured: Path, *, what: str, plot: str | None, json: bool, tolerance_db: float,
        tolerance_deg: float, min_coherence: float) -> None:
    from levtune.commissioning.frf import WHATS, compare
    from levtune.commissioning.frf_data import read_frf
    from levtune.config import load_config
    from levtune.pipeline.run import design

    if what not in WHATS:
        raise ConfigError(f"{what!r}: expected one of {', '.join(WHATS)}", key="--what")
    _tolerance(tolerance_db, "--tolerance-db")
    _tolerance(tolerance_deg, "--tolerance-deg")
    if not 0.0 <= min_coherence <= 1.0:
        raise ConfigError(f"{min_coherence:g} must lie in [0, 1]", key="--min-coherence")
    plot_path = None
    if plot is not None:
        from levtune.files import check_outputs
        from levtune.report.plots import plot_format

        (plot_path,) = check_outputs((plot, "--plot", "frf.png"), inputs=(config, measured))
        plot_format(plot_path)
    data = read_frf(measured)
    cfg = load_config(config)
    with in_file(config):
        result = compare(design(cfg, reference_models=False), data, what, tolerance_db, tolerance_deg, min_coherence)
    from levtune.report import frf as report

    if json:
        import json as json_module

        echo(json_module.dumps(report.as_json(result), indent=2, allow_nan=False))
    else:
        report.print_report(console(), result)
    if plot_path is not None:
        report.frf_plot(result, plot_path)
        echo(f"wrote {plot_path}", err=True)
