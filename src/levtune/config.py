"""The actuator config: pydantic models of the TOML schema and ``load_config(path)``.

Values are SI numbers; any scalar may also be a string with a unit ("389 uH"), converted once here
to the field's SI unit with its dimension checked (pint, imported only for such strings).
Unknown keys are refused. Cross-field rules live in model validators; physics checks that need
the design (stability) live in the design pipeline.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator, model_validator,
)

from levtune.errors import ConfigError


def _unit_parser(unit: str):
    def parse(value: Any) -> Any:
        if isinstance(value, str):
            from levtune.units import to_si

            return to_si(value, unit)
        return value

    return parse


def Quantity(unit: str, **constraints: Any) -> Any:
    """A float field in ``unit`` (SI) that also accepts a string with a unit."""
    return Annotated[
        float,
        BeforeValidator(_unit_parser(unit), json_schema_input_type=float | str),
        Field(allow_inf_nan=False, json_schema_extra={"unit": unit}, **constraints),
    ]


Positive = dict(gt=0)
Discretization = Literal["tustin", "backward-euler", "zoh"]
DISCRETIZATION_HELP = "how the MCU's difference equations are derived from the continuous controller"
Length = Quantity("m", **Positive)
Current = Quantity("A")
Time = Quantity("s", **Positive)


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Magnet(Section):
    """[actuator.magnet]: the permanent magnets of paper 000 Sec. 2 (one per leg)."""

    remanence: Quantity("T", **Positive) = Field(description="B_R [T]")
    relative_permeability: Quantity("", **Positive) = Field(
        description="mu_r,PM [-]; paper 000 does not give it: 1.04 reproduces Table 2 (ERRATA 000-8)"
    )
    thickness: Length = Field(description="h_PM [m], per magnet")
    pole_area: Quantity("m^2", **Positive) | None = Field(None, description="A_PM [m^2]")
    pole_size: tuple[Length, Length] | None = Field(
        None, description="[width, depth] of one pole [m]; alternative to pole_area"
    )

    @model_validator(mode="after")
    def _one_area(self) -> "Magnet":
        if (self.pole_area is None) == (self.pole_size is None):
            raise ValueError("give exactly one of pole_area (m^2) or pole_size = [width, depth] (m)")
        return self

    @property
    def area(self) -> float:
        """Pole area A_PM [m^2]."""
        if self.pole_area is not None:
            return self.pole_area
        return self.pole_size[0] * self.pole_size[1]


class Coil(Section):
    """[actuator.coil]: the coils in series."""

    turns: Quantity("", **Positive) | None = Field(None, description="N, both coils in series [-]")
    resistance: Quantity("ohm", **Positive) = Field(description="R [Ohm]")
    inductance: Quantity("H", **Positive) | None = Field(
        None, description="L [H], measured (ERRATA 000-9: use it rather than the circuit's)"
    )


class Inductance(Section):
    """[actuator.inductance]: the coil inductance profile L(x) of thesis 001 Eq. 2.23 (model
    "inductance-profile"): either the rational fit's coefficients or measured points to fit."""

    p1: Quantity("H") | None = Field(
        None, description="p1 of L(x) = (p1 x + p2)/(x + q1) [H] (thesis Eq. 2.23; the thesis fit: 0.0151)"
    )
    p2: Quantity("H*m") | None = Field(
        None, description="p2 [H m] (thesis fit: 9.267e-5; printed 9.267e-3, ERRATA 001-1)"
    )
    q1: Quantity("m") | None = Field(None, description="q1 [m] (thesis fit: 0.0008391)")
    points: list[tuple[Quantity("m", ge=0), Quantity("H", **Positive)]] | None = Field(
        None, description="measured [[gap, inductance], ...] [m, H], at least 3, L falling with the "
        "gap; levtune fits p1, p2, q1 (linear least squares refined by Gauss-Newton)"
    )
    magnet_current: Quantity("A", ge=0) = Field(
        0.0, description="magnet equivalent current i_m [A], thesis Sec. 5.2 (force "
        "-1/2 L'(x) (i + i_m)^2); 0 = no magnet"
    )

    @model_validator(mode="after")
    def _one_source(self) -> "Inductance":
        given = [name for name in ("p1", "p2", "q1") if getattr(self, name) is not None]
        if self.points is not None and given:
            raise ValueError("give either p1, p2, q1 or points, not both")
        if self.points is None and len(given) != 3:
            missing = ", ".join(n for n in ("p1", "p2", "q1") if n not in given)
            raise ValueError(f"give p1, p2 and q1 (missing {missing}) or measured points = [[gap, L], ...]")
        return self


