"""[envelope]: the section's validation, the perturbed config of one envelope point and
the seeded Monte Carlo draw."""

from __future__ import annotations

import re

import numpy as np
import pytest

from conftest import PAPER_CONFIG, run_cli
from levtune.config import load_config, parse_config
from levtune.errors import ConfigError
from levtune.envelope.point import EnvelopePoint, InfeasiblePoint, perturbed_config
from levtune.envelope.sampling import draw, sample_point
from levtune.plant import hybrid
from levtune.plant.operating_point import operating_point



def uncommented(text: str) -> str:
    """The bundled paper config with its commented-out [envelope] block switched on."""
    start = text.index("# [envelope]")
    block = [line[2:] if line.startswith("# ") else line[1:] for line in text[start:].split("\n")]
    return text[:start] + "\n".join(block)


PAPER_TEXT = uncommented(PAPER_CONFIG.read_text(encoding="utf-8"))
ENVELOPE_START = PAPER_TEXT.index("[envelope]")


def _with_envelope(text: str) -> str:
    """The paper config with its [envelope] replaced by ``text``."""
    return PAPER_TEXT[:ENVELOPE_START] + text


@pytest.fixture(scope="module")
def paper():
    return parse_config(PAPER_TEXT)


def test_the_bundled_envelope_is_commented_out_and_valid():
    assert load_config(PAPER_CONFIG).envelope is None
    e = parse_config(PAPER_TEXT).envelope
    assert e.payload == (0.0, 2.0) and e.gap == (0.8e-3, 1.3e-3) and e.temperature == (20.0, 60.0)
    assert e.tolerances.given() == {"resistance": 0.05, "inductance": 0.05}


BAD = [
    ("[envelope]\npayload = [2.0, 0.0]\n", "envelope.payload", "min <= max"),
    ("[envelope]\ngap = [1.3e-3, 0.8e-3]\n", "envelope.gap", "min <= max"),
    ("[envelope]\ntemperature = [60, 20]\n", "envelope.temperature", "min <= max"),
    ("[envelope]\ngap = [0.4e-3, 1.3e-3]\n", "envelope.gap", "within actuator.gap_range"),
    ("[envelope]\npayload = [-6.0, 1.0]\n", "envelope.payload", "above -mass"),
    ("[envelope]\n[envelope.tolerances]\ncoercivity = 0.05\n", "envelope.tolerances.coercivity", "unknown key"),
    ("[envelope]\n[envelope.tolerances]\nk_i = 0.05\n", "envelope.tolerances.k_i", "linearized"),
    ("[envelope]\n[envelope.tolerances]\nresistance = 1.5\n", "envelope.tolerances.resistance", "less than 1"),
    ("[envelope]\ngrid = [3, 3]\n", "envelope.grid", "three"),
    ("[envelope]\ngrid = 200\n", "envelope.grid", "at most"),
    ("[envelope]\ntemperature = [20, 1000]\nremanence_tempco = -0.0012\n", "envelope.remanence_tempco", "vanish"),
    ('[envelope]\ndistribution = "gaussian"\n', "envelope.distribution", "uniform"),
    ("[envelope]\nsamples = true\n", "envelope.samples", "boolean"),
]


