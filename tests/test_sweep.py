"""K_c sweep of corrected paper 000 Eq. (40): closed-form roots, table columns and boundaries.

Oracles: numpy.roots (companion-matrix eigenvalues) for the roots, python-control (tf.poles, damp)
as the independent implementation on a few rows, and brute-force scans for the boundaries.
"""

from itertools import permutations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numeric import assert_same_roots

from levtune.plant.hybrid import HybridCircuit, hybrid_k_i, hybrid_k_x
from levtune.synthesis.kc_sweep import (
    KcSweep,
    eq40_discriminant,
    eq40_stability_limit_retuned,
    kc_real_pair,
    sweep_eq40,
)
from levtune.synthesis.roots import bisect_boundary, cubic_discriminant, cubic_roots, quadratic_roots
from levtune.synthesis.oscillator_pid import eq40_polynomials, eq40_stability_limit, oscillator_pid, pid_gain

pytestmark = pytest.mark.numeric

PAPER = HybridCircuit(remanence=0.87, relative_permeability=1.04, thickness=1e-3,
                      pole_area=4e-4, turns=140)
MASS, GAP, RATIO, KC_DESIGN = 5.3, 1.1e-3, 9.0, 3.5
K_I = float(hybrid_k_i(PAPER, 0.0, GAP))
K_X = float(hybrid_k_x(PAPER, 0.0, GAP))
DESIGN = oscillator_pid(MASS, K_I, K_X, KC_DESIGN, RATIO)
HELD = dict(tv_held=float(DESIGN.tv), tn_held=float(DESIGN.tn))
RNG_SEED = 20260213


def _best_match(ours, ref):
    """Reorder ref (..., n) to the permutation closest to ours, row by row."""
    perms = np.array(list(permutations(range(ours.shape[-1]))))
    cand = ref[..., perms]  # (..., n!, n)
    err = np.max(np.abs(cand - ours[..., None, :]), axis=-1)
    best = np.argmin(err, axis=-1)
    return np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]


def _rel_err(ours, ref):
    """Per-root relative error max_k |ours_k - ref_k| / |ref_k| after matching the roots."""
    ref = _best_match(ours, ref)
    return np.max(np.abs(ours - ref) / np.abs(ref), axis=-1)


def _numpy_roots(coeffs):
    return np.array([np.roots(row) for row in coeffs.reshape(-1, coeffs.shape[-1])])


def _eq40_den(kc, *, mass=MASS, k_x=K_X, tv=DESIGN.tv, tn=DESIGN.tn):
    return eq40_polynomials(mass, K_I, k_x, pid_gain(K_I, k_x, np.asarray(kc) * k_x), tn, tv)


# ------------------------------------------------------------------------------------ roots


def test_plant_constants_match_brief():
    assert K_I == pytest.approx(11.02, abs=0.01)
    assert K_X == pytest.approx(-50848, abs=1)
    assert DESIGN.tv == pytest.approx(0.010, rel=1e-3)  # paper Sec. 4.1: T_V = 10 ms, T_N = 90 ms


def test_cubic_roots_match_numpy_roots_on_random_eq40_coefficients():
    """Random plants, timings and K_c (held timing, K_c from -5 to 100): 1e-9 per-root relative."""
    rng = np.random.default_rng(RNG_SEED)
    n = 3000
    mass = 10 ** rng.uniform(-1, 2, n)
    k_x = -(10 ** rng.uniform(2, 6, n))
    tv = 10 ** rng.uniform(-4, -1, n)
    tn = rng.uniform(1, 20, n) * tv
    kc = rng.uniform(-5, 100, n)
    _, den = _eq40_den(kc, mass=mass, k_x=k_x, tv=tv, tn=tn)
    ours = cubic_roots(den[:, 0], den[:, 1], den[:, 2], den[:, 3])
    assert ours.shape == (n, 3)
    assert np.max(_rel_err(ours, _numpy_roots(den))) < 1e-9


