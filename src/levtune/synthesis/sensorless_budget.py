"""The analytical noise budget of the sensorless estimator (thesis 001 Secs. 4.1.5-4.1.7), from
first principles, and the choices it suggests (T_pwm, blanking, delta D).

White current noise sigma_i per ADC sample, N samples every T_s in a window:

- least-squares slope (Eq. 4.7): var(s) = sigma_i^2 / (T_s^2 sum u^2) = 12 sigma_i^2 / (T_s^2 N (N^2 - 1));
- window mean: var(i) = sigma_i^2 / N, uncorrelated with the slope (sum u = 0);
- L = (v - R i)/s (Eqs. 4.6, 4.8), to first order: var(L) = (L/s)^2 var(s) + (R/s)^2 var(i);
- L = w1 L+ + (1 - w1) L- (Eq. 4.11): the windows hold disjoint samples, so
  var(L) = w1^2 var(L+) + (1 - w1)^2 var(L-);
- x = f(L): sigma_x = sigma_L / |dL/dx| at the gap, dL/dx of the profile the estimator inverts.

Simplifications (each stops holding somewhere; ``levtune.synthesis.sensorless_limits`` gives the
figures): first order in the noise (the ratio's bias and variance grow as (sigma_s/s)^2); the
curvature factor kappa (~1 + 1e-4) left out of the variances; the window means taken on the
straight-line ripple whose segments are centred on the mean current; the samples' noise white
(a sensor slower than the ADC correlates neighbouring samples, and the N^-3/2 gain of longer
windows shrinks, see the Table 4.2 comparison in docs/documents.md); the duty known exactly (the weights
of Eq. 4.13 use the commanded duty of Eq. 4.9).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from levtune.synthesis.sensorless import METHODS, Setup, duty, effective_weight, setup, weight


def slope_sigma(n, sample_time, current_noise):
    """sigma of the least-squares slope of ``n`` samples every ``sample_time`` [s] with white
    noise ``current_noise`` [A] per sample: sigma_i sqrt(12/(N (N^2 - 1))) / T_s [A/s];
    inf below 2 samples."""
    n = np.asarray(n, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        value = np.asarray(current_noise) * np.sqrt(12.0 / (n * (n * n - 1.0))) / sample_time
    return np.where(n >= 2, value, np.inf)


def mean_sigma(n, current_noise):
    """sigma of the window's mean current, sigma_i / sqrt(N) [A]; inf for an empty window."""
    n = np.asarray(n, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(n >= 1, np.asarray(current_noise) / np.sqrt(np.maximum(n, 1.0)), np.inf)


@dataclass(frozen=True)
class NoiseBudget:
    """The budget at duty alpha [-], mean current [A] and gap [m] (arrays, broadcast): the true
    inductance [H]; per window the usable samples n_*, the noise-free slope [A/s] and mean [A],
    the sigmas of slope [A/s], mean [A] and L [H]; then the method's weight w1 [-], sigma_l [H],
    dl_dx of the inverted profile [H/m] and sigma_x [m]."""

    method: str
    alpha: Any
    current: Any
    gap: Any
    inductance: Any
    n_rising: Any
    n_falling: Any
    slope_rising: Any
    slope_falling: Any
    mean_rising: Any
    mean_falling: Any
    sigma_slope_rising: Any
    sigma_slope_falling: Any
    sigma_mean_rising: Any
    sigma_mean_falling: Any
    sigma_l_rising: Any
    sigma_l_falling: Any
    weight: Any
    sigma_l: Any
    dl_dx: Any
    sigma_x: Any


def window_means(s: Setup, alpha, current, inductance, resistance=None):
    """Noise-free (slope+, slope-, mean+, mean-) [A/s, A] of the usable windows: the straight-line
    ripple with each segment centred on the mean current ``current``; the window's mean is the
    current at its centre, then s = (v - R i_window)/L (Eqs. 4.6, 4.8 solved for s)."""
    r = s.resistance if resistance is None else resistance
    edge, rising, falling = s.counts(alpha)
    v, ts, L, i = s.dc_link, s.sample_time, np.asarray(inductance, dtype=float), np.asarray(current, dtype=float)
    up0, down0 = (v - r * i) / L, (-v - r * i) / L
    # window centres, in samples from their segment's start, against the segment's midpoint
    rising_offset = (s.blanking + (edge - 1)) / 2.0 - edge / 2.0
    falling_length = s.period / ts - edge
    falling_offset = (s.blanking + (s.samples - edge - 1)) / 2.0 - falling_length / 2.0
    mean_up = i + up0 * rising_offset * ts
    mean_down = i + down0 * falling_offset * ts
    return (v - r * mean_up) / L, (-v - r * mean_down) / L, mean_up, mean_down


def budget(s: Setup, alpha, current, gap, method: str | None = None) -> NoiseBudget:
    """The analytical noise budget (module docstring) of ``method`` (default the setup's) at duty
    ``alpha``, mean coil current ``current`` [A] and true gap ``gap`` [m], arrays broadcast."""
    method = s.method if method is None else method
    alpha, current, gap = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (alpha, current, gap)))
    ind = np.asarray(s.plant_profile.inductance(gap), dtype=float)
    _, n_r, n_f = s.counts(alpha)
    up, down, mean_up, mean_down = window_means(s, alpha, current, ind)
    ss_r, ss_f = slope_sigma(n_r, s.sample_time, s.current_noise), slope_sigma(n_f, s.sample_time, s.current_noise)
    sm_r, sm_f = mean_sigma(n_r, s.current_noise), mean_sigma(n_f, s.current_noise)
    r = s.resistance
    with np.errstate(invalid="ignore", divide="ignore"):
        sl_r = np.hypot(ind * ss_r, r * sm_r) / np.abs(up)
        sl_f = np.hypot(ind * ss_f, r * sm_f) / np.abs(down)
    w1 = effective_weight(weight(alpha, method, s.delta_d), n_r, n_f)
    with np.errstate(invalid="ignore"):
        part_r = np.where(w1 > 0, w1 * sl_r, 0.0)
        part_f = np.where(w1 < 1, (1.0 - w1) * sl_f, 0.0)
        sigma_l = np.where(np.isnan(w1), np.inf, np.hypot(part_r, part_f))
    x_est = s.profile.inverse(ind)
    dl_dx = np.asarray(s.profile.derivative(x_est), dtype=float)
    return NoiseBudget(
        method=method, alpha=alpha, current=current, gap=gap, inductance=ind, n_rising=n_r, n_falling=n_f,
        slope_rising=up, slope_falling=down, mean_rising=mean_up, mean_falling=mean_down,
        sigma_slope_rising=ss_r, sigma_slope_falling=ss_f, sigma_mean_rising=sm_r, sigma_mean_falling=sm_f,
        sigma_l_rising=sl_r, sigma_l_falling=sl_f, weight=w1, sigma_l=sigma_l, dl_dx=dl_dx,
        sigma_x=sigma_l / np.abs(dl_dx),
    )


