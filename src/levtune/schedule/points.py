"""The config of one breakpoint of a schedule: the operating point at that gap."""

from __future__ import annotations

from levtune.config import Config
from levtune.envelope.point import EnvelopePoint, InfeasiblePoint, perturbed_config
from levtune.errors import ConfigError


def point_config(config: Config, gap: float, key: str = "schedule.points") -> Config:
    """The config of the breakpoint at ``gap`` [m]: actuator.gap = gap, bias_current the holding
    current there, [zero_current] and [schedule] left out (``levtune design`` of it is that
    point's design). ConfigError naming ``key`` where the actuator cannot hold the load."""
    try:
        moved = perturbed_config(config, EnvelopePoint(gap=float(gap)))
    except InfeasiblePoint as exc:
        raise ConfigError(f"the breakpoint at {gap * 1e3:.4g} mm: {exc.message}", key=key) from None
    return moved.model_copy(update={"schedule": None, "envelope": None, "simulate": None})