def test_cubic_roots_generic_and_broadcast():
    rng = np.random.default_rng(RNG_SEED + 1)
    a = rng.normal(size=(40, 50, 4))
    ours = cubic_roots(a[..., 0], a[..., 1], a[..., 2], a[..., 3])
    assert ours.shape == (40, 50, 3)
    ref = _numpy_roots(a).reshape(40, 50, 3)
    scale = np.max(np.abs(ref), axis=-1)
    assert np.max(np.max(np.abs(ours - _best_match(ours, ref)), axis=-1) / scale) < 1e-9
    # scalar coefficients broadcast against an array: (s + 1)(s + 2)(s - k)
    k = np.array([3.0, 4.0])
    r = cubic_roots(1.0, 3.0 - k, 2.0 - 3.0 * k, -2.0 * k)
    assert r.shape == (2, 3)
    np.testing.assert_allclose(np.sort(r.real, axis=-1), [[-2, -1, 3], [-2, -1, 4]], rtol=1e-12)


def test_cubic_roots_layout_real_root_first_then_pair():
    # (s + 2)(s^2 + 2 s + 5): pair -1 +- 2j; (s - 1)(s - 2)(s - 3): three real
    r = cubic_roots([1.0, 1.0], [4.0, -6.0], [9.0, 11.0], [10.0, -6.0])
    np.testing.assert_allclose(r[0], [-2, -1 + 2j, -1 - 2j], atol=1e-12)
    assert np.all(r[1].imag == 0.0)
    assert r[1, 1].real > r[1, 2].real  # deflated real pair: larger first
    np.testing.assert_allclose(np.sort(r[1].real), [1, 2, 3], rtol=1e-12)
    assert np.all(np.isnan(cubic_roots(1.0, np.nan, 1.0, 1.0)))


@settings(max_examples=300, deadline=None)
@given(kc=st.floats(-5.0, 200.0, allow_nan=False),
       log_m=st.floats(-1.0, 2.0), log_kx=st.floats(2.0, 6.0), log_tv=st.floats(-4.0, -1.0),
       ratio=st.floats(0.5, 30.0))
def test_cubic_roots_property(kc, log_m, log_kx, log_tv, ratio):
    _, den = _eq40_den(kc, mass=10**log_m, k_x=-(10**log_kx), tv=10**log_tv,
                       tn=ratio * 10**log_tv)
    ours = cubic_roots(*den)
    ref = np.roots(den)
    err = np.abs(ours - _best_match(ours, ref))
    # per root, relative; near a double root both methods lose ~sqrt(eps), so scale by max|s|
    assert np.all(err <= 1e-9 * np.maximum(np.abs(ref), 1e-3 * np.max(np.abs(ref))))


def test_quadratic_roots_match_numpy_roots():
    rng = np.random.default_rng(RNG_SEED + 2)
    a = rng.normal(size=(2000, 3)) * 10 ** rng.uniform(-3, 3, size=(2000, 3))
    ours = quadratic_roots(a[:, 0], a[:, 1], a[:, 2])
    assert np.max(_rel_err(ours, _numpy_roots(a))) < 1e-9
    z = quadratic_roots(1.0, [2.0, -3.0], [5.0, 2.0])  # -1 +- 2j ; 2, 1
    np.testing.assert_allclose(z, [[-1 + 2j, -1 - 2j], [2, 1]], rtol=1e-14)


def test_cubic_discriminant_sign():
    # (s+1)(s+2)(s+3) > 0 ; (s+2)(s^2+2s+5) < 0 ; (s+1)^2 (s+3) == 0 (up to rounding)
    d = cubic_discriminant(np.ones(2), [6.0, 4.0], [11.0, 9.0], [6.0, 10.0])
    assert d[0] > 0 and d[1] < 0
    assert abs(cubic_discriminant(1.0, 5.0, 7.0, 3.0)) < 1e-12


# ------------------------------------------------------------------------------------ table


def _random_kc(n, seed, lo=-5.0, hi=50.0):
    return np.random.default_rng(seed).uniform(lo, hi, n)


