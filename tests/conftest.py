"""Shared fixtures: bundled configs and a CLI runner that behaves like the console script."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
PAPER_CONFIG = CONFIGS / "rickwaertz2021.toml"


@pytest.fixture(scope="session")
def paper_design():
    """The design of the paper's actuator (configs/rickwaertz2021.toml)."""
    from levtune.config import load_config
    from levtune.design import design

    return design(load_config(PAPER_CONFIG))


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m levtune ARGS`` in a subprocess (exit codes and stderr as a user sees them)."""
    return subprocess.run([sys.executable, "-m", "levtune", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=120)
