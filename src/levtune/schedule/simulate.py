"""The schedule while the gap moves: the scheduled controller on the nonlinear plant (``levtune
simulate``'s engine, its Python-float path with the scheduled blocks in place of the fixed ones)
on set-point ramps across the whole range at ``[schedule] max_rate`` and on staircases of
``stair_step``, beside the fixed controllers on the same runs; and the slowness check of the
scheduling variable against the loop.

Every run starts at rest (``simulation.start``): a ramp or staircase up at the range's low end
with the coil at the holding current there, one down at the high end. Each stair is held for the
design's settling time (``simulation.linear.default_duration``).

Over the settled gap (``over = "settled-gap"``) the set point stays where the run starts and the
payload moves instead: ramped across the payload range both ways (in the time the settled gap
takes to cross its range at max_rate) and stepped across it both ways, each run from rest at
the settled gap of its first payload with the coil at 0 A, and held long enough for the
zero-current loop to settle (``settle_time``); the fixed controllers keep their zero-current loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from levtune.config import Config, Scenario, required
from levtune.envelope.point import force_model, holding_current
from levtune.pipeline.run import design as run_design
from levtune.schedule.analysis import ScheduleAnalysis
from levtune.schedule.controller import Schedule, controllers, schedule
from levtune.schedule.points import gap_span, settled, settled_payload, settling_current
from levtune.schedule.table import GainTable, gain_table
from levtune.simulation import engine, linear, metrics, plant_table, scalar, scenarios
from levtune.simulation.scenarios import Inputs

SLOW = 0.1
"""Largest rate ratio (``rate_ratio``) at which the schedule counts as slow against the loop."""
OPTIONS = engine.Options(noise=False)
"""The runs are judged without noise, as ``levtune check`` judges its scenarios."""


@dataclass(frozen=True)
class Run:
    """One run of one controller: its scenario, metrics, and for a staircase the largest
    overshoot of its stairs (relative to the stair; NaN for a ramp); for a payload run the
    carrier's largest excursion against its travel [m] (``away``: the payload's push before the
    zero-current loop moves the gap; NaN otherwise)."""

    controller: str
    inputs: Inputs
    metrics: metrics.Metrics
    stair_overshoot: float
    traces: object = None
    away: float = float("nan")

    @property
    def values(self) -> dict[str, float]:
        m = self.metrics.run(0)
        overshoot = m["overshoot"] if math.isnan(self.stair_overshoot) else self.stair_overshoot
        out = {"saturation_time": m["saturation_time"], "contacts": m["contacts"],
               "time_on_low_stop": m["time_on_low_stop"], "time_on_high_stop": m["time_on_high_stop"],
               "overshoot": overshoot, "peak_current": m["peak_current"], "settling_time": m["settling_time"]}
        if not math.isnan(self.away):
            out["away"] = self.away
        return out


def away_excursion(gap: np.ndarray, inp: Inputs) -> float:
    """The largest excursion of ``gap`` [m] from the run's start against its travel [m] (0 where
    it never moves that way); NaN for a run that is not a payload run."""
    if not inp.kind.startswith("payload") or not inp.travel:
        return float("nan")
    return float(max(0.0, float(np.max(-(gap - inp.start_gap) * math.copysign(1.0, inp.travel)))))


@dataclass(frozen=True)
class RateCheck:
    """rate [m/s]; ratio: rate * max |d ln p / dx| / min crossover (p the unstable pole sqrt(-k_x/m),
    the crossover of the frozen loops): how far the plant's time scale moves while the loop
    reacts once; slow: ratio <= SLOW; crossing [s]: the range's traverse at the rate;
    loop_time [s]: 1 / the smallest crossover."""

    rate: float
    ratio: float
    slow: bool
    crossing: float
    loop_time: float


def rate_ratio(gaps: np.ndarray, pole: np.ndarray, crossover: np.ndarray, rate: float) -> float:
    """rate * max_k |ln p_(k+1) - ln p_k| / (x_(k+1) - x_k) / min crossover [-]: the relative change
    of the unstable pole p = sqrt(-k_x/m) [rad/s] over one loop time constant 1/w_c [s] while the
    gap moves at ``rate`` [m/s] (the slowly-varying condition of gain scheduling, Shamma and
    Athans 1992: the scheduling variable slow against the loop's dynamics)."""
    order = np.argsort(gaps)
    x, ln_p = gaps[order], np.log(pole[order])
    slope = np.max(np.abs(np.diff(ln_p) / np.diff(x)))
    return float(rate * slope / np.nanmin(crossover))


def rate_check(analysis: ScheduleAnalysis, rate: float) -> RateCheck:
    f = analysis.frozen
    pole = np.sqrt(-f.ops.plant.k_x / f.ops.plant.mass)
    ratio = rate_ratio(f.gap, pole, f.figures.crossover, rate)
    low, high = float(f.gap.min()), float(f.gap.max())
    return RateCheck(rate, ratio, ratio <= SLOW, (high - low) / rate, 1.0 / float(np.nanmin(f.figures.crossover)))


def base_config(config: Config) -> Config:
    """The config without [schedule] and [zero_current]: the fixed design at its own gap (over
    the settled gap with its zero-current loop, which the schedule keeps)."""
    if settled(config):
        return config.model_copy(update={"schedule": None})
    return config.model_copy(update={"schedule": None, "zero_current": None})


ZERO_CURRENT_SETTLING = 5.0
"""Time constants of the zero-current loop a payload run is held for after its event [-]."""


def zero_current_time_constant(table: GainTable) -> float:
    """The slow loop's time constant over the breakpoints [s], the default filter_tau over the
    settled gap: the zero-current loop's slowest, 1 / |K_r k_x / k_i|
    (``synthesis.zero_current.zero_current_pole``), or a zero-power loop's tau_z (its CDM
    equivalent time constant, zero_power.tau)."""
    zp = [p.parts.zp.tau for p in table.points if p.parts.zp is not None]
    if zp:
        return float(max(zp))
    poles = [abs(p.parts.zc.pole_estimate) for p in table.points if p.parts.zc is not None]
    if not poles:
        raise ValueError("a settled-gap schedule without a zero-current or zero-power loop")
    return 1.0 / min(poles)


def filter_tau(config: Config, table: GainTable) -> float | None:
    """The measured gap's filter time constant [s]: schedule.filter_tau, over the settled gap by
    default the zero-current loop's slowest time constant (``zero_current_time_constant``)."""
    s = required(config.schedule, "schedule")
    if s.filter_tau is not None or not settled(config):
        return s.filter_tau
    return zero_current_time_constant(table)


def settle_time(design, table: GainTable) -> float:
    """How long a payload run is held after its event [s]: the gap loop's settling time or
    ZERO_CURRENT_SETTLING time constants of the zero-current loop, the longer."""
    return max(linear.default_duration(design), ZERO_CURRENT_SETTLING * zero_current_time_constant(table))


def payload_inputs(design, config: Config, start: float, end: float, duration: float, settle: float,
                   lead: float) -> Inputs:
    """The payload ramped from what settles at ``start`` [m] to what settles at ``end`` [m] over
    ``duration`` [s] after ``lead`` [s] at rest, then ``settle`` [s]; the set point held at
    ``start``, the run from rest there with the coil at the settling current (0 A)."""
    dt = linear.fast_dt(design)
    samples = int(math.ceil((lead + duration + settle) / dt))
    t = np.arange(samples) * dt
    first, last = (float(v) for v in settled_payload(config, [start, end]))
    payload = first + np.clip((t - lead) / duration, 0.0, 1.0) * (last - first)
    name = (f"payload {first:.3g} -> {last:.3g} kg ramp in {duration * 1e3:.3g} ms (settled {start * 1e3:.4g} -> "
            f"{end * 1e3:.4g} mm)")
    return _payload_run(design, config, name, "payload ramp", payload, start, end, lead, lead + duration)


def payload_stairs(design, config: Config, start: float, end: float, step: float, hold: float,
                   lead: float) -> tuple[Inputs, list]:
    """Payload stairs, each the payload that moves the settled gap by ``step`` [m], from what
    settles at ``start`` to what settles at ``end``, the first after ``lead`` [s] at rest, each
    held ``hold`` [s]; (inputs, [(sample, settled gap, travel) of each stair])."""
    dt = linear.fast_dt(design)
    count = max(int(round(abs(end - start) / step)), 1)
    signed = (end - start) / count
    first_at, per = int(math.ceil(lead / dt)), int(math.ceil(hold / dt))
    samples = first_at + per * count
    gaps = start + signed * np.arange(count + 1)
    loads = settled_payload(config, gaps)
    payload = np.full(samples, float(loads[0]))
    stairs = []
    for j in range(1, count + 1):
        begin = first_at + (j - 1) * per
        payload[begin:] = loads[j]
        stairs.append((begin, float(gaps[j]), signed))
    name = (f"payload {loads[0]:.3g} -> {loads[-1]:.3g} kg stairs of {abs(signed) * 1e6:.3g} um settled gap "
            f"(settled {start * 1e3:.4g} -> {end * 1e3:.4g} mm)")
    last = first_at + (count - 1) * per
    return _payload_run(design, config, name, "payload staircase", payload, start, end, lead, last * dt), stairs


def _payload_run(design, config: Config, name: str, kind: str, payload: np.ndarray, start: float, end: float,
                 event: float, settle_from: float) -> Inputs:
    n = payload.size
    low, high = config.actuator.gap_range
    return Inputs(name=name, kind=kind, dt=linear.fast_dt(design), gap_ref=np.full(n, start), payload=payload,
                  force=np.zeros(n), start_gap=float(start), start_current=settling_current(config), event=event,
                  settle_from=settle_from, target=float(end), travel=float(end - start),
                  stops=(float(low), float(high)))


def settled_scenario_set(config: Config, design, table: GainTable) -> list[tuple[Inputs, list | None]]:
    """Over the settled gap: the payload ramped across its range both ways (the settled gap at
    max_rate) and in stairs that move the settled gap by stair_step, both ways."""
    s = required(config.schedule, "schedule")
    low, high = gap_span(config)
    settle = settle_time(design, table)
    lead = linear.default_duration(design) / 4
    ramp = (high - low) / s.max_rate
    out: list[tuple[Inputs, list | None]] = [(payload_inputs(design, config, a, b, ramp, settle, lead), None)
                                             for a, b in ((high, low), (low, high))]
    for a, b in ((high, low), (low, high)):
        inp, stairs = payload_stairs(design, config, a, b, s.stair_step, settle, lead)
        out.append((inp, stairs))
    return out


def at_rest(config: Config, gap: float) -> float:
    """The holding current at ``gap`` [A]."""
    weight = config.actuator.mass * config.environment.gravity
    return float(holding_current(force_model(config), weight, gap))


def ramp_inputs(design, config: Config, start: float, end: float, rate: float, settle: float) -> Inputs:
    """A set-point ramp start -> end [m] at ``rate`` [m/s] from rest at ``start``, then ``settle`` [s]."""
    dt = linear.fast_dt(design)
    travel = end - start
    t_ramp = abs(travel) / rate
    samples = int(math.ceil((t_ramp + settle) / dt))
    t = np.arange(samples) * dt
    gap_ref = start + math.copysign(1.0, travel) * np.clip(t * rate, 0.0, abs(travel))
    name = f"ramp {start * 1e3:.4g} -> {end * 1e3:.4g} mm at {rate * 1e3:.3g} mm/s"
    return _inputs(design, config, name, "ramp", gap_ref, start, 0.0, t_ramp, end, travel)


def staircase_inputs(design, config: Config, start: float, end: float, step: float, hold: float) -> tuple[Inputs, list]:
    """Set-point stairs of ``step`` [m] from rest at ``start`` to ``end``, each held ``hold`` [s]
    (the first after ``hold`` at rest); (inputs, [(sample, target, travel) of each stair])."""
    dt = linear.fast_dt(design)
    count = max(int(round(abs(end - start) / step)), 1)
    signed = (end - start) / count
    per = int(math.ceil(hold / dt))
    samples = per * (count + 1)
    gap_ref = np.full(samples, start)
    stairs = []
    for j in range(1, count + 1):
        gap_ref[j * per:] = start + j * signed
        stairs.append((j * per, start + j * signed, signed))
    name = f"staircase {start * 1e3:.4g} -> {end * 1e3:.4g} mm in {abs(signed) * 1e6:.3g} um"
    inp = _inputs(design, config, name, "staircase", gap_ref, start, per * dt, samples * dt - per * dt, end,
                  end - start)
    return inp, stairs


def _inputs(design, config, name, kind, gap_ref, start, event, settle_from, target, travel) -> Inputs:
    n = gap_ref.size
    low, high = config.actuator.gap_range
    return Inputs(name=name, kind=kind, dt=linear.fast_dt(design), gap_ref=gap_ref, payload=np.zeros(n),
                  force=np.zeros(n), start_gap=float(start), start_current=at_rest(config, start), event=event,
                  settle_from=settle_from, target=float(target), travel=float(travel), stops=(float(low), float(high)))


def stair_overshoot(gap: np.ndarray, stairs: list, samples: int) -> float:
    """The largest overshoot of a staircase's stairs: per stair (sample, target, travel) the
    largest excursion beyond its target in the direction of travel until the next stair,
    relative to |travel| [-]."""
    worst = 0.0
    bounds = [s for s, _, _ in stairs[1:]] + [samples]
    for (begin, target, travel), end in zip(stairs, bounds):
        seg = gap[begin:end]
        beyond = (seg.max() - target) if travel > 0 else (target - seg.min())
        worst = max(worst, float(beyond) / abs(travel))
    return worst


def scheduled_run(sched: Schedule, design, table, inp: Inputs, options=OPTIONS, progress=None):
    """Traces of the scheduled controller on ``inp`` (the Python-float path of the engine),
    at rest at the run's start (``controller.controllers``)."""
    resistance = float(table.resistance[0])
    ctrl = controllers(sched, inp.start_gap, inp.start_current, resistance)
    return scalar.simulate(design, table, inp, options, scheduled=ctrl, progress=progress)


def fixed_run(design, table, inp: Inputs, options=OPTIONS):
    """Traces of ``design``'s own controllers on ``inp``. A zero-power loop's payload run starts
    from rest at a settled gap away from the design's: its current integral held where the
    voltage holds the coil at rest (``simulation.start`` leaves it empty for a lift-off), as
    the scheduled controller starts, in the Python-float path."""
    if design.loop_parts.kind != "zero-power" or not inp.kind.startswith("payload"):
        return engine.simulate(design, table, inp, options)
    from levtune.firmware import controllers as exported
    from levtune.firmware.reference import Controller
    from levtune.simulation.start import Start, at_rest_states, start

    begin = start(design, inp)
    op = design.operating_point
    blocks = exported.blocks(design)
    block = blocks["state_feedback"]
    args = {"gap_meas": inp.start_gap, "i_meas": inp.start_current, "gap_ref": inp.start_gap}
    signals = np.array([args[g.plus] - (args[g.minus] if g.minus is not None else g.offset) for g in block.signals])
    x = at_rest_states(block, signals, {"v": op.resistance * (inp.start_current - op.bias_current)})
    states = dict(begin.states, state_feedback=(np.asarray(x, dtype=float) + 0.0).astype(np.float32))
    ctrl = {name: Controller(b) for name, b in blocks.items()}
    for name, c in ctrl.items():
        c.reset(states[name])
    return scalar.simulate(design, table, inp, options, scheduled=(ctrl, Start(states, begin.command, begin.voltage)))


@dataclass(frozen=True)
class Motion:
    """The runs: per scenario name, per controller ("scheduled", "fixed <gap>" of the config's
    design, "fixed <gap>" of the best single breakpoint design) its Run; the rate check; and which breakpoint is the best fixed."""

    runs: dict[str, dict[str, Run]]
    rate: RateCheck
    best_fixed_gap: float


def scenario_set(config: Config, design) -> list[tuple[Inputs, list | None]]:
    """The ramps across the range both ways at max_rate and the staircases both ways."""
    s = required(config.schedule, "schedule")
    low, high = gap_span(config)
    settle = linear.default_duration(design)
    out: list[tuple[Inputs, list | None]] = [
        (ramp_inputs(design, config, high, low, s.max_rate, settle), None),
        (ramp_inputs(design, config, low, high, s.max_rate, settle), None)]
    for a, b in ((low, high), (high, low)):
        inp, stairs = staircase_inputs(design, config, a, b, s.stair_step, settle)
        out.append((inp, stairs))
    return out


def motion(analysis: ScheduleAnalysis, keep_traces: bool = False) -> Motion:
    """Every scenario of ``scenario_set`` with the scheduled controller and the two fixed ones."""
    config = analysis.config
    s = required(config.schedule, "schedule")
    sched = scheduled_controller(config, analysis.table)
    base = run_design(base_config(config), reference_models=False, allow_unstable=True)
    best = run_design(analysis.table.points[analysis.best_fixed_index].config, reference_models=False,
                      allow_unstable=True)
    table = plant_table.design_table(base)
    runs: dict[str, dict[str, Run]] = {}
    nominal, best_at = f"fixed {analysis.nominal.designed_at * 1e3:.4g} mm", f"fixed {analysis.best_fixed.designed_at * 1e3:.4g} mm"
    runs_on = settled_scenario_set(config, base, analysis.table) if settled(config) else scenario_set(config, base)
    for inp, stairs in runs_on:
        row = {}
        for name, traces in (("scheduled", scheduled_run(sched, base, table, inp)),
                             (nominal, fixed_run(base, table, inp)),
                             (best_at, fixed_run(best, table, inp))):
            over = stair_overshoot(traces.gap[0], stairs, inp.samples) if stairs else float("nan")
            row[name] = Run(name, inp, metrics.measure(traces, inp), over, traces if keep_traces else None,
                            away_excursion(traces.gap[0], inp))
        runs[inp.name] = row
    return Motion(runs, rate_check(analysis, s.max_rate), analysis.best_fixed.designed_at)


def scheduled_controller(config: Config, table: GainTable | None = None) -> Schedule:
    """The scheduled controller of ``config.schedule`` (its gain table designed unless given)."""
    s = required(config.schedule, "schedule")
    table = table if table is not None else gain_table(config)
    return schedule(table, s.interpolation, s.variable, filter_tau(config, table), trims_scheduled(config))


def trims_scheduled(config: Config) -> bool:
    """Whether the trims are scheduled with the gains: schedule.trim, but never for a zero-power
    loop. Its block reads the gap itself (no error to a set point), so each breakpoint's rest
    trim is about -k1 (g_k - x0); scheduled on the filtered measured gap it cancels the gap
    feedback below 1 / filter_tau, which the frozen analysis does not see (measured on the
    thesis rig: a payload that moves the settled gap by 1 um then swings it by about 4 um). Held
    at the table's reference, the current integral takes the difference up instead."""
    s = required(config.schedule, "schedule")
    return bool(s.trim) and not (settled(config) and config.zero_power is not None)


def scenario_run(config: Config, analysis: ScheduleAnalysis, scenario: Scenario, key: str):
    """(inputs, metrics) of one [[simulate.scenario]] with the scheduled controller, sampled as
    ``levtune simulate`` samples it for the config's own design (``scenarios.inputs``)."""
    sched = scheduled_controller(config, analysis.table)
    base = run_design(base_config(config), reference_models=False, allow_unstable=True)
    table = plant_table.design_table(base)
    inp = scenarios.inputs(base, table, scenario, key)
    return inp, metrics.measure(scheduled_run(sched, base, table, inp), inp)
