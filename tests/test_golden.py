"""The bundled configs' outputs are the committed golden files (tests/golden_outputs.py):
tables and headers byte for byte; design --json may only add keys, and its numbers compare at
a relative tolerance (the last digits of a computed value depend on the SIMD kernels NumPy
picks for the CPU: 122.1199268389747 on one machine is 122.11992683897468 on another)."""

from __future__ import annotations

import json

import pytest
from golden_outputs import GOLDEN, ROOT, configs, json_mismatch, outputs

pytestmark = pytest.mark.numeric


ENVELOPE_DEFAULT_OUTPUTS = ("design.txt", "design.stderr.txt", "design.json", "stm32.h")
"""The outputs of a config with an [envelope] compared in the default run: export-header gates on
the whole envelope (its Monte Carlo units too) for every header, so the other targets and
fixed-point variants, whose code the other configs' golden headers run, are compared under the
slow marker."""


def _has_envelope(config) -> bool:
    return "\n[envelope]" in config.read_text(encoding="utf-8")


def _compare(config, only=None) -> None:
    folder = GOLDEN / config.stem
    produced = outputs(config.relative_to(ROOT), only)
    expected_names = sorted(p.name for p in folder.iterdir() if only is None or p.name in only)
    assert expected_names == sorted(produced)
    for name, text in produced.items():
        expected = (folder / name).read_text(encoding="utf-8")
        if name.endswith(".json"):
            mismatch = json_mismatch(json.loads(expected), json.loads(text))
            assert mismatch is None, f"{config.stem}/{name} {mismatch}"
        else:
            assert text == expected, f"{config.stem}/{name} differs from the golden file"


@pytest.mark.parametrize("config", configs(), ids=lambda p: p.stem)
def test_outputs_match_golden(config, monkeypatch):
    monkeypatch.chdir(ROOT)
    _compare(config, ENVELOPE_DEFAULT_OUTPUTS if _has_envelope(config) else None)


@pytest.mark.slow
@pytest.mark.parametrize("config", [c for c in configs() if _has_envelope(c)], ids=lambda p: p.stem)
def test_every_header_of_an_envelope_config_matches_golden(config, monkeypatch):
    monkeypatch.chdir(ROOT)
    folder = GOLDEN / config.stem
    _compare(config, [p.name for p in folder.iterdir() if p.name not in ENVELOPE_DEFAULT_OUTPUTS])


def test_golden_files_are_not_empty():
    for config in configs():
        for path in (GOLDEN / config.stem).iterdir():
            if not path.name.endswith(".stderr.txt"):
                assert path.stat().st_size > 100, path


def test_json_mismatch_allows_the_last_digits_and_nothing_more():
    golden = {"kind": "paper-cascade", "stable": True, "samples": 3, "pm": 122.11992683897468,
              "poles": [[-32.830869622867205, 78.15271015772863], [-47.5, 0.0]], "note": None}
    same = json.loads(json.dumps(golden))
    same["pm"], same["poles"][0][0], same["poles"][1][1] = 122.1199268389747, -32.83086962286647, 1e-15
    same["added"] = "keys the golden file does not have"
    assert json_mismatch(golden, same) is None
    changes = {  # a change, and the path reported
        ("pm",): (122.11992683897468 * (1 + 3e-9), "$.pm:"),
        ("poles", 1, 1): (2e-12, "$.poles[1][1]:"),
        ("poles", 0): ([-32.830869622867205], "$.poles[0]: 2 elements"),
        ("kind",): ("cdm-cascade", "$.kind:"),
        ("stable",): (1, "$.stable:"),
        ("samples",): (4, "$.samples:"),
        ("note",): (0.0, "$.note:"),
    }
    for keys, (value, where) in changes.items():
        changed = json.loads(json.dumps(golden))
        node = changed
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value
        found = json_mismatch(golden, changed)
        assert found is not None and found.startswith(where), (keys, found)
    missing = {k: v for k, v in golden.items() if k != "stable"}
    assert json_mismatch(golden, missing) == "$.stable: missing"


def test_a_peak_location_compares_at_its_own_tolerance():
    """Where a maximum lies is defined to about sqrt(eps): 2e-7 apart is the same peak frequency,
    2e-6 apart is not; the peak's value keeps the 1e-9 rule."""
    golden = {"closed_loop": {"disk_margin_freq": 101.8183051663962, "peak_sensitivity": 3.068}}
    near = {"closed_loop": {"disk_margin_freq": 101.8183051663962 * (1 + 2e-7), "peak_sensitivity": 3.068}}
    far = {"closed_loop": {"disk_margin_freq": 101.8183051663962 * (1 + 2e-6), "peak_sensitivity": 3.068}}
    value = {"closed_loop": {"disk_margin_freq": 101.8183051663962, "peak_sensitivity": 3.068 * (1 + 2e-7)}}
    assert json_mismatch(golden, near) is None
    assert json_mismatch(golden, far).startswith("$.closed_loop.disk_margin_freq:")
    assert json_mismatch(golden, value).startswith("$.closed_loop.peak_sensitivity:")
