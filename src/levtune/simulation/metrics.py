"""What a simulated run measured (issue 11, part 4), one value per run along the batch axis.

overshoot [-]: the largest excursion of the gap beyond the target in the direction of travel,
relative to the travel (set-point changes only; NaN for a payload or force); settling_time [s]:
from the event (the end of a ramp or lift-off) to the last sample outside the 2 % band around
the target (2 % of the travel, or for a disturbance of the peak deviation); NaN if it never
enters the band; steady_state_error [m]: mean of gap - target over the last 10 % of the run;
final_gap [m]: mean gap over that window; peak_deviation [m]: largest |gap - target| after the
event; sag [m]: for a payload or force, the largest excursion of the gap beyond its value at the
event in the direction the load pushes it (thesis Fig. 5.6; NaN for a set-point change);
peak_current, rms_current [A]; peak_voltage [V] (the command); energy [J]: integral of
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
    sag: np.ndarray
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
         "peak_deviation": "m", "sag": "m", "peak_current": "A", "rms_current": "A", "peak_voltage": "V", "energy": "J",
         "saturation_time": "s", "contacts": "", "last_contact": "s", "mean_current_settled": "A"}


def measure(traces, inp) -> Metrics:
    """The metrics of every run of ``traces`` (engine.Traces) for the scenario ``inp``."""
    t = traces.t
    gap, cur = traces.gap, traces.current
    n = t.size
    runs = gap.shape[0]
    tail = slice(max(int(n * (1 - TAIL)), 0), n)
    final = gap[:, tail].mean(axis=1)
    given = np.broadcast_to(np.asarray(inp.target, dtype=float), (runs,))
    known = np.isfinite(given)
    target = np.where(known, given, final)
    after = t >= inp.event
    e = int(np.argmax(after)) if after.any() else n  # the event's first sample: metrics of [e, n)
    deviation = np.subtract(gap[:, e:], target[:, None])  # the one full-size temporary, reused
    if inp.travel and e < n:
        beyond = deviation.max(axis=1) if inp.travel > 0 else -deviation.min(axis=1)
        overshoot = np.maximum(beyond, 0.0) / abs(inp.travel)
    else:
        overshoot = np.full(runs, -np.inf if inp.travel else np.nan)
    np.abs(deviation, out=deviation)
    peak_dev = deviation.max(axis=1) if e < n else np.full(runs, np.nan)
    band = np.full(runs, BAND * abs(inp.travel)) if inp.travel else BAND * peak_dev
    outside = deviation > band[:, None]
    last_out = np.where(outside.any(axis=1), n - 1 - np.argmax(outside[:, ::-1], axis=1), -1) if e < n \
        else np.full(runs, -1)  # n - 1 - argmax of the reversed slice: an index of the whole run
    settled_at = np.where(last_out < 0, inp.settle_from, (last_out + 1) * traces.dt)
    settling = np.where(last_out >= n - 1, np.nan, np.maximum(settled_at - inp.settle_from, 0.0))
    contact = traces.contact
    onsets = (contact[:, 1:] & ~contact[:, :-1]).sum(axis=1)
    any_contact = contact[:, 1:].any(axis=1)
    last_index = n - 1 - np.argmax(contact[:, ::-1], axis=1)
    last_contact = np.where(any_contact, last_index * traces.dt, np.nan)
    energy = traces.energy[:, -1]
    load = float(np.sign(inp.payload[-1] + inp.force[-1])) if inp.samples else 0.0
    if load and e < n:
        sag = np.maximum(((gap[:, e:] - gap[:, e:e + 1]) * load).max(axis=1), 0.0)
    else:
        sag = np.full(runs, np.nan)
    settled_tail = slice(max(int(n * (1 - SETTLED_TAIL)), 0), n)
    return Metrics(
        overshoot=overshoot, settling_time=settling, steady_state_error=np.where(known, final - target, np.nan),
        final_gap=final, peak_deviation=peak_dev, sag=sag,
        peak_current=np.maximum(cur.max(axis=1), -cur.min(axis=1)),
        rms_current=np.sqrt(np.einsum("ij,ij->i", cur, cur) / n),
        peak_voltage=np.maximum(traces.voltage.max(axis=1), -traces.voltage.min(axis=1)), energy=energy,
        saturation_time=traces.saturated.sum(axis=1) * traces.dt, contacts=onsets.astype(float),
        last_contact=last_contact, mean_current_settled=cur[:, settled_tail].mean(axis=1),
    )
