/* D-scaled upper bounds of mu for batches of 3 x 3 complex matrices (schedgen.analysis.margins).
 *
 * A transcription of the numpy code in mu.py (_osborne3, _scaled_gram3, _herm3_top_parts,
 * _top_pair3_scaled, mu_polish / _newton for q = 3), operation for operation in the same order,
 * one matrix at a time instead of batched: the numpy code is the reference and the test oracle
 * (kernel.py loads this file; tests/analysis/test_margin_kernel.py compares the two).
 *
 * Matrices are row-major interleaved complex128 (9 complex = 18 doubles per matrix). Complex
 * arithmetic is written out on (re, im) pairs as numpy does it (no C99 complex: its multiply
 * checks for infinities and would round differently from numpy's on nothing, but costs a call).
 * Compiled without fast-math and without contraction (kernel.py's flags), like compiled.py.
 */
#include <math.h>
#include <stddef.h>

typedef struct { double re, im; } cpx;

static inline cpx cmul(cpx a, cpx b) { cpx r = {a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re}; return r; }
static inline cpx cadd(cpx a, cpx b) { cpx r = {a.re + b.re, a.im + b.im}; return r; }
static inline cpx csub(cpx a, cpx b) { cpx r = {a.re - b.re, a.im - b.im}; return r; }
static inline cpx cconj(cpx a) { cpx r = {a.re, -a.im}; return r; }
static inline cpx cscale(cpx a, double s) { cpx r = {a.re * s, a.im * s}; return r; }
static inline double cabs2(cpx a) { return a.re * a.re + a.im * a.im; }
/* numpy's np.abs(z) ** 2 (hypot, then square) */
static inline double cabs_sq(cpx a) { double h = hypot(a.re, a.im); return h * h; }

/* np.maximum: NaN propagates */
static inline double npmax(double a, double b) { return isnan(a) || a > b ? a : b; }

static inline double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* _osborne3(M, sweeps=2): log of Osborne's scaling */
static void osborne3(const cpx *M, double *x) {
    double a[3][3];
    double amax = -INFINITY;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            if (i != j) {
                a[i][j] = cabs_sq(M[3 * i + j]);
                if (!isnan(amax) && !(a[i][j] <= amax)) amax = a[i][j]; /* np.maximum.reduce: NaN propagates */
            }
    double tiny = 1e-300 + 1e-24 * amax;
    double e[3] = {1.0, 1.0, 1.0};
    x[0] = x[1] = x[2] = 0.0;
    for (int s = 0; s < 2; s++)
        for (int i = 0; i < 3; i++) {
            int j = i == 0 ? 1 : 0, k = i == 2 ? 1 : 2;
            double row = a[i][j] / e[j] + a[i][k] / e[k];
            double col = a[j][i] * e[j] + a[k][i] * e[k];
            double v = 0.25 * log((col + tiny) / (row + tiny));
            x[i] = isnan(v) ? v : clip(v, -30.0, 30.0);
            e[i] = exp(2.0 * x[i]);
        }
}

/* _scaled_gram3: the six entries (g0, g4, g8 real; g1, g2, g5 complex), f2 = exp(2x), g = exp(-x) */
static void gram3(const cpx *M, const double *x, double *gd, cpx *go, double *f2, double *gi) {
    for (int i = 0; i < 3; i++) { f2[i] = exp(2.0 * x[i]); gi[i] = exp(-x[i]); }
    cpx w[3][3];
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++) w[i][k] = cscale(M[3 * i + k], f2[i]);
    for (int k = 0; k < 3; k++)
        gd[k] = (f2[0] * cabs_sq(M[k]) + f2[1] * cabs_sq(M[3 + k]) + f2[2] * cabs_sq(M[6 + k])) * (gi[k] * gi[k]);
    static const int KM[3][2] = {{0, 1}, {0, 2}, {1, 2}};
    for (int t = 0; t < 3; t++) {
        int k = KM[t][0], m = KM[t][1];
        cpx s = cadd(cadd(cmul(cconj(M[k]), w[0][m]), cmul(cconj(M[3 + k]), w[1][m])), cmul(cconj(M[6 + k]), w[2][m]));
        go[t] = cscale(s, gi[k] * gi[m]);
    }
}

