"""A population of candidate designs judged as run, at once: every candidate's loop at every
point of the point sets (the nominal point, envelope grid points, Monte Carlo samples) in one
batch of the engine (``loop.batch``: candidates x plants), each requirement's shortfall there,
and the objective's worst case.

Requirements are hard goals, never weights: a candidate's violation is the largest sum of
normalised shortfalls at any of its points (0: every requirement holds everywhere), its
objective the worst case over the points. The search ranks by violation first, then by objective.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.config import Config, Requirements
from levtune.envelope.points import OperatingPoints, Points, operating_points
from levtune.envelope.run import controller_for
from levtune.envelope.sampling import grid_sets
from levtune.errors import ConfigError
from levtune.loop import batch
from levtune.loop.assembly import LoopParts
from levtune.loop.cascade import current_loop_bandwidths
from levtune.loop.characteristic import LoopPolynomials
from levtune.loop.figures import ISO_14839_ZONES, BatchAnalysis, analyse_batch
from levtune.pipeline.parts import assemble

UNSTABLE = 10.0
"""The violation of a point where the loop is unstable as run (larger than any shortfall sum of
a stable loop worth ranking)."""
NO_DESIGN = 100.0
"""The violation of a candidate the design pipeline refuses (no design at these values)."""
DEFAULT_SEPARATION = 2.0
"""Current-loop closed-loop bandwidth over the gap loop's crossover that a tune always demands
when [requirements] sets no min_bandwidth_separation [-]: the cascade's inner loop faster than
the outer one's crossover, or the current command is not what the gap loop assumed."""

REQUIREMENT_KEYS = ("unstable", "min_phase_margin", "min_gain_margin_lower", "min_gain_margin_upper",
                    "min_delay_margin", "max_peak_sensitivity", "max_peak_sensitivity_iso", "max_iso14839_zone", "min_disk_margin",
                    "min_damping", "min_bandwidth_separation", "max_gap_noise", "max_current_noise")
"""The goals a tune judges, in the order shortfalls are reported."""


@dataclass(frozen=True)
class PointSet:
    """Points of the envelope (or the nominal point alone: ``points`` None) with their operating
    points found once (they do not depend on the controller) and the feasible ones' indices."""

    name: str
    points: Points | None
    ops: OperatingPoints | None

    @property
    def feasible(self) -> np.ndarray:
        return np.array([0]) if self.ops is None else np.flatnonzero(self.ops.feasible)


def point_sets(config: Config) -> list[PointSet]:
    """The nominal point, and each grid of [envelope] (``envelope.sampling.grid_sets``)."""
    sets = [PointSet("nominal", None, None)]
    if config.envelope is not None:
        for name, _, _, points, _ in grid_sets(config):
            sets.append(PointSet(name, points, operating_points(config, points)))
    return sets


def samples_set(config: Config, seed: int) -> PointSet | None:
    """Fresh Monte Carlo samples of [envelope] (its sampler with seed ``seed``), None without."""
    from levtune.envelope.sampling import sample_set

    if config.envelope is None or config.envelope.samples == 0:
        return None
    fresh = config.model_copy(update={"envelope": config.envelope.model_copy(update={"seed": seed})})
    points = sample_set(fresh)
    assert points is not None
    return PointSet("samples", points, operating_points(fresh, points))


@dataclass(frozen=True)
class Judgement:
    """Per candidate (arrays (P,)): violation (0: every goal met at every judged point),
    objective (smaller is better), the requirement that binds where the violation is largest
    ('' when none), that point (set name, index into the set's points), and the worst case of
    each figure over the points: phase margin [deg], gain margins [dB], delay margin [s], Ms,
    disk margin, damping, bandwidth separation."""

    violation: np.ndarray
    objective: np.ndarray
    binding: np.ndarray
    worst_set: np.ndarray
    worst_index: np.ndarray
    worst: dict[str, np.ndarray]
    shortfall: dict[str, np.ndarray]


def designs(configs: list[Config]) -> list[LoopParts | None]:
    """The closed-form design of each candidate config (``pipeline.parts.assemble``), None
    where the pipeline refuses it."""
    out: list[LoopParts | None] = []
    for c in configs:
        try:
            out.append(assemble(c).loop)
        except ConfigError:
            out.append(None)
    return out


