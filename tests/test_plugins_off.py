"""levtune.plugins_off: the stand-in for pydantic's plugin loader answers "no plugins" only where
pydantic's own loader would (every plugin off, pydantic 2) and hands everything else to the real
loader. Each case runs in a fresh interpreter: the stand-in lives in sys.modules."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import PAPER_CONFIG


def _probe(code: str, switch: str | None = "__all__") -> str:
    env = {k: v for k, v in os.environ.items() if k != "PYDANTIC_DISABLE_PLUGINS"}
    if switch is not None:
        env["PYDANTIC_DISABLE_PLUGINS"] = switch
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


_SETUP = ("import sys, types\n"
          "from levtune import plugins_off\n"
          "print('INSTALLED', plugins_off.install())\n")
_REAL = "type(sys.modules['pydantic.plugin._loader']) is types.ModuleType"


def test_the_console_script_builds_validators_without_importlib_metadata():
    probe = ("import sys, runpy\n"
             f"sys.argv = ['levtune', 'design', {str(PAPER_CONFIG)!r}]\n"
             "try:\n    runpy.run_module('levtune', run_name='__main__')\n"
             "except SystemExit:\n    pass\n"
             "from levtune import plugins_off\n"
             "print('METADATA', 'importlib.metadata' in sys.modules)\n"
             "print('STANDIN', isinstance(sys.modules.get(plugins_off.LOADER), plugins_off._Loader))\n")
    out = _probe(probe, switch=None)
    assert "METADATA False\nSTANDIN True" in out, out


def test_with_every_plugin_off_no_plugins_and_no_import():
    out = _probe(_SETUP + "import pydantic\n"
                 "class M(pydantic.BaseModel):\n    x: int\n"
                 "print(M(x='3').x, 'importlib.metadata' in sys.modules, " + _REAL + ")\n")
    assert "INSTALLED True\n3 False False" in out, out


@pytest.mark.parametrize("switch", [None, "", "logfire", "false"])
def test_not_installed_unless_every_plugin_is_off(switch):
    out = _probe(_SETUP, switch=switch)
    assert "INSTALLED False" in out, out


def test_not_installed_over_an_imported_loader():
    out = _probe("import sys, pydantic.plugin._loader\n" + _SETUP)
    assert "INSTALLED False" in out, out


def test_another_pydantic_major_version_gets_the_real_loader():
    # A pydantic whose loader might read the switch otherwise: its own get_plugins answers.
    out = _probe(_SETUP + "import pydantic.version\n"
                 "pydantic.version.VERSION = '3.0.0'\n"
                 "from pydantic.plugin._loader import get_plugins\n"
                 "print(list(get_plugins()), " + _REAL + ")\n")
    assert "INSTALLED True\n[] True" in out, out


def test_the_switch_turned_on_later_gets_the_real_scan():
    out = _probe(_SETUP + "import os, pydantic.version\n"
                 "from pydantic.plugin._loader import get_plugins\n"
                 "os.environ['PYDANTIC_DISABLE_PLUGINS'] = 'some-plugin'\n"
                 "print(type(get_plugins()).__name__, " + _REAL + ", 'importlib.metadata' in sys.modules)\n")
    assert "INSTALLED True\ndict_values True True" in out, out


def test_arguments_and_other_names_go_to_the_real_loader():
    # A later pydantic may call get_plugins with arguments or import other names from the loader.
    out = _probe(_SETUP + "import pydantic.plugin._loader as loader\n"
                 "print(loader.PYDANTIC_ENTRY_POINT_GROUP, " + _REAL + ")\n")
    assert "INSTALLED True\npydantic True" in out, out
    out = _probe(_SETUP + "import pydantic.version\n"
                 "from pydantic.plugin._loader import get_plugins\n"
                 "try:\n    get_plugins('unexpected')\nexcept TypeError:\n    print('TYPEERROR', " + _REAL + ")\n")
    assert "INSTALLED True\nTYPEERROR True" in out, out
