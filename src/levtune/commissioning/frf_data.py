"""Measured frequency responses as CSV: the reader (columns detected from their headers, every
choice reported) and the writer of the canonical format levtune itself writes.

The canonical format: a header ``frequency_hz,magnitude_db,phase_deg,coherence`` (coherence
optional), one row per frequency, frequencies rising strictly; numbers written with 17
significant digits (``repr``), so that a response read back is the one written to rounding, and
the phase unwrapped (no jumps of 360 degrees between rows).

The reader also takes, detected from the header (case, spaces and a unit in brackets or after
an underscore all allowed: ``Frequency [rad/s]``, ``omega_rad_s``, ``mag (abs)``):

- frequency in Hz, kHz or rad/s (``frequency``/``freq``/``f``: Hz when the header names no
  unit; ``omega``/``w``: rad/s);
- magnitude in dB or absolute with phase in degrees or radians (phase without a unit: degrees),
  or the real and imaginary parts (``real``/``re``, ``imag``/``imaginary``/``im``);
- an optional coherence column (``coherence``, ``coh``, ``gamma2``) in [0, 1].

Lines starting with '#' and empty lines are skipped. A phase that jumps by more than 180
degrees between neighbouring rows is unwrapped and the reader says so. Every mistake is one
ConfigError naming the file, the line and the column; nothing else escapes.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from levtune.errors import ConfigError

CANONICAL_HEADER = ("frequency_hz", "magnitude_db", "phase_deg", "coherence")
"""The header levtune writes (coherence only when there is one)."""

NAMES = {
    "frequency": ("frequency", "freq", "f", "omega", "w"),
    "magnitude": ("magnitude", "mag", "gain", "amplitude", "abs"),
    "phase": ("phase", "arg", "angle"),
    "real": ("real", "re"),
    "imag": ("imaginary", "imag", "im"),
    "coherence": ("coherence", "coh", "gamma2", "gamma^2"),
}
"""The header names of each column's role (after lower-casing; spaces and dashes read as '_')."""

UNITS = {
    "frequency": {"hz": "Hz", "khz": "kHz", "rad/s": "rad/s", "rad_s": "rad/s", "rads": "rad/s",
                  "rad_per_s": "rad/s", "radps": "rad/s"},
    "magnitude": {"db": "dB", "abs": "abs", "": "abs", "-": "abs", "1": "abs", "linear": "abs", "lin": "abs"},
    "phase": {"deg": "deg", "degree": "deg", "degrees": "deg", "°": "deg", "rad": "rad", "radian": "rad",
              "radians": "rad"},
    "real": {"": "", "-": "", "1": ""},
    "imag": {"": "", "-": "", "1": ""},
    "coherence": {"": "", "-": "", "1": ""},
}
"""The units each role takes ('' where the header may name none)."""

DEFAULT_UNITS = {
    "frequency": lambda header: "rad/s" if re.sub(r"\W", "", header.lower()) in ("omega", "w") else "hz",
    "phase": lambda header: "deg",
}
"""The unit a role takes where its header names none (reported): frequency in Hz (rad/s for
omega, w), phase in degrees."""
TO_HZ = {"Hz": 1.0, "kHz": 1e3, "rad/s": 1.0 / (2.0 * math.pi)}
_HEADER_UNIT = re.compile(r"^(?P<name>.*?)\s*[\[\(]\s*(?P<unit>[^\]\)]*?)\s*[\]\)]\s*$")
"""A header as its name and the unit in brackets or parentheses after it: "frequency [rad/s]"."""
EXPECTED = ("expected frequency_hz (or frequency [rad/s]), magnitude_db and phase_deg (or magnitude [abs], "
            "phase [rad]), or real and imag, and optionally coherence")


@dataclass(frozen=True)
class Column:
    """A detected column: its role, 0-based index, header text and unit ('' for none)."""

    role: str
    index: int
    header: str
    unit: str
    assumed: bool = False
    """Whether the header names no unit and the role's default was taken."""


@dataclass(frozen=True)
class FRFData:
    """A measured frequency response: frequency [Hz] (rising), the complex response, the
    coherence (None without that column), the CSV line of each point, and one line per choice
    the reader made (units, columns, unwrapping)."""

    file: str
    frequency_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray | None
    lines: np.ndarray
    choices: tuple[str, ...]


