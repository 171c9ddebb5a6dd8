"""[sensorless] at the config boundary: bad input is one line naming the file and the
key, exit 2, nothing written; the defaults and the sample grid."""

from __future__ import annotations

import pytest
from conftest import CONFIGS, run_cli

from levtune.config import parse_config
from levtune.config.sensorless import usable_counts
from levtune.errors import ConfigError

SENSORLESS = (CONFIGS / "ahmed2016-sensorless.toml").read_text(encoding="utf-8")
PAPER = (CONFIGS / "rickwaertz2021.toml").read_text(encoding="utf-8")
SECTION = SENSORLESS[SENSORLESS.index("[sensorless]"):SENSORLESS.index("[requirements]")]


def edit(source, *pairs):
    for old, new in pairs:
        assert old in source, old
        source = source.replace(old, new, 1)
    return source


CASES = [
    # (id, config text, key named, words in the message)
    ("blanking-over-half-period", edit(SENSORLESS, ("blanking = 150e-6", "blanking = 1.2e-3")),
     "sensorless.blanking", ["half the PWM period", "0.001 s"]),
    ("blanking-exactly-half", edit(SENSORLESS, ("blanking = 150e-6", 'blanking = "1 ms"')),
     "sensorless.blanking", ["half the PWM period"]),
    ("delta-d-zero", edit(SENSORLESS, ("delta_d = 0.4", "delta_d = 0")), "sensorless.delta_d", ["greater than 0"]),
    ("delta-d-above-one", edit(SENSORLESS, ("delta_d = 0.4", "delta_d = 1.5")), "sensorless.delta_d",
     ["less than or equal to 1"]),
    ("delta-d-negative", edit(SENSORLESS, ("delta_d = 0.4", "delta_d = -0.2")), "sensorless.delta_d", ["greater than 0"]),
    ("adc-longer-than-window", edit(SENSORLESS, ("adc_sample_time = 1.25e-6", 'adc_sample_time = "0.9 ms"')),
     "sensorless.adc_sample_time", ["usable window", "at least 2"]),
    ("adc-leaves-one-sample", edit(SENSORLESS, ("adc_sample_time = 1.25e-6", 'adc_sample_time = "0.5 ms"')),
     "sensorless.adc_sample_time", ["usable window"]),
    ("hybrid-circuit-has-no-profile", PAPER + "\n" + SECTION, "sensorless",
     ['model "hybrid-circuit" has none', "ERRATA 000-9"]),
    ("linearized-has-no-profile", edit(SENSORLESS, ('model = "inductance-profile"', 'model = "linearized"'),
                                       ("[actuator.inductance]             # Eq. 2.23\np1 = 0.0151                       # H\n"
                                        "p2 = 9.267e-5                     # H m (ERRATA 001-1)\n"
                                        "q1 = 0.0008391                    # m\n",
                                        "[actuator.linearized]\nk_i = 4.5\nk_x = -2240\ninductance = 24.1e-3\n")),
     "sensorless", ['model "linearized" has none', "only L0"]),
    ("no-current-noise", edit(SENSORLESS, ("current_noise = 0.0316            # A, sigma_i = sqrt(1e-3 A^2) "
                                           "(Figs. 4.6, 4.28)\n", "")),
     "sensorless.current_noise", ["sensors.current.noise"]),
    ("period-without-filter", edit(SENSORLESS, ("resistance_filter = 5.0           # s, tau_R (Table 4.1)\n", "")),
     "sensorless.resistance_filter", ["resistance_period needs resistance_filter"]),
    ("resistance-period-too-short", edit(SENSORLESS, ("resistance_period = 0.4", "resistance_period = 3e-3")),
     "sensorless.resistance_period", ["two PWM periods"]),
    ("unknown-method", edit(SENSORLESS, ('method = "weighted"', 'method = "triple-slope"')), "sensorless.method",
     ["single-slope", "double-slope", "weighted"]),
    ("unknown-key", edit(SENSORLESS, ("delta_d = 0.4", "delta_D = 0.4")), "sensorless.delta_D", ["delta_d"]),
    ("bool-for-number", edit(SENSORLESS, ("blanking = 150e-6", "blanking = true")), "sensorless.blanking",
     ["boolean"]),
    ("bad-inverse", edit(SENSORLESS, ("resistance_filter = 5.0", "resistance_filter = 5.0\n[sensorless.inverse]\n"
                                      "p1 = 0.0151\np2 = 1e-6\nq1 = 0.0008391")),
     "sensorless.inverse", ["p2 - p1 q1"]),
    ("inverse-pole-in-range", edit(SENSORLESS, ("resistance_filter = 5.0", "resistance_filter = 5.0\n"
                                                "[sensorless.inverse]\np1 = 0.0151\np2 = 9.267e-5\nq1 = -0.002")),
     "sensorless.inverse.q1", ["pole"]),
]


