/* The trim's per-point kernel (schedgen.envelope.trim; loaded by trim_kernel.py with ctypes).
 *
 * trim.py's _newton (damped Newton with backtracking) and _bounded_lsq (projected
 * Levenberg-Marquardt over a box), one point at a time instead of batched, with the same steps,
 * clipping, acceptance and stopping tests. The residual r(z, c) and its Jacobian are the model's
 * CasADi-generated C functions (trim_residual: (z, c) -> (r, J), trim_r: (z, c) -> r), called
 * through the CasADi codegen ABI on the libraries that cache them (schedgen.envelope.compiled).
 *
 * Where numpy evaluates a whole backtracking or damping ladder in one batched call and takes
 * the first step that is accepted, this evaluates the ladder in order and stops at that step:
 * the same step, without the evaluations after it. Each point's iterates depend on that point
 * only (never on the batch). The linear solves are an LU factorization with partial pivoting
 * (LAPACK's pivot choice; numpy uses LAPACK's blocked gesv, so results differ by rounding) and,
 * for an exactly singular matrix, where numpy.linalg.solve raises and trim.py's _solve takes
 * numpy.linalg.lstsq, the minimum-norm least-squares solution (singular values below
 * eps * n * the largest dropped, lstsq's rcond=None) by one-sided Jacobi SVD.
 *
 * Sums run in index order, as numpy's reductions over these short rows do (so the merits are
 * numpy's to the bit for the same residuals). Compiled without fast-math and without
 * contraction (schedgen.native.FLAGS).
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define NZ_MAX 16 /* free variables and residuals at most (trim_kernel.py checks) */

typedef long long casadi_int;
/* int NAME(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) */
typedef int (*casadi_fn)(const double **arg, double **res, casadi_int *iw, double *w, int mem);

typedef struct {
    void *eval;          /* trim_residual: (z, c) -> (r, J nonzeros) */
    void *resid;         /* trim_r: (z, c) -> r */
    int64_t nz, nr;      /* free variables, residuals */
    int64_t jnnz;        /* nonzeros of J */
    const int64_t *jlin; /* nonzero k of J -> its row-major dense index row * nz + col */
    int64_t sz_arg, sz_res, sz_iw, sz_w; /* work sizes (the larger of the two functions') */
} TrimFns;

typedef struct {
    const TrimFns *f;
    const double **arg;
    double **res;
    casadi_int *iw;
    double *w;
    double jnz[NZ_MAX * NZ_MAX];
    int64_t n_eval, n_resid; /* evaluations made (statistics) */
    int failed;              /* a CasADi function returned an error */
} Ctx;

static int ctx_init(Ctx *x, const TrimFns *f) {
    memset(x, 0, sizeof *x);
    x->f = f;
    x->arg = calloc(f->sz_arg > 2 ? f->sz_arg : 2, sizeof *x->arg);
    x->res = calloc(f->sz_res > 2 ? f->sz_res : 2, sizeof *x->res);
    x->iw = calloc(f->sz_iw > 1 ? f->sz_iw : 1, sizeof *x->iw);
    x->w = calloc(f->sz_w > 1 ? f->sz_w : 1, sizeof *x->w);
    return x->arg && x->res && x->iw && x->w;
}

static void ctx_free(Ctx *x) {
    free(x->arg);
    free(x->res);
    free(x->iw);
    free(x->w);
}

/* r and the dense row-major J (nr x nz) at (z, c) */
static void evaluate(Ctx *x, const double *z, const double *c, double *r, double *J) {
    const TrimFns *f = x->f;
    x->arg[0] = z;
    x->arg[1] = c;
    x->res[0] = r;
    x->res[1] = x->jnz;
    x->n_eval++;
    if (((casadi_fn)f->eval)(x->arg, x->res, x->iw, x->w, 0) != 0) x->failed = 1;
    memset(J, 0, sizeof(double) * (size_t)(f->nr * f->nz));
    for (int64_t k = 0; k < f->jnnz; k++) J[f->jlin[k]] = x->jnz[k];
}

static void residual(Ctx *x, const double *z, const double *c, double *r) {
    x->arg[0] = z;
    x->arg[1] = c;
    x->res[0] = r;
    x->n_resid++;
    if (((casadi_fn)x->f->resid)(x->arg, x->res, x->iw, x->w, 0) != 0) x->failed = 1;
}

