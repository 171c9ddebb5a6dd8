"""The nonlinear plant of each actuator model: coil, magnetic force and mechanics, with end stops.

State and signs as in the linear plant the analysis uses (``loop.blocks.coil_plant``, ERRATA
common), but absolute: the gap x [m] (grows away from the stator), its velocity x' [m/s] and the
coil current i [A]; input the coil voltage v [V]. The equations:

    m x''       = m g - F(x, i) + F_ext                       paper 000 Eq. (16), thesis Eq. (2.7)
    L(x, i) i'  = v - R i - M(x, i) x'                        paper 000 Eq. (9), thesis Eq. (2.16)

with the attractive force F and L = dpsi/di, M = dpsi/dx of the model's flux linkage psi
(``nonlinear_magnetics``): m is the moving mass plus any payload, g is environment.gravity, and
F_ext [N] an external force on the carrier, positive in the direction of gravity (a load).
A consistent model has M = -k_i (reciprocity), so at (x0, i0, v0 = R i0) the Jacobian is

    [[0, 1, 0], [-k_x/m, 0, -k_i/m], [0, k_i/L0, -R/L0]],   B = [0, 0, 1/L0]^T

which is ``coil_plant`` (thesis Eq. 5.5) exactly: the invariant tests/test_nonlinear_plant.py
checks for every bundled config and every actuator model. Per model:

- "hybrid-circuit": F of paper 000 Eqs. (6)-(8); di/dt with the measured L and the motional
  voltage with the circuit's k_i(I, x) (ERRATA 000-9), as the analysis does. ``coil="circuit"``
  gives the energy-consistent variant with the circuit's own L_c(x) instead;
- "inductance-profile", "c-core": F = -1/2 L'(x)(i + i_m)^2, psi = L(x)(i + i_m) (thesis
  Eqs. 2.3-2.6, 2.23, 5.2-5.4);
- "linearized": no nonlinear model exists; the linear plant is used (``linear_only`` is True, and
  ``notes`` says so for the output).

End stops at actuator.gap_range are inelastic (``end_stop``): a carrier that reaches a stop loses
its velocity into it and rests there while the net force presses it on; it lifts off as soon as
the net force points away. ``derivatives`` applies the rule; an integrator projects its state
with ``end_stop`` after each step (the impact is a jump in velocity no ODE step represents).

Every function is pure and vectorised: any argument may be an array (a batch axis); the results
broadcast. The plant's own parameters may be arrays too (``dataclasses.replace``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from levtune.config import Config
from levtune.errors import ConfigError
from levtune.plant import nonlinear_magnetics as nm
from levtune.plant.operating_point import OperatingPoint, actuator_profile, hybrid_circuit, operating_point

COILS = ("measured", "circuit")
"""Coil models of a "hybrid-circuit" actuator: the measured L with the circuit's k_i (ERRATA
000-9, the analysed plant), or the circuit's own consistent L_c(x)."""


def _f(value):
    return np.asarray(value, dtype=float)


class EndStop(NamedTuple):
    """The state after the end-stop rule: gap [m] within gap_range, velocity [m/s] (0 where it
    pressed into a stop), net_force [N] (0 where a resting carrier is pressed on), contact
    (bool: on a stop)."""

    gap: np.ndarray
    velocity: np.ndarray
    net_force: np.ndarray
    contact: np.ndarray


def end_stop(gap, velocity, net_force, gap_range) -> EndStop:
    """Inelastic end stops at gap_range = (low, high) [m].

    On a stop (gap <= low or gap >= high) the gap is held at the stop, a velocity into it is lost
    (perfectly inelastic impact) and, while the carrier rests there (velocity 0), a net force
    into the stop is taken up by the stop; a net force away from it lifts the carrier off.
    gap [m], velocity [m/s], net_force [N] (positive: towards a wider gap, like gravity).
    Off the stops everything passes unchanged.
    """
    low, high = gap_range
    gap, velocity, net_force = np.broadcast_arrays(_f(gap), _f(velocity), _f(net_force))
    at_low, at_high = gap <= low, gap >= high
    velocity = np.where((at_low & (velocity < 0)) | (at_high & (velocity > 0)), 0.0, velocity)
    resting = velocity == 0
    pressed = resting & ((at_low & (net_force < 0)) | (at_high & (net_force > 0)))
    return EndStop(np.clip(gap, low, high), velocity, np.where(pressed, 0.0, net_force), at_low | at_high)