@pytest.mark.parametrize("held", [True, False], ids=["held", "retuned"])
def test_sweep_poles_equal_numpy_roots_of_corrected_eq40(held):
    kc = _random_kc(2000, RNG_SEED + 3, lo=2.0 if not held else -5.0)
    timing = HELD if held else {}
    s = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **timing)
    tv = np.full_like(kc, DESIGN.tv) if held else oscillator_pid(MASS, K_I, K_X, kc, RATIO).tv
    _, den = eq40_polynomials(MASS, K_I, K_X, pid_gain(K_I, K_X, kc * K_X), RATIO * tv, tv)
    assert np.max(_rel_err(s.poles, _numpy_roots(den))) < 1e-9
    np.testing.assert_allclose(s.tv, tv, rtol=1e-15)


def test_sweep_columns_reuse_gap_design():
    kc = np.array([2.5, 3.0, 3.5, 4.0, 4.5])
    s = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **HELD)
    pid = oscillator_pid(MASS, K_I, K_X, kc, RATIO)
    for name in ("c", "d", "k_pid", "target_zeta", "target_f0", "target_fd"):
        np.testing.assert_array_equal(getattr(s, name), getattr(pid, name))
    np.testing.assert_array_equal(s.kc, kc)
    # Table 2 at the design K_c: zeta of the target oscillator, not of the closed loop
    assert s.target_zeta[2] == pytest.approx(-0.6547, abs=1e-4)
    assert s.held_timing and len(s) == 5


def test_held_timing_keeps_zeros_fixed_retune_moves_them():
    kc = np.linspace(2.5, 4.5, 41)
    held = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **HELD)
    np.testing.assert_allclose(held.zeros, np.broadcast_to(held.zeros[0], held.zeros.shape),
                               rtol=1e-13)
    # zeros of T_N T_V s^2 + T_N s + 1 with T_N = 9 T_V = 90 ms: real, about -12.7 and -87.2 rad/s
    np.testing.assert_allclose(held.zeros[0], quadratic_roots(DESIGN.tn * DESIGN.tv, DESIGN.tn, 1))
    assert np.all(held.zeros.imag == 0)
    retuned = sweep_eq40(MASS, K_I, K_X, kc, RATIO)
    assert np.ptp(retuned.zeros[:, 0].real) > 0.5


def test_retune_equals_held_at_design_kc_and_differs_elsewhere():
    kc = np.array([KC_DESIGN, 2.5, 4.5])
    held = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **HELD)
    retuned = sweep_eq40(MASS, K_I, K_X, kc, RATIO)
    assert not retuned.held_timing
    for name in ("tv", "tn", "poles", "zeros", "cl_zeta", "cl_fn", "cl_fd", "dominant"):
        a, b = getattr(held, name), getattr(retuned, name)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-12, err_msg=name)
        assert not np.allclose(a[1:], b[1:], rtol=1e-6, equal_nan=True), name
    np.testing.assert_array_equal(held.k_pid, retuned.k_pid)  # K_PID follows K_c in both modes
    assert held.all_real[0] == retuned.all_real[0] and held.stable[0] and retuned.stable[0]


def test_fig11_description():
    """Paper 000 Sec. 4.2 / Fig. 11 (held timing, zeros fixed)."""
    s = sweep_eq40(MASS, K_I, K_X, [2.5, 3.0, 3.5, 4.0, 4.5], RATIO, **HELD)
    assert np.all(s.stable)
    # K_c = 2.5 .. 3.5: one real pole and a complex pair; from 4.0 on: all real
    np.testing.assert_array_equal(s.all_real, [False, False, False, True, True])
    assert np.all(s.zeros.real < 0)
    # the single real pole moves deeper into the left half-plane as K_c grows
    assert np.all(np.diff(s.poles[:, 0].real) < 0)
    # and the real pair approaches the zeros
    far = sweep_eq40(MASS, K_I, K_X, [4.5, 20.0, 200.0], RATIO, **HELD)
    gap = np.abs(far.poles[:, 1:] - far.zeros).max(axis=1)
    assert np.all(np.diff(gap) < 0)


