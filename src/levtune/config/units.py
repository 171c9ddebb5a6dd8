"""Unit strings at the config boundary: "389 uH", "1.1 mm", "0.5 mm/(A*s)" -> SI float.

pint is imported only when a config actually holds a unit string. Importing it costs ~0.08 s;
building its default registry from default_en.txt cost another ~0.2 s on every run, which put
``levtune design`` on a config with unit strings past its startup goal (5x ``import numpy``).

So a string is first read by a small registry built from ``units.txt`` (shipped with the
package, ~0.01 s to build): the SI units actuator configs use (m, s, A, g, %, Hz, m/s as mps,
N, J, W, C, V, ohm/Ω, S, F, Wb, H, T, At) with every pint prefix. Its lines are copied verbatim
from pint's default_en.txt, so a string it reads resolves to the same units through the same
definitions and gives the same float; tests/test_units.py checks that for every prefix/name
combination it knows against pint's default registry. Whatever it cannot answer (a name it
does not define such as "0.5 inch" or "30 deg", a syntax error, a dimension mismatch) is
decided again by pint's default registry, built only then, so every string accepted before
still converts to the same value and every error is the one it was.

pint's own disk cache (``UnitRegistry(cache_folder=":auto:")``) was measured too: ~0.03 s once
warm, but the first run on every fresh machine, CI job or container still pays the full
~0.2 s and it writes into the user's cache directory, which a CLI should not need to do (and
may not be allowed to). The shipped file is as fast on every run and writes nothing.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

DEFINITIONS = Path(__file__).with_name("units.txt")


@lru_cache(maxsize=1)
def _minimal_registry():
    """The registry of units.txt: the fast path for the units configs are written in."""
    import pint

    return pint.UnitRegistry(str(DEFINITIONS))


@lru_cache(maxsize=1)
def _registry():
    """pint's default registry: the reference, for whatever the minimal one cannot answer."""
    import pint

    return pint.UnitRegistry()


def _convert(ureg, text: str, unit: str) -> float:
    """``text`` as a float in ``unit`` with the registry ``ureg``; ValueError if unreadable or of
    another dimension."""
    import pint

    example = f'"1.5 {unit}"' if unit else '"0.5"'
    try:
        quantity = ureg.Quantity(text.replace("µ", "u").replace("μ", "u"))
        target = ureg.Quantity(1.0, unit) if unit else ureg.Quantity(1.0)
    except (pint.errors.PintError, ValueError, TypeError, AttributeError, SyntaxError) as exc:
        raise ValueError(
            f"cannot read {text!r} as a quantity ({exc}); write a number and a unit such as "
            f"{example}, with '^' for powers (mm^2) and '*' or '/' between units"
        ) from None
    if not isinstance(quantity, ureg.Quantity):
        quantity = ureg.Quantity(quantity)
    if quantity.dimensionality != target.dimensionality:
        raise ValueError(
            f"{text!r} has dimension {quantity.dimensionality}, expected {unit or 'dimensionless'} "
            f"{target.dimensionality}; for example {example}"
        )
    return float(quantity.to(target.units).magnitude)


def _minimal(text: str, unit: str) -> float | None:
    """The value read by the minimal registry, or None if it cannot decide (left to pint's
    default registry, which then gives the value or the error exactly as before)."""
    try:
        return _convert(_minimal_registry(), text, unit)
    except Exception:  # any failure here is re-decided by the default registry
        return None


def to_si(text: str, unit: str) -> float:
    """Convert a quantity string to a float in ``unit`` (an SI unit expression), checking dimension.

    Raises ValueError with a message saying how to write the value.
    """
    value = _minimal(text, unit)
    return value if value is not None else _convert(_registry(), text, unit)
