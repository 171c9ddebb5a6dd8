"""The operating envelope as run: the controller designed at the nominal point held
fixed, the operating point found again from the physics at every grid point, at the corners
of the part-tolerance box and for every Monte Carlo unit, the loop as run (model (c)) analysed
at all of them in batches; the worst case of each figure over the grid with nominal parts and
including the part tolerances, and the yield: the share of units that meet [requirements] at
every operating point they will run at (``tolerances``).

A zero-current loop drives the gap to where the magnets carry the load, so a gap set-point
axis exists only with that loop switched off (as in the ramps of paper 000 Fig. 13): with
[zero_current] the payload x temperature grid is analysed with it running, and the payload x
gap x temperature grid without it. Pure: no file access, no printing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from levtune.config import Config, Requirements, required
from levtune.config.requirements import ZONES
from levtune.loop.analysis import LoopAnalysis
from levtune.loop.assembly import LoopParts
from levtune.loop.batch import PlantBatch, closed_polynomials, loop_polynomials
from levtune.loop.figures import BatchAnalysis, analyse_batch
from levtune.envelope import tolerances as tol
from levtune.envelope.points import OperatingPoints, Points, operating_points
from levtune.envelope.sampling import draw, grid_sets

FIGURES = (
    # name, label, unit, worst is the "min" or the "max", requirement key
    ("phase_margin_deg", "phase margin", "deg", "min", "min_phase_margin"),
    ("gain_margin_lower_db", "lower gain margin", "dB", "min", "min_gain_margin_lower"),
    ("gain_margin_upper_db", "upper gain margin", "dB", "min", "min_gain_margin_upper"),
    ("delay_margin_s", "delay margin", "s", "min", "min_delay_margin"),
    ("peak_sensitivity", "peak sensitivity Ms", "", "max", "max_peak_sensitivity"),
    ("iso_peak_sensitivity", "Ms at the gap sensor", "", "max", "max_peak_sensitivity_iso"),
    ("disk_margin", "disk margin α", "", "min", "min_disk_margin"),
    ("zeta", "least damping", "", "min", "min_damping"),
)
"""The figures judged over the envelope (BatchAnalysis fields), as ``levtune check`` names them."""

_NOMINAL = {"phase_margin_deg": "phase_margin_deg", "gain_margin_lower_db": "gain_margin_lower_db",
            "gain_margin_upper_db": "gain_margin_upper_db", "delay_margin_s": "delay_margin_s",
            "peak_sensitivity": "peak_sensitivity", "iso_peak_sensitivity": "iso_peak_sensitivity",
            "disk_margin": "disk_margin"}


@dataclass(frozen=True)
class PointSet:
    """One analysed set of points: name ("grid", "gap grid", "<grid> corners", "<grid> units"),
    a title for reports, the axes it spans and the grid's shape over them (None but for a grid),
    the points, their operating points and figures (NaN where infeasible or unstable), and per
    point whether it meets the requirements and, if not, the first it fails ("cannot hold the
    load", "unstable", or a requirement key). For tolerance corners and units, per point the grid
    point it sits at (origin, an index into its grid's points) and its parts (variant: the
    corner, numbered as ``tolerances.corner_factors``, or the unit)."""

    name: str
    title: str
    axes: tuple[str, ...]
    shape: tuple[int, ...] | None
    points: Points
    ops: OperatingPoints
    figures: BatchAnalysis | None
    stable: np.ndarray
    failure: np.ndarray
    origin: np.ndarray | None = None
    variant: np.ndarray | None = None

    @property
    def feasible(self) -> np.ndarray:
        return self.ops.feasible

    @property
    def meets(self) -> np.ndarray:
        return self.failure == ""

    def share(self, mask: np.ndarray) -> float:
        return float(np.mean(mask)) if mask.size else float("nan")

    def label(self, i: int) -> str:
        """How reports name point ``i`` (a gap in it means: zero-current loop off)."""
        text = self.points.point(int(i)).label()
        if self.name.endswith("units") and self.variant is not None:
            return f"unit {int(self.variant[int(i)])}: {text}"
        return text


@dataclass(frozen=True)
class Units:
    """The Monte Carlo units: ``count`` units with their parts drawn from the tolerances
    (envelope.distribution, seed), each judged at the operating points ``sites`` (labels),
    analysed in ``sets`` (one per loop mode; variant: the unit, origin: the grid point); per unit
    whether it meets every requirement at all of them and, if not, the first it fails.
    identical: no tolerances are given, so every unit has the nominal parts (one is analysed)."""

    count: int
    sets: tuple[PointSet, ...]
    sites: tuple[str, ...]
    meets: np.ndarray
    failure: np.ndarray
    identical: bool

    @property
    def share(self) -> float:
        """The yield: the share of units that meet every requirement everywhere they run."""
        return float(np.mean(self.meets)) if self.count else float("nan")

    def worst(self, figure: str, kind: str) -> np.ndarray:
        """Each unit's worst ``figure`` over its sites ("min" or "max"; NaN where it has no
        stable site)."""
        units = 1 if self.identical else self.count
        out = np.full(units, np.nan)
        for s in self.sets:
            if s.figures is None or s.variant is None:
                continue
            values = np.asarray(getattr(s.figures, figure), dtype=float)
            here = tol.per_unit(values, s.stable & ~np.isnan(values), s.variant, units, kind)
            pick = np.fmin if kind == "min" else np.fmax
            out = pick(out, here)
        return np.broadcast_to(out, (self.count,)) if self.identical else out


@dataclass(frozen=True)
class Worst:
    """The worst value of one figure over a collection of sets: where (set name, index, label),
    and the nominal design's value beside it. value is NaN when no point is stable."""

    figure: str
    label: str
    unit: str
    value: float
    nominal: float
    set_name: str
    index: int
    where: str
    requirement: str


