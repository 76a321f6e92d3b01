"""Upper bounds of the structured singular value mu for diagonal complex perturbations.

Used by the all-loops-at-once disk margins: ``mu(M) <= inf_D sigma_max(D M D^-1)``. Osborne
(Frobenius) balancing gives the exact optimum for 2 x 2 matrices; damped Newton steps on ``log D``
polish it for larger ones (closed-form top singular pair for 3 x 3). Everything is batched over a
leading axis of small matrices. For 3 x 3 matrices :func:`mu_upper` and :func:`mu_polish` run in
the compiled kernel (:mod:`~schedgen.analysis.margins.kernel`: the same steps, one matrix at a
time) when it is built; a matrix whose top singular value turns out (nearly) repeated on the way
is redone here, where LAPACK's SVD decides.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from schedgen.analysis.margins import kernel as _kernel

__all__ = ["sigma_max", "top_pair", "osborne", "scaled", "mu_upper", "mu_polish"]


def _herm3_top(G: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of each Hermitian positive semidefinite 3 x 3 matrix of a (K, 3, 3) batch."""
    return _herm3_top_parts(G[:, 0, 0].real, G[:, 1, 1].real, G[:, 2, 2].real, G[:, 0, 1], G[:, 0, 2], G[:, 1, 2])


def _herm3_top_parts(g0, g4, g8, g1, g2, g5) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Largest eigenvalue of Hermitian PSD 3 x 3 matrices given by their six independent entries.

    Trigonometric solution of the characteristic cubic of ``B = G - (tr G / 3) I``, written on
    the entries (faster than (K, 3, 3) array arithmetic on small matrices).
    """
    a = (g0 + g4 + g8) / 3.0
    b0, b4, b8 = g0 - a, g4 - a, g8 - a
    a1, a2, a5 = g1.real ** 2 + g1.imag ** 2, g2.real ** 2 + g2.imag ** 2, g5.real ** 2 + g5.imag ** 2
    pp = np.sqrt((b0 * b0 + b4 * b4 + b8 * b8 + 2.0 * (a1 + a2 + a5)) / 6.0)
    safe = pp > 1e-150 * np.maximum(a, 1e-300)
    s = np.where(safe, pp, 1.0)
    # det B = b0 b4 b8 - b0 |g5|^2 - b4 |g2|^2 - b8 |g1|^2 + 2 Re(g1 g5 conj(g2)), B Hermitian
    det = (b0 * b4 * b8 - b0 * a5 - b4 * a2 - b8 * a1 + 2.0 * (g1 * g5 * np.conj(g2)).real) / (s * s * s)
    phi = np.arccos(np.clip(0.5 * det, -1.0, 1.0)) / 3.0
    return np.maximum(a + np.where(safe, 2.0 * pp * np.cos(phi), 0.0), 0.0)


def _osborne3(M: np.ndarray, sweeps: int = 2) -> np.ndarray:
    """:func:`osborne` for 3 x 3 matrices on the six off-diagonal entries (same iteration)."""
    K = M.shape[0]
    a = {(i, j): np.abs(M[:, i, j]) ** 2 for i in range(3) for j in range(3) if i != j}
    tiny = 1e-300 + 1e-24 * np.maximum.reduce(list(a.values()))
    x = np.zeros((3, K))
    e = np.ones((3, K))  # exp(2 x)
    for _ in range(sweeps):
        for i in range(3):
            j, k = [t for t in range(3) if t != i]
            row = a[i, j] / e[j] + a[i, k] / e[k]
            col = a[j, i] * e[j] + a[k, i] * e[k]
            x[i] = np.clip(0.25 * np.log((col + tiny) / (row + tiny)), -30.0, 30.0)
            e[i] = np.exp(2.0 * x[i])
    return x.T


def _scaled_gram3(M: np.ndarray, x: np.ndarray):  # type: ignore[no-untyped-def]
    """Six entries of the Gram matrix of ``D M D^-1``, ``D = diag(exp(x))``, 3 x 3, built entry-wise:
    ``G_kl = d_k^-1 d_l^-1 sum_i d_i^2 conj(M_ik) M_il``; also the entries of ``M`` and ``D``."""
    f2 = np.exp(2.0 * x)  # (K, 3)
    g = np.exp(-x)
    c = [[M[:, i, k] for k in range(3)] for i in range(3)]
    w = [[f2[:, i] * c[i][k] for k in range(3)] for i in range(3)]  # d_i^2 M_ik

    def H(k: int, m: int) -> np.ndarray:
        return (np.conj(c[0][k]) * w[0][m] + np.conj(c[1][k]) * w[1][m] + np.conj(c[2][k]) * w[2][m]) * (g[:, k] * g[:, m])

    def Hd(k: int) -> np.ndarray:
        return (f2[:, 0] * np.abs(c[0][k]) ** 2 + f2[:, 1] * np.abs(c[1][k]) ** 2 + f2[:, 2] * np.abs(c[2][k]) ** 2) * g[:, k] ** 2

    return (Hd(0), Hd(1), Hd(2), H(0, 1), H(0, 2), H(1, 2)), c, f2, g


def _sigma3_scaled(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``sigma_max(D M D^-1)`` for 3 x 3 matrices, ``D = diag(exp(x))``."""
    parts, _, _, _ = _scaled_gram3(M, x)
    return np.sqrt(_herm3_top_parts(*parts))


