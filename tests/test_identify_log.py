"""``levtune identify --log``: a logged step of a rig (k_i +10 %, k_x -20 %, 150 us more gap
delay; test_identify_round_trip's) on the nonlinear simulator, written as ``levtune simulate
--csv`` writes it, fitted by replaying the set point on model (c); the reader's choices and its
one-line errors."""

from __future__ import annotations

import json
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
from conftest import PAPER_CONFIG, run_cli
from test_identify_round_trip import DELAY, PAPER, THESIS, rig_text, truth

from levtune.commands.simulate import cli_scenarios, simulate
from levtune.commissioning.log_data import parse_log
from levtune.commissioning.log_identify import closed_loop, identify_log
from levtune.commissioning.log_identify import simulate as replay
from levtune.config import parse_config
from levtune.errors import ConfigError
from levtune.pipeline.run import design
from levtune.report.simulate import traces_csv
from levtune.simulation import plant_table
from levtune.simulation.traces import Options

pytestmark = pytest.mark.numeric


@lru_cache(maxsize=4)
def rig_log(text: str, step: str = "0.05 mm") -> str:
    """The rig's logged set-point step (``simulate --step STEP --csv``) under the config's controllers."""
    cfg = parse_config(text, file="config.toml")
    d = design(cfg, reference_models=False)
    table = plant_table.design_table(d, parse_config(rig_text(text, d), file="rig.toml"))
    late = replace(d, loop_parts=replace(d.loop_parts, gap_age=DELAY / d.loop_parts.dt))
    return traces_csv(simulate(cfg, cli_scenarios(step=step), Options(noise=False), design=late, table=table))


@pytest.mark.parametrize("text, name", [(PAPER, "paper"), (THESIS, "thesis-pd")])
def test_a_logged_step_of_the_rig_gives_its_parameters(text, name):
    # paper: k_i, k_x inside their intervals, the delay 149.994 us against [149.992, 149.997] us;
    # thesis PD: k_i, k_x 2e-5 off, the delay 149.968 us, outside intervals of 1e-6 (1e-4 for
    # the delay): the float32 reads of the simulated rig (noise-free, so the intervals are that
    # narrow) are no white residual
    d = design(parse_config(text, file="config.toml"), reference_models=False)
    r = identify_log(d, parse_log(rig_log(text), "log.csv"), ("k_i", "k_x", "delay"))
    true = truth(d)
    for e in r.estimates:
        assert e.value == pytest.approx(true[e.name], rel=5e-4 if e.name == "delay" else 1e-4), e
        if name == "paper" and e.name != "delay":
            assert e.low <= true[e.name] <= e.high
    assert r.rms_after < 1e-3 * r.rms_before


def test_an_injection_log_is_replayed_at_the_gap_sensor():
    d = design(parse_config(PAPER, file="config.toml"), reference_models=False)
    dt = d.loop_parts.dt
    t = np.arange(400) * dt
    e = 5e-6 * np.sin(2 * np.pi * 30 * t) * (t > 0.01)
    gap, current = replay(closed_loop(d.loop_parts, "injection"), e)
    rows = "\n".join(f"{a:.17g},{b:.17g},{1.1e-3 + c:.17g},{i:.17g}" for a, b, c, i in zip(t, e * 1e6, gap, current))
    data = parse_log("time [s],injection [um],gap_meas,current\n" + rows, "inj.csv")
    assert data.kind == "injection" and data.choices[1] == "injection: column 2 'injection [um]', in um"
    r = identify_log(d, data, ("k_i", "k_x"))
    for est in r.estimates:
        assert est.value == pytest.approx(est.nominal, rel=1e-6)


def test_cli_log_reports_and_writes(tmp_path):
    (tmp_path / "config.toml").write_text(PAPER)
    (tmp_path / "log.csv").write_text(rig_log(PAPER))
    result = run_cli("identify", tmp_path / "config.toml", tmp_path / "log.csv", "--log", "-o",
                     tmp_path / "identified.toml", "--json")
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    assert out["what"] == "reference log"
    assert out["read"][:4] == ["time: column 2 't', SI (the header names no unit)",
                               "reference: column 4 'gap_ref', SI (the header names no unit)",
                               "gap: column 5 'gap_meas', SI (the header names no unit)",
                               "current: column 8 'i_meas', SI (the header names no unit)"]
    assert "actuator.linearized.k_x" in out["config_keys"]
    assert (tmp_path / "identified.toml").exists()


