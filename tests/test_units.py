"""levtune.config.units: the exact reader of units.txt (config.exact_units) reads unit strings as
pint does: the same units, and the value of pint's exact (Fraction) registry to the float bit,
which is within one unit in the last place of pint's float registry. Whatever it does not read
is left to pint's default registry, so accepted strings and error messages are what they were."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from conftest import ROOT

from pint_reference import bits, pint_exact, pint_float
from slow import split

from levtune.config import exact_units, units


@pytest.fixture(scope="module")
def full():
    return units._registry()


def reference(text: str, unit: str) -> float:
    """The conversion as levtune did it before units.txt: pint's default registry only."""
    return pint_float(text, unit)


def schema_units() -> set[str]:
    """Every unit a config field declares (json_schema_extra "unit"), plus the CLI's."""
    from levtune.config import json_schema

    found = set()

    def walk(node):
        if isinstance(node, dict):
            if isinstance(node.get("unit"), str):
                found.add(node["unit"])
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(json_schema())
    # Angles and decibels are parsed without pint (config/requirements.py).
    return (found - {"deg", "dB"}) | {"m", "H", "Hz"}  # fit-inductance, export-header --timer-clock


def _root(full, exact: exact_units.Exact) -> str:
    """The exact reader's base units (metre, second, ampere, gram) as a pint unit string."""
    return "*".join(f"{base}**{power}" for base, power in zip("m s A g".split(), exact.dimension))


def test_every_schema_unit_is_a_target_with_the_same_definition(full):
    found = schema_units()
    assert {"H", "T", "m^2", "ohm", "m/(A*s)", "V/(A*s)", "H*m", "1/m", ""} <= found
    # "m or A": a key whose unit another key chooses ([excitation] amplitude, by its injection)
    for unit in sorted(part for unit in found for part in unit.split(" or ")):
        if not unit:
            continue
        target = exact_units._target(unit)
        assert full.Quantity(1.0, unit).dimensionality == full.Quantity(1.0, _root(full, target)).dimensionality, unit
        assert bits(pint_exact(f"1 {_root(full, target)}", unit) * float(target.factor)) == bits(1.0), unit


def _names_read(prefix: str):
    """The names prefix + unit (+ "s") the exact reader reads itself, with their units."""
    table = exact_units.table()
    for name in table.units:
        for suffix in ("", "s"):
            text = prefix + name + suffix
            if "%" in text and text != "%":
                continue  # the reader leaves a prefixed '%' to pint
            try:
                yield text, table.unit(text)
            except exact_units._Declined:
                continue  # left to pint's default registry


EVERY_PREFIX = ("", *exact_units.table().prefixes)


@pytest.mark.parametrize("prefix", split(EVERY_PREFIX, ("", "m", "u", "µ", "k", "M"), ids=repr))
def test_every_name_the_exact_reader_reads_means_the_same_unit(full, prefix):
    # The exact reader resolves a name as pint's get_name does (a unit, else prefix + unit,
    # perhaps with a plural "s"), so this walks all of its combinations: each must mean the
    # same unit as in pint's default registry, with the factor of pint's exact registry and
    # within one ulp of its float one. (The walk found "amps", which pint reads as
    # attometer_per_second, and "mrads", millirads of absorbed dose: hence units.txt defines
    # meter_per_second and leaves out radian, and a name with two readings is left to pint.)
    read = 0
    for text, unit in _names_read(prefix):
        read += 1
        root = _root(full, unit)
        value = float(unit.factor)
        assert bits(pint_exact(f"1 {text}", root)) == bits(value), text
        assert abs(pint_float(f"1 {text}", root) - value) <= math.ulp(value), text
    assert read > 10


def test_the_exact_reader_reads_thousands_of_names_itself():
    table = exact_units.table()
    assert {"m", "u", "µ", "k", "M", "milli"} <= set(table.prefixes)
    assert {"H", "henry", "T", "Wb", "ohm", "Ω", "V", "A", "m", "s", "g", "N", "Hz"} <= set(table.units)
    assert sum(1 for prefix in EVERY_PREFIX for _ in _names_read(prefix)) > 4000
    assert table.unit("ms") == table.unit("millisecond") and table.unit("volts") == table.unit("V")
    with pytest.raises(exact_units._Declined):
        table.unit("amps")  # amp + s, or atto + mps: pint decides (attometer_per_second)


