"""``levtune sweep-kc``: the K_c grid, the sweep table with the as-run model beside corrected
Eq. (40), the table's boundaries, and its output (rich tables, streamed JSON and CSV).

The Eq. (40) columns come from :func:`levtune.synthesis.kc_sweep.sweep_eq40` (closed-form roots, vectorised).
The as-run columns come from the foundation's model (c), ``assembly.as_run_model``:

* held timing (default): T_N, T_V stay at the configured design, so K_PID is proportional to
  (K_c - 1) (Eq. 38 with c = K_c k_delta) and the as-run poles at K_c are
  ``closed_poles((K_c - 1)/(K_c,design - 1))`` of the design's model: one batched eigenvalue
  call per block of :data:`AS_RUN_CHUNK` rows.
* ``--retune``: T_V, T_N change with K_c, so the sampled loop is rebuilt for every distinct K_c
  (about 1 ms each); done for at most :data:`RETUNE_AS_RUN_MAX` rows, beyond that the as-run
  columns are left out (null) and the output says so. What each row then shows is what
  ``levtune design`` would say with ``gap_loop.kc`` set to that K_c.

Every block of rows is computed, written and dropped before the next, so memory stays bounded
for any number of points; the K_c values of a range are generated block by block too.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass

import numpy as np

from levtune.errors import ConfigError
from levtune.loop import assembly
from levtune.loop.lti import poles_to_s
from levtune.report.format import eng, jsonable
from levtune.synthesis.kc_sweep import CHUNK, KcSweep, bisect_boundary, kc_real_pair, sweep_eq40
from levtune.synthesis.oscillator_pid import eq40_stability_limit_retuned, oscillator_pid

DEFAULT_FROM, DEFAULT_TO, DEFAULT_STEP = 2.5, 4.5, 0.5
"""Default range: paper 000 Fig. 11 (K_c = 2.5 ... 4.5 in steps of 0.5)."""

MAX_POINTS = 10**8
"""Largest sweep accepted. Rows are streamed in blocks, but a row of the table is about 200 B in
memory (500 B with the as-run poles) and 0.5-1.5 kB as JSON/CSV text: 10^8 rows are 20-50 GB
wherever they are held or written, and about a minute of Eq. (40) arithmetic even under --summary."""

AS_RUN_CHUNK = 10_000
"""Rows per batched as-run eigenvalue call (bounds the (rows, n, n) matrix batch)."""

OUTPUT_BLOCK = 2_000
"""Rows per block of streamed JSON/CSV output (the text of a block is a few MB)."""

RETUNE_AS_RUN_MAX = 10_000
"""With --retune, most rows for which the as-run loop is rebuilt row by row (about 1 ms each)."""

TABLE_ROWS_MAX = 200
"""Most rows printed as a terminal table; longer sweeps show evenly spaced rows (JSON/CSV: all)."""

PLOT_KC_MAX = 2000
"""Most K_c values drawn in the pole-zero map (evenly spaced); the plot says when it subsamples."""

ROW_BLOCK = 4 * CHUNK
"""K_c values per block of the Eq. (40)-only pass of --summary."""

PAPER_STABILITY = "the paper states K_c > 2 (Sec. 3.2, 4.2); ERRATA 000-6"
PAPER_REAL_PAIR = ("paper Sec. 4.2 / Fig. 11: 'for K_c = 4.0 the complex conjugated poles become poles "
                   "on the real axis' (sampled every 0.5: complex at 3.5, real at 4.0)")


# ---------------------------------------------------------------------------------------------
# The K_c axis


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
        if not math.isfinite(value):
            raise ConfigError(f"must be a finite number, got {value:g}", key=name)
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
        if not math.isfinite(value):
            raise ConfigError(f"{token!r} is not a finite number", key="--kc")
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


# ---------------------------------------------------------------------------------------------
# Rows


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


class Sweeper:
    """The sweep of one design: Eq. (40) rows, as-run rows and boundaries, held or retuned."""

    def __init__(self, design, retune: bool = False) -> None:
        op, pid = design.operating_point, design.gap_loop.pid
        if pid is None or design.gap_loop.method != "oscillator-pid":
            raise ConfigError(
                f"sweep-kc sweeps the spring-constant factor K_c of the oscillator PID (paper 000); this "
                f"config's gap loop is {design.gap_loop.method!r}, which has no K_c", key="gap_loop.method")
        self.design = design
        self.retune = bool(retune)
        self.plant = (op.mass, op.k_i, op.k_x)
        self.tn_over_tv = float(design.config.gap_loop.tn_over_tv)
        self.kc_design = float(pid.kc)
        self.timing = {} if retune else {"tv_held": float(pid.tv), "tn_held": float(pid.tn)}
        self._model = None

    @property
    def timing_name(self) -> str:
        return "retuned" if self.retune else "held"

    @property
    def model(self):
        """The design's as-run LoopModel (c)."""
        if self._model is None:
            self._model = assembly.as_run_model(self.design.loop_parts)
        return self._model

    @property
    def rebuilds(self) -> bool:
        """Whether the as-run loop is rebuilt per K_c: retuned timing, or a DOB, which reads the
        applied command, so that scaling K_PID is not scaling the loop gain at the break."""
        return self.retune or self.design.loop_parts.dob is not None

    def as_run_available(self, rows: int) -> bool:
        """Whether as-run columns are computed for a table of ``rows`` rows."""
        return not self.rebuilds or rows <= RETUNE_AS_RUN_MAX

    # -- Eq. (40) -------------------------------------------------------------------------

    def eq40(self, kc) -> KcSweep:
        return sweep_eq40(*self.plant, kc, self.tn_over_tv, **self.timing)

    # -- as run ---------------------------------------------------------------------------

    def as_run_z(self, table: KcSweep) -> np.ndarray:
        """As-run closed-loop poles (z-plane) for the rows of ``table``, shape (n, n_states)."""
        n = len(table)
        n_states = self.model.closed_poles(np.array([1.0])).shape[-1]
        out = np.full((n, n_states), np.nan + 0j)
        if not self.rebuilds:
            k = (table.kc - 1.0) / (self.kc_design - 1.0)
            for begin in range(0, n, AS_RUN_CHUNK):
                part = k[begin:begin + AS_RUN_CHUNK]
                ok = np.isfinite(part)
                out[begin:begin + part.size][ok] = self.model.closed_poles(part[ok])
            return out
        # Retuned (T_V, T_N differ per row) or with a DOB: the sampled loop is rebuilt per
        # distinct K_c (bounded by RETUNE_AS_RUN_MAX; no design for K_c <= 2).
        kc_unique, first, inverse = np.unique(table.kc, return_index=True, return_inverse=True)
        poles = np.full((kc_unique.size, n_states), np.nan + 0j)
        for j, i in enumerate(first):
            if np.isfinite(table.tv[i]) and table.tv[i] > 0.0:
                poles[j] = self._retuned_model(table.k_pid[i], table.tv[i], table.tn[i]).closed_poles(
                    np.array([1.0]))[0]
        return poles[inverse.reshape(-1)]

    def _retuned_model(self, k_pid, tv, tn):
        gains = dataclasses.replace(self.design.gains, k_pid=float(k_pid), tv=float(tv), tn=float(tn))
        return assembly.as_run_model(dataclasses.replace(self.design.loop_parts, cascade=gains))

    def _retuned_stable(self, kc) -> np.ndarray:
        """As-run stability of the design retuned at each K_c (bool, shape of kc)."""
        kc = np.asarray(kc, dtype=float)
        flat = kc.reshape(-1)
        out = np.zeros(flat.shape, dtype=bool)
        pid = oscillator_pid(*self.plant, flat, self.tn_over_tv)
        for i, value in enumerate(flat):
            if value > 2.0 and np.isfinite(value):
                z = self._retuned_model(pid.k_pid[i], pid.tv[i], pid.tn[i]).closed_poles(np.array([1.0]))
                out[i] = bool(np.all(np.abs(z) < 1.0))
        return out.reshape(kc.shape)

    def rows(self, kc, as_run: bool = True) -> SweepRows:
        """The table for the K_c values ``kc`` (1-D)."""
        table = self.eq40(kc)
        n = len(table)
        if as_run:
            z = self.as_run_z(table)
        else:
            z = np.full((n, 0), np.nan + 0j)
        with np.errstate(invalid="ignore", divide="ignore"):  # z = 0 (pure delays): s = -inf
            s = poles_to_s(z, self.model.dt if as_run else 0.0)
        order = _pole_order(s)
        s = np.take_along_axis(s, order, axis=-1)
        z = np.take_along_axis(z, order, axis=-1)
        zeta, fn, fd = least_damped_mode(s)
        stable = np.all(np.abs(z) < 1.0, axis=-1) & as_run  # NaN rows: False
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
            interval = tuple(float(v) for v in d.kc_stability_interval)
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


