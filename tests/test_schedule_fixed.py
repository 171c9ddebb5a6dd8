"""The scheduled controller's fixed-point header (--fixed q15|q31): the integers of
``schedule.fixedpoint`` (``levtune trace --fixed``) bit for bit, on the host and on an emulated
Cortex-M7 (tests/pil.py), on runs at, beside and between every breakpoint and beyond the table;
close to the float32 controller; what export-header, trace and the config refuse."""

from __future__ import annotations

import numpy as np
import pytest

import pil
from conftest import run_cli
from levtune.config import load_config, parse_config
from levtune.firmware import fixedpoint as fixed_firmware
from levtune.firmware.settings import Settings
from levtune.schedule import fixedpoint, header as scheduled_header
from levtune.schedule.controller import trace as float_trace
from levtune.schedule.simulate import scheduled_controller
from test_schedule_header import PAPER, PREFIX, THESIS, crossing_inputs

pytestmark = pytest.mark.numeric

FORMATS = ("q15", "q31")


def crossing_q(qs: fixedpoint.QSchedule, sched, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Integer inputs: sigma one LSB below, at and one above every breakpoint, then the float
    tests' sequence (below the table, around every breakpoint and midpoint, beyond it)."""
    near = [g + d for g in qs.gaps for d in (-1, 0, 1)]
    extra = {"sigma": near, "gap_ref": near, "gap_meas": near, "i_ref": [0] * len(near), "i_meas": [0] * len(near)}
    si = crossing_inputs(sched.gaps, rng)
    out = {}
    for name in ("gap", "current"):
        out.update(fixedpoint.to_q_columns(qs, name, si))
    return {c: np.concatenate([np.asarray(extra[c], dtype=np.int64), out[c]]) for c in out}


def int_driver(qs: fixedpoint.QSchedule, name: str, columns: dict[str, np.ndarray]) -> str:
    t = "int16_t" if qs.fmt == "q15" else "int32_t"
    args = qs.blocks[name].block.arg_names
    n = columns["sigma"].size
    arrays = "".join(f"static const int32_t in_{c}[{n}] = {{{', '.join(str(int(v)) for v in columns[c])}}};\n"
                     for c in ("sigma", *args))
    call = ", ".join(f"({t})in_{a}[k]" for a in args)
    return (f'#include "pil_io.h"\n#include "scheduled.h"\n{arrays}'
            f"int main(void)\n{{\n    {PREFIX}{name}_state s;\n    size_t k;\n    {PREFIX}{name}_init(&s);\n"
            f"    for (k = 0; k < {n}; ++k) {{\n"
            f"        {PREFIX}schedule_at_t at = {PREFIX}schedule_at(({t})in_sigma[k]);\n"
            f"        int32_t y = (int32_t){PREFIX}{name}_step(&s, at, {call});\n        float f;\n"
            "        memcpy(&f, &y, sizeof y);\n        pil_emit(&f, 1);\n    }\n    return 0;\n}\n")


def fixed_header(path, config, fmt: str) -> str:
    return scheduled_header.render(scheduled_controller(config), config, config_name=path.name,
                                   settings=Settings(fixed=fmt)).text


@pytest.mark.parametrize("target", pil.TARGETS)
@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("path", [PAPER, THESIS], ids=lambda p: p.stem)
def test_fixed_header_is_the_integer_reference_bit_for_bit_across_every_breakpoint(path, fmt, target, tmp_path):
    pil.require(target)
    config = load_config(path)
    sched = scheduled_controller(config)
    qs = fixedpoint.quantise(sched, config, fmt)
    text = fixed_header(path, config, fmt)
    columns = crossing_q(qs, sched, np.random.default_rng(7))
    visited = {fixedpoint.interval(qs, int(s)) for s in columns["sigma"]}
    assert {k for k, _ in visited} == set(range(len(qs.gaps) - 1))  # every interval
    assert set(qs.gaps) <= {int(s) for s in columns["sigma"]}  # every breakpoint itself
    assert (0, 0) in visited and (len(qs.gaps) - 2, fixedpoint.ONE) in visited  # held at both ends
    for name in ("gap", "current"):
        expected = fixedpoint.trace(qs, name, columns)[qs.blocks[name].block.outputs[0].name]
        assert len(set(expected.tolist())) > 50  # the outputs move (no run clamped throughout)
        out = pil.build_and_run(target, {"scheduled.h": text}, int_driver(qs, name, columns), tmp_path / name)
        got = pil.parse_float32_lines(out).view(np.int32)[:, 0]
        assert got.tolist() == expected.tolist(), (path.name, fmt, name, target)


@pytest.mark.parametrize("fmt", FORMATS)
def test_the_integer_controller_follows_the_float32_one(fmt):
    # the same inputs, in physical units: the integer outputs stay within the format's
    # rounding of the float32 scheduled controller (a few percent of the clamp span for q15)
    config = load_config(PAPER)
    sched = scheduled_controller(config)
    qs = fixedpoint.quantise(sched, config, fmt)
    columns = crossing_q(qs, sched, np.random.default_rng(3))
    for name in ("gap", "current"):
        b = qs.blocks[name]
        exps = dict(zip(b.block.arg_names, b.arg_exp)) | {"sigma": qs.gap_exp}
        physical = {c: (columns[c] * 2.0 ** exps[c]).astype(np.float32) for c in ("sigma", *b.block.arg_names)}
        o = b.block.outputs[0]
        ref = float_trace(sched, name, physical)[o.name].astype(float)
        got = fixedpoint.trace(qs, name, columns)[o.name] * 2.0 ** b.output_exp[0]
        assert o.clamp is not None
        tol = {"q15": 0.05, "q31": 1e-4}[fmt] * (o.clamp[1] - o.clamp[0])
        assert np.max(np.abs(got - ref)) < tol, (name, np.max(np.abs(got - ref)))


def _variant(tmp_path, text: str, name: str = "variant.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path, parse_config(text)


def test_nearest_and_measured_fixed_headers_are_the_reference_bit_for_bit(tmp_path):
    pil.require("host")
    base = PAPER.read_text(encoding="utf-8")
    path, config = _variant(tmp_path, base.replace('variable = "set-point"',
                                                   'variable = "set-point"\ninterpolation = "nearest"'))
    sched = scheduled_controller(config)
    qs = fixedpoint.quantise(sched, config, "q15")
    text = fixed_header(path, config, "q15")
    assert "nearest breakpoint" in text
    columns = crossing_q(qs, sched, np.random.default_rng(11))
    for name in ("gap", "current"):
        expected = fixedpoint.trace(qs, name, columns)[qs.blocks[name].block.outputs[0].name]
        got = pil.parse_float32_lines(pil.build_and_run("host", {"scheduled.h": text}, int_driver(qs, name, columns),
                                                        tmp_path / f"nearest-{name}")).view(np.int32)[:, 0]
        assert got.tolist() == expected.tolist(), name
    path, config = _variant(tmp_path, base.replace('variable = "set-point"', 'variable = "measured"\nfilter_tau = "5 ms"'),
                            "measured.toml")
    sched = scheduled_controller(config)
    for fmt in FORMATS:
        qs = fixedpoint.quantise(sched, config, fmt)
        text = fixed_header(path, config, fmt)
        columns = crossing_q(qs, sched, np.random.default_rng(5))
        start = int(columns["gap_meas"][0])
        ctrl = fixedpoint.IntScheduledController(qs, "gap", fixedpoint.IntScheduler(qs, start))
        expected = [ctrl.sample(int(r), int(m))[0] for r, m in zip(columns["gap_ref"], columns["gap_meas"])]
        assert len(set(expected)) > 50
        t = "int16_t" if fmt == "q15" else "int32_t"
        n = columns["sigma"].size
        arrays = "".join(f"static const int32_t in_{c}[{n}] = {{{', '.join(str(int(v)) for v in columns[c])}}};\n"
                         for c in ("gap_ref", "gap_meas"))
        main = (f'#include "pil_io.h"\n#include "scheduled.h"\n{arrays}'
                f"int main(void)\n{{\n    {PREFIX}gap_state s;\n    size_t k;\n"
                f"    int32_t z = {PREFIX}schedule_filter_start(({t})in_gap_meas[0]);\n"
                f"    {PREFIX}gap_init(&s);\n    for (k = 0; k < {n}; ++k) {{\n"
                f"        {PREFIX}schedule_at_t at = {PREFIX}schedule_at({PREFIX}schedule_filter(&z, ({t})in_gap_meas[k]));\n"
                f"        int32_t y = (int32_t){PREFIX}gap_step(&s, at, ({t})in_gap_ref[k], ({t})in_gap_meas[k]);\n"
                "        float f;\n        memcpy(&f, &y, sizeof y);\n        pil_emit(&f, 1);\n    }\n    return 0;\n}\n")
        got = pil.parse_float32_lines(pil.build_and_run("host", {"scheduled.h": text}, main,
                                                        tmp_path / f"measured-{fmt}")).view(np.int32)[:, 0]
        assert got.tolist() == expected, fmt


@pytest.mark.slow
def test_export_header_trace_and_check_headers_with_fixed(tmp_path):
    path, config = _variant(tmp_path, PAPER.read_text(encoding="utf-8") + '\n[export]\nfixed = "q31"\n',
                            "rickwaertz2021-scheduled.toml")
    folder = tmp_path / "include"
    folder.mkdir()
    header_path = folder / "rickwaertz2021-scheduled.h"
    result = run_cli("export-header", str(path), "-o", str(header_path))
    assert result.returncode == 0, result.stderr
    text = header_path.read_text(encoding="utf-8")
    assert text == fixed_header(path, config, "q31")
    assert "fixed point q31" in text and "--fixed q31" in text and "static const int32_t levtune_gap_D_0_0[11]" in text
    assert run_cli("check", str(path), "--headers", str(folder)).returncode == 0
    header_path.write_text(text.replace("1073741824", "1073741823", 1), encoding="utf-8")
    assert run_cli("check", str(path), "--headers", str(folder)).returncode == 1
    # a header exported with --fixed q15 on the command line is compared with its own options
    q15 = folder / "paper.h"
    assert run_cli("export-header", str(PAPER), "--fixed", "q15", "-o", str(q15)).returncode == 0
    assert q15.read_text(encoding="utf-8") == fixed_header(PAPER, load_config(PAPER), "q15")
    # trace with [export] fixed runs the integers, as --fixed does
    qs = fixedpoint.quantise(scheduled_controller(config), config, "q31")
    csv = tmp_path / "in.csv"
    g = qs.gaps
    csv.write_text(f"gap_ref,gap_meas,sigma\n{g[3]},{g[3]},{g[3]}\n{g[3]},{g[3] + 9000},{(g[3] + g[4]) // 2}\n",
                   encoding="utf-8")
    result = run_cli("trace", str(path), "--loop", "gap", "--input", str(csv))
    assert result.returncode == 0, result.stderr
    columns = {"gap_ref": np.array([g[3], g[3]]), "gap_meas": np.array([g[3], g[3] + 9000]),
               "sigma": np.array([g[3], (g[3] + g[4]) // 2])}
    expected = fixedpoint.trace(qs, "gap", columns)["i_ref"]
    lines = result.stdout.splitlines()
    assert lines[0] == "gap_ref,gap_meas,sigma,i_ref" and [int(r.split(",")[-1]) for r in lines[1:]] == expected.tolist()
    assert run_cli("trace", str(PAPER), "--loop", "gap", "--input", str(csv), "--fixed", "q31").stdout == result.stdout


def test_trace_fixed_on_an_unscheduled_config_is_the_fixed_point_reference(tmp_path):
    from levtune.firmware import header

    from conftest import PAPER_CONFIG

    csv = tmp_path / "in.csv"
    csv.write_text("i_ref,i_meas\n100,0\n100,50\n-7,3\n", encoding="utf-8")
    result = run_cli("trace", str(PAPER_CONFIG), "--loop", "current", "--input", str(csv), "--fixed", "q15")
    assert result.returncode == 0, result.stderr
    quantised = fixed_firmware.quantise(header.design_for_export(load_config(PAPER_CONFIG)), "q15")
    out = fixed_firmware.trace(quantised, "current", {"i_ref": np.array([100, 100, -7]), "i_meas": np.array([0, 50, 3])})
    rows = [[int(v) for v in r.split(",")] for r in result.stdout.splitlines()[1:]]
    assert result.stdout.splitlines()[0] == "i_ref,i_meas,v,duty"
    assert [r[2] for r in rows] == out["v"].tolist() and [r[3] for r in rows] == out["duty"].tolist()


def _one_line(result) -> str:
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1, (result.returncode, lines)
    return lines[0]


@pytest.mark.parametrize("cell, what", [("1.5", "'1.5' is not an integer"), ("40000", "'40000' is not an integer"),
                                        ("1_0", "'1_0' is not an integer")])
def test_trace_fixed_refuses_a_cell_that_is_not_the_step_functions_integer(cell, what, tmp_path):
    csv = tmp_path / "in.csv"
    csv.write_text(f"gap_ref,gap_meas,sigma\n9227,9227,{cell}\n", encoding="utf-8")
    out = tmp_path / "out.csv"
    result = run_cli("trace", str(PAPER), "--loop", "gap", "--input", str(csv), "--fixed", "q15", "-o", str(out))
    line = _one_line(result)
    assert "column sigma" in line and what in line and "int16_t" in line
    assert not out.exists()


@pytest.mark.parametrize("args, key", [(("--fixed", "q7"), "--fixed"), (("--fixed", "q15", "--target", "stm32"), "--target"),
                                       (("--fixed", "q31", "--target", "c2000"), "--target")])
def test_export_header_fixed_refusals_name_the_option(args, key, tmp_path):
    result = run_cli("export-header", str(PAPER), *args, "-o", str(tmp_path / "x.h"))
    assert key in _one_line(result)
    assert not (tmp_path / "x.h").exists()


def test_trace_fixed_refuses_an_unknown_format_and_the_float_only_loops(tmp_path):
    csv = tmp_path / "in.csv"
    csv.write_text("gap_ref,gap_meas,sigma\n9227,9227,9227\n", encoding="utf-8")
    assert "--fixed" in _one_line(run_cli("trace", str(PAPER), "--loop", "gap", "--input", str(csv), "--fixed", "q7"))
    assert "--fixed" in _one_line(run_cli("trace", str(PAPER), "--loop", "excitation", "--fixed", "q15"))


@pytest.mark.slow
def test_breakpoints_closer_than_the_gap_format_are_refused_naming_export_fixed(tmp_path):
    text = PAPER.read_text(encoding="utf-8").replace('points = 11 ', 'points = 3 ').replace(
        'gap_range = ["0.8 mm", "1.3 mm"]', 'gap_range = ["1.1 mm", "1.10005 mm"]')
    path, _ = _variant(tmp_path, text + '\n[export]\nfixed = "q15"\n')
    # (--force: so narrow a table fails the ramps' requirements; the format is what is refused)
    result = run_cli("export-header", str(path), "--force", "-o", str(tmp_path / "x.h"))
    line = _one_line(result)
    assert "export.fixed" in line and "breakpoints" in line and "q31" in line
    assert not (tmp_path / "x.h").exists()
    result = run_cli("export-header", str(path), "--fixed", "q31", "--force", "-o", str(tmp_path / "x.h"))
    assert result.returncode == 0, result.stderr


def test_a_filter_too_slow_for_its_q30_coefficient_is_refused_naming_filter_tau(tmp_path):
    text = PAPER.read_text(encoding="utf-8").replace('variable = "set-point"', 'variable = "measured"\nfilter_tau = "1e9 s"')
    path, _ = _variant(tmp_path, text)
    result = run_cli("export-header", str(path), "--fixed", "q15", "--force", "-o", str(tmp_path / "x.h"))
    line = _one_line(result)
    assert "schedule.filter_tau" in line and "Q30" in line
    assert not (tmp_path / "x.h").exists()
