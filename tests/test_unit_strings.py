"""Unit strings are untrusted input:
every value levtune reads through levtune.config.units is checked against the grammar of a value
before pint sees it, so a string either converts to the float pint gives for it, or is refused
with one line saying what is wrong, never an exception of another type, a wrong value or a hang.

Hangs are guarded by a watchdog, not by timed assertions: the reproducers that hung run in a
subprocess with a timeout, and every test of this module runs under faulthandler's watchdog,
which ends the process (and prints where it was) if a test runs for minutes; a signal.alarm
could not interrupt pint's evaluation of 9**9**9, which runs inside one C call.
"""

from __future__ import annotations

import faulthandler
import subprocess
import sys

import pytest
import slow
from conftest import PAPER_CONFIG, ROOT, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pint_reference import bits, expected

from levtune.config import exact_units, parse_config, units
from levtune.errors import ConfigError

WATCHDOG = 300  # seconds: far beyond any test here (each takes well under a second)
SOURCE = PAPER_CONFIG.read_text(encoding="utf-8")


@pytest.fixture(autouse=True)
def watchdog():
    faulthandler.dump_traceback_later(WATCHDOG, exit=True, file=sys.__stderr__)
    yield
    faulthandler.cancel_dump_traceback_later()


# (key, the line of the paper config it replaces); every reproducer replaces one value.
KEYS = {
    "gap_loop.kc": "kc = 3.5",
    "actuator.mass": "mass = 5.3",
    "actuator.gap": "gap = 1.1e-3",
    "drive.dc_link": "dc_link = 30.0",
    "gap_loop.sample_time": "sample_time = 1e-3",
}


def variant(key: str, value: str) -> str:
    """The paper config's text with ``key`` set to the TOML basic string ``value``."""
    old = KEYS[key]
    assert old in SOURCE, old
    escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\x00", "\\u0000")
    return SOURCE.replace(old, f'{old.split(" = ")[0]} = "{escaped}"', 1)


# (id, key, value, words the message must contain). The values that crashed, hung or were read
# to a wrong value before (in the comment: what happened).
REPRODUCERS = [
    ("div-zero", "gap_loop.kc", "1/0", ["'1/0': arithmetic is not allowed in a value, write the number itself"]),  # ZeroDivisionError
    ("open-paren", "gap_loop.sample_time", "(1 s", ["'(1 s': unbalanced parentheses, '(' is never closed"]),  # TokenError
    ("overflow", "gap_loop.sample_time", "10**400 s", ["'10**400 s': arithmetic is not allowed"]),  # OverflowError
    ("close-paren", "actuator.gap", "1 mm)", ["'1 mm)': unbalanced parentheses, ')' without a matching '('"]),  # TokenError
    ("trailing-paren", "actuator.gap", "1 mm(", ["'1 mm(': unbalanced parentheses, '(' is never closed"]),  # TokenError
    ("dangling-power", "actuator.gap", "1 mm**", ["'1 mm**': '**' needs a whole-number exponent after it, e.g. 'mm**2'"]),  # AssertionError
    ("quoted", "actuator.gap", "'1 mm'", ["\"'1 mm'\" contains quotes: write the value without them, e.g. 1 mm"]),  # AssertionError
    ("div-zero-unit", "actuator.gap", "1 / 0 mm", ["'1 / 0 mm': arithmetic is not allowed"]),  # ZeroDivisionError
    ("tower", "gap_loop.kc", "9**9**9", ["'9**9**9': arithmetic is not allowed in a value, write the number itself"]),  # hung
    ("tower-kg", "actuator.mass", "2**2**2**2**2**2 kg", ["'2**2**2**2**2**2 kg': arithmetic is not allowed"]),  # hung
    ("product", "actuator.gap", "2*3 mm", ["'2*3 mm': arithmetic is not allowed"]),  # 6 mm
    ("bare-unit", "actuator.gap", "mm", ["'mm' has no number: write e.g. '1 mm'"]),  # 1 mm
    ("decimal-comma", "drive.dc_link", "30,0 V", ["decimal comma in '30,0 V': write 30.0 V"]),  # 300 V
    ("decimal-comma-kc", "gap_loop.kc", "3,5", ["decimal comma in '3,5': write 3.5"]),  # 35
    ("empty", "actuator.gap", "", ["the value '' is empty: write a number and a unit such as '1.5 mm'"]),
    ("blank", "actuator.gap", "   ", ["the value '   ' is empty"]),  # AssertionError
    ("nul", "actuator.gap", "1\x00 mm", ["'1\\x00 mm' contains a control character (U+0000): remove it"]),  # 1 mm
    ("two-points", "actuator.gap", "1..5 mm", ["'1..5 mm': misplaced '.': a number has one decimal point"]),  # 0.5 mm
    ("number-after-unit", "actuator.gap", "1 mm 2", ["'1 mm 2': one number only"]),  # 2 mm
    ("bare-e", "actuator.gap", "1e", ["'1e': the exponent after 'e' is missing: write e.g. 1e3"]),  # elementary charge
    ("too-long", "actuator.gap", "1" * 80 + " mm", ["is too long (83 characters; a value has at most 64)"]),
    ("separator", "actuator.gap", "1_000 mm", ["digit separator '_' in '1_000 mm': write 1000 mm"]),  # 1 m
    ("sum", "actuator.gap", "1 mm + 1 m", ["'1 mm + 1 m': arithmetic is not allowed"]),  # 1.001 m
    ("nan", "actuator.gap", "nan mm", ["'nan mm' is not a finite number"]),
    ("huge", "actuator.gap", "1e999 mm", ["'1e999 mm': the number is out of range"]),
    ("exponent-too-large", "actuator.gap", "1 mm^5", ["exponent 5 is out of range: an exponent is a whole number from -4 to 4"]),
    ("exponent-of-exponent", "actuator.gap", "1 mm^2^2", ["one exponent per unit"]),
    ("comment", "actuator.gap", "1 mm # c", ["'#' is not allowed in a value"]),
    ("spaced-sign", "actuator.gap", "- 1 mm", ["write the sign next to the number, e.g. '-1 mm'"]),  # -1 mm
]
IDS = [r[0] for r in REPRODUCERS]


