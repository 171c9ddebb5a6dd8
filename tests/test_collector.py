"""levtune.collector: the cyclic garbage collector pauses during the short commands only, is on
again after them (also after an error), and the console script freezes the objects before exit."""

from __future__ import annotations

import gc
import subprocess
import sys

import pytest
from conftest import PAPER_CONFIG, run_cli

from levtune import collector


@pytest.mark.parametrize("command, paused", [("design", True), (None, True), ("check", False), ("tune", False)])
def test_paused_during_short_commands_only(command, paused):
    assert gc.isenabled()
    with collector.paused(command):
        assert gc.isenabled() is not paused
    assert gc.isenabled()


def test_on_again_after_an_error_and_left_off_when_it_was_off():
    with pytest.raises(RuntimeError), collector.paused("design"):
        raise RuntimeError
    assert gc.isenabled()
    gc.disable()
    try:
        with collector.paused("design"):
            pass
        assert not gc.isenabled()  # a caller's choice is kept
    finally:
        gc.enable()


def test_cli_run_restores_the_collector():
    seen = []
    result = run_cli("design", PAPER_CONFIG)
    seen.append(gc.isenabled())
    bad = run_cli("design", "missing.toml")
    seen.append(gc.isenabled())
    assert result.returncode == 0 and bad.returncode == 2 and seen == [True, True]


def test_the_console_script_freezes_before_exit():
    probe = ("import atexit, gc, runpy, sys\n"
             "atexit.register(lambda: print('FROZEN', gc.get_freeze_count() > 0, file=sys.stderr))\n"
             "sys.argv = ['levtune', '--help']\n"
             "runpy.run_module('levtune', run_name='__main__')\n")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "FROZEN True" in result.stderr, result.stderr[-500:]
