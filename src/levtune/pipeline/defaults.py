"""levtune's default requirements judged on a design: what ``levtune design`` warns about as
"marginal as run", and the one line that both ``design`` and ``check`` print. The thresholds
themselves are defined once, in config.requirements (the DEFAULT_* constants, which are also
the defaults of [requirements])."""

from __future__ import annotations

import math

from levtune.config.requirements import (
    DEFAULT_MAX_ISO14839_ZONE,
    DEFAULT_MIN_GAIN_MARGIN,
    DEFAULT_MIN_PHASE_MARGIN,
    DEFAULT_MIN_VOLTAGE_RESERVE,
    DEFAULT_STEP_GAP,
    ZONES,
)
from levtune.loop.analysis import LoopAnalysis
from levtune.loop.figures import ISO_14839_ZONES


def zone_limit(zone: str) -> float:
    """The upper Ms bound of ISO 14839-3 zone ``zone`` [-] (inf for D)."""
    return dict(ISO_14839_ZONES).get(zone, math.inf)


def defaults_text() -> str:
    """The default requirements in one line, as ``design`` and ``check`` print them (design judges
    all but the nonlinear step, which only check simulates: the pipeline has no plant model)."""
    return (f"phase margin ≥ {DEFAULT_MIN_PHASE_MARGIN:g}°, lower and upper gain margins ≥ "
            f"{DEFAULT_MIN_GAIN_MARGIN:g} dB, ISO 14839-3 zone {DEFAULT_MAX_ISO14839_ZONE} "
            f"(Ms < {zone_limit(DEFAULT_MAX_ISO14839_ZONE):g}), voltage reserve ≥ "
            f"{100 * DEFAULT_MIN_VOLTAGE_RESERVE:g} % of drive.dc_link at a {DEFAULT_STEP_GAP * 1e3:g} mm gap step, "
            "and (check) that step on the nonlinear plant without saturation or end-stop contact")


def defaults_json() -> dict:
    """The default requirements by [requirements] key (design --json)."""
    return {"min_phase_margin": DEFAULT_MIN_PHASE_MARGIN, "min_gain_margin_lower": DEFAULT_MIN_GAIN_MARGIN,
            "min_gain_margin_upper": DEFAULT_MIN_GAIN_MARGIN, "max_iso14839_zone": DEFAULT_MAX_ISO14839_ZONE,
            "min_voltage_reserve": DEFAULT_MIN_VOLTAGE_RESERVE, "step_gap": DEFAULT_STEP_GAP}


def loop_shortfalls(as_run: LoopAnalysis) -> list[str]:
    """Each default requirement on the loop's margins that the as-run loop misses, as "figure
    (want ...)" text; empty when it meets them all. A NaN margin (an unstable loop) misses."""
    out = []
    if not as_run.phase_margin_deg >= DEFAULT_MIN_PHASE_MARGIN:
        out.append(f"phase margin {as_run.phase_margin_deg:.1f} deg (want >= {DEFAULT_MIN_PHASE_MARGIN:g})")
    for side, value in (("lower", as_run.gain_margin_lower_db), ("upper", as_run.gain_margin_upper_db)):
        if not value >= DEFAULT_MIN_GAIN_MARGIN:
            out.append(f"{side} gain margin {value:.2f} dB (want >= {DEFAULT_MIN_GAIN_MARGIN:g})")
    zone = as_run.iso14839_zone or "D"
    if ZONES.index(zone) > ZONES.index(DEFAULT_MAX_ISO14839_ZONE):
        out.append(f"peak sensitivity at the gap sensor Ms {as_run.iso_peak_sensitivity:.2f}, ISO 14839-3 zone {zone} (want zone "
                   f"{DEFAULT_MAX_ISO14839_ZONE}: Ms < {zone_limit(DEFAULT_MAX_ISO14839_ZONE):g})")
    return out


def marginal_warning(as_run: LoopAnalysis, ideal: LoopAnalysis | None = None,
                     ideal_name: str = "idealised paper model") -> str | None:
    """The "marginal as run" warning: the default requirements the as-run loop misses
    (``loop_shortfalls``), beside the idealised model's phase margin; None when it meets them."""
    shortfalls = loop_shortfalls(as_run)
    if not shortfalls:
        return None
    return ("marginal as run: " + ", ".join(shortfalls)
            + (f"; the {ideal_name} shows {ideal.phase_margin_deg:.1f} deg" if ideal else ""))