@dataclass(frozen=True)
class EnvelopeResult:
    """Everything ``levtune envelope`` reports: the nominal analysis as run, the grids (nominal
    parts), the tolerance corners at grid points (``corner_count`` corners at every grid point
    when ``corner_scope`` is None, else at the ``corner_scope`` worst of each figure), the
    Monte Carlo units, the worst case of each figure over the grids with nominal parts
    (``worst``) and including the part tolerances (``worst_with_tolerances``: grids, corners and
    units), and notes."""

    config: Config
    nominal: LoopAnalysis
    grids: tuple[PointSet, ...]
    corners: tuple[PointSet, ...]
    units: Units | None
    worst: tuple[Worst, ...]
    worst_with_tolerances: tuple[Worst, ...]
    notes: tuple[str, ...]
    requirements: Requirements
    corner_count: int = 0
    corner_scope: int | None = None

    @property
    def sets(self) -> tuple[PointSet, ...]:
        return self.grids + self.corners + (self.units.sets if self.units is not None else ())

    @property
    def grid_points(self) -> int:
        return sum(len(s.points) for s in self.grids)

    @property
    def corner_points(self) -> int:
        return sum(len(s.points) for s in self.corners)


def controller_for(loop: LoopParts, points: Points, config: Config) -> LoopParts:
    """The nominal controller for ``points``: without the zero-current loop on a gap axis."""
    if points.zero_current or config.zero_current is None:
        return loop
    cascade = loop.cascade
    return replace(loop, zero_current_gain=0.0,
                   cascade=replace(cascade, zero_current_gain=0.0) if cascade is not None else None)