def test_pole_ordering_and_dominant_pole():
    kc = np.linspace(-3.0, 60.0, 5001)
    for timing in (HELD, {}):
        s = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **timing)
        ok = ~np.isnan(s.poles[:, 0].real)
        p, real = s.poles[ok], s.all_real[ok]
        assert np.all(p[:, 0].imag == 0)
        assert np.all(p[~real, 1].imag > 0)
        np.testing.assert_array_equal(p[~real, 2], np.conj(p[~real, 1]))
        assert np.all(p[real, 0].real <= p[real, 1].real)
        assert np.all(p[real, 2].real <= p[real, 1].real)
        assert np.all(p[real, 0].real <= p[real, 2].real)
        np.testing.assert_array_equal(s.dominant[ok].real, p.real.max(axis=1))
        np.testing.assert_array_equal(s.stable[ok], p.real.max(axis=1) < 0)
        assert np.all(np.isnan(s.cl_zeta[ok][real])) and np.all(np.isnan(s.cl_fd[ok][real]))
        assert np.all(np.isfinite(s.cl_zeta[ok][~real]))


def test_kc_at_or_below_two():
    kc = np.array([-1.0, 1.0, 1.5, 2.0, 2.05])
    held = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **HELD)
    assert np.all(np.isnan(held.d[:3]))  # Eq. (32) has no solution below K_c = 2
    assert np.all(np.isfinite(held.poles)) and not np.any(held.stable)
    retuned = sweep_eq40(MASS, K_I, K_X, kc, RATIO)
    assert np.all(np.isnan(retuned.poles[:4])) and np.all(np.isnan(retuned.tv[:4]))
    assert not np.any(retuned.stable[:4]) and not np.any(retuned.all_real[:4])
    assert np.all(np.isfinite(retuned.poles[4]))  # 2.05: a design exists (unstable: < 2.2)
    assert not retuned.stable[4]


def test_chunking_does_not_change_the_table():
    kc = _random_kc(1000, RNG_SEED + 4)
    a = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **HELD)
    b = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **HELD, chunk=7)
    for name in ("poles", "zeros", "cl_zeta", "cl_fn", "stable", "all_real", "dominant"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert isinstance(a, KcSweep)
    with pytest.raises(ValueError):
        a.poles[0, 0] = 0.0  # read-only arrays of a frozen result
    assert len(sweep_eq40(MASS, K_I, K_X, [], RATIO, **HELD)) == 0


@pytest.mark.parametrize("held", [True, False])
def test_compiled_table_equals_the_numpy_table(held, monkeypatch):
    """kc_sweep.c (the pole columns row by row) against the numpy code it stands for, over K_c
    from -5 to 50 with a NaN K_c: the same operations, so the same numbers (to the
    last digits numpy's SIMD kernels may change on another CPU)."""
    from levtune.synthesis import kc_sweep

    if kc_sweep._library() is None:
        pytest.skip("no C compiler here: the numpy path only")
    kc = np.concatenate([_random_kc(5000, RNG_SEED + 9), np.linspace(-5.0, 12.0, 3001), [np.nan, 1.0, 2.0]])
    timing = HELD if held else {}
    compiled = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **timing)
    monkeypatch.setattr(kc_sweep, "_library", lambda: None)
    plain = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **timing)
    for name in ("stable", "all_real"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(plain, name), err_msg=name)
    for name in ("poles", "dominant", "cl_zeta", "cl_fn", "cl_fd", "zeros", "k_pid"):
        np.testing.assert_allclose(getattr(compiled, name), getattr(plain, name), rtol=1e-13, atol=0, err_msg=name)


def test_held_timing_from_one_time_constant():
    kc = np.array([3.0, 4.0])
    both = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **HELD)
    only_tv = sweep_eq40(MASS, K_I, K_X, kc, RATIO, tv_held=HELD["tv_held"])
    np.testing.assert_allclose(only_tv.poles, both.poles, rtol=1e-14)
    assert only_tv.held_timing