class CCore(Section):
    """[actuator.c_core]: the ideal C-core electromagnet of thesis 001 Eq. 2.6 (model "c-core"),
    optionally with a magnet on each pole (Eq. 5.3); the turns N are actuator.coil.turns."""

    pole_area: Quantity("m^2", **Positive) = Field(description="A, area of one pole [m^2]")
    core_length: Length = Field(description="l_c, magnetic path length in the core [m]")
    core_permeability: Quantity("", **Positive) = Field(description="mu_r of the core [-]")
    magnet_thickness: Quantity("m", ge=0) = Field(
        0.0, description="l_m of the magnet on each pole [m] (Eq. 5.3); 0 = no magnet"
    )
    coercivity: Quantity("A/m", **Positive) | None = Field(
        None, description="H_c of the magnets [A/m]; i_m = 2 H_c l_m / N (ERRATA 001-6)"
    )
    magnet_current: Quantity("A", **Positive) | None = Field(
        None, description="magnet equivalent current i_m [A]; alternative to coercivity"
    )

    @model_validator(mode="after")
    def _magnet(self) -> "CCore":
        if self.coercivity is not None and self.magnet_current is not None:
            raise ValueError("give either coercivity or magnet_current for the magnet, not both")
        has_source = self.coercivity is not None or self.magnet_current is not None
        if has_source and self.magnet_thickness == 0:
            raise ValueError("a magnet needs its thickness: give magnet_thickness (l_m > 0)")
        if self.magnet_thickness > 0 and not has_source:
            raise ValueError("magnet_thickness > 0 needs the magnet's coercivity (H_c) or magnet_current (i_m)")
        return self


class Linearized(Section):
    """[actuator.linearized]: the linearised coefficients given directly, as the thesis tables
    print them (model "linearized"); the resistance is actuator.coil.resistance."""

    k_i: Quantity("N/A", **Positive) = Field(description="current coefficient k_i = dF/di [N/A] (> 0)")
    k_x: Quantity("N/m") = Field(
        description="gap coefficient k_x = dF/dx [N/m] (< 0: negative stiffness, ERRATA common)"
    )
    inductance: Quantity("H", **Positive) = Field(description="coil inductance L0 at the operating point [H]")
    magnet_current: Quantity("A", ge=0) = Field(
        0.0, description="magnet equivalent current i_m [A] if the actuator has magnets (then the "
        "coefficients must describe the zero-power point); 0 = no magnet"
    )

    @field_validator("k_x")
    @classmethod
    def _negative_stiffness(cls, value):
        if not value < 0:
            raise ValueError(f"k_x must be negative (an attractive magnet has negative stiffness; "
                             f"sign convention of ERRATA, common), got {value:g} N/m")
        return value


ACTUATOR_MODELS = {
    "hybrid-circuit": "magnet", "inductance-profile": "inductance", "c-core": "c_core",
    "linearized": "linearized",
}
"""Each force model and the [actuator.*] section that describes it."""


class Actuator(Section):
    """[actuator]: the moving mass, the operating point and the force model."""

    name: str = Field(description="free text, shown in reports and headers")
    model: Literal["hybrid-circuit", "inductance-profile", "c-core", "linearized"] = Field(
        description='force model: "hybrid-circuit" = magnetic circuit of paper 000 Sec. 2 '
        '([actuator.magnet]); "inductance-profile" = -1/2 L\'(x) (i + i_m)^2 with L(x) of thesis '
        'Eq. 2.23 ([actuator.inductance]); "c-core" = thesis Eq. 2.6 / 5.3 ([actuator.c_core]); '
        '"linearized" = k_i, k_x, L0 given ([actuator.linearized])'
    )
    mass: Quantity("kg", **Positive) = Field(description="moving mass m [kg]")
    gap: Length = Field(description="design air gap x0 / delta_L,0 [m]")
    gap_range: tuple[Length, Length] = Field(description="mechanical limits [min, max] [m]")
    bias_current: Current | None = Field(
        None, description="I_0 [A]; hybrid-circuit default 0 (the magnets hold the load); "
        "inductance-profile and c-core default: the force balance F(I_0, x0) = m g, solved"
    )
    magnet: Magnet | None = None
    inductance: Inductance | None = None
    c_core: CCore | None = None
    linearized: Linearized | None = None
    coil: Coil

    @field_validator("gap_range")
    @classmethod
    def _range_ordered(cls, value):
        if not value[0] < value[1]:
            raise ValueError(f"gap_range must be [min, max] with min < max, got [{value[0]:g}, {value[1]:g}] m")
        return value


