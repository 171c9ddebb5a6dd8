"""The sensorless estimator in the exported header and in `levtune trace --loop sensorless`:
emitted only with [sensorless], the trace is the header's reference, bad trace
input is one line and exit 2."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS, run_cli

from levtune.config import load_config
from levtune.firmware import sensorless as fw
from levtune.synthesis import sensorless as est

CONFIG = CONFIGS / "ahmed2016-sensorless.toml"


def test_header_has_the_estimator_only_with_the_section():
    with_it = run_cli("export-header", CONFIG, "-o", "-")
    assert with_it.returncode == 0, with_it.stderr
    for name in ("sensorless_begin_period", "sensorless_sample", "sensorless_end_period", "SL_SAMPLES 1600u",
                 "SL_BLANKING 120u", "SL_RESISTANCE_PERIODS 200u"):
        assert name in with_it.stdout, name
    without = run_cli("export-header", CONFIGS / "ahmed2016-observer-dob.toml", "-o", "-")
    assert without.returncode == 0 and "sensorless" not in without.stdout


def test_plan_constants(tmp_path):
    p = fw.plan(load_config(CONFIG))
    assert (p.samples, p.blanking, p.method, p.resistance_periods) == (1600, 120, 2, 200)  # T_R 0.4 s / 2 ms
    assert p.inv_delta_d == np.float32(2.5)
    assert float(p.beta) == pytest.approx(1 - np.exp(-0.4 / 5.0))
    # x = (A L + B)/(C L + D) is the profile's inverse (coefficients rounded to float32 once)
    a, b, c, d = fw.inverse_coefficients(est.setup(load_config(CONFIG)).profile)
    profile = est.setup(load_config(CONFIG)).profile
    for gap in (2e-3, 8e-3, 11e-3):
        L = profile.inductance(gap)
        assert (a * L + b) / (c * L + d) == pytest.approx(gap, rel=1e-12)
        a32, b32, c32, d32 = (float(v) for v in p.inverse)
        assert (a32 * L + b32) / (c32 * L + d32) == pytest.approx(gap, rel=1e-6)
    assert p.curvature_reach < fw.CURVATURE_VALID


def test_c_core_inverse_coefficients():
    from levtune.plant.profile import CCore

    core = CCore(400, 4e-4, 0.2, 2000.0, 1e-3, 8e5)
    a, b, c, d = fw.inverse_coefficients(core)
    for gap in (1e-3, 5e-3):
        L = core.inductance(gap)
        assert (a * L + b) / (c * L + d) == pytest.approx(gap, rel=1e-12)


def _trace_csv(tmp_path, periods=3, duty=0.583, seed=0):
    cfg = load_config(CONFIG)
    s = est.setup(cfg)
    L = s.plant_profile.inductance(8e-3)
    rng = np.random.default_rng(seed)
    current = np.concatenate([est.ripple(s, duty, L) + rng.normal(0, s.current_noise, s.samples)
                              for _ in range(periods)]).astype(np.float32)
    duties = np.full(current.size, duty, dtype=np.float32)
    path = tmp_path / "trace.csv"
    path.write_text("duty,i_meas\n" + "".join(f"{d},{i}\n" for d, i in zip(duties, current)), encoding="utf-8")
    return path, duties, current


def test_trace_runs_the_reference(tmp_path):
    path, duties, current = _trace_csv(tmp_path)
    result = run_cli("trace", CONFIG, "--loop", "sensorless", "-i", path)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "duty,i_meas,duty_applied,gap_est,inductance_est,resistance_est"
    table = np.array([[float(v) for v in line.split(",")] for line in lines[1:]], dtype=np.float32)
    wanted = fw.run(fw.plan(load_config(CONFIG)), duties, current)
    np.testing.assert_array_equal(table[:, 2:], wanted)
    # each period's estimate appears on its last sample and is held; it is near the true 8 mm
    ends = table[1599::1600, 3]
    assert np.all(np.abs(ends - 8e-3) < 4 * 46e-6) and np.all(table[:1599, 3] == np.float32(8e-3))


@pytest.mark.parametrize("text, words", [
    ("i_meas\n1.0\n", ["missing column duty"]),
    ("duty,i_meas\n" + "0.5,1.0\n" * 100, ["not a whole number of PWM periods"]),
    ("duty,i_meas\n0.5,abc\n", ["not a number"]),
])
def test_bad_trace_input_is_one_line(tmp_path, text, words):
    path = tmp_path / "bad.csv"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "out.csv"
    result = run_cli("trace", CONFIG, "--loop", "sensorless", "-i", path, "-o", out)
    assert result.returncode == 2 and not out.exists()
    line = result.stderr.strip()
    assert len(line.splitlines()) == 1 and str(path) in line
    for word in words:
        assert word in line


def test_trace_without_the_section_names_it(tmp_path):
    path, _, _ = _trace_csv(tmp_path, periods=1)
    result = run_cli("trace", CONFIGS / "ahmed2016-observer-dob.toml", "--loop", "sensorless", "-i", path)
    assert result.returncode == 2
    assert "sensorless" in result.stderr and "no [sensorless] section" in result.stderr
