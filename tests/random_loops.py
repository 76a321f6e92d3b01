"""Random lateral-like and pitch-like loops with LQR-PI gains, for the margins tests that compare
two computations of the same margins (kernel and numpy, a batch and its points)."""

import numpy as np
import scipy.linalg as sla


def lqr_pi(A, B, C):
    """``(K_I, K_Px)`` of the integral-augmented LQR (Q = diag(1, ..., 10, ...), R = I)."""
    n, m = B.shape
    p = C.shape[0]
    At = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Bt = np.vstack([B, np.zeros((p, m))])
    P = sla.solve_continuous_are(At, Bt, np.diag(np.r_[np.ones(n), 10.0 * np.ones(p)]), np.eye(m))
    K = Bt.T @ P
    return K[:, n:], K[:, :n]


def loops(N, seed, pitch=True):
    """``N`` lateral-like loops (3 states, 2 inputs: beta, p, r; aileron, rudder) and, with
    ``pitch``, ``N`` pitch-like ones (2 states, 1 input, a regulated output with feedthrough),
    each stacked as ``[A, B, C, D, K_I, K_Px]``. Returns ``(lateral, pitch)`` (``pitch`` None
    without it; the lateral loops then come from a stream of their own)."""
    rng = np.random.default_rng(seed)
    lat, lon = [], []
    for _ in range(N):
        s = rng.uniform(0.5, 2.0)
        A = np.array([[-0.3 * s, 0.05, -1.0], [-8.0 * s, -2.0 * s, 0.6], [3.0 * s, -0.05, -0.4 * s]])
        A += 0.1 * rng.normal(size=A.shape)
        B = np.array([[0.0, 0.03], [-10.0 * s, 1.5], [-0.5, -4.0 * s]]) * rng.uniform(0.5, 2.0, (1, 2))
        C = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
        lat.append((A, B, C, np.zeros((2, 2)), *lqr_pi(A, B, C)))
        if not pitch:
            continue
        A = np.array([[-1.0 * s, 0.95], [-5.0 * s * rng.uniform(0.5, 1.5), -1.5 * s]])
        B = np.array([[-0.1], [-12.0 * s]])
        C = np.array([[rng.uniform(-1, 1), 1.0]])
        D = rng.uniform(-0.1, 0.1, (1, 1))
        lon.append((A, B, C, D, *lqr_pi(A, B, C)))
    return _stack(lat), (_stack(lon) if pitch else None)


def _stack(rows):
    return [np.stack(x) for x in zip(*rows)]
