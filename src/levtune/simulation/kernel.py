"""The compiled kernel of ``simulation.engine``: kernel.c (one run at a time) and kernel_lanes.c
(a batch, 8 runs per vector) built once with the system's C compiler
and loaded through ctypes (``levtune.compiled``: cached, so a later process only loads it).
Without a compiler (or with LEVTUNE_NO_KERNEL=1) :func:`available` is False and the engine runs
its numpy path, which computes the same numbers.

Why C through ctypes rather than numba or cffi: neither is a dependency of levtune (numba pulls
in llvmlite and compiles at every new process unless cached; cffi needs a build step), while
ctypes is in the standard library and a C compiler is on every development and CI machine. One
compile takes ~0.5 s, once per machine and source version; loading the cached library costs a
few ms, so ``levtune simulate``'s whole process stays within ``levtune design`` + 0.1 s for a
10 s run (benchmarks/bench_simulate.py). -ffp-contract=off keeps every float32 operation of the
controllers and every float64 operation of the plant exactly those of the numpy path.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from levtune import compiled
from levtune.firmware import controllers, reference
from levtune.simulation import linear, start

FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared", "-std=c99")
SLOTS = {"gap_meas": 0, "i_meas": 1, "gap_ref": 2, "gap_est": 3, "vel_est": 4, "i_ref": 5, "i_applied": 6,
         "gap_corr": 7, "i_cmd": 8, "v": 9}
"""The kernel's signal slots (kernel.c: S_*), by step-function argument or output name."""
ROLES = ("observer", "zero_current", "gap", "dob", "current", "state_feedback")
OUTPUT_SLOT = {"gap": "i_ref"}
"""The gap controller's output goes to the i_ref slot (the DOB reads it there)."""


class _Params(ctypes.Structure):
    _fields_ = [
        ("n_blocks", ctypes.c_int), ("roles", ctypes.c_int * 6), ("n_states_total", ctypes.c_int),
        ("oversampling", ctypes.c_int), ("cascade", ctypes.c_int), ("switched", ctypes.c_int),
        ("n_sub", ctypes.c_int), ("n_gap", ctypes.c_int), ("table_runs", ctypes.c_int), ("threads", ctypes.c_int),
        *[(name, ctypes.c_double) for name in ("dt", "gap0", "dgap", "gravity", "low", "high",
                                               "vdc", "period", "i0", "v0", "start_gap", "start_current")],
        ("duty_scale", ctypes.c_float), ("gap_adc", ctypes.c_int), ("cur_adc", ctypes.c_int),
        ("gap_adc_p", ctypes.c_double * 3), ("cur_adc_p", ctypes.c_double * 3),
        ("gap_adc_f", ctypes.c_float * 2), ("cur_adc_f", ctypes.c_float * 2), ("gap_delay", ctypes.c_int),
        ("between", ctypes.c_int), ("late_m", ctypes.c_int), ("late_r", ctypes.c_double),
    ]


SOURCES = ("kernel.c", "kernel_lanes.c")
"""The kernel's C files, compiled as one translation unit in this order."""


def _source() -> str:
    return "\n".join(Path(__file__).with_name(name).read_text(encoding="utf-8") for name in SOURCES)


@functools.cache
def _library():
    """The loaded kernel, building it first when the cache lacks it; None when it cannot be built."""
    lib = compiled.load("simulate", _source(), ((*FLAGS, "-fopenmp"), FLAGS))  # OpenMP where the compiler has it
    if lib is None:
        return None
    lib.levtune_simulate.restype = ctypes.c_int
    lib.levtune_simulate_lanes.restype = ctypes.c_int
    return lib


threads = compiled.threads


def available() -> bool:
    """Whether the compiled kernel can run here."""
    return _library() is not None


def program(design) -> tuple[list[int], list[float], list[int]]:
    """(integers, floats, roles): every controller's plan flattened for kernel.c's parse()."""
    ints: list[int] = []
    floats: list[float] = []
    roles = [-1] * len(ROLES)
    for b, (name, block) in enumerate(controllers.blocks(design).items()):
        roles[ROLES.index(name)] = b
        plan = reference.plan(block)
        args = block.arg_names
        ints += [len(args), len(block.signals), len(block.outputs), block.n_states, len(plan.freeze)]
        ints += [SLOTS[a] for a in args]
        ints += [SLOTS[OUTPUT_SLOT.get(name, o.name)] for o in block.outputs]
        for s in block.signals:
            ints += [args.index(s.plus), -1 if s.minus is None else args.index(s.minus)]
            floats.append(float(np.float32(s.offset)))
        for o in block.outputs:
            ints.append(0 if o.clamp is None else 1)
            low, high = o.clamp if o.clamp is not None else (0.0, 0.0)
            floats += [float(np.float32(o.offset)), float(np.float32(low)), float(np.float32(high))]
        for row in (*plan.outputs, *plan.states):
            ints.append(len(row))
            for term in row:
                ints += [1 if term.variable[0] == "x" else 0, term.variable[1], 0 if term.coefficient == 1 else 1]
                floats.append(float(term.coefficient))
        for triple in plan.freeze:
            ints += list(triple)
    return ints, floats, roles


def _adc(sensor):
    if sensor.adc is None:
        return 0, (0.0, 0.0, 0.0), (0.0, 0.0)
    per_unit, offset_counts, max_count, scale, offset = sensor.adc
    return 1, (per_unit, offset_counts, max_count), (float(scale), float(offset))


