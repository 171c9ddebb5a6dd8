"""The config of one breakpoint of a schedule: the operating point at that gap.

Over the gap set point (``over = "gap"``) a breakpoint is the config at that set point with the
holding current there, the zero-current loop off. Over the settled gap (``over = "settled-gap"``)
it is the config under the payload that a zero-current or zero-power loop settles at that gap
with: the mass the magnets carry there, F(i, g) / g_n with the coil at 0 A (zero current) or at
the bias current (zero power), the loop kept (the envelope's payload point,
``envelope.point.perturbed_config`` without a gap set point). The settled gaps fall as the
payload grows; the payload range (envelope.payload) gives the range a count spans.
"""

from __future__ import annotations

import numpy as np

from levtune.config import Config
from levtune.config.schedule import breakpoints, span
from levtune.envelope.point import EnvelopePoint, InfeasiblePoint, balance_gap, force_model, perturbed_config
from levtune.errors import ConfigError
from levtune.plant import hybrid as plant
from levtune.plant import profile as ind


def settled(config: Config) -> bool:
    """Whether ``config.schedule`` is over the settled gap of a zero-current or zero-power loop."""
    return config.schedule is not None and config.schedule.over == "settled-gap"


def settling_current(config: Config) -> float:
    """The coil current [A] where the loop settles: 0 for a zero-current loop, the bias current
    (default 0) for a zero-power loop (``plant.operating_point``)."""
    if config.zero_power is not None:
        return float(config.actuator.bias_current or 0.0)
    return 0.0


def settled_payload(config: Config, gap) -> np.ndarray:
    """The payload [kg] (added to actuator.mass) that the magnets carry at ``gap`` [m] with the
    coil at ``settling_current``: F(i, gap) / g_n - mass, where the loop settles with it."""
    model = force_model(config)
    gap = np.asarray(gap, dtype=float)
    current = settling_current(config)
    if isinstance(model, plant.HybridCircuit):
        force = plant.hybrid_force(model, current, gap)
    else:
        force = ind.profile_force(model, gap, current)
    payload = np.asarray(force, dtype=float) / config.environment.gravity - config.actuator.mass
    return np.where(np.abs(payload) < 1e-12 * config.actuator.mass, 0.0, payload)  # no -2e-16 kg


def own_gap(config: Config) -> float:
    """Where the config's own design runs [m]: actuator.gap, or for a zero-power loop the gap
    where it settles with no payload (``plant.operating_point``)."""
    if config.zero_power is not None:
        return float(settled_gap(config, 0.0))
    return float(config.actuator.gap)


def settled_gap(config: Config, payload) -> np.ndarray:
    """The gap [m] where the loop settles with ``payload`` [kg] on (NaN: nowhere)."""
    weight = (config.actuator.mass + np.asarray(payload, dtype=float)) * config.environment.gravity
    model = force_model(config)
    current = settling_current(config)
    if isinstance(model, plant.HybridCircuit) and current != 0.0:  # no closed form off I = 0
        return np.vectorize(lambda w: float(plant.hybrid_balance_gap(model, w, current)))(weight)
    return np.asarray(balance_gap(model, weight, np.full_like(weight, current)), dtype=float)


def gap_span(config: Config) -> tuple[float, float]:
    """The range a count of breakpoints spans [m]: over "gap" ``config.schedule.span``; over the
    settled gap schedule.gap_range, else the settled gaps of envelope.payload's ends (the
    heavier payload settles at the smaller gap), else the list's ends."""
    s = config.schedule
    if not settled(config) or s is None:
        return span(config)
    if s.gap_range is not None:
        return s.gap_range
    if config.envelope is not None and config.envelope.payload is not None:
        heavy, light = settled_gap(config, [config.envelope.payload[1], config.envelope.payload[0]])
        where = "envelope.payload"
        if not (np.isfinite(heavy) and np.isfinite(light)):
            raise ConfigError(f"{list(config.envelope.payload)} kg: the magnets alone carry one of its ends at "
                              "no gap, so a zero-current loop settles nowhere there", key=where)
        return float(heavy), float(light)
    if isinstance(s.points, list):
        return s.points[0], s.points[-1]
    raise ConfigError("a count of settled gaps needs envelope.payload or schedule.gap_range", key="schedule.points")


def breakpoint_gaps(config: Config) -> tuple[float, ...]:
    """The breakpoint gaps [m]: the list, or the count spread evenly across ``gap_span``; over
    the settled gap each one checked reachable (``check_reachable``)."""
    s = config.schedule
    if not settled(config) or s is None:
        return breakpoints(config)
    if isinstance(s.points, list):
        gaps = tuple(float(g) for g in s.points)
    else:
        low, high = gap_span(config)
        gaps = tuple(float(g) for g in np.linspace(low, high, s.points))
    check_reachable(config, gaps)
    return gaps


def check_reachable(config: Config, gaps) -> None:
    """ConfigError naming schedule.points (or gap_range) where a settled gap cannot be reached: the
    magnets alone carry no load there (the mass F(0, g) / g_n not positive), or, with
    envelope.payload, the payload that settles there lies outside it."""
    s = config.schedule
    key = "schedule.points" if s is not None and isinstance(s.points, list) else "schedule.gap_range"
    total = settled_payload(config, gaps) + config.actuator.mass
    for g, mass in zip(gaps, total):
        if not (np.isfinite(mass) and mass > 0):
            raise ConfigError(f"the magnets alone carry no load at {g * 1e3:.4g} mm: no payload settles a "
                              "zero-current loop there", key=key)
    payload = config.envelope.payload if config.envelope is not None else None
    if payload is None:
        return
    low, high = (float(g) for g in settled_gap(config, [payload[1], payload[0]]))
    tol = 1e-9 * max(abs(low), abs(high))
    for g, mass in zip(gaps, total):
        if not low - tol <= g <= high + tol:
            raise ConfigError(
                f"{g * 1e3:.4g} mm is where {mass - config.actuator.mass:.4g} kg of payload settles, outside "
                f"envelope.payload [{payload[0]:g}, {payload[1]:g}] kg (settled gaps {low * 1e3:.4g} to "
                f"{high * 1e3:.4g} mm)", key=key)


def point_config(config: Config, gap: float, key: str = "schedule.points") -> Config:
    """The config of the breakpoint at ``gap`` [m] (module docstring): over the gap set point
    actuator.gap = gap, bias_current the holding current there, [zero_current] left out; over
    the settled gap the mass that settles at ``gap``, bias_current 0, [zero_current] kept;
    [schedule], [envelope] and [simulate] left out (``levtune design`` of it is that point's
    design). ConfigError naming ``key`` where the actuator cannot hold the load."""
    if settled(config):
        point = EnvelopePoint(payload=float(settled_payload(config, gap)))
    else:
        point = EnvelopePoint(gap=float(gap))
    try:
        moved = perturbed_config(config, point)
    except InfeasiblePoint as exc:
        raise ConfigError(f"the breakpoint at {gap * 1e3:.4g} mm: {exc.message}", key=key) from None
    return moved.model_copy(update={"schedule": None, "envelope": None, "simulate": None})