def _shortfalls(f: BatchAnalysis, req: Requirements, separation: np.ndarray) -> dict[str, np.ndarray]:
    """Normalised shortfall of each requirement at each loop (>= 0; 0 where it holds)."""
    zone_limit = dict(ISO_14839_ZONES).get(req.max_iso14839_zone, np.inf)
    with np.errstate(invalid="ignore"):
        out = {
            "unstable": np.where(f.stable, 0.0, UNSTABLE),
            "min_phase_margin": (req.min_phase_margin - f.phase_margin_deg) / max(req.min_phase_margin, 1.0),
            "min_gain_margin_lower": (req.min_gain_margin_lower - f.gain_margin_lower_db) / max(req.min_gain_margin_lower, 1.0),
            "min_gain_margin_upper": (req.min_gain_margin_upper - f.gain_margin_upper_db) / max(req.min_gain_margin_upper, 1.0),
            "max_iso14839_zone": (f.iso_peak_sensitivity - zone_limit) / zone_limit,
            "min_bandwidth_separation": (_separation_goal(req) - separation) / _separation_goal(req),
        }
        if req.min_delay_margin is not None:
            out["min_delay_margin"] = (req.min_delay_margin - f.delay_margin_s) / req.min_delay_margin
        if req.max_peak_sensitivity is not None:
            out["max_peak_sensitivity"] = (f.peak_sensitivity - req.max_peak_sensitivity) / req.max_peak_sensitivity
        if req.max_peak_sensitivity_iso is not None:
            out["max_peak_sensitivity_iso"] = ((f.iso_peak_sensitivity - req.max_peak_sensitivity_iso)
                                               / req.max_peak_sensitivity_iso)
        if req.min_disk_margin is not None:
            out["min_disk_margin"] = (req.min_disk_margin - f.disk_margin) / max(req.min_disk_margin, 0.05)
        if req.min_damping is not None:
            out["min_damping"] = (req.min_damping - f.zeta) / max(abs(req.min_damping), 0.05)
    stable = f.stable
    return {k: np.where(stable | (k == "unstable"), np.maximum(np.nan_to_num(v, nan=0.0, posinf=0.0), 0.0), 0.0)
            for k, v in out.items()}


NOISE_REQUIREMENTS = (("max_gap_noise", "gap"), ("max_current_noise", "current"))
"""The noise requirements (judged at the nominal point, as ``levtune check`` judges them) and the
NoiseStd field each limits."""


def _noise_shortfalls(config: Config, loops: list, req: Requirements, stable: np.ndarray) -> dict[str, np.ndarray]:
    """Normalised shortfall of each set noise requirement for each (designed, nominal) candidate:
    the stationary standard deviation of its loop as run (``pipeline.noise.requirement_noise_std``,
    a discrete Lyapunov equation per candidate) against the limit; 0 where the loop is unstable
    (its violation is counted already)."""
    from levtune.pipeline.noise import requirement_noise_std

    out = {}
    for key, field in NOISE_REQUIREMENTS:
        limit = getattr(req, key)
        if limit is None:
            continue
        values = np.zeros(len(loops))
        for i, loop in enumerate(loops):
            if stable[i]:
                std = float(getattr(requirement_noise_std(config, loop, key), field))
                values[i] = max((std - limit) / limit, 0.0) if np.isfinite(std) else UNSTABLE
        out[key] = values
    return out


def _separation_goal(req: Requirements) -> float:
    return req.min_bandwidth_separation if req.min_bandwidth_separation is not None else DEFAULT_SEPARATION


NOMINAL_OBJECTIVES = {"disturbance_rejection": "disturbance_iae", "gap_noise": "gap_noise_std"}
"""The objectives judged at the nominal point alone (a time response, a noise covariance), with
the Judgement.worst figure that holds them."""


def _objective(f: BatchAnalysis, objective: str) -> np.ndarray:
    """The objective at each loop, smaller better; inf where unstable (0 at a stable loop for the
    NOMINAL_OBJECTIVES, which ``nominal_objective`` judges)."""
    value = {"peak_sensitivity": f.peak_sensitivity, "phase_margin": -f.phase_margin_deg,
             "disk_margin": -f.disk_margin}.get(objective, np.zeros(f.stable.shape))
    return np.where(f.stable & np.isfinite(value), value, np.inf)


