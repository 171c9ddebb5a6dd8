"""The scheduled header over the settled gap (``over = "settled-gap"``): the zero-current
cascade (the scheduled current PI and gap law with the zero-current integrator as the
unscheduled header runs it) and the zero-power four-state feedback, the same float32 numbers as
``levtune trace`` and the simulation, bit for bit, on the host and on an emulated Cortex-M7
(tests/pil.py), across every breakpoint; export-header, trace, check --headers and what is
refused."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import pil
from conftest import ROOT, run_cli
from levtune.config import load_config, parse_config
from levtune.errors import ConfigError
from levtune.firmware.settings import settings_for
from levtune.schedule import controller as sc
from levtune.schedule import header as scheduled_header
from levtune.schedule.controller import controllers, held_block, interval, trace
from levtune.schedule.simulate import (
    base_config,
    payload_inputs,
    scheduled_controller,
    scheduled_run,
    settle_time,
)
from test_schedule_header import PREFIX, crossing_inputs, driver

pytestmark = pytest.mark.numeric

ZERO_CURRENT = ROOT / "examples" / "schedule" / "rickwaertz2021-settled-gap.toml"
ZERO_POWER = ROOT / "examples" / "schedule" / "ahmed2016-zero-power-settled-gap.toml"
f32 = np.float32


def header_text(path) -> str:
    config = load_config(path)
    return scheduled_header.render(scheduled_controller(config), config, config_name=path.name,
                                   settings=settings_for(config)).text


def step_driver(name: str, n: int, columns: dict[str, np.ndarray], args: tuple[str, ...], filtered: bool) -> str:
    """A driver of block ``name`` on input columns ``args``: ``filtered``, scheduled on the
    measured gap through the header's filter each sample, as the firmware does; else a block
    the header runs without the lookup (the held zero-current loop)."""
    arrays = "".join(pil.c_float_array(f"in_{c}", columns[c]) for c in args)
    call = ", ".join(["at"] * filtered + [f"in_{a}[k]" for a in args])
    start = "    float sigma = in_gap_meas[0];\n" if filtered else ""
    lookup = (f"        {PREFIX}schedule_at_t at = {PREFIX}schedule_at({PREFIX}schedule_filter(&sigma, "
              "in_gap_meas[k]));\n" if filtered else "")
    return (f'#include "pil_io.h"\n#include "scheduled.h"\n{arrays}'
            f"int main(void)\n{{\n    {PREFIX}{name}_state s;\n    size_t k;\n{start}    {PREFIX}{name}_init(&s);\n"
            f"    for (k = 0; k < {n}; ++k) {{\n{lookup}        float out[1];\n"
            f"        out[0] = {PREFIX}{name}_step(&s, {call});\n        pil_emit(out, 1);\n    }}\n"
            "    return 0;\n}\n")


def zero_current_currents(n: int, rng: np.random.Generator) -> np.ndarray:
    """Coil currents that drive the zero-current integrator into both clamps of its correction
    (-0.6 mm, +0.4 mm at -K_r T = -5e-7 m/A a sample) and back out of them."""
    big = np.concatenate([np.full(n // 4, 400.0), np.full(n // 4, -600.0), np.full(n // 4, 500.0)])
    return (np.concatenate([big, rng.standard_normal(n - big.size)])).astype(np.float32)


def bits(values: np.ndarray) -> list[int]:
    return np.asarray(values, dtype=np.float32).view(np.uint32).tolist()


def on_target(target: str, path):
    """(schedule, header text) of ``path`` for a PIL run on ``target`` (skipped without its tools)."""
    pil.require(target)
    return scheduled_controller(load_config(path)), header_text(path)


def run_on(target: str, text: str, main: str, workdir) -> np.ndarray:
    return pil.parse_float32_lines(pil.build_and_run(target, {"scheduled.h": text}, main, workdir))[:, 0]


@pytest.mark.parametrize("target", pil.TARGETS)
def test_zero_current_header_is_the_reference_bit_for_bit_across_every_breakpoint(target, tmp_path):
    sched, text = on_target(target, ZERO_CURRENT)
    assert list(sched.blocks) == ["current", "gap", "zero_current"] and sched.variable == "measured"
    rng = np.random.default_rng(3)
    columns = crossing_inputs(sched.gaps, rng)
    n = columns["sigma"].size
    assert {interval(sched, s)[0] for s in columns["sigma"]} == set(range(sched.gaps.size - 1))
    for name in ("gap", "current"):  # the lookup given sigma: every interval, both ends, the breakpoints
        args = sched.blocks[name].block.arg_names
        expected = trace(sched, name, columns)[sched.blocks[name].block.outputs[0].name]
        got = run_on(target, text, driver(name, n, columns, args), tmp_path / name)
        assert bits(got) == bits(expected), (name, target)
    # the gap law scheduled on the filtered measured gap, the filter in the header
    ctrl = sc.ScheduledController(sched, "gap", sc.Scheduler(sched, float(columns["gap_meas"][0])))
    expected = np.array([ctrl.sample(r, m)[0][0] for r, m in zip(columns["gap_ref"], columns["gap_meas"])],
                        dtype=np.float32)
    got = run_on(target, text, step_driver("gap", n, columns, ("gap_ref", "gap_meas"), True), tmp_path / "filtered")
    assert bits(got) == bits(expected), target
    # the zero-current integrator, unscheduled, through both clamps of its correction
    m = 600
    zc = {"i_meas": zero_current_currents(m, rng)}
    expected = trace(sched, "zero_current", zc)["gap_corr"]
    assert expected.min() == f32(-6e-4) and expected.max() == f32(4e-4)
    got = run_on(target, text, step_driver("zero_current", m, zc, ("i_meas",), False), tmp_path / "zc")
    assert bits(got) == bits(expected), target


@pytest.mark.parametrize("target", pil.TARGETS)
def test_zero_power_header_is_the_reference_bit_for_bit_across_every_breakpoint(target, tmp_path):
    sched, text = on_target(target, ZERO_POWER)
    assert list(sched.blocks) == ["state_feedback"]
    sb = sched.blocks["state_feedback"]
    assert np.all(sb.trim == sb.trim[0])  # held
    rng = np.random.default_rng(9)
    columns = crossing_inputs(sched.gaps, rng)
    n = columns["sigma"].size
    args = sb.block.arg_names
    assert args == ("gap_meas", "i_meas")
    expected = trace(sched, "state_feedback", columns)["v"]
    assert expected.min() == f32(-45.0) or expected.max() == f32(45.0)  # a clamp acts
    got = run_on(target, text, driver("state_feedback", n, columns, args), tmp_path / "sf")
    assert bits(got) == bits(expected), target
    ctrl = sc.ScheduledController(sched, "state_feedback", sc.Scheduler(sched, float(columns["gap_meas"][0])))
    expected = np.array([ctrl.sample(g, i)[0][0] for g, i in zip(columns["gap_meas"], columns["i_meas"])],
                        dtype=np.float32)
    got = run_on(target, text, step_driver("state_feedback", n, columns, args, True), tmp_path / "filtered")
    assert bits(got) == bits(expected), target


def filtered(sched, start_gap: float, gap_meas: np.ndarray) -> np.ndarray:
    """The scheduling variable of each gap sample: the header's schedule_filter from the gap at rest."""
    a, s = sched.filter_coefficient, f32(start_gap)
    out = np.empty(gap_meas.size, dtype=np.float32)
    for k, g in enumerate(gap_meas.astype(np.float32)):
        s = f32(s + a * (g - s))
        out[k] = s
    return out


