"""Values echoed in messages: cut to about SHOWN characters, so a 1 MB value is not repeated back."""

from __future__ import annotations

import math
import reprlib
from typing import Any

SHOWN = 80
"""At most this many characters of a value are echoed in a message."""


def shown(value: Any, limit: int = SHOWN) -> str:
    """``value`` as a message echoes it: TOML spelling for booleans and non-finite floats,
    cut to about ``limit`` characters (with the full length said) so a 1 MB value is not echoed."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, int):
        try:
            text = repr(value)
        except ValueError:  # more digits than Python converts (sys.get_int_max_str_digits)
            return f"an integer of {value.bit_length()} bits"
        return text if len(text) <= limit else f"{text[:limit - 20]}... ({len(text)} digits)"
    if isinstance(value, str):
        text = repr(value)
        return text if len(text) <= limit else f"{repr(value[:limit - 25])[:-1]}...' ({len(value)} characters)"
    brief = reprlib.Repr()
    brief.maxlevel, brief.maxstring, brief.maxother = 3, limit // 2, limit // 2
    try:
        text = brief.repr(value)
    except (ValueError, RecursionError):
        return f"a {type(value).__name__}"
    return text if len(text) <= limit else text[:limit - 3] + "..."
