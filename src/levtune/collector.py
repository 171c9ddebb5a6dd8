"""The cyclic garbage collector in a levtune process (``cli``).

A short command (the help, ``design``, ``export-header``, ``schema``, ``init``) allocates most of its
objects importing pydantic, numpy, rich and levtune, and frees them all when the process ends: the
collector's passes over them while it runs, and the last full pass at exit, find next to nothing
to free (together ~7 % of the instructions of ``levtune design``). So the collector pauses during a
short command (``paused``), and the console script moves every object the collector tracks to its
permanent generation before the interpreter exits (``before_exit``: the exit's collection then
skips them; the objects are still released, atexit handlers still run, the streams are flushed).
Commands that may run long batches (check, sweep-kc, envelope, tune, simulate, trace, fit-inductance)
keep the collector on.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator

SHORT_COMMANDS = frozenset({None, "design", "export-header", "schema", "init"})
"""The commands during which the collector pauses (None: levtune without a command, --help, --version)."""


@contextlib.contextmanager
def paused(command: str | None) -> Iterator[None]:
    """The collector off while ``command`` runs, when it is a short one and the collector is on;
    on again after (also when the command raises)."""
    if command not in SHORT_COMMANDS or not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def before_exit() -> None:
    """Move every tracked object to the collector's permanent generation (``gc.freeze``): the
    process is about to end and free them."""
    gc.freeze()
