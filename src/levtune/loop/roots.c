/* levtune roots along a path: the roots of a sequence of monic polynomials whose coefficients
 * change little from one to the next (a gain swept along a table), each found from the roots
 * predicted from the polynomials before it (each root's path extrapolated through its last three
 * points): by Newton's iteration on each root alone (the roots step together, one vector of
 * evaluations), else by the Aberth-Ehrlich iteration (Aberth 1973; Ehrlich 1967) from the
 * prediction, else from the previous roots,
 *
 *   r_j <- r_j - N_j / (1 - N_j sum_{k != j} 1/(r_j - r_k)),   N_j = p(r_j)/p'(r_j),
 *
 * in place (Gauss-Seidel), cubically convergent to simple roots. A polynomial whose iteration has
 * not settled within MAX_STEPS (a jump), or has settled on a multiple root (two roots within
 * MULTIPLE), is flagged; the caller finds its roots otherwise (companion-matrix eigenvalues) and
 * restarts the path there.
 */
#include <math.h>

#define MAX_STEPS 80
#define NEWTON_STEPS 4
#define MAX_DEGREE 64
#define EPS 2.220446049250313e-16
#define REAL_ROOT 1e-12 /* an imaginary part this small (relative) is rounding: a real root */
#define SETTLE 1e-10  /* a correction this small (relative): the next would be below eps */
#define MULTIPLE 1e-5  /* two roots this close (relative): a multiple root, to be found otherwise */

typedef struct { double re, im; } cplx;

static cplx mul(cplx a, cplx b) { cplx r = {a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re}; return r; }

