/* The margins' per-point kernel (schedgen.analysis.margins; loaded by kernel.py with ctypes).
 *
 * The numpy code of mu.py (_osborne3, _scaled_gram3, _herm3_top_parts, _top_pair3_scaled,
 * mu_polish / _newton for q = 3), frequency.py (peak_refine, illinois) and compute.py (the modal
 * sensitivities, the coarse scans, polish_peak), one matrix, point or bracket at a time instead
 * of batched, with the same steps and tests. The arithmetic is rearranged only where the result
 * is the same to rounding (noted where it is); the numpy code is the reference and the test
 * oracle (tests/analysis/test_margin_kernel.py).
 *
 * Matrices are row-major interleaved complex128 (9 complex = 18 doubles per matrix). Complex
 * arithmetic is written out on (re, im) pairs as numpy does it (no C99 complex: its multiply
 * checks for infinities at the cost of a call). Compiled without fast-math and without
 * contraction (kernel.py's FLAGS), so the compiler never reorders the arithmetic.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

typedef struct { double re, im; } cpx;

static inline cpx cmul(cpx a, cpx b) { cpx r = {a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re}; return r; }
static inline cpx cadd(cpx a, cpx b) { cpx r = {a.re + b.re, a.im + b.im}; return r; }
static inline cpx csub(cpx a, cpx b) { cpx r = {a.re - b.re, a.im - b.im}; return r; }
static inline cpx cconj(cpx a) { cpx r = {a.re, -a.im}; return r; }
static inline cpx cscale(cpx a, double s) { cpx r = {a.re * s, a.im * s}; return r; }
static inline double cabs2(cpx a) { return a.re * a.re + a.im * a.im; }

/* np.maximum: NaN propagates */
static inline double npmax(double a, double b) { return isnan(a) || a > b ? a : b; }

static inline double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* _osborne3(M, sweeps=2): Osborne's scaling as e_i = d_i^2 = exp(2 x_i). numpy's step
 * x_i = clip(log(col / row) / 4, -30, 30), e_i = exp(2 x_i) is written e_i = clip(sqrt(col / row),
 * e^-60, e^60) (the same to rounding, without a logarithm and an exponential per step). */
static void osborne3e(const cpx *M, double *e) {
    double a[3][3];
    double amax = -INFINITY;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            if (i != j) {
                a[i][j] = cabs2(M[3 * i + j]);
                if (!isnan(amax) && !(a[i][j] <= amax)) amax = a[i][j]; /* np.maximum.reduce: NaN propagates */
            }
    double tiny = 1e-300 + 1e-24 * amax;
    const double lo = 8.75651076269652e-27, hi = 1.1420073898156842e26; /* exp(-60), exp(60) */
    e[0] = e[1] = e[2] = 1.0;
    for (int s = 0; s < 2; s++)
        for (int i = 0; i < 3; i++) {
            int j = i == 0 ? 1 : 0, k = i == 2 ? 1 : 2;
            double row = a[i][j] / e[j] + a[i][k] / e[k];
            double col = a[j][i] * e[j] + a[k][i] * e[k];
            double v = sqrt((col + tiny) / (row + tiny));
            e[i] = isnan(v) ? v : clip(v, lo, hi);
        }
}

/* the log-scaling x (mu_polish's starting point) */
static void osborne3(const cpx *M, double *x) {
    double e[3];
    osborne3e(M, e);
    for (int i = 0; i < 3; i++) x[i] = 0.5 * log(e[i]);
}

/* _scaled_gram3: the six entries (g0, g4, g8 real; g1, g2, g5 complex) from f2 = d^2, gi = 1 / d */
static void gram3f(const cpx *M, const double *f2, const double *gi, double *gd, cpx *go) {
    cpx w[3][3];
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++) w[i][k] = cscale(M[3 * i + k], f2[i]);
    for (int k = 0; k < 3; k++)
        gd[k] = (f2[0] * cabs2(M[k]) + f2[1] * cabs2(M[3 + k]) + f2[2] * cabs2(M[6 + k])) * (gi[k] * gi[k]);
    static const int KM[3][2] = {{0, 1}, {0, 2}, {1, 2}};
    for (int t = 0; t < 3; t++) {
        int k = KM[t][0], m = KM[t][1];
        cpx s = cadd(cadd(cmul(cconj(M[k]), w[0][m]), cmul(cconj(M[3 + k]), w[1][m])), cmul(cconj(M[6 + k]), w[2][m]));
        go[t] = cscale(s, gi[k] * gi[m]);
    }
}

/* the same from x: d = exp(x) */
static void gram3(const cpx *M, const double *x, double *gd, cpx *go, double *f2, double *gi, double *d) {
    for (int i = 0; i < 3; i++) { d[i] = exp(x[i]); f2[i] = d[i] * d[i]; gi[i] = 1.0 / d[i]; }
    gram3f(M, f2, gi, gd, go);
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
    double gd[3], f2[3], gi[3], d[3];
    cpx go[3];
    gram3(M, x, gd, go, f2, gi, d);
    return sqrt(herm3_top(gd[0], gd[1], gd[2], go[0], go[1], go[2]));
}

