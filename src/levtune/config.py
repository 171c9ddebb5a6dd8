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


class Actuator(Section):
    """[actuator]: the moving mass, the operating point and the force model."""

    name: str = Field(description="free text, shown in reports and headers")
    model: Literal["hybrid-circuit"] = Field(
        description='force model: "hybrid-circuit" = magnetic circuit of paper 000 Sec. 2'
    )
    mass: Quantity("kg", **Positive) = Field(description="moving mass m [kg]")
    gap: Length = Field(description="design air gap x0 / delta_L,0 [m]")
    gap_range: tuple[Length, Length] = Field(description="mechanical limits [min, max] [m]")
    bias_current: Current | None = Field(
        None, description="I_0 [A]; hybrid-circuit default 0 (the magnets hold the load)"
    )
    magnet: Magnet | None = None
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

    method: Literal["magnitude-optimum"] = Field(description="paper 000 Eqs. 12, 14")
    sample_time: Time = Field(description="current-loop sample period [s]")
    small_time_constant: Time | None = Field(
        None, description="T_s of paper 000 Eq. 14 [s]; default 1/pwm_frequency (ERRATA 000-2)"
    )
    applied_kp: Quantity("ohm", **Positive) | None = Field(
        None, description="gain the MCU runs when it differs from the computed one [V/A]"
    )
    applied_tn: Time | None = Field(None, description="reset time the MCU runs [s]")
    discretization: Discretization = Field("tustin", description=DISCRETIZATION_HELP)


class GapLoop(Section):
    """[gap_loop]: the outer air-gap PID of paper 000 Sec. 3.2."""

    method: Literal["oscillator-pid"] = Field(description="paper 000 Eqs. 27, 28, 32, 38")
    sample_time: Time = Field(description="gap-loop sample period [s]")
    kc: Quantity("", **Positive) = Field(description="spring-constant factor, c = kc k_x [-]")
    tn_over_tv: Quantity("", **Positive) = Field(9.0, description="T_N = tn_over_tv T_V [-]")
    derivative_filter_n: Quantity("", **Positive) = Field(
        10.0, description="derivative filter T_f = T_V / N [-]"
    )
    derivative_on: Literal["measurement", "error"] = Field(
        "measurement", description='"measurement" (no kick on set-point steps) or "error" (Eq. 37)'
    )
    discretization: Discretization = Field("tustin", description=DISCRETIZATION_HELP)


class ZeroCurrent(Section):
    """[zero_current]: the integral loop of paper 000 Fig. 5."""

    gain: Quantity("m/(A*s)", **Positive) = Field(description="K_r [m/(A s)]")
    discretization: Discretization = Field("tustin", description=DISCRETIZATION_HELP)


class Environment(Section):
    """[environment]."""

    gravity: Quantity("m/s^2", **Positive) = Field(9.80665, description="g [m/s^2]")


class Config(Section):
    """A levtune actuator config."""

    actuator: Actuator
    drive: Drive
    current_loop: CurrentLoop
    gap_loop: GapLoop
    zero_current: ZeroCurrent | None = None
    environment: Environment = Environment()

    @property
    def oversampling(self) -> int:
        """Current-loop samples per gap-loop sample [-]."""
        return round(self.gap_loop.sample_time / self.current_loop.sample_time)


# ---------------------------------------------------------------------------------------------
# Loading and error translation


def load_config(path: str | Path) -> Config:
    """Read, parse and validate a TOML config; every user mistake raises ConfigError."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("no such file", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the file ({exc})", file=str(path)) from None
    return parse_config(text, file=str(path))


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
    ratio = config.gap_loop.sample_time / config.current_loop.sample_time
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
        yield "gap_loop.sample_time", (
            f"{config.gap_loop.sample_time:g} s must be an integer multiple (>= 1) of "
            f"current_loop.sample_time ({config.current_loop.sample_time:g} s)"
        )
    if a.model == "hybrid-circuit":
        if a.magnet is None:
            yield "actuator.magnet", 'model "hybrid-circuit" needs an [actuator.magnet] section'
        for name in ("turns", "inductance"):
            if getattr(a.coil, name) is None:
                yield f"actuator.coil.{name}", f'model "hybrid-circuit" needs actuator.coil.{name}'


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
        message = f"invalid value {first.get('input')!r}; {first['msg'].lower()}"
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
