"""The bumpless start (simulation.start): a lift-off starts with the controllers at rest on the
far stop (no derivative kick, the integrators holding the initial current, the DOB's command
at it), the same in the numpy, plain-Python and compiled paths; at the operating point every
state is 0, as the header's init has it."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS, PAPER_CONFIG

from levtune.config import Scenario, load_config
from levtune.firmware import controllers, reference
from levtune.pipeline.run import design
from levtune.simulation import engine, kernel, linear, plant_table, scalar, scenarios, start

FIELDS = ("gap", "velocity", "current", "gap_meas", "i_meas", "command", "voltage", "energy", "saturated", "contact")


@pytest.fixture(scope="module")
def paper():
    d = design(load_config(PAPER_CONFIG))
    table = plant_table.design_table(d)
    return d, table, scenarios.inputs(d, table, Scenario(kind="lift-off"))


def test_the_paper_lift_off_starts_without_the_derivative_kick(paper):
    d, table, inp = paper
    blocks = controllers.blocks(d)
    gap_block = blocks["gap"]
    high = d.config.actuator.gap_range[1]
    assert inp.start_gap == high and inp.gap_ref[0] == high
    # from the header's zero state the PID's first output (unclamped) is the kick: +30.8 A
    s = np.array([0.0, high - d.operating_point.gap])  # e = 0, y = 0.4 mm
    assert float(gap_block.D[0] @ s) == pytest.approx(30.8, abs=0.05)
    begin = start.start(d, inp)
    first = reference.Controller(gap_block)
    first.reset(begin.states["gap"])
    assert abs(float(first.update(np.float32(inp.gap_ref[0]), np.float32(high))[0])) < 1e-4  # A: at rest
    tr = engine.simulate(d, table, inp, engine.Options(noise=False))
    m = linear.oversampling(d)
    assert abs(tr.command[0, 0]) < 1e-4 and tr.voltage[0, 0] == 0.0
    assert not tr.saturated[0].any()  # the kick clamped the command at 5 A
    assert np.max(np.abs(np.diff(tr.command[0, ::m][:5]))) < 1.0  # A per gap sample: it ramps in


@pytest.mark.parametrize("file", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.stem)
def test_at_the_operating_point_every_state_is_zero(file):
    d = design(load_config(file))
    table = plant_table.design_table(d, shape=33)
    op = d.operating_point
    for scenario in (Scenario(kind="step", step=1e-4), Scenario(kind="payload", mass=0.1, at=0.01)):
        inp = scenarios.inputs(d, table, scenario)
        begin = start.start(d, inp)
        assert not np.any(begin.flat) and not np.any(np.signbit(begin.flat)), scenario.kind
        assert begin.command == np.float32(op.bias_current)
        assert begin.voltage == np.float32(op.resistance * op.bias_current)


def test_the_zero_power_release_keeps_the_analysis_start_and_its_lift_off_lifts():
    d = design(load_config(CONFIGS / "ahmed2016-zero-power.toml"))
    table = plant_table.design_table(d)
    released = scenarios.inputs(d, table, Scenario(kind="step", step=1e-4))
    assert not released.at_rest and not np.any(start.start(d, released).flat)  # as linear.gap_step
    inp = scenarios.inputs(d, table, Scenario(kind="lift-off", duration=0.5))
    begin = start.start(d, inp)
    block = controllers.blocks(d)["state_feedback"]
    assert begin.states["state_feedback"][0] == 0  # the current integral starts empty
    assert begin.states["state_feedback"][1] == np.float32(inp.start_gap - d.operating_point.gap)  # previous gap
    assert block.state_names[1].startswith("previous gap_meas")
    tr = engine.simulate(d, table, inp, engine.Options(noise=False))
    assert tr.voltage[0, 0] < d.config.drive.dc_link  # no backward-difference kick into the clamp
    assert not tr.contact[0, -1] and abs(tr.gap[0, -1] - scenarios.balance_gap(d, table)) < 5e-5


def test_the_dob_command_starts_at_the_initial_current():
    d = design(load_config(CONFIGS / "ahmed2016-observer-dob.toml"))
    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, Scenario(kind="lift-off", duration=0.2))
    begin = start.start(d, inp)
    assert list(begin.states["observer"]) == [np.float32(inp.start_gap - d.operating_point.gap), 0.0]
    tr = engine.simulate(d, table, inp, engine.Options(noise=False))
    assert abs(tr.command[0, 0] - inp.start_current) < 1e-4 and tr.voltage[0, 0] == 0.0
    assert tr.contact[0, 0] and not tr.contact[0, -1]


@pytest.mark.slow
@pytest.mark.parametrize("file", ["rickwaertz2021.toml", "ahmed2016-observer-dob.toml", "ahmed2016-zero-power.toml"])
def test_the_paths_start_alike_bit_for_bit(file):
    d = design(load_config(CONFIGS / file))
    one = plant_table.design_table(d, shape=33)
    inp = scenarios.inputs(d, one, Scenario(kind="lift-off", duration=0.01))
    for pwm in ("averaged", "switched"):
        options = engine.Options(pwm=pwm, seed=2)
        a = engine.simulate_numpy(d, one, inp, options)
        paths = {"scalar": scalar.simulate(d, one, inp, options)}
        if kernel.available():
            paths["kernel"] = kernel.simulate(d, one, inp, options, lanes=False)
        for path, b in paths.items():
            for name in FIELDS:
                assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), (pwm, path, name)
    if not kernel.available():
        pytest.skip("no C compiler: the numpy and Python paths ran alone")
    five = plant_table.stack([one] * 5)  # the kernel's vector lanes
    a = engine.simulate_numpy(d, five, inp)
    b = kernel.simulate(d, five, inp, engine.Options(), lanes=True)
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