class Drive(Section):
    """[drive]: the H-bridge."""

    dc_link: Quantity("V", **Positive) = Field(description="DC-link voltage V_dc [V]")
    pwm_frequency: Quantity("Hz", **Positive) = Field(description="f_PWM [Hz]")
    current_limits: tuple[Current, Current] = Field(
        description="[min, max] current reference [A]; may be asymmetric (demagnetisation)"
    )

    @field_validator("current_limits")
    @classmethod
    def _limits_ordered(cls, value):
        if not value[0] < value[1]:
            raise ValueError(f"current_limits must be [min, max] with min < max, got [{value[0]:g}, {value[1]:g}] A")
        return value


class CurrentLoop(Section):
    """[current_loop]: the inner PI current loop."""

    method: Literal["magnitude-optimum", "cdm"] = Field(
        description='"magnitude-optimum" = paper 000 Eqs. 12, 14; "cdm" = coefficient diagram, '
        "K_P = 2.5 L0/tau - R, K_I = 2.5 L0/tau^2 (thesis Table 4.3, ERRATA 001-3)"
    )
    sample_time: Time = Field(description="current-loop sample period [s]")
    tau: Time | None = Field(
        None, description="method cdm: equivalent time constant tau_c [s] (thesis Table 4.3: 0.01)"
    )
    gammas: list[Quantity("", **Positive)] | None = Field(
        None, description="method cdm: stability index [gamma_1] [-]; default [2.5] (Manabe)"
    )
    small_time_constant: Time | None = Field(
        None, description="T_s of paper 000 Eq. 14 [s] (magnitude-optimum), also the small lag of "
        "the continuous model (b); default 1/pwm_frequency (ERRATA 000-2)"
    )
    applied_kp: Quantity("ohm", **Positive) | None = Field(
        None, description="gain the MCU runs when it differs from the computed one [V/A]"
    )
    applied_tn: Time | None = Field(None, description="reset time the MCU runs [s]")
    discretization: Discretization = Field("tustin", description=DISCRETIZATION_HELP)


class GapLoop(Section):
    """[gap_loop]: the air-gap controller: the PID of paper 000 Sec. 3.2, or the CDM PD or
    three-state feedback of thesis 001 Ch. 3."""

    method: Literal["oscillator-pid", "cdm-pd", "state-feedback"] = Field(
        description='"oscillator-pid" = paper 000 Eqs. 27, 28, 32, 38; "cdm-pd" = PD with '
        'approximate derivative, thesis Eqs. 3.2-3.5 (needs [current_loop]); "state-feedback" = '
        "three states (dx, dx', di), voltage output, thesis Eqs. 3.16-3.20 (no [current_loop])"
    )
    sample_time: Time = Field(description="gap-loop sample period [s]")
    kc: Quantity("", **Positive) | None = Field(
        None, description="oscillator-pid: spring-constant factor, c = kc k_x [-]"
    )
    tau: Time | None = Field(
        None, description="cdm-pd, state-feedback: CDM equivalent time constant tau [s] (thesis: "
        "0.05 for the PD, tau_3 = 0.035 for state feedback)"
    )
    gammas: list[Quantity("", **Positive)] | None = Field(
        None, description="cdm-pd, state-feedback: stability indices [gamma_1, gamma_2] [-]; "
        "default [2.5, 2] (Manabe)"
    )
    tn_over_tv: Quantity("", **Positive) = Field(
        9.0, description="oscillator-pid: T_N = tn_over_tv T_V [-]"
    )
    derivative_filter_n: Quantity("", **Positive) = Field(
        10.0, description="oscillator-pid: derivative filter T_f = T_V / N [-]"
    )
    derivative_on: Literal["measurement", "error"] = Field(
        "measurement", description='oscillator-pid: "measurement" (no kick on set-point steps) or '
        '"error" (Eq. 37)'
    )
    discretization: Discretization = Field("tustin", description=DISCRETIZATION_HELP)


class ZeroCurrent(Section):
    """[zero_current]: the integral loop of paper 000 Fig. 5."""

    gain: Quantity("m/(A*s)", **Positive) = Field(description="K_r [m/(A s)]")
    discretization: Discretization = Field("tustin", description=DISCRETIZATION_HELP)


class ZeroPower(Section):
    """[zero_power]: the zero-power loop of thesis 001 Sec. 5.3, the whole controller: four states
    (dx, dx', di, x_e with x_e' = i_ref - di), voltage output (replaces [gap_loop], [current_loop])."""

    method: Literal["state-feedback-integral"] = Field(
        description="four-state feedback with the current integral, thesis Eqs. 5.6-5.9 (ERRATA 001-4, 001-5)"
    )
    sample_time: Time = Field(description="zero-power loop sample period [s] (thesis: T_pwm = 2e-3)")
    tau: Time = Field(description="CDM equivalent time constant tau_z [s] (Table 5.1: 0.075)")
    gammas: list[Quantity("", **Positive)] | None = Field(
        None, description="stability indices [gamma_1, gamma_2, gamma_3] [-]; default [2.5, 2, 2]"
    )
    ke: Quantity("V/(A*s)") | None = Field(
        None, description="integral gain k_e the MCU runs [V/(A s)]; default the Sec. 5.3 formula "
        "(ERRATA 001-4: about -40; Table 5.1 prints a hand-tuned -5)"
    )
    discretization: Discretization = Field("tustin", description=DISCRETIZATION_HELP + " (the integrator)")