@dataclass(frozen=True)
class ObjectiveSettings:
    """What a nominal objective needs beyond the loops: the load step [N] and the samples of
    the disturbance response (``disturbance_settings``)."""

    force: float = 0.0
    samples: int = 0


def disturbance_settings(config: Config) -> ObjectiveSettings:
    """The disturbance objective's step force (loop.disturbance.load_step: 10 % of the weight)
    and horizon: the default duration of levtune check's gap step (pipeline.step.default_duration)
    of ``config``'s closed-form design, fixed for every candidate so that their IAEs compare."""
    from levtune.loop.disturbance import load_step
    from levtune.pipeline import step
    from levtune.pipeline.run import design

    d = design(config, reference_models=False, allow_unstable=True)
    loop = d.loop_parts
    assert loop is not None  # every Design carries its loop_parts
    zero_current = d.zero_current.pole_estimate if d.zero_current is not None else None
    duration = step.default_duration(d.closed_loop.poles, zero_current, loop.dt)
    return ObjectiveSettings(load_step(loop.mass), max(int(np.ceil(duration / loop.dt)), 1))


def nominal_objective(config: Config, loops: list, objective: str, stable: np.ndarray,
                      settings: ObjectiveSettings) -> np.ndarray:
    """The NOMINAL_OBJECTIVES of each (designed, nominal) candidate; inf where unstable:
    disturbance_rejection, the IAE [m s] of the gap after the load step (loop.disturbance,
    batched); gap_noise, the gap's noise std [m] from [sensors] noise (pipeline.noise, a
    discrete Lyapunov equation per candidate)."""
    out = np.full(len(loops), np.inf)
    index = np.flatnonzero(stable)
    if objective == "disturbance_rejection":
        from levtune.loop.disturbance import force_model, force_step_iae

        out[index] = force_step_iae([force_model(loops[i]) for i in index], settings.force, settings.samples)
    else:
        from levtune.loop.noise import noise_std
        from levtune.pipeline.noise import noise_sigmas

        from levtune.pipeline.parts import assemble

        gap, current = noise_sigmas(config, assemble(config).op)  # the plant's: one for every candidate
        for i in index:
            out[i] = float(noise_std(loops[i], gap or 0.0, current or 0.0).gap)
    return np.where(np.isfinite(out), out, np.inf)


def bandwidth_separation(stacked: LoopParts, crossover: np.ndarray) -> np.ndarray:
    """Current-loop closed-loop bandwidth / gap-loop crossover of each candidate of ``stacked``
    [-] (inf without a current loop, 0 where the current loop is unstable)."""
    if stacked.cascade is None:
        return np.full(crossover.shape, np.inf)
    bandwidth = np.broadcast_to(np.nan_to_num(current_loop_bandwidths(stacked.cascade), nan=0.0), crossover.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(crossover) & (crossover > 0), bandwidth / crossover, np.inf)


FIGURES = {"phase_margin_deg": np.fmin, "gain_margin_lower_db": np.fmin, "gain_margin_upper_db": np.fmin,
           "delay_margin_s": np.fmin, "peak_sensitivity": np.fmax, "iso_peak_sensitivity": np.fmax,
           "disk_margin": np.fmin, "zeta": np.fmin}
"""The figures whose worst case a Judgement keeps, with how two cases combine (NaN, unstable,
ignored)."""


