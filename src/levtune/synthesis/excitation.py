"""The excitation signal's design: the multisine's lines, Schroeder phases and line amplitude,
the log chirp's start increment and ratio (config [excitation], ``docs/excitation.md``).

Pure numpy, in float64; ``firmware.excitation`` runs the signal in float32 exactly as the C
header does. Every quantity is in samples of the gap loop (``dt``), where the signal runs.

Multisine (period N = round(1/(f_min dt)) samples, frequency spacing f0 = 1/(N dt)):

    e[n] = a sum_k sin(2 pi ((h_k n + p_k) mod N) / N),   k = 1..K,

h_k the harmonic numbers of K lines log-spaced in [f_min, f_max] (rounded, each at least one
above the one before: at the low end of a wide band the lines are every harmonic), p_k the
Schroeder phases in 1/N of a cycle, and a the line amplitude that makes the period's peak
max_n |e[n]| the configured amplitude. Schroeder (1970), "Synthesis of low-peak-factor signals
and binary sequences with low autocorrelation", IEEE Trans. Inf. Theory 16(1), Eq. (11) with the
relative powers p_l = 1/K of the K excited harmonics (zero for the others):

    phi_k = -2 pi sum_{l < k} (h_k - h_l) / K     [rad],

which for consecutive harmonics h_k = k is the familiar phi_k = -pi k (k - 1) / K. The phases
make the multisine sweep its band once per period like a chirp, so its crest factor
(peak / RMS) stays near 1.5-2 instead of the sqrt(2 K) of equal phases.

Log chirp (M = measure samples, starting after the settle samples):

    e[n] = A sin(2 pi phi[n]),  phi[n + 1] = phi[n] + d[n] (mod 1),  d[n + 1] = r d[n],
    d[0] = f_min dt,  r = (f_max / f_min)^(1 / (M - 1)),

so the frequency d[n]/dt rises exponentially from f_min at the first sample to f_max at the last
(the phase of a log chirp, phi(t) = f_min T / ln(f_max/f_min) (exp(t ln(f_max/f_min)/T) - 1),
accumulated sample by sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Multisine:
    """dt [s]; period: N samples; harmonics h_k and phases p_k (in 1/N cycles, integers);
    line_amplitude a and amplitude (the period's peak) [unit of the injection];
    settle_periods, periods: whole periods discarded and measured."""

    dt: float
    period: int
    harmonics: np.ndarray
    phases: np.ndarray
    line_amplitude: float
    amplitude: float
    settle_periods: int
    periods: int

    @property
    def frequencies(self) -> np.ndarray:
        """The lines [Hz]: h_k / (N dt)."""
        return self.harmonics / (self.period * self.dt)

    @property
    def settle_samples(self) -> int:
        return self.settle_periods * self.period

    @property
    def samples(self) -> int:
        """Settle and measurement [gap-loop samples]."""
        return (self.settle_periods + self.periods) * self.period

    @property
    def rms(self) -> float:
        return self.line_amplitude * math.sqrt(self.harmonics.size / 2.0)

    @property
    def crest_factor(self) -> float:
        return self.amplitude / self.rms


@dataclass(frozen=True)
class Chirp:
    """dt [s]; f_min, f_max [Hz]; amplitude A; settle_samples before the sweep and
    measure_samples M of it; increment d[0] [cycles/sample] and ratio r of the sweep."""

    dt: float
    f_min: float
    f_max: float
    amplitude: float
    settle_samples: int
    measure_samples: int
    increment: float
    ratio: float

    @property
    def samples(self) -> int:
        return self.settle_samples + self.measure_samples


def log_lines(f_min: float, f_max: float, lines: int, period: int, dt: float) -> np.ndarray:
    """Harmonic numbers h_k of ``lines`` lines log-spaced from f_min to f_max on the grid
    1/(period dt): h_k = round(f_min T (f_max/f_min)^(k/(K-1))) raised to h_{k-1} + 1 where two
    would coincide, lowered where that would pass the top line (consistency_problems checks
    that K lines fit)."""
    span = period * dt
    low, high = max(int(round(f_min * span)), 1), int(math.floor(f_max * span + 1e-9))
    targets = f_min * span * (f_max / f_min) ** (np.arange(lines) / (lines - 1))
    h = np.clip(np.round(targets).astype(np.int64), low, high)
    for k in range(1, lines):
        h[k] = max(h[k], h[k - 1] + 1)
    for k in range(lines - 2, -1, -1):
        h[k] = min(h[k], h[k + 1] - 1)
    return h


def schroeder_phases(harmonics: np.ndarray) -> np.ndarray:
    """phi_k / (2 pi) = -sum_{l<k} (h_k - h_l) / K [cycles] (Schroeder 1970 Eq. 11, equal powers)."""
    h = np.asarray(harmonics, dtype=float)
    k = h.size
    below = np.cumsum(np.concatenate([[0.0], h[:-1]]))  # sum_{l<k} h_l
    return -(np.arange(k) * h - below) / k


def multisine_values(period: int, harmonics, phases, samples=None) -> np.ndarray:
    """sum_k sin(2 pi ((h_k n + p_k) mod N)/N) for n in ``samples`` (default one period), float64."""
    n = np.arange(period) if samples is None else np.asarray(samples)
    out = np.zeros(n.shape)
    for h, p in zip(np.asarray(harmonics, dtype=np.int64), np.asarray(phases, dtype=np.int64)):
        out += np.sin(2.0 * np.pi * ((h * n + p) % period) / period)
    return out


def multisine(f_min: float, f_max: float, lines: int, amplitude: float, dt: float, *, settle_time: float,
              periods: int) -> Multisine:
    """The multisine of [excitation] (module docstring): lines, integer phases, line amplitude."""
    n = max(int(round(1.0 / (f_min * dt))), 2)
    h = log_lines(f_min, f_max, lines, n, dt)
    p = np.round(np.mod(schroeder_phases(h), 1.0) * n).astype(np.int64) % n
    peak = float(np.abs(multisine_values(n, h, p)).max())
    settle = max(int(math.ceil(settle_time / (n * dt) - 1e-9)), 0)
    return Multisine(dt=dt, period=n, harmonics=h, phases=p, line_amplitude=amplitude / peak, amplitude=amplitude,
                     settle_periods=settle, periods=periods)


def chirp(f_min: float, f_max: float, amplitude: float, dt: float, *, settle_time: float,
          measure_time: float) -> Chirp:
    """The log chirp of [excitation] (module docstring)."""
    m = max(int(math.ceil(measure_time / dt - 1e-9)), 2)
    return Chirp(dt=dt, f_min=f_min, f_max=f_max, amplitude=amplitude,
                 settle_samples=int(math.ceil(settle_time / dt - 1e-9)), measure_samples=m,
                 increment=f_min * dt, ratio=(f_max / f_min) ** (1.0 / (m - 1)))


def signal_of(excitation, dt: float) -> Multisine | Chirp:
    """The signal of a config's [excitation] at the gap loop's sample time ``dt``."""
    e = excitation
    if e.signal == "multisine":
        return multisine(e.f_min, e.f_max, e.lines, e.amplitude, dt, settle_time=e.settle_time, periods=e.periods)
    return chirp(e.f_min, e.f_max, e.amplitude, dt, settle_time=e.settle_time, measure_time=e.measure_time)
