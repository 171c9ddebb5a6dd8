"""[schedule]: gain scheduling of the controllers over the air gap.

The controllers are designed at breakpoints across a gap range (each point the config's own
closed-form design, recomputed at the operating point there) and the MCU interpolates their
coefficients between the breakpoints with the scheduling variable: the gap set point, or the
measured gap through a first-order filter. ``levtune schedule`` analyses the table as run at
every breakpoint and midpoint and simulates the scheduled controller on ramps and staircases.

``over = "settled-gap"``: the breakpoints are the gaps where a zero-current or zero-power loop
settles under payload (the magnets alone carry the load there, at the zero-power loop's bias
current), each point designed with the mass that settles there, and the MCU interpolates with the filtered measured gap; the runs are payload
ramps and steps. The gaps a payload settles at need the force law, so the settled range and
the reachability of the points are checked in ``levtune.schedule.points``.
"""

# (no postponed annotations: pydantic takes the field types as objects, not strings to evaluate)

import math
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, model_validator

from levtune.config.fields import SI, Number, Positive, Section, refuse_bool, si_value

MAX_POINTS = 128
"""Most breakpoints of a schedule."""
DEFAULT_RATE = 10e-3
"""The set-point speed of the ramps the schedule is checked on [m/s] (paper 000 Fig. 13)."""
DEFAULT_STAIR = 0.1e-3
"""The step of the staircases the schedule is checked on [m]."""


Gap = Annotated[float, SI("m", **Positive)]


def _points(value: Any) -> Any:
    """schedule.points: a count (an integer 2..MAX_POINTS) or a list of gaps, each a number [m] or
    a string with a unit, positive and finite (the list's order and range: schedule_problems)."""
    refuse_bool(value)
    if isinstance(value, int):
        if not 2 <= value <= MAX_POINTS:
            raise ValueError(f"a count of points must be 2 to {MAX_POINTS}, got {value}")
        return value
    if isinstance(value, list):
        out = []
        for k, item in enumerate(value):
            gap = si_value(item, "m", positive=True)
            if isinstance(gap, bool) or not isinstance(gap, (int, float)) or not math.isfinite(gap) or not gap > 0:
                raise ValueError(f"point {k} ({item!r}) is no positive gap in m")
            out.append(float(gap))
        return out
    raise ValueError(f"give a count of points or a list of gaps [m], got {value!r}")


class Schedule(Section):
    """[schedule]: the controllers designed at breakpoints over the air gap and interpolated
    between them by the MCU (``levtune schedule``; ``levtune check`` judges the worst point)."""

    over: Literal["gap", "settled-gap"] = Field(
        "gap", description='the scheduled operating condition: "gap" (the gap set point where the loop '
        'runs) or "settled-gap" (the gap where a [zero_current] or [zero_power] loop settles under '
        'payload, the magnets alone carrying the load: each breakpoint designed with the mass that '
        'settles there)')
    variable: Literal["set-point", "measured"] = Field(
        "set-point", description='what the MCU interpolates with: "set-point" (the gap reference) or '
        '"measured" (the measured gap through a first-order filter of time constant filter_tau); '
        'over "settled-gap": "measured" (the default there; it has no set point to follow)')
    filter_tau: Annotated[float, SI("s", **Positive)] | None = Field(
        None, description='variable "measured": time constant of the filter on the measured gap [s]; '
        'over "settled-gap": default the zero-current loop\'s slowest time constant over the '
        'breakpoints, 1 / |K_r k_x / k_i| (a zero-power loop: zero_power.tau)')
    points: Annotated[int | list[float], BeforeValidator(_points, json_schema_input_type=int | list[float | str])] = Field(
        9, json_schema_extra={"unit": "m"}, description="the breakpoints: a count spread evenly across gap_range, or a list of gaps [m] in "
        "increasing order")
    gap_range: tuple[Gap, Gap] | None = Field(
        None, description="[min, max] gap a count of points spans [m], within actuator.gap_range; default "
        'envelope.gap (over "settled-gap": the gaps where envelope.payload\'s ends settle)')
    interpolation: Literal["linear", "nearest"] = Field(
        "linear", description='between breakpoints: "linear" (first-order hold of every coefficient) or '
        '"nearest" (the coefficients of the nearest breakpoint, zero-order)')
    trim: bool = Field(
        True, description="schedule the operating-point trims with the gains (the holding current on the gap "
        "controller's output, R times it on the coil voltage); false: the trims held at their value at "
        'actuator.gap, the gains scheduled alone (a zero-power loop over "settled-gap": always held)')
    smoothness: Annotated[float, Number(ge=0, le=1e6)] = Field(
        1.0, description="with [tune]: weight of the smoothness penalty between neighbouring breakpoints, "
        "added to the objective: smoothness * sum (ln v - ln v_previous)^2 over the free keys [-]")
    max_rate: Annotated[float, SI("m/s", **Positive)] = Field(
        DEFAULT_RATE, description="set-point speed of the ramps across the range the schedule is simulated "
        'on [m/s] (over "settled-gap": the payload is ramped across its range in range / max_rate)')
    stair_step: Annotated[float, SI("m", **Positive)] = Field(
        DEFAULT_STAIR, description="step of the set-point staircases across the range the schedule is "
        'simulated on [m] (over "settled-gap": the payload stairs that move the settled gap by it)')

    @model_validator(mode="after")
    def _settled_reads_the_measured_gap(self) -> "Schedule":
        if self.over == "settled-gap" and "variable" not in self.model_fields_set:
            self.__dict__["variable"] = "measured"
        return self


