"""What each structural change would give when no design within the bounds meets the goals: the
tune run again, on a short budget, with each change that applies to the config:

- a faster gap sample time: half the one tuned (the gap loop's or the zero-power loop's; a
  cascade's current loop halved too where it would otherwise not run a whole number of samples
  per gap sample; the design pipeline refuses a period the sensorless estimate cannot run at,
  and the option says so);
- the observer: a Luenberger [observer] where the config has none, tau_O = 0.4 tau of a CDM
  gap loop (thesis 001's rule, Eq. 4.21) or 0.4 / the gap-loop crossover of the closed-form
  design otherwise (the oscillator PID's derivative then reads the observer's velocity, so it
  acts on the measurement);
- a shorter derivative filter: the oscillator PID's N twice as high (T_f = T_V / N halved), its
  upper bound doubled where N is free;
- bounds twice as wide: every free parameter's range widened by a factor 2 at both ends (as far
  as the key itself accepts).

Each re-tune starts from the tune's best compromise (where its keys are free), so an option that
only widens the search space does at least as well; each is reported by its binding requirement,
violation and objective (tuning.search.TuneRun).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from levtune.config import Config, Tune
from levtune.errors import ConfigError
from levtune.pipeline.parts import assemble
from levtune.tuning.parameters import Parameter, read_value, free_parameters, with_values

OPTION_GENERATIONS = 4
"""The short budget: a quarter of the tune's generations per round (at least 5), in this many
fewer rounds than the tune (at least 1)."""
OBSERVER_SHARE = 0.4
"""tau_O / tau of the observer option (thesis 001 Eq. 4.21: tau_O <= 0.4 tau)."""
WIDER = 2.0
"""The factor the bounds option widens each range by at both ends."""


@dataclass(frozen=True)
class OptionRun:
    """One structural option: its name, the change made (for people), the tune's best run with
    it (None where the change cannot be made: ``refused`` says why)."""

    name: str
    change: str
    run: object | None
    refused: str = ""


def _gap_key(config: Config) -> str:
    return "gap_loop.sample_time" if config.gap_loop is not None else "zero_power.sample_time"


def faster_sample_time(config: Config, sample_times: dict[str, float]):
    """(change, config) with half the gap-loop period tuned (``sample_times``: the best run's);
    a cascade's current loop keeps a whole number of its samples per gap sample, halving its
    period too where that number is odd."""
    key = _gap_key(config)
    section = getattr(config, key.split(".")[0])
    period = sample_times.get(key, section.sample_time) / 2.0
    values = {**sample_times, key: period}
    change = f"{key} = {period * 1e3:g} ms"
    current = config.current_loop
    if current is not None and current.sample_time is not None and config.gap_loop is not None:
        inner = sample_times.get("current_loop.sample_time", current.sample_time)
        if round(2.0 * period / inner) % 2:
            values["current_loop.sample_time"] = inner / 2.0
            change += f", current_loop.sample_time = {inner * 1e3 / 2.0:g} ms"
    return change, with_values(config, values)


def with_observer(config: Config):
    """(change, config) with a Luenberger observer (module docstring), or a ConfigError why not."""
    if config.observer is not None:
        raise ConfigError("the config has an [observer] already", key="observer")
    from levtune.config.loops import Observer

    gap = config.gap_loop
    cdm_tau = getattr(gap, "tau", None)
    if cdm_tau:
        tau = OBSERVER_SHARE * float(cdm_tau)
    else:
        from levtune.pipeline.run import design

        crossover = design(config, reference_models=False, allow_unstable=True).closed_loop.crossover
        if not math.isfinite(crossover) or crossover <= 0.0:
            raise ConfigError("the loop as run has no gain crossover to place the observer's time "
                              "constant by; give [observer] tau in the config", key="observer.tau")
        tau = OBSERVER_SHARE / crossover
    update: dict = {"observer": Observer(tau=tau)}
    if gap is not None and gap.method == "oscillator-pid":
        update["gap_loop"] = gap.model_copy(update={"derivative_on": "measurement"})
    return f"[observer] tau = {tau * 1e3:.3g} ms", config.model_copy(update=update)


def shorter_filter(config: Config, params: list[Parameter]):
    """(change, config, params) with the oscillator PID's N doubled, or a ConfigError why not."""
    gap = config.gap_loop
    if gap is None or gap.method != "oscillator-pid":
        raise ConfigError("this gap loop has no derivative filter key (gap_loop.derivative_filter_n: "
                          "oscillator-pid)", key="gap_loop.derivative_filter_n")
    key = "gap_loop.derivative_filter_n"
    free = [p for p in params if p.key == key]
    if free:
        p = free[0]
        high = read_value(config, key, p.high * 2.0, f"tune.bounds.{key}")
        wider = [Parameter(q.key, q.low, high, q.start) if q.key == key else q for q in params]
        return f"{key} up to {high:.4g} (was {p.high:.4g})", config, wider
    n = read_value(config, key, float(gap.derivative_filter_n) * 2.0, key)
    return f"{key} = {n:.4g} (was {gap.derivative_filter_n:g})", with_values(config, {key: n}), None


def wider_bounds(config: Config, params: list[Parameter]) -> tuple[str, list[Parameter]]:
    """(change, params) with each range WIDER times wider at both ends, each end kept where the
    key refuses the wider value."""
    out = []
    for p in params:
        ends = []
        for value, fallback in ((p.low / WIDER, p.low), (p.high * WIDER, p.high)):
            try:
                ends.append(read_value(config, p.key, value, f"tune.bounds.{p.key}"))
            except ConfigError:
                ends.append(fallback)
        out.append(Parameter(p.key, ends[0], ends[1], p.start))
    return f"every range x{WIDER:g} at both ends", out


def study(config: Config, result, seed: int, run_once) -> list[OptionRun]:
    """Each structural option's short re-tune (module docstring) for the infeasible ``result``
    (tuning.search.TuneResult) by ``run_once`` (tuning.search.run_once, passed in: the search
    calls this module)."""
    settings = config.tune if config.tune is not None else Tune()
    short = settings.model_copy(update={"generations": max(5, settings.generations // OPTION_GENERATIONS),
                                        "rounds": max(1, settings.rounds - 1)})
    best = result.best
    out: list[OptionRun] = []

    def attempt(name: str, make) -> None:
        try:
            change, c, params = make()
            assemble(c)
            if params is None:
                params, _ = free_parameters(c, assemble(c))
            out.append(OptionRun(name, change, run_once(c, {}, params, short, seed, start=best.after.values)))
        except ConfigError as exc:
            out.append(OptionRun(name, "", None, f"{exc.key}: {exc.message}" if exc.key else exc.message))

    attempt("faster gap sample time", lambda: (*faster_sample_time(config, best.sample_times), None))
    attempt("observer", lambda: (*with_observer(with_values(config, best.sample_times)), None))
    attempt("shorter derivative filter", lambda: shorter_filter(with_values(config, best.sample_times),
                                                                result.parameters))

    def widened():
        change, params = wider_bounds(config, result.parameters)
        return change, with_values(config, best.sample_times), params

    attempt("bounds x2", widened)
    return out


__all__ = ["OptionRun", "study"]
