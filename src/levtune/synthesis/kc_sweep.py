"""Vectorised K_c sweep of the closed PID air-gap loop, paper 000 Eq. (40) corrected.

Paper 000 Sec. 4.2 (Figs. 10, 11) varies the spring-constant factor K_c (c = K_c k_delta) from 2.5
to 4.5 and reads the poles and zeros of Eq. (40) off a pole-zero plot. This module computes that
table for any number of K_c values with closed-form cubic/quadratic roots on numpy (synthesis.roots; no python-control,
scipy.signal or scipy.optimize: DESIGN.md "Fast start"), and locates the boundaries of the table
(stability limit, the K_c at which the complex pair turns real) by root finding on the exact
condition rather than by reading the grid.

Two timing modes:

* held (``tv_held``/``tn_held`` given): T_V, T_N stay at the configured design's values while only
  K_PID follows K_c. The zeros of Eq. (40) then stay fixed, as in Fig. 11, and the loop is stable
  only above K_c,min = 2 + m/(|k_delta| T_V T_N) (ERRATA 000-6).
* retuned (both None): every K_c gets its own design, T_V by Eqs. (28), (32) and
  T_N = (T_N/T_V) T_V; K_c <= 2 has no design (d of Eq. 32 does not exist) and its rows are NaN.

Signs follow the paper (ERRATA, common): k_delta < 0, K_PID < 0, d < 0, target zeta < 0.
"""

from __future__ import annotations

import ctypes
import functools
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from levtune import compiled
from levtune.synthesis.roots import bisect_boundary, cubic_discriminant, cubic_roots, quadratic_roots
from levtune.synthesis.oscillator_pid import (
    eq40_polynomials,
    eq40_stability_limit,
    eq40_stability_limit_retuned,
    oscillator_pid,
)

__all__ = [
    "KcSweep",
    "eq40_discriminant",
    "eq40_stability_limit",
    "eq40_stability_limit_retuned",
    "kc_real_pair",
    "sweep_eq40",
]

CHUNK = 2**14
"""Default number of K_c points processed at once by :func:`sweep_eq40` (bounds temporaries; a
block of 16384 keeps numpy's temporaries in the cache, 2**16 made the table 1.5x slower)."""

_TWO_PI = 2.0 * np.pi


# --------------------------------------------------------------------------------------------
# Eq. (40) over K_c
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KcSweep:
    """Table of paper 000 Eq. (40) (corrected, ERRATA 000-1) over the K_c axis; arrays of length N.

    Design columns (Eqs. 27, 28, 32-35, 38; gap.py): kc [-], c [N/m], d [N s/m] (NaN for K_c < 2),
    k_pid [A/m], tv [s], tn [s], target_zeta [-], target_f0 [Hz], target_fd [Hz] -- the target
    oscillator (m, c, d), NOT the closed-loop poles (ERRATA 000-4).

    Closed loop of Eq. (40): poles (N, 3) complex [rad/s], ordered as in Fig. 11's branches:
    column 0 the lone real pole, columns 1, 2 the pair (positive imaginary part first); when all
    three are real, column 0 is the leftmost and columns 1, 2 the other two, larger first (the
    continuation of the pair). zeros (N, 2) complex [rad/s] of T_N T_V s^2 + T_N s + 1 (larger /
    positive imaginary first; NaN at K_c = 1 where the numerator vanishes). cl_zeta [-],
    cl_fn [Hz], cl_fd [Hz]: damping ratio, natural and damped frequency of the complex pair
    (python-control ``damp`` convention zeta = -Re/|s|), NaN when all poles are real.
    all_real, stable (all Re < 0; False for NaN rows) bool; dominant (N,) complex: the pole with
    the largest real part. held_timing says which timing mode produced the table.
    """

    kc: np.ndarray
    c: np.ndarray
    d: np.ndarray
    k_pid: np.ndarray
    tv: np.ndarray
    tn: np.ndarray
    target_zeta: np.ndarray
    target_f0: np.ndarray
    target_fd: np.ndarray
    poles: np.ndarray
    zeros: np.ndarray
    cl_zeta: np.ndarray
    cl_fn: np.ndarray
    cl_fd: np.ndarray
    all_real: np.ndarray
    dominant: np.ndarray
    stable: np.ndarray
    held_timing: bool

    def __len__(self) -> int:
        return int(self.kc.shape[0])


_ROW_FIELDS = tuple(f.name for f in fields(KcSweep) if f.name != "held_timing")


