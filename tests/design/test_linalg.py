"""The batched kernels of the design stage (schedgen.design.linalg, the LQR PI CARE, the adaptive
dual ARE) against scipy's solvers and the defining equations, and their independence of the batch.

Oracles: scipy.linalg.solve_continuous_are (balanced symplectic / Schur method) and
solve_continuous_lyapunov (Bartels-Stewart), which share no code with the batched eigenvector
and Kronecker methods under test; the invariant-subspace test checks ``H X = X M`` directly.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import scipy.linalg

from schedgen.design import design_points, parse_design
from schedgen.design.adaptive.data import _dual_are
from schedgen.design.linalg import kron_solve, lyap_sym, stable_basis
from schedgen.design.lqr_pi import _care_batch


def _stabilizable(rng: np.random.Generator, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """A Gaussian pair (controllable with probability one; the Kalman test makes sure)."""
    while True:
        A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
        ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
        if np.linalg.svd(ctrb, compute_uv=False)[-1] > 1e-3 * np.linalg.norm(ctrb):
            return A, B


def test_care_batch_matches_scipy_on_random_stabilizable_systems():
    """P of the batched Hamiltonian-eigenvector CARE (+ one Newton-Kleinman step) equals scipy's.

    Tolerance 1e-10 relative (Frobenius): both are backward stable, so they agree to about the
    CARE's condition number times machine epsilon; for these well-conditioned draws (Q, R positive
    definite, controllable pairs) that is far below 1e-10, while a wrong subspace, a lost conjugate
    pair or a sign error would be O(1).
    """
    rng = np.random.default_rng(7)
    for n, m in ((2, 1), (3, 2), (5, 2), (6, 3)):
        pairs = [_stabilizable(rng, n, m) for _ in range(12)]
        A = np.stack([a for a, _ in pairs])
        B = np.stack([b for _, b in pairs])
        L = rng.normal(size=(n, n))
        Q = L @ L.T + 0.1 * np.eye(n)
        R = np.diag(rng.uniform(0.5, 2.0, size=m))
        G = B @ np.linalg.inv(R) @ B.transpose(0, 2, 1)
        P, fine = _care_batch(A, G, Q)
        assert fine.all()
        for k in range(len(A)):
            ref = scipy.linalg.solve_continuous_are(A[k], B[k], Q, R)
            assert np.linalg.norm(P[k] - ref) <= 1e-10 * np.linalg.norm(ref), (n, m, k)
            assert np.array_equal(P[k], P[k].T)
            assert np.linalg.eigvals(A[k] - G[k] @ P[k]).real.max() < 0  # the stabilizing solution


def test_lyap_sym_and_kron_solve_match_scipy():
    """lyap_sym solves A^T X + X A = C on the symmetric matrices, kron_solve A1 X + X A2 = C.

    Tolerance 1e-11 relative: a Hurwitz A shifted by -2 I keeps the operator's condition number
    small (~10^2), so both solutions agree with Bartels-Stewart to ~1e-14."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 5):
        A = rng.normal(size=(20, n, n)) - 2.0 * np.eye(n) * (1 + np.abs(rng.normal(size=(20, 1, 1))))
        C = rng.normal(size=(20, n, n))
        C = C + C.transpose(0, 2, 1)
        X = lyap_sym(A, C)
        Y = kron_solve(A.transpose(0, 2, 1), A, C)
        assert np.array_equal(X, X.transpose(0, 2, 1))
        # one BLAS product assembles the batch's operators: each point's solution is its own
        assert all(np.array_equal(lyap_sym(A[k : k + 1], C[k : k + 1])[0], X[k]) for k in range(20))
        assert np.array_equal(lyap_sym(A[::-1], C[::-1]), X[::-1])
        for k in range(20):
            ref = scipy.linalg.solve_continuous_lyapunov(A[k].T, C[k])
            assert np.linalg.norm(X[k] - ref) <= 1e-11 * np.linalg.norm(ref)
            assert np.linalg.norm(Y[k] - ref) <= 1e-11 * np.linalg.norm(ref)
    A1, A2 = rng.normal(size=(4, 3, 3)) - 3 * np.eye(3), rng.normal(size=(4, 2, 2)) - 3 * np.eye(2)
    rhs = rng.normal(size=(4, 3, 2))
    Z = kron_solve(A1, A2, rhs)
    for k in range(4):
        ref = scipy.linalg.solve_sylvester(A1[k], A2[k], rhs[k])
        assert np.linalg.norm(Z[k] - ref) <= 1e-11 * np.linalg.norm(ref)


def test_stable_basis_spans_the_stable_invariant_subspace():
    """A real basis X of the n stable eigenvalues' subspace: H X = X M with eig M the stable
    eigenvalues of H (Hamiltonians of random CAREs, conjugate pairs included). Tolerances 1e-10:
    eigenvalues of these well-separated spectra are accurate to ~1e-13."""
    rng = np.random.default_rng(5)
    n = 4
    pairs = [_stabilizable(rng, n, 2) for _ in range(10)]
    H = np.stack([np.block([[a, -b @ b.T], [-np.eye(n), -a.T]]) for a, b in pairs])
    X, split = stable_basis(H, n)
    assert split.all() and X.dtype == np.float64
    had_pair = False
    for k in range(len(H)):
        M = np.linalg.lstsq(X[k], H[k] @ X[k], rcond=None)[0]
        assert np.linalg.norm(H[k] @ X[k] - X[k] @ M) <= 1e-10 * np.linalg.norm(H[k])
        lam = np.linalg.eigvals(H[k])
        stable = np.sort_complex(lam[lam.real < 0])
        assert np.abs(np.sort_complex(np.linalg.eigvals(M)) - stable).max() <= 1e-10 * np.abs(lam).max()
        had_pair |= bool((stable.imag != 0).any())
    assert had_pair  # the conjugate-pair columns (Re v, Im v) were exercised


