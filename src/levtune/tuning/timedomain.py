"""The time-domain goals of a tune, judged as ``levtune check`` judges them: the voltage reserve
(the holding voltage R I plus the peak of the gap step's voltage within drive.dc_link,
``pipeline.headroom``), the gap step on the nonlinear plant as run (its current within the
limits and max_step_current, nothing saturating, no end stop: ``simulation.requirements``) and
max_overshoot, max_settling_time, lift_off and max_energy on the config's
[[simulate.scenario]].

Each costs a design and a simulation of the nonlinear plant (~30 ms), so the search judges them
on its final candidates (tuning.search: the time-domain rounds), not on every candidate of the
frequency-domain search; each goal's shortfall is normalised as the frequency-domain ones are
(``tuning.judge``) and adds to the violation, so ranking stays feasibility first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from levtune.config import Config, Requirements
from levtune.errors import ConfigError, UnstableDesignError

UNSTABLE = 10.0
"""The shortfall of a candidate that cannot be designed or simulated (as tuning.judge.UNSTABLE)."""
RESERVE_FLOOR = 0.0
"""The voltage reserve no requirement may waive [-]: the holding voltage plus the step's peak
within the DC link (a negative min_voltage_reserve does not lower the goal below it)."""

TIME_DOMAIN_KEYS = ("min_voltage_reserve", "step_gap", "max_step_current", "max_overshoot", "max_settling_time",
                    "lift_off", "max_energy")
"""The time-domain goals, in the order they are reported (step_gap: the gap step's verdict where
max_step_current is not set)."""


@dataclass(frozen=True)
class TimeDomain:
    """A candidate's time-domain verdict: each judged goal's normalised shortfall (>= 0, 0 where
    it holds) and what was measured (voltage_reserve [-], step_current: peak |i| [A], overshoot
    [-], settling_time [s], energy [J], lift_off 1.0 / 0.0)."""

    shortfall: dict[str, float] = field(default_factory=dict)
    measured: dict[str, float] = field(default_factory=dict)

    @property
    def violation(self) -> float:
        return float(sum(self.shortfall.values()))

    @property
    def binding(self) -> str:
        worst = max(self.shortfall.items(), key=lambda kv: kv[1], default=("", 0.0))
        return worst[0] if worst[1] > 0 else ""


def reserve_goal(req: Requirements) -> float:
    """The voltage reserve a tune demands: min_voltage_reserve, never below RESERVE_FLOOR."""
    return max(req.min_voltage_reserve, RESERVE_FLOOR)


def _over(measured: float, limit: float) -> float:
    """(measured - limit) / limit, >= 0; UNSTABLE for a measurement that is not finite."""
    if not math.isfinite(measured):
        return UNSTABLE
    return max((measured - limit) / limit, 0.0)


MONTE_CARLO_UNITS = 200
"""Units of the Monte Carlo batch a tune measures the simulation requirements' yield on (as
``levtune simulate --monte-carlo`` runs it: the first [[simulate.scenario]], default options)."""
MONTE_CARLO_FIELDS = {"max_overshoot": "overshoot", "max_settling_time": "settling_time", "max_energy": "energy"}
"""The simulation requirements ``simulate --monte-carlo`` counts, and the metric each limits."""


@dataclass(frozen=True)
class MonteCarlo:
    """simulate --monte-carlo's verdict on a design: the share of units meeting the simulation
    requirements (passed), and per requirement the back-off: how far the min_yield quantile of
    the units' metric lies beyond the nominal design's [the metric's unit]."""

    passed: float
    backoff: dict[str, float]


def monte_carlo(config: Config, seed: int = 0) -> MonteCarlo | None:
    """The Monte Carlo batch of ``levtune simulate --monte-carlo`` (simulation.batch.run over
    [envelope]'s tolerances, the first scenario, the sensor noise on) on ``config``'s design;
    None when there is nothing for it to count (no min_yield, [envelope], scenario or simulation
    requirement among MONTE_CARLO_FIELDS)."""
    req = config.requirements or Requirements()
    scenarios = list(config.simulate.scenario) if config.simulate is not None else []
    wanted = [k for k in MONTE_CARLO_FIELDS if getattr(req, k) is not None]
    if req.min_yield is None or config.envelope is None or not scenarios or not wanted:
        return None
    import numpy as np

    from levtune.pipeline.run import design
    from levtune.simulation import batch
    from levtune.simulation.traces import Options

    d = design(config, reference_models=False)
    found = batch.run(d, scenarios[0], MONTE_CARLO_UNITS, seed, Options(), key="simulate.scenario.0",
                      requirements=req)
    nominal = batch.run(d, scenarios[0], 1, seed, Options(noise=False), key="simulate.scenario.0")
    backoff = {}
    for key in wanted:
        values = np.nan_to_num(np.asarray(getattr(found.metrics, MONTE_CARLO_FIELDS[key]), dtype=float), nan=np.inf)
        if key != "max_energy":
            values = np.where(np.asarray(found.metrics.hit_stop, dtype=bool), np.inf, values)
        ordered = np.sort(values)  # the min_yield quantile, an upper one (inf where runs failed)
        quantile = float(ordered[min(int(math.ceil(req.min_yield * ordered.size)) - 1, ordered.size - 1)]) \
            if ordered.size else math.inf
        centre = float(np.asarray(getattr(nominal.metrics, MONTE_CARLO_FIELDS[key]), dtype=float).ravel()[0])
        backoff[key] = max(quantile - centre, 0.0) if math.isfinite(quantile) else math.inf
    return MonteCarlo(float(found.passed or 0.0), backoff)


def _findings(d, req: Requirements, requirement_findings) -> list[tuple]:
    """simulation.requirements.requirement_findings of the requirements that have a scenario to
    run on: one without (max_overshoot with no set-point change) is left out of the goals, and
    left to levtune check at the end, which reports it (a gain schedule's breakpoints, tuned
    one by one, have no scenarios of their own)."""
    for _ in range(len(MONTE_CARLO_FIELDS) + 1):
        try:
            return requirement_findings(d, req)
        except ConfigError as exc:
            name = exc.key.removeprefix("requirements.")
            if name not in type(req).model_fields or getattr(req, name) in (None, False):
                raise
            req = req.model_copy(update={name: None})
    return []


def judge_time_domain(config: Config, backoff: dict[str, float] | None = None) -> TimeDomain:
    """The time-domain goals of ``config`` (module docstring) on its design as run (the design
    ``levtune check`` evaluates: pipeline.run.design without the idealised models), the limits
    of the simulation requirements lowered by ``backoff`` (MonteCarlo.backoff: so that min_yield
    of the Monte Carlo units meet the limit itself). A config the pipeline refuses, or whose
    loop is unstable as run, gets UNSTABLE under "unstable"; a requirement with nothing to be
    evaluated on is left out (``_findings``)."""
    from levtune.pipeline.headroom import design_headroom
    from levtune.pipeline.run import design
    from levtune.simulation.requirements import requirement_findings, step_current, step_shortfall

    req = config.requirements or Requirements()
    try:
        d = design(config, reference_models=False)
    except UnstableDesignError:
        return TimeDomain({"unstable": UNSTABLE})
    except ConfigError:
        return TimeDomain({"unstable": UNSTABLE})
    shortfall: dict[str, float] = {}
    measured: dict[str, float] = {}
    reserve = float(design_headroom(d, req.step_gap).reserve)
    measured["voltage_reserve"] = reserve
    goal = reserve_goal(req)
    shortfall["min_voltage_reserve"] = (max((goal - reserve) / max(abs(goal), 0.05), 0.0)
                                        if math.isfinite(reserve) else UNSTABLE)
    response = step_current(d, req.step_gap)
    measured["step_current"] = float(max(abs(response.current.min()), abs(response.current.max())))
    step_key = "max_step_current" if req.max_step_current is not None else "step_gap"
    shortfall[step_key] = step_shortfall(response, d.config, req)
    for name, _, value, required, _, relation, _, _ in _findings(d, req, requirement_findings):
        if relation == "equal":  # lift_off: it lifts off and settles, or not
            measured[name.removeprefix("max_")] = 1.0 if value else 0.0
            shortfall[name] = 0.0 if value else 1.0
        else:
            measured[name.removeprefix("max_")] = float(value)
            limit = float(required) - (backoff or {}).get(name, 0.0)
            shortfall[name] = _over(float(value), limit) if limit > 0 else UNSTABLE
    return TimeDomain(shortfall, measured)


__all__ = ["MonteCarlo", "monte_carlo", "RESERVE_FLOOR", "TIME_DOMAIN_KEYS", "TimeDomain", "judge_time_domain", "reserve_goal"]
