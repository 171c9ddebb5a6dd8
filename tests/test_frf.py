"""``levtune frf``: measured frequency responses read from CSV (every column form, every mistake
refused with file, line and column) and held against model (c) at the measured frequencies."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import CONFIGS, PAPER_CONFIG, run_cli
from test_iso_sensitivity import control_sensitivity

from levtune.commissioning.frf import compare, model_response, sampled_margins
from levtune.commissioning.frf_data import frf_text, parse_frf, read_frf, write_frf
from levtune.config import load_config
from levtune.errors import ConfigError
from levtune.pipeline.run import design

pytestmark = pytest.mark.numeric


@pytest.fixture(scope="module")
def paper():
    return design(load_config(PAPER_CONFIG), reference_models=False)


def grid(d, extra=()) -> np.ndarray:
    """0.5 Hz to 450 Hz, 150 points, and the model's Ms frequency (the design's peak on it)."""
    peak = d.closed_loop.iso_peak_sensitivity_freq / (2 * np.pi)
    return np.unique(np.concatenate([np.geomspace(0.5, 450.0, 150), [peak], extra]))


def variants(f, h):
    """The canonical CSV (levtune's writer) and the same response in rad/s, absolute, radians,
    and as real and imaginary parts."""
    w = 2 * np.pi * f
    polar = "omega [rad/s],magnitude [abs],phase [rad]\n" + "".join(
        f"{float(a)!r},{float(abs(b))!r},{float(np.angle(b))!r}\n" for a, b in zip(w, h))
    cartesian = "Frequency (Hz), Re, Im\n" + "".join(f"{float(a)!r},{float(b.real)!r},{float(b.imag)!r}\n" for a, b in zip(f, h))
    return {"canonical": frf_text(f, h), "rad/s-abs-rad": polar, "re-im": cartesian}


@pytest.mark.parametrize("form", ["canonical", "rad/s-abs-rad", "re-im"])
def test_the_models_own_sensitivity_gives_its_ms_and_no_band(paper, form):
    f = grid(paper)
    h = model_response(paper, "sensitivity").evaluate(2 * np.pi * f)
    data = parse_frf(variants(f, h)[form], file="s.csv")
    c = compare(paper, data, "sensitivity")
    assert c.measured_ms.value == pytest.approx(c.model_ms_at_points.value, rel=1e-9)
    assert c.measured_ms.value == pytest.approx(paper.closed_loop.iso_peak_sensitivity, rel=1e-9)
    assert c.measured_ms.value == pytest.approx(3.112, abs=5e-4)
    assert c.measured_ms.zone == c.model_ms.zone == "B"
    assert not c.bands and not c.low_coherence.size
    assert np.max(np.abs(c.difference_db)) < 1e-9


def test_the_model_sensitivity_is_python_controls(paper):
    theirs, dt = control_sensitivity(paper)
    f = np.geomspace(0.1, 499.0, 300)
    ours = model_response(paper, "sensitivity").evaluate(2 * np.pi * f)
    np.testing.assert_allclose(ours, theirs(np.exp(2j * np.pi * f * dt)).ravel(), rtol=1e-9)


def test_the_writer_round_trips(paper, tmp_path):
    f = grid(paper)
    h = model_response(paper, "loop").evaluate(2 * np.pi * f)
    coherence = np.linspace(0.2, 1.0, f.size)
    path = tmp_path / "loop.csv"
    write_frf(path, f, h, coherence)
    assert path.read_text().splitlines()[0] == "frequency_hz,magnitude_db,phase_deg,coherence"
    data = read_frf(path)
    np.testing.assert_allclose(data.frequency_hz, f, rtol=1e-15)
    np.testing.assert_allclose(data.response, h, rtol=1e-12)
    np.testing.assert_array_equal(data.coherence, coherence)
    assert not any("unwrapped" in line for line in data.choices)  # the writer writes the phase unwrapped


@pytest.mark.parametrize("what", ["loop", "plant", "current-loop"])
def test_the_models_own_responses_flag_nothing(paper, what):
    model = model_response(paper, what)
    f = np.geomspace(0.5, 0.9 * model.nyquist_hz, 120)
    c = compare(paper, parse_frf(frf_text(f, model.evaluate(2 * np.pi * f)), "m.csv"), what)
    assert not c.bands
    if what == "loop":
        # the margins read from the samples are those of the model's samples, and close to the exact ones
        for field in ("phase_margin_deg", "crossover_hz", "gain_margin_lower_db", "gain_margin_upper_db"):
            assert getattr(c.measured_margins, field) == pytest.approx(getattr(c.model_margins_at_points, field),
                                                                       rel=1e-9)
        assert c.measured_margins.phase_margin_deg == pytest.approx(c.model_margins.phase_margin_deg, abs=0.1)
        assert c.measured_margins.crossover_hz == pytest.approx(c.model_margins.crossover_hz, rel=1e-3)
        assert c.measured_margins.gain_margin_upper_db == pytest.approx(c.model_margins.gain_margin_upper_db, abs=0.05)
        assert c.measured_ms.value == pytest.approx(c.model_ms_at_points.value, rel=1e-9)


def test_a_gain_20_percent_high_in_a_band_flags_that_band(paper):
    f = grid(paper)
    h = model_response(paper, "sensitivity").evaluate(2 * np.pi * f)
    inside = (f >= 20.0) & (f <= 40.0)
    data = parse_frf(frf_text(f, h * np.where(inside, 1.2, 1.0)), "p.csv")
    assert not compare(paper, data, "sensitivity").bands  # 1.58 dB: inside the default 3 dB
    c = compare(paper, data, "sensitivity", tolerance_db=1.0)
    assert len(c.bands) == 1
    band = c.bands[0]
    assert (band.low_hz, band.high_hz) == (f[inside][0], f[inside][-1])
    assert band.worst_db == pytest.approx(20 * math.log10(1.2), rel=1e-9)
    assert c.measured_ms.value > c.model_ms_at_points.value
    c = compare(paper, parse_frf(frf_text(f, h * np.where(inside, 1.5, 1.0)), "p.csv"), "sensitivity")
    assert [(b.low_hz, b.high_hz) for b in c.bands] == [(f[inside][0], f[inside][-1])]


def test_low_coherence_points_are_weighted_down_and_shown(paper):
    f = grid(paper)
    h = model_response(paper, "sensitivity").evaluate(2 * np.pi * f)
    noisy = (f > 100) & (f < 130)
    coherence = np.where(noisy, 0.3, 0.9)
    data = parse_frf(frf_text(f, h * np.where(noisy, 3.0, 1.0), coherence), "c.csv")
    c = compare(paper, data, "sensitivity")
    assert not c.bands  # 9.5 dB off, but only where the coherence is low
    np.testing.assert_array_equal(c.low_coherence, np.flatnonzero(noisy))
    np.testing.assert_allclose(c.weight[noisy], 0.5)


def test_a_phase_jump_is_unwrapped_and_reported():
    text = "frequency_hz,magnitude_db,phase_deg\n1,0,170\n2,0,-175\n3,0,-170\n"
    data = parse_frf(text, "j.csv")
    assert any(line.startswith("phase unwrapped: 1 jump") and "line 3" in line for line in data.choices)
    np.testing.assert_allclose(np.degrees(np.unwrap(np.angle(data.response))), [170, 185, 190])


def test_every_choice_is_reported_one_line_each():
    data = parse_frf("Frequency,Mag (dB),Phase\n1,0,0\n2,0,-1\n", "h.csv")
    assert data.choices == (
        "frequency: column 1 'Frequency', in Hz (the header names no unit)",
        "response: magnitude in dB (column 2 'Mag (dB)'), phase in degrees (column 3 'Phase', the header names "
        "no unit)",
        "coherence: no column (every point weighted fully)",
        "2 points, 1 Hz to 2 Hz")
    data = parse_frf("omega,re,im,coh\n1,1,0,1\n2,1,0,1\n", "h.csv")
    assert data.choices[0] == "frequency: column 1 'omega', in rad/s (the header names no unit) (converted to Hz)"
    assert data.frequency_hz[1] == pytest.approx(1 / math.pi)


BAD = {
    "unknown header": ("frequency_hz,magnitude_db,phase_deg,noise\n1,0,0,0\n2,0,0,0\n", "line 1, column 4: unknown column 'noise'"),
    "unknown unit": ("frequency [MHz],magnitude_db,phase_deg\n1,0,0\n2,0,0\n", "line 1, column 1: unknown unit 'mhz'"),
    "no phase": ("frequency_hz,magnitude_db\n1,0\n2,0\n", "line 1, column 2 ('magnitude_db'): a magnitude column without a phase"),
    "two frequencies": ("f_hz,omega,re,im\n1,1,1,0\n2,2,1,0\n", "line 1, column 2 ('omega'): a second frequency column"),
    "no header": ("", "line 1: no header"),
    "non-monotone": ("frequency_hz,magnitude_db,phase_deg\n1,0,0\n3,0,0\n2,0,0\n",
                     "line 4, column 1 ('frequency_hz'): frequency 2 Hz is below the one on line 3"),
    "duplicate": ("frequency_hz,magnitude_db,phase_deg\n1,0,0\n1,0,0\n", "line 3, column 1 ('frequency_hz'): frequency 1 Hz repeats"),
    "nan": ("frequency_hz,magnitude_db,phase_deg\n1,0,0\n2,nan,0\n", "line 3, column 2 ('magnitude_db'): 'nan' is not a finite number"),
    "negative magnitude": ("frequency_hz,magnitude [abs],phase_deg\n1,1,0\n2,-0.5,0\n",
                           "line 3, column 2 ('magnitude [abs]'): magnitude -0.5 is negative"),
    "single row": ("frequency_hz,magnitude_db,phase_deg\n1,0,0\n", "line 2, column 1 ('frequency_hz'): 1 row of data"),
    "non-numeric": ("frequency_hz,magnitude_db,phase_deg\n1,0,0\n2,0,abc\n", "line 3, column 3 ('phase_deg'): 'abc' is not a number"),
    "short row": ("frequency_hz,magnitude_db,phase_deg\n1,0,0\n2,0\n", "line 3, column 3: 2 cells, the header has 3 columns"),
    "zero frequency": ("frequency_hz,magnitude_db,phase_deg\n0,0,0\n2,0,0\n", "line 2, column 1 ('frequency_hz'): frequency 0 must be positive"),
    "magnitude overflow": ("frequency_hz,magnitude_db,phase_deg\n1,0,0\n2,1e300,0\n",
                           "line 3, column 2 ('magnitude_db'): the magnitude is beyond what float64 carries"),
    "zero response": ("f,re,im\n1,0,0\n2,1,0\n", "line 2, column 2 ('re'): the response is zero"),
    "coherence above 1": ("frequency_hz,magnitude_db,phase_deg,coherence\n1,0,0,1\n2,0,0,1.5\n",
                          "line 3, column 4 ('coherence'): coherence 1.5 is outside [0, 1]"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_csv_names_file_line_and_column(case):
    text, expected = BAD[case]
    with pytest.raises(ConfigError) as info:
        parse_frf(text, file="m.csv")
    assert str(info.value).startswith(f"m.csv: {expected}"), str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("case", ["non-monotone", "nan", "single row"])
def test_bad_csv_exits_2_with_one_line_and_writes_nothing(case, tmp_path):
    measured = tmp_path / "m.csv"
    measured.write_text(BAD[case][0], encoding="utf-8")
    plot = tmp_path / "frf.png"
    result = run_cli("frf", PAPER_CONFIG, measured, "--what", "sensitivity", "--plot", plot, "--json")
    assert result.returncode == 2
    assert result.stdout == ""
    assert len(result.stderr.strip().splitlines()) == 1
    assert result.stderr.startswith(f"error: {measured}: {BAD[case][1]}"), result.stderr
    assert not plot.exists()


def test_above_nyquist_and_a_missing_current_loop_are_refused(paper, tmp_path):
    with pytest.raises(ConfigError, match=r"line 3: frequency 600 Hz is at or above the 500 Hz Nyquist"):
        compare(paper, parse_frf("frequency_hz,magnitude_db,phase_deg\n1,0,0\n600,0,0\n", "n.csv"), "sensitivity")
    state_feedback = design(load_config(CONFIGS / "ahmed2016-state-feedback.toml"), reference_models=False)
    with pytest.raises(ConfigError, match="has no current loop"):
        compare(state_feedback, parse_frf("f_hz,re,im\n1,1,0\n2,1,0\n", "c.csv"), "current-loop")


def test_cli_json_and_plot(paper, tmp_path):
    f = grid(paper)
    measured = tmp_path / "loop.csv"
    write_frf(measured, f, model_response(paper, "loop").evaluate(2 * np.pi * f))
    plot = tmp_path / "frf.svg"
    result = run_cli("frf", PAPER_CONFIG, measured, "--what", "loop", "--json", "--plot", plot)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["what"] == "loop" and data["bands"] == []
    assert data["ms"]["measured"]["value"] == pytest.approx(3.112, abs=5e-4)
    assert data["margins"]["model"]["loop_broken_at"] == "gap sensor"
    assert data["read"][0] == "frequency: column 1 'frequency_hz', in Hz"
    assert plot.exists()
    table = run_cli("frf", PAPER_CONFIG, measured, "--what", "loop")
    assert table.returncode == 0 and "no band where model (c) and the measurement differ" in table.stdout


def test_sampled_margins_of_a_known_loop():
    # L = 2 e^(-j w)/(j w) (an integrator with a delay): |L| = 1 at w = 2, PM = 90 - 2 rad
    w = np.geomspace(0.1, 3.0, 20001)
    loop = 2 * np.exp(-1j * w) / (1j * w)
    m = sampled_margins(w / (2 * np.pi), loop)
    assert m.crossover_hz == pytest.approx(2 / (2 * np.pi), rel=1e-6)
    assert m.phase_margin_deg == pytest.approx(90 - np.degrees(2.0), abs=1e-4)
    # phase -180 deg at w = pi/2: |L| = 4/pi, so the loop may lose 20 log10(4/pi) dB
    assert m.gain_margin_lower_db == pytest.approx(20 * math.log10(4 / math.pi), abs=1e-4)



def test_the_plant_is_what_a_closed_loop_measurement_gives(paper):
    # closed-loop indirect measurement, built by python-control from levtune's blocks: d added to
    # the current command, y/u with u the total command = P (the model's plant response)
    import control

    from levtune.loop import assembly

    blocks, wiring, command = assembly.as_run_blocks(paper.loop_parts)
    dt = blocks[0].dt

    def name(names):
        return [n.replace(".", "__") for n in names]

    systems = [control.ss(b.A, b.B, b.C, b.D, dt, inputs=name(b.inputs), outputs=name(b.outputs), name=f"b{i}")
               for i, b in enumerate(blocks)]
    for j, (consumer, feeds) in enumerate(wiring.items()):
        signals = [s for _, s in feeds] + (["d"] if consumer == "apply.in" else [])
        gains = [g for g, _ in feeds] + ([1.0] if consumer == "apply.in" else [])
        systems.append(control.ss(np.zeros((0, 0)), np.zeros((0, len(signals))), np.zeros((1, 0)),
                                  np.array([gains]), dt, inputs=name(signals), outputs=name([consumer]), name=f"w{j}"))
    closed = control.interconnect(systems, inplist=["d"], outlist=["gap", "apply__in"], check_unused=False)
    f = np.geomspace(0.2, 490.0, 200)
    z = np.exp(2j * np.pi * f * dt)
    response = closed(z)
    theirs = response[0, 0] / response[1, 0]
    ours = model_response(paper, "plant").evaluate(2 * np.pi * f)
    np.testing.assert_allclose(ours, theirs, rtol=1e-9)
