"""The envelope's batch path against the scalar path of ``levtune design``: operating
points, the as-run loop, every figure; infeasible points; the Monte Carlo yield."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import tomli_w

from conftest import CONFIGS, run_cli
from levtune.config import parse_config
from levtune.loop import lti
from levtune.loop.analysis import analyse, dominant_mode, open_loop
from levtune.loop.assembly import as_run_blocks, as_run_model
from levtune.loop import batch as bl
from levtune.envelope.point import EnvelopePoint, perturbed_config
from levtune.loop.figures import analyse_batch, dominant_modes
from levtune.envelope.points import Points, operating_points, scalar_operating_points
from levtune.envelope.run import controller_for, run_envelope
from levtune.pipeline.run import design
from levtune.plant.operating_point import operating_point
from test_envelope_config import PAPER_TEXT

pytestmark = pytest.mark.numeric

THESIS_ENVELOPE = {
    "ahmed2016-pd": "[envelope]\npayload = [-0.1, 0.3]\ngap = [7.5e-3, 8.5e-3]\ntemperature = [20, 60]\ngrid = 3\n",
    "ahmed2016-state-feedback": "[envelope]\npayload = [-0.1, 0.3]\ngap = [7.5e-3, 8.5e-3]\ngrid = 3\n",
    "ahmed2016-zero-power": "[envelope]\npayload = [-0.1, 0.2]\ntemperature = [20, 60]\ngrid = 3\n"
                            "[envelope.tolerances]\nmagnet_current = 0.05\nresistance = 0.05\n",
    "ahmed2016-observer-dob": "[envelope]\npayload = [-0.1, 0.3]\ntemperature = [0, 80]\ngrid = 3\n"
                              "[envelope.tolerances]\ninductance = 0.05\nmass = 0.02\n",
}


def thesis_config(name: str):
    return parse_config((CONFIGS / f"{name}.toml").read_text(encoding="utf-8") + "\n" + THESIS_ENVELOPE[name])


@pytest.fixture(scope="module")
def paper():
    return parse_config(PAPER_TEXT)


@pytest.fixture(scope="module")
def paper_nominal(paper):
    return design(paper, reference_models=False)


def _scalar_loop(nominal_loop, op, points):
    """The LoopParts of the nominal controller on the point's plant (the scalar reference)."""
    plant = dict(mass=op.mass, k_i=op.k_i, k_x=op.k_x, inductance=op.inductance, resistance=op.resistance)
    loop = nominal_loop
    if not points.zero_current and loop.zero_current_gain:
        loop = replace(loop, zero_current_gain=0.0, cascade=replace(loop.cascade, zero_current_gain=0.0))
    cascade = replace(loop.cascade, **plant) if loop.cascade is not None else None
    return replace(loop, **plant, cascade=cascade)


POINTS = [  # payload, gap set-point (NaN: zero-current loop on), temperature
    (0.0, np.nan, 20.0), (2.0, np.nan, 60.0), (1.0, np.nan, 40.0),
    (0.0, 0.8e-3, 60.0), (2.0, 1.3e-3, 20.0), (0.7, 1.05e-3, 33.0),
]