def csv_error(file: str, line: int, message: str, column: Column | None = None, index: int | None = None) -> ConfigError:
    """The one error of a bad CSV: file, line and (where known) column."""
    if column is not None:
        where = f"line {line}, column {column.index + 1} ({column.header!r})"
    elif index is not None:
        where = f"line {line}, column {index + 1}"
    else:
        where = f"line {line}"
    return ConfigError(f"{where}: {message}", file=file)


def header_name(header: str) -> tuple[str, str | None]:
    """(name, unit) of a header cell: lower case, runs of spaces and dashes as one underscore, the
    unit in brackets or parentheses after it (_HEADER_UNIT; None where there is none)."""
    text = header.strip().lower()
    match = _HEADER_UNIT.match(text)
    unit = None
    if match:
        text, unit = match.group("name"), match.group("unit").strip()
    return re.sub(r"[\s\-]+", "_", text.strip()).strip("_"), unit


def classify(header: str) -> tuple[str, str] | None:
    """(role, unit) of a header cell (module docstring; unit '' where it names none, as given
    where the role does not know it), or None for a header that names no role."""
    text, unit = header_name(header)
    for role, names in NAMES.items():
        for name in names:
            if text == name:
                return role, unit or ""
            if unit is None and text.startswith(name + "_"):
                return role, text[len(name) + 1:]
    return None


def _columns(cells: list[str], file: str, line: int) -> dict[str, Column]:
    """The columns of the header row ``cells``: every cell a known role with a known unit, no
    role twice, and a complete response (frequency; magnitude and phase, or real and imag)."""
    found: dict[str, Column] = {}
    for i, cell in enumerate(cells):
        kind = classify(cell)
        if kind is None:
            raise csv_error(file, line, f"unknown column {cell.strip()!r}; {EXPECTED}", index=i)
        role, unit = kind
        assumed = not unit and role in DEFAULT_UNITS
        if assumed:
            unit = DEFAULT_UNITS[role](cell)
        known = UNITS[role]
        if unit not in known:
            units = ", ".join(sorted({u for u in known.values() if u})) or "none"
            raise csv_error(file, line, f"unknown unit {unit!r} for the {role}; units: {units}", index=i)
        column = Column(role, i, cell.strip(), known[unit], assumed)
        if role in found:
            raise csv_error(file, line, f"a second {role} column (the first is column {found[role].index + 1}, "
                        f"{found[role].header!r})", column)
        found[role] = column
    if "frequency" not in found:
        raise csv_error(file, line, f"no frequency column; {EXPECTED}")
    polar, cartesian = {"magnitude", "phase"} & found.keys(), {"real", "imag"} & found.keys()
    if polar and cartesian:
        raise csv_error(file, line, "both magnitude/phase and real/imag columns; give one form", found[min(cartesian)])
    for pair in (("magnitude", "phase"), ("phase", "magnitude"), ("real", "imag"), ("imag", "real")):
        if pair[0] in found and pair[1] not in found:
            raise csv_error(file, line, f"a {pair[0]} column without a {pair[1]} column; {EXPECTED}", found[pair[0]])
    if not polar and not cartesian:
        raise csv_error(file, line, f"no response columns; {EXPECTED}")
    return found


def csv_records(text: str, file: str):
    """(line number, cells) of every CSV record that is not empty or a '#' comment."""
    reader = csv.reader(io.StringIO(text))
    try:
        for row in reader:
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            yield reader.line_num, row
    except csv.Error as exc:
        raise csv_error(file, reader.line_num, f"not a valid CSV record ({exc})") from None


def cell_number(cell: str, file: str, line: int, column: Column) -> float:
    """A cell as a finite decimal number."""
    from levtune.config.number import plain_number

    value = plain_number(cell)
    if value is None:
        shown = cell.strip()[:40]
        lowered = shown.lower().lstrip("+-")
        what = "is not a finite number" if lowered in ("nan", "inf", "infinity") else "is not a number"
        raise csv_error(file, line, f"{shown!r} {what}", column)
    return value


