"""The [excitation] measurement: the FRF that ``levtune simulate --excite`` measures on the
nonlinear plant as run equals the as-run linear model's (model (c)) from the same injection point
when the amplitude is small and the noise off (small signal is linear); the predicted peaks are
the simulated ones, and an amplitude that saturates is warned about (and does saturate); the
canonical CSV; the section's and the options' bad input (one line naming the key, exit 2, no
file)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import PAPER_CONFIG, ROOT, run_cli

from levtune.commands import excite
from levtune.config import parse_config
from levtune.loop.excitation import injection_loop, measured_quantity
from levtune.simulation.traces import Options

SOURCE = PAPER_CONFIG.read_text(encoding="utf-8")
EXAMPLE = ROOT / "examples" / "rickwaertz2021-excite.toml"

def _without_zero_current(text: str) -> str:
    lines = text.splitlines(keepends=True)
    start = next(n for n, line in enumerate(lines) if line.startswith("[zero_current]"))
    end = next(n for n in range(start + 1, len(lines)) if lines[n].startswith("["))
    return "".join(lines[:start] + lines[end:])


WITHOUT_ZERO_CURRENT = _without_zero_current(SOURCE)
"""The paper's loop without its zero-current loop: its slowest mode is then 24 ms, not 0.48 s."""


def with_excitation(body: str, base: str = WITHOUT_ZERO_CURRENT) -> str:
    return base + "\n[excitation]\n" + body


def measured(text: str, noise: bool = False):
    cfg = parse_config(text)
    return excite.excite(cfg, Options(noise=noise))


def deviation(x, coherent: float = 0.99):
    frf = x.measurement.frf
    keep = frf.coherence >= coherent
    ratio = frf.response[keep] / x.model[keep]
    return np.abs(20 * np.log10(np.abs(ratio))), np.abs(np.degrees(np.angle(ratio))), keep


def test_small_multisine_at_the_gap_sensor_measures_the_as_run_sensitivity():
    x = measured(with_excitation('f_min = "2 Hz"\nf_max = "300 Hz"\namplitude = "2 um"\nlines = 24\n'
                                 'settle_time = "0.5 s"\nperiods = 3\n'))
    db, deg, keep = deviation(x)
    assert keep.all()  # without noise every line is coherent
    # tolerance: the paper's x0 = 1.1 mm is no exact force balance at I_0 = 0 (the integrator
    # holds -33 mA there, where k_i and k_x differ from the linearisation's by about 1 %), and the
    # force is quadratic in the current; measured 0.076 dB and 0.35 deg at 2 um, 0.051 dB at 0.5 um
    assert db.max() < 0.1 and deg.max() < 0.5, (db.max(), deg.max())
    # it is the sensitivity: its peak is the design's Ms where a line lies near the peak
    assert np.abs(x.model).max() == pytest.approx(x.design.closed_loop.peak_sensitivity, rel=0.05)


@pytest.mark.slow
def test_small_multisine_at_the_current_command_measures_the_plant_with_the_zero_current_loop():
    # the zero-current loop moves the carrier to its own gap (1.109 mm); 3 s are 6 of its time constants
    # up to 200 Hz: at 300 Hz the gap moves 5 nm, 40 steps of the float32 gap reading at 1.1 mm
    # (its resolution 0.13 nm), and the phase is 1.2 deg off
    x = measured(with_excitation('injection = "current_command"\nf_min = "2 Hz"\nf_max = "200 Hz"\n'
                                 'amplitude = "0.02 A"\nlines = 16\nsettle_time = "3 s"\nperiods = 2\n', SOURCE))
    db, deg, keep = deviation(x)
    assert keep.all()
    # the plant is measured at 1.109 mm, linearised at 1.1 mm: k_i and k_x differ by about 1 %
    assert db.max() < 0.15 and deg.max() < 0.3, (db.max(), deg.max())
    loop = injection_loop(x.design.loop_parts, "current_command")
    w = 2 * np.pi * x.measurement.frf.frequency
    np.testing.assert_allclose(measured_quantity(loop, w), loop.response("measured", w) / loop.response("total", w))