/* sigma_max(D M D^-1) with e = d^2 */
static double sigma3_e(const cpx *M, const double *e) {
    double gd[3], gi[3];
    cpx go[3];
    for (int i = 0; i < 3; i++) gi[i] = 1.0 / sqrt(e[i]);
    gram3f(M, e, gi, gd, go);
    return sqrt(herm3_top(gd[0], gd[1], gd[2], go[0], go[1], go[2]));
}

/* _top_pair3_scaled: returns 0 where the pair is ill-defined (numpy falls back to LAPACK's SVD) */
static int top_pair3_d(const cpx *M, const double *d, double *sig, double *g) {
    double gd[3], f2[3], gi[3];
    cpx go[3];
    for (int i = 0; i < 3; i++) { f2[i] = d[i] * d[i]; gi[i] = 1.0 / d[i]; }
    gram3f(M, f2, gi, gd, go);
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
    /* D = exp(x) and the shifted exp(x + h e_i) = exp(x) exp(h): equal to rounding */
    double eh = exp(h);
    double d0[3] = {exp(x[0]), exp(x[1]), exp(x[2])};
    double d1[3] = {d0[0] * eh, d0[1], d0[2]}, d2[3] = {d0[0], d0[1] * eh, d0[2]};
    if (!top_pair3_d(M, d0, &s0, g0) || !top_pair3_d(M, d1, &s1, g1) || !top_pair3_d(M, d2, &s2, g2)) return 0;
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
void mu3_upper(int64_t K, const double *Mraw, double *out) {
    const cpx *M = (const cpx *)Mraw;
    for (int64_t k = 0; k < K; k++) {
        double e[3];
        osborne3e(M + 9 * k, e);
        out[k] = sigma3_e(M + 9 * k, e);
    }
}

/* mu_polish for 3 x 3. x0 (K x 3) may be NULL (Osborne start); below may be NULL. xout (K x 3)
 * receives the scalings. ok[k] = 0 where a top singular pair was ill-defined: the caller redoes
 * those matrices with numpy (LAPACK's SVD decides there). */
void mu3_polish(int64_t K, const double *Mraw, const double *x0, int iters, double rtol, const double *below,
                int restart, double *out, double *xout, unsigned char *ok) {
    const cpx *M = (const cpx *)Mraw;
    for (int64_t k = 0; k < K; k++) {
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

/* ---- the closed loop's modal form (compute.py's _ClosedLoop) and the searches on it ----------
 *
 * S(jw) = I + sum_k (C V)_:k (V^-1 B)_k: / (jw - lambda_k) for the input (which = 0, q = m) and
 * output (which = 1, q = n) break points, q <= 3. The searches are frequency.py's peak_refine and
 * illinois and compute.py's polish_peak, one bracket at a time (the numpy versions run the same
 * steps on every active bracket at once; a bracket's steps never depend on another's).
 */

typedef struct {
    int64_t nz, m, n;      /* closed-loop order, inputs, states */
    const cpx *lam;     /* (P, nz) closed-loop poles */
    const cpx *CV[2];   /* (P, q, nz) */
    const cpx *VB[2];   /* (P, nz, q) */
    double cs;          /* (sigma - 1) / 2, the disk skew's shift */
} modal_t;

/* numpy's complex division (Smith's method, as in its loops) */
static inline cpx cdiv(cpx a, cpx b) {
    double abr = fabs(b.re), abi = fabs(b.im);
    cpx r;
    if (abr >= abi) {
        if (abr == 0.0 && abi == 0.0) { r.re = a.re / abr; r.im = a.im / abi; return r; }
        double rat = b.im / b.re, scl = 1.0 / (b.re + b.im * rat);
        r.re = (a.re + a.im * rat) * scl;
        r.im = (a.im - a.re * rat) * scl;
    } else {
        double rat = b.re / b.im, scl = 1.0 / (b.im + b.re * rat);
        r.re = (a.re * rat + a.im) * scl;
        r.im = (a.im * rat - a.re) * scl;
    }
    return r;
}

#define NZ_MAX 64

/* r_k = 1 / (jw - lambda_k) */
static void resolvent(const modal_t *md, int64_t p, double w, cpx *r) {
    const cpx *lam = md->lam + p * md->nz;
    for (int64_t k = 0; k < md->nz; k++) {
        /* 1 / d = conj(d) / |d|^2: numpy's Smith division to rounding (|d| >= |Re lambda| > 0
           for a stable pole), with one division */
        double dr = 0.0 - lam[k].re, di = w - lam[k].im;
        double inv = 1.0 / (dr * dr + di * di);
        r[k].re = dr * inv;
        r[k].im = -di * inv;
    }
}

static inline int64_t qof(const modal_t *md, int which) { return which ? md->n : md->m; }

/* S_ii */
static cpx s_entry(const modal_t *md, int which, int64_t p, int64_t i, const cpx *r) {
    int64_t q = qof(md, which), nz = md->nz;
    const cpx *CV = md->CV[which] + p * q * nz, *VB = md->VB[which] + p * nz * q;
    cpx s = {0.0, 0.0};
    for (int64_t k = 0; k < nz; k++) s = cadd(s, cmul(cmul(CV[i * nz + k], r[k]), VB[k * q + i]));
    s.re += 1.0;
    return s;
}

/* S (q x q, row-major); plus cs I with shift (numpy's S + c_skew * eye: (1 + sum) + cs) */
static void s_full(const modal_t *md, int which, int64_t p, const cpx *r, cpx *S, int shift) {
    int64_t q = qof(md, which), nz = md->nz;
    const cpx *CV = md->CV[which] + p * q * nz, *VB = md->VB[which] + p * nz * q;
    for (int64_t i = 0; i < q; i++)
        for (int64_t j = 0; j < q; j++) {
            cpx s = {0.0, 0.0};
            for (int64_t k = 0; k < nz; k++) s = cadd(s, cmul(cmul(CV[i * nz + k], r[k]), VB[k * q + j]));
            if (i == j) {
                s.re += 1.0;
                if (shift) s.re += md->cs;
            }
            S[i * q + j] = s;
        }
}

/* mu.py's mu_upper (Osborne) for q <= 3 */
static double mu_osb(const cpx *M, int64_t q) {
    if (q == 1) return sqrt(cabs2(M[0])); /* numpy's hypot, to rounding (entries of order one) */
    if (q == 2) {
        cpx a = M[0], b = M[3], c = M[1], d = M[2];
        cpx cd = cmul(c, d);
        double f2 = a.re * a.re + a.im * a.im + b.re * b.re + b.im * b.im + 2.0 * sqrt(cabs2(cd));
        cpx det = csub(cmul(a, b), cd);
        double det2 = det.re * det.re + det.im * det.im;
        double disc = f2 * f2 - 4.0 * det2;
        return sqrt(0.5 * (f2 + sqrt(isnan(disc) || disc > 0.0 ? disc : 0.0)));
    }
    double e[3];
    osborne3e(M, e);
    return sigma3_e(M, e);
}

/* mu_osb for 3 x 3 on LANES matrices at once: the same operations, interleaved, so that the
 * long dependency chains of Osborne's sweeps (a division and a square root per step) of
 * independent matrices overlap in the pipeline. */
#define LANES 4
static void mu3_lanes(const cpx (*M)[9], double *out) {
    double a[LANES][3][3], e[LANES][3], tiny[LANES];
    for (int l = 0; l < LANES; l++) {
        double amax = -INFINITY;
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                if (i != j) {
                    a[l][i][j] = cabs2(M[l][3 * i + j]);
                    if (!isnan(amax) && !(a[l][i][j] <= amax)) amax = a[l][i][j];
                }
        tiny[l] = 1e-300 + 1e-24 * amax;
        e[l][0] = e[l][1] = e[l][2] = 1.0;
    }
    const double lo = 8.75651076269652e-27, hi = 1.1420073898156842e26;
    for (int s = 0; s < 2; s++)
        for (int i = 0; i < 3; i++) {
            int j = i == 0 ? 1 : 0, k = i == 2 ? 1 : 2;
            for (int l = 0; l < LANES; l++) {
                double row = a[l][i][j] / e[l][j] + a[l][i][k] / e[l][k];
                double col = a[l][j][i] * e[l][j] + a[l][k][i] * e[l][k];
                double v = sqrt((col + tiny[l]) / (row + tiny[l]));
                e[l][i] = isnan(v) ? v : clip(v, lo, hi);
            }
        }
    /* sigma3_e and herm3_top, step by step over the lanes */
    double gd[LANES][3], av[LANES], pp[LANES], h[LANES];
    cpx go[LANES][3];
    int safe[LANES];
    for (int l = 0; l < LANES; l++) {
        double gi[3];
        for (int i = 0; i < 3; i++) gi[i] = 1.0 / sqrt(e[l][i]);
        gram3f(M[l], e[l], gi, gd[l], go[l]);
    }
    for (int l = 0; l < LANES; l++) {
        double g0 = gd[l][0], g4 = gd[l][1], g8 = gd[l][2];
        cpx g1 = go[l][0], g2 = go[l][1], g5 = go[l][2];
        double a = (g0 + g4 + g8) / 3.0;
        double b0 = g0 - a, b4 = g4 - a, b8 = g8 - a;
        double a1 = g1.re * g1.re + g1.im * g1.im, a2 = g2.re * g2.re + g2.im * g2.im, a5 = g5.re * g5.re + g5.im * g5.im;
        double p_ = sqrt((b0 * b0 + b4 * b4 + b8 * b8 + 2.0 * (a1 + a2 + a5)) / 6.0);
        safe[l] = p_ > 1e-150 * npmax(a, 1e-300);
        double sc = safe[l] ? p_ : 1.0;
        cpx t = cmul(cmul(g1, g5), cconj(g2));
        double det = (b0 * b4 * b8 - b0 * a5 - b4 * a2 - b8 * a1 + 2.0 * t.re) / (sc * sc * sc);
        double hh = 0.5 * det;
        h[l] = isnan(hh) ? hh : clip(hh, -1.0, 1.0);
        av[l] = a;
        pp[l] = p_;
    }
    for (int l = 0; l < LANES; l++) {
        double v = av[l] + (safe[l] ? 2.0 * pp[l] * cos(acos(h[l]) / 3.0) : 0.0);
        out[l] = sqrt(isnan(v) ? v : (v > 0.0 ? v : 0.0));
    }
}

/* The coarse sweep runs over blocks of CB frequencies of a point, stage by stage: the
 * sensitivities of the block, then the crossing functions of all its diagonal entries, then the
 * Osborne bounds. Each stage is a short loop of independent iterations, so the latency chains
 * of one frequency (a division, square roots, a logarithm) overlap with the next frequency's
 * (one frequency's whole chain at a time left the pipeline waiting). Every value is computed by
 * the same operations in the same order as before: the same bits. */
#define CB 8

/* One break point's sensitivity S at one frequency from the residue matrices R (nz of q x q) and
 * the resolvent r; the diagonal S_ii into d and S + cs I into S. Inlined with q a constant
 * (m_coarse's switch) so that the loops over the q x q entries unroll. The diagonal is formed in
 * registers and then stored (adding 1 to S's stored real part and reading the entry back as a
 * pair stalled the store forwarding). */
static inline __attribute__((always_inline)) void coarse_S(int64_t q, int64_t nz, const cpx *R, const cpx *r, double cs,
                                                           cpx *S, cpx *d) {
    int64_t qq = q * q;
    double Sr[9] = {0.0}, Si[9] = {0.0};
    for (int64_t k = 0; k < nz; k++) {
        const cpx *Rk = R + k * qq;
        double rr = r[k].re, ri = r[k].im;
        for (int64_t ij = 0; ij < qq; ij++) {
            Sr[ij] += rr * Rk[ij].re - ri * Rk[ij].im;
            Si[ij] += rr * Rk[ij].im + ri * Rk[ij].re;
        }
    }
    for (int64_t ij = 0; ij < qq; ij++) { S[ij].re = Sr[ij]; S[ij].im = Si[ij]; }
    for (int64_t i = 0; i < q; i++) {
        cpx di = {Sr[i * q + i] + 1.0, Si[i * q + i]};
        d[i] = di;
        S[i * q + i].re = di.re + cs;
    }
}

/* compute.py's coarse functions of cnt consecutive diagonal entries d = S_ii: the crossing
 * functions log |L| and Im L / |L| (L = 1 / d - 1), whether Re L < 0, and the disk peak function
 * |d + cs|; in two passes, the arithmetic, then the logarithms.
 *
 * 1 / d = conj(d) / |d|^2 and log |L| = log(|L|^2) / 2: equal to numpy's Smith division, hypot
 * and log to rounding, with fewer divisions and no hypot (S_ii is of order one). The scans use
 * log |L| only for its sign and within ln 10 of 0 (compute.py's near misses): outside
 * 1e-2 < |L| < 1e2 (ln 100 from 0) it is written as +-1000 (its sign kept, finite), and
 * compute.py recomputes the values it reads there. */
static void crossing_parts(int64_t cnt, const cpx *d, double cs, double *fg, double *fp, unsigned char *neg, double *disk) {
    double mag2v[CB * 3];
    for (int64_t t = 0; t < cnt; t++) {
        double inv = 1.0 / (d[t].re * d[t].re + d[t].im * d[t].im);
        double Lre = d[t].re * inv - 1.0, Lim = -d[t].im * inv;
        double mag2 = Lre * Lre + Lim * Lim;
        mag2v[t] = mag2;
        fp[t] = Lim / sqrt(mag2);
        neg[t] = Lre < 0;
        double re = d[t].re + cs;
        disk[t] = sqrt(re * re + d[t].im * d[t].im);
    }
    for (int64_t t = 0; t < cnt; t++) {
        double mag2 = mag2v[t];
        if (mag2 > 1e-4 && mag2 < 1e4) fg[t] = 0.5 * log(mag2);
        else if (isfinite(mag2) && mag2 > 0.0) fg[t] = mag2 > 1.0 ? 1000.0 : -1000.0;
        else fg[t] = 0.5 * log(mag2); /* 0, inf, NaN: as numpy */
    }
}

/* The coarse grid: S_I and S_O diagonals and Osborne bounds at P points' F frequencies each, and
 * each diagonal entry's crossing_parts (fg, fp, neg, disk: [0] input (P, F, m), [1] output). */
void m_coarse(const modal_t *md, int64_t P, const int64_t *pts, int64_t F, const double *W, double *dIraw, double *dOraw,
              double *muI, double *muO, double *fgI, double *fpI, unsigned char *negI, double *dkI,
              double *fgO, double *fpO, unsigned char *negO, double *dkO) {
    cpx *dI = (cpx *)dIraw, *dO = (cpx *)dOraw;
    int64_t m = md->m, n = md->n;
    int64_t nz = md->nz;
    cpx r[NZ_MAX], R[2][NZ_MAX * 9], Sb[2][CB][9];
    cpx lane[2][LANES][9];
    double *lane_out[2][LANES], lane_val[LANES];
    int nl[2] = {0, 0};
    for (int64_t a = 0; a < P; a++) {
        /* residue matrices W_k = (C V)_:k (V^-1 B)_k: once per point (compute.py's grid) */
        for (int which = 0; which < 2; which++) {
            int64_t q = qof(md, which);
            const cpx *CV = md->CV[which] + pts[a] * q * nz, *VB = md->VB[which] + pts[a] * nz * q;
            for (int64_t k = 0; k < nz; k++)
                for (int64_t i = 0; i < q; i++)
                    for (int64_t j = 0; j < q; j++) R[which][(k * q + i) * q + j] = cmul(CV[i * nz + k], VB[k * q + j]);
        }
        for (int64_t f0 = 0; f0 < F; f0 += CB) {
            int64_t nb = F - f0 < CB ? F - f0 : CB, pf0 = a * F + f0;
            for (int64_t l = 0; l < nb; l++) {
                resolvent(md, pts[a], W[pf0 + l], r);
                cpx *d0 = dI + (pf0 + l) * m, *d1 = dO + (pf0 + l) * n;
                switch (m) {
                    case 1: coarse_S(1, nz, R[0], r, md->cs, Sb[0][l], d0); break;
                    case 2: coarse_S(2, nz, R[0], r, md->cs, Sb[0][l], d0); break;
                    default: coarse_S(3, nz, R[0], r, md->cs, Sb[0][l], d0); break;
                }
                switch (n) {
                    case 1: coarse_S(1, nz, R[1], r, md->cs, Sb[1][l], d1); break;
                    case 2: coarse_S(2, nz, R[1], r, md->cs, Sb[1][l], d1); break;
                    default: coarse_S(3, nz, R[1], r, md->cs, Sb[1][l], d1); break;
                }
            }
            crossing_parts(nb * m, dI + pf0 * m, md->cs, fgI + pf0 * m, fpI + pf0 * m, negI + pf0 * m, dkI + pf0 * m);
            crossing_parts(nb * n, dO + pf0 * n, md->cs, fgO + pf0 * n, fpO + pf0 * n, negO + pf0 * n, dkO + pf0 * n);
            for (int which = 0; which < 2; which++) {
                int64_t q = qof(md, which);
                double *mu = (which ? muO : muI) + pf0;
                if (q != 3) {
                    for (int64_t l = 0; l < nb; l++) mu[l] = mu_osb(Sb[which][l], q);
                    continue;
                }
                for (int64_t l = 0; l < nb; l++) {
                    for (int t = 0; t < 9; t++) lane[which][nl[which]][t] = Sb[which][l][t];
                    lane_out[which][nl[which]] = mu + l;
                    if (++nl[which] == LANES) {
                        mu3_lanes((const cpx (*)[9])lane[which], lane_val);
                        for (int k = 0; k < LANES; k++) *lane_out[which][k] = lane_val[k];
                        nl[which] = 0;
                    }
                }
            }
        }
    }
    for (int which = 0; which < 2; which++)
        for (int l = 0; l < nl[which]; l++) *lane_out[which][l] = mu_osb(lane[which][l], 3);
}

/* The functions searched: code 0 log|L_i|, 1 Im L_i / |L_i| (L_i = 1 / S_ii - 1, compute.py's
 * crossing_function), 2 |S_ii + cs| (fpeak, loop at a time), 3 mu_upper(S + cs I) (fpeak, all
 * loops); kind 0 input, 1 output; at w = exp(t). */
static double feval(const modal_t *md, int code, int kind, int64_t p, int64_t ch, double t) {
    cpx r[NZ_MAX];
    double w = exp(t);
    resolvent(md, p, w, r);
    if (code == 3) {
        cpx S[9];
        s_full(md, kind, p, r, S, 1);
        return mu_osb(S, qof(md, kind));
    }
    cpx s = s_entry(md, kind, p, ch, r);
    if (code == 2) return sqrt((s.re + md->cs) * (s.re + md->cs) + s.im * s.im);
    cpx one = {1.0, 0.0};
    cpx L = cdiv(one, s);
    L.re -= 1.0;
    double mag = hypot(L.re, L.im);
    return code == 1 ? L.im / mag : log(mag);
}

/* frequency.py's peak_refine for one bracket (x, f: 3 each, in place; the peak is x[1], f[1]) */
typedef double (*fun_t)(void *ctx, double t, int *fail);

static int refine(fun_t fun, void *ctx, double *x, double *f, int iters, double ftol) {
    if (!(x[2] - x[0] > 1e-10)) return 1;
    for (int it = 0; it < iters; it++) {
        double x1 = x[0], x2 = x[1], x3 = x[2], f1 = f[0], f2 = f[1], f3 = f[2];
        double a = (x2 - x1) * (f2 - f3), b = (x2 - x3) * (f2 - f1);
        double u = x2 - 0.5 * ((x2 - x1) * a - (x2 - x3) * b) / (a - b);
        double width = x3 - x1;
        double golden = x3 - x2 > x2 - x1 ? x2 + 0.381966 * (x3 - x2) : x2 - 0.381966 * (x2 - x1);
        if (!isfinite(u) || u <= x1 || u >= x3 || fabs(u - x2) < 1e-6 * width || it % 3 == 2) u = golden;
        int fail = 0;
        double fu = fun(ctx, u, &fail);
        if (fail) return 0;
        int up = fu > f2, left = u < x2;
        if (up) {
            if (left) { x[0] = x1; x[1] = u; x[2] = x2; f[0] = f1; f[1] = fu; f[2] = f2; }
            else { x[0] = x2; x[1] = u; x[2] = x3; f[0] = f2; f[1] = fu; f[2] = f3; }
        } else {
            if (left) { x[0] = u; x[1] = x2; x[2] = x3; f[0] = fu; f[1] = f2; f[2] = f3; }
            else { x[0] = x1; x[1] = x2; x[2] = u; f[0] = f1; f[1] = f2; f[2] = fu; }
        }
        double lo = (isnan(f[0]) || isnan(f[2])) ? NAN : (f[0] < f[2] ? f[0] : f[2]);
        int flat = f[1] - lo <= ftol * fabs(f[1]);
        if (!((x[2] - x[0] > 1e-10 * (1.0 + fabs(x[1]))) && isfinite(fu) && !flat)) break;
    }
    return 1;
}

typedef struct { const modal_t *md; int code, kind; int64_t p, ch; double sign; } fctx_t;

static double f_modal(void *ctx, double t, int *fail) {
    (void)fail;
    fctx_t *c = (fctx_t *)ctx;
    return c->sign * feval(c->md, c->code, c->kind, c->p, c->ch, t);
}

/* peak_refine of K brackets of sign * feval(code, kind, pt, ch, .) (x, f: (K, 3), in place) */
void m_peak(const modal_t *md, int64_t K, const int64_t *code, const int64_t *kind, const int64_t *pt, const int64_t *ch,
            const double *sign, double *x, double *f, int iters, double ftol) {
    for (int64_t k = 0; k < K; k++) {
        fctx_t c = {md, (int)code[k], (int)kind[k], pt[k], ch[k], sign ? sign[k] : 1.0};
        refine(f_modal, &c, x + 3 * k, f + 3 * k, iters, ftol);
    }
}

/* frequency.py's illinois: roots of feval(code, kind, pt, ch, .) in [a, b]; the root goes to b */
void m_illinois(const modal_t *md, int64_t K, const int64_t *code, const int64_t *kind, const int64_t *pt, const int64_t *ch,
                double *a, double *b, double *fa, double *fb, int iters) {
    for (int64_t k = 0; k < K; k++) {
        double A = a[k], B = b[k], FA = fa[k], FB = fb[k];
        for (int it = 0; it < iters; it++) {
            double c = B - FB * (B - A) / (FB - FA);
            double lo = A < B ? A : B, hi = A > B ? A : B;
            if (!isfinite(c) || c <= lo || c >= hi) c = 0.5 * (A + B);
            double fc = feval(md, (int)code[k], (int)kind[k], pt[k], ch[k], c);
            int flip = fc * FB < 0;
            double nA = flip ? B : A, nFA = flip ? FB : 0.5 * FA;
            A = nA; FA = nFA; B = c; FB = fc;
            if (fabs(B - A) <= 1e-11 * (1.0 + fabs(c)) || fabs(fc) < 1e-14 || !isfinite(fc)) break;
        }
        a[k] = A; b[k] = B; fa[k] = FA; fb[k] = FB;
    }
}

/* compute.py's polish_peak at one point (q = 3): the optimized bound's peak near t0 */
typedef struct { const modal_t *md; int which; int64_t p; double X[3]; int warm; } pctx_t;

static int polish_at(pctx_t *c, double t, int iters, const double *x0, int restart, double *val) {
    cpx r[NZ_MAX], S[9];
    resolvent(c->md, c->p, exp(t), r);
    s_full(c->md, c->which, c->p, r, S, 1);
    double x[3];
    if (x0 == NULL) {
        osborne3(S, x);
    } else {
        x[0] = x0[0]; x[1] = x0[1]; x[2] = x0[2];
        if (restart) {
            double xo[3];
            osborne3(S, xo);
            if (sigma3_scaled(S, xo) < sigma3_scaled(S, x)) { x[0] = xo[0]; x[1] = xo[1]; x[2] = xo[2]; }
        }
    }
    if (!newton3(S, x, iters, 1e-12, NULL, val)) return 0;
    c->X[0] = x[0]; c->X[1] = x[1]; c->X[2] = x[2];
    return 1;
}

static double f_opt(void *ctx, double t, int *fail) {
    pctx_t *c = (pctx_t *)ctx;
    double v, x0[3] = {c->X[0], c->X[1], c->X[2]};
    if (!polish_at(c, t, c->warm, x0, 0, &v)) *fail = 1;
    return v;
}

/* ok[k] = 0 where an ill-defined top singular pair was met: the caller redoes that point in numpy */
void m_polish_peak(const modal_t *md, int64_t K, int which, const int64_t *pt, const double *t0, const double *h, int warm,
                   double *tout, double *vout, unsigned char *ok) {
    for (int64_t k = 0; k < K; k++) {
        pctx_t c = {md, which, pt[k], {0.0, 0.0, 0.0}, warm};
        int fail = 0;
        double v0, x3[3], f3[3];
        ok[k] = 0;
        if (!polish_at(&c, t0[k], 60, NULL, 0, &v0)) continue;
        double X[3] = {c.X[0], c.X[1], c.X[2]};
        double fl, fr;
        /* both sides warm-started from the centre's scaling; the right side's is kept (numpy's
           X[sel] = ... with every point twice in sel: the last write wins) */
        if (!polish_at(&c, t0[k] - h[k], warm, X, 0, &fl)) continue;
        if (!polish_at(&c, t0[k] + h[k], warm, X, 0, &fr)) continue;
        x3[0] = t0[k] - h[k]; x3[1] = t0[k]; x3[2] = t0[k] + h[k];
        f3[0] = fl; f3[1] = v0; f3[2] = fr;
        for (int s = 0; s < 10; s++) {
            int left = f3[0] > f3[1];
            if (!(left || f3[2] > f3[1])) break;
            double tn = left ? x3[0] - 2.0 * (x3[1] - x3[0]) : x3[2] + 2.0 * (x3[2] - x3[1]);
            double fn = f_opt(&c, tn, &fail);
            if (fail) break;
            if (left) { x3[2] = x3[1]; x3[1] = x3[0]; x3[0] = tn; f3[2] = f3[1]; f3[1] = f3[0]; f3[0] = fn; }
            else { x3[0] = x3[1]; x3[1] = x3[2]; x3[2] = tn; f3[0] = f3[1]; f3[1] = f3[2]; f3[2] = fn; }
        }
        if (fail || !refine(f_opt, &c, x3, f3, 12, 1e-12)) continue;
        double Xf[3] = {c.X[0], c.X[1], c.X[2]};
        if (!polish_at(&c, x3[1], 60, Xf, 1, &vout[k])) continue;
        tout[k] = x3[1];
        ok[k] = 1;
    }
}

/* compute.py's _local_maxima on g = sign * f (P, F, C), with keep either given (uint8, P x F x C)
 * or, when keep is NULL, _near_misses' (g < 0) & (g > -limit) [& extra]. Writes (pt, k, ch) in
 * np.nonzero's order; returns the count. */
int64_t m_local_max(int64_t P, int64_t F, int64_t C, const double *f, double sign, double limit, const unsigned char *extra,
                 const unsigned char *keep, const int64_t *jl, const int64_t *jr, int64_t *opt, int64_t *ok_, int64_t *och) {
    int64_t cnt = 0;
    for (int64_t p = 0; p < P; p++)
        for (int64_t k = 1; k < F - 1; k++) {
            int64_t left = jl[p * F + k], right = jr[p * F + k];
            for (int64_t c = 0; c < C; c++) {
                int64_t i = (p * F + k) * C + c;
                double v = sign * f[i];
                int kp;
                if (keep) kp = keep[i];
                else kp = (v < 0) && (v > -limit) && (!extra || extra[i]);
                if (!kp) continue;
                if (!(v >= sign * f[i - C] && v >= sign * f[i + C])) continue;
                if (!(left == k - 1 && left >= 0 && right < F)) continue;
                double vl = sign * f[(p * F + (left > 0 ? left : 0)) * C + c];
                double vr = sign * f[(p * F + (right < F - 1 ? right : F - 1)) * C + c];
                if (v >= vl && v >= vr && (v > vl || v > vr)) { opt[cnt] = p; ok_[cnt] = k; och[cnt] = c; cnt++; }
            }
        }
    return cnt;
}

/* compute.py's _near_misses, both signs in one pass: m_local_max's scan of sign * f with
 * _near_misses' keep, for sign = +1 (a maximum below zero: x < 0) into (pt0, k0, c0) and sign = -1
 * (a minimum above zero: x > 0) into (pt1, k1, c1), each in np.nonzero's order; a sample is on at
 * most one side. Returns the count of the first list, *n1 that of the second. */
int64_t m_near_misses(int64_t P, int64_t F, int64_t C, const double *f, double limit, const unsigned char *extra,
                      const int64_t *jl, const int64_t *jr, int64_t *pt0, int64_t *k0, int64_t *c0,
                      int64_t *pt1, int64_t *k1, int64_t *c1, int64_t *n1) {
    int64_t cnt[2] = {0, 0};
    int64_t *opt[2] = {pt0, pt1}, *ok_[2] = {k0, k1}, *och[2] = {c0, c1};
    for (int64_t p = 0; p < P; p++)
        for (int64_t k = 1; k < F - 1; k++) {
            int64_t left = jl[p * F + k], right = jr[p * F + k];
            for (int64_t c = 0; c < C; c++) {
                int64_t i = (p * F + k) * C + c;
                double x = f[i];
                int s;
                if (x < 0) s = 0;
                else if (x > 0) s = 1;
                else continue;
                double sign = s ? -1.0 : 1.0, v = sign * x; /* v < 0 */
                if (!(v > -limit) || (extra && !extra[i])) continue;
                if (!(v >= sign * f[i - C] && v >= sign * f[i + C])) continue;
                if (!(left == k - 1 && left >= 0 && right < F)) continue;
                double vl = sign * f[(p * F + (left > 0 ? left : 0)) * C + c];
                double vr = sign * f[(p * F + (right < F - 1 ? right : F - 1)) * C + c];
                if (v >= vl && v >= vr && (v > vl || v > vr)) {
                    opt[s][cnt[s]] = p; ok_[s][cnt[s]] = k; och[s][cnt[s]] = c; cnt[s]++;
                }
            }
        }
    *n1 = cnt[1];
    return cnt[0];
}

/* compute.py's bracket scan: (pt, k, ch) where f changes sign between samples k and k + 1, both
 * finite (and, with neg, Re L < 0 at one of them), in np.nonzero's order; returns the count */
int64_t m_sign_changes(int64_t P, int64_t F, int64_t C, const double *f, const unsigned char *neg, int64_t *opt, int64_t *ok_, int64_t *och) {
    int64_t cnt = 0;
    for (int64_t p = 0; p < P; p++)
        for (int64_t k = 0; k < F - 1; k++)
            for (int64_t c = 0; c < C; c++) {
                int64_t i = (p * F + k) * C + c, j = i + C;
                if (!(isfinite(f[i]) && isfinite(f[j]) && ((f[i] > 0) != (f[j] > 0)))) continue;
                if (neg && !(neg[i] || neg[j])) continue;
                opt[cnt] = p; ok_[cnt] = k; och[cnt] = c; cnt++;
            }
    return cnt;
}

/* compute.py's choice of disk-margin peaks to refine, per (point, channel) of g (P, F, C; NaN and
 * infinities count as -inf): the highest sample (top, P x C, the first of equals) and at most
 * `others` further sampled local maxima of at least share times it, the highest first (equal
 * values: the lower frequency first). The others go to (opt, ok_, och) grouped by point, then
 * channel; returns their count. */
int64_t m_peak_select(int64_t P, int64_t F, int64_t C, const double *g, const int64_t *jl, const int64_t *jr, double share, int64_t others,
                   int64_t *top, int64_t *opt, int64_t *ok_, int64_t *och) {
    int64_t cnt = 0;
    for (int64_t p = 0; p < P; p++)
        for (int64_t c = 0; c < C; c++) {
            double best = -INFINITY;
            int64_t bk = 0;
            for (int64_t k = 0; k < F; k++) {
                double v = g[(p * F + k) * C + c];
                if (isfinite(v) && v > best) { best = v; bk = k; }
            }
            top[p * C + c] = bk;
            double thr = share * best;
            int64_t start = cnt;
            for (int64_t k = 1; k < F - 1; k++) {
                int64_t i = (p * F + k) * C + c;
                double v = g[i];
                if (!(isfinite(v) && v >= thr)) continue;
                double gl = isfinite(g[i - C]) ? g[i - C] : -INFINITY, gr = isfinite(g[i + C]) ? g[i + C] : -INFINITY;
                if (!(v >= gl && v >= gr)) continue;
                int64_t left = jl[p * F + k], right = jr[p * F + k];
                if (!(left == k - 1 && left >= 0 && right < F)) continue;
                double vl = g[(p * F + (left > 0 ? left : 0)) * C + c], vr = g[(p * F + (right < F - 1 ? right : F - 1)) * C + c];
                vl = isfinite(vl) ? vl : -INFINITY;
                vr = isfinite(vr) ? vr : -INFINITY;
                if (!(v >= vl && v >= vr && (v > vl || v > vr)) || k == bk) continue;
                /* insert by value, descending, after equals; keep the `others` highest */
                int64_t n_in = cnt - start, pos = n_in;
                while (pos > 0 && g[(p * F + ok_[start + pos - 1]) * C + c] < v) pos--;
                if (pos >= others) continue;
                int64_t last = n_in < others ? n_in : others - 1;
                for (int64_t t = last; t > pos; t--) { ok_[start + t] = ok_[start + t - 1]; }
                ok_[start + pos] = k;
                if (n_in < others) cnt++;
            }
            for (int64_t t = start; t < cnt; t++) { opt[t] = p; och[t] = c; }
        }
    return cnt;
}
