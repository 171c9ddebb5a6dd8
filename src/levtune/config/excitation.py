"""[excitation]: the signal injected into the running loop to measure its frequency response
(commissioning, ``docs/excitation.md``).

One signal at the gap loop's sample time (``gap_loop.sample_time``, or ``zero_power.sample_time``):
a logarithmic chirp or a multisine of log-spaced lines with Schroeder phases, added at one point of
the loop (``injection``). The amplitude is in the unit of that point (m at the gap sensor, A at the
current command), so it is read here once the injection is known. Keys that the signal does not
read are refused; ranges against the loop (the band below the gap loop's Nyquist frequency, the
lines that fit into the band) are checked by :func:`excitation_problems`.
"""

# (no postponed annotations: pydantic takes the field types as objects, not strings to evaluate)

import math
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, model_validator

from levtune.config.fields import SI, Integer, KeyedValueError, Positive, Section, refuse_bool, si_value

INJECTION_UNITS = {"gap_sensor": "m", "current_command": "A"}
"""The SI unit of the amplitude at each injection point."""
SIGNAL_KEYS = {"log_chirp": ("measure_time",), "multisine": ("lines", "periods")}
"""The keys only one signal reads."""
MAX_PERIOD_SAMPLES = 1 << 24
"""Most gap-loop samples in one multisine period: the line's phase index m < N converts to
float32 exactly below 2^24 (``firmware.excitation``)."""
MAX_LINES = 200
"""Most multisine lines: the MCU evaluates a sine per line every gap-loop sample."""
MAX_LINE_SAMPLES = 20_000_000
"""Most lines times period samples: the period's peak is designed over every line at every
sample of a period."""
MAX_MEASURE_SAMPLES = 4_000_000
"""Most gap-loop samples of settle and measurement together."""


class Excitation(Section):
    """[excitation]: the excitation signal for measuring the loop's frequency response on the rig
    (``levtune export-header`` emits its generator, ``levtune trace --loop excitation`` its sequence,
    ``levtune simulate --excite`` measures with it; docs/excitation.md)."""

    signal: Literal["multisine", "log_chirp"] = Field(
        "multisine", description='"multisine" (log-spaced lines, Schroeder phases, periodic) or "log_chirp" '
        "(a sine whose frequency rises exponentially from f_min to f_max over measure_time)")
    injection: Literal["gap_sensor", "current_command"] = Field(
        "gap_sensor", description='where the signal is added: "gap_sensor" (to the measured gap every '
        "gap-loop controller reads; the FRF written is the ISO 14839-3 sensitivity), \"current_command\" "
        "(to the current command the current loop follows, after the gap controller, DOB and clamp; a "
        "cascade only; the FRF written is the plant, gap over total current command)")
    f_min: Annotated[float, SI("Hz", **Positive)] = Field(description="lowest excited frequency [Hz], e.g. \"1 Hz\"")
    f_max: Annotated[float, SI("Hz", **Positive)] = Field(
        description="highest excited frequency [Hz], below the gap loop's Nyquist frequency 1/(2 T_s)")
    amplitude: Annotated[float, BeforeValidator(refuse_bool, json_schema_input_type=float | str)] = Field(
        json_schema_extra={"unit": "m or A"}, description="peak of the signal in the unit of the injection "
        "point: m at gap_sensor (e.g. \"20 um\"), A at current_command (e.g. \"0.1 A\")")
    settle_time: Annotated[float, SI("s", **Positive)] = Field(
        0.5, description="time before the measurement [s], discarded: a multisine runs from t = 0 and "
        "whole periods (rounded up) are discarded; a chirp starts after it")
    measure_time: Annotated[float, SI("s", **Positive)] | None = Field(
        None, description="log_chirp: sweep time from f_min to f_max [s] (required)")
    lines: Annotated[int, Integer(ge=2, le=MAX_LINES)] = Field(
        20, description="multisine: number of log-spaced lines in [f_min, f_max] [-]")
    periods: Annotated[int, Integer(ge=1, le=1000)] = Field(
        4, description="multisine: whole periods measured after the settle time [-]; a period is 1/f_min "
        "rounded to gap-loop samples")
    max_gap_deviation: Annotated[float, SI("m", **Positive)] | None = Field(
        None, description="the gap band |x - x0| the measurement must stay inside [m]; default: the "
        "distance from actuator.gap to the nearer end of gap_range")

    @model_validator(mode="before")
    @classmethod
    def _amplitude_in_the_injection_unit(cls, data: Any) -> Any:
        if not isinstance(data, dict) or "amplitude" not in data or isinstance(data["amplitude"], bool):
            return data  # a boolean: the field's own error (refuse_bool)
        injection = data.get("injection", "gap_sensor")
        unit = INJECTION_UNITS.get(injection) if isinstance(injection, str) else None
        if unit is None:  # the injection's own error; the amplitude as either unit reads it
            for unit in INJECTION_UNITS.values():
                try:
                    return {**data, "amplitude": float(si_value(data["amplitude"], unit, positive=True))}
                except (ValueError, TypeError):
                    continue
            return data
        try:
            value = si_value(data["amplitude"], unit, positive=True)
        except ValueError as exc:
            raise KeyedValueError("amplitude", f"{exc} (injection {injection!r} takes the amplitude in {unit})") from None
        if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            example = '"20 um"' if unit == "m" else '"0.1 A"'
            raise KeyedValueError("amplitude", f"must be a positive number in {unit} (injection {injection!r}), "
                                  f"e.g. {example}")
        return {**data, "amplitude": float(value)}

    @model_validator(mode="after")
    def _keys_of_signal(self) -> "Excitation":
        if not self.f_min < self.f_max:
            raise KeyedValueError("f_max", f"must be above f_min ({self.f_min:g} Hz), got {self.f_max:g} Hz")
        for signal, keys in SIGNAL_KEYS.items():
            for key in keys:
                if signal != self.signal and key in self.model_fields_set:
                    raise KeyedValueError(key, f'{key} is read by signal "{signal}" only, not by "{self.signal}"')
        if self.signal == "log_chirp" and self.measure_time is None:
            raise KeyedValueError("measure_time", 'signal "log_chirp" needs measure_time, the sweep time, '
                                  'e.g. "20 s"')
        return self


