"""The figures of ``analysis.analyse`` for every loop of a batch at once, from its polynomials
(``batch.LoopPolynomials``): the stability verdict, phase margin and crossover, both gain margins,
delay margin, peak sensitivity Ms at the break, the peak sensitivity at the gap sensor
(ISO 14839-3's injection point, ``LoopPolynomials.sensor``) and its zone, and (with ``damping``)
the least-damped closed-loop pair.

The return difference is evaluated by Horner's rule in the delta variable,
1 + L = (1 + L(inf)) char_cl(w)/char_ol(w), on one log grid for the batch. Gain crossovers |L| = 1
are refined by regula falsi (``frequency.refine_sign_changes``); the gain margins come from the
phase crossovers (a pole crosses the unit circle at gain k exactly where L(e^jwT) = -1/k is real
and negative) and from z = 1 and z = -1; Ms by golden-section search around the grid's maximum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.loop import figures_kernel
from levtune.loop import polynomial as poly
from levtune.loop.characteristic import LoopPolynomials
from levtune.loop.disk_margin import GOLDEN_ITERATIONS as DISK_STEPS
from levtune.loop.disk_margin import disk_gain_margin_db, disk_margin, disk_phase_margin_deg
from levtune.loop.frequency import refine_sign_changes
from levtune.loop.lti import poles_to_s

ISO_14839_ZONES = (("A", 3.0), ("B", 4.0), ("C", 5.0))
"""ISO 14839-3 zone limits of the peak sensitivity Ms (A < 3, B < 4, C < 5, D beyond), Ms measured
where the standard injects: added to the gap sensor's signal (``iso_peak_sensitivity``)."""

GAIN_SCAN = (1e-4, 1e4)
"""The loop-gain factors ``analysis.gain_interval`` scans: a stability edge beyond counts as none."""
GOLDEN_STEPS = 40
"""Golden-section steps of a peak's refinement: the bracket (two grid steps in log w) shrinks by
0.618^40 ~ 4e-9, and the peak's value, flat to second order there, is then exact in float64."""
PER_DECADE = 60
"""Grid points per decade on which crossings and the peak of |S| are located before refinement."""
INTEGRATOR = 1e-6
"""An open-loop pole within this distance of z = 1 (s = 0) is an integrator: L(1) is no number."""


@dataclass(frozen=True)
class BatchAnalysis:
    """Per loop (arrays (N,)): stable, and, NaN where unstable (as ``LoopAnalysis``): phase
    margin [deg] and crossover [rad/s], gain margins [dB], gain interval (k_lo, k_hi), delay margin
    [s], Ms and where [rad/s] (all with the loop broken at the break: the command entering the
    plant), the ISO 14839-3 peak sensitivity (loop broken at the gap sensor, S = (measurement +
    d)/d) and where [rad/s], and its zone; zeta and fn [Hz] of the least-damped closed-loop pair
    (``analysis.dominant_mode``; NaN without ``damping``) and the spectral radius max |z| of the
    closed loop (NaN without ``damping``); the symmetric disk margin alpha [-] (``disk_margin``),
    where [rad/s], and the gain [dB] and phase [deg] variation it guarantees."""

    stable: np.ndarray
    spectral_radius: np.ndarray
    phase_margin_deg: np.ndarray
    crossover: np.ndarray
    gain_margin_lower_db: np.ndarray
    gain_margin_upper_db: np.ndarray
    gain_lower: np.ndarray
    gain_upper: np.ndarray
    delay_margin_s: np.ndarray
    peak_sensitivity: np.ndarray
    peak_sensitivity_freq: np.ndarray
    zone: np.ndarray
    zeta: np.ndarray
    fn: np.ndarray
    disk_margin: np.ndarray
    disk_margin_freq: np.ndarray
    disk_gain_margin_db: np.ndarray
    disk_phase_margin_deg: np.ndarray
    iso_peak_sensitivity: np.ndarray
    iso_peak_sensitivity_freq: np.ndarray


