/* levtune roots along a path: the roots of a sequence of monic polynomials whose coefficients
 * change little from one to the next (a gain swept along a table), each found by the
 * Aberth-Ehrlich iteration (Aberth 1973; Ehrlich 1967) started at the roots predicted from the
 * two polynomials before it (each root's last step repeated), else at the previous roots.
 *
 *   r_j <- r_j - N_j / (1 - N_j sum_{k != j} 1/(r_j - r_k)),   N_j = p(r_j)/p'(r_j),
 *
 * in place (Gauss-Seidel), cubically convergent to simple roots. A polynomial whose iteration has
 * not settled within MAX_STEPS (a double root, a jump) is flagged; the caller finds its roots
 * otherwise (companion-matrix eigenvalues) and restarts the path there.
 */
#include <math.h>

#define MAX_STEPS 80
#define NEWTON_STEPS 4
#define MAX_DEGREE 64
#define EPS 2.220446049250313e-16
#define REAL_ROOT 1e-12 /* an imaginary part this small (relative) is rounding: a real root */
#define SETTLE 1e-10  /* a correction this small (relative): the next would be below eps */

typedef struct { double re, im; } cplx;

static cplx mul(cplx a, cplx b) { cplx r = {a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re}; return r; }

static cplx quotient(cplx a, cplx b) {  /* Smith's method */
    cplx r;
    if (fabs(b.re) >= fabs(b.im)) {
        double rat = b.im / b.re, scl = 1.0 / (b.re + b.im * rat);
        r.re = (a.re + a.im * rat) * scl; r.im = (a.im - a.re * rat) * scl;
    } else {
        double rat = b.re / b.im, scl = 1.0 / (b.im + b.re * rat);
        r.re = (a.re * rat + a.im) * scl; r.im = (a.im * rat - a.re) * scl;
    }
    return r;
}

/* Whether a correction is below SETTLE of the root it moved to (squared magnitudes). */
static int settled_after(cplx offset, cplx root) {
    return offset.re * offset.re + offset.im * offset.im
        <= SETTLE * SETTLE * (root.re * root.re + root.im * root.im);
}

/* Aberth-Ehrlich on the monic polynomial c[0..n] (c[0] = 1) from the roots r: 1 when settled.
 * A root is settled after the correction at a point where |p| is within the rounding of its
 * evaluation (a root of a polynomial within a few eps of c: backward stable), or after a
 * correction below SETTLE of its size: the iteration converges cubically, so the root after that correction is at the
 * precision c determines. Settled roots still count in the others' sums. */
static int aberth(const double *c, int n, cplx *r) {
    unsigned char settled[MAX_DEGREE] = {0};
    int open = n;
    for (int step = 0; step < MAX_STEPS && open; ++step) {
        for (int j = 0; j < n; ++j) {
            if (settled[j]) continue;
            cplx p = {c[0], 0.0}, dp = {0.0, 0.0};
            double size2 = r[j].re * r[j].re + r[j].im * r[j].im, size = sqrt(size2), bound = fabs(c[0]);
            for (int k = 1; k <= n; ++k) {
                dp = mul(dp, r[j]); dp.re += p.re; dp.im += p.im;
                p = mul(p, r[j]); p.re += c[k];
                bound = bound * size + fabs(c[k]);
            }
            double limit = 8.0 * EPS * bound;
            int rounding = p.re * p.re + p.im * p.im <= limit * limit;
            if (p.re == 0.0 && p.im == 0.0) { settled[j] = 1; --open; continue; }
            cplx newton = quotient(p, dp), sum = {0.0, 0.0};
            for (int k = 0; k < n; ++k) {
                if (k == j) continue;
                double dr = r[j].re - r[k].re, di = r[j].im - r[k].im, d2 = dr * dr + di * di;
                sum.re += dr / d2; sum.im -= di / d2;
            }
            cplx t = mul(newton, sum), den = {1.0 - t.re, -t.im};
            cplx offset = quotient(newton, den);
            if (!isfinite(offset.re) || !isfinite(offset.im)) return 0;
            r[j].re -= offset.re; r[j].im -= offset.im;
            if (rounding || settled_after(offset, r[j])) { settled[j] = 1; --open; }
        }
    }
    return open == 0;
}

/* The smallest squared distance between two of the roots r (inf for fewer than two). */
static double closest_pair(int n, const cplx *r) {
    double best = INFINITY;
    for (int j = 0; j < n; ++j)
        for (int k = j + 1; k < n; ++k) {
            double dr = r[j].re - r[k].re, di = r[j].im - r[k].im;
            best = fmin(best, dr * dr + di * di);
        }
    return best;
}

/* Newton's iteration on each root alone from the prediction (no coupling: no divisions by the
 * roots' differences), for a path whose steps are small against the roots' separation: 1 when
 * every root settled (as in aberth) and the roots stayed at least half as far apart as the
 * closest pair of the previous polynomial (no two converged onto one root), else 0 and the
 * caller runs aberth. */
