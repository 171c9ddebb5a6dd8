"""The batch engine (loop.batch, loop.characteristic, loop.figures, loop.polynomial): a batch of
random controllers on random plants equals the one-point analysis of each member, for every
design kind of the combination matrix; the polynomial stability verdict equals the eigenvalues'
on 10^5 loops and at the stability edge; the rule for a pole exactly on the boundary."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import slow

from levtune.config import parse_config
from levtune.loop import assembly, batch, figures_kernel
from levtune.loop import polynomial as poly
from levtune.loop.analysis import analyse
from levtune.loop.figures import analyse_batch
from levtune.pipeline.run import design
from matrix import combinations, config_text, violations

FIGURES = ("phase_margin_deg", "crossover", "gain_margin_lower_db", "gain_margin_upper_db", "delay_margin_s",
           "peak_sensitivity", "disk_margin")
ONE_PER_KIND = 14
"""Combinations of the matrix in the default run (the first of each gap controller x outer loop x
observer x DOB); the whole valid matrix runs under the slow marker."""


def _valid():
    return [c for c in combinations() if not violations(c)]


def _kinds():
    seen, out = set(), []
    for combo in _valid():
        key = (combo.gap, combo.outer, combo.observer, combo.dob)
        if key not in seen:
            seen.add(key)
            out.append(combo)
    return out


def _random_controllers(loop, rng, n, spread=0.15):
    """``loop`` with each tunable controller gain drawn as an (n,) array around its design value,
    and the members' scalar LoopParts."""
    def draws(value):
        return value * rng.uniform(1.0 - spread, 1.0 + spread, n)

    changes: dict = {}
    if loop.cascade is not None:
        g = loop.cascade
        fields = dict(k_pid=draws(g.k_pid), tn=draws(g.tn), tv=draws(g.tv), filter_n=draws(g.filter_n),
                      current_kp=draws(g.current_kp), current_tn=draws(g.current_tn))
        changes["cascade"] = replace(g, **fields)
        if g.zero_current_gain:
            zc = draws(g.zero_current_gain)
            changes["cascade"] = replace(changes["cascade"], zero_current_gain=zc)
            changes["zero_current_gain"] = zc
    if loop.pd is not None:
        changes["pd"] = tuple(draws(v) for v in loop.pd)
    if loop.gain is not None:
        changes["gain"] = tuple(draws(v) for v in loop.gain)
    if loop.ke is not None:
        changes["ke"] = draws(loop.ke)
    stacked = replace(loop, **changes)

    def member(i):
        def pick(value):
            if isinstance(value, tuple):
                return tuple(pick(v) for v in value)
            return float(value[i]) if np.ndim(value) else value
        one = {k: pick(v) for k, v in changes.items() if k != "cascade"}
        if "cascade" in changes:
            g = changes["cascade"]
            one["cascade"] = replace(g, **{f: pick(getattr(g, f)) for f in g.__dataclass_fields__})
        return replace(loop, **one)

    return stacked, member


def _random_plants(loop, rng, n, spread=0.07):
    f = rng.uniform(1.0 - spread, 1.0 + spread, (5, n))
    return batch.PlantBatch(loop.mass * f[0], loop.k_i * f[1], loop.k_x * f[2], loop.inductance * f[3],
                            loop.resistance * f[4])


def _check_members(loop, seed, n=4):
    rng = np.random.default_rng(seed)
    controllers, member = _random_controllers(loop, rng, n)
    plants = _random_plants(loop, rng, n)
    figures = analyse_batch(batch.loop_polynomials(controllers, plants))
    compared = 0
    for i in range(n):
        one = analyse(assembly.as_run_model(batch.with_plant(member(i), plants.take(i))))
        assert bool(figures.stable[i]) == one.stable
        if not one.stable:
            continue
        compared += 1
        for name in FIGURES:
            expected, got = getattr(one, name), getattr(figures, name)[i]
            if np.isfinite(expected):
                assert got == pytest.approx(expected, rel=1e-9), (name, i)
            else:
                assert got == expected or (np.isnan(got) and np.isnan(expected)), (name, i)
        assert figures.zeta[i] == pytest.approx(one.dominant.zeta, rel=1e-9, abs=1e-12)
    return compared


def _loop(combo):
    return design(parse_config(config_text(combo)), reference_models=False).loop_parts


@pytest.mark.parametrize("combo", _kinds()[:ONE_PER_KIND], ids=lambda c: c.id)
def test_batch_of_random_controllers_and_plants_equals_each_member(combo):
    """Every figure of the batch equals analyse() of the member's own model (c) to 1e-9."""
    assert _check_members(_loop(combo), seed=sum(map(ord, combo.id))) >= 1