def _pole_order(s) -> np.ndarray:
    """Per row: slowest first (largest real part), the positive-imaginary member of a pair first
    (the order of ``levtune design``'s pole table)."""
    real = np.where(np.isfinite(s.real), s.real, -np.inf)
    return np.lexsort((-s.imag, -real), axis=-1)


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


# ---------------------------------------------------------------------------------------------
# Boundaries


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

    def json(self) -> dict:
        return jsonable({
            "kc_stability_limit": self.kc_stability_limit,
            "kc_stability_interval_as_run": list(self.kc_stability_interval_as_run),
            "kc_real_pair": self.kc_real_pair,
            "timing": self.timing,
        })


def boundary_lines(b: Boundaries) -> list[str]:
    """The boundary lines printed below the table (rich markup-free text)."""
    if b.timing == "held":
        head = (f"Boundaries (T_V = {eng(b.tv, 's')}, T_N = {eng(b.tn, 's')} held; each located to "
                "1e-6 by root finding on its exact condition, not read off the grid):")
        eq40 = "Hurwitz condition of the cubic"
        as_run = "K_PID scaled with T_N, T_V held"
    else:
        head = (f"Boundaries (T_V, T_N = {b.tn_over_tv:g} T_V retuned at every K_c; each located to "
                "1e-6 by root finding on its exact condition, not read off the grid):")
        eq40 = "Hurwitz condition, independent of the plant"
        as_run = "sampled loop rebuilt per K_c"
    lo, hi = b.kc_stability_interval_as_run
    upper = "no upper limit found up to K_c = 1000" if math.isinf(hi) else f"{hi:.6f}"
    real = (f"{b.kc_real_pair:.6f}" if math.isfinite(b.kc_real_pair)
            else "never in K_c = 2 … 100")
    return [
        head,
        f"  Eq. 40 stable for K_c > {b.kc_stability_limit:.6f}  (lower limit only; {eq40}; "
        f"{PAPER_STABILITY})",
        f"  as run (c) stable for K_c in [{lo:.6f}, {upper}]  ({as_run}; the sampled loop also "
        "fails for large K_c)",
        f"  Eq. 40 complex pair turns real at K_c = {real}  ({PAPER_REAL_PAIR})",
    ]