def judge(config: Config, loops: list[LoopParts | None], sets: list[PointSet], active: dict[str, np.ndarray],
          objective: str, damping: bool, settings: ObjectiveSettings | None = None) -> Judgement:
    """Judge the candidates ``loops`` at the points ``active[set name]`` (indices into the set's
    points; the nominal set's [0]) of ``sets`` (module docstring). The bandwidth separation is
    judged at the nominal point, as ``levtune check`` judges it, and so are the
    NOMINAL_OBJECTIVES (``settings``: theirs; default ``disturbance_settings(config)``)."""
    req = config.requirements or Requirements()
    count = len(loops)
    violation = np.full(count, NO_DESIGN)
    objective_value = np.full(count, np.inf)
    binding = np.full(count, "no design", dtype=object)
    worst_set = np.full(count, "", dtype=object)
    worst_index = np.zeros(count, dtype=int)
    worst = {name: np.full(count, np.nan) for name in (*FIGURES, "bandwidth_separation")}
    if objective in NOMINAL_OBJECTIVES:
        worst[NOMINAL_OBJECTIVES[objective]] = np.full(count, np.nan)
    shortfall = {k: np.zeros(count) for k in REQUIREMENT_KEYS}
    sel = np.array([i for i, loop in enumerate(loops) if loop is not None], dtype=int)
    if sel.size:
        violation[sel], objective_value[sel], binding[sel] = 0.0, -np.inf, ""
        stacked = batch.stack_loops([loop for loop in loops if loop is not None])
    analysed = _analyse_sets(config, stacked, sets, active, damping) if sel.size else []
    for s, index, f, m in analysed:
        n = sel.size
        if s.points is None:
            separation = bandwidth_separation(stacked, f.crossover)
            worst["bandwidth_separation"][sel] = separation
        else:
            separation = np.full(n * m, np.inf)
        short = _shortfalls(f, req, separation)
        if s.points is None:
            short.update(_noise_shortfalls(config, [loops[i] for i in sel], req, f.stable))
            if objective in NOMINAL_OBJECTIVES:
                if settings is None and objective == "disturbance_rejection":
                    settings = disturbance_settings(config)
                nominal = nominal_objective(config, [loops[i] for i in sel], objective, f.stable,
                                            settings or ObjectiveSettings())
                worst[NOMINAL_OBJECTIVES[objective]][sel] = nominal
        keys = list(short)
        table = np.stack([short[k].reshape(n, m) for k in keys])  # (keys, n, m)
        total = table.sum(axis=0)
        at = np.argmax(total, axis=1)
        point_violation = total[np.arange(n), at]
        obj = _objective(f, objective).reshape(n, m)
        obj_at = np.argmax(obj, axis=1)
        worse = point_violation > violation[sel]
        worse_objective = (point_violation == 0) & (violation[sel] == 0) & (obj[np.arange(n), obj_at] > objective_value[sel])
        keep = worse | worse_objective
        chosen = np.where(point_violation > 0, at, obj_at)
        worst_set[sel] = np.where(keep, s.name, worst_set[sel])
        worst_index[sel] = np.where(keep, index[chosen], worst_index[sel])
        bind = np.array([keys[j] for j in np.argmax(table[:, np.arange(n), at], axis=0)], dtype=object)
        binding[sel] = np.where(worse & (point_violation > 0), bind, binding[sel])
        violation[sel] = np.maximum(violation[sel], point_violation)
        objective_value[sel] = np.maximum(objective_value[sel], obj.max(axis=1))
        for k in keys:
            shortfall[k][sel] = np.maximum(shortfall[k][sel], table[keys.index(k)].max(axis=1))
        for name, combine in FIGURES.items():
            worst[name][sel] = combine(worst[name][sel], combine.reduce(getattr(f, name).reshape(n, m), axis=1))
    if objective in NOMINAL_OBJECTIVES and sel.size:
        nominal = worst[NOMINAL_OBJECTIVES[objective]][sel]
        objective_value[sel] = np.where(np.isfinite(objective_value[sel]), np.nan_to_num(nominal, nan=np.inf),
                                        objective_value[sel])
    return Judgement(violation, objective_value, binding, worst_set, worst_index, worst, shortfall)


def _polynomials(config: Config, stacked: LoopParts, s: PointSet, index: np.ndarray):
    """The loop polynomials of every candidate (the first axis of ``stacked``) at the points
    ``index`` of ``s``, flat (candidates x points, row-major), and the number of points."""
    if s.points is None:
        column, plants = batch.as_column(stacked), None
    else:
        assert s.ops is not None
        column = batch.as_column(controller_for(stacked, s.points, config))
        plants = batch.as_row(s.ops.plant.take(index))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        polys = batch.loop_polynomials(column, plants)
    return polys.take(np.arange(int(np.prod(polys.batch_shape)))), polys.batch_shape[1]


