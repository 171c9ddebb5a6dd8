"""``levtune sweep-kc``: the K_c grid, the sweep table with the as-run model beside corrected
Eq. (40), the table's boundaries, and its output (rich tables, streamed JSON and CSV).

The Eq. (40) columns come from :func:`levtune.synthesis.kc_sweep.sweep_eq40` (closed-form roots, vectorised).
The as-run columns come from model (c) on the batch engine (``loop.batch``): every row is one
controller (K_PID, T_V, T_N of its K_c) on the K_c axis, :data:`AS_RUN_CHUNK` rows per batch, the
verdict from the characteristic polynomial and the poles as its roots:

* held timing (default): T_N, T_V stay at the configured design, so K_PID is proportional to
  (K_c - 1) (Eq. 38 with c = K_c k_delta), the characteristic polynomial is affine in K_PID, and
  one compiled pass takes the rows along the K_c path (``loop.roots.affine_path``: the roots from
  the rows before, the poles in order, the least-damped mode, the Routh verdict);
* ``--retune``: T_V, T_N change with K_c too; what each row shows is what ``levtune design``
  would say with ``gap_loop.kc`` set to that K_c.

Every block of rows is computed, written and dropped before the next, so memory stays bounded
for any number of points; the K_c values of a range are generated block by block too.
"""

from __future__ import annotations

import json
import math

import numpy as np

from levtune.pipeline.kc_sweep import (
    PAPER_REAL_PAIR,
    PAPER_STABILITY,
    Boundaries,
    KcGrid,
    Sweeper,
    SweepRows,
)
from levtune.report.format import eng, jsonable
from levtune.synthesis.kc_sweep import CHUNK

OUTPUT_BLOCK = 2_000
"""Rows per block of streamed JSON/CSV output (the text of a block is a few MB)."""


TABLE_ROWS_MAX = 200
"""Most rows printed as a terminal table; longer sweeps show evenly spaced rows (JSON/CSV: all)."""

PLOT_KC_MAX = 2000
"""Most K_c values drawn in the pole-zero map (evenly spaced); the plot says when it subsamples."""

ROW_BLOCK = 4 * CHUNK
"""K_c values per block of the Eq. (40)-only pass of --summary."""


# ---------------------------------------------------------------------------------------------
# The K_c axis


# ---------------------------------------------------------------------------------------------
# Rows


# ---------------------------------------------------------------------------------------------
# Boundaries


def boundaries_json(b: Boundaries) -> dict:
    """The boundaries in ``sweep-kc --json``."""
    return jsonable({
        "kc_stability_limit": b.kc_stability_limit,
        "kc_stability_interval_as_run": list(b.kc_stability_interval_as_run),
        "kc_real_pair": b.kc_real_pair,
        "timing": b.timing,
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
    tail = {**boundaries_json(bounds), "points": len(grid), **head, "notes": notes(sweeper, len(grid), as_run, summary is not None)}
    body = json.dumps(tail, indent=2, allow_nan=False)
    out.write(body[1:] if summary is None else body)
    out.write("\n")


def notes(sweeper: Sweeper, rows: int, as_run: bool, summary: bool) -> list[str]:
    """What the reader of a sweep must know about its as-run columns."""
    out = []
    if summary:
        out.append("--summary: Eq. 40 rows computed and counted, not printed; as-run poles per row "
                   "not computed (the as-run interval is located exactly all the same)")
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
    for design_row in zip(*(c for _, c in columns)):
        a.add_row(*design_row)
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