@pytest.mark.parametrize("text, key, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_sensorless_input_is_one_line_exit_2_nothing_written(tmp_path, text, key, words):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "design.toml"
    result = run_cli("design", path, "-o", out)
    assert result.returncode == 2, result.stdout + result.stderr
    assert not out.exists()
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert f"{path}: {key}:" in lines[0], lines[0]
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert "Traceback" not in result.stderr


def test_current_noise_from_the_sensor_section():
    text = edit(SENSORLESS, ("current_noise = 0.0316            # A, sigma_i = sqrt(1e-3 A^2) (Figs. 4.6, 4.28)\n", ""))
    text += '\n[sensors]\nadc_bits = 12\nadc_reference = 3.0\n[sensors.current]\nsensitivity = "206 mV/A"\nnoise = "21 mA"\n'
    from levtune.synthesis.sensorless import setup

    assert setup(parse_config(text)).current_noise == pytest.approx(0.021)


def test_unit_strings_and_defaults():
    cfg = parse_config(edit(SENSORLESS, ("blanking = 150e-6", 'blanking = "150 us"'),
                            ("adc_sample_time = 1.25e-6", 'adc_sample_time = "1.25 us"')))
    s = cfg.sensorless
    assert s is not None and s.blanking == pytest.approx(150e-6) and s.adc_sample_time == pytest.approx(1.25e-6)
    assert (s.samples_per_period(500.0), s.blanking_samples()) == (1600, 120)
    bare = parse_config(edit(SENSORLESS, (SECTION, '[sensorless]\nadc_sample_time = 1.25e-6\ncurrent_noise = 0.03\n\n')))
    d = bare.sensorless
    assert d is not None and (d.method, d.delta_d, d.blanking, d.resistance_period) == ("weighted", 0.4, 0.0, None)


def test_sample_grid():
    # 1600 samples, 120 blanked after each edge; the falling edge at round(alpha M)
    edge, rising, falling = usable_counts([0.0, 0.5, 0.583, 0.9, 1.0], 1600, 120)
    assert list(edge) == [0, 800, 933, 1440, 1600]
    assert list(rising) == [0, 680, 813, 1320, 1480]
    assert list(falling) == [1480, 680, 547, 40, 0]


def test_the_five_other_bundled_configs_have_no_sensorless_section():
    for path in CONFIGS.glob("*.toml"):
        cfg = parse_config(path.read_text(encoding="utf-8"))
        assert (cfg.sensorless is not None) == (path.stem == "ahmed2016-sensorless"), path


def test_check_accepts_the_bundled_sensorless_config():
    result = run_cli("check", CONFIGS / "ahmed2016-sensorless.toml")
    assert result.returncode == 0, result.stdout + result.stderr


def test_setup_without_the_section_is_a_config_error():
    from levtune.synthesis.sensorless import setup

    with pytest.raises(ConfigError, match="sensorless"):
        setup(parse_config((CONFIGS / "ahmed2016-observer-dob.toml").read_text(encoding="utf-8")))