def _simulation(path, heavy_first: bool = True):
    from levtune.pipeline.run import design
    from levtune.schedule.analysis import analyse_schedule
    from levtune.simulation import plant_table

    config = load_config(path)
    analysis = analyse_schedule(config)
    sched = scheduled_controller(config, analysis.table)
    base = design(base_config(config), reference_models=False, allow_unstable=True)
    table = plant_table.design_table(base)
    low, high = analysis.table.gaps[0], analysis.table.gaps[-1]
    a, b = (high, low) if heavy_first else (low, high)
    inp = payload_inputs(base, config, a, b, 0.2, settle_time(base, analysis.table), 0.01)
    return config, sched, base, table, inp


@pytest.mark.slow
def test_a_zero_current_payload_run_is_the_headers_trace():
    # the commands the simulation applied, sample for sample, are what the header's step
    # functions (levtune trace) compute from the same inputs, in the header's calling sequence
    from levtune.simulation import linear

    config, sched, base, table, inp = _simulation(ZERO_CURRENT)
    traces = scheduled_run(sched, base, table, inp)
    _, start = controllers(sched, inp.start_gap, inp.start_current, float(table.resistance[0]))
    m = linear.oversampling(base)
    n = inp.samples
    g = np.arange(0, n, m)
    i_meas = traces.i_meas[0].astype(np.float32)
    gap_meas = traces.gap_meas[0, g].astype(np.float32)
    corr = trace(sched, "zero_current", {"i_meas": i_meas[g]}, states=start.states["zero_current"])["gap_corr"]
    assert corr.min() < corr[0] - 1e-4  # the integrator moves the reference over the run
    sigma = filtered(sched, inp.start_gap, gap_meas)
    ref = (inp.gap_ref[g].astype(np.float32) + corr).astype(np.float32)
    i_ref = trace(sched, "gap", {"gap_ref": ref, "gap_meas": gap_meas, "sigma": sigma},
                  states=start.states["gap"])["i_ref"]
    assert bits(i_ref) == bits(traces.command[0, g])
    held = np.concatenate([[start.command], i_ref[:-1]])
    owner = np.arange(n) // m
    v = trace(sched, "current", {"i_ref": held[owner].astype(np.float32), "i_meas": i_meas, "sigma": sigma[owner]},
              states=start.states["current"])["v"]
    assert bits(v) == bits(traces.voltage[0])
    assert {interval(sched, s)[0] for s in sigma} == set(range(sched.gaps.size - 1))