# ---------------------------------------------------------------------------------------------
# JSON and CSV (streamed block by block)

ROW_KEYS = ("kc", "c", "d", "k_pid", "tv", "tn", "target_zeta", "target_f0", "target_fd", "poles",
            "zeros", "cl_zeta", "cl_fn", "cl_fd", "dominant", "stable", "all_real", "poles_as_run",
            "poles_as_run_z", "stable_as_run", "cl_zeta_as_run", "cl_fn_as_run", "cl_fd_as_run")
"""Keys of a JSON row (names as in ``levtune design --json``; *_as_run: model (c))."""


def _columns(rows: SweepRows) -> dict:
    """Row columns by key (arrays; as-run ones None when not computed)."""
    t = rows.eq40
    cols = {k: getattr(t, k) for k in ROW_KEYS[:17]}
    if rows.as_run:
        cols.update(poles_as_run=rows.poles_as_run, poles_as_run_z=rows.poles_as_run_z,
                    stable_as_run=rows.stable_as_run, cl_zeta_as_run=rows.zeta_as_run,
                    cl_fn_as_run=rows.fn_as_run, cl_fd_as_run=rows.fd_as_run)
    else:
        cols.update(dict.fromkeys(ROW_KEYS[17:]))
    return cols


def _float_cells(a) -> list[str]:
    """Flat list of JSON number texts of a float array (repr, as json.dumps writes floats),
    'null' for NaN and infinities."""
    flat = np.asarray(a, dtype=float).reshape(-1)
    cells = list(map(repr, flat.tolist()))
    for j in np.flatnonzero(~np.isfinite(flat)).tolist():
        cells[j] = "null"
    return cells