def _timing(mass, k_i, k_x, kc, tn_over_tv, tv_held, tn_held):
    """Oscillator-PID design at K_c and the (T_V, T_N) [s] that Eq. (40) uses.

    Held when either of tv_held/tn_held is given (the other follows from T_N/T_V); otherwise the
    retuned design's T_V (Eqs. 28, 32) and T_N = (T_N/T_V) T_V, NaN for K_c <= 2 (no design; at
    exactly 2 the design degenerates to T_V = 0 and Eq. 40 loses its s^3 term).
    """
    pid = oscillator_pid(mass, k_i, k_x, kc, tn_over_tv)
    if tv_held is None and tn_held is None:
        tv = np.where(np.asarray(kc) > 2.0, pid.tv, np.nan)
        return pid, tv, tn_over_tv * tv
    tv = tn_held / tn_over_tv if tv_held is None else float(tv_held)
    tn = tn_over_tv * tv if tn_held is None else float(tn_held)
    kc = np.asarray(kc, dtype=float)
    return pid, np.full_like(kc, tv), np.full_like(kc, tn)


FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared", "-std=c99")


@functools.cache
def _library():
    """kc_sweep.c, the pole columns of :func:`_eq40_rows` row by row (``levtune.compiled``); None
    without a C compiler or with LEVTUNE_NO_KERNEL=1, where the numpy code runs."""
    lib = compiled.load("kc_sweep", Path(__file__).with_name("kc_sweep.c").read_text(encoding="utf-8"), (FLAGS,))
    if lib is not None:
        lib.levtune_eq40_poles.restype = None
        lib.levtune_eq40_poles.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * 8
    return lib


_POLE_COLUMNS = {"poles": ((3,), complex), "cl_zeta": ((), float), "cl_fn": ((), float), "cl_fd": ((), float),
                 "all_real": ((), bool), "dominant": ((), complex), "stable": ((), bool)}
"""The columns of :func:`_pole_columns`: (shape of a row, dtype)."""


def _pole_columns(den, out) -> None:
    """The pole columns of Eq. (40) (``_POLE_COLUMNS``) from its denominators den (N, 4), written
    into ``out`` (a dict of C-contiguous arrays of N rows): poles (Fig. 11's branch order),
    all_real, dominant, stable, cl_zeta, cl_fn, cl_fd. By kc_sweep.c where it is built (the same
    operations as the numpy code below, row by row), else by numpy."""
    lib = _library()
    if lib is not None:
        den = np.ascontiguousarray(den, dtype=float)
        lib.levtune_eq40_poles(den.shape[0], den.ctypes.data, *(out[k].ctypes.data for k in (
            "poles", "all_real", "dominant", "stable", "cl_zeta", "cl_fn", "cl_fd")))
        return
    poles = cubic_roots(den[:, 0], den[:, 1], den[:, 2], den[:, 3])

    p0, p1, p2 = (poles[:, k].real.copy() for k in range(3))
    im = poles[:, 1].imag
    all_real = im == 0.0  # False for NaN rows
    # All real: leftmost first, then the other two larger first (median = clip(p0, p2, p1)).
    poles[:, 0].real = np.where(all_real, np.minimum(p0, p2), p0)
    poles[:, 1].real = np.where(all_real, np.maximum(p0, p1), p1)
    poles[:, 2].real = np.where(all_real, np.clip(p0, p2, p1), p2)

    re = poles.real
    dom = np.argmax(re, axis=1)
    dominant = np.take_along_axis(poles, dom[:, None], axis=1)[:, 0]
    pair = poles[:, 1]
    wn = np.where(all_real, np.nan, np.abs(pair))
    stable = np.max(re, axis=1) < 0.0
    columns = dict(poles=poles, cl_zeta=-pair.real / wn, cl_fn=wn / _TWO_PI,
                   cl_fd=np.where(all_real, np.nan, im / _TWO_PI), all_real=all_real, dominant=dominant,
                   stable=stable)
    for k, v in columns.items():
        out[k][...] = v