static inline double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* np.abs(r).max() with NaN propagated, a non-finite result taken as inf (trim.py's norm) */
static double maxabs(const double *r, int64_t n) {
    double m = 0.0;
    for (int64_t i = 0; i < n; i++) {
        double a = fabs(r[i]);
        if (isnan(a)) return INFINITY;
        if (a > m) m = a;
    }
    return m;
}

static double sumsq(const double *r, int64_t n) {
    double s = 0.0;
    for (int64_t i = 0; i < n; i++) s += r[i] * r[i];
    return s;
}

static int all_finite(const double *a, int64_t n) {
    for (int64_t i = 0; i < n; i++)
        if (!isfinite(a[i])) return 0;
    return 1;
}

/* The minimum-norm least-squares solution of A x = b (A n x n row-major), numpy.linalg.lstsq's
 * with rcond=None: singular values at most eps * n * the largest are dropped. One-sided Jacobi
 * (Hestenes) SVD: the columns of U = A V are made orthogonal by plane rotations, then
 * x = sum_j (U_j . b / |U_j|^2) V_j over the kept columns. */
static void lstsq(int n, const double *A, const double *b, double *x) {
    double U[NZ_MAX * NZ_MAX], V[NZ_MAX * NZ_MAX], s[NZ_MAX];
    memcpy(U, A, sizeof(double) * (size_t)(n * n));
    for (int i = 0; i < n * n; i++) V[i] = 0.0;
    for (int i = 0; i < n; i++) V[i * n + i] = 1.0;
    for (int sweep = 0; sweep < 60; sweep++) {
        int rotated = 0;
        for (int p = 0; p < n - 1; p++)
            for (int q = p + 1; q < n; q++) {
                double al = 0.0, be = 0.0, ga = 0.0;
                for (int i = 0; i < n; i++) {
                    al += U[i * n + p] * U[i * n + p];
                    be += U[i * n + q] * U[i * n + q];
                    ga += U[i * n + p] * U[i * n + q];
                }
                if (ga == 0.0 || fabs(ga) <= 1e-15 * sqrt(al * be)) continue;
                rotated = 1;
                double zeta = (be - al) / (2.0 * ga);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double cs = 1.0 / sqrt(1.0 + t * t), sn = cs * t;
                for (int i = 0; i < n; i++) {
                    double up = U[i * n + p], uq = U[i * n + q];
                    U[i * n + p] = cs * up - sn * uq;
                    U[i * n + q] = sn * up + cs * uq;
                    double vp = V[i * n + p], vq = V[i * n + q];
                    V[i * n + p] = cs * vp - sn * vq;
                    V[i * n + q] = sn * vp + cs * vq;
                }
            }
        if (!rotated) break;
    }
    double smax = 0.0;
    for (int j = 0; j < n; j++) {
        double ss = 0.0;
        for (int i = 0; i < n; i++) ss += U[i * n + j] * U[i * n + j];
        s[j] = sqrt(ss);
        if (s[j] > smax) smax = s[j];
    }
    double cut = 2.220446049250313e-16 * n * smax;
    for (int i = 0; i < n; i++) x[i] = 0.0;
    for (int j = 0; j < n; j++) {
        if (!(s[j] > cut)) continue;
        double ub = 0.0;
        for (int i = 0; i < n; i++) ub += U[i * n + j] * b[i];
        double coef = ub / (s[j] * s[j]);
        for (int i = 0; i < n; i++) x[i] += coef * V[i * n + j];
    }
}

/* A x = b (A n x n row-major, kept): LU with partial pivoting (the first largest |pivot|, as
 * LAPACK's idamax); an exactly zero pivot (where LAPACK reports a singular matrix and numpy
 * raises) falls back to lstsq. */
static void solve(int n, const double *A, const double *b, double *x) {
    double M[NZ_MAX * NZ_MAX];
    memcpy(M, A, sizeof(double) * (size_t)(n * n));
    memcpy(x, b, sizeof(double) * (size_t)n);
    for (int k = 0; k < n; k++) {
        int p = k;
        double best = fabs(M[k * n + k]);
        for (int i = k + 1; i < n; i++)
            if (fabs(M[i * n + k]) > best) {
                best = fabs(M[i * n + k]);
                p = i;
            }
        if (M[p * n + k] == 0.0) {
            lstsq(n, A, b, x);
            return;
        }
        if (p != k) {
            for (int j = 0; j < n; j++) {
                double t = M[k * n + j];
                M[k * n + j] = M[p * n + j];
                M[p * n + j] = t;
            }
            double t = x[k];
            x[k] = x[p];
            x[p] = t;
        }
        double piv = M[k * n + k];
        for (int i = k + 1; i < n; i++) {
            double l = M[i * n + k] / piv;
            M[i * n + k] = l;
            for (int j = k + 1; j < n; j++) M[i * n + j] -= l * M[k * n + j];
            x[i] -= l * x[k];
        }
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = x[i];
        for (int j = i + 1; j < n; j++) s -= M[i * n + j] * x[j];
        x[i] = s / M[i * n + i];
    }
}

/* Newton's backtracking after a rejected full step: t = 1/2, ..., 1/2^11, the largest t that
 * descends (trim.py's _HALVINGS) */
#define N_HALVINGS 11

/* trim.py's _newton for one point: z (in: the start, out: the end), returns max|r| at the end
 * (inf where not finite) */
static double newton_point(Ctx *x, double *z, const double *c, const double *lo, const double *hi, double tol,
                           int64_t max_iter) {
    const int64_t nz = x->f->nz;
    double r[NZ_MAX], J[NZ_MAX * NZ_MAX], step[NZ_MAX], rhs[NZ_MAX], trial[NZ_MAX], rt[NZ_MAX];
    for (int64_t j = 0; j < nz; j++) z[j] = clip(z[j], lo[j], hi[j]);
    for (int64_t it = 0; it < max_iter; it++) {
        evaluate(x, z, c, r, J);
        double norm = maxabs(r, nz);
        if (norm < tol) break;                                  /* converged */
        if (!isfinite(norm) || !all_finite(J, nz * nz)) break; /* NaN residual: this start is lost */
        for (int64_t i = 0; i < nz; i++) rhs[i] = -r[i];
        solve((int)nz, J, rhs, step);
        double merit = sqrt(sumsq(r, nz));
        double t = 1.0;
        int moved = 0;
        for (int h = 0; h <= N_HALVINGS; h++, t *= 0.5) {
            for (int64_t j = 0; j < nz; j++) trial[j] = clip(z[j] + t * step[j], lo[j], hi[j]);
            residual(x, trial, c, rt);
            double mt = sqrt(sumsq(rt, nz));
            if (isfinite(mt) && mt <= (1 - 1e-4 * t) * merit) {
                memcpy(z, trial, sizeof(double) * (size_t)nz);
                moved = 1;
                break;
            }
        }
        if (!moved) break; /* no descent: stalled */
    }
    residual(x, z, c, r);
    return maxabs(r, nz);
}

/* Levenberg-Marquardt's damping ladder mu x 1, 10, ..., 10^9 (trim.py's _DAMPINGS) */
static const double DAMPINGS[10] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9};