def _loop(n_p: int, m: int, p: int, ref: str) -> tuple[object, SimpleNamespace]:
    model = SimpleNamespace(states=[f"x{i}" for i in range(n_p)], inputs=[f"u{i}" for i in range(m)],
                            outputs=[f"y{i}" for i in range(p)])
    refm = {"type": ref, **({"time_constants": [0.5] * p} if ref == "first_order" else {})}
    (loop,) = parse_design(
        [{"name": "b", "states": model.states, "inputs": model.inputs, "outputs": model.outputs, "reference_model": refm,
          "weights": {"integral": [0.01] * p, "state": [0.0] * n_p, "input": [1.0] * m}}], model)
    return loop, model


def test_design_does_not_depend_on_the_batch():
    """Every per-point output of design_points is the same bit for bit whether a point is designed
    alone, in a batch, or in another order: numpy returns real eigenvectors for a batch whose
    Hamiltonians all have real spectra and complex ones otherwise, so the batch mixes a point with
    a real spectrum (asserted) and points with complex pairs."""
    rng = np.random.default_rng(11)
    loop, _ = _loop(1, 1, 1, "first_order")
    A = np.concatenate([[[[-5.0]]], rng.normal(size=(5, 1, 1)) - 0.5, [[[np.nan]]]])
    B = np.concatenate([[[[1.0]]], rng.normal(size=(5, 1, 1)) + 2.0, [[[1.0]]]])
    C, D = np.ones((7, 1, 1)), np.zeros((7, 1, 1))
    H = np.array([[[0, 1, 0, 0], [0, -5.0, 0, -1], [-0.01, 0, 0, 0], [0, 0, -1, 5.0]]])
    assert np.isreal(np.linalg.eigvals(H)).all()  # point 0: a real Hamiltonian spectrum
    whole = design_points(A, B, C, D, loop)
    assert whole.designed[:6].all() and not whole.designed[6]
    fields = ("K_I", "K_Px", "K_Pxref", "poles", "riccati_residual", "A_cl", "K_servo", "designed")
    for order in (list(range(7)), [6, 5, 4, 3, 2, 1, 0]):
        parts = [design_points(A[[k]], B[[k]], C[[k]], D[[k]], loop) for k in order]
        rev = design_points(A[order], B[order], C[order], D[order], loop)
        for name in fields:
            a = getattr(whole, name)[order]
            assert np.array_equal(a, np.concatenate([getattr(r, name) for r in parts]), equal_nan=True), name
            assert np.array_equal(a, getattr(rev, name), equal_nan=True), name
        assert [whole.reason[k] for k in order] == [r.reason[0] for r in parts] == rev.reason


def test_dual_are_matches_scipy_and_does_not_depend_on_the_batch():
    """The adaptive design's X A^T + A X - X X / r + Q = 0 (30.97): scipy's CARE on the dual pair
    (A^T, I) with R = r I is the oracle (1e-10 relative, as for the LQR CARE), and each point's X
    is the same bit for bit alone or in the batch."""
    rng = np.random.default_rng(2)
    n = 5
    A = rng.normal(size=(8, n, n)) - 3.0 * np.eye(n)
    assert (np.linalg.eigvals(A).real.max(axis=1) < 0).all()
    Q = np.eye(n) * 11.0 + 0.5 * np.ones((n, n))
    r = 0.1 / 1.1
    X, rel = _dual_are(A, Q, r)
    assert (rel <= 1e-14).all()
    for k in range(len(A)):
        ref = scipy.linalg.solve_continuous_are(A[k].T, np.eye(n), Q, r * np.eye(n))
        assert np.linalg.norm(X[k] - ref) <= 1e-10 * np.linalg.norm(ref)
        Xk, relk = _dual_are(A[k : k + 1], Q, r)
        assert np.array_equal(Xk[0], X[k]) and relk[0] == rel[k]


def test_rank_condition_screen_matches_the_svd_test():
    """lqr_pi._full_row_rank against the SVD test it replaces (sigma_min > EXISTENCE_TOL
    sigma_max, numpy's SVD as the oracle), square and wide matrices with sigma_min / sigma_max
    from 1 to 1e-12 (straddling the threshold within 1 %, where the bound cannot decide), an
    exactly singular one (the batched inverse fails) and points left out."""
    from schedgen.design.lqr_pi import EXISTENCE_TOL, _full_row_rank

    rng = np.random.default_rng(5)
    ratios = np.r_[np.geomspace(1.0, 1e-12, 30), EXISTENCE_TOL * np.array([0.99, 1.01, 50.0, 200.0])]
    for k, l in ((5, 5), (3, 4), (4, 6)):
        M = []
        for r in ratios:
            U = np.linalg.qr(rng.normal(size=(k, k)))[0]
            W = np.linalg.qr(rng.normal(size=(l, l)))[0][:k]
            M.append(U @ np.diag(np.geomspace(3.0, 3.0 * r, k)) @ W)
        M = np.stack(M + [np.zeros((k, l))])
        sv = np.linalg.svd(M, compute_uv=False)
        expected = sv[:, -1] > EXISTENCE_TOL * sv[:, 0]
        where = np.ones(len(M), bool)
        where[3] = False
        got = _full_row_rank(M, where)
        np.testing.assert_array_equal(got, expected & where)
        assert (expected & where).any() and (~expected).any()
        got_ns = _full_row_rank(M[:-1], where[:-1])  # no singular matrix: the bound screens
        np.testing.assert_array_equal(got_ns, expected[:-1] & where[:-1])
