"""The search of ``levtune tune``: every requirement as run over the envelope as a hard goal,
one objective optimised inside.

For each offered combination of sample times: CMA-ES (Hansen, "The CMA Evolution Strategy: A
Tutorial", 2016; the ``cma`` package, ask/tell with a whole population judged as one batch by
the engine) over the unit box of the free parameters, starting at the closed-form design, then a
Nelder-Mead polish of the best (scipy). Robust over the envelope as systune does it (Apkarian,
Gahinet & Buhr, "Multi-model, multi-objective tuning of fixed-structure controllers", ECC 2014):
search on the nominal point and the envelope grid's corners, judge the result on the whole grid,
add its worst point and search again until the grid holds. Then the goals the frequency-domain
search does not see, each with rounds that search again from the best with them judged: the
time-domain ones (tuning.timedomain, on every frequency-feasible candidate of those rounds),
levtune check's tolerance corners (tuning.judge.envelope_failures) and simulate --monte-carlo's
yield of the simulation requirements (their limits backed off by the units' spread); and the
yield on fresh Monte Carlo samples. Ranking is feasibility first (violation, then objective):
requirements are never traded against the objective. When no design meets them, each
structural option is re-tuned (tuning.options). Deterministic in the seed.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from levtune.config import Config, Requirements, Tune, consistency_problems
from levtune.errors import ConfigError
from levtune.pipeline.parts import assemble
from levtune.tuning import judge as jd
from levtune.tuning.timedomain import TimeDomain, judge_time_domain, monte_carlo
from levtune.tuning.limits import DelayBound, SensitivityIntegralBound, delay_bound, sensitivity_integral_bound
from levtune.tuning.parameters import Parameter, free_parameters, point_values, sample_time_options, with_values

PENALTY = 1e4
"""Fitness offset of a candidate that misses a requirement: above every feasible objective."""


@dataclass(frozen=True)
class Candidate:
    """One design: its unit-box point and key values, and how it fares on the whole grid (or the
    nominal point): violation, objective, the binding requirement, the worst case of each figure
    and each requirement's worst shortfall (the time-domain goals' too, tuning.timedomain, whose
    shortfalls add to the violation); yield: the share of fresh Monte Carlo samples that meet
    every frequency-domain requirement (NaN without samples); measured: the time-domain figures
    (TimeDomain.measured)."""

    x: tuple[float, ...]
    values: dict[str, float]
    violation: float
    objective: float
    binding: str
    worst: dict[str, float]
    shortfall: dict[str, float]
    yield_share: float = float("nan")
    measured: dict[str, float] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return self.violation == 0.0


@dataclass(frozen=True)
class TuneRun:
    """The tune at one combination of sample times: before (the closed-form design) and after,
    the best fitness per generation (history: (generation, best feasible objective or NaN, best
    violation, the requirement binding the best candidate or '')), the candidate loops judged,
    the envelope points added to the search and the time-domain rounds run."""

    sample_times: dict[str, float]
    before: Candidate | None
    after: Candidate | None
    history: list[tuple[int, float, float, str]]
    loops: int
    added_points: int
    refused: str = ""
    time_domain_rounds: int = 0
    envelope_rounds: int = 0
    monte_carlo_rounds: int = 0


@dataclass(frozen=True)
class TuneResult:
    """Every run, the best (feasible first, then by objective), the free parameters, the
    objective's name, the bounds the physics puts on Ms (the delay's; Bode's sensitivity
    integral at the fastest offered sample time) and, where one forbids the goal, why."""

    runs: list[TuneRun]
    parameters: list[Parameter]
    objective: str
    bound: DelayBound | None
    proof: str = ""
    best: TuneRun | None = field(default=None)
    sensitivity_bound: SensitivityIntegralBound | None = None
    options: list = field(default_factory=list)
    """When no design in the bounds meets the goals: each structural option's short re-tune
    (tuning.options.OptionRun)."""

    @property
    def feasible(self) -> bool:
        return self.best is not None and self.best.after is not None and self.best.after.feasible


Progress = Callable[[int, int, float], None]
"""progress(generations done, generations planned, best feasible objective so far or NaN)."""


def tune(config: Config, seed: int = 0, progress: Progress | None = None,
         penalty: Callable[[dict[str, float]], float] | None = None) -> TuneResult:
    """Search the free parameters of ``config`` (module docstring). ``penalty(values)``: a soft
    term added to the objective of every feasible candidate ({key: value}; a gain schedule's
    smoothness between neighbouring breakpoints), never traded against a requirement."""
    settings = config.tune if config.tune is not None else Tune()
    parts = assemble(config)
    params, choices = free_parameters(config, parts)
    req = config.requirements or Requirements()
    _check_objective(config, settings.objective)
    bound = delay_bound(config, parts)
    options = sample_time_options(choices)
    bode = _sensitivity_bound(config, parts, params, options[-1])
    proof = (bound.refutes(req) if bound is not None else "") or (bode.refutes(req) if bode is not None else "")
    if proof:
        return TuneResult([], params, settings.objective, bound, proof, sensitivity_bound=bode)
    sets = jd.point_sets(config)
    planned = len(options) * settings.rounds * (settings.generations + max(5, settings.generations // 4))
    done = [0]
    runs = []
    for option in options:
        runs.append(_run(config, option, params, sets, settings, req, seed, progress, done, planned, penalty))
    ranked = [r for r in runs if r.after is not None]
    best = min(ranked, key=lambda r: (r.after.violation, r.after.objective)) if ranked else None  # type: ignore[union-attr]
    result = TuneResult(runs, params, settings.objective, bound, "", best, bode)
    if best is not None and not result.feasible:
        from levtune.tuning.options import study

        result = replace(result, options=study(config, result, seed, run_once))
    return result


def run_once(config: Config, option: dict[str, float], params: list[Parameter], settings: Tune, seed: int,
             start: dict[str, float] | None = None) -> TuneRun:
    """One tune run of ``config`` at the sample times ``option`` over ``params`` with the budget
    of ``settings`` (no progress shown), its search started at the key values ``start`` (the
    closed-form design's where not given): what tuning.options re-runs each option with."""
    req = config.requirements or Requirements()
    return _run(config, option, params, jd.point_sets(config), settings, req, seed, None, [0], 0, start=start)


def _sensitivity_bound(config: Config, parts, params: list[Parameter], fastest: dict[str, float]):
    """Bode's sensitivity-integral bound at the fastest offered sample times (the lowest bound
    of any option; the configured ones when that design is refused), a proof for every candidate
    unless a free parameter moves the plant's unstable pole (a cascade's current-loop keys)."""
    moves = parts.loop.cascade is not None and any(p.key.startswith("current_loop.") for p in params) or any(
        k.startswith("current_loop.") for k in fastest)
    try:
        loop = assemble(with_values(config, fastest)).loop if fastest else parts.loop
    except ConfigError:
        loop = parts.loop
    return sensitivity_integral_bound(loop, proof=not moves)


def _check_objective(config: Config, objective: str) -> None:
    """ConfigError naming tune.objective when the config lacks what the objective measures:
    gap_noise needs a noise sigma in [sensors]."""
    if objective != "gap_noise":
        return
    from levtune.pipeline.noise import noise_sigmas

    gap, current = noise_sigmas(config, assemble(config).op)
    if not gap and not current:
        raise ConfigError("\"gap_noise\" minimises the gap noise the measurement noise causes: give "
                          "sensors.gap.noise or sensors.current.noise", key="tune.objective")


def _corners(s: jd.PointSet, shape: tuple[int, ...]) -> np.ndarray:
    """Indices of the corner points of a grid set (its feasible ones)."""
    ends = [sorted({0, n - 1}) for n in shape]
    index = np.array([np.ravel_multi_index(c, shape) for c in itertools.product(*ends)])
    return np.intersect1d(index, s.feasible)


def _grid_shapes(config: Config) -> dict[str, tuple[int, ...]]:
    from levtune.envelope.sampling import grid_sets

    return {name: shape for name, _, _, _, shape in grid_sets(config)} if config.envelope is not None else {}


def _run(config, option, params, sets, settings, req, seed, progress, done, planned, penalty=None,
         start=None) -> TuneRun:
    base = with_values(config, option)
    # an offered combination of periods is a config of its own: the cross-section rules first
    # (a gap loop faster than its current loop has no lifted model)
    problem = next(iter(consistency_problems(base)), None)
    if problem is not None:
        return TuneRun(option, None, None, [], 0, 0, refused=f"{problem[0]}: {problem[1]}")
    try:
        assemble(base)
    except ConfigError as exc:
        return TuneRun(option, None, None, [], 0, 0, refused=f"{exc.key}: {exc.message}")
    shapes = _grid_shapes(config)
    sets = list(sets)  # an envelope round adds its own
    active = {"nominal": np.array([0])}
    for s in sets[1:]:
        active[s.name] = _corners(s, shapes[s.name])
    full = {s.name: s.feasible for s in sets}
    damping = req.min_damping is not None
    loops_judged = [0]

    objective_settings = (jd.disturbance_settings(base) if settings.objective == "disturbance_rejection"
                          else jd.ObjectiveSettings())

    def judged_configs(configs, where):
        loops_judged[0] += len(configs) * sum(len(v) for v in where.values())
        return jd.judge(base, jd.designs(configs), sets, where, settings.objective, damping, objective_settings)

    def judged(X, where, exact=False):
        values = written_values if exact else point_values
        return judged_configs([with_values(base, {**option, **values(params, x)}) for x in X], where)

    td_cache: dict[tuple[float, ...], TimeDomain] = {}
    backoff: dict[str, float] = {}

    def time_domain(x, exact=False) -> TimeDomain:
        """The time-domain verdict of the design at x (each point judged once per back-off)."""
        key = (exact, *np.round(np.asarray(x, float), 12))
        if key not in td_cache:
            values = (written_values if exact else point_values)(params, x)
            td_cache[key] = judge_time_domain(with_values(base, {**option, **values}), backoff)
        return td_cache[key]

    def fitness(X, where, with_time_domain=False):
        """(fitness, binding requirement) of each row of X: the objective where every goal
        holds, else PENALTY + the violation; with the time-domain goals, those of the
        frequency-feasible candidates (the others rank below them all, at 2 PENALTY)."""
        j = judged(X, where)
        objective = j.objective
        if penalty is not None:
            objective = objective + np.array([penalty(point_values(params, x)) for x in X])
        f = np.where(j.violation == 0.0, objective, PENALTY + j.violation)
        binding = j.binding.copy()
        if with_time_domain:
            f = np.where(j.violation == 0.0, f, PENALTY + f)
            for i in np.flatnonzero(j.violation == 0.0):
                td = time_domain(X[i])
                if td.violation > 0:
                    f[i], binding[i] = PENALTY + td.violation, td.binding
        return f, binding

    x0 = np.array([p.unit(p.start) for p in params])
    before = _with_time_domain(replace(_candidate(judged_configs([base], full), 0, x0, params),
                                       values={p.key: p.start for p in params}),  # the closed-form design
                               judge_time_domain(base))
    history: list[tuple[int, float, float, str]] = []
    x_best = x0 if not start else np.array([p.unit(min(max(start.get(p.key, p.start), p.low), p.high))
                                            for p in params])  # a re-tune from an earlier best
    added = 0
    generation = 0
    for round_ in range(settings.rounds):
        x_best, generation = _cma(fitness, x_best, active, settings, seed + round_, history, generation,
                                  progress, done, planned)
        x_best, generation = _cma(fitness, x_best, active, settings, seed + 100 + round_, history, generation,
                                  progress, done, planned, sigma=POLISH_SIGMA,
                                  generations=max(5, settings.generations // 4))
        check = judged(x_best[None, :], full)
        if check.violation[0] == 0.0 or round_ == settings.rounds - 1:
            break
        name, index = check.worst_set[0], int(check.worst_index[0])
        if name not in active or index in active[name]:
            break
        active[name] = np.append(active[name], index)
        added += 1
    rounds = env_rounds = mc_rounds = 0
    for _ in range(TIME_DOMAIN_ROUNDS + ENVELOPE_ROUNDS + MONTE_CARLO_ROUNDS):
        # the goals the frequency-domain search does not see: the time-domain ones, check's
        # envelope (tolerance corners, Monte Carlo units) and simulate --monte-carlo's yield; each
        # round searches from the best so far with the time-domain goals judged on every
        # frequency-feasible candidate
        check = judged(x_best[None, :], full)
        if check.violation[0] > 0.0:  # a round left the searched points' grid
            name, index = check.worst_set[0], int(check.worst_index[0])
            if rounds + env_rounds == 0 or name not in active or index in active[name]:
                break
            active[name] = np.append(active[name], index)
            added += 1
        elif time_domain(x_best).violation > 0.0:
            if rounds == TIME_DOMAIN_ROUNDS + mc_rounds:
                break
            rounds += 1
        else:
            tuned = with_values(base, {**option, **point_values(params, x_best)})
            failing = (jd.envelope_failures(tuned) if config.envelope is not None and env_rounds < ENVELOPE_ROUNDS
                       else [])
            if not failing:
                # simulate --monte-carlo's yield of the simulation requirements: where it falls
                # short, search again with each limit backed off by the units' spread beyond the
                # nominal design (judge_time_domain's backoff)
                mc = monte_carlo(tuned, seed) if mc_rounds < MONTE_CARLO_ROUNDS else None
                if mc is None or mc.passed >= req.min_yield:
                    break
                for k, v in mc.backoff.items():
                    backoff[k] = max(MONTE_CARLO_GROWTH * backoff.get(k, 0.0), v)
                td_cache.clear()
                mc_rounds += 1
            for failing_set, picked in failing:
                if failing_set.name not in full:
                    sets.append(failing_set)
                    full[failing_set.name] = failing_set.feasible
                active[failing_set.name] = np.union1d(active.get(failing_set.name, np.array([], dtype=int)),
                                                      picked)
            env_rounds += 1
        x_best, generation = _cma(lambda X, where: fitness(X, where, True), x_best, active, settings,
                                  seed + 200 + rounds + 10 * env_rounds + 100 * mc_rounds + added, history,
                                  generation, progress,
                                  done, planned, sigma=TIME_DOMAIN_SIGMA, generations=max(5, settings.generations // 2))
    after = _written(judged, full, params, x_best)
    backoff.clear()  # the written design is judged against the limits themselves
    td_cache.clear()
    after = _with_time_domain(after, time_domain(np.array(after.x), exact=True))
    mc_after = monte_carlo(with_values(base, {**option, **written_values(params, after.x)}), seed)
    if mc_after is not None:
        after = _with_simulated_yield(after, mc_after.passed, req.min_yield)
    samples = jd.samples_set(base, (config.envelope.seed if config.envelope else 0) + 1 + seed)
    if samples is not None and req.min_yield is not None:
        before = _with_yield(before, base, option, params, samples, req.min_yield)
        after = _with_yield(after, base, option, params, samples, req.min_yield)
    return TuneRun(option, before, after, history, loops_judged[0], added, time_domain_rounds=rounds,
                   envelope_rounds=env_rounds, monte_carlo_rounds=mc_rounds)


MONTE_CARLO_ROUNDS = 2
"""Rounds of backing the simulation requirements off by the Monte Carlo units' spread."""
MONTE_CARLO_GROWTH = 1.25
"""How much a back-off grows when the design it was found for still misses min_yield."""
ENVELOPE_ROUNDS = 3
"""Rounds of adding the tolerance corners and Monte Carlo units that levtune check's envelope
evaluation finds failing (tuning.judge.envelope_failures) and searching again."""
TIME_DOMAIN_ROUNDS = 3
"""Rounds of the search with the time-domain goals judged (each from the best so far)."""
TIME_DOMAIN_SIGMA = 0.15
"""Step size of a time-domain round, as a share of each parameter's (log) range: wider than the
polish, since the time-domain optimum may lie some way from the frequency-domain one."""


def _with_simulated_yield(c: Candidate, passed: float, min_yield: float) -> Candidate:
    """``c`` with simulate --monte-carlo's share of units meeting the simulation requirements
    (measured "monte_carlo_passed"), a goal: its shortfall below min_yield adds to the violation
    (under "min_yield_simulated")."""
    short = max(min_yield - passed, 0.0) / min_yield
    binding = c.binding if c.binding and c.violation >= short else ("min_yield_simulated" if short > 0 else c.binding)
    return replace(c, violation=c.violation + short, binding=binding,
                   shortfall={**c.shortfall, "min_yield_simulated": short},
                   measured={**c.measured, "monte_carlo_passed": passed})


def _with_time_domain(c: Candidate, td: TimeDomain) -> Candidate:
    """``c`` with its time-domain verdict: the shortfalls added to its violation (the binding
    requirement the time-domain one where that is the larger), the figures measured."""
    violation = c.violation + td.violation
    binding = c.binding if c.violation >= td.violation and c.binding else td.binding
    return replace(c, violation=violation, binding=binding if violation > 0 else "",
                   shortfall={**c.shortfall, **td.shortfall}, measured=td.measured)


WRITTEN_DIGITS = (4, 5, 6, 8, 12, 17)
"""Significant digits the tuned values are written with: the fewest that keep every requirement
the unrounded design meets (an optimum on a constraint can lose it to rounding). The design judged
last is the one with the written values, so what is written is what was analysed."""


def _rounded(params: list[Parameter], x, digits: int) -> np.ndarray:
    """x with each value rounded to ``digits`` significant digits (kept inside its bounds)."""
    out = []
    for p, u in zip(params, x):
        value = float(f"{float(p.value(u)):.{digits}g}")
        out.append(p.unit(min(max(value, p.low), p.high)))
    return np.array(out)


def written_values(params: list[Parameter], x) -> dict[str, float]:
    """The values of x (already rounded by ``_written``) as written: read back through the unit
    box's log and exp, which is exact to about 1e-15, and so printed to 12 digits."""
    return {p.key: float(f"{float(p.value(u)):.12g}") for p, u in zip(params, x)}


def _written(judged, full, params: list[Parameter], x) -> Candidate:
    """The tuned design as written: x rounded to the fewest WRITTEN_DIGITS that keep it as
    feasible as it was unrounded, judged with exactly those values."""
    exact = judged(np.asarray(x)[None, :], full)
    for digits in WRITTEN_DIGITS:
        rounded = _rounded(params, x, digits)
        j = judged(rounded[None, :], full, exact=True)
        if j.violation[0] <= exact.violation[0] or digits == WRITTEN_DIGITS[-1]:
            return _candidate(j, 0, rounded, params)
    raise AssertionError("unreachable: the last digit count is always taken")


def _candidate(j: jd.Judgement, i: int, x, params) -> Candidate:
    return Candidate(tuple(float(v) for v in x), written_values(params, x), float(j.violation[i]),
                     float(j.objective[i]), str(j.binding[i]), {k: float(v[i]) for k, v in j.worst.items()},
                     {k: float(v[i]) for k, v in j.shortfall.items()})


def _with_yield(c: Candidate, base: Config, option, params, samples: jd.PointSet, min_yield: float) -> Candidate:
    """``c`` with the share of the fresh samples at which it meets every requirement (the
    samples the actuator cannot hold count as misses), a goal: its shortfall below ``min_yield``
    (as a share of it) adds to the violation."""
    loop = jd.designs([with_values(base, {**option, **c.values})])[0]  # the values as written
    share = 0.0 if loop is None else float(jd.meets(base, loop, samples).mean())
    short = max(min_yield - share, 0.0) / min_yield
    violation = c.violation + short
    binding = c.binding if c.binding and c.violation >= short else ("min_yield" if short > 0 else c.binding)
    return replace(c, yield_share=share, violation=violation, binding=binding,
                   shortfall={**c.shortfall, "min_yield": short})


def _cma(fitness, x_start, active, settings: Tune, seed: int, history, generation, progress, done, planned,
         sigma: float = 0.3, generations: int | None = None):
    """One CMA-ES round from x_start (kept as the best so far, as the closed-form design is) on
    the points ``active``, step ``sigma`` of the unit box; returns the best point found and the
    generation count. The polish is the same with a small step: a local search whose every step
    is one batch of the engine. Nothing free (only sample times offered): nothing to search."""
    if np.size(x_start) == 0:
        return np.asarray(x_start, float), generation
    if np.size(x_start) == 1:
        return _zoom(fitness, x_start, active, settings, history, generation, progress, done, planned,
                     sigma, generations)
    cma = cma_library()
    options = {"popsize": settings.population, "seed": int(seed) + 1, "bounds": [0.0, 1.0],
               "maxiter": generations or settings.generations, "verbose": -9, "tolfun": 1e-10, "tolx": 1e-8}
    es = cma.CMAEvolutionStrategy(list(np.asarray(x_start, float)), sigma, options)
    f0, b0 = fitness(np.asarray(x_start, float)[None, :], active)
    best_x, best_f, best_b = np.asarray(x_start, float), float(f0[0]), str(b0[0])
    while not es.stop():
        X = np.clip(np.array(es.ask()), 0.0, 1.0)
        f, b = fitness(X, active)
        es.tell(list(X), list(f))
        i = int(np.argmin(f))
        if f[i] < best_f:
            best_x, best_f, best_b = X[i], float(f[i]), str(b[i])
        generation += 1
        done[0] += 1
        history.append(_history_row(generation, best_f, best_b))
        feasible_best = history[-1][1]
        if progress is not None:
            progress(done[0], planned, feasible_best)
    return best_x, generation


CMA_OPTIONAL = ("scipy.stats", "matplotlib", "matplotlib.pyplot")
"""Modules the cma package imports at load time only for what a tune does not use (scipy.stats
for its surrogate models' Kendall tau, with a fallback of its own; matplotlib for its plots),
together ~2.5 s of a 3 s import here: most of a short tune's whole-process time."""


def cma_library():
    """The cma package, imported with CMA_OPTIONAL unavailable while it loads (a None entry in
    sys.modules makes an import raise ImportError, which cma catches) where they are not
    imported yet; afterwards they import as usual (the plot of --plot, the tests' scipy)."""
    import sys
    import warnings

    if "cma" in sys.modules:
        return sys.modules["cma"]
    blocked = [name for name in CMA_OPTIONAL if name not in sys.modules]
    for name in blocked:
        sys.modules[name] = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cma.s: "Could not import matplotlib.pyplot"
            import cma
    finally:
        for name in blocked:
            if sys.modules.get(name, 0) is None:
                del sys.modules[name]
    return cma


def _zoom(fitness, x_start, active, settings: Tune, history, generation, progress, done, planned,
          sigma: float, generations: int | None):
    """The one-parameter search (CMA-ES needs two dimensions): each generation judges a population
    of evenly spaced points in one batch on an interval of half-width ``sigma`` (times 3, the
    unit box at the first round's 0.3) around the best so far, then halves the interval."""
    best_x = np.asarray(x_start, float)
    f0, b0 = fitness(best_x[None, :], active)
    best_f, best_b = float(f0[0]), str(b0[0])
    width = min(1.0, 3.0 * sigma)
    for _ in range(generations or settings.generations):
        u = np.clip(best_x[0] + np.linspace(-width, width, settings.population), 0.0, 1.0)
        f, b = fitness(u[:, None], active)
        i = int(np.argmin(f))
        if f[i] < best_f:
            best_x, best_f, best_b = np.array([u[i]]), float(f[i]), str(b[i])
        width *= 0.5
        generation += 1
        done[0] += 1
        history.append(_history_row(generation, best_f, best_b))
        feasible_best = history[-1][1]
        if progress is not None:
            progress(done[0], planned, feasible_best)
    return best_x, generation


def _history_row(generation: int, best_f: float, binding: str) -> tuple[int, float, float, str]:
    """(generation, best feasible objective or NaN, the best's violation, what binds it): the
    fitness read back (PENALTY + violation, 2 PENALTY + violation in a time-domain round for a
    candidate that misses a frequency-domain goal)."""
    if best_f < PENALTY:
        return generation, best_f, 0.0, ""
    return generation, float("nan"), float(best_f - PENALTY * (2 if best_f >= 2 * PENALTY else 1)), binding


POLISH_SIGMA = 0.05
"""Step size of the polishing round, as a share of each parameter's (log) range."""
