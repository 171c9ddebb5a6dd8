"""What no controller can achieve: the bounds an unstable pole puts on the peak sensitivity Ms,
with the loop's delay (the interpolation bound) and with its sampling (Bode's sensitivity
integral).

For a plant with a real unstable pole p and a pure delay tau in the loop, every stabilising
controller of any structure has ||T||inf >= e^(p tau) (the interpolation T(p) = 1 with the delay
factored out, and the maximum modulus principle: Skogestad & Postlethwaite, Multivariable Feedback
Control, 2nd ed., 2005, Sec. 5.8, Eq. 5.48), and since S + T = 1, Ms = ||S||inf >= e^(p tau) - 1.
The delays counted are only the pure ones of the loop as run (the computation delay of the gap
loop and of the current loop, the gap sensor's delay); the hold and the current loop's lag add
more, so the true bound is tighter than the one stated: a requirement below it is impossible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from levtune.config import Config, Requirements
from levtune.loop.figures import ISO_14839_ZONES


@dataclass(frozen=True)
class DelayBound:
    """p [1/s] (the open loop's unstable mechanical pole), tau [s] (its pure delays) and the
    bounds they prove: ||T||inf >= e^(p tau), Ms >= e^(p tau) - 1."""

    pole: float
    delay: float

    @property
    def complementary(self) -> float:
        return math.exp(self.pole * self.delay)

    @property
    def peak_sensitivity(self) -> float:
        return self.complementary - 1.0

    def refutes(self, req: Requirements) -> str:
        """Why no controller meets ``req`` ('' when the bound allows it): a maximum Ms (or the
        ISO zone's limit) below e^(p tau) - 1."""
        for key, limit in ms_limits(req):
            if limit < self.peak_sensitivity:
                return (f"{key} asks Ms <= {limit:g}, but the unstable pole p = {self.pole:.4g} 1/s and the "
                        f"loop's pure delay tau = {self.delay * 1e3:.4g} ms give every controller of any "
                        f"structure ||T|| >= e^(p tau) = {self.complementary:.4g}, so Ms >= {self.peak_sensitivity:.4g} "
                        "(Skogestad & Postlethwaite Eq. 5.48): sample faster or shorten the sensor delay")
        return ""


def ms_limits(req: Requirements) -> list[tuple[str, float]]:
    """The upper limits ``req`` puts on Ms, as (the key as reported, limit): max_peak_sensitivity
    and the ISO 14839-3 zone's Ms limit."""
    limits = []
    if req.max_peak_sensitivity is not None:
        limits.append(("requirements.max_peak_sensitivity", req.max_peak_sensitivity))
    if req.max_peak_sensitivity_iso is not None:
        limits.append(("requirements.max_peak_sensitivity_iso", req.max_peak_sensitivity_iso))
    zone = dict(ISO_14839_ZONES).get(req.max_iso14839_zone)
    if zone is not None:
        limits.append((f"requirements.max_iso14839_zone ({req.max_iso14839_zone}: Ms < {zone:g})", zone))
    return limits


UNIT_CIRCLE_TOLERANCE = 1e-6
"""|z| above 1 + this counts as an unstable open-loop pole (an integrator's root at z = 1 comes
within rounding of it)."""


@dataclass(frozen=True)
class SensitivityIntegralBound:
    """Bode's sensitivity integral for the sampled loop (Sung & Hara, "Properties of sensitivity
    and complementary sensitivity functions in single-input single-output digital control
    systems", Int. J. Control 48(6), 1988, Theorem 1; Mohtadi, "Bode's integral theorem for
    discrete-time systems", IEE Proc. D 137(2), 1990): for a stable closed loop whose open loop
    L(z) has the unstable poles z_i,

        (1/pi) int_0^pi ln|S(e^(j theta))| d theta = sum ln|z_i| + ln|S(inf)|,

    the discrete form of int_0^inf ln|S(j w)| dw = pi sum Re p_i (z_i = e^(p_i dt): over the
    band [0, pi/dt] the integral is pi sum Re p_i exactly). The band is finite, so ln|S| <= ln Ms
    on all of it gives the bound with no assumption on the bandwidth:

        Ms >= prod |z_i| / |1 + L(inf)|   (= e^(dt sum Re p_i) with the computation delay's L(inf) = 0).

    poles: the unstable z_i; dt [s]; return_difference: |1 + L(inf)|; proof: whether the bound
    holds for every candidate of the tune (the unstable poles are the plant's, not moved by a
    free parameter: a voltage-output loop, or a cascade whose current loop is not tuned)."""

    poles: tuple[complex, ...]
    dt: float
    return_difference: float
    proof: bool

    @property
    def peak_sensitivity(self) -> float:
        return float(np.prod(np.abs(self.poles))) / self.return_difference

    def refutes(self, req: Requirements) -> str:
        """Why no controller meets ``req`` ('' when the bound allows it, or is no proof)."""
        if not self.proof:
            return ""
        for key, limit in ms_limits(req):
            if limit < self.peak_sensitivity:
                poles = ", ".join(f"{abs(z):.4g}" for z in self.poles)
                return (f"{key} asks Ms <= {limit:g}, but the open loop's unstable pole(s) |z| = {poles} at "
                        f"the {self.dt * 1e3:.4g} ms gap-loop sample time give every stabilising controller "
                        f"Ms >= prod |z_i| = {self.peak_sensitivity:.4g} (Bode's sensitivity integral, "
                        "discrete: Sung & Hara 1988): sample faster")
        return ""


def sensitivity_integral_bound(loop, proof: bool) -> SensitivityIntegralBound | None:
    """The bound of the as-run loop ``loop`` (LoopParts): z_i the unstable eigenvalues of its
    plant as run (``assembly.as_run_blocks``' first block: the ZOH coil and mechanics, or a
    cascade's inner loop lifted to the gap-loop rate), which every open loop L = plant x
    controller has (a controller's own unstable poles only add to the sum); |1 + L(inf)| = 1,
    since the computation delay (the hold) makes L strictly proper. None without an unstable
    plant pole. ``proof``: see SensitivityIntegralBound."""
    from levtune.loop.assembly import as_run_blocks

    plant = as_run_blocks(loop)[0][0]
    z = np.linalg.eigvals(np.asarray(plant.A, dtype=float))
    unstable = z[np.abs(z) > 1.0 + UNIT_CIRCLE_TOLERANCE]
    if not unstable.size:
        return None
    return SensitivityIntegralBound(tuple(complex(v) for v in unstable), float(plant.dt), 1.0, proof)


def delay_bound(config: Config, parts) -> DelayBound | None:
    """The bound of ``config``'s design ``parts`` (None when the open loop has no unstable pole):
    p = sqrt(-k_x / m) of the linearised mechanics m x'' = -k_x x - k_i i (ERRATA common sign
    convention: unstable for k_x < 0), tau = one gap-loop sample (the computation delay) plus the
    gap sensor's delay, plus one current-loop sample for a cascade."""
    op = parts.op
    if not op.k_x < 0:
        return None
    loop = parts.loop
    tau = loop.dt * (1 + loop.gap_delay)
    if loop.cascade is not None:
        tau += float(loop.cascade.current_dt)
    return DelayBound(math.sqrt(-op.k_x / op.mass), tau)
