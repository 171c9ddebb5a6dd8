/* levtune Eq. (40) poles: the compiled kernel of synthesis.roots.cubic_roots and of the pole
 * columns of synthesis.kc_sweep._eq40_rows, row by row, the same algorithm and the same operations
 * in the same order as the numpy code (numpy's NaN rules for minimum, maximum, clip and argmax):
 *
 *   one real root of the monic cubic s^3 + b s^2 + c s + d in closed form (Cardano, or the
 *   trigonometric form for three real roots), two Newton steps, deflation by Kahan's rule and
 *   the cancellation-free quadratic formula for the other two; then Fig. 11's branch order
 *   (column 0 the lone real pole, columns 1, 2 the pair; all real: leftmost, then the other two
 *   larger first), the dominant pole, the pair's damping and frequencies, the verdict.
 */
#include <math.h>

#define TWO_PI 6.283185307179586

static double nan_min(double a, double b) { return isnan(a) || isnan(b) ? NAN : (a <= b ? a : b); }
static double nan_max(double a, double b) { return isnan(a) || isnan(b) ? NAN : (a >= b ? a : b); }

/* synthesis.roots._real_cubic_root */
static double real_cubic_root(double b, double c, double d) {
    double b3 = b / 3.0;
    double p = c - b * b3;
    double q = d + b3 * (2.0 * b3 * b3 - c);
    double half_q = 0.5 * q, third_p = p / 3.0;
    double h = half_q * half_q + third_p * third_p * third_p;
    double sign_q = q < 0.0 ? -1.0 : 1.0;
    double t;
    if (h >= 0.0) {
        double big = -sign_q * cbrt(fabs(half_q) + sqrt(h));
        t = big != 0.0 ? big - third_p / big : 0.0;
    } else {  /* h < 0 or NaN */
        double r = sqrt(isnan(third_p) ? NAN : (-third_p > 0.0 ? -third_p : 0.0));
        double cos_arg = fabs(half_q) / (r * r * r);
        cos_arg = isnan(cos_arg) ? cos_arg : (cos_arg > 1.0 ? 1.0 : (cos_arg < -1.0 ? -1.0 : cos_arg));
        t = -sign_q * 2.0 * r * cos(acos(cos_arg) / 3.0);
    }
    double s = t - b3;
    for (int step = 0; step < 2; ++step) {
        double f = ((s + b) * s + c) * s + d;
        double fp = (3.0 * s + 2.0 * b) * s + c;
        s = fp != 0.0 ? s - f / fp : s;
    }
    return s;
}

/* Whether x^3 > y as numpy's x ** 3 (pow) decides it: by the product x x x where it is further
 * from y than the rounding of either (a few units in the last place), else by pow. */
static int larger_cube(double x, double y) {
    double cube = x * x * x, gap = cube - y;
    if (isfinite(cube) && fabs(gap) > 1e-14 * fabs(cube)) return gap > 0.0;
    return pow(x, 3.0) > y;
}

/* The poles columns of one row from the denominator a3 s^3 + a2 s^2 + a1 s + a0. */
static void row(const double *den, double *poles, unsigned char *all_real, double *dominant,
                unsigned char *stable, double *zeta, double *fn, double *fd) {
    double a3 = den[0], b = den[1] / a3, c = den[2] / a3, d = den[3] / a3;
    double s = real_cubic_root(b, c, d);
    /* synthesis.roots._deflate */
    double e, f;
    if (larger_cube(fabs(s), fabs(d))) {
        f = -d / s;
        e = (f - c) / s;
    } else {
        e = b + s;
        f = c + e * s;
    }
    /* synthesis.roots._monic_quadratic_parts */
    double disc = e * e - 4.0 * f;
    int real = disc >= 0.0;
    double root_disc = sqrt(fabs(disc));
    double q = -0.5 * (e + copysign(root_disc, e));
    double other = q != 0.0 ? f / q : 0.0;
    double hi = nan_max(q, other), lo = nan_min(q, other), half_e = -0.5 * e;
    double im = real ? 0.0 : 0.5 * root_disc;
    double p0 = s, p1 = real ? hi : half_e, p2 = real ? lo : half_e;
    double i0 = s - s, i1 = im, i2 = 0.0 - im;
    /* synthesis.kc_sweep._eq40_rows: Fig. 11's order */
    int all = i1 == 0.0;
    double r0 = all ? nan_min(p0, p2) : p0;
    double r1 = all ? nan_max(p0, p1) : p1;
    double r2 = all ? nan_min(nan_max(p0, p2), p1) : p2;  /* np.clip(p0, p2, p1) */
    double re[3] = {r0, r1, r2}, imag[3] = {i0, i1, i2};
    for (int k = 0; k < 3; ++k) { poles[2 * k] = re[k]; poles[2 * k + 1] = imag[k]; }
    int dom = 0;  /* np.argmax: the first maximum, or the first NaN */
    for (int k = 0; k < 3 && !isnan(re[dom]); ++k)
        if (isnan(re[k]) || re[k] > re[dom]) dom = k;
    dominant[0] = re[dom]; dominant[1] = imag[dom];
    *all_real = (unsigned char)all;
    *stable = (unsigned char)(r0 < 0.0 && r1 < 0.0 && r2 < 0.0);
    double wn = all ? NAN : hypot(r1, i1);
    *zeta = -r1 / wn;
    *fn = wn / TWO_PI;
    *fd = all ? NAN : i1 / TWO_PI;
}

/* Rows i < count of den (count x 4, highest power first) into poles (count x 3, interleaved
 * re/im), all_real, dominant (interleaved), stable, cl_zeta, cl_fn, cl_fd. */
void levtune_eq40_poles(long count, const double *den, double *poles, unsigned char *all_real,
                        double *dominant, unsigned char *stable, double *zeta, double *fn, double *fd) {
    for (long i = 0; i < count; ++i)
        row(den + 4 * i, poles + 6 * i, all_real + i, dominant + 2 * i, stable + i, zeta + i, fn + i, fd + i);
}
