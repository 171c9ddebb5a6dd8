"""Gain scheduling over the settled gap of a zero-current loop (``over = "settled-gap"``): each
breakpoint against ``levtune design`` of its config (the payload that settles there, 0 A, the
zero-current loop on), the midpoints' plants and interpolated controllers, the default filter,
the payload runs with the scheduled controller, ``levtune check`` over it, and the bad input."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from conftest import CONFIGS, ROOT, run_cli
from levtune.config import load_config
from levtune.pipeline.run import design
from levtune.schedule.analysis import analyse_schedule
from levtune.schedule.points import breakpoint_gaps, point_config, settled_gap, settled_payload
from levtune.schedule.table import interpolated_loop

pytestmark = pytest.mark.numeric

EXAMPLE = ROOT / "examples" / "schedule" / "rickwaertz2021-settled-gap.toml"
FIGURES = ("phase_margin_deg", "gain_margin_lower_db", "gain_margin_upper_db", "delay_margin_s",
           "peak_sensitivity", "disk_margin")


@pytest.fixture(scope="module")
def config():
    return load_config(EXAMPLE)


@pytest.fixture(scope="module")
def analysis(config):
    return analyse_schedule(config)


def test_the_count_spans_the_settled_gaps_of_the_payload_range(config):
    gaps = breakpoint_gaps(config)
    assert len(gaps) == 7
    # 2 kg settles at the small gap, no payload where the config's own mass settles (1.109 mm)
    assert settled_payload(config, [gaps[0], gaps[-1]]) == pytest.approx([2.0, 0.0], abs=1e-9)
    assert gaps[-1] == pytest.approx(design(config).operating_point.zero_current_gap, rel=1e-12)
    assert gaps[0] == pytest.approx(0.8024e-3, abs=1e-7)
    assert settled_gap(config, settled_payload(config, list(gaps))) == pytest.approx(gaps, rel=1e-12)


def test_a_breakpoint_is_levtune_design_of_its_config(analysis):
    for k in range(len(analysis.table.points)):
        point = analysis.table.points[k]
        cfg = point.config
        assert cfg.zero_current is not None and cfg.schedule is None and cfg.envelope is None
        assert cfg.actuator.bias_current == 0.0
        assert cfg.actuator.mass == pytest.approx(5.3 + analysis.frozen.payload[k], rel=1e-12)
        d = design(cfg)
        assert d.zero_current is not None  # the zero-current loop is in the analysed loop
        assert d.operating_point.gap == pytest.approx(point.gap, rel=1e-12)
        assert d.operating_point.zero_current_gap == pytest.approx(point.gap, rel=1e-9)
        assert analysis.frozen.at_breakpoint[k] and analysis.frozen.gap[k] == point.gap
        for name in FIGURES:
            mine, theirs = getattr(analysis.frozen.figures, name)[k], getattr(d.closed_loop, name)
            assert mine == pytest.approx(theirs, rel=1e-9, abs=1e-12), (point.gap, name)
        assert analysis.frozen.figures.zeta[k] == pytest.approx(d.closed_loop.dominant.zeta, rel=1e-9)


def test_the_breakpoints_differ_from_the_gap_schedules(config, analysis):
    """Settled at g under its payload is not the set point g with the nominal mass: the mass and
    the current differ, so the gains do."""
    over_gap = config.model_copy(update={"schedule": config.schedule.model_copy(update={"over": "gap"})})
    k = 0
    gap = analysis.table.points[k].gap
    held = point_config(over_gap, gap)
    assert held.zero_current is None and held.actuator.mass == 5.3 and held.actuator.bias_current < -1.0
    from levtune.schedule.table import breakpoint

    mine = analysis.table.points[k].parts.gains
    theirs = breakpoint(over_gap, gap).parts.gains
    assert abs(mine.k_pid / theirs.k_pid - 1) > 0.05


def test_midpoints_are_the_payload_that_settles_there_with_the_interpolated_controller(analysis, config):
    f = analysis.frozen
    loops = [p.loop for p in analysis.table.points]
    mids = np.flatnonzero(~f.at_breakpoint)
    assert mids.size == len(loops) - 1
    for i in mids:
        k = int(f.lower[i])
        assert f.weight[i] == 0.5 and f.gap[i] == 0.5 * (analysis.table.gaps[k] + analysis.table.gaps[k + 1])
        # the plant there: the payload that settles at the midpoint, as levtune design linearises it
        op = design(point_config(config, float(f.gap[i]))).operating_point
        assert f.ops.gap[i] == pytest.approx(f.gap[i], rel=1e-12)
        assert f.ops.plant.mass[i] == pytest.approx(op.mass, rel=1e-12)
        assert f.ops.plant.k_x[i] == pytest.approx(op.k_x, rel=1e-9)
        assert f.ops.plant.k_i[i] == pytest.approx(op.k_i, rel=1e-9)
        mid = interpolated_loop(loops[k], loops[k + 1], 0.5)
        for m in "ABCD":
            lower, upper = getattr(loops[k].law, m), getattr(loops[k + 1].law, m)
            assert np.array_equal(getattr(mid.law, m), lower + 0.5 * (upper - lower))
        assert mid.zero_current_gain == loops[k].zero_current_gain == 0.5e-3
    # between its neighbours' figures, not equal to either (the gains and the plant both move)
    for i in mids:
        k = int(f.lower[i])
        pm = f.figures.phase_margin_deg
        assert min(pm[k], pm[k + 1]) < pm[i] < max(pm[k], pm[k + 1])


def test_the_filter_defaults_to_the_zero_current_loops_slowest_time_constant(config, analysis):
    from levtune.schedule.simulate import filter_tau, scheduled_controller

    assert config.schedule.variable == "measured"
    poles = [p.parts.zc.pole_estimate for p in analysis.table.points]
    tau = filter_tau(config, analysis.table)
    assert tau == pytest.approx(1.0 / min(abs(p) for p in poles), rel=1e-15)
    assert tau == pytest.approx(0.4354, abs=1e-4)  # the lightest payload's pole, -2.30 rad/s
    sched = scheduled_controller(config, analysis.table)
    dt = analysis.table.points[0].loop.dt
    assert sched.variable == "measured"
    assert sched.filter_coefficient == np.float32(-math.expm1(-dt / tau))
    given = config.model_copy(update={"schedule": config.schedule.model_copy(update={"filter_tau": 0.05})})
    assert filter_tau(given, analysis.table) == 0.05


def test_the_settled_lower_gain_margin_beats_the_fixed_design(analysis):
    """The fixed design's lower gain margin falls to 5.12 dB under 2 kg (levtune envelope finds
    the same); the design recomputed there keeps 6.23 dB, at some phase margin."""
    worst, _ = analysis.frozen.worst("gain_margin_lower_db")
    assert worst == pytest.approx(6.23, abs=0.01)
    assert analysis.nominal.worst("gain_margin_lower_db") == pytest.approx(5.12, abs=0.01)
    assert analysis.frozen.worst("phase_margin_deg")[0] < analysis.nominal.worst("phase_margin_deg")


def test_a_payload_ramp_with_the_schedule_settles_and_the_variable_follows(config, analysis):
    from levtune.schedule.controller import controllers
    from levtune.schedule.simulate import base_config, payload_inputs, scheduled_controller, settle_time
    from levtune.simulation import plant_table, scalar
    from levtune.simulation.engine import Options

    base = design(base_config(config))
    assert base.zero_current is not None
    table = plant_table.design_table(base)
    low, high = analysis.table.gaps[0], analysis.table.gaps[-1]
    inp = payload_inputs(base, config, high, low, (high - low) / 10e-3, settle_time(base, analysis.table), 0.01)
    assert inp.payload[0] == pytest.approx(0.0, abs=1e-9) and inp.payload[-1] == pytest.approx(2.0, abs=1e-9)
    sched = scheduled_controller(config, analysis.table)
    ctrl = controllers(sched, inp.start_gap, inp.start_current, float(table.resistance[0]))
    traces = scalar.simulate(base, table, inp, Options(noise=False), scheduled=ctrl)
    assert not traces.contact.any()
    assert abs(traces.gap[0, -1] - low) < 2e-6  # settled where 2 kg settles
    assert abs(traces.current[0, -1]) < 0.02  # the zero-current loop has driven the coil to ~0 A
    # the variable lags the gap through its filter (as slow as the zero-current loop): after 5
    # zero-current time constants it is within (1 + 5) e^-5 = 4 % of the range, in the first interval
    scheduler = ctrl[0]["gap"].scheduler
    assert abs(float(scheduler.sigma) - low) < 0.045 * (high - low) and scheduler.k == 0
    assert float(scheduler.w) < 0.5


@pytest.mark.slow
def test_the_payload_runs(analysis):
    from levtune.schedule.simulate import motion

    m = motion(analysis)
    names = list(m.runs)
    assert len(names) == 4 and all(n.startswith("payload ") for n in names)
    assert sum("ramp" in n for n in names) == 2 and sum("stairs" in n for n in names) == 2
    for row in m.runs.values():
        assert list(row)[0] == "scheduled" and len(row) == 3
        for run in row.values():
            assert run.values["contacts"] == 0 and run.values["saturation_time"] == 0.0
            assert run.values["away"] > 0  # the payload pushes the carrier before the loop moves it
    # taking 2 kg off at the heavy end: the gains designed there push the carrier less toward the
    # stator and with less current than the fixed design (docs/scheduling.md)
    off = m.runs[next(n for n in names if n.startswith("payload 2 -> 0 kg ramp"))]
    scheduled, fixed = off["scheduled"].values, off["fixed 1.1 mm"].values
    assert scheduled["away"] < 0.85 * fixed["away"] and scheduled["peak_current"] < fixed["peak_current"]


def test_the_json_report():
    result = run_cli("schedule", str(EXAMPLE), "--json", "--no-simulate")
    data = json.loads(result.stdout)
    assert data["over"] == "settled-gap" and data["variable"] == "measured"
    assert data["filter_tau"] == pytest.approx(0.4354, abs=1e-4)
    assert data["breakpoints"][0]["payload"] == pytest.approx(2.0, abs=1e-9)
    assert all("payload" in p for p in data["points"])


def test_check_judges_the_settled_schedule(tmp_path):
    result = run_cli("check", str(EXAMPLE))
    # the fixed design misses 6 dB under 2 kg in the envelope; the schedule meets every requirement
    assert result.returncode == 1
    lines = result.stdout.splitlines()
    failed = [line for line in lines if "required" in line and "envelope" in line]
    assert failed and "lower gain margin 5.12 dB at payload 2 kg" in failed[0]
    text = EXAMPLE.read_text(encoding="utf-8").replace('min_gain_margin_lower = "6 dB"', 'min_gain_margin_lower = "5 dB"')
    path = tmp_path / "settled.toml"
    path.write_text(text, encoding="utf-8")
    out = run_cli("check", str(path), "-f", "json")
    assert out.returncode == 0, out.stdout
    messages = re.findall(r'"message": "([^"]*)"', out.stdout)
    assert any("all 13 schedule points" in m for m in messages)
    assert any(m.startswith("lower gain margin 6.23 dB at gap 0.8024 mm, payload 2 kg (breakpoint)") for m in messages)


def _settled(text: str, schedule: str) -> str:
    return re.sub(r"\[schedule\].*\Z", "[schedule]\n" + schedule + "\n", text, flags=re.S)


BAD = [
    ("points = [0.7e-3, 1.0e-3]", "schedule.points", "outside envelope.payload [0, 2] kg"),
    ("points = 5\ngap_range = [0.6e-3, 1.0e-3]", "schedule.gap_range", "outside envelope.payload"),
    ('points = 5\nvariable = "set-point"', "schedule.variable", "no gap set point"),
]


@pytest.mark.parametrize("schedule, key, words", BAD, ids=[b[0] for b in BAD])
def test_bad_settled_schedule_is_one_line_naming_the_key(schedule, key, words, tmp_path):
    text = _settled(EXAMPLE.read_text(encoding="utf-8"), 'over = "settled-gap"\n' + schedule)
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    for args in (("schedule", str(path), "--no-simulate"), ("check", str(path))):
        result = run_cli(*args)
        assert result.returncode == 2, (args, result.stdout, result.stderr)
        lines = [line for line in (result.stderr + result.stdout).splitlines() if line.strip() and "bad.toml" in line]
        assert len(lines) == 1 and key in lines[0] and words in lines[0], lines


@pytest.mark.parametrize("base, schedule, words", [
    ("rickwaertz2021-scheduled.toml", "points = 5\ngap_range = [0.9e-3, 1.1e-3]", "this config has neither"),
    ("ahmed2016-zero-power.toml", "points = [6e-3, 7e-3]\ntrim = true", "trims are held"),
    ("rickwaertz2021.toml", "points = 5", "needs the payload range"),
    ("ahmed2016-zero-power.toml", "points = 5", "needs the payload range"),
])
def test_a_settled_gap_schedule_needs_a_zero_current_loop_and_a_range(base, schedule, words, tmp_path):
    text = (CONFIGS / base).read_text(encoding="utf-8")
    text = re.sub(r"\n\[schedule\].*?(?=\n\[\[simulate|\Z)", "\n", text, flags=re.S)
    text += '\n[schedule]\nover = "settled-gap"\n' + schedule + "\n"
    path = tmp_path / "over.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "design.toml"
    for args in (("schedule", str(path)), ("design", str(path), "--output", str(out))):
        result = run_cli(*args)
        assert result.returncode == 2, (args, result.stdout, result.stderr)
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and "schedule." in lines[0] and words in lines[0], lines
        assert not out.exists()


ZERO_POWER = ROOT / "examples" / "schedule" / "ahmed2016-zero-power-settled-gap.toml"


@pytest.fixture(scope="module")
def zero_power():
    return analyse_schedule(load_config(ZERO_POWER))


def test_a_zero_power_breakpoint_is_levtune_design_of_its_config(zero_power):
    """The thesis zero-power loop settles at the force balance at i0 = 0 under each payload:
    each breakpoint's CDM design there, as run, is levtune design's of that config."""
    for k, point in enumerate(zero_power.table.points):
        d = design(point.config)
        assert point.config.zero_power is not None and d.loop_parts.kind == "zero-power"
        assert d.operating_point.gap == pytest.approx(point.gap, rel=1e-12)
        assert point.config.actuator.mass == pytest.approx(1.165 + zero_power.frozen.payload[k], rel=1e-12)
        for name in FIGURES:
            mine, theirs = getattr(zero_power.frozen.figures, name)[k], getattr(d.closed_loop, name)
            assert mine == pytest.approx(theirs, rel=1e-9, abs=1e-12), (point.gap, name)
    k = [p.parts.zp.k for p in zero_power.table.points]
    assert k[0][0] != k[-1][0]  # k1 recomputed at every settled gap


def test_zero_power_midpoints_interpolate_the_four_gains(zero_power):
    loops = [p.loop for p in zero_power.table.points]
    mid = interpolated_loop(loops[0], loops[1], 0.5)
    assert mid.gain == tuple(a + 0.5 * (b - a) for a, b in zip(loops[0].gain, loops[1].gain))
    assert mid.ke == loops[0].ke + 0.5 * (loops[1].ke - loops[0].ke)
    # the exported block is affine in the gains: the interpolated loop's block is the
    # elementwise interpolation of the breakpoints' blocks (what the MCU would interpolate)
    from levtune.schedule.simulate import scheduled_controller

    sched = scheduled_controller(load_config(ZERO_POWER), zero_power.table)
    sb = sched.blocks["state_feedback"]
    for m in "CD":
        table = getattr(sb, m)
        assert not np.allclose(table[0], table[1])
    assert np.array_equal(sb.A[0], sb.A[1])
    # the current integral in output units (k_e x_e): its input column is k_e T, affine in k_e
    ke = [p.parts.zp.ke for p in zero_power.table.points]
    assert sb.B[1][0, 1] / sb.B[0][0, 1] == pytest.approx(ke[1] / ke[0], rel=1e-12)


def test_zero_power_trims_are_held_and_a_small_payload_settles_like_the_breakpoint(zero_power):
    """Scheduled on the filtered gap, the zero-power block's rest trims (about -k1 (g_k - x0))
    would cancel its gap feedback below 1/filter_tau: a 1 um change of the settled gap then
    swings the carrier by about 4 um either way. Held, the scheduled loop runs as the breakpoint's
    own design (docs/scheduling.md)."""
    from levtune.schedule.controller import controllers
    from levtune.schedule.simulate import base_config, fixed_run, payload_inputs, scheduled_controller
    from levtune.simulation import plant_table, scalar
    from levtune.simulation.engine import Options

    config = load_config(ZERO_POWER)
    sched = scheduled_controller(config, zero_power.table)
    assert sched.filter_coefficient == np.float32(-math.expm1(-2e-3 / 0.075))
    for b in sched.blocks.values():
        assert np.all(b.trim == b.trim[0])
    base = design(base_config(config))
    table = plant_table.design_table(base)
    g = zero_power.table.gaps
    inp = payload_inputs(base, config, g[0], g[0] + 1e-6, 0.01, 1.0, 0.05)
    ctrl = controllers(sched, inp.start_gap, inp.start_current, float(table.resistance[0]))
    mine = scalar.simulate(base, table, inp, Options(noise=False), scheduled=ctrl).gap[0]
    own = fixed_run(design(zero_power.table.points[0].config), table, inp).gap[0]
    assert abs(mine[-1] - (g[0] + 1e-6)) < 5e-8 and np.max(np.abs(mine - own)) < 2e-7
    # the same table with its trims scheduled: the carrier swings by about 4 um either way
    from levtune.schedule.controller import schedule

    scheduled = schedule(zero_power.table, "linear", "measured", 0.075, trim=True)
    ctrl = controllers(scheduled, inp.start_gap, inp.start_current, float(table.resistance[0]))
    swung = scalar.simulate(base, table, inp, Options(noise=False), scheduled=ctrl).gap[0]
    assert swung.max() - (g[0] + 1e-6) > 2e-6 and g[0] - swung.min() > 2e-6


def test_zero_power_runs_start_at_rest_and_beat_the_fixed_design_on_the_stairs(zero_power):
    from levtune.schedule.simulate import motion

    m = motion(zero_power)
    for name, row in m.runs.items():
        for controller, run in row.items():
            v = run.values
            assert v["contacts"] == 0 and v["saturation_time"] == 0.0, (name, controller)
    stairs = [n for n in m.runs if "stairs" in n]
    for name in stairs:
        row = m.runs[name]
        assert row["scheduled"].values["overshoot"] < 0.05
        assert row["fixed 7.095 mm"].values["overshoot"] > 0.3


def test_tune_tunes_each_settled_breakpoint_under_its_payload():
    text = EXAMPLE.read_text(encoding="utf-8").replace("points = 7 ", "points = 3 ")
    text += "\n[tune]\npopulation = 6\ngenerations = 4\nrounds = 1\n"
    from levtune.config import parse_config

    a = analyse_schedule(parse_config(text))
    assert len(a.table.tuned) == 3 and all(t.values and not t.note for t in a.table.tuned)
    for k, point in enumerate(a.table.points):
        assert point.config.zero_current is not None  # tuned with its zero-current loop on
        assert point.config.actuator.mass == pytest.approx(5.3 + a.frozen.payload[k], rel=1e-12)
        d = design(point.config)
        for name in FIGURES:
            mine, theirs = getattr(a.frozen.figures, name)[k], getattr(d.closed_loop, name)
            assert mine == pytest.approx(theirs, rel=1e-9, abs=1e-12), (point.gap, name)
        for key, value in a.table.tuned[k].values.items():
            section, _, field = key.partition(".")
            assert getattr(getattr(point.config, section), field) == value