@pytest.mark.slow
def test_small_log_chirp_measures_the_as_run_sensitivity_where_coherent():
    # settle 1.1 s: the half Welch segment (1.024 s) before the sweep lies in it
    x = measured(with_excitation('signal = "log_chirp"\nf_min = "2 Hz"\nf_max = "250 Hz"\namplitude = "2 um"\n'
                                 'settle_time = "1.1 s"\nmeasure_time = "4 s"\n'))
    db, deg, keep = deviation(x)
    assert keep.mean() > 0.95  # noise-free: all but the lowest few Welch bins (3 Hz, 5 Hz: 0.98)
    # H1 of a 4 s sweep over 7 octaves: measured median 0.009 dB, at most 0.54 dB and 1.3 deg
    assert np.median(db) < 0.05 and db.max() < 1.0 and deg.max() < 2.0, (np.median(db), db.max(), deg.max())


@pytest.mark.slow
def test_prediction_matches_the_simulated_peaks_and_warns_before_saturation():
    body = 'f_min = "2 Hz"\nf_max = "300 Hz"\namplitude = "{a}"\nlines = 24\nsettle_time = "0.5 s"\nperiods = 1\n'
    x = measured(with_excitation(body.format(a="2 um")))
    assert x.design.excitation is not None and not x.design.excitation.warnings()
    simulated = x.simulated_peaks()
    for peak in x.design.excitation.peaks:  # small signal: the linear steady state
        assert simulated[peak.name] == pytest.approx(peak.peak, rel=0.05), peak.name
    limit = x.design.excitation.max_amplitude
    # just below the amplitude the prediction allows: no warning, and nothing clamps
    x = measured(with_excitation(body.format(a=f"{0.9 * limit} m")))
    assert not [w for w in x.design.warnings if w.startswith("excitation:")]
    assert x.simulated_peaks()["saturated_s"] == 0
    # 1.5 times that limit: the prediction warns and names the limit, and the run does clamp
    x = measured(with_excitation(body.format(a=f"{1.5 * limit} m")))
    warned = [w for w in x.design.warnings if w.startswith("excitation:")]
    assert warned and all("past its limit" in w for w in warned)
    assert f"{limit:.3g} m keeps every signal inside" in warned[0]
    assert x.simulated_peaks()["saturated_s"] > 0


def test_design_shows_the_prediction_in_tables_and_json(tmp_path):
    result = run_cli("design", EXAMPLE)
    assert result.returncode == 0, result.stderr
    assert "Excitation at the gap sensor: multisine, 20 lines 2 Hz to 300 Hz" in result.stdout
    data = json.loads(run_cli("design", EXAMPLE, "--json").stdout)["excitation"]
    assert data["signal"] == "multisine" and data["injection"] == "gap_sensor" and data["amplitude"] == 5e-6
    assert set(data["predicted"]) == {"gap", "current", "voltage", "command"}
    assert all(p["within"] for p in data["predicted"].values())
    assert len(data["lines_hz"]) == 20 and data["settle_s"] == 2.5


@pytest.mark.slow
def test_simulate_excite_writes_the_canonical_csv(tmp_path):
    out = tmp_path / "measured.csv"
    result = run_cli("simulate", EXAMPLE, "--excite", "-o", out)
    assert result.returncode == 0, result.stderr
    rows = out.read_text(encoding="utf-8").splitlines()
    assert rows[0] == "frequency_hz,magnitude_db,phase_deg,coherence"
    data = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    assert data.shape == (20, 4)
    assert np.all(np.diff(data[:, 0]) > 0) and data[0, 0] == 2 and data[-1, 0] == 300
    assert np.all(np.abs(np.diff(data[:, 2])) < 180)  # unwrapped
    assert np.all((data[:, 3] > 0.99) & (data[:, 3] <= 1 + 1e-9))
    assert "Measured sensitivity S" in result.stdout and "largest deviation" in result.stdout
    # the same bytes again
    again = tmp_path / "again.csv"
    assert run_cli("simulate", EXAMPLE, "--excite", "-o", again).returncode == 0
    assert again.read_bytes() == out.read_bytes()


def test_the_example_is_the_bundled_paper_config_with_an_excitation():
    text = EXAMPLE.read_text(encoding="utf-8")
    assert text.startswith(SOURCE) and "\n[excitation]" in text[len(SOURCE):]
    result = run_cli("check", EXAMPLE)
    assert result.returncode == 0, result.stdout


