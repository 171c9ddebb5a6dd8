"""The sensorless air-gap estimator of thesis 001 Ch. 4, as written (Eqs. 4.1-4.13), in float64.

One PWM period of duty alpha applies +V_dc for alpha T_pwm, then -V_dc (Eq. 4.1). The ADC
samples the coil current every T_s; the samples after each edge within the blanking time are
dropped (Sec. 4.1.4); the rest are the usable rising and falling windows (levtune.config.sensorless
defines the sample grid). At the end of the period:

- a least-squares straight line through each window gives the slope di/dt (Eq. 4.7) and the
  window's mean current;
- L+ = (V_dc - R i+)/s+ and L- = (-V_dc - R i-)/s- (Eqs. 4.6, 4.8), which drop the motional term
  i L'(x) x' of Eq. 4.3;
- optionally (levtune, not the thesis) the curvature correction: on the exact exponential ripple
  of the R-L circuit the straight line's slope is low by the factor kappa of ``curvature_factor``
  (about 1 + (R T_s/L)^2 (N^2 + 1)/60), so L is divided by it;
- L = w1 L+ + (1 - w1) L- (Eqs. 4.11-4.12) with the weight w1 of the method at the period's duty
  (Eq. 4.13 for "weighted"; the duty is known a period ahead, Eq. 4.9);
- x = f(L), the inverse of the inductance profile (Sec. 4.1).

Every ``resistance_period`` a double-slope cycle (duty 0.5) updates R by Eq. 4.10 through a
first-order low pass; where Eq. 4.10's denominator vanishes (mean current near 0) the update
takes the nominal R (Sec. 4.1.2).

Signs: the gap grows away from the stator and L falls with it (ERRATA, common). All functions
take numpy arrays (a leading axis of periods broadcasts).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from levtune.config import Config, required
from levtune.config.sensorless import usable_counts
from levtune.errors import ConfigError

METHODS = ("single-slope", "double-slope", "weighted")
CURVATURE_ITERATIONS = 3
"""Fixed-point steps of L = L_line / kappa(R T_s / L): kappa - 1 is about 1e-4 at the thesis's
2 ms, so each step gains four digits."""


@dataclass(frozen=True)
class Setup:
    """What the estimator and its noise budget need, in SI, from a config's [sensorless] section.

    dc_link V_dc [V]; period T_pwm [s]; sample_time T_s [s]; samples M and blanking n_b [samples]
    (the grid of levtune.config.sensorless); current_noise sigma_i [A]; resistance: nominal R
    [Ohm]; profile: the L(x) the estimator inverts (x = profile.inverse(L)); plant_profile: the
    actuator's L(x); resistance_period T_R, resistance_filter tau_R [s] (NaN: no R estimation);
    resistance_min_current [A]; target_gap_noise [m].
    """

    method: str
    delta_d: float
    dc_link: float
    period: float
    sample_time: float
    samples: int
    blanking: int
    current_noise: float
    resistance: float
    profile: Any
    plant_profile: Any
    curvature_correction: bool = True
    resistance_period: float = float("nan")
    resistance_filter: float = float("nan")
    resistance_min_current: float = 0.1
    target_gap_noise: float = float("nan")

    @property
    def blanking_time(self) -> float:
        """The blanking the grid really drops, n_b T_s [s]."""
        return self.blanking * self.sample_time

    def counts(self, alpha):
        """(k_edge, N+, N-) at duty ``alpha`` (levtune.config.sensorless.usable_counts)."""
        return usable_counts(alpha, self.samples, self.blanking)


def setup(config: Config, **changes) -> Setup:
    """The estimator's Setup from a validated config with a [sensorless] section; ``changes``
    override fields (e.g. period=..., samples=... for a what-if). ConfigError without one."""
    from levtune.plant.operating_point import actuator_profile
    from levtune.plant.profile import RationalInductance

    s = required(config.sensorless, "sensorless")
    if config.actuator.model not in ("inductance-profile", "c-core"):
        raise ConfigError("the estimator needs an inductance profile L(x)", key="sensorless")
    plant_profile, _ = actuator_profile(config)
    inverse = plant_profile if s.inverse is None else RationalInductance(s.inverse.p1, s.inverse.p2, s.inverse.q1)
    noise = s.current_noise
    if noise is None:
        sensor = required(required(config.sensors, "sensors").current, "sensors.current")
        noise = required(sensor.noise, "sensorless.current_noise")
    target = s.target_gap_noise if s.target_gap_noise is not None else 0.01 * config.actuator.gap
    nan = float("nan")
    values: dict[str, Any] = dict(
        method=s.method, delta_d=s.delta_d, dc_link=config.drive.dc_link, period=1.0 / config.drive.pwm_frequency,
        sample_time=s.adc_sample_time, samples=s.samples_per_period(config.drive.pwm_frequency),
        blanking=s.blanking_samples(), current_noise=noise, resistance=config.actuator.coil.resistance,
        profile=inverse, plant_profile=plant_profile, curvature_correction=s.curvature_correction,
        resistance_period=s.resistance_period if s.resistance_period is not None else nan,
        resistance_filter=s.resistance_filter if s.resistance_filter is not None else nan,
        resistance_min_current=s.resistance_min_current, target_gap_noise=target,
    )
    values.update(changes)
    return Setup(**values)


# ---------------------------------------------------------------------------------------------
# The estimator's formulas


def duty(average_voltage, dc_link):
    """alpha = V_av/(2 V_dc) + 0.5, thesis Eq. (4.9), clipped to [0, 1] (the bridge saturates)."""
    return np.clip(np.asarray(average_voltage, dtype=float) / (2.0 * np.asarray(dc_link)) + 0.5, 0.0, 1.0)


def weight(alpha, method: str, delta_d=0.4):
    """w1(alpha), the weight of L+ in L = w1 L+ + (1 - w1) L- (thesis Eqs. 4.11-4.12).

    "single-slope": the step of Fig. 4.14(a), 1 for alpha >= 0.5 (more rising samples) else 0
    (Sec. 4.1.1); "double-slope": 1/2, both slopes alike (Eq. 4.13 as delta_d grows without
    bound); "weighted": the piecewise-linear Eq. (4.13) of width delta_d.
    """
    a = np.asarray(alpha, dtype=float)
    if method == "single-slope":
        return np.where(a >= 0.5, 1.0, 0.0)
    if method == "double-slope":
        return np.full_like(a, 0.5)
    if method == "weighted":
        return np.clip((a - 0.5) / np.asarray(delta_d, dtype=float) + 0.5, 0.0, 1.0)
    raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")


def effective_weight(w1, rising, falling):
    """w1 after dropping a window too short for a slope (fewer than 2 samples): its weight goes to
    the other window. A period with neither gives NaN."""
    w = np.asarray(w1, dtype=float)
    ok_r, ok_f = np.asarray(rising) >= 2, np.asarray(falling) >= 2
    return np.where(ok_r & ok_f, w, np.where(ok_r, 1.0, np.where(ok_f, 0.0, np.nan)))


def line_fit(window, sample_time):
    """(slope [A/s], mean [A]) of the least-squares straight line through ``window`` (..., N)
    sampled every ``sample_time`` [s], thesis Eq. (4.7). Centred index u = j - (N-1)/2, so the
    slope is sum(u i)/sum(u^2)/T_s and the mean is independent of it."""
    i = np.asarray(window, dtype=float)
    n = i.shape[-1]
    u = np.arange(n) - (n - 1) / 2.0
    return (i @ u) / (n * (n * n - 1) / 12.0) / sample_time, i.mean(axis=-1)


def inductance_from_slope(voltage, mean_current, slope, resistance):
    """L = (v - R i_mean)/slope [H]: Eq. (4.6) with v = +V_dc on the rising window, Eq. (4.8) with
    v = -V_dc on the falling one (the motional term of Eq. 4.3 dropped)."""
    return (np.asarray(voltage) - np.asarray(resistance) * np.asarray(mean_current)) / np.asarray(slope)


def curvature_factor(b, n):
    """kappa = L_line / L on the exact exponential ripple of the R-L circuit [-] (levtune).

    b = R T_s / L is the decay per sample, n the window's samples. With i_j = i_inf - B e^(-b u_j)
    (u_j = j - (n-1)/2) the straight line of Eq. 4.7 and the window mean give, exactly,
    L_line / L = b mean(e^(-b u)) sum(u^2) / (-sum(u e^(-b u))): the closed forms of the two
    geometric sums (sinh, cosh); for n b < 1e-2 their series 1 + b^2 (n^2 + 1)/60 (the next term
    is below 1e-9 there). Rising and falling windows alike (the sign of B drops out).
    """
    b = np.abs(np.asarray(b, dtype=float))
    n = np.asarray(n, dtype=float)
    series = 1.0 + b * b * (n * n + 1.0) / 60.0
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        h, nh = b / 2.0, n * b / 2.0
        total = np.sinh(nh) / np.sinh(h)  # sum e^(-b u)
        first = (0.5 * n * np.cosh(nh) * np.sinh(h) - 0.5 * np.sinh(nh) * np.cosh(h)) / np.sinh(h) ** 2
        exact = b * (total / n) * (n * (n * n - 1.0) / 12.0) / first
    return np.where(n * b < 1e-2, series, exact)


def corrected_inductance(line_inductance, resistance, sample_time, n):
    """L with the curvature correction: the fixed point of L = L_line / kappa(R T_s / L, n)."""
    line = np.asarray(line_inductance, dtype=float)
    value = line
    for _ in range(CURVATURE_ITERATIONS):
        value = line / curvature_factor(np.asarray(resistance) * sample_time / value, n)
    return value


def resistance_estimate(dc_link, rising_mean, rising_slope, falling_mean, falling_slope):
    """R = V_dc (s- + s+)/(i+ s- - i- s+) [Ohm], thesis Eq. (4.10) (L+ = L- solved for R).
    NaN where the denominator is 0 (no current: use the nominal R, Sec. 4.1.2)."""
    den = np.asarray(rising_mean) * falling_slope - np.asarray(falling_mean) * rising_slope
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den != 0, np.asarray(dc_link) * (np.asarray(falling_slope) + rising_slope) / den, np.nan)


def resistance_usable(rising_mean, rising_slope, falling_mean, falling_slope, min_current):
    """Whether Eq. (4.10) is trusted: |i+ s- - i- s+| >= min_current |s- - s+|, i.e. the
    period's mean current is at least ``min_current`` [A] (the denominator ~ i (s- - s+))."""
    den = np.asarray(rising_mean) * falling_slope - np.asarray(falling_mean) * rising_slope
    return np.abs(den) >= np.asarray(min_current) * np.abs(np.asarray(falling_slope) - rising_slope)