static int newton(const double *c, int n, cplx *r, double separation) {  /* separation squared */
    for (int j = 0; j < n; ++j) {
        int done = 0;
        for (int step = 0; step < NEWTON_STEPS && !done; ++step) {
            cplx p = {c[0], 0.0}, dp = {0.0, 0.0};
            double size2 = r[j].re * r[j].re + r[j].im * r[j].im, size = sqrt(size2), bound = fabs(c[0]);
            for (int k = 1; k <= n; ++k) {
                dp = mul(dp, r[j]); dp.re += p.re; dp.im += p.im;
                p = mul(p, r[j]); p.re += c[k];
                bound = bound * size + fabs(c[k]);
            }
            if (p.re == 0.0 && p.im == 0.0) { done = 1; break; }
            double limit = 8.0 * EPS * bound;
            int rounding = p.re * p.re + p.im * p.im <= limit * limit;
            cplx offset = quotient(p, dp);
            if (!isfinite(offset.re) || !isfinite(offset.im)) return 0;
            r[j].re -= offset.re; r[j].im -= offset.im;
            done = rounding || settled_after(offset, r[j]);
        }
        if (!done) return 0;
    }
    return closest_pair(n, r) >= 0.25 * separation;  /* squared: half the distance */
}

/* The roots of a real polynomial as conjugate pairs and real roots: an imaginary part below
 * REAL_ROOT of the root's size is rounding (0), and each root above the real axis and its nearest
 * partner below become exact conjugates (their mean), as the eigenvalues of a real matrix are. */
static void conjugate_pairs(int n, cplx *r) {
    unsigned char paired[MAX_DEGREE] = {0};
    for (int j = 0; j < n; ++j)
        if (r[j].im * r[j].im <= REAL_ROOT * REAL_ROOT * (r[j].re * r[j].re + r[j].im * r[j].im)) {
            r[j].im = 0.0;
            paired[j] = 1;
        }
    for (int j = 0; j < n; ++j) {
        if (paired[j] || r[j].im < 0) continue;
        int best = -1;
        double distance = INFINITY;
        for (int k = 0; k < n; ++k) {
            if (paired[k] || k == j || r[k].im > 0) continue;
            double dr = r[k].re - r[j].re, di = r[k].im + r[j].im, d = dr * dr + di * di;
            if (d < distance) { distance = d; best = k; }
        }
        if (best < 0) continue;
        double re = 0.5 * (r[j].re + r[best].re), im = 0.5 * (r[j].im - r[best].im);
        r[j].re = r[best].re = re; r[j].im = im; r[best].im = -im;
        paired[j] = paired[best] = 1;
    }
}

/* The roots of the monic polynomials c (n+1 rows, row k at c + k * stride: c[k * stride + i]) in order i < count,
 * into roots (count x n, interleaved re/im), each started at the roots before it (start: those of
 * the polynomial before the first). Returns the number of polynomials done: it stops at the first
 * whose iteration does not settle (or whose coefficients are not finite), leaving its roots to
 * the caller; -1 for a degree beyond MAX_DEGREE. */
int levtune_roots_along(int count, long stride, int n, const double *c, const double *start, double *roots) {
    if (n > MAX_DEGREE) return -1;
    cplx r[MAX_DEGREE], last[MAX_DEGREE];
    double row[MAX_DEGREE + 1];
    for (int j = 0; j < n; ++j) { r[j].re = start[2 * j]; r[j].im = start[2 * j + 1]; last[j] = r[j]; }
    for (int i = 0; i < count; ++i) {
        for (int k = 0; k <= n; ++k) row[k] = c[k * stride + i];
        int ok = isfinite(row[0]) && row[0] != 0.0;
        for (int k = 0; ok && k <= n; ++k) ok = isfinite(row[k]);
        if (!ok) return i;
        for (int k = 1; k <= n; ++k) row[k] /= row[0];
        row[0] = 1.0;
        /* predicted: the roots' last step repeated (each keeps its identity along the path) */
        cplx guess[MAX_DEGREE];
        for (int j = 0; j < n; ++j) {
            guess[j].re = 2.0 * r[j].re - last[j].re; guess[j].im = 2.0 * r[j].im - last[j].im;
            last[j] = r[j];
        }
        cplx predicted[MAX_DEGREE];
        for (int j = 0; j < n; ++j) predicted[j] = guess[j];
        if (!newton(row, n, guess, closest_pair(n, r))) {
            for (int j = 0; j < n; ++j) guess[j] = predicted[j];
            if (!aberth(row, n, guess)) {
                for (int j = 0; j < n; ++j) guess[j] = last[j];  /* no prediction */
                if (!aberth(row, n, guess)) return i;
            }
        }
        for (int j = 0; j < n; ++j) r[j] = guess[j];
        conjugate_pairs(n, guess);  /* reported; the path goes on from the iterates */
        for (int j = 0; j < n; ++j) {
            roots[2 * (i * n + j)] = guess[j].re; roots[2 * (i * n + j) + 1] = guess[j].im;
        }
    }
    return count;
}