class Observer(Section):
    """[observer]: Luenberger observer of (dx, dx') on the two-state mechanical model, thesis 001
    Eqs. 4.17-4.18; fed by the measured gap and current, it runs at the rate of the loop it feeds."""

    method: Literal["luenberger"] = Field("luenberger", description="thesis Eqs. 4.15-4.18")
    tau: Time = Field(
        description="tau_O [s], target 1 + tau_O s + tau_O^2/gamma_1 s^2 (Table 4.3: 0.012; the "
        "text says 0.01, ERRATA 001-7); rule tau_O <= 0.4 tau (Eq. 4.21)"
    )
    gammas: list[Quantity("", **Positive)] | None = Field(
        None, description="stability index [gamma_1] [-]; default [2.5]"
    )
    discretization: Discretization = Field("zoh", description=DISCRETIZATION_HELP)


class DOB(Section):
    """[dob]: disturbance observer with the Q filter of thesis 001 Eq. 4.20 on the nominal plant
    of Eq. 2.15; compensates the current command of a cascade (u = u_c - d_hat), at its rate."""

    tau: Time = Field(
        description="tau_Q [s], Q(s) = 1/(tau_Q^2/gamma_1 s^2 + tau_Q s + 1) (Table 4.3: 0.01); "
        "rule tau_Q <= 0.4 tau (Sec. 4.2.2)"
    )
    gammas: list[Quantity("", **Positive)] | None = Field(
        None, description="stability index [gamma_1] [-]; default [2.5]"
    )
    discretization: Discretization = Field("tustin", description=DISCRETIZATION_HELP)


class Environment(Section):
    """[environment]."""

    gravity: Quantity("m/s^2", **Positive) = Field(9.80665, description="g [m/s^2]")


class GapSensor(Section):
    """[sensors.gap]: the air-gap sensor, output = gain * gap + offset."""

    gain: Quantity("V/m") | None = Field(
        None, description="sensitivity [V/m] (may be negative); alternative to counts_per_metre")
    counts_per_metre: Quantity("1/m") | None = Field(
        None, description="sensitivity in ADC counts per metre [1/m]; alternative to gain")
    offset: Quantity("V") | None = Field(None, description="output at zero gap [V]")
    offset_counts: float | None = Field(None, allow_inf_nan=False,
                                        description="output at zero gap in ADC counts [-]")

    @model_validator(mode="after")
    def _one_each(self) -> "GapSensor":
        _sensor_check(self, "gain", "counts_per_metre")
        return self

    def counts_per_unit(self, lsb: float | None) -> float:
        """ADC counts per metre, with ``lsb`` = volts per count."""
        return self.counts_per_metre if self.gain is None else self.gain / lsb

    def offset_in_counts(self, lsb: float | None) -> float:
        return _offset_counts(self, lsb)


class CurrentSensor(Section):
    """[sensors.current]: the coil-current sensor, output = sensitivity * i + offset."""

    sensitivity: Quantity("V/A") | None = Field(
        None, description="sensitivity [V/A], e.g. 0.206 V/A; alternative to counts_per_ampere")
    counts_per_ampere: Quantity("1/A") | None = Field(
        None, description="sensitivity in ADC counts per ampere [1/A]; alternative to sensitivity")
    offset: Quantity("V") | None = Field(None, description="output at 0 A [V], e.g. V_ref/2")
    offset_counts: float | None = Field(None, allow_inf_nan=False,
                                        description="output at 0 A in ADC counts [-]")

    @model_validator(mode="after")
    def _one_each(self) -> "CurrentSensor":
        _sensor_check(self, "sensitivity", "counts_per_ampere")
        return self

    def counts_per_unit(self, lsb: float | None) -> float:
        """ADC counts per ampere, with ``lsb`` = volts per count."""
        return self.counts_per_ampere if self.sensitivity is None else self.sensitivity / lsb

    def offset_in_counts(self, lsb: float | None) -> float:
        return _offset_counts(self, lsb)


