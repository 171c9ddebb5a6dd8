"""The gain table tuned: with [tune] beside [schedule], each breakpoint's free parameters are
searched by ``levtune tune``'s search on that breakpoint's config, with a smoothness penalty
toward the breakpoint before it.

The breakpoints are tuned in order of the gap. The first gets the plain search; each next one
adds lambda * sum_i (ln v_i - ln v_i,prev)^2 to the objective of every candidate that meets the
requirements (lambda = [schedule] smoothness; v the free keys' values, v_prev the previous
breakpoint's tuned values), so neighbouring breakpoints get neighbouring gains unless the
objective gains more than that; the requirements stay hard goals (``tuning.search``). A
breakpoint whose search finds nothing feasible, or whose goal the physics refutes, keeps its
closed-form design (``TunedPoint.note`` says so). The same config and seed give the same table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from levtune.config import Config, required


@dataclass(frozen=True)
class TunedPoint:
    """A breakpoint's tuned values {config key: value} (empty: the closed form) and why not, if so."""

    gap: float
    values: dict[str, float]
    note: str = ""


def smoothness_penalty(previous: dict[str, float], weight: float):
    """values -> weight * sum (ln v - ln v_prev)^2 over the keys both have, positive [-]."""
    def penalty(values: dict[str, float]) -> float:
        total = 0.0
        for key, value in values.items():
            before = previous.get(key)
            if before is not None and before > 0 and value > 0:
                total += math.log(value / before) ** 2
        return weight * total

    return penalty


def tuned_points(config: Config, seed: int = 0) -> list[TunedPoint]:
    """Every breakpoint of ``config.schedule`` tuned (module docstring)."""
    from levtune.schedule.points import breakpoint_gaps, point_config
    from levtune.tuning.search import tune

    s = required(config.schedule, "schedule")
    out: list[TunedPoint] = []
    previous: dict[str, float] | None = None
    for gap in breakpoint_gaps(config):
        cfg = point_config(config, gap)
        penalty = smoothness_penalty(previous, s.smoothness) if previous is not None and s.smoothness > 0 else None
        result = tune(cfg, seed=seed, penalty=penalty)
        after = result.best.after if result.best is not None else None
        if result.proof or after is None or not after.feasible:
            why = result.proof or "no design within the bounds meets every requirement there"
            out.append(TunedPoint(gap, {}, f"closed-form design kept: {why}"))
            continue
        out.append(TunedPoint(gap, dict(after.values)))
        previous = dict(after.values)
    return out
