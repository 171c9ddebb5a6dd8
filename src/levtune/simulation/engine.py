"""The sampled-data simulation of the loop as it runs: the exported float32 controllers at their
own rates with one sample of computation delay, the sensors sampled at the loop rate, the
H-bridge, and the nonlinear plant integrated between the samples.

Timing (exactly that of ``simulation.linear``, model (c) of ``loop.assembly.as_run_model``):

    every fast sample n (t_n = n dt):  gap_meas, i_meas = sensors(x(t_n), i(t_n))
        every M-th sample: observer, zero-current loop, gap controller, DOB -> command (held;
                           the current loop follows it one gap sample later)
        current loop (or the state feedback): v[n], applied on [t_{n+1}, t_{n+2}]

Sensors: value times the sensor's gain factor (1, or a Monte Carlo tolerance) plus white noise
(sigma per sample, [sensors.gap] / [sensors.current] noise), then,
where [sensors] gives the sensor, the ADC: counts = round(per_unit value + offset) clamped to
0..2^bits - 1, read back as counts * scale + offset in float32 (the header's conversion);
without it the float32 of the value.

H-bridge (bipolar, centre-aligned PWM of period 1/f_PWM with its troughs at the sample
instants): "averaged" applies the commanded voltage (clamped to +-V_dc by the controllers) over
the interval; "switched" applies +V_dc while the triangular carrier lies below the float32 duty
0.5 + v / (2 V_dc) and -V_dc otherwise, each RK4 substep receiving the exact mean of that
waveform over the substep (at least 32 substeps per PWM period), which shows the current ripple.

Plant: ``plant_table`` (its equations of motion), classical RK4 with ``substeps`` steps per
fast sample, the end stops inelastic after each step (the gap clamped to gap_range, a velocity
into the stop set to 0). The energy drawn, integral of v i dt, is a fourth RK4 state.

Start: the controllers' states, the command and the voltage held before t = 0 are those of
``simulation.start`` (at rest with the initial state: bumpless), the same in every path.

Each run of a batch is an entry along the first axis of every array; the compiled kernel
(``simulation.kernel``) runs the same algorithm, operation for operation.
"""

from __future__ import annotations

import numpy as np

from levtune.firmware import controllers, reference
from levtune.plant.nonlinear import end_stop
from levtune.simulation import integrator, linear, start
from levtune.simulation.as_run import BatchController
from levtune.simulation.plant_table import derivatives
from levtune.simulation.traces import (PROGRESS_EVERY, Options, Traces, high_time, noise_arrays, sensors,
                                       substeps)

f32 = np.float32


def simulate(design, table, inp, options: Options = Options(), *, first_run: int = 0, light: bool = False,
             buffers=None, progress=None) -> Traces:
    """Run the scenario ``inp`` (scenarios.Inputs) on every plant of ``table`` (plant_table.
    PlantTable; its runs along the batch axis, or one plant) with ``design``'s controllers.
    light, buffers: see kernel.simulate (the numpy path records everything).
    With [sensorless] and the switched bridge (the firmware estimator in the loop,
    simulation.sensorless) or a resistance drift, every run goes in Python floats (scalar).
    progress(samples done, of runs times samples): called as the Python paths go and at the end."""
    if runs_in_python(design, inp, options):
        return simulate_python(design, table, inp, options, first_run=first_run, progress=progress)
    if options.engine in ("auto", "kernel"):
        from levtune.simulation import kernel

        if kernel.available() or options.engine == "kernel":
            traces = kernel.simulate(design, table, inp, options, first_run=first_run, light=light, buffers=buffers)
            if progress is not None:
                progress(table.runs * inp.samples)
            return traces
    if table.runs == 1:  # Python floats: the numpy path's numbers at ~10x its speed for one run
        from levtune.simulation import scalar

        return scalar.simulate(design, table, inp, options, first_run=first_run, progress=progress)
    return simulate_numpy(design, table, inp, options, first_run=first_run, progress=progress)


SECONDS_PER_SAMPLE = {"kernel": (1e-6, 3e-7), "python": (4e-5, 3e-5), "numpy": (4e-4, 3e-4)}
"""(per fast sample, per RK4 substep) [s] a path takes for one run (numpy: for all its runs at
once), about twice what it takes on a 2-core development machine: what :func:`expected_seconds`
reads."""
ESTIMATOR_SECONDS_PER_SAMPLE = 4e-3
"""[s] per fast sample with the firmware estimator in the loop (1 600 ADC samples a period)."""


