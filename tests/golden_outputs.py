"""Golden outputs of the bundled configs: ``design --json``, the design tables (stdout and
stderr) and every header (all targets, float and q15/q31), produced in-process by the CLI.

``python tests/golden_outputs.py`` rewrites tests/golden/ from the current code; commit a change
to a golden file together with the change that causes it, and say why.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
GOLDEN = Path(__file__).resolve().parent / "golden"
TARGETS = ("generic", "stm32", "c2000")
FIXED = (None, "q15", "q31")
ENV = {"COLUMNS": "120", "NO_COLOR": "1", "TERM": "dumb"}


def invoke(*args: str):
    """Run the levtune CLI in-process; (exit code, stdout, stderr)."""
    from typer.testing import CliRunner

    from levtune.cli import app

    result = CliRunner().invoke(app, [str(a) for a in args], env=ENV)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout, result.stderr


def outputs(config: Path) -> dict[str, str]:
    """Every golden output of one config, by file name."""
    out: dict[str, str] = {}
    code, stdout, stderr = invoke("design", config)
    assert code == 0, stderr
    out["design.txt"] = stdout
    out["design.stderr.txt"] = stderr
    code, stdout, stderr = invoke("design", config, "--json")
    assert code == 0, stderr
    out["design.json"] = stdout
    for target in TARGETS:
        for fixed in FIXED:
            args = ["export-header", config, "--target", target, "-o", "-"]
            if fixed:
                args += ["--fixed", fixed]
            code, stdout, stderr = invoke(*args)
            assert code == 0, stderr
            out[f"{target}{'-' + fixed if fixed else ''}.h"] = stdout
    return out


def configs() -> list[Path]:
    return sorted(CONFIGS.glob("*.toml"))


def main() -> None:
    for config in configs():
        folder = GOLDEN / config.stem
        folder.mkdir(parents=True, exist_ok=True)
        for name, text in outputs(config.relative_to(ROOT)).items():
            (folder / name).write_text(text, encoding="utf-8")
        print(f"wrote {folder.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    import os

    os.chdir(ROOT)
    main()
