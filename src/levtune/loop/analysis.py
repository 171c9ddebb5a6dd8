"""Closed-loop assembly and analysis: poles, damping, margins, delay margin, peak sensitivity.

A loop model is reduced to the closed-loop poles with the loop gain scaled by k at the break
point (the gap controller's output), the loop gain L(jw) there (negative feedback convention: the
closed loop is stable when 1 + k L has no unstable zeros), and its characteristic polynomials
(``characteristic.LoopPolynomials``). The verdict and every figure (gain margins as the
k-interval of stability, phase and delay margin from |L| = 1, Ms from max |1/(1 + L)|) come from
the batch engine ``figures`` on a batch of one, the same code that judges an envelope or a search;
the poles of the tables are eigenvalues.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from levtune.loop.characteristic import LoopPolynomials, ratio_polynomials, siso_polynomials
from levtune.loop.figures import analyse_batch, iso14839_zone
from levtune.loop.frequency import siso_zeros
from levtune.loop.lti import (
    StateSpace,
    external_signals,
    frequency_response_function,
    interconnect,
    poles_to_s,
)


@dataclass(frozen=True)
class LoopModel:
    """A closed loop reduced to what the analysis needs (see module docstring).

    closed_poles(k): poles for each gain factor in the 1-D array k, shape (len(k), n) (z-plane
    when dt > 0); closed_poles(0) are the open-loop poles. loop_gain(w): L at angular frequencies
    w [rad/s]. noise_gain: |controller| from gap measurement to current reference at high
    frequency (Nyquist when sampled) [A/m]. zeros: the finite zeros of L (z-plane when dt > 0),
    which with the poles place the frequency grid; None where unknown. polynomials: the loop's
    characteristic polynomials (a batch of one), from which ``analyse`` takes its figures.
    """

    name: str
    dt: float
    closed_poles: Callable[[np.ndarray], np.ndarray]
    loop_gain: Callable[[np.ndarray], np.ndarray]
    noise_gain: float
    zeros: np.ndarray | None
    polynomials: LoopPolynomials


@dataclass(frozen=True)
class Dominant:
    """Dominant closed-loop mode: zeta [-], natural frequency fn [Hz], damped frequency fd [Hz]."""

    zeta: float
    fn: float
    fd: float


@dataclass(frozen=True)
class LoopAnalysis:
    """Closed-loop figures of one model. Margins are NaN where the loop is unstable.

    gain margins are positive dB: the gain reduction (lower) and increase (upper) that
    destabilise; delay_margin [s]; crossover [rad/s]; noise_gain [A/m].
    """

    model: str
    dt: float
    stable: bool
    poles: np.ndarray
    poles_z: np.ndarray | None
    dominant: Dominant
    phase_margin_deg: float
    crossover: float
    gain_margin_lower_db: float
    gain_margin_upper_db: float
    gain_interval: tuple[float, float]
    delay_margin_s: float
    peak_sensitivity: float
    peak_sensitivity_freq: float
    iso14839_zone: str
    noise_gain: float
    disk_margin: float
    disk_margin_freq: float
    disk_gain_margin_db: float
    disk_phase_margin_deg: float
    iso_peak_sensitivity: float = float("nan")
    iso_peak_sensitivity_freq: float = float("nan")
    """peak_sensitivity (and where [rad/s]): Ms with the loop broken at the break (the command
    entering the plant), as the margins; iso_peak_sensitivity (and where): ISO 14839-3's Ms,
    at the gap sensor (``assembly.sensor_break``), whose zone is iso14839_zone."""


# ---------------------------------------------------------------------------------------------
# Building models


def state_space_loop(name, blocks, wiring, break_signal, consumer, noise_gain) -> LoopModel:
    """A LoopModel from blocks wired as in ``lti.interconnect``, broken where ``consumer`` reads
    ``break_signal`` (e.g. the delay or current loop reading the gap controller's i_ref)."""
    return lti_loop(name, open_loop(blocks, wiring, break_signal, consumer), noise_gain)


def open_loop(blocks, wiring, break_signal, consumer) -> StateSpace:
    """The loop gain L (SISO state space, negative-feedback sign: the closed loop is 1 + L) of
    blocks wired as in ``lti.interconnect``, broken where ``consumer`` reads ``break_signal``."""
    open_wiring = dict(wiring)
    open_wiring[consumer] = [(1.0, "brk")]
    references = [name for name in external_signals(blocks, open_wiring) if name != "brk"]
    opened = interconnect(blocks, open_wiring, ["brk", *references], [break_signal])
    # the path brk -> break_signal is -L (the consumer reads +i_ref, the loop closes negatively)
    return StateSpace(opened.A, opened.B[:, :1], -opened.C[:1], -opened.D[:1, :1], opened.dt)


def with_sensor(model: LoopModel, at_sensor: StateSpace) -> LoopModel:
    """``model`` with the loop gain broken at the gap sensor (SISO state space, the sign of
    ``open_loop``; ``assembly.sensor_break``), whose polynomials give the ISO 14839-3 Ms."""
    return replace(model, polynomials=replace(model.polynomials, sensor=siso_polynomials(at_sensor)))


def lti_loop(name, loop: StateSpace, noise_gain=np.nan) -> LoopModel:
    """A LoopModel from a SISO state space of the loop gain L = C (pI - A)^-1 B + D itself
    (p = s, or z when sampled). Negative feedback u = -k y: the closed-loop poles are the
    eigenvalues of A - k/(1 + k D) B C; its polynomials are those of the same eigenvalues
    (``characteristic.siso_polynomials``)."""
    A, B, C, D = loop.A, loop.B[:, 0], loop.C[0], loop.D[0, 0]

    def closed_poles(k):
        k = np.atleast_1d(np.asarray(k, dtype=float))
        gain = (k / (1.0 + k * D))[:, None, None]
        return np.linalg.eigvals(A - gain * np.outer(B, C))

    return LoopModel(name, loop.dt, closed_poles, frequency_response_function(loop), noise_gain,
                     siso_zeros(A, B, C, D), siso_polynomials(loop))


def polynomial_loop(name, num, den, noise_gain) -> LoopModel:
    """A continuous LoopModel from L(s) = num(s)/den(s) (highest power first)."""
    num, den = np.asarray(num, float), np.asarray(den, float)
    num = np.concatenate([np.zeros(len(den) - len(num)), num])

    def closed_poles(k):
        k = np.atleast_1d(np.asarray(k, dtype=float))
        return polynomial_roots(den[None, :] + k[:, None] * num[None, :])

    def loop_gain(omega):
        s = 1j * np.asarray(omega, float)
        return np.polyval(num, s) / np.polyval(den, s)

    zeros = np.roots(num) if np.any(num) else np.zeros(0, complex)
    return LoopModel(name, 0.0, closed_poles, loop_gain, noise_gain, zeros, ratio_polynomials(num, den))


def polynomial_roots(coeffs) -> np.ndarray:
    """Roots of a batch of polynomials (..., n+1), highest power first, via companion matrices."""
    coeffs = np.asarray(coeffs, dtype=float)
    n = coeffs.shape[-1] - 1
    companion = np.zeros(coeffs.shape[:-1] + (n, n))
    companion[..., 0, :] = -coeffs[..., 1:] / coeffs[..., :1]
    companion[..., np.arange(1, n), np.arange(n - 1)] = 1.0
    return np.linalg.eigvals(companion)


# ---------------------------------------------------------------------------------------------
# Analysis


def analyse(model: LoopModel) -> LoopAnalysis:
    """Poles, dominant mode, margins and peak sensitivity of ``model`` at nominal gain: the
    verdict and the figures of the batch engine (``figures.analyse_batch``) on this one loop, the
    poles (slowest first) by eigenvalues."""
    poles_raw = model.closed_poles(np.array([1.0]))[0]
    order = pole_order(poles_to_s(poles_raw, model.dt))
    poles_raw = poles_raw[order]
    poles = poles_to_s(poles_raw, model.dt)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        f = analyse_batch(model.polynomials.take([0]), damping=False)
    stable = bool(f.stable[0])
    lower, upper = float(f.gain_lower[0]), float(f.gain_upper[0])
    ms = float(f.peak_sensitivity[0])
    return LoopAnalysis(
        model=model.name, dt=model.dt, stable=stable, poles=poles,
        poles_z=poles_raw if model.dt else None, dominant=dominant_mode(poles),
        phase_margin_deg=float(f.phase_margin_deg[0]), crossover=float(f.crossover[0]),
        gain_margin_lower_db=float(f.gain_margin_lower_db[0]),
        gain_margin_upper_db=float(f.gain_margin_upper_db[0]),
        gain_interval=(lower, upper), delay_margin_s=float(f.delay_margin_s[0]),
        peak_sensitivity=ms, peak_sensitivity_freq=float(f.peak_sensitivity_freq[0]),
        iso14839_zone=iso14839_zone(float(f.iso_peak_sensitivity[0])), noise_gain=model.noise_gain,
        disk_margin=float(f.disk_margin[0]), disk_margin_freq=float(f.disk_margin_freq[0]),
        disk_gain_margin_db=float(f.disk_gain_margin_db[0]), disk_phase_margin_deg=float(f.disk_phase_margin_deg[0]),
        iso_peak_sensitivity=float(f.iso_peak_sensitivity[0]),
        iso_peak_sensitivity_freq=float(f.iso_peak_sensitivity_freq[0]),
    )


def is_stable_model(model: LoopModel) -> bool:
    """The engine's stability verdict on ``model`` at nominal gain (``LoopPolynomials.stable``)."""
    return bool(model.polynomials.take([0]).stable()[0])


def _lower_margin_db(lower) -> float:
    """-20 log10(k_lo) [dB]: inf when no gain reduction destabilises (k_lo = 0), NaN when the
    loop is unstable (k_lo NaN)."""
    if np.isnan(lower):
        return np.nan
    return -20 * np.log10(lower) if lower > 0 else np.inf


def dominant_mode(poles_s) -> Dominant:
    """The least-damped oscillatory pole pair (the resonance that governs ringing and robustness),
    or the slowest real pole when all poles are real: zeta = -Re/|s|, fn = |s|/2pi, fd = |Im|/2pi.
    Unstable poles give negative zeta."""
    poles_s = np.asarray(poles_s)
    poles_s = poles_s[np.isfinite(poles_s)]
    if not poles_s.size:
        return Dominant(np.nan, np.nan, np.nan)
    magnitude = np.maximum(np.abs(poles_s), 1e-300)
    oscillatory = np.abs(poles_s.imag) > 1e-9 * np.maximum(magnitude, 1.0)
    if oscillatory.any():
        zeta = np.where(oscillatory, -poles_s.real / magnitude, np.inf)
        i = int(np.argmin(zeta))
    else:
        i = int(np.argmax(poles_s.real))
    p = poles_s[i]
    return Dominant(-p.real / abs(p) if abs(p) else np.nan, abs(p) / (2 * np.pi), abs(p.imag) / (2 * np.pi))


def stable_at(model: LoopModel, k) -> np.ndarray:
    """Whether the closed loop is stable for each loop-gain factor in ``k`` (bool array)."""
    poles = model.closed_poles(k)
    if model.dt:
        return np.all(np.abs(poles) < 1.0, axis=-1)
    return np.all(poles.real < 0.0, axis=-1)


def stable_intervals(stable, grid, rel: float) -> list[tuple[float, float]]:
    """Intervals of a positive parameter in which ``stable(value) -> bool`` holds: ``grid`` (rising,
    positive) scanned, each edge refined by geometric bisection to relative width ``rel``; an
    interval open at the end of the grid ends at the grid's end. For expensive, scalar predicates
    such as "this redesign is stable as run" (error paths)."""
    grid = np.asarray(grid, dtype=float)
    ok = [bool(stable(v)) for v in grid]
    bounds, start = [], grid[0] if ok[0] else None
    for i in range(1, grid.size):
        if ok[i] == ok[i - 1]:
            continue
        lo, hi = grid[i - 1], grid[i]
        while hi - lo > rel * hi:
            mid = np.sqrt(lo * hi)
            if stable(mid) == ok[i]:
                hi = mid
            else:
                lo = mid
        edge = float(hi if ok[i] else lo)
        if ok[i]:
            start = edge
        else:
            assert start is not None  # ok[i - 1]: stable since grid[0] or since the last rising edge
            bounds.append((start, edge))
    if ok[-1] and start is not None:
        bounds.append((start, float(grid[-1])))
    return bounds


POLE_ORDER_RESOLUTION = 1e-10
"""Real parts closer than this share of the largest pole magnitude count as equal when poles are
ordered: two pairs with the same real part in exact arithmetic (a CDM target) differ by rounding
only, which the CPU's SIMD kernels decide, so they are ordered by their imaginary parts instead."""


def pole_order(poles_s) -> np.ndarray:
    """The canonical order of s-plane poles (..., n) along the last axis: slowest first (largest
    real part, compared at POLE_ORDER_RESOLUTION), then the smaller |imaginary part| first (the
    slower oscillation), then the positive member of a pair before its conjugate; non-finite real
    parts last."""
    poles_s = np.asarray(poles_s, dtype=complex)
    finite = np.isfinite(poles_s)
    with np.errstate(invalid="ignore"):
        scale = np.max(np.where(finite, np.abs(poles_s), 0.0), axis=-1, keepdims=True, initial=0.0)
    scale = np.where(scale > 0, scale, 1.0)
    real = np.where(finite, np.round(poles_s.real / (scale * POLE_ORDER_RESOLUTION)), -np.inf)
    imag = np.where(finite, poles_s.imag, 0.0)
    return np.lexsort((-imag, np.abs(imag), -real), axis=-1)
