"""Field types of the config: SI floats that also accept unit strings, and the section base.

pint is imported only when a value actually is a string with a unit (it costs ~0.2 s).
Every numeric field refuses a TOML boolean (pydantic would read ``true`` as 1): the check lives
in the field factories here (``SI``, ``Number``, ``Integer``), so a field defined with them
cannot forget it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field
from pydantic.fields import FieldInfo
from pydantic_core import PydanticCustomError


class KeyedValueError(ValueError):
    """A section check's error about one key of the section: the message then names
    ``section.key`` (e.g. actuator.inductance.q1) rather than the section."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


def refuse_bool(value: Any) -> Any:
    """A TOML boolean is no number: refuse it before pydantic reads ``true`` as 1."""
    if isinstance(value, bool):
        raise PydanticCustomError("bool_for_number", "a boolean, expected a number")
    return value


MAGNITUDE = (1e-15, 1e15)
"""The magnitudes of an SI value (besides 0) levtune computes with: an actuator's quantities lie
well inside (a 1 nH inductance, a 1 um gap, a 216 MHz clock); beyond, products of them in the
loop's float64 matrices overflow or vanish."""


def check_magnitude(value: Any, unit: str, positive: bool = True) -> Any:
    """Refuse a number (already in SI) whose magnitude lies above MAGNITUDE, or, for a field
    that must be positive (a mass, an inductance, a time: they divide), below it. A signed
    field's tiny value behaves as 0 and passes; 0 passes, for the field's own checks."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        low, high = MAGNITUDE
        if isinstance(value, float) and value != value or value in (float("inf"), float("-inf")):
            return value  # NaN and infinities: the field's own "finite number" error
        magnitude = abs(float(value)) if abs(value) < 1e300 else float("inf")
        if magnitude > high or (positive and 0 < magnitude < low):
            raise PydanticCustomError(
                "magnitude", f"beyond the magnitudes levtune computes with: up to {high:g} "
                f"{unit or '(no unit)'} in SI" + (f", and at least {low:g} for this positive quantity"
                                                  if positive else ""))
    return value


def si_value(value: Any, unit: str, positive: bool = False) -> Any:
    """A value of a field in ``unit`` (SI) as levtune reads it: a number as given, a string with
    a unit ("0.1 mm") converted to ``unit``, a boolean refused, a magnitude beyond MAGNITUDE
    refused (ValueError saying why). The one reader of every SI config value and of the
    command-line options that take a quantity (commands.options)."""
    refuse_bool(value)
    if isinstance(value, str):
        from levtune.config.units import to_si

        value = to_si(value, unit)
    return check_magnitude(value, unit, positive)


def _unit_parser(unit: str, positive: bool) -> Callable[[Any], Any]:
    def parse(value: Any) -> Any:
        return si_value(value, unit, positive)

    return parse


def SI(unit: str, **constraints: Any) -> FieldInfo:
    """The metadata of a float field in ``unit`` (SI) that also accepts a string with a unit:
    ``pole_area: Annotated[float, SI("m^2", gt=0)]`` (a type checker sees a float).

    It is one ``Field()`` whose metadata starts with the unit parser: pydantic applies a
    FieldInfo's metadata in order, exactly as ``Annotated[float, BeforeValidator(...),
    Field(...)]`` would (the form this replaces, which needed a call in the annotation)."""
    info = Field(allow_inf_nan=False, json_schema_extra={"unit": unit}, **constraints)
    positive = constraints.get("gt") == 0 or constraints.get("ge", 0) > 0
    info.metadata.insert(0, BeforeValidator(_unit_parser(unit, positive), json_schema_input_type=float | str))
    return info


def Quantity(unit: str, **constraints: Any) -> Any:
    """The type ``Annotated[float, SI(unit, **constraints)]``, built at run time (for
    ``pydantic.create_model`` and the like; in an annotation write the Annotated form, which
    type checkers understand)."""
    return Annotated[float, SI(unit, **constraints)]


def Number(**constraints: Any) -> FieldInfo:
    """The metadata of a plain float field (no unit): finite, never a boolean
    (``max_peak_sensitivity: Annotated[float | None, Number(gt=0)] = None``)."""
    info = Field(allow_inf_nan=False, **constraints)
    info.metadata.append(BeforeValidator(refuse_bool))  # last: it runs first, the JSON schema keeps the bounds
    return info


def Integer(**constraints: Any) -> FieldInfo:
    """The metadata of an int field: strict (no boolean, no string, no float)."""
    info = Field(strict=True, **constraints)
    info.metadata.append(BeforeValidator(refuse_bool))  # last: it runs first, the JSON schema keeps the bounds
    return info


def _min_below_max(unit: str) -> AfterValidator:
    """The check of a [min, max] pair in ``unit`` (limits, ranges): min < max."""

    def ordered(value: tuple[float, float]) -> tuple[float, float]:
        if not value[0] < value[1]:
            raise ValueError(f"must be [min, max] with min < max, got [{value[0]:g}, {value[1]:g}] {unit}")
        return value

    return AfterValidator(ordered)


Positive = dict(gt=0)
Discretization = Literal["tustin", "backward-euler", "zoh"]
DISCRETIZATION_HELP = "how the MCU's difference equations are derived from the continuous controller"
Length = Annotated[float, SI("m", **Positive)]
Current = Annotated[float, SI("A")]
Time = Annotated[float, SI("s", **Positive)]
LengthRange = Annotated[tuple[Length, Length], _min_below_max("m")]
CurrentRange = Annotated[tuple[Current, Current], _min_below_max("A")]


class Section(BaseModel):
    # defer_build: a section's validator is built when it is first used (the sections a config
    # gives as part of the validator of those sections, config._validate, when the first config
    # is validated), not each on its own at import as well
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, defer_build=True)


def model_of(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()):
        found = model_of(arg)
        if found is not None:
            return found
    return None
