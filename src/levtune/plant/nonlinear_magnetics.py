"""The magnetic link of each actuator model, nonlinear: force, flux-linkage derivatives, energy.

Each class describes one actuator model by the same methods, all pure numpy (any argument may be
an array; they broadcast):

- ``force(gap, current)``: the attractive force magnitude F(x, i) [N];
- ``k_x``, ``k_i``: its partial derivatives dF/dx [N/m], dF/di [N/A];
- ``inductance(gap, current)``: the incremental inductance L = dpsi/di [H] that divides di/dt;
- ``motional(gap, current)``: M = dpsi/dx [V s/m]; the coil voltage is (paper 000 Eq. 9,
  thesis Eq. 2.16)

      v = R i + dpsi/dt = R i + L di/dt + M dx/dt;

- ``inductance_gradient``, ``motional_gradient``: (d/dx, d/di) of L and M (analytic Jacobian);
- ``energy(gap, current)``: the magnetic energy W [J] with dW = i dpsi + F dx (F attracts, so
  the field gives up energy as the gap closes); the reference level is arbitrary;
- ``energy_defect(gap, velocity, current)``: D [W] = (i M + F - dW/dx) dx/dt, the power the
  energy balance misses; identically 0 where psi is a state function consistent with F;
- ``holding_current(gap, weight)``, ``balance_gap(current, weight)``: the force balance F = m g.

With these, the electrical input power splits as (Poynting/Lagrange, lumped):

    v i = R i^2 + dW/dt - F dx/dt + D.

Reciprocity (ERRATA, common): a consistent model has dF/di = -dpsi/dx, i.e. M = -k_i, so the
linearised coil is L0 di' = dv - R di + k_i dx' (thesis Eq. 2.19) and dL/dx = dM/di.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.plant import hybrid as hc
from levtune.plant import profile as ind


def _f(value):
    return np.asarray(value, dtype=float)


def _like(value, *arrays):
    """``value`` broadcast against ``arrays`` (a float array of their common shape)."""
    value = _f(value)
    return np.broadcast_to(value, np.broadcast_shapes(value.shape, *(np.shape(a) for a in arrays))) + 0.0


# ---------------------------------------------------------------------------------------------
# hybrid-circuit: paper 000 Sec. 2


@dataclass(frozen=True)
class HybridMagnetics:
    """The PM + coil magnetic circuit of paper 000 Sec. 2 as a nonlinear plant.

    Force (paper 000 Eqs. 6-8, ``hybrid.hybrid_force``), with R_l = h_PM + delta mu_r,PM:

        B(I, delta) = (N I mu_0 mu_r + 2 B_R h_PM) / (2 R_l),     F = B^2 A_PM / mu_0.

    The circuit's own flux linkage is psi = N A_PM B (one flux through both gaps, N turns in
    series), so dpsi/dI = N^2 A_PM mu_0 mu_r / (2 R_l) = L_c(delta) (``hybrid_coil_inductance``)
    and dpsi/d(delta) = -N A_PM mu_r B / R_l = -k_I,Mag(I, delta) (Eq. 20): psi and F satisfy
    reciprocity exactly. Paper 000 Eq. (10) with psi = L(delta) i is the same voltage equation
    with its motional term read with the + sign (ERRATA 000-7).

    ``measured_inductance`` selects the coil model:

    - a value [H] (the default of ``nonlinear_plant``, ERRATA 000-9): di/dt uses the measured L
      (389 uH for the paper's actuator, six times less than L_c), the motional term the circuit's
      k_i(I, delta). This is the coil that levtune's analysis linearises, so the linearisation
      is exactly the analysed plant. It is not energy-consistent: with W = L_m I^2/2 + W_c(delta, 0)
      the balance misses D = (1/2) L_c'(delta) I^2 delta' (see ``energy_defect``): the circuit's
      k_i carries the reluctance change of its own L_c, which the constant L_m does not store;
    - None: the circuit's own L_c(delta) for di/dt. Consistent, with the energy

          W(I, delta) = A_PM B (N I mu_0 mu_r - 2 B_R h_PM) / (2 mu_0 mu_r)

      (the integral of I dpsi at fixed delta from B = 0; check: dW/dI = I L_c and
      dW/d(delta) = -I k_I + F), but its linearisation has L_c(delta_0) in place of the measured L.
    """

    circuit: hc.HybridCircuit
    measured_inductance: float | None = None

    @property
    def energy_consistent(self) -> bool:
        return self.measured_inductance is None

    def force(self, gap, current):
        """F_Mag(I, delta) [N], paper 000 Eq. (8)."""
        return hc.hybrid_force(self.circuit, current, gap)

    def k_i(self, gap, current):
        """dF/dI [N/A], paper 000 Eq. (20)."""
        return hc.hybrid_k_i(self.circuit, current, gap)

    def k_x(self, gap, current):
        """dF/d(delta) [N/m], paper 000 Eq. (21)."""
        return hc.hybrid_k_x(self.circuit, current, gap)

    def flux_linkage(self, gap, current):
        """The circuit's psi = N A_PM B(I, delta) [Wb] (Eq. 6 times N A_PM)."""
        c = self.circuit
        return c.turns * c.pole_area * hc.air_gap_flux_density(c, current, gap)

    def circuit_inductance_slope(self, gap):
        """dL_c/d(delta) = -mu_r L_c / R_l [H/m] (L_c = N^2 A mu_0 mu_r / (2 R_l) differentiated)."""
        c = self.circuit
        return -c.relative_permeability * hc.hybrid_coil_inductance(c, gap) / hc.reluctance_length(c, gap)

    def inductance(self, gap, current):
        """dpsi/dI for di/dt [H]: the measured L (ERRATA 000-9) or the circuit's L_c(delta)."""
        if self.measured_inductance is not None:
            return _like(self.measured_inductance, gap, current)
        return _like(hc.hybrid_coil_inductance(self.circuit, gap), current)

    def motional(self, gap, current):
        """dpsi/d(delta) = -k_I,Mag(I, delta) [V s/m] (reciprocity, ERRATA common and 000-9)."""
        return -self.k_i(gap, current)

    def inductance_gradient(self, gap, current):
        """(dL/d(delta) [H/m], dL/dI [H/A]): (0, 0) measured; (L_c', 0) circuit (B linear in I)."""
        if self.measured_inductance is not None:
            zero = _like(0.0, gap, current)
            return zero, zero
        return _like(self.circuit_inductance_slope(gap), current), _like(0.0, gap, current)

    def motional_gradient(self, gap, current):
        """(dM/d(delta), dM/dI) of M = -k_I: (2 mu_r k_I / R_l, L_c'(delta)) (Eq. 20 differentiated)."""
        c = self.circuit
        dm_dx = 2.0 * c.relative_permeability * self.k_i(gap, current) / hc.reluctance_length(c, gap)
        return dm_dx, _like(self.circuit_inductance_slope(gap), current)

    def circuit_energy(self, gap, current):
        """W_c(I, delta) = A_PM B (N I mu_0 mu_r - 2 B_R h_PM)/(2 mu_0 mu_r) [J] (class docstring)."""
        c = self.circuit
        b = hc.air_gap_flux_density(c, current, gap)
        mmf_difference = c.turns * _f(current) * hc.MU0 * c.relative_permeability - 2.0 * c.remanence * c.thickness
        return c.pole_area * b * mmf_difference / (2.0 * hc.MU0 * c.relative_permeability)

    def energy(self, gap, current):
        """W [J]: W_c(I, delta) (circuit coil); L_m I^2/2 + W_c(0, delta) (measured L, not a state
        function of the voltage equation: see ``energy_defect``)."""
        if self.measured_inductance is None:
            return self.circuit_energy(gap, current)
        return 0.5 * self.measured_inductance * _f(current) ** 2 + self.circuit_energy(gap, 0.0 * _f(current))

    def energy_defect(self, gap, velocity, current):
        """D = (I M + F - dW/d(delta)) delta' [W]: 0 for the circuit coil; with the measured L,
        F(I) - F(0) - I k_I(I) = -(1/2) (dk_I/dI) I^2 = (1/2) L_c'(delta) I^2 (F is quadratic
        and k_I linear in I), so D = (1/2) L_c'(delta) I^2 delta' (ERRATA 000-9)."""
        if self.measured_inductance is None:
            return _like(0.0, gap, velocity, current)
        return 0.5 * self.circuit_inductance_slope(gap) * _f(current) ** 2 * _f(velocity)

    def holding_current(self, gap, weight):
        """I with F(I, delta) = weight [A] (closed form, ``hybrid_holding_current``)."""
        return hc.hybrid_holding_current(self.circuit, weight, gap)

    def balance_gap(self, current, weight):
        """delta with F(I, delta) = weight [m] (closed form, ``hybrid_balance_gap``)."""
        return hc.hybrid_balance_gap(self.circuit, weight, current)


# ---------------------------------------------------------------------------------------------
# inductance-profile and c-core: thesis 001 Eqs. 2.3-2.6, 2.16, 2.23, 5.2-5.4


@dataclass(frozen=True)
class ProfileMagnetics:
    """An actuator described by its inductance profile L(x) and magnet current i_m (thesis 001).

    ``profile`` is a ``profile.RationalInductance`` (Eq. 2.23, ERRATA 001-1) or a
    ``profile.CCore`` (Eq. 2.6; with magnets Eqs. 5.2-5.3, i_m = 2 H_c l_m / N, ERRATA 001-6).
    The magnet acts as a constant extra current in the coil (Sec. 5.2, Eq. 5.2:
    phi ~ N i + 2 H_c l_m = N (i + i_m)), so the flux linkage (Eq. 2.4) and the force
    (Eqs. 2.3, 5.4, ``profile.profile_force``) are

        psi = L(x) (i + i_m),        F = -1/2 L'(x) (i + i_m)^2,

    and v = R i + d(L(x)(i + i_m))/dt (Eq. 2.16): L = L(x), M = L'(x)(i + i_m) = -k_i (Eq. 2.11,
    linearised: Eq. 2.19). The co-energy L (i + i_m)^2 / 2 gives F; the energy
    W = psi^2/(2L) - i_m psi = 1/2 L(x) (i^2 - i_m^2) satisfies dW = i dpsi + F dx exactly
    (the -1/2 L i_m^2 part is the magnet's field energy, which changes with the gap).
    """

    profile: ind.RationalInductance | ind.CCore

    energy_consistent = True

    def force(self, gap, current):
        """F = -1/2 L'(x) (i + i_m)^2 [N], thesis Eqs. (2.3), (5.4)."""
        return ind.profile_force(self.profile, gap, current)

    def k_i(self, gap, current):
        """dF/di = -L'(x) (i + i_m) [N/A], thesis Eq. (2.11)."""
        return ind.profile_k_i(self.profile, gap, current)

    def k_x(self, gap, current):
        """dF/dx = -1/2 L''(x) (i + i_m)^2 [N/m], thesis Eq. (2.10)."""
        return ind.profile_k_x(self.profile, gap, current)

    def flux_linkage(self, gap, current):
        """psi = L(x) (i + i_m) [Wb], thesis Eq. (2.4) with the magnet current of Sec. 5.2."""
        return self.profile.inductance(gap) * (_f(current) + self.profile.magnet_current)

    def inductance(self, gap, current):
        """dpsi/di = L(x) [H], Eq. (2.23) or (2.6)."""
        return _like(self.profile.inductance(gap), current)

    def motional(self, gap, current):
        """dpsi/dx = L'(x) (i + i_m) = -k_i [V s/m] (Eq. 2.16 expanded, 2.19)."""
        return -self.k_i(gap, current)

    def inductance_gradient(self, gap, current):
        """(L'(x), 0) [H/m, H/A]."""
        return _like(self.profile.derivative(gap), current), _like(0.0, gap, current)

    def motional_gradient(self, gap, current):
        """(L''(x) (i + i_m), L'(x)) [V s/m^2, V s/(m A)]."""
        total = _f(current) + self.profile.magnet_current
        return self.profile.second_derivative(gap) * total, _like(self.profile.derivative(gap), current)

    def energy(self, gap, current):
        """W = 1/2 L(x) (i^2 - i_m^2) [J] (class docstring)."""
        return 0.5 * self.profile.inductance(gap) * (_f(current) ** 2 - _f(self.profile.magnet_current) ** 2)

    def energy_defect(self, gap, velocity, current):
        """0 [W]: psi = L(x)(i + i_m) is a state function consistent with F."""
        return _like(0.0, gap, velocity, current)

    def holding_current(self, gap, weight):
        """i with F(x, i) = weight [A] (``profile.holding_current``)."""
        return ind.holding_current(self.profile, weight, gap)

    def balance_gap(self, current, weight):
        """x with F(x, i) = weight [m] (``profile.balance_gap``)."""
        return ind.balance_gap(self.profile, weight, current)


# ---------------------------------------------------------------------------------------------
# linearized: no nonlinear model


@dataclass(frozen=True)
class LinearMagnetics:
    """The "linearized" actuator: only k_i, k_x and L0 at (x0, i0) are known (thesis tables), so
    the force is the tangent of thesis Eq. (2.9) with f_mag(x0, i0) = m g (Eq. 2.14's premise):

        F = m g + k_x (x - x0) + k_i (i - i0),   L = L0,   M = -k_i   (Eq. 2.19),

    exactly the linear plant (no nonlinearity beyond the end stops). psi = L0 i - k_i (x - x0) is
    consistent with F (dF/di = k_i = -dpsi/dx); W = L0 i^2/2 + (m g - k_i i0)(x - x0)
    + k_x (x - x0)^2 / 2 satisfies dW = i dpsi + F dx.
    """

    gap: float
    bias_current: float
    weight: float
    k_i_value: float
    k_x_value: float
    inductance_value: float

    energy_consistent = True

    def force(self, gap, current):
        """F = m g + k_x (x - x0) + k_i (i - i0) [N] (thesis Eq. 2.9)."""
        return self.weight + self.k_x_value * (_f(gap) - self.gap) + self.k_i_value * (_f(current) - self.bias_current)

    def k_i(self, gap, current):
        return _like(self.k_i_value, gap, current)

    def k_x(self, gap, current):
        return _like(self.k_x_value, gap, current)

    def flux_linkage(self, gap, current):
        """psi = L0 i - k_i (x - x0) [Wb] (reference: 0 at x0, i = 0)."""
        return self.inductance_value * _f(current) - self.k_i_value * (_f(gap) - self.gap)

    def inductance(self, gap, current):
        return _like(self.inductance_value, gap, current)

    def motional(self, gap, current):
        return _like(-self.k_i_value, gap, current)

    def inductance_gradient(self, gap, current):
        zero = _like(0.0, gap, current)
        return zero, zero

    def motional_gradient(self, gap, current):
        zero = _like(0.0, gap, current)
        return zero, zero

    def energy(self, gap, current):
        """W = L0 i^2/2 + (m g - k_i i0)(x - x0) + k_x (x - x0)^2/2 [J] (class docstring)."""
        dx = _f(gap) - self.gap
        return (0.5 * self.inductance_value * _f(current) ** 2
                + (self.weight - self.k_i_value * self.bias_current) * dx + 0.5 * self.k_x_value * dx**2)

    def energy_defect(self, gap, velocity, current):
        return _like(0.0, gap, velocity, current)

    def holding_current(self, gap, weight):
        """i with F = weight on the tangent [A]."""
        return self.bias_current + (_f(weight) - self.weight - self.k_x_value * (_f(gap) - self.gap)) / self.k_i_value

    def balance_gap(self, current, weight):
        """x with F = weight on the tangent [m]."""
        return self.gap + (_f(weight) - self.weight - self.k_i_value * (_f(current) - self.bias_current)) / self.k_x_value


Magnetics = HybridMagnetics | ProfileMagnetics | LinearMagnetics
"""Any actuator model's magnetic link."""