def _sensor_check(sensor, volts: str, counts: str) -> None:
    if (getattr(sensor, volts) is None) == (getattr(sensor, counts) is None):
        raise ValueError(f"give exactly one of {volts} (volts) or {counts} (ADC counts)")
    scale = getattr(sensor, volts) if getattr(sensor, volts) is not None else getattr(sensor, counts)
    if scale == 0:
        raise ValueError("the sensor sensitivity must not be 0")
    if sensor.offset is not None and sensor.offset_counts is not None:
        raise ValueError("give at most one of offset (volts) or offset_counts")


def _offset_counts(sensor, lsb: float | None) -> float:
    if sensor.offset is not None:
        return sensor.offset / lsb
    return sensor.offset_counts or 0.0


class Sensors(Section):
    """[sensors]: ADC and sensor scaling; the exported header then converts ADC counts to metres
    and amperes (value = counts * scale + offset), so firmware never hand-copies a scale factor."""

    adc_bits: int = Field(description="ADC resolution [bit]", ge=1, le=32)
    adc_reference: Quantity("V", **Positive) | None = Field(
        None, description="ADC reference voltage [V], 1 LSB = adc_reference / 2^adc_bits; needed "
        "when a sensor is given in volts")
    gap: GapSensor | None = None
    current: CurrentSensor | None = None

    @model_validator(mode="after")
    def _reference_when_volts(self) -> "Sensors":
        uses_volts = any(
            s is not None and (getattr(s, v) is not None or s.offset is not None)
            for s, v in ((self.gap, "gain"), (self.current, "sensitivity"))
        )
        if uses_volts and self.adc_reference is None:
            raise ValueError("a sensor given in volts needs adc_reference (the ADC reference voltage)")
        if self.gap is None and self.current is None:
            raise ValueError("give [sensors.gap] and/or [sensors.current]")
        return self


class Export(Section):
    """[export]: defaults of ``levtune export-header`` (command-line options override them);
    ``levtune check --headers`` regenerates the header from them and compares."""

    target: Literal["generic", "stm32", "c2000"] = Field(
        "generic", description='"generic" (plain C99), "stm32" (+ CMSIS-DSP arm_pid, PWM timer), '
        '"c2000" (+ TI DCL initialisers)')
    prefix: str = Field("levtune_", description="prefix of every C identifier (letter first, letters, "
                        "digits, '_', at most 24 characters)")
    file: str | None = Field(None, description="header path, relative to this config's folder; "
                             "default <config stem>.h")
    fixed: Literal["q15", "q31"] | None = Field(
        None, description="integer controllers for FPU-less parts instead of float32")
    timer_clock: Quantity("Hz", **Positive) = Field(
        216e6, description="stm32 timer clock [Hz] (STM32F767 of paper 000: 216 MHz)")

    @field_validator("prefix")
    @classmethod
    def _prefix(cls, value):
        import re

        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,23}", value):
            raise ValueError(f"prefix {value!r} is not a C identifier prefix: a letter, then letters, "
                             "digits or '_', at most 24 characters (e.g. 'levtune_')")
        return value

    @field_validator("file")
    @classmethod
    def _file(cls, value):
        if value is not None and (not value.strip() or "\0" in value):
            raise ValueError("file must be a non-empty path")
        return value


# ---------------------------------------------------------------------------------------------
# [requirements]: what ``levtune check`` demands (evaluated in check.py)

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_ANGLE_UNITS = {"deg": 1.0, "degree": 1.0, "degrees": 1.0, "°": 1.0,
                "rad": 180.0 / math.pi, "radian": 180.0 / math.pi, "radians": 180.0 / math.pi}


def _parse_angle(value: Any) -> Any:
    """Degrees: a number, or a string "30 deg" / "30°" / "0.5 rad" (a bare number means deg).
    Not via pint, which treats an angle as dimensionless and would read "30" as 30 rad."""
    if not isinstance(value, str):
        return value
    import re

    match = re.fullmatch(rf"\s*({_NUMBER})\s*([a-z°]*)\s*", value)
    unit = match.group(2) if match else None
    if unit is not None and (unit == "" or unit in _ANGLE_UNITS):
        return float(match.group(1)) * _ANGLE_UNITS.get(unit, 1.0)
    raise ValueError(f"cannot read {value!r} as an angle; write degrees: 30 or \"30 deg\" (or \"0.5 rad\")")


def _parse_decibel(value: Any) -> Any:
    """Decibels: a number, or a string "6 dB" (pint cannot convert logarithmic units)."""
    if not isinstance(value, str):
        return value
    import re

    match = re.fullmatch(rf"\s*({_NUMBER})\s*(dB)?\s*", value)
    if match is None:
        raise ValueError(f"cannot read {value!r} as a gain margin; write decibels: 6 or \"6 dB\"")
    return float(match.group(1))


Angle = Annotated[float, BeforeValidator(_parse_angle, json_schema_input_type=float | str),
                  Field(allow_inf_nan=False, ge=0, json_schema_extra={"unit": "deg"})]
