"""Batched polynomials for the fast verdict and the frequency response of a loop.

A polynomial is an array (d + 1, ...) of coefficients, highest power first, along the first axis;
every other axis is a batch axis (loops, channels). The coefficient axis comes first so that each
step of a recursion is one numpy operation over the whole contiguous batch.

Sampled systems are written in the delta variable w = z - 1 (Middleton & Goodwin, "Improved
finite word length characteristics in digital control using delta operators", IEEE TAC 31(11),
1986): the poles of a loop sampled fast cluster near z = 1, where coefficients in z lose about
seven digits to cancellation and coefficients in w lose none. The characteristic polynomial of a
sampled system is then det(w I - (A - I)); continuous systems use s itself.
"""

from __future__ import annotations

import functools
import math

import numpy as np


def adjugate_expansion(A: np.ndarray):
    """Faddeev-LeVerrier (Gantmacher, The Theory of Matrices, Vol. 1, Ch. IV Sec. 4): the
    characteristic polynomial det(p I - A) = sum_k c_k p^(n-k) and the matrices M_k of
    adj(p I - A) = sum_k M_k p^(n-1-k), for a stack A (..., n, n).

    M_0 = I, c_0 = 1; c_k = -tr(A M_(k-1))/k, M_k = A M_(k-1) + c_k I. Returns (c (n+1, ...),
    M (n, ..., n, n)). n matrix products; for the few states of a controller or a plant block
    (the matrices are shifted by I when sampled, so their entries are of order one) it is as
    accurate as expanding the eigenvalues and much cheaper on a batch.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[-1]
    batch = A.shape[:-2]
    c = np.empty((n + 1,) + batch)
    M = np.empty((n,) + A.shape)
    c[0] = 1.0
    eye = np.eye(n)
    current = np.broadcast_to(eye, A.shape)
    for k in range(1, n + 1):
        M[k - 1] = current
        product = A @ current
        c[k] = -np.trace(product, axis1=-2, axis2=-1) / k
        current = product + c[k][..., None, None] * eye
    return c, M


def transfer(A, B, C, D):
    """Common denominator and numerators of every channel of C (p I - A)^-1 B + D, for stacks:
    A (..., n, n), B (..., n, m), C (..., q, n), D (..., q, m). Returns (den (n+1, ...),
    num (n+1, ..., q, m)): num = C adj(p I - A) B + D den."""
    den, M = adjugate_expansion(A)
    n = den.shape[0] - 1
    B, C, D = np.asarray(B, float), np.asarray(C, float), np.asarray(D, float)
    batch = np.broadcast_shapes(A.shape[:-2], B.shape[:-2], C.shape[:-2], D.shape[:-2])
    q, m = D.shape[-2:]
    num = np.zeros((n + 1,) + batch + (q, m))
    for k in range(n):
        num[k + 1] = C @ M[k] @ B
    num += den.reshape(den.shape + (1, 1)) * D
    return den, num


def from_roots(roots) -> np.ndarray:
    """The monic real polynomials prod_i (p - r_i) (n+1, ...) of root sets (..., n) closed
    under conjugation, expanded one factor at a time in complex arithmetic."""
    roots = np.asarray(roots, dtype=complex)
    c = np.zeros((roots.shape[-1] + 1,) + roots.shape[:-1], dtype=complex)
    c[0] = 1.0
    for i in range(roots.shape[-1]):
        c[1:i + 2] = c[1:i + 2] - roots[..., i] * c[0:i + 1]
    return c.real.copy()


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The product of polynomials a (da+1, ...) and b (db+1, ...) (batch axes broadcast)."""
    out = np.zeros((a.shape[0] + b.shape[0] - 1,) + np.broadcast_shapes(a.shape[1:], b.shape[1:]))
    return multiply_add(out, a, b)


def multiply_add(out: np.ndarray, a: np.ndarray, b: np.ndarray, sign: float = 1.0) -> np.ndarray:
    """out += sign a b in place, the lower powers aligned (out at least as long as a b): one
    coefficient of the product at a time, so that no temporary is larger than the batch."""
    da, db = a.shape[0] - 1, b.shape[0] - 1
    offset = out.shape[0] - (da + db + 1)
    work = np.empty(out.shape[1:])
    for k in range(da + db + 1):
        for i in range(max(0, k - db), min(da, k) + 1):
            np.multiply(a[i], b[k - i], out=work)
            if sign > 0:
                out[offset + k] += work
            else:
                out[offset + k] -= work
    return out


def add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a + b, the lower powers aligned (the shorter one padded with leading zeros)."""
    return subtract(a, -b)


def subtract(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b, the lower powers aligned (the shorter one padded with leading zeros)."""
    size = max(a.shape[0], b.shape[0])
    out = np.zeros((size,) + np.broadcast_shapes(a.shape[1:], b.shape[1:]))
    out[size - a.shape[0]:] += a
    out[size - b.shape[0]:] -= b
    return out


