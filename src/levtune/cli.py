"""The command-line shell: parse arguments, run the pipeline, render. Nothing else.

Heavy modules are imported inside the commands so that ``levtune --help`` stays fast.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(
    help="Controller tuning for magnetic levitation: current loop, air-gap PID, zero-current "
    "loop, closed-loop analysis as the MCU runs it.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

CONFIG_ARG = typer.Argument(..., help="actuator config (TOML)", show_default=False)


def _console(stderr: bool = False):
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


def warn(message: str) -> None:
    """Print a warning on stderr (the command still exits 0)."""
    from rich.markup import escape

    _console(stderr=True).print(f"[yellow]warning:[/yellow] {escape(message)}", soft_wrap=True)


@app.command()
def design(
    config: Path = CONFIG_ARG,
    json: bool = typer.Option(False, "--json", help="print one JSON object (SI units) instead of tables"),
    output: Optional[Path] = typer.Option(None, "--output", "-o", help="write the resolved design as TOML"),
) -> None:
    """Design the current loop, the air-gap PID and the zero-current loop; analyse the closed
    loop as it will run."""
    from levtune.config import load_config
    from levtune.design import design as run_design
    from levtune import report

    cfg = load_config(config)
    try:
        result = run_design(cfg)
    except Exception as exc:  # attribute design-time user errors to the file
        _reraise_with_file(exc, config)
    data = report.design_json(result)
    if output is not None:
        from levtune.files import write_toml

        write_toml(output, data, header=f"levtune design of {config.name}")
    if json:
        import json as json_module

        typer.echo(json_module.dumps(data, indent=2, allow_nan=False))
    else:
        console = _console()
        for table in report.design_tables(result):
            console.print(table)
        console.print(report.design_verdict(result))
    for message in result.warnings:
        warn(message)


@app.command()
def schema() -> None:
    """Print the JSON Schema of the config (for editors such as Even Better TOML)."""
    import json as json_module

    from levtune.config import json_schema

    typer.echo(json_module.dumps(json_schema(), indent=2))


@app.command()
def init(path: Path = typer.Argument(Path("actuator.toml"), help="where to write the starter config")) -> None:
    """Write a commented starter config (the paper's actuator); refuses to overwrite."""
    from levtune.errors import ConfigError
    from levtune.files import starter_config, write_new

    if path.exists():
        raise ConfigError("file exists; levtune init never overwrites (choose another path)", file=str(path))
    write_new(path, starter_config())
    typer.echo(f"wrote {path}")


def _reraise_with_file(exc: Exception, config: Path):
    from levtune.errors import ConfigError

    if isinstance(exc, ConfigError):
        raise exc.with_file(str(config)) from None
    raise exc


def main() -> None:
    """Console entry point: user errors print one message and exit 2, never a traceback."""
    from levtune.errors import ConfigError

    try:
        app()
    except ConfigError as exc:
        from rich.markup import escape

        _console(stderr=True).print(f"[red]error:[/red] {escape(str(exc))}", soft_wrap=True)
        sys.exit(2)
