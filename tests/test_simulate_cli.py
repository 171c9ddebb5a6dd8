"""``levtune simulate``: zero power under a payload (thesis Fig. 5.6), lift-off, the outputs, and
bad scenarios refused with the key named and nothing written."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import CONFIGS, PAPER_CONFIG, run_cli

from levtune.commands import simulate as sim
from levtune.config import Scenario, load_config

ZERO_POWER = CONFIGS / "ahmed2016-zero-power.toml"
ENVELOPE = """
[envelope]                        # 0 to 2 kg, 20 to 60 degC, R and L +/- 5 % (the paper config's, commented out there)
payload = [0.0, 2.0]
temperature = [20.0, 60.0]

[envelope.tolerances]
resistance = 0.05
inductance = 0.05
"""


def test_zero_power_payload_current_returns_to_zero_at_the_new_balance_gap():
    from levtune.plant.nonlinear import nonlinear_plant

    config = load_config(ZERO_POWER)
    result = sim.simulate(config, [("--payload", Scenario(kind="payload", mass=0.88, at=0.5, duration=6.0))])
    run = result.runs[0]
    tr, m = run.traces, run.metrics
    plant = nonlinear_plant(config, result.design.operating_point)
    before = float(plant.balance_gap(0.0))
    after = float(plant.balance_gap(0.0, mass=plant.mass + 0.88))  # closed form, not the table
    t = tr.t
    assert abs(np.mean(tr.gap[0][(t > 0.3) & (t < 0.5)]) - before) < 1e-7  # at rest before
    assert after < before - 1e-3  # the magnets carry 0.88 kg more at a smaller gap
    settled = t > 4.0
    assert abs(np.mean(tr.current[0][settled])) < 1e-4  # A: zero power again
    assert np.max(np.abs(tr.gap[0][settled] - after)) < 1e-6
    assert float(m.final_gap[0]) == pytest.approx(after, abs=1e-6)
    assert abs(float(m.mean_current_settled[0])) < 1e-4
    assert np.max(np.abs(tr.current[0])) > 1.0  # it did work to pull the load up
    assert float(m.sag[0]) == pytest.approx(np.max(tr.gap[0][t >= 0.5]) - before, abs=1e-6)  # it sagged first
    assert float(m.energy[0]) > 0


def test_lift_off_reaches_the_set_point_and_leaves_the_end_stop():
    result = sim.simulate(load_config(PAPER_CONFIG), [("--lift-off", Scenario(kind="lift-off", duration=0.3))])
    run = result.runs[0]
    high = result.design.config.actuator.gap_range[1]
    assert run.traces.gap[0, 0] == high and run.traces.contact[0, 0]
    assert not run.traces.contact[0, -1]
    # at the set point x0, which the slow zero-current loop moves towards the magnets' gap
    from levtune.simulation.scenarios import balance_gap

    x0, balance = result.design.operating_point.gap, balance_gap(result.design, result.table)
    assert balance > x0 + 5e-6
    assert x0 - 2e-6 < float(run.metrics.final_gap[0]) < balance
    assert np.isfinite(run.metrics.settling_time[0])


def test_json_csv_and_plot(tmp_path):
    csv_file, plot_file = tmp_path / "traces.csv", tmp_path / "run.svg"
    result = run_cli("simulate", PAPER_CONFIG, "--step", "0.1 mm", "--duration", "0.05", "--json", "--csv",
                     csv_file, "--plot", plot_file)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["model"] == "hybrid-circuit" and data["scenarios"][0]["kind"] == "step"
    metrics = data["scenarios"][0]["metrics"]
    assert metrics["peak_current"] > 0 and metrics["energy"] > 0
    rows = csv_file.read_text().splitlines()
    assert rows[0].startswith("scenario,t,gap,gap_ref")
    assert len(rows) == 1 + 1000  # 50 ms at 50 us
    assert plot_file.read_text().lstrip().startswith("<?xml")
    assert "ERRATA 000-9" in result.stderr  # the hybrid coil model is said


def test_summary_table_and_config_scenarios(tmp_path):
    text = PAPER_CONFIG.read_text() + """
[[simulate.scenario]]
kind = "step"
step = "0.1 mm"
duration = "50 ms"