# ------------------------------------------------------------------------- python-control


def test_rows_against_python_control():
    control = pytest.importorskip("control")
    kc = np.array([2.21, 2.5, 3.0, 3.5, 3.58, 3.6, 4.0, 4.5, 10.0])  # 2.2: retuned marginal
    for timing in (HELD, {}):
        s = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **timing)
        num, den = eq40_polynomials(MASS, K_I, K_X, s.k_pid, s.tn, s.tv)
        for i in range(kc.size):
            sys = control.tf(num[i], den[i])
            ref = np.asarray(sys.poles())
            np.testing.assert_allclose(s.poles[i], _best_match(s.poles[i], ref), rtol=1e-9)
            assert_same_roots(s.zeros[i], sys.zeros(), rtol=1e-9)
            wn, zeta, _ = control.damp(sys, doprint=False)
            assert s.all_real[i] == bool(np.all(np.abs(zeta) == 1.0))
            assert s.stable[i] == bool(np.all(zeta > 0))
            if not s.all_real[i]:
                k = np.argmin(np.abs(zeta))
                assert s.cl_zeta[i] == pytest.approx(zeta[k], rel=1e-9)
                assert s.cl_fn[i] == pytest.approx(wn[k] / (2 * np.pi), rel=1e-9)
                # wn sqrt(1 - zeta^2) cancels near the real-pair boundary (3.58): looser rel
                assert s.cl_fd[i] == pytest.approx(
                    wn[k] * np.sqrt(1 - zeta[k] ** 2) / (2 * np.pi), rel=1e-7)


# ------------------------------------------------------------------------------ boundaries


def _first_change(kc, flags):
    (idx,) = np.nonzero(flags[1:] != flags[:-1])
    return kc[idx], kc[idx + 1]


def test_held_stability_limit_agrees_with_brute_force():
    limit = float(eq40_stability_limit(MASS, K_X, DESIGN.tn, DESIGN.tv))
    assert 2.0 < limit < 2.2  # ERRATA 000-6: slightly above 2 (about 2.1157 for the paper)
    kc = np.linspace(limit - 1e-3, limit + 1e-3, 100_001)
    s = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **HELD)
    lo, hi = _first_change(kc, s.stable)
    assert lo.size == 1 and not s.stable[0] and s.stable[-1]
    assert abs(0.5 * (lo[0] + hi[0]) - limit) < 1e-6
    # no upper limit: stable all the way up
    assert np.all(sweep_eq40(MASS, K_I, K_X, np.geomspace(limit + 1e-6, 1e4, 2000), RATIO,
                             **HELD).stable)


def test_retuned_stability_limit_agrees_with_brute_force():
    limit = float(eq40_stability_limit_retuned(RATIO))
    assert limit == pytest.approx(2.2, rel=1e-15)  # (4*3 - 1)/(2*3 - 1)
    kc = np.linspace(limit - 1e-3, limit + 1e-3, 100_001)
    s = sweep_eq40(MASS, K_I, K_X, kc, RATIO)
    lo, hi = _first_change(kc, s.stable)
    assert lo.size == 1 and abs(0.5 * (lo[0] + hi[0]) - limit) < 1e-6
    # plant independent: another mass and stiffness, same limit
    other = sweep_eq40(0.7, 3.0, -900.0, kc, RATIO)
    lo2, hi2 = _first_change(kc, other.stable)
    assert abs(0.5 * (lo2[0] + hi2[0]) - limit) < 1e-6
    assert np.isinf(eq40_stability_limit_retuned(0.25))


