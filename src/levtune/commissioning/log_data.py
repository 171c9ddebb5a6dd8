"""Logged time responses as CSV (``levtune identify --log``): the reader, its columns detected
from the header and every choice reported, as ``frf_data`` reads frequency responses.

Roles and the headers that name them (case, spaces and a unit in brackets or after an underscore
allowed: ``time [ms]``, ``gap_mm``):

- time: ``time``, ``t`` [s, ms, us];
- the input, one of: the set point ``gap_ref``, ``reference``, ``ref``, ``setpoint`` [m, mm, um];
  or an injection added to the gap the controllers read (``injection``, ``excitation``, ``d``)
  [m, mm, um];
- gap: ``gap_meas`` (the sensor's reading, preferred), else ``gap``, ``x``, ``air_gap`` [m, mm, um];
- current: ``i_meas`` (the current sensor's reading, preferred), else ``current``, ``i``,
  ``coil_current`` [A, mA].

A header without a unit is in SI (reported). Other columns (``levtune simulate --csv`` writes
velocity, voltage, ...) are ignored and listed. Every used cell must be a finite number, the time
must rise strictly in one constant step (within 1e-6 of it); a bad file is one ConfigError
naming the file, the line and the column. Lines starting with '#' and empty lines are skipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levtune.commissioning.frf_data import Column, cell_number, csv_error, csv_records, header_name
from levtune.errors import ConfigError

NAMES = {
    "time": ("time", "t"),
    "reference": ("gap_ref", "reference", "ref", "setpoint", "set_point"),
    "injection": ("injection", "excitation", "d"),
    "gap": ("gap_meas", "gap", "x", "air_gap"),
    "current": ("i_meas", "current", "i", "coil_current"),
}
"""Each role's header names, the preferred first (after lower-casing; spaces and dashes as '_')."""
UNITS = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6},
    "reference": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6},
    "gap": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6},
    "current": {"a": 1.0, "ma": 1e-3},
}
UNITS["injection"] = UNITS["gap"]
"""Each role's units and their factor to SI."""
STEP_TOLERANCE = 1e-6
"""Relative deviation of a time step from the log's first step that is still that step."""
EXPECTED = "expected time, gap_ref or injection, gap (or gap_meas) and current (or i_meas)"


@dataclass(frozen=True)
class LogData:
    """A logged response, SI: time [s] from 0, input (the set point or the injection [m]), its
    kind ("reference" or "injection"), gap [m] and current [A], the CSV line of each row, and
    one line per choice the reader made."""

    file: str
    time: np.ndarray
    input: np.ndarray
    kind: str
    gap: np.ndarray
    current: np.ndarray
    lines: np.ndarray
    choices: tuple[str, ...]

    @property
    def step(self) -> float:
        """The log's sample time [s]."""
        return float(self.time[1] - self.time[0])


def classify(header: str) -> tuple[str, str, int] | None:
    """(role, unit ('' for none), rank of the name: 0 preferred) of a header cell, or None."""
    text, unit = header_name(header)
    for role, names in NAMES.items():
        for rank, name in enumerate(names):
            if text == name:
                return role, unit or "", rank
            if unit is None and text.startswith(name + "_") and text[len(name) + 1:] in UNITS[role]:
                return role, text[len(name) + 1:], rank
    return None


def _columns(cells: list[str], file: str, line: int) -> tuple[dict[str, Column], list[str]]:
    """The used columns of the header ``cells`` (of each role the preferred name; a role named
    twice by the same name is an error) and the ignored headers."""
    found: dict[str, tuple[int, Column]] = {}
    ignored = []
    for i, cell in enumerate(cells):
        kind = classify(cell)
        if kind is None:
            ignored.append(cell.strip())
            continue
        role, unit, rank = kind
        if unit and unit.lower() not in UNITS[role]:
            raise csv_error(file, line, f"unknown unit {unit!r} for the {role}; units: {', '.join(UNITS[role])}", index=i)
        column = Column(role, i, cell.strip(), unit.lower(), assumed=not unit)
        if role in found and found[role][0] == rank:
            raise csv_error(file, line, f"a second {role} column (the first is column {found[role][1].index + 1}, "
                        f"{found[role][1].header!r})", column)
        if role not in found or rank < found[role][0]:
            if role in found:
                ignored.append(found[role][1].header)
            found[role] = (rank, column)
        else:
            ignored.append(cell.strip())
    columns = {role: c for role, (_, c) in found.items()}
    if "reference" in columns and "injection" in columns:
        raise csv_error(file, line, "both a set point and an injection column; give the one the log's test drove",
                    columns["injection"])
    for role in ("time", "gap", "current"):
        if role not in columns:
            raise csv_error(file, line, f"no {role} column; {EXPECTED}")
    if "reference" not in columns and "injection" not in columns:
        raise csv_error(file, line, f"no input column (gap_ref or injection); {EXPECTED}")
    return columns, ignored


def _choice(c: Column) -> str:
    unit = "SI (the header names no unit)" if c.assumed else f"in {c.unit}"
    return f"{c.role}: column {c.index + 1} {c.header!r}, {unit}"


def parse_log(text: str, file: str = "<csv>") -> LogData:
    """The logged response in ``text`` (module docstring); ConfigError naming ``file``, the line
    and the column on any mistake."""
    records = csv_records(text, file)
    first = next(records, None)
    if first is None:
        raise ConfigError(f"line 1: no header; {EXPECTED}", file=file)
    header_line, header = first
    columns, ignored = _columns(header, file, header_line)
    values: dict[str, list[float]] = {role: [] for role in columns}
    lines: list[int] = []
    for line, cells in records:
        if len(cells) != len(header):
            raise csv_error(file, line, f"{len(cells)} cells, the header has {len(header)} columns",
                        index=min(len(cells), len(header) - 1))
        for role, column in columns.items():
            factor = UNITS[role][column.unit] if column.unit else 1.0
            values[role].append(cell_number(cells[column.index], file, line, column) * factor)
        lines.append(line)
    if len(lines) < 3:
        raise ConfigError(f"line {header_line}: {len(lines)} rows; a log needs at least 3", file=file)
    time = np.asarray(values["time"])
    step = time[1] - time[0]
    for k in range(1, time.size):
        dt = time[k] - time[k - 1]
        if not dt > 0 or abs(dt - step) > STEP_TOLERANCE * abs(step):
            raise csv_error(file, lines[k], f"time step {dt:.6g} s; the log's first step is {step:.6g} s: the time must "
                        "rise in one constant step", columns["time"])
    kind = "reference" if "reference" in columns else "injection"
    choices = [_choice(columns[r]) for r in ("time", kind, "gap", "current")]
    if ignored:
        choices.append(f"ignored: {', '.join(repr(h) for h in ignored)}")
    choices.append(f"{len(lines)} rows, {step:.6g} s apart, {time[-1] - time[0]:.6g} s")
    return LogData(file, time - time[0], np.asarray(values[kind]), kind, np.asarray(values["gap"]),
                   np.asarray(values["current"]), np.asarray(lines), tuple(choices))


def read_log(path) -> LogData:
    """The logged response in the CSV file ``path`` (``parse_log``)."""
    from levtune.files import read_text

    return parse_log(read_text(path), file=str(path))


__all__ = ["LogData", "NAMES", "UNITS", "classify", "parse_log", "read_log"]