/* _herm3_top_parts */
static double herm3_top(double g0, double g4, double g8, cpx g1, cpx g2, cpx g5) {
    double a = (g0 + g4 + g8) / 3.0;
    double b0 = g0 - a, b4 = g4 - a, b8 = g8 - a;
    double a1 = g1.re * g1.re + g1.im * g1.im, a2 = g2.re * g2.re + g2.im * g2.im, a5 = g5.re * g5.re + g5.im * g5.im;
    double pp = sqrt((b0 * b0 + b4 * b4 + b8 * b8 + 2.0 * (a1 + a2 + a5)) / 6.0);
    int safe = pp > 1e-150 * npmax(a, 1e-300);
    double s = safe ? pp : 1.0;
    cpx t = cmul(cmul(g1, g5), cconj(g2));
    double det = (b0 * b4 * b8 - b0 * a5 - b4 * a2 - b8 * a1 + 2.0 * t.re) / (s * s * s);
    double h = 0.5 * det;
    double phi = acos(isnan(h) ? h : clip(h, -1.0, 1.0)) / 3.0;
    double v = a + (safe ? 2.0 * pp * cos(phi) : 0.0);
    return isnan(v) ? v : (v > 0.0 ? v : 0.0);
}

static double sigma3_scaled(const cpx *M, const double *x) {
    double gd[3], f2[3], gi[3];
    cpx go[3];
    gram3(M, x, gd, go, f2, gi);
    return sqrt(herm3_top(gd[0], gd[1], gd[2], go[0], go[1], go[2]));
}

/* _top_pair3_scaled: returns 0 where the pair is ill-defined (numpy falls back to LAPACK's SVD) */
static int top_pair3(const cpx *M, const double *x, double *sig, double *g) {
    double gd[3], f2[3], gi[3];
    cpx go[3];
    gram3(M, x, gd, go, f2, gi);
    double lam = herm3_top(gd[0], gd[1], gd[2], go[0], go[1], go[2]);
    cpx r[3][3] = {
        {{gd[0] - lam, 0.0}, go[0], go[1]},
        {cconj(go[0]), {gd[1] - lam, 0.0}, go[2]},
        {cconj(go[1]), cconj(go[2]), {gd[2] - lam, 0.0}},
    };
    /* numpy keeps g0 - lam etc. as real arrays: a real times a complex is (re * x, re * y), which
       equals the complex product with a zero imaginary part except for signed zeros: same values */
    static const int PR[3][2] = {{0, 1}, {0, 2}, {1, 2}};
    cpx best[3];
    double nbest = 0.0;
    for (int p = 0; p < 3; p++) {
        const cpx *a = r[PR[p][0]], *b = r[PR[p][1]];
        cpx v[3] = {csub(cmul(a[1], b[2]), cmul(a[2], b[1])), csub(cmul(a[2], b[0]), cmul(a[0], b[2])),
                    csub(cmul(a[0], b[1]), cmul(a[1], b[0]))};
        double nv = ((0.0 + cabs2(v[0])) + cabs2(v[1])) + cabs2(v[2]);
        if (p == 0 || nv > nbest) { best[0] = v[0]; best[1] = v[1]; best[2] = v[2]; nbest = nv; }
    }
    double lm = npmax(lam, 1e-300) * 1e-10;
    double thr = lm * lm;
    thr = thr * thr;
    if (!(nbest > thr)) return 0;
    double inv = 1.0 / sqrt(nbest);
    for (int i = 0; i < 3; i++) best[i] = cscale(best[i], inv);
    double d[3];
    for (int i = 0; i < 3; i++) d[i] = sqrt(f2[i]);
    for (int i = 0; i < 3; i++) {
        cpx s = cadd(cadd(cmul(cscale(M[3 * i], gi[0]), best[0]), cmul(cscale(M[3 * i + 1], gi[1]), best[1])),
                     cmul(cscale(M[3 * i + 2], gi[2]), best[2]));
        cpx Mv = cscale(s, d[i]);
        g[i] = (Mv.re * Mv.re + Mv.im * Mv.im) / lam - (best[i].re * best[i].re + best[i].im * best[i].im);
    }
    *sig = sqrt(lam);
    return 1;
}