def failures(figures: BatchAnalysis | None, stable: np.ndarray, ops: OperatingPoints,
             req: Requirements) -> np.ndarray:
    """Per point the first requirement it fails ("" where it meets all): "cannot hold the load",
    "unstable", or the [requirements] key (the figures of ``levtune check`` that the envelope
    judges; the bandwidth separation and the step current are judged at the nominal point)."""
    n = stable.size
    out = np.full(n, "", dtype=object)
    out[~ops.feasible] = "cannot hold the load"
    out[(out == "") & ~stable] = "unstable"
    if figures is None:
        return out
    checks = [("min_phase_margin", figures.phase_margin_deg >= req.min_phase_margin),
              ("min_gain_margin_lower", figures.gain_margin_lower_db >= req.min_gain_margin_lower),
              ("min_gain_margin_upper", figures.gain_margin_upper_db >= req.min_gain_margin_upper)]
    if req.min_delay_margin is not None:
        checks.append(("min_delay_margin", figures.delay_margin_s >= req.min_delay_margin))
    if req.max_peak_sensitivity is not None:
        checks.append(("max_peak_sensitivity", figures.peak_sensitivity <= req.max_peak_sensitivity))
    if req.max_peak_sensitivity_iso is not None:
        checks.append(("max_peak_sensitivity_iso", figures.iso_peak_sensitivity <= req.max_peak_sensitivity_iso))
    if req.min_disk_margin is not None:
        checks.append(("min_disk_margin", figures.disk_margin >= req.min_disk_margin))
    zone_index = np.array([ZONES.index(z) if z else 3 for z in figures.zone])
    checks.append(("max_iso14839_zone", zone_index <= ZONES.index(req.max_iso14839_zone)))
    if req.min_damping is not None:
        checks.append(("min_damping", figures.zeta >= req.min_damping))
    for key, ok in checks:
        out[(out == "") & ~ok] = key
    return out


CHUNK = 5000
"""Points analysed in one batch (memory: a few MB of matrices per thousand points); the cut is the
same in-process and on a cluster (chunks.map_chunks), so are the results."""


@dataclass(frozen=True)
class _Pending:
    """A set whose operating points are found and whose chunks are out: the chunks' point
    indices (every CHUNK points) and their feasible ones, the tasks for analyse_chunk."""

    points: Points
    ops: OperatingPoints
    full: bool
    index: list[np.ndarray]
    feasible: list[np.ndarray]
    tasks: list[tuple[LoopParts, PlantBatch, bool]]


def _pending(config: Config, loop: LoopParts, points: Points, full: bool) -> _Pending:
    ops = operating_points(config, points)
    controller = controller_for(loop, points, config)
    index = [np.arange(start, min(start + CHUNK, len(points))) for start in range(0, len(points), CHUNK)]
    feasible = [i[ops.feasible[i]] for i in index]
    tasks = [(controller, ops.plant.take(f), full) for f in feasible]
    return _Pending(points, ops, full, index, feasible, tasks)


def _point_set(p: _Pending, results, name: str, title: str, axes, shape, req: Requirements) -> PointSet:
    """The PointSet of ``p`` from analyse_chunk's results of its chunks."""
    n = len(p.points)
    stable = np.zeros(n, dtype=bool)
    figures = _empty_figures(n) if p.full else None
    for feasible, (finite, part) in zip(p.feasible, results):
        at = feasible[finite]
        if part is None:
            continue
        if figures is None:
            stable[at] = part
        else:
            stable[at] = part.stable
            _place(figures, part, at)
    return PointSet(name, title, tuple(axes), shape, p.points, p.ops, figures, stable,
                    failures(figures, stable, p.ops, req))


def analyse_set(config: Config, loop: LoopParts, name: str, title: str, axes, points: Points,
                shape, req: Requirements, full: bool = True,
                progress: Callable[[int], None] | None = None, scheduler: str | None = None) -> PointSet:
    """Operating points, the batched as-run loop and its figures (or only the verdicts), CHUNK
    points at a time (on the dask cluster at ``scheduler``, see chunks.map_chunks); progress(points
    done) after each chunk."""
    from levtune.chunks import map_chunks

    p = _pending(config, loop, points, full)
    done = 0

    def report(chunk: int) -> None:
        nonlocal done
        done += len(p.index[chunk])
        if progress is not None:
            progress(done)

    results = map_chunks(analyse_chunk, p.tasks, scheduler, progress=report)
    return _point_set(p, results, name, title, axes, shape, req)


