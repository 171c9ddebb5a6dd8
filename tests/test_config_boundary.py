"""A config is untrusted input: bad input never crashes, hangs or passes silently. Each
reproducer gives one ConfigError naming the file and the key (exit 2 through the CLI, one "error:" line, no traceback, no output file)."""

from __future__ import annotations

import os
import subprocess
import sys
import typing

import pytest
from conftest import CONFIGS, PAPER_CONFIG, run_cli, run_cli_subprocess
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

PAPER = PAPER_CONFIG.read_text(encoding="utf-8")
PD = (CONFIGS / "ahmed2016-pd.toml").read_text(encoding="utf-8")
OBS = (CONFIGS / "ahmed2016-observer-dob.toml").read_text(encoding="utf-8")
BOM = "\ufeff"
TURNS_LINE = PD[:PD.index("turns = 400")].count("\n") + 1
SENSORS = "\n[sensors]\nadc_bits = 12\n[sensors.gap]\ncounts_per_metre = 1e6\n"


def edit(source: str, old: str, new: str) -> str:
    assert old in source, old
    return source.replace(old, new, 1)


def in_section(source: str, section: str, old: str, new: str) -> str:
    """``source`` with the first ``old`` after the header ``section`` replaced by ``new``."""
    start = source.index(section)
    assert old in source[start:], (section, old)
    return source[:start] + source[start:].replace(old, new, 1)


CASES = [
    # (id, config text, key named in the message ("" = the file), words the message contains)
    ("bool-int-valued-float", edit(PD, "turns = 400", "turns = true"), "actuator.coil.turns",
     ["turns = true: a boolean, expected a number"]),
    ("bool-time", in_section(OBS, "[dob]", "tau = 0.01", "tau = false"), "dob.tau",
     ["tau = false: a boolean, expected a number"]),
    ("bool-array-element", edit(PAPER, "current_limits = [-2.5, 5.0]", "current_limits = [true, 5.0]"),
     "drive.current_limits.0", ["current_limits[0] = true: a boolean"]),
    ("bool-int", PAPER + SENSORS.replace("adc_bits = 12", "adc_bits = true"), "sensors.adc_bits",
     ["adc_bits = true: a boolean, expected a number"]),
    ("bool-plain-float", edit(PAPER, "max_peak_sensitivity = 3.1", "max_peak_sensitivity = true"),
     "requirements.max_peak_sensitivity", ["max_peak_sensitivity = true: a boolean, expected a number"]),
    ("bool-angle", edit(PAPER, 'min_phase_margin = "20 deg"', "min_phase_margin = true"),
     "requirements.min_phase_margin", ["a boolean, expected a number"]),
    ("bool-decibel", edit(PAPER, 'min_gain_margin_lower = "6 dB"', "min_gain_margin_lower = false"),
     "requirements.min_gain_margin_lower", ["a boolean, expected a number"]),
    ("huge-integer", edit(PD, "turns = 400", "turns = " + "4" * 4301), "",
     ["integer of more than 4300 digits", f"(line {TURNS_LINE})"]),
    ("huge-integer-underscores", edit(PD, "turns = 400", "turns = 1_" + "0" * 4400), "",
     ["integer of more than 4300 digits", f"(line {TURNS_LINE})"]),
    ("huge-hex-integer", edit(PAPER, "mass = 5.3", "mass = 0x" + "f" * 5000), "actuator.mass",
     ["an integer of 20000 bits"]),
    ("deep-arrays", edit(PAPER, "mass = 5.3", "mass = " + "[" * 1200 + "]" * 1200), "",
     ["nested too deeply"]),
    ("deep-inline-tables", PAPER + "deep = " + "{a = " * 1200 + "1" + "}" * 1200 + "\n", "",
     ["nested too deeply"]),
    ("deep-tables", PAPER + "[" + ".".join(["a"] * 100_000) + "]\n", "",
     ["more than 32 parts", f"(line {PAPER.count(chr(10)) + 1})"]),
    ("deep-dotted-key", PAPER + ".".join(['"a"'] * 5000) + " = 1\n", "", ["more than 32 parts"]),
    ("too-large", PAPER + ("#" * 1000 + "\n") * 1100, "", ["larger than 1 MiB"]),
    ("huge-value-echo", edit(PAPER, 'model = "hybrid-circuit"', 'model = "' + "x" * 1_000_000 + '"'),
     "actuator.model", ["(1000000 characters)", "'hybrid-circuit'"]),
    ("huge-unit-string-echo", edit(PAPER, "mass = 5.3", 'mass = "' + "5" * 1_000_000 + ' kg"'),
     "actuator.mass", ["too long"]),
    ("huge-prefix-echo", PAPER + '\n[export]\nprefix = "' + "p" * 100_000 + '"\n', "export.prefix",
     ["(100000 characters)", "C identifier prefix"]),
    ("huge-unknown-key", edit(PAPER, "mass = 5.3", "mass = 5.3\n" + "k" * 100_000 + " = 1"),
     "actuator.'kkkk", ["(100000 characters)", "unknown key"]),
    ("newline-in-key", edit(PAPER, "mass = 5.3", 'mass = 5.3\n"ma\\nss" = 1'), "actuator.'ma\\nss'",
     ["unknown key"]),
    ("section-check-names-key", PAPER + SENSORS.replace("counts_per_metre = 1e6", "gain = 1e3"),
     "sensors.adc_reference", ["needs adc_reference"]),
    ("section-check-zero-sensitivity", PAPER + SENSORS.replace("1e6", "0"),
     "sensors.gap.counts_per_metre", ["must not be 0"]),
    ("nul", edit(PAPER, "mass = 5.3", "mass = 5.3\0"), "", ["TOML syntax error", "line"]),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_load_config_gives_one_clear_error(tmp_path, case):
    from levtune.config import load_config
    from levtune.errors import ConfigError

    _, text, key, words = case
    path = tmp_path / "actuator.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: "), message[:300]
    if key:
        assert f": {key}" in message, message[:300]
        assert caught.value.key.startswith(key.split("'")[0].rstrip(".")), caught.value.key[:100]
    for word in words:
        assert word in message, message[:300]
    assert len(message) - len(str(path)) < 300, message[:400]
    assert "\n" not in message


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_cli_gives_one_error_line(tmp_path, case):
    _, text, key, words = case
    path = tmp_path / "actuator.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "out.toml"
    result = run_cli("design", path, "-o", out)
    assert_refused(result, path, out)
    for word in words:
        assert word in result.stderr, result.stderr[:300]