/* _newton.probe: bound, gradient (2) and symmetrized forward-difference Hessian (2 x 2) */
static int probe(const cpx *M, const double *x, double *sig, double *g, double *H) {
    const double h = 1e-4;
    double s0, s1, s2, g0[3], g1[3], g2[3];
    double x1[3] = {x[0] + h, x[1] + 0.0, x[2] + 0.0}, x2[3] = {x[0] + 0.0, x[1] + h, x[2] + 0.0};
    double x0[3] = {x[0] + 0.0, x[1] + 0.0, x[2] + 0.0};
    if (!top_pair3(M, x0, &s0, g0) || !top_pair3(M, x1, &s1, g1) || !top_pair3(M, x2, &s2, g2)) return 0;
    double Hr[2][2];
    for (int i = 0; i < 2; i++) { Hr[i][0] = (g1[i] - g0[i]) / h; Hr[i][1] = (g2[i] - g0[i]) / h; }
    H[0] = 0.5 * (Hr[0][0] + Hr[0][0]);
    H[1] = 0.5 * (Hr[0][1] + Hr[1][0]);
    H[2] = 0.5 * (Hr[1][0] + Hr[0][1]);
    H[3] = 0.5 * (Hr[1][1] + Hr[1][1]);
    *sig = s0;
    g[0] = g0[0];
    g[1] = g0[1];
    return 1;
}

/* _newton for one matrix from x (in place); returns 0 when a top pair was ill-defined */
static int newton3(const cpx *M, double *x, int iters, double rtol, const double *below, double *best) {
    double g[2], H[4];
    if (!probe(M, x, best, g, H)) return 0;
    double alpha = 1.0;
    for (int it = 0; it < iters; it++) {
        if (below && !(*best >= *below)) break;
        double det = H[0] * H[3] - H[1] * H[1];
        int pd = (H[0] > 0) && (det > 1e-12 * (H[0] * H[0] + H[3] * H[3]));
        double safe = pd ? det : 1.0;
        double d[2];
        if (pd) {
            d[0] = -(H[3] * g[0] - H[1] * g[1]) / safe;
            d[1] = -(H[0] * g[1] - H[1] * g[0]) / safe;
        } else {
            d[0] = -g[0];
            d[1] = -g[1];
        }
        double size = fmax(fabs(d[0]), fabs(d[1]));
        if (isnan(d[0]) || isnan(d[1])) size = NAN;
        double sc = 2.0 / fmax(size, 1e-300);
        sc = sc < 1.0 ? sc : (isnan(sc) ? sc : 1.0);
        d[0] *= sc;
        d[1] *= sc;
        double dec = -((g[0] * d[0]) + (g[1] * d[1])) * alpha;
        if (!(dec > rtol)) break;
        double xn[3] = {x[0] + alpha * d[0], x[1] + alpha * d[1], x[2]};
        double val, gn[2], Hn[4];
        if (!probe(M, xn, &val, gn, Hn)) return 0;
        if (val < *best) {
            x[0] = xn[0]; x[1] = xn[1]; x[2] = xn[2];
            *best = val;
            g[0] = gn[0]; g[1] = gn[1];
            for (int i = 0; i < 4; i++) H[i] = Hn[i];
            alpha = 1.0;
        } else {
            alpha *= 0.5;
            if (!(alpha > 1.0 / 16.0)) break;
        }
    }
    return 1;
}

/* mu_upper for 3 x 3: sigma_max of the Osborne-balanced matrix */
void mu3_upper(long K, const double *Mraw, double *out) {
    const cpx *M = (const cpx *)Mraw;
    for (long k = 0; k < K; k++) {
        double x[3];
        osborne3(M + 9 * k, x);
        out[k] = sigma3_scaled(M + 9 * k, x);
    }
}

/* mu_polish for 3 x 3. x0 (K x 3) may be NULL (Osborne start); below may be NULL. xout (K x 3)
 * receives the scalings. ok[k] = 0 where a top singular pair was ill-defined: the caller redoes
 * those matrices with numpy (LAPACK's SVD decides there). */
void mu3_polish(long K, const double *Mraw, const double *x0, int iters, double rtol, const double *below,
                int restart, double *out, double *xout, unsigned char *ok) {
    const cpx *M = (const cpx *)Mraw;
    for (long k = 0; k < K; k++) {
        const cpx *Mk = M + 9 * k;
        double *x = xout + 3 * k;
        if (x0 == NULL) {
            osborne3(Mk, x);
        } else {
            x[0] = x0[3 * k]; x[1] = x0[3 * k + 1]; x[2] = x0[3 * k + 2];
            if (restart) {
                double xo[3];
                osborne3(Mk, xo);
                if (sigma3_scaled(Mk, xo) < sigma3_scaled(Mk, x)) { x[0] = xo[0]; x[1] = xo[1]; x[2] = xo[2]; }
            }
        }
        ok[k] = (unsigned char)newton3(Mk, x, iters, rtol, below ? below + k : NULL, out + k);
    }
}
