"""pydantic's validation errors as levtune's ConfigError: every problem (up to MAX_PROBLEMS) with
its dotted key and what would be valid; a missing section with the keys it needs; a number out
of a key's range with the unit it was likely meant in ("2 mm" for ``gap = 2``)."""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable
from typing import Any, get_args

import annotated_types
from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo
from pydantic_core import ErrorDetails

from levtune.config.echo import shown
from levtune.config.fields import MAGNITUDE, KeyedValueError, model_of
from levtune.errors import ConfigError

MAX_PROBLEMS = 10
KEY_LIST_BUDGET = 280
"""Most characters of the valid keys an unknown key's message lists: a table with more keys
(the [requirements] table) lists those that fit and says how many more, so that the message
stays one readable line; ``levtune schema`` lists every key."""
"""Most problems one error lists (each on its own line); beyond, a count."""

_BOUNDS = ("greater_than", "greater_than_equal", "less_than", "less_than_equal")


def several(problems: list[tuple[str, str]], file: str | None) -> ConfigError:
    """One ConfigError for ``problems`` (key, message), in order, at most MAX_PROBLEMS listed."""
    (key, message), *more = problems
    return ConfigError(message, file=file, key=key, more=more[:MAX_PROBLEMS - 1],
                       unlisted=max(0, len(problems) - MAX_PROBLEMS))


def translate(exc: ValidationError, file: str, model: type[BaseModel]) -> ConfigError:
    """The ConfigError of ``exc``, raised by validating a ``model`` read from ``file``: one
    problem per key (pydantic reports a value once per member of a union), unknown keys first
    (a typo usually explains a "missing" key, which is then left out)."""
    errors = exc.errors(include_url=False)
    errors.sort(key=lambda e: e["type"] != "extra_forbidden")
    problems: dict[str, str] = {}
    explained: set[tuple[str, ...]] = set()  # missing keys that an unknown key's hint names
    listed: set[tuple[str, ...]] = set()  # tables whose valid keys a message lists already
    for error in errors:
        loc = tuple(str(part) for part in error["loc"])
        ctx_error = error.get("ctx", {}).get("error")
        if error["type"] == "value_error" and isinstance(ctx_error, KeyedValueError):
            loc += tuple(ctx_error.key.split("."))  # a section's check that knows the key at fault
        if error["type"] == "missing" and loc in explained:
            continue
        key = ".".join(_shown_key(part) for part in loc)
        if key in problems:
            continue
        problems[key] = _message(error, loc, model, explained, listed)
    return several(list(problems.items()), file)


def _message(error: ErrorDetails, loc: tuple[str, ...], model: type[BaseModel],
             explained: set[tuple[str, ...]], listed: set[tuple[str, ...]]) -> str:
    kind = error["type"]
    if kind == "extra_forbidden":
        table = loc[:-1]
        known = _field_names(model, table)
        home = _home(model, table, loc[-1])  # an exact key of a table below before a close name here
        close = [] if home is not None else difflib.get_close_matches(loc[-1][:100], known, n=1)
        if home is not None:
            explained.add(home)
            hint = (f"; {loc[-1]} is a key of [{'.'.join(home[:-1])}]: is that table's header "
                    "missing or misplaced?")
        elif close:
            explained.add((*table, close[0]))
            hint = f"; did you mean {close[0]!r}?"
        else:
            hint = ""
        if table in listed:
            return f"unknown key{hint}"
        listed.add(table)
        return f"unknown key{hint} Valid keys here: {key_list(known)}"
    if kind == "missing":
        section = _section_at(model, loc)
        if section is not None:
            return f"required section [{'.'.join(loc)}] is missing: it needs {needs(section, '.'.join(loc))}"
        return "required key is missing"
    if kind == "bool_for_number":
        return f"{_leaf(loc)} = {shown(error.get('input'))}: {error['msg']}"
    if kind == "literal_error":
        msg = error["msg"]
        return f"invalid value {shown(error.get('input'))}; {msg[:1].lower()}{msg[1:]}"
    message = error["msg"].removeprefix("Value error, ")
    value = error.get("input")
    if not isinstance(value, dict) and kind != "value_error":
        message = f"invalid value {shown(value)}: {message}"
    if kind in _BOUNDS and isinstance(value, (int, float)) and not isinstance(value, bool):
        message += _bound_hint(model, loc, float(value))
    return message