@dataclass(frozen=True)
class NonlinearPlant:
    """The nonlinear plant of one actuator (SI units). Build it with ``nonlinear_plant``.

    model: actuator.model; magnetics: its magnetic link (``nonlinear_magnetics``); mass [kg]
    (actuator.mass, without payload); resistance R [Ohm]; gap_range (low, high) [m]; gravity g
    [m/s^2]; operating_point: where the analysis linearised; linear_only: True for "linearized"
    (the linear plant stands in); coil: "measured" or "circuit" for "hybrid-circuit", else
    "profile" or "linear"; notes: what the output should say about the model.
    """

    model: str
    magnetics: nm.Magnetics
    mass: float
    resistance: float
    gap_range: tuple[float, float]
    gravity: float
    operating_point: OperatingPoint
    linear_only: bool
    coil: str
    notes: tuple[str, ...] = ()

    @property
    def energy_consistent(self) -> bool:
        """Whether v i = R i^2 + dW/dt - F x' holds exactly (``energy_defect`` is 0)."""
        return bool(self.magnetics.energy_consistent)

    # -- magnetic link -------------------------------------------------------------------------

    def force(self, gap, current):
        """Attractive magnetic force F(x, i) [N]."""
        return self.magnetics.force(gap, current)

    def inductance(self, gap, current):
        """L = dpsi/di [H], the inductance di/dt is divided by."""
        return self.magnetics.inductance(gap, current)

    def motional(self, gap, current):
        """M = dpsi/dx [V s/m]; the motional voltage is M x' (= -k_i x' for a consistent model)."""
        return self.magnetics.motional(gap, current)

    def magnetic_energy(self, gap, current):
        """Magnetic energy W(x, i) [J] with dW = i dpsi + F dx (arbitrary reference level)."""
        return self.magnetics.energy(gap, current)

    def energy_defect(self, gap, velocity, current):
        """Power the energy balance misses [W]: 0 for a consistent model; for "hybrid-circuit"
        with the measured L, (1/2) L_c'(x) i^2 x' (ERRATA 000-9, ``HybridMagnetics``)."""
        return self.magnetics.energy_defect(gap, velocity, current)

    # -- mechanics ------------------------------------------------------------------------------

    def _mass(self, mass):
        return _f(self.mass if mass is None else mass)

    def weight(self, mass=None):
        """m g [N]."""
        return self._mass(mass) * self.gravity

    def net_force(self, gap, current, mass=None, external_force=0.0):
        """m g - F(x, i) + F_ext [N], positive towards a wider gap (paper 000 Eq. 16)."""
        return self.weight(mass) - self.force(gap, current) + _f(external_force)

    def kinetic_energy(self, velocity, mass=None):
        """1/2 m x'^2 [J]."""
        return 0.5 * self._mass(mass) * _f(velocity) ** 2

    def potential_energy(self, gap, mass=None):
        """-m g x [J]: gravity pulls towards a wider gap."""
        return -self.weight(mass) * _f(gap)

    def end_stop(self, gap, velocity, net_force) -> EndStop:
        """``end_stop`` at this actuator's gap_range."""
        return end_stop(gap, velocity, net_force, self.gap_range)

    def holding_current(self, gap, mass=None, external_force=0.0):
        """Coil current [A] at which the force holds m g + F_ext at the gap (closed form)."""
        return self.magnetics.holding_current(gap, self.weight(mass) + _f(external_force))

    def balance_gap(self, current=0.0, mass=None, external_force=0.0):
        """Gap [m] at which the force at ``current`` holds m g + F_ext (closed form; for a magnet
        and current 0 the zero-power gap). May lie outside gap_range."""
        return self.magnetics.balance_gap(current, self.weight(mass) + _f(external_force))

    def derivatives(self, gap, velocity, current, voltage, mass=None, external_force=0.0):
        """(dx/dt [m/s], dx'/dt [m/s^2], di/dt [A/s]) of the state (gap, velocity, current) under
        the coil voltage [V], for the moving mass [kg] (default: actuator.mass; add a payload
        here) and the external force [N] (towards a wider gap). The end-stop rule applies: the
        force and the inductance are evaluated at the gap held at its stop, and the motional
        voltage with the velocity after the rule."""
        m = self._mass(mass)
        held = np.clip(_f(gap), *self.gap_range)
        stop = self.end_stop(gap, velocity, self.net_force(held, current, m, external_force))
        di = (_f(voltage) - self.resistance * _f(current) - self.motional(held, current) * stop.velocity) / (
            self.inductance(held, current))
        return tuple(np.broadcast_arrays(stop.velocity, stop.net_force / m, di))


