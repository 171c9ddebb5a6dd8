"""The compiled kernel of ``figures._figures`` (figures.c, built once and loaded through ctypes,
``levtune.compiled``): the same figures of a block of stable loops, one loop at a time in C
(OpenMP threads over the loops where the compiler has it). Without a compiler, or with
LEVTUNE_NO_KERNEL=1, :func:`available` is False and ``figures`` runs its numpy path, which
computes the same numbers to rounding (tests/test_engine.py compares the two)."""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

from levtune import compiled

FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared", "-std=c99")
ROWS = ("phase_margin_deg", "crossover", "delay_margin_s", "gain_lower", "gain_upper", "peak_sensitivity",
        "peak_sensitivity_freq", "disk_margin", "disk_margin_freq")
"""The kernel's output rows (figures.c one_loop)."""

_double_p = ctypes.POINTER(ctypes.c_double)


@functools.cache
def _library():
    source = Path(__file__).with_name("figures.c").read_text(encoding="utf-8")
    lib = compiled.load("figures", source, ((*FLAGS, "-fopenmp"), FLAGS))
    if lib is None:
        return None
    lib.levtune_figures.restype = ctypes.c_int
    return lib


def available() -> bool:
    """Whether the compiled kernel can run here."""
    return _library() is not None


def block_figures(closed, opened, scale, integrator, dt: float, omega, gain_scan, golden_steps: int,
                  disk_steps: int, max_iter: int = 100, rtol: float = 1e-14,
                  peak_only: bool = False) -> dict[str, np.ndarray]:
    """The figures (``ROWS``) of the loops whose polynomials are the columns of ``closed`` and
    ``opened`` (highest power first), each with its 1 + L(inf) ``scale`` and integrator flag,
    on the log grid ``omega`` [rad/s]; the regula falsi's ``max_iter`` and ``rtol`` are those of
    ``frequency.refine_sign_changes``. ``peak_only``: the peak sensitivity and its frequency
    alone, computed as in the whole set (the other rows NaN)."""
    lib = _library()
    closed = np.ascontiguousarray(closed, dtype=float)
    opened = np.ascontiguousarray(opened, dtype=float)
    scale = np.ascontiguousarray(scale, dtype=float)
    flags = np.ascontiguousarray(integrator, dtype=np.uint8)
    omega = np.ascontiguousarray(omega, dtype=float)
    n = closed.shape[1]
    out = np.empty((len(ROWS), n))
    failed = lib.levtune_figures(
        n, closed.shape[0], closed.ctypes.data_as(_double_p), opened.shape[0], opened.ctypes.data_as(_double_p),
        scale.ctypes.data_as(_double_p), flags.ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte)), ctypes.c_double(dt),
        omega.size, omega.ctypes.data_as(_double_p), ctypes.c_double(gain_scan[0]), ctypes.c_double(gain_scan[1]),
        golden_steps, disk_steps, max_iter, ctypes.c_double(rtol), int(peak_only), compiled.threads(n),
        out.ctypes.data_as(_double_p))
    if failed:
        raise MemoryError("the figures kernel could not allocate its frequency grid")
    return dict(zip(ROWS, out))
