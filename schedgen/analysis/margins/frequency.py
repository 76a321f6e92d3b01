"""Batched frequency responses and the root and peak searches that refine margins on them.

The searches step every bracket the same way whatever the others do (a bracket's steps depend
only on its own values), so :mod:`~schedgen.analysis.margins.kernel` runs them one bracket at a
time in C with the same results to rounding.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["Resolvent", "channel_table", "channel_response", "illinois", "peak_refine"]

COND_LIMIT = 1e8  # eigenvector condition above which a point's resolvent is solved directly
CHUNK = 65536  # frequency responses evaluated per batch (bounds the memory of (K, n, n) arrays)


class Resolvent:
    """``C (jw I - A)^{-1} B + D`` for per-point ``A`` evaluated at flat (point, w) pairs.

    Uses ``A = V diag(lambda) V^-1`` (one eigendecomposition per point); points whose ``V`` is
    ill-conditioned (defective or nearly so, e.g. chains of integrators) are solved directly.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> None:
        self.A, self.B, self.C, self.D = A, B, C, D
        self.q = A.shape[-1]
        if self.q == 0:
            return
        lam, V = np.linalg.eig(A)
        cond = np.linalg.cond(V)
        self.bad = ~(cond < COND_LIMIT)
        V = np.where(self.bad[:, None, None], np.eye(self.q), V)
        self.lam = lam
        self.CV = C.astype(complex) @ V
        self.VB = np.linalg.solve(V, B.astype(complex))

    def __call__(self, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
        D = self.D[idx].astype(complex)
        if self.q == 0:
            return D
        r = 1.0 / (1j * w[:, None] - self.lam[idx])
        out = (self.CV[idx] * r[:, None, :]) @ self.VB[idx] + D
        bad = self.bad[idx]
        if bad.any():
            k = np.nonzero(bad)[0]
            M = 1j * w[k, None, None] * np.eye(self.q) - self.A[idx[k]]
            out[k] = self.C[idx[k]] @ np.linalg.solve(M, self.B[idx[k]].astype(complex)) + D[k]
        return out


def channel_table(names: Sequence[str], dynamics: Mapping[str, Any], delays: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """``(coefficients (k, 3), delays (k,))`` of the named channels for :func:`channel_response`:
    each name's ``Dynamics.coefficients()`` (ideal ``(1, 0, 0)`` when it has none) and delay (0)."""
    coef = np.array([dynamics[k].coefficients() if k in dynamics else (1.0, 0.0, 0.0) for k in names], dtype=float)
    return coef.reshape(len(names), 3), np.array([delays.get(k, 0.0) for k in names], dtype=float)


def channel_response(coef: np.ndarray, tau: np.ndarray, w: np.ndarray, delays: bool) -> np.ndarray:
    """Per-channel ``c0 / (c0 + c1 jw - c2 w^2) * exp(-jw tau)``, shape (K, channels)."""
    jw = 1j * w[:, None]
    h = coef[:, 0] / (coef[:, 0] + coef[:, 1] * jw + coef[:, 2] * jw * jw)
    if delays and tau.any():
        # named, not a temporary: numpy would compute ``h * <temporary>`` in the temporary's
        # buffer as ``<temporary> * h`` once it is 256 KiB or more, and complex products round
        # differently with the operands swapped; a point's response would then depend on how
        # many (point, w) pairs share its batch (see ``_Loop.responses``)
        e = np.exp(-jw * tau)
        h = h * e
    return h



def illinois(fun: Callable[[np.ndarray, np.ndarray], np.ndarray], sel: np.ndarray, a: np.ndarray, b: np.ndarray,
              fa: np.ndarray, fb: np.ndarray, iters: int = 80) -> np.ndarray:
    """Vectorized Illinois regula falsi: roots of ``fun(sel, t)`` in brackets ``[a, b]``."""
    a, b, fa, fb = a.copy(), b.copy(), fa.copy(), fb.copy()
    act = np.arange(a.size)
    for _ in range(iters):
        if act.size == 0:
            break
        A_, B_, FA, FB = a[act], b[act], fa[act], fb[act]
        c = B_ - FB * (B_ - A_) / (FB - FA)
        bad = ~np.isfinite(c) | (c <= np.minimum(A_, B_)) | (c >= np.maximum(A_, B_))
        c = np.where(bad, 0.5 * (A_ + B_), c)  # bisection safeguard
        fc = fun(sel[act], c)
        flip = fc * FB < 0
        a[act] = np.where(flip, B_, A_)
        fa[act] = np.where(flip, FB, 0.5 * FA)
        b[act], fb[act] = c, fc
        done = (np.abs(b[act] - a[act]) <= 1e-11 * (1.0 + np.abs(c))) | (np.abs(fc) < 1e-14) | ~np.isfinite(fc)
        act = act[~done]
    return b


def peak_refine(fun: Callable[[np.ndarray, np.ndarray], np.ndarray], sel: np.ndarray, x: np.ndarray, f: np.ndarray,
                 iters: int = 14, ftol: float = 1e-12) -> np.ndarray:
    """Vectorized safeguarded parabolic search for maxima; returns the refined maxima.

    ``x`` (K, 3) are increasing abscissae with values ``f`` whose middle is the largest (a coarse
    peak and its neighbours). Each step evaluates the vertex of the parabola through the three
    points, or a golden-section point of the larger half when the vertex is unusable or every
    third step (which guarantees the bracket shrinks), and keeps the best three around the peak.
    A bracket stops once its width is below 1e-10 (relative) or its three values are within
    ``ftol`` (relative) of each other: for a locally quadratic peak the maximum then exceeds the
    middle value by less than that spread.
    """
    x, f = x.copy(), f.copy()
    act = np.nonzero(x[:, 2] - x[:, 0] > 1e-10)[0]
    for it in range(iters):
        if act.size == 0:
            break
        x1, x2, x3 = x[act].T
        f1, f2, f3 = f[act].T
        a, b = (x2 - x1) * (f2 - f3), (x2 - x3) * (f2 - f1)
        u = x2 - 0.5 * ((x2 - x1) * a - (x2 - x3) * b) / (a - b)
        width = x3 - x1
        golden = np.where(x3 - x2 > x2 - x1, x2 + 0.381966 * (x3 - x2), x2 - 0.381966 * (x2 - x1))
        bad = ~np.isfinite(u) | (u <= x1) | (u >= x3) | (np.abs(u - x2) < 1e-6 * width) | (it % 3 == 2)
        u = np.where(bad, golden, u)
        fu = fun(sel[act], u)
        up = fu > f2
        left = u < x2
        nx = np.where(up[:, None],
                      np.where(left[:, None], np.stack([x1, u, x2], 1), np.stack([x2, u, x3], 1)),
                      np.where(left[:, None], np.stack([u, x2, x3], 1), np.stack([x1, x2, u], 1)))
        nf = np.where(up[:, None],
                      np.where(left[:, None], np.stack([f1, fu, f2], 1), np.stack([f2, fu, f3], 1)),
                      np.where(left[:, None], np.stack([fu, f2, f3], 1), np.stack([f1, f2, fu], 1)))
        x[act], f[act] = nx, nf
        flat = nf[:, 1] - np.minimum(nf[:, 0], nf[:, 2]) <= ftol * np.abs(nf[:, 1])
        act = act[(nx[:, 2] - nx[:, 0] > 1e-10 * (1.0 + np.abs(nx[:, 1]))) & np.isfinite(fu) & ~flat]
    return x[:, 1], f[:, 1]
