"""Files: output written atomically (temp file + rename), byte-identical for the same input;
input text read with one error for people."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from importlib import resources
from pathlib import Path
from typing import IO, Any

from levtune.errors import ConfigError

CONFIG_SIZE_LIMIT = 1 << 20
"""Bytes a config may have (1 MiB; the bundled configs have ~3 KiB): a bigger file is refused
before it is parsed, so a huge or endless input costs neither memory nor minutes."""

DATA_SIZE_LIMIT = 64 << 20
"""Bytes a data input may have (trace and fit-inductance CSVs: 64 MiB, ~10^6 rows)."""

UTF8_BOM = "\ufeff"


def _size(limit: int) -> str:
    return f"{limit >> 20} MiB" if limit >= 1 << 20 and not limit % (1 << 20) else f"{limit} bytes"


def read_text(path, limit: int = DATA_SIZE_LIMIT) -> str:
    """The UTF-8 text of the regular file ``path``, at most ``limit`` bytes (a config:
    CONFIG_SIZE_LIMIT; data: DATA_SIZE_LIMIT, the default), with a leading UTF-8 byte-order mark
    dropped and newlines made "\\n" (as text mode reads them). ConfigError naming the file when
    it is missing, not a regular file (a FIFO, /dev/zero, a folder: refused before it is opened,
    and opened non-blocking, so nothing waits for a writer or reads forever), larger than
    ``limit``, unreadable or not UTF-8."""
    name = str(path)
    try:
        status = os.stat(path)
    except FileNotFoundError:
        raise ConfigError("no such file", file=name) from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        raise ConfigError(f"cannot read the file ({getattr(exc, 'strerror', None) or exc})", file=name) from None
    _check_readable(status, limit, name)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise ConfigError(f"cannot read the file ({exc.strerror})", file=name) from None
    try:
        _check_readable(os.fstat(fd), limit, name)  # the file opened is the one checked
        data = _read_at_most(fd, limit + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read the file ({exc.strerror})", file=name) from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise ConfigError(f"is larger than {_size(limit)}, the most levtune reads from such a file", file=name)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"is not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); save it as "
                          "UTF-8", file=name) from None
    text = text.removeprefix(UTF8_BOM)
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text


def _check_readable(status: os.stat_result, limit: int, name: str) -> None:
    if stat.S_ISDIR(status.st_mode):
        raise ConfigError("is a directory; give the path of a file", file=name)
    if not stat.S_ISREG(status.st_mode):
        kind = ("a named pipe (FIFO)" if stat.S_ISFIFO(status.st_mode) else
                "a device" if stat.S_ISCHR(status.st_mode) or stat.S_ISBLK(status.st_mode) else
                "a socket" if stat.S_ISSOCK(status.st_mode) else "not a regular file")
        raise ConfigError(f"is {kind}, not a regular file; levtune reads its input from a regular file",
                          file=name)
    if status.st_size > limit:
        raise ConfigError(f"is larger than {_size(limit)} ({status.st_size} bytes), the most levtune "
                          "reads from such a file", file=name)


def _read_at_most(fd: int, size: int) -> bytes:
    chunks: list[bytes] = []
    left = size
    while left > 0:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            break
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


STDOUT = "-"
"""The output path meaning standard output, for the commands that support it."""

NAME_MAX = 255
"""Bytes per file name when the file system does not say (os.pathconf PC_NAME_MAX)."""

_TEMP_EXTRA = len(".") + len(".") + 8 + len(".tmp")
"""Bytes a temporary file name adds to its prefix (mkstemp: 8 random characters)."""


def shown_path(path: str) -> str:
    """``path`` for a message: long paths abbreviated in the middle."""
    return path if len(path) <= 80 else f"{path[:40]}…{path[-30:]}"


def _name_max(folder: str) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return NAME_MAX


def check_name(path, option: str, *, example: str = "out.txt", file: str | None = None) -> str:
    """The checks of :func:`check_output_path` that need no file system access beyond the name
    limit: ``path`` (str or Path) not empty, no NUL, not naming a directory ('/' at the end, '.',
    '..'), its last part short enough. Returns the path as a string. ConfigError naming
    ``option`` (an option such as ``--output`` or a config key such as ``export.file``; ``file``:
    the config holding that key)."""
    raw = os.fspath(path)
    if not isinstance(raw, str):
        raw = os.fsdecode(raw)

    def refuse(message: str) -> ConfigError:
        if file is not None:  # a config key: the file is the config, the message names the path
            return ConfigError(f"{shown_path(raw)!r} {message}", file=file, key=option)
        return ConfigError(message, file=shown_path(raw) or None, key=option)

    if not raw:
        raise refuse(f"is empty; give a file name, e.g. {example}")
    if "\0" in raw:
        raise refuse(f"contains a NUL character; give a file name, e.g. {example}")
    separators = tuple(s for s in (os.sep, os.altsep) if s)
    if raw.endswith(separators):
        raise refuse(f"ends in {raw[-1]!r}, so it names a directory; give a file name, e.g. "
                     f"{raw}{example}")
    folder, name = os.path.split(raw)
    if name in (".", ".."):
        raise refuse(f"is a directory; give a file name inside it, e.g. {os.path.join(raw, example)}")
    limit = _name_max(folder or ".")
    size = len(os.fsencode(name))
    if size > limit:
        raise refuse(f"has a file name of {size} bytes; this file system allows at most {limit} bytes "
                     f"per name: choose a shorter one, e.g. {os.path.join(folder, example)}")
    return raw


def check_output_path(path, option: str, *, example: str = "out.txt", file: str | None = None,
                      stdout: bool = False, inputs=()) -> Path:
    """``path`` (str or Path, as given) checked as a file to write, before anything is computed
    or written: not empty, not a directory (an existing one, or a path ending in '/'), in an
    existing writable folder, a name the file system allows (PC_NAME_MAX, else 255 bytes), and
    either new or an existing regular file. ``stdout``: '-' is accepted (standard output).
    ConfigError naming ``option`` (``--output``, or a config key with ``file`` the config) and
    what would be valid; the path back as a Path.

    Check a path as a string: ``Path("out/")`` and ``Path("")`` have already lost what is wrong.
    ``inputs``: the files the command reads; the output must not be one of them."""
    raw = check_name(path, option, example=example, file=file)
    if stdout and raw == STDOUT:
        return Path(raw)
    _not_an_input(raw, option, inputs, file)

    def refuse(message: str) -> ConfigError:
        if file is not None:
            return ConfigError(f"{shown_path(raw)!r} {message}", file=file, key=option)
        return ConfigError(message, file=shown_path(raw), key=option)

    folder = os.path.dirname(raw)
    try:
        status = os.stat(folder or ".")
    except FileNotFoundError:
        raise refuse(f"is in a folder that does not exist ({shown_path(folder)}); create the folder "
                     "first or give a path in an existing one") from None
    except NotADirectoryError:
        raise refuse("is not in a folder: part of the path is a file; give a path in an existing "
                     "folder") from None
    except OSError as exc:
        raise refuse(f"cannot be written ({exc.strerror})") from None
    if not stat.S_ISDIR(status.st_mode):
        raise refuse(f"is not in a folder ({shown_path(folder)} is a file); give a path in an existing folder")
    if not os.access(folder or ".", os.W_OK | os.X_OK):
        raise refuse(f"is in a folder this user cannot write ({shown_path(folder or '.')}); choose another")
    try:
        status = os.stat(raw)
    except FileNotFoundError:  # a new file (or a dangling symbolic link, replaced by the file)
        return Path(raw)
    except OSError as exc:
        raise refuse(f"cannot be written ({exc.strerror})") from None
    if stat.S_ISDIR(status.st_mode):
        raise refuse(f"is a directory; give a file name inside it, e.g. {os.path.join(raw, example)}")
    if not stat.S_ISREG(status.st_mode):
        raise refuse("exists and is not a regular file (a device, pipe or socket); give the name of a "
                     f"new or regular file, e.g. {os.path.join(folder, example)}")
    return Path(raw)


def _same_file(a, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.normcase(os.path.abspath(a)) == os.path.normcase(os.path.abspath(b))


def _not_an_input(raw: str, option: str, inputs, file: str | None) -> None:
    """ConfigError when the output ``raw`` is one of the files the command reads."""
    for source in inputs:
        if _same_file(raw, source):
            raise ConfigError("is the input file this command reads; give the output another name, so that "
                              "the input stays as it is", file=file or shown_path(raw), key=option)


def check_outputs(*targets, inputs=()) -> list[Path | None]:
    """:func:`check_output_path` of each ``(path, option, example)`` (path None: not asked for),
    all before any is written, no two naming the same file and none an input."""
    checked: list[Path | None] = []
    seen: dict[str, str] = {}
    for path, option, example in targets:
        if path is None:
            checked.append(None)
            continue
        out = check_output_path(path, option, example=example, inputs=inputs)
        key = os.path.normcase(os.path.abspath(out))
        if key in seen:
            raise ConfigError(f"names the same file as {seen[key]}; give each output its own file",
                              file=str(out), key=option)
        seen[key] = option
        checked.append(out)
    return checked


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename, so a
    reader never sees a partial file and a failure leaves the old file untouched."""
    with open_atomic(path) as handle:
        handle.write(text)


