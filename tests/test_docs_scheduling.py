"""The figures docs/scheduling.md quotes are the runs' (tests/test_docs.py runs its examples)."""

from __future__ import annotations

import json

import pytest

from conftest import ROOT, run_cli

DOC = (ROOT / "docs" / "scheduling.md").read_text(encoding="utf-8")

pytestmark = pytest.mark.numeric


def test_quoted_frozen_figures_are_the_runs(monkeypatch):
    monkeypatch.chdir(ROOT)
    data = json.loads(run_cli("schedule", "configs/rickwaertz2021-scheduled.toml", "--json", "--no-simulate").stdout)
    assert f"{data['worst']['phase_margin_deg']['value']:.2f}°" == "19.95°" and "19.95° (at 0.8 mm)" in DOC
    assert f"{data['fixed']['config']['worst']['phase_margin_deg']:.2f}°" == "19.47°" and "| 19.47° |" in DOC
    thesis = json.loads(run_cli("schedule", "configs/ahmed2016-pd-scheduled.toml", "--json", "--no-simulate").stdout)
    assert f"{thesis['worst']['phase_margin_deg']['value']:.2f}°" == "3.71°" and "3.71° (at 4 mm)" in DOC
