"""The excitation generator ([excitation]): the header's levtune_excitation_step on the emulated
Cortex-M7 (QEMU mps2-an500) and on the host equals levtune's float32 reference, which is what
`levtune trace --loop excitation` writes, bit for bit; for the multisine and the log chirp, on
every target's header; and the reference is the designed signal (the sine polynomial, the
Schroeder multisine's lines and peak, the chirp's sweep)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PAPER_CONFIG, run_cli
from pil import build_and_run, parse_float32_lines, require

from levtune.config import parse_config
from levtune.firmware import excitation as fw
from levtune.firmware import header
from levtune.pipeline.run import design
from levtune.synthesis import excitation as syn

SOURCE = PAPER_CONFIG.read_text(encoding="utf-8")
SIGNALS = {
    "multisine": 'signal = "multisine"\nf_min = "2 Hz"\nf_max = "300 Hz"\namplitude = "20 um"\nlines = 24\n'
                 'periods = 2\nsettle_time = "0.5 s"\n',
    "log_chirp": 'signal = "log_chirp"\ninjection = "current_command"\nf_min = "1 Hz"\nf_max = "400 Hz"\n'
                 'amplitude = "0.1 A"\nsettle_time = "3 ms"\nmeasure_time = "1.5 s"\n',
}


def config_text(signal: str) -> str:
    return SOURCE + "\n[excitation]\n" + SIGNALS[signal]


def driver(samples: int, prefix: str = "levtune_") -> str:
    return (f'#include "pil_io.h"\n#include "controller.h"\n'
            f"int main(void)\n{{\n    {prefix}excitation_state s;\n    size_t n;\n"
            f"    {prefix}excitation_init(&s);\n    for (n = 0; n < {samples}u; ++n) {{\n"
            f"        float e = {prefix}excitation_step(&s);\n        pil_emit(&e, 1);\n    }}\n"
            "    return 0;\n}\n")


@pytest.fixture(scope="module", params=list(SIGNALS))
def case(request):
    cfg = parse_config(config_text(request.param), file=f"{request.param}.toml")
    return request.param, cfg, design(cfg, reference_models=False)


@pytest.mark.parametrize("target", ["cortex-m7", "host"])
@pytest.mark.parametrize("vendor", ["generic", "stm32", "c2000", "generic-q15"])
def test_header_generator_is_bit_exact_with_trace(case, target, vendor, tmp_path):
    if target == "cortex-m7" and vendor != "generic":
        pytest.skip("the vendor sections and the integer controllers do not touch the float32 generator; the host "
                    "build checks they compile with it")
    require(target)
    name, cfg, d = case
    kind, _, fixed = vendor.partition("-")
    settings = header.Settings(target=kind, fixed=fixed or None, force=True)
    text = header.render(d, config_name=f"{name}.toml", settings=settings).text
    samples = fw.measurement_samples(cfg) + 5  # and past the end of the sweep
    out = build_and_run(target, {"controller.h": text}, driver(samples), tmp_path, timeout=120)
    actual = parse_float32_lines(out)[:, 0]
    wanted = fw.sequence(fw.plan_of(cfg), samples)
    np.testing.assert_array_equal(actual.view(np.uint32), wanted.view(np.uint32))
    assert np.abs(wanted).max() > 0.9 * cfg.excitation.amplitude


def test_trace_writes_the_reference_sequence(tmp_path):
    path = tmp_path / "chirp.toml"
    path.write_text(config_text("log_chirp"), encoding="utf-8")
    result = run_cli("trace", path, "--loop", "excitation")
    assert result.returncode == 0, result.stderr
    rows = result.stdout.splitlines()
    assert rows[0] == "n,excitation"
    values = np.array([float(r.split(",")[1]) for r in rows[1:]], dtype=np.float32)
    cfg = parse_config(config_text("log_chirp"))
    np.testing.assert_array_equal(values, fw.sequence(fw.plan_of(cfg), fw.measurement_samples(cfg)))
    assert [int(r.split(",")[0]) for r in rows[1:4]] == [0, 1, 2]


def test_trace_refuses_an_input_and_a_config_without_the_section(tmp_path):
    path = tmp_path / "chirp.toml"
    path.write_text(config_text("log_chirp"), encoding="utf-8")
    inp = tmp_path / "in.csv"
    inp.write_text("i_meas\n0\n", encoding="utf-8")
    for args, words in (((path, "--loop", "excitation", "--input", inp), "takes no --input"),
                        ((PAPER_CONFIG, "--loop", "excitation"), "no [excitation] section"),
                        ((path, "--loop", "gap"), "needs --input")):
        result = run_cli("trace", *args)
        assert result.returncode == 2 and words in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_sine_polynomial_is_within_2_5e7_of_the_sine():
    x = (np.arange(1 << 20, dtype=np.float64) / (1 << 20)).astype(np.float32)
    error = np.abs(fw.sine(x).astype(float) - np.sin(2 * np.pi * x.astype(float)))
    assert error.max() < 2.5e-7  # about 4 float32 ulp of 1
    np.testing.assert_allclose(fw.sine(np.float32([0.0, 0.25, 0.5, 0.75])), [0.0, 1.0, 0.0, -1.0], atol=1e-7)
    assert fw.sine(np.float32([0.0, 0.5])).tolist() == [0.0, 0.0]  # the reductions are exact


def test_multisine_is_the_designed_schroeder_signal(case):
    name, cfg, _ = case
    if name != "multisine":
        pytest.skip("multisine only")
    s = fw.signal_of_config(cfg)
    e = cfg.excitation
    # lines: log-spaced on the 1/(N dt) grid, strictly rising, inside the band, Schroeder's phases
    assert s.harmonics.size == e.lines and np.all(np.diff(s.harmonics) >= 1)
    assert s.frequencies[0] == pytest.approx(e.f_min) and s.frequencies[-1] == pytest.approx(e.f_max)
    k = np.arange(e.lines)
    cycles = -np.array([np.sum(s.harmonics[i] - s.harmonics[:i]) for i in k]) / e.lines
    assert np.all(s.phases == np.round(np.mod(cycles, 1) * s.period).astype(int) % s.period)
    # the float32 sequence is periodic and peaks at the amplitude; its spectrum is the lines
    p = fw.plan(s)
    one, two = fw.sequence(p, s.period), fw.sequence(p, s.period, start=s.period)
    np.testing.assert_array_equal(one, two)
    assert np.abs(one).max() == pytest.approx(e.amplitude, rel=1e-5)
    spectrum = np.abs(np.fft.rfft(one.astype(float))) * 2 / s.period
    np.testing.assert_allclose(spectrum[s.harmonics], s.line_amplitude, rtol=1e-5)
    others = np.delete(spectrum, s.harmonics)
    assert others.max() < 1e-5 * s.line_amplitude
    # Schroeder's phases: a crest factor well below equal phases' sqrt(2 K)
    assert s.crest_factor < 0.5 * np.sqrt(2 * e.lines)


def test_chirp_sweeps_from_f_min_to_f_max(case):
    name, cfg, _ = case
    if name != "log_chirp":
        pytest.skip("log chirp only")
    e = cfg.excitation
    s = fw.signal_of_config(cfg)
    values = fw.sequence(fw.plan(s), s.samples + 3).astype(float)
    assert np.all(values[:s.settle_samples] == 0) and np.all(values[s.samples:] == 0)
    sweep = values[s.settle_samples:s.samples] / e.amplitude
    # instantaneous frequency from the zero crossings, against f_min (f_max/f_min)^(t/T)
    up = np.flatnonzero((sweep[:-1] < 0) & (sweep[1:] >= 0))
    times = up * s.dt
    frequency = 1.0 / np.diff(times)
    expected = e.f_min * (e.f_max / e.f_min) ** (0.5 * (times[1:] + times[:-1]) / ((s.measure_samples - 1) * s.dt))
    low = expected < 50  # the crossings resolve the period to a sample, 1 ms: a few % below 50 Hz
    np.testing.assert_allclose(frequency[low], expected[low], rtol=0.05)
    assert syn.chirp(1, 400, 1, 1e-3, settle_time=0, measure_time=1.5).ratio ** (s.measure_samples - 1) == \
        pytest.approx(400.0)