# (string, field unit): the docs, the tests and every prefix a config plausibly uses.
DOCUMENTED = [
    ("389 uH", "H"), ("389 µH", "H"), ("389 μH", "H"), ("24.1 mH", "H"), ("1 H", "H"),
    ("1.1 mm", "m"), ("0.1 mm", "m"), ("0.3 mm", "m"), ("7.5 mm", "m"), ("5.3 m", "m"),
    ("2 mm", "m"), ("1 mm", "m"), ("0.8391 mm", "m"), ("838.1 um", "m"), ("0.11 cm", "m"),
    ("10 kHz", "Hz"), ("216 MHz", "Hz"), ("180 MHz", "Hz"), ("22.05 Hz", "Hz"), ("1.2 GHz", "Hz"),
    ("0.87 T", "T"), ("4.5 T", "T"), ("870 mT", "T"), ("1.3 T", "T"),
    ("400 mm^2", "m^2"), ("12 cm^2", "m^2"), ("4e-4 m^2", "m^2"), ("400 mm**2", "m^2"),
    ("400 mm²", "m^2"), ("0.04 dm^2", "m^2"),
    ("0.5 mm/(A*s)", "m/(A*s)"), ("0.5 mm/A/s", "m/(A*s)"), ("500 um/(A*s)", "m/(A*s)"),
    ("0.5 mm / (A * s)", "m/(A*s)"), ("0.5 mm per A per s", "m/(A*s)"),
    ("0.206 V/A", "V/A"), ("206 mV/A", "V/A"), ("0.206 mV/mA", "V/A"),
    ("2 V/mm", "V/m"), ("2000 V/m", "V/m"), ("2 mV/um", "V/m"),
    ("3.3 V", "V"), ("1.65 V", "V"), ("0.3 V", "V"), ("30 V", "V"), ("330 mV", "V"), ("6 V", "V"),
    ("5300 g", "kg"), ("5.3 kg", "kg"), ("530 dag", "kg"),
    ("50 us", "s"), ("50 µs", "s"), ("2 ms", "s"), ("1.8 ms", "s"), ("0.004 s", "s"),
    ("1.5e-3 s", "s"), ("365.6 us", "s"), ("1000 ns", "s"), ("1 sec", "s"),
    ("1.2 A", "A"), ("-2.5 A", "A"), ("+5 A", "A"), ("250 mA", "A"), ("0 A", "A"),
    ("1.945 Ω", "ohm"), ("1.064 ohm", "ohm"), ("1064 mohm", "ohm"), ("1.064 V/A", "ohm"),
    ("11.53 kA/m", "A/m"), ("-900 kA/m", "A/m"), ("900 kAt/m", "A/m"), ("9 A/cm", "A/m"),
    ("42 N/A", "N/A"), ("42 mN/mA", "N/A"), ("-1.2e5 N/m", "N/m"), ("-120 N/mm", "N/m"),
    ("-0.12 kN/mm", "N/m"),
    ("0.02 mH*m", "H*m"), ("20 uH*m", "H*m"), ("2e-5 H m", "H*m"),
    ("9.80665 m/s^2", "m/s^2"), ("9.81 m s^-2", "m/s^2"), ("9810 mm/s^2", "m/s^2"),
    ("2000 1/mm", "1/m"), ("4096 1/A", "1/A"), ("0.4096 1/mA", "1/A"),
    ("0.5 V/(A*s)", "V/(A*s)"), ("500 mV/(A*s)", "V/(A*s)"), ("0.5 Wb/(A*s^2)", "V/(A*s)"),
    ("140", ""), ("1.04", ""), ("9", ""), ("3.5", ""), ("1e1", ""), ("50 %", ""), ("3 mps", "m/s"),
    ("1 Wb", "V*s"), ("1 mWb", "V*s"), ("1 N", "kg*m/s^2"), ("1 kN", "N"), ("1 J", "N*m"),
    ("1 W", "V*A"), ("1 C", "A*s"), ("1 uF", "A*s/V"), ("1 mS", "A/V"),
]


@pytest.mark.parametrize("text, unit", DOCUMENTED, ids=[f"{t} [{u}]" for t, u in DOCUMENTED])
def test_documented_strings_are_read_exactly_without_pint(text, unit):
    fast = exact_units.to_si(units.checked(text), unit)
    assert fast is not None, f"{text!r} should not need pint"
    assert bits(units.to_si(text, unit)) == bits(fast) == bits(pint_exact(text, unit))
    assert abs(fast - reference(text, unit)) <= math.ulp(fast)


