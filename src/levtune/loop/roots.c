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

/* One polynomial of a path: the roots of the monic row[0..n] from r (the roots of the polynomial
 * before it) and last (those of the one before that), into out; r and last move on. 1 when
 * settled, 0 when the caller must find the roots otherwise (r and last are then unusable). */
static int path_step(const double *row, int n, cplx *r, cplx *last, cplx *out) {
    /* predicted: the roots' last step repeated (each keeps its identity along the path) */
    cplx predicted[MAX_DEGREE];
    for (int j = 0; j < n; ++j) {
        predicted[j].re = 2.0 * r[j].re - last[j].re; predicted[j].im = 2.0 * r[j].im - last[j].im;
        out[j] = predicted[j];
        last[j] = r[j];
    }
    if (!newton(row, n, out, closest_pair(n, r))) {
        for (int j = 0; j < n; ++j) out[j] = predicted[j];
        if (!aberth(row, n, out)) {
            for (int j = 0; j < n; ++j) out[j] = last[j];  /* no prediction */
            if (!aberth(row, n, out)) return 0;
        }
    }
    for (int j = 0; j < n; ++j) r[j] = out[j];
    conjugate_pairs(n, out);  /* reported; the path goes on from the iterates */
    return 1;
}

/* The row c[0..n] made monic into row; 0 when a coefficient is not finite or c[0] is 0. */
static int monic(const double *c, int n, double *row) {
    int ok = isfinite(c[0]) && c[0] != 0.0;
    for (int k = 0; ok && k <= n; ++k) ok = isfinite(c[k]);
    if (!ok) return 0;
    for (int k = 1; k <= n; ++k) row[k] = c[k] / c[0];
    row[0] = 1.0;
    return 1;
}

/* The roots of the monic polynomials c (n+1 rows, row k at c + k * stride: c[k * stride + i]) in order i < count,
 * into roots (count x n, interleaved re/im), each started at the roots before it (start: those of
 * the polynomial before the first). Returns the number of polynomials done: it stops at the first
 * whose iteration does not settle (or whose coefficients are not finite), leaving its roots to
 * the caller; -1 for a degree beyond MAX_DEGREE. */
int levtune_roots_along(int count, long stride, int n, const double *c, const double *start, double *roots) {
    if (n > MAX_DEGREE) return -1;
    cplx r[MAX_DEGREE], last[MAX_DEGREE], out[MAX_DEGREE];
    double given[MAX_DEGREE + 1], row[MAX_DEGREE + 1];
    for (int j = 0; j < n; ++j) { r[j].re = start[2 * j]; r[j].im = start[2 * j + 1]; last[j] = r[j]; }
    for (int i = 0; i < count; ++i) {
        for (int k = 0; k <= n; ++k) given[k] = c[k * stride + i];
        if (!monic(given, n, row) || !path_step(row, n, r, last, out)) return i;
        for (int j = 0; j < n; ++j) {
            roots[2 * (i * n + j)] = out[j].re; roots[2 * (i * n + j) + 1] = out[j].im;
        }
    }
    return count;
}

/* ---------------------------------------------------------------------------------------------
 * The rows of a gain sweep of a loop whose characteristic polynomial is affine in the gain,
 * a + K b (the delta variable w = z - 1 when sampled, s when continuous): for each K of the path,
 * the roots tracked as above, the poles z = 1 + w and s = ln|z|/T + j arg(z)/T in the canonical
 * order of loop.analysis.pole_order, the least-damped mode of report.sweep.least_damped_mode and
 * the Routh verdict of loop.polynomial.schur_stable, each the same arithmetic as the numpy code it
 * stands for. The path is cut into segments, each started at given roots (companion-matrix
 * eigenvalues), so segments are independent: OpenMP threads take whole segments, and the numbers
 * do not depend on how many threads there are. */

#define ORDER_RESOLUTION 1e-10  /* loop.analysis.POLE_ORDER_RESOLUTION */
#define TWO_PI 6.283185307179586

