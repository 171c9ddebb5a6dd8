"""C kernels built once with the system's C compiler and loaded through ctypes.

ctypes is in the standard library (nothing to install, ~5 ms to import), and a C compiler is on
every development and CI machine. A library is cached under $LEVTUNE_CACHE (default
~/.cache/levtune, else a folder of this user's own in the temporary directory), keyed by a hash
of its source, the flags, the compiler and the CPU, so a later process only loads it. Without a
compiler, or with LEVTUNE_NO_KERNEL=1, :func:`load` gives None and the callers run their numpy
path, which computes the same figures.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterable
from pathlib import Path


def cache_dirs() -> list[Path]:
    """Where libraries are cached: $LEVTUNE_CACHE, else ~/.cache/levtune, then a folder of this
    user's own in the temporary directory (a read-only home)."""
    given = os.environ.get("LEVTUNE_CACHE")
    if given:
        return [Path(given)]
    return [Path(os.path.expanduser("~")) / ".cache" / "levtune",
            Path(tempfile.gettempdir()) / f"levtune-{os.getuid() if hasattr(os, 'getuid') else 'user'}"]


def load(name: str, source: str, flag_choices: Iterable[tuple[str, ...]]):
    """The library ``name`` compiled from ``source``, with the first of ``flag_choices`` the
    compiler accepts (e.g. with OpenMP, then without), loaded; None when it cannot be built."""
    if os.environ.get("LEVTUNE_NO_KERNEL"):
        return None
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return None
    choices = list(flag_choices)
    for folder in cache_dirs():
        for flags in choices:
            lib = _build(name, source, compiler, flags, folder)
            if lib is not None:
                return lib
    return None


def _build(name: str, source: str, compiler: str, flags, folder: Path):
    """The library built from ``source`` with ``flags`` (cached in ``folder``), loaded; None on failure."""
    digest = hashlib.sha256((source + " ".join(flags) + compiler + _cpu()).encode()).hexdigest()[:16]
    path = folder / f"levtune-{name}-{digest}.so"
    if not path.exists():
        try:
            path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=path.parent) as work:
                c_file, so_file = Path(work) / f"{name}.c", Path(work) / f"{name}.so"
                c_file.write_text(source, encoding="utf-8")
                subprocess.run([compiler, *flags, "-o", str(so_file), str(c_file), "-lm"], check=True,
                               capture_output=True, timeout=120)
                os.replace(so_file, path)
        except (OSError, subprocess.SubprocessError):
            return None
    try:
        return ctypes.CDLL(str(path))
    except OSError:
        return None


def _cpu() -> str:
    """What -march=native compiles for: the machine and its CPU flags (a cache shared by machines
    of different CPUs keeps one library each)."""
    import platform

    flags = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as info:
            flags = next((line for line in info if line.startswith(("flags", "Features"))), "")
    except OSError:
        pass
    return platform.machine() + flags


def threads(tasks: int) -> int:
    """Threads for ``tasks`` independent tasks: $LEVTUNE_THREADS, else one per CPU (at most one
    per task)."""
    given = os.environ.get("LEVTUNE_THREADS", "")
    count = int(given) if given.isdigit() and int(given) > 0 else (os.cpu_count() or 1)
    return max(1, min(count, tasks))
