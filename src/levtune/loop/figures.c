/* levtune loop figures: the compiled kernel of levtune.loop.figures._figures (the same algorithm,
 * one loop at a time instead of one step at a time over the batch).
 *
 * For each stable loop of a block: the return difference 1 + L = scale C(x)/O(x) by Horner's
 * rule in the delta variable x = e^(j w T) - 1 (sampled, T > 0) or x = j w (continuous) on the
 * block's log grid; the gain crossovers |L| = 1 refined by regula falsi with the Illinois rule
 * (phase margin, the smallest in magnitude, and the delay margin, the smallest over all
 * crossovers); the phase crossovers where L is real and negative and the ends z = -1 (w = inf)
 * and z = 1 (the gain interval); the peak of |1/(1 + L)| and the peak of the balanced sensitivity
 * |1 - L|/(2 |1 + L|) (the symmetric disk margin, Seiler, Packard and Gahinet 2020), each refined
 * by golden-section search around the grid's maximum. Complex arithmetic is written out as numpy
 * does it (products, Smith's quotient), so the figures agree with the numpy path to rounding.
 */
#include <math.h>
#include <stdlib.h>

#define PI 3.141592653589793  /* numpy.pi, the double nearest pi */

typedef struct { double re, im; } cplx;

#define MAX_COEFFICIENTS 64  /* per polynomial: degree 63, far beyond any as-run loop */

typedef struct {
    int n;               /* loops in the block */
    int n_closed, n_open;/* coefficients per polynomial (degree + 1) */
    const double *closed, *open; /* [k * n + i], the highest power first */
    const double *scale;
    const unsigned char *integrator;
    double dt;
    int grid_size;
    const double *omega;
    const double *Xr, *Xi; /* the points of the frequency axis at omega (point_at) */
    double k_lo, k_hi;
    int golden_steps, disk_steps, max_iter;
    double rtol;
    int peak_only;       /* the peak of |1/(1 + L)| alone (the other rows NaN) */
} Block;

static cplx mul(cplx a, cplx b) { cplx r = {a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re}; return r; }

/* numpy's complex quotient (Smith's method) */
static cplx quotient(cplx a, cplx b) {
    double br = fabs(b.re), bi = fabs(b.im);
    cplx r;
    if (br >= bi) {
        if (br == 0 && bi == 0) { r.re = a.re / br; r.im = a.im / br; return r; }
        double rat = b.im / b.re, scl = 1.0 / (b.re + b.im * rat);
        r.re = (a.re + a.im * rat) * scl; r.im = (a.im - a.re * rat) * scl;
    } else {
        double rat = b.re / b.im, scl = 1.0 / (b.im + b.re * rat);
        r.re = (a.re * rat + a.im) * scl; r.im = (a.im * rat - a.re) * scl;
    }
    return r;
}

static double magnitude(cplx a) { return hypot(a.re, a.im); }

static double sign(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : (x == 0 ? 0.0 : x)); }

/* the point of the frequency axis at w: 2j sin(wT/2) e^(j wT/2) sampled, j w continuous */
static cplx point_at(double w, double dt) {
    cplx x;
    if (dt == 0) { x.re = 0.0; x.im = w; return x; }
    double half = 0.5 * w * dt, s = sin(half), s2 = 2.0 * s;
    x.re = -(s2 * s); x.im = s2 * cos(half);
    return x;
}

static cplx horner(const double *c, int count, int n, int i, cplx x) {
    cplx v = {c[i], 0.0};
    for (int k = 1; k < count; ++k) { v = mul(v, x); v.re += c[k * n + i]; }
    return v;
}

/* 1 + L of loop i at w, as scale * C / O (the numpy path's pointwise order) */
static cplx one_plus_at(const Block *B, int i, double w) {
    cplx x = point_at(w, B->dt);
    cplx c = horner(B->closed, B->n_closed, B->n, i, x), o = horner(B->open, B->n_open, B->n, i, x);
    c.re *= B->scale[i]; c.im *= B->scale[i];
    return quotient(c, o);
}