@pytest.mark.parametrize("text, unit, si", [
    ("389 uH", "H", 389e-6), ("50 us", "s", 50e-6), ("1.1 mm", "m", 1.1e-3), ("24.1 mH", "H", 24.1e-3),
    ("0.5 mm/(A*s)", "m/(A*s)", 0.5e-3), ("5300 g", "kg", 5.3), ("400 mm^2", "m^2", 400e-6),
    ("10 kHz", "Hz", 10e3)])
def test_a_unit_string_is_the_si_number_it_means(text, unit, si):
    # pint's float registry gives 3.8899999999999997e-04 for "389 uH" and 4.9999999999999996e-05
    # for "50 us": one ulp from the SI number, so a config written with units designed other
    # loops than the same config in SI. The exact reader rounds once.
    assert bits(units.to_si(text, unit)) == bits(si)


PREFIXES = ["", "f", "p", "n", "u", "µ", "μ", "m", "c", "d", "k", "M", "G", "micro", "milli", "kilo"]
SYMBOLS = {"m": "m", "meter": "m", "metre": "m", "s": "s", "second": "s", "A": "A", "amp": "A",
           "g": "kg", "gram": "kg", "V": "V", "volt": "V", "ohm": "ohm", "Ω": "ohm", "H": "H",
           "henry": "H", "T": "T", "tesla": "T", "Wb": "Wb", "weber": "Wb", "N": "N",
           "newton": "N", "Hz": "Hz", "hertz": "Hz", "At": "A", "W": "W", "J": "J", "C": "C",
           "F": "F", "S": "S"}


@pytest.mark.parametrize("prefix", PREFIXES)
def test_every_prefix_of_every_unit_converts_to_the_exact_bit(prefix):
    for symbol, si in SYMBOLS.items():
        for magnitude in ("1", "389", "0.87", "1.1", "-2.5", "6.02e3"):
            text = f"{magnitude} {prefix}{symbol}"
            fast = exact_units.to_si(units.checked(text), si)
            assert fast is not None, text
            assert bits(units.to_si(text, si)) == bits(fast) == bits(pint_exact(text, si)), text
        squared = f"3 {prefix}{symbol}^2"
        assert bits(units.to_si(squared, f"{si}^2")) == bits(pint_exact(squared, f"{si}^2")), squared


# Strings the exact reader does not know: still accepted, through pint's default registry.
ELSEWHERE = [("0.5 inch", "m"), ("0.04 ft", "m"), ("11.7 lb", "kg"), ("1 kgf/A", "N/A"),
             ("600 rpm", "Hz"), ("1 min", "s"), ("30 deg", ""), ("0.5 rad", ""), ("2 mrad", ""),
             ("1 gamma", "T"), ("1 mil", "")]


@pytest.mark.parametrize("text, unit", ELSEWHERE, ids=[t for t, _ in ELSEWHERE])
def test_other_pint_units_are_still_accepted_with_the_same_value(text, unit):
    assert exact_units.to_si(units.checked(text), unit) is None
    assert bits(units.to_si(text, unit)) == bits(reference(text, unit))


# "", "abc" and "1 mm + 1 s" were here too: they are now refused before pint sees them, with
# messages of their own (tests/test_unit_strings.py).
BAD = [("389 uF", "H"), ("389 mm2", "m^2"), ("400 mm2", "m^2"), ("389e-6", "H"), ("1 mm", "H"),
       ("5 kg", ""), ("3 inch", "H"), ("0.5 mm/A", "m/(A*s)"),
       ("0x10 mm", "m"), ("1.1 mm mm", "m"), ("1 degC", "K"), ("10 kHz", "s"),
       ("2 amps", "A"), ("2 mrads", "")]  # pint reads these as attometre/s and millirad (dose)


@pytest.mark.parametrize("text, unit", BAD, ids=[f"{t} [{u}]" for t, u in BAD])
def test_errors_are_reported_as_before(text, unit):
    try:
        reference(text, unit)
    except ValueError as exc:
        expected = str(exc)
    else:
        pytest.fail(f"{text!r} should not convert to {unit}")
    with pytest.raises(ValueError) as raised:
        units.to_si(text, unit)
    assert str(raised.value) == expected  # the exact reader and pint name a dimension alike
    assert ", expected " in expected or "cannot read" in expected
    assert "[" not in expected and "meter" not in expected  # never pint's base units


