"""Roots of batches of polynomials: companion-matrix eigenvalues, and along a path (a gain swept
along a table) by the compiled Aberth-Ehrlich iteration of roots.c, each polynomial started at
the roots of the one before it (``levtune.compiled``; without a C compiler, or with
LEVTUNE_NO_KERNEL=1, companion-matrix eigenvalues throughout).

:func:`affine_path` is the whole row of a gain sweep of a loop affine in its gain in one compiled
pass (roots, poles in z and s in their canonical order, least-damped mode, Routh verdict), in
segments of :data:`SEGMENT` polynomials spread over OpenMP threads; without the kernel it is
None and the caller runs the numpy code it stands for."""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path
from typing import NamedTuple

import numpy as np

from levtune import compiled
from levtune.loop import polynomial as poly

FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared", "-std=c99")


def companion_roots(c: np.ndarray) -> np.ndarray:
    """Roots (*batch, n) of the polynomials c (n+1, *batch), highest power first: the
    eigenvalues of their companion matrices."""
    n = c.shape[0] - 1
    batch = c.shape[1:]
    companion = np.zeros(batch + (n, n))
    companion[..., 0, :] = -np.moveaxis(c[1:], 0, -1) / c[0][..., None]
    companion[..., np.arange(1, n), np.arange(n - 1)] = 1.0
    return np.linalg.eigvals(companion) if n else np.zeros(batch + (0,), complex)


@functools.cache
def _library():
    source = Path(__file__).with_name("roots.c").read_text(encoding="utf-8")
    lib = compiled.load("roots", source, ((*FLAGS, "-fopenmp"), FLAGS))
    if lib is not None:
        lib.levtune_roots_along.restype = ctypes.c_int
        lib.levtune_roots_along.argtypes = [ctypes.c_int, ctypes.c_long, ctypes.c_int, ctypes.c_void_p,
                                            ctypes.c_void_p, ctypes.c_void_p]
        p = ctypes.c_void_p
        lib.levtune_affine_path.restype = ctypes.c_int
        lib.levtune_affine_path.argtypes = [ctypes.c_int, p, p, p, p, ctypes.c_double, ctypes.c_longlong, p, p, p,
                                            ctypes.c_int, p, p, p, p, p, p]
        lib.levtune_affine_verdicts.restype = None
        lib.levtune_affine_verdicts.argtypes = [ctypes.c_int, p, p, p, p, ctypes.c_double, p, ctypes.c_longlong,
                                                ctypes.c_int, p]
    return lib


def roots_along(c: np.ndarray) -> np.ndarray:
    """Roots (N, n) of the polynomials c (n+1, N) taken in order, each from the roots of the one
    before (roots.c); a polynomial where the iteration does not settle (a jump) or settles on a
    multiple root (two roots within 1e-5 of their size, roots.c MULTIPLE) gets companion-matrix
    eigenvalues, and the path restarts there. Every simple root to about 4 eps of its size, as
    the eigenvalues."""
    c = np.ascontiguousarray(c, dtype=float)
    n, count = c.shape[0] - 1, c.shape[1]
    lib = _library()
    if lib is None or n == 0 or count == 0:
        return companion_roots(c).astype(complex)
    out = np.empty((count, n), dtype=complex)
    i = 0
    while i < count:
        # complex whatever the roots: eigvals gives a real array when every root is real, and
        # the kernel reads n interleaved (re, im) pairs
        start = np.ascontiguousarray(companion_roots(c[:, i:i + 1])[0], dtype=complex)
        out[i] = start
        rest = count - i - 1
        done = lib.levtune_roots_along(rest, count, n, c.ctypes.data + 8 * (i + 1), start.ctypes.data,
                                       out.ctypes.data + 16 * n * (i + 1)) if rest else 0
        if done < 0:
            return companion_roots(c).astype(complex)
        i += 1 + done
    return out


SEGMENT = 512
"""Polynomials per segment of :func:`affine_path`: each segment starts at companion-matrix
eigenvalues and is tracked on its own, so threads can take whole segments; the cut points depend
on the path alone (every SEGMENT positions), never on the number of threads, and so do the
numbers."""


