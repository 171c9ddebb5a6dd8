"""Unit strings at the config boundary: "389 uH", "1.1 mm", "0.5 mm/(A*s)" -> SI float.

pint is imported only when a config actually holds a unit string (it costs ~0.2 s).
"""

from __future__ import annotations

from functools import lru_cache


@lru_cache(maxsize=1)
def _registry():
    import pint

    return pint.UnitRegistry()


def to_si(text: str, unit: str) -> float:
    """Convert a quantity string to a float in ``unit`` (an SI unit expression), checking dimension.

    Raises ValueError with a message saying how to write the value.
    """
    import pint

    ureg = _registry()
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
