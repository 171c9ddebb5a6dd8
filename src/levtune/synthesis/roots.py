"""Closed-form polynomial roots and boundary bisection, vectorised on numpy (no python-control,
scipy.signal or scipy.optimize: DESIGN.md "Fast start"): the tools of the K_c sweep
(synthesis.kc_sweep), which solves the cubic and quadratic of paper 000 Eq. (40) for any number
of K_c values at once and locates the table's boundaries on the exact condition.
"""

from __future__ import annotations

import numpy as np

def _monic_quadratic_parts(e, f):
    """Roots of s^2 + e s + f as (re1, im1, re2, im2), computed without cancellation.

    Real roots: q = -(e + sign(e) sqrt(e^2 - 4 f))/2, roots q and f/q, returned larger first.
    Complex roots: -e/2 +- j sqrt(4 f - e^2)/2, positive imaginary part first.
    """
    disc = e * e - 4.0 * f
    real = disc >= 0.0
    root_disc = np.sqrt(np.abs(disc))
    q = -0.5 * (e + np.copysign(root_disc, e))
    with np.errstate(divide="ignore", invalid="ignore"):
        other = np.where(q != 0.0, f / q, 0.0)
    hi = np.maximum(q, other)
    lo = np.minimum(q, other)
    half_e = -0.5 * e
    im = np.where(real, 0.0, 0.5 * root_disc)
    return np.where(real, hi, half_e), im, np.where(real, lo, half_e), 0.0 - im  # +0, not -0


def quadratic_roots(a2, a1, a0):
    """Roots of a2 s^2 + a1 s + a0 for real coefficient arrays of any (broadcast) shape.

    Used for the zeros of paper 000 Eq. (40) (numerator T_N T_V s^2 + T_N s + 1). The stable
    form q = -(a1 + sign(a1) sqrt(a1^2 - 4 a2 a0))/2, roots q/a2 and a0/q, avoids cancellation.
    Requires a2 != 0.

    Returns
    -------
    numpy.ndarray, complex, shape (..., 2)
        Real roots larger first; a complex pair with the positive imaginary part first.
    """
    a2, a1, a0 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a2, a1, a0)))
    with np.errstate(divide="ignore", invalid="ignore"):
        parts = _monic_quadratic_parts(a1 / a2, a0 / a2)
    return _pack(parts, a2.shape, 2)


def _real_cubic_root(b, c, d, newton_steps=2):
    """One real root of the monic cubic s^3 + b s^2 + c s + d (real arrays) [same unit as s].

    Closed form on the depressed cubic t^3 + p t + q (s = t - b/3): Cardano with the stable sign
    choice when there is one real root, the trigonometric form when there are three, where it
    takes the root of largest |t| (the most isolated one, never part of a near-double root).
    The estimate is then polished by Newton steps on the original cubic.
    """
    b3 = b / 3.0
    p = c - b * b3
    q = d + b3 * (2.0 * b3 * b3 - c)
    half_q = 0.5 * q
    third_p = p / 3.0
    h = half_q * half_q + third_p * third_p * third_p
    sign_q = np.where(q < 0.0, -1.0, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        # One real root (h >= 0): t = A - p/(3A), A = -sign(q) cbrt(|q|/2 + sqrt(h)).
        big = -sign_q * np.cbrt(np.abs(half_q) + np.sqrt(np.maximum(h, 0.0)))
        t_cardano = np.where(big != 0.0, big - third_p / big, 0.0)
        # Three real roots (h < 0, hence p < 0): t = -sign(q) 2 r cos(acos(|q|/(2 r^3))/3).
        r = np.sqrt(np.maximum(-third_p, 0.0))
        cos_arg = np.clip(np.abs(half_q) / (r * r * r), -1.0, 1.0)
        t_trig = -sign_q * 2.0 * r * np.cos(np.arccos(cos_arg) / 3.0)
    s = np.where(h >= 0.0, t_cardano, t_trig) - b3
    for _ in range(newton_steps):
        f = ((s + b) * s + c) * s + d
        fp = (3.0 * s + 2.0 * b) * s + c
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(fp != 0.0, s - f / fp, s)
    return s


def _deflate(b, c, d, s):
    """Quadratic s^2 + e s + f left after dividing s^3 + b s^2 + c s + d by (s - root).

    Forward deflation (e = b + root, f = c + e root) unless the root is large (|root|^3 > |d|),
    where the backward form f = -d/root, e = (f - c)/root is the accurate one (Kahan's QBC rule).
    """
    large = np.abs(s) ** 3 > np.abs(d)
    with np.errstate(invalid="ignore", divide="ignore"):
        f_back = -d / s
        e_back = (f_back - c) / s
    e_fwd = b + s
    f_fwd = c + e_fwd * s
    return np.where(large, e_back, e_fwd), np.where(large, f_back, f_fwd)


def _pack(parts, shape, n):
    """Pack (re1, im1, re2, im2, ...) float arrays into a complex array of shape (*shape, n)."""
    out = np.empty(shape + (n,), dtype=complex)
    view = out.view(float).reshape(shape + (n, 2))
    for k in range(n):
        view[..., k, 0] = parts[2 * k]
        view[..., k, 1] = parts[2 * k + 1]
    return out


def cubic_roots(a3, a2, a1, a0):
    """Roots of the real cubic a3 s^3 + a2 s^2 + a1 s + a0 for arrays of any (broadcast) shape.

    Used for the poles of paper 000 Eq. (40). Closed form (Cardano / trigonometric) for one real
    root, two Newton polishing steps, deflation by Kahan's rule and the cancellation-free quadratic
    formula for the remaining two (see :func:`_real_cubic_root`, :func:`_deflate`). Requires
    a3 != 0; non-finite coefficients give NaN roots.

    Returns
    -------
    numpy.ndarray, complex, shape (..., 3)
        Column 0 is the real root found first (the only real root, or the most isolated of three
        real roots); columns 1, 2 are the deflated quadratic's roots: a complex pair with positive
        imaginary part first, or two real roots with the larger first. A pair is reported as real
        exactly when its imaginary parts are 0.
    """
    a3, a2, a1, a0 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a3, a2, a1, a0)))
    with np.errstate(divide="ignore", invalid="ignore"):
        b, c, d = a2 / a3, a1 / a3, a0 / a3
        s = _real_cubic_root(b, c, d)
        e, f = _deflate(b, c, d, s)
        re1, im1, re2, im2 = _monic_quadratic_parts(e, f)
    return _pack((s, s - s, re1, im1, re2, im2), a3.shape, 3)  # s - s: 0, NaN for NaN