Decibel = Annotated[float, BeforeValidator(_parse_decibel, json_schema_input_type=float | str),
                    Field(allow_inf_nan=False, ge=0, json_schema_extra={"unit": "dB"})]


class Requirements(Section):
    """[requirements]: what ``levtune check`` demands of the loop as run (model (c)).

    A key left out keeps its default (phase margin >= 30 deg, both gain margins >= 6 dB, ISO
    14839-3 zone A; discrete stability is always required); the others are checked only when set.
    """

    min_phase_margin: Angle = Field(30.0, description="phase margin as run [deg]")
    min_gain_margin_lower: Decibel = Field(
        6.0, description="gain reduction that destabilises (positive) [dB]")
    min_gain_margin_upper: Decibel = Field(
        6.0, description="gain increase that destabilises (positive) [dB]")
    min_delay_margin: Quantity("s", ge=0) | None = Field(None, description="extra loop delay tolerated [s]")
    max_peak_sensitivity: float | None = Field(None, gt=0, allow_inf_nan=False,
                                               description="Ms = max |1/(1 + L)| [-]")
    max_iso14839_zone: Literal["A", "B", "C", "D"] = Field(
        "A", description="ISO 14839-3 sensitivity zone (A: Ms < 3, B: < 4, C: < 5)")
    min_damping: float | None = Field(None, ge=-1, le=1, allow_inf_nan=False, description=(
        "zeta of the least-damped closed-loop pole pair [-] (never the target oscillator's)"))
    min_bandwidth_separation: float | None = Field(None, gt=0, allow_inf_nan=False, description=(
        "current-loop closed-loop bandwidth / gap-loop crossover frequency [-]"))
    step_gap: Quantity("m") | None = Field(None, description=(
        "gap step simulated for the current check [m], signed (+ opens the gap)"))
    max_step_current: Quantity("A", **Positive) | None = Field(None, description=(
        "peak |current| allowed in that step response [A]; drive.current_limits always apply"))


class Config(Section):
    """A levtune actuator config."""

    actuator: Actuator
    drive: Drive
    current_loop: CurrentLoop | None = None
    gap_loop: GapLoop | None = None
    zero_current: ZeroCurrent | None = None
    zero_power: ZeroPower | None = None
    observer: Observer | None = None
    dob: DOB | None = None
    environment: Environment = Environment()
    requirements: Requirements | None = None
    sensors: Sensors | None = None
    export: Export | None = None

    @property
    def oversampling(self) -> int:
        """Current-loop samples per gap-loop sample [-] (1 without a separate current loop)."""
        if self.gap_loop is None or self.current_loop is None:
            return 1
        return round(self.gap_loop.sample_time / self.current_loop.sample_time)


# ---------------------------------------------------------------------------------------------
# Loading and error translation


def load_config(path: str | Path) -> Config:
    """Read, parse and validate a TOML config; every user mistake raises ConfigError."""
    from levtune.files import read_text

    return parse_config(read_text(path), file=str(path))


