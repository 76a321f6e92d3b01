"""Upper bounds of the structured singular value mu for diagonal complex perturbations.

Used by the all-loops-at-once disk margins: ``mu(M) <= inf_D sigma_max(D M D^-1)``. Osborne
(Frobenius) balancing gives the exact optimum for 2 x 2 matrices; gradient steps on ``log D`` at
the peak polish it for larger ones. Everything is batched over a leading axis of small matrices.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["sigma_max", "osborne", "scaled", "mu_upper", "mu_polish"]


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
    G = np.conj(np.swapaxes(M, 1, 2)) @ M
    if q == 3:
        # largest eigenvalue of the Hermitian G by the trigonometric solution of its cubic
        g = G.real.copy()
        a = (g[:, 0, 0] + g[:, 1, 1] + g[:, 2, 2]) / 3.0
        Bm = G - a[:, None, None] * np.eye(3)
        pp = np.sqrt((np.abs(Bm) ** 2).sum(axis=(1, 2)) / 6.0)
        safe = pp > 1e-150 * np.maximum(a, 1e-300)
        Bn = Bm / np.where(safe, pp, 1.0)[:, None, None]
        det = (Bn[:, 0, 0] * (Bn[:, 1, 1] * Bn[:, 2, 2] - Bn[:, 1, 2] * Bn[:, 2, 1])
               - Bn[:, 0, 1] * (Bn[:, 1, 0] * Bn[:, 2, 2] - Bn[:, 1, 2] * Bn[:, 2, 0])
               + Bn[:, 0, 2] * (Bn[:, 1, 0] * Bn[:, 2, 1] - Bn[:, 1, 1] * Bn[:, 2, 0])).real
        phi = np.arccos(np.clip(0.5 * det, -1.0, 1.0)) / 3.0
        return np.sqrt(np.maximum(a + np.where(safe, 2.0 * pp * np.cos(phi), 0.0), 0.0))
    return np.sqrt(np.maximum(np.linalg.eigvalsh(G)[:, -1], 0.0))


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
    return sigma_max(scaled(M, osborne(M)))


def mu_polish(M: np.ndarray, iters: int = 30, x0: np.ndarray | None = None, return_x: bool = False) -> Any:
    """Tighter D-scaled bound: gradient descent on log D from the Osborne scaling.

    ``d sigma_max(D M D^-1) / d log d_i = sigma (|u_i|^2 - |v_i|^2)`` for the top singular pair;
    the bound is convex in ``log D`` (Sezginer & Overton 1990). Steps are accepted only when they
    lower the bound, so the result is never above the starting value (Osborne's, or the
    scaling ``x0`` when given: a warm start from a nearby frequency).
    """
    q = M.shape[-1]
    if q <= 2:
        return (mu_upper(M), osborne(M)) if return_x else mu_upper(M)
    x = osborne(M) if x0 is None else x0.copy()
    best = sigma_max(scaled(M, x))
    if x0 is not None:  # never worse than a fresh Osborne start
        xo = osborne(M)
        vo = sigma_max(scaled(M, xo))
        x = np.where((vo < best)[:, None], xo, x)
        best = np.minimum(vo, best)
    step = np.full(M.shape[0], 1.0)
    for _ in range(iters):
        U, s, Vh = np.linalg.svd(scaled(M, x))
        g = np.abs(U[:, :, 0]) ** 2 - np.abs(Vh[:, 0, :]) ** 2
        xn = x - step[:, None] * g
        val = sigma_max(scaled(M, xn))
        ok = val < best
        x = np.where(ok[:, None], xn, x)
        best = np.where(ok, val, best)
        step = np.where(ok, step * 1.5, step * 0.3)
    return (best, x) if return_x else best
