"""Every command's --help: its paragraphs wrap at the terminal's width, never mid-sentence."""

from __future__ import annotations

import pytest
from conftest import run_cli

from levtune import cli

COMMANDS = sorted(info.name or info.callback.__name__.replace("_", "-")
                  for info in cli.app.registered_commands if info.callback is not None)


def test_every_command_is_listed():
    assert {"design", "sweep-kc", "check", "export-header", "trace", "envelope"} <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_paragraphs_fill_their_lines(command, monkeypatch):
    width = 100
    monkeypatch.setenv("COLUMNS", str(width))
    result = run_cli(command, "--help")
    assert result.returncode == 0, result.stderr
    prose = result.stdout.split("╭─")[0].splitlines()[3:]  # after the usage line, before the boxes
    text = [line.rstrip() for line in prose]
    for line, following in zip(text, text[1:]):
        if line and following:  # a line the paragraph goes on after: wrapped because it was full
            assert len(line) + len(following.split()[0]) + 1 > width - 4, f"{command}: {line!r} / {following!r}"