def parse_frf(text: str, file: str = "<csv>") -> FRFData:
    """The measured response in ``text`` (module docstring); ConfigError naming ``file``, the
    line and the column on any mistake."""
    records = csv_records(text, file)
    first = next(records, None)
    if first is None:
        raise ConfigError(f"line 1: no header; {EXPECTED}", file=file)
    header_line, header = first
    columns = _columns(header, file, header_line)
    values: dict[str, list[float]] = {role: [] for role in columns}
    lines: list[int] = []
    for line, cells in records:
        if len(cells) != len(header):
            raise csv_error(file, line, f"{len(cells)} cells, the header has {len(header)} columns",
                        index=min(len(cells), len(header) - 1))
        for role, column in columns.items():
            value = cell_number(cells[column.index], file, line, column)
            _check_value(value, role, column, file, line)
            values[role].append(value)
        lines.append(line)
    if len(lines) < 2:
        where = lines[0] if lines else header_line
        raise csv_error(file, where, f"{len(lines)} row{'s' if len(lines) != 1 else ''} of data; a frequency response "
                    "needs at least two frequencies", columns["frequency"])
    freq_column = columns["frequency"]
    frequency = np.array(values["frequency"]) * TO_HZ[freq_column.unit]
    _check_rising(frequency, lines, freq_column, file)
    choices = [_frequency_choice(freq_column)]
    if "magnitude" in columns:
        response, extra = _polar(np.array(values["magnitude"]), np.array(values["phase"]), columns, frequency, lines,
                                 file)
        choices += extra
    else:
        response = np.array(values["real"]) + 1j * np.array(values["imag"])
        with np.errstate(over="ignore"):
            _check_finite(np.abs(response), columns["real"], lines, file, "response", "beyond what float64 carries")
        choices.append(f"response: real and imaginary parts (columns {columns['real'].index + 1} "
                       f"{columns['real'].header!r}, {columns['imag'].index + 1} {columns['imag'].header!r})")
    coherence = np.array(values["coherence"]) if "coherence" in columns else None
    choices.append(f"coherence: column {columns['coherence'].index + 1} {columns['coherence'].header!r}"
                   if coherence is not None else "coherence: no column (every point weighted fully)")
    choices.append(f"{len(lines)} points, {frequency[0]:.6g} Hz to {frequency[-1]:.6g} Hz")
    return FRFData(file, frequency, response, coherence, np.array(lines), tuple(choices))


def _check_value(value: float, role: str, column: Column, file: str, line: int) -> None:
    if role == "frequency" and value <= 0:
        raise csv_error(file, line, f"frequency {value:g} must be positive", column)
    if role == "magnitude" and column.unit == "abs" and value < 0:
        raise csv_error(file, line, f"magnitude {value:g} is negative; an absolute magnitude is >= 0 (a sign "
                    "belongs in the phase; a magnitude in dB needs a 'db' unit in the header)", column)
    if role == "coherence" and not 0.0 <= value <= 1.0:
        raise csv_error(file, line, f"coherence {value:g} is outside [0, 1]", column)


