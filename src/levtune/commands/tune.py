"""``levtune tune``: search the config's free parameters so that every requirement holds as run
over the envelope, the time-domain ones on the nonlinear plant included, then optimise the
objective (tuning.search); print the before/after tables, write the tuned config (its comments
and layout kept), JSON or a plot. The tuned config as written is then judged by ``levtune
check``'s own evaluation (commands.check.evaluate), so the gate it will meet next is part of the
report. Exit 0 when every requirement holds there too, 1 when no design within the bounds meets
them (the best compromise and each structural option shown) or check fails the tuned one, 2 for
bad input, nothing written."""

from __future__ import annotations

import json as json_module
import sys
from pathlib import Path

from levtune.commands.outputs import data_and_plot
from levtune.errors import ConfigError


def run(config_path: Path, *, output: str | None = None, json: bool = False, seed: int = 0,
        plot: str | None = None, console=None, progress: bool | None = None) -> int:
    from levtune.config import load_config
    from levtune.config.edit import with_values
    from levtune.files import all_or_none, read_text, write_atomic
    from levtune.report import tune as report

    out_path, plot_path = data_and_plot((output, "--output", "tuned.toml"), plot, "tune.png", inputs=(config_path,))
    if not 0 <= seed < 2**31:
        raise ConfigError(f"must be a whole number from 0 to {2**31 - 1}, got {seed}", key="--seed")
    text = read_text(config_path)
    config = load_config(config_path)
    show = progress if progress is not None else sys.stderr.isatty()
    try:
        result = _tune(config, seed, show)
    except ConfigError as exc:
        raise exc.with_file(str(config_path)) from None
    tuned_text = checked = None
    if result.best is not None and result.best.after is not None:
        tuned_text = with_values(text, {**result.best.sample_times, **result.best.after.values}, "tuned by levtune tune")
        checked = _check(tuned_text, str(out_path or config_path))
    with all_or_none():
        if out_path is not None and tuned_text is not None:
            write_atomic(out_path, tuned_text)
        if plot_path is not None and result.best is not None and result.best.after is not None:
            report.plot(config, result, plot_path)
        if json:
            sys.stdout.write(json_module.dumps(report.as_json(config, result, checked), indent=2,
                                               allow_nan=False) + "\n")
        else:
            from levtune.commands.console import console as terminal

            report.print_tables(console or terminal(), config, result, checked)
    for path in (out_path, plot_path):
        if path is not None and result.best is not None and result.best.after is not None:
            print(f"wrote {path}", file=sys.stderr)
    passed = checked is not None and all(r.status == "pass" for r in checked)
    return 0 if result.feasible and passed else 1


def _check(tuned_text: str, file: str):
    """levtune check's results (commands.check.evaluate) on the tuned config's text as written."""
    from levtune.commands.check import evaluate
    from levtune.config import parse_config

    results, _ = evaluate(parse_config(tuned_text, file=file), file=file)
    return results


def _tune(config, seed: int, show: bool):
    from levtune.tuning.search import tune

    if not show:
        return tune(config, seed)
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from levtune.commands.console import console

    with Progress(TextColumn("tune"), BarColumn(), TextColumn("{task.completed}/{task.total} generations"),
                  TextColumn("best feasible {task.fields[best]}"), TimeElapsedColumn(),
                  console=console(stderr=True), transient=True) as bar:
        task = bar.add_task("tune", total=None, best="-")

        def progress(done: int, planned: int, best: float) -> None:
            bar.update(task, completed=done, total=planned, best="-" if best != best else f"{best:.4g}")

        return tune(config, seed, progress)
