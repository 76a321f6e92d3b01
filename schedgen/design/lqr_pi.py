"""Model-following LQR PI design per grid point (chapter 30.4, equations 30.11–30.41, 30.81–30.86).

For every design loop of the configuration this module

1. cuts the loop plant ``(A_p, B_p, C_p, D_p)`` (30.11) out of the full linear model
   (:func:`cut_plant`),
2. builds the reference model ``(A_ref, B_ref, C_ref, D_ref)`` (30.12), with unity DC gain (30.13)
   (:func:`reference_model`),
3. checks the existence conditions — ``(A_p, B_p)`` stabilizable and the rank condition (30.83) —
   and solves the LQR problem on the extended system (30.14)–(30.21) with the CARE (30.25);
   ``K = R^-1 B~^T P`` (30.26, 30.37) is partitioned as ``(K_I, K_P^x, K_P^xref)`` (30.28, 30.39)
   (:func:`design_points`).

Everything is batched over grid points (leading dimension ``N``); a point where the design does
not exist is marked ``designed = 0`` with a reason and NaN gains, never an exception.

How the CARE is solved
----------------------
The extended state is ``x~ = (e_yI, x_p, x_ref)``. The reference-model states are not driven by
``u`` and do not feed back into ``(e_yI, x_p)``, so ``A~`` is block upper triangular and
``B~ = [B~_s; 0]`` where ``(A~_s, B~_s)`` is the servomechanism system (Fig. 30.3, 30.81). Writing
``P = [[P11, P12], [P12^T, P22]]`` the CARE (30.25) splits exactly into

* ``P11``: the servomechanism CARE on ``(A~_s, B~_s)`` with ``blkdiag(Q_I, Q_x)``, ``R``
  (all points at once from the stable eigenvectors of the Hamiltonian plus one batched
  Newton-Kleinman step; points whose residual is not at round-off then go to an ordered Schur
  form and finally :func:`scipy.linalg.solve_continuous_are`, one at a time);
* ``P12``: the Sylvester equation ``A_cl^T P12 + P12 A_ref = -P11 A12``, ``A12 = [-C_ref; 0]``,
  ``A_cl = A~_s - B~_s K_servo`` (30.85);
* ``P22``: a Lyapunov equation in ``A_ref`` (the only place ``Q_ref`` enters).

Hence ``K_I`` and ``K_P^x`` of the model-following design equal the servomechanism gains, and the
reference weight ``Q_ref`` changes ``P`` but never ``K``. One small CARE per point instead of two
(and no CARE with the doubled Hamiltonian spectrum the ``lqr_servo`` reference model would give).
The residual of the *full* CARE is reported per point, so the shortcut is checked every time.
"""


from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from schedgen.design.linalg import kron_solve, lyap_sym, stable_basis
from schedgen.design.loops import DesignLoop
from schedgen.design.reference import reference_model
from schedgen.design.systems import extended_system, servo_system
from schedgen.errors import DesignError
from schedgen.limits import MAX_TABLE_VALUE

__all__ = [
    "CONTROL_LAW",
    "EXISTENCE_TOL",
    "RESIDUAL_TOL",
    "DesignResult",
    "design_points",
    "design_points_with_servo_poles",
]

#: The control law and sign convention of the stored gains (30.27, 30.38, 30.18).
CONTROL_LAW: str = (
    "u = u_trim - K_I e_yI - K_Px (x_p - x_p_trim) - K_Pxref x_ref,  d/dt e_yI = y_p - y_ref; "
    "d/dt x_ref = A_ref x_ref + B_ref r,  y_ref = C_ref x_ref + D_ref r; "
    "y_p = C_p (x_p - x_p_trim) + D_p (u - u_trim) is the regulated output as deviation from its "
    "trim value, r the command as deviation from trim (schedgen design, chapter eqs. 30.11-30.41)"
)

