"""What the commands print besides their results: rich consoles, warnings and notes on stderr."""

from __future__ import annotations


def console(stderr: bool = False):
    """A rich console for tables (no highlighting of numbers: the tables colour what matters; no
    emoji codes: levtune writes none, and a name or path the user gave, such as ":x:.toml", is
    printed as given; rich also skips loading its emoji table)."""
    from rich.console import Console

    return Console(stderr=stderr, highlight=False, emoji=False)


def warn(message: str) -> None:
    """Print a warning on stderr (the command still exits 0)."""
    from rich.markup import escape

    console(stderr=True).print(f"[yellow]warning:[/yellow] {escape(message)}", soft_wrap=True)


def note(message: str) -> None:
    """Print a note on stderr: a fact worth knowing that is not a warning."""
    from rich.markup import escape

    console(stderr=True).print(f"[cyan]note:[/cyan] {escape(message)}", soft_wrap=True)


def echo(text: str, *, err: bool = False, nl: bool = True) -> None:
    """Print plain text (typer.echo: no markup, the terminal's encoding)."""
    import typer

    typer.echo(text, err=err, nl=nl)