@pytest.mark.parametrize("case", REPRODUCERS, ids=IDS)
def test_parse_config_refuses_with_a_message_naming_the_key(case):
    _, key, value, words = case
    with pytest.raises(ConfigError) as raised:
        parse_config(variant(key, value), file="actuator.toml")
    error = raised.value
    assert error.key == key and error.file == "actuator.toml"
    for word in words:
        assert word in error.message, error.message
    assert "\n" not in str(error)


@pytest.mark.parametrize("case", REPRODUCERS, ids=IDS)
def test_cli_prints_one_line_and_exits_2(tmp_path, case):
    _, key, value, words = case
    config = tmp_path / "actuator.toml"
    config.write_text(variant(key, value), encoding="utf-8")
    result = run_cli("design", config)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: {config}: {key}: "), lines[0]
    for word in words:
        assert word in lines[0], lines[0]


# More refusals, at the parser (levtune.config.units.to_si): the odd strings tests/test_units.py
# held, the BAD strings whose message is now the grammar's, and what pint's preprocessor would
# have turned into arithmetic ("1e5 squared" is (1e5)**2, "1 m squared9" is m**29).
REFUSED = [
    ("1,5 mm", "m", "decimal comma in '1,5 mm': write 1.5 mm"),
    ("1,000 mm", "m", "decimal comma in '1,000 mm'"),
    ("1 mm, 2 mm", "m", "',' is not allowed in a value"),
    ("2**3 mm", "m", "arithmetic is not allowed"),
    ("2^3 mm", "m", "arithmetic is not allowed"),
    ("2² mm", "m", "arithmetic is not allowed"),
    ("1 mm ** mm", "m", "'**' needs a whole-number exponent after it"),
    ("1 mm^2.5", "m^2", "an exponent is a whole number from -4 to 4"),
    ("1 (((mm^2)^2)^2)", "m^8", "a unit's power is at most 4"),
    ("inf mm", "m", "'inf mm' is not a finite number"),
    ("1e308 km", "m", "'1e308 km' is out of range"),
    ("lambda mm", "m", "'lambda mm' has no number"),
    ("True", "", "'True' is not a number: the value needs a number, e.g. 0.5"),
    ("abc", "m", "'abc' has no number: the value needs a number with a unit, e.g. '1.1 mm'"),
    ("heavy", "kg", "'heavy' has no number: the value needs a number with a unit, e.g. '5.3 kg'"),
    ("kg", "kg", "'kg' has no number: write e.g. '1 kg'"),  # a unit of the key's dimension
    ("mm", "kg", "'mm' has no number: the value needs a number with a unit, e.g. '5.3 kg'"),
    ("(1) s", "s", "'(1) s' does not start with a number"),
    ("1 mm + 1 s", "m", "arithmetic is not allowed"),
    ("1e5 squared", "", "arithmetic is not allowed"),
    ("1E200squared", "", "arithmetic is not allowed"),
    ("1 m squared9", "m^2", "'squared9' is not a unit name"),
    ("1 m/", "m", "a unit is missing at the end"),
    ("1 ()", "m", "empty parentheses"),
    ("1 m⁻", "1/m", "'⁻' needs a superscript exponent"),
    ("1\u00a0mm", "m", "contains a special space (U+00A0)"),
    ("1 mm\n", "m", "contains a control character (U+000A)"),
    ("1\u200bmm", "m", "contains a control character (U+200B)"),
    ("−1 mm", "m", "write the minus sign '−' as '-'"),
    ("0x10 mm", "m", "'x10' is not defined"),  # left to pint, which names the unknown unit
]