def parse_config(text: str, *, file: str = "<config>") -> Config:
    """Parse TOML text into a validated Config (see load_config)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"TOML syntax error: {exc}", file=file) from None
    try:
        config = Config.model_validate(data)
    except ValidationError as exc:
        raise _translate(exc, file) from None
    for key, message in consistency_problems(config):
        raise ConfigError(message, file=file, key=key)
    return config


def consistency_problems(config: Config):
    """Cross-section rules, each as (key, message)."""
    a = config.actuator
    low, high = a.gap_range
    if not low <= a.gap <= high:
        yield "actuator.gap", f"gap {a.gap:g} m lies outside gap_range [{low:g}, {high:g}] m"
    yield from _controller_problems(config)
    if config.gap_loop is not None and config.current_loop is not None:
        ratio = config.gap_loop.sample_time / config.current_loop.sample_time
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
            yield "gap_loop.sample_time", (
                f"{config.gap_loop.sample_time:g} s must be an integer multiple (>= 1) of "
                f"current_loop.sample_time ({config.current_loop.sample_time:g} s)"
            )
    yield from _model_section_problems(a)
    if a.model == "hybrid-circuit":
        if a.magnet is None:
            yield "actuator.magnet", 'model "hybrid-circuit" needs an [actuator.magnet] section'
        for name in ("turns", "inductance"):
            if getattr(a.coil, name) is None:
                yield f"actuator.coil.{name}", f'model "hybrid-circuit" needs actuator.coil.{name}'
    r = config.requirements
    if r is not None and r.step_gap is not None and r.step_gap == 0:
        yield "requirements.step_gap", "must not be 0: give the gap step to simulate, e.g. \"0.1 mm\""
    if r is not None and r.max_step_current is not None and r.step_gap is None:
        yield "requirements.max_step_current", (
            'needs requirements.step_gap, the gap step to simulate (e.g. step_gap = "0.1 mm")')


def _model_section_problems(a: Actuator):
    """Exactly the [actuator.*] section that ``model`` reads (thesis 001 models, issue 3)."""
    needed = ACTUATOR_MODELS[a.model]
    for model, section in ACTUATOR_MODELS.items():
        if section != needed and getattr(a, section) is not None:
            yield f"actuator.{section}", (
                f'[actuator.{section}] describes model "{model}", but model = "{a.model}" reads '
                f"[actuator.{needed}]; remove it or change actuator.model"
            )
    if a.model != "hybrid-circuit" and getattr(a, needed) is None:
        yield f"actuator.{needed}", f'model "{a.model}" needs an [actuator.{needed}] section'
    if a.model != "hybrid-circuit" and a.coil.inductance is not None:
        source = "L(x0) of the profile" if a.model != "linearized" else "actuator.linearized.inductance"
        yield "actuator.coil.inductance", (
            f'model "{a.model}" takes the inductance from {source}; remove actuator.coil.inductance'
        )
    if a.model == "c-core" and a.coil.turns is None:
        yield "actuator.coil.turns", 'model "c-core" needs actuator.coil.turns (N of Eq. 2.6)'
    if a.model == "inductance-profile" and a.inductance is not None and a.inductance.points is not None:
        if len(a.inductance.points) < 3:
            yield "actuator.inductance.points", (
                f"{len(a.inductance.points)} point(s) cannot fix the 3 parameters p1, p2, q1 of "
                "L(x) = (p1 x + p2)/(x + q1); give at least 3"
            )


_PID_ONLY = ("kc", "tn_over_tv", "derivative_filter_n", "derivative_on")


def _gammas_problem(key: str, gammas, order: int):
    if gammas is not None and len(gammas) != order - 1:
        names = ", ".join(f"gamma_{i}" for i in range(1, order))
        return key, (f"the order-{order} CDM polynomial has {order - 1} stability "
                     f"ind{'ices' if order > 2 else 'ex'} [{names}], got {len(gammas)}")
    return None


def _controller_problems(config: Config):
    """Which loop sections a design needs, and keys that only one method reads."""
    cur, gap, zp = config.current_loop, config.gap_loop, config.zero_power
    if zp is not None:
        if gap is not None:
            yield "gap_loop", ("[zero_power] (state-feedback-integral) is the whole controller: four "
                               "states, voltage output; remove [gap_loop]")
        if cur is not None:
            yield "current_loop", ("[zero_power] commands the coil voltage itself (centralised state "
                                   "feedback, no separate current loop); remove [current_loop]")
        if config.zero_current is not None:
            yield "zero_current", "use either [zero_current] (paper 000 Fig. 5) or [zero_power], not both"
        yield from filter(None, [_gammas_problem("zero_power.gammas", zp.gammas, 4)])
    elif gap is None:
        yield "gap_loop", "required section [gap_loop] is missing (or give [zero_power])"
    if gap is not None:
        if gap.method == "oscillator-pid":
            if gap.kc is None:
                yield "gap_loop.kc", 'method "oscillator-pid" needs kc (c = kc k_x, the paper uses 2.5 to 4.5)'
            for name in ("tau", "gammas"):
                if getattr(gap, name) is not None:
                    yield f"gap_loop.{name}", f'{name} is read by the CDM methods only, not by "oscillator-pid"'
        else:
            if gap.tau is None:
                yield "gap_loop.tau", f'method "{gap.method}" needs tau, the CDM equivalent time constant [s]'
            for name in _PID_ONLY:
                if name in gap.model_fields_set:
                    yield f"gap_loop.{name}", f'{name} is read by "oscillator-pid" only, not by "{gap.method}"'
            yield from filter(None, [_gammas_problem("gap_loop.gammas", gap.gammas, 3)])
        if gap.method == "state-feedback" and cur is not None:
            yield "current_loop", ('gap_loop method "state-feedback" commands the coil voltage itself '
                                   "(centralised: the current is a fed-back state, thesis Sec. 3.2), so "
                                   "there is no separate current loop; remove [current_loop]")
        if gap.method != "state-feedback" and cur is None:
            yield "current_loop", (f'gap_loop method "{gap.method}" commands a current: it needs a '
                                   "[current_loop] section")
        if gap.method == "state-feedback" and config.zero_current is not None:
            yield "zero_current", ("[zero_current] shifts the set point of a current-commanding cascade; "
                                   'with "state-feedback" use [zero_power] instead')
    if cur is not None:
        if cur.method == "cdm":
            if cur.tau is None:
                yield "current_loop.tau", 'method "cdm" needs tau, the current loop\'s tau_c [s]'
            yield from filter(None, [_gammas_problem("current_loop.gammas", cur.gammas, 2)])
        else:
            for name in ("tau", "gammas"):
                if getattr(cur, name) is not None:
                    yield f"current_loop.{name}", f'{name} is read by method "cdm" only, not by "{cur.method}"'
    for name in ("observer", "dob"):
        section = getattr(config, name)
        if section is not None:
            yield from filter(None, [_gammas_problem(f"{name}.gammas", section.gammas, 2)])


def _translate(exc: ValidationError, file: str) -> ConfigError:
    errors = exc.errors(include_url=False)
    # An unknown key usually explains a "missing" one (a typo): report it first.
    errors.sort(key=lambda e: e["type"] != "extra_forbidden")
    first = errors[0]
    loc = tuple(str(part) for part in first["loc"])
    key = ".".join(loc)
    kind = first["type"]
    if kind == "extra_forbidden":
        known = _field_names(Config, loc[:-1])
        close = difflib.get_close_matches(loc[-1], known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        message = f"unknown key{hint} Valid keys here: {', '.join(known)}"
    elif kind == "missing":
        message = "required key is missing"
    elif kind == "literal_error":
        msg = first["msg"]
        message = f"invalid value {first.get('input')!r}; {msg[:1].lower()}{msg[1:]}"
    else:
        message = first["msg"]
        if message.startswith("Value error, "):
            message = message[len("Value error, "):]
        value = first.get("input")
        if not isinstance(value, dict) and kind != "value_error":
            message = f"invalid value {_show(value)}: {message}"
    more = len(errors) - 1
    if more:
        message += f" (and {more} more problem{'s' if more > 1 else ''})"
    return ConfigError(message, file=file, key=key)


def _show(value: Any) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return repr(value)


def _field_names(model: type[BaseModel], loc: tuple[str, ...]) -> list[str]:
    """Field names of the (sub)model found by following ``loc`` from ``model``."""
    for part in loc:
        field = model.model_fields.get(part)
        if field is None:
            return []
        model = _model_of(field.annotation)
        if model is None:
            return []
    return list(model.model_fields)


def _model_of(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()):
        found = _model_of(arg)
        if found is not None:
            return found
    return None


def json_schema() -> dict:
    """JSON Schema of the config (for editors such as Even Better TOML)."""
    schema = Config.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "levtune actuator config"
    return schema


def reference_markdown() -> str:
    """The config reference (every key, its unit, default and meaning) as Markdown tables,
    one per section, from the models' own field descriptions (the README embeds it)."""
    lines: list[str] = []
    _reference_section(Config, "", lines)
    return "\n".join(lines).rstrip() + "\n"