def analyse_chunk(task: tuple[LoopParts, PlantBatch, bool]) -> tuple[np.ndarray, BatchAnalysis | np.ndarray | None]:
    """One chunk of a set (chunks.map_chunks sends it to a worker): the as-run loop of each plant
    with the controller, and its figures (full) or only its verdicts. (finite, result): which
    plants' loops float64 carries (a sampled pole e^(pT) overflowing is no stable loop), and
    BatchAnalysis or the verdicts of those (None when there are none)."""
    controller, plants, full = task
    finite = np.zeros(len(plants), dtype=bool)
    if not len(plants):
        return finite, None
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        loops = loop_polynomials(controller, plants) if full else closed_polynomials(controller, plants)
        finite = np.isfinite(loops.closed).all(axis=0)
        if full:
            finite &= np.isfinite(loops.open).all(axis=0) & np.isfinite(np.broadcast_to(loops.scale, finite.shape))
        if not finite.any():
            return finite, None
        loops = loops.take(np.flatnonzero(finite))
        return finite, (analyse_batch(loops) if full else loops.stable())


def _place(figures: BatchAnalysis, part: BatchAnalysis, index: np.ndarray) -> None:
    for name in BatchAnalysis.__dataclass_fields__:
        getattr(figures, name)[index] = getattr(part, name)


def _empty_figures(n: int) -> BatchAnalysis:
    """Figures of n points before any is analysed: NaN, unstable, no zone."""
    values = {}
    for name in BatchAnalysis.__dataclass_fields__:
        if name == "zone":
            values[name] = np.full(n, "", dtype=object)
        elif name == "stable":
            values[name] = np.zeros(n, dtype=bool)
        else:
            values[name] = np.full(n, np.nan)
    return BatchAnalysis(**values)


def judged(req: Requirements) -> list[tuple[str, str]]:
    """(figure, "min" or "max") of the FIGURES that [requirements] judges: those whose requirement
    is set, and the Ms at the gap sensor, whose ISO 14839-3 zone is always judged."""
    return [(figure, kind) for figure, _, _, kind, key in FIGURES
            if getattr(req, key) is not None or figure == "iso_peak_sensitivity"]


def planned_points(config: Config) -> int:
    """About how many points ``run_envelope`` analyses: the grids, the tolerance corners within
    tolerances.CORNER_BUDGET, and the units at about one operating point per grid."""
    e = required(config.envelope, "envelope")
    sizes = [len(g[3]) for g in grid_sets(config)]
    given = e.tolerances.given() if e.tolerances is not None else {}
    corners = min(sum(sizes) * 2 ** len(given), tol.CORNER_BUDGET) if given else 0
    return sum(sizes) + corners + (e.samples if given else min(e.samples, 1)) * len(sizes)


class _Progress:
    """progress(done, total) over the sets of one run; total grows once the units' sites are known."""

    def __init__(self, progress: Callable[[int, int], None] | None, total: int) -> None:
        self.progress, self.total, self.done = progress, total, 0

    def __call__(self, count: int) -> None:
        if self.progress is not None:
            self.progress(self.done + count, max(self.total, self.done + count))

    def finished(self, count: int) -> None:
        self.done += count


