"""One run of ``simulation.engine`` in plain Python floats (the fallback without a C compiler).

Numpy costs about a microsecond per operation on arrays of one run, which makes the numpy path
~0.3 ms per sample for a single run; Python floats cost tens of nanoseconds. This module runs
the engine's algorithm for one run, operation for operation (the float32 controllers of
``firmware.reference.Controller``, the float64 plant of ``plant_table``), so it gives the numpy
path's numbers bit for bit (tests/test_simulate_engine.py) at ~10x its speed.
"""

from __future__ import annotations

import math

import numpy as np

from levtune.firmware import controllers, reference
from levtune.simulation import integrator, linear, start
from levtune.simulation.traces import PROGRESS_EVERY, Options, Traces, high_time, noise_arrays, sensors, substeps

f32 = np.float32


def simulate(design, table, inp, options: Options = Options(), *, first_run: int = 0, estimator=None,
             progress=None, scheduled=None) -> Traces:
    """engine.simulate for a table of one run. estimator: a simulation.sensorless.EstimatorLoop
    (the gap the controllers read is its estimate, the bridge its periods) or None. The plant's
    resistance steps by inp.resistance where given (a drift); inp.excitation is added at
    inp.injection where given. progress(samples done): every PROGRESS_EVERY samples and at the
    end. scheduled: (controllers by block name, start.Start) run in place of the design's own (a
    gain schedule, levtune.schedule.controller), each with the design's ``sample``/``arg_names``
    interface and already at its start states."""
    assert table.runs == 1
    n_samples, dt = inp.samples, inp.dt
    cfg = design.config
    if scheduled is None:
        begin = start.start(design, inp)
        ctrl = {name: reference.Controller(b) for name, b in controllers.blocks(design).items()}
        for name, c in ctrl.items():
            c.reset(begin.states[name])
    else:
        ctrl, begin = scheduled
    m = linear.oversampling(design)
    cascade = "current" in ctrl
    delay = 0 if estimator is not None else linear.gap_delay(design)  # the estimate is a period late itself
    gap_line: list = []
    taps = None if estimator is not None else linear.gap_taps(design)
    between = linear.LateGap(taps) if taps is not None else None
    gap_sensor, current_sensor = sensors(cfg, options.noise, design.operating_point)
    noise_g, noise_i = noise_arrays(1, n_samples, (gap_sensor.sigma, current_sensor.sigma), options.seed, first_run)
    n_sub = substeps(design, table, options)
    h = dt / n_sub
    vdc, period = cfg.drive.dc_link, 1.0 / cfg.drive.pwm_frequency
    low, high = table.gap_range
    rows = table.coefficients[0].tolist()
    plant = (table.gap0, table.dgap, len(rows), rows, float(table.resistance[0]), table.gravity, low, high)
    drift = inp.resistance.tolist() if inp.resistance is not None else None
    gain_gap, gain_cur = (float(g) for g in table.gains[0])
    read_gap, read_cur = _reader(gap_sensor), _reader(current_sensor)
    out = {k: np.empty(n_samples) for k in ("gap", "velocity", "current", "gap_meas", "i_meas", "command",
                                            "voltage", "energy")}
    saturated = np.zeros(n_samples, dtype=bool)
    contact = np.zeros(n_samples, dtype=bool)
    gap, vel, cur, energy = float(inp.start_gap), 0.0, float(inp.start_current), 0.0
    command = begin.command
    i_cmd = command
    v_prev = begin.voltage
    corr = f32(0.0)
    cmd_sat = False
    v = f32(0.0)
    base_mass = float(table.mass[0])
    payload, force_in, gap_ref = inp.payload.tolist(), inp.force.tolist(), inp.gap_ref.tolist()
    excitation = inp.excitation  # float32 per gap sample, added where the firmware adds it
    at_sensor = inp.injection == "gap_sensor"
    for n in range(n_samples):
        if progress is not None and n % PROGRESS_EVERY == 0:
            progress(n)
        out["gap"][n], out["velocity"][n], out["current"][n], out["energy"][n] = gap, vel, cur, energy
        contact[n] = gap <= low or gap >= high
        gm, im = gap * gain_gap, cur * gain_cur
        if noise_g is not None:
            gm = gm + float(noise_g[0, n])
        if noise_i is not None:
            im = im + float(noise_i[0, n])
        mass = base_mass + payload[n]
        force = force_in[n]
        if drift is not None:
            plant = (*plant[:4], float(table.resistance[0]) + drift[n], *plant[5:])
        if estimator is None:
            sig = {"gap_meas": read_gap(gm), "i_meas": read_cur(im)}
        else:  # period n integrated first: the current loop reads its sample mid-pulse (sensorless.py)
            estimate = estimator.gap()
            after, i_mid = estimator.period_run(plant, (gap, vel, cur, energy),
                                                reference.duty_from_voltage(v_prev, vdc), mass, force, gain_cur)
            sig = {"gap_meas": estimate, "i_meas": i_mid}
        sat = False
        if n % m == 0:
            if between is not None:  # read between samples, the noise after (linear.LateGap)
                late = between.read(gap * gain_gap)
                sig["gap_meas"] = read_gap(late if noise_g is None else late + float(noise_g[0, n]))
            elif delay:  # the gap-rate controllers read the gap measured `delay` gap samples ago
                gap_line = gap_line or [sig["gap_meas"]] * delay  # at rest before t = 0
                gap_line.append(sig["gap_meas"])
                sig["gap_meas"] = gap_line.pop(0)
            if excitation is not None and at_sensor:  # every gap-loop reader: gap_meas + e
                sig["gap_meas"] = sig["gap_meas"] + excitation[n // m]
            ref = f32(gap_ref[n])
            if "observer" in ctrl:
                sig["gap_est"], sig["vel_est"] = _call(ctrl["observer"], sig)[0]
            if cascade:
                i_cmd = command
                if "zero_current" in ctrl:
                    corr = _call(ctrl["zero_current"], sig)[0][0]
                sig["gap_ref"] = ref + corr
                (gap_output,), cmd_sat = _call(ctrl["gap"], sig)
                sig["i_ref"], sig["i_applied"] = gap_output, i_cmd
                if "dob" in ctrl:
                    (command,), dob_sat = _call(ctrl["dob"], sig)
                    cmd_sat = cmd_sat or dob_sat
                else:
                    command = gap_output
                if excitation is not None and not at_sensor:  # the current command + e, after the clamp
                    command = command + excitation[n // m]
            else:
                sig["gap_ref"] = ref
                (v,), sat = _call(ctrl["state_feedback"], sig)
        if cascade:
            sig["i_ref"] = i_cmd
            (v,), v_sat = _call(ctrl["current"], sig)
            sat = cmd_sat or v_sat
            out["command"][n] = command
        else:
            out["command"][n] = math.nan
        out["voltage"][n], out["gap_meas"][n], out["i_meas"][n] = v, sig["gap_meas"], sig["i_meas"]
        saturated[n] = sat
        if estimator is not None:
            gap, vel, cur, energy = after
            v_prev = v
            continue
        duty = float(reference.duty_from_voltage(v_prev, vdc)) if options.pwm == "switched" else 0.0
        applied = float(v_prev)
        for k in range(n_sub):
            if options.pwm == "switched":
                a = n * dt + k * h
                on = float(high_time(a + h, duty, period)) - float(high_time(a, duty, period))
                applied = vdc * (2.0 * on / h - 1.0)
            gap, vel, cur, energy = rk4_step(plant, gap, vel, cur, energy, applied, mass, force, h)
            gap, vel = end_stops(gap, vel, low, high)
        v_prev = v
    if progress is not None:
        progress(n_samples)
    return Traces(dt=dt, gap=out["gap"][None], velocity=out["velocity"][None], current=out["current"][None],
                  gap_meas=out["gap_meas"][None], i_meas=out["i_meas"][None], command=out["command"][None],
                  voltage=out["voltage"][None], energy=out["energy"][None], saturated=saturated[None],
                  contact=contact[None], gap_ref=inp.gap_ref, payload=inp.payload, force=inp.force,
                  engine="python-scheduled" if scheduled is not None else
                  ("numpy" if estimator is None and drift is None and excitation is None else "python"))


def end_stops(gap: float, vel: float, low: float, high: float) -> tuple[float, float]:
    """``plant.nonlinear.end_stop`` (the gap clamped to [low, high], a velocity into the stop 0) for
    one run in floats: numpy's ~1 us an operation would be most of a substep here."""
    if gap <= low and vel < 0.0:
        vel = 0.0
    elif gap >= high and vel > 0.0:
        vel = 0.0
    return (low if gap < low else (high if gap > high else gap)), vel


def _reader(sensor):
    """The sensor's reading of a float as the engine's Sensor.read computes it (float32)."""
    if sensor.adc is None:
        return f32
    per_unit, offset_counts, max_count, scale, offset = sensor.adc

    def read(value):
        counts = min(max(float(np.rint(value * per_unit + offset_counts)), 0.0), max_count)
        return f32(counts) * scale + offset

    return read


def _call(controller, sig):
    """(outputs, whether one was clamped) of one sample of ``controller``."""
    return controller.sample(*[sig[a] for a in controller.arg_names])


def table_derivatives(plant, gap, vel, cur, volt, mass, force):
    gap0, dgap, n, rows, resistance, gravity, low, high = plant
    held = low if gap < low else (high if gap > high else gap)
    u = (held - gap0) / dgap
    u = 0.0 if u < 0.0 else (n - 1.0 if u > n - 1.0 else u)
    j = math.floor(u)
    j = 1.0 if j < 1.0 else (n - 3.0 if j > n - 3.0 else float(j))
    t = u - j
    t2, t3 = t * t, t * t * t
    w0, w1 = (-t3 + 2.0 * t2 - t) * 0.5, (3.0 * t3 - 5.0 * t2 + 2.0) * 0.5
    w2, w3 = (-3.0 * t3 + 4.0 * t2 + t) * 0.5, (t3 - t2) * 0.5
    i = int(j)
    a, b, c, d = rows[i - 1], rows[i], rows[i + 1], rows[i + 2]
    k = [w0 * a[q] + w1 * b[q] + w2 * c[q] + w3 * d[q] for q in range(9)]
    f = k[0] + cur * (k[1] + cur * k[2])
    inductance = k[3] + cur * (k[4] + cur * k[5])
    motional = k[6] + cur * (k[7] + cur * k[8])
    at_low, at_high = gap <= low, gap >= high
    if (at_low and vel < 0.0) or (at_high and vel > 0.0):
        vel = 0.0
    net = mass * gravity - f + force
    if vel == 0.0 and ((at_low and net < 0.0) or (at_high and net > 0.0)):
        net = 0.0
    return vel, net / mass, (volt - resistance * cur + motional * vel) / inductance


def rk4_step(plant, gap, vel, cur, energy, volt, mass, force, h):
    """One Runge-Kutta step in plain floats (simulation.integrator with :func:`table_derivatives`)."""
    return integrator.rk4(table_derivatives, plant, gap, vel, cur, energy, volt, mass, force, h)