def _reference_section(model: type[BaseModel], prefix: str, lines: list[str]) -> None:
    rows, subsections = [], []
    for name, field in model.model_fields.items():
        sub = _model_of(field.annotation)
        if sub is not None:
            subsections.append((f"{prefix}{name}", sub))
            continue
        unit = _unit_of(field)
        unit = "-" if unit == "" else (unit or "")
        if field.is_required():
            default = "required"
        elif field.default is None:
            default = "optional"
        else:
            default = f"`{_default_text(field.default)}`"
        rows.append(f"| `{name}` | {unit} | {default} | {(field.description or '').replace('|', '/')} |")
    if rows:
        title = f"[{prefix.rstrip('.')}]" if prefix else "top level"
        doc = " ".join((model.__doc__ or "").strip().split("\n\n")[0].split())
        doc = doc.split(":", 1)[1].strip() if doc.startswith("[") and ":" in doc else doc
        lines += [f"#### `{title}`", "", doc, "", "| key | unit | default | meaning |",
                  "| --- | --- | --- | --- |", *rows, ""]
    for name, sub in subsections:
        _reference_section(sub, f"{name}.", lines)


def _unit_of(field) -> str | None:
    """The SI unit a Quantity() field declares, looking through Optional and tuple types."""
    extra = field.json_schema_extra if isinstance(field.json_schema_extra, dict) else {}
    if "unit" in extra:
        return extra["unit"]
    stack = [field.annotation]
    while stack:
        annotation = stack.pop()
        for meta in getattr(annotation, "__metadata__", ()):
            extra = getattr(meta, "json_schema_extra", None)
            if isinstance(extra, dict) and "unit" in extra:
                return extra["unit"]
        stack.extend(getattr(annotation, "__args__", ()))
    return None


def _default_text(value: Any) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, BaseModel):
        return "{}"
    return f"{value:g}" if isinstance(value, float) else str(value)
