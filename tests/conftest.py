"""Shared fixtures: bundled configs and a CLI runner that behaves like the console script."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
DOCS = ROOT / "docs"
PAPER_CONFIG = CONFIGS / "rickwaertz2021.toml"


@pytest.fixture(scope="session")
def paper_design():
    """The design of the paper's actuator (configs/rickwaertz2021.toml)."""
    from levtune.config import load_config
    from levtune.pipeline.run import design

    return design(load_config(PAPER_CONFIG))


def docs_page(name: str) -> str:
    """The text of the documentation page ``docs/NAME``."""
    return (DOCS / name).read_text(encoding="utf-8")


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run the levtune CLI on ARGS in-process, as the console script does (``cli.run``: exit code,
    stdout and stderr as a user sees them). A bug that cli.run reports as an internal error
    fails the test. Tests of what a fresh process imports start one of their own
    (``run_cli_subprocess``)."""
    import contextlib
    import traceback

    from click.testing import CliRunner

    from levtune import cli

    argv = [str(a) for a in args]
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        out, err, _ = stack.enter_context(CliRunner().isolation())
        try:
            code = cli.run(argv)
        except Exception:  # what the interpreter prints for an uncaught exception
            traceback.print_exc(file=sys.stderr)
            code = 1
        sys.stdout.flush(), sys.stderr.flush()
        stdout, stderr = out.getvalue().decode(), err.getvalue().decode()
    # cli.run turns a bug into an "internal error" message and exit 2 for users; a test must see
    # it as the failure it is, not as a clean refusal.
    assert "internal error:" not in stderr, stderr
    return subprocess.CompletedProcess(["levtune", *argv], code, stdout, stderr)


def run_cli_subprocess(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m levtune ARGS`` in a fresh subprocess."""
    return subprocess.run([sys.executable, "-m", "levtune", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


def paper_config_data() -> dict:
    """The paper config as a dict (tomllib), for building variants in tests."""
    import tomllib

    return tomllib.loads(PAPER_CONFIG.read_text(encoding="utf-8"))


def config_variant(**changes):
    """A Config from the paper config with dotted-key changes, e.g.
    config_variant(**{"gap_loop.kc": 3.0, "zero_current": None})."""
    return config_variant_of(PAPER_CONFIG, **changes)


def config_variant_of(path, **changes):
    """A Config from the TOML file ``path`` with dotted-key changes (value None removes the key
    or section), as config_variant."""
    import tomllib

    from levtune.config import Config

    data = tomllib.loads(path.read_text(encoding="utf-8"))
    for dotted, value in changes.items():
        *parents, leaf = dotted.split(".")
        node = data
        for part in parents:
            node = node.setdefault(part, {})
        if value is None:
            node.pop(leaf, None)
        else:
            node[leaf] = value
    return Config.model_validate(data)


def without_envelope(text: str) -> str:
    """A config's text without its [envelope] (and [envelope.tolerances]) tables, for tests that
    add an envelope of their own to every bundled config (comments and layout kept)."""
    import tomlkit

    document = tomlkit.parse(text)
    document.pop("envelope", None)
    return tomlkit.dumps(document)