def _check_rising(frequency: np.ndarray, lines: list[int], column: Column, file: str) -> None:
    """Frequencies rising strictly, one row per frequency."""
    bad = np.flatnonzero(np.diff(frequency) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        what = "repeats" if frequency[i] == frequency[i - 1] else "is below"
        raise csv_error(file, lines[i], f"frequency {frequency[i]:.6g} Hz {what} the one on line {lines[i - 1]} "
                    f"({frequency[i - 1]:.6g} Hz); frequencies must rise strictly, one row per frequency", column)


def _frequency_choice(column: Column) -> str:
    assumed = " (the header names no unit)" if column.assumed else ""
    if column.unit == "Hz":
        return f"frequency: column {column.index + 1} {column.header!r}, in Hz{assumed}"
    return f"frequency: column {column.index + 1} {column.header!r}, in {column.unit}{assumed} (converted to Hz)"


PHASE_LIMIT = 1e6
"""Largest |phase| [rad] read (some 160 000 turns): beyond it the phase carries no digits."""


def _check_finite(values, column: Column, lines, file: str, what: str, why: str) -> None:
    """Each value finite and (a magnitude) nonzero: the point's response must be a number that
    a ratio with the model's can be taken of."""
    bad = np.flatnonzero(~np.isfinite(values) | ((values == 0) if what != "phase" else False))
    if bad.size:
        i = int(bad[0])
        reason = "is zero: no response to compare" if np.isfinite(values[i]) else f"is {why}"
        raise csv_error(file, int(lines[i]), f"the {what} {reason}", column)


def _polar(magnitude, phase, columns, frequency, lines, file):
    """The complex response from magnitude and phase, the phase unwrapped where it jumps, and
    the choice lines."""
    mag, ph = columns["magnitude"], columns["phase"]
    with np.errstate(over="ignore"):
        absolute = magnitude if mag.unit == "abs" else 10.0 ** (magnitude / 20.0)
    radians = np.radians(phase) if ph.unit == "deg" else phase
    _check_finite(absolute, mag, lines, file, "magnitude", "beyond what float64 carries")
    _check_finite(np.where(np.abs(radians) < PHASE_LIMIT, radians, np.inf), ph, lines, file, "phase",
                  f"beyond ±{PHASE_LIMIT:g} rad")
    jumps = np.flatnonzero(np.abs(np.diff(radians)) > math.pi)
    choices = [f"response: magnitude {'in dB' if mag.unit == 'dB' else 'absolute'} (column {mag.index + 1} "
               f"{mag.header!r}), phase in {'degrees' if ph.unit == 'deg' else 'radians'} (column {ph.index + 1} "
               f"{ph.header!r}{', the header names no unit' if ph.assumed else ''})"]
    if jumps.size:
        radians = np.unwrap(radians)
        i = int(jumps[0]) + 1
        choices.append(f"phase unwrapped: {jumps.size} jump{'s' if jumps.size > 1 else ''} of more than 180° "
                       f"between rows removed (the first at line {lines[i]}, {frequency[i]:.6g} Hz)")
    return absolute * np.exp(1j * radians), choices


def read_frf(path) -> FRFData:
    """The measured response in the CSV file ``path`` (``parse_frf``); ConfigError naming the
    file when it cannot be read."""
    from levtune.files import read_text

    return parse_frf(read_text(path), file=str(path))


def frf_text(frequency_hz, response, coherence=None) -> str:
    """The canonical CSV text of a response (module docstring): frequency [Hz] rising strictly
    and positive, the response complex and nonzero, coherence in [0, 1] or None (no column).
    ValueError otherwise (a caller's mistake, not a user's)."""
    f = np.asarray(frequency_hz, dtype=float)
    h = np.asarray(response, dtype=complex)
    if f.ndim != 1 or f.size < 2 or h.shape != f.shape or not np.all(np.isfinite(f)) or f[0] <= 0 \
            or np.any(np.diff(f) <= 0):
        raise ValueError("frequencies: at least two, positive, rising strictly, one response each")
    if not np.all(np.isfinite(h)) or np.any(h == 0):
        raise ValueError("the response must be finite and nonzero at every frequency")
    columns = [f, 20.0 * np.log10(np.abs(h)), np.degrees(np.unwrap(np.angle(h)))]
    header = list(CANONICAL_HEADER[:3])
    if coherence is not None:
        c = np.asarray(coherence, dtype=float)
        if c.shape != f.shape or not np.all((c >= 0) & (c <= 1)):
            raise ValueError("coherence: one value in [0, 1] per frequency")
        columns.append(c)
        header.append(CANONICAL_HEADER[3])
    rows = [",".join(header)]
    rows += [",".join(repr(float(v)) for v in row) for row in zip(*columns)]
    return "\n".join(rows) + "\n"


def write_frf(path, frequency_hz, response, coherence=None) -> None:
    """Write the canonical CSV (``frf_text``) to ``path`` atomically (files.write_atomic)."""
    from levtune.files import write_atomic

    write_atomic(Path(path), frf_text(frequency_hz, response, coherence))


__all__ = ["CANONICAL_HEADER", "FRFData", "classify", "frf_text", "parse_frf", "read_frf", "write_frf"]
