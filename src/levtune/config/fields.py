"""Field types of the config: SI floats that also accept unit strings, and the section base.

pint is imported only when a value actually is a string with a unit (it costs ~0.2 s).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field
from pydantic.fields import FieldInfo


def _unit_parser(unit: str) -> Callable[[Any], Any]:
    def parse(value: Any) -> Any:
        if isinstance(value, str):
            from levtune.config.units import to_si

            return to_si(value, unit)
        return value

    return parse


def SI(unit: str, **constraints: Any) -> FieldInfo:
    """The metadata of a float field in ``unit`` (SI) that also accepts a string with a unit:
    ``pole_area: Annotated[float, SI("m^2", gt=0)]`` (a type checker sees a float).

    It is one ``Field()`` whose metadata starts with the unit parser: pydantic applies a
    FieldInfo's metadata in order, exactly as ``Annotated[float, BeforeValidator(...),
    Field(...)]`` would (the form this replaces, which needed a call in the annotation)."""
    info = Field(allow_inf_nan=False, json_schema_extra={"unit": unit}, **constraints)
    info.metadata.insert(0, BeforeValidator(_unit_parser(unit), json_schema_input_type=float | str))
    return info


def Quantity(unit: str, **constraints: Any) -> Any:
    """The type ``Annotated[float, SI(unit, **constraints)]``, built at run time (for
    ``pydantic.create_model`` and the like; in an annotation write the Annotated form, which
    type checkers understand)."""
    return Annotated[float, SI(unit, **constraints)]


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
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _model_of(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()):
        found = _model_of(arg)
        if found is not None:
            return found
    return None
