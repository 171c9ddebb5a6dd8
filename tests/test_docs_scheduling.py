"""docs/scheduling.md stays runnable: every ``levtune`` line of its sh blocks runs (exit 0) from the
repository root, and the figures it quotes are the runs'."""

from __future__ import annotations

import json
import re
import shlex

import pytest

import slow
from conftest import ROOT, run_cli

DOC = (ROOT / "docs" / "scheduling.md").read_text(encoding="utf-8")


def commands() -> list[list[str]]:
    out = []
    for block in re.findall(r"```sh\n(.*?)```", DOC, re.S):
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if line.startswith("levtune "):
                out.append(shlex.split(line)[1:])
    return out


FAST = [c for c in commands() if "--no-simulate" in c or c[0] == "simulate"]


def test_the_page_has_runnable_examples():
    assert len(commands()) >= 6 and FAST


@pytest.mark.parametrize("args", slow.split(commands(), FAST, ids=" ".join))
def test_every_sh_example_runs(args, monkeypatch):
    monkeypatch.chdir(ROOT)
    result = run_cli(*args)
    assert result.returncode == 0, (args, result.stderr)


def test_quoted_frozen_figures_are_the_runs(monkeypatch):
    monkeypatch.chdir(ROOT)
    data = json.loads(run_cli("schedule", "configs/rickwaertz2021-scheduled.toml", "--json", "--no-simulate").stdout)
    assert f"{data['worst']['phase_margin_deg']['value']:.2f}°" == "19.95°" and "19.95° (at 0.8 mm)" in DOC
    assert f"{data['fixed']['config']['worst']['phase_margin_deg']:.2f}°" == "19.47°" and "| 19.47° |" in DOC
    thesis = json.loads(run_cli("schedule", "configs/ahmed2016-pd-scheduled.toml", "--json", "--no-simulate").stdout)
    assert f"{thesis['worst']['phase_margin_deg']['value']:.2f}°" == "3.71°" and "3.71° (at 4 mm)" in DOC
