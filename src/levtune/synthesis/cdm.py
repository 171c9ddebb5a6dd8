"""Manabe's coefficient diagram method (CDM) and the CDM designs of thesis 001 Ch. 3.

Target polynomial (thesis Eqs. 3.6-3.12) for order n, equivalent time constant tau and
stability indices gamma_1..gamma_{n-1}:

    a_1 = a_0 tau,   a_i = a_0 tau^i / (gamma_{i-1} gamma_{i-2}^2 ... gamma_1^{i-1})

equivalently a_{i+1} = a_i^2 / (gamma_i a_{i-1}) (Eq. 3.6). Manabe's defaults are gamma_1 = 2.5,
gamma_i = 2 for i >= 2. Polynomials are returned with the highest power first along the last
axis (numpy ``polyval``/``roots`` order). All functions broadcast over numpy arrays.

Sign convention (ERRATA, common): plant G(s) = -k_i/(m s^2 + k_x), controllers in negative
feedback, so the stabilising gap gains come out negative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GAMMA1 = 2.5
"""Manabe's default first stability index gamma_1 (thesis Sec. 3.1.1)."""
GAMMA = 2.0
"""Manabe's default stability index gamma_i for i >= 2 (thesis Sec. 3.1.1)."""


def _f(value):
    return np.asarray(value, dtype=float)


# --------------------------------------------------------------------------------------------
# Polynomials
# --------------------------------------------------------------------------------------------


def default_stability_indices(order):
    """Manabe's stability indices (gamma_1, ..., gamma_{n-1}) = (2.5, 2, 2, ...) [-]."""
    order = int(order)
    if order < 1:
        raise ValueError(f"polynomial order must be >= 1, got {order}")
    return np.array([GAMMA1] + [GAMMA] * (order - 2))[: order - 1]


def target_polynomial(tau, order, gammas=None, *, monic=True):
    """CDM target polynomial coefficients, highest power first, thesis Eqs. (3.9)-(3.12).

    tau [s] (array-like), order n >= 1, gammas: n-1 stability indices, a sequence whose entries
    may be arrays or an array whose last axis is i = 1..n-1 (default Manabe's 2.5, 2, 2, ...). monic=True scales to a_n = 1 (the form the thesis matches
    gains against, Sec. 3.1.1 "a_n = 1"); monic=False keeps a_0 = 1 (Eqs. 4.18 and 4.20 form).
    Returns an array of shape broadcast(tau, gammas) + (n + 1,).
    """
    order = int(order)
    if gammas is None:
        gammas = default_stability_indices(order)
    if isinstance(gammas, np.ndarray) and gammas.ndim > 1:
        g = [gammas[..., j] for j in range(gammas.shape[-1])]  # batch, last axis = index i
    else:
        g = list(gammas)
    if len(g) != order - 1:
        raise ValueError(f"order {order} needs {order - 1} stability indices, got {len(g)}")
    tau, *g = np.broadcast_arrays(_f(tau), *(_f(v) for v in g))
    coeffs = [np.ones_like(tau), tau]
    for i in range(1, order):
        coeffs.append(coeffs[i] ** 2 / (g[i - 1] * coeffs[i - 1]))
    poly = np.stack(coeffs[: order + 1][::-1], axis=-1)
    if monic:
        poly = poly / poly[..., :1]
    return poly


def stability_indices(coefficients):
    """gamma_i = a_i^2/(a_{i+1} a_{i-1}), i = 1..n-1 [-], thesis Eq. (3.6).

    coefficients: highest power first along the last axis. Returns (gamma_1, ..., gamma_{n-1}).
    """
    a = _f(coefficients)[..., ::-1]  # a_0 first
    return a[..., 1:-1] ** 2 / (a[..., 2:] * a[..., :-2])


def equivalent_time_constant(coefficients):
    """tau = a_1/a_0 [s], thesis Eq. (3.7). coefficients: highest power first."""
    a = _f(coefficients)
    return a[..., -2] / a[..., -1]


