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


MODEL_SECTIONS = ("magnet", "inductance", "c_core")
"""The [actuator.*] sections of the magnetic-circuit models, which [actuator.linearized] replaces."""


def magnet_current(weight: float, k_i: float, bias_current: float) -> float:
    """The magnet's equivalent current i_m [A] of a force quadratic in the total ampere-turns,
    F = c (i + i_m)^2: k_i = dF/di = 2 F / (i + i_m), so at the force balance F = weight [N],
    i_m = 2 weight / k_i - I_0 (thesis Eq. 2.6 with the magnet as a current, ERRATA 001-6)."""
    return 2.0 * weight / k_i - bias_current


def as_linearized(text: str, k_i: float, k_x: float, inductance: float, magnet: float, note: str) -> str:
    """``text`` with its actuator described by its linearised coefficients instead of a magnetic
    circuit: actuator.model = "linearized", an [actuator.linearized] table of k_i [N/A], k_x [N/m],
    L0 [H] and (``magnet`` > 0, an actuator with magnets) magnet_current [A]; the circuit's
    section and actuator.coil.inductance removed, each removed value kept as a comment under the
    new table ("note; was [actuator.magnet] remanence = 0.87")."""
    import tomlkit

    document = tomlkit.parse(text)
    actuator: Any = document["actuator"]
    removed = []
    for section in MODEL_SECTIONS:
        if section in actuator:
            removed += [f"[actuator.{section}] {k} = {v.as_string().strip()}" for k, v in actuator[section].items()]
            del actuator[section]
    coil = actuator.get("coil")
    if coil is not None and "inductance" in coil:
        removed.append(f"[actuator.coil] inductance = {coil['inductance'].as_string().strip()}")
        del coil["inductance"]
    old_model = actuator.get("model")
    actuator["model"] = "linearized"
    actuator["model"].comment(f"{note}, was {old_model.as_string().strip() if old_model is not None else 'unset'}")
    table = tomlkit.table()
    table.add(tomlkit.comment(f"{note}: the coefficients the loop sees, in place of the magnetic circuit"))
    for key, value in (("k_i", k_i), ("k_x", k_x), ("inductance", inductance)):
        table[key] = float(value)
    if magnet > 0:
        table["magnet_current"] = float(magnet)
        table["magnet_current"].comment("A, i_m = 2 m g / k_i - I_0 (config.edit.magnet_current)")
    for line in removed:
        table.add(tomlkit.comment(f"was {line}"))
    table.add(tomlkit.nl())
    actuator["linearized"] = table
    return tomlkit.dumps(document)