def _top_pair3_scaled(M: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`top_pair` of ``D M D^-1`` for 3 x 3 matrices, entry-wise (no (K, 3, 3) temporaries)."""
    (g0, g4, g8, g1, g2, g5), c, f2, gi = _scaled_gram3(M, x)
    lam = _herm3_top_parts(g0, g4, g8, g1, g2, g5)
    # rows of the Hermitian G - lam I; the null vector is the largest cross product of two rows
    r0 = (g0 - lam, g1, g2)
    r1 = (np.conj(g1), g4 - lam, g5)
    r2 = (np.conj(g2), np.conj(g5), g8 - lam)

    def cross(a, b):  # type: ignore[no-untyped-def]
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    best = None
    for a, b in ((r0, r1), (r0, r2), (r1, r2)):
        v = cross(a, b)
        nv = sum(t.real ** 2 + t.imag ** 2 for t in v)
        if best is None:
            best = (v, nv)
        else:
            take = nv > best[1]
            best = (tuple(np.where(take, t, u) for t, u in zip(v, best[0])), np.where(take, nv, best[1]))
    v, nv = best  # type: ignore[misc]
    ok = nv > (1e-10 * np.maximum(lam, 1e-300)) ** 4
    inv = 1.0 / np.sqrt(np.where(ok, nv, 1.0))
    v = [t * inv for t in v]
    # u = D M D^-1 v / sigma: (D M D^-1)_ik = d_i M_ik / d_k
    d = np.sqrt(f2)
    lam_safe = np.where(ok, lam, 1.0)
    g = np.empty((M.shape[0], 3))
    for i in range(3):
        Mv = d[:, i] * (c[i][0] * gi[:, 0] * v[0] + c[i][1] * gi[:, 1] * v[1] + c[i][2] * gi[:, 2] * v[2])
        g[:, i] = (Mv.real ** 2 + Mv.imag ** 2) / lam_safe - (v[i].real ** 2 + v[i].imag ** 2)
    sig = np.sqrt(lam)
    if not ok.all():
        bad = np.nonzero(~ok)[0]
        sig[bad], g[bad] = top_pair_svd(scaled(M[bad], x[bad]))
    return sig, g


def _gram(M: np.ndarray) -> np.ndarray:
    return np.conj(np.swapaxes(M, 1, 2)) @ M


def sigma_max(M: np.ndarray) -> np.ndarray:
    """Largest singular value of each small square matrix in a (K, q, q) batch."""
    q = M.shape[-1]
    if q == 1:
        return np.abs(M[:, 0, 0])
    if q == 2:
        # sigma_max^2 = (F^2 + sqrt(F^4 - 4 |det|^2)) / 2, F the Frobenius norm
        f2 = (np.abs(M) ** 2).sum(axis=(1, 2))
        det = np.abs(M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]) ** 2
        return np.sqrt(0.5 * (f2 + np.sqrt(np.maximum(f2 * f2 - 4.0 * det, 0.0))))
    if q == 3:
        return np.sqrt(_herm3_top(_gram(M)))
    return np.sqrt(np.maximum(np.linalg.eigvalsh(_gram(M))[:, -1], 0.0))


def top_pair(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``sigma_max`` and the D-scaling gradient ``|u|^2 - |v|^2`` of the top singular pair.

    For 3 x 3 matrices in closed form: ``v`` spans the null space of ``M^H M - sigma^2 I``, the
    largest cross product of two of its rows (a rank-2 Hermitian matrix), and ``u = M v / sigma``.
    Where the top singular value is (nearly) repeated the pair is ill-defined and LAPACK's SVD
    decides; so it does for other sizes.
    """
    K, q = M.shape[0], M.shape[-1]
    if q != 3:
        U, s, Vh = np.linalg.svd(M)
        return s[:, 0], np.abs(U[:, :, 0]) ** 2 - np.abs(Vh[:, 0, :]) ** 2
    G = _gram(M)
    lam = _herm3_top(G)
    A = G - lam[:, None, None] * np.eye(3)
    r0, r1, r2 = A[:, 0], A[:, 1], A[:, 2]
    cands = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)  # (K, 3, 3)
    nrm = (cands.real ** 2 + cands.imag ** 2).sum(axis=2)
    j = np.argmax(nrm, axis=1)
    rows = np.arange(K)
    v = cands[rows, j]
    nv = nrm[rows, j]
    ok = nv > (1e-10 * np.maximum(lam, 1e-300)) ** 4  # |row x row| ~ lam^2 * (relative gap)
    v = v / np.sqrt(np.where(ok, nv, 1.0))[:, None]
    Mv = (M @ v[:, :, None])[:, :, 0]
    g = (Mv.real ** 2 + Mv.imag ** 2) / np.where(ok, lam, 1.0)[:, None] - (v.real ** 2 + v.imag ** 2)
    sig = np.sqrt(lam)
    if not ok.all():
        bad = np.nonzero(~ok)[0]
        sig[bad], g[bad] = top_pair_svd(M[bad])
    return sig, g