def _eq40_rows(mass, k_i, k_x, kc, tn_over_tv, tv_held, tn_held, out, rows: slice) -> None:
    """All KcSweep columns for one chunk of K_c values (1-D), written into ``out`` (a dict of
    arrays over the whole table) at ``rows``."""
    pid, tv, tn = _timing(mass, k_i, k_x, kc, tn_over_tv, tv_held, tn_held)
    num, den = eq40_polynomials(mass, k_i, k_x, pid.k_pid, tn, tv)
    out["zeros"][rows] = quadratic_roots(num[:, 0], num[:, 1], num[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        _pole_columns(den, {k: out[k][rows] for k in _POLE_COLUMNS})
    columns = dict(kc=kc, c=pid.c, d=pid.d, k_pid=pid.k_pid, tv=tv, tn=tn, target_zeta=pid.target_zeta,
                   target_f0=pid.target_f0, target_fd=pid.target_fd)
    for k, v in columns.items():
        out[k][rows] = v


def sweep_eq40(mass, k_i, k_x, kc, tn_over_tv, *, tv_held=None, tn_held=None,
               chunk: int = CHUNK) -> KcSweep:
    """Poles, zeros and damping of paper 000 Eq. (40) (corrected) for every K_c in ``kc``.

    Parameters
    ----------
    mass : float
        m [kg].
    k_i, k_x : float
        k_I,Mag [N/A] and k_delta,Mag [N/m] (< 0) of the plant (Eqs. 20, 21). The poles and zeros
        do not depend on k_i (k_I K_PID = (K_c - 1) k_delta); only the k_pid column does.
    kc : array_like
        Spring-constant factors K_c [-] (c = K_c k_delta), flattened to 1-D. K_c <= 2 is allowed.
    tn_over_tv : float
        T_N/T_V [-] (paper: 9).
    tv_held, tn_held : float or None
        Held timing [s] (Fig. 11: the configured design's T_V, T_N; give one and the other
        follows from tn_over_tv). Both None: retune T_V (Eqs. 28, 32) and T_N at every K_c.
    chunk : int
        Points per vectorised block (bounds memory; no per-point Python loop).

    Returns
    -------
    KcSweep
        Read-only arrays over the K_c axis. With held timing, K_c <= 2 rows have d = NaN (Eq. 32
        has no solution) but real poles, and show unstable; with retuned timing those rows are NaN
        and unstable.
    """
    mass, k_i, k_x, tn_over_tv = (float(v) for v in (mass, k_i, k_x, tn_over_tv))
    kc = np.asarray(kc, dtype=float).reshape(-1)
    chunk = max(int(chunk), 1)
    n = kc.shape[0]
    shapes = {k: ((), float) for k in _ROW_FIELDS} | {"zeros": ((2,), complex)} | _POLE_COLUMNS
    out = {k: np.empty((n,) + shape, dtype=dtype) for k, (shape, dtype) in shapes.items()}
    for start in range(0, n, chunk):
        _eq40_rows(mass, k_i, k_x, kc[start:start + chunk], tn_over_tv, tv_held, tn_held, out,
                   slice(start, start + chunk))
    for v in out.values():
        v.setflags(write=False)
    return KcSweep(**{k: out[k] for k in _ROW_FIELDS},
                   held_timing=tv_held is not None or tn_held is not None)


# --------------------------------------------------------------------------------------------
# Boundaries
# --------------------------------------------------------------------------------------------


def eq40_discriminant(mass, k_i, k_x, kc, tn_over_tv, *, tv_held=None, tn_held=None):
    """Scaled discriminant of the denominator of corrected Eq. (40) as a function of K_c [-].

    Positive where all three poles are real, negative where two of them form a complex pair
    (:func:`cubic_discriminant`). Timing as in :func:`sweep_eq40` (held or retuned); NaN for
    retuned K_c <= 2. Broadcasts over every argument except the held times.
    """
    pid, tv, tn = _timing(mass, k_i, k_x, kc, tn_over_tv, tv_held, tn_held)
    _, den = eq40_polynomials(mass, k_i, k_x, pid.k_pid, tn, tv)
    return cubic_discriminant(den[..., 0], den[..., 1], den[..., 2], den[..., 3])


def kc_real_pair(mass, k_i, k_x, tn_over_tv, *, tv_held=None, tn_held=None, kc_lo=2.0,
                 kc_hi=100.0, n_grid=4096, tol=1e-9):
    """K_c [-] at which the complex pole pair of corrected Eq. (40) turns real.

    Paper 000 Sec. 4.2: 'For K_c = 4.0, the complex conjugated poles become poles on the real
    axis' (Fig. 11, sampled every 0.5). The discriminant (:func:`eq40_discriminant`) is
    bracketed on a grid of n_grid points over [kc_lo, kc_hi] at its first change from negative
    (complex pair) to positive (all real) and bisected to tol. Held timing when tv_held/tn_held
    are given (Fig. 11's fixed zeros), retuned otherwise. Broadcasts over mass, k_i, k_x and
    tn_over_tv; NaN where no such change lies on the grid.
    """
    params = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (mass, k_i, k_x, tn_over_tv)))
    mass, k_i, k_x, tn_over_tv = (p[..., None] for p in params)
    grid = np.linspace(kc_lo, kc_hi, n_grid)

    def disc(kc):
        return eq40_discriminant(mass, k_i, k_x, kc, tn_over_tv, tv_held=tv_held, tn_held=tn_held)

    dg = disc(grid)
    turns_real = (dg[..., :-1] < 0.0) & (dg[..., 1:] >= 0.0)
    found = turns_real.any(axis=-1)
    i = np.argmax(turns_real, axis=-1)
    lo, hi = bisect_boundary(disc, grid[i], grid[i + 1], tol, batch=8)
    kc = np.where(found, 0.5 * (lo + hi), np.nan)
    return kc[()] if kc.ndim == 0 else kc