def _json_cells(values, n) -> list[str]:
    """JSON texts of one column for n rows, encoded like report.jsonable + json.dumps:
    complex -> [re, im], NaN/inf -> null, booleans true/false; None (not computed) -> null."""
    if values is None:
        return ["null"] * n
    a = np.asarray(values)
    if a.dtype == bool:
        return np.where(a, "true", "false").tolist()
    if np.iscomplexobj(a):
        pairs = [f"[{r}, {i}]" for r, i in zip(_float_cells(a.real), _float_cells(a.imag))]
    else:
        pairs = _float_cells(a)
    if a.ndim == 1:
        return pairs
    k = a.shape[1]
    return ["[" + ", ".join(pairs[j * k:(j + 1) * k]) + "]" for j in range(n)]


_ROW_TEMPLATE = "{" + ", ".join(f'"{key}": %s' for key in ROW_KEYS) + "}"


def json_lines(rows: SweepRows) -> list[str]:
    """The JSON rows of a block, one text per row (the text json.dumps gives for
    report.jsonable of the row; built column by column for speed)."""
    n = len(rows)
    cols = _columns(rows)
    return [_ROW_TEMPLATE % cells for cells in zip(*(_json_cells(cols[k], n) for k in ROW_KEYS))]


def write_json(out, sweeper: Sweeper, grid: KcGrid, bounds: Boundaries, *, summary=None) -> None:
    """``sweep-kc --json``: {"rows": [...], boundaries..., "timing", "points", "notes"}, one row
    per line, streamed block by block. With ``summary`` (a dict of counts) the rows are left out."""
    head = {}
    if summary is None:
        as_run = sweeper.as_run_available(len(grid))
        out.write('{"rows": [')
        first = True
        for kc in grid.blocks(OUTPUT_BLOCK):
            text = ",\n".join(json_lines(sweeper.rows(kc, as_run)))
            if text:
                out.write(("\n" if first else ",\n") + text)
                first = False
        out.write("\n],\n")
    else:
        as_run = False
        head.update(summary)
    tail = {**bounds.json(), "points": len(grid), **head, "notes": notes(sweeper, len(grid), as_run, summary is not None)}
    body = json.dumps(tail, indent=2, allow_nan=False)
    out.write(body[1:] if summary is None else body)
    out.write("\n")


def notes(sweeper: Sweeper, rows: int, as_run: bool, summary: bool) -> list[str]:
    """What the reader of a sweep must know about its as-run columns."""
    out = []
    if summary:
        out.append("--summary: Eq. 40 rows computed and counted, not printed; as-run poles per row "
                   "not computed (the as-run interval is located exactly all the same)")
    elif not as_run:
        out.append(f"as-run columns omitted: with --retune the sampled loop is rebuilt for every K_c "
                   f"(about 1 ms each), done for at most {RETUNE_AS_RUN_MAX} rows; this sweep has {rows}")
    if sweeper.retune:
        out.append("T_V, T_N retuned at every K_c (Eqs. 28, 32; T_N = tn_over_tv T_V): zeros move, "
                   "each as-run row is the design levtune design would give at that K_c")
    else:
        out.append("T_V, T_N held at the configured design (Fig. 11): zeros fixed, K_PID follows K_c "
                   "(Eq. 38), as-run poles of the design's model with its gain scaled")
    return out


def csv_header(n_states: int) -> list[str]:
    cols = ["kc", "c", "d", "k_pid", "tv", "tn", "target_zeta", "target_f0", "target_fd"]
    cols += [f"pole{i}_{p}" for i in (1, 2, 3) for p in ("re", "im")]
    cols += [f"zero{i}_{p}" for i in (1, 2) for p in ("re", "im")]
    cols += ["cl_zeta", "cl_fn", "cl_fd", "dominant_re", "dominant_im", "stable", "all_real"]
    cols += [f"pole_as_run{i}_{p}" for i in range(1, n_states + 1) for p in ("re", "im")]
    cols += [f"pole_as_run_z{i}_{p}" for i in range(1, n_states + 1) for p in ("re", "im")]
    cols += ["stable_as_run", "cl_zeta_as_run", "cl_fn_as_run", "cl_fd_as_run"]
    return cols


def _csv_cells(values, n, width):
    """Columns of text cells for one key: floats as repr ('nan' for NaN), booleans true/false,
    complex as re, im columns; not computed: empty cells."""
    if values is None:
        return [[""] * n for _ in range(width)]
    a = np.asarray(values)
    if a.dtype == bool:
        return [np.where(a, "true", "false").tolist()]
    if a.ndim == 1:
        a = a[:, None]
    if np.iscomplexobj(a):
        a = np.stack([a.real, a.imag], axis=-1).reshape(n, -1)
    return [list(map(repr, col)) for col in a.T.tolist()]  # repr: 'nan' for NaN