def expected_seconds(design, table, inp, options: Options = Options()) -> float:
    """A conservative guess of the wall time of :func:`simulate` [s], from the path it takes,
    the samples and the substeps (to decide on a progress bar before it starts)."""
    if runs_in_python(design, inp, options):
        if design.config.sensorless is not None and options.pwm == "switched":
            return table.runs * inp.samples * ESTIMATOR_SECONDS_PER_SAMPLE
        path = "python"
    else:
        from levtune.simulation import kernel

        kernel_runs = options.engine == "kernel" or (options.engine == "auto" and kernel.available())
        path = "kernel" if kernel_runs else ("python" if table.runs == 1 else "numpy")
    per_sample, per_substep = SECONDS_PER_SAMPLE[path]
    runs = 1 if path == "numpy" else table.runs  # numpy: every run at once
    return runs * inp.samples * (per_sample + per_substep * substeps(design, table, options))


def runs_in_python(design, inp, options: Options) -> bool:
    """Whether the run needs the Python-float path: the estimator in the loop (with [sensorless]
    and --pwm switched), a resistance drift or an excitation, which neither numpy nor the kernel
    carries.
    ConfigError for a drift on the analysed model of the estimate (it cannot show it) and for
    --engine kernel."""
    from levtune.errors import ConfigError

    estimator = design.config.sensorless is not None and options.pwm == "switched"
    if inp.resistance is not None and design.config.sensorless is not None and not estimator:
        raise ConfigError("with [sensorless] a resistance drift moves the gap through the estimate, which the "
                          "averaged bridge models as the gap plus noise only: simulate it with --pwm switched "
                          "(the estimator in the loop)",
                          key=f"{inp.key}.resistance_step" if inp.key and not inp.key.startswith("--") else
                          "--resistance-step")
    python = estimator or inp.resistance is not None or inp.excitation is not None
    if python and options.engine == "kernel":
        raise ConfigError("the estimator in the loop, the resistance drift and the excitation run in Python floats, "
                          "not in the compiled kernel: use --engine auto", key="--engine")
    return python


def simulate_python(design, table, inp, options: Options = Options(), *, first_run: int = 0,
                    progress=None) -> Traces:
    """Every run of ``table`` in Python floats (scalar.simulate), with the firmware estimator in the
    loop where [sensorless] and the switched bridge ask for it; progress: see :func:`simulate`."""
    from levtune.simulation import scalar, sensorless

    estimator = design.config.sensorless is not None and options.pwm == "switched"
    if estimator:
        sensorless.check_timing(design)
    current_sensor = sensors(design.config, options.noise, design.operating_point)[1]
    runs = []
    for r in range(table.runs):
        loop = (sensorless.EstimatorLoop(design, current_sensor, current_sensor.sigma, options.seed, first_run + r)
                if estimator else None)
        done = r * inp.samples
        report = None if progress is None else (lambda n, done=done: progress(done + n))
        runs.append(scalar.simulate(design, table.run(r), inp, options, first_run=first_run + r, estimator=loop,
                                    progress=report))
    stacked = {name: np.concatenate([getattr(t, name) for t in runs]) for name in (
        "gap", "velocity", "current", "gap_meas", "i_meas", "command", "voltage", "energy", "saturated", "contact")}
    return Traces(dt=inp.dt, **stacked, gap_ref=inp.gap_ref, payload=inp.payload, force=inp.force,
                  engine="python-estimator" if estimator else "python")