def stability_limits(gammas):
    """gamma_i* = 1/gamma_{i+1} + 1/gamma_{i-1} with gamma_0 = gamma_n = inf, thesis Eq. (3.8).

    gammas: (gamma_1, ..., gamma_{n-1}) along the last axis. Returns the same shape.
    """
    inv = 1.0 / _f(gammas)
    pad = np.zeros(inv.shape[:-1] + (1,))
    inv = np.concatenate([pad, inv, pad], axis=-1)
    return inv[..., 2:] + inv[..., :-2]


@dataclass(frozen=True)
class StabilityCheck:
    """Stability indices against their limits (thesis Eq. 3.8).

    gammas, limits [-] (last axis i = 1..n-1); at_or_below: bool, gamma_i <= gamma_i* (within a
    relative tolerance); indices: 1-based i at or below their limit (any element of a batch).
    """

    gammas: np.ndarray
    limits: np.ndarray
    at_or_below: np.ndarray
    indices: tuple[int, ...]

    @property
    def ok(self) -> bool:
        """True when every index lies strictly above its limit."""
        return not self.indices


def check_stability_limits(gammas, rtol=1e-9) -> StabilityCheck:
    """Report which gamma_i are at or below gamma_i* (thesis Eq. 3.8, Sec. 3.1.2).

    Example from the thesis: third order with gamma_1 = 2.5 gives gamma_2* = 0.4, where the CDM
    PD design loses its damping (tau_D = tau, k_D = 0).
    """
    g = _f(gammas)
    limits = stability_limits(g)
    below = (g < limits) | np.isclose(g, limits, rtol=rtol, atol=0.0)
    flat = below.reshape(-1, below.shape[-1]) if below.ndim else below.reshape(1, -1)
    indices = tuple(int(i) + 1 for i in np.flatnonzero(np.any(flat, axis=0)))
    return StabilityCheck(gammas=g, limits=limits, at_or_below=below, indices=indices)


def polynomial_roots(coefficients):
    """Roots of polynomials (highest power first along the last axis), batched [rad/s].

    Eigenvalues of the companion matrices (what ``numpy.roots`` does, but broadcast over the
    leading axes). Returns complex array (..., n), sorted by real part then imaginary part.
    """
    a = _f(coefficients)
    a = a / a[..., :1]
    n = a.shape[-1] - 1
    comp = np.zeros(a.shape[:-1] + (n, n))
    comp[..., 0, :] = -a[..., 1:]
    if n > 1:
        comp[..., np.arange(1, n), np.arange(n - 1)] = 1.0
    return np.sort_complex(np.linalg.eigvals(comp))


# --------------------------------------------------------------------------------------------
# Current PI (Table 4.3)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CDMCurrentPI:
    """CDM current PI v = (K_P + K_I/s)(i_ref - i) on 1/(L_0 s + R) (thesis Table 4.3).

    kp K_P [V/A], ki K_I [V/(A s)], tau_c [s], target: the 2nd-order CDM polynomial (monic,
    highest first), closed_loop_poles [rad/s] of L_0 s^2 + (R + K_P) s + K_I.
    """

    kp: np.ndarray
    ki: np.ndarray
    tau_c: np.ndarray
    target: np.ndarray
    closed_loop_poles: np.ndarray

    @property
    def tn(self):
        """Integral time T_N = K_P/K_I [s]."""
        return self.kp / self.ki


def cdm_current_pi(inductance, resistance, tau_c, gamma1=GAMMA1) -> CDMCurrentPI:
    """K_P = gamma_1 L_0/tau_c - R, K_I = gamma_1 L_0/tau_c^2 (thesis Table 4.3, ERRATA 001-3).

    Matching L_0 s^2 + (R + K_P) s + K_I to the 2nd-order CDM polynomial of tau_c.
    inductance L_0 [H], resistance R [Ohm], tau_c [s]. ERRATA 001-3: K_I = 603.7 V/(A s),
    printed 6.037. K_P <= 0 (tau_c too slow for the coil) is returned as is; check it.
    """
    L0, R, tau_c = np.broadcast_arrays(_f(inductance), _f(resistance), _f(tau_c))
    target = target_polynomial(tau_c, 2, [gamma1])
    kp = target[..., 1] * L0 - R
    ki = target[..., 2] * L0
    den = np.stack([L0, R + kp, ki], axis=-1)
    return CDMCurrentPI(kp=kp, ki=ki, tau_c=tau_c, target=target,
                        closed_loop_poles=polynomial_roots(den))


