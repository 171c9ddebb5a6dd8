"""The load-disturbance model of the loop as run (loop.disturbance): its plant is the as-run
plant with a force input, it starts as free fall, and its IAE is python-control's forced
response of the same closed loop integrated the same way."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import CONFIGS
from levtune.config import load_config
from levtune.loop.assembly import as_run_blocks
from levtune.loop.disturbance import _plant_with_force, force_model, force_step_iae, load_step
from levtune.pipeline.parts import assemble

NAMES = ["rickwaertz2021", "ahmed2016-pd", "ahmed2016-observer-dob", "ahmed2016-sensorless",
         "ahmed2016-state-feedback", "ahmed2016-zero-power"]


def _loop(name):
    return assemble(load_config(CONFIGS / f"{name}.toml")).loop


@pytest.mark.parametrize("name", NAMES)
def test_the_plant_with_the_force_input_is_the_as_run_plant(name):
    p = _loop(name)
    plant = as_run_blocks(p)[0][0]
    forced = _plant_with_force(p, plant)
    assert forced.inputs == (*plant.inputs, "force") and forced.outputs == plant.outputs
    for a, b in ((forced.A, plant.A), (forced.B[:, :-1], plant.B), (forced.C, plant.C), (forced.D[:, :-1], plant.D)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["rickwaertz2021", "ahmed2016-state-feedback"])
def test_a_step_force_starts_as_free_fall(name):
    """Before the controller's first command reaches the coil (one sample of computation delay),
    the carrier moves as m x'' = F: the gap one sample after the step is F dt^2 / (2 m)."""
    p = _loop(name)
    model = force_model(p)
    force = load_step(p.mass)
    assert force == pytest.approx(0.1 * p.mass * 9.81)
    x1 = model.B[:, 0] * force
    assert float(model.C[0] @ x1) == pytest.approx(force * p.dt**2 / (2 * p.mass), rel=5e-3)


@pytest.mark.parametrize("name", ["rickwaertz2021", "ahmed2016-pd", "ahmed2016-zero-power"])
def test_the_iae_is_python_controls_forced_response_integrated(name):
    import control

    p = _loop(name)
    model = force_model(p)
    force, samples = load_step(p.mass), 400
    sys = control.ss(model.A, model.B, model.C, model.D, model.dt)
    t = np.arange(samples) * model.dt
    y = np.squeeze(control.forced_response(sys, T=t, U=np.full(samples, force)).outputs)
    final = float(np.squeeze(control.dcgain(sys))) * force
    expected = np.sum(np.abs(y - final)) * model.dt
    both = force_step_iae([model, force_model(_loop("ahmed2016-state-feedback")), model], force, samples)
    assert both[0] == pytest.approx(expected, rel=1e-9) and both[2] == both[0]