# Odd strings that are in the grammar of a value: whatever pint made of them before, it still
# makes of them. The other odd strings this list held ("1..5 mm", "1 mm 2", "1,5 mm", "1_000 mm",
# "1 mm # c", "2**3 mm", "1 mm + 1 m", "- 1 mm", "nan mm", "inf mm", "1e999 mm", "mm", "1 mm)",
# "1 mm(", "1 mm**", "'1 mm'", "1 / 0 mm", "1 mm ** mm", "1e", "lambda mm", "True") were read to
# a wrong value or crashed; they are now refused before pint sees them (tests/test_unit_strings.py).
ODD = ["1 u", "1 µ", "1 dimensionless"]


def outcome(convert, text):
    try:
        return bits(convert(text, "m"))
    except Exception as exc:  # compared, whatever it is
        return f"{type(exc).__name__}: {exc}"


@pytest.mark.parametrize("text", ODD)
def test_odd_strings_give_the_same_outcome_as_before(text):
    assert outcome(units.to_si, text) == outcome(reference, text)


@pytest.mark.parametrize("text, unit, message", [
    ("389 uF", "H", "'389 uF' is a capacitance, expected an inductance, e.g. '389 uH'"),
    ("1.1 kg", "m", "'1.1 kg' is a mass, expected a length, e.g. '1.1 mm'"),
    ("3 inch", "H", "'3 inch' is a length, expected an inductance, e.g. '389 uH'"),  # through pint
    ("20 kelvin", "m", "'20 kelvin' is a temperature, expected a length, e.g. '1.1 mm'"),  # through pint
    ("50 us", "m/(A*s)", "'50 us' is a time, expected a value in m/(A*s), e.g. '0.5 mm/(A*s)'"),
    ("1 m/A", "m", "'1 m/A' is a quantity in m/A, expected a length, e.g. '1.1 mm'"),
    ("3.5 mm", "", "'3.5 mm' is a length, expected a plain number (no unit), e.g. '0.5'"),
])
def test_dimension_error_names_both_dimensions_as_units(text, unit, message):
    with pytest.raises(ValueError) as raised:
        units.to_si(text, unit)
    assert str(raised.value) == message


def _probe(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.strip()


def test_pint_is_lazy_and_the_default_registry_is_built_only_when_needed():
    head = "import sys; from levtune.config import units; "
    assert _probe(head + "print('pint' in sys.modules)") == "False"
    assert _probe(head + "units.to_si('389 uH', 'H'); units.to_si('0.5 mm/(A*s)', 'm/(A*s)'); "
                  "print('pint' in sys.modules, units._registry.cache_info().currsize)") == "False 0"
    assert _probe(head + "units.to_si('0.5 inch', 'm'); "
                  "print(units._registry.cache_info().currsize)") == "1"


def test_definitions_file_is_package_data():
    from importlib.resources import files

    assert files("levtune.config").joinpath("units.txt").is_file()
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "config/units.txt" in pyproject["tool"]["setuptools"]["package-data"]["levtune"]


_NAMES = ["mm", "A", "s", "uH", "kHz", "V", "ohm", "mN", "T", "g", "Wb", "um", "ms", "kA"]
_term = st.builds(lambda name, power: name + power, st.sampled_from(_NAMES),
                  st.sampled_from(["", "^2", "**2", "^-1", "^(-2)", "²", "⁻¹", "^3"]))
_expression = st.recursive(_term, lambda inner: st.one_of(
    st.builds(lambda a, op, b: f"{a}{op}{b}", inner, st.sampled_from(["*", "/", " ", " * ", " / ", "·", " per "]), inner),
    st.builds(lambda a: f"({a})", inner)), max_leaves=5)


@given(number=st.sampled_from(["1.5", "389", "-2.5e-3", "0.87", "6.02e3"]), expression=_expression)
@settings(max_examples=300, deadline=None)
def test_unit_expressions_are_read_as_pint_reads_them_exactly(number, expression):
    # Precedence ('*', '/', a space and "per" left to right, a power on the unit or parenthesis
    # before it), powers and prefixes against pint's exact registry: the same bit, or the
    # expression is left to pint (None).
    text = f"{number} {expression}"
    try:
        readable = units.checked(text)
    except ValueError:
        return  # refused by the grammar (a power above 4): not this test's business
    root = str(units._registry().Quantity(text).to_root_units().units).replace("dimensionless", "")
    fast = exact_units.to_si(readable, root)
    assert fast is not None, text
    assert bits(fast) == bits(pint_exact(text, root)), text