typedef struct {
    int n;
    const double *a, *b, *k;   /* a, b: n+1 coefficients, highest power first; k: the path's gains */
    const long long *index;    /* the output row of each path position */
    double dt;                 /* > 0: sampled (w = z - 1); 0: continuous */
    const double *bilinear;    /* (n+1) x (n+1), row-major: loop.polynomial._bilinear_matrix */
    double *z, *s;             /* (rows, n) interleaved re/im, ordered */
    unsigned char *stable;
    double *zeta, *fn, *fd;
} AffinePath;

/* loop.polynomial.hurwitz_stable of c[0..n]: the Routh array's first column of one sign. */
static int hurwitz(int n, const double *c) {
    double sign = c[0] > 0.0 ? 1.0 : c[0] < 0.0 ? -1.0 : (c[0] == 0.0 ? 0.0 : NAN);
    int ok = sign != 0.0;
    if (n == 0) return ok;
    double upper[MAX_DEGREE / 2 + 2], lower[MAX_DEGREE / 2 + 2], next[MAX_DEGREE / 2 + 2];
    int n_upper = 0, n_lower = 0;
    for (int k = 0; k <= n; k += 2) upper[n_upper++] = c[k] * sign;
    for (int k = 1; k <= n; k += 2) lower[n_lower++] = c[k] * sign;
    for (int step = 0; step < n && n_lower > 0; ++step) {
        double pivot = lower[0];
        ok &= pivot > 0.0;
        double ratio = upper[0] / pivot;
        int width = n_upper - 1, m = width < n_lower - 1 ? width : n_lower - 1;
        for (int i = 0; i < width; ++i) next[i] = upper[1 + i];
        for (int i = 0; i < m; ++i) next[i] -= ratio * lower[1 + i];
        for (int i = 0; i < n_lower; ++i) upper[i] = lower[i];
        n_upper = n_lower;
        for (int i = 0; i < width; ++i) lower[i] = next[i];
        n_lower = width;
    }
    for (int k = 0; k <= n; ++k) ok &= isfinite(c[k]) != 0;
    return ok;
}

/* Whether a is before b in loop.analysis.pole_order (numpy's lexsort on these keys, stable):
 * the larger rounded real part, then the smaller |imaginary part|, then the positive one. */
static int before(const double *real, const double *imag, int a, int b) {
    if (real[a] != real[b]) return real[a] > real[b];
    if (fabs(imag[a]) != fabs(imag[b])) return fabs(imag[a]) < fabs(imag[b]);
    return imag[a] > imag[b];
}

