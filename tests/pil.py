"""Processor-in-the-loop (PIL) harness for generated C controller code.

A test writes a small C driver (``main_c``) that includes the code under
test, feeds it input sequences compiled in as ``static const float``
arrays (see :func:`c_float_array`) and prints one line per step with
:c:func:`pil_emit` from the ``pil_io.h`` header written next to every
build.  The same driver is built for the host (:func:`compile_host`) and
for a Cortex-M7 emulated by QEMU's ``mps2-an500`` machine
(:func:`compile_cortex_m7`), run (:func:`run_host`, :func:`run_qemu`) and
its output parsed into float32 arrays (:func:`parse_float32_lines`) for
bit-exact or tolerance comparison with a numpy float32 reference.

Driver output convention: each non-blank stdout line not starting with
``#`` is one step; it holds whitespace-separated 8-digit hex numbers, the
IEEE-754 bit patterns of float32 values.
"""

from __future__ import annotations

import functools
import re
import shutil
import signal
import subprocess
from pathlib import Path
from typing import Mapping, NoReturn

import numpy as np
import pytest

FIRMWARE_DIR = Path(__file__).resolve().parent / "firmware"
STARTUP_C = FIRMWARE_DIR / "startup.c"
LINKER_SCRIPT = FIRMWARE_DIR / "mps2_an500.ld"

HOST_CC = "gcc"
ARM_CC = "arm-none-eabi-gcc"
QEMU = "qemu-system-arm"
TARGETS = ("host", "cortex-m7")

# -std=c99 already disables FP contraction in GCC; -ffp-contract=off makes
# it explicit so no fused multiply-add can break bit-exactness.
COMMON_CFLAGS = (
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-O2",
    "-ffp-contract=off",
)
ARM_CPU_FLAGS = (
    "-mcpu=cortex-m7",
    "-mthumb",
    "-mfpu=fpv5-d16",
    "-mfloat-abi=hard",
)
# Bare-metal build: our startup code and linker script, newlib with
# semihosting (librdimon) but without its crt0, unused sections dropped.
ARM_BAREMETAL_FLAGS = (
    "-T",
    str(LINKER_SCRIPT),
    "-nostartfiles",
    "--specs=rdimon.specs",
    "-ffunction-sections",
    "-fdata-sections",
    "-Wl,--gc-sections",
)
QEMU_ARGS = (
    "-M",
    "mps2-an500",
    "-cpu",
    "cortex-m7",
    "-nodefaults",
    "-display",
    "none",
    "-monitor",
    "none",
    "-serial",
    "null",
    "-semihosting-config",
    "enable=on,target=native",
    "-kernel",
)
NEWLIB_FILES = ("rdimon.specs", "librdimon.a", "libc.a", "libm.a")

PIL_IO_H = r"""/* pil_io.h - driver output convention of tests/pil.py (generated). */
#ifndef PIL_IO_H
#define PIL_IO_H
#include <inttypes.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

/* Print one step: the float32 bit pattern of each value as 8 hex digits. */
static inline void pil_emit(const float *values, size_t count)
{
    size_t i;
    for (i = 0; i < count; ++i) {
        uint32_t bits;
        memcpy(&bits, &values[i], sizeof bits);
        printf("%s%08" PRIx32, i == 0 ? "" : " ", bits);
    }
    putchar('\n');
}
#endif
"""

_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_HEX_WORD = re.compile(r"[0-9a-fA-F]{8}")
_OUTPUT_TAIL_LINES = 40
_LITERALS_PER_LINE = 4


class PilError(RuntimeError):
    """Base class of harness failures."""


class CompileError(PilError):
    """A driver failed to compile or link; the message holds stderr."""


class RunError(PilError):
    """A driver exited abnormally or timed out; the message holds output."""

    def __init__(self, message: str, stdout: str, stderr: str):
        super().__init__(message)
        self.stdout = stdout
        self.stderr = stderr


@functools.cache
def host_compiler_missing() -> str | None:
    """Return why host builds are impossible (missing gcc), or None."""
    if shutil.which(HOST_CC) is None:
        return f"host C compiler {HOST_CC!r} not found"
    return None


@functools.cache
def toolchain_missing() -> str | None:
    """Return why Cortex-M7 runs are impossible (missing tool), or None."""
    for tool in (ARM_CC, QEMU):
        if shutil.which(tool) is None:
            return f"{tool!r} not found"
    missing = [name for name in NEWLIB_FILES if not _arm_file_exists(name)]
    if missing:
        return f"newlib for arm-none-eabi not found (missing {', '.join(missing)})"
    return None


def target_missing(target: str) -> str | None:
    """Return why `target` (one of TARGETS) cannot be used, or None."""
    checks = {"host": host_compiler_missing, "cortex-m7": toolchain_missing}
    return checks[target]()


def require(target: str) -> None:
    """Skip the calling test, naming the target and the missing tool, when `target`'s tools are
    not installed."""
    reason = target_missing(target)
    if reason is not None:
        pytest.skip(f"PIL on {target}: {reason}")


def _arm_file_exists(name: str) -> bool:
    """Tell whether the cross compiler finds `name` for our multilib."""
    result = subprocess.run(
        [ARM_CC, *ARM_CPU_FLAGS, f"-print-file-name={name}"],
        capture_output=True,
        text=True,
        check=False,
    )
    return result.returncode == 0 and Path(result.stdout.strip()).is_file()


def compile_host(sources: Mapping[str, str], main_c: str, workdir) -> Path:
    """Build the driver natively with gcc; return the executable path."""
    build = Path(workdir) / "host"
    c_files = _write_sources(build, sources, main_c)
    exe = build / "driver"
    _compile([HOST_CC, *COMMON_CFLAGS, f"-I{build}", *c_files, "-o", str(exe), "-lm"])
    return exe


