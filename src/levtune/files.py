"""Files: output written atomically (temp file + rename), byte-identical for the same input;
input text read with one error for people."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import IO, Any

from levtune.errors import ConfigError


def read_text(path) -> str:
    """The UTF-8 text of ``path``; ConfigError naming the file when it is missing or unreadable."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("no such file", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the file ({exc})", file=str(path)) from None


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename, so a
    reader never sees a partial file and a failure leaves the old file untouched."""
    with open_atomic(path) as handle:
        handle.write(text)


@contextmanager
def open_atomic(path: Path, binary: bool = False) -> Iterator[IO[Any]]:
    """A file handle for ``path`` written like :func:`write_atomic` (temp file + rename on
    success), for output that is streamed in pieces (large CSV/JSON tables, images)."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise ConfigError(f"cannot write here ({exc.strerror})", file=str(path)) from None
    try:
        handle: IO[Any]
        if binary:
            handle = os.fdopen(fd, "wb")
        else:
            handle = os.fdopen(fd, "w", encoding="utf-8", newline="\n")
        with handle:
            yield handle
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_new(path: Path, text: str) -> None:
    """Write a file that must not exist yet (atomic, refuses to overwrite)."""
    if Path(path).exists():
        raise ConfigError("file exists; refusing to overwrite", file=str(path))
    write_atomic(path, text)


def write_toml(path: Path, data: dict, header: str = "") -> None:
    """Write a JSON-like dict as TOML (tomli-w); None values are left out (TOML has no null)."""
    import tomli_w

    text = tomli_w.dumps(_drop_none(data), multiline_strings=False)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + "\n" + text
    write_atomic(path, text)


def _drop_none(value):
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) if v is not None else float("nan") for v in value]
    return value


def starter_config() -> str:
    """The commented starter config written by ``levtune init`` (the paper's actuator)."""
    return resources.files("levtune").joinpath("starter.toml").read_text(encoding="utf-8")