_BATCH: ContextVar[list[tuple[str, Path]] | None] = ContextVar("levtune_output_batch", default=None)


@contextmanager
def all_or_none() -> Iterator[None]:
    """Every :func:`open_atomic` inside is one output of a run: its temporary file is renamed
    only when the whole block succeeds, so a failed run leaves no output (old files keep their
    content). Should a rename itself fail at the end, the files this run created are removed
    again (a file that existed is never deleted). Nested blocks join the outer one."""
    if _BATCH.get() is not None:
        yield
        return
    pending: list[tuple[str, Path]] = []
    token = _BATCH.set(pending)
    try:
        yield
    except BaseException:
        for tmp, _ in pending:
            Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        _BATCH.reset(token)
    created: list[Path] = []
    for done, (tmp, path) in enumerate(pending):
        existed = os.path.lexists(path)
        try:
            os.replace(tmp, path)
        except OSError as exc:
            for later, _ in pending[done:]:
                Path(later).unlink(missing_ok=True)
            for new in created:
                new.unlink(missing_ok=True)
            raise ConfigError(f"cannot write the file ({exc.strerror or exc})", file=str(path)) from None
        if not existed:
            created.append(path)


def _temp_prefix(name: str, folder: str) -> str:
    """``.name.`` with the name shortened so that the temporary file's name fits the limit."""
    budget = max(_name_max(folder) - _TEMP_EXTRA, 1)
    encoded = os.fsencode(name)
    if len(encoded) > budget:
        name = os.fsdecode(encoded[:budget].decode("utf-8", errors="ignore").encode("utf-8"))
    return f".{name}."