@pytest.mark.parametrize("zero_current", [True, False])
def test_batch_figures_equal_the_design_analysis(paper, paper_nominal, zero_current):
    """At a handful of envelope points the batch gives the figures that design's own as-run
    analysis (assembly.as_run_model + analysis.analyse) gives for the config with that payload,
    gap and temperature written into it and the nominal controller, to 1e-9."""
    rows = [p for p in POINTS if np.isnan(p[1]) == zero_current]
    payload, gap, temperature = (np.array(c) for c in zip(*rows))
    points = Points(payload, gap, temperature, zero_current=zero_current)
    ops = operating_points(paper, points)
    loop = controller_for(paper_nominal.loop_parts, points, paper)
    batch = analyse_batch(bl.loop_polynomials(loop, ops.plant))
    for i in range(len(points)):
        base = paper if zero_current else paper.model_copy(update={"zero_current": None})
        op = operating_point(perturbed_config(base, points.point(i)))
        model = as_run_model(_scalar_loop(paper_nominal.loop_parts, op, points))
        a = analyse(model)
        for name in ("phase_margin_deg", "crossover", "gain_margin_lower_db", "gain_margin_upper_db",
                     "delay_margin_s", "disk_margin", "disk_gain_margin_db", "disk_phase_margin_deg"):
            assert getattr(batch, name)[i] == pytest.approx(getattr(a, name), rel=1e-9), name
        # where: the top of |S - 1/2| is flat, so the two paths' L (pole products here, modal form
        # there), which differ by ~1e-12, move its argmax by ~sqrt(1e-12)
        assert batch.disk_margin_freq[i] == pytest.approx(a.disk_margin_freq, rel=1e-5)
        assert batch.zeta[i] == pytest.approx(a.dominant.zeta, rel=1e-9)
        assert batch.gain_lower[i] == pytest.approx(a.gain_interval[0], rel=1e-9)
        assert batch.stable[i] == a.stable and batch.zone[i] == a.iso14839_zone
        # Ms: design's is the maximum of a 201-point grid around its peak (below the peak by up
        # to a few 1e-9); the batch refines to the peak of the same |1/(1 + L)|
        assert a.peak_sensitivity * (1 - 1e-12) <= batch.peak_sensitivity[i] <= a.peak_sensitivity * (1 + 3e-9)
        w = batch.peak_sensitivity_freq[i]
        dense = np.abs(1 / (1 + model.loop_gain(np.geomspace(w * 0.999, w * 1.001, 2001)))).max()
        assert batch.peak_sensitivity[i] == pytest.approx(dense, rel=1e-11)


def test_the_operating_point_is_the_one_design_finds_in_the_written_config(paper, tmp_path):
    """`levtune design --json` on the config with the point written into it (perturbed_config,
    as TOML) linearises where the batch does."""
    payload, gap, temperature = (np.array(c) for c in zip(*POINTS))
    for zero_current in (True, False):
        keep = np.isnan(gap) == zero_current
        points = Points(payload[keep], gap[keep], temperature[keep], zero_current=zero_current)
        ops = operating_points(paper, points)
        for i in range(len(points)):
            moved = perturbed_config(paper, points.point(i)).model_dump(exclude_none=True, exclude={"envelope"})
            path = tmp_path / f"point{zero_current}{i}.toml"
            path.write_text(tomli_w.dumps(moved), encoding="utf-8")
            result = run_cli("design", path, "--json")
            assert result.returncode == 0, result.stderr
            op = json.loads(result.stdout)["operating_point"]
            assert op["gap"] == pytest.approx(ops.gap[i], rel=1e-12)
            assert op["k_i"] == pytest.approx(ops.plant.k_i[i], rel=1e-12)
            assert op["k_x"] == pytest.approx(ops.plant.k_x[i], rel=1e-12)
            assert op["resistance"] == pytest.approx(ops.plant.resistance[i], rel=1e-12)
            assert op["bias_current"] == pytest.approx(ops.gap[i] * 0 + ops.bias_current[i], abs=1e-12)


@pytest.mark.parametrize("name", ["rickwaertz2021", *THESIS_ENVELOPE])
def test_batch_operating_points_equal_the_scalar_path(name, paper):
    config = paper if name == "rickwaertz2021" else thesis_config(name)
    from levtune.envelope.sampling import grid_sets, sample_set

    sets = [g[3] for g in grid_sets(config)]
    samples = sample_set(config)
    if samples is not None:
        sets.append(Points(samples.payload[:50], samples.gap[:50], samples.temperature[:50],
                           {k: v[:50] for k, v in samples.factors.items()}))
    for points in sets:
        batch, scalar = operating_points(config, points), scalar_operating_points(config, points)
        np.testing.assert_array_equal(batch.feasible, scalar.feasible)
        ok = batch.feasible
        for field in ("mass", "k_i", "k_x", "inductance", "resistance"):
            np.testing.assert_allclose(getattr(batch.plant, field)[ok], getattr(scalar.plant, field)[ok], rtol=1e-9)
        np.testing.assert_allclose(batch.gap[ok], scalar.gap[ok], rtol=1e-9)