/* Everything of one row from the roots w of its polynomial c (not monic) at output row `at`. */
static void finish_row(const AffinePath *P, const double *c, const cplx *w, long long at) {
    int n = P->n;
    double zr[MAX_DEGREE], zi[MAX_DEGREE], sr[MAX_DEGREE], si[MAX_DEGREE];
    double real[MAX_DEGREE], imag[MAX_DEGREE];
    unsigned char finite[MAX_DEGREE];
    int order[MAX_DEGREE];
    double scale = 0.0;
    for (int j = 0; j < n; ++j) {
        zr[j] = P->dt ? w[j].re + 1.0 : w[j].re;
        zi[j] = w[j].im;
        if (P->dt) {
            sr[j] = log(hypot(zr[j], zi[j])) / P->dt;
            si[j] = atan2(zi[j], zr[j]) / P->dt;
        } else {
            sr[j] = zr[j]; si[j] = zi[j];
        }
        finite[j] = isfinite(sr[j]) && isfinite(si[j]);
        if (finite[j]) scale = fmax(scale, hypot(sr[j], si[j]));
    }
    if (!(scale > 0.0)) scale = 1.0;
    double unit = scale * ORDER_RESOLUTION;
    for (int j = 0; j < n; ++j) {
        real[j] = finite[j] ? nearbyint(sr[j] / unit) : -INFINITY;
        imag[j] = finite[j] ? si[j] : 0.0;
    }
    for (int j = 0; j < n; ++j) {  /* insertion sort: stable, as lexsort */
        int i = j;
        while (i > 0 && before(real, imag, j, order[i - 1])) { order[i] = order[i - 1]; --i; }
        order[i] = j;
    }
    /* the least-damped oscillatory pole, else the slowest real one, in the sorted order */
    int i_osc = -1, i_real = 0, any_finite = 0;
    double zeta_osc = INFINITY, slowest = -INFINITY;
    double *z = P->z + 2 * n * at, *s = P->s + 2 * n * at;
    for (int q = 0; q < n; ++q) {
        int j = order[q];
        z[2 * q] = zr[j]; z[2 * q + 1] = zi[j];
        s[2 * q] = sr[j]; s[2 * q + 1] = si[j];
        if (!finite[j]) continue;
        any_finite = 1;
        double magnitude = hypot(sr[j], si[j]);
        if (fabs(si[j]) > 1e-9 * fmax(magnitude, 1.0)) {
            double zeta = -sr[j] / magnitude;
            if (i_osc < 0 || zeta < zeta_osc) { zeta_osc = zeta; i_osc = q; }
        }
        if (sr[j] > slowest) { slowest = sr[j]; i_real = q; }
    }
    int i = i_osc >= 0 ? i_osc : i_real;
    double pr = s[2 * i], pi = s[2 * i + 1], magnitude = hypot(pr, pi);
    P->zeta[at] = any_finite && magnitude > 0.0 ? -pr / magnitude : NAN;
    P->fn[at] = any_finite ? magnitude / TWO_PI : NAN;
    P->fd[at] = any_finite ? fabs(pi) / TWO_PI : NAN;
    /* the verdict: Routh on the bilinear image of c when sampled */
    double q[MAX_DEGREE + 1];
    if (P->dt) {
        for (int r = 0; r <= n; ++r) {
            double sum = 0.0;
            for (int k = 0; k <= n; ++k) sum += P->bilinear[r * (n + 1) + k] * c[k];
            q[r] = sum;
        }
    } else {
        for (int r = 0; r <= n; ++r) q[r] = c[r];
    }
    P->stable[at] = (unsigned char)hurwitz(n, q);
}

/* One segment: the path positions begin .. end-1, the first with the given roots, the rest
 * tracked. Returns the positions done after the first; it stops at one whose iteration does not
 * settle, leaving it to the caller (eigenvalues there, and the segment goes on from it). */
static long long affine_segment(const AffinePath *P, long long begin, long long end, const double *start) {
    int n = P->n;
    cplx r[MAX_DEGREE], last[MAX_DEGREE], out[MAX_DEGREE];
    double c[MAX_DEGREE + 1], row[MAX_DEGREE + 1];
    for (int j = 0; j < n; ++j) { r[j].re = start[2 * j]; r[j].im = start[2 * j + 1]; last[j] = r[j]; }
    for (int k = 0; k <= n; ++k) c[k] = P->a[k] + P->b[k] * P->k[begin];
    finish_row(P, c, r, P->index[begin]);
    for (long long i = begin + 1; i < end; ++i) {
        for (int k = 0; k <= n; ++k) c[k] = P->a[k] + P->b[k] * P->k[i];
        if (!monic(c, n, row) || !path_step(row, n, r, last, out)) return i - begin - 1;
        finish_row(P, c, out, P->index[i]);
    }
    return end - begin - 1;
}

/* The rows of the segments g < segments of the path (positions begin[g] .. end[g]-1, first roots
 * start + 2 n g): done[g] the positions done after the first (end[g] - begin[g] - 1 when the whole
 * segment is done). 0, or -1 for a degree beyond MAX_DEGREE. */
int levtune_affine_path(int n, const double *a, const double *b, const double *k, const long long *index,
                        double dt, const double *bilinear, long long segments, const long long *begin,
                        const long long *end, const double *start, int threads, long long *done,
                        double *z, double *s, unsigned char *stable, double *zeta, double *fn, double *fd) {
    if (n < 1 || n > MAX_DEGREE) return -1;
    AffinePath P = {n, a, b, k, index, dt, bilinear, z, s, stable, zeta, fn, fd};
#pragma omp parallel for num_threads(threads > 0 ? threads : 1) schedule(dynamic, 1)
    for (long long g = 0; g < segments; ++g)
        done[g] = affine_segment(&P, begin[g], end[g], start + 2 * n * g);
    return 0;
}