def _file_mode(path: Path) -> int:
    """The permissions of a file written at ``path``: those of the file it replaces, else what
    open() would give a new file (0666 less the umask), not mkstemp's private 0600."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


@contextmanager
def open_atomic(path: Path, binary: bool = False) -> Iterator[IO[Any]]:
    """A file handle for ``path`` written like :func:`write_atomic` (temp file + rename on
    success), for output that is streamed in pieces (large CSV/JSON tables, images). Inside
    :func:`all_or_none` the rename waits for the end of the block. Any OSError (creating,
    writing or renaming the file) becomes a ConfigError naming the file."""
    path = Path(path)
    directory = str(path.parent) if str(path.parent) else "."
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=_temp_prefix(path.name, directory), suffix=".tmp")
    except OSError as exc:
        raise ConfigError(f"cannot write here ({exc.strerror or exc})", file=str(path)) from None
    batch = _BATCH.get()
    try:
        os.chmod(tmp, _file_mode(path))
        handle: IO[Any]
        if binary:
            handle = os.fdopen(fd, "wb")
        else:
            handle = os.fdopen(fd, "w", encoding="utf-8", newline="\n")
        try:
            with handle:
                yield handle
            if batch is None:
                os.replace(tmp, path)
        except OSError as exc:
            raise ConfigError(f"cannot write the file ({exc.strerror or exc})", file=str(path)) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if batch is not None:
        batch.append((tmp, path))


def write_new(path: Path, text: str) -> None:
    """Write a file that must not exist yet (atomic, refuses to overwrite)."""
    if os.path.lexists(path):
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