def evaluate(c: np.ndarray, x) -> np.ndarray:
    """Horner: the polynomials c (d+1, ...) at x (complex; broadcast against the batch axes)."""
    x = np.asarray(x)
    value = np.array(np.broadcast_to(c[0], np.broadcast_shapes(c.shape[1:], x.shape)), dtype=complex)
    for coefficient in c[1:]:
        value *= x
        value += coefficient
    return value


def evaluate_on_grid(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The polynomials c (d+1, N) at every point of x (F,): (N, F), as one product with the
    powers of x (two real matrix products, BLAS) instead of d passes over (N, F). The sum of
    c_k x^(d-k) carries the rounding of Horner's rule: at most d eps sum |c_k| |x|^(d-k)."""
    powers = np.vander(np.asarray(x, dtype=complex), c.shape[0])  # (F, d+1), highest power first
    return c.T @ powers.real.T + 1j * (c.T @ powers.imag.T)


def delta(omega, dt: float) -> np.ndarray:
    """The point of the frequency axis at omega [rad/s]: w = e^(j omega T) - 1 when sampled,
    written 2j sin(omega T/2) e^(j omega T/2) (no cancellation at low frequency), else s = j omega."""
    omega = np.asarray(omega, dtype=float)
    if not dt:
        return 1j * omega
    half = 0.5 * omega * dt
    return 2j * np.sin(half) * np.exp(1j * half)


def bilinear_image(c: np.ndarray) -> np.ndarray:
    """The polynomial q(s) = (1 - s)^n p(w) with w = 2 s/(1 - s) of a polynomial p in the delta
    variable: |z| < 1 (z = 1 + w) exactly where Re s < 0, and a root near z = 1 maps to a small
    root in s without cancellation, so a Hurwitz test of q is a Schur test of p.
    q = sum_i c_i 2^(n-i) s^(n-i) (1 - s)^i: one exact integer matrix applied to the coefficients."""
    return np.tensordot(bilinear_matrix(c.shape[0] - 1), c, axes=1)


@functools.lru_cache(maxsize=None)
def bilinear_matrix(n: int) -> np.ndarray:
    """T with q = T c (``bilinear_image``), both highest power first: the term c_i 2^(n-i)
    s^(n-i) (-s)^j C(i, j) lands on the power n - i + j."""
    T = np.zeros((n + 1, n + 1))
    for i in range(n + 1):
        for j in range(i + 1):
            T[i - j, i] += 2.0 ** (n - i) * math.comb(i, j) * (-1.0) ** j
    T.setflags(write=False)
    return T


def hurwitz_stable(c: np.ndarray) -> np.ndarray:
    """Whether every root of each polynomial c (n+1, ...) has a negative real part, by the Routh
    array (Routh 1877; Gantmacher Vol. 2, Ch. XV): stable exactly when the leading coefficient and
    the n entries of the array's first column all have one sign. A zero in the first column (a
    root on the imaginary axis, or a pair symmetric about it) counts as not stable, as does a
    NaN: a loop with a pole exactly on the stability boundary is not stable.
    O(n^2) vector operations over the batch."""
    c = np.asarray(c, dtype=float)
    n = c.shape[0] - 1
    sign = np.sign(c[0])
    ok = sign != 0
    if n == 0:
        return ok
    upper = c[0::2] * sign
    lower = c[1::2] * sign
    for _ in range(n):
        if lower.shape[0] == 0:
            break
        pivot = lower[0]
        ok &= pivot > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = upper[0] / pivot
        # next row: upper[k+1] - ratio * lower[k+1]
        width = upper.shape[0] - 1
        nxt = upper[1:1 + width].copy()
        m = min(width, lower.shape[0] - 1)
        if m > 0:
            nxt[:m] -= ratio * lower[1:1 + m]
        upper, lower = lower, nxt
    return ok & np.isfinite(c).all(axis=0)


def schur_stable(c: np.ndarray, dt: float) -> np.ndarray:
    """Whether every root lies in the stability region: of the delta-variable polynomial c
    inside the unit circle (sampled, dt > 0; ``bilinear_image`` and the Routh test) or of the
    s-polynomial in the left half plane (continuous).

    Marginal loops: a root exactly on the boundary, carried exactly by the coefficients (an
    integrator at z = 1, a root at z = -1, a pair on the circle with binary-exact coefficients),
    gives an exact zero in the Routh column and counts as unstable, as |z| < 1 strictly does for
    eigenvalues. Within rounding of the boundary the verdict is that of the rounded polynomial:
    tested to agree with the roots 1e-6 from the circle (tests/test_engine.py), except where
    several roots cluster near z = -1, which the bilinear image sends towards s = inf (a loop
    sampled fast clusters its poles near z = 1, where the delta variable is exact)."""
    return hurwitz_stable(bilinear_image(c) if dt else c)