def assert_refused(result, path, out=None):
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}"), result.stderr[:500]
    if out is not None:
        assert not out.exists()
        assert not list(out.parent.glob(f".{out.name}.*"))


# --- Byte-order mark --------------------------------------------------------------------------


def test_config_with_bom_loads_as_without(tmp_path):
    from levtune.config import load_config

    path = tmp_path / "actuator.toml"
    path.write_bytes(BOM.encode("utf-8") + PAPER.encode("utf-8"))
    assert load_config(path) == load_config(PAPER_CONFIG)
    windows = tmp_path / "windows.toml"
    windows.write_bytes(BOM.encode("utf-8") + PAPER.replace("\n", "\r\n").encode("utf-8"))
    assert load_config(windows) == load_config(PAPER_CONFIG)


def test_parse_config_drops_bom():
    from levtune.config import load_config, parse_config

    assert parse_config(BOM + PAPER) == load_config(PAPER_CONFIG)


def test_csv_with_bom_reads_its_first_column(tmp_path):
    from levtune.files import read_text

    csv = "gap [mm],inductance [mH]\n1,50\n2,40\n3,35\n4,30\n6,25\n"
    plain, marked = tmp_path / "plain.csv", tmp_path / "marked.csv"
    plain.write_text(csv, encoding="utf-8")
    marked.write_bytes(BOM.encode("utf-8") + csv.encode("utf-8"))
    assert read_text(marked) == read_text(plain) == csv
    with_bom = run_cli("fit-inductance", marked)
    assert with_bom.returncode == 0, with_bom.stderr
    assert with_bom.stdout == run_cli("fit-inductance", plain).stdout


