"""The plain number of a config value, a CSV cell or an option: a finite decimal, at most
MAX_LENGTH characters; one pattern for every reader that takes a number without pint."""

from __future__ import annotations

import math
import re

MAX_LENGTH = 64
"""Most characters of a value: a number with its unit, or a plain number."""

NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
"""A decimal number: optional sign, digits with an optional point, an optional exponent."""

_PLAIN_NUMBER = re.compile(NUMBER)


def plain_number(text: str) -> float | None:
    """``text`` (surrounding white space ignored) as a finite decimal number, or None, so that
    float()'s extras ('1_000', 'inf', 'nan', '0x10') are not read as numbers."""
    stripped = text.strip()
    if len(stripped) > MAX_LENGTH or not _PLAIN_NUMBER.fullmatch(stripped):
        return None
    value = float(stripped)
    return value if math.isfinite(value) else None