/* trim.py's _bounded_lsq for one point */
static double lsq_point(Ctx *x, double *z, const double *c, const double *lo, const double *hi, double tol,
                        int64_t max_iter) {
    const int64_t nz = x->f->nz, nr = x->f->nr;
    double r[NZ_MAX], J[NZ_MAX * NZ_MAX], g[NZ_MAX], JtJ[NZ_MAX * NZ_MAX], M[NZ_MAX * NZ_MAX], scale[NZ_MAX];
    double rhs[NZ_MAX], step[NZ_MAX], trial[NZ_MAX], rt[NZ_MAX], lo_in[NZ_MAX], hi_in[NZ_MAX];
    int held[NZ_MAX];
    double mu = 1e-6;
    for (int64_t j = 0; j < nz; j++) {
        double span = hi[j] - lo[j];
        lo_in[j] = lo[j] + 1e-12 * span; /* at a bound within 1e-12 of the span */
        hi_in[j] = hi[j] - 1e-12 * span;
        z[j] = clip(z[j], lo[j], hi[j]);
    }
    for (int64_t it = 0; it < max_iter; it++) {
        evaluate(x, z, c, r, J);
        double norm = maxabs(r, nr);
        if (!isfinite(norm) || !all_finite(J, nr * nz) || norm < tol) break;
        for (int64_t j = 0; j < nz; j++) {
            double s = 0.0;
            for (int64_t i = 0; i < nr; i++) s += J[i * nz + j] * r[i];
            g[j] = s;
            held[j] = (z[j] <= lo_in[j] && s > 0) || (z[j] >= hi_in[j] && s < 0);
        }
        double big = 0.0; /* max |JtJ| (numpy's initial=0.0) */
        for (int64_t a = 0; a < nz; a++)
            for (int64_t b = 0; b < nz; b++) {
                double s = 0.0;
                if (!held[a] && !held[b])
                    for (int64_t i = 0; i < nr; i++) s += J[i * nz + a] * J[i * nz + b];
                JtJ[a * nz + b] = s;
                if (fabs(s) > big) big = fabs(s);
            }
        double floor_ = 1e-12 * big + 1e-300;
        for (int64_t j = 0; j < nz; j++) {
            double d = JtJ[j * nz + j];
            scale[j] = d > floor_ ? d : floor_;
            rhs[j] = held[j] ? -0.0 : -g[j];
        }
        double merit = 0.5 * sumsq(r, nr);
        /* the least damping of the ladder that lowers the merit wins */
        int moved = 0;
        double gain = 0.0;
        for (int l = 0; l < 10; l++) {
            double mus = mu * DAMPINGS[l];
            memcpy(M, JtJ, sizeof(double) * (size_t)(nz * nz));
            for (int64_t j = 0; j < nz; j++) M[j * nz + j] = JtJ[j * nz + j] + mus * scale[j];
            solve((int)nz, M, rhs, step);
            for (int64_t j = 0; j < nz; j++) trial[j] = clip(z[j] + step[j], lo[j], hi[j]);
            residual(x, trial, c, rt);
            double mt = 0.5 * sumsq(rt, nr);
            if (isfinite(mt) && mt < merit * (1 - 1e-10)) {
                memcpy(z, trial, sizeof(double) * (size_t)nz);
                double m2 = mus * 0.2;
                mu = m2 > 1e-12 ? m2 : 1e-12;
                gain = merit - mt;
                moved = 1;
                break;
            }
        }
        /* no decrease at any damping, or a negligible one: a (local) minimum in the box */
        if (!moved || gain <= 1e-9 * merit) break;
    }
    residual(x, z, c, r);
    return maxabs(r, nr);
}

