"""The K_c sweep of a design (``levtune sweep-kc``): the grid, the Eq. (40) rows and the as-run rows
of model (c) with T_V, T_N held or retuned, and the stability and real-pole boundaries, each
located by root finding on its exact condition."""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

from levtune.errors import ConfigError
from levtune.loop import assembly, batch
from levtune.loop import polynomial as poly
from levtune.loop.analysis import pole_order
from levtune.loop.lti import poles_to_s
from levtune.loop.roots import affine_path, roots_along
from levtune.synthesis.kc_sweep import KcSweep, kc_real_pair, sweep_eq40
from levtune.synthesis.roots import bisect_boundary
from levtune.synthesis.oscillator_pid import eq40_stability_limit_retuned, oscillator_pid

DEFAULT_FROM, DEFAULT_TO, DEFAULT_STEP = 2.5, 4.5, 0.5
KC_MAX = 1e4
"""Largest |K_c| swept [-] (the config's gap_loop.kc bound): beyond it the gains overflow."""
"""The K_c range of paper 000 Fig. 11."""

MAX_POINTS = 10**8
"""Largest sweep accepted. Rows are streamed in blocks, but a row of the table is about 200 B in
memory (500 B with the as-run poles) and 0.5-1.5 kB as JSON/CSV text: 10^8 rows are 20-50 GB
wherever they are held or written, and about a minute of Eq. (40) arithmetic even under --summary."""


AS_RUN_CHUNK = 10_000
"""Rows per batch of the engine (bounds the (rows, n, n) matrices of the as-run loops)."""


PAPER_STABILITY = "the paper states K_c > 2 (Sec. 3.2, 4.2); ERRATA 000-6"


PAPER_REAL_PAIR = ("paper Sec. 4.2 / Fig. 11: 'for K_c = 4.0 the complex conjugated poles become poles "
                   "on the real axis' (sampled every 0.5: complex at 3.5, real at 4.0)")


@dataclass(frozen=True)
class KcGrid:
    """K_c values of a sweep, generated on demand (a range is never materialised at once).

    Explicit ``values``; or ``count`` points from ``start`` in steps of ``step`` (never beyond
    ``stop``); or, with step NaN, ``count`` points spaced evenly from ``start`` to ``stop``.
    """

    start: float
    stop: float
    count: int
    step: float = math.nan
    values: tuple[float, ...] | None = None

    def __len__(self) -> int:
        return self.count

    def at(self, index) -> np.ndarray:
        """K_c at the given row indices [-]."""
        index = np.asarray(index, dtype=np.int64)
        if self.values is not None:
            return np.asarray(self.values, dtype=float)[index]
        if math.isfinite(self.step):
            return np.minimum(self.start + self.step * index, self.stop)
        return self.start + (self.stop - self.start) * (index / (self.count - 1))

    def block(self, begin: int, end: int) -> np.ndarray:
        return self.at(np.arange(begin, min(end, self.count)))

    def blocks(self, size: int):
        for begin in range(0, self.count, size):
            yield self.block(begin, begin + size)

    def describe(self) -> str:
        if self.values is not None:
            return f"{self.count} K_c value{'s' if self.count != 1 else ''} from --kc"
        if math.isfinite(self.step):
            return f"K_c = {self.start:g} … {self.stop:g} in steps of {self.step:g} ({self.count} points)"
        return f"K_c = {self.start:g} … {self.stop:g} in {self.count} points"