def write_csv(out, sweeper: Sweeper, grid: KcGrid) -> bool:
    """``sweep-kc --csv``: one line per row, complex values as re/im columns, streamed. Returns
    whether the as-run columns were computed (empty cells otherwise)."""
    n_states = sweeper.model.closed_poles(np.array([1.0])).shape[-1]
    header = csv_header(n_states)
    out.write(",".join(header) + "\n")
    as_run = sweeper.as_run_available(len(grid))
    widths = {"poles": 6, "zeros": 4, "dominant": 2, "poles_as_run": 2 * n_states,
              "poles_as_run_z": 2 * n_states}
    for kc in grid.blocks(OUTPUT_BLOCK):
        rows = sweeper.rows(kc, as_run)
        n = len(rows)
        cols = _columns(rows)
        cells = []
        for key in ROW_KEYS:
            cells += _csv_cells(cols[key], n, widths.get(key, 1))
        out.write("".join(",".join(line) + "\n" for line in zip(*cells)))
    return as_run


def summary_counts(sweeper: Sweeper, grid: KcGrid) -> dict:
    """--summary: compute every Eq. (40) row (blocks of ROW_BLOCK) and keep only counts."""
    stable = real = 0
    for kc in grid.blocks(ROW_BLOCK):
        table = sweeper.eq40(kc)
        stable += int(np.count_nonzero(table.stable))
        real += int(np.count_nonzero(table.all_real))
    return {"stable_rows": stable, "all_real_rows": real}


# ---------------------------------------------------------------------------------------------
# Terminal tables


def shown_indices(count: int, limit: int = TABLE_ROWS_MAX) -> np.ndarray:
    """Row indices printed for a table of ``count`` rows: all, or ``limit`` evenly spaced."""
    if count <= limit:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, limit)).astype(np.int64))


def _pole_text(p, digits: int = 4) -> str:
    if not np.isfinite(p):
        return "n/a"
    if p.imag == 0:
        return f"{p.real:.{digits}g}"
    return f"{p.real:.{digits}g} ± j{abs(p.imag):.{digits}g}"


def _pair_text(a, b) -> str:
    if not (np.isfinite(a) and np.isfinite(b)):
        return "n/a"
    if a.imag != 0:
        return _pole_text(a)
    return f"{a.real:.4g}, {b.real:.4g}"


def _zeta(value) -> str:
    return "n/a" if not np.isfinite(value) else f"{value:.4f}"


_PREFIX = {-6: "µ", -3: "m", 0: "", 3: "k", 6: "M"}


def _scaled(values, unit: str):
    """A column in one engineering prefix chosen from its largest finite magnitude:
    (header unit, cell texts)."""
    values = np.asarray(values, dtype=float)
    finite = np.abs(values[np.isfinite(values)])
    top = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    exponent = int(min(max(math.floor(math.log10(top) / 3) * 3, -6), 6))
    scale = 10.0**exponent
    return f"{_PREFIX[exponent]}{unit}", ["n/a" if not np.isfinite(v) else f"{v / scale:.4g}"
                                         for v in values.tolist()]


def _freqs(fn, fd) -> str:
    return "n/a" if not np.isfinite(fn) else f"{fn:.4g} / {fd:.4g}"


