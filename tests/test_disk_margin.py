"""The symmetric disk margin (loop.disk_margin; Seiler, Packard and Gahinet 2020, skew 0):
python-control's ``disk_margins`` on the bundled configs' loops and the same grid, closed forms
and vendor-documented values, what the disk guarantees (classic margins, complex gains), the
envelope's batch against the one-point analysis, and ``levtune check``'s min_disk_margin."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
import slow
from conftest import CONFIGS, PAPER_CONFIG, run_cli, without_envelope

import levtune
from levtune.loop import assembly
from levtune.loop.disk_margin import (
    balanced_sensitivity,
    disk_gain_factors,
    disk_gain_margin_db,
    disk_margin,
    disk_margin_grid,
    disk_phase_margin_deg,
)
from levtune.loop.frequency import loop_frequency_grid

BUNDLED = sorted(CONFIGS.glob("*.toml"))
MODELS = {"as-run": ("closed_loop", assembly.as_run_model),
          "continuous": ("closed_loop_continuous", assembly.continuous_model)}


@pytest.fixture(scope="module", params=slow.configs(BUNDLED))
def bundled(request):
    return levtune.design(request.param)


# ---------------------------------------------------------------------------------------------
# Formulas, closed forms and published values


def test_gain_and_phase_of_a_disk_are_the_documented_ones():
    # MATLAB Robust Control Toolbox, dm2gm / gm2dm examples: alpha = 0.5 -> gain factor 1.6667,
    # phase 28.0725 deg; +-6 dB of gain <-> alpha = 0.6646 (and +-37 deg)
    lower, upper = disk_gain_factors(0.5)
    assert upper == pytest.approx(5 / 3, rel=1e-12) and lower == pytest.approx(0.6, rel=1e-12)
    assert disk_phase_margin_deg(0.5) == pytest.approx(28.0725, abs=1e-4)
    assert disk_gain_margin_db(0.6646) == pytest.approx(6.0, abs=1e-3)
    assert disk_phase_margin_deg(0.6646) == pytest.approx(37.0, abs=0.5)
    # alpha = 2 reaches an infinite gain margin and 90 deg; beyond, the phase goes on towards 180
    assert disk_gain_margin_db(2.0) == np.inf and disk_phase_margin_deg(2.0) == pytest.approx(90.0)
    assert disk_gain_margin_db(3.0) == np.inf and disk_phase_margin_deg(3.0) == pytest.approx(
        math.degrees(2 * math.atan(1.5)))
    # vectorised, NaN stays NaN
    alpha = np.array([[0.1, np.nan], [1.0, 0.0]])
    db, deg = disk_gain_margin_db(alpha), disk_phase_margin_deg(alpha)
    assert db.shape == deg.shape == (2, 2) and np.isnan(db[0, 1]) and np.isnan(deg[0, 1])
    assert db[1, 1] == 0.0 and db[1, 0] == pytest.approx(20 * math.log10(3.0))


@pytest.mark.parametrize("k", [0.1, 0.5, 2.0, 10.0, 100.0])
def test_integrator_with_lag_has_its_closed_form(k):
    # L = k/(s(s + 1)): |(1 - L)/(1 + L)|^2 = 1 + 4 k w^2/((w^2 - k)^2 + w^2), largest at w^2 = k:
    # alpha = 2/sqrt(1 + 4k) at w = sqrt(k), by hand
    figures = levtune.analyse(control.tf([k], [1.0, 1.0, 0.0]))
    assert figures.disk_margin == pytest.approx(2 / math.sqrt(1 + 4 * k), rel=1e-12)
    assert figures.disk_margin_frequency == pytest.approx(math.sqrt(k), rel=1e-6)
    # the classic margins are at least the disk's: GM infinite, PM = 90 deg - atan(w_c)
    assert figures.phase_margin_deg >= figures.disk_phase_margin_deg
    assert figures.gain_margin_upper_db == np.inf


def test_third_order_loop_has_the_documented_disk_gain_margin():
    # MATLAB Robust Control Toolbox, diskmargin example: L = 25/(s^3 + 10 s^2 + 10 s + 10),
    # balanced (sigma = 0) DiskMargin.GainMargin = [0.6273, 1.5942]
    figures = levtune.analyse(control.tf([25.0], [1.0, 10.0, 10.0, 10.0]))
    lower, upper = disk_gain_factors(figures.disk_margin)
    assert lower == pytest.approx(0.6273, abs=5e-5) and upper == pytest.approx(1.5942, abs=5e-5)


@pytest.mark.parametrize("k", [0.2, 0.5, 0.9])
def test_sampled_gain_with_one_delay_is_worst_at_nyquist(k):
    # L = k/z: |(1 - L)/(1 + L)| is largest at z = -1, (1 + k)/(1 - k): alpha = 2 (1 - k)/(1 + k).
    # The critical point lies on the negative real axis, so the disk's gain margin is exactly
    # the classic upper one, 1/k (the closed loop z + k = 0 is unstable from gain 1/k on).
    figures = levtune.analyse(control.tf([k], [1.0, 0.0], 1e-3))
    assert figures.disk_margin == pytest.approx(2 * (1 - k) / (1 + k), rel=1e-12)
    assert figures.disk_margin_frequency == pytest.approx(math.pi / 1e-3, rel=1e-8)
    assert figures.disk_gain_margin_db == pytest.approx(-20 * math.log10(k), rel=1e-10)
    assert figures.gain_margin_upper_db == pytest.approx(figures.disk_gain_margin_db, rel=1e-9)


def test_the_worst_point_may_be_dc():
    # L = -0.5/(s + 1) (closed loop s + 0.5): |(1 - L)/(1 + L)| falls from 3 at w = 0, so alpha =
    # 2/3 there; the grid's low end alone would give slightly more
    figures = levtune.analyse(control.tf([-0.5], [1.0, 1.0]))
    assert figures.stable
    assert figures.disk_margin == pytest.approx(2 / 3, rel=1e-12) and figures.disk_margin_frequency == 0.0


def test_grid_function_takes_stacks_and_skips_nan():
    omega = np.geomspace(0.01, 100.0, 500)
    s = 1j * omega
    loops = np.stack([k / (s * (s + 1)) for k in (0.5, 2.0, 8.0)]).reshape(3, 1, -1)
    loops = np.concatenate([loops, 2 * loops], axis=1)  # (3, 2, F)
    alpha, index = disk_margin_grid(loops)
    assert alpha.shape == index.shape == (3, 2)
    for i in range(3):
        for j in range(2):
            value = balanced_sensitivity(loops[i, j])
            assert alpha[i, j] == 1 / value.max() and index[i, j] == np.argmax(value)
    holes = loops.copy()
    holes[0, 0, index[0, 0]] = np.nan
    assert disk_margin_grid(holes)[0][0, 0] > alpha[0, 0]  # the NaN point is skipped
    assert np.isnan(disk_margin_grid(np.full((2, 5), np.nan))[0]).all()
    # the refinement: each loop at its own frequency, never worse than its grid point
    gains = np.array([0.5, 2.0, 8.0])
    refined, w = disk_margin(lambda x: gains / ((1j * x) * (1j * x + 1)), omega, loops[:, 0, :])
    np.testing.assert_allclose(refined, 2 / np.sqrt(1 + 4 * gains), rtol=1e-12)
    np.testing.assert_allclose(w, np.sqrt(gains), rtol=1e-6)
    assert np.all(refined <= alpha[:, 0])


def test_balanced_sensitivity_limits():
    assert balanced_sensitivity(np.inf) == 0.5 and balanced_sensitivity(complex(np.inf, 1.0)) == 0.5
    assert balanced_sensitivity(-1.0) == np.inf and balanced_sensitivity(1.0) == 0.0
    L = np.array([0.3 + 2j, -4 - 1j])
    np.testing.assert_allclose(balanced_sensitivity(L), np.abs(1 / (1 + L) - 0.5), rtol=1e-14)


# ---------------------------------------------------------------------------------------------
# python-control on the bundled configs' loops


@pytest.mark.parametrize("model", list(MODELS))
def test_bundled_loops_match_control_disk_margins_on_the_same_grid(bundled, model):
    """levtune's grid figure and python-control 0.10.2's disk_margins(L, omega, skew=0) on the
    loop levtune analyses (levtune.loop_gain: the pipeline's assembly as a python-control
    StateSpace, its frequency response python-control's own), on analyse()'s grid: alpha, DGM
    and DPM to 1e-6 relative. The reported (refined) alpha is the dense-grid minimum."""
    field, build = MODELS[model]
    analysis = getattr(bundled, field)
    loop = build(bundled.loop_parts)
    omega = loop_frequency_grid(loop, loop.closed_poles(np.array([1.0]))[0])
    alpha, _ = disk_margin_grid(loop.loop_gain(omega))
    theirs = levtune.loop_gain(bundled, model)
    dm, dgm, dpm = control.disk_margins(theirs, omega, skew=0.0)
    assert float(alpha) == pytest.approx(dm, rel=1e-6)
    assert float(disk_gain_margin_db(alpha)) == pytest.approx(dgm, rel=1e-6)
    assert float(disk_phase_margin_deg(alpha)) == pytest.approx(dpm, rel=1e-6)
    # refined between grid points: below the grid's value, equal to a dense grid's there
    w = analysis.disk_margin_freq
    assert w > 0 and analysis.disk_margin <= alpha * (1 + 1e-12)
    dense, _, _ = control.disk_margins(theirs, np.geomspace(w / 1.001, w * 1.001, 4001), skew=0.0)
    assert analysis.disk_margin == pytest.approx(dense, rel=1e-8)
    assert analysis.disk_margin <= dense * (1 + 1e-9)


@pytest.mark.parametrize("name", ["paper", "heavier-kc3", "error-derivative", "slow-sampling"])
def test_as_run_disk_margin_matches_an_independent_control_model(name):
    """The paper cascade's as-run loop built from python-control pieces alone
    (test_cross_check_control: the lifted inner loop, control.c2d of the PID, the delay), its
    disk_margins on a dense grid near the peak, against levtune's figure."""
    from conftest import config_variant
    from test_cross_check_control import VARIANTS, _control_loop_gain_as_run

    from levtune.pipeline.run import design

    d = design(config_variant(**{**VARIANTS[name], "zero_current": None}))
    theirs = _control_loop_gain_as_run(d.gains)
    a = d.closed_loop
    w = np.geomspace(a.disk_margin_freq / 1.01, a.disk_margin_freq * 1.01, 20001)
    dm, dgm, dpm = control.disk_margins(theirs, w, skew=0.0)
    assert a.disk_margin == pytest.approx(dm, rel=1e-6)
    assert a.disk_gain_margin_db == pytest.approx(dgm, rel=1e-6)
    assert a.disk_phase_margin_deg == pytest.approx(dpm, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# What the disk guarantees


def _loops(d):
    return [a for a in (d.closed_loop_paper, d.closed_loop_continuous, d.closed_loop, d.current_loop_analysis)
            if a is not None]


def test_disk_margin_bounds_and_implies_the_classic_margins(bundled):
    """|S| - 1/2 <= |S - 1/2| <= |S| + 1/2 at every frequency, so 2/(2 Ms + 1) <= alpha <=
    2/(2 Ms - 1); and the disk holds pure gain and pure phase changes, so both classic gain
    margins are at least the disk gain margin and the phase margin at least the disk phase
    margin (models (a)-(c) and the current loop). (A bound such as alpha <= 2 (1 - 1/Ms) does
    not hold in general: L = 0.1/(s(s + 1)) has Ms near 1 and alpha = 1.69.)"""
    for a in _loops(bundled):
        ms, alpha = a.peak_sensitivity, a.disk_margin
        assert 2 / (2 * ms + 1) * (1 - 1e-9) <= alpha <= 2 / (2 * ms - 1) * (1 + 1e-9), a.model
        tol = 1e-9 * a.disk_gain_margin_db
        assert a.gain_margin_lower_db >= a.disk_gain_margin_db - tol, a.model
        assert a.gain_margin_upper_db >= a.disk_gain_margin_db - tol, a.model
        assert abs(a.phase_margin_deg) >= a.disk_phase_margin_deg * (1 - 1e-9), a.model
        lower, upper = disk_gain_factors(alpha)
        k_lo, k_hi = a.gain_interval
        assert k_lo <= lower * (1 + 1e-9) and k_hi >= upper * (1 - 1e-9), a.model


def _closed_poles(sys, f):
    """Closed-loop poles of u = -f L y for a complex gain f (A - f/(1 + f D) B C)."""
    A, B, C, D = sys.A, sys.B, sys.C, sys.D[0, 0]
    return np.linalg.eigvals(A - f / (1 + f * D) * (B @ C))


@pytest.mark.parametrize("model", list(MODELS))
def test_every_gain_in_the_disk_is_stable_and_its_edge_is_not(bundled, model):
    """The loop as a complex gain f on L: stable for f on the boundary of the disk D(0.999
    alpha, 0), f = (1 + a delta/2)/(1 - a delta/2), |delta| = 1 (Seiler et al. 2020); and the f
    that puts 1 + f L(jw) = 0 at the worst frequency lies on the boundary of D(alpha, 0) and
    puts a closed-loop pole on the stability boundary there."""
    field, _ = MODELS[model]
    a = getattr(bundled, field)
    sys = levtune.loop_gain(bundled, model)
    sampled = bool(sys.dt)

    def margin(poles):  # distance beyond the stability boundary (< 0: stable)
        return np.max(np.abs(poles)) - 1 if sampled else np.max(poles.real)

    for delta in np.exp(1j * np.linspace(0, 2 * np.pi, 73)):
        f = (1 + 0.999 * a.disk_margin * delta / 2) / (1 - 0.999 * a.disk_margin * delta / 2)
        assert margin(_closed_poles(sys, f)) < 0, delta
    w = a.disk_margin_freq
    point = np.exp(1j * w * sys.dt) if sampled else 1j * w
    L = complex(np.squeeze(sys(point)))
    f = -1 / L
    delta = 2 * (f - 1) / (a.disk_margin * (f + 1))
    assert abs(delta) == pytest.approx(1.0, rel=1e-6)
    poles = _closed_poles(sys, f)
    nearest = poles[np.argmin(np.abs(poles - point))]
    assert abs(nearest - point) < 1e-6 * max(1.0, abs(point))


# ---------------------------------------------------------------------------------------------
# The envelope's batch against the one-point analysis


ENVELOPE = "\n[envelope]\npayload = [-0.1, 0.3]\ngrid = 3\n"
"""A payload axis for any bundled config (in place of its own [envelope], where it has one)."""


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
def test_batch_disk_margin_equals_the_design_analysis(path):
    """Every design kind: the envelope's batch (envelope.run.analyse_set) at three
    payloads gives the disk margin that analyse() gives the as-run model of the same operating
    point (found again from the physics, as the envelope does) and the nominal controller, to
    1e-9."""
    from dataclasses import replace

    from levtune.config import Requirements
    from levtune.loop.analysis import analyse
    from levtune.envelope.point import perturbed_config
    from levtune.envelope.points import Points
    from levtune.envelope.run import analyse_set
    from levtune.pipeline.run import design
    from levtune.plant.operating_point import operating_point

    from levtune.config import parse_config

    config = parse_config(without_envelope(path.read_text(encoding="utf-8")) + ENVELOPE)
    nominal = design(config, reference_models=False)
    payload = np.array([0.0, 0.1, -0.05])
    points = Points(payload, np.full(3, np.nan), np.full(3, np.nan), zero_current=True)
    result = analyse_set(config, nominal.loop_parts, "test", "test", (), points, None, Requirements())
    f = result.figures
    assert f is not None and result.stable.all()
    for i in range(3):
        op = operating_point(perturbed_config(config, points.point(i)))
        plant = dict(mass=op.mass, k_i=op.k_i, k_x=op.k_x, inductance=op.inductance, resistance=op.resistance)
        loop = nominal.loop_parts
        loop = replace(loop, **plant, cascade=replace(loop.cascade, **plant) if loop.cascade is not None else None)
        a = analyse(assembly.as_run_model(loop))
        for name in ("disk_margin", "disk_gain_margin_db", "disk_phase_margin_deg"):
            assert getattr(f, name)[i] == pytest.approx(getattr(a, name), rel=1e-9), (i, name)
        assert f.disk_margin_freq[i] == pytest.approx(a.disk_margin_freq, rel=1e-5)


# ---------------------------------------------------------------------------------------------
# Reports and the Python API


def test_design_json_reports_the_disk_margin_where_the_loop_is_broken(bundled):
    from levtune import report

    out = json.loads(json.dumps(report.design_json(bundled)))
    broken_at = levtune.loop_gain(bundled).output_labels[0]  # the assembly's command signal
    for key, a in (("closed_loop", bundled.closed_loop), ("closed_loop_continuous", bundled.closed_loop_continuous),
                   ("closed_loop_paper", bundled.closed_loop_paper)):
        loop = out[key]
        assert loop["loop_broken_at"] == broken_at
        assert loop["disk_margin"] == a.disk_margin and loop["disk_margin_freq"] == a.disk_margin_freq
        assert loop["disk_gain_margin_db"] == a.disk_gain_margin_db
        assert loop["disk_phase_margin_deg"] == a.disk_phase_margin_deg


def test_api_analyse_gives_the_design_figures(bundled):
    figures = levtune.analyse(levtune.loop_gain(bundled))
    a = bundled.closed_loop
    assert figures.disk_margin == pytest.approx(a.disk_margin, rel=1e-9)
    assert figures.disk_gain_margin_db == pytest.approx(a.disk_gain_margin_db, rel=1e-9)
    assert figures.disk_phase_margin_deg == pytest.approx(a.disk_phase_margin_deg, rel=1e-9)
    assert figures.disk_margin_frequency == pytest.approx(a.disk_margin_freq, rel=1e-5)


def test_an_unstable_loop_has_no_disk_margin():
    figures = levtune.analyse(control.tf([2.0], [1.0, 0.0], 1e-3))  # z + 2 = 0
    assert not figures.stable
    assert math.isnan(figures.disk_margin) and math.isnan(figures.disk_gain_margin_db)
    assert math.isnan(figures.disk_phase_margin_deg) and math.isnan(figures.disk_margin_frequency)


# ---------------------------------------------------------------------------------------------
# levtune check: min_disk_margin


def _with_requirements(body: str) -> str:
    text = PAPER_CONFIG.read_text(encoding="utf-8").split("\n[requirements]")[0] + "\n"
    return text + '\n[requirements]\nmin_phase_margin = "20 deg"\nmax_iso14839_zone = "B"\n' + body


@pytest.mark.parametrize("required, passes", [(0.3, True), (0.354, True), (0.356, False), (0.4, False)])
def test_check_judges_min_disk_margin_as_run(tmp_path, paper_design, required, passes):
    from levtune.commands import check

    text = _with_requirements(f"min_disk_margin = {required}\n")
    path = tmp_path / "c.toml"
    path.write_text(text, encoding="utf-8")
    report = check.check_file(str(path))
    r = {x.key: x for x in report.results}["requirements.min_disk_margin"]
    assert r.measured == pytest.approx(paper_design.closed_loop.disk_margin, rel=1e-12)
    assert r.passed is passes and r.required == required and not r.default
    assert r.line == next(i for i, row in enumerate(text.splitlines(), 1) if row.startswith("min_disk_margin"))
    assert r.message.startswith("disk margin α 0.355 as run (±3.12 dB with ±20.1° at once), required ≥ ")
    result = run_cli("check", path)
    assert result.returncode == (0 if passes else 1), result.stdout
    if not passes:
        assert f"{path}:{r.line}: requirements.min_disk_margin: disk margin α 0.355 as run" in result.stdout


@pytest.mark.parametrize("value, words", [
    ("-0.1", "greater than or equal to 0"),
    ('"big"', "valid number"),
    ("true", "a boolean, expected a number"),
    ("nan", "finite number"),
    ("[0.3]", "valid number"),
])
def test_bad_min_disk_margin_is_a_config_error(tmp_path, value, words):
    path = tmp_path / "bad.toml"
    path.write_text(_with_requirements(f"min_disk_margin = {value}\n"), encoding="utf-8")
    result = run_cli("check", path)
    assert result.returncode == 2, result.stdout
    assert "requirements.min_disk_margin" in result.stdout and words in result.stdout, result.stdout
    assert "Traceback" not in result.stdout + result.stderr
    design = run_cli("design", path)
    assert design.returncode == 2 and "requirements.min_disk_margin" in design.stderr, design.stderr


def test_check_judges_min_disk_margin_at_the_envelopes_worst_point(tmp_path):
    from test_envelope_cli import SMALL

    text = SMALL.replace('max_iso14839_zone = "B"', 'max_iso14839_zone = "B"\nmin_disk_margin = 0.3', 1)
    assert "min_disk_margin = 0.3" in text
    path = tmp_path / "env.toml"
    path.write_text(text, encoding="utf-8")
    report = json.loads(run_cli("check", path, "--format", "json").stdout)[0]
    found = [r for r in report["results"] if r["key"] == "requirements.min_disk_margin"]
    nominal, worst = found  # as run at the nominal point, then over the envelope
    assert nominal["status"] == "pass" and nominal["measured"] == pytest.approx(0.3548, abs=1e-4)
    assert worst["status"] == "fail" and worst["name"] == "disk margin α over the envelope"
    assert worst["measured"] == pytest.approx(0.2823, abs=1e-4)  # with R and L +5 % (0.2919 with nominal parts)
    assert worst["message"] == ("disk margin α 0.282 at payload 0 kg, gap 0.8 mm, 60 °C, resistance +5 %, "
                                "inductance +5 % (worst of 75 envelope points and 300 tolerance corners, with part "
                                "tolerances; over the grid with nominal parts 0.292; nominal 0.355), required ≥ 0.3")