class _Gains:
    """1 + L(e^jwT) (or 1 + L(jw)) of every loop of a flat batch, at any (loop, w) pairs."""

    def __init__(self, loops: LoopPolynomials):
        self.dt, self.closed, self.open = loops.dt, loops.closed, loops.open
        self.scale = np.broadcast_to(loops.scale, loops.closed.shape[1:])
        # the smallest root of the open loop's polynomial (in w or s), roughly: an integrator
        # puts a root at 0, where the constant coefficient vanishes against the next one
        with np.errstate(divide="ignore", invalid="ignore"):
            smallest = np.abs(self.open[-1] / self.open[-2])
        self.integrator = ~(smallest > INTEGRATOR)

    def one_plus_l(self, index: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """1 + L of loop index[j] at omega[j] [rad/s] (arrays of one shape)."""
        point = poly.delta(omega, self.dt)
        return self.scale[index] * poly.evaluate(self.closed[:, index], point) / poly.evaluate(self.open[:, index], point)

    def grid(self, block: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """1 + L of every loop of ``block`` (M,) at every omega (F,): (M, F)."""
        point = poly.delta(omega, self.dt)
        ratio = poly.evaluate_on_grid(self.closed[:, block], point)
        ratio /= poly.evaluate_on_grid(self.open[:, block], point)
        ratio *= self.scale[block][:, None]
        return ratio

    def on(self, index: np.ndarray):
        """``one_plus_l`` of the loops ``index`` with their coefficients gathered once: a
        function of omega (the shape of index) for the many steps of a refinement."""
        closed, opened, scale = self.closed[:, index], self.open[:, index], self.scale[index]

        def one_plus(omega):
            point = poly.delta(omega, self.dt)
            return scale * poly.evaluate(closed, point) / poly.evaluate(opened, point)

        return one_plus

    def loop_gain(self, index, omega):
        return self.one_plus_l(index, omega) - 1.0

    def at_infinity(self, block: np.ndarray) -> np.ndarray:
        """L at infinite frequency (continuous loops): 1 + L(inf) = scale, the polynomials monic."""
        return self.scale[block] - 1.0 + 0j

    def at_dc(self, block: np.ndarray) -> np.ndarray:
        """L at w = 0 (z = 1), NaN where the open loop integrates."""
        with np.errstate(divide="ignore", invalid="ignore"):
            value = self.scale[block] * self.closed[-1, block] / self.open[-1, block] - 1.0
        return np.where(self.integrator[block], np.nan, value)


def iso14839_zone(peak_sensitivity) -> str:
    """ISO 14839-3 zone of a peak sensitivity (A < 3, B < 4, C < 5, D beyond; '' if NaN)."""
    if not np.isfinite(peak_sensitivity):
        return "" if np.isnan(peak_sensitivity) else "D"
    for zone, limit in ISO_14839_ZONES:
        if peak_sensitivity < limit:
            return zone
    return "D"


def iso14839_zones(peak_sensitivity: np.ndarray) -> np.ndarray:
    """``iso14839_zone`` of every peak sensitivity of an array (object array of str)."""
    ms = np.asarray(peak_sensitivity, dtype=float)
    zone = np.full(ms.shape, "D", dtype=object)
    for name, limit in reversed(ISO_14839_ZONES):
        zone[ms < limit] = name
    zone[np.isinf(ms)] = "D"
    zone[np.isnan(ms)] = ""
    return zone


def largest_corner(c: np.ndarray) -> np.ndarray:
    """An upper bound on the largest root magnitude of each polynomial c (n+1, ...):
    Fujiwara's bound 2 max_k |c_k/c_0|^(1/k) (Fujiwara 1916); 1 for a constant."""
    c = np.abs(np.asarray(c, dtype=float))
    worst = np.zeros(c.shape[1:])
    for k in range(1, c.shape[0]):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            worst = np.maximum(worst, (c[k] / c[0]) ** (1.0 / k))
    return np.where((worst > 0) & np.isfinite(worst), 2.0 * worst, 1.0)


def smallest_corner(c: np.ndarray, dt: float) -> np.ndarray:
    """A lower bound on the smallest nonzero root magnitude of each polynomial c (n+1, ...) as
    an angular frequency [rad/s]: Fujiwara's bound on the roots of the reversed polynomial,
    |1/r| <= 2 max_k |c_(n-k)/c_n|^(1/k) (Fujiwara 1916), after dropping the roots at 0 (trailing
    coefficients below 1e-9 of the largest); |w|/T for the delta variable (|s| ~ |w|/T below
    Nyquist)."""
    c = np.abs(np.asarray(c, dtype=float))
    n = c.shape[0] - 1
    top = c.max(axis=0)
    bound = np.full(c.shape[1:], np.inf)
    for zeros in range(n):  # the number of roots at the origin
        last = n - zeros
        live = (c[last] > 1e-9 * top) & ~np.isfinite(bound) if zeros else c[last] > 1e-9 * top
        if not np.any(live):
            continue
        worst = np.zeros(c.shape[1:])
        for k in range(1, last + 1):
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                worst = np.maximum(worst, (c[last - k] / c[last]) ** (1.0 / k))
        bound = np.where(live, 1.0 / (2.0 * worst), bound)
    bound = np.where(np.isfinite(bound), bound, 1.0)
    return bound / dt if dt else bound


def _frequency_grid(loops: _Gains, block: np.ndarray) -> np.ndarray:
    """One log grid for a block of loops: from three decades below the smallest corner of any
    open- or closed-loop root (``smallest_corner``) to just below Nyquist (sampled), or to three
    decades above the largest corner (continuous, ``largest_corner``); each end moved a decade at
    a time (up to twelve) while a loop's gain crossover may lie beyond it, that is while |L| at
    the end is on the far side of 1 from where its slope is heading (Bode asymptotes)."""
    corners = np.concatenate([smallest_corner(loops.open[:, block], loops.dt),
                              smallest_corner(loops.closed[:, block], loops.dt)])
    if loops.dt:
        hi = np.pi / loops.dt * (1 - 1e-9)
    else:
        hi = 1e3 * float(np.max(np.concatenate([largest_corner(loops.open[:, block]),
                                                 largest_corner(loops.closed[:, block])])))
    lo = min(float(np.min(corners)) if corners.size else 1.0, hi) / 1e3
    with np.errstate(all="ignore"):
        for _ in range(12):  # |L| still above 1 below the grid and rising as w falls
            inner, outer = (np.abs(loops.loop_gain(block, np.full(block.size, w))) for w in (lo, lo / 10))
            if not np.any((inner < 1.0) & (outer > inner * 1.01)):
                break
            lo /= 10
        for _ in range(12 if not loops.dt else 0):  # above 1 at the top and falling
            inner, outer = (np.abs(loops.loop_gain(block, np.full(block.size, w))) for w in (hi, hi * 10))
            if not np.any((inner > 1.0) & (outer < inner * 0.99)):
                break
            hi *= 10
    return np.geomspace(lo, hi, int(np.ceil(PER_DECADE * np.log10(hi / lo))) + 1)


def dominant_modes(poles_s: np.ndarray):
    """(zeta, fn [Hz]) of ``analysis.dominant_mode`` for each row of poles (N, n) at once: the
    least-damped oscillatory pair, or the slowest real pole where all are real."""
    poles_s = np.where(np.isfinite(poles_s), poles_s, np.nan)
    magnitude = np.maximum(np.abs(poles_s), 1e-300)
    oscillatory = np.abs(poles_s.imag) > 1e-9 * np.maximum(magnitude, 1.0)
    with np.errstate(invalid="ignore"):
        zeta_all = -poles_s.real / magnitude
    any_osc = oscillatory.any(axis=-1)
    pick_osc = np.argmin(np.where(oscillatory, zeta_all, np.inf), axis=-1)
    pick_real = np.nanargmax(np.where(np.isnan(poles_s.real), -np.inf, poles_s.real), axis=-1)
    rows = np.arange(poles_s.shape[0])
    p = poles_s[rows, np.where(any_osc, pick_osc, pick_real)]
    size = np.abs(p)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = np.where(size > 0, -p.real / size, np.nan)
    return zeta, size / (2 * np.pi)


def _crossings(f, values, omega, points):
    """(point index, refined w) of every sign change of ``values`` (M, F) = f on the grid."""
    rows, cols = np.nonzero(np.sign(values[:, :-1]) * np.sign(values[:, 1:]) < 0)
    index = points[rows]
    log_w = np.log(omega)
    return index, refine_sign_changes(lambda w, open_: f(index[open_], w), log_w[cols], log_w[cols + 1],
                                      values[rows, cols], values[rows, cols + 1], rows=True)


def _golden_peak(f, index, lo, hi, iterations=GOLDEN_STEPS):
    """argmax over log w in [lo, hi] of the unimodal f(index, w), per point (golden section)."""
    r = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = np.log(lo), np.log(hi)
    c, d = b - r * (b - a), a + r * (b - a)
    fc, fd = f(index, np.exp(c)), f(index, np.exp(d))
    for _ in range(iterations):
        left = fc > fd  # the maximum lies in [a, d]: d becomes the new b
        a, b = np.where(left, a, c), np.where(left, d, b)
        c, d, fc, fd = np.where(left, b - r * (b - a), d), np.where(left, c, a + r * (b - a)), \
            np.where(left, np.nan, fd), np.where(left, fc, np.nan)
        x = np.where(left, c, d)
        fx = f(index, np.exp(x))
        fc, fd = np.where(left, fx, fc), np.where(left, fd, fx)
    w = np.exp(0.5 * (a + b))
    return w, f(index, w)


def analyse_batch(loops: LoopPolynomials, damping: bool = True, chunk: int = 2_000_000,
                  compiled: bool | None = None) -> BatchAnalysis:
    """The figures of every loop of a flat batch (BatchAnalysis); ``chunk``: grid evaluations per
    block of the numpy path; ``damping``: the least-damped closed-loop pair too (one eigenvalue
    solve per loop); ``compiled``: the C kernel (figures_kernel) or the numpy path, by default
    the kernel where it is available."""
    n = loops.closed.shape[1]
    stable = loops.stable()
    nan = np.full(n, np.nan)
    pm, wc, dm = nan.copy(), nan.copy(), nan.copy()
    lower, upper, ms, ms_w = nan.copy(), nan.copy(), nan.copy(), nan.copy()
    disk = (nan.copy(), nan.copy())
    points = np.flatnonzero(stable)
    gains = _Gains(loops)
    sensor = _Gains(loops.sensor) if loops.sensor is not None else None
    iso, iso_w = nan.copy(), nan.copy()
    if points.size:
        omega = _frequency_grid(gains, points)
        if figures_kernel.available() if compiled is None else compiled:
            _compiled_figures(gains, points, omega, pm, wc, dm, lower, upper, ms, ms_w, disk)
            if sensor is not None:
                iso[points], iso_w[points] = _compiled_peak(sensor, points, omega)
        else:
            per = max(1, chunk // omega.size)
            for start in range(0, points.size, per):
                block = points[start:start + per]
                _figures(gains, block, omega, pm, wc, dm, lower, upper, ms, ms_w, disk)
                if sensor is not None:
                    iso[block], iso_w[block] = _peak_sensitivity(sensor, block, omega, sensor.grid(block, omega))
    if sensor is None:  # one feedback path: the sensitivity at the sensor is the one at the break
        iso, iso_w = ms.copy(), ms_w.copy()
    with np.errstate(divide="ignore"):
        gm_lower = np.where(np.isnan(lower), np.nan, np.where(lower > 0, -20 * np.log10(np.where(lower > 0, lower, 1.0)), np.inf))
        gm_upper = 20 * np.log10(upper)
    if damping:
        closed = loops.closed_poles()
        radius = np.max(np.abs(closed), axis=-1) if closed.shape[-1] else np.zeros(n)
        zeta, fn = dominant_modes(poles_to_s(closed, loops.dt))
    else:
        radius, zeta, fn = nan.copy(), nan.copy(), nan.copy()
    zone = iso14839_zones(iso)
    return BatchAnalysis(stable, radius, pm, wc, gm_lower, gm_upper, lower, upper, dm, ms, ms_w, zone, zeta, fn,
                         disk[0], disk[1], disk_gain_margin_db(disk[0]), disk_phase_margin_deg(disk[0]), iso, iso_w)


def _compiled_figures(gains: _Gains, block, omega, pm, wc, dm, lower, upper, ms, ms_w, disk) -> None:
    """``_figures`` by the C kernel (figures.c): the same figures, written into the arrays."""
    out = figures_kernel.block_figures(gains.closed[:, block], gains.open[:, block], gains.scale[block],
                                       gains.integrator[block], gains.dt, omega, GAIN_SCAN, GOLDEN_STEPS,
                                       DISK_STEPS)
    pm[block], wc[block], dm[block] = out["phase_margin_deg"], out["crossover"], out["delay_margin_s"]
    lower[block], upper[block] = out["gain_lower"], out["gain_upper"]
    ms[block], ms_w[block] = out["peak_sensitivity"], out["peak_sensitivity_freq"]
    disk[0][block], disk[1][block] = out["disk_margin"], out["disk_margin_freq"]


def _compiled_peak(sensor: _Gains, block, omega) -> tuple[np.ndarray, np.ndarray]:
    """(Ms, where [rad/s]) of the loops ``block`` broken at the gap sensor, by the C kernel's
    peak sensitivity (the same golden section as ``_peak_sensitivity``)."""
    out = figures_kernel.block_figures(sensor.closed[:, block], sensor.open[:, block], sensor.scale[block],
                                       sensor.integrator[block], sensor.dt, omega, GAIN_SCAN, GOLDEN_STEPS,
                                       DISK_STEPS, peak_only=True)
    return out["peak_sensitivity"], out["peak_sensitivity_freq"]


def _figures(gains: _Gains, block, omega, pm, wc, dm, lower, upper, ms, ms_w, disk) -> None:
    """The frequency-domain figures of the stable points ``block``, written into the arrays."""
    one_plus = gains.grid(block, omega)
    L = one_plus - 1.0
    # gain crossovers |L| = 1: phase margin (the smallest in magnitude) and delay margin
    with np.errstate(divide="ignore"):
        index, w = _crossings(lambda i, x: np.log(np.abs(gains.loop_gain(i, x))), np.log(np.abs(L)), omega, block)
    margin = np.angle(-gains.loop_gain(index, w))
    order = np.lexsort((np.abs(margin), index))
    first = np.ones(order.size, dtype=bool)
    first[1:] = index[order][1:] != index[order][:-1]
    chosen = order[first]
    pm[block], dm[block] = np.inf, np.inf
    pm[index[chosen]], wc[index[chosen]] = np.degrees(margin[chosen]), w[chosen]
    np.minimum.at(dm, index, np.mod(margin, 2 * np.pi) / w)
    if not gains.dt:
        # |L(j inf)| > 1: 1 + L(inf) e^(-sT) = 0 has roots with Re s -> ln|L(inf)|/T > 0 for every
        # T > 0 (a delayed loop of neutral type): no delay is tolerated
        dm[block] = np.where(np.abs(gains.at_infinity(block)) > 1.0, 0.0, dm[block])
    # phase crossovers on the negative real axis: the gains -1/L at which a pole crosses |z| = 1
    def imag(i, x):
        value = gains.loop_gain(i, x)
        return value.imag / np.abs(value)

    with np.errstate(invalid="ignore"):
        index, w = _crossings(imag, L.imag / np.abs(L), omega, block)
    value = gains.loop_gain(index, w)
    keep = value.real < 0
    k_index, k = index[keep], -1.0 / value.real[keep]
    # z = -1 (Nyquist) when sampled, w = inf when continuous
    ends = [gains.loop_gain(block, np.full(block.size, np.pi / gains.dt)) if gains.dt else gains.at_infinity(block)]
    ends.append(gains.at_dc(block))  # z = 1
    for end in ends:
        real = np.isfinite(end) & (end.real < 0)
        k_index, k = np.concatenate([k_index, block[real]]), np.concatenate([k, -1.0 / end.real[real]])
    k_lo, k_hi = GAIN_SCAN
    low = np.zeros(pm.size)
    high = np.full(pm.size, np.inf)
    below, above = k < 1.0, k > 1.0
    np.maximum.at(low, k_index[below], k[below])
    np.minimum.at(high, k_index[above], k[above])
    lower[block] = np.where(low[block] < k_lo, 0.0, low[block])
    upper[block] = np.where(high[block] > k_hi, np.inf, high[block])
    # peak sensitivity max |1/(1 + L)|, refined around the grid maximum
    one_plus_block = gains.on(block)
    ms[block], ms_w[block] = _peak_sensitivity(gains, block, omega, one_plus)
    # the symmetric disk margin (alpha, where) of loop.disk_margin on the same grid, L(0) as for Ms
    disk[0][block], disk[1][block] = disk_margin(lambda w: one_plus_block(w) - 1.0, omega, L, gains.at_dc(block))


def _peak_sensitivity(gains: _Gains, block, omega, one_plus) -> tuple[np.ndarray, np.ndarray]:
    """(Ms, where [rad/s]) of the loops ``block``: Ms = sup |1/(1 + L)| (1 + L of ``gains``, on
    the grid ``one_plus`` (M, F) at ``omega``), refined around the grid maximum by golden
    section; 0 rad/s where the supremum is at w = 0 (no integrator: |S| may rise towards it)."""
    s = 1.0 / np.abs(one_plus)
    peak = np.argmax(s, axis=1)
    lo = omega[np.maximum(peak - 1, 0)]
    hi = omega[np.minimum(peak + 1, omega.size - 1)]
    one_plus_block = gains.on(block)
    w_peak, value_peak = _golden_peak(lambda i, x: 1.0 / np.abs(one_plus_block(x)), block, lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        at_dc = np.where(gains.integrator[block], 0.0, 1.0 / np.abs(1.0 + gains.at_dc(block)))
    dc = at_dc > value_peak
    return np.where(dc, at_dc, value_peak), np.where(dc, 0.0, w_peak)
