"""Processor in the loop for the sensorless estimator: the exported header's
sensorless_begin_period / sample / end_period on a Cortex-M7 (QEMU mps2-an500, semihosting) and
on the host, bit for bit against levtune's float32 reference (what `levtune trace --loop
sensorless` runs), on noisy exact R-L ripple with changing duty and resistance cycles; and the
float32 firmware against the float64 estimator of levtune.synthesis.sensorless."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import slow
from conftest import CONFIGS
from pil import build_and_run, c_float_array, parse_float32_lines, require

from levtune.config import parse_config
from levtune.firmware import header
from levtune.firmware import sensorless as fw
from levtune.pipeline.run import design
from levtune.synthesis import sensorless as est

SOURCE = (CONFIGS / "ahmed2016-sensorless.toml").read_text(encoding="utf-8")
PERIODS = 16


def variant(**edits):
    """The bundled sensorless config with [sensorless] keys replaced (value None drops the key);
    the resistance cycle every 4 periods so that a short trace has several."""
    text = SOURCE.replace("resistance_period = 0.4 ", "resistance_period = 8e-3").replace(
        "resistance_filter = 5.0 ", "resistance_filter = 0.02")
    for key, value in edits.items():
        lines = text.splitlines()
        start = lines.index("[sensorless]                      # thesis Ch. 4")
        end = next(k for k in range(start + 1, len(lines)) if lines[k].startswith("["))
        body = [line for line in lines[start + 1:end] if not line.startswith(f"{key} ")]
        if value is not None:
            body.insert(0, f"{key} = {value}")
        text = "\n".join(lines[:start + 1] + body + lines[end:]) + "\n"
    return text


VARIANTS = {
    "weighted": variant(),
    "single-slope": variant(method='"single-slope"'),
    "double-slope-no-curvature": variant(method='"double-slope"', curvature_correction="false"),
    "no-resistance-estimate": variant(resistance_period=None, resistance_filter=None, delta_d=0.25),
}


def inputs(cfg, seed=3):
    """Per period a commanded duty (extremes, NaN-free) and the noisy exact ripple of a coil whose
    resistance has drifted to 2 Ohm (so the R cycles have something to find)."""
    s = est.setup(cfg)
    rng = np.random.default_rng(seed)
    duties = np.concatenate([[0.58, 0.5, 0.05, 0.97, 1.3, -0.2], rng.uniform(0.2, 0.8, PERIODS - 6)])
    L = s.plant_profile.inductance(8e-3)
    current = 4.4 - 0.47
    periods = []
    for k, d in enumerate(duties):
        applied = 0.5 if (k + 1) % 4 == 0 else float(np.clip(d, 0, 1))  # the estimator's R cycles
        period = est.ripple(s, applied, L, resistance=2.0, start=np.array(current))
        current = float(period[-1])
        periods.append(period + rng.normal(0, s.current_noise, s.samples))
    return duties.astype(np.float32), np.concatenate(periods).astype(np.float32)


def expected(p, duties, samples):
    e = fw.Estimator(p)
    out = []
    for k, d in enumerate(duties):
        applied = e.begin_period(d)
        e.samples(samples[k * p.samples:(k + 1) * p.samples])
        out.append([applied, *e.end_period()])
    return np.array(out, dtype=np.float32)


def driver(p, duties, samples, prefix="levtune_") -> str:
    return (f'#include "pil_io.h"\n#include "controller.h"\n'
            f"{c_float_array('in_duty', duties)}{c_float_array('in_i', samples)}"
            f"int main(void)\n{{\n    {prefix}sensorless_state s;\n    size_t p, k;\n"
            f"    {prefix}sensorless_init(&s);\n    for (p = 0; p < {len(duties)}u; ++p) {{\n"
            f"        float out[4];\n        out[0] = {prefix}sensorless_begin_period(&s, in_duty[p]);\n"
            f"        for (k = 0; k < {p.samples}u; ++k) {{\n"
            f"            {prefix}sensorless_sample(&s, in_i[p * {p.samples}u + k]);\n        }}\n"
            f"        {prefix}sensorless_end_period(&s, out + 1);\n        pil_emit(out, 4);\n    }}\n"
            "    return 0;\n}\n")


@pytest.fixture(scope="module", params=list(VARIANTS), ids=list(VARIANTS))
def case(request):
    cfg = parse_config(VARIANTS[request.param], file=f"{request.param}.toml")
    text = header.render(design(cfg, reference_models=False), config_name="sensorless.toml",
                         settings=header.Settings()).text
    p = fw.plan(cfg)
    duties, samples = inputs(cfg)
    return cfg, p, text, duties, samples


@pytest.mark.parametrize("target", ["cortex-m7", "host"])
def test_estimator_is_bit_exact_with_the_reference(case, target, tmp_path):
    require(target)
    cfg, p, text, duties, samples = case
    out = build_and_run(target, {"controller.h": text}, driver(p, duties, samples), tmp_path)
    actual = parse_float32_lines(out)
    wanted = expected(p, duties, samples)
    assert actual.shape == wanted.shape == (PERIODS, 4)
    np.testing.assert_array_equal(actual.view(np.uint32), wanted.view(np.uint32))
    # the inputs exercised the duty clamps, the resistance cycles and (with T_R) a moving R
    assert set(wanted[:6, 0]) >= {0.0, 1.0}
    if p.resistance_periods:
        assert np.all(wanted[3::4, 0] == 0.5) and wanted[-1, 3] > wanted[0, 3]


def test_float32_firmware_tracks_the_float64_estimator(case):
    """The firmware's float32 arithmetic and first-order curvature term against
    levtune.synthesis.sensorless on the same samples: the gap to well under the noise."""
    cfg, p, _, duties, samples = case
    s = est.setup(cfg)
    e = fw.Estimator(p)
    for k, d in enumerate(duties):
        applied = e.begin_period(d)
        period = samples[k * p.samples:(k + 1) * p.samples].astype(float)
        e.samples(period)
        gap, ind, r = e.end_period()
        ref = est.estimate_period(s, period, float(applied), resistance=float(r) if not e.r_cycle else None)
        if not e.r_cycle:  # the estimate used the R the filter held
            assert float(ind) == pytest.approx(float(ref.inductance), rel=2e-5), k
            assert float(gap) == pytest.approx(float(ref.gap), abs=5e-7), k


def test_resistance_cycles_converge_to_the_drifted_coil():
    """With the estimate every 4 periods and tau_R = 20 ms, 60 noise-free periods bring R from
    the nominal 1.7 Ohm to the coil's 2 Ohm (Eq. 4.10 through the low pass, Sec. 4.1.2)."""
    cfg = parse_config(VARIANTS["weighted"])
    s = replace(est.setup(cfg))
    p = fw.plan(cfg)
    e = fw.Estimator(p)
    L = s.plant_profile.inductance(8e-3)
    current = 4.0
    for _ in range(240):
        applied = e.begin_period(np.float32(0.6))
        period = est.ripple(s, float(applied), L, resistance=2.0, start=np.array(current))
        current = float(period[-1])
        e.samples(period)
        gap, ind, r = e.end_period()
    assert float(r) == pytest.approx(2.0, rel=1e-3)
    assert float(gap) == pytest.approx(8e-3, rel=1e-3)


