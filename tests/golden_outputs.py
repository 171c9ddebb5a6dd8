"""Golden outputs of the bundled configs: ``design --json``, the design tables (stdout and
stderr) and every header (all targets, float and q15/q31; a config with [schedule]: its
scheduled header, generic float32), produced in-process by the CLI.

``python tests/golden_outputs.py`` rewrites tests/golden/ from the current code; commit a change
to a golden file together with the change that causes it, and say why. It leaves a design.json
whose numbers match the new ones within the tests' tolerance (``json_mismatch``) as it is, so
the last digits of another CPU's SIMD kernels do not churn the golden files.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Collection
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
GOLDEN = Path(__file__).resolve().parent / "golden"
TARGETS = ("generic", "stm32", "c2000")
FIXED = (None, "q15", "q31")
ENV = {"COLUMNS": "120", "NO_COLOR": "1", "TERM": "dumb"}

REL_TOL = 1e-9
"""Relative tolerance of a design --json number against its golden value."""
PEAK_LOCATION_KEYS = ("peak_sensitivity_freq", "disk_margin_freq")
"""Keys that give where a maximum lies, not its value: a rounding error eps in the value moves the
argmax of a smooth peak by about sqrt(eps / curvature), so these are defined to about 1e-8, not
to the last digits (the paper config's disk-margin frequency moves by 2e-7 when the refinement's
step count changes). They compare at PEAK_LOCATION_TOL."""
PEAK_LOCATION_TOL = 1e-6
"""Relative tolerance of a PEAK_LOCATION_KEYS value against its golden one."""
ABS_FLOOR = 1e-12
"""Absolute floor (in the value's SI unit) for numbers that are 0 in exact arithmetic and come
out as rounding noise, ~1e-15 (a zero-power design's holding current: 8.9e-16 A). The smallest
non-zero golden value is 1.25e-6 (s): for no golden value does the floor allow more than 1e-6
of the value."""


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _tolerance(path: str) -> float:
    """The relative tolerance of the number at JSON ``path``."""
    return PEAK_LOCATION_TOL if path.rsplit(".", 1)[-1] in PEAK_LOCATION_KEYS else REL_TOL


def json_mismatch(golden, actual, path="$") -> str | None:
    """The first place where ``actual`` does not hold ``golden``: its JSON path and both values,
    or None. Dicts: every golden key is in actual (added keys allowed) and holds its value;
    lists: same length, element by element; numbers (not booleans): math.isclose with REL_TOL
    and ABS_FLOOR (two ints exactly, NaN equal to NaN); strings, booleans and null exactly, of
    the same type."""
    if isinstance(golden, dict):
        if not isinstance(actual, dict):
            return f"{path}: an object in the golden file, {type(actual).__name__} produced"
        for key, value in golden.items():
            if key not in actual:
                return f"{path}.{key}: missing"
            found = json_mismatch(value, actual[key], f"{path}.{key}")
            if found:
                return found
        return None
    if isinstance(golden, list):
        if not isinstance(actual, list):
            return f"{path}: a list in the golden file, {type(actual).__name__} produced"
        if len(actual) != len(golden):
            return f"{path}: {len(golden)} elements in the golden file, {len(actual)} produced"
        for i, (g, a) in enumerate(zip(golden, actual)):
            found = json_mismatch(g, a, f"{path}[{i}]")
            if found:
                return found
        return None
    if _is_number(golden) and _is_number(actual):
        if isinstance(golden, int) and isinstance(actual, int):
            same = golden == actual
        elif math.isnan(golden) or math.isnan(actual):
            same = math.isnan(golden) and math.isnan(actual)
        else:
            same = math.isclose(actual, golden, rel_tol=_tolerance(path), abs_tol=ABS_FLOOR)
        return None if same else (f"{path}: {actual!r} produced, golden {golden!r} "
                                  f"(rel_tol {_tolerance(path):g}, abs_tol {ABS_FLOOR:g})")
    if type(golden) is not type(actual) or golden != actual:
        return f"{path}: {actual!r} produced, golden {golden!r}"
    return None


def invoke(*args: str):
    """Run the levtune CLI in-process; (exit code, stdout, stderr)."""
    from typer.testing import CliRunner

    from levtune.cli import app

    result = CliRunner().invoke(app, [str(a) for a in args], env=ENV)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout, result.stderr


def outputs(config: Path, only: Collection[str] | None = None) -> dict[str, str]:
    """Every golden output of one config, by file name (``only``: those names)."""
    out: dict[str, str] = {}

    def wanted(*names: str) -> bool:
        return only is None or any(name in only for name in names)

    if wanted("design.txt", "design.stderr.txt"):
        code, stdout, stderr = invoke("design", config)
        assert code == 0, stderr
        out["design.txt"] = stdout
        out["design.stderr.txt"] = stderr
    if wanted("design.json"):
        code, stdout, stderr = invoke("design", config, "--json")
        assert code == 0, stderr
        out["design.json"] = stdout
    scheduled = "\n[schedule]" in (ROOT / config).read_text(encoding="utf-8")
    for target in TARGETS[:1] if scheduled else TARGETS:  # a schedule's header: the generic target only
        for fixed in FIXED:
            name = f"{target}{'-' + fixed if fixed else ''}.h"
            if not wanted(name):
                continue
            args = ["export-header", config, "--target", target, "-o", "-"]
            if fixed:
                args += ["--fixed", fixed]
            code, stdout, stderr = invoke(*args)
            assert code == 0, stderr
            out[name] = stdout
    return out


def configs() -> list[Path]:
    return sorted(CONFIGS.glob("*.toml"))


def main() -> None:
    for config in configs():
        folder = GOLDEN / config.stem
        folder.mkdir(parents=True, exist_ok=True)
        for name, text in outputs(config.relative_to(ROOT)).items():
            path = folder / name
            if name.endswith(".json") and path.exists():
                old = json.loads(path.read_text(encoding="utf-8"))
                new = json.loads(text)
                if json_mismatch(old, new) is None and json_mismatch(new, old) is None:
                    continue  # the same design within the tolerance: keep the committed digits
            path.write_text(text, encoding="utf-8")
        print(f"wrote {folder.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    import os

    os.chdir(ROOT)
    main()
