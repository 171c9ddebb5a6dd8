"""Air-gap controller designs of paper 000 Sec. 3.2: the PID as a damped harmonic oscillator.

The plant is G(s) = -k_i/(m s^2 + k_x) with k_x < 0 (paper 000 Eq. 22, ERRATA common). The
controller acts in negative feedback, so the stabilising gains come out negative (ERRATA common).
All functions broadcast over numpy arrays (a K_c sweep is the same code as one design).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OscillatorPID:
    """Oscillator-based PID of paper 000 with its target oscillator (m, c, d).

    kc [-], c [N/m], d [N s/m], k_pid [A/m], tv [s], tn [s]. The target_* values describe the
    oscillator m x'' + d x' + c x = 0 (Eqs. 33-35, what Table 2 prints); they are NOT the
    closed-loop poles (ERRATA 000-4).
    """

    kc: float
    c: float
    d: float
    k_pid: float
    tv: float
    tn: float
    target_zeta: float
    target_f0: float
    target_fd: float


def spring_constant(kc, k_x):
    """Virtual spring constant c = K_c k_delta [N/m] (paper 000 Sec. 4.2, Fig. 10)."""
    return np.asarray(kc, dtype=float) * k_x


def damping_constant(mass, k_x, c):
    """Damping constant d = -sqrt(4 m (2 k_delta - c)) [N s/m], paper 000 Eq. (32).

    Exists only where 2 k_delta - c > 0, i.e. K_c > 2; NaN elsewhere.
    """
    with np.errstate(invalid="ignore"):
        return -np.sqrt(4.0 * mass * (2.0 * np.asarray(k_x, dtype=float) - c))


def pid_gain(k_i, k_x, c):
    """K_PID = K_PD = (c - k_delta)/k_I [A/m], paper 000 Eqs. (27), (38)."""
    return (np.asarray(c, dtype=float) - k_x) / k_i


def derivative_time(k_x, c, d):
    """T_V = d/(c - k_delta) [s], paper 000 Eq. (28)."""
    return np.asarray(d, dtype=float) / (np.asarray(c, dtype=float) - k_x)


def target_oscillator(mass, c, d):
    """Target oscillator (zeta, f0 [Hz], f_d [Hz]) of paper 000 Eqs. (33)-(35).

    omega_0 = sqrt(|c|/m) (ERRATA 000-3: c < 0), zeta = d/(2 m omega_0) (negative by
    construction, Table 2 prints -0.65), f_d = f0 sqrt(1 - zeta^2).
    """
    omega0 = np.sqrt(np.abs(c) / mass)
    zeta = np.asarray(d, dtype=float) / (2.0 * mass * omega0)
    f0 = omega0 / (2.0 * np.pi)
    with np.errstate(invalid="ignore"):
        fd = f0 * np.sqrt(1.0 - zeta**2)
    return zeta, f0, fd


def oscillator_pid(mass, k_i, k_x, kc, tn_over_tv) -> OscillatorPID:
    """Design the air-gap PID of paper 000 for the spring-constant factor K_c.

    c = K_c k_delta, d by Eq. (32), K_PID by Eq. (38), T_V by Eq. (28), T_N = (T_N/T_V) T_V
    (Sec. 3.2: 'T_N as a multiple of T_V'), and the target oscillator of Eqs. (33)-(35).
    """
    c = spring_constant(kc, k_x)
    d = damping_constant(mass, k_x, c)
    tv = derivative_time(k_x, c, d)
    zeta, f0, fd = target_oscillator(mass, c, d)
    return OscillatorPID(
        kc=kc, c=c, d=d, k_pid=pid_gain(k_i, k_x, c), tv=tv, tn=tn_over_tv * tv,
        target_zeta=zeta, target_f0=f0, target_fd=fd,
    )


def eq40_polynomials(mass, k_i, k_x, k_pid, tn, tv):
    """Numerator and denominator of the closed PID loop, paper 000 Eq. (40) corrected.

    ERRATA 000-1: the s^2 coefficient is -k_I K_PID T_N T_V. Ideal current loop, ideal PID with
    the derivative on the error (Eq. 37). Returns (num, den), each with the highest power first
    along the last axis: num = -k_I K [T_N T_V, T_N, 1],
    den = [T_N m, -k_I K T_N T_V, (k_delta - k_I K) T_N, -k_I K].
    """
    k_pid, tn, tv = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (k_pid, tn, tv)))
    g = k_i * k_pid
    num = -g[..., None] * np.stack([tn * tv, tn, np.ones_like(tn)], axis=-1)
    den = np.stack([tn * mass, -g * tn * tv, (k_x - g) * tn, -g], axis=-1)
    return num, den


def eq40_stability_limit(mass, k_x, tn, tv):
    """Lowest K_c for which corrected Eq. (40) is stable with T_N, T_V held [-] (ERRATA 000-6).

    Hurwitz condition of the cubic a3 s^3 + a2 s^2 + a1 s + a0 with k_I K_PID = (K_c - 1) k_delta:
    a1 > 0 needs K_c > 2 and a2 a1 > a3 a0 needs (K_c - 2)|k_delta| T_V T_N > m, so
    K_c,min = 2 + m / (|k_delta| T_V T_N).
    """
    return 2.0 + mass / (np.abs(k_x) * np.asarray(tv, dtype=float) * tn)


def eq40_stability_limit_retuned(tn_over_tv):
    """Lowest K_c for which corrected Eq. (40) is stable when T_V, T_N are retuned at every K_c [-].

    The Hurwitz condition of :func:`eq40_stability_limit`, (K_c - 2)|k_delta| T_V T_N > m, with
    T_V = 2 sqrt(m (K_c - 2)|k_delta|)/((K_c - 1)|k_delta|) (Eqs. 28, 32) and T_N = r T_V reads
    4 r (K_c - 2)^2 > (K_c - 1)^2, i.e. K_c > (4 sqrt(r) - 1)/(2 sqrt(r) - 1), independent of the
    plant (r = 9: K_c > 2.2). No K_c is stable for r <= 1/4 (returns inf).
    """
    root = np.sqrt(np.asarray(tn_over_tv, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(2.0 * root > 1.0, (4.0 * root - 1.0) / (2.0 * root - 1.0), np.inf)


def pd_double_pole(mass, d):
    """Closed PD loop pole of Eq. (30) with the design's gains [rad/s] (ERRATA 000-4).

    With K_PD and T_V of Eqs. (27), (28), (32) the denominator of Eq. (30) is
    m s^2 - d s + (2 k_delta - c), a critically damped double pole at s = d/(2m).
    """
    return np.asarray(d, dtype=float) / (2.0 * mass)


def pd_static_error(kc):
    """Static error of the closed PD loop for a unit set-point step, 1 - (K_c - 1)/(K_c - 2).

    Paper 000 Eq. (36) corrected (ERRATA 000-5: final value theorem with lim s E(s)).
    """
    kc = np.asarray(kc, dtype=float)
    return 1.0 - (kc - 1.0) / (kc - 2.0)