def kc_grid(kc_from=None, kc_to=None, step=None, points=None, kc_list=None) -> KcGrid:
    """Validate the range options of ``sweep-kc`` (ConfigError naming the option otherwise)."""
    if kc_list is not None:
        given = [name for name, v in (("--from", kc_from), ("--to", kc_to), ("--step", step),
                                      ("--points", points)) if v is not None]
        if given:
            raise ConfigError(f"--kc gives the K_c values itself; leave out {', '.join(given)}", key="--kc")
        values = parse_kc_list(kc_list)
        return KcGrid(min(values), max(values), len(values), values=values)
    if step is not None and points is not None:
        raise ConfigError("give either --step or --points, not both", key="--step")
    start = DEFAULT_FROM if kc_from is None else float(kc_from)
    stop = DEFAULT_TO if kc_to is None else float(kc_to)
    for name, value in (("--from", start), ("--to", stop)):
        if not (math.isfinite(value) and abs(value) <= KC_MAX):
            raise ConfigError(f"must be a finite number from {-KC_MAX:g} to {KC_MAX:g}, got {value:g}", key=name)
    if start > stop:
        raise ConfigError(f"reversed range: --from {start:g} lies above --to {stop:g}; swap them",
                          key="--from")
    if start == stop:
        raise ConfigError(f"empty range: --from and --to are both {start:g}; give --to above --from, "
                          f"or --kc {start:g} for that one value", key="--to")
    if points is not None:
        if points < 2:
            raise ConfigError(f"must be at least 2 (the two ends of the range), got {points}; "
                              "use --kc for a single value", key="--points")
        _check_count(points, "--points")
        return KcGrid(start, stop, int(points))
    step = DEFAULT_STEP if step is None else float(step)
    if not (math.isfinite(step) and step > 0.0):
        raise ConfigError(f"must be a positive number, got {step:g}", key="--step")
    intervals = (stop - start) / step
    _check_count(intervals + 1.0, "--step")
    return KcGrid(start, stop, int(math.floor(intervals * (1.0 + 1e-12) + 1e-9)) + 1, step=step)


def parse_kc_list(text: str) -> tuple[float, ...]:
    """K_c values from '2.5,3,3.5' (commas and/or spaces)."""
    tokens = [t for t in re.split(r"[\s,;]+", text.strip()) if t]
    if not tokens:
        raise ConfigError("empty list; give K_c values such as --kc 2.5,3,3.5", key="--kc")
    values = []
    for token in tokens:
        try:
            value = float(token)
        except ValueError:
            raise ConfigError(f"{token!r} is not a number; give a comma-separated list such as "
                              "--kc 2.5,3,3.5", key="--kc") from None
        if not (math.isfinite(value) and abs(value) <= KC_MAX):
            raise ConfigError(f"{token!r} is not a finite number from {-KC_MAX:g} to {KC_MAX:g}", key="--kc")
        values.append(value)
    _check_count(len(values), "--kc")
    return tuple(values)


def _check_count(count: float, key: str) -> None:
    if not count <= MAX_POINTS:
        shown = f"{count:.3g}" if math.isfinite(count) else "infinitely many"
        raise ConfigError(
            f"the sweep would have {shown} points; more than {MAX_POINTS:.0e} are refused (memory: a "
            "row is about 200 B in memory and 1 kB as JSON/CSV, so 10^8 rows are tens of GB); narrow "
            "the range or coarsen the step", key=key)


@dataclass(frozen=True)
class SweepRows:
    """A block of the sweep table: corrected Eq. (40) beside the as-run model (c).

    eq40: the Eq. (40) columns (see KcSweep; ideal current loop, ideal PID). as_run: whether the
    as-run columns were computed (False: they are NaN/False and print as null). poles_as_run
    (n, n_states) complex [rad/s], s = ln z / T_gap, slowest first; poles_as_run_z the same in the
    z-plane; stable_as_run: all |z| < 1; zeta/fn [Hz]/fd [Hz]_as_run: the least-damped mode as
    ``levtune design`` reports it (the slowest real pole when none oscillates).
    """

    eq40: KcSweep
    as_run: bool
    poles_as_run: np.ndarray
    poles_as_run_z: np.ndarray
    stable_as_run: np.ndarray
    zeta_as_run: np.ndarray
    fn_as_run: np.ndarray
    fd_as_run: np.ndarray

    def __len__(self) -> int:
        return len(self.eq40)


class _HeldTiming(TypedDict, total=False):
    """The timing keywords of sweep_eq40 and kc_real_pair: none (retuned) or both (held) [s]."""

    tv_held: float
    tn_held: float