def needs(section: type[BaseModel], path: str) -> str:
    """What a section must contain, for a message: "name, model, mass, gap, gap_range and
    [actuator.coil]" (required keys and sections, and the section's ONE_OF choices)."""
    parts = []
    for name, field in section.model_fields.items():
        if field.is_required():
            parts.append(f"[{path}.{name}]" if model_of(field.annotation) is not None else name)
    parts += [" or ".join(choice) for choice in getattr(section, "ONE_OF", ())]
    if not parts:
        return "nothing (every key has a default)"
    return parts[0] if len(parts) == 1 else f"{', '.join(parts[:-1])} and {parts[-1]}"


def _home(model: type[BaseModel], table: tuple[str, ...], name: str) -> tuple[str, ...] | None:
    """The key path of ``name`` in a section directly below ``table`` that has such a key (the
    keys of [actuator] found at the top level: its header is missing), else None."""
    for section, field in _fields(model, table).items():
        sub = model_of(field.annotation)
        if sub is not None and name in sub.model_fields:
            return (*table, section, name)
    return None


def _fields(model: type[BaseModel], loc: tuple[str, ...]) -> dict[str, FieldInfo]:
    """The fields of the (sub)model found by following ``loc`` from ``model`` ({} if none)."""
    for part in loc:
        field = model.model_fields.get(part)
        sub = None if field is None else model_of(field.annotation)
        if sub is None:
            return {}
        model = sub
    return dict(model.model_fields)


def _section_at(model: type[BaseModel], loc: tuple[str, ...]) -> type[BaseModel] | None:
    """The section model at ``loc`` (None if ``loc`` is a plain key)."""
    field = _field_at(model, loc)
    return None if field is None else model_of(field.annotation)


def _field_at(model: type[BaseModel], loc: tuple[str, ...]) -> FieldInfo | None:
    field = None
    for n, part in enumerate(loc):
        field = model.model_fields.get(part)
        if field is None:
            return None
        if n < len(loc) - 1:
            sub = model_of(field.annotation)
            if sub is None:
                return None
            model = sub
    return field


def _constraints(field: FieldInfo) -> tuple[str | None, list[Any]]:
    """(unit, bounds) of a field: the unit of its SI() metadata, its annotated_types bounds,
    wherever they sit (on the field, or in an Annotated member of ``X | None``)."""
    unit = None
    bounds: list[Any] = []

    def visit(info: Any) -> None:
        nonlocal unit
        extra = getattr(info, "json_schema_extra", None)
        if isinstance(extra, dict) and isinstance(extra.get("unit"), str):
            unit = extra["unit"]
        for item in getattr(info, "metadata", ()):
            if isinstance(item, (annotated_types.Gt, annotated_types.Ge, annotated_types.Lt, annotated_types.Le)):
                bounds.append(item)
            elif isinstance(item, FieldInfo):
                visit(item)

    def walk(annotation: Any) -> None:
        for item in getattr(annotation, "__metadata__", ()):
            if isinstance(item, FieldInfo):
                visit(item)
        for arg in get_args(annotation):
            walk(arg)

    visit(field)
    walk(field.annotation)
    return unit, bounds


def _within(bounds: list[Any], value: float) -> bool:
    """Whether ``value`` meets every bound and lies within MAGNITUDE (config.fields)."""
    low, high = MAGNITUDE
    positive = any(isinstance(b, annotated_types.Gt) and b.gt == 0 or isinstance(b, annotated_types.Ge)
                   and float(b.ge) > 0 for b in bounds)  # type: ignore[arg-type]  # as fields.check_magnitude
    if not abs(value) <= high or (positive and 0 < abs(value) < low):
        return False
    checks = {annotated_types.Gt: lambda b: value > b.gt, annotated_types.Ge: lambda b: value >= b.ge,
              annotated_types.Lt: lambda b: value < b.lt, annotated_types.Le: lambda b: value <= b.le}
    return all(checks[type(bound)](bound) for bound in bounds)


