"""A config file's text with some values changed, its comments and layout kept (tomlkit, a
style-preserving TOML library): ``levtune tune -o`` writes the user's own config back."""

from __future__ import annotations

from typing import Any


def with_values(text: str, values: dict[str, float], note: str) -> str:
    """``text`` with each "section.key" of ``values`` set (added to its table where the file
    leaves it out). A changed line keeps its alignment and its comment, which is prefixed with
    ``note`` and the value it replaced as the file wrote it ("tuned, was 1.5e-3; s")."""
    import tomlkit

    document = tomlkit.parse(text)
    for dotted, value in values.items():
        *sections, key = dotted.split(".")
        table: Any = document
        for section in sections:  # nested tables ("actuator.coil.inductance") walked down
            inner = table.get(section)
            if inner is None:
                inner = tomlkit.table()
                table[section] = inner
            table = inner
        item = tomlkit.item(float(value))
        old = table.get(key) if key in table else None
        if old is not None and hasattr(old, "trivia"):
            previous = old.trivia.comment.lstrip("#").strip()
            column = len(old.as_string()) + len(old.trivia.comment_ws)  # where the comment began
            item.comment(f"{note}, was {old.as_string().strip()}" + (f"; {previous}" if previous else ""))
            item.trivia.comment_ws = " " * max(1, column - len(item.as_string()))  # after comment(), which resets it
        else:
            item.comment(f"{note} (the design's value before)")
        table[key] = item
    return tomlkit.dumps(document)