def compile_cortex_m7(sources: Mapping[str, str], main_c: str, workdir) -> Path:
    """Build the driver as a Cortex-M7 ELF for QEMU mps2-an500; return it."""
    build = Path(workdir) / "cortex-m7"
    c_files = _write_sources(build, sources, main_c)
    elf = build / "driver.elf"
    _compile(
        [
            ARM_CC,
            *ARM_CPU_FLAGS,
            *COMMON_CFLAGS,
            f"-I{build}",
            str(STARTUP_C),
            *c_files,
            *ARM_BAREMETAL_FLAGS,
            "-o",
            str(elf),
            "-lm",
        ]
    )
    return elf


def _write_sources(build: Path, sources: Mapping[str, str], main_c: str) -> list[str]:
    """Write pil_io.h, `sources` and main.c into `build`; return the .c paths."""
    build.mkdir(parents=True, exist_ok=True)
    files = {"pil_io.h": PIL_IO_H, **sources, "main.c": main_c}
    for name, text in files.items():
        (build / name).write_text(text)
    return [str(build / name) for name in files if name.endswith(".c")]


def _compile(command: list[str]) -> None:
    """Run a compiler command; raise CompileError with stderr on failure."""
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise CompileError(
            f"compilation failed (exit {result.returncode}): {' '.join(command)}\n"
            f"{result.stderr}{result.stdout}"
        )


def run_qemu(elf, timeout: float = 60) -> str:
    """Run a Cortex-M7 ELF under QEMU with semihosting; return its stdout."""
    return _run([QEMU, *QEMU_ARGS, str(elf)], timeout)


def run_host(exe, timeout: float = 60) -> str:
    """Run a host executable; return its stdout."""
    return _run([str(exe)], timeout)


def build_and_run(
    target: str, sources: Mapping[str, str], main_c: str, workdir, timeout: float = 60
) -> str:
    """Compile and run the driver on `target` (one of TARGETS); return stdout."""
    if target == "host":
        return run_host(compile_host(sources, main_c, workdir), timeout)
    if target == "cortex-m7":
        return run_qemu(compile_cortex_m7(sources, main_c, workdir), timeout)
    raise ValueError(f"unknown target {target!r}; expected one of {TARGETS}")


def _run(command: list[str], timeout: float) -> str:
    """Run `command`; return stdout or raise RunError on failure/timeout."""
    try:
        result = subprocess.run(
            command,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired as exc:
        status = f"timed out after {timeout} s"
        _fail(command, status, _decode(exc.stdout), _decode(exc.stderr))
    if result.returncode != 0:
        status = _describe_status(result.returncode)
        _fail(command, status, result.stdout, result.stderr)
    return result.stdout


def _fail(command: list[str], status: str, stdout: str, stderr: str) -> NoReturn:
    """Raise RunError with the tail of stdout and all of stderr."""
    tail = "\n".join(stdout.splitlines()[-_OUTPUT_TAIL_LINES:])
    message = (
        f"{' '.join(command)} {status}\n"
        f"--- stdout (last {_OUTPUT_TAIL_LINES} lines) ---\n{tail}\n"
        f"--- stderr ---\n{stderr}"
    )
    raise RunError(message, stdout, stderr)


def _decode(data: bytes | str | None) -> str:
    """Normalise partial output captured at a timeout to text."""
    if data is None:
        return ""
    if isinstance(data, bytes):
        return data.decode(errors="replace")
    return data


def _describe_status(returncode: int) -> str:
    """Describe a non-zero exit status, naming signals."""
    if returncode < 0:
        return f"killed by {signal.Signals(-returncode).name}"
    return f"exited with code {returncode}"


def parse_float32_lines(text: str) -> np.ndarray:
    """Parse driver output into a float32 array of shape (steps, columns)."""
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        if not all(_HEX_WORD.fullmatch(token) for token in tokens):
            raise ValueError(f"line {number} is not float32 hex words: {line!r}")
        if rows and len(tokens) != len(rows[0]):
            raise ValueError(
                f"line {number} has {len(tokens)} columns, expected {len(rows[0])}"
            )
        rows.append([int(token, 16) for token in tokens])
    bits = np.array(rows, dtype=np.uint32).reshape(len(rows), -1 if rows else 0)
    return bits.view(np.float32)


def c_float_literal(value) -> str:
    """Return an exact C99 hex-float literal for `value` rounded to float32."""
    single = np.float32(value)
    if not np.isfinite(single):
        raise ValueError(f"{value!r} has no C99 float literal")
    mantissa, exponent = float(single).hex().split("p")
    return f"{mantissa.rstrip('0').rstrip('.')}p{exponent}f"


def c_float_array(name: str, values) -> str:
    """Emit `static const float name[...]` for a 1-D or 2-D array, exactly."""
    if not _C_IDENTIFIER.fullmatch(name):
        raise ValueError(f"{name!r} is not a C identifier")
    array = np.asarray(values, dtype=np.float32)
    if array.ndim not in (1, 2) or array.size == 0:
        raise ValueError(f"need a non-empty 1-D or 2-D array, got shape {array.shape}")
    dims = "".join(f"[{n}]" for n in array.shape)
    if array.ndim == 1:
        lines = [
            _c_float_list(array[i : i + _LITERALS_PER_LINE]) + ","
            for i in range(0, array.size, _LITERALS_PER_LINE)
        ]
    else:
        lines = [f"{{{_c_float_list(row)}}}," for row in array]
    body = "\n".join(f"    {line}" for line in lines)
    return f"static const float {name}{dims} = {{\n{body}\n}};\n"


def _c_float_list(values: np.ndarray) -> str:
    """Join exact float32 literals with commas."""
    return ", ".join(c_float_literal(value) for value in values)
