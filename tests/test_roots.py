"""loop.roots: the roots of a path of polynomials by the compiled Aberth-Ehrlich iteration equal
companion-matrix eigenvalues, through a double root (where the path restarts) and with the
kernel off; real roots are real and pairs exact conjugates, as the eigenvalues of a real matrix."""

from __future__ import annotations

import numpy as np
import pytest

from levtune.loop import roots
from numeric import assert_same_roots

pytestmark = pytest.mark.numeric


def _path(count: int, seed: int):
    """Monic real polynomials of degree 9 along t in [0, 1], with their exact roots."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, count)[:, None]
    pairs = rng.uniform(-0.9, -0.1, 4) + 1j * rng.uniform(0.05, 0.4, 4)
    moving = pairs[None, :] * (1.0 + 0.5 * t) + 0.05 * np.sin(7.0 * t)
    exact = np.concatenate([moving, moving.conj(), np.full((count, 1), -0.95)], axis=1)
    return np.array([np.poly(r) for r in exact]).real.T, exact


@pytest.mark.skipif(not roots._library(), reason="no C compiler here: roots_along is companion_roots")
@pytest.mark.parametrize("seed", range(5))
def test_roots_along_a_path_equal_the_companion_eigenvalues(seed):
    c, _ = _path(3000, seed)
    along, eig = roots.roots_along(c), roots.companion_roots(c)
    eps = np.finfo(float).eps
    for i in range(0, c.shape[1], 7):
        coefficients = c[:, i]
        r = along[i]
        # backward stable: |p(r)| within a few eps of sum |c_k| |r|^(n-k) (r is a root of
        # coefficients rounded by a few eps)
        size = np.abs(np.polyval(np.abs(coefficients), np.abs(r)))
        assert np.all(np.abs(np.polyval(coefficients, r)) <= 16 * eps * size), i
        # and the eigenvalues' roots to the conditioning of each root: |dr| <= eps size / |p'(r)|
        condition = size / np.abs(np.polyval(np.polyder(coefficients), r))
        pairs = np.abs(r[:, None] - eig[i][None, :]).min(axis=1)
        assert np.all(pairs <= 1e3 * eps * condition + 1e-14), (i, pairs.max())


def _double_root_path() -> np.ndarray:
    """Coefficients (5, 401) of a quartic whose two real roots meet at t = 1/2 (a double root at
    -0.5, row 200) and part as a pair."""
    t = np.linspace(0.0, 1.0, 401)
    return np.array([np.poly([-0.5 + np.sqrt(complex(0.01 * (0.5 - v))), -0.5 - np.sqrt(complex(0.01 * (0.5 - v))),
                              -0.2, 0.3]) for v in t]).real.T


def test_a_double_root_on_the_path_and_the_kernel_off(monkeypatch):
    """Two real roots meet at t = 1/2 (a double root, where the iteration converges slowly and
    the path restarts from eigenvalues) and part as a pair; the same with LEVTUNE_NO_KERNEL."""
    c = _double_root_path()
    expected = roots.companion_roots(c)
    for off in (False, True):
        if off:
            monkeypatch.setenv("LEVTUNE_NO_KERNEL", "1")
            roots._library.cache_clear()
        try:
            got = roots.roots_along(c)
        finally:
            roots._library.cache_clear()
        for i in range(c.shape[1]):
            assert_same_roots(got[i], expected[i], rtol=0, atol=1e-7)  # a double root: ~sqrt(eps)
            real = np.abs(got[i].imag) == 0
            assert np.array_equal(np.sort(got[i][~real]), np.sort(got[i][~real].conj())), i
        monkeypatch.delenv("LEVTUNE_NO_KERNEL", raising=False)


def test_a_double_root_is_the_eigenvalues_whatever_the_last_bits():
    """The iteration's stopping rule holds anywhere within a few 1e-7 of a double root, so where
    it stops hangs on the coefficients' last bits; the path hands a near-multiple root (roots.c
    MULTIPLE) to the eigenvalues instead. Coefficients a few ulps apart: the double root each
    time within 1e-7 of the eigenvalues'."""
    rng = np.random.default_rng(3)
    c = _double_root_path()
    for _ in range(40):
        noisy = c * (1.0 + rng.integers(-4, 5, c.shape) * np.finfo(float).eps)
        got, expected = roots.roots_along(noisy), roots.companion_roots(noisy)
        for i in (199, 200, 201):
            assert_same_roots(got[i], expected[i], rtol=0, atol=1e-7)