#: Relative tolerance of the existence tests. PBH (stabilizability): every eigenvalue ``lam`` of
#: ``A_p`` with ``Re lam >= -EXISTENCE_TOL * max(1, ||A_p||_F)`` must have
#: ``sigma_min([A_p - lam I, B_p]) > EXISTENCE_TOL * max(1, ||[A_p, B_p]||_F)``. Rank condition
#: (30.83): singular values below ``EXISTENCE_TOL * sigma_max`` count as zero. AD linearizations are
#: exact to round-off (~1e-15), so 1e-8 separates structural defects from data; nearly defective
#: plants that pass get huge gains, which the margins stage shows.
EXISTENCE_TOL: float = 1e-8

#: A point whose relative Riccati residual exceeds this is marked not designed.
RESIDUAL_TOL: float = 1e-8


# --------------------------------------------------------------------------------------------
# Design
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DesignResult:
    """Model-following LQR PI design of one loop at ``N`` grid points.

    Gains follow :data:`CONTROL_LAW`. Where ``designed[i] == 0`` the gains, poles and residual are
    NaN and ``reason[i]`` says why.

    Parameters
    ----------
    name : str
        Loop name.
    K_I : numpy.ndarray
        ``(N, m, p)`` integral gains (30.39).
    K_Px : numpy.ndarray
        ``(N, m, n_p)`` plant-state gains.
    K_Pxref : numpy.ndarray
        ``(N, m, n_ref)`` reference-state gains.
    A_ref, B_ref, C_ref, D_ref : numpy.ndarray
        ``(N, n_ref, n_ref)``, ``(N, n_ref, p)``, ``(N, p, n_ref)``, ``(N, p, p)`` reference model.
    poles : numpy.ndarray
        ``(N, p + n_p + n_ref)`` complex eigenvalues of ``A~ - B~ K``, sorted by real then
        imaginary part (the reference-model eigenvalues are among them: those modes are
        uncontrollable).
    riccati_residual : numpy.ndarray
        ``(N,)`` ``||A~'P + P A~ + Q - P B~ R^-1 B~' P||_F / max(1, ||Q||_F + ||A~'P + P A~||_F +
        ||P B~ R^-1 B~' P||_F)`` of the full CARE (30.25).
    designed : numpy.ndarray
        ``(N,)`` int8, 1 where a design exists and was computed.
    reason : list of str
        Per point, ``''`` where designed, otherwise why not.
    A_cl : numpy.ndarray
        ``(N, p + n_p, p + n_p)`` ideal closed loop ``A~_s - B~_s K_servo`` of the
        servomechanism design on ``(e_yI, x_p)`` (30.84)–(30.86).
    B_cl : numpy.ndarray
        ``(N, p + n_p, p)`` its command input ``[-I; 0]``.
    K_servo : numpy.ndarray
        ``(N, m, p + n_p)`` servomechanism gain ``(K_I, K_P^x)``; equal to ``[K_I, K_Px]`` of the
        model-following design (block-triangular CARE, module docstring).
    loop_states, loop_inputs, loop_outputs, ref_states : tuple of str
        Labels of ``x_p``, ``u``, ``y_p`` and ``x_ref``.
    """

    name: str
    K_I: np.ndarray
    K_Px: np.ndarray
    K_Pxref: np.ndarray
    A_ref: np.ndarray
    B_ref: np.ndarray
    C_ref: np.ndarray
    D_ref: np.ndarray
    poles: np.ndarray
    riccati_residual: np.ndarray
    designed: np.ndarray
    reason: list[str]
    A_cl: np.ndarray
    B_cl: np.ndarray
    K_servo: np.ndarray
    loop_states: tuple[str, ...]
    loop_inputs: tuple[str, ...]
    loop_outputs: tuple[str, ...]
    ref_states: tuple[str, ...]

    @property
    def n_points(self) -> int:
        """Number of grid points ``N``."""
        return len(self.designed)


def _dominant(vec: np.ndarray, names: Sequence[str], frac: float = 0.3) -> list[str]:
    mag = np.abs(vec)
    if not mag.size or mag.max() == 0:
        return []
    return [names[i] for i in np.argsort(-mag) if mag[i] >= frac * mag.max()]