@pytest.mark.slow
@pytest.mark.parametrize("combo", _valid(), ids=lambda c: c.id)
def test_batch_equals_each_member_over_the_whole_matrix(combo):
    _check_members(_loop(combo), seed=7, n=3)


LOCATIONS = ("crossover", "peak_sensitivity_freq", "disk_margin_freq")
"""Where a figure lies: a peak is flat to second order, so its location is defined to about
sqrt(eps) (tests/golden_outputs.py compares peak locations at 1e-6, as here)."""


@pytest.mark.skipif(not figures_kernel.available(), reason="no C compiler here: the numpy path runs alone")
@pytest.mark.parametrize("combo", slow.split(_kinds(), _kinds()[:8]), ids=lambda c: c.id)
def test_the_compiled_figures_equal_the_numpy_path(combo):
    """figures.c computes every figure of the numpy path (figures._figures): values to 1e-9,
    locations to 1e-6, on 200 random controllers x plants of each kind of loop."""
    loop = _loop(combo)
    rng = np.random.default_rng(sum(map(ord, combo.id)))
    controllers, _ = _random_controllers(loop, rng, 200)
    loops = batch.loop_polynomials(controllers, _random_plants(loop, rng, 200))
    compiled = analyse_batch(loops, damping=False, compiled=True)
    numpy_path = analyse_batch(loops, damping=False, compiled=False)
    assert compiled.stable.sum() >= 20
    for name in (*FIGURES, *LOCATIONS, "gain_lower", "gain_upper", "disk_gain_margin_db"):
        got, expected = getattr(compiled, name), getattr(numpy_path, name)
        np.testing.assert_allclose(got, expected, rtol=1e-6 if name in LOCATIONS else 1e-9, atol=0, err_msg=name)
    assert list(compiled.zone) == list(numpy_path.zone)


def test_without_a_compiler_the_numpy_path_computes_the_figures(paper_loop, monkeypatch):
    """LEVTUNE_NO_KERNEL (or no C compiler): figures.analyse_batch runs its numpy path."""
    monkeypatch.setenv("LEVTUNE_NO_KERNEL", "1")
    figures_kernel._library.cache_clear()
    try:
        assert not figures_kernel.available()
        loops = batch.loop_polynomials(paper_loop, _random_plants(paper_loop, np.random.default_rng(2), 5))
        assert np.isfinite(analyse_batch(loops).phase_margin_deg).all()
    finally:
        monkeypatch.delenv("LEVTUNE_NO_KERNEL")
        figures_kernel._library.cache_clear()


def test_controllers_times_plants_broadcast(paper_loop):
    """Controllers (C, 1) against plants (1, P) give the (C, P) table of every pair."""
    rng = np.random.default_rng(5)
    controllers, member = _random_controllers(paper_loop, rng, 3)
    controllers = replace(controllers, cascade=replace(
        controllers.cascade, **{f: np.asarray(getattr(controllers.cascade, f))[:, None]
                                for f in ("k_pid", "tn", "tv", "filter_n", "current_kp", "current_tn",
                                          "zero_current_gain")}),
        zero_current_gain=np.asarray(controllers.zero_current_gain)[:, None])
    plants = _random_plants(paper_loop, rng, 4)
    grid = batch.loop_polynomials(controllers, batch.PlantBatch(*(np.asarray(v)[None, :] for v in (
        plants.mass, plants.k_i, plants.k_x, plants.inductance, plants.resistance))))
    assert grid.batch_shape == (3, 4)
    for i in range(3):
        for j in range(4):
            pair = batch.loop_polynomials(member(i), plants.take(j))
            np.testing.assert_allclose(grid.closed[:, i, j], pair.closed, rtol=1e-12, atol=1e-15)


@pytest.fixture(scope="module")
def paper_loop():
    from conftest import CONFIGS

    return design(parse_config((CONFIGS / "rickwaertz2021.toml").read_text(encoding="utf-8")),
                  reference_models=False).loop_parts


def _closed_loop_matrices(loop, plants):
    """Model (c)'s closed-loop state matrices of every member (the engine's, for its poles)."""
    return batch.loop_polynomials(loop, plants).closed_matrix


@pytest.mark.parametrize("n", slow.split([20_000, 100_000], [20_000]))
def test_verdict_equals_eigenvalues_on_random_loops(paper_loop, n):
    """n random controllers on random plants of the paper cascade (10^5 in the slow run), gains
    spread so that about half are unstable: the polynomial verdict equals all |z| < 1 of the
    closed-loop matrix."""
    rng = np.random.default_rng(11)
    controllers, _ = _random_controllers(paper_loop, rng, n, spread=0.9)
    plants = _random_plants(paper_loop, rng, n, spread=0.3)
    verdict = batch.verdicts(controllers, plants)
    radius = np.abs(np.linalg.eigvals(_closed_loop_matrices(controllers, plants))).max(axis=-1)
    assert 0.2 < verdict.mean() < 0.8
    np.testing.assert_array_equal(verdict, radius < 1.0)