def resistance_filter_gain(period, time_constant):
    """beta = 1 - exp(-T_R/tau_R): the first-order low pass R <- R + beta (R_est - R) sampled at
    T_R, exact for a held input (Sec. 4.1.2, Table 4.1: T_R 0.4 s, tau_R 5 s)."""
    return -np.expm1(-np.asarray(period, dtype=float) / time_constant)


def filtered_resistance(previous, estimate, usable, nominal, beta):
    """One R update: the filter's input is the Eq. (4.10) estimate where usable, else the nominal R."""
    target = np.where(usable, estimate, nominal)
    return np.asarray(previous) + np.asarray(beta) * (target - previous)


def gap_from_inductance(setup: Setup, inductance):
    """x = f(L) [m] by the estimator's inverse profile (thesis Sec. 4.1, Eq. 2.23 inverted)."""
    return setup.profile.inverse(inductance)


# ---------------------------------------------------------------------------------------------
# One period


@dataclass(frozen=True)
class PeriodEstimate:
    """The end-of-period results (arrays over the leading axes of the samples): slopes [A/s],
    window means [A], L+ and L- [H] (corrected when the setup says so), w1 [-], L [H], gap [m]."""

    rising_slope: Any
    falling_slope: Any
    rising_mean: Any
    falling_mean: Any
    rising_inductance: Any
    falling_inductance: Any
    weight: Any
    inductance: Any
    gap: Any


