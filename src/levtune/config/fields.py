"""Field types of the config: SI floats that also accept unit strings, and the section base.

pint is imported only when a value actually is a string with a unit (it costs ~0.2 s).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field


def _unit_parser(unit: str):
    def parse(value: Any) -> Any:
        if isinstance(value, str):
            from levtune.config.units import to_si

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


def Range(item: Any, unit: str) -> Any:
    """A [min, max] pair of ``item`` fields with min < max (limits, ranges)."""

    def ordered(value):
        if not value[0] < value[1]:
            raise ValueError(f"must be [min, max] with min < max, got [{value[0]:g}, {value[1]:g}] {unit}")
        return value

    return Annotated[tuple[item, item], AfterValidator(ordered)]


Positive = dict(gt=0)
Discretization = Literal["tustin", "backward-euler", "zoh"]
DISCRETIZATION_HELP = "how the MCU's difference equations are derived from the continuous controller"
Length = Quantity("m", **Positive)
Current = Quantity("A")
Time = Quantity("s", **Positive)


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