static cplx loop_gain_at(const Block *B, int i, double w) { cplx g = one_plus_at(B, i, w); g.re -= 1.0; return g; }

static double balanced(cplx L) {
    if (isinf(L.re) || isinf(L.im)) return 0.5;
    cplx a = {1.0 - L.re, -L.im}, b = {1.0 + L.re, L.im};
    return magnitude(a) / (2.0 * magnitude(b));
}

enum { LOG_GAIN, PHASE, INV_RETURN, BALANCED };

static double value_at(const Block *B, int i, int what, double w) {
    cplx g = one_plus_at(B, i, w);
    if (what == INV_RETURN) return 1.0 / magnitude(g);
    cplx L = {g.re - 1.0, g.im};
    if (what == LOG_GAIN) return log(magnitude(L));
    if (what == PHASE) return L.im / magnitude(L);
    return balanced(L);
}

/* the root of value_at in the bracket [e^a, e^b] (frequency.refine_sign_changes) */
static double refine(const Block *B, int i, int what, double a, double b, double fa, double fb) {
    double side = 0.0;
    for (int step = 0; step < B->max_iter && b - a > B->rtol; ++step) {
        double x = (a * fb - b * fa) / (fb - fa);
        if (!((x > a) && (x < b) && (step < B->max_iter / 2))) x = 0.5 * (a + b);
        double fx = value_at(B, i, what, exp(x));
        int left = sign(fx) == sign(fa);
        if (left && side == 1) fb = 0.5 * fb;
        if (!left && side == -1) fa = 0.5 * fa;
        if (left) { a = x; fa = fx; } else { b = x; fb = fx; }
        side = left ? 1 : -1;
    }
    return exp(0.5 * (a + b));
}

/* the argmax of value_at over log w in [a, b] by golden section: (w, value) */
static void golden(const Block *B, int i, int what, double a, double b, int steps, double *w_out, double *v_out,
                   int log_round_trip) {
    const double r = (sqrt(5.0) - 1.0) / 2.0;
    double c = b - r * (b - a), d = a + r * (b - a);
    double fc = value_at(B, i, what, exp(c)), fd = value_at(B, i, what, exp(d));
    for (int k = 0; k < steps; ++k) {
        if (fc > fd) {
            b = d; d = c; c = b - r * (b - a);
            fd = fc; fc = value_at(B, i, what, exp(c));
        } else {
            a = c; c = d; d = a + r * (b - a);
            fc = fd; fd = value_at(B, i, what, exp(d));
        }
    }
    double w = exp(0.5 * (a + b));
    *w_out = w;
    *v_out = value_at(B, i, what, log_round_trip ? exp(log(w)) : w);
}

static double mod_2pi(double a) {
    const double b = 2.0 * PI;
    double m = fmod(a, b);
    if (m != 0) { if ((b < 0) != (m < 0)) m += b; } else m = copysign(0.0, b);
    return m;
}

/* out: 9 rows of n: phase margin [deg], crossover, delay margin, gain interval low and high,
 * Ms, where, disk margin alpha, where */
static double norm2(cplx a) { return a.re * a.re + a.im * a.im; }

/* the peak of |1/(1 + L)|: golden section around the grid's maximum (index peak), or at w = 0
 * where the loop has no integrator and 1/|1 + L(0)| is larger */
static void peak_sensitivity(const Block *B, int i, int peak, int integrator, double dc, double *w_ms, double *ms) {
    const int F = B->grid_size;
    golden(B, i, INV_RETURN, log(B->omega[peak > 0 ? peak - 1 : 0]), log(B->omega[peak + 1 < F ? peak + 1 : F - 1]),
           B->golden_steps, w_ms, ms, 0);
    double at_dc = integrator ? 0.0 : 1.0 / fabs(1.0 + dc);
    if (at_dc > *ms) { *ms = at_dc; *w_ms = 0.0; }
}