# --- Files that are not regular files, and size caps -----------------------------------------

PROBE = """import sys
from levtune.config import load_config
from levtune.errors import ConfigError
try:
    load_config(sys.argv[1])
except ConfigError as exc:
    print(exc)
    sys.exit(2)
"""


def _special_files(tmp_path):
    fifo = tmp_path / "config.fifo"
    os.mkfifo(fifo)
    return [(fifo, "named pipe (FIFO)"), ("/dev/zero", "a device"), (tmp_path, "is a directory")]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")
def test_special_files_are_refused_without_reading(tmp_path):
    # Watchdog: a blocked open (FIFO) or an endless read (/dev/zero) fails by the timeout
    # instead of hanging the suite.
    for path, words in _special_files(tmp_path):
        probe = subprocess.run([sys.executable, "-c", PROBE, str(path)], capture_output=True,
                               text=True, timeout=60)
        assert probe.returncode == 2, probe.stderr
        assert probe.stdout.startswith(f"{path}: ") and words in probe.stdout, probe.stdout
        assert "regular file" in probe.stdout or "directory" in probe.stdout
        result = run_cli_subprocess("design", path, "-o", tmp_path / "out.toml")
        assert_refused(result, path, tmp_path / "out.toml")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")
def test_special_csv_inputs_are_refused(tmp_path):
    fifo = tmp_path / "points.fifo"
    os.mkfifo(fifo)
    for path in (fifo, "/dev/zero"):
        result = run_cli_subprocess("fit-inductance", path)
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
        assert "not a regular file" in result.stderr


def test_read_text_caps_its_size(tmp_path):
    from levtune.errors import ConfigError
    from levtune.files import CONFIG_SIZE_LIMIT, DATA_SIZE_LIMIT, read_text

    assert CONFIG_SIZE_LIMIT == 1 << 20 and DATA_SIZE_LIMIT == 64 << 20
    path = tmp_path / "big.txt"
    path.write_bytes(b"a" * 1001)
    assert read_text(path, limit=1001) == "a" * 1001
    with pytest.raises(ConfigError, match="larger than 1000 bytes"):
        read_text(path, limit=1000)
    config = tmp_path / "big.toml"
    config.write_bytes(b"#" * (CONFIG_SIZE_LIMIT + 1))
    from levtune.config import load_config

    with pytest.raises(ConfigError, match="larger than 1 MiB"):
        load_config(config)
    assert len(read_text(config)) == CONFIG_SIZE_LIMIT + 1  # a data file may be bigger


def test_read_text_not_utf8(tmp_path):
    from levtune.errors import ConfigError
    from levtune.files import read_text

    path = tmp_path / "latin1.toml"
    path.write_bytes(b"# ok\nname = \"M\xfcller\"\n")
    with pytest.raises(ConfigError, match=r"not UTF-8 text \(byte 0xfc on line 2\)"):
        read_text(path)


# --- Every numeric field refuses a boolean ---------------------------------------------------


def _sections():
    from pydantic import BaseModel

    from levtune.config import Config
    from levtune.config.fields import model_of

    seen, todo = [], [Config]
    while todo:
        model = todo.pop()
        if model in seen:
            continue
        seen.append(model)
        for field in model.model_fields.values():
            sub = model_of(field.annotation)
            if sub is not None and issubclass(sub, BaseModel):
                todo.append(sub)
    return seen


