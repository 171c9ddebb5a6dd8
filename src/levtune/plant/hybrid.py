"""Actuator force models and their linearisation into a plant.

Sign convention (ERRATA, common): the air gap ``x`` (paper 000: delta_L) grows when the mover moves
away from the stator and the magnetic force ``F`` is attractive, so the linearised motion is

    m * dx'' = -k_x * dx - k_i * di,   k_i > 0, k_x < 0 (negative stiffness),

the plant from current to gap is ``G(s) = -k_i / (m s^2 + k_x)`` and the coil obeys
``L di/dt = v - R i + k_i dx/dt`` (thesis Eq. 2.19, motional voltage by reciprocity).

Every function is a pure numpy function: any scalar argument may be an array (broadcasting).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MU0 = 4e-7 * np.pi
"""Magnetic constant mu_0 [H/m] (the value paper 000 and the thesis use)."""


@dataclass(frozen=True)
class HybridCircuit:
    """PM + coil magnetic circuit of paper 000 Sec. 2 (two legs, two air gaps, two magnets).

    remanence B_R [T], relative_permeability mu_r,PM [-], thickness h_PM [m], pole_area A_PM [m^2],
    turns N (both coils in series) [-].
    """

    remanence: float
    relative_permeability: float
    thickness: float
    pole_area: float
    turns: float


@dataclass(frozen=True)
class Plant:
    """Linearised levitation plant at an operating point (SI units).

    mass m [kg], k_i [N/A], k_x [N/m] (< 0), inductance L0 [H], resistance R [Ohm],
    gap x0 [m], bias_current i0 [A].
    """

    mass: float
    k_i: float
    k_x: float
    inductance: float
    resistance: float
    gap: float
    bias_current: float

    @property
    def open_loop_pole(self) -> float:
        """Unstable open-loop pole sqrt(-k_x/m) [rad/s] (paper 000 after Eq. 22)."""
        return open_loop_pole(self.mass, self.k_x)


def open_loop_pole(mass, k_x):
    """Unstable pole of G(s) = -k_i/(m s^2 + k_x): sqrt(-k_x/m) [rad/s] (paper 000 after Eq. 22)."""
    return np.sqrt(-np.asarray(k_x, dtype=float) / mass)


def reluctance_length(circuit: HybridCircuit, gap):
    """h_PM + delta_L * mu_r,PM [m], the common denominator of paper 000 Eqs. 6, 8, 20, 21."""
    return circuit.thickness + np.asarray(gap, dtype=float) * circuit.relative_permeability


def _mmf_term(circuit: HybridCircuit, current):
    """N I mu_0 mu_r,PM + 2 B_R h_PM [T m], the numerator of paper 000 Eqs. 8, 20, 21."""
    c = circuit
    return c.turns * np.asarray(current, dtype=float) * MU0 * c.relative_permeability + (
        2.0 * c.remanence * c.thickness
    )


def air_gap_flux_density(circuit: HybridCircuit, current, gap):
    """Air-gap flux density B_air(I, delta_L) [T], paper 000 Eq. (6)."""
    return _mmf_term(circuit, current) / (2.0 * reluctance_length(circuit, gap))


def hybrid_force(circuit: HybridCircuit, current, gap):
    """Attractive force F_Mag(I, delta_L) = B_air^2 A_PM / mu_0 [N], paper 000 Eqs. (7)-(8)."""
    return air_gap_flux_density(circuit, current, gap) ** 2 * circuit.pole_area / MU0


def hybrid_k_i(circuit: HybridCircuit, current, gap):
    """Force-current coefficient k_I,Mag = dF/dI [N/A], paper 000 Eq. (20)."""
    c = circuit
    return (
        c.pole_area * c.turns * c.relative_permeability * _mmf_term(c, current)
        / (2.0 * reluctance_length(c, gap) ** 2)
    )


def hybrid_k_x(circuit: HybridCircuit, current, gap):
    """Force-gap coefficient k_delta,Mag = dF/d(delta_L) [N/m] (negative), paper 000 Eq. (21)."""
    c = circuit
    return -(
        c.pole_area * c.relative_permeability * _mmf_term(c, current) ** 2
        / (2.0 * MU0 * reluctance_length(c, gap) ** 3)
    )


def _holding_flux_density(circuit: HybridCircuit, weight):
    """Air-gap flux density whose force equals the weight: sqrt(m g mu_0 / A_PM) [T] (Eq. 7 inverted)."""
    return np.sqrt(np.asarray(weight, dtype=float) * MU0 / circuit.pole_area)


def hybrid_zero_current_gap(circuit: HybridCircuit, weight):
    """Gap [m] at which the magnets alone hold the weight, F_Mag(0, delta) = m g.

    Closed form of paper 000 Eqs. (6)-(8) at I = 0: B_R h/(h + delta mu_r) = sqrt(m g mu_0/A).
    Negative where the magnets cannot hold the weight at any gap.
    """
    c = circuit
    b_hold = _holding_flux_density(c, weight)
    return (c.remanence * c.thickness / b_hold - c.thickness) / c.relative_permeability


def hybrid_balance_gap(circuit: HybridCircuit, weight, current=0.0):
    """Gap [m] at which F_Mag(I, delta_L) = m g at coil current ``current`` [A].

    Closed form of paper 000 Eqs. (6)-(8): B_air(I, delta) = sqrt(m g mu_0 / A_PM) solved for
    delta (where a zero-power loop settles; at I = 0 the zero-current gap). May lie outside the
    gap range; check it.
    """
    c = circuit
    b_hold = _holding_flux_density(c, weight)
    return (_mmf_term(c, current) / (2.0 * b_hold) - c.thickness) / c.relative_permeability


def hybrid_holding_current(circuit: HybridCircuit, weight, gap):
    """Coil current [A] for which F_Mag(I, delta_L) = m g at the given gap.

    Closed form of paper 000 Eqs. (6)-(8) solved for I on the branch with B_air > 0 (the magnets'
    field direction; the other root reverses the flux and demagnetises the magnets).
    """
    c = circuit
    b_hold = _holding_flux_density(c, weight)
    return (
        2.0 * (b_hold * reluctance_length(c, gap) - c.remanence * c.thickness)
        / (c.turns * MU0 * c.relative_permeability)
    )


def hybrid_coil_inductance(circuit: HybridCircuit, gap):
    """Inductance the ideal magnetic circuit implies, N^2 A mu_0 mu_r / (2(h + delta mu_r)) [H].

    Paper 000 Sec. 2; ERRATA 000-9: the measured inductance is about six times smaller, so levtune
    uses the measured value for the current loop and shows this one only for comparison.
    """
    c = circuit
    return c.turns**2 * c.pole_area * MU0 * c.relative_permeability / (
        2.0 * reluctance_length(c, gap)
    )