static void one_loop(const Block *B, int i, cplx *G, double *W, double *out) {
    const int F = B->grid_size, n = B->n;
    const double *omega = B->omega;
    const double scale = B->scale[i];
    const int integrator = B->integrator[i];
    /* the grid: 1 + L, and where |1/(1 + L)| and |1 - L|/|1 + L| are largest (squared: the
     * grid only locates; every figure comes from the pointwise evaluations of the refinement) */
    int peak = 0, worst = 0;
    double peak_value = INFINITY, worst_value = -INFINITY;
    double cc[MAX_COEFFICIENTS], oc[MAX_COEFFICIENTS];
    for (int k = 0; k < B->n_closed; ++k) cc[k] = B->closed[k * n + i];
    for (int k = 0; k < B->n_open; ++k) oc[k] = B->open[k * n + i];
    /* C conj(O)/|O|^2 rather than Smith's quotient, Horner's rule run over the whole grid at
     * each power (the loops over f have no branch, so the compiler vectorises them); the grid
     * only brackets and locates (below), to far better than its spacing */
    double *cr = W, *ci = W + F, *or_ = W + 2 * F, *oi = W + 3 * F;
    const double *xr = B->Xr, *xi = B->Xi;
    for (int f = 0; f < F; ++f) { cr[f] = cc[0]; ci[f] = 0.0; or_[f] = oc[0]; oi[f] = 0.0; }
    for (int k = 1; k < B->n_closed; ++k) {
        const double a = cc[k];
        for (int f = 0; f < F; ++f) {
            double t = cr[f] * xr[f] - ci[f] * xi[f];
            ci[f] = cr[f] * xi[f] + ci[f] * xr[f];
            cr[f] = t + a;
        }
    }
    for (int k = 1; k < B->n_open; ++k) {
        const double a = oc[k];
        for (int f = 0; f < F; ++f) {
            double t = or_[f] * xr[f] - oi[f] * xi[f];
            oi[f] = or_[f] * xi[f] + oi[f] * xr[f];
            or_[f] = t + a;
        }
    }
    for (int f = 0; f < F; ++f) {
        double q = scale / (or_[f] * or_[f] + oi[f] * oi[f]);
        G[f].re = (cr[f] * or_[f] + ci[f] * oi[f]) * q;
        G[f].im = (ci[f] * or_[f] - cr[f] * oi[f]) * q;
    }
    for (int f = 0; f < F; ++f) {
        double g2 = norm2(G[f]);
        if (g2 < peak_value) { peak_value = g2; peak = f; }
        cplx L = {G[f].re - 1.0, G[f].im}, minus = {1.0 - L.re, -L.im}, plus = {1.0 + L.re, L.im};
        double b2 = (isinf(L.re) || isinf(L.im)) ? 0.25 : norm2(minus) / norm2(plus);
        if (b2 > worst_value) { worst_value = b2; worst = f; }
    }
    double dc = integrator ? NAN : scale * B->closed[(B->n_closed - 1) * n + i] / B->open[(B->n_open - 1) * n + i] - 1.0;
    if (B->peak_only) {
        double w_ms, ms;
        peak_sensitivity(B, i, peak, integrator, dc, &w_ms, &ms);
        for (int r = 0; r < 9; ++r) out[r * n + i] = NAN;
        out[5 * n + i] = ms;
        out[6 * n + i] = w_ms;
        return;
    }
#define L_AT(f) ((cplx){G[f].re - 1.0, G[f].im})
    /* gain crossovers */
    double pm = INFINITY, wc = NAN, dm = INFINITY, best = INFINITY;
    for (int f = 0; f + 1 < F; ++f) {
        if (!(sign(norm2(L_AT(f)) - 1.0) * sign(norm2(L_AT(f + 1)) - 1.0) < 0)) continue;
        double w = refine(B, i, LOG_GAIN, log(omega[f]), log(omega[f + 1]), log(magnitude(L_AT(f))),
                          log(magnitude(L_AT(f + 1))));
        cplx l = loop_gain_at(B, i, w);
        double margin = atan2(-l.im, -l.re);
        if (fabs(margin) < best) { best = fabs(margin); pm = margin * (180.0 / PI); wc = w; }
        double delay = mod_2pi(margin) / w;
        if (delay < dm) dm = delay;
    }
    if (B->dt == 0 && fabs(scale - 1.0) > 1.0) dm = 0.0;  /* a delayed loop of neutral type */
    /* phase crossovers and the ends: the gain interval */
    double low = 0.0, high = INFINITY;
#define GAIN(k) do { double k_ = (k); if (k_ < 1.0 && k_ > low) low = k_; if (k_ > 1.0 && k_ < high) high = k_; } while (0)
    for (int f = 0; f + 1 < F; ++f) {
        if (!(sign(G[f].im) * sign(G[f + 1].im) < 0)) continue;
        double w = refine(B, i, PHASE, log(omega[f]), log(omega[f + 1]), G[f].im / magnitude(L_AT(f)),
                          G[f + 1].im / magnitude(L_AT(f + 1)));
        cplx l = loop_gain_at(B, i, w);
        if (l.re < 0) GAIN(-1.0 / l.re);
    }
    cplx end;
    if (B->dt) end = loop_gain_at(B, i, PI / B->dt); else { end.re = scale - 1.0; end.im = 0.0; }
    if (isfinite(end.re) && isfinite(end.im) && end.re < 0) GAIN(-1.0 / end.re);
    if (isfinite(dc) && dc < 0) GAIN(-1.0 / dc);
#undef GAIN
    double w_ms, ms;
    peak_sensitivity(B, i, peak, integrator, dc, &w_ms, &ms);
    /* disk margin */
    double w_dm, peak_dm;
    golden(B, i, BALANCED, log(omega[worst > 0 ? worst - 1 : 0]), log(omega[worst + 1 < F ? worst + 1 : F - 1]),
           B->disk_steps, &w_dm, &peak_dm, 1);
    double on_grid = balanced(loop_gain_at(B, i, omega[worst]));
    if (!(peak_dm >= on_grid)) { peak_dm = on_grid; w_dm = omega[worst]; }
    double alpha = peak_dm == -INFINITY ? NAN : 1.0 / peak_dm;
    cplx l0 = {dc, 0.0};
    double alpha_dc = 1.0 / balanced(l0);
    if (alpha_dc < alpha) { alpha = alpha_dc; w_dm = 0.0; }
    double row[9] = {pm, wc, dm, low < B->k_lo ? 0.0 : low, high > B->k_hi ? INFINITY : high, ms, w_ms, alpha, w_dm};
    for (int r = 0; r < 9; ++r) out[r * n + i] = row[r];
#undef L_AT
}