static cplx quotient(cplx a, cplx b) {  /* Smith's method, the branch as selects */
    int wide = fabs(b.re) >= fabs(b.im);
    double x = wide ? b.re : b.im, y = wide ? b.im : b.re;  /* the larger part, the other */
    double u = wide ? a.re : a.im, v = wide ? a.im : a.re;
    double rat = y / x, scl = 1.0 / (x + y * rat);
    double im = (v - u * rat) * scl;  /* b.re larger: (a.im - a.re rat) scl, else -(a.re - a.im rat) scl */
    cplx r = {(u + v * rat) * scl, wide ? im : -im};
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

/* The smallest squared distance between two of the roots r (inf for fewer than two; a NaN
 * distance is passed over, as fmin does). */
static double closest_pair(int n, const cplx *r) {
    double best = INFINITY;
    for (int j = 0; j < n; ++j)
        for (int k = j + 1; k < n; ++k) {
            double dr = r[j].re - r[k].re, di = r[j].im - r[k].im, d = dr * dr + di * di;
            if (d < best) best = d;
        }
    return best;
}

/* Whether two of the roots r are within MULTIPLE of the larger one's size: a multiple root, which
 * the iteration settles only to about the square root of the rounding (its stopping rule is met
 * anywhere within that distance, and where depends on the last bits of the start), while the
 * companion-matrix eigenvalues give it to about sqrt(eps) and the pair's mean to eps. */
static int near_multiple(int n, const cplx *r) {
    for (int j = 0; j < n; ++j)
        for (int k = j + 1; k < n; ++k) {
            double dr = r[j].re - r[k].re, di = r[j].im - r[k].im;
            double sj = r[j].re * r[j].re + r[j].im * r[j].im, sk = r[k].re * r[k].re + r[k].im * r[k].im;
            if (dr * dr + di * di <= MULTIPLE * MULTIPLE * (sj > sk ? sj : sk)) return 1;
        }
    return 0;
}

/* Newton's iteration on each root alone from the prediction (no coupling: no divisions by the
 * roots' differences), for a path whose steps are small against the roots' separation: 1 when
 * every root settled (as in aberth) and the roots stayed at least half as far apart as the
 * closest pair of the previous polynomial (no two converged onto one root), else 0 and the
 * caller runs aberth. The roots step together (each root's arithmetic as if alone; the
 * evaluations of all roots are one loop the compiler vectorises); *closest: the closest pair of
 * the roots found (squared), when 1. */
static int newton(const double *c, int n, cplx *r, double separation, double *closest, int *exact) {  /* separation squared */
    enum { LANES = 4 };  /* the roots still open, packed and padded to whole vectors (roots at 0) */
    double xr[MAX_DEGREE + LANES], xi[MAX_DEGREE + LANES], pr[MAX_DEGREE + LANES], pi[MAX_DEGREE + LANES];
    double dr[MAX_DEGREE + LANES], di[MAX_DEGREE + LANES], size[MAX_DEGREE + LANES], bound[MAX_DEGREE + LANES];
    /* A root that is the exact conjugate of one before it steps as its mirror image (the
     * iteration of a real polynomial is exactly symmetric: IEEE negation and rounding are), so
     * only the other is iterated, and the mirror copied at the end. */
    int open[MAX_DEGREE], mirror[MAX_DEGREE], n_open = 0;
    for (int j = 0; j < n; ++j) {
        mirror[j] = -1;
        for (int k = 0; k < j && r[j].im != 0.0; ++k)
            if (mirror[k] < 0 && r[k].re == r[j].re && r[k].im == -r[j].im) { mirror[j] = k; break; }
        if (mirror[j] < 0) open[n_open++] = j;
    }
    for (int step = 0; step < NEWTON_STEPS && n_open; ++step) {
        int padded = (n_open + LANES - 1) / LANES * LANES;
        for (int q = 0; q < n_open; ++q) { xr[q] = r[open[q]].re; xi[q] = r[open[q]].im; }
        for (int q = n_open; q < padded; ++q) { xr[q] = 0.0; xi[q] = 0.0; }
        for (int q = 0; q < padded; ++q) {
            pr[q] = c[0]; pi[q] = 0.0; dr[q] = 0.0; di[q] = 0.0;
            size[q] = sqrt(xr[q] * xr[q] + xi[q] * xi[q]); bound[q] = fabs(c[0]);
        }
        for (int k = 1; k <= n; ++k) {
            double ck = c[k], ak = fabs(c[k]);
            for (int block = 0; block < padded; block += LANES)
                for (int lane = 0; lane < LANES; ++lane) {  /* dp = dp r + p, p = p r + c_k (numpy's complex products) */
                    int q = block + lane;
                    double nr = (dr[q] * xr[q] - di[q] * xi[q]) + pr[q];
                    double ni = (dr[q] * xi[q] + di[q] * xr[q]) + pi[q];
                    double qr = (pr[q] * xr[q] - pi[q] * xi[q]) + ck;
                    double qi = pr[q] * xi[q] + pi[q] * xr[q];
                    dr[q] = nr; di[q] = ni; pr[q] = qr; pi[q] = qi;
                    bound[q] = bound[q] * size[q] + ak;
                }
        }
        int still = 0;
        for (int q = 0; q < n_open; ++q) {
            int j = open[q];
            if (pr[q] == 0.0 && pi[q] == 0.0) continue;  /* at a root: settled */
            double limit = 8.0 * EPS * bound[q];
            int rounding = pr[q] * pr[q] + pi[q] * pi[q] <= limit * limit;
            cplx p = {pr[q], pi[q]}, dp = {dr[q], di[q]}, offset = quotient(p, dp);
            if (!isfinite(offset.re) || !isfinite(offset.im)) return 0;
            r[j].re -= offset.re; r[j].im -= offset.im;
            if (!(rounding || settled_after(offset, r[j]))) open[still++] = j;
        }
        n_open = still;
    }
    if (n_open) return 0;
    int complex_roots = 0, mirrored = 0;
    for (int j = 0; j < n; ++j) {
        if (mirror[j] >= 0) { r[j].re = r[mirror[j]].re; r[j].im = -r[mirror[j]].im; ++mirrored; }
        complex_roots += r[j].im != 0.0;
    }
    *exact = complex_roots == 2 * mirrored;  /* every complex root in an exact conjugate pair */
    *closest = closest_pair(n, r);
    return *closest >= 0.25 * separation;  /* squared: half the distance */
}

/* The roots of a real polynomial as conjugate pairs and real roots: an imaginary part below
 * REAL_ROOT of the root's size is rounding (0), and each root above the real axis and its nearest
 * partner below become exact conjugates (their mean), as the eigenvalues of a real matrix are. */
static void conjugate_pairs(int n, cplx *r, int exact) {  /* exact: the complex roots are exact pairs */
    unsigned char paired[MAX_DEGREE] = {0};
    for (int j = 0; j < n; ++j)
        if (r[j].im * r[j].im <= REAL_ROOT * REAL_ROOT * (r[j].re * r[j].re + r[j].im * r[j].im)) {
            r[j].im = 0.0;
            paired[j] = 1;
        }
    if (exact) return;  /* each is its partner's nearest, and their mean is each of them */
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

/* Where a path stands: the roots of the last three polynomials (r the last), how many of them
 * are known (1 at a start), and the closest pair of r (squared; NaN when not known). */
typedef struct {
    cplx r[MAX_DEGREE], last[MAX_DEGREE], older[MAX_DEGREE];
    int known;
    double closest;
} Track;

static void track_start(Track *T, int n, const double *start) {
    for (int j = 0; j < n; ++j) { T->r[j].re = start[2 * j]; T->r[j].im = start[2 * j + 1]; }
    T->known = 1;
    T->closest = NAN;
}

/* One polynomial of a path: the roots of the monic row[0..n] from those before (T), into out;
 * the path moves on. 1 when settled, 0 when the caller must find the roots otherwise (T is then
 * unusable). */
static int path_step(const double *row, int n, Track *T, cplx *out) {
    /* predicted: each root's path extrapolated through the roots before (a parabola through the
     * last three, a line through two), so that each keeps its identity along the path */
    cplx predicted[MAX_DEGREE];
    for (int j = 0; j < n; ++j) {
        cplx r = T->r[j], l = T->last[j], o = T->older[j];
        if (T->known >= 3) {
            predicted[j].re = 3.0 * (r.re - l.re) + o.re; predicted[j].im = 3.0 * (r.im - l.im) + o.im;
        } else if (T->known == 2) {
            predicted[j].re = 2.0 * r.re - l.re; predicted[j].im = 2.0 * r.im - l.im;
        } else {
            predicted[j] = r;
        }
        out[j] = predicted[j];
        T->older[j] = l;
        T->last[j] = r;
    }
    T->known = T->known < 3 ? T->known + 1 : 3;
    double separation = isnan(T->closest) ? closest_pair(n, T->last) : T->closest;
    int exact = 0;
    if (!newton(row, n, out, separation, &T->closest, &exact)) {
        T->closest = NAN;
        exact = 0;  /* Aberth-Ehrlich's roots are paired by their distances */
        for (int j = 0; j < n; ++j) out[j] = predicted[j];
        if (!aberth(row, n, out)) {
            for (int j = 0; j < n; ++j) out[j] = T->last[j];  /* no prediction */
            if (!aberth(row, n, out)) return 0;
        }
    }
    if (near_multiple(n, out)) return 0;
    for (int j = 0; j < n; ++j) T->r[j] = out[j];
    conjugate_pairs(n, out, exact);  /* reported; the path goes on from the iterates */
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
    Track T;
    cplx out[MAX_DEGREE];
    double given[MAX_DEGREE + 1], row[MAX_DEGREE + 1];
    track_start(&T, n, start);
    for (int i = 0; i < count; ++i) {
        for (int k = 0; k <= n; ++k) given[k] = c[k * stride + i];
        if (!monic(given, n, row) || !path_step(row, n, &T, out)) return i;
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
 * order of loop.analysis.pole_order and the least-damped mode of report.sweep.least_damped_mode
 * (levtune_affine_path), and the Routh verdict of loop.polynomial.schur_stable
 * (levtune_affine_verdicts), each the numpy code's operations but for the magnitudes (ln|z| as
 * ln(x^2 + y^2)/2, |s| as sqrt(x^2 + y^2): within an ulp of hypot), with a conjugate's s taken from
 * its partner's (ln|z| and arg z are odd in Im z). The path is cut into segments, each started at
 * given roots (companion-matrix eigenvalues), so segments are independent: OpenMP threads take
 * whole segments, and the numbers do not depend on how many threads there are. */

#define ORDER_RESOLUTION 1e-10  /* loop.analysis.POLE_ORDER_RESOLUTION */
#define TWO_PI 6.283185307179586

typedef struct {
    int n;
    const double *a, *b, *k;   /* a, b: n+1 coefficients, highest power first; k: the path's gains */
    const long long *index;    /* the output row of each path position */
    double dt;                 /* > 0: sampled (w = z - 1); 0: continuous */
    double *z, *s;             /* (rows, n) interleaved re/im, ordered */
    double *zeta, *fn, *fd;
} AffinePath;

enum { VERDICT_LANES = 4 };  /* polynomials judged at once, one per vector lane */

/* loop.polynomial.hurwitz_stable of VERDICT_LANES polynomials, c[k][lane] (highest power first):
 * the Routh array's first column of one sign, each lane the scalar test's operations (the rows,
 * each the row two above less the pivot ratio times the row above); stops once every lane has
 * met a pivot that is not positive (its verdict is then decided). */
static void hurwitz_lanes(int n, double c[][VERDICT_LANES], unsigned char *verdict) {
    enum { L = VERDICT_LANES };
    double sign[L], ratio[L], rows[3][MAX_DEGREE / 2 + 2][L];
    double (*upper)[L] = rows[0], (*lower)[L] = rows[1], (*next)[L] = rows[2];
    int ok[L];
    for (int l = 0; l < L; ++l) {
        sign[l] = c[0][l] > 0.0 ? 1.0 : c[0][l] < 0.0 ? -1.0 : (c[0][l] == 0.0 ? 0.0 : NAN);
        ok[l] = sign[l] != 0.0;
    }
    int n_upper = 0, n_lower = 0;
    for (int k = 0; k <= n; k += 2, ++n_upper)
        for (int l = 0; l < L; ++l) upper[n_upper][l] = c[k][l] * sign[l];
    for (int k = 1; k <= n; k += 2, ++n_lower)
        for (int l = 0; l < L; ++l) lower[n_lower][l] = c[k][l] * sign[l];
    for (int step = 0; step < n && n_lower > 0; ++step) {
        int open = 0;
        for (int l = 0; l < L; ++l) {
            double pivot = lower[0][l];
            ok[l] &= pivot > 0.0;
            ratio[l] = upper[0][l] / pivot;
            open |= ok[l];
        }
        if (!open) break;
        int width = n_upper - 1, m = width < n_lower - 1 ? width : n_lower - 1;
        for (int i = 0; i < m; ++i)
            for (int l = 0; l < L; ++l) next[i][l] = upper[1 + i][l] - ratio[l] * lower[1 + i][l];
        for (int i = m; i < width; ++i)
            for (int l = 0; l < L; ++l) next[i][l] = upper[1 + i][l];
        double (*free_row)[L] = upper;
        upper = lower; n_upper = n_lower;
        lower = next; n_lower = width;
        next = free_row;
    }
    for (int l = 0; l < L; ++l) {
        for (int k = 0; k <= n; ++k) ok[l] &= isfinite(c[k][l]) != 0;
        verdict[l] = (unsigned char)ok[l];
    }
}

/* Whether a is before b in loop.analysis.pole_order (numpy's lexsort on these keys, stable):
 * the larger rounded real part, then the smaller |imaginary part|, then the positive one. */
static int before(const double *real, const double *imag, int a, int b) {
    if (real[a] != real[b]) return real[a] > real[b];
    if (fabs(imag[a]) != fabs(imag[b])) return fabs(imag[a]) < fabs(imag[b]);
    return imag[a] > imag[b];
}

/* The poles and the least-damped mode of one row from the roots w of its polynomial, at output
 * row `at` (the verdict: affine_verdicts). */
static void finish_row(const AffinePath *P, const cplx *w, long long at) {
    int n = P->n;
    double zr[MAX_DEGREE], zi[MAX_DEGREE], sr[MAX_DEGREE], si[MAX_DEGREE];
    double real[MAX_DEGREE], imag[MAX_DEGREE];
    unsigned char finite[MAX_DEGREE];
    int order[MAX_DEGREE];
    double magnitude[MAX_DEGREE], scale = 0.0;
    for (int j = 0; j < n; ++j) {
        zr[j] = P->dt ? w[j].re + 1.0 : w[j].re;
        zi[j] = w[j].im;
        int k = 0;  /* a conjugate of a root before: its s conjugated (ln|z|, arg z odd in Im z) */
        while (k < j && !(zi[j] != 0.0 && zr[k] == zr[j] && zi[k] == -zi[j])) ++k;
        if (k < j) {
            sr[j] = sr[k]; si[j] = -si[k]; magnitude[j] = magnitude[k];
        } else if (P->dt) {  /* ln|z| = ln(x^2 + y^2)/2 where that neither overflows nor underflows */
            double size2 = zr[j] * zr[j] + zi[j] * zi[j];
            sr[j] = (zi[j] == 0.0 ? log(fabs(zr[j])) : size2 > 1e-300 && size2 < 1e300 ? 0.5 * log(size2)
                     : log(hypot(zr[j], zi[j]))) / P->dt;
            si[j] = (zi[j] == 0.0 && zr[j] > 0.0 ? zi[j] : atan2(zi[j], zr[j])) / P->dt;  /* atan2(+-0, x > 0) */
            magnitude[j] = si[j] == 0.0 ? fabs(sr[j]) : sqrt(sr[j] * sr[j] + si[j] * si[j]);
        } else {
            sr[j] = zr[j]; si[j] = zi[j];
            magnitude[j] = si[j] == 0.0 ? fabs(sr[j]) : hypot(sr[j], si[j]);
        }
        finite[j] = isfinite(sr[j]) && isfinite(si[j]);
        if (finite[j] && magnitude[j] > scale) scale = magnitude[j];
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
        if (fabs(si[j]) > 1e-9 * (magnitude[j] > 1.0 ? magnitude[j] : 1.0)) {
            double zeta = -sr[j] / magnitude[j];
            if (i_osc < 0 || zeta < zeta_osc) { zeta_osc = zeta; i_osc = q; }
        }
        if (sr[j] > slowest) { slowest = sr[j]; i_real = q; }
    }
    int i = i_osc >= 0 ? i_osc : i_real;
    double pr = s[2 * i], pi = s[2 * i + 1], size = magnitude[order[i]];
    P->zeta[at] = any_finite && size > 0.0 ? -pr / size : NAN;
    P->fn[at] = any_finite ? size / TWO_PI : NAN;
    P->fd[at] = any_finite ? fabs(pi) / TWO_PI : NAN;
}

/* One segment: the path positions begin .. end-1, the first with the given roots, the rest
 * tracked. Returns the positions done after the first; it stops at one whose iteration does not
 * settle, leaving it to the caller (eigenvalues there, and the segment goes on from it). */
static long long affine_segment(const AffinePath *P, long long begin, long long end, const double *start) {
    int n = P->n;
    Track T;
    cplx out[MAX_DEGREE];
    double c[MAX_DEGREE + 1], row[MAX_DEGREE + 1];
    track_start(&T, n, start);
    for (int k = 0; k <= n; ++k) c[k] = P->a[k] + P->b[k] * P->k[begin];
    finish_row(P, T.r, P->index[begin]);
    for (long long i = begin + 1; i < end; ++i) {
        for (int k = 0; k <= n; ++k) c[k] = P->a[k] + P->b[k] * P->k[i];
        if (!monic(c, n, row) || !path_step(row, n, &T, out)) return i - begin - 1;
        finish_row(P, out, P->index[i]);
    }
    return end - begin - 1;
}

/* The rows of the segments g < segments of the path (positions begin[g] .. end[g]-1, first roots
 * start + 2 n g): done[g] the positions done after the first (end[g] - begin[g] - 1 when the whole
 * segment is done). 0, or -1 for a degree beyond MAX_DEGREE. */
int levtune_affine_path(int n, const double *a, const double *b, const double *k, const long long *index,
                        double dt, long long segments, const long long *begin, const long long *end,
                        const double *start, int threads, long long *done, double *z, double *s,
                        double *zeta, double *fn, double *fd) {
    if (n < 1 || n > MAX_DEGREE) return -1;
    AffinePath P = {n, a, b, k, index, dt, z, s, zeta, fn, fd};
#pragma omp parallel for num_threads(threads > 0 ? threads : 1) schedule(dynamic, 1)
    for (long long g = 0; g < segments; ++g)
        done[g] = affine_segment(&P, begin[g], end[g], start + 2 * n * g);
    return 0;
}

/* The verdicts of the path positions i < count (a + k[i] b, at output rows index[i]) by
 * loop.polynomial.schur_stable: the Routh test of the bilinear image when sampled (dt > 0), of the
 * polynomial itself when continuous; VERDICT_LANES positions at a time, OpenMP threads over them
 * (each verdict its own: the numbers do not depend on the threads). */
void levtune_affine_verdicts(int n, const double *a, const double *b, const double *k, const long long *index,
                             double dt, const double *bilinear, long long count, int threads,
                             unsigned char *stable) {
    enum { L = VERDICT_LANES };
    long long blocks = (count + L - 1) / L;
#pragma omp parallel for num_threads(threads > 0 ? threads : 1) schedule(dynamic, 256)
    for (long long block = 0; block < blocks; ++block) {
        double c[MAX_DEGREE + 1][L], q[MAX_DEGREE + 1][L];
        unsigned char verdict[L];
        long long at[L];
        for (int l = 0; l < L; ++l) {
            long long i = block * L + l;
            at[l] = i < count ? i : count - 1;  /* the last block padded with the last position */
        }
        for (int r = 0; r <= n; ++r)
            for (int l = 0; l < L; ++l) c[r][l] = a[r] + b[r] * k[at[l]];
        if (dt) {
            for (int r = 0; r <= n; ++r)
                for (int l = 0; l < L; ++l) {
                    double sum = 0.0;  /* the matrix is upper triangular */
                    for (int j = r; j <= n; ++j) sum += bilinear[r * (n + 1) + j] * c[j][l];
                    q[r][l] = sum;
                }
        } else {
            for (int r = 0; r <= n; ++r)
                for (int l = 0; l < L; ++l) q[r][l] = c[r][l];
        }
        hurwitz_lanes(n, q, verdict);
        for (int l = 0; l < L; ++l)
            if (block * L + l < count) stable[index[at[l]]] = verdict[l];
    }
}
