"""Processor in the loop: the exported header's step functions on a Cortex-M7 (QEMU mps2-an500,
semihosting) and on the host, against levtune's float32 reference (what `levtune trace` runs);
and the C controllers closing the loop around the simulated actuator on the host.

Agreement: bit-exact is the aim (the header is compiled with -std=c99 -ffp-contract=off, so no
fused multiply-add) and is what every bundled config achieves; the acceptance bound is relative
1e-5 with an absolute floor of 2^-20 (about 1e-6) of the output's clamp range (7.2e-6 A on the
paper's 7.5 A current range, 5.7e-5 V on +-30 V), or of its largest value when unclamped.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS
import slow
from pil import build_and_run, c_float_array, c_float_literal, parse_float32_lines, require

from levtune.config import load_config
from levtune.firmware import controllers, fixedpoint, header, reference
from levtune.pipeline.run import design
from levtune.simulation import linear as simulate

BUNDLED = sorted(CONFIGS.glob("*.toml"))
REL = 1e-5
FLOOR_FRACTION = 2.0 ** -20
STEPS = 600



# one config per design kind by default, every bundled one in the slow run (tests/slow.py)
@pytest.fixture(scope="module", params=slow.configs(BUNDLED))
def case(request):
    path = request.param
    d = design(load_config(path))
    text = header.render(d, config_name=path.name, settings=header.Settings()).text
    return path, d, text


def pil_inputs(d, block, steps=STEPS, seed=11) -> dict[str, np.ndarray]:
    """Absolute inputs named like the step function's arguments: small random motion around the
    operating point (linear range), then the first argument far up and far down (three times
    the gap range or current limit, doubled until the reference reaches both clamps of every
    clamped output: a slow integrator, such as a tuned zero-current loop's, needs more to get
    there in a quarter of the run; anti-windup), then small motion again (recovery)."""
    for doubling in range(7):
        inputs = _pil_inputs(d, block, steps, seed, 3.0 * 2**doubling)
        wanted = expected(d, block, inputs)
        if all(np.any(wanted[:, i] == np.float32(o.clamp[0])) and np.any(wanted[:, i] == np.float32(o.clamp[1]))
               for i, o in enumerate(block.outputs) if o.clamp is not None):
            break
    return inputs


def _pil_inputs(d, block, steps, seed, far) -> dict[str, np.ndarray]:
    cfg, op = d.config, d.operating_point
    rng = np.random.default_rng(seed)
    span = {"m": cfg.actuator.gap_range[1] - cfg.actuator.gap_range[0],
            "A": max(abs(v) for v in cfg.drive.current_limits), "m/s": 0.2, "V": cfg.drive.dc_link}
    base = {"m": op.gap, "A": op.bias_current, "m/s": 0.0, "V": 0.0}
    q = steps // 4
    out = {}
    for k, (name, unit) in enumerate(block.args):
        small = rng.normal(0.0, 0.01 * span[unit], steps)
        big = np.zeros(steps)
        if k == 0:
            big[q:2 * q] = far * span[unit]
            big[2 * q:3 * q] = -far * span[unit]
        out[name] = base[unit] + small + big
    return out


def driver(d, block, inputs, prefix="levtune_") -> str:
    n = len(next(iter(inputs.values())))
    outs = len(block.outputs) + (1 if block.name == "current" else 0)
    arrays = "".join(c_float_array(f"in_{a}", inputs[a]) for a in block.arg_names)
    args = ", ".join(f"in_{a}[k]" for a in block.arg_names)
    single = len(block.outputs) == 1
    call = (f"out[0] = {prefix}{block.name}_step(&s, {args});" if single
            else f"{prefix}{block.name}_step(&s, {args}, out);")
    duty = f"\n        out[{outs - 1}] = {prefix}duty_from_voltage(out[0]);" if block.name == "current" else ""
    return (f'#include "pil_io.h"\n#include "controller.h"\n{arrays}'
            f"int main(void)\n{{\n    {prefix}{block.name}_state s;\n    size_t k;\n"
            f"    {prefix}{block.name}_init(&s);\n    for (k = 0; k < {n}; ++k) {{\n"
            f"        float out[{outs}];\n        {call}{duty}\n        pil_emit(out, {outs});\n    }}\n"
            "    return 0;\n}\n")


def expected(d, block, inputs) -> np.ndarray:
    ref = reference.trace(block, inputs, d.config.drive.dc_link)
    return np.column_stack([ref[o.name] for o in block.outputs] + ([ref["duty"]] if block.name == "current" else []))


def floors(block, wanted) -> np.ndarray:
    """Absolute floor per output: 2^-20 of its clamp range, or of its largest magnitude when it
    has no clamp (the observer's estimates); the duty cycle's range is 1."""
    ranges = [o.clamp[1] - o.clamp[0] if o.clamp else float(np.max(np.abs(wanted[:, i])))
              for i, o in enumerate(block.outputs)]
    if block.name == "current":
        ranges.append(1.0)
    return FLOOR_FRACTION * np.array(ranges)


def agreement(actual, wanted, floor):
    diff = np.abs(actual.astype(float) - wanted.astype(float))
    rel = diff / np.maximum(np.abs(wanted.astype(float)), 1e-30)
    return diff, rel, np.all((diff <= floor) | (rel <= REL))


def _loops(d):
    return list(controllers.blocks(d).values())


@pytest.mark.parametrize("target", ["cortex-m7", "host"])
def test_step_functions_agree_with_the_python_reference(case, target, tmp_path):
    require(target)
    path, d, text = case
    for block in _loops(d):
        inputs = pil_inputs(d, block)
        out = build_and_run(target, {"controller.h": text}, driver(d, block, inputs), tmp_path / block.name)
        actual = parse_float32_lines(out)
        wanted = expected(d, block, inputs)
        assert actual.shape == wanted.shape
        diff, rel, ok = agreement(actual, wanted, floors(block, wanted))
        assert ok, f"{path.name} {block.name}: max abs {diff.max():.3g}, max rel {rel.max():.3g}"
        # the inputs really exercised both clamps
        for i, o in enumerate(block.outputs):
            if o.clamp is not None:
                assert np.any(wanted[:, i] == np.float32(o.clamp[0])) and np.any(wanted[:, i] == np.float32(o.clamp[1]))


def test_cortex_m7_is_bit_exact(case, tmp_path):
    require("cortex-m7")
    path, d, text = case
    for block in _loops(d):
        inputs = pil_inputs(d, block, seed=12)
        out = build_and_run("cortex-m7", {"controller.h": text}, driver(d, block, inputs), tmp_path / block.name)
        actual = parse_float32_lines(out)
        np.testing.assert_array_equal(actual.view(np.uint32), expected(d, block, inputs).view(np.uint32),
                                      err_msg=f"{path.name} {block.name}")


# ---------------------------------------------------------------------------------------------
# Fixed point


def int_driver(q: fixedpoint.QBlock, inputs_q, prefix="levtune_") -> str:
    b = q.block
    n = len(next(iter(inputs_q.values())))
    k_out = len(b.outputs)
    ctype = "int16_t" if q.fmt == "q15" else "int32_t"
    arrays = "".join(
        f"static const int32_t in_{a}[{n}] = {{{', '.join(str(int(v)) for v in inputs_q[a])}}};\n"
        for a in b.arg_names)
    args = ", ".join(f"({ctype})in_{a}[k]" for a in b.arg_names)
    call = (f"o[0] = {prefix}{b.name}_step(&s, {args});" if k_out == 1
            else f"{prefix}{b.name}_step(&s, {args}, o);")
    return (f'#include "pil_io.h"\n#include "controller.h"\n{arrays}'
            f"int main(void)\n{{\n    {prefix}{b.name}_state s;\n    size_t k;\n    int i;\n    {prefix}{b.name}_init(&s);\n"
            f"    for (k = 0; k < {n}; ++k) {{\n        {ctype} o[{k_out}];\n        float f[{k_out}];\n        {call}\n"
            f"        for (i = 0; i < {k_out}; ++i) {{\n            int32_t y = (int32_t)o[i];\n"
            "            memcpy(&f[i], &y, sizeof y);\n        }\n"
            f"        pil_emit(f, {k_out});\n    }}\n    return 0;\n}}\n")


@pytest.mark.parametrize("fmt", ["q15", "q31"])
@pytest.mark.parametrize("target", ["cortex-m7", "host"])
def test_fixed_point_step_functions_are_exact(case, fmt, target, tmp_path):
    require(target)
    path, d, _ = case
    text = header.render(d, config_name=path.name, settings=header.Settings(fixed=fmt)).text
    quantised = fixedpoint.quantise(d, fmt)
    bits = fixedpoint.FORMATS[fmt][0]
    for name, q in quantised.blocks.items():
        inputs = pil_inputs(d, q.block, steps=400)
        inputs_q = {a: [fixedpoint.saturate(fixedpoint.to_q(v, e), bits) for v in inputs[a]]
                    for a, e in zip(q.block.arg_names, q.arg_exp)}
        out = build_and_run(target, {"controller.h": text}, int_driver(q, inputs_q), tmp_path / f"{fmt}{name}")
        actual = parse_float32_lines(out).view(np.int32)
        wanted = fixedpoint.IntController(q).run(inputs_q)
        np.testing.assert_array_equal(actual, wanted, err_msg=f"{path.name} {fmt} {name}")
        # and the integer controller follows the float reference within its stated rounding,
        # accumulated by the loop's own dynamics (a few percent of full scale for q15)
        ref = reference.Controller(q.block).run(
            {a: np.array(inputs_q[a]) * 2.0 ** e for a, e in zip(q.block.arg_names, q.arg_exp)})
        for i, o in enumerate(q.block.outputs):
            physical = wanted[:, i] * 2.0 ** q.output_exp[i]
            span = o.clamp[1] - o.clamp[0] if o.clamp else np.ptp(ref[:, i]) + 1e-30
            tol = {"q15": 0.05, "q31": 1e-4}[fmt] * span
            err = np.max(np.abs(physical - ref[:, i]))
            assert err < tol, f"{path.name} {fmt} {name}.{o.name}: {err:.3g} {o.unit}"


# ---------------------------------------------------------------------------------------------
# Host closed loop: the C controllers on the simulated actuator


def _hex(v: float) -> str:
    return float(v).hex()


def closed_loop_driver(d, step: float, samples: int, prefix="levtune_") -> str:
    """The loop of simulate.run in C: the header's controllers, the ZOH plant in double with the
    same operation order, one sample of delay per loop, and the gap-rate controllers reading the
    gap measured LoopParts.gap_delay gap samples ago, or the sensorless estimate as old as its
    windows' centre (LoopParts.gap_age, between samples as LateGap reads it) (gap_read). Emits
    gap, current[, command], v."""
    p = simulate.plant(d)
    blocks = controllers.blocks(d)
    m = simulate.oversampling(d)
    cascade_loop = "current" in blocks
    with_ref = simulate.has_gap_reference(d)
    A = ", ".join("{" + ", ".join(_hex(v) for v in row) + "}" for row in p.A)
    B = ", ".join(_hex(v) for v in p.B)
    ref = c_float_literal(np.float32(d.operating_point.gap + (step if with_ref else 0.0)))
    x_start = _hex(0.0 if with_ref else -step)
    decl, init, outer = [], [], []
    delay, age = d.loop_parts.gap_delay, d.loop_parts.gap_age
    if age is not None:  # read between samples (simulation.linear.LateGap), in double, at rest at x0
        from levtune.loop.assembly import late_taps

        taps, r = late_taps(age)
        decl.append(f"    double late_line[{taps + 1}];\n    double older, newer;")
        init.append(f"    for (n = 0; n < {taps + 1}; ++n) late_line[n] = x0;")
        newer = "late_line[1]" if taps else "gap_abs"
        outer += ["            older = late_line[0];", f"            newer = {newer};",
                  f"            for (i = 1; i <= {taps}; ++i) late_line[i - 1] = late_line[i];",
                  f"            late_line[{taps}] = gap_abs;",
                  f"            gap_read = (float)((1.0 - {_hex(r)}) * newer + {_hex(r)} * older);"]
    elif delay:  # the sensor's delay line, at rest at the operating point, as simulate.run's
        decl.append(f"    float gap_line[{delay}];")
        init.append(f"    for (n = 0; n < {delay}; ++n) gap_line[n] = (float)x0;")
        outer += ["            gap_read = gap_line[0];",
                  f"            for (i = 1; i < {delay}; ++i) gap_line[i - 1] = gap_line[i];",
                  f"            gap_line[{delay - 1}] = gap_meas;"]
    else:
        outer.append("            gap_read = gap_meas;")
    for name in blocks:
        decl.append(f"    {prefix}{name}_state st_{name};")
        init.append(f"    {prefix}{name}_init(&st_{name});")
    if "observer" in blocks:
        outer.append(f"            {prefix}observer_step(&st_observer, i_meas, gap_read, est);")
    meas = "est[0], est[1]" if "observer" in blocks else "gap_read"
    if cascade_loop:
        outer.append("            i_cmd = command;")
        if "zero_current" in blocks:
            outer.append(f"            corr = {prefix}zero_current_step(&st_zero_current, i_meas);")
        outer.append(f"            i_ref = {prefix}gap_step(&st_gap, {ref} + corr, {meas});")
        outer.append(f"            command = {prefix}dob_step(&st_dob, i_ref, i_cmd, gap_read);" if "dob" in blocks
                     else "            command = i_ref;")
        fast = f"        v = {prefix}current_step(&st_current, i_cmd, i_meas);"
        emit = "out[2] = command;\n        out[3] = v;\n        pil_emit(out, 4);"
    else:
        names = {"gap_ref": ref, "gap_meas": "gap_read", "i_meas": "i_meas", "gap_est": "est[0]", "vel_est": "est[1]"}
        args = ", ".join(names[a] for a in blocks["state_feedback"].arg_names)
        outer.append(f"            v = {prefix}state_feedback_step(&st_state_feedback, {args});")
        fast = ""
        emit = "out[2] = v;\n        pil_emit(out, 3);"
    decls, inits, outers = "\n".join(decl), "\n".join(init), "\n".join(outer)
    return f"""#include "pil_io.h"
#include "controller.h"
static const double A[3][3] = {{{A}}};
static const double B[3] = {{{B}}};
int main(void)
{{
{decls}
    double x[3] = {{{x_start}, 0.0, 0.0}};
    const double x0 = {_hex(p.x0)}, i0 = {_hex(p.i0)}, v0 = {_hex(p.v0)};
    float i_ref = (float)i0, i_cmd = (float)i0, command = (float)i0, v_prev = (float)v0, corr = 0.0f;
    float v = (float)v0, est[2] = {{0.0f, 0.0f}}, gap_read = 0.0f;
    long n;
    int i;
{inits}
    (void)i_ref;
    (void)i_cmd;
    (void)est;
    (void)corr;
    (void)command;
    for (n = 0; n < {samples}; ++n) {{
        const double gap_abs = x0 + x[0], cur_abs = i0 + x[2];
        const float gap_meas = (float)gap_abs, i_meas = (float)cur_abs;
        float out[4];
        double dv, xn[3];
        if (n % {m} == 0) {{
{outers}
        }}
{fast}
        out[0] = gap_meas;
        out[1] = i_meas;
        {emit}
        dv = (double)v_prev - v0;
        v_prev = v;
        for (i = 0; i < 3; ++i) {{
            xn[i] = A[i][0] * x[0] + A[i][1] * x[1] + A[i][2] * x[2] + B[i] * dv;
        }}
        for (i = 0; i < 3; ++i) {{
            x[i] = xn[i];
        }}
    }}
    return 0;
}}
"""


@pytest.mark.parametrize("size", ["small", "large"])
def test_host_closed_loop_matches_the_python_loop(case, size, tmp_path):
    # The C controllers, compiled natively, fly the simulated actuator through a gap step
    # (small: linear; large: into the current/voltage clamps) bit for bit like the Python loop,
    # and the step is stable.
    require("host")
    path, d, text = case
    span = d.config.actuator.gap_range[1] - d.config.actuator.gap_range[0]
    step = {"small": -0.05, "large": 0.3}[size] * span
    if path.stem == "rickwaertz2021" and size == "large":
        step = 0.39e-3  # both current clamps (see test_simulate)
    sim = simulate.gap_step(d, step, 0.4)
    out = build_and_run("host", {"controller.h": text}, closed_loop_driver(d, step, sim.t.size), tmp_path)
    c = parse_float32_lines(out)
    cols = [sim.gap, sim.current] + ([sim.i_ref] if "current" in controllers.blocks(d) else []) + [sim.voltage]
    py = np.column_stack(cols).astype(np.float32)
    np.testing.assert_array_equal(c.view(np.uint32), py.view(np.uint32))
    low, high = d.config.actuator.gap_range
    # bounded (the linear plant knows no mechanical stop: an overshoot may pass it) and settled
    assert np.all((c[:, 0] > low - span) & (c[:, 0] < high + span)), "bounded"
    tail = c[-c.shape[0] // 10:, 0]
    assert np.ptp(tail) < 0.05 * abs(step) + 1e-7, "settled"