int levtune_figures(int n, int n_closed, const double *closed, int n_open, const double *open,
                    const double *scale, const unsigned char *integrator, double dt, int grid_size,
                    const double *omega, double k_lo, double k_hi, int golden_steps, int disk_steps,
                    int max_iter, double rtol, int peak_only, int threads, double *out) {
    double *X = malloc(sizeof(double) * 2 * (size_t)grid_size);
    if (!X) return 1;
    for (int f = 0; f < grid_size; ++f) { cplx x = point_at(omega[f], dt); X[f] = x.re; X[grid_size + f] = x.im; }
    Block B = {n, n_closed, n_open, closed, open, scale, integrator, dt, grid_size, omega, X, X + grid_size, k_lo,
               k_hi, golden_steps, disk_steps, max_iter, rtol, peak_only};
    int failed = 0;
#pragma omp parallel num_threads(threads > 0 ? threads : 1) reduction(|:failed)
    {
        cplx *G = malloc(sizeof(cplx) * (size_t)grid_size);
        double *W = malloc(sizeof(double) * 4 * (size_t)grid_size);
#pragma omp for schedule(static)
        for (int i = 0; i < n; ++i) {
            if (G && W) one_loop(&B, i, G, W, out); else failed = 1;
        }
        free(G);
        free(W);
    }
    free(X);
    return failed;
}
