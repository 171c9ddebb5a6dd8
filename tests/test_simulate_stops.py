"""End stops in the simulation's metrics: the time on each stop is reported, and a run that hit a
stop has its overshoot (capped by the stop) and settling time marked invalid in the table, the
JSON, ``check`` and the Monte Carlo share, and its saturation time leaves out the time on the stop."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import PAPER_CONFIG, run_cli

from levtune.commands import check
from levtune.commands import simulate as sim
from levtune.config import Scenario, load_config
from levtune.simulation import batch

RAMP = ("0.8 mm", "1.3 mm", "10 mm/s")
"""Paper 000 Fig. 13's ramp: without the zero-current loop the carrier falls onto the stator (docs/documents.md)."""


def _without_zero_current() -> str:
    text = PAPER_CONFIG.read_text(encoding="utf-8")
    section = "[zero_current]                    # integral loop of Fig. 5\ngain = 0.5e-3                     # m/(A s): K_r = 0.5 mm/As (Table 2)\n"
    assert section in text
    return text.replace(section, "")


@pytest.fixture(scope="module")
def fallen(tmp_path_factory):
    """(config path, the ramp run) of the paper's actuator falling onto the stator."""
    path = tmp_path_factory.mktemp("stops") / "paper.toml"
    path.write_text(_without_zero_current(), encoding="utf-8")
    scenario = Scenario(kind="ramp", start=0.8e-3, end=1.3e-3, rate=1e-2)
    return path, sim.simulate(load_config(path), [("--ramp", scenario)]).runs[0]


def test_the_time_on_each_stop_is_measured_and_the_stop_invalidates_overshoot_and_settling(fallen):
    _, run = fallen
    m, tr = run.metrics, run.traces
    low, high = run.inputs.stops
    assert float(m.time_on_low_stop[0]) == pytest.approx(np.sum(tr.gap[0] <= low) * tr.dt) and m.time_on_low_stop[0] > 0.4
    assert float(m.time_on_high_stop[0]) == 0.0
    assert m.invalid(0) == ["overshoot", "settling_time"]
    saturated = tr.saturated[0].sum() * tr.dt
    assert saturated > 0.5  # the loop lies clamped on the stator
    assert float(m.saturation_time[0]) == pytest.approx(np.sum(tr.saturated[0] & ~tr.contact[0]) * tr.dt)
    assert float(m.saturation_time[0]) < saturated - 0.4


def test_the_table_and_the_json_say_the_stop_was_hit(fallen):
    path, _ = fallen
    shown = run_cli("simulate", path, "--ramp", *RAMP)
    assert shown.returncode == 0, shown.stderr
    rows = {line.split("│")[1].strip(): line.split("│")[2].strip() for line in shown.stdout.splitlines()
            if line.count("│") == 3}
    assert rows["overshoot"].endswith("(stop)") and rows["settling time (2 %)"].endswith("(stop)")
    assert rows["time on the low stop"].endswith("ms") and rows["time on the high stop"] == "0 s"
    assert "hit an end stop" in " ".join(shown.stdout.split())  # the caption, wrapped to the table
    data = json.loads(run_cli("simulate", path, "--ramp", *RAMP, "--json").stdout)["scenarios"][0]
    assert data["invalid"] == ["overshoot", "settling_time"] and data["metrics"]["time_on_low_stop"] > 0.4
    clean = json.loads(run_cli("simulate", PAPER_CONFIG, "--step", "0.1 mm", "--json").stdout)["scenarios"][0]
    assert clean["invalid"] == [] and clean["metrics"]["time_on_low_stop"] == 0.0


def test_check_fails_an_overshoot_the_stop_capped(fallen, tmp_path):
    _, run = fallen
    assert float(run.metrics.overshoot[0]) <= 0.5  # the capped value alone would pass
    text = _without_zero_current().replace("step_gap = 0.1e-3", "max_overshoot = 0.5\nstep_gap = 0.1e-3", 1)
    text += '\n[[simulate.scenario]]\nkind = "ramp"\nstart = "0.8 mm"\nend = "1.3 mm"\nrate = "10 mm/s"\n'
    path = tmp_path / "c.toml"
    path.write_text(text, encoding="utf-8")
    found = {r.key: r for r in check.check_file(str(path)).results}["requirements.max_overshoot"]
    assert found.status == "fail" and "hit an end stop" in found.message


def test_a_monte_carlo_run_on_a_stop_fails_overshoot_and_settling_and_leaves_their_statistics(fallen):
    _, run = fallen
    m, inp = run.metrics, run.inputs
    req = load_config(PAPER_CONFIG).requirements.model_copy(update={"max_overshoot": 0.5, "max_settling_time": 10.0})
    ok, _ = batch.meets(m, inp, req)
    assert ok is not None and not ok[0]
    stats = batch.statistics(m)
    assert np.isnan(stats["overshoot"]["mean"]) and stats["time_on_low_stop"]["mean"] > 0.4