class Sweeper:
    """The sweep of one design: Eq. (40) rows, as-run rows and boundaries, held or retuned."""

    def __init__(self, design, retune: bool = False) -> None:
        op, gap = design.operating_point, design.gap_loop
        pid = gap.pid if gap is not None else None
        if gap is None or pid is None or gap.method != "oscillator-pid":
            what = (f"gap loop is {gap.method!r}" if gap is not None else
                    "controller is the zero-power loop [zero_power]")
            raise ConfigError(
                f"sweep-kc sweeps the spring-constant factor K_c of the oscillator PID (paper 000); this "
                f"config's {what}, which has no K_c", key="gap_loop.method" if gap is not None else "zero_power")
        self.design = design
        self.retune = bool(retune)
        self.plant = (op.mass, op.k_i, op.k_x)
        self.tn_over_tv = float(design.config.gap_loop.tn_over_tv)
        self.kc_design = float(pid.kc)
        self.timing: _HeldTiming = {} if retune else {"tv_held": float(pid.tv), "tn_held": float(pid.tn)}
        self._model = None
        self._affine: tuple | None = None

    @property
    def timing_name(self) -> str:
        return "retuned" if self.retune else "held"

    @property
    def model(self):
        """The design's as-run LoopModel (c)."""
        if self._model is None:
            self._model = assembly.as_run_model(self.design.loop_parts)
        return self._model

    def as_run_available(self, rows: int) -> bool:
        """Whether as-run columns are computed for a table of ``rows`` rows: always, since every
        row is one controller on the engine's K_c axis (held or retuned timing alike)."""
        return True

    # -- Eq. (40) -------------------------------------------------------------------------

    def eq40(self, kc) -> KcSweep:
        return sweep_eq40(*self.plant, kc, self.tn_over_tv, **self.timing)

    # -- as run ---------------------------------------------------------------------------

    def controllers(self, k_pid, tv, tn):
        """The design's as-run loop with the PID gains of every row on one batch axis (the K_c
        axis of ``loop.batch``): K_PID, T_V, T_N arrays of one shape."""
        gains = dataclasses.replace(self.design.gains, k_pid=np.asarray(k_pid, float), tv=np.asarray(tv, float),
                                    tn=np.asarray(tn, float))
        return dataclasses.replace(self.design.loop_parts, cascade=gains)

    def as_run(self, table: KcSweep):
        """As-run closed-loop poles (z-plane, (n, n_states)) and stability verdicts (n,) for the
        rows of ``table``, AS_RUN_CHUNK rows per batch of the engine; rows without a design
        (K_c <= 2 retuned: no T_V) are NaN and unstable."""
        n = len(table)
        n_states = self.model.closed_poles(np.array([1.0])).shape[-1]
        poles = np.full((n, n_states), np.nan + 0j)
        stable = np.zeros(n, dtype=bool)
        ok = self._designed(table)
        affine = self._affine_in_k_pid()
        if affine is not None and ok.size:
            closed = affine[0][:, None] + affine[1][:, None] * table.k_pid[ok][None, :]
            path = np.argsort(table.k_pid[ok], kind="stable")  # the roots move along K_PID
            w = np.empty((ok.size, closed.shape[0] - 1), dtype=complex)
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                w[path] = roots_along(closed[:, path])
                stable[ok] = poly.schur_stable(closed, self.model.dt)
            poles[ok] = w + 1.0 if self.model.dt else w
            return poles, stable
        for begin in range(0, ok.size, AS_RUN_CHUNK):
            rows = ok[begin:begin + AS_RUN_CHUNK]
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                loops = batch.loop_polynomials(self.controllers(table.k_pid[rows], table.tv[rows], table.tn[rows]))
                poles[rows] = loops.closed_poles()
                stable[rows] = loops.stable()
        return poles, stable

    @staticmethod
    def _designed(table: KcSweep) -> np.ndarray:
        """The rows of ``table`` with a design (finite K_PID, positive T_V and T_N)."""
        return np.flatnonzero(np.isfinite(table.k_pid) & np.isfinite(table.tv) & (table.tv > 0.0)
                              & np.isfinite(table.tn) & (table.tn > 0.0))

    def _as_run_path(self, table: KcSweep):
        """The as-run columns of ``table`` in one compiled pass (``loop.roots.affine_path``: the
        roots along the K_PID path, z and s in their canonical order, the least-damped mode and
        the Routh verdict, the operations of ``as_run`` and ``rows``' numpy steps); None at
        retuned timing, for a loop not affine in K_PID, or without the compiled kernel."""
        affine = self._affine_in_k_pid()
        if affine is None:
            return None
        ok = self._designed(table)
        k_pid = table.k_pid[ok]
        path = np.argsort(k_pid, kind="stable")  # the roots move along K_PID
        return affine_path(affine[0], affine[1], k_pid[path], self.model.dt, ok[path], len(table))

    def _affine_in_k_pid(self):
        """(A, B): the as-run closed-loop characteristic polynomial A + K_PID B at held T_V and
        T_N (the gap law's numerators scale with K_PID, its denominators do not: char = dP dK -
        K_PID sum nK_j nP_j), from the engine at K_PID and 2 K_PID; None where the loop is not
        affine in K_PID to 1e-12 of its coefficients (checked at 1.5 K_PID), for the per-row
        engine instead, and at retuned timing. Computed once per sweeper."""
        if self.retune:
            return None
        if self._affine is None:
            self._affine = (self._affine_from_engine(),)
        return self._affine[0]

    def _affine_from_engine(self):
        k = float(self.design.gains.k_pid)
        tv, tn = self.timing["tv_held"], self.timing["tn_held"]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            c = batch.closed_polynomials(self.controllers([k, 2 * k, 1.5 * k], [tv] * 3, [tn] * 3)).closed
        a, b = 2.0 * c[:, 0] - c[:, 1], (c[:, 1] - c[:, 0]) / k
        if not (np.isfinite(c).all() and np.allclose(a + 1.5 * k * b, c[:, 2], rtol=0.0,
                                                       atol=1e-12 * np.abs(c).max())):
            return None
        return a, b

    def _retuned_stable(self, kc) -> np.ndarray:
        """As-run stability of the design retuned at each K_c (bool, shape of kc)."""
        kc = np.asarray(kc, dtype=float)
        flat = kc.reshape(-1)
        out = np.zeros(flat.shape, dtype=bool)
        pid = oscillator_pid(*self.plant, flat, self.tn_over_tv)
        # one design per K_c: the fields are arrays like flat (oscillator_pid broadcasts)
        k_pid, tv, tn = (np.broadcast_to(np.asarray(v, float), flat.shape) for v in (pid.k_pid, pid.tv, pid.tn))
        ok = (flat > 2.0) & np.isfinite(flat)
        if ok.any():
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                out[ok] = batch.verdicts(self.controllers(k_pid[ok], tv[ok], tn[ok]))
        return out.reshape(kc.shape)

    def rows(self, kc, as_run: bool = True) -> SweepRows:
        """The table for the K_c values ``kc`` (1-D)."""
        table = self.eq40(kc)
        n = len(table)
        fused = self._as_run_path(table) if as_run else None
        if fused is not None:
            return SweepRows(table, True, fused.poles_s, fused.poles_z, fused.stable, fused.zeta, fused.fn,
                             fused.fd)
        if as_run:
            z, verdict = self.as_run(table)
        else:
            z, verdict = np.full((n, 0), np.nan + 0j), np.zeros(n, dtype=bool)
        with np.errstate(invalid="ignore", divide="ignore"):  # z = 0 (pure delays): s = -inf
            s = poles_to_s(z, self.model.dt if as_run else 0.0)
        order = pole_order(s)
        s = np.take_along_axis(s, order, axis=-1)
        z = np.take_along_axis(z, order, axis=-1)
        zeta, fn, fd = least_damped_mode(s)
        stable = verdict & as_run  # the engine's verdict; NaN rows: False
        return SweepRows(table, bool(as_run), s, z, stable, zeta, fn, fd)

    # -- boundaries -----------------------------------------------------------------------

    def boundaries(self) -> "Boundaries":
        """The table's K_c boundaries, each located by root finding on its exact condition."""
        d = self.design
        real_pair = float(kc_real_pair(*self.plant, self.tn_over_tv, **self.timing))
        if self.retune:
            limit = float(eq40_stability_limit_retuned(self.tn_over_tv))
            interval = self._retuned_interval()
        else:
            limit = float(d.kc_stability_limit)
            low, high = d.kc_stability_interval
            interval = (float(low), float(high))
        pid = d.gap_loop.pid
        return Boundaries(self.timing_name, self.kc_design, float(pid.tv), float(pid.tn),
                          self.tn_over_tv, limit, interval, real_pair)

    def _retuned_interval(self, tol: float = 1e-8) -> tuple[float, float]:
        """K_c interval around the design in which the as-run loop, retuned at every K_c, is
        stable: bracketed on a geometric scan, then multisection on the exact eigenvalue test.
        The lower end is 2 at most (no design below); inf if stable to K_c = 1000."""
        kc0 = self.kc_design
        below = 2.0 + (kc0 - 2.0) * np.geomspace(1.0, 1e-6, 41)[1:]
        above = 1.0 + (kc0 - 1.0) * np.geomspace(1.0, 1e3 / (kc0 - 1.0), 61)[1:]

        def edge(grid, outside):
            ok = self._retuned_stable(grid)
            if ok.all():
                return outside
            j = int(np.argmin(ok))
            inner = kc0 if j == 0 else float(grid[j - 1])
            lo, hi = bisect_boundary(self._retuned_stable, min(inner, grid[j]), max(inner, grid[j]),
                                     tol, batch=8)
            return float(lo if grid[j] > kc0 else hi)  # the stable end of the final bracket

        return edge(below, 2.0), edge(above, math.inf)