@pytest.mark.parametrize("name", ["rickwaertz2021", *THESIS_ENVELOPE])
def test_batch_loop_is_the_as_run_open_loop(name, paper):
    """Closed-loop poles and return difference 1 + L of the batched polynomials equal
    assembly's open loop of the point's own LoopParts, for every design kind."""
    config = paper if name == "rickwaertz2021" else thesis_config(name)
    loop = design(config, reference_models=False).loop_parts
    f = np.array([0.9, 1.0, 1.12])
    n = f.size
    plant = bl.PlantBatch(loop.mass * f, loop.k_i * f, loop.k_x * f**2, loop.inductance / f, loop.resistance * f,
                          np.ones(n), np.ones(n))
    batch = bl.loop_polynomials(loop, plant)
    omega = np.geomspace(1.0, 0.9 * np.pi / loop.dt, 9)
    poles = batch.closed_poles()
    for i in range(n):
        parts = bl.with_plant(loop, plant.take(i))
        reference = open_loop(*as_run_blocks(parts), "apply.in")
        np.testing.assert_allclose(batch.take([i]).one_plus_loop_gain(omega[:, None])[:, 0],
                                   1.0 + lti.frequency_response(reference, omega), rtol=1e-8)
        closed = reference.A - reference.B @ reference.C / (1.0 + reference.D[0, 0])
        np.testing.assert_allclose(np.sort(np.abs(poles[i])), np.sort(np.abs(np.linalg.eigvals(closed))), atol=1e-7)


def test_gap_sensor_gain_scales_the_loop_gain(paper, paper_nominal):
    """Without the zero-current loop (which reads the current) the gap sensor's gain error g is
    a loop gain factor: the closed loop is the one of the plant where the loop then holds the
    gap (x_ref / g) at gain g (analysis.closed_poles)."""
    g = np.array([0.9, 1.0, 1.1])
    points = Points(np.zeros(3), np.full(3, 1.1e-3), np.full(3, 20.0), {"gap_sensor_gain": g}, zero_current=False)
    ops = operating_points(paper, points)
    loop = controller_for(paper_nominal.loop_parts, points, paper)
    got = bl.loop_polynomials(loop, ops.plant).closed_poles()
    base = paper.model_copy(update={"zero_current": None})
    for i in range(3):
        op = operating_point(perturbed_config(base, points.point(i)))
        expected = as_run_model(_scalar_loop(paper_nominal.loop_parts, op, points)).closed_poles(g[i])[0]
        np.testing.assert_allclose(np.sort(np.abs(got[i])), np.sort(np.abs(expected)), atol=1e-7)


@pytest.mark.parametrize("name", ["rickwaertz2021", "ahmed2016-pd"])
def test_gap_sensor_gain_moves_the_gap_the_loop_holds(name, paper):
    """The loop holds its measurement (1 + e) x at the set-point, so the real gap settles at
    x_ref / (1 + e), and the plant is linearised there with the holding current: the operating
    point of the config with that gap as its set-point. Where the zero-current loop settles (at
    the gap where the magnets carry the load) the sensor's gain moves nothing."""
    config = paper if name == "rickwaertz2021" else thesis_config(name)
    a = config.actuator
    set_point = a.gap * 1.02
    e = np.array([-0.05, 0.0, 0.04])
    points = Points(np.zeros(3), np.full(3, set_point), np.full(3, 20.0), {"gap_sensor_gain": 1 + e},
                    zero_current=False)
    ops = operating_points(config, points)
    np.testing.assert_allclose(ops.gap, set_point / (1 + e), rtol=1e-15)
    base = config.model_copy(update={"zero_current": None})
    for i in range(3):
        # the reference: no sensor error, the set-point where the loop really holds the gap
        at = operating_point(perturbed_config(base, EnvelopePoint(0.0, set_point / (1 + e[i]), 20.0)))
        assert ops.plant.k_x[i] == pytest.approx(at.k_x, rel=1e-12)
        assert ops.plant.k_i[i] == pytest.approx(at.k_i, rel=1e-12)
        assert ops.bias_current[i] == pytest.approx(at.bias_current, rel=1e-12)
    assert ops.plant.k_x[0] != ops.plant.k_x[1]
    # the configured gap, without a set-point and without the zero-current loop, moves alike
    free = Points(np.zeros(3), np.full(3, np.nan), np.full(3, 20.0), {"gap_sensor_gain": 1 + e}, zero_current=False)
    np.testing.assert_allclose(operating_points(base, free).gap, a.gap / (1 + e), rtol=1e-15)
    if config.zero_current is not None:
        settled = operating_points(config, replace(free, zero_current=True))
        np.testing.assert_array_equal(settled.gap, np.full(3, settled.gap[1]))


