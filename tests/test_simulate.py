"""levtune.simulate: the reference controllers on the linearised actuator, multi-rate, as run."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import CONFIGS, config_variant
from levtune import cascade, reference, simulate
from levtune.config import load_config
from levtune.design import design
from levtune.lti import interconnect

BUNDLED = sorted(CONFIGS.glob("*.toml"))


@pytest.fixture(scope="module", params=BUNDLED, ids=lambda p: p.stem)
def bundled(request):
    return design(load_config(request.param))


def _linear_step(d, step, gap_samples):
    """The as-run model (c) closed from gap_ref, stepped in float64: (gap, current, i_ref)
    deviations at the gap samples."""
    blocks, wiring = reference.as_run_blocks(d.gains)
    closed = interconnect(blocks, wiring, ["gap_ref"], ["gap", "current", "i_ref"])
    x = np.zeros(closed.A.shape[0])
    rows = []
    for _ in range(gap_samples):
        rows.append(closed.C @ x + closed.D[:, 0] * step)
        x = closed.A @ x + closed.B[:, 0] * step
    return np.array(rows)


def test_as_run_blocks_are_model_c(bundled):
    # The assembly used for variants and this test has exactly the poles of cascade.as_run_model.
    blocks, wiring = reference.as_run_blocks(bundled.gains)
    closed = interconnect(blocks, wiring, ["gap_ref"], ["gap"])
    ours = np.sort_complex(np.linalg.eigvals(closed.A))
    theirs = np.sort_complex(cascade.as_run_model(bundled.gains).closed_poles(np.array([1.0]))[0])
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("variant", [
    {},
    {"gap_loop.derivative_on": "error", "gap_loop.kc": 4.0},
    {"gap_loop.discretization": "backward-euler", "current_loop.discretization": "zoh"},
    {"zero_current": None},
    {"actuator.bias_current": 0.5, "zero_current": None},
])
def test_small_step_is_the_linear_as_run_model(variant):
    # Without saturation the simulation is model (c)'s step response to float32 rounding.
    d = design(config_variant(**variant))
    step = -20e-6
    sim = simulate.gap_step(d, step, duration=0.1)
    m = sim.oversampling
    k = sim.t.size // m
    lin = _linear_step(d, step, k)
    op = d.operating_point
    # float32 resolves the absolute gap (~1 mm) to ~1.2e-10 m, which the PID's high-frequency
    # gain (~1.3e5 A/m) turns into ~1.5e-5 A steps of i_ref: agreement to 1e-4 of the response.
    scale = np.max(np.abs(lin), axis=0)
    np.testing.assert_allclose(sim.gap[::m][:k] - op.gap, lin[:, 0], atol=1e-4 * scale[0])
    np.testing.assert_allclose(sim.current[::m][:k] - op.bias_current, lin[:, 1], atol=1e-4 * scale[1])
    np.testing.assert_allclose(sim.i_ref[::m][:k] - op.bias_current, lin[:, 2], atol=1e-4 * scale[2])
    assert np.all(np.abs(sim.voltage) < d.config.drive.dc_link)


def test_absolute_units_and_timing(paper_design):
    d = paper_design
    sim = simulate.gap_step(d, -50e-6, duration=0.05)
    op = d.operating_point
    m = sim.oversampling
    assert m == 20
    assert sim.t[1] == pytest.approx(50e-6)
    assert sim.gap[0] == op.gap and sim.current[0] == op.bias_current
    np.testing.assert_array_equal(sim.gap_ref, op.gap - 50e-6)
    # one gap sample of delay: the current reference computed at t = 0 reaches the coil only after
    # t = 1 ms; the coil sees no voltage before that.
    assert sim.i_ref[0] != 0.0
    assert np.all(sim.voltage[:m] == 0.0) and sim.voltage[m] != 0.0
    # i_ref is held between gap samples
    assert np.all(sim.i_ref[:m] == sim.i_ref[0])
    assert np.all((sim.duty >= 0) & (sim.duty <= 1))
    np.testing.assert_allclose(sim.duty, 0.5 + sim.voltage / (2 * d.config.drive.dc_link), atol=1e-6)


def test_step_settles_at_the_target():
    d = design(config_variant(zero_current=None))
    sim = simulate.gap_step(d, -50e-6)
    target = d.operating_point.gap - 50e-6
    tail = sim.gap[-sim.oversampling * 10:]
    assert np.max(np.abs(tail - target)) < 2e-6
    assert sim.max_current == pytest.approx(np.max(np.abs(sim.current)))
    assert 0 < sim.overshoot < 1.5


def test_large_step_saturates_both_ways_and_recovers():
    # +0.39 mm drives i_ref into both clamps (-2.5 A on the way, +5 A to catch the mover); the
    # clamps hold and the integrator does not wind up: the loop settles on the target.
    d = design(config_variant(zero_current=None))
    step = 0.39e-3
    sim = simulate.gap_step(d, step, duration=0.4)
    low, high = d.config.drive.current_limits
    assert sim.i_ref.min() == np.float32(low) and sim.i_ref.max() == np.float32(high)
    assert np.all(np.abs(sim.voltage) <= d.config.drive.dc_link)
    target = d.operating_point.gap + step
    assert np.max(np.abs(sim.gap[-200:] - target)) < 1e-7


def test_step_beyond_the_current_authority_is_lost(paper_design):
    # A 0.25 mm step towards the stator needs more braking than the -2.5 A limit gives against the
    # negative stiffness (|k_x| dx > k_i |I_min| beyond about 0.54 mm of overshoot): the mover is
    # lost. This is physics of the limits, not windup; levtune check's max_step_current uses it.
    sim = simulate.gap_step(paper_design, -0.25e-3, duration=0.4)
    assert sim.i_ref.min() == np.float32(paper_design.config.drive.current_limits[0])
    assert abs(sim.gap[-1] - sim.x0) > 1e-3


def test_zero_current_loop_drives_current_to_zero():
    d = design(config_variant(**{"zero_current.gain": 5e-3}))
    sim = simulate.gap_step(d, -30e-6, duration=3.0)
    assert abs(sim.current[-1]) < 0.02 * sim.max_current
    # on the linearised plant the load is held without current only at x0, so the integrator
    # undoes the set-point step: the correction tends to +30 um.
    assert sim.gap[-1] == pytest.approx(d.operating_point.gap, abs=1e-6)
    assert sim.gap_correction[-1] == pytest.approx(30e-6, rel=0.05)