[[simulate.scenario]]
kind = "payload"
name = "add 1 kg"
mass = "1 kg"
at = "10 ms"
duration = "50 ms"
"""
    config = tmp_path / "paper.toml"
    config.write_text(text)
    result = run_cli("simulate", config)
    assert result.returncode == 0, result.stderr
    assert "overshoot" in result.stdout and "add 1 kg" in result.stdout


def test_monte_carlo_reports_the_distribution(tmp_path):
    config = tmp_path / "paper.toml"
    config.write_text(PAPER_CONFIG.read_text() + ENVELOPE)
    result = run_cli("simulate", config, "--step", "0.1 mm", "--duration", "0.03", "--monte-carlo", "20",
                     "--seed", "3", "--json")
    assert result.returncode == 0, result.stderr
    mc = json.loads(result.stdout)["monte_carlo"]
    assert mc["runs"] == 20 and mc["seed"] == 3
    stats = mc["statistics"]["peak_current"]
    assert stats["p5"] <= stats["p50"] <= stats["p95"] <= stats["worst"]
    assert stats["std"] > 0  # the variants differ


BAD_OPTIONS = [
    (("--ramp", "0.1 mm", "1.3 mm", "1 mm/s"), "--ramp", "gap_range"),
    (("--step", "0.1 mm", "--duration", "-1 s"), "--duration", "duration"),
    (("--step", "5 mm"), "--step", "gap_range"),
    (("--payload", "100 kg", "0.1 s"), "--payload", "cannot be held"),
    (("--monte-carlo", "0"), "--monte-carlo", "1 to 100000"),
    (("--plot", "x.pdf"), "--plot", ".png or .svg"),
]


@pytest.mark.parametrize("args, key, text", BAD_OPTIONS, ids=lambda v: v if isinstance(v, str) else None)
def test_bad_options_exit_2_name_the_key_and_write_nothing(tmp_path, args, key, text):
    out = tmp_path / "traces.csv"
    result = run_cli("simulate", PAPER_CONFIG, *args, "--csv", out)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert key in result.stderr and text in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not out.exists()


BAD_SCENARIOS = [
    ('kind = "ramp"\nstart = "0.1 mm"\nend = "1.3 mm"\nrate = "1 mm/s"', "simulate.scenario.0.start", "gap_range"),
    ('kind = "step"\nstep = "0.1 mm"\nduration = "-2 s"', "simulate.scenario.0.duration", ""),
    ('kind = "payload"\nmass = "60 kg"\nat = "0.1 s"', "simulate.scenario.0.mass", "cannot be held"),
    ('kind = "payload"\nmass = "1 kg"', "simulate.scenario.0.at", "needs at"),
    ('kind = "step"\nstep = "0.1 mm"\nrate = "1 mm/s"', "simulate.scenario.0.rate", "does not read"),
    ('kind = "jump"', "simulate.scenario.0.kind", ""),
]


@pytest.mark.parametrize("body, key, text", BAD_SCENARIOS, ids=lambda v: v if "." in v and " " not in v else None)
def test_bad_config_scenarios_exit_2_name_the_key_and_write_nothing(tmp_path, body, key, text):
    config = tmp_path / "paper.toml"
    config.write_text(PAPER_CONFIG.read_text() + f"\n[[simulate.scenario]]\n{body}\n")
    out = tmp_path / "run.png"
    result = run_cli("simulate", config, "--plot", out)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert key in result.stderr and text in result.stderr, result.stderr
    assert not out.exists()


def test_zero_power_has_no_set_point_to_ramp():
    result = run_cli("simulate", ZERO_POWER, "--ramp", "6 mm", "7 mm", "1 mm/s")
    assert result.returncode == 2 and "no gap set point" in result.stderr


SCENARIO_KEYS = {"step": ("step", "duration", "at"), "ramp": ("start", "end", "rate", "at"),
                 "payload": ("mass", "at"), "force": ("force", "at"), "lift-off": ("rate", "duration")}
BASE = {"step": {"step": "0.05 mm"}, "ramp": {"start": "1 mm", "end": "1.2 mm", "rate": "20 mm/s"},
        "payload": {"mass": "0.5 kg", "at": "5 ms"}, "force": {"force": "3 N", "at": "5 ms"}, "lift-off": {}}


def _toml_value(value):
    import json as json_module

    if isinstance(value, str):
        return json_module.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    return repr(float(value)) if isinstance(value, float) else str(value)


def test_mutated_scenarios_keep_the_contract(tmp_path):
    # every key of every kind with never-a-number and extreme values: exit 0, or exit 2 with one
    # line naming the file and the key, no traceback, nothing written
    import random

    from fuzz import EXTREME, NEVER_A_NUMBER

    rng = random.Random(11)
    values = [v for v in NEVER_A_NUMBER if not (isinstance(v, str) and len(v) > 1000)] + EXTREME
    for n in range(40):
        kind = rng.choice(sorted(SCENARIO_KEYS))
        key = rng.choice(SCENARIO_KEYS[kind])
        fields = {**BASE[kind], "duration": "20 ms", key: rng.choice(values)}
        body = "\n".join(f"{k} = {_toml_value(v)}" for k, v in fields.items())
        config = tmp_path / f"c{n}.toml"
        config.write_text(PAPER_CONFIG.read_text() + f'\n[[simulate.scenario]]\nkind = "{kind}"\n{body}\n')
        out = tmp_path / f"t{n}.csv"
        result = run_cli("simulate", config, "--csv", out)
        assert result.returncode in (0, 2), (fields, result.stderr)
        assert "Traceback" not in result.stderr and "internal error" not in result.stderr, (fields, result.stderr)
        if result.returncode == 2:
            assert len(result.stderr.strip().splitlines()) == 1, result.stderr
            assert str(config) in result.stderr and "simulate.scenario.0" in result.stderr, (fields, result.stderr)
            assert not out.exists()
        else:
            assert out.exists()


@pytest.mark.parametrize("argv, absent", [
    (["--help"], ("levtune.simulation.engine", "levtune.plant.nonlinear", "ctypes", "matplotlib", "control")),
    (["design", str(PAPER_CONFIG)], ("levtune.simulation.engine", "levtune.simulation.kernel", "matplotlib")),
    (["simulate", str(PAPER_CONFIG), "--step", "1e-4", "--json"], ("control", "matplotlib", "scipy.integrate",
                                                                     "scipy.optimize", "numba", "pint")),
    (["check", str(PAPER_CONFIG)], ("control", "matplotlib", "scipy.integrate", "scipy.optimize", "numba")),
])
def test_the_simulator_stays_off_the_fast_paths_and_imports_nothing_heavy(argv, absent):
    import subprocess
    import sys

    probe = (
        "import sys, runpy; sys.argv = ['levtune'] + sys.argv[1:]\n"
        "try:\n    runpy.run_module('levtune', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        f"print('LOADED', [m for m in {absent!r} if m in sys.modules], file=sys.stderr)"
    )
    result = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True, timeout=120)
    assert "LOADED []" in result.stderr, result.stderr[-500:]


def test_monte_carlo_needs_an_envelope():
    result = run_cli("simulate", PAPER_CONFIG, "--step", "1e-4", "--duration", "0.01", "--monte-carlo", "5")
    assert result.returncode == 2 and "--monte-carlo" in result.stderr and "[envelope]" in result.stderr


def test_without_a_compiler_the_numpy_path_gives_the_same_numbers(monkeypatch):
    from levtune.simulation import kernel

    args = ("simulate", PAPER_CONFIG, "--step", "1e-4", "--duration", "0.01", "--json")
    with_kernel = json.loads(run_cli(*args).stdout)
    assert with_kernel["engine"] == ("kernel" if kernel.available() else "numpy")
    monkeypatch.setenv("LEVTUNE_NO_KERNEL", "1")
    kernel._library.cache_clear()
    try:
        assert not kernel.available()
        fallback = json.loads(run_cli(*args).stdout)
        refused = run_cli(*args[:-1], "--engine", "kernel")
    finally:
        monkeypatch.delenv("LEVTUNE_NO_KERNEL")
        kernel._library.cache_clear()
    assert fallback["engine"] == "numpy"
    assert fallback["scenarios"] == with_kernel["scenarios"]
    assert refused.returncode == 2 and "--engine" in refused.stderr