def operating_duty(s: Setup, current):
    """The steady-state duty that holds the mean current ``current`` [A]: Eq. (4.9) with
    V_av = R i (the ripple's mean voltage drives only the resistance)."""
    return duty(s.resistance * np.asarray(current, dtype=float), s.dc_link)


def gap_noise(config_or_setup, op, *, method: str | None = None, alpha=None) -> NoiseBudget:
    """sigma_x [m] of the gap estimate at the operating point ``op`` (a
    levtune.plant.operating_point.OperatingPoint: its gap and bias current), with the whole
    budget: ``gap_noise(config, op).sigma_x``.

    config_or_setup: a Config with [sensorless] or a ``Setup``; method: default the configured
    one; alpha: default the steady-state duty holding op.bias_current (``operating_duty``).
    The estimate of period k is the gap at the windows' centre of period k (``estimate_instant``),
    available at k + 1 (one period of delay).
    """
    s = config_or_setup if isinstance(config_or_setup, Setup) else setup(config_or_setup)
    current = float(op.bias_current)
    a = operating_duty(s, current) if alpha is None else alpha
    return budget(s, a, current, float(op.gap), method)


def estimate_instant(s: Setup, alpha, method: str | None = None):
    """When in its period [s from the rising edge] the estimate measures the gap, at duty
    ``alpha`` (arrays alike): t_c = w1 t+ + (1 - w1) t-, the window centres weighted as L is.

    The least-squares slope of a window (Eq. 4.7) weights the instantaneous slope with the
    kernel 6 (t - a)(b - t)/(b - a)^3, symmetric about the window centre, and the window mean
    weights the current uniformly, so to first order in the gap's change across the window L+
    (Eq. 4.6) and L- (Eq. 4.8) are L at their window centres: t+ = (n_b + k_edge - 1) T_s / 2
    (samples n_b .. k_edge - 1 from the rising edge) and t- = (k_edge + n_b + M - 1) T_s / 2.
    L = w1 L+ + (1 - w1) L- (Eqs. 4.11-4.13) is then L at t_c, and x = f(L) the gap at t_c. The
    estimate of period k is available at k + 1, so the controllers read a gap T_pwm - t_c old
    (``estimate_age``), not one whole period."""
    method = s.method if method is None else method
    edge, rising, falling = s.counts(alpha)
    w1 = effective_weight(weight(alpha, method, s.delta_d), rising, falling)
    rising_centre = (s.blanking + edge - 1) / 2.0 * s.sample_time
    falling_centre = (edge + s.blanking + s.samples - 1) / 2.0 * s.sample_time
    return w1 * rising_centre + (1.0 - w1) * falling_centre