/* Newton on n points: z (n x nz, in: starts, out: ends), res (n), ok (n). stats[0], stats[1]:
 * evaluations of trim_residual and trim_r made (added to). Returns 0, or -1 when memory is
 * short or a CasADi function reported an error (the caller then uses numpy). */
int64_t trim_newton(const TrimFns *f, int64_t n, double *z, const double *c, int64_t nc, const double *lo,
                    const double *hi, double tol, int64_t max_iter, double *res, uint8_t *ok, int64_t *stats) {
    Ctx x;
    if (f->nz > NZ_MAX || f->nr != f->nz) return -1;
    if (!ctx_init(&x, f)) {
        ctx_free(&x);
        return -1;
    }
    for (int64_t k = 0; k < n && !x.failed; k++) {
        res[k] = newton_point(&x, z + k * f->nz, c + k * nc, lo, hi, tol, max_iter);
        ok[k] = res[k] < tol;
    }
    stats[0] += x.n_eval;
    stats[1] += x.n_resid;
    ctx_free(&x);
    return x.failed ? -1 : 0;
}

/* The bounded least squares on n points (as trim_newton, without ok) */
int64_t trim_lsq(const TrimFns *f, int64_t n, double *z, const double *c, int64_t nc, const double *lo,
                 const double *hi, double tol, int64_t max_iter, double *res, int64_t *stats) {
    Ctx x;
    if (f->nz > NZ_MAX || f->nr > NZ_MAX) return -1;
    if (!ctx_init(&x, f)) {
        ctx_free(&x);
        return -1;
    }
    for (int64_t k = 0; k < n && !x.failed; k++) res[k] = lsq_point(&x, z + k * f->nz, c + k * nc, lo, hi, tol, max_iter);
    stats[0] += x.n_eval;
    stats[1] += x.n_resid;
    ctx_free(&x);
    return x.failed ? -1 : 0;
}

/* solve() by itself, for the tests: x = A^-1 b (A n x n row-major), or the minimum-norm least
 * squares solution when A is exactly singular. Returns -1 for n out of range. */
int64_t trim_solve(int64_t n, const double *A, const double *b, double *x) {
    if (n < 1 || n > NZ_MAX) return -1;
    solve((int)n, A, b, x);
    return 0;
}