def top_pair_svd(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`top_pair` by LAPACK's SVD (any size)."""
    U, s, Vh = np.linalg.svd(M)
    return s[:, 0], np.abs(U[:, :, 0]) ** 2 - np.abs(Vh[:, 0, :]) ** 2


def osborne(M: np.ndarray, sweeps: int = 2) -> np.ndarray:
    """Log of the Osborne (Frobenius-balancing) diagonal scaling of each matrix, (K, q)."""
    K, q = M.shape[0], M.shape[-1]
    a2 = np.abs(M) ** 2
    a2[:, np.arange(q), np.arange(q)] = 0.0
    tiny = 1e-300 + 1e-24 * a2.max(axis=(1, 2))
    x = np.zeros((K, q))
    for _ in range(sweeps if q > 2 else 1):
        for i in range(q):
            d2 = np.exp(2.0 * x)
            row = (a2[:, i, :] / d2).sum(axis=1)  # off-diagonal row norm^2 of D M D^-1 over d_i^2
            col = (a2[:, :, i] * d2).sum(axis=1)
            x[:, i] = np.clip(0.25 * np.log((col + tiny) / (row + tiny)), -30.0, 30.0)
    return x


def scaled(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.exp(x)[:, :, None] * M * np.exp(-x)[:, None, :]


def mu_upper(M: np.ndarray) -> np.ndarray:
    """Osborne-scaled upper bound on mu (diagonal complex structure); exact optimum for q <= 2."""
    if M.shape[-1] == 1:
        return np.abs(M[:, 0, 0])
    if M.shape[-1] == 2:
        # the balanced off-diagonal entries both have modulus sqrt(|m01 m10|) and the determinant
        # does not change under scaling: sigma_max of the balanced matrix in closed form
        a, b, c, d = M[:, 0, 0], M[:, 1, 1], M[:, 0, 1], M[:, 1, 0]
        f2 = a.real ** 2 + a.imag ** 2 + b.real ** 2 + b.imag ** 2 + 2.0 * np.abs(c * d)
        det = a * b - c * d
        det2 = det.real ** 2 + det.imag ** 2
        return np.sqrt(0.5 * (f2 + np.sqrt(np.maximum(f2 * f2 - 4.0 * det2, 0.0))))
    if M.shape[-1] == 3 and _kernel.LIB is not None:
        return _kernel.mu3_upper(_kernel.LIB, M)
    return _sigma_scaled(M, _balance(M))


def mu_polish(M: np.ndarray, iters: int = 60, x0: np.ndarray | None = None, return_x: bool = False,
              rtol: float = 1e-12, below: np.ndarray | None = None, restart: bool = True) -> Any:
    """Tighter D-scaled bound: the bound minimized over log D from the Osborne scaling.

    ``d sigma_max(D M D^-1) / d log d_i = sigma (|u_i|^2 - |v_i|^2)`` for the top singular pair
    (:func:`top_pair`); the bound is convex in ``log D`` (Sezginer & Overton 1990). The steps are
    damped Newton steps (:func:`_newton`; a few iterations from Osborne's scaling reach 1e-12).
    Exact (Osborne's) for 2 x 2 matrices. Steps are accepted only when they lower the
    bound, so the result is never above the starting value (Osborne's, or the scaling ``x0`` when
    given: a warm start from a nearby frequency, compared with a fresh Osborne start unless
    ``restart`` is False). A matrix stops once the predicted decrease of its next step is below
    ``rtol`` (relative), or after ``iters`` steps. With ``below`` (one threshold per matrix) a
    matrix also stops once its bound is under its threshold: for a branch-and-bound test "can the
    bound exceed ``below``", an upper bound under it settles it.
    """
    q = M.shape[-1]
    if q <= 2:
        return (mu_upper(M), osborne(M)) if return_x else mu_upper(M)
    if q == 3 and _kernel.LIB is not None:
        best, x, redo = _kernel.mu3_polish(_kernel.LIB, M, iters, x0, rtol, below, restart)
        if redo.any():  # an ill-defined top singular pair on the way: LAPACK's SVD decides (numpy)
            k = np.nonzero(redo)[0]
            best[k], x[k] = _polish(M[k], iters, None if x0 is None else x0[k], rtol,
                                    None if below is None else np.broadcast_to(below, best.shape)[k], restart)
        return (best, x) if return_x else best
    best, x = _polish(M, iters, x0, rtol, below, restart)
    return (best, x) if return_x else best


def _polish(M: np.ndarray, iters: int, x0: np.ndarray | None, rtol: float, below: np.ndarray | None,
            restart: bool) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mu_polish` in numpy (q >= 3): bounds and scalings."""
    x = _balance(M) if x0 is None else x0.copy()
    if x0 is not None and restart:  # never worse than a fresh Osborne start
        xo = _balance(M)
        better = _sigma_scaled(M, xo) < _sigma_scaled(M, x)
        x = np.where(better[:, None], xo, x)
    return _newton(M, x, iters, rtol, below)


def _balance(M: np.ndarray) -> np.ndarray:
    """Osborne's log-scaling (entry-wise for 3 x 3)."""
    return _osborne3(M) if M.shape[-1] == 3 else osborne(M)


def _sigma_scaled(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``sigma_max(D M D^-1)``, ``D = diag(exp(x))``."""
    return _sigma3_scaled(M, x) if M.shape[-1] == 3 else sigma_max(scaled(M, x))


def _newton(M: np.ndarray, x: np.ndarray, iters: int, rtol: float,
            below: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Damped Newton on ``log sigma_max(D M D^-1)`` over ``log D`` from ``x`` (q x q, q >= 3).

    The bound does not change when every ``log d_i`` moves by the same amount, so ``x_{q-1}``
    stays put and the step is over the others. The gradient is :func:`top_pair`'s (closed form
    for 3 x 3, LAPACK's SVD otherwise); the Hessian is a forward difference of it (step
    ``1e-4``), evaluated in the same batched call as the point, so each iteration is one call on
    ``q`` matrices per active one. A step is taken only when it lowers the bound (halved four
    times over on refusal, with a gradient step when the Hessian is not positive definite, as at
    a repeated top singular value); a matrix stops once the predicted decrease ``-g . d`` of its
    next step is under ``rtol`` (relative, as log sigma), or its bound is under ``below``.
    Returns the bounds and the scalings.
    """
    K, q = M.shape[0], M.shape[-1]
    r = q - 1
    h = 1e-4
    shift = np.zeros((q, 1, q))
    shift[np.arange(1, q), 0, np.arange(r)] = h
    pair = _top_pair3_scaled if q == 3 else (lambda A, y: top_pair(scaled(A, y)))

    def probe(Ms: np.ndarray, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = xs.shape[0]
        sig, g = pair(np.concatenate([Ms] * q), (xs[None] + shift).reshape(q * k, q))
        g = g.reshape(q, k, q)[:, :, :r]
        H = np.moveaxis(g[1:] - g[0], 0, 2) / h  # H[:, i, j] = d g_i / d x_j
        H = 0.5 * (H + np.swapaxes(H, 1, 2))
        return sig[:k], g[0], H

    def direction(ga: np.ndarray, Ha: np.ndarray) -> np.ndarray:
        """Newton direction where the Hessian is positive definite, else the steepest descent."""
        if r == 2:
            det = Ha[:, 0, 0] * Ha[:, 1, 1] - Ha[:, 0, 1] ** 2
            pd = (Ha[:, 0, 0] > 0) & (det > 1e-12 * (Ha[:, 0, 0] ** 2 + Ha[:, 1, 1] ** 2))
            safe = np.where(pd, det, 1.0)
            newton = -np.stack([Ha[:, 1, 1] * ga[:, 0] - Ha[:, 0, 1] * ga[:, 1],
                                Ha[:, 0, 0] * ga[:, 1] - Ha[:, 0, 1] * ga[:, 0]], axis=1) / safe[:, None]
        else:
            lam, V = np.linalg.eigh(Ha)
            pd = lam[:, 0] > 1e-6 * np.abs(lam[:, -1])
            lam = np.where(pd[:, None], lam, 1.0)
            newton = -np.einsum("kij,kj->ki", V, np.einsum("kji,kj->ki", V, ga) / lam)
        return np.where(pd[:, None], newton, -ga)

    x = x.copy()
    best, g, H = probe(M, x)
    alpha = np.ones(K)
    act = np.arange(K)
    for _ in range(iters):
        if below is not None:
            act = act[best[act] >= below[act]]
        if act.size == 0:
            break
        d = direction(g[act], H[act])
        size = np.abs(d).max(axis=1)
        d *= np.minimum(1.0, 2.0 / np.maximum(size, 1e-300))[:, None]  # trust region: e^2 per step
        dec = -(g[act] * d).sum(axis=1) * alpha[act]
        go = dec > rtol
        act = act[go]
        if act.size == 0:
            break
        xn = x[act].copy()
        xn[:, :r] += alpha[act, None] * d[go]
        val, gn, Hn = probe(M[act], xn)
        ok = val < best[act]
        acc = act[ok]
        x[acc], best[acc], g[acc], H[acc] = xn[ok], val[ok], gn[ok], Hn[ok]
        alpha[acc] = 1.0
        rej = act[~ok]
        alpha[rej] *= 0.5
        act = act[ok | (alpha[act] > 1.0 / 16.0)]
    return best, x
