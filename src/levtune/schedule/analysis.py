"""The frozen-point analysis of a schedule: model (c) at every breakpoint and midpoint with the
interpolated controller, as one batch of (controller, plant) pairs; and the fixed controllers
over the same points (the config's own design, and the best single breakpoint design held
fixed), the comparison a schedule has to win.

A frozen point holds the scheduling variable still: the controller is the table's at that gap
(``table.interpolated_loop``), the plant is linearised there (``envelope.points``: the holding
current at the gap set-point). Whether the schedule still holds while the gap moves is the
simulation's question (``schedule.simulate``); ``rate_check`` says how slow "still" has to be.
Over the settled gap a frozen point is the payload that settles there, the zero-current loop
running, as the envelope analyses its payload axis (``envelope.points`` without a gap set point).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from levtune.config import Config, required
from levtune.envelope.points import OperatingPoints, Points, operating_points
from levtune.loop.batch import PlantBatch, loop_polynomials, stack_loops, take_controllers
from levtune.loop.figures import BatchAnalysis, analyse_batch
from levtune.schedule.points import own_gap, settled, settled_payload
from levtune.schedule.table import GainTable, fixed_loop, gap_law, gain_table, in_output_units, interpolated_loop

FIGURES = (("phase_margin_deg", min), ("gain_margin_lower_db", min), ("gain_margin_upper_db", min),
           ("delay_margin_s", min), ("peak_sensitivity", max), ("disk_margin", min), ("zeta", min))
"""The figures whose worst case over the range is reported, and which way is worse."""


@dataclass(frozen=True)
class FrozenPoints:
    """The analysed points: gap [m], the lower breakpoint's index and the weight toward the next
    (0 at a breakpoint), whether it is a breakpoint, the plants and their figures (BatchAnalysis);
    payload [kg]: over the settled gap the payload that settles at each gap, else None."""

    gap: np.ndarray
    lower: np.ndarray
    weight: np.ndarray
    at_breakpoint: np.ndarray
    ops: OperatingPoints
    figures: BatchAnalysis
    payload: np.ndarray | None = None

    def worst(self, figure: str) -> tuple[float, int]:
        """(worst value, index) of ``figure`` over the points (NaN where a point is unstable:
        then the unstable point is the worst)."""
        values = getattr(self.figures, figure)
        if not self.figures.stable.all():
            i = int(np.flatnonzero(~self.figures.stable)[0])
            return float("nan"), i
        better_low = dict(FIGURES)[figure] is min
        i = int(np.nanargmin(values) if better_low else np.nanargmax(values))
        return float(values[i]), i


@dataclass(frozen=True)
class FixedResult:
    """A fixed controller over the schedule's points: its name, where it was designed [m], and
    its figures at every point (BatchAnalysis, the points of FrozenPoints)."""

    name: str
    designed_at: float
    figures: BatchAnalysis

    def worst(self, figure: str) -> float:
        if not self.figures.stable.all():
            return float("nan")
        values = getattr(self.figures, figure)
        return float(np.nanmin(values) if dict(FIGURES)[figure] is min else np.nanmax(values))


@dataclass(frozen=True)
class ScheduleAnalysis:
    """The table, its frozen points, and the fixed controllers: the config's own design (nominal)
    and the breakpoint design whose worst phase margin over the points is largest (best)."""

    config: Config
    table: GainTable
    frozen: FrozenPoints
    nominal: FixedResult
    best_fixed: FixedResult
    best_fixed_index: int


def frozen_pairs(gaps: np.ndarray, interpolation: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gap, lower index, weight) of the points analysed: every breakpoint (weight 0) and every
    midpoint, with weight 1/2 (linear) or, for "nearest", with each neighbour's coefficients
    (weights 0 and 1: the controller switches there)."""
    k = np.arange(gaps.size)
    mids = 0.5 * (gaps[:-1] + gaps[1:])
    lower = np.arange(gaps.size - 1)
    if interpolation == "nearest":
        return (np.concatenate([gaps, mids, mids]), np.concatenate([k, lower, lower]),
                np.concatenate([np.zeros(gaps.size), np.zeros(mids.size), np.ones(mids.size)]))
    return np.concatenate([gaps, mids]), np.concatenate([k, lower]), np.concatenate([np.zeros(gaps.size),
                                                                                      np.full(mids.size, 0.5)])