class PathRows(NamedTuple):
    """The rows of :func:`affine_path` (``count`` rows; NaN and False where no path position
    writes): poles_z, poles_s (count, n) complex in the order of ``analysis.pole_order`` (s =
    ln z / dt; the roots themselves when continuous), stable (count,) by the Routh test of
    ``polynomial.schur_stable``, zeta [-], fn [Hz], fd [Hz] of the least-damped mode
    (``report.sweep.least_damped_mode``)."""

    poles_z: np.ndarray
    poles_s: np.ndarray
    stable: np.ndarray
    zeta: np.ndarray
    fn: np.ndarray
    fd: np.ndarray


def affine_path(a, b, k, dt: float, index, count: int, threads: int | None = None) -> PathRows | None:
    """The rows of the characteristic polynomials a + k_i b (a, b: n+1 coefficients, highest power
    first; in the delta variable w = z - 1 when dt > 0, else in s) for the gains k taken in order
    along a path, position i written at row index[i] of ``count`` rows: the roots by the compiled
    path iteration (as :func:`roots_along`, restarted from eigenvalues every :data:`SEGMENT`
    positions and wherever it does not settle), z = 1 + w, s = ln|z|/dt + j arg(z)/dt, their
    canonical order, the least-damped mode and the Routh verdict, each the operations of the numpy
    code it stands for (``poles_to_s``, ``pole_order``, ``least_damped_mode``, ``schur_stable``;
    magnitudes within an ulp of numpy's).
    Threads (default ``compiled.threads``) take whole segments: the numbers do not depend on them.
    None without the compiled kernel."""
    lib = _library()
    a = np.ascontiguousarray(a, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    n = a.shape[0] - 1
    if lib is None or not 1 <= n <= 64:  # roots.c MAX_DEGREE
        return None
    k = np.ascontiguousarray(k, dtype=float)
    index = np.ascontiguousarray(index, dtype=np.int64)
    bilinear = np.ascontiguousarray(poly.bilinear_matrix(n))
    z, s = np.empty((count, n), dtype=complex), np.empty((count, n), dtype=complex)
    stable = np.empty(count, dtype=bool)  # the kernel writes 0 or 1
    zeta, fn, fd = np.empty(count), np.empty(count), np.empty(count)
    if index.size < count:  # rows no position writes
        missing = np.ones(count, dtype=bool)
        missing[index] = False
        for column in (z, s, zeta, fn, fd):
            column[missing] = np.nan
        stable[missing] = False
    lib.levtune_affine_verdicts(n, a.ctypes.data, b.ctypes.data, k.ctypes.data, index.ctypes.data, float(dt),
                                bilinear.ctypes.data, k.size,
                                compiled.threads(k.size // SEGMENT + 1) if threads is None else int(threads),
                                stable.ctypes.data)
    begin = np.arange(0, k.size, SEGMENT, dtype=np.int64)
    end = np.minimum(begin + SEGMENT, k.size)
    while begin.size:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            c = a[:, None] + b[:, None] * k[begin][None, :]
        start = np.empty((begin.size, n), dtype=complex)
        finite = np.isfinite(c).all(axis=0) & (c[0] != 0.0)
        start[~finite] = np.nan
        start[finite] = companion_roots(c[:, finite])
        done = np.empty(begin.size, dtype=np.int64)
        failed = lib.levtune_affine_path(
            n, a.ctypes.data, b.ctypes.data, k.ctypes.data, index.ctypes.data, float(dt), begin.size,
            begin.ctypes.data, end.ctypes.data, start.ctypes.data,
            compiled.threads(begin.size) if threads is None else int(threads), done.ctypes.data,
            z.ctypes.data, s.ctypes.data, zeta.ctypes.data, fn.ctypes.data, fd.ctypes.data)
        if failed:
            return None
        begin = begin + 1 + done
        going = begin < end
        begin, end = np.ascontiguousarray(begin[going]), np.ascontiguousarray(end[going])
    return PathRows(z, s, stable, zeta, fn, fd)