def estimate_age(config_or_setup, op) -> float:
    """How old the gap the controllers read is [s] at the operating point ``op`` (its bias
    current's steady-state duty, ``operating_duty``): T_pwm - t_c (``estimate_instant``)."""
    s = config_or_setup if isinstance(config_or_setup, Setup) else setup(config_or_setup)
    return float(s.period - estimate_instant(s, operating_duty(s, float(op.bias_current))))


def steady_state_current(s: Setup, alpha):
    """The mean coil current at DC steady state under duty ``alpha``: V_dc (2 alpha - 1)/R [A]
    (Eq. 4.9 inverted; the conditions of the thesis's Sec. 4.1.7 comparison, mover held)."""
    return s.dc_link * (2.0 * np.asarray(alpha, dtype=float) - 1.0) / s.resistance


def crossing_duty(s: Setup, gap, current=None, *, steps: int = 60) -> float:
    """The duty alpha in (0.5, 1) above which the single slope is less noisy than the double slope
    (thesis Sec. 4.1.7, Fig. 4.18: about 0.7), at ``gap`` [m] and the mean current ``current``
    [A] held (default: the steady-state current of each duty, as in the thesis's experiment).
    Bisection on sigma_L(double) - sigma_L(single) (counts on the ADC grid, so to 1/M). NaN when
    the double slope stays better up to the largest duty with two falling samples."""

    def excess(a):
        i = steady_state_current(s, a) if current is None else current
        return float(budget(s, a, i, gap, "double-slope").sigma_l - budget(s, a, i, gap, "single-slope").sigma_l)

    lo = 0.5
    hi = (s.samples - s.blanking - 2) / s.samples  # the last duty with a falling slope (2 samples)
    if not excess(hi) > 0:
        return float("nan")
    if excess(lo) > 0:
        return lo
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if not excess(mid) > 0 else (lo, mid)
    return hi


def suggested_delta_d(crossing: float) -> float:
    """delta D = 2 (alpha_cross - 0.5): the linear range of Eq. (4.13) ends where the single slope
    becomes the better one (the thesis's choice, Sec. 4.1.7: 0.7 -> 0.4); clipped to (0, 1]."""
    if not np.isfinite(crossing):
        return 1.0
    return float(np.clip(2.0 * (crossing - 0.5), 1e-3, 1.0))


def with_period(s: Setup, period: float) -> Setup:
    """The setup at another PWM period [s] (same ADC rate and blanking)."""
    from dataclasses import replace

    return replace(s, period=period, samples=int(np.floor(period / s.sample_time * (1 + 1e-9))))


def with_blanking(s: Setup, blanking: float) -> Setup:
    """The setup with another blanking time [s] (same grid rule: ceil(T_b/T_s) samples)."""
    from dataclasses import replace

    return replace(s, blanking=int(np.ceil(blanking / s.sample_time * (1 - 1e-9))))


def shortest_period(s: Setup, gap, current, target, *, steps: int = 50) -> float:
    """The shortest PWM period [s] whose sigma_x at (gap, current), at the steady duty, method
    of the setup, is at most ``target`` [m]: more samples per window lower the noise as N^-3/2,
    but each period is one more period of delay for the loop. NaN above 1 s."""

    def sigma(period):
        t = with_period(s, period)
        return float(budget(t, operating_duty(t, current), current, gap).sigma_x)

    lo = 2.0 * (s.blanking_time + 2.0 * s.sample_time)
    hi = 1.0
    if sigma(hi) > target:
        return float("nan")
    if sigma(lo) <= target:
        return lo
    for _ in range(steps):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if sigma(mid) > target else (lo, mid)
    return hi


def longest_blanking(s: Setup, gap, current, target, *, steps: int = 50) -> float:
    """The longest blanking [s] at the configured period for which sigma_x at (gap, current) is at
    most ``target`` [m]; NaN when even no blanking misses it. The blanking must still cover the
    measured eddy-current decay (Sec. 4.1.4: about 150 us), which levtune cannot know."""

    def sigma(blank):
        return float(budget(with_blanking(s, blank), operating_duty(s, current), current, gap).sigma_x)

    lo, hi = 0.0, s.period / 2.0 - 2.0 * s.sample_time
    if sigma(lo) > target:
        return float("nan")
    if sigma(hi) <= target:
        return hi
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sigma(mid) <= target else (lo, mid)
    return lo


__all__ = ["METHODS", "NoiseBudget", "budget", "crossing_duty", "gap_noise", "longest_blanking", "mean_sigma",
           "operating_duty", "shortest_period", "slope_sigma", "steady_state_current", "suggested_delta_d",
           "window_means", "with_blanking", "with_period"]