def least_damped_mode(s):
    """Per row of s-plane poles (n, k): zeta [-], fn [Hz], fd [Hz] of the least-damped
    oscillatory pole, or of the slowest real pole when none oscillates (loops.dominant_mode,
    vectorised). NaN for rows without finite poles."""
    s = np.asarray(s, dtype=complex)
    n = s.shape[0]
    if s.shape[-1] == 0:
        nan = np.full(n, np.nan)
        return nan, nan.copy(), nan.copy()
    finite = np.isfinite(s)
    magnitude = np.where(finite, np.abs(s), np.nan)
    oscillatory = finite & (np.abs(s.imag) > 1e-9 * np.maximum(np.nan_to_num(magnitude), 1.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta_all = -s.real / magnitude
    i_osc = np.argmin(np.where(oscillatory, zeta_all, np.inf), axis=-1)
    i_real = np.argmax(np.where(finite, s.real, -np.inf), axis=-1)
    i = np.where(oscillatory.any(axis=-1), i_osc, i_real)
    p = np.take_along_axis(s, i[:, None], axis=-1)[:, 0]
    any_finite = finite.any(axis=-1)
    magnitude = np.abs(p)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = np.where(any_finite & (magnitude > 0), -p.real / magnitude, np.nan)
    fn = np.where(any_finite, magnitude / (2 * np.pi), np.nan)
    fd = np.where(any_finite, np.abs(p.imag) / (2 * np.pi), np.nan)
    return zeta, fn, fd


@dataclass(frozen=True)
class Boundaries:
    """K_c boundaries of a sweep table [-], each for the table's timing ("held" or "retuned").

    kc_stability_limit: lowest stable K_c of corrected Eq. (40) (held: 2 + m/(|k_delta| T_V T_N),
    Design.kc_stability_limit; retuned: gap.eq40_stability_limit_retuned); there is no upper
    limit. kc_stability_interval_as_run: the model (c) interval (held: Design.kc_stability_interval;
    retuned: located here). kc_real_pair: where the complex pair of Eq. (40) turns real.
    tv, tn [s] are the design's (held) values.
    """

    timing: str
    kc_design: float
    tv: float
    tn: float
    tn_over_tv: float
    kc_stability_limit: float
    kc_stability_interval_as_run: tuple[float, float]
    kc_real_pair: float