def _bound_hint(model: type[BaseModel], loc: tuple[str, ...], value: float) -> str:
    """"; if you meant 50 ms or 50 us, write sample_time = "50 ms" or "50 us"" when the number,
    out of its key's range, lies within it in a prefixed unit (PREFIXED)."""
    field = _field_at(model, loc)
    if field is None:
        return ""
    unit, bounds = _constraints(field)
    if unit is None:
        return ""
    return meant_hint(_leaf(loc), value, unit, lambda v: _within(bounds, v))


def meant_hint(key: str, value: float, unit: str, valid: Callable[[float], bool]) -> str:
    """"; if you meant 2 mm, write gap = "2 mm"" for the leaf key ``key`` when ``value`` (in
    ``unit``, SI) is not ``valid`` but is in a prefixed unit (meant_units)."""
    texts = meant_units(value, unit, valid)
    if not texts:
        return ""
    return (f"; if you meant {' or '.join(texts)}, write {key} = "
            + " or ".join(f'"{text}"' for text in texts))


# Prefixed units ------------------------------------------------------------------------------

PREFIXED = {
    "m": ("mm", "um"), "s": ("ms", "us"), "kg": ("g", "mg"), "H": ("mH", "uH"), "A": ("mA",),
    "V": ("mV",), "ohm": ("mohm",), "m^2": ("mm^2",), "Hz": ("kHz", "MHz"), "m/s": ("mm/s",),
    "T": ("mT",), "N": ("mN",),
}
"""The units a number is often meant in, by the SI unit the config reads it in: a gap written in
mm, a mass in g, a time in ms or us, an inductance in mH or uH, a frequency in kHz or MHz."""


def meant_units(value: float, unit: str, valid: Callable[[float], bool]) -> list[str]:
    """The values ("2 mm") that ``value``, read in ``unit`` (e.g. 2 m) and not ``valid``, would be
    as the same number in a unit of PREFIXED, where that is ``valid`` (of its SI value): the
    number was likely meant in it. Empty when ``value`` is valid or no such unit makes it so."""
    from levtune.config.units import to_si

    if valid(value):
        return []
    out = []
    for prefixed in PREFIXED.get(unit, ()):
        text = f"{value:g} {prefixed}"
        try:
            scaled = to_si(text, unit)
        except ValueError:
            continue
        if valid(scaled):
            out.append(text)
    return out


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]{1,80}")


def _shown_key(part: str) -> str:
    """A part of a dotted key as a message shows it: bare, else quoted and cut (TOML allows any
    quoted key: 1 MB of it, or a newline, would not make one line)."""
    return part if _BARE_KEY.fullmatch(part) else shown(part, 40)


def _leaf(loc: tuple[str, ...]) -> str:
    """The key as written in its table: ``turns``, or ``gammas[0]`` for an array element."""
    indexes = ""
    while loc and loc[-1].isdigit():
        indexes = f"[{loc[-1]}]{indexes}"
        loc = loc[:-1]
    return (_shown_key(loc[-1]) if loc else "") + indexes


def _field_names(model: type[BaseModel], loc: tuple[str, ...]) -> list[str]:
    """Field names of the (sub)model found by following ``loc`` from ``model``."""
    return list(_fields(model, loc))


def key_list(known) -> str:
    """The keys ``known`` comma-separated, at most KEY_LIST_BUDGET characters of them and then
    how many are left out."""
    shown: list[str] = []
    for i, name in enumerate(known):
        if len(", ".join([*shown, name])) > KEY_LIST_BUDGET:
            return ", ".join(shown) + f" and {len(known) - i} more (levtune schema lists them all)"
        shown.append(name)
    return ", ".join(shown)
