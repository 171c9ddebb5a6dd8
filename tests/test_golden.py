"""The bundled configs' outputs are the committed golden files (tests/golden_outputs.py):
tables and headers byte for byte; design --json may only add keys."""

from __future__ import annotations

import json

import pytest
from golden_outputs import GOLDEN, ROOT, configs, outputs


def _contains(golden, actual, path="$"):
    """Every key and value of ``golden`` is in ``actual`` (added keys allowed)."""
    if isinstance(golden, dict):
        assert isinstance(actual, dict), path
        for key, value in golden.items():
            assert key in actual, f"{path}.{key} missing"
            _contains(value, actual[key], f"{path}.{key}")
    elif isinstance(golden, list):
        assert isinstance(actual, list) and len(actual) == len(golden), path
        for i, (g, a) in enumerate(zip(golden, actual)):
            _contains(g, a, f"{path}[{i}]")
    else:
        assert golden == actual, f"{path}: {golden!r} != {actual!r}"


@pytest.mark.parametrize("config", configs(), ids=lambda p: p.stem)
def test_outputs_match_golden(config, monkeypatch):
    monkeypatch.chdir(ROOT)
    folder = GOLDEN / config.stem
    produced = outputs(config.relative_to(ROOT))
    assert sorted(p.name for p in folder.iterdir()) == sorted(produced)
    for name, text in produced.items():
        expected = (folder / name).read_text(encoding="utf-8")
        if name.endswith(".json"):
            _contains(json.loads(expected), json.loads(text), name)
        else:
            assert text == expected, f"{config.stem}/{name} differs from the golden file"


def test_golden_files_are_not_empty():
    for config in configs():
        for path in (GOLDEN / config.stem).iterdir():
            if not path.name.endswith(".stderr.txt"):
                assert path.stat().st_size > 100, path
