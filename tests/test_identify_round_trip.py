"""Round trip: ``simulate --excite`` on a rig whose plant differs from the config's (k_x -20 %,
k_i +10 %, 150 us more gap delay), then ``identify`` from the original config recovers each
parameter within its reported 95 % interval; the Ms of a simulated ISO 14839-3 measurement is
model (c)'s.

The rig: the config's controllers (``design``) on the actuator ``config.edit.as_linearized``
writes with the perturbed k_i and k_x (the linear plant, so that "k_x -20 %" means exactly that
on a magnetic-circuit actuator too), and the extra delay as the controllers' gap read
``LoopParts.gap_age`` samples late, linear between gap samples (``simulation.linear.LateGap``):
what the simulator runs between samples. A true 150 us delay of a continuous gap is not what
it simulates (``sensors.gap.delay`` takes whole samples); the interpolated read is the one
identify's model fits, equal to a true delay to second order in omega T in magnitude.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
from conftest import CONFIGS, ROOT

from levtune.commissioning.frf_data import parse_frf
from levtune.commissioning.identify import identify
from levtune.config import load_config, parse_config
from levtune.config.edit import as_linearized, magnet_current
from levtune.pipeline.run import design
from levtune.simulation import excitation as sx
from levtune.simulation import plant_table
from levtune.simulation.traces import Options

pytestmark = pytest.mark.numeric

K_I, K_X, DELAY = 1.10, 0.80, 150e-6
"""The rig against the config: k_i +10 %, k_x -20 %, 150 us more gap delay [s]."""
THESIS_EXCITATION = """
[excitation]
signal = "multisine"
injection = "gap_sensor"
f_min = "2 Hz"
f_max = "200 Hz"
amplitude = "20 um"
lines = 20
settle_time = "1 s"
periods = 2
"""


def rig_text(text: str, d) -> str:
    """The config ``text`` with its actuator the perturbed linear plant of the design ``d``."""
    op = d.operating_point
    k_i = K_I * op.k_i
    outer = d.config.zero_current is not None or d.config.zero_power is not None
    return as_linearized(text, k_i, K_X * op.k_x, op.inductance,
                         magnet_current(op.weight, k_i, op.bias_current) if outer else 0.0, "the rig")


@lru_cache(maxsize=4)
def measure_rig(text: str, name: str, seed: int | None = None):
    """(design of the config, the measured FRF data) of the rig of ``text``; with the config's
    sensor noise of ``seed`` (None: none)."""
    d = design(parse_config(text, file=name), reference_models=False)
    table = plant_table.design_table(d, parse_config(rig_text(text, d), file="rig.toml"))
    parts = d.loop_parts
    base = parts.gap_age if parts.gap_age is not None else float(parts.gap_delay)
    late = replace(d, loop_parts=replace(parts, gap_age=base + DELAY / parts.dt))
    m = sx.measure(late, Options(noise=seed is not None, seed=seed or 0), table=table)
    return d, parse_frf(sx.frf_csv(m.frf), "measured.csv")


def truth(d) -> dict[str, float]:
    op = d.operating_point
    return {"k_i": K_I * op.k_i, "k_x": K_X * op.k_x, "delay": DELAY}


PAPER = (ROOT / "examples" / "rickwaertz2021-excite.toml").read_text().replace('settle_time = "2.5 s"',
                                                                               'settle_time = "6 s"')
"""The paper's example measurement settled 6 s (12 time constants of the zero-current loop's
0.48 s mode) instead of 2.5 s: the start transient left in the lowest lines is then 1e-5 of
the response instead of 2e-4, below what the fits resolve."""
THESIS = (CONFIGS / "ahmed2016-pd.toml").read_text() + THESIS_EXCITATION
THESIS_NOISE = '\n[sensors.gap]\nnoise = "1 um"\n'
"""The thesis rig's gap sensor noise. Without noise the intervals are those of the simulated rig's
own deterministic errors (float32 gap reads of 20 um at 8 mm, 0.5 nm steps; RK4 at one step per
2 ms sample), which are no white residual: k_i comes out 5.29388 against [5.29379, 5.29397] N/A
(true 5.29374), 3e-5 off. With 1 um of white noise the intervals are the noise's: seeds 1 to 4
put 11 of the 12 estimates inside (seed 1's delay at 1.04 half-widths below)."""


@pytest.mark.parametrize("text, name, seed", [pytest.param(PAPER, "paper", None, id="paper"),
                                              pytest.param(THESIS + THESIS_NOISE, "thesis-pd", 2, id="thesis-pd")])
def test_the_rig_is_recovered_within_the_intervals(text, name, seed):
    d, data = measure_rig(text, name, seed)
    r = identify(d, data, "sensitivity", ("k_i", "k_x", "delay"))
    true = truth(d)
    for e in r.estimates:
        assert e.low <= true[e.name] <= e.high, (name, e, true[e.name])
        if seed is None:
            assert e.value == pytest.approx(true[e.name], rel=1e-4)
    assert r.rms_after < (1e-3 if seed is None else 0.1) * r.rms_before
    assert not r.unidentifiable


MS_EXCITATION = {"f_min": '"1 Hz"', "lines": "200"}
"""The paper's example measurement with 200 lines from 1 Hz (on the whole-hertz harmonics of a
1 s period, 37 Hz beside model (c)'s 37.21 Hz peak)."""


@pytest.mark.slow
def test_the_simulated_iso_measurement_gives_the_design_s_ms():
    from levtune.commissioning.frf import compare

    text = PAPER
    for key, value in MS_EXCITATION.items():
        text = "\n".join(f"{key} = {value}" if line.startswith(f"{key} = ") else line for line in text.splitlines())
    d = design(parse_config(text, file="ms.toml"))
    m = sx.measure(d, Options(noise=False))
    c = compare(d, parse_frf(sx.frf_csv(m.frf), "ms.csv"), "sensitivity")
    assert d.closed_loop.iso_peak_sensitivity == pytest.approx(3.112, abs=5e-4)
    assert c.measured_ms.value == pytest.approx(d.closed_loop.iso_peak_sensitivity, rel=0.01)


def test_o_writes_a_magnetic_circuit_s_identified_k_i_k_x_as_linearized(tmp_path):
    import math

    from conftest import PAPER_CONFIG, run_cli

    from levtune.commissioning.frf_data import write_frf
    from levtune.commissioning.identify import _model

    d = design(load_config(PAPER_CONFIG), reference_models=False)
    f = np.geomspace(0.5, 450.0, 60)
    h = _model(d.loop_parts, ("k_i", "k_x"), "sensitivity", 2 * np.pi * f)(np.array([[math.log(K_I), math.log(K_X)]]))
    write_frf(tmp_path / "s.csv", f, h[0])
    out = tmp_path / "identified.toml"
    r = run_cli("identify", PAPER_CONFIG, tmp_path / "s.csv", "--what", "sensitivity", "--free", "k_i,k_x", "-o", out)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert 'model = "linearized" # identified by levtune identify from s.csv, was "hybrid-circuit"' in text
    assert "# was [actuator.magnet] remanence = 0.87" in text
    cfg = load_config(out)
    assert cfg.actuator.linearized.k_i == pytest.approx(K_I * d.operating_point.k_i, rel=1e-6)
    assert cfg.actuator.linearized.k_x == pytest.approx(K_X * d.operating_point.k_x, rel=1e-6)
    again = design(cfg, reference_models=False)  # the identified config designs
    assert again.operating_point.k_i == pytest.approx(cfg.actuator.linearized.k_i)


@pytest.mark.slow
def test_a_plant_measured_at_the_current_command_identifies_the_rig():
    # k_i 12.139 [12.129, 12.149] N/A (true 12.125), k_x -40.75 [-40.81, -40.68] kN/m (-40.68),
    # delay 151.5 [150.7, 152.4] us (150): within 1.5 %, not all inside the intervals. Above
    # ~200 Hz the response is nanometres of gap, tens of the float32 reading's 0.13 nm steps
    # at 1.1 mm (docs/excitation.md), an error the white-residual interval does not hold.
    text = PAPER.replace('injection = "gap_sensor"', 'injection = "current_command"').replace(
        'amplitude = "5 um"', 'amplitude = "0.02 A"')
    d, data = measure_rig(text, "paper-plant")
    r = identify(d, data, "plant", ("k_i", "k_x", "delay"))
    true = truth(d)
    for e in r.estimates:
        assert e.value == pytest.approx(true[e.name], rel=0.015), e


@pytest.mark.parametrize("args, plant, message", [
    (("--step", "0.1 mm"), "[actuator]\nmass = 1\n", "error: --plant: names the actuator --excite measures"),
    (("--excite",), "[drive]\ndc_link = 1\n", "rig.toml: actuator: has no [actuator] table"),
    (("--excite",), "[actuator]\nmass = -1\n", "rig.toml"),
])
def test_bad_plants_exit_2_and_write_nothing(tmp_path, args, plant, message):
    from conftest import run_cli

    (tmp_path / "rig.toml").write_text(plant)
    out = tmp_path / "m.csv"
    extra = ("-o", out) if "--excite" in args else ()
    r = run_cli("simulate", ROOT / "examples" / "rickwaertz2021-excite.toml", *args, "--plant", tmp_path / "rig.toml",
                *extra)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert not out.exists()
