"""Observers of thesis 001 Sec. 4.2: Luenberger state observer and disturbance observer (DOB).

Both act on the two-state mechanical model of thesis Eq. (2.21), states (dx [m], dx' [m/s]),
input di [A] (the coil current, i.e. the current loop is taken as ideal), measured output
y = dx [m] (the estimated gap of the sensorless method, Sec. 4.1):

    A_2 = [[0, 1], [-k_x/m, 0]],  B_2 = [[0], [-k_i/m]],  C = [1, 0]

whose transfer function is the nominal plant G_po(s) = -k_i/(m s^2 + k_x) of Eq. (2.15)
(ERRATA, common sign convention). Each observer has one tuning time constant (tau_O, tau_Q) and
a CDM polynomial with a_0 = 1. All functions broadcast over numpy arrays; matrices carry the
batch on the leading axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.synthesis.cdm import GAMMA1, polynomial_roots, target_polynomial


def _f(value):
    return np.asarray(value, dtype=float)


def mechanical_model(mass, k_i, k_x):
    """(A_2 (..., 2, 2), B_2 (..., 2, 1), C (..., 1, 2)) of thesis Eq. (2.21), y = dx."""
    m, ki, kx = np.broadcast_arrays(_f(mass), _f(k_i), _f(k_x))
    A = np.zeros(m.shape + (2, 2))
    A[..., 0, 1] = 1.0
    A[..., 1, 0] = -kx / m
    B = np.zeros(m.shape + (2, 1))
    B[..., 1, 0] = -ki / m
    C = np.zeros(m.shape + (1, 2))
    C[..., 0, 0] = 1.0
    return A, B, C


# --------------------------------------------------------------------------------------------
# Luenberger observer, Eqs. (4.15)-(4.18)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LuenbergerObserver:
    """Luenberger observer x_hat' = (A - L C) x_hat + B di + L y (thesis Eq. 4.16-4.17).

    l1 [1/s], l2 [1/s^2]; tau_o [s]; target: the CDM polynomial
    tau_O^2/gamma_1 s^2 + tau_O s + 1 (a_0 = 1, highest first); poles: eig(A - L C) [rad/s].
    State-space block (``a, b, c, d``): inputs [di [A], y [m]], outputs [dx_hat [m],
    dx'_hat [m/s]].
    """

    l1: np.ndarray
    l2: np.ndarray
    tau_o: np.ndarray
    target: np.ndarray
    poles: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray


def luenberger_observer(mass, k_i, k_x, tau_o, gamma1=GAMMA1) -> LuenbergerObserver:
    """Observer gains from thesis Eq. (4.18) matched to 1 + tau_O s + tau_O^2/gamma_1 s^2.

    |sI - (A - L C)| = s^2 + l1 s + k_x/m + l2, so l1 = gamma_1/tau_O and
    l2 = gamma_1/tau_O^2 - k_x/m. mass [kg], k_i [N/A], k_x [N/m], tau_o [s].
    ERRATA 001-7: the text uses tau_O = 0.01 s, Table 4.3 0.012 s. The thesis prints no gains.
    """
    m, ki, kx, tau_o = np.broadcast_arrays(_f(mass), _f(k_i), _f(k_x), _f(tau_o))
    target = target_polynomial(tau_o, 2, [gamma1], monic=False)
    monic = target / target[..., :1]
    l1 = monic[..., 1]
    l2 = monic[..., 2] - kx / m
    A, B, C = mechanical_model(m, ki, kx)
    gain = np.stack([l1, l2], axis=-1)[..., :, None]
    a = A - gain @ C
    b = np.concatenate([B, gain], axis=-1)
    c = np.broadcast_to(np.eye(2), a.shape).copy()
    d = np.zeros(a.shape)
    return LuenbergerObserver(
        l1=l1, l2=l2, tau_o=tau_o, target=target,
        poles=np.sort_complex(np.linalg.eigvals(a)), a=a, b=b, c=c, d=d,
    )


# --------------------------------------------------------------------------------------------
# Disturbance observer, Eqs. (4.19)-(4.20)
# --------------------------------------------------------------------------------------------


def q_filter(tau_q, gamma1=GAMMA1):
    """Q(s) = 1/(tau_Q^2/gamma_1 s^2 + tau_Q s + 1), thesis Eq. (4.20).

    Returns (num (..., 1), den (..., 3)), highest power first. tau_q [s].
    """
    den = target_polynomial(tau_q, 2, [gamma1], monic=False)
    return np.ones(den.shape[:-1] + (1,)), den


@dataclass(frozen=True)
class DisturbanceObserver:
    """DOB of thesis Fig. 4.22-4.23 on the nominal plant G_po = -k_i/(m s^2 + k_x) (Eq. 2.15).

    Signal convention: the disturbance d [A] is input-equivalent, y = G_p (u + d), where u [A]
    is the current actually applied to the plant; the estimate is

        d_hat = Q G_po^-1 y - Q u,

    and the compensation is u = u_c - d_hat (u_c from the gap controller), which gives
    Eq. (4.19). For G_p = G_po, d_hat = Q d exactly.

    tau_q [s]; q_num, q_den: Q(s) (Eq. 4.20); qinv_num, qinv_den: Q(s) G_po^-1(s) [A/m]
    (proper: relative degree 0); all highest power first. Block (``a, b, c, d``), 2 states,
    inputs [u [A], y [m]], output d_hat [A] (observable canonical form). poles: roots of the
    Q denominator [rad/s].
    """

    tau_q: np.ndarray
    q_num: np.ndarray
    q_den: np.ndarray
    qinv_num: np.ndarray
    qinv_den: np.ndarray
    poles: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray


def disturbance_observer(mass, k_i, k_x, tau_q, gamma1=GAMMA1) -> DisturbanceObserver:
    """DOB with the Q filter of thesis Eq. (4.20) on the nominal plant of Eq. (2.15).

    Q G_po^-1 = (m s^2 + k_x)/(-k_i (q2 s^2 + q1 s + 1)), q2 = tau_Q^2/gamma_1, q1 = tau_Q.
    With den_Q = q2 (s^2 + alpha1 s + alpha0): from u, -alpha0/(s^2 + alpha1 s + alpha0);
    from y, g + g((k_x/m - alpha0) - alpha1 s)/(s^2 + alpha1 s + alpha0), g = -m/(k_i q2).
    mass [kg], k_i [N/A], k_x [N/m], tau_q [s].
    """
    m, ki, kx, tau_q = np.broadcast_arrays(_f(mass), _f(k_i), _f(k_x), _f(tau_q))
    q_num, q_den = q_filter(tau_q, gamma1)
    q2 = q_den[..., 0]
    alpha1, alpha0 = q_den[..., 1] / q2, q_den[..., 2] / q2
    g = -m / (ki * q2)
    a = np.zeros(m.shape + (2, 2))
    a[..., 0, 0] = -alpha1
    a[..., 0, 1] = 1.0
    a[..., 1, 0] = -alpha0
    b = np.zeros(m.shape + (2, 2))
    b[..., 1, 0] = -alpha0
    b[..., 0, 1] = -g * alpha1
    b[..., 1, 1] = g * (kx / m - alpha0)
    c = np.zeros(m.shape + (1, 2))
    c[..., 0, 0] = 1.0
    d = np.zeros(m.shape + (1, 2))
    d[..., 0, 1] = g
    qinv_num = np.stack([m, np.zeros_like(m), kx], axis=-1) / -ki[..., None]
    return DisturbanceObserver(
        tau_q=tau_q, q_num=q_num, q_den=q_den, qinv_num=qinv_num, qinv_den=q_den,
        poles=polynomial_roots(q_den), a=a, b=b, c=c, d=d,
    )