def breakpoints(config) -> tuple[float, ...]:
    """The breakpoint gaps [m] of ``config.schedule`` (a validated config, over "gap"): the list,
    or the count spread evenly across schedule.gap_range, else envelope.gap (over "settled-gap":
    ``levtune.schedule.points.breakpoint_gaps``)."""
    import numpy as np

    s = config.schedule
    if isinstance(s.points, list):
        return tuple(float(g) for g in s.points)
    low, high = span(config)
    return tuple(float(g) for g in np.linspace(low, high, s.points))


def span(config) -> tuple[float, float]:
    """The gap range a count of breakpoints spans: schedule.gap_range, else envelope.gap, else
    the list's first and last point."""
    s = config.schedule
    if s.gap_range is not None:
        return s.gap_range
    if config.envelope is not None and config.envelope.gap is not None:
        return config.envelope.gap
    if isinstance(s.points, list):
        return s.points[0], s.points[-1]
    raise ValueError("a count of schedule points needs schedule.gap_range or envelope.gap")


def schedule_problems(config):
    """[schedule] against the rest of the config, as (key, message): a variable the loop has, the
    points two or more, increasing and inside the gap range, the range given for a count."""
    s = config.schedule
    if s is None:
        return
    a = config.actuator
    low, high = a.gap_range
    if s.over == "settled-gap":
        yield from _settled_problems(config)
        return
    if config.zero_power is not None:
        yield "schedule.over", ("a zero-power loop has no gap set point: it settles where the magnets carry the "
                                "load, so it has no gap to schedule over; remove [schedule]")
        return
    if config.zero_current is not None:
        yield "schedule.over", ("the zero-current loop moves the gap from the set point to where the magnets "
                                "carry the load, so the loop does not run at the scheduled gap; remove "
                                "[zero_current] to schedule over the gap set point")
    if a.model == "linearized":
        yield "schedule.over", ('a "linearized" actuator gives k_i and k_x at one gap only: there is nothing '
                                "to schedule over the gap; give a physical model (hybrid-circuit, "
                                "inductance-profile, c-core)")
    yield from _structure_problems(config)
    if s.variable == "measured" and s.filter_tau is None:
        yield "schedule.filter_tau", 'variable "measured" needs filter_tau, the time constant of the gap filter'
    if s.variable != "measured" and s.filter_tau is not None:
        yield "schedule.filter_tau", 'is read with variable = "measured" only'
    yield from _gap_range_problems(s, low, high)
    if isinstance(s.points, list):
        yield from _list_problems(s, low, high)
    elif s.gap_range is None and (config.envelope is None or config.envelope.gap is None):
        yield "schedule.points", (f"a count of {s.points} points needs the range to spread them over: give "
                                  "schedule.gap_range (or envelope.gap), or list the gaps")
    elif config.envelope is not None and config.envelope.gap is not None and s.gap_range is None \
            and not config.envelope.gap[0] < config.envelope.gap[1]:
        yield "schedule.points", "envelope.gap is a single gap: give schedule.gap_range to spread the points over"