def excitation_dt(config) -> float | None:
    """The sample time the excitation runs at [s]: the gap loop's (the zero-power loop's)."""
    if config.gap_loop is not None:
        return config.gap_loop.sample_time
    if config.zero_power is not None:
        return config.zero_power.sample_time
    return None


def period_samples(excitation: Excitation, dt: float) -> int:
    """Gap-loop samples N of one multisine period: round(1/(f_min T_s)), at least 2."""
    return max(int(round(1.0 / (excitation.f_min * dt))), 2)


def excitation_problems(config):
    """(key, message) of an [excitation] the loop cannot run: the band against the gap loop's
    Nyquist frequency, the lines against the harmonics of the period inside the band, the
    current-command injection without a current loop, the length of the measurement."""
    e = config.excitation
    dt = excitation_dt(config)
    if e is None or dt is None:
        return
    nyquist = 0.5 / dt
    if e.f_max >= nyquist:
        yield "excitation.f_max", (f"{e.f_max:g} Hz is not below the Nyquist frequency {nyquist:g} Hz of the "
                                   f"gap loop's {dt:g} s sample time")
        return
    if e.injection == "current_command" and config.gap_loop is not None and config.gap_loop.method == "state-feedback" \
            or e.injection == "current_command" and config.zero_power is not None:
        yield "excitation.injection", ('"current_command" needs a cascade (a gap controller commanding a current '
                                       'loop); a state-feedback loop commands the voltage: use "gap_sensor"')
    if e.signal == "multisine":
        n = period_samples(e, dt)
        if n > MAX_PERIOD_SAMPLES:
            yield "excitation.f_min", (f"a period of 1/f_min is {n} gap-loop samples, more than the "
                                       f"{MAX_PERIOD_SAMPLES} the generator indexes exactly: raise f_min")
            return
        if e.lines * n > MAX_LINE_SAMPLES:
            yield "excitation.lines", (f"{e.lines} lines over a period of {n} gap-loop samples are more than "
                                       f"{MAX_LINE_SAMPLES:.0e} line samples to design: fewer lines or a higher f_min")
            return
        harmonics = int(math.floor(e.f_max * n * dt + 1e-9))
        if harmonics < e.lines:
            yield "excitation.lines", (f"{e.lines} lines do not fit into {e.f_min:g} to {e.f_max:g} Hz at "
                                       f"{1.0 / (n * dt):.6g} Hz spacing: at most {harmonics}")
        total = (math.ceil(e.settle_time / (n * dt) - 1e-9) + e.periods) * n
    else:
        total = math.ceil(e.settle_time / dt) + math.ceil((e.measure_time or 0.0) / dt)
    if total > MAX_MEASURE_SAMPLES:
        yield "excitation.settle_time", (f"settle and measurement take {total} gap-loop samples, more than "
                                         f"{MAX_MEASURE_SAMPLES}: shorten them or raise f_min")
    if e.max_gap_deviation is not None:
        low, high = config.actuator.gap_range
        room = min(config.actuator.gap - low, high - config.actuator.gap)
        if e.max_gap_deviation > room:
            yield "excitation.max_gap_deviation", (f"{e.max_gap_deviation:g} m reaches beyond gap_range: at most "
                                                   f"{room:g} m from the gap {config.actuator.gap:g} m")
