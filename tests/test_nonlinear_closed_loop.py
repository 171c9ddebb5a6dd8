"""Against an independent model: a python-control ``nlsys``
simulation of the same nonlinear plant and controllers agrees with levtune's simulation engine.

The independent side shares nothing with the engine but the exported controllers:
- the plant is tests/test_nonlinear_control.py's ``independent_model`` (the documents' equations
  written from the config's numbers, derivatives by complex step) as a ``control.nlsys``,
  integrated over each fast sample by ``control.input_output_response`` (DOP853, rtol 1e-10)
  with the voltage held;
- the loop is scalar, written after ``simulation.linear.run`` (the timing of model (c): each
  loop at its own rate, one sample of computation delay), running the float32 reference
  controllers (``firmware.reference.Controller``, bit-exact with ``levtune trace``).
The engine runs its numpy path (``simulation.engine.simulate_numpy``: the plant tabulated from
``plant.nonlinear`` and interpolated, RK4, the batch controllers). They agree to 1e-4 of the
swing of each signal (measured: 5e-7 (gap) and 3e-6 (current) on the paper's step, 4e-6 and
7e-6 on the zero-power payload); the difference is the engine's RK4 and table interpolation.

Slow-ish: about 5 s together (one python-control integration per fast sample: 2000 of the
paper's 50 us samples, 600 of the thesis's 2 ms samples).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_nonlinear_control import independent_model
from test_nonlinear_plant import config_of

from levtune.config import Scenario
from levtune.firmware import controllers, reference
from levtune.pipeline.run import design as run_design
from levtune.plant.nonlinear import nonlinear_plant
from levtune.simulation import engine, linear, plant_table, scenarios
from levtune.simulation.traces import Options

f32 = np.float32
AGREEMENT = 1e-4
"""Largest difference of gap and current, relative to the signal's swing over the run."""


def nlsys_plant(config):
    """The independent plant as a control.nlsys: states (gap, velocity, current), input v [V],
    params mass [kg] and force [N] (external, towards a wider gap)."""
    import control

    force, inductance, motional = independent_model(config)
    a = config.actuator
    g, r = config.environment.gravity, a.coil.resistance

    def update(t, x, u, params):
        gap, vel, cur = x
        m = params["mass"]
        return [vel, g + (params["force"] - force(gap, cur)) / m,
                (u[0] - r * cur - motional(gap, cur) * vel) / inductance(gap, cur)]

    return control.nlsys(update, None, inputs=["v"], states=["gap", "velocity", "current"], name="actuator",
                         params={"mass": a.mass, "force": 0.0})


def independent_loop(design, inp):
    """The scalar loop of simulation.linear.run on the nlsys plant (module docstring)."""
    import control

    sys = nlsys_plant(design.config)
    ctrl = {name: reference.Controller(b) for name, b in controllers.blocks(design).items()}
    m, dt = linear.oversampling(design), inp.dt
    op = design.operating_point
    x = np.array([inp.start_gap, 0.0, inp.start_current])
    command = gap_output = i_cmd = f32(op.bias_current)
    v_prev, corr = f32(op.resistance * op.bias_current), f32(0.0)
    cascade = "current" in ctrl
    gap, current = np.empty(inp.samples), np.empty(inp.samples)
    for n in range(inp.samples):
        gap[n], current[n] = x[0], x[2]
        signals = {"gap_meas": f32(x[0]), "i_meas": f32(x[2])}
        if n % m == 0:
            if "observer" in ctrl:
                signals["gap_est"], signals["vel_est"] = _call(ctrl["observer"], signals)
            if cascade:
                i_cmd = command
                if "zero_current" in ctrl:
                    corr = _call(ctrl["zero_current"], signals)[0]
                signals["gap_ref"] = f32(inp.gap_ref[n]) + corr
                gap_output = signals["i_ref"] = _call(ctrl["gap"], signals)[0]
                signals["i_applied"] = i_cmd
                command = _call(ctrl["dob"], signals)[0] if "dob" in ctrl else gap_output
            else:
                signals["gap_ref"] = f32(inp.gap_ref[n])
                v = _call(ctrl["state_feedback"], signals)[0]
        if cascade:
            signals["i_ref"] = i_cmd
            v = _call(ctrl["current"], signals)[0]
        params = {"mass": design.config.actuator.mass + inp.payload[n], "force": inp.force[n]}
        held = float(v_prev)
        res = control.input_output_response(sys, [n * dt, (n + 1) * dt], [held, held], x, params=params,
                                            solve_ivp_method="DOP853",
                                            solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-14})
        x = res.states[:, -1]
        v_prev = v
    return gap, current


def _call(controller, signals):
    return controller.update(*[signals[a] for a in controller.arg_names])


def engine_run(design, inp_scenario):
    config = design.config
    plant = nonlinear_plant(config, design.operating_point)
    table = plant_table.from_plant(plant, config)
    inp = scenarios.inputs(design, table, inp_scenario)
    traces = engine.simulate_numpy(design, table, inp, Options(noise=False, engine="numpy"))
    return inp, traces


@pytest.mark.parametrize("case, scenario", [
    # paper 000 Fig. 9: a 0.1 mm set-point step of the PID cascade with its zero-current loop
    ("rickwaertz2021.toml", Scenario(kind="step", step=1e-4, duration=0.1)),
    # thesis 001 Fig. 5.6: 0.88 kg put on the zero-power loop; it swings from 10.2 mm to 1.3 mm
    # and settles 1.9 mm closer, at the magnets' new force balance: far outside the linear range
    # (~6 s: in the slow run)
    pytest.param("ahmed2016-zero-power.toml", Scenario(kind="payload", mass=0.88, at=0.02, duration=1.2),
                 marks=pytest.mark.slow),
], ids=["paper-step", "zero-power-payload"])
@pytest.mark.slow
def test_python_control_nlsys_loop_agrees_with_the_engine(case, scenario):
    """About 4 s (paper) and 1 s (thesis): see the module docstring."""
    config = config_of(case)
    design = run_design(config)
    inp, traces = engine_run(design, scenario)
    # the nlsys has no end stops: the comparison holds while the carrier stays off them (the
    # payload run comes within 0.3 mm of the near stop on its first swing)
    assert not traces.contact.any()
    gap, current = independent_loop(design, inp)
    for name, ours, theirs in (("gap", traces.gap[0], gap), ("current", traces.current[0], current)):
        swing = np.ptp(theirs)
        worst = np.max(np.abs(ours - theirs)) / swing
        print(f"\n{case} {scenario.kind}: {name} swing {swing:.4g}, engine - nlsys {worst:.2e} of it")
        assert swing > 0 and worst < AGREEMENT, (name, worst)
    if scenario.kind == "payload":  # it settled at the magnets' new force balance (sanity of the run)
        loaded = nonlinear_plant(config).balance_gap(0.0, mass=config.actuator.mass + scenario.mass)
        assert gap[-1] == pytest.approx(float(loaded), abs=0.02e-3)