def run_envelope(config: Config, nominal=None, progress: Callable[[int, int], None] | None = None,
                 scheduler: str | None = None) -> EnvelopeResult:
    """Analyse the envelope of ``config`` (module docstring). ``nominal``: its Design when
    already made (``pipeline.run.design``); progress(done, total) is called after each chunk;
    ``scheduler``: the address of a dask.distributed scheduler whose workers analyse the chunks
    (chunks.map_chunks; default: in-process, the same results)."""
    from levtune.pipeline.run import design

    d = nominal if nominal is not None else design(config, reference_models=False)
    loop = required(d.loop_parts, "loop_parts")
    req = config.requirements or Requirements()
    e = required(config.envelope, "envelope")
    given = e.tolerances.given() if e.tolerances is not None else {}
    bar = _Progress(progress, planned_points(config))

    def analysed(name, title, axes, points, shape=None, origin=None, variant=None) -> PointSet:
        s = analyse_set(config, loop, name, title, axes, points, shape, req, progress=bar, scheduler=scheduler)
        bar.finished(len(points))
        return replace(s, origin=origin, variant=variant)

    def combined(name, title, grid: PointSet, sites, factors, sites_major: bool) -> PointSet:
        points, origin, variant = tol.with_factors(grid.points, sites, factors, sites_major=sites_major)
        return analysed(name, title, grid.axes, points, None, origin, variant)

    grids = tuple(analysed(*g) for g in grid_sets(config))
    corners: tuple[PointSet, ...] = ()
    scope: int | None = None
    if given:
        factors = tol.corner_factors(given)
        rankings = [[tol.ranked(*_counted(g, figure), kind) for figure, kind in judged(req)] for g in grids]
        failing = [np.flatnonzero(~g.feasible | ~g.stable) for g in grids]
        sites, scope = tol.corner_sites(rankings, failing, [len(g.points) for g in grids], 2 ** len(given))
        corners = tuple(combined(f"{g.name} corners", f"{g.title}, tolerance corners", g, site, factors, True)
                        for g, site in zip(grids, sites) if site.size)
    units = _units(config, grids, corners, req, given, combined, bar) if e.samples else None
    tolerance_sets = grids + corners + (units.sets if units is not None and not units.identical else ())
    return EnvelopeResult(config, d.closed_loop, grids, corners, units, tuple(_worst(grids, d.closed_loop)),
                          tuple(_worst(tolerance_sets, d.closed_loop)), tuple(_notes(config, grids, corners, units, scope)),
                          req, 2 ** len(given) if given else 0, scope)


def _counted(s: PointSet, figure: str) -> tuple[np.ndarray, np.ndarray]:
    """(values of ``figure``, whether each counts: stable and a number)."""
    values = np.asarray(getattr(s.figures, figure), dtype=float)
    return values, s.stable & ~np.isnan(values)


def _units(config: Config, grids, corners, req: Requirements, given, combined, bar: _Progress) -> Units:
    """The Monte Carlo units (``Units``): parts drawn, each unit judged at the grid points where
    a judged figure is worst for the nominal parts or for a tolerance corner, and where a grid
    or a corner first fails outright (``tolerances.worst_sites``)."""
    e = required(config.envelope, "envelope")
    count = e.samples
    parts = {name: v for name, v in draw(e, count, e.seed).items() if name in given}
    number = {f"{g.name} corners": i for i, g in enumerate(grids)}  # a corner set's grid
    sites: set[tuple[int, int]] = set()
    for figure, kind in judged(req):
        views = [(i, *_counted(g, figure), np.arange(len(g.points)), np.full(len(g.points), -1))
                 for i, g in enumerate(grids)]
        views += [(number[c.name], *_counted(c, figure), c.origin, c.variant) for c in corners]
        sites.update(tol.worst_sites(views, kind))
    for i, g in enumerate(grids):
        sites.update((i, int(site)) for site in tol.first_failing(g.feasible, g.stable, np.arange(len(g.points))))
    for c in corners:
        sites.update((number[c.name], int(site)) for site in tol.first_failing(c.feasible, c.stable, c.origin))
    bar.total = bar.done + len(sites) * (1 if not parts else count)
    sets, labels = [], []
    for i, g in enumerate(grids):
        here = np.array(sorted(site for n, site in sites if n == i), dtype=int)
        if not here.size:
            continue
        labels += [g.label(int(site)) for site in here]
        sets.append(combined(f"{g.name} units", f"Monte Carlo units, {g.title}", g, here, parts, False))
    units = 1 if not parts else count
    failure = np.full(units, "", dtype=object)
    for s in sets:
        bad = np.flatnonzero(s.failure != "")
        first = np.unique(s.variant[bad], return_index=True)[1]
        for row in bad[first]:
            if not failure[s.variant[row]]:
                failure[s.variant[row]] = s.failure[row]
    if not parts:
        failure = np.full(count, failure[0], dtype=object)
    return Units(count, tuple(sets), tuple(labels), failure == "", failure, not parts)


