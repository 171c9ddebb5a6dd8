"""The config described for people and editors: JSON Schema and the Markdown key reference."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from levtune.config import Config
from levtune.config.fields import model_of


def json_schema() -> dict:
    """JSON Schema of the config (for editors such as Even Better TOML)."""
    schema = Config.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "levtune actuator config"
    return schema


def reference_markdown() -> str:
    """The config reference (every key, its unit, default and meaning) as Markdown tables,
    one per section, from the models' own field descriptions (docs/config-reference.md embeds it)."""
    lines: list[str] = []
    _reference_section(Config, "", lines)
    return "\n".join(lines).rstrip() + "\n"


def _reference_section(model: type[BaseModel], prefix: str, lines: list[str]) -> None:
    rows, subsections = [], []
    for name, field in model.model_fields.items():
        sub = model_of(field.annotation)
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


def _unit_of(field: FieldInfo) -> str | None:
    """The SI unit an SI() field declares, looking through Optional and tuple types."""
    extra = field.json_schema_extra if isinstance(field.json_schema_extra, dict) else {}
    unit = extra.get("unit")  # the unit string SI() puts there
    if isinstance(unit, str):
        return unit
    stack = [field.annotation]
    while stack:
        annotation = stack.pop()
        for meta in getattr(annotation, "__metadata__", ()):
            meta_extra = getattr(meta, "json_schema_extra", None)
            if isinstance(meta_extra, dict) and "unit" in meta_extra:
                return meta_extra["unit"]
        stack.extend(getattr(annotation, "__args__", ()))
    return None


def _default_text(value: Any) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, BaseModel):
        return "{}"
    return f"{value:g}" if isinstance(value, float) else str(value)
