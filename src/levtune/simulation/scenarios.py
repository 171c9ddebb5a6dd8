"""Scenarios as sampled inputs: the set point, the payload and the external force at every fast
sample, the initial state, and what the metrics measure against.

Every run starts at rest: at the operating point (x0, I_0) with the controllers' states zero
(their operating point), or, for ``lift-off``, on the far end stop (gap_range max, where the
weight holds the carrier) with the coil at 0 A and the controllers at rest there
(``simulation.start``: bumpless). The zero-power loop's step is a release from x0 - step with
the controllers at their operating point, as ``linear.gap_step`` has it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from levtune.errors import ConfigError
from levtune.simulation import linear

MAX_SAMPLES = 4_000_000
"""Most fast samples of one run (200 s of a 50 us current loop; the traces take ~300 MB)."""
LIFT_OFF_SAMPLES = 20
"""Gap-loop samples of the default lift-off ramp from the end stop to x0."""


@dataclass(frozen=True)
class Inputs:
    """One scenario sampled at the fast rate (absolute SI units, one entry per sample).

    gap_ref [m] (the set point, read at the outer samples); payload [kg]; force [N];
    start_gap [m], start_current [A]: the initial state (at rest); event [s]: when the event
    starts; settle_from [s]: where settling time is counted from (the end of a ramp); target [m]:
    the gap the loop should settle at: the final set point of a set-point change (as paper 000
    Figs. 9, 12 show it, before the slow zero-current loop moves it), else with a zero-current
    or zero-power loop the gap where the magnets alone carry the load; NaN when unknown; travel [m]: the gap
    change the event asks for (0 for a disturbance: payload, force); stops: (low, high) [m], the
    end stops (actuator.gap_range); key: where it came from.
    """

    name: str
    kind: str
    dt: float
    gap_ref: np.ndarray
    payload: np.ndarray
    force: np.ndarray
    start_gap: float
    start_current: float
    event: float
    settle_from: float
    target: float
    travel: float
    stops: tuple[float, float]
    key: str = ""
    resistance: np.ndarray | None = None
    """the coil resistance's change from the plant's [Ohm] per sample (a drift), None: none"""
    at_rest: bool = True
    """the controllers start at rest with the initial state (simulation.start, bumpless); False:
    at their operating point (the zero-power loop's released step, as linear.gap_step has it)"""
    excitation: np.ndarray | None = None
    """the excitation signal (float32) per gap-loop sample, added at ``injection`` (``simulation.
    excitation``: "gap_sensor" to the gap the controllers read, "current_command" to the current
    command); None: none"""
    injection: str = ""

    @property
    def samples(self) -> int:
        return self.gap_ref.size

    @property
    def duration(self) -> float:
        return self.samples * self.dt


def magnets_hold(design) -> bool:
    """True where the loop drives the coil current to zero (zero-current loop, zero power): the
    carrier then settles where the magnets alone carry the load."""
    return design.zero_current is not None or design.loop_parts.kind == "zero-power"


def inputs(design, table, scenario, key: str = "") -> Inputs:
    """Sample ``scenario`` (config.Scenario) for ``design`` on the plant ``table``."""
    dt = linear.fast_dt(design)
    op = design.operating_point
    x0 = op.gap
    settle = linear.default_duration(design)
    low, high = design.config.actuator.gap_range
    has_ref = linear.has_gap_reference(design)
    start_gap, start_current = x0, op.bias_current
    kind = scenario.kind
    if not has_ref and kind == "ramp":
        raise ConfigError(f"the {design.kind} loop has no gap set point to ramp (it settles where the magnets "
                          "hold the load); use step, payload, force or lift-off", key=_key(key, "kind"))
    at = scenario.at or 0.0
    payload_mass, force = 0.0, 0.0
    event = settle_from = at
    if kind == "step":
        if has_ref:
            ref_after, ref_before = x0 + scenario.step, x0
        else:  # zero power: released step from its equilibrium, as linear.gap_step does
            ref_after = ref_before = x0
            start_gap = x0 - scenario.step
        travel = scenario.step
    elif kind == "ramp":  # x0 -> start at rate, settle (or wait until at), start -> end at rate
        ref_before, ref_after, rate = scenario.start, scenario.end, scenario.rate
        approach = abs(scenario.start - x0) / rate
        at = max(scenario.at if scenario.at is not None else (approach + settle if approach else 0.0), approach)
        event = at
        settle_from = at + abs(scenario.end - scenario.start) / rate
        travel = scenario.end - scenario.start
    elif kind == "lift-off":
        start_gap, start_current = high, 0.0
        ref_before, ref_after = (high, x0) if has_ref else (x0, x0)
        rate = scenario.rate or (high - x0) / (LIFT_OFF_SAMPLES * dt * linear.oversampling(design))
        settle_from = abs(high - x0) / rate if has_ref else 0.0
        travel = x0 - high
    else:
        ref_before = ref_after = x0
        travel = 0.0
        if kind == "payload":
            payload_mass = scenario.mass
        else:
            force = scenario.force
    duration = scenario.duration if scenario.duration is not None else settle_from + settle
    samples = max(int(math.ceil(duration / dt - 1e-9)), 1)
    if samples > MAX_SAMPLES:
        raise ConfigError(f"{duration:.4g} s at the {dt:.3g} s sample time are {samples:.3g} samples; levtune "
                          f"simulates at most {MAX_SAMPLES:.0e} per run: give a shorter duration",
                          key=_key(key, "duration"))
    t = np.arange(samples) * dt
    if kind == "ramp":  # x0 -> start over [0, approach], start until at, start -> end from at
        toward = np.sign(ref_before - x0) * np.minimum(t * rate, abs(ref_before - x0))
        along = np.sign(ref_after - ref_before) * np.clip((t - at) * rate, 0.0, abs(ref_after - ref_before))
        gap_ref = np.where(t < at, x0 + toward, ref_before + along)
    elif kind == "lift-off" and ref_before != ref_after:
        step = np.clip((t - at) * rate, 0.0, abs(ref_after - ref_before))
        gap_ref = ref_before + math.copysign(1.0, ref_after - ref_before) * step
    else:
        gap_ref = np.where(t >= at, ref_after, ref_before)
    on = (t >= at).astype(float)
    target = ref_after if has_ref else x0
    disturbance = kind in ("payload", "force")
    if disturbance or not has_ref:
        balance = balance_gap(design, table, payload_mass, force)
        if kind == "payload":
            check_held(design, table, payload_mass, balance, ref_after, key)
        if magnets_hold(design):
            target = balance
    return Inputs(name=scenario.label, kind=kind, dt=dt, gap_ref=gap_ref, payload=payload_mass * on,
                  force=force * on, start_gap=start_gap, start_current=start_current, event=event,
                  settle_from=settle_from, target=target, travel=travel, stops=(float(low), float(high)), key=key,
                  resistance=resistance_drift(design, scenario, t, key), at_rest=has_ref or kind != "step")


def resistance_drift(design, scenario, t, key: str) -> np.ndarray | None:
    """The scenario's resistance_step = [dR, at] as dR from ``at`` on (None without one);
    ConfigError naming the key where R + dR is not positive or ``at`` is past the run."""
    if scenario.resistance_step is None:
        return None
    delta, at = scenario.resistance_step
    r = design.operating_point.resistance
    if r + delta <= 0:
        raise ConfigError(f"a resistance change of {delta:g} Ohm leaves the coil {r + delta:g} Ohm; give more "
                          f"than {-r:g} Ohm", key=_key(key, "resistance_step"))
    if at >= t[-1] + (t[1] - t[0] if t.size > 1 else 0.0):
        raise ConfigError(f"the resistance step at {at:g} s comes after the end of the run "
                          f"({t.size * (t[1] - t[0] if t.size > 1 else 0.0):g} s)", key=_key(key, "resistance_step"))
    return delta * (t >= at)


def _force_at(table, gap, current):
    from levtune.simulation.plant_table import interpolate

    g, i = np.broadcast_arrays(np.asarray(gap, dtype=float), np.asarray(current, dtype=float))
    return interpolate(table.run(0), g.ravel(), i.ravel())[0].reshape(g.shape)


def balance_gap(design, table, payload: float = 0.0, force: float = 0.0) -> float:
    """The gap in gap_range where the magnets alone (coil at 0 A) carry the weight with ``payload``
    [kg] and the external ``force`` [N]: the closed form of the table's plant
    (``plant_table.balance_gaps`` of its first run); NaN when there is none in gap_range."""
    from levtune.simulation.plant_table import balance_gaps

    return float(balance_gaps(table.run(0), payload, force, design.config.actuator.gap_range)[0])


def check_held(design, table, payload: float, balance: float, set_point: float, key: str) -> None:
    """ConfigError naming ``key``.mass when the loop cannot carry the payload: with a zero-current
    or zero-power loop no gap in gap_range where the magnets alone carry it; with a gap set point
    no current within drive.current_limits that carries it at the set point."""
    low, high = design.config.actuator.gap_range
    total = float(table.mass[0]) + payload
    if total <= 0:
        raise ConfigError(f"the payload {payload:g} kg leaves no mass ({total:g} kg); the mass taken off "
                          f"must be less than {float(table.mass[0]):g} kg", key=_key(key, "mass"))
    if magnets_hold(design):
        if math.isnan(balance):
            raise ConfigError(f"a payload of {payload:g} kg cannot be held: no gap in actuator.gap_range "
                              f"[{low:g}, {high:g}] m where the magnets alone carry {total:g} kg", key=_key(key, "mass"))
        return
    i_low, i_high = design.config.drive.current_limits
    currents = np.linspace(i_low, i_high, 401)
    capacity = _force_at(table, np.full_like(currents, set_point), currents)
    weight = total * table.gravity
    if not (capacity.min() <= weight <= capacity.max()):
        raise ConfigError(f"a payload of {payload:g} kg cannot be held: at the set point {set_point:g} m the "
                          f"force within drive.current_limits [{i_low:g}, {i_high:g}] A spans "
                          f"{capacity.min():.4g} to {capacity.max():.4g} N, the load is {weight:.4g} N",
                          key=_key(key, "mass"))


def _key(key: str, name: str) -> str:
    """The key of a scenario's ``name``: the option itself for one given on the command line."""
    return key if key.startswith("--") or not key else f"{key}.{name}"