def _stabilizability(A_p: np.ndarray, B_p: np.ndarray, states: Sequence[str], inputs: Sequence[str]) -> str:
    """PBH test on the unstable and marginal eigenvalues; '' or a reason."""
    scale_a = max(1.0, np.linalg.norm(A_p))
    scale = max(1.0, np.linalg.norm(np.hstack([A_p, B_p])))
    n = A_p.shape[0]
    for lam in np.linalg.eigvals(A_p):
        if lam.real < -EXISTENCE_TOL * scale_a:
            continue
        M = np.hstack([A_p - lam * np.eye(n), B_p.astype(complex)])
        u, s, _ = np.linalg.svd(M)
        if s[-1] <= EXISTENCE_TOL * scale:
            involved = _dominant(u[:, -1], states)
            return (
                f"(A_p, B_p) not stabilizable: mode {lam:.4g} (mostly {involved}) is not moved by inputs "
                f"{list(inputs)} (PBH: sigma_min/scale = {s[-1] / scale:.2g} <= {EXISTENCE_TOL:g}); "
                "add an input that acts on it or drop the states from the loop"
            )
    return ""


def _full_row_rank(M: np.ndarray, where: np.ndarray) -> np.ndarray:
    """The rank test of (30.83), ``sigma_min(M) > EXISTENCE_TOL sigma_max(M)`` by the SVD, at the
    points ``where`` (False elsewhere); ``M`` is ``(N, k, l)`` with ``k <= l`` (full row rank).

    With ``G = M M^T`` (``M`` itself when square), ``(sigma_min / sigma_max)^2 >= 1 / (||M||_F^2
    ||G^-1||_F)`` (``sigma_min^2 = lambda_min(G) >= 1 / ||G^-1||_F``, ``sigma_max <= ||M||_F``):
    where that bound, from one batched inverse, exceeds the threshold 100 times the test passes
    for certain (the rounding of either computation is ``eps cond(M)^2 < 1e-4`` relative there),
    and the SVD decides only at the other points. The outcome is the SVD test's at every point.
    """
    N, k, l = M.shape
    full = np.zeros(N, bool)
    idx = np.flatnonzero(where)
    Mi = M[idx]
    try:
        with np.errstate(all="ignore"):
            if k == l:
                bound = 1.0 / (np.linalg.norm(Mi, axis=(1, 2)) * np.linalg.norm(np.linalg.inv(Mi), axis=(1, 2)))
            else:
                G_inv = np.linalg.inv(Mi @ Mi.transpose(0, 2, 1))
                bound = np.sqrt(1.0 / (np.linalg.norm(Mi, axis=(1, 2)) ** 2 * np.linalg.norm(G_inv, axis=(1, 2))))
        sure = bound > 100.0 * EXISTENCE_TOL  # (NaN: not sure)
    except np.linalg.LinAlgError:  # an exactly singular M among them: the SVD everywhere
        sure = np.zeros(idx.size, bool)
    full[idx[sure]] = True
    rest = idx[~sure]
    if rest.size:
        sv = np.linalg.svd(M[rest], compute_uv=False)
        full[rest] = sv[:, -1] > EXISTENCE_TOL * sv[:, 0]
    return full


def _rank_reason(M: np.ndarray, s: np.ndarray, n_p: int, outputs: Sequence[str], inputs: Sequence[str]) -> str:
    rank = int((s > EXISTENCE_TOL * s[0]).sum()) if s[0] > 0 else 0
    need = M.shape[0]
    u, _, _ = np.linalg.svd(M)
    involved = _dominant(u[n_p:, -1], outputs)
    what = f"output(s) {involved}" if involved else "the plant (a mode at s = 0)"
    return (
        f"rank condition (30.83) fails: rank {rank} < {need}: {what} not independently controllable at "
        f"steady state by inputs {list(inputs)} (dependent outputs or a transmission zero at s = 0); "
        "choose other regulated outputs"
    )


