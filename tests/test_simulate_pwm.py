"""Averaged against switched PWM on the paper's 0.1 mm step (docs/simulate.md, "Averaged or switched PWM"):
the switched bridge's ripple accounts for the difference (its copper loss in the energy, its mean
force in the overshoot), and ``check`` judges the averaged run."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import PAPER_CONFIG

from levtune.config import Scenario, load_config
from levtune.pipeline.run import design
from levtune.simulation import engine, metrics, plant_table, scenarios


@pytest.fixture(scope="module")
def step():
    d = design(load_config(PAPER_CONFIG), reference_models=False)
    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, Scenario(kind="step", step=1e-4))
    found = {}
    for pwm in ("averaged", "switched"):
        found[pwm] = metrics.measure(engine.simulate(d, table, inp, engine.Options(pwm=pwm, noise=False)), inp)
    return d, table, inp, found


def test_the_ripple_accounts_for_the_switched_bridges_overshoot_and_energy(step):
    d, table, inp, found = step
    averaged, switched = found["averaged"], found["switched"]
    assert float(averaged.overshoot[0]) == pytest.approx(0.657, abs=5e-4)
    assert float(switched.overshoot[0]) == pytest.approx(0.584, abs=5e-4)
    assert float(averaged.energy[0]) == pytest.approx(0.0525, abs=5e-4)
    assert float(switched.energy[0]) == pytest.approx(0.291, abs=1e-3)
    cfg, op = d.config, d.operating_point
    ripple = 2 * cfg.drive.dc_link * 0.25 / (cfg.drive.pwm_frequency * op.inductance)  # A peak to peak, d = 0.5
    assert ripple == pytest.approx(3.86, abs=0.01)
    variance = ripple**2 / 12
    force = plant_table.interpolate(table, np.full(3, 1.2e-3), np.array([-1.0, 0.0, 1.0]))[0]
    f2 = float(force[0] + force[2] - 2 * force[1]) / 2
    assert f2 == pytest.approx(0.53, abs=0.01)  # N/A^2: the force's curvature in the current
    pulled = replace(inp, force=inp.force - f2 * variance)  # the ripple's mean force, towards the stator
    with_force = metrics.measure(engine.simulate(d, table, pulled, engine.Options(noise=False)), pulled)
    assert float(with_force.overshoot[0]) == pytest.approx(float(switched.overshoot[0]), abs=0.01)
    loss = op.resistance * variance * inp.duration  # the ripple's copper loss
    assert float(with_force.energy[0]) + loss == pytest.approx(float(switched.energy[0]), rel=0.02)


def test_check_judges_the_averaged_run(step, tmp_path):
    from levtune.commands import check

    _, _, _, found = step
    text = PAPER_CONFIG.read_text(encoding="utf-8").replace("step_gap = 0.1e-3", "max_energy = 1\nstep_gap = 0.1e-3")
    text += '\n[[simulate.scenario]]\nkind = "step"\nstep = "0.1 mm"\n'
    path = tmp_path / "c.toml"
    path.write_text(text, encoding="utf-8")
    energy = {r.key: r for r in check.check_file(str(path)).results}["requirements.max_energy"]
    assert energy.measured == float(found["averaged"].energy[0]) != float(found["switched"].energy[0])