def estimate_period(setup: Setup, samples, alpha: float, resistance=None) -> PeriodEstimate:
    """The estimator on one period's ADC samples ``samples`` (..., M) at duty ``alpha`` (scalar,
    known a period ahead, Eq. 4.9) with the resistance ``resistance`` (default nominal)."""
    i = np.asarray(samples, dtype=float)
    if i.shape[-1] != setup.samples:
        raise ValueError(f"a period has {setup.samples} samples, got {i.shape[-1]}")
    r = setup.resistance if resistance is None else resistance
    edge, rising, falling = (int(v) for v in setup.counts(alpha))
    nb, v = setup.blanking, setup.dc_link
    nan = np.full(i.shape[:-1], np.nan)

    def side(window, voltage, n):
        if n < 2:
            return nan, nan, nan
        slope, mean = line_fit(window, setup.sample_time)
        ind = inductance_from_slope(voltage, mean, slope, r)
        if setup.curvature_correction:
            ind = corrected_inductance(ind, r, setup.sample_time, n)
        return slope, mean, ind

    s_r, m_r, l_r = side(i[..., nb:edge], v, rising)
    s_f, m_f, l_f = side(i[..., edge + nb:], -v, falling)
    w1 = float(effective_weight(weight(alpha, setup.method, setup.delta_d), rising, falling))
    ind = (w1 * l_r if w1 > 0 else 0.0) + ((1.0 - w1) * l_f if w1 < 1 else 0.0)
    return PeriodEstimate(s_r, s_f, m_r, m_f, l_r, l_f, w1, ind, gap_from_inductance(setup, ind))


