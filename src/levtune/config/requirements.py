"""[requirements]: what ``levtune check`` demands of the loop as run (evaluated in check.py)."""

# (no postponed annotations: pydantic takes the field types as objects, not strings to evaluate)

import math
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field

from levtune.config.echo import shown
from levtune.config.fields import (
    SI,
    Number,
    Positive,
    Section,
    refuse_bool,
)
from levtune.config.number import MAX_LENGTH, NUMBER

_ANGLE_UNITS = {"deg": 1.0, "degree": 1.0, "degrees": 1.0, "°": 1.0,
                "rad": 180.0 / math.pi, "radian": 180.0 / math.pi, "radians": 180.0 / math.pi}


def _parse_angle(value: Any) -> Any:
    """Degrees: a number, or a string "30 deg" / "30°" / "0.5 rad" (a bare number means deg).
    Not via pint, which treats an angle as dimensionless and would read "30" as 30 rad."""
    if not isinstance(refuse_bool(value), str):
        return value
    import re

    if len(value) > MAX_LENGTH:
        raise ValueError(f"cannot read {shown(value)} as an angle; write degrees: 30 or \"30 deg\"")

    match = re.fullmatch(rf"\s*({NUMBER})\s*([a-z°]*)\s*", value)
    if match is not None and (match.group(2) == "" or match.group(2) in _ANGLE_UNITS):
        return float(match.group(1)) * _ANGLE_UNITS.get(match.group(2), 1.0)
    raise ValueError(f"cannot read {shown(value)} as an angle; write degrees: 30 or \"30 deg\" (or \"0.5 rad\")")


def _parse_decibel(value: Any) -> Any:
    """Decibels: a number, or a string "6 dB" (pint cannot convert logarithmic units)."""
    if not isinstance(refuse_bool(value), str):
        return value
    import re

    if len(value) > MAX_LENGTH:
        raise ValueError(f"cannot read {shown(value)} as a gain margin; write decibels: 6 or \"6 dB\"")

    match = re.fullmatch(rf"\s*({NUMBER})\s*(dB)?\s*", value)
    if match is None:
        raise ValueError(f"cannot read {shown(value)} as a gain margin; write decibels: 6 or \"6 dB\"")
    return float(match.group(1))


DEFAULT_MIN_PHASE_MARGIN = 30.0
"""Default requirement: phase margin as run [deg]."""
DEFAULT_MIN_GAIN_MARGIN = 6.0
"""Default requirement: the lower and the upper gain margin as run [dB]."""
DEFAULT_MAX_ISO14839_ZONE: Literal["A", "B", "C", "D"] = "A"
"""Default requirement: ISO 14839-3 sensitivity zone (A: Ms < 3)."""
DEFAULT_MIN_VOLTAGE_RESERVE = 0.2
"""Default requirement: share of drive.dc_link left at the peak of the default gap step, after
holding the load [-] (pipeline.headroom)."""
DEFAULT_STEP_GAP = 1e-4
"""The default gap step [m]: 0.1 mm, as paper 000 Figs. 9 and 12 (design's voltage reserve, check's
step, ``levtune simulate`` and ``design --plot`` without a step of their own)."""
ZONES = "ABCD"
"""ISO 14839-3 zones, best first."""
# These are levtune's default requirements, the one definition of them: ``levtune check`` applies
# them to a key [requirements] leaves out, and ``levtune design`` warns ("marginal as run") when
# the loop as run misses one (pipeline.defaults); both print them.


Angle = Annotated[float, BeforeValidator(_parse_angle, json_schema_input_type=float | str),
                  Field(allow_inf_nan=False, ge=0, json_schema_extra={"unit": "deg"})]
Decibel = Annotated[float, BeforeValidator(_parse_decibel, json_schema_input_type=float | str),
                    Field(allow_inf_nan=False, ge=0, json_schema_extra={"unit": "dB"})]


