"""Against an independent model: the same sampled-data loop as a python-control
discrete ``nlsys`` (``input_output_response``) whose update runs the reference controllers
(``firmware.reference.Controller``, scalar float32) and an RK4 step of ``plant.nonlinear``'s own
equations (no table, no batch axis); levtune simulate's engine agrees with it. The benchmark
(benchmarks/bench_simulate.py) times the same model."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from conftest import PAPER_CONFIG

from levtune.config import Scenario, load_config
from levtune.pipeline.run import design
from levtune.simulation import engine, plant_table, scenarios, start


def python_control_loop(design, duration, begin=None):
    """The same sampled-data loop as a python-control discrete nlsys, as the arguments of
    ``control.input_output_response`` over ``duration`` [s]: (system, T, U, x0). The benchmark
    times that call; the test compares its gap trace. begin: the controllers' start
    (simulation.start.Start, tested on its own in tests/test_simulate_start.py), None: their
    zero states, the command I_0 and the voltage R I_0."""
    import control
    import numpy as np

    from levtune.firmware import controllers, reference
    from levtune.plant.nonlinear import nonlinear_plant
    from levtune.simulation import linear

    plant = nonlinear_plant(design.config, design.operating_point)
    blocks = controllers.blocks(design)
    dt, m = linear.fast_dt(design), linear.oversampling(design)
    op = design.operating_point
    high = design.config.actuator.gap_range[1]
    ctrl = {name: reference.Controller(b) for name, b in blocks.items()}
    sizes = {name: b.n_states for name, b in blocks.items()}
    names = list(ctrl)
    f32 = np.float32
    # x = [gap, vel, cur, command, i_cmd, v_prev, n, controller states...]
    n_x = 7 + sum(sizes.values())

    def update(t, x, u, params):
        gap, vel, cur, command, i_cmd, v_prev, n = x[:7]
        offset = 7
        for name in names:
            ctrl[name].x = [f32(v) for v in x[offset:offset + sizes[name]]]
            offset += sizes[name]
        sig = {"gap_meas": f32(gap), "i_meas": f32(cur)}
        command, i_cmd = f32(command), f32(i_cmd)
        if int(n) % m == 0:
            i_cmd = command
            corr = ctrl["zero_current"].update(sig["i_meas"])[0] if "zero_current" in ctrl else f32(0.0)
            sig["gap_ref"] = f32(u[0]) + corr
            command = ctrl["gap"].update(*[sig[a] for a in ctrl["gap"].arg_names])[0]
        v = ctrl["current"].update(i_cmd, sig["i_meas"])[0]
        h = dt
        state = np.array([gap, vel, cur])

        def f(s):
            return np.array(plant.derivatives(s[0], s[1], s[2], float(v_prev)), dtype=float)

        k1 = f(state)
        k2 = f(state + 0.5 * h * k1)
        k3 = f(state + 0.5 * h * k2)
        k4 = f(state + h * k3)
        state = state + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        stop = plant.end_stop(state[0], state[1], 0.0)
        out = [float(stop.gap), float(stop.velocity), state[2], float(command), float(i_cmd), float(v), n + 1]
        for name in names:
            out += [float(v) for v in ctrl[name].x]
        return np.array(out)

    sys = control.nlsys(update, lambda t, x, u, params: x[:3], dt=dt, states=n_x, inputs=1, outputs=3)
    steps = int(round(duration / dt))
    T = np.arange(steps) * dt
    x0 = np.zeros(n_x)
    x0[:3] = high, 0.0, 0.0
    x0[3] = x0[4] = f32(op.bias_current) if begin is None else begin.command
    x0[5] = f32(op.resistance * op.bias_current) if begin is None else begin.voltage
    if begin is not None:
        x0[7:] = begin.flat
    U = np.full((1, steps), op.gap)
    return sys, T, U, x0


def test_engine_agrees_with_a_python_control_nlsys_of_the_same_loop():
    d = design(load_config(PAPER_CONFIG), reference_models=False)
    duration = 0.02
    import control

    table = plant_table.design_table(d)
    inp = scenarios.inputs(d, table, Scenario(kind="lift-off", duration=duration))
    inp = replace(inp, gap_ref=np.full(inp.samples, d.operating_point.gap))  # the set point at once, as above
    gap = control.input_output_response(*python_control_loop(d, duration, start.start(d, inp))).outputs[0]
    ours = engine.simulate(d, table, inp)
    travel = d.config.actuator.gap_range[1] - d.operating_point.gap
    assert np.ptp(gap) > 0.1 * travel  # it lifted off
    assert np.max(np.abs(ours.gap[0] - gap)) < 1e-6 * travel  # the table: ~1e-7 of the force
