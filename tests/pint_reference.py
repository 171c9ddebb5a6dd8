"""pint as the reference for unit strings: its float registry (what levtune read before its own
exact reader, and still reads for the units outside units.txt) and its exact Fraction registry
(``non_int_type=Fraction``: every definition and magnitude a Fraction, so a conversion is exact
and one final float() rounds it), which the exact reader (levtune.config.exact_units) must match
bit for bit."""

from __future__ import annotations

from fractions import Fraction
from functools import lru_cache

from levtune.config import exact_units, units


def bits(value: float) -> str:
    return float(value).hex()


def pint_float(text: str, unit: str) -> float:
    """pint's default registry on the string as written."""
    return units._convert(units._registry(), text, unit)


@lru_cache(maxsize=1)
def exact_registry():
    import pint

    return pint.UnitRegistry(non_int_type=Fraction)


def pint_exact(text: str, unit: str) -> float:
    """pint's exact reading of ``text`` in ``unit``, rounded once to a float."""
    reg = exact_registry()
    quantity = reg.Quantity(text.replace("µ", "u").replace("μ", "u"))
    if not isinstance(quantity, reg.Quantity):
        quantity = reg.Quantity(quantity)
    target = reg.Quantity(1, unit) if unit else reg.Quantity(1)
    return float(quantity.to(target.units).magnitude)


def read_exactly(text: str, unit: str) -> bool:
    """Whether levtune reads ``text`` with its exact reader (else pint's float registry does)."""
    return exact_units.to_si(units.checked(text), unit) is not None


def expected(text: str, unit: str) -> float:
    """The value levtune must give: pint's exact value where its exact reader reads the string,
    else pint's float value; the two differ by at most one unit in the last place."""
    return pint_exact(text, unit) if read_exactly(text, unit) else pint_float(text, unit)
