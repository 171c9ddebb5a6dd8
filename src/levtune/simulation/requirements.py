"""The time-domain requirements on the nonlinear plant as run: the gap step of
``requirements.step_gap`` (its current within drive.current_limits and max_step_current, no
voltage or current-command saturation, no end-stop contact) and max_overshoot,
max_settling_time, lift_off and max_energy on the config's [[simulate.scenario]]. One
evaluation for ``levtune check`` (its findings) and ``levtune tune`` (their shortfalls as goals
of the search, tuning.timedomain).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from levtune.errors import ConfigError


@dataclass(frozen=True)
class StepCurrent:
    """A simulated gap step, one entry per fast sample of ``dt`` [s] (``levtune check``'s step
    check): the coil current [A], the current command [A] (NaN for the voltage-output loops), the
    voltage command [V] and whether the carrier is on an end stop."""

    current: Any
    i_ref: Any
    voltage: Any
    contact: Any
    dt: float


def step_current(design, step_gap: float, run=None) -> StepCurrent:
    """The gap step of ``requirements.step_gap`` (default 0.1 mm) on the nonlinear plant as run
    (simulation.engine without noise, the default duration of simulation.linear, a release from
    equilibrium for zero power); run(table, inputs) -> traces: how it is run (default the
    design's own controllers, engine.simulate; a gain schedule passes its own)."""
    from levtune.config import Scenario
    from levtune.simulation import engine, plant_table, scenarios

    table = plant_table.design_table(design)
    inp = scenarios.inputs(design, table, Scenario(kind="step", step=step_gap), "requirements.step_gap")
    traces = (run(table, inp) if run is not None
              else engine.simulate(design, table, inp, engine.Options(noise=False)))
    return StepCurrent(traces.current[0], traces.command[0], traces.voltage[0], traces.contact[0], traces.dt)


def step_limits(config, req) -> tuple[float, float]:
    """The current range [A] the gap step must stay within: drive.current_limits, narrowed to
    +-max_step_current where that is set."""
    low, high = config.drive.current_limits
    if req.max_step_current is not None:
        low, high = max(low, -req.max_step_current), min(high, req.max_step_current)
    return float(low), float(high)


def step_events(response: StepCurrent, config) -> list[tuple[str, np.ndarray]]:
    """Where the step leaves the analysed loop, as (what, the samples where it holds): the
    voltage command at +-drive.dc_link, the current command at drive.current_limits (NaN
    commands, of the voltage-output loops, read as mid-range), the carrier on an end stop."""
    from levtune.engineering import eng

    clamp_low, clamp_high = config.drive.current_limits
    tol = 1e-6 * max(abs(clamp_low), abs(clamp_high))
    dc_link = config.drive.dc_link
    command = np.where(np.isfinite(response.i_ref), response.i_ref, 0.5 * (clamp_low + clamp_high))
    return [
        (f"the coil voltage reached ±drive.dc_link ({eng(dc_link, 'V', 3)})",
         np.abs(response.voltage) >= dc_link * (1 - 1e-6)),
        ("the current reference hit drive.current_limits (saturated)",
         (command >= clamp_high - tol) | (command <= clamp_low + tol)),
        ("the carrier touched an end stop of actuator.gap_range", np.asarray(response.contact, dtype=bool)),
    ]


def step_shortfall(response: StepCurrent, config, req) -> float:
    """The step's normalised shortfall (0 when it passes ``levtune check``'s gap step): the
    current's excess over ``step_limits`` as a share of the range's half-width, plus the share
    of the run spent saturated or on a stop (each event at least 0.1, so that any one fails)."""
    low, high = step_limits(config, req)
    half = max(0.5 * (high - low), 1e-12)
    excess = max(low - float(response.current.min()), float(response.current.max()) - high, 0.0) / half
    events = sum(0.1 + float(held.mean()) for _, held in step_events(response, config) if held.any())
    return excess + events if np.isfinite(excess) else 10.0


REQUIREMENTS = ("max_overshoot", "max_settling_time", "lift_off", "max_energy")
"""The simulation requirements of [requirements]."""


def requirement_findings(design, req, run=None) -> list[tuple]:
    """Each simulation requirement ``req`` (config.Requirements) sets, evaluated on the config's
    [[simulate.scenario]] (lift_off on a lift-off scenario, the config's or the default one), as
    (name, label, measured, required, unit, relation, measured text, required text); the worst
    scenario decides. ConfigError (naming the requirement) when there is nothing to evaluate.
    run(key, scenario) -> (inputs, metrics): how a scenario is run (default: the design's own
    controllers, engine.simulate without noise; a gain schedule passes its own)."""
    from levtune.config import Scenario
    from levtune.engineering import eng
    from levtune.simulation import engine, metrics, plant_table, scenarios

    wanted = [name for name in REQUIREMENTS if getattr(req, name) not in (None, False)]
    if not wanted:
        return []
    config = design.config
    given = list(config.simulate.scenario) if config.simulate is not None else []
    table = plant_table.design_table(design)
    keyed = [(f"simulate.scenario.{n}", s) for n, s in enumerate(given)]
    if req.lift_off and not any(s.kind == "lift-off" for s in given):
        keyed.append(("requirements.lift_off", Scenario(kind="lift-off")))
    measured = []
    for key, scenario in keyed:
        if run is not None:
            inp, measure = run(key, scenario)
            measured.append((key, scenario, inp, measure))
            continue
        inp = scenarios.inputs(design, table, scenario, key)
        traces = engine.simulate(design, table, inp, engine.Options(noise=False))
        measured.append((key, scenario, inp, metrics.measure(traces, inp)))
    out = []
    for name in wanted:
        pool = [(k, s, i, m) for k, s, i, m in measured if name != "lift_off" or s.kind == "lift-off"]
        if name == "max_overshoot":
            pool = [p for p in pool if p[2].travel]
        if not pool:
            raise ConfigError(f"needs a [[simulate.scenario]] to evaluate it on (a set-point change for "
                              f"{name})" if name == "max_overshoot" else "needs a [[simulate.scenario]] to "
                              "evaluate it on", key=f"requirements.{name}")
        out.append(_finding(name, req, pool, eng))
    return out


def _finding(name, req, pool, eng):
    import math

    def worst(field, default=math.inf):
        """(value, label, key, hit a stop) of the worst scenario; one that hit an end stop is the
        worst (its overshoot and settling time are invalid, metrics.ON_STOP_INVALID)."""
        values = [(float(getattr(m, field)[0]), s.label, k, field in m.invalid(0)) for k, s, _, m in pool]
        return max(values, key=lambda v: math.inf if v[3] else (default if math.isnan(v[0]) else v[0]))

    if name == "max_overshoot":
        value, label, _, on_stop = worst("overshoot")
        text = (f"overshoot at least {_percent(value)} ({label}: the carrier hit an end stop, which caps it)"
                if on_stop else f"overshoot {_percent(value)} ({label}, nonlinear plant as run)")
        return (name, "overshoot", math.inf if on_stop else value, req.max_overshoot, "", "<=", text,
                _percent(req.max_overshoot))
    if name == "max_settling_time":
        value, label, _, on_stop = worst("settling_time")
        value = math.inf if math.isnan(value) or on_stop else value
        text = (f"2 % settling time invalid ({label}: the carrier hit an end stop)" if on_stop
                else f"2 % settling time {eng(value, 's')} ({label})")
        return (name, "settling time", value, req.max_settling_time, "s", "<=", text, eng(req.max_settling_time, "s"))
    if name == "max_energy":
        value, label, _, _ = worst("energy")
        return (name, "energy", value, req.max_energy, "J", "<=", f"energy drawn {eng(value, 'J')} ({label})",
                eng(req.max_energy, "J"))
    # lift_off: every lift-off reaches the set point within max_settling_time (default: its run)
    # and touches no end stop once it has settled
    failures = []
    for _, s, inp, m in pool:
        settle = float(m.settling_time[0])
        limit = req.max_settling_time if req.max_settling_time is not None else inp.duration - inp.settle_from
        last = float(m.last_contact[0])
        if math.isnan(settle) or settle > limit:
            failures.append(f"{s.label}: not settled within {eng(limit, 's')}")
        elif not math.isnan(last) and last > inp.settle_from + settle:
            failures.append(f"{s.label}: on an end stop at {eng(last, 's')}, after settling")
    ok = not failures
    text = "lifts off and settles at the set point" if ok else "; ".join(failures)
    return (name, "lift-off", ok, True, "", "equal", text, "true")


def _percent(value) -> str:
    import math

    return "n/a" if math.isnan(value) else f"{100 * value:.3g} %"