def _care_hint(At: np.ndarray, Q: np.ndarray, labels: Sequence[str]) -> str:
    """Name imaginary-axis modes of A~ that the weights do not see (no stabilizing CARE solution)."""
    n = At.shape[0]
    scale = max(1.0, np.linalg.norm(At))
    for lam in np.linalg.eigvals(At):
        if abs(lam.real) > 1e-6 * scale:
            continue
        M = np.vstack([At - lam * np.eye(n), Q.astype(complex)])
        _, s, vh = np.linalg.svd(M)
        if s[-1] <= 1e-6 * scale:
            return (
                f"; mode {lam:.4g} (mostly {_dominant(vh[-1].conj(), labels)}) is on the imaginary axis and "
                "unweighted: weight it in weights.state or regulate it"
            )
    return ""


def _block_diag(*blocks: np.ndarray) -> np.ndarray:
    """Block-diagonal matrix of square blocks (scipy.linalg.block_diag without importing scipy)."""
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    k = 0
    for b in blocks:
        r = b.shape[0]
        out[k : k + r, k : k + r] = b
        k += r
    return out


def _care(A: np.ndarray, B: np.ndarray, G: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Stabilizing solution of the CARE ``A'P + PA + Q - P G P = 0`` (``G = B R^-1 B'``), (30.25).

    The stable invariant subspace of the Hamiltonian by an ordered real Schur form (Laub's
    method), polished by one Newton-Kleinman step (a Lyapunov solve, which squares the error):
    several times faster than :func:`scipy.linalg.solve_continuous_are` on these small systems.
    Where the answer's relative residual is not at round-off level (badly scaled or nearly
    uncontrollable problems), scipy's balanced symplectic solver decides.
    """
    import scipy.linalg  # only here: a run whose batched CARE settles every point never loads scipy

    n = A.shape[0]
    H = np.block([[A, -G], [-Q, -A.T]])

    def residual(P: np.ndarray) -> tuple[np.ndarray, float]:
        lyap = A.T @ P + P @ A
        quad = P @ G @ P
        scale = max(1.0, np.linalg.norm(Q) + np.linalg.norm(lyap) + np.linalg.norm(quad))
        res = lyap + Q - quad
        return res, float(np.linalg.norm(res)) / scale

    try:
        _, Z, sdim = scipy.linalg.schur(H, output="real", sort="lhp")
        if sdim == n:
            P = np.linalg.solve(Z[:n, :n].T, Z[n:, :n].T).T
            P = 0.5 * (P + P.T)
            res, _ = residual(P)
            # Newton-Kleinman: (A - G P)' X + X (A - G P) = -res(P)
            X = scipy.linalg.solve_continuous_lyapunov((A - G @ P).T, -res)
            P = P + 0.5 * (X + X.T)
            if np.isfinite(P).all() and residual(P)[1] <= 1e-13:
                return P
    except (np.linalg.LinAlgError, ValueError):
        pass
    return scipy.linalg.solve_continuous_are(A, B, Q, R)


def _care_batch(A: np.ndarray, G: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stabilizing CARE solutions (30.25) of a batch by the Hamiltonian's eigenvectors.

    ``P = X2 X1^-1`` from a real basis ``[X1; X2]`` of the invariant subspace of the ``n`` stable
    eigenvalues of ``H = [[A, -G], [-Q, -A']]`` (one batched eigendecomposition,
    :func:`~schedgen.design.linalg.stable_basis`), polished by one batched Newton-Kleinman step
    (a Lyapunov solve on the symmetric matrices, :func:`~schedgen.design.linalg.lyap_sym`).
    ``X1`` counts as singular when its 1-norm condition number reaches 1e12 (one LU, against an
    SVD for the 2-norm one). Returns ``P`` and a mask of the
    points whose relative residual is at round-off (<= 1e-13); the others (a Hamiltonian with
    eigenvalues on or near the imaginary axis, defective or badly scaled) are for :func:`_care`.
    """
    N, n, _ = A.shape
    At = A.transpose(0, 2, 1)
    H = np.concatenate([np.concatenate([A, -G], axis=2), np.concatenate([np.broadcast_to(-Q, A.shape), -At], axis=2)], axis=1)
    X, ok = stable_basis(H, n)  # real basis: P = X2 X1^-1 whatever basis of the subspace
    X1, X2 = X[:, :n], X[:, n:]
    with np.errstate(all="ignore"):  # cond is inf where X1 is singular
        good = ok & (np.linalg.cond(X1, 1) < 1e12)  # X1 singular: no stabilizing solution this way
    X1 = np.where(good[:, None, None], X1, np.eye(n))
    P = np.linalg.solve(X1.transpose(0, 2, 1), X2.transpose(0, 2, 1)).transpose(0, 2, 1)
    P = 0.5 * (P + P.transpose(0, 2, 1))

    def residual(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lyap = At @ P + P @ A
        quad = P @ G @ P
        res = lyap + Q - quad
        scale = np.maximum(1.0, np.linalg.norm(Q) + np.linalg.norm(lyap, axis=(1, 2)) + np.linalg.norm(quad, axis=(1, 2)))
        return res, np.linalg.norm(res, axis=(1, 2)) / scale

    with np.errstate(all="ignore"):
        res, _ = residual(P)
        Acl = A - G @ P
        Acl = np.where(good[:, None, None], Acl, -np.eye(n))  # a solvable Lyapunov equation where unused
        try:
            Xn = lyap_sym(Acl, -np.where(good[:, None, None], res, 0.0))  # symmetric: n(n+1)/2 unknowns
        except np.linalg.LinAlgError:  # a singular Lyapunov operator somewhere: drop those points
            Xn = np.zeros_like(P)
            for i in np.flatnonzero(good):
                try:
                    Xn[i] = lyap_sym(Acl[i : i + 1], -res[i : i + 1])[0]
                except np.linalg.LinAlgError:
                    good[i] = False
        P = P + 0.5 * (Xn + Xn.transpose(0, 2, 1))
        _, rel = residual(P)
    good &= np.isfinite(P).all(axis=(1, 2)) & (rel <= 1e-13)
    return P, good


def design_points(
    A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray, loop: DesignLoop
) -> DesignResult:
    """Model-following LQR PI design (30.14)–(30.41) of one loop at ``N`` points.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        Loop plants, shapes ``(N, n_p, n_p)``, ``(N, n_p, m)``, ``(N, p, n_p)``, ``(N, p, m)``
        (from :func:`cut_plant`). Non-finite entries (e.g. infeasible trim points) give
        ``designed = 0``.
    loop : DesignLoop
        Weights, reference model and labels.

    Returns
    -------
    DesignResult
        Gains, reference model, closed-loop poles, Riccati residual, existence flags and the
        servomechanism ideal closed loop, per point.

    Raises
    ------
    DesignError
        Array shapes inconsistent with each other or with the loop (not for per-point failures).

    Notes
    -----
    Per point: the existence conditions — ``(A_p, B_p)`` stabilizable (PBH with
    :data:`EXISTENCE_TOL`) and ``rank [[A_p, B_p], [C_p, D_p]] = n_p + p`` (30.83), which together
    make the servomechanism pair ``(A~_s, B~_s)`` stabilizable — then the servomechanism CARE
    (30.25)/(30.86) with ``blkdiag(Q_I, Q_x)``, ``R`` for all points at once by the Hamiltonian's
    stable eigenvectors plus a Newton-Kleinman step (:func:`_care_batch`; per point by an ordered
    Schur form or :func:`scipy.linalg.solve_continuous_are` where that does not reach round-off),
    the exact block completion for the reference-model
    states (module docstring; requires ``A_ref`` Hurwitz, which every reference type is), and
    ``K = R^-1 B~^T P`` (30.26, 30.37) partitioned as (30.39). A CARE failure, a non-stabilizing
    solution or a residual above :data:`RESIDUAL_TOL` gives ``designed = 0`` with the reason.
    """
    return design_points_with_servo_poles(A_p, B_p, C_p, D_p, loop)[0]


def design_points_with_servo_poles(
    A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray, loop: DesignLoop
) -> tuple[DesignResult, np.ndarray]:
    """:func:`design_points` and the ``(N, p + n_p)`` eigenvalues of its ``A_cl`` (unsorted, as
    computed; NaN where not designed), which the adaptive design needs again."""
    A_p, B_p, C_p, D_p = (np.asarray(a, dtype=float) for a in (A_p, B_p, C_p, D_p))
    n_p, m, p = len(loop.states), len(loop.inputs), len(loop.outputs)
    for label, a, tail in (("A_p", A_p, (n_p, n_p)), ("B_p", B_p, (n_p, m)), ("C_p", C_p, (p, n_p)), ("D_p", D_p, (p, m))):
        if a.ndim != 3 or a.shape[1:] != tail:
            raise DesignError(f"design '{loop.name}': {label} has shape {a.shape}, expected (N, {tail[0]}, {tail[1]})")
    N = A_p.shape[0]
    if not (B_p.shape[0] == C_p.shape[0] == D_p.shape[0] == N):
        raise DesignError(
            f"design '{loop.name}': plant arrays have {[a.shape[0] for a in (A_p, B_p, C_p, D_p)]} points, expected one N"
        )
    n_s = p + n_p
    n_ref = loop.n_ref
    nan = np.nan
    reason = [""] * N
    ok = np.ones(N, dtype=bool)

    finite = np.isfinite(A_p).all((1, 2)) & np.isfinite(B_p).all((1, 2)) & np.isfinite(C_p).all((1, 2)) & np.isfinite(D_p).all((1, 2))
    for i in np.flatnonzero(~finite):
        ok[i] = False
        reason[i] = "plant matrices not finite (no trim or linearization at this point)"
    # sanitized copies so batched linear algebra never sees NaN
    Ap, Bp, Cp, Dp = (np.where(finite[:, None, None], a, 0.0) for a in (A_p, B_p, C_p, D_p))

    # --- existence: stabilizability (PBH on the unstable/marginal modes only) ---
    eig_p = np.linalg.eigvals(Ap)
    scale_a = np.maximum(1.0, np.linalg.norm(Ap, axis=(1, 2)))
    suspect = (eig_p.real >= -EXISTENCE_TOL * scale_a[:, None]).any(axis=1) & ok
    pi, pk = np.nonzero(suspect[:, None] & (eig_p.real >= -EXISTENCE_TOL * scale_a[:, None]))
    if pi.size:
        # batched PBH screen: a mode clearly moved by the inputs (sigma_min well above the test's
        # threshold) needs no per-point test; the rest get the exact test and its message
        Mp = np.concatenate([Ap[pi] - eig_p[pi, pk][:, None, None] * np.eye(n_p), Bp[pi].astype(complex)], axis=2)
        smin = np.linalg.svd(Mp, compute_uv=False)[:, -1]
        scale_ab = np.maximum(1.0, np.linalg.norm(np.concatenate([Ap, Bp], axis=2), axis=(1, 2)))
        suspect = np.zeros(N, bool)
        suspect[pi[~(smin > 2.0 * EXISTENCE_TOL * scale_ab[pi])]] = True
    for i in np.flatnonzero(suspect):
        why = _stabilizability(Ap[i], Bp[i], loop.states, loop.inputs)
        if why:
            ok[i] = False
            reason[i] = why
    # --- existence: rank condition (30.83) ---
    M = np.concatenate([np.concatenate([Ap, Bp], axis=2), np.concatenate([Cp, Dp], axis=2)], axis=1)
    for i in np.flatnonzero(~_full_row_rank(M, ok) & ok):
        ok[i] = False
        reason[i] = _rank_reason(M[i], np.linalg.svd(M[i], compute_uv=False), n_p, loop.outputs, loop.inputs)

    # --- servomechanism CARE, one per point ---
    At_s, Bt_s = servo_system(Ap, Bp, Cp, Dp)
    Q_s = _block_diag(np.atleast_2d(loop.Q_I), np.atleast_2d(loop.Q_x))
    R = np.asarray(loop.R)
    P11 = np.zeros((N, n_s, n_s))  # zeros (not NaN) where undesigned keep batched linalg finite
    servo_labels = [f"e_{y}" for y in loop.outputs] + list(loop.states)
    G_s = Bt_s @ np.linalg.solve(R, Bt_s.transpose(0, 2, 1))
    if ok.any():
        idx = np.flatnonzero(ok)
        Pb, fine = _care_batch(At_s[idx], G_s[idx], Q_s)
        P11[idx[fine]] = Pb[fine]
        todo = idx[~fine]
    else:
        todo = idx = np.flatnonzero(ok)
    for i in todo:  # what the batched eigenvector method could not settle: Schur / scipy per point
        try:
            P11[i] = _care(At_s[i], Bt_s[i], G_s[i], Q_s, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            ok[i] = False
            reason[i] = f"Riccati equation (30.25) has no stabilizing solution ({exc})" + _care_hint(At_s[i], Q_s, servo_labels)
    Rinv = np.linalg.inv(R)
    P11 = 0.5 * (P11 + P11.transpose(0, 2, 1))
    K_servo = Rinv @ Bt_s.transpose(0, 2, 1) @ P11
    A_cl = At_s - Bt_s @ K_servo
    cl_max = np.full(N, nan)
    eig_cl = np.full((N, n_s), nan, dtype=complex)
    if ok.any():
        eig_cl[ok] = np.linalg.eigvals(A_cl[ok])
        cl_max[ok] = eig_cl[ok].real.max(axis=1)
    # a non-stabilizing CARE "solution" leaves poles on the imaginary axis up to round-off
    margin = EXISTENCE_TOL * np.maximum(1.0, np.linalg.norm(A_cl, axis=(1, 2)))
    for i in np.flatnonzero(ok & ~(cl_max < -margin)):
        ok[i] = False
        reason[i] = (
            f"Riccati solution is not stabilizing (closed-loop pole real part {cl_max[i]:.3g} >= -{margin[i]:.1g})"
            + _care_hint(At_s[i], Q_s, servo_labels)
        )
    B_cl = np.zeros((N, n_s, p))
    B_cl[:, :p, :] = -np.eye(p)

    # --- reference model and the block completion of P for the reference states ---
    if loop.reference.type == "lqr_servo":
        A_ref, B_ref, C_ref, D_ref = reference_model(loop.reference, p, (Ap, Bp, Cp, Dp), K_servo)
    else:
        A_ref, B_ref, C_ref, D_ref = (
            np.broadcast_to(a, (N,) + a.shape).copy() for a in reference_model(loop.reference, p)
        )
    At, Bt, _ = extended_system(Ap, Bp, Cp, Dp, A_ref, B_ref, C_ref, D_ref)
    n = n_s + n_ref
    P = np.zeros((N, n, n))
    P[:, :n_s, :n_s] = P11
    if n_ref:
        A12 = At[:, :n_s, n_s:]
        idx = np.flatnonzero(ok)
        if idx.size:
            # Sylvester A_cl^T P12 + P12 A_ref = -P11 A12 (both Hurwitz: unique solution)
            P12 = kron_solve(A_cl[idx].transpose(0, 2, 1), A_ref[idx], -P11[idx] @ A12[idx])
            S12 = Bt_s[idx] @ Rinv @ Bt_s[idx].transpose(0, 2, 1) @ P12
            A12i = A12[idx]
            rhs = -(A12i.transpose(0, 2, 1) @ P12 + P12.transpose(0, 2, 1) @ A12i + loop.Q_ref - P12.transpose(0, 2, 1) @ S12)
            P22 = kron_solve(A_ref[idx].transpose(0, 2, 1), A_ref[idx], rhs)
            P[idx, :n_s, n_s:] = P12
            P[idx, n_s:, :n_s] = P12.transpose(0, 2, 1)
            P[idx, n_s:, n_s:] = 0.5 * (P22 + P22.transpose(0, 2, 1))
    K = Rinv @ Bt.transpose(0, 2, 1) @ P

    # --- checks on the full extended system ---
    Q = _block_diag(np.atleast_2d(loop.Q_I), np.atleast_2d(loop.Q_x), np.atleast_2d(loop.Q_ref).reshape(n_ref, n_ref))
    lyap = At.transpose(0, 2, 1) @ P + P @ At
    quad = P @ Bt @ Rinv @ Bt.transpose(0, 2, 1) @ P
    res = np.linalg.norm(lyap + Q - quad, axis=(1, 2)) / np.maximum(
        1.0, np.linalg.norm(Q) + np.linalg.norm(lyap, axis=(1, 2)) + np.linalg.norm(quad, axis=(1, 2))
    )
    for i in np.flatnonzero(ok & ~(res <= RESIDUAL_TOL)):
        ok[i] = False
        reason[i] = f"Riccati residual {res[i]:.2g} > {RESIDUAL_TOL:g} (ill-conditioned design: check units/scaling and weights)"
    # a gain no file may serve (schedgen.limits.MAX_TABLE_VALUE): every reader would refuse the file
    for name, arr in (("gain", K), ("reference model A_ref", A_ref), ("reference model B_ref", B_ref),
                      ("reference model C_ref", C_ref), ("reference model D_ref", D_ref)):
        peak = np.abs(np.where(np.isfinite(arr), arr, 0.0)).reshape(N, -1).max(axis=1, initial=0.0)
        for i in np.flatnonzero(ok & (peak > MAX_TABLE_VALUE)):
            ok[i] = False
            reason[i] = (f"{name} entry of magnitude {peak[i]:.3g} > {MAX_TABLE_VALUE:g}, the largest a schedule holds "
                         "(check the weights' ratios and the model's units)")
    # A~ - B~ K = [[A_cl, *], [0, A_ref]] (B~ has no reference rows): its eigenvalues are those of
    # the two diagonal blocks, so no eigensolve of the whole extended closed loop
    if loop.reference.type == "lqr_servo":
        eig_ref = eig_cl  # A_ref is A_cl, computed the same way (reference_model)
    else:
        eig_ref = np.broadcast_to(np.linalg.eigvals(A_ref[0]) if N and n_ref else np.zeros(n_ref, complex), (N, n_ref))
    poles = np.concatenate([eig_cl, eig_ref], axis=1)
    order = np.lexsort((poles.imag, poles.real), axis=-1)
    poles = np.take_along_axis(poles, order, axis=-1)

    bad = ~ok
    K[bad] = nan
    poles[bad] = nan
    eig_cl[bad] = nan
    res[bad] = nan
    K_servo[bad] = nan
    A_cl[bad] = nan
    if loop.reference.type == "lqr_servo":
        for a in (A_ref, B_ref, C_ref, D_ref):
            a[bad] = nan
    return DesignResult(
        name=loop.name,
        K_I=K[:, :, :p],
        K_Px=K[:, :, p:n_s],
        K_Pxref=K[:, :, n_s:],
        A_ref=A_ref,
        B_ref=B_ref,
        C_ref=C_ref,
        D_ref=D_ref,
        poles=poles,
        riccati_residual=res,
        designed=ok.astype(np.int8),
        reason=reason,
        A_cl=A_cl,
        B_cl=B_cl,
        K_servo=K_servo,
        loop_states=tuple(loop.states),
        loop_inputs=tuple(loop.inputs),
        loop_outputs=tuple(loop.outputs),
        ref_states=loop.ref_states,
    ), eig_cl