@pytest.mark.parametrize("held", [True, False], ids=["held", "retuned"])
def test_real_pair_boundary_agrees_with_brute_force(held):
    timing = HELD if held else {}
    k = kc_real_pair(MASS, K_I, K_X, RATIO, **timing)
    assert 3.5 < k < 4.0  # Fig. 11 (sampled every 0.5): complex at 3.5, real at 4.0
    kc = np.linspace(k - 5e-3, k + 5e-3, 100_001)
    s = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **timing)
    lo, hi = _first_change(kc, s.all_real)
    assert lo.size == 1 and not s.all_real[0] and s.all_real[-1]
    assert abs(0.5 * (lo[0] + hi[0]) - k) < 1e-6
    # the discriminant changes sign at the same place
    d = eq40_discriminant(MASS, K_I, K_X, [k - 1e-7, k + 1e-7], RATIO, **timing)
    assert d[0] < 0 < d[1]


def test_real_pair_boundary_held_and_retuned_values():
    held = kc_real_pair(MASS, K_I, K_X, RATIO, **HELD)
    retuned = kc_real_pair(MASS, K_I, K_X, RATIO)
    assert held == pytest.approx(3.5857774, abs=1e-6)
    assert retuned == pytest.approx(3.5797959, abs=1e-6)
    # retuned: the cubic scaled by sqrt(|k_delta|/m) depends on K_c and T_N/T_V only
    again = kc_real_pair([0.7, 20.0], 1.0, [-900.0, -4e5], RATIO)
    np.testing.assert_allclose(again, retuned, atol=1e-8)
    # no crossing in the searched range -> NaN
    assert np.isnan(kc_real_pair(MASS, K_I, K_X, RATIO, **HELD, kc_lo=2.0, kc_hi=3.0))


def test_discriminant_sign_matches_classification():
    kc = np.linspace(1.0, 50.0, 20001)
    for timing in (HELD, {}):
        s = sweep_eq40(MASS, K_I, K_X, kc, RATIO, **timing)
        d = eq40_discriminant(MASS, K_I, K_X, kc, RATIO, **timing)
        ok = np.isfinite(d) & (np.abs(d) > 1e-9)
        np.testing.assert_array_equal(s.all_real[ok], d[ok] > 0)


# ------------------------------------------------------------------------- bisect_boundary


def test_bisect_boundary_boolean_predicate_batched():
    calls = []

    def predicate(x):
        calls.append(x.shape)
        return x > np.sqrt(2.0)

    lo, hi = bisect_boundary(predicate, 1.0, 2.0, tol=1e-10, batch=9)
    assert hi - lo <= 1e-10 and lo <= np.sqrt(2.0) <= hi
    assert calls[0] == (2,) and all(c == (9,) for c in calls[1:])
    assert len(calls) - 1 <= 11  # width 1 -> 1e-10 shrinking 10x per call (+1 for rounding)


def test_bisect_boundary_sign_function_vectorised_and_invalid():
    targets = np.array([0.3, 0.7, 5.0])
    lo, hi = bisect_boundary(lambda x: x - targets[:, None], 0.0, [1.0, 1.0, 1.0], tol=1e-12)
    np.testing.assert_allclose(0.5 * (lo[:2] + hi[:2]), targets[:2], atol=1e-12)
    assert np.isnan(lo[2]) and np.isnan(hi[2])  # no change of sign in [0, 1]
    # decreasing predicate (True at lo) works the same way
    lo, hi = bisect_boundary(lambda x: x < 0.25, 0.0, 1.0, tol=1e-9, batch=3)
    assert lo <= 0.25 <= hi and hi - lo <= 1e-9
    with pytest.raises(ValueError):
        bisect_boundary(lambda x: x > 0, -1.0, 1.0, tol=0.0)


def test_bisect_boundary_finds_held_stability_limit():
    """The helper as the lead will use it: a 'stable at K_c' predicate, a few K_c per call."""
    limit = eq40_stability_limit(MASS, K_X, DESIGN.tn, DESIGN.tv)

    def stable(kc):
        return sweep_eq40(MASS, K_I, K_X, kc, RATIO, **HELD).stable.reshape(np.shape(kc))

    lo, hi = bisect_boundary(stable, 2.0, 3.0, tol=1e-9, batch=4)
    assert lo <= limit <= hi + 1e-12 and hi - lo <= 1e-9
