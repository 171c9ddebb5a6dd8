"""``levtune identify``: plant parameters recovered from the model's own (perturbed) response,
their intervals, the combinations the data cannot separate, and the config written back."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import PAPER_CONFIG, run_cli

from levtune.commissioning.frf_data import frf_text, parse_frf, write_frf
from levtune.commissioning.identify import _model, identify
from levtune.config import load_config
from levtune.pipeline.run import design

pytestmark = pytest.mark.numeric

F = np.geomspace(0.5, 450.0, 100)


@pytest.fixture(scope="module")
def paper():
    return design(load_config(PAPER_CONFIG), reference_models=False)


def synthetic(d, names, x, what="sensitivity", noise=0.0):
    h = _model(d.loop_parts, names, what, 2 * np.pi * F)(np.array([x]))[0]
    if noise:
        rng = np.random.default_rng(1)
        h = h * (1 + noise * (rng.standard_normal(F.size) + 1j * rng.standard_normal(F.size)))
    return parse_frf(frf_text(F, h), "m.csv")


@pytest.mark.parametrize("what", ["sensitivity", "loop"])
def test_k_i_k_x_and_the_delay_are_recovered(paper, what):
    names = ("k_i", "k_x", "delay")
    r = identify(paper, synthetic(paper, names, [math.log(1.1), math.log(0.95), 0.3], what), what, names)
    k_i, k_x, delay = r.estimates
    assert k_i.value == pytest.approx(1.1 * k_i.nominal, rel=1e-6)
    assert k_x.value == pytest.approx(0.95 * k_x.nominal, rel=1e-6)
    assert delay.value == pytest.approx(0.3e-3, rel=1e-5)
    assert r.rms_after < 1e-8 < r.rms_before
    assert not r.unidentifiable


def test_intervals_cover_the_truth_and_mass_k_i_k_x_together_are_poorly_determined(paper):
    names = ("mass", "k_i", "k_x", "delay")
    truth = [math.log(1.05), math.log(1.1), math.log(0.95), 0.3]
    r = identify(paper, synthetic(paper, names, truth, noise=0.01), "sensitivity", names)
    for e, x in zip(r.estimates, truth):
        value = x * 1e-3 if e.name == "delay" else e.nominal * math.exp(x)
        assert e.low <= value <= e.high, (e, value)
    (ratio, weights), = r.unidentifiable
    assert set(weights) == {"mass", "k_i", "k_x"} and all(w > 0.5 for w in weights.values())


def test_cli_writes_the_keys_the_config_has(paper, tmp_path):
    names = ("mass", "k_i")
    measured = tmp_path / "s.csv"
    h = _model(paper.loop_parts, names, "sensitivity", 2 * np.pi * F)(np.array([[math.log(1.1), 0.0]]))[0]
    write_frf(measured, F, h)
    out = tmp_path / "identified.toml"
    result = run_cli("identify", PAPER_CONFIG, measured, "--what", "sensitivity", "--free", "mass,k_i", "-o", out,
                     "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["config_keys"]["actuator.mass"] == pytest.approx(5.83, rel=1e-6)
    assert data["not_written"] == ["k_i"]
    text = out.read_text()
    assert "mass = 5.83" in text and "# identified by levtune identify from s.csv, was 5.3; kg" in text
    assert load_config(out).actuator.mass == pytest.approx(5.83, rel=1e-6)


@pytest.mark.parametrize("args, message", [(("--free", "k_i,spring"), "--free: unknown parameter 'spring'"),
                                           (("--free", "k_i,k_i"), "--free: names a parameter twice")])
def test_bad_free_parameters_exit_2(tmp_path, args, message):
    measured = tmp_path / "s.csv"
    measured.write_text("frequency_hz,magnitude_db,phase_deg\n1,0,0\n2,0,0\n")
    result = run_cli("identify", PAPER_CONFIG, measured, "--what", "sensitivity", *args)
    assert result.returncode == 2 and message in result.stderr