def test_verdict_at_the_stability_edge(paper_loop):
    """Scaling K_PID scales the paper cascade's loop gain: at 1 -/+ 1e-6 times each member's
    upper gain margin its poles lie within about 1e-6 of the unit circle, inside and outside.
    The verdict and the eigenvalues agree on both sides, for 2000 loops."""
    rng = np.random.default_rng(12)
    n = 2000
    controllers, _ = _random_controllers(paper_loop, rng, n, spread=0.3)
    plants = _random_plants(paper_loop, rng, n)
    figures = analyse_batch(batch.loop_polynomials(controllers, plants), damping=False)
    ok = figures.stable & np.isfinite(figures.gain_upper)
    assert ok.sum() > 1000
    g = controllers.cascade
    for side, expected in ((1.0 - 1e-6, True), (1.0 + 1e-6, False)):
        edge = replace(controllers, cascade=replace(g, k_pid=g.k_pid * figures.gain_upper * side))
        verdict = batch.verdicts(edge, plants)[ok]
        radius = np.abs(np.linalg.eigvals(_closed_loop_matrices(edge, plants))).max(axis=-1)[ok]
        assert np.all(np.abs(radius - 1.0) < 1e-4)
        np.testing.assert_array_equal(verdict, radius < 1.0)
        assert np.all(verdict == expected)


def test_random_polynomials_near_the_unit_circle():
    """2 x 10^5 random real polynomials of degree 10 in w = z - 1, a tenth of their roots at
    |z| = 1 -/+ 1e-6, their angles up to 0.9 pi (``polynomial.schur_stable``: roots within 1e-6
    of the circle clustered near z = -1 are beyond the bilinear image's precision; a loop sampled
    fast clusters its poles near z = 1): the Schur verdict equals the roots'."""
    rng = np.random.default_rng(1)
    n, degree = 200_000, 10
    radius = rng.uniform(0.0, 1.0, (n, degree // 2)) ** 0.3
    radius = np.where(rng.random((n, degree // 2)) < 0.1, rng.choice([1 - 1e-6, 1 + 1e-6], (n, degree // 2)), radius)
    angle = rng.uniform(0.0, 0.9 * np.pi, (n, degree // 2))
    z = np.concatenate([radius * np.exp(1j * angle), radius * np.exp(-1j * angle)], axis=1)
    truth = np.all(np.abs(z) < 1.0, axis=1)
    assert 0.1 < truth.mean() < 0.9
    np.testing.assert_array_equal(poly.schur_stable(poly.from_roots(z - 1.0), 1e-3), truth)


@pytest.mark.parametrize("roots, sampled", [
    ([0.0, -0.5], True),          # z = 1: an exact integrator closed in no loop
    ([-2.0, -0.5], True),         # z = -1
    ([-1.0 + 1.0j, -1.0 - 1.0j, -0.5], True),  # z = +-j
    ([0.0, -3.0], False),         # s = 0
    ([2j, -2j, -1.0], False),     # s = +-2j
])
def test_a_root_exactly_on_the_boundary_is_not_stable(roots, sampled):
    """The rule for exactly marginal loops: a root on the unit circle (or the imaginary axis), with
    coefficients that carry it exactly, is not stable, as for the eigenvalue verdict (|z| < 1
    strictly); slightly inside, it is."""
    c = poly.from_roots(np.array(roots)[None, :])
    assert not poly.schur_stable(c, 1e-3 if sampled else 0.0)[0]
    inside = poly.from_roots((np.array(roots) * 0.999 - (0.001 if not sampled else 0.0))[None, :])
    if sampled:
        inside = poly.from_roots((np.array(roots) + 1.0) * 0.999 - 1.0)[:, None]
    assert poly.schur_stable(inside, 1e-3 if sampled else 0.0)[0]


def test_transfer_functions_equal_a_direct_solve():
    rng = np.random.default_rng(4)
    A, B = rng.normal(size=(30, 5, 5)), rng.normal(size=(30, 5, 2))
    C, D = rng.normal(size=(30, 3, 5)), rng.normal(size=(30, 3, 2))
    den, num = poly.transfer(A, B, C, D)
    p = 0.3 + 0.7j
    direct = C @ np.linalg.solve(p * np.eye(5) - A, B) + D
    np.testing.assert_allclose(poly.evaluate(num, p) / poly.evaluate(den, p)[..., None, None], direct, rtol=1e-10)