def simulate_numpy(design, table, inp, options: Options = Options(), *, first_run: int = 0,
                   progress=None) -> Traces:
    """:func:`simulate` in numpy along the batch axis (the fallback without a C compiler)."""
    runs, n_samples, dt = table.runs, inp.samples, inp.dt
    cfg = design.config
    blocks = controllers.blocks(design)
    begin = start.start(design, inp)
    ctrl = {name: BatchController(b, runs, begin.states[name]) for name, b in blocks.items()}
    m = linear.oversampling(design)
    cascade = "current" in ctrl
    delay = linear.gap_delay(design)
    gap_line: list[np.ndarray] = []
    taps = linear.gap_taps(design)
    between = linear.LateGap(taps) if taps is not None else None
    gap_sensor, current_sensor = sensors(cfg, options.noise, design.operating_point)
    noise_g, noise_i = noise_arrays(runs, n_samples, (gap_sensor.sigma, current_sensor.sigma), options.seed,
                                    first_run)
    n_sub = substeps(design, table, options)
    h = dt / n_sub
    vdc, period = cfg.drive.dc_link, 1.0 / cfg.drive.pwm_frequency
    low, high = table.gap_range
    out = {k: np.empty((runs, n_samples)) for k in ("gap", "velocity", "current", "gap_meas", "i_meas", "command",
                                                    "voltage", "energy")}
    saturated = np.zeros((runs, n_samples), dtype=bool)
    contact = np.zeros((runs, n_samples), dtype=bool)
    gap = np.full(runs, inp.start_gap)
    vel = np.zeros(runs)
    cur = np.full(runs, inp.start_current)
    energy = np.zeros(runs)
    command = np.full(runs, begin.command, dtype=np.float32)
    i_cmd = command.copy()
    v_prev = np.full(runs, begin.voltage, dtype=np.float32)
    corr = np.zeros(runs, dtype=np.float32)
    cmd_sat = np.zeros(runs, dtype=bool)
    base_mass = table.mass
    gains = np.broadcast_to(table.gains, (runs, 2))
    for n in range(n_samples):
        if progress is not None and n % PROGRESS_EVERY == 0:
            progress(runs * n)
        out["gap"][:, n], out["velocity"][:, n], out["current"][:, n], out["energy"][:, n] = gap, vel, cur, energy
        contact[:, n] = (gap <= low) | (gap >= high)
        gm, im = gap * gains[:, 0], cur * gains[:, 1]
        sig = {"gap_meas": gap_sensor.read(gm if noise_g is None else gm + noise_g[:, n]),
               "i_meas": current_sensor.read(im if noise_i is None else im + noise_i[:, n])}
        sat = np.zeros(runs, dtype=bool)
        if n % m == 0:
            if between is not None:  # read between samples, the noise after (linear.LateGap)
                late = between.read(gap * gains[:, 0])
                sig["gap_meas"] = gap_sensor.read(late if noise_g is None else late + noise_g[:, n])
            elif delay:  # the gap-rate controllers read the gap measured `delay` gap samples ago
                gap_line = gap_line or [sig["gap_meas"]] * delay  # at rest before t = 0
                gap_line.append(sig["gap_meas"])
                sig["gap_meas"] = gap_line.pop(0)
            ref = np.full(runs, f32(inp.gap_ref[n]), dtype=np.float32)
            if "observer" in ctrl:
                (sig["gap_est"], sig["vel_est"]), _ = _call(ctrl["observer"], sig)
            if cascade:
                i_cmd = command
                if "zero_current" in ctrl:
                    (corr,), _ = _call(ctrl["zero_current"], sig)
                sig["gap_ref"] = ref + corr
                (gap_output,), (s_gap,) = _call(ctrl["gap"], sig)
                sig["i_ref"], sig["i_applied"] = gap_output, i_cmd
                cmd_sat = s_gap != 0
                if "dob" in ctrl:
                    (command,), (s_dob,) = _call(ctrl["dob"], sig)
                    cmd_sat = cmd_sat | (s_dob != 0)
                else:
                    command = gap_output
            else:
                sig["gap_ref"] = ref
                (v,), (s_v,) = _call(ctrl["state_feedback"], sig)
                sat = s_v != 0
        if cascade:
            sig["i_ref"] = i_cmd
            (v,), (s_v,) = _call(ctrl["current"], sig)
            sat = cmd_sat | (s_v != 0)
            out["command"][:, n] = command
        else:
            out["command"][:, n] = np.nan
        out["voltage"][:, n], out["gap_meas"][:, n], out["i_meas"][:, n] = v, sig["gap_meas"], sig["i_meas"]
        saturated[:, n] = sat
        mass = base_mass + inp.payload[n]
        force = inp.force[n]
        duty = reference.duty_from_voltage(v_prev, vdc).astype(float) if options.pwm == "switched" else None
        applied = v_prev.astype(float)
        for k in range(n_sub):
            if duty is not None:
                a = n * dt + k * h  # v[n - 1] acts on [t_n, t_{n+1}]: the carrier at this substep
                on = high_time(a + h, duty, period) - high_time(a, duty, period)
                applied = vdc * (2.0 * on / h - 1.0)
            gap, vel, cur, energy = rk4(table, gap, vel, cur, energy, applied, mass, force, h)
            gap, vel = end_stops(gap, vel, low, high)
        v_prev = v
    if progress is not None:
        progress(runs * n_samples)
    return Traces(dt=dt, gap=out["gap"], velocity=out["velocity"], current=out["current"],
                  gap_meas=out["gap_meas"], i_meas=out["i_meas"], command=out["command"], voltage=out["voltage"],
                  energy=out["energy"], saturated=saturated, contact=contact, gap_ref=inp.gap_ref,
                  payload=inp.payload, force=inp.force, engine="numpy")


def _call(controller, sig):
    return controller.update(*[sig[a] for a in controller.arg_names])


def rk4(table, gap, vel, cur, energy, voltage, mass, force, h):
    """One classical Runge-Kutta step of (x, x', i, E) on the table (simulation.integrator)."""
    return integrator.rk4(derivatives, table, gap, vel, cur, energy, voltage, mass, force, h)


def end_stops(gap, vel, low, high):
    """Inelastic end stops after a step (``plant.nonlinear.end_stop``): the gap clamped to
    [low, high], a velocity into the stop set to 0."""
    stop = end_stop(gap, vel, 0.0, (low, high))
    return stop.gap, stop.velocity
