"""Small batched linear-algebra kernels shared by the design modules (LQR PI, tuner, adaptive data).

Every function works point by point on a leading batch dimension: a point's result never depends
on which other points share its batch (numpy's stacked LAPACK calls factor each matrix on its own).
"""

from __future__ import annotations

import numpy as np

__all__ = ["kron_solve", "lyap_sym", "stable_basis"]


def kron_solve(A1: np.ndarray, A2: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve the Sylvester equations ``A1 X + X A2 = rhs`` for ``X``, batched, by the Kronecker form.

    Parameters
    ----------
    A1 : numpy.ndarray
        ``(N, n1, n1)``.
    A2 : numpy.ndarray
        ``(N, n2, n2)``.
    rhs : numpy.ndarray
        ``(N, n1, n2)``.

    Returns
    -------
    numpy.ndarray
        ``(N, n1, n2)``.

    Raises
    ------
    numpy.linalg.LinAlgError
        Where the operator is singular at some point (``A1`` and ``-A2`` share an eigenvalue).

    Notes
    -----
    Row-major ``vec``: ``vec(A1 X) = (A1 kron I) vec X`` and ``vec(X A2) = (I kron A2^T) vec X``.
    The operator is filled by ``n1 + n2`` strided block copies (an einsum against identities took
    ten times longer than the LU solve itself at these sizes); its entries, and so the solution,
    are those of ``einsum(A1, I) + einsum(I, A2)`` bit for bit (up to the sign of zeros).
    Small sizes only (the LU is ``(n1 n2)^3``).
    """
    N, n1, _ = A1.shape
    n2 = A2.shape[-1]
    return np.linalg.solve(_operator(A1, A2), rhs.reshape(N, n1 * n2, 1)).reshape(N, n1, n2)


def stable_basis(H: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A real basis of the invariant subspace of the ``n`` leftmost eigenvalues of each ``H``.

    Parameters
    ----------
    H : numpy.ndarray
        ``(N, 2n, 2n)`` real (a Hamiltonian: ``n`` eigenvalues in each open half plane when the
        Riccati equation has a stabilizing solution).
    n : int
        Dimension of the subspace.

    Returns
    -------
    basis : numpy.ndarray
        ``(N, 2n, n)`` real: ``Re v`` for a real eigenvalue and the first of a conjugate pair,
        ``Im v`` for the second (LAPACK's real eigenvector columns), which spans the same real
        subspace as the complex eigenvectors.
    split : numpy.ndarray
        ``(N,)`` bool: the ``n`` leftmost eigenvalues are in the open left half plane and the
        others in the right one (else the basis is meaningless).

    Notes
    -----
    Real arithmetic throughout: numpy returns real eigenvectors for a batch whose eigenvalues are
    all real and complex ones otherwise, so taking the real basis also keeps a point's downstream
    numbers independent of what else is in its batch. The eigenvalues of a conjugate pair have
    bitwise equal real parts (LAPACK's ``dgeev``), so a stable sort keeps a pair together and the
    split never separates it.
    """
    lam, V = np.linalg.eig(H)
    order = np.argsort(lam.real, axis=1, kind="stable")
    re = np.take_along_axis(lam.real, order, axis=1)
    split = (re[:, n - 1] < 0) & (re[:, n] > 0)
    sel = order[:, :n]
    Vs = np.take_along_axis(V, sel[:, None, :], axis=2)
    second = np.take_along_axis(np.imag(lam), sel, axis=1) < 0
    return np.where(second[:, None, :], np.imag(Vs), np.real(Vs)), split


def _operator(A1: np.ndarray, A2: np.ndarray) -> np.ndarray:
    """``(N, n1 n2, n1 n2)`` matrix of ``X -> A1 X + X A2`` on row-major ``vec X``."""
    N, n1, _ = A1.shape
    n2 = A2.shape[-1]
    K = np.zeros((N, n1, n2, n1, n2))
    for k in range(n2):
        K[:, :, k, :, k] = A1
    A2t = A2.transpose(0, 2, 1)
    for i in range(n1):
        K[:, i, :, i, :] += A2t
    return K.reshape(N, n1 * n2, n1 * n2)


_SYM_INDEX: dict[int, tuple[np.ndarray, ...]] = {}


def _sym_index(n: int) -> tuple[np.ndarray, ...]:
    """Upper-triangle indices ``(i, j)`` of an ``n x n`` matrix and the ``(n^2, m^2)`` matrix ``T``
    (``m = n (n + 1) / 2``) with ``vec(A) T = vec(L_A)``, ``L_A`` the Lyapunov operator
    ``X -> A^T X + X A`` on the upper triangles of symmetric ``X``."""
    hit = _SYM_INDEX.get(n)
    if hit is None:
        i, j = np.triu_indices(n)
        m = len(i)
        T = np.zeros((n * n, m, m))
        # (A^T X + X A)_ij = sum_k A_ki X_kj + X_ik A_kj; X_kj = x_(a,b) for {k, j} = {a, b}
        for e, (ie, je) in enumerate(zip(i, j)):
            for u, (a, b) in enumerate(zip(i, j)):
                for k, col in ((a, b), (b, a)) if a != b else ((a, b),):
                    if col == je:  # A_(k, ie) X_(k, je)
                        T[k * n + ie, e, u] += 1.0
                    if k == ie:  # X_(ie, k) A_(k, je) with X_(ie, k) = x_(a, b): k is the other index
                        T[col * n + je, e, u] += 1.0
        hit = _SYM_INDEX[n] = (i, j, T.reshape(n * n, m * m))
    return hit


def lyap_sym(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Solve the Lyapunov equations ``A^T X + X A = C`` for symmetric ``X``, batched.

    Parameters
    ----------
    A : numpy.ndarray
        ``(N, n, n)``, with no two eigenvalues summing to zero (e.g. Hurwitz).
    C : numpy.ndarray
        ``(N, n, n)`` symmetric (its upper triangle is used).

    Returns
    -------
    numpy.ndarray
        ``(N, n, n)`` symmetric.

    Raises
    ------
    numpy.linalg.LinAlgError
        Where the operator is singular at some point.

    Notes
    -----
    The operator restricted to symmetric matrices: the ``n (n + 1) / 2`` equations of the upper
    triangle in the ``n (n + 1) / 2`` unknowns of the upper triangle (column ``(i, j)`` of the full
    Kronecker matrix plus column ``(j, i)``), assembled as one product of ``vec A`` with a constant
    0/1 matrix. An LU of 15 unknowns instead of 25 for ``n = 5``, and the solution is symmetric by
    construction. Same solution as :func:`kron_solve` up to round-off.
    """
    N, n, _ = A.shape
    i, j, T = _sym_index(n)
    m = len(i)
    # every entry of the operator is a sum of at most two entries of A (times 1 or 2), so the
    # product's rounding does not depend on the order BLAS adds in, nor on the batch
    K = (A.reshape(N, n * n) @ T).reshape(N, m, m)
    y = np.linalg.solve(K, C[:, i, j, None])[..., 0]
    X = np.empty((N, n, n))
    X[:, i, j] = y
    X[:, j, i] = y
    return X
