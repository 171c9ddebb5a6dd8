"""No module of levtune uses another module's private names (``_name``): what a module shares it
names publicly, so that a private function can change without a search of the whole package.
Read from the source (ast): ``from levtune.x import _name``, and ``alias._name`` where ``alias``
is a levtune module imported under that name."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "levtune"


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def uses_of_private_names(tree: ast.AST) -> list[str]:
    """The other modules' private names the module ``tree`` uses, as ``module.name`` at line N."""
    modules: dict[str, str] = {}  # local alias -> levtune module it stands for
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("levtune"):
                    if alias.asname:
                        modules[alias.asname] = alias.name
                    else:  # ``import levtune.a.b`` binds levtune
                        modules[alias.name.split(".")[0]] = alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("levtune"):
            for alias in node.names:
                if _private(alias.name):
                    found.append(f"{node.module}.{alias.name} at line {node.lineno}")
                else:
                    modules[alias.asname or alias.name] = f"{node.module}.{alias.name}"
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            owner = _dotted(node.value)
            if owner is not None and owner.split(".")[0] in modules:
                root, _, rest = owner.partition(".")
                found.append(f"{'.'.join(filter(None, (modules[root], rest)))}.{node.attr} at line {node.lineno}")
    return found


def _dotted(node: ast.AST) -> str | None:
    """``a.b.c`` of a chain of names and attributes, else None."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        owner = _dotted(node.value)
        return None if owner is None else f"{owner}.{node.attr}"
    return None


def test_no_module_uses_another_s_private_names():
    found = [f"{path.relative_to(SRC)}: {use}" for path in sorted(SRC.rglob("*.py"))
             for use in uses_of_private_names(ast.parse(path.read_text(encoding="utf-8")))]
    assert found == []


def test_the_check_finds_both_forms():
    tree = ast.parse("from levtune.loop.polynomial import _helper\n"
                     "from levtune.loop import polynomial as poly\n"
                     "import levtune.compiled\n"
                     "poly._matrix(3)\nlevtune.compiled._cpu()\nself._own()\n")
    assert uses_of_private_names(tree) == ["levtune.loop.polynomial._helper at line 1",
                                           "levtune.loop.polynomial._matrix at line 4",
                                           "levtune.compiled._cpu at line 5"]