def _table(title: str, columns):
    """A compact rich table; title and headers are plain text (no markup: '[Hz]' stays)."""
    from rich import box
    from rich.table import Table
    from rich.text import Text

    table = Table(title=Text(title), title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in columns:
        table.add_column(Text(col), justify="right")
    return table


def sweep_tables(rows: SweepRows, total: int, sweeper: Sweeper):
    """The rich tables of ``levtune sweep-kc`` for the printed rows (``total`` in the sweep)."""
    t = rows.eq40
    n = len(rows)
    shown = "" if n == total else f" — {n} of {total} rows, evenly spaced (--csv/--json hold all)"
    held = not sweeper.retune
    pid = sweeper.design.gap_loop.pid
    timing = (f"T_V = {eng(pid.tv, 's')}, T_N = {eng(pid.tn, 's')} held at the design" if held
              else f"T_V by Eqs. 28, 32 and T_N = {sweeper.tn_over_tv:g} T_V retuned per row")
    kc = [f"{v:g}" for v in t.kc.tolist()]
    tables = []

    columns = [("K_c", kc), _scaled(t.c, "N/m"), _scaled(t.d, "N·s/m"), _scaled(t.k_pid, "A/m")]
    names = ["K_c", "c", "d", "K_PID"]
    if not held:
        columns += [_scaled(t.tv, "s"), _scaled(t.tn, "s")]
        names += ["T_V", "T_N"]
    columns += [("", [_zeta(v) for v in t.target_zeta]), _scaled(t.target_f0, "Hz"),
                _scaled(t.target_fd, "Hz")]
    names += ["target ζ", "target f0", "target f_d"]
    a = _table(f"Design at each K_c (Eqs. 27-38; {timing}) and its target oscillator (Eqs. 33-35, "
               f"what Table 2 prints — not closed-loop poles){shown}",
               [f"{name} [{unit}]" if unit and name != "K_c" else name
                for name, (unit, _) in zip(names, columns)])
    for cells in zip(*(c for _, c in columns)):
        a.add_row(*cells)
    tables.append(a)

    zeros = ""
    if held and n and np.all(np.isfinite(t.zeros[0])):
        zeros = f"; zeros fixed at {_pair_text(t.zeros[0, 0], t.zeros[0, 1])} rad/s"
    cols = ["K_c", "real pole", "pair (or two real)"] + ([] if held else ["zeros"])
    cols += ["pair ζ", "pair f_n / f_d [Hz]", "dominant", "stable"]
    b = _table("Closed loop of corrected Eq. 40 (ideal current loop, ideal PID with the derivative on "
               f"the error, as in Fig. 11; ERRATA 000-1), poles in rad/s{zeros}", cols)
    for i in range(n):
        cells = [kc[i], _pole_text(t.poles[i, 0]), _pair_text(t.poles[i, 1], t.poles[i, 2])]
        if not held:
            cells.append(_pair_text(t.zeros[i, 0], t.zeros[i, 1]))
        if t.all_real[i]:
            cells += ["real", "real"]
        else:
            cells += [_zeta(t.cl_zeta[i]), _freqs(t.cl_fn[i], t.cl_fd[i])]
        cells += [_pole_text(t.dominant[i], 3), "yes" if t.stable[i] else "NO"]
        b.add_row(*cells)
    tables.append(b)

    c = _table("As run, model (c) — sampled loops, delays, derivative filter, applied gains; this "
               "model decides (least-damped mode as in levtune design)",
               ("K_c", "stable as run", "least-damped ζ", "f_n / f_d [Hz]", "slowest pole [rad/s]"))
    for i in range(n):
        if not rows.as_run:
            c.add_row(kc[i], "not computed", "", "", "")
            continue
        c.add_row(kc[i], "yes" if rows.stable_as_run[i] else "NO", _zeta(rows.zeta_as_run[i]),
                  _freqs(rows.fn_as_run[i], rows.fd_as_run[i]), _pole_text(rows.poles_as_run[i, 0]))
    tables.append(c)
    return tables


# ---------------------------------------------------------------------------------------------
# Plot


def plot_pole_zero(sweeper: Sweeper, grid: KcGrid, bounds: Boundaries, path) -> None:
    """The pole-zero map of Fig. 11 for this sweep (matplotlib imported only here)."""
    from levtune.report import plots

    idx = shown_indices(len(grid), PLOT_KC_MAX)
    table = sweeper.eq40(grid.at(idx))
    marks = []
    if math.isfinite(bounds.kc_stability_limit):
        marks.append((f"K_c = {bounds.kc_stability_limit:.4f}: stability limit (pair on the jω axis)",
                      sweeper.eq40([bounds.kc_stability_limit]).poles[0]))
    if math.isfinite(bounds.kc_real_pair):
        marks.append((f"K_c = {bounds.kc_real_pair:.4f}: pair turns real",
                      sweeper.eq40([bounds.kc_real_pair]).poles[0]))
    subsampled = (f"\n{idx.size} of {len(grid)} K_c values drawn (evenly spaced)"
                  if idx.size < len(grid) else "")
    name = sweeper.design.config.actuator.name
    timing = "T_V, T_N held" if not sweeper.retune else "T_V, T_N retuned"
    plots.pole_zero_map(
        table.kc, table.poles, table.zeros, path, marks=marks, zeros_fixed=not sweeper.retune,
        title=f"Corrected Eq. 40 (ideal current loop) — {name}, {timing}{subsampled}",
    )
