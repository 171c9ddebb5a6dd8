"""The scheduled controller's C header: the same float32 numbers as ``levtune trace`` and the
simulation, bit for bit, on the host and on an emulated Cortex-M7 (tests/pil.py), on runs that
cross every breakpoint; what export-header refuses for a schedule."""

from __future__ import annotations

import numpy as np
import pytest

import pil
from conftest import CONFIGS, run_cli
from levtune.config import load_config
from levtune.firmware.settings import settings_for
from levtune.schedule import header as scheduled_header
from levtune.schedule.controller import controllers, interval, trace
from levtune.schedule.simulate import base_config, ramp_inputs, scheduled_controller, scheduled_run

pytestmark = pytest.mark.numeric

PAPER = CONFIGS / "rickwaertz2021-scheduled.toml"
THESIS = CONFIGS / "ahmed2016-pd-scheduled.toml"
PREFIX = "levtune_"


def crossing_inputs(gaps: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """A sequence of sigma below the table, at and around every breakpoint and midpoint, and
    beyond it; gap measurements and currents around it."""
    lo, hi = gaps[0], gaps[-1]
    sigma = [lo - 1e-4, lo]
    for a, b in zip(gaps[:-1], gaps[1:]):
        sigma += [a, np.nextafter(np.float32(a), np.float32(np.inf)), 0.5 * (a + b), b - 1e-9]
    sigma += [hi, hi + 1e-4]
    sigma = np.concatenate([np.asarray(sigma), np.linspace(lo - 5e-5, hi + 5e-5, 60)]).astype(np.float32)
    n = sigma.size
    return {"sigma": sigma, "gap_ref": sigma, "gap_meas": (sigma + 2e-5 * rng.standard_normal(n)).astype(np.float32),
            "i_ref": (0.5 * rng.standard_normal(n)).astype(np.float32),
            "i_meas": (0.5 * rng.standard_normal(n)).astype(np.float32)}


def driver(name: str, n: int, columns: dict[str, np.ndarray], args: tuple[str, ...]) -> str:
    arrays = "".join(pil.c_float_array(f"in_{c}", columns[c]) for c in ("sigma", *args))
    call = ", ".join(f"in_{a}[k]" for a in args)
    return (f'#include "pil_io.h"\n#include "scheduled.h"\n{arrays}'
            f"int main(void)\n{{\n    {PREFIX}{name}_state s;\n    size_t k;\n    {PREFIX}{name}_init(&s);\n"
            f"    for (k = 0; k < {n}; ++k) {{\n"
            f"        {PREFIX}schedule_at_t at = {PREFIX}schedule_at(in_sigma[k]);\n"
            f"        float out[1];\n        out[0] = {PREFIX}{name}_step(&s, at, {call});\n"
            "        pil_emit(out, 1);\n    }\n    return 0;\n}\n")


def header_text(path) -> str:
    config = load_config(path)
    sched = scheduled_controller(config)
    return scheduled_header.render(sched, config, config_name=path.name, settings=settings_for(config)).text


@pytest.mark.parametrize("target", pil.TARGETS)
@pytest.mark.parametrize("path", [PAPER, THESIS], ids=lambda p: p.stem)
def test_header_is_the_reference_bit_for_bit_across_every_breakpoint(path, target, tmp_path):
    pil.require(target)
    config = load_config(path)
    sched = scheduled_controller(config)
    text = header_text(path)
    columns = crossing_inputs(sched.gaps, np.random.default_rng(7))
    n = columns["sigma"].size
    for name in ("gap", "current"):
        args = sched.blocks[name].block.arg_names
        expected = trace(sched, name, columns)[sched.blocks[name].block.outputs[0].name]
        out = pil.build_and_run(target, {"scheduled.h": text}, driver(name, n, columns, args), tmp_path / name)
        got = pil.parse_float32_lines(out)[:, 0]
        assert got.view(np.uint32).tolist() == expected.view(np.uint32).tolist(), (path.name, name, target)


def test_a_ramp_on_the_nonlinear_plant_is_the_headers_trace():
    # the gap and current commands the simulation applied, sample for sample, are what the
    # header's step functions (levtune trace) compute from the same inputs and start states
    from levtune.pipeline.run import design
    from levtune.simulation import linear, plant_table

    config = load_config(PAPER)
    sched = scheduled_controller(config)
    base = design(base_config(config), reference_models=False)
    table = plant_table.design_table(base)
    inp = ramp_inputs(base, config, 1.3e-3, 0.8e-3, 10e-3, 0.05)  # crosses every breakpoint
    traces = scheduled_run(sched, base, table, inp)
    _, start = controllers(sched, inp.start_gap, inp.start_current, float(table.resistance[0]))
    m = linear.oversampling(base)
    n = inp.samples
    gap_samples = np.arange(0, n, m)
    ref = inp.gap_ref.astype(np.float32)
    gap_cols = {"gap_ref": ref[gap_samples], "gap_meas": traces.gap_meas[0, gap_samples].astype(np.float32),
                "sigma": ref[gap_samples]}
    i_ref = trace(sched, "gap", gap_cols, states=start.states["gap"])["i_ref"]
    assert np.array_equal(i_ref, traces.command[0, gap_samples].astype(np.float32))
    held = np.concatenate([[start.command], i_ref[:-1]])  # the command of the previous gap sample
    owner = np.arange(n) // m
    cur_cols = {"i_ref": held[owner].astype(np.float32), "i_meas": traces.i_meas[0].astype(np.float32),
                "sigma": ref[owner * m]}
    v = trace(sched, "current", cur_cols, states=start.states["current"])["v"]
    assert np.array_equal(v, traces.voltage[0].astype(np.float32))
    visited = {interval(sched, sigma)[0] for sigma in ref[gap_samples]}
    assert visited == set(range(sched.gaps.size - 1))  # every interval, every breakpoint crossed


def test_export_header_and_trace_cli(tmp_path):
    out = tmp_path / "scheduled.h"
    result = run_cli("export-header", str(PAPER), "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_text() == header_text(PAPER)
    assert "static const float levtune_gap_C_0_1[11]" in out.read_text()
    csv = tmp_path / "in.csv"
    csv.write_text("gap_ref,gap_meas,sigma\n0.001,0.001,0.001\n0.001,0.00101,0.001025\n", encoding="utf-8")
    result = run_cli("trace", str(PAPER), "--loop", "gap", "--input", str(csv))
    assert result.returncode == 0 and result.stdout.splitlines()[0] == "gap_ref,gap_meas,sigma,i_ref"
    for args, key in ((("--target", "stm32"), "--target"), (("--target", "c2000", "--fixed", "q15"), "--target")):
        result = run_cli("export-header", str(PAPER), *args, "-o", str(tmp_path / "x.h"))
        assert result.returncode == 2 and key in result.stderr and not (tmp_path / "x.h").exists()


@pytest.mark.slow
def test_check_headers_compares_the_scheduled_header(tmp_path):
    folder = tmp_path / "include"
    folder.mkdir()
    assert run_cli("export-header", str(PAPER), "-o", str(folder / "rickwaertz2021-scheduled.h")).returncode == 0
    assert run_cli("check", str(PAPER), "--headers", str(folder)).returncode == 0
    (folder / "rickwaertz2021-scheduled.h").write_text("stale\n", encoding="utf-8")
    assert run_cli("check", str(PAPER), "--headers", str(folder)).returncode == 1


def _variant(tmp_path, old: str, new: str):
    from levtune.config import parse_config

    text = PAPER.read_text(encoding="utf-8").replace(old, new)
    path = tmp_path / "variant.toml"
    path.write_text(text, encoding="utf-8")
    return path, parse_config(text)


def test_nearest_header_is_the_reference_bit_for_bit(tmp_path):
    pil.require("host")
    path, config = _variant(tmp_path, 'variable = "set-point"', 'variable = "set-point"\ninterpolation = "nearest"')
    sched = scheduled_controller(config)
    text = scheduled_header.render(sched, config, config_name=path.name, settings=settings_for(config)).text
    assert "nearest breakpoint" in text
    columns = crossing_inputs(sched.gaps, np.random.default_rng(11))
    n = columns["sigma"].size
    for name in ("gap", "current"):
        args = sched.blocks[name].block.arg_names
        expected = trace(sched, name, columns)[sched.blocks[name].block.outputs[0].name]
        got = pil.parse_float32_lines(pil.build_and_run("host", {"scheduled.h": text}, driver(name, n, columns, args),
                                                        tmp_path / name))[:, 0]
        assert got.view(np.uint32).tolist() == expected.view(np.uint32).tolist(), name


def test_measured_variable_filter_in_the_header_is_the_simulations(tmp_path):
    from levtune.schedule.controller import ScheduledController, Scheduler

    pil.require("host")
    path, config = _variant(tmp_path, 'variable = "set-point"', 'variable = "measured"\nfilter_tau = "5 ms"')
    sched = scheduled_controller(config)
    text = scheduled_header.render(sched, config, config_name=path.name, settings=settings_for(config)).text
    columns = crossing_inputs(sched.gaps, np.random.default_rng(5))
    start = np.float32(columns["gap_meas"][0])
    ctrl = ScheduledController(sched, "gap", Scheduler(sched, float(start)))
    expected = np.array([ctrl.sample(r, m)[0][0] for r, m in zip(columns["gap_ref"], columns["gap_meas"])],
                        dtype=np.float32)
    n = columns["sigma"].size
    arrays = "".join(pil.c_float_array(f"in_{c}", columns[c]) for c in ("gap_ref", "gap_meas"))
    main = (f'#include "pil_io.h"\n#include "scheduled.h"\n{arrays}'
            f"int main(void)\n{{\n    {PREFIX}gap_state s;\n    size_t k;\n    float sigma = in_gap_meas[0];\n"
            f"    {PREFIX}gap_init(&s);\n    for (k = 0; k < {n}; ++k) {{\n"
            f"        {PREFIX}schedule_at_t at = {PREFIX}schedule_at({PREFIX}schedule_filter(&sigma, in_gap_meas[k]));\n"
            f"        float out[1];\n        out[0] = {PREFIX}gap_step(&s, at, in_gap_ref[k], in_gap_meas[k]);\n"
            "        pil_emit(out, 1);\n    }\n    return 0;\n}\n")
    got = pil.parse_float32_lines(pil.build_and_run("host", {"scheduled.h": text}, main, tmp_path / "measured"))[:, 0]
    assert got.view(np.uint32).tolist() == expected.view(np.uint32).tolist()