def test_a_zero_power_payload_run_is_the_headers_trace():
    config, sched, base, table, inp = _simulation(ZERO_POWER)
    traces = scheduled_run(sched, base, table, inp)
    _, start = controllers(sched, inp.start_gap, inp.start_current, float(table.resistance[0]))
    gap_meas = traces.gap_meas[0].astype(np.float32)
    sigma = filtered(sched, inp.start_gap, gap_meas)
    v = trace(sched, "state_feedback", {"gap_meas": gap_meas, "i_meas": traces.i_meas[0].astype(np.float32),
                                        "sigma": sigma}, states=start.states["state_feedback"])["v"]
    assert bits(v) == bits(traces.voltage[0])
    assert {interval(sched, s)[0] for s in sigma} == set(range(sched.gaps.size - 1))


@pytest.mark.slow
def test_the_held_zero_current_block_runs_what_the_scheduled_one_ran(monkeypatch):
    # K_r is the same at every breakpoint: the unscheduled evaluation the header prints gives
    # the simulation the very numbers the interpolated one gave
    config, sched, base, table, inp = _simulation(ZERO_CURRENT, heavy_first=False)
    assert held_block(sched, "zero_current") is not None
    held = scheduled_run(sched, base, table, inp)
    monkeypatch.setattr(sc, "held_block", lambda *_: None)
    interpolated = scheduled_run(sched, base, table, inp)
    for field in ("gap", "current", "command", "voltage"):
        assert np.array_equal(getattr(held, field), getattr(interpolated, field)), field


def _variant(tmp_path, path, old: str, new: str, name: str = "variant.toml"):
    text = path.read_text(encoding="utf-8")
    assert old in text
    out = tmp_path / name
    out.write_text(text.replace(old, new), encoding="utf-8")
    return out


