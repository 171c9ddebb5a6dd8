"""``levtune check``'s simulation requirements: max_overshoot,
max_settling_time, lift_off and max_energy on the config's [[simulate.scenario]], measured as
``levtune simulate`` measures them."""

from __future__ import annotations

import pytest
from conftest import PAPER_CONFIG

from levtune.commands import check
from levtune.commands import simulate as sim
from levtune.config import Scenario, load_config


def paper_with(requirements: str, scenarios: str = "") -> str:
    text = PAPER_CONFIG.read_text(encoding="utf-8")
    marker = "step_gap = 0.1e-3"
    assert marker in text
    return text.replace(marker, requirements + "\n" + marker, 1) + scenarios


STEP = '\n[[simulate.scenario]]\nkind = "step"\nstep = "0.1 mm"\nduration = "0.2 s"\n'


def results(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text, encoding="utf-8")
    return {r.key: r for r in check.check_file(str(path)).results}


def test_overshoot_energy_and_settling_are_those_simulate_measures(tmp_path):
    run = sim.simulate(load_config(PAPER_CONFIG), [("--step", Scenario(kind="step", step=1e-4, duration=0.2))]).runs[0]
    overshoot, energy = float(run.metrics.overshoot[0]), float(run.metrics.energy[0])
    assert 0.1 < overshoot < 2.0 and energy > 0
    found = results(tmp_path, paper_with(f"max_overshoot = {overshoot * 1.01}\nmax_energy = {energy * 0.99}", STEP))
    assert found["requirements.max_overshoot"].passed
    assert found["requirements.max_overshoot"].measured == pytest.approx(overshoot)
    energy_result = found["requirements.max_energy"]
    assert energy_result.status == "fail" and energy_result.measured == pytest.approx(energy)
    assert energy_result.line == paper_with("max_overshoot = 1\nmax_energy = 1", STEP).splitlines().index(
        "max_energy = 1") + 1
    found = results(tmp_path, paper_with(f"max_overshoot = {overshoot * 0.99}", STEP))
    assert found["requirements.max_overshoot"].status == "fail"


def test_lift_off_passes_on_the_paper_actuator_and_fails_when_too_slow(tmp_path):
    found = results(tmp_path, paper_with("lift_off = true"))
    assert found["requirements.lift_off"].passed, found["requirements.lift_off"].message
    found = results(tmp_path, paper_with('lift_off = true\nmax_settling_time = "1 ms"',
                                         '\n[[simulate.scenario]]\nkind = "lift-off"\n'))
    assert found["requirements.lift_off"].status == "fail"
    assert "not settled within 1 ms" in found["requirements.lift_off"].message
    assert found["requirements.max_settling_time"].status == "fail"


def test_a_requirement_without_a_scenario_is_an_error_naming_it(tmp_path):
    found = results(tmp_path, paper_with("max_overshoot = 0.3"))
    error = found["requirements.max_overshoot"]
    assert error.status == "error" and "[[simulate.scenario]]" in error.message
    assert check.exit_code([check.ConfigReport("c.toml", "x", tuple(found.values()))]) == 2
