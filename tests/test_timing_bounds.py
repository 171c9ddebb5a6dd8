"""Extreme numbers never crash, hang or allocate without bound:
sample times and time constants are validated against each other and against the plant's own
time scale at the config boundary, the lifted model is computed by repeated squaring, two sample
times one rounding step apart are one, every command handles every design kind, and a bug is one
line that says so (exit 2), never a traceback."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import CONFIGS, PAPER_CONFIG, run_cli

PAPER = PAPER_CONFIG.read_text(encoding="utf-8")
OBSERVER_DOB = (CONFIGS / "ahmed2016-observer-dob.toml").read_text(encoding="utf-8")


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _write(tmp_path, text: str):
    path = tmp_path / "variant.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _refused(tmp_path, text: str, key: str, *words: str, command=("design",)):
    path = _write(tmp_path, text)
    # a watchdog, not a timed assertion: a hang fails here instead of blocking the suite
    result = subprocess.run([sys.executable, "-m", "levtune", command[0], str(path), *command[1:]],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}: {key}: "), result.stderr
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


GAP_T = "sample_time = 1e-3                # s (Table 2)"
CURRENT_T = "sample_time = 50e-6               # s (Table 2)"


@pytest.mark.parametrize("old, new, key, words", [
    (GAP_T, "sample_time = 1e308", "gap_loop.sample_time", ["magnitudes levtune computes with"]),
    (GAP_T, "sample_time = 2.5", "gap_loop.sample_time", ["less than or equal to 1"]),
    (GAP_T, "sample_time = 1e40", "gap_loop.sample_time", []),
    (GAP_T, "sample_time = 9223372036854775807", "gap_loop.sample_time", []),
    (CURRENT_T, "sample_time = 1e-12", "current_loop.sample_time", ["greater than or equal to"]),
    ("tn_over_tv = 9", "tn_over_tv = 5e-324", "gap_loop.tn_over_tv", []),
    (CURRENT_T, "sample_time = 5e-7", "gap_loop.sample_time", ["at most 1000 current samples"]),
    ("mass = 5.3 ", "mass = 1e-12 ", "gap_loop.sample_time", ["unstable pole", "choose a sample time"]),
])
def test_extreme_timing_is_refused_with_its_key(tmp_path, old, new, key, words):
    _refused(tmp_path, _edit(PAPER, old, new), key, *words)


DOB_TAU = "tau = 0.01                        # s, tau_Q (Table 4.3)"
OBSERVER_TAU = "tau = 0.012                       # s, tau_O (Table 4.3; ERRATA 001-7)"
CURRENT_TAU = "tau = 0.01                        # s, tau_c (Table 4.3)"


@pytest.mark.parametrize("section, value, key", [
    (DOB_TAU, "tau = 1e-9", "dob.tau"),
    (OBSERVER_TAU, "tau = 1e3", "observer.tau"),
])
def test_time_constants_far_from_the_sample_time_are_refused(tmp_path, section, value, key):
    line = _refused(tmp_path, _edit(OBSERVER_DOB, section, value), key, "sample periods", "choose")
    assert "between" in line


def test_tau_rule_names_every_loop(tmp_path):
    from levtune.config import ConfigError, parse_config

    for old, new, key in [(CURRENT_TAU, "tau = 1e-9", "current_loop.tau"),
                          (DOB_TAU, "tau = 1e-9", "dob.tau"), (OBSERVER_TAU, "tau = 1e3", "observer.tau")]:
        with pytest.raises(ConfigError) as err:
            parse_config(_edit(OBSERVER_DOB, old, new))
        assert err.value.key == key


def test_sample_times_one_rounding_step_apart_are_one(tmp_path):
    # A reproducer: "50 us" is 4.9999999999999996e-05 after pint,
    # the gap loop's 50e-6 is 5e-05; every block must run at one period.
    from levtune.config import load_config

    text = _edit(_edit(PAPER, CURRENT_T, 'sample_time = "50 us"'), GAP_T, "sample_time = 50e-6")
    path = _write(tmp_path, text)
    config = load_config(path)
    assert config.gap_loop.sample_time == config.current_loop.sample_time  # exactly, one value
    result = run_cli("export-header", path, "--target", "stm32", "-o", "-", "--force")
    assert result.returncode == 0, result.stderr
    assert "LEVTUNE_GAP_" in result.stdout


def test_sweep_kc_on_every_design_kind(tmp_path):
    for path in sorted(CONFIGS.glob("*.toml")):
        result = run_cli("sweep-kc", path)
        if "oscillator-pid" in path.read_text(encoding="utf-8"):
            assert result.returncode == 0, result.stderr
        else:
            assert result.returncode == 2 and "has no K_c" in result.stderr, result.stderr
            assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args", [("--kc", "1e308"), ("--from", "1e308"), ("--to", "-1e308"), ("--kc", "2,1e5")])
def test_sweep_kc_refuses_overflowing_kc(args):
    result = run_cli("sweep-kc", PAPER_CONFIG, *args)
    assert result.returncode == 2 and args[0] in result.stderr, result.stderr


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 6), factor=st.integers(1, 1000), seed=st.integers(0, 2**32 - 1))
def test_lift_by_repeated_squaring_equals_stepping(n, factor, seed):
    from levtune.loop.lti import lift, ss

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A /= 1.01 * max(1.0, np.max(np.abs(np.linalg.eigvals(A))))
    B = rng.normal(size=(n, 2))
    lifted = lift(ss(A, B, np.eye(n), np.zeros((n, 2)), 1e-4), factor)
    P, S = np.eye(n), np.zeros_like(B)
    for _ in range(factor):  # the definition, step by step
        S, P = S + P @ B, P @ A
    scale = max(1.0, np.max(np.abs(P)))
    np.testing.assert_allclose(lifted.A, P, atol=1e-11 * scale)
    np.testing.assert_allclose(lifted.B, S, atol=1e-11 * max(1.0, np.max(np.abs(S))))
    assert lifted.dt == pytest.approx(1e-4 * factor)


def test_an_unexpected_exception_is_one_line_and_exit_2(monkeypatch, tmp_path):
    from click.testing import CliRunner

    from levtune import cli
    from levtune.pipeline import run as pipeline_run

    def broken(*args, **kwargs):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(pipeline_run, "design", broken)
    monkeypatch.delenv("LEVTUNE_TRACEBACK", raising=False)
    with CliRunner().isolation() as (out, err, _):
        code = cli.run(["design", str(PAPER_CONFIG)])
        sys.stderr.flush()
        stderr = err.getvalue().decode()
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"internal error: {PAPER_CONFIG}: RuntimeError: boom second line")
    assert "report it" in lines[0] and "Traceback" not in stderr


@pytest.mark.parametrize("old, new, refused", [
    ("mass = 5.3 ", "mass = 1e308 ", True), ("mass = 5.3 ", "mass = 1e-16 ", True),
    ("mass = 5.3 ", 'mass = "1e20 kg" ', True), ("bias_current = 0.0 ", "bias_current = 1e-200 ", False),
])
def test_magnitudes_beyond_float64_arithmetic_are_refused(tmp_path, old, new, refused):
    # a positive quantity divides: its magnitude is bounded both ways; a signed one only above
    from levtune.config import ConfigError, parse_config

    text = _edit(PAPER, old, new)
    if refused:
        with pytest.raises(ConfigError, match="magnitudes levtune computes with") as err:
            parse_config(text)
        assert err.value.key == "actuator.mass"
    else:
        assert parse_config(text).actuator.bias_current == 1e-200


def test_what_float64_cannot_carry_is_a_config_error_naming_the_loop(monkeypatch):
    from levtune.config import ConfigError, load_config
    from levtune.loop import analysis
    from levtune.pipeline import run

    def overflowing(model):
        raise np.linalg.LinAlgError("Array must not contain infs or NaNs")

    monkeypatch.setattr(run, "analyse", overflowing)
    with pytest.raises(ConfigError, match="cannot be analysed in float64") as err:
        run.design(load_config(PAPER_CONFIG))
    assert err.value.key == "gap_loop" and analysis.analyse is not overflowing