def nonlinear_plant(config: Config, op: OperatingPoint | None = None, *, coil: str = "measured") -> NonlinearPlant:
    """The nonlinear plant of ``config``'s actuator (see the module docstring).

    op: the operating point the analysis linearised at (default ``operating_point(config)``);
    only the "linearized" model's tangent depends on it. coil: "measured" (default; ERRATA 000-9)
    or "circuit" for a "hybrid-circuit" actuator (``COILS``); other models ignore it.
    ConfigError for an actuator the model cannot describe (``operating_point``'s checks; a
    "linearized" actuator without a bias current).
    """
    if coil not in COILS:
        raise ValueError(f"coil must be one of {', '.join(COILS)}, got {coil!r}")
    a = config.actuator
    op = operating_point(config) if op is None else op
    notes: tuple[str, ...] = ()
    magnetics: nm.Magnetics
    if a.model == "hybrid-circuit":
        measured = op.inductance if coil == "measured" else None
        magnetics = nm.HybridMagnetics(hybrid_circuit(config), measured)
        used = coil
        if coil == "measured":
            notes = (f"hybrid-circuit: di/dt with the measured L = {op.inductance * 1e6:.4g} uH, the motional "
                     "voltage with the magnetic circuit's k_i(I, x) (ERRATA 000-9); this mix is not "
                     "energy-consistent (the circuit implies L = "
                     f"{op.circuit_inductance * 1e3:.3g} mH)",)
    elif a.model == "linearized":
        if not np.isfinite(op.bias_current):
            raise ConfigError("a linearized actuator is simulated on its tangent at (gap, bias_current): give "
                              "actuator.bias_current, the current at which k_i, k_x and L0 were taken",
                              key="actuator.bias_current")
        magnetics = nm.LinearMagnetics(op.gap, op.bias_current, op.weight, op.k_i, op.k_x, op.inductance)
        used = "linear"
        notes = ('actuator.model = "linearized" has no nonlinear model: the linear plant (k_i, k_x, L0 at the '
                 "operating point) is used, with the end stops as its only nonlinearity",)
    else:
        profile, _ = actuator_profile(config)
        magnetics = nm.ProfileMagnetics(profile)
        used = "profile"
    return NonlinearPlant(
        model=a.model, magnetics=magnetics, mass=a.mass, resistance=a.coil.resistance,
        gap_range=(float(a.gap_range[0]), float(a.gap_range[1])), gravity=config.environment.gravity,
        operating_point=op, linear_only=a.model == "linearized", coil=used, notes=notes,
    )


# ---------------------------------------------------------------------------------------------
# Linearisation


@dataclass(frozen=True)
class Linearisation:
    """Jacobian state space of the plant at a point: d[dx, dx', di]/dt = A [dx, dx', di] + B dv
    + E dF_ext. A (..., 3, 3), B and E (..., 3, 1); states (gap, velocity, current), inputs
    voltage (B) and external force (E)."""

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    states: tuple[str, ...] = ("gap", "velocity", "current")


def linearise(plant: NonlinearPlant, gap, current, voltage=None, velocity=0.0, mass=None) -> Linearisation:
    """The analytic Jacobian of ``plant.derivatives`` at (gap [m], velocity [m/s], current [A]) and
    voltage [V] (default R i: the coil in steady state, as at an operating point), for the mass
    [kg] (default actuator.mass). Off the end stops (the rule is not differentiable on them).

    With f3 = (v - R i - M x')/L:  df3/dx = -(M_x x' + f3 L_x)/L, df3/dx' = -M/L,
    df3/di = -(R + M_i x' + f3 L_i)/L; the mechanics give -k_x/m and -k_i/m. At (x0, 0, i0, R i0)
    this is ``loop.blocks.coil_plant`` (thesis Eq. 5.5).
    """
    mg = plant.magnetics
    m = plant._mass(mass)
    r = plant.resistance
    v = r * _f(current) if voltage is None else _f(voltage)
    vel = _f(velocity)
    L, M = mg.inductance(gap, current), mg.motional(gap, current)
    L_x, L_i = mg.inductance_gradient(gap, current)
    M_x, M_i = mg.motional_gradient(gap, current)
    f3 = (v - r * _f(current) - M * vel) / L
    shape = np.broadcast_shapes(*(np.shape(a) for a in (L, M, L_x, M_x, f3, m)))
    zero, one = np.zeros(shape), np.ones(shape)

    def full(value):
        return np.broadcast_to(value, shape)

    rows = [
        [zero, one, zero],
        [full(-mg.k_x(gap, current) / m), zero, full(-mg.k_i(gap, current) / m)],
        [full(-(M_x * vel + f3 * L_x) / L), full(-M / L), full(-(r + M_i * vel + f3 * L_i) / L)],
    ]
    A = np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)
    B = np.stack([zero, zero, full(1.0 / L)], axis=-1)[..., None]
    E = np.stack([zero, full(1.0 / m), zero], axis=-1)[..., None]
    return Linearisation(A, B, E)