def _structure_problems(config):
    """The loops and the export a schedule of either kind needs."""
    if config.gap_loop is None or config.current_loop is None:
        yield "schedule", "levtune schedules the cascades (a [current_loop] and a [gap_loop]) only"
    for section in ("observer", "dob", "sensorless"):
        if getattr(config, section) is not None:
            yield "schedule", f"levtune does not schedule a loop with [{section}] yet; remove one of the two"
    ex = config.export
    if ex is not None and ex.target not in (None, "generic"):
        yield "export.target", (f"a [schedule] exports the generic header only, float32 or fixed point (the "
                                f"{ex.target} vendor forms hold fixed coefficients)")


def _settled_problems(config):
    """over = "settled-gap": a zero-current or zero-power loop to settle, the measured gap to schedule with, a
    range for a count (the points' reachability under payload: ``schedule.points``)."""
    s = config.schedule
    a = config.actuator
    low, high = a.gap_range
    if config.zero_current is None and config.zero_power is None:
        yield "schedule.over", ('"settled-gap" is the gap where a zero-current or zero-power loop settles under '
                                'payload, and this config has neither: add [zero_current] (or [zero_power]), or '
                                'schedule over = "gap"')
        return
    if a.model == "linearized":
        yield "schedule.over", ('a "linearized" actuator gives k_i and k_x at one gap only: no payload moves its '
                                "settled gap; give a physical model (hybrid-circuit, inductance-profile, c-core)")
    if config.zero_power is not None:
        if s.trim and "trim" in s.model_fields_set:
            yield "schedule.trim", ("a zero-power loop's trims are held (the default there): its block reads the gap "
                                    "itself, and trims scheduled on the filtered gap cancel its gap feedback below "
                                    "1/filter_tau; remove trim = true")
        for section in ("observer", "dob", "sensorless"):
            if getattr(config, section) is not None:
                yield "schedule", f"levtune does not schedule a loop with [{section}] yet; remove one of the two"
        ex = config.export
        if ex is not None and (ex.target not in (None, "generic") or ex.fixed is not None):
            yield "export", "a [schedule] exports the generic float32 header only"
    else:
        yield from _structure_problems(config)
    if s.variable != "measured":
        yield "schedule.variable", ('over = "settled-gap" has no gap set point to interpolate with (the '
                                    'zero-current loop moves the gap off it): use "measured", its default')
    yield from _gap_range_problems(s, low, high)
    if isinstance(s.points, list):
        yield from _list_problems(s, low, high)
    elif s.gap_range is None:
        payload = config.envelope.payload if config.envelope is not None else None
        if payload is None:
            yield "schedule.points", (f"a count of {s.points} settled gaps needs the payload range they settle "
                                      "over: give envelope.payload (or schedule.gap_range), or list the gaps")
        elif not payload[0] < payload[1]:
            yield "schedule.points", ("envelope.payload is a single payload, one settled gap: give "
                                      "schedule.gap_range to spread the points over")


def _gap_range_problems(s, low: float, high: float):
    """The problems of [schedule] gap_range, when given: ordered, and within actuator.gap_range
    [low, high]."""
    if s.gap_range is None:
        return
    if not s.gap_range[0] < s.gap_range[1]:
        yield "schedule.gap_range", f"must be [min, max] with min < max, got [{s.gap_range[0]:g}, " \
            f"{s.gap_range[1]:g}] m"
    elif not (low <= s.gap_range[0] and s.gap_range[1] <= high):
        yield "schedule.gap_range", (f"[{s.gap_range[0]:g}, {s.gap_range[1]:g}] m must lie within "
                                     f"actuator.gap_range [{low:g}, {high:g}] m")


def _list_problems(s, low: float, high: float):
    points = s.points
    if len(points) < 2:
        yield "schedule.points", f"a schedule needs at least 2 points, got {len(points)}"
        return
    if len(points) > MAX_POINTS:
        yield "schedule.points", f"{len(points)} points; levtune schedules at most {MAX_POINTS}"
    for k in range(1, len(points)):
        if not points[k] > points[k - 1]:
            yield "schedule.points", (f"must increase: point {k} ({points[k]:g} m) is not above point {k - 1} "
                                      f"({points[k - 1]:g} m)")
            return
    lo, hi = s.gap_range if s.gap_range is not None else (low, high)
    where = "schedule.gap_range" if s.gap_range is not None else "actuator.gap_range"
    outside = [g for g in points if not lo <= g <= hi]
    if outside:
        yield "schedule.points", (f"{outside[0]:g} m lies outside {where} [{lo:g}, {hi:g}] m")
