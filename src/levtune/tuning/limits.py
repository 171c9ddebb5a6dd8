"""What no controller can achieve: the bound an unstable pole and the loop's delay put on the
complementary sensitivity, and hence on Ms.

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
        limits = []
        if req.max_peak_sensitivity is not None:
            limits.append(("requirements.max_peak_sensitivity", req.max_peak_sensitivity))
        if req.max_peak_sensitivity_iso is not None:
            limits.append(("requirements.max_peak_sensitivity_iso", req.max_peak_sensitivity_iso))
        zone = dict(ISO_14839_ZONES).get(req.max_iso14839_zone)
        if zone is not None:
            limits.append((f"requirements.max_iso14839_zone ({req.max_iso14839_zone}: Ms < {zone:g})", zone))
        for key, limit in limits:
            if limit < self.peak_sensitivity:
                return (f"{key} asks Ms <= {limit:g}, but the unstable pole p = {self.pole:.4g} 1/s and the "
                        f"loop's pure delay tau = {self.delay * 1e3:.4g} ms give every controller of any "
                        f"structure ||T|| >= e^(p tau) = {self.complementary:.4g}, so Ms >= {self.peak_sensitivity:.4g} "
                        "(Skogestad & Postlethwaite Eq. 5.48): sample faster or shorten the sensor delay")
        return ""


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