def test_export_header_trace_and_check_headers(tmp_path):
    # the example fails the fixed design's envelope requirement: refused as any failing config,
    # written with --force; with that requirement met, written as is and compared by check
    out = tmp_path / "settled.h"
    result = run_cli("export-header", str(ZERO_CURRENT), "-o", str(out))
    assert result.returncode == 2 and "min_gain_margin_lower" in result.stderr and not out.exists()
    result = run_cli("export-header", str(ZERO_CURRENT), "--force", "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert "FORCED EXPORT" in out.read_text() and "levtune_zero_current_step(levtune_zero_current_state *s, " \
        "float i_meas)" in out.read_text()
    path = _variant(tmp_path, ZERO_CURRENT, 'min_gain_margin_lower = "6 dB"', 'min_gain_margin_lower = "5 dB"',
                    "settled.toml")
    folder = tmp_path / "include"
    folder.mkdir()
    result = run_cli("export-header", str(path), "-o", str(folder / "settled.h"))
    assert result.returncode == 0, result.stderr
    config = load_config(path)
    expected = scheduled_header.render(scheduled_controller(config), config, config_name=path.name,
                                       settings=settings_for(config)).text
    assert (folder / "settled.h").read_text() == expected
    assert "static const float levtune_gap_C_0_1[7]" in expected and "LEVTUNE_SCHEDULE_FILTER" in expected
    assert run_cli("check", str(path), "--headers", str(folder)).returncode == 0
    (folder / "settled.h").write_text("stale\n", encoding="utf-8")
    assert run_cli("check", str(path), "--headers", str(folder)).returncode == 1
    csv = tmp_path / "in.csv"
    csv.write_text("i_meas\n0.5\n-1\n", encoding="utf-8")
    result = run_cli("trace", str(path), "--loop", "zero-current", "--input", str(csv))
    assert result.returncode == 0, result.stderr
    # gap_corr = x + D u with D = -K_r T / 2, x <- x - K_r T u (K_r T = 5e-7 m/A)
    assert result.stdout.splitlines() == ["i_meas,gap_corr", "0.5,-1.25e-07", "-1.0,0.0"]
    csv.write_text("gap_ref,gap_meas,sigma\n0.0011,0.0011,0.0011\n0.0011,0.00109,0.0009\n", encoding="utf-8")
    result = run_cli("trace", str(path), "--loop", "gap", "--input", str(csv))
    assert result.returncode == 0 and result.stdout.splitlines()[0] == "gap_ref,gap_meas,sigma,i_ref"
    result = run_cli("trace", str(path), "--loop", "state-feedback", "--input", str(csv))
    assert result.returncode == 2 and "--loop" in result.stderr and "zero-current" in result.stderr


def test_zero_power_export_header_and_trace(tmp_path):
    out = tmp_path / "zp.h"
    result = run_cli("export-header", str(ZERO_POWER), "--force", "-o", str(out))
    assert result.returncode == 0, result.stderr
    text = out.read_text()
    assert "levtune_state_feedback_step(levtune_state_feedback_state *s, levtune_schedule_at_t at, " \
        "float gap_meas, float i_meas)" in text and "zero_current" not in text
    csv = tmp_path / "in.csv"
    csv.write_text("gap_meas,i_meas,sigma\n0.0065,0,0.0065\n0.0066,0.1,0.0061\n", encoding="utf-8")
    result = run_cli("trace", str(ZERO_POWER), "--loop", "state-feedback", "--input", str(csv))
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[0] == "gap_meas,i_meas,sigma,v"
    config = load_config(ZERO_POWER)
    sched = scheduled_controller(config)
    columns = {"gap_meas": np.array([0.0065, 0.0066], np.float32), "i_meas": np.array([0, 0.1], np.float32),
               "sigma": np.array([0.0065, 0.0061], np.float32)}
    v = trace(sched, "state_feedback", columns)["v"]
    assert bits([f32(line.split(",")[-1]) for line in result.stdout.splitlines()[1:]]) == bits(v)


@pytest.mark.parametrize("path", [ZERO_CURRENT, ZERO_POWER], ids=lambda p: p.stem)
def test_fixed_point_over_the_settled_gap_is_refused_naming_the_option(path, tmp_path):
    # (a zero-power schedule's [export] fixed is refused by the config itself, naming export)
    out = tmp_path / "x.h"
    cases = [(("--fixed", "q15"), "--fixed", path)]
    if path == ZERO_CURRENT:
        source = tmp_path / "with-export.toml"
        source.write_text(path.read_text(encoding="utf-8") + '\n[export]\nfixed = "q31"\n', encoding="utf-8")
        cases.append(((), "export.fixed", source))
    for args, key, source in cases:
        result = run_cli("export-header", str(source), "--force", *args, "-o", str(out))
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert result.returncode == 2 and len(lines) == 1 and key in lines[0] and "float32 only" in lines[0], lines
        assert not out.exists()
    csv = tmp_path / "in.csv"
    csv.write_text("i_meas,gap_meas,sigma\n0,0.001,0.001\n", encoding="utf-8")
    loop = "zero-current" if path == ZERO_CURRENT else "state-feedback"
    result = run_cli("trace", str(path), "--loop", loop, "--fixed", "q15", "--input", str(csv))
    assert result.returncode == 2 and "--fixed" in result.stderr and "float32 only" in result.stderr


def test_a_zero_current_gain_moving_over_the_breakpoints_is_refused_naming_it():
    from levtune.commands.schedule import check_settled

    config = load_config(ZERO_CURRENT)
    sched = scheduled_controller(config)
    sb = sched.blocks["zero_current"]
    B = sb.B.copy()
    B[-1] *= 1.5  # what a [tune] of zero_current.gain could give one breakpoint
    moved = replace(sched, blocks={**sched.blocks, "zero_current": replace(sb, B=B)})
    assert held_block(moved, "zero_current") is None
    with pytest.raises(ConfigError) as err:
        check_settled(config, moved, settings_for(config))
    assert err.value.key == "zero_current.gain" and "\n" not in err.value.message
    check_settled(parse_config(ZERO_CURRENT.read_text(encoding="utf-8")), sched, settings_for(config))
