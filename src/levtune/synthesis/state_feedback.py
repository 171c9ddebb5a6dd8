"""State-feedback designs of thesis 001: three-state feedback (Sec. 3.2) and zero power (Sec. 5.3).

Model (thesis Eqs. 2.22, 3.13, 5.5), states (dx, dx', di), input dv:

    m dx''  = -k_x dx - k_i di
    L_0 di' = dv - R di + k_i dx'          (motional voltage, Eq. 2.19 / ERRATA common)

The thesis keeps the motional term: A_3[2, 1] = +k_i/L_0, which is what puts k_i^2/(m L_0) into
the characteristic polynomials (3.16) and (5.8). Control laws (negative feedback):

    three-state:  dv = -K x + k_ref x_ref,                K = [k1, k2, k3]         (Eq. 3.14)
    zero power:   dv = -K x + k_e x_e,  x_e' = i_ref - di                         (Eqs. 5.6-5.7)

Gains are found by matching det(sI - (A - B K)) to the monic CDM target polynomial of tau
(``levtune.synthesis.cdm.target_polynomial``). All functions broadcast over numpy arrays; matrices carry the
batch on the leading axes, shape (..., n, n).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.synthesis.cdm import polynomial_roots, target_polynomial


def _f(value):
    return np.asarray(value, dtype=float)


def three_state_model(mass, k_i, k_x, inductance, resistance):
    """(A_3, B_3) of thesis Eq. (2.22)/(3.13): states (dx [m], dx' [m/s], di [A]), input dv [V].

    Returns A (..., 3, 3) and B (..., 3, 1).
    """
    m, ki, kx, L0, R = np.broadcast_arrays(
        *(_f(v) for v in (mass, k_i, k_x, inductance, resistance))
    )
    A = np.zeros(m.shape + (3, 3))
    A[..., 0, 1] = 1.0
    A[..., 1, 0] = -kx / m
    A[..., 1, 2] = -ki / m
    A[..., 2, 1] = ki / L0
    A[..., 2, 2] = -R / L0
    B = np.zeros(m.shape + (3, 1))
    B[..., 2, 0] = 1.0 / L0
    return A, B


def zero_power_model(mass, k_i, k_x, inductance, resistance):
    """Open-loop augmented model of thesis Eq. (5.7): states (dx, dx', di, x_e), x_e' = i_ref - di.

    Returns A (..., 4, 4), B (..., 4, 1) for the input dv [V] and E (..., 4, 1) for i_ref [A].
    The control law dv = -K x + k_e x_e is u = -K_aug x_aug with K_aug = [k1, k2, k3, -k_e].
    """
    A3, B3 = three_state_model(mass, k_i, k_x, inductance, resistance)
    shape = A3.shape[:-2]
    A = np.zeros(shape + (4, 4))
    A[..., :3, :3] = A3
    A[..., 3, 2] = -1.0
    B = np.zeros(shape + (4, 1))
    B[..., :3, :] = B3
    E = np.zeros(shape + (4, 1))
    E[..., 3, 0] = 1.0
    return A, B, E


def closed_loop_matrix(A, B, K):
    """A - B K for a single-input loop; K (..., n) [input units per state unit]."""
    return _f(A) - _f(B) @ _f(K)[..., None, :]


def closed_loop_poles(A, B, K):
    """Eigenvalues of A - B K [rad/s], sorted (numpy.sort_complex), batched."""
    return np.sort_complex(np.linalg.eigvals(closed_loop_matrix(A, B, K)))


# --------------------------------------------------------------------------------------------
# Three-state feedback, thesis Sec. 3.2
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StateFeedback:
    """Three-state feedback dv = -(k1 dx + k2 dx' + k3 di) + k_ref x_ref (thesis Eq. 3.14).

    k1 [V/m], k2 [V s/m], k3 [V/A]; k_ref [V/m] for unit DC gain x/x_ref (the thesis only says
    "used to adjust dc gain"); tau [s]; target: monic CDM polynomial (highest first);
    target_poles and closed_loop_poles (eig(A - B K)) [rad/s].
    """

    k1: np.ndarray
    k2: np.ndarray
    k3: np.ndarray
    k_ref: np.ndarray
    tau: np.ndarray
    target: np.ndarray
    target_poles: np.ndarray
    closed_loop_poles: np.ndarray

    @property
    def gain(self):
        """K = [k1, k2, k3] along the last axis."""
        return np.stack([self.k1, self.k2, self.k3], axis=-1)


def three_state_feedback(mass, k_i, k_x, inductance, resistance, tau, gammas=None) -> StateFeedback:
    """Gains of thesis Eqs. (3.18)-(3.20), matching Eq. (3.16) to s^3 + a_2 s^2 + a_1 s + a_0.

        k3 = L_0 a_2 - R
        k2 = (k_i^2/(m L_0) + k_x/m - a_1) m L_0 / k_i
        k1 = (k_x (R + k3)/(m L_0) - a_0) m L_0 / k_i
        k_ref = -m L_0 a_0 / k_i      (X/X_ref = -k_i k_ref / (m L_0 charpoly))

    With Manabe's defaults a_2 = gamma_1 gamma_2/tau, a_1 = gamma_1^2 gamma_2/tau^2,
    a_0 = gamma_1^2 gamma_2/tau^3 (Eq. 3.17). mass [kg], k_i [N/A], k_x [N/m],
    inductance L_0 [H], resistance R [Ohm], tau tau_3 [s]; gammas (gamma_1, gamma_2).
    Sec. 3.2 (tau_3 = 0.035 s): k1 = -3539 V/m, k2 = -67.3 V s/m, k3 = 1.75 V/A.
    """
    m, ki, kx, L0, R, tau = np.broadcast_arrays(
        *(_f(v) for v in (mass, k_i, k_x, inductance, resistance, tau))
    )
    target = target_polynomial(tau, 3, gammas)
    a2, a1, a0 = target[..., 1], target[..., 2], target[..., 3]
    mL = m * L0
    k3 = L0 * a2 - R
    k2 = (ki**2 / mL + kx / m - a1) * mL / ki
    k1 = (kx * (R + k3) / mL - a0) * mL / ki
    A, B = three_state_model(m, ki, kx, L0, R)
    gain = np.stack([k1, k2, k3], axis=-1)
    return StateFeedback(
        k1=k1, k2=k2, k3=k3, k_ref=-mL * a0 / ki, tau=tau, target=target,
        target_poles=polynomial_roots(target), closed_loop_poles=closed_loop_poles(A, B, gain),
    )


# --------------------------------------------------------------------------------------------
# Zero-power four-state loop, thesis Sec. 5.3
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ZeroPowerFeedback:
    """Zero-power loop dv = -(k1 dx + k2 dx' + k3 di) + k_e x_e, x_e' = i_ref - di (Eq. 5.6).

    k1 [V/m], k2 [V s/m], k3 [V/A] (ERRATA 001-4: Table 5.1 prints A/m, As/m); k_e [V/(A s)]
    the integral gain applied (the override when one was given), k_e_formula the Sec. 5.3 value;
    tau [s]; target: monic 4th-order CDM polynomial (ERRATA 001-5: no stray s); target_poles and
    closed_loop_poles (eig(A' - B K_aug) with the applied k_e) [rad/s].
    """

    k1: np.ndarray
    k2: np.ndarray
    k3: np.ndarray
    k_e: np.ndarray
    k_e_formula: np.ndarray
    tau: np.ndarray
    target: np.ndarray
    target_poles: np.ndarray
    closed_loop_poles: np.ndarray

    @property
    def gain(self):
        """K_aug = [k1, k2, k3, -k_e] along the last axis (u = -K_aug [x; x_e])."""
        return np.stack([self.k1, self.k2, self.k3, -self.k_e], axis=-1)


def zero_power_feedback(
    mass, k_i, k_x, inductance, resistance, tau, gammas=None, k_e=None
) -> ZeroPowerFeedback:
    """Gains of thesis Sec. 5.3, matching Eq. (5.8) to s^4 + a_3 s^3 + a_2 s^2 + a_1 s + a_0.

        k3  = L_0 a_3 - R
        k_e = a_0 m L_0 / k_x
        k2  = (k_i^2/(m L_0) + k_x/m + k_e/L_0 - a_2) m L_0 / k_i
        k1  = (k_x (R + k3)/(m L_0) - a_1) m L_0 / k_i

    Manabe's defaults give a_3 = 10/tau, a_2 = 50/tau^2, a_1 = 125/tau^3, a_0 = 125/tau^4
    (Eq. 5.9, ERRATA 001-5). The plant is linearised at the zero-power point (i_0 = 0,
    k_i = -L' i_m, k_x = -1/2 L'' i_m^2, Sec. 5.2). ERRATA 001-4: the formula gives k_e about
    -40 V/(A s); Table 5.1 prints -5 (hand-tuned). ``k_e`` overrides the applied integral gain
    (k1..k3 stay the CDM design; only the reported closed-loop poles change).
    mass [kg], k_i [N/A], k_x [N/m], inductance L_0 [H], resistance R [Ohm], tau tau_z [s].
    """
    m, ki, kx, L0, R, tau = np.broadcast_arrays(
        *(_f(v) for v in (mass, k_i, k_x, inductance, resistance, tau))
    )
    target = target_polynomial(tau, 4, gammas)
    a3, a2, a1, a0 = (target[..., j] for j in (1, 2, 3, 4))
    mL = m * L0
    k3 = L0 * a3 - R
    ke_formula = a0 * mL / kx
    k2 = (ki**2 / mL + kx / m + ke_formula / L0 - a2) * mL / ki
    k1 = (kx * (R + k3) / mL - a1) * mL / ki
    ke = ke_formula
    if k_e is not None:
        k1, k2, k3, ke_formula, ke = (
            np.array(v) for v in np.broadcast_arrays(k1, k2, k3, ke_formula, _f(k_e))
        )
    A, B, _ = zero_power_model(m, ki, kx, L0, R)
    gain = np.stack([k1, k2, k3, -ke], axis=-1)
    return ZeroPowerFeedback(
        k1=k1, k2=k2, k3=k3, k_e=ke, k_e_formula=ke_formula, tau=tau, target=target,
        target_poles=polynomial_roots(target), closed_loop_poles=closed_loop_poles(A, B, gain),
    )