# --------------------------------------------------------------------------------------------
# Air-gap PD with approximate derivative (Eqs. 3.2-3.5, Table 3.1 / 4.3)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CDMPD:
    """CDM air-gap PD in the feedback path, i = k_ref x_ref - PD(s) x (thesis Fig. 3.1).

    PD(s) = k_P + k_D s/(tau_D s + 1) (Eq. 3.2): k_p [A/m], k_d [A s/m], tau_d [s];
    k_ref [A/m] makes the closed-loop DC gain 1 (Sec. 3.1); tau [s]; target: monic 3rd-order CDM
    polynomial (highest first); closed_loop_num/den of Eq. (3.3) corrected (ERRATA 001-10),
    highest first; closed_loop_poles [rad/s] (roots of den) and target_poles.
    """

    k_p: np.ndarray
    k_d: np.ndarray
    tau_d: np.ndarray
    k_ref: np.ndarray
    tau: np.ndarray
    target: np.ndarray
    target_poles: np.ndarray
    closed_loop_num: np.ndarray
    closed_loop_den: np.ndarray
    closed_loop_poles: np.ndarray


def pd_closed_loop(mass, k_i, k_x, k_p, k_d, tau_d, k_ref):
    """Closed PD loop X/X_ref, thesis Eq. (3.3) with ERRATA 001-10 (numerator (tau_D s + 1)).

    num = -k_i k_ref [tau_D, 1],
    den = [m tau_D, m, k_x tau_D - k_i k_P tau_D - k_i k_D, k_x - k_i k_P] (highest first).
    """
    m, ki, kx, kp, kd, td, kr = np.broadcast_arrays(
        *(_f(v) for v in (mass, k_i, k_x, k_p, k_d, tau_d, k_ref))
    )
    num = -(ki * kr)[..., None] * np.stack([td, np.ones_like(td)], axis=-1)
    den = np.stack([m * td, m, kx * td - ki * kp * td - ki * kd, kx - ki * kp], axis=-1)
    return num, den


def cdm_pd(mass, k_i, k_x, tau, gammas=None) -> CDMPD:
    """CDM PD gains by thesis Eq. (3.5), at equivalent time constant tau [s].

    Divide Eq. (3.3)'s denominator by m tau_D and match it to the monic target
    s^3 + a_2 s^2 + a_1 s + a_0:
        tau_D = 1/a_2,  k_P = (a_0 m tau_D - k_x)/(-k_i),
        k_D = (a_1 m tau_D - k_x tau_D + k_i k_P tau_D)/(-k_i),
    and k_ref = (k_i k_P - k_x)/k_i, the inverse DC gain of the loop.
    mass [kg], k_i [N/A], k_x [N/m]; gammas (gamma_1, gamma_2), default (2.5, 2).
    Table 3.1 (tau = 0.05 s): k_P = -773 A/m, k_D = -9.68 A s/m, tau_D = 0.01 s.
    """
    m, ki, kx, tau = np.broadcast_arrays(_f(mass), _f(k_i), _f(k_x), _f(tau))
    target = target_polynomial(tau, 3, gammas)
    a2, a1, a0 = target[..., 1], target[..., 2], target[..., 3]
    tau_d = 1.0 / a2
    k_p = (a0 * m * tau_d - kx) / -ki
    k_d = (a1 * m * tau_d - kx * tau_d + ki * k_p * tau_d) / -ki
    k_ref = (ki * k_p - kx) / ki
    num, den = pd_closed_loop(m, ki, kx, k_p, k_d, tau_d, k_ref)
    return CDMPD(
        k_p=k_p, k_d=k_d, tau_d=tau_d, k_ref=k_ref, tau=tau, target=target,
        target_poles=polynomial_roots(target), closed_loop_num=num, closed_loop_den=den,
        closed_loop_poles=polynomial_roots(den),
    )