BAD = [
    # (what to append to [excitation], key named, words)
    ('f_min = "1 Hz"\nf_max = "500 Hz"\namplitude = "20 um"\n', "excitation.f_max", ["Nyquist frequency 500 Hz"]),
    ('f_min = "1 Hz"\nf_max = "100 Hz"\namplitude = "20 um"\nlines = 150\n', "excitation.lines", ["at most 100"]),
    ('f_min = "1 Hz"\nf_max = "200 Hz"\namplitude = "20 um"\nlines = 300\n', "excitation.lines",
     ["less than or equal to 200"]),
    ('f_min = "1 Hz"\nf_max = "200 Hz"\namplitude = "0.1 A"\n', "excitation.amplitude",
     ["is a current, expected a length", "takes the amplitude in m"]),
    ('injection = "current_command"\nf_min = "1 Hz"\nf_max = "200 Hz"\namplitude = "20 um"\n', "excitation.amplitude",
     ["expected a current"]),
    ('f_min = "1 Hz"\nf_max = "200 Hz"\namplitude = -1e-6\n', "excitation.amplitude", ["positive"]),
    ('f_min = "10 Hz"\nf_max = "2 Hz"\namplitude = "20 um"\n', "excitation.f_max", ["must be above f_min"]),
    ('f_min = "1 Hz"\nf_max = "200 Hz"\namplitude = "20 um"\nmeasure_time = "2 s"\n', "excitation.measure_time",
     ['read by signal "log_chirp" only']),
    ('signal = "log_chirp"\nf_min = "1 Hz"\nf_max = "200 Hz"\namplitude = "20 um"\n', "excitation.measure_time",
     ["needs measure_time"]),
    ('signal = "log_chirp"\nf_min = "1 Hz"\nf_max = "200 Hz"\namplitude = "20 um"\nmeasure_time = "2 s"\nlines = 5\n',
     "excitation.lines", ['read by signal "multisine" only']),
    ('f_min = "1 Hz"\nf_max = "200 Hz"\namplitude = "20 um"\nmax_gap_deviation = "1 mm"\n',
     "excitation.max_gap_deviation", ["beyond gap_range"]),
    ('signal = "chirp"\nf_min = "1 Hz"\nf_max = "200 Hz"\namplitude = "20 um"\n', "excitation.signal", ["log_chirp"]),
    ('f_min = "1 Hz"\nf_max = "200 Hz"\namplitude = true\n', "excitation.amplitude", ["boolean"]),
]


@pytest.mark.parametrize("body, key, words", BAD, ids=[b[1] + str(n) for n, b in enumerate(BAD)])
def test_bad_excitation_is_one_clear_message(tmp_path, body, key, words):
    path = tmp_path / "rig.toml"
    path.write_text(SOURCE + "\n[excitation]\n" + body, encoding="utf-8")
    out = tmp_path / "rig.h"
    result = run_cli("export-header", path, "--output", out)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    message = result.stderr.strip()
    assert message.startswith(f"error: {path}: {key}: ") and len(message.splitlines()) == 1, message
    for word in words:
        assert word in message, message
    assert not out.exists()


def test_current_command_needs_a_cascade(tmp_path):
    source = (ROOT / "configs" / "ahmed2016-state-feedback.toml").read_text(encoding="utf-8")
    path = tmp_path / "sf.toml"
    path.write_text(source + '\n[excitation]\ninjection = "current_command"\nf_min = "1 Hz"\nf_max = "100 Hz"\n'
                    'amplitude = "0.1 A"\n', encoding="utf-8")
    result = run_cli("design", path)
    assert result.returncode == 2 and "excitation.injection" in result.stderr and "cascade" in result.stderr


@pytest.mark.parametrize("args, key", [
    (("-o", "{out}"), "--output"),
    (("--excite", "--step", "0.1 mm", "-o", "{out}"), "--step"),
    (("--excite", "--csv", "{out}"), "--csv"),
])
def test_excite_options_are_refused_with_the_option_named(tmp_path, args, key):
    out = tmp_path / "measured.csv"
    result = run_cli("simulate", EXAMPLE, *[a.format(out=out) for a in args])
    assert result.returncode == 2 and f": {key}: " in result.stderr, result.stderr
    assert not out.exists()


def test_excite_without_the_section_is_refused(tmp_path):
    out = tmp_path / "measured.csv"
    result = run_cli("simulate", PAPER_CONFIG, "--excite", "-o", out)
    assert result.returncode == 2 and "no [excitation] section" in result.stderr and not out.exists()
