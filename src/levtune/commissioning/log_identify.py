"""The plant behind a logged time response (``levtune identify --log``): the same weighted least
squares as ``commissioning.identify``, on samples instead of frequencies.

The model: model (c), the loop as run, as one discrete state space at the gap loop's sample
time T (``lti.interconnect`` of ``assembly.as_run_blocks`` of the loop with each trial's
parameters, ``identify.identified_loop``), from the logged input to the gap measurement and the
coil current at the gap samples: linear, for small signals about the operating point, without
the clamps. The input is the gap set point (a step, a ramp) or an injection added to the gap
the controllers read (``assembly.sensor_break``: the controllers read gap_meas + d). Simulated
from rest, x[0] = 0:

    x[k + 1] = A x[k] + B u[k],        y[k] = C x[k] + D u[k].

The log in deviations from rest: its first row is the operating point (gap and current at
rest; the set point's rest value is that gap, an injection's 0). A log sampled faster than T is
read at the gap samples (every m-th row, m = T / step, which must be whole).

The residual: (gap_log - gap_model)/rms(gap_log) and (current_log - current_model)/rms(current_log)
per sample, both signals alike whatever their units; the intervals and unidentifiable
combinations as ``identify.fit``'s.
"""

from __future__ import annotations

import numpy as np

from levtune.commissioning.identify import PLANT_FIELDS, Identification, fit, identified_loop, parameter_values
from levtune.commissioning.log_data import LogData
from levtune.errors import ConfigError

LOG_PARAMETERS = PLANT_FIELDS + ("delay",)
"""What a log fit may free (the sensor gain factors are no LoopParts field of the simulated loop)."""
WHOLE = 1e-6
"""Relative tolerance of T / step to a whole number."""


def decimation(step: float, dt: float, data: LogData) -> int:
    """m = T / step, the rows per gap-loop sample; ConfigError unless whole and >= 1."""
    m = round(dt / step)
    if m < 1 or abs(m * step - dt) > WHOLE * dt:
        raise ConfigError(f"line {data.lines[1]}: the log's step {step:.6g} s is no whole fraction of the gap "
                          f"loop's sample time {dt:.6g} s; log at T/m", file=data.file)
    return m


def closed_loop(parts, kind: str):
    """(A, B, C, D) of model (c) of ``parts`` from the input (kind "reference": gap_ref;
    "injection": d added to the gap the controllers read) to (gap measurement, coil current)."""
    from levtune.loop.assembly import GAP_SENSOR_INPUT, SENSOR_INJECTION, as_run_blocks, sensor_break
    from levtune.loop.lti import external_signals, interconnect

    blocks, wiring, _ = as_run_blocks(parts)
    gap = "gap_meas" if any(GAP_SENSOR_INPUT in b.inputs for b in blocks) else "gap"
    if kind == "injection":
        blocks, wiring, gap, _ = sensor_break(blocks, wiring)
        wiring[SENSOR_INJECTION] = [(1.0, "gap_meas"), (1.0, "d")]
        name = "d"
    else:
        name = "gap_ref"
    external = external_signals(blocks, wiring)
    if name not in external:
        raise ConfigError(f"this {parts.kind} loop has no {name} input to replay the log's {kind} on", key="--log")
    s = interconnect(blocks, wiring, external, [gap, "current"])
    j = external.index(name)
    return s.A, s.B[:, j], s.C, s.D[:, j]


def simulate(system, u: np.ndarray) -> np.ndarray:
    """(2, N) outputs of the discrete system (A, B, C, D) from rest for the input u (N,)
    (module docstring)."""
    A, B, C, D = system
    x = np.zeros(A.shape[0])
    out = np.empty((C.shape[0], u.size))
    for k, value in enumerate(u):
        out[:, k] = C @ x + D * value
        x = A @ x + B * value
    return out


def deviations(data: LogData, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, y) at the gap samples in deviations from the first row (module docstring): u (N,),
    y (2, N) gap and current."""
    rest_gap, rest_current = data.gap[0], data.current[0]
    u = data.input[::m] - (rest_gap if data.kind == "reference" else 0.0)
    y = np.stack([data.gap[::m] - rest_gap, data.current[::m] - rest_current])
    return u, y


def identify_log(design, data: LogData, free: tuple[str, ...]) -> Identification:
    """Fit the parameters ``free`` of ``design``'s plant to the log ``data`` (module docstring)."""
    odd = [n for n in free if n not in LOG_PARAMETERS]
    if odd:
        raise ConfigError(f"a log fit does not determine {odd[0]!r} (a sensor gain factor); it fits "
                          f"{', '.join(LOG_PARAMETERS)}", key="--free")
    parts = design.loop_parts
    m = decimation(data.step, parts.dt, data)
    u, y = deviations(data, m)
    scale = np.sqrt(np.mean(y ** 2, axis=1))
    for name, s, i in (("gap", scale[0], 0), ("current", scale[1], 1)):
        if not s > 0:
            raise ConfigError(f"line {data.lines[0]}: the logged {name} does not move from its first row; "
                              "nothing to fit", file=data.file)
    if not np.any(u):
        raise ConfigError(f"line {data.lines[0]}: the logged {data.kind} does not move; nothing drives the loop",
                          file=data.file)
    if 2 * u.size <= len(free):
        raise ConfigError(f"{u.size} gap samples cannot fix {len(free)} parameters", file=data.file)

    def residual(x):
        loop = identified_loop(parts, parameter_values(parts, free, np.asarray(x)))
        with np.errstate(all="ignore"):
            model = simulate(closed_loop(loop, data.kind), u)
        return ((y - model) / scale[:, None]).ravel()

    return fit(residual, parts, free, f"{data.kind} log", int(u.size))


__all__ = ["LOG_PARAMETERS", "closed_loop", "decimation", "deviations", "identify_log", "simulate"]