@pytest.mark.parametrize("text, key, words", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_envelope_is_one_error_naming_the_key(tmp_path, text, key, words):
    path = tmp_path / "bad.toml"
    path.write_text(_with_envelope(text), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == key, str(info.value)
    assert words in str(info.value)
    out = tmp_path / "design.json"
    result = run_cli("design", path, "--json", "--output", out)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and key in result.stderr
    assert not out.exists()


def test_envelope_values_take_units(tmp_path):
    config = parse_config(_with_envelope('[envelope]\npayload = ["0 g", "2 kg"]\ngap = ["0.8 mm", "1.3 mm"]\n'))
    assert config.envelope.payload == (0.0, 2.0)
    assert config.envelope.gap == pytest.approx((0.8e-3, 1.3e-3), rel=1e-12)


def test_axis_points_are_one_on_an_axis_not_given():
    config = parse_config(_with_envelope("[envelope]\npayload = [0, 1]\ngrid = 7\n"))
    assert config.envelope.axis_points == (7, 1, 1)


def test_nominal_point_leaves_the_physics_alone(paper):
    """Payload 0 at the reference temperature without tolerances: the zero-current loop settles
    at the paper's zero-current gap (1.109 mm, Fig. 6: 1.11 mm), bias 0."""
    moved = perturbed_config(paper, EnvelopePoint())
    op = operating_point(moved)
    assert moved.actuator.mass == paper.actuator.mass
    assert op.gap == pytest.approx(op.zero_current_gap, rel=1e-12)
    assert op.gap == pytest.approx(1.109e-3, abs=0.5e-6)
    assert op.bias_current == 0.0
    assert abs(op.force - op.weight) <= 1e-9 * op.weight


def test_payload_and_temperature_move_the_zero_current_gap(paper):
    """More weight and a warmer (weaker) magnet: the magnets carry the load at a smaller gap, and
    R follows copper's coefficient."""
    hot = perturbed_config(paper, EnvelopePoint(payload=2.0, temperature=60.0))
    a = hot.actuator
    assert a.mass == pytest.approx(7.3)
    assert a.magnet.remanence == pytest.approx(0.87 * (1 - 0.0012 * 40), rel=1e-12)
    assert a.coil.resistance == pytest.approx(1.064 * (1 + 0.00393 * 40), rel=1e-12)
    op = operating_point(hot)
    assert op.gap < 1.109e-3
    assert op.force == pytest.approx(7.3 * 9.80665, rel=1e-12)  # the magnets alone hold it


def test_gap_set_point_uses_the_holding_current_without_zero_current(paper):
    moved = perturbed_config(paper, EnvelopePoint(payload=1.0, gap=0.8e-3))
    assert moved.zero_current is None
    op = operating_point(moved)
    assert op.gap == 0.8e-3
    assert op.force == pytest.approx(6.3 * 9.80665, rel=1e-12)
    circuit = hybrid.HybridCircuit(0.87, 1.04, 1e-3, 4e-4, 140)
    assert op.bias_current == pytest.approx(float(hybrid.hybrid_holding_current(circuit, 6.3 * 9.80665, 0.8e-3)))


def test_too_heavy_a_payload_is_infeasible(paper):
    with pytest.raises(InfeasiblePoint, match="nowhere to settle"):
        perturbed_config(paper, EnvelopePoint(payload=20.0))
    with pytest.raises(InfeasiblePoint, match=re.escape("beyond current_limits [-2.5, 5] A")):
        perturbed_config(paper, EnvelopePoint(payload=20.0, gap=1.3e-3))


def test_tolerance_factors_scale_their_parameters(paper):
    point = EnvelopePoint(factors={"resistance": 1.05, "inductance": 0.95, "mass": 1.02, "remanence": 0.99})
    a = perturbed_config(paper, point).actuator
    assert a.coil.resistance == pytest.approx(1.064 * 1.05, rel=1e-14)
    assert a.coil.inductance == pytest.approx(389e-6 * 0.95, rel=1e-14)
    assert a.mass == pytest.approx(5.3 * 1.02, rel=1e-14)
    assert a.magnet.remanence == pytest.approx(0.87 * 0.99, rel=1e-14)


def test_draw_is_deterministic_in_the_seed(paper):
    e = paper.envelope
    first, again, other = draw(e, 1000, 7), draw(e, 1000, 7), draw(e, 1000, 8)
    assert first.keys() == again.keys() == {"payload", "gap", "temperature", "resistance", "inductance"}
    for key in first:
        np.testing.assert_array_equal(first[key], again[key])
        assert not np.array_equal(first[key], other[key])


def test_draw_stays_in_its_ranges(paper):
    e = paper.envelope
    d = draw(e, 20000, 3)
    assert d["payload"].min() >= 0.0 and d["payload"].max() <= 2.0
    assert d["temperature"].min() >= 20.0 and d["temperature"].max() <= 60.0
    assert np.all(np.abs(d["resistance"] - 1) <= 0.05)
    # uniform on [-0.05, 0.05]: mean 0, standard deviation 0.05/sqrt(3); 5-sigma bounds
    n = d["resistance"].size
    sd = 0.05 / np.sqrt(3)
    assert abs(d["resistance"].mean() - 1) < 5 * sd / np.sqrt(n)
    assert abs(d["resistance"].std() - sd) < 5 * sd / np.sqrt(2 * n) * 1.2


def test_normal_draw_is_three_sigma_truncated():
    config = parse_config(_with_envelope('[envelope]\ndistribution = "normal"\n[envelope.tolerances]\nmass = 0.03\n'))
    d = draw(config.envelope, 40000, 0)
    e = d["mass"] - 1
    assert np.all(np.abs(e) <= 0.03)
    assert abs(e.std() - 0.01) < 0.0003  # 3 sigma truncation shrinks sigma by 1.4 %; sampling ~0.4 %


def test_a_new_tolerance_leaves_the_other_draws(paper):
    more = parse_config(_with_envelope(PAPER_TEXT[ENVELOPE_START:] + "mass = 0.02\n"))
    base, extended = draw(paper.envelope, 100, 5), draw(more.envelope, 100, 5)
    for key in base:
        np.testing.assert_array_equal(base[key], extended[key])
    assert "mass" in extended


def test_sample_point_is_one_draw(paper):
    d = draw(paper.envelope, 10, 1)
    p = sample_point(d, 3, with_gap=False)
    assert p.gap is None and p.payload == d["payload"][3] and p.temperature == d["temperature"][3]
    assert p.factor("resistance") == d["resistance"][3] and p.factor("mass") == 1.0
    assert sample_point(d, 3).gap == d["gap"][3]