def _worst(sets, nominal: LoopAnalysis):
    sets = list(sets)
    for figure, label, unit, kind, key in FIGURES:
        best = (np.nan, "", -1)
        for s in sets:
            if s.figures is None:
                continue
            values = np.asarray(getattr(s.figures, figure), dtype=float)
            ok = s.stable & np.isfinite(values) | (s.stable & np.isinf(values))
            if not ok.any():
                continue
            candidates = np.where(ok, values, np.inf if kind == "min" else -np.inf)
            i = int(np.argmin(candidates) if kind == "min" else np.argmax(candidates))
            value = float(candidates[i])
            if np.isnan(best[0]) or (value < best[0] if kind == "min" else value > best[0]):
                best = (value, s.name, i)
        value, set_name, i = best
        nominal_value = nominal.dominant.zeta if figure == "zeta" else float(getattr(nominal, _NOMINAL[figure]))
        where = next((s.label(i) for s in sets if s.name == set_name), "") if i >= 0 else ""
        yield Worst(figure, label, unit, value, nominal_value, set_name, i, where, key)


def _notes(config: Config, grids, corners, units: Units | None, scope: int | None) -> list[str]:
    notes = ["the controller designed at the nominal point is held fixed; at every point the operating "
             "point is found again from the physics and the loop as run (model (c)) analysed there",
             "the margins and the peak sensitivity Ms are taken with the loop cut at the command (as levtune design "
             "takes them), the Ms at the gap sensor and its ISO 14839-3 zone where ISO 14839-3 injects"]
    if config.zero_current is not None and config.envelope is not None and config.envelope.gap is not None:
        notes.append("the zero-current loop moves the gap to where the magnets carry the load, so the gap "
                     "set-point axis is analysed with it switched off (paper 000 Fig. 13 ramps), the payload "
                     "and temperature axes with it on")
    if config.actuator.model == "linearized":
        notes.append('model "linearized": k_i and k_x are given, so the payload and the gap move only the mass')
    e = required(config.envelope, "envelope")
    given = e.tolerances.given() if e.tolerances is not None else {}
    if given:
        box = ", ".join(f"{name} ±{100 * value:.3g} %" for name, value in given.items())
        where = (f"at all {sum(len(g.points) for g in grids)} grid points" if scope is None else
                 f"at {sum(int(np.unique(c.origin).size) for c in corners)} of the "
                 f"{sum(len(g.points) for g in grids)} grid points (where a judged figure is among its "
                 f"{scope} worst, and the first that fails)")
        notes.append(f"part tolerances ({box}): the {2 ** len(given)} corners of the tolerance box {where}; "
                     "the worst case including part tolerances is taken over the grid, these corners and the "
                     "Monte Carlo units (a search of the box's corners, not a bound)")
    else:
        notes.append("no [envelope.tolerances]: the parts are nominal, the worst case including part "
                     "tolerances is the grid's")
    if units is not None:
        parts = ("every unit has the nominal parts (no tolerances)" if units.identical else
                 f"parts drawn {e.distribution} within the tolerances (seed {e.seed})")
        notes.append(f"the yield counts units: {units.count} units, {parts}, each judged at the "
                     f"{len(units.sites)} operating point(s) where a judged figure is worst for the nominal parts "
                     "or a tolerance corner, or a grid first fails (" + "; ".join(units.sites) + "); a unit "
                     "counts when it meets every requirement at all of them")
    notes.append("the bandwidth separation and the step current are judged at the nominal point only")
    return notes
