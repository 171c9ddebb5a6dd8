"""Gain scheduling over the air gap: the table against ``levtune design`` of each breakpoint's
config, the midpoints' interpolated controllers, the float32 scheduled controller, the runs while
the gap moves, ``levtune check`` over the schedule, and the bad input of [schedule]."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from conftest import CONFIGS, run_cli
from levtune.config import load_config, parse_config
from levtune.firmware.reference import Controller
from levtune.pipeline.run import design
from levtune.schedule.analysis import analyse_schedule, frozen_pairs
from levtune.schedule.controller import controllers, frozen_block, interpolate, interval, schedule
from levtune.schedule.simulate import motion, scenario_run
from levtune.schedule.table import current_gains, gain_table, interpolated_loop

pytestmark = pytest.mark.numeric

PAPER = CONFIGS / "rickwaertz2021-scheduled.toml"
THESIS = CONFIGS / "ahmed2016-pd-scheduled.toml"
FIGURES = ("phase_margin_deg", "gain_margin_lower_db", "gain_margin_upper_db", "delay_margin_s",
           "peak_sensitivity", "disk_margin")


@pytest.fixture(scope="module")
def paper():
    return analyse_schedule(load_config(PAPER))


@pytest.fixture(scope="module")
def thesis():
    return analyse_schedule(load_config(THESIS))


@pytest.mark.parametrize("which", ["paper", "thesis"])
def test_a_breakpoint_is_levtune_design_of_its_config(which, request):
    a = request.getfixturevalue(which)
    for k in (0, len(a.table.points) // 2, len(a.table.points) - 1):
        point = a.table.points[k]
        d = design(point.config)
        assert a.frozen.at_breakpoint[k] and a.frozen.gap[k] == point.gap
        for name in FIGURES:
            mine, theirs = getattr(a.frozen.figures, name)[k], getattr(d.closed_loop, name)
            assert mine == pytest.approx(theirs, rel=1e-9, abs=1e-12), (which, point.gap, name)
        assert a.frozen.figures.zeta[k] == pytest.approx(d.closed_loop.dominant.zeta, rel=1e-9)
        assert point.parts.op.bias_current == pytest.approx(d.operating_point.bias_current, rel=1e-12)


def test_the_breakpoint_config_is_linearised_at_the_holding_current():
    config = load_config(PAPER)
    point = gain_table(config).points[0]
    op = design(point.config).operating_point
    assert op.gap == 0.8e-3 and op.is_equilibrium
    assert point.config.zero_current is None and point.config.schedule is None
    assert op.bias_current == pytest.approx(-1.418, abs=1e-3)  # README: -1.42 A at 0.8 mm


@pytest.mark.parametrize("which", ["paper", "thesis"])
def test_midpoints_interpolate_their_neighbours(which, request):
    a = request.getfixturevalue(which)
    loops = [p.loop for p in a.table.points]
    for k in range(len(loops) - 1):
        mid = interpolated_loop(loops[k], loops[k + 1], 0.5)
        for m in "ABCD":
            lower, upper = getattr(loops[k].law, m), getattr(loops[k + 1].law, m)
            assert np.array_equal(getattr(mid.law, m), lower + 0.5 * (upper - lower))
        (kp_a, ki_a), (kp_b, ki_b), (kp, ki) = current_gains(loops[k]), current_gains(loops[k + 1]), current_gains(mid)
        assert kp == kp_a + 0.5 * (kp_b - kp_a) and ki == pytest.approx(ki_a + 0.5 * (ki_b - ki_a), rel=1e-15)


def test_the_current_pi_is_affine_in_kp_and_ki():
    # what makes the analysis's (K_P, K_I) interpolation the firmware's matrix interpolation: the
    # thesis schedule changes the CDM current PI with L(x)
    from levtune.loop.cascade import current_pi

    a = analyse_schedule(load_config(THESIS))
    first, second = a.table.points[3], a.table.points[4]
    assert current_gains(first.loop) != current_gains(second.loop)
    mid = interpolated_loop(first.loop, second.loop, 0.5)
    g = mid.cascade
    block = current_pi(g, g.current_kp, g.current_tn)
    s = schedule(a.table)
    sb = s.blocks["current"]
    for m, mine in (("A", block.A), ("C", block.C)):
        assert np.allclose(getattr(sb, m)[3] + 0.5 * (getattr(sb, m)[4] - getattr(sb, m)[3]), mine, rtol=1e-12)
    # the block's columns in (e) coordinates: B_ref, D_ref of the analysed (ref, meas) block
    assert np.allclose(sb.B[3, :, 0] + 0.5 * (sb.B[4, :, 0] - sb.B[3, :, 0]), block.B[:, 0], rtol=1e-12)
    assert np.allclose(sb.D[3, :, 0] + 0.5 * (sb.D[4, :, 0] - sb.D[3, :, 0]), block.D[:, 0], rtol=1e-12)


def test_nearest_analyses_each_midpoint_with_both_neighbours():
    gaps = np.array([1.0, 2.0, 4.0])
    gap, lower, weight = frozen_pairs(gaps, "nearest")
    assert list(gap) == [1.0, 2.0, 4.0, 1.5, 3.0, 1.5, 3.0]
    assert list(lower) == [0, 1, 2, 0, 1, 0, 1] and list(weight) == [0, 0, 0, 0, 0, 1, 1]
    gap, lower, weight = frozen_pairs(gaps, "linear")
    assert list(gap) == [1.0, 2.0, 4.0, 1.5, 3.0] and list(weight) == [0, 0, 0, 0.5, 0.5]


def test_the_float32_interpolation_is_the_formula_in_float32(paper):
    s = schedule(paper.table)
    g = s.gaps32
    f32 = np.float32
    for sigma in (g[0], f32(0.5) * (g[2] + g[3]), g[5], f32(g[5] + f32(1e-6)), g[-1], f32(0.1e-3), f32(2e-3)):
        k, w = interval(s, sigma)
        assert 0 <= k <= g.size - 2 and 0 <= w <= 1 and w.dtype == np.float32
        table = s.blocks["gap"].coefficients32()["C"]
        value = interpolate(table, k, w)
        assert value.dtype == np.float32
        expected = table[k] + w * (table[k + 1] - table[k])
        assert np.array_equal(value, expected)
    # at a breakpoint the weight is exactly 0 (or 1 at the last): the breakpoint's coefficients
    k, w = interval(s, g[4])
    assert (k, w) == (4, 0.0)
    assert np.array_equal(interpolate(s.blocks["gap"].coefficients32()["D"], k, w), s.blocks["gap"].coefficients32()["D"][4])


def test_integrators_are_in_output_units_and_read_the_error_only(paper, thesis):
    for a in (paper, thesis):
        s = schedule(a.table)
        for name, sb in s.blocks.items():
            for state, output in sb.block.integrators:
                assert np.all(sb.C[:, output, state] == 1.0), name
                errors = [j for j, sig in enumerate(sb.block.signals) if sig.minus is not None]
                others = [j for j in range(len(sb.block.signals)) if j not in errors]
                assert np.all(sb.B[:, state, others] == 0.0), name


def test_trims_rest_each_breakpoint_at_its_holding_current(paper):
    s = schedule(paper.table)
    for k, p in enumerate(paper.table.points):
        assert s.blocks["gap"].trim[k, 0] == pytest.approx(p.parts.op.bias_current, abs=1e-12)
        assert s.blocks["current"].trim[k, 0] == pytest.approx(p.parts.op.resistance * p.parts.op.bias_current,
                                                              abs=1e-12)


def test_at_a_breakpoint_the_scheduled_controller_runs_that_points_controller(paper):
    # the same linear controller about the same operating point: the exported block of the
    # breakpoint's design, on inputs about its gap; float32 apart from the offsets' rounding
    s = schedule(paper.table)
    k = 4
    point = paper.table.points[k]
    gap = point.gap
    ctrl, _ = controllers(s, gap, point.parts.op.bias_current, point.parts.op.resistance)
    own = Controller(point.blocks["gap"])
    rng = np.random.default_rng(3)
    meas = gap + 20e-6 * rng.standard_normal(200)
    for x in meas:
        mine = ctrl["gap"].sample(gap, x)[0][0]
        theirs = own.sample(gap, x)[0][0]
        assert mine == pytest.approx(theirs, abs=2e-4), (mine, theirs)


def test_frozen_block_is_the_float64_interpolation(paper):
    s = schedule(paper.table)
    g = s.gaps
    mid = 0.5 * (g[1] + g[2])
    block = frozen_block(s, "gap", mid)
    sb = s.blocks["gap"]
    assert np.allclose(block.C, 0.5 * (sb.C[1] + sb.C[2]), rtol=1e-14)
    assert block.outputs[0].offset == pytest.approx(0.5 * (sb.trim[1, 0] + sb.trim[2, 0]), rel=1e-14)


def test_fig13_ramps_with_the_schedule_stay_off_both_stops():
    config = load_config(PAPER)
    a = analyse_schedule(config)
    for n, scenario in enumerate(config.simulate.scenario):
        assert scenario.kind == "ramp" and scenario.rate == pytest.approx(10e-3)
        inp, m = scenario_run(config, a, scenario, f"simulate.scenario.{n}")
        assert m.contacts[0] == 0 and m.time_on_low_stop[0] == 0 and m.time_on_high_stop[0] == 0, scenario.label
        assert m.saturation_time[0] == 0
        assert m.overshoot[0] < 0.25


@pytest.mark.slow
def test_the_schedule_beats_the_fixed_controllers_on_the_paper_ramps(paper):
    m = motion(paper)
    assert m.rate.slow and m.rate.ratio < 0.1
    down = m.runs["ramp 1.3 -> 0.8 mm at 10 mm/s"]
    scheduled, fixed = down["scheduled"].values, down["fixed 1.1 mm"].values
    assert scheduled["contacts"] == 0 and fixed["contacts"] >= 1 and fixed["time_on_low_stop"] > 0.1
    stairs = m.runs["staircase 0.8 -> 1.3 mm in 100 um"]
    assert stairs["scheduled"].values["overshoot"] < 0.3 < stairs["fixed 1.1 mm"].values["overshoot"]


def test_frozen_worst_case_beats_the_config_design(paper):
    worst, i = paper.frozen.worst("phase_margin_deg")
    assert paper.frozen.gap[i] == pytest.approx(0.8e-3)
    assert worst > paper.nominal.worst("phase_margin_deg")
    assert paper.best_fixed.worst("phase_margin_deg") <= worst + 1e-9


def test_rate_ratio_flags_a_fast_schedule(paper):
    from levtune.schedule.simulate import SLOW, rate_check

    slow = rate_check(paper, 10e-3)
    fast = rate_check(paper, 10e-3 * SLOW / slow.ratio * 2)
    assert slow.slow and not fast.slow
    assert fast.ratio == pytest.approx(2 * SLOW, rel=1e-12)


def test_cli_table_and_json(tmp_path):
    result = run_cli("schedule", str(PAPER), "--no-simulate")
    assert result.returncode == 0, result.stderr
    assert "Gain table" in result.stdout and "19.95°" in result.stdout
    result = run_cli("schedule", str(PAPER), "--json", "--no-simulate")
    data = json.loads(result.stdout)
    assert len(data["breakpoints"]) == 11 and len(data["points"]) == 21
    assert data["worst"]["phase_margin_deg"]["gap"] == pytest.approx(0.8e-3)
    assert "runs" not in data


def test_check_judges_the_worst_point_and_the_scheduled_ramps():
    result = run_cli("check", str(PAPER), "--format", "json")
    assert result.returncode == 0, result.stdout
    text = result.stdout
    assert "at gap 0.8 mm (breakpoint) (worst of 21 schedule points" in text
    assert "scheduled controller on the nonlinear plant" in text


@pytest.mark.slow
def test_check_fails_a_requirement_the_schedule_misses(tmp_path):
    text = PAPER.read_text(encoding="utf-8").replace('min_phase_margin = "19.5 deg"', 'min_phase_margin = "20 deg"')
    path = tmp_path / "tight.toml"
    path.write_text(text, encoding="utf-8")
    result = run_cli("check", str(path))
    assert result.returncode == 1
    assert re.search(r"phase margin 20\.0° at gap 0\.8 mm \(breakpoint\).*required ≥ 20\.0°", result.stdout)


BAD = [
    ('points = [0.8e-3]', "schedule.points", "at least 2 points"),
    ('points = 1', "schedule.points", "must be 2 to"),
    ('points = [0.8e-3, "1 kg"]', "schedule.points", "kg"),
    ('points = ["0.8 mm", -1.0]', "schedule.points", "no positive gap"),
    ('points = [0.8e-3, 1.0e-3, 0.9e-3]', "schedule.points", "must increase"),
    ('points = [0.8e-3, 1.6e-3]\ngap_range = [0.8e-3, 1.3e-3]', "schedule.points", "outside schedule.gap_range"),
    ('points = [0.4e-3, 1.0e-3]', "schedule.points", "outside actuator.gap_range"),
    ('points = 5\ngap_range = [0.8e-3, 1.6e-3]', "schedule.gap_range", "within actuator.gap_range"),
    ('points = 5', "schedule.points", "needs the range"),
    ('points = 5\ngap_range = [0.8e-3, 1.3e-3]\nvariable = "measured"', "schedule.filter_tau", "needs filter_tau"),
    ('points = 5\ngap_range = [0.8e-3, 1.3e-3]\nover = "payload"', "schedule.over", "gap"),
    ('points = true', "schedule.points", "boolean"),
]


@pytest.mark.parametrize("section, key, words", BAD, ids=[b[0] for b in BAD])
def test_bad_schedule_is_one_line_naming_the_key_and_writes_nothing(section, key, words, tmp_path):
    text = re.sub(r"\[schedule\].*?(?=\n\[\[simulate)", "[schedule]\n" + section + "\n", PAPER.read_text(encoding="utf-8"),
                  flags=re.S)
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "design.toml"
    for args in (("schedule", str(path)), ("design", str(path), "--output", str(out))):
        result = run_cli(*args)
        assert result.returncode == 2, (args, result.stdout, result.stderr)
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and key in lines[0] and "bad.toml" in lines[0] and words in lines[0], lines
        assert not out.exists()


@pytest.mark.parametrize("config, words", [
    ("rickwaertz2021.toml", "zero-current loop moves the gap"),
    ("ahmed2016-zero-power.toml", "zero-power loop has no gap set point"),
])
def test_a_schedule_over_a_variable_the_loop_does_not_have(config, words, tmp_path):
    text = (CONFIGS / config).read_text(encoding="utf-8")
    low, high = parse_config(text).actuator.gap_range
    text += f"\n[schedule]\npoints = 3\ngap_range = [{low * 1.1!r}, {high * 0.9!r}]\n"
    path = tmp_path / "over.toml"
    path.write_text(text, encoding="utf-8")
    result = run_cli("schedule", str(path))
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "schedule.over" in lines[0] and words in lines[0], lines


def test_a_bias_current_float64_cannot_carry_is_one_line_naming_the_loop(tmp_path):
    """A bias current of 1e-308 A leaves the thesis electromagnet no force gain, so its CDM gains
    are infinite: schedule says so in one line, as design does (it was a LinAlgError)."""
    text = re.sub(r"(?m)^bias_current = .*$", "bias_current = 1e-308",
                  (CONFIGS / "ahmed2016-pd-scheduled.toml").read_text(encoding="utf-8"))
    path = tmp_path / "tiny.toml"
    path.write_text(text, encoding="utf-8")
    for command in (("schedule", "--no-simulate"), ("design",)):
        result = run_cli(command[0], str(path), *command[1:])
        assert result.returncode == 2, (command, result.stderr)
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and "gap_loop: the loop cannot be analysed in float64" in lines[0], lines


def test_a_breakpoint_that_cannot_hold_the_load_names_the_points(tmp_path):
    # at 0.5 mm (the stator stop) the magnets pull harder than the lower current limit can undo
    text = re.sub(r"\[schedule\].*?(?=\n\[\[simulate)", "[schedule]\npoints = [0.5e-3, 1.0e-3]\n",
                  PAPER.read_text(encoding="utf-8"), flags=re.S)
    path = tmp_path / "far.toml"
    path.write_text(text, encoding="utf-8")
    result = run_cli("schedule", str(path), "--no-simulate")
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "schedule.points" in lines[0] and "0.5 mm" in lines[0], lines


def test_measured_variable_runs_with_its_filter(tmp_path):
    from levtune.schedule.simulate import ramp_inputs, scheduled_run, base_config
    from levtune.simulation import plant_table

    text = PAPER.read_text(encoding="utf-8").replace('variable = "set-point"',
                                                     'variable = "measured"\nfilter_tau = "5 ms"')
    config = parse_config(text)
    a = analyse_schedule(config)
    s = schedule(a.table, "linear", "measured", 5e-3)
    assert 0 < s.filter_coefficient < 1
    base = design(base_config(config))
    table = plant_table.design_table(base)
    inp = ramp_inputs(base, config, 1.0e-3, 0.9e-3, 1e-3, 0.2)
    traces = scheduled_run(s, base, table, inp)
    assert not traces.contact.any()
    assert abs(traces.gap[0, -1] - 0.9e-3) < 5e-6


def test_trim_false_holds_the_trims_at_the_configs_gap(paper):
    s = schedule(paper.table, trim=False)
    full = schedule(paper.table)
    for name, sb in s.blocks.items():
        assert np.all(sb.trim == sb.trim[0])
        at_x0 = frozen_block(full, name, paper.table.x0).outputs[0].offset
        assert sb.trim[0, 0] == pytest.approx(at_x0, rel=1e-12, abs=1e-12)
        assert np.array_equal(sb.C, full.blocks[name].C)


def test_simulate_runs_the_scheduled_controller_unless_fixed():
    args = ("simulate", str(PAPER), "--ramp", "1.1 mm", "0.8 mm", "10 mm/s", "--json")
    scheduled = json.loads(run_cli(*args).stdout)
    fixed = json.loads(run_cli(*args, "--fixed").stdout)
    metrics_of = [r["scenarios"][0]["metrics"] for r in (scheduled, fixed)]
    assert metrics_of[0]["contacts"] == 0 and metrics_of[1]["contacts"] >= 1
    assert scheduled["engine"] == "python-scheduled" and fixed["engine"] != "python-scheduled"
    result = run_cli("simulate", str(PAPER), "--monte-carlo", "3")
    assert result.returncode == 2 and "--monte-carlo" in result.stderr
    result = run_cli("simulate", str(PAPER), "--engine", "kernel")
    assert result.returncode == 2 and "--engine" in result.stderr


def test_check_says_when_a_rate_is_too_fast_for_the_schedule(tmp_path):
    text = PAPER.read_text(encoding="utf-8").replace('max_rate = "10 mm/s"', 'max_rate = "200 mm/s"')
    path = tmp_path / "fast.toml"
    path.write_text(text, encoding="utf-8")
    result = run_cli("check", str(path))
    assert result.returncode == 1
    assert re.search(r"schedule: TOO FAST for the schedule \(ratio above 0\.1\): schedule\.max_rate 200 mm/s: 0\.29",
                     result.stdout)


TUNE_BUDGET = "\n[tune]\npopulation = 8\ngenerations = 8\nrounds = 1\n"


def _tuned_config(smoothness: float):
    text = re.sub(r"^points = 11 .*$", "points = 3", PAPER.read_text(encoding="utf-8"), flags=re.M)
    text = text.replace('variable = "set-point"', f'variable = "set-point"\nsmoothness = {smoothness!r}')
    return parse_config(text + TUNE_BUDGET)


def _roughness(table) -> float:
    total = 0.0
    for a, b in zip(table.tuned[:-1], table.tuned[1:]):
        total += sum(np.log(b.values[k] / a.values[k]) ** 2 for k in a.values)
    return total


def test_tune_schedule_each_point_and_the_smoothness_penalty_holds_neighbours_together():
    loose, tight = analyse_schedule(_tuned_config(0.0)), analyse_schedule(_tuned_config(100.0))
    for a in (loose, tight):
        assert len(a.table.tuned) == 3 and all(t.values and not t.note for t in a.table.tuned)
        # a tuned breakpoint is levtune design of its config with the tuned values
        point = a.table.points[1]
        d = design(point.config)
        assert a.frozen.figures.phase_margin_deg[1] == pytest.approx(d.closed_loop.phase_margin_deg, rel=1e-9)
        assert point.config.gap_loop.kc == a.table.tuned[1].values["gap_loop.kc"]
    assert _roughness(tight.table) < _roughness(loose.table)
    closed = analyse_schedule(load_config(PAPER))
    assert loose.frozen.worst("phase_margin_deg")[0] > closed.frozen.worst("phase_margin_deg")[0] + 5


@pytest.mark.parametrize("export, key", [('target = "stm32"', "export.target"),
                                         ('target = "c2000"\nfixed = "q15"', "export.target"),
                                         ('fixed = "q7"', "export.fixed")])
def test_a_schedule_refuses_an_export_it_cannot_write(export, key, tmp_path):
    path = tmp_path / "export.toml"
    path.write_text(PAPER.read_text(encoding="utf-8") + f"\n[export]\n{export}\n", encoding="utf-8")
    result = run_cli("export-header", str(path), "-o", str(tmp_path / "x.h"))
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and key in lines[0], lines
    assert not (tmp_path / "x.h").exists()
