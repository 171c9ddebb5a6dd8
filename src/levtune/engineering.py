"""Engineering notation for people (389 µH, 22.1 Hz): below every layer, so that a stage
which words its own findings (simulation.requirements) and the reports share one formatter."""

from __future__ import annotations

import math

import numpy as np

_PREFIXES = {-15: "f", -12: "p", -9: "n", -6: "µ", -3: "m", 0: "", 3: "k", 6: "M", 9: "G"}


def eng(value, unit: str = "", digits: int = 4) -> str:
    """Engineering notation with an SI prefix: eng(389e-6, 'H') -> '389 µH', eng(-11532, 'A/m')
    -> '-11.53 kA/m'. NaN -> 'n/a', infinities -> '∞'."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or (
        isinstance(value, np.floating) and np.isnan(value)
    ):
        return "n/a"
    value = float(value)
    if math.isinf(value):
        return ("-∞" if value < 0 else "∞") + (f" {unit}" if unit else "")
    if value == 0:
        return f"0 {unit}".strip()
    exponent = int(math.floor(math.log10(abs(value)) / 3) * 3)
    exponent = max(min(exponent, 9), -15)
    if unit in ("", "-", "deg", "dB", "%") or unit.startswith("°"):
        exponent = 0 if -3 <= math.log10(abs(value)) < 6 else exponent
        if exponent == 0:
            return f"{significant(value, digits)} {unit}".strip()
    scaled = value / 10**exponent
    text = significant(scaled, digits)
    if text.lstrip("-") == "1000" and exponent < 9:  # rounding pushed it into the next prefix
        exponent += 3
        text = significant(value / 10**exponent, digits)
    return f"{text} {prefixed(exponent, unit)}".strip()


def prefixed(exponent: int, unit: str) -> str:
    """The unit with the SI prefix of 10^exponent (a multiple of 3 from -15 to 9):
    prefixed(-6, "m") -> "µm"."""
    return _PREFIXES[exponent] + unit


def significant(value: float, digits: int) -> str:
    text = f"{value:.{digits}g}"
    if "e" in text:
        text = f"{value:.{max(digits - 1, 0)}e}"
    return text