def _analyse_sets(config: Config, stacked: LoopParts, sets: list[PointSet], active, damping: bool):
    """[(set, index, BatchAnalysis, points)] of every set with active points: the loops of equal
    degree (a gap grid runs without the zero-current loop) analysed in one batch of the engine,
    whose cost is mostly per call for the few loops of a generation."""
    parts = []
    for s in sets:
        index = np.asarray(active.get(s.name, ()), dtype=int)
        if index.size:
            polys, m = _polynomials(config, stacked, s, index)
            parts.append((s, index, polys, m))
    out = {}
    for degree in sorted({p[2].closed.shape[0] for p in parts}):
        group = [p for p in parts if p[2].closed.shape[0] == degree]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            f = analyse_batch(_concatenated([p[2] for p in group]), damping=damping)
        start = 0
        for s, index, polys, m in group:
            size = polys.closed.shape[1]
            out[s.name] = (s, index, _sliced(f, start, start + size), m)
            start += size
    return [out[s.name] for s in sets if s.name in out]


def _concatenated(polys: list[LoopPolynomials]) -> LoopPolynomials:
    if len(polys) == 1:
        return polys[0]
    matrices = [p.closed_matrix for p in polys if p.closed_matrix is not None]
    sensors = [p.at_sensor() for p in polys]
    sensor = _concatenated(sensors) if any(p.sensor is not None for p in polys) else None
    return LoopPolynomials(np.concatenate([p.closed for p in polys], axis=1),
                           np.concatenate([p.open for p in polys], axis=1),
                           np.concatenate([np.broadcast_to(p.scale, p.closed.shape[1:]) for p in polys]),
                           polys[0].dt, np.concatenate(matrices) if len(matrices) == len(polys) else None, sensor)


def _sliced(f: BatchAnalysis, start: int, stop: int) -> BatchAnalysis:
    return BatchAnalysis(**{k: getattr(f, k)[start:stop] for k in BatchAnalysis.__dataclass_fields__})


def meets(config: Config, loop: LoopParts, s: PointSet) -> np.ndarray:
    """Whether ``loop`` meets every requirement at each point of ``s`` (bool per point; False
    where the actuator cannot hold the load there)."""
    req = config.requirements or Requirements()
    index = s.feasible
    out = np.zeros(len(s.points.payload) if s.points is not None else 1, dtype=bool)
    if index.size:
        polys, m = _polynomials(config, batch.stack_loops([loop]), s, index)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            f = analyse_batch(polys, damping=req.min_damping is not None)
        short = _shortfalls(f, req, np.full(m, np.inf))
        out[index] = sum(short.values()) == 0.0
    return out


FAILING_PER_SET = 6
"""How many of a tolerance-corner set's failing points an envelope round adds to the search
(spread over the set's failing ones)."""


def envelope_failures(config: Config) -> list[tuple[PointSet, np.ndarray]]:
    """The tolerance corners of ``levtune check``'s envelope evaluation (envelope.run.run_envelope:
    the corners at the grids' worst points) where ``config``'s design can hold the load but
    misses a requirement, as (the set, up to FAILING_PER_SET of its failing indices). The grids
    are the search's own sets already; the Monte Carlo units are left out (check asks a share of
    them, min_yield, which the yield on fresh samples stands for; judging each would take most of
    the evaluation's time)."""
    from levtune.envelope.run import run_envelope

    assert config.envelope is not None
    without_units = config.model_copy(update={"envelope": config.envelope.model_copy(update={"samples": 0})})
    sets = list(run_envelope(without_units).corners)
    out = []
    for s in sets:
        bad = np.flatnonzero(s.feasible & ~s.meets)
        if bad.size:
            pick = bad[np.unique(np.linspace(0, bad.size - 1, min(bad.size, FAILING_PER_SET)).astype(int))]
            out.append((PointSet(s.name, s.points, s.ops), pick))
    return out


__all__ = ["DEFAULT_SEPARATION", "envelope_failures", "Judgement", "PointSet", "REQUIREMENT_KEYS", "designs", "judge", "point_sets",
           "meets", "samples_set"]
