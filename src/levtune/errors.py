"""The one exception type for user mistakes, and warnings for marginal designs."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


class ConfigError(Exception):
    """A user mistake: bad file, key or value. The CLI prints it in one or two lines, exit 2.

    file: the config path as given; key: dotted key path ("gap_loop.kc"), or "" for the file;
    message: what is wrong and what would be valid.
    """

    def __init__(self, message: str, *, file: str | None = None, key: str = "") -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.key = key

    def with_file(self, file: str) -> "ConfigError":
        """The same error, attributed to ``file`` unless it already names one."""
        return self if self.file else ConfigError(self.message, file=file, key=self.key)

    def __str__(self) -> str:
        where = ": ".join(part for part in (self.file, self.key) if part)
        return f"{where}: {self.message}" if where else self.message


class UnstableDesignError(ConfigError):
    """A valid config whose loop, as the MCU runs it, is unstable. ``levtune design`` refuses it
    like any user mistake (exit 2); ``levtune check`` reports it as the failed stability
    requirement (exit 1)."""

    def with_file(self, file: str) -> "UnstableDesignError":
        return self if self.file else UnstableDesignError(self.message, file=file, key=self.key)


@contextmanager
def in_file(path) -> Iterator[None]:
    """Attribute a ConfigError raised inside the block to the file ``path`` (unless it names a
    file already): the design of a valid config can still find a user mistake, e.g. a loop
    that float64 cannot carry, and the message must say which file it is about."""
    try:
        yield
    except ConfigError as exc:
        raise exc.with_file(str(path)) from None