class Requirements(Section):
    """[requirements]: what ``levtune check`` demands of the loop as run (model (c)).

    A key left out keeps its default (the DEFAULT_* above: phase margin >= 30 deg, both gain
    margins >= 6 dB, ISO 14839-3 zone A, a 20 % voltage reserve, a 0.1 mm gap step on the
    nonlinear plant without saturation or end-stop contact; discrete stability is always
    required); the others are checked only when set.
    """

    min_phase_margin: Angle = Field(DEFAULT_MIN_PHASE_MARGIN, description="phase margin as run [deg]")
    min_gain_margin_lower: Decibel = Field(
        DEFAULT_MIN_GAIN_MARGIN, description="gain reduction that destabilises (positive) [dB]")
    min_gain_margin_upper: Decibel = Field(
        DEFAULT_MIN_GAIN_MARGIN, description="gain increase that destabilises (positive) [dB]")
    min_delay_margin: Annotated[float, SI("s", ge=0)] | None = Field(None, description="extra loop delay tolerated [s]")
    max_peak_sensitivity: Annotated[float, Number(gt=0)] | None = Field(
        None, description="Ms = max |1/(1 + L)| with the loop cut where the margins are, at the command "
        "entering the plant (i_ref, i_comp or v) [-]")
    max_peak_sensitivity_iso: Annotated[float, Number(gt=0)] | None = Field(None, description=(
        "Ms of ISO 14839-3: max |(gap measurement + d)/d| for an injection d added to the gap sensor's "
        "signal, every other path closed [-] (the Ms max_iso14839_zone judges)"))
    min_disk_margin: Annotated[float, Number(ge=0)] | None = Field(None, description=(
        "symmetric disk margin alpha = 1 / max |1/(1 + L) - 1/2| [-] (Seiler et al. 2020): gain "
        "changes of +-20 log10((2 + alpha)/(2 - alpha)) dB together with phase changes of "
        "+-2 atan(alpha/2) keep the loop stable"))
    min_voltage_reserve: Annotated[float, Number(lt=1)] = Field(DEFAULT_MIN_VOLTAGE_RESERVE, description=(
        "share of drive.dc_link left at the peak of the gap step (step_gap, default 0.1 mm) of the loop as "
        "run, after the holding voltage R I_hold: 1 - (/R I_hold/ + peak /v - R I_0/) / V_dc [-] (0.2 = 20 %; "
        "negative: the step needs more than the link)"))
    max_iso14839_zone: Literal["A", "B", "C", "D"] = Field(
        DEFAULT_MAX_ISO14839_ZONE, description=(
            "ISO 14839-3 sensitivity zone (A: Ms < 3, B: < 4, C: < 5) of the Ms at the gap sensor "
            "(max_peak_sensitivity_iso's)"))
    min_damping: Annotated[float, Number(ge=-1, le=1)] | None = Field(None, description=(
        "zeta of the least-damped closed-loop pole pair [-] (never the target oscillator's)"))
    min_bandwidth_separation: Annotated[float, Number(gt=0)] | None = Field(None, description=(
        "current-loop closed-loop bandwidth / gap-loop crossover frequency [-]"))
    step_gap: Annotated[float, SI("m")] = Field(DEFAULT_STEP_GAP, description=(
        "gap step simulated on the nonlinear plant as run [m], signed (+ opens the gap): it must not "
        "saturate the voltage or the current command, touch an end stop or leave drive.current_limits; "
        "also the step of min_voltage_reserve"))
    max_step_current: Annotated[float, SI("A", **Positive)] | None = Field(None, description=(
        "peak |current| allowed in that step response [A]; drive.current_limits always apply"))
    max_overshoot: Annotated[float, Number(ge=0)] | None = Field(None, description=(
        "overshoot of the gap in every [[simulate.scenario]] with a set-point change, simulated on "
        "the nonlinear plant, relative to the change [-] (0.2 = 20 %)"))
    max_settling_time: Annotated[float, SI("s", **Positive)] | None = Field(None, description=(
        "2 % settling time after the event of every [[simulate.scenario]] [s]"))
    lift_off: bool | None = Field(None, description=(
        "true: the carrier must lift off its far end stop and reach the set point within "
        "max_settling_time (default: the run) with no end-stop contact afterwards"))
    max_energy: Annotated[float, SI("J", **Positive)] | None = Field(None, description=(
        "electrical energy drawn, integral of v i dt, in every [[simulate.scenario]] [J]"))
    min_yield: Annotated[float, Number(ge=0, le=1)] | None = Field(None, description=(
        "share of the [envelope] Monte Carlo units (parts drawn from the tolerances) that meet every "
        "requirement everywhere they run (judged at their worst operating points) [-] (0.95 = 95 %)"))
    max_gap_noise: Annotated[float, SI("m", **Positive)] | None = Field(None, description=(
        "standard deviation of the air gap caused by the measurement noise [m] (needs "
        "sensors.gap.noise and sensors.current.noise)"))
    max_current_noise: Annotated[float, SI("A", **Positive)] | None = Field(None, description=(
        "standard deviation of the coil current caused by the measurement noise [A] (needs "
        "sensors.gap.noise and sensors.current.noise)"))