@pytest.mark.parametrize("text, unit, words", REFUSED, ids=[t for t, _, _ in REFUSED])
def test_refused_strings_say_what_is_wrong(text, unit, words):
    with pytest.raises(ValueError) as raised:
        units.to_si(text, unit)
    assert words in str(raised.value)
    assert "\n" not in str(raised.value)


def test_long_values_are_cut_in_the_message():
    value = "9" * 500 + " mm"
    with pytest.raises(ValueError) as raised:
        units.to_si(value, "m")
    message = str(raised.value)
    assert "is too long (503 characters" in message
    assert len(message) < 160 and "9" * 90 not in message


HANGS = [("gap_loop.kc", "9**9**9"), ("actuator.mass", "2**2**2**2**2**2 kg"),
         ("gap_loop.kc", "9**9**9**9"), ("actuator.gap", "10**10**10 mm")]


@pytest.mark.parametrize("key, value", HANGS, ids=[v for _, v in HANGS])
def test_values_that_hung_return_at_once_in_a_subprocess(key, value):
    # A subprocess with a timeout: pint's evaluation of an exponent tower cannot be interrupted
    # from Python. TimeoutExpired is the failure.
    probe = ("import sys\nfrom levtune.config import parse_config\nfrom levtune.errors import ConfigError\n"
             "try:\n    parse_config(sys.stdin.read())\nexcept ConfigError as e:\n    print(e.key)\n")
    result = subprocess.run([sys.executable, "-c", probe], input=variant(key, value), text=True,
                            capture_output=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == key


# Every command-line entry point into the parser gives the same clean error.

def test_timer_clock_is_refused_cleanly(tmp_path):
    out = tmp_path / "x.h"
    for value in ("9**9**9", "1/0", "216,0 MHz", "MHz", "(216 MHz"):
        result = run_cli("export-header", PAPER_CONFIG, "--target", "stm32", "--timer-clock", value, "-o", out)
        assert result.returncode == 2, (value, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
        assert "--timer-clock" in lines[0] and repr(value) in lines[0], lines[0]
        assert not out.exists()
    result = run_cli("export-header", PAPER_CONFIG, "--target", "stm32", "--timer-clock", "216 MHz", "-o", out)
    assert result.returncode == 0, result.stderr


def write_csv(path):
    rows = "\n".join(f"{x}, {50.0 / (1 + 0.3 * x):.9g}" for x in range(0, 13))
    path.write_text("gap [mm], inductance [mH]\n" + rows + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("option, value", [
    ("--gap-unit", "9**9**9"), ("--gap-unit", "1/0"), ("--gap-unit", "mm)"), ("--gap-unit", "'mm'"),
    ("--gap-range", "0 mm,9**9**9"), ("--gap-range", "0 mm,1/0"), ("--gap-range", "(0 mm,12 mm"),
    ("--gap-range", "mm,12 mm"), ("--gap-range", "-inf,inf"), ("--gap-range", "1_0,12"),
    ("--gap-range", "0x1,12"),
])
def test_fit_inductance_options_are_refused_cleanly(tmp_path, option, value):
    data = write_csv(tmp_path / "L.csv")
    result = run_cli("fit-inductance", data, option, value)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr and result.stdout == "", result.stderr
    assert str(data) in lines[0], lines[0]
    assert run_cli("fit-inductance", data).returncode == 0


@pytest.mark.parametrize("cell", ["inf", "nan", "1_0", "0x10", "1e999"])
def test_csv_cells_are_plain_finite_numbers(tmp_path, cell):
    # float() reads all of these; a cell of a measured profile is a decimal number
    data = tmp_path / "L.csv"
    data.write_text(f"gap [mm], inductance [mH]\n0, 50\n1, 40\n2, {cell}\n3, 30\n", encoding="utf-8")
    result = run_cli("fit-inductance", data)
    assert result.returncode == 2 and f"{cell!r} is not a number" in result.stderr, result.stderr


@pytest.mark.parametrize("value, words", [("216_000_000", "digit separator"), ("inf", "not a finite number"),
                                          ("nan", "not a finite number")])
def test_timer_clock_is_a_plain_number_or_a_frequency(value, words):
    result = run_cli("export-header", PAPER_CONFIG, "--target", "stm32", "--timer-clock", value, "-o", "-")
    assert result.returncode == 2 and words in result.stderr and "--timer-clock" in result.stderr, result.stderr


def test_fit_inductance_header_units_are_refused_cleanly(tmp_path):
    data = tmp_path / "L.csv"
    data.write_text("gap [2**2**2**2**2], inductance [mH]\n0, 50\n1, 40\n2, 35\n3, 30\n", encoding="utf-8")
    result = run_cli("fit-inductance", data)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert "arithmetic is not allowed" in result.stderr and len(result.stderr.strip().splitlines()) == 1


# The property: for any text, the parser returns a finite float or raises the clean ValueError.

FRAGMENTS = ["1", "9", "0", "400", "1.5", ".", "e", "E", "e5", "1e308", "**", "^", "*", "/", "+", "-",
             "(", ")", " ", "\t", "mm", "m", "kg", "uH", "µ", "μ", "Ω", "Ki", "%", "°", "²", "⁻", "¹",
             "·", ",", "'", '"', "\x00", "\n", "\u200b", "per", "squared", "sq", "cubed", "1/",
             "lambda", "nan", "inf", "_", "#", "j", "0x"]
texts = st.one_of(
    st.text(),
    st.text(min_size=50, max_size=400),
    st.lists(st.sampled_from(FRAGMENTS), max_size=40).map("".join),
    st.integers(1, 30).map(lambda n: "(" * n + "1 m" + ")" * n),
    st.integers(1, 30).map(lambda n: "1 " + "(" * n + "m" + ")^2" * n),
    st.integers(1, 20).map(lambda n: "**".join(["9"] * n)),
    st.integers(1, 20).map(lambda n: "1 m" + "^2" * n),
)
TARGETS = ["", "m", "H", "kg", "m^2", "m/(A*s)", "Hz"]


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=texts, unit=st.sampled_from(TARGETS))
def test_any_text_gives_a_float_or_the_clean_error(text, unit):
    try:
        value = units.to_si(text, unit)
    except ValueError as exc:
        message = str(exc)
        assert message and "\n" not in message and len(message) < 600, message
    else:
        assert isinstance(value, float) and value == value and abs(value) != float("inf")


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=texts)
def test_any_text_in_a_config_gives_a_config_or_a_config_error(text):
    try:
        parse_config(variant("actuator.gap", text), file="a.toml")
    except ConfigError as exc:
        assert exc.file == "a.toml", str(exc)


# The accepted grammar: a table of valid strings parses to the value pint gives for it.

def reference(text: str, unit: str) -> float:
    """The value levtune must give for the string as written (tests/pint_reference.py)."""
    return expected(text, unit)


VALID = [
    ("1.1 mm", "m"), ("0.5 mm/(A*s)", "m/(A*s)"), ("400 mm^2", "m^2"), ("10 kHz", "Hz"),
    ("-3.5e-2 A", "A"), ("5300 g", "kg"), ("389 uH", "H"), ("389 µH", "H"), ("389 μH", "H"),
    ("0.87 T", "T"), ("1.945 Ω", "ohm"), ("216 MHz", "Hz"), ("400 mm**2", "m^2"), ("400 mm²", "m^2"),
    ("9.81 m s^-2", "m/s^2"), ("9.81 m*s**-2", "m/s^2"), ("9.81 m s⁻²", "m/s^2"), ("1 m^(2)", "m^2"),
    ("1 m^ 2", "m^2"), ("2000 1/mm", "1/m"), ("0.5 mm per A per s", "m/(A*s)"), ("2e-5 H m", "H*m"),
    ("0.5 Wb/(A*s^2)", "V/(A*s)"), ("1 (mm/s)^2", "m^2/s^2"), ("+5 A", "A"), (".5 mm", "m"),
    ("5. mm", "m"), ("1.5E+3 mm", "m"), ("5mm", "m"), ("2/mm", "1/m"), (" 1.5 mm ", "m"),
    ("1.5\tmm", "m"), ("50 %", ""), ("3.5", ""), ("140", ""), ("1e1", ""), ("1.04", ""),
    ("0.5 inch", "m"), ("600 rpm", "Hz"), ("1 mm squared", "m^2"), ("5eV", "J"), ("1 mm·s", "m*s"),
    ("1e-300 m", "m"), ("1e300 m", "m"), ("0 A", "A"), ("-0 A", "A"),
]


@pytest.mark.parametrize("text, unit", VALID, ids=[f"{t} [{u}]" for t, u in VALID])
def test_valid_strings_parse_to_the_pint_value(text, unit):
    assert bits(units.to_si(text, unit)) == bits(reference(text, unit))


def test_leading_zeros_are_read_as_the_number():
    # pint read "007 mm" as 0 * 7 mm (Python's tokenizer refuses leading zeros): now 7 mm.
    assert units.to_si("007 mm", "m") == units.to_si("7 mm", "m")
    assert units.to_si("00.5 mm", "m") == units.to_si("0.5 mm", "m")


def definitions():
    """The prefixes and unit names (with aliases) of units.txt."""
    prefixes, names = [""], []
    for line in exact_units.DEFINITIONS.read_text(encoding="utf-8").splitlines():
        line = line.split("#")[0].strip()
        if not line:
            continue
        parts = [p.strip() for p in line.split("=")]
        if parts[0].endswith("-"):
            prefixes += [p[:-1] for p in parts if p.endswith("-") and p != "-"]
            prefixes += [p for p in parts[2:] if p == "_"]
        else:
            names += [parts[0]] + [p for p in parts[2:] if not p.startswith("[")]
    return [p for p in prefixes if p != "_"], names  # "_" (semi-) is no prefix anyone writes


def test_units_txt_is_read_as_expected():
    prefixes, names = definitions()
    assert {"", "m", "u", "µ", "μ", "k", "M", "milli", "micro", "kilo", "Ki"} <= set(prefixes)
    assert {"meter", "m", "second", "s", "henry", "H", "ohm", "Ω", "tesla", "T", "%", "mps"} <= set(names)


# the default run: no prefix, the SI symbols and names around the units levtune's configs use,
# the three spellings of micro and a binary prefix; -m slow: all of units.txt's 73 prefixes
COMMON_PREFIXES = ["", "u", "µ", "μ", "micro", "m", "milli", "k", "kilo", "M", "da", "Ki"]


@pytest.mark.parametrize("prefix", slow.split(definitions()[0], COMMON_PREFIXES))
def test_every_unit_of_units_txt_with_every_prefix_parses_to_the_pint_value(prefix):
    _, names = definitions()
    for name in names:
        if prefix and name == "%":
            continue
        text = f"1.5 {prefix}{name}"
        try:
            expected = bits(reference(text, ""))
        except ValueError as exc:  # a dimension error: read in the root units instead
            expected = str(exc)
        try:
            got = bits(units.to_si(text, ""))
        except ValueError as exc:
            got = str(exc)
        assert got == expected, text
        root = units._registry().get_root_units(f"{prefix}{name}")[1]
        assert bits(units.to_si(text, str(root))) == bits(reference(text, str(root))), text


def test_the_check_needs_no_pint():
    probe = ("import sys; from levtune.config import units; units.checked('389 uH'); "
             "print('pint' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
    refused = ("import sys; from levtune.config import units\ntry:\n    units.to_si('9**9**9', '')\n"
               "except ValueError:\n    print('pint' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", refused], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"  # refused before pint is even imported


def test_a_config_in_unit_strings_designs_exactly_as_in_si(tmp_path, monkeypatch):
    # The startup benchmark's copy of the paper config, with mass, gap, remanence, R, L, the PWM
    # frequency, the sample time and a gain written as unit strings: the exact reader gives the
    # SI numbers themselves, so the design is the same to the last byte (pint's float registry
    # gave "389 uH" and "50 us" one ulp off).
    import importlib.util

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))  # as when run as a script: its helpers beside it
    spec = importlib.util.spec_from_file_location("bench_startup", ROOT / "benchmarks" / "bench_startup.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    with_units = run_cli("design", bench.unit_string_config(tmp_path), "--json")
    in_si = run_cli("design", PAPER_CONFIG, "--json")
    assert with_units.returncode == in_si.returncode == 0
    assert with_units.stdout == in_si.stdout