# ---------------------------------------------------------------------------------------------
# The integer headers: q samples summed exactly, the period finished in float32


def int_array(name, values) -> str:
    body = ",\n".join(", ".join(str(int(v)) for v in values[k:k + 8]) for k in range(0, len(values), 8))
    return f"static const int32_t {name}[{len(values)}] = {{\n{body}\n}};\n"


def fixed_inputs(f, duties, samples):
    bits = f.duty_bits + 1
    top = (1 << (bits - 1)) - 1
    duty_q = np.clip(np.round(duties.astype(float) * 2.0 ** f.duty_bits), -top - 1, top).astype(np.int64)
    current_q = np.clip(np.round(samples.astype(float) / 2.0 ** f.current_exp), -top - 1, top).astype(np.int64)
    return duty_q, current_q


def fixed_expected(f, duty_q, current_q):
    from levtune.firmware.sensorless_q31 import IntEstimator

    e = IntEstimator(f)
    rows = []
    for k, d in enumerate(duty_q):
        applied = e.begin_period_q(int(d))
        e.samples_q(current_q[k * f.plan.samples:(k + 1) * f.plan.samples])
        gap, ind, r = e.end_period()
        rows.append([np.uint32(np.int32(applied).view(np.uint32)), np.float32(gap).view(np.uint32),
                     np.float32(ind).view(np.uint32), np.float32(r).view(np.uint32),
                     np.uint32(np.int32(e.gap_q()).view(np.uint32))])
    return np.array(rows, dtype=np.uint32)


