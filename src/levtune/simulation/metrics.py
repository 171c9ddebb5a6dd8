"""What a simulated run measured (issue 11, part 4), one value per run along the batch axis.

overshoot [-]: the largest excursion of the gap beyond the target in the direction of travel,
relative to the travel (set-point changes only; NaN for a payload or force); settling_time [s]:
from the event (the end of a ramp or lift-off) to the last sample outside the 2 % band around
the target (2 % of the travel, or for a disturbance of the peak deviation); NaN if it never
enters the band; steady_state_error [m]: mean of gap - target over the last 10 % of the run;
final_gap [m]: mean gap over that window; peak_deviation [m]: largest |gap - target| after the
event; peak_current, rms_current [A]; peak_voltage [V] (the command); energy [J]: integral of
v i dt; saturation_time [s]: samples with a controller output clamped, times dt; contacts:
end-stop contacts begun after the start; last_contact [s]: time of the last sample on a stop
(NaN: none after the start); mean_current_settled [A]: mean coil current over the last 20 % of
the run (the zero-power current, which the loop drives to 0).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

BAND = 0.02
"""The settling band, relative to the travel."""
TAIL = 0.1
"""Share of the run, at its end, that gives the final gap and the steady-state error."""
SETTLED_TAIL = 0.2
"""Share of the run, at its end, over which the settled mean current is taken."""


@dataclass(frozen=True)
class Metrics:
    """See the module docstring; every field an array of one value per run."""

    overshoot: np.ndarray
    settling_time: np.ndarray
    steady_state_error: np.ndarray
    final_gap: np.ndarray
    peak_deviation: np.ndarray
    peak_current: np.ndarray
    rms_current: np.ndarray
    peak_voltage: np.ndarray
    energy: np.ndarray
    saturation_time: np.ndarray
    contacts: np.ndarray
    last_contact: np.ndarray
    mean_current_settled: np.ndarray

    def run(self, k: int) -> dict[str, float]:
        """The metrics of run ``k`` as plain floats."""
        return {f.name: float(getattr(self, f.name)[k]) for f in fields(self)}

    def chunks(self, other: "Metrics") -> "Metrics":
        """These runs followed by ``other``'s."""
        return Metrics(**{f.name: np.concatenate([getattr(self, f.name), getattr(other, f.name)])
                          for f in fields(self)})


UNITS = {"overshoot": "", "settling_time": "s", "steady_state_error": "m", "final_gap": "m",
         "peak_deviation": "m", "peak_current": "A", "rms_current": "A", "peak_voltage": "V", "energy": "J",
         "saturation_time": "s", "contacts": "", "last_contact": "s", "mean_current_settled": "A"}


def measure(traces, inp) -> Metrics:
    """The metrics of every run of ``traces`` (engine.Traces) for the scenario ``inp``."""
    t = traces.t
    gap, cur = traces.gap, traces.current
    n = t.size
    runs = gap.shape[0]
    tail = slice(max(int(n * (1 - TAIL)), 0), n)
    final = gap[:, tail].mean(axis=1)
    target = np.full(runs, inp.target) if np.isfinite(inp.target) else final
    after = t >= inp.event
    deviation = np.abs(gap - target[:, None])
    peak_dev = np.where(after.any(), np.max(np.where(after, deviation, 0.0), axis=1), np.nan)
    if inp.travel:
        beyond = (gap - target[:, None]) * np.sign(inp.travel)
        overshoot = np.maximum(np.max(np.where(after, beyond, -np.inf), axis=1), 0.0) / abs(inp.travel)
        band = np.full(runs, BAND * abs(inp.travel))
    else:
        overshoot = np.full(runs, np.nan)
        band = BAND * peak_dev
    outside = (deviation > band[:, None]) & (t >= inp.event)
    last_out = np.where(outside.any(axis=1), n - 1 - np.argmax(outside[:, ::-1], axis=1), -1)
    settled_at = np.where(last_out < 0, inp.settle_from, (last_out + 1) * traces.dt)
    settling = np.where(last_out >= n - 1, np.nan, np.maximum(settled_at - inp.settle_from, 0.0))
    contact = traces.contact
    onsets = (contact[:, 1:] & ~contact[:, :-1]).sum(axis=1)
    any_contact = contact[:, 1:].any(axis=1)
    last_index = n - 1 - np.argmax(contact[:, ::-1], axis=1)
    last_contact = np.where(any_contact, last_index * traces.dt, np.nan)
    energy = traces.energy[:, -1]
    settled_tail = slice(max(int(n * (1 - SETTLED_TAIL)), 0), n)
    return Metrics(
        overshoot=overshoot, settling_time=settling, steady_state_error=final - target if np.isfinite(inp.target)
        else np.full(runs, np.nan), final_gap=final, peak_deviation=peak_dev,
        peak_current=np.max(np.abs(cur), axis=1), rms_current=np.sqrt(np.mean(cur * cur, axis=1)),
        peak_voltage=np.max(np.abs(traces.voltage), axis=1), energy=energy,
        saturation_time=traces.saturated.sum(axis=1) * traces.dt, contacts=onsets.astype(float),
        last_contact=last_contact, mean_current_settled=cur[:, settled_tail].mean(axis=1),
    )