def test_a_sensor_gain_that_holds_the_gap_beyond_its_limits_cannot_hold_the_load(paper):
    """A set-point at the far limit read 10 % low holds the gap 11 % beyond it: infeasible,
    with the reason, in the batch and the scalar path alike."""
    high = paper.actuator.gap_range[1]
    points = Points(np.zeros(2), np.full(2, high), np.full(2, 20.0), {"gap_sensor_gain": np.array([1.0, 0.9])},
                    zero_current=False)
    for ops in (operating_points(paper, points), scalar_operating_points(paper, points)):
        assert list(ops.feasible) == [True, False]
        assert "the gap sensor's gain -10 % holds the gap at" in ops.reason[1]
        assert "outside gap_range" in ops.reason[1]


def test_batched_linear_algebra_equals_lti():
    """A stack through expm, the zero-order hold and lifting equals each member alone."""
    rng = np.random.default_rng(1)
    A = rng.normal(size=(5, 4, 4)) * 3
    B = rng.normal(size=(5, 4, 1))
    for i in range(5):
        np.testing.assert_allclose(lti.expm(A)[i], lti.expm(A[i]), rtol=1e-12, atol=1e-12)  # a stack
    stacked = lti.lift(lti.c2d(lti.ss(A, B, np.eye(4), np.zeros((4, 1))), 0.01), 13)
    for i in range(5):
        ref = lti.lift(lti.c2d(lti.ss(A[i], B[i], np.eye(4), np.zeros((4, 1))), 0.01), 13)
        np.testing.assert_allclose(stacked.A[i], ref.A, rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(stacked.B[i], ref.B, rtol=1e-11, atol=1e-13)


def test_dominant_modes_equal_analysis(paper, paper_nominal):
    rng = np.random.default_rng(2)
    poles = rng.normal(size=(50, 6)) + 1j * rng.normal(size=(50, 6)) * (rng.random((50, 6)) > 0.5)
    poles[:5] = poles[:5].real  # all real
    zeta, fn = dominant_modes(poles)
    for i in range(50):
        dom = dominant_mode(poles[i])
        assert zeta[i] == pytest.approx(dom.zeta, rel=1e-12) and fn[i] == pytest.approx(dom.fn, rel=1e-12)


def test_verdicts_equal_the_full_analysis(paper):
    from levtune.config import Requirements
    from levtune.envelope.run import analyse_set
    from levtune.envelope.sampling import sample_set

    config = paper.model_copy(update={"envelope": paper.envelope.model_copy(update={"samples": 300})})
    points = sample_set(config)
    loop = design(paper, reference_models=False).loop_parts
    s = analyse_set(config, loop, "samples", "", (), points, None, Requirements())
    quick = bl.verdicts(controller_for(loop, points, config), s.ops.plant)
    np.testing.assert_array_equal(quick, s.stable)


@pytest.mark.slow
def test_a_payload_beyond_the_actuator_is_reported(paper, tmp_path):
    """20 kg: the magnets carry it at no gap (zero-current loop on) and the holding current lies
    beyond current_limits (gap set-points): every such point is reported, none dropped."""
    text = PAPER_TEXT.replace("payload = [0.0, 2.0]", "payload = [0.0, 20.0]").replace("grid = [21, 21, 3]", "grid = 5")
    config = parse_config(text)
    result = run_envelope(config)
    for s in result.grids:
        assert len(s.points) == int(np.prod(s.shape))  # nothing dropped
        heavy = s.points.payload == 20.0
        assert not s.feasible[heavy].any() and s.feasible[s.points.payload == 0.0].all()
        assert set(s.failure[heavy]) == {"cannot hold the load"}
    grid = result.grids[0]
    assert "nowhere to settle" in grid.ops.reason[np.flatnonzero(~grid.feasible)[0]]
    gap_grid = result.grids[1]
    assert "beyond current_limits" in gap_grid.ops.reason[np.flatnonzero(~gap_grid.feasible)[0]]
    path = tmp_path / "heavy.toml"
    path.write_text(text, encoding="utf-8")
    out = run_cli("envelope", path)
    assert out.returncode == 0 and "18 cannot hold the load, e.g. payload 5 kg, 40 °C" in out.stdout
    checked = run_cli("check", path)
    assert checked.returncode == 1 and "envelope points and tolerance corners fail: at payload 5 kg" in checked.stdout


def _requiring(text: str, requirements: str) -> str:
    """``text`` (the paper config with its [envelope]) with its [requirements] replaced."""
    head, tail = text.split("\n[requirements]")
    return head + "\n[requirements]\n" + requirements + tail[tail.index("# The operating envelope"):]


# Met by some units and not by others: the phase margin at 0 kg, 0.8 mm, 60 degC is 17.9 deg with
# nominal parts and 17.3 to 18.5 deg over the R, L box
SPLIT = ('min_phase_margin = "17.6 deg"\nmin_gain_margin_lower = "5 dB"\nmin_gain_margin_upper = "5.4 dB"\n'
         'max_iso14839_zone = "B"\n')


def test_monte_carlo_is_deterministic_in_the_seed(paper):
    small = paper.model_copy(update={"envelope": paper.envelope.model_copy(update={"samples": 400, "grid": [3, 3, 2]})})
    first, again = run_envelope(small).units, run_envelope(small).units
    for a, b in zip(first.sets, again.sets):
        np.testing.assert_array_equal(a.figures.phase_margin_deg, b.figures.phase_margin_deg)
    np.testing.assert_array_equal(first.failure, again.failure)
    other = paper.model_copy(update={"envelope": small.envelope.model_copy(update={"seed": 99})})
    assert not np.array_equal(run_envelope(other).units.worst("phase_margin_deg", "min"),
                              first.worst("phase_margin_deg", "min"))


@pytest.mark.slow  # 16 000 units and independent draws; smaller draws run by default above
def test_yield_converges_as_the_samples_grow():
    """Yields of independent runs of n units lie within 4.5 binomial standard deviations of the
    yield of 16 000 units (the bound shrinks as 1/sqrt(n); a false failure: < 1e-5 per run)."""
    config = parse_config(_requiring(PAPER_TEXT, SPLIT))

    def yield_of(n, seed):
        e = config.envelope.model_copy(update={"samples": n, "seed": seed, "grid": [2, 2, 2]})
        return run_envelope(config.model_copy(update={"envelope": e})).units.share

    reference = yield_of(16000, 1000)
    assert 0.0 < reference < 1.0
    for n, seed in ((250, 1), (1000, 2), (4000, 3)):
        sd = np.sqrt(reference * (1 - reference) * (1 / n + 1 / 16000))
        assert abs(yield_of(n, seed) - reference) <= 4.5 * sd, n


def test_the_yield_counts_units_that_meet_the_requirements_everywhere():
    """The yield is the share of built units (parts drawn) that meet every requirement at every
    grid point of both loop modes, the gap set-point axis with the zero-current loop off
    included: each unit judged at all 24 grid points gives the same units as judging it at its
    worst sites. On the paper envelope the gap axis decides: the units fail there, not with the
    zero-current loop on."""
    from levtune.envelope import tolerances as tol
    from levtune.envelope.run import analyse_set
    from levtune.envelope.sampling import draw, grid_sets

    text = _requiring(PAPER_TEXT, SPLIT).replace("grid = [21, 21, 3]", "grid = [3, 3, 2]")
    config = parse_config(text.replace("samples = 10000", "samples = 200"))
    result = run_envelope(config)
    e = config.envelope
    parts = {k: v for k, v in draw(e, e.samples, e.seed).items() if k in e.tolerances.given()}
    loop = design(config, reference_models=False).loop_parts
    meets = {}
    for name, _, _, points, _ in grid_sets(config):
        everywhere, _, unit = tol.with_factors(points, np.arange(len(points)), parts, sites_major=False)
        s = analyse_set(config, loop, name, "", (), everywhere, None, config.requirements)
        meets[name] = np.ones(e.samples, dtype=bool)
        np.logical_and.at(meets[name], unit, s.failure == "")
    exhaustive = meets["grid"] & meets["gap grid"]
    np.testing.assert_array_equal(result.units.meets, exhaustive)
    assert 0.2 < result.units.share < 0.95
    assert meets["grid"].all() and not meets["gap grid"].all()
    assert set(result.units.failure[~exhaustive]) == {"min_phase_margin"}


def test_worst_with_tolerances_is_the_corner_analysed_alone(paper, paper_nominal):
    """At 0 kg, 0.8 mm, 60 degC with R and L both +5 %, the nominal controller on that point's
    plant (design's own as-run analysis) has PM 17.27 deg, Ms 3.797, zeta 0.244, delay margin
    1.38 ms, upper gain margin 5.37 dB: the envelope's worst case including part tolerances,
    below the grid's worst with nominal parts (17.88 deg, 3.684)."""
    config = parse_config(PAPER_TEXT.replace("grid = [21, 21, 3]", "grid = [5, 6, 3]").replace("samples = 10000", "samples = 50"))
    result = run_envelope(config)
    corner = EnvelopePoint(0.0, 0.8e-3, 60.0, {"resistance": 1.05, "inductance": 1.05})
    op = operating_point(perturbed_config(paper.model_copy(update={"zero_current": None}), corner))
    points = Points(np.zeros(1), np.full(1, 0.8e-3), np.full(1, 60.0), zero_current=False)
    a = analyse(as_run_model(_scalar_loop(paper_nominal.loop_parts, op, points)))
    worst = {w.figure: w for w in result.worst_with_tolerances}
    grid = {w.figure: w for w in result.worst}
    for figure, expected in (("phase_margin_deg", 17.27), ("gain_margin_upper_db", 5.37), ("delay_margin_s", 1.38e-3)):
        assert worst[figure].value == pytest.approx(getattr(a, figure), rel=1e-9), figure
        assert worst[figure].value == pytest.approx(expected, rel=0.003)
        assert worst[figure].value < grid[figure].value
        assert worst[figure].where == "payload 0 kg, gap 0.8 mm, 60 °C, resistance +5 %, inductance +5 %"
    assert worst["zeta"].value == pytest.approx(a.dominant.zeta, rel=1e-9) == pytest.approx(0.244, abs=5e-4)
    assert worst["peak_sensitivity"].value == pytest.approx(3.797, abs=5e-4)
    assert a.peak_sensitivity * (1 - 1e-12) <= worst["peak_sensitivity"].value <= a.peak_sensitivity * (1 + 3e-9)
    assert grid["phase_margin_deg"].value == pytest.approx(17.88, abs=0.005)
    assert grid["peak_sensitivity"].value == pytest.approx(3.684, abs=5e-4)
    # a unit drawn inside the box never beats the box's worst corner here
    assert worst["gain_margin_lower_db"].value <= result.units.worst("gain_margin_lower_db", "min").min()


def test_corners_beyond_the_budget_go_to_the_grids_worst_points(monkeypatch):
    """When 2^k corners at every grid point exceed the budget they are taken where a judged
    figure is among its worst grid points: on the paper envelope the worst case including part
    tolerances stays the same."""
    from levtune.envelope import tolerances as tol

    config = parse_config(PAPER_TEXT.replace("grid = [21, 21, 3]", "grid = [5, 4, 3]").replace("samples = 10000", "samples = 20"))
    everywhere = run_envelope(config)
    monkeypatch.setattr(tol, "CORNER_BUDGET", 40)
    limited = run_envelope(config)
    assert everywhere.corner_scope is None and everywhere.corner_points == 4 * 75
    assert limited.corner_scope == 1 and 0 < limited.corner_points <= 4 * 10
    for a, b in zip(everywhere.worst_with_tolerances, limited.worst_with_tolerances):
        assert a.value == b.value and a.where == b.where, a.figure
    assert any("where a judged figure is among its 1 worst" in note for note in limited.notes)


def test_without_tolerances_every_unit_is_the_nominal_one():
    text = PAPER_TEXT[:PAPER_TEXT.index("[envelope.tolerances]")].replace("grid = [21, 21, 3]", "grid = [3, 3, 2]")
    result = run_envelope(parse_config(_requiring(text, SPLIT)))
    assert result.corners == () and result.units.identical and result.units.count == 10000
    assert [w.value for w in result.worst_with_tolerances] == [w.value for w in result.worst]
    grid_meets = all(s.meets.all() for s in result.grids)
    assert result.units.share == (1.0 if grid_meets else 0.0)


def test_tolerance_box_helpers():
    from levtune.envelope import tolerances as tol

    corners = tol.corner_factors({"resistance": 0.05, "inductance": 0.1})
    np.testing.assert_allclose(corners["resistance"], [0.95, 0.95, 1.05, 1.05])
    np.testing.assert_allclose(corners["inductance"], [0.9, 1.1, 0.9, 1.1])
    points = Points(np.array([0.0, 1.0, 2.0]), np.full(3, np.nan), np.array([20.0, 40.0, 60.0]))
    combined, origin, variant = tol.with_factors(points, np.array([0, 2]), corners, sites_major=True)
    assert list(origin) == [0, 0, 0, 0, 2, 2, 2, 2] and list(variant) == [0, 1, 2, 3] * 2
    np.testing.assert_array_equal(combined.payload, [0, 0, 0, 0, 2, 2, 2, 2])
    _, origin, variant = tol.with_factors(points, np.array([0, 2]), corners, sites_major=False)
    assert list(origin) == [0, 2] * 4 and list(variant) == [0, 0, 1, 1, 2, 2, 3, 3]
    nominal, origin, variant = tol.with_factors(points, np.array([1]), {}, sites_major=False)
    assert len(nominal) == 1 and nominal.factors == {} and list(variant) == [0]
    values = np.array([3.0, 1.0, np.nan, 2.0, 5.0])
    unit = np.array([0, 0, 1, 2, 2])
    ok = ~np.isnan(values)
    np.testing.assert_array_equal(tol.per_unit(values, ok, unit, 4, "min"), [1.0, np.nan, 2.0, np.nan])
    np.testing.assert_array_equal(tol.per_unit(values, ok, unit, 4, "max"), [3.0, np.nan, 5.0, np.nan])
    views = [(0, np.array([4.0, 2.0]), np.array([True, True]), np.array([0, 1]), np.array([-1, -1])),
             (1, np.array([3.0, 1.0, 5.0, 6.0]), np.array([True, True, True, False]), np.array([7, 7, 8, 8]),
              np.array([0, 1, 0, 1]))]
    assert tol.worst_sites(views, "min") == [(0, 1), (1, 7)]
    assert tol.worst_sites(views, "max") == [(0, 0), (1, 7), (1, 8)]


@pytest.mark.parametrize("point", POINTS, ids=lambda p: f"{p[0]}kg-{p[1] * 1e3:.3g}mm-{p[2]}C")
def test_envelope_equals_levtune_design_of_the_written_config(paper, tmp_path, point):
    """End to end: the config with the point written into it (perturbed_config, as TOML) is its
    own nominal point, so `levtune envelope` of it (a one-point envelope there) and `levtune
    design --json` of it must give the same as-run figures, to 1e-9."""
    from levtune.envelope.point import EnvelopePoint

    payload, gap, temperature = point
    base = paper if np.isnan(gap) else paper.model_copy(update={"zero_current": None})
    moved = perturbed_config(base, EnvelopePoint(payload, None if np.isnan(gap) else gap, temperature))
    data = moved.model_dump(exclude_none=True, exclude={"envelope"})
    data["envelope"] = {"samples": 0, "grid": 1, "payload": [0.0, 0.0]}
    if not np.isnan(gap):
        data["envelope"]["gap"] = [gap, gap]
    path = tmp_path / "point.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    designed = run_cli("design", path, "--json")
    enveloped = run_cli("envelope", path, "--json")
    assert designed.returncode == 0 and enveloped.returncode == 0, designed.stderr + enveloped.stderr
    loop = json.loads(designed.stdout)["closed_loop"]
    result = json.loads(enveloped.stdout)
    assert [s["points"] for s in result["sets"]] == [1]
    for figure in ("phase_margin_deg", "gain_margin_lower_db", "gain_margin_upper_db", "delay_margin_s",
                   "disk_margin"):
        assert result["worst"][figure]["value"] == pytest.approx(loop[figure], rel=1e-9), figure
    for figure in result["worst"]:
        assert result["worst"][figure]["nominal"] == (loop[figure] if figure != "zeta" else loop["dominant"]["zeta"])
    # Ms: design's is the maximum of its 201-point grid around the peak, below the peak by up to
    # a few 1e-9 (1.1e-9 at these points); the envelope's is the peak itself
    ms = result["worst"]["peak_sensitivity"]["value"]
    assert loop["peak_sensitivity"] * (1 - 1e-13) <= ms <= loop["peak_sensitivity"] * (1 + 3e-9)
    assert result["worst"]["zeta"]["value"] == pytest.approx(loop["dominant"]["zeta"], rel=1e-9)
    assert result["worst_iso14839_zone"] == loop["iso14839_zone"]