def _boolean_for(annotation):
    """A value of the shape ``annotation`` wants with a boolean where a number goes, or None
    if the annotation holds no number."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation in (float, int):
        return True
    if origin is typing.Annotated:
        return _boolean_for(args[0])
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        for arg in args:
            value = _boolean_for(arg)
            if value is not None:
                return value
        return None
    if origin is list:
        inner = _boolean_for(args[0])
        return None if inner is None else [inner]
    if origin is tuple:
        inner = [_boolean_for(a) for a in args]
        return None if all(v is None for v in inner) else [v if v is not None else 1.0 for v in inner]
    return None


def test_every_numeric_field_refuses_a_boolean():
    from pydantic import ValidationError

    checked = []
    for model in _sections():
        for name, field in model.model_fields.items():
            value = _boolean_for(field.annotation)
            if value is None:
                continue
            try:
                model.model_validate({name: value})
            except ValidationError as exc:
                kinds = {e["type"] for e in exc.errors() if e["loc"][:1] == (name,)}
            else:
                kinds = set()
            assert kinds == {"bool_for_number"}, (model.__name__, name, kinds)
            checked.append(f"{model.__name__}.{name}")
    assert len(checked) > 50 and "Coil.turns" in checked and "Sensors.adc_bits" in checked


# --- Random mutations of a bundled config ----------------------------------------------------

LINES = PAPER.splitlines(keepends=True)
INSERTS = [
    "turns = true\n", "mass = false\n", "x = " + "7" * 4400 + "\n", "y = " + "[" * 1100 + "]" * 1100 + "\n",
    "z = " + "{a = " * 1100 + "1" + "}" * 1100 + "\n", "[" + ".".join(["a"] * 2000) + "]\n",
    "\0", BOM, "[actuator]\n", "mass = 1e400\n", 'gap = "1 mm"\n', "= 1\n", "[[gap_loop]]\n",
    "name = '''\n", "kc = nan\n", "kc = 0x" + "f" * 4000 + "\n",
]


@st.composite
def mutated(draw):
    lines = list(LINES)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["delete", "duplicate", "insert", "boolean", "prefix"]))
        i = draw(st.integers(0, len(lines) - 1))
        if op == "delete" and len(lines) > 1:
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "insert":
            lines.insert(i, draw(st.sampled_from(INSERTS)))
        elif op == "boolean" and "=" in lines[i]:
            lines[i] = lines[i].split("=", 1)[0] + "= " + draw(st.sampled_from(["true", "false"])) + "\n"
        elif op == "prefix":
            lines[i] = draw(st.sampled_from([BOM, "\0", "\r", "\ufffe"])) + lines[i]
    return "".join(lines)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(text=mutated())
def test_mutated_configs_load_or_raise_config_error(tmp_path, text):
    from levtune.config import Config, load_config, parse_config
    from levtune.config.messages import MAX_PROBLEMS
    from levtune.errors import ConfigError

    path = tmp_path / "mutated.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    for load in (lambda: parse_config(text, file=str(path)), lambda: load_config(path)):
        try:
            config = load()
        except ConfigError as exc:
            # one line, or the count and then one line per problem (at most MAX_PROBLEMS)
            lines = str(exc).split("\n")
            assert lines[0].startswith(f"{path}: "), lines
            if len(lines) > 1:
                assert lines[0] == f"{path}: {len(exc.problems) + exc.unlisted} problems:"
                assert len(lines) - 1 == len(exc.problems) + bool(exc.unlisted) <= MAX_PROBLEMS + 1
            assert all(len(line) < len(str(path)) + 400 for line in lines), str(exc)[:500]
        else:
            assert isinstance(config, Config)


def test_boolean_refusal_keeps_bounds_and_schema():
    # The refusal runs before the bounds, which still apply and still show in the JSON Schema.
    from levtune.config import json_schema, parse_config
    from levtune.errors import ConfigError

    with pytest.raises(ConfigError, match="sensors.adc_bits: invalid value 0: Input should be greater"):
        parse_config(PAPER + SENSORS.replace("adc_bits = 12", "adc_bits = 0"))
    with pytest.raises(ConfigError, match="max_peak_sensitivity: invalid value -1.0"):
        parse_config(edit(PAPER, "max_peak_sensitivity = 3.1", "max_peak_sensitivity = -1.0"))
    defs = json_schema()["$defs"]
    assert defs["Sensors"]["properties"]["adc_bits"]["anyOf"][0]["maximum"] == 32
    assert defs["Requirements"]["properties"]["max_peak_sensitivity"]["anyOf"][0]["exclusiveMinimum"] == 0