# ---------------------------------------------------------------------------------------------
# The exact ripple of the R-L circuit (for tests, the noise budget's Monte Carlo and simulation)


def ripple(setup: Setup, alpha: float, inductance, resistance=None, start=None):
    """The coil current [A] at the M ADC instants of one period of duty ``alpha``: the exact
    exponential response of the R-L circuit L di/dt = v - R i to Eq. (4.1), the edge on the ADC
    grid (k_edge T_s), no motion. ``start`` = the current at t = 0 [A]; default the periodic
    steady state (mean current about V_dc (2 alpha - 1)/R). Shape: inductance's shape + (M,)."""
    L = np.asarray(inductance, dtype=float)[..., None]
    r = setup.resistance if resistance is None else resistance
    v, ts = setup.dc_link, setup.sample_time
    edge = int(setup.counts(alpha)[0])
    t_edge, tau = edge * ts, L / r
    a1, a2 = np.exp(-t_edge / tau), np.exp(-(setup.period - t_edge) / tau)
    vr = v / r
    i0 = vr * (2.0 * a2 - 1.0 - a1 * a2) / (1.0 - a1 * a2) if start is None else np.asarray(start)[..., None]
    t = np.arange(setup.samples) * ts
    i_edge = vr + (i0 - vr) * a1
    rising = vr + (i0 - vr) * np.exp(-t / tau)
    falling = -vr + (i_edge + vr) * np.exp(-(t - t_edge) / tau)
    return np.where(t < t_edge, rising, falling)


def resistance_update(setup: Setup, samples, resistance=None):
    """(R_est [Ohm], usable) from one double-slope cycle's samples (..., M) at duty 0.5 (Sec.
    4.1.2): Eq. (4.10) on the two windows' slopes (curvature-corrected when the setup says so,
    with the present ``resistance``, default nominal) and means; ``usable`` is False where the mean
    current is below setup.resistance_min_current (then the filter takes the nominal R)."""
    r = setup.resistance if resistance is None else resistance
    est = estimate_period(setup, samples, 0.5, r)
    _, rising, falling = (int(v) for v in setup.counts(0.5))
    s_r, s_f = est.rising_slope, est.falling_slope
    if setup.curvature_correction:  # the slope the exponential's window really has: kappa s_line
        s_r = s_r * curvature_factor(r * setup.sample_time / est.rising_inductance, rising)
        s_f = s_f * curvature_factor(r * setup.sample_time / est.falling_inductance, falling)
    value = resistance_estimate(setup.dc_link, est.rising_mean, s_r, est.falling_mean, s_f)
    usable = resistance_usable(est.rising_mean, s_r, est.falling_mean, s_f, setup.resistance_min_current)
    return value, usable & np.isfinite(value)
