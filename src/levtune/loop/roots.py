"""Roots of batches of polynomials: companion-matrix eigenvalues, and along a path (a gain swept
along a table) by the compiled Aberth-Ehrlich iteration of roots.c, each polynomial started at
the roots of the one before it (``levtune.compiled``; without a C compiler, or with
LEVTUNE_NO_KERNEL=1, companion-matrix eigenvalues throughout)."""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from levtune import compiled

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
    lib = compiled.load("roots", source, (FLAGS,))
    if lib is not None:
        lib.levtune_roots_along.restype = ctypes.c_int
        lib.levtune_roots_along.argtypes = [ctypes.c_int, ctypes.c_long, ctypes.c_int, ctypes.c_void_p,
                                            ctypes.c_void_p, ctypes.c_void_p]
    return lib


def roots_along(c: np.ndarray) -> np.ndarray:
    """Roots (N, n) of the polynomials c (n+1, N) taken in order, each from the roots of the one
    before (roots.c); a polynomial where the iteration does not settle (a double root, a jump)
    gets companion-matrix eigenvalues, and the path restarts there. Every root to about 4 eps
    of its size, as the eigenvalues."""
    c = np.ascontiguousarray(c, dtype=float)
    n, count = c.shape[0] - 1, c.shape[1]
    lib = _library()
    if lib is None or n == 0 or count == 0:
        return companion_roots(c)
    out = np.empty((count, n), dtype=complex)
    i = 0
    while i < count:
        start = np.ascontiguousarray(companion_roots(c[:, i:i + 1])[0])
        out[i] = start
        rest = count - i - 1
        done = lib.levtune_roots_along(rest, count, n, c.ctypes.data + 8 * (i + 1), start.ctypes.data,
                                       out.ctypes.data + 16 * n * (i + 1)) if rest else 0
        if done < 0:
            return companion_roots(c)
        i += 1 + done
    return out