def cubic_discriminant(a3, a2, a1, a0):
    """Sign-exact, scaled discriminant of the real cubic a3 s^3 + a2 s^2 + a1 s + a0 [-].

    > 0: three distinct real roots; < 0: one real root and a complex pair; 0: a multiple root.
    Computed as 18bcd - 4b^3 d + b^2 c^2 - 4c^3 - 27d^2 of the monic cubic with s scaled by
    lambda = max(|b|, |c|^(1/2), |d|^(1/3)) (so every coefficient is <= 1); this equals the
    textbook discriminant divided by a3^4 lambda^6 > 0, so the sign is unchanged.
    """
    a3, a2, a1, a0 = (np.asarray(v, dtype=float) for v in (a3, a2, a1, a0))
    with np.errstate(divide="ignore", invalid="ignore"):
        b, c, d = a2 / a3, a1 / a3, a0 / a3
        lam = np.maximum(np.maximum(np.abs(b), np.sqrt(np.abs(c))), np.cbrt(np.abs(d)))
        lam = np.where(lam > 0.0, lam, 1.0)
        b, c, d = b / lam, c / lam**2, d / lam**3
        return 18.0 * b * c * d - 4.0 * b**3 * d + b * b * c * c - 4.0 * c**3 - 27.0 * d * d


def _classes(values):
    """Boolean class of predicate values: booleans as they are, numbers by value > 0."""
    values = np.asarray(values)
    return values if values.dtype == bool else values > 0


def bisect_boundary(f, lo, hi, tol=1e-9, *, batch=1, max_iter=200):
    """Narrow brackets [lo, hi] around a change of a predicate's class, vectorised (multisection).

    Parameters
    ----------
    f : callable
        ``f(x)`` takes an array of shape ``lo.shape + (k,)`` (k = 2 for the end points, then
        ``batch``) and returns bool, or real values classed by ``> 0`` (a sign function), of the
        same shape. Each iteration calls f once with ``batch`` interior points per bracket, so an
        expensive predicate (e.g. 'discrete closed loop stable at K_c') can evaluate a small batch
        at once.
    lo, hi : array_like
        Bracket ends (broadcast together); f must differ in class at lo and hi.
    tol : float
        Final bracket width [same unit as lo].
    batch : int
        Interior points per iteration; the bracket shrinks by a factor batch + 1 per call.
    max_iter : int
        Safety bound on the number of calls.

    Returns
    -------
    (lo, hi) : tuple of numpy.ndarray
        hi - lo <= tol, f(lo) still in the class of the original lo and f(hi) in the class of the
        original hi (if several changes lie inside, one of them is found). NaN where the original
        ends had the same class.
    """
    if tol <= 0.0 or batch < 1:
        raise ValueError("bisect_boundary needs tol > 0 and batch >= 1")
    lo, hi = np.broadcast_arrays(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    lo, hi = lo.copy(), hi.copy()
    ends = _classes(f(np.stack([lo, hi], axis=-1)))
    c_lo = ends[..., 0]
    valid = c_lo != ends[..., 1]
    hi = np.where(valid, hi, lo)
    frac = np.arange(1, batch + 1) / (batch + 1.0)
    for _ in range(max_iter):
        if not np.any(hi - lo > tol):
            break
        width = hi - lo
        pts = lo[..., None] + width[..., None] * frac
        differs = _classes(f(pts)) != c_lo[..., None]
        j = np.where(differs.any(axis=-1), np.argmax(differs, axis=-1), batch)
        ext = np.concatenate([lo[..., None], pts, hi[..., None]], axis=-1)
        lo = np.take_along_axis(ext, j[..., None], axis=-1)[..., 0]
        hi = np.take_along_axis(ext, j[..., None] + 1, axis=-1)[..., 0]
    return np.where(valid, lo, np.nan), np.where(valid, hi, np.nan)