def fixed_driver(f, duty_q, current_q, prefix="levtune_") -> str:
    m = f.plan.samples
    return (f'#include "pil_io.h"\n#include "controller.h"\n'
            f"{int_array('in_duty', duty_q)}{int_array('in_i', current_q)}"
            f"int main(void)\n{{\n    {prefix}sensorless_state s;\n    size_t p, k;\n"
            f"    {prefix}sensorless_init(&s);\n    for (p = 0; p < {len(duty_q)}u; ++p) {{\n"
            f"        float out[5];\n        int32_t applied, gap_q;\n"
            f"        applied = {prefix}sensorless_begin_period(&s, in_duty[p]);\n"
            f"        for (k = 0; k < {m}u; ++k) {{\n"
            f"            {prefix}sensorless_sample(&s, in_i[p * {m}u + k]);\n        }}\n"
            f"        {prefix}sensorless_end_period(&s, out + 1);\n"
            f"        gap_q = {prefix}sensorless_gap_q(&s);\n"
            "        memcpy(&out[0], &applied, sizeof applied);\n        memcpy(&out[4], &gap_q, sizeof gap_q);\n"
            "        pil_emit(out, 5);\n    }\n    return 0;\n}\n")


@pytest.mark.parametrize("fmt", ["q31", "q15"])
@pytest.mark.parametrize("target", ["cortex-m7", "host"])
@pytest.mark.parametrize("name", slow.split(["weighted", "no-resistance-estimate"], ["weighted"]))
def test_integer_estimator_is_bit_exact_with_the_reference(name, fmt, target, tmp_path):
    from levtune.firmware.sensorless_q31 import fixed_plan

    require(target)
    cfg = parse_config(VARIANTS[name])
    text = header.render(design(cfg, reference_models=False), config_name="sensorless.toml",
                         settings=header.Settings(fixed=fmt)).text
    f = fixed_plan(cfg, fmt)
    duties, samples = inputs(cfg)
    duty_q, current_q = fixed_inputs(f, duties, samples)
    out = build_and_run(target, {"controller.h": text}, fixed_driver(f, duty_q, current_q), tmp_path)
    actual = parse_float32_lines(out).view(np.uint32)
    np.testing.assert_array_equal(actual, fixed_expected(f, duty_q, current_q))


@pytest.mark.parametrize("fmt", ["q31", "q15"])
def test_integer_estimator_tracks_the_float_one(fmt):
    """On the same currents (rounded to the header's q), the integer header's gap against the
    float header's: within the q rounding, far below the noise (46 um)."""
    from levtune.firmware.sensorless_q31 import IntEstimator, fixed_plan

    cfg = parse_config(VARIANTS["weighted"])
    f = fixed_plan(cfg, fmt)
    duties, samples = inputs(cfg)
    duty_q, current_q = fixed_inputs(f, duties, samples)
    ei, ef = IntEstimator(f), fw.Estimator(f.plan)
    m = f.plan.samples
    for k in range(len(duties)):
        ei.begin_period_q(int(duty_q[k]))
        ef.begin_period(np.float32(duty_q[k] * 2.0 ** -f.duty_bits))
        ei.samples_q(current_q[k * m:(k + 1) * m])
        ef.samples((current_q[k * m:(k + 1) * m] * 2.0 ** f.current_exp).astype(np.float32))
        gi, gf = ei.end_period()[0], ef.end_period()[0]
        assert abs(float(gi) - float(gf)) < (2e-8 if fmt == "q31" else 2e-6), k
    assert f.sum_shift == 0


@pytest.mark.parametrize("target", ["cortex-m7", "host"])
def test_integer_sums_shift_where_int64_could_overflow(target, tmp_path):
    """100 000 samples a period (T_s = 20 ns): sum |v d| could pass 2^62 for q31, so each
    difference drops bits first (sum_shift), rounded like the header's q_rshift."""
    from levtune.firmware.sensorless_q31 import fixed_plan

    require(target)
    text_config = variant(adc_sample_time="2e-8")
    cfg = parse_config(text_config)
    f = fixed_plan(cfg, "q31")
    assert f.plan.samples == 100_000 and f.sum_shift == 2
    text = header.render(design(cfg, reference_models=False), config_name="sensorless.toml",
                         settings=header.Settings(fixed="q31")).text
    s = est.setup(cfg)
    rng = np.random.default_rng(5)
    L = s.plant_profile.inductance(8e-3)
    duties = np.array([0.6, 0.3], dtype=np.float32)
    samples = np.concatenate([est.ripple(s, float(d), L, start=np.array(4.0)) + rng.normal(0, 0.03, s.samples)
                              for d in duties]).astype(np.float32)
    duty_q, current_q = fixed_inputs(f, duties, samples)
    out = build_and_run(target, {"controller.h": text}, fixed_driver(f, duty_q, current_q), tmp_path)
    wanted = fixed_expected(f, duty_q, current_q)
    np.testing.assert_array_equal(parse_float32_lines(out).view(np.uint32), wanted)
    assert abs(float(wanted[0, 1].view(np.float32)) - 8e-3) < 1e-4