def plants_at(config: Config, gaps: np.ndarray) -> OperatingPoints:
    """The plants linearised at the gap set-points ``gaps`` (the zero-current loop off); over the
    settled gap, under the payloads that settle at ``gaps`` (the zero-current loop on, 0 A)."""
    n = gaps.size
    if settled(config):
        points = Points(settled_payload(config, gaps), np.full(n, np.nan), np.full(n, np.nan), zero_current=True)
    else:
        points = Points(np.zeros(n), np.asarray(gaps, float), np.full(n, np.nan), zero_current=False)
    return operating_points(config, points)


def analyse_schedule(config: Config) -> ScheduleAnalysis:
    """The table of ``config.schedule``, analysed frozen at its points, beside the fixed controllers."""
    table = gain_table(config)
    gap, lower, weight = frozen_pairs(table.gaps, required(config.schedule, "schedule").interpolation)
    ops = plants_at(config, gap)
    _require_held(ops, gap)
    loops = [p.loop for p in table.points]
    last = len(loops) - 1
    controllers = [interpolated_loop(loops[k], loops[min(k + 1, last)], float(w)) for k, w in zip(lower, weight)]
    stacked = stack_loops(controllers)
    figures = _analysed(stacked, ops.plant)
    payload = settled_payload(config, gap) if settled(config) else None
    frozen = FrozenPoints(gap, lower, weight, weight == 0.0, ops, figures, payload)
    nominal_loop = fixed_loop(config)
    if nominal_loop.kind != "zero-power":
        nominal_loop = replace(nominal_loop, law=in_output_units(gap_law(nominal_loop)))
    fixed = stack_loops([nominal_loop, *loops])
    results = _fixed_figures(fixed, ops.plant)
    scores = [_score(f) for f in results[1:]]
    best = int(np.argmax(scores))
    nominal = FixedResult("fixed: the config's design", own_gap(config), results[0])
    best_fixed = FixedResult("fixed: best single breakpoint design", float(table.gaps[best]), results[1 + best])
    return ScheduleAnalysis(config, table, frozen, nominal, best_fixed, best)


def _require_held(ops: OperatingPoints, gap: np.ndarray) -> None:
    from levtune.errors import ConfigError

    if not ops.feasible.all():
        i = int(np.flatnonzero(~ops.feasible)[0])
        raise ConfigError(f"the point at {gap[i] * 1e3:.4g} mm: {ops.reason[i]}", key="schedule.points")


def _analysed(stacked, plants: PlantBatch) -> BatchAnalysis:
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return analyse_batch(loop_polynomials(stacked, plants))


def _fixed_figures(fixed, plants: PlantBatch) -> list[BatchAnalysis]:
    """Each controller of ``fixed`` (stacked) on every plant: one batch of controllers x plants,
    split back per controller."""
    count, n = int(np.size(fixed.mass)), len(plants)
    controllers = take_controllers(fixed, np.repeat(np.arange(count), n))
    tiled = plants.take(np.tile(np.arange(n), count))
    figures = _analysed(controllers, tiled)
    return [_slice(figures, slice(c * n, (c + 1) * n)) for c in range(count)]


def _slice(f: BatchAnalysis, part: slice) -> BatchAnalysis:
    return BatchAnalysis(**{name: getattr(f, name)[part] for name in BatchAnalysis.__dataclass_fields__})


def _score(f: BatchAnalysis) -> float:
    """The worst phase margin over the points, -inf where a point is unstable."""
    if not f.stable.all():
        return -np.inf
    return float(np.nanmin(f.phase_margin_deg))