LANES_FROM = 4
"""Runs from which the kernel runs them in blocks of 8 lanes (vector instructions) rather than one by one."""


def simulate(design, table, inp, options, *, first_run: int = 0, light: bool = False, buffers=None,
             lanes: bool | None = None):
    """engine.simulate on the compiled kernel (the same Traces). light: record only what the
    metrics read (velocity, gap_meas, i_meas and command are None); buffers: a dict the output
    arrays are kept in and reused from by the next call of the same or fewer runs (a batch's
    chunks: no fresh pages to fault in)."""
    from levtune.errors import ConfigError
    from levtune.simulation import traces as engine

    lib = _library()
    if lib is None:
        raise ConfigError("the compiled simulation kernel is not available (no C compiler); use --engine numpy",
                          key="--engine")
    cfg, op = design.config, design.operating_point
    runs, samples = table.runs, inp.samples
    ints, floats, roles = program(design)
    gap_sensor, current_sensor = engine.sensors(cfg, options.noise, op)
    noise_g, noise_i = engine.noise_arrays(runs, samples, (gap_sensor.sigma, current_sensor.sigma), options.seed,
                                           first_run)
    p = _Params()
    p.n_blocks = len(controllers.blocks(design))
    p.roles[:] = roles
    p.oversampling = linear.oversampling(design)
    p.cascade = int("current" in controllers.blocks(design))
    p.switched = int(options.pwm == "switched")
    p.n_sub = engine.substeps(design, table, options)
    p.n_gap = table.nodes
    p.table_runs = table.runs
    p.threads = threads(runs)
    p.dt, p.gap0, p.dgap = inp.dt, table.gap0, table.dgap
    p.gravity, (p.low, p.high) = table.gravity, table.gap_range
    p.vdc, p.period = cfg.drive.dc_link, 1.0 / cfg.drive.pwm_frequency
    begin = start.start(design, inp)
    p.i0, p.v0 = float(begin.command), float(begin.voltage)
    p.start_gap, p.start_current = inp.start_gap, inp.start_current
    p.gap_delay = linear.gap_delay(design)
    taps = linear.gap_taps(design)
    p.between, (p.late_m, p.late_r) = int(taps is not None), taps if taps is not None else (0, 0.0)
    p.duty_scale = float(reference.duty_scale(cfg.drive.dc_link))
    p.gap_adc, gp, gf = _adc(gap_sensor)
    p.gap_adc_p[:], p.gap_adc_f[:] = gp, gf
    p.cur_adc, cp, cf = _adc(current_sensor)
    p.cur_adc_p[:], p.cur_adc_f[:] = cp, cf
    tables = np.ascontiguousarray(table.coefficients)
    skipped = ("velocity", "gap_meas", "i_meas", "command") if light else ()
    buffers = {} if buffers is None else buffers

    def output(name, dtype=float):
        if name in skipped:
            return None
        held = buffers.get(name)
        if held is None or held.shape[0] < runs or held.shape[1] != samples or held.dtype != dtype:
            held = buffers[name] = np.empty((runs, samples), dtype=dtype)
        return held[:runs]

    out = {k: output(k) for k in ("gap", "velocity", "current", "gap_meas", "i_meas", "command", "voltage",
                                  "energy")}
    saturated = output("saturated", np.uint8)
    contact = output("contact", np.uint8)
    keep = []

    def ptr(array, ctype=ctypes.c_double):
        if array is None:
            return None
        array = np.ascontiguousarray(array)
        keep.append(array)
        return array.ctypes.data_as(ctypes.POINTER(ctype))

    lanes = runs >= LANES_FROM if lanes is None else lanes
    code = (lib.levtune_simulate_lanes if lanes else lib.levtune_simulate)(
        ctypes.byref(p), ptr(np.array(ints, dtype=np.intc), ctypes.c_int),
        ptr(np.array(floats, dtype=np.float32), ctypes.c_float), runs, samples, ptr(tables),
        ptr(np.asarray(table.mass, dtype=float)), ptr(np.asarray(table.resistance, dtype=float)),
        ptr(np.asarray(inp.gap_ref, dtype=float)), ptr(np.asarray(inp.payload, dtype=float)),
        ptr(np.asarray(inp.force, dtype=float)), ptr(noise_g), ptr(noise_i), ptr(np.asarray(table.gains, dtype=float)),
        *[ptr(out[k]) for k in ("gap", "velocity", "current", "gap_meas", "i_meas", "command", "voltage", "energy")],
        ptr(saturated, ctypes.c_uint8), ptr(contact, ctypes.c_uint8), ptr(begin.flat, ctypes.c_float))
    if code != 0:
        raise ConfigError("the controllers exceed the simulation kernel's sizes; use --engine numpy", key="--engine")
    return engine.Traces(dt=inp.dt, gap=out["gap"], velocity=out["velocity"], current=out["current"],
                         gap_meas=out["gap_meas"], i_meas=out["i_meas"], command=out["command"],
                         voltage=out["voltage"], energy=out["energy"], saturated=saturated.view(bool),
                         contact=contact.view(bool), gap_ref=inp.gap_ref, payload=inp.payload,
                         force=inp.force, engine="kernel")