@pytest.mark.parametrize("text, message", [
    ("t,gap,current\n0,1,2\n", "line 1: no input column (gap_ref or injection)"),
    ("t,gap_ref,gap,current\n0,1,1,0\n1,1,x,0\n2,1,1,0\n", "line 3, column 3 ('gap'): 'x' is not a number"),
    ("t,gap_ref,gap,current\n0,1,1,0\n1,1,1,0\n3,1,1,0\n", "line 4, column 1 ('t'): time step 2 s"),
    ("t [h],gap_ref,gap,current\n0,1,1,0\n", "line 1, column 1: unknown unit 'h' for the time"),
    ("t,gap_ref,injection,gap,current\n0,1,1,1,0\n", "both a set point and an injection column"),
])
def test_bad_logs_name_line_and_column(text, message):
    with pytest.raises(ConfigError, match=None) as caught:
        parse_log(text, "bad.csv")
    assert message in str(caught.value), str(caught.value)


def test_bad_log_exits_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "log.csv"
    bad.write_text("t,gap_ref,gap,current\n0,1,1,0\n1,1,nan,0\n2,1,1,0\n")
    out = tmp_path / "identified.toml"
    result = run_cli("identify", PAPER_CONFIG, bad,
                     "--log", "-o", out)
    assert result.returncode == 2 and not out.exists()
    assert result.stderr.strip().count("\n") == 0 and "line 3, column 3 ('gap')" in result.stderr


def test_a_log_the_model_cannot_explain_is_called_a_poor_fit(tmp_path):
    # the paper config's own nonlinear step: it starts off balance (0 A where the magnets need
    # -40 mA) and 0.05 mm is 4.5 % of the gap: k_i -9 %, k_x -22 %, 5.7 % left unexplained
    log = tmp_path / "step.csv"
    assert run_cli("simulate", PAPER_CONFIG, "--step", "0.05 mm", "--csv", log).returncode == 0
    result = run_cli("identify", PAPER_CONFIG, log, "--log", "--free", "k_i,k_x")
    assert result.returncode == 0, result.stderr
    assert "poor fit: 5.71 % of the response is left unexplained (rms)" in result.stdout


def test_the_replay_is_python_controls_forced_response():
    # the identified loop of the paper rig's log, rebuilt by python-control's interconnect from
    # levtune's blocks, driven by the logged set point: the replay's gap and current to 1e-9
    import control
    from test_iso_sensitivity import _name

    from levtune.commissioning.identify import identified_loop
    from levtune.commissioning.log_identify import deviations
    from levtune.loop import assembly

    d = design(parse_config(PAPER, file="config.toml"), reference_models=False)
    data = parse_log(rig_log(PAPER), "log.csv")
    r = identify_log(d, data, ("k_i", "k_x", "delay"))
    loop = identified_loop(d.loop_parts, r.estimates)
    u, _ = deviations(data, round(loop.dt / data.step))
    ours = replay(closed_loop(loop, "reference"), u)
    blocks, wiring, _ = assembly.as_run_blocks(loop)
    dt = blocks[0].dt
    systems = [control.ss(b.A, b.B, b.C, b.D, dt, inputs=_name(b.inputs), outputs=_name(b.outputs), name=f"b{i}")
               for i, b in enumerate(blocks)]
    for j, (name, feeds) in enumerate(wiring.items()):
        systems.append(control.ss(np.zeros((0, 0)), np.zeros((0, len(feeds))), np.zeros((1, 0)),
                                  np.array([[g for g, _ in feeds]]), dt, inputs=_name([s for _, s in feeds]),
                                  outputs=_name([name]), name=f"w{j}"))
    closed = control.interconnect(systems, inplist=["gap_ref"], outlist=["gap_meas", "current"], check_unused=False)
    theirs = np.asarray(control.forced_response(closed, T=np.arange(u.size) * dt, U=u).outputs)
    for mine, other in zip(ours, theirs):  # gap [m], current [A]
        np.testing.assert_allclose(mine, other, rtol=1e-9, atol=1e-9 * float(np.abs(other).max()))
