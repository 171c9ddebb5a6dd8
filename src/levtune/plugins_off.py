"""pydantic's plugin lookup without importlib.metadata, for a process whose plugins are all off.

pydantic imports ``pydantic.plugin._loader`` when it builds its first validator (typer's parameter
adapters, then the config models). That module imports importlib.metadata at the top (and with it
email, zipfile, csv, socket...: 15-30 ms of every run) only to scan the distributions' entry points,
which ``get_plugins()`` skips when PYDANTIC_DISABLE_PLUGINS is ``__all__``, ``1`` or ``true``
(pydantic's documented switch). The console script sets that switch (``cli.main``) and then calls
``install()``, after which that import gives a stand-in for the loader:

- its ``get_plugins()`` returns no plugins while the switch is off (read at every call, as pydantic
  does) on pydantic 2, the versions whose loader reads the switch so;
- anything else (the switch on or naming single plugins, arguments, another major version, any
  other name of the module) goes to the real loader, imported then in the stand-in's place.

So a pydantic that renames or changes its loader gets its own code; the stand-in only saves the
import where the answer is already known to be "no plugins".
"""

from __future__ import annotations

import importlib
import os
import sys
import types
from importlib.machinery import ModuleSpec
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from importlib.abc import Loader

LOADER = "pydantic.plugin._loader"
SWITCH = "PYDANTIC_DISABLE_PLUGINS"
ALL_OFF = ("__all__", "1", "true")
"""The switch's values for which pydantic's get_plugins returns no plugins without a scan."""


def _all_off() -> bool:
    return os.environ.get(SWITCH) in ALL_OFF


def _known_pydantic() -> bool:
    """A pydantic whose loader answers "no plugins" for ALL_OFF (2.x; read from pydantic.version,
    which pydantic has imported by the time it builds a validator)."""
    version = getattr(sys.modules.get("pydantic.version"), "VERSION", None)
    return isinstance(version, str) and version.split(".")[0] == "2"


class _Loader(types.ModuleType):
    """The stand-in (see the module docstring)."""

    def get_plugins(self, *args: Any, **kwargs: Any) -> Any:
        if not args and not kwargs and _all_off() and _known_pydantic():
            return ()
        return real_loader().get_plugins(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):  # the import system's probes (__path__, ...): a plain module's answer
            raise AttributeError(name)
        return getattr(real_loader(), name)


class _Finder:
    """Finds the stand-in in place of pydantic's loader (a meta path finder, so the import goes as
    any other: the parent package first, the stand-in set on it) while every plugin is off."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> ModuleSpec | None:
        return ModuleSpec(LOADER, cast("Loader", self)) if name == LOADER and _all_off() else None

    def create_module(self, spec: ModuleSpec) -> types.ModuleType:
        return _Loader(LOADER, __doc__)

    def exec_module(self, module: types.ModuleType) -> None:
        pass


_FINDER = _Finder()


def install() -> bool:
    """Let the stand-in be imported in place of pydantic's loader when every plugin is off and
    pydantic has not imported its loader yet; True when it did."""
    if LOADER in sys.modules or not _all_off():
        return False
    if _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)
    return True


def real_loader() -> types.ModuleType:
    """pydantic's own loader module, imported in place of the stand-in from now on."""
    if _FINDER in sys.meta_path:
        sys.meta_path.remove(_FINDER)
    if isinstance(sys.modules.get(LOADER), _Loader):
        del sys.modules[LOADER]
    return importlib.import_module(LOADER)