def _affine_reference(a, b, k, dt):
    """The rows of affine_path by the numpy code it stands for: eigenvalues, poles_to_s,
    pole_order, least_damped_mode and schur_stable."""
    from levtune.loop import polynomial
    from levtune.loop.analysis import pole_order
    from levtune.loop.lti import poles_to_s
    from levtune.pipeline.kc_sweep import least_damped_mode

    c = a[:, None] + b[:, None] * k[None, :]
    w = roots.companion_roots(c)
    z = w + 1.0 if dt else w
    s = poles_to_s(z, dt)
    order = pole_order(s)
    s, z = np.take_along_axis(s, order, axis=-1), np.take_along_axis(z, order, axis=-1)
    return z, s, polynomial.schur_stable(c, dt), *least_damped_mode(s)


def _affine_through_a_double_root():
    """(w^2 + w + k)(w + 0.3)(w - 0.2)(w^2 + 0.4 w + 0.2) = a + k b: a real pair that meets on the
    axis at k = 1/4 (a double root), two real roots and a fixed pair."""
    fixed = np.polymul(np.polymul([1.0, 0.3], [1.0, -0.2]), [1.0, 0.4, 0.2])
    return np.polymul([1.0, 1.0, 0.0], fixed), np.polymul([1.0], fixed)


@pytest.mark.skipif(not roots._library(), reason="no C compiler here: affine_path is None")
@pytest.mark.parametrize("dt", [0.0, 1e-3])
def test_affine_path_equals_the_numpy_rows_and_not_the_threads(dt):
    a, b = _affine_through_a_double_root()
    b = np.concatenate([np.zeros(a.size - b.size), b])
    k = np.linspace(0.05, 0.6, 3 * roots.SEGMENT + 17)  # segments, a double root at k = 1/4
    index = np.random.default_rng(1).permutation(k.size + 5)[:k.size]  # rows in any order, 5 left out
    got = roots.affine_path(a, b, k, dt, index, k.size + 5, threads=1)
    expected = _affine_reference(a, b, k, dt)
    for i in range(k.size):
        row = index[i]
        atol = 1e-7 if abs(k[i] - 0.25) < 1e-2 else 1e-12  # a double root: ~sqrt(eps)
        np.testing.assert_allclose(got.poles_z[row], expected[0][i], rtol=1e-9, atol=atol)
        np.testing.assert_allclose(got.poles_s[row], expected[1][i], rtol=1e-9, atol=atol / (dt or 1.0))
        assert got.stable[row] == expected[2][i]
        np.testing.assert_allclose([got.zeta[row], got.fn[row], got.fd[row]],
                                   [expected[3][i], expected[4][i], expected[5][i]], rtol=1e-9, atol=atol)
    missing = np.setdiff1d(np.arange(k.size + 5), index)
    assert np.isnan(got.poles_z[missing]).all() and not got.stable[missing].any()
    assert np.isnan(got.zeta[missing]).all()
    for threads in (2, 3):
        again = roots.affine_path(a, b, k, dt, index, k.size + 5, threads=threads)
        for field, value in zip(got._fields, again):
            assert getattr(got, field).tobytes() == value.tobytes(), (threads, field)


def test_affine_path_without_the_kernel_is_none(monkeypatch):
    monkeypatch.setenv("LEVTUNE_NO_KERNEL", "1")
    roots._library.cache_clear()
    try:
        a, b = _affine_through_a_double_root()
        assert roots.affine_path(a, np.concatenate([np.zeros(a.size - b.size), b]), [0.1, 0.2], 0.0, [0, 1], 2) is None
    finally:
        roots._library.cache_clear()


@pytest.mark.skipif(not roots._library(), reason="no C compiler here: roots_along is companion_roots")
def test_a_path_of_real_roots_is_tracked_from_its_start(monkeypatch):
    """Every root real: eigvals gives a real array, and the path starts from it as complex (read
    as interleaved pairs, it was half the roots and memory beyond them: every polynomial
    restarted from eigenvalues, and a double root landed where that memory said). One
    eigenvalue solve, the start, for the whole path."""
    t = np.linspace(0.0, 0.4, 400)
    c = np.array([np.poly([-0.6 - 0.1 * v, -0.4 + 0.1 * v, -0.2 - 0.1 * v, 0.3 + 0.01 * v]) for v in t]).T
    solves = []
    companion = roots.companion_roots
    monkeypatch.setattr(roots, "companion_roots", lambda cc: (solves.append(cc.shape[1]), companion(cc))[1])
    along = roots.roots_along(c)
    assert solves == [1]
    assert along.dtype == complex
    for i in range(t.size):
        assert_same_roots(along[i], companion(c[:, i:i + 1])[0], rtol=1e-12)
