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


def test_quoted_settled_gap_figures_are_the_runs(monkeypatch):
    monkeypatch.chdir(ROOT)
    example = "examples/schedule/rickwaertz2021-settled-gap.toml"
    data = json.loads(run_cli("schedule", example, "--json", "--no-simulate").stdout)
    worst, fixed = data["worst"], data["fixed"]["config"]["worst"]
    assert f"{worst['phase_margin_deg']['value']:.2f}°" == "19.49°" and "19.49° (at 0.802 mm, 2 kg)" in DOC
    low, high = worst["gain_margin_lower_db"]["value"], worst["gain_margin_upper_db"]["value"]
    assert f"{low:.2f} / {high:.2f} dB" == "6.23 / 6.29 dB" and "| 6.23 / 6.29 dB |" in DOC
    shown = f"{fixed['gain_margin_lower_db']:.2f} / {fixed['gain_margin_upper_db']:.2f} dB"
    assert shown == "5.12 / 6.79 dB" and f"| {shown} |" in DOC
    assert f"{data['filter_tau']:.3f} s" == "0.435 s" and "0.435 s here" in DOC
