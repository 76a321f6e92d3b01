"""Adaptive design data per grid point: P (30.63), P_nu and L_nu (30.96–30.98), projection bounds,
dead-zone radius and the Lyapunov margin, batched over points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from schedgen.design import systems
from schedgen.design.linalg import lyap_sym, stable_basis
from schedgen.design.adaptive.regressor import HURWITZ_TOL, RESIDUAL_TOL, Regressor
from schedgen.design.adaptive.spec import AdaptiveSpec
from schedgen.errors import DesignError
from schedgen.limits import MAX_TABLE_VALUE

__all__ = ['AdaptiveDesign', 'ModeMatrices', 'servo_system', 'adaptive_design', 'theta_max_bound', 'dead_zone_radius', 'lyapunov_margin', 'ideal_parameters']

# --------------------------------------------------------------------------------------------
# Design data per point
# --------------------------------------------------------------------------------------------


def servo_system(
    A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A = [[0, C_p], [0, A_p]]``, ``B = [D_p; B_p]``, ``B_c = [-I; 0]`` (30.81), batched.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        ``(..., n_p, n_p)``, ``(..., n_p, m)``, ``(..., p, n_p)``, ``(..., p, m)``.

    Returns
    -------
    A, B, B_c : numpy.ndarray
        ``(..., n, n)``, ``(..., n, m)``, ``(..., n, p)`` with ``n = p + n_p``.
    """
    lead = np.broadcast_shapes(A_p.shape[:-2], B_p.shape[:-2], C_p.shape[:-2], D_p.shape[:-2])
    A, B = systems.servo_system(*(np.broadcast_to(M, lead + M.shape[-2:]) for M in (A_p, B_p, C_p, D_p)))
    p, n = C_p.shape[-2], A.shape[-1]
    B_c = np.zeros(lead + (n, p))
    B_c[..., :p, :] = -np.eye(p)
    return A, B, B_c


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def _rel(res: np.ndarray, *terms: np.ndarray) -> np.ndarray:
    """``||res||_F / max(1, sum ||term||_F)`` per point."""
    scale = sum(np.linalg.norm(t, axis=(-2, -1)) for t in terms)
    return np.linalg.norm(res, axis=(-2, -1)) / np.maximum(1.0, scale)


def _are_terms(X: np.ndarray, A: np.ndarray, Q: np.ndarray, rinv: float) -> tuple[np.ndarray, ...]:
    lin = X @ np.swapaxes(A, -1, -2) + A @ X
    quad = rinv * (X @ X)
    return lin - quad + Q, lin, quad


#: Relative residual of (30.97) after one Newton-Kleinman step above which a second step is taken
#: (a few units of round-off: below it a step would change ``X`` by less than its own rounding).
_NEWTON_AGAIN: float = 1e-15


def _dual_are(A: np.ndarray, Q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``X A^T + A X - X X / r + Q = 0`` (30.97 with ``R = r I``), batched.

    Stable eigenvectors of the Hamiltonian, a Newton-Kleinman step, a second one where the relative
    residual is still above :data:`_NEWTON_AGAIN`, scipy's Schur solver where it is still above
    :data:`RESIDUAL_TOL`. Returns ``X`` and the relative residual.
    """
    N, n, _ = A.shape
    rinv = 1.0 / r
    H = np.zeros((N, 2 * n, 2 * n))
    H[:, :n, :n] = np.swapaxes(A, -1, -2)
    H[:, :n, n:] = -rinv * np.eye(n)
    H[:, n:, :n] = -Q
    H[:, n:, n:] = -A
    X = np.zeros((N, n, n))

    def newton(X: np.ndarray, res: np.ndarray) -> np.ndarray:
        """One Newton-Kleinman step ``Ac Y + Y Ac^T = -res``, ``Ac = A - X / r``; NaN where singular."""
        Ac = np.swapaxes(A - rinv * X, -1, -2)
        try:
            return _sym(X + lyap_sym(Ac, -res))
        except np.linalg.LinAlgError:  # point by point, so that one singular point spoils only itself
            out = np.full_like(X, np.nan)
            for i in range(len(X)):
                try:
                    out[i] = _sym(X[i] + lyap_sym(Ac[i : i + 1], -res[i : i + 1])[0])
                except np.linalg.LinAlgError:
                    pass
            return out

    try:
        Vs, _ = stable_basis(H, n)  # real basis of the stable subspace
        X = _sym(np.linalg.solve(np.swapaxes(Vs[:, :n], -1, -2), np.swapaxes(Vs[:, n:], -1, -2)))
        X = np.swapaxes(X, -1, -2)
        X = newton(X, _are_terms(X, A, Q, rinv)[0])
    except np.linalg.LinAlgError:
        X = np.full((N, n, n), np.nan)
    X = np.where(np.isfinite(X), X, np.nan)
    with np.errstate(invalid="ignore"):
        terms = _are_terms(np.nan_to_num(X), A, Q, rinv)
        rel = np.where(np.isfinite(X).all((1, 2)), _rel(*terms), np.inf)
        # a second step only where the first did not reach round-off (it would move X by less)
        again = np.flatnonzero(np.isfinite(rel) & (rel > _NEWTON_AGAIN))
        if again.size:
            X[again] = newton(X[again], terms[0][again])
            X[again] = np.where(np.isfinite(X[again]), X[again], np.nan)
            ok = np.isfinite(X[again]).all((1, 2))
            rel[again] = np.where(ok, _rel(*_are_terms(np.nan_to_num(X[again]), A[again], Q, rinv)), np.inf)
    for i in np.flatnonzero(~(rel <= RESIDUAL_TOL)):
        import scipy.linalg  # only here: a design whose batched solve settles every point never loads scipy

        try:
            Xi = scipy.linalg.solve_continuous_are(A[i].T, np.eye(n), Q, r * np.eye(n))
        except (np.linalg.LinAlgError, ValueError):
            continue
        X[i] = _sym(Xi)
        rel[i] = _rel(*_are_terms(X[i : i + 1], A[i : i + 1], Q, rinv))[0]
    return X, rel


class ModeMatrices:
    """The two matrices that depend on the mode, for anything holding ``mode``, ``PB``, ``Pnu_inv_B``
    and ``L_nu`` (the design data per point, or their interpolation at a flight condition)."""

    mode: str
    PB: np.ndarray
    Pnu_inv_B: np.ndarray
    L_nu: np.ndarray

    @property
    def WB(self) -> np.ndarray:
        """``(..., n, m)`` the law's ``W B``: ``P B`` (mrac) or ``P_nu^-1 B`` (observer)."""
        return self.PB if self.mode == "mrac" else self.Pnu_inv_B

    @property
    def L(self) -> np.ndarray:
        """``(..., n, n)`` reference-model error feedback: 0 (mrac) or ``L_nu`` (observer, 30.91)."""
        return np.zeros_like(self.L_nu) if self.mode == "mrac" else self.L_nu


@dataclass(frozen=True, eq=False)
class AdaptiveDesign(ModeMatrices):
    """Adaptive design data of one loop at ``N`` points (module docstring for the equations).

    Where ``designed[i] == 0`` every per-point array is NaN and ``reason[i]`` says why.

    Parameters
    ----------
    mode : str
        ``"mrac"`` or ``"observer"``.
    nu : float
        ``nu`` of (30.98).
    A, B, B_c : numpy.ndarray
        ``(N, n, n)``, ``(N, n, m)``, ``(N, n, p)`` servo system (30.81).
    K_servo : numpy.ndarray
        ``(N, m, n)`` baseline gain, ``u_bl = -K_servo x``.
    A_cl, B_cl : numpy.ndarray
        ``(N, n, n)``, ``(N, n, p)`` ideal closed loop (30.84)-(30.86), ``B_cl = B_c``.
    P : numpy.ndarray
        ``(N, n, n)`` solution of (30.63).
    P_nu, L_nu : numpy.ndarray
        ``(N, n, n)`` solution of (30.97) and ``L_nu = (1 + 1/nu) P_nu`` (30.96).
    PB, Pnu_inv_B : numpy.ndarray
        ``(N, n, m)`` ``P B`` and ``P_nu^-1 B``.
    theta_max : numpy.ndarray
        ``(N, m)`` projection bound per input channel (:func:`theta_max_bound`).
    e0 : numpy.ndarray
        ``(N,)`` dead-zone radius ``e_0`` of (30.72) (0: no dead-zone).
    lyapunov_residual, riccati_residual : numpy.ndarray
        ``(N,)`` relative residuals ``||res||_F / max(1, sum of ||terms||_F)`` of (30.63) and
        (30.97).
    observer_residual : numpy.ndarray
        ``(N,)`` relative residual of (30.103), ``A_nu^T P~ + P~ A_nu + R_nu^-1 + P~ Q_nu P~ = 0``
        with ``P~ = P_nu^-1``, the inequality the observer law's proof uses.
    inverse_residual : numpy.ndarray
        ``(N,)`` ``||P_nu (P_nu^-1 B) - B||_F / max(1, ||B||_F)``.
    p_min_eig, p_nu_min_eig : numpy.ndarray
        ``(N,)`` smallest eigenvalue of ``P`` and ``P_nu`` (> 0).
    a_cl_max_real, a_nu_max_real : numpy.ndarray
        ``(N,)`` ``max Re eig A_cl`` and ``max Re eig (A_cl - L_nu)`` (30.100), < 0.
    designed : numpy.ndarray
        ``(N,)`` int8, 1 where every equation was solved within :data:`RESIDUAL_TOL`.
    reason : list of str
        Per point, ``''`` or why not designed.
    regressor : Regressor
        Layout of ``Phi``.
    gamma : numpy.ndarray
        ``(N_phi,)`` diagonal of ``Gamma``.
    """

    mode: str
    nu: float
    A: np.ndarray
    B: np.ndarray
    B_c: np.ndarray
    K_servo: np.ndarray
    A_cl: np.ndarray
    B_cl: np.ndarray
    P: np.ndarray
    P_nu: np.ndarray
    L_nu: np.ndarray
    PB: np.ndarray
    Pnu_inv_B: np.ndarray
    theta_max: np.ndarray
    e0: np.ndarray
    lyapunov_residual: np.ndarray
    riccati_residual: np.ndarray
    observer_residual: np.ndarray
    inverse_residual: np.ndarray
    p_min_eig: np.ndarray
    p_nu_min_eig: np.ndarray
    a_cl_max_real: np.ndarray
    a_nu_max_real: np.ndarray
    designed: np.ndarray
    reason: list[str]
    regressor: Regressor
    gamma: np.ndarray = field(metadata={"per_point": False})

    @property
    def n_points(self) -> int:
        """Number of points ``N``."""
        return len(self.designed)

    @property
    def A_m(self) -> np.ndarray:
        """``(N, n, n)`` error dynamics ``A_cl - L`` (30.95)."""
        return self.A_cl - self.L


def theta_max_bound(
    K_servo: np.ndarray, reg: Regressor, lambda_min: float, uncertainty_bound: Sequence[float] | float, eps: float
) -> np.ndarray:
    """Projection bound ``theta_max`` per input channel (Table 30.3), batched.

    ``theta_max_j = sqrt(1 + eps) [(1/lambda_min - 1) sqrt(s ||K_servo[j, :]||^2 + f) + b_j]``,
    with ``s = 1`` if the regressor has the ``state`` term, ``f = 1`` if it has ``feedforward``
    (else 0) and ``b_j`` the bound on ``||Theta_d[:, j]||``. Column ``j`` of the ideal parameters
    (:func:`ideal_parameters`) is ``(1/lambda_j - 1) [K_servo[j, :]^T; -e_j]`` plus
    ``Theta_d[:, j]``, so its norm is at most the bracket for every ``lambda_j`` in
    ``[lambda_min, 1]``; the factor ``sqrt(1 + eps)`` puts it inside ``Omega_0 = {||theta|| <=
    theta_max / sqrt(1 + eps)}``, where Table 30.3's convex inequality holds.

    Parameters
    ----------
    K_servo : numpy.ndarray
        ``(..., m, n)`` baseline gain.
    reg : Regressor
        Regressor layout.
    lambda_min : float
        Worst-case effectiveness in ``(0, 1]``.
    uncertainty_bound : float or sequence of float
        ``b_j`` (scalar or ``(m,)``).
    eps : float
        Projection tolerance ``epsilon``.

    Returns
    -------
    numpy.ndarray
        ``(..., m)``.
    """
    K = np.asarray(K_servo, dtype=float)
    s = 1.0 if reg.has("state") else 0.0
    f = 1.0 if reg.has("feedforward") else 0.0
    kn2 = (K**2).sum(axis=-1)
    return math.sqrt(1.0 + eps) * ((1.0 / lambda_min - 1.0) * np.sqrt(s * kn2 + f) + np.asarray(uncertainty_bound, dtype=float))


def dead_zone_radius(W: np.ndarray, A_m: np.ndarray, noise_bound: float, delta: float) -> np.ndarray:
    """Dead-zone radius ``e_0`` of (30.72) from a process-noise bound, batched.

    With ``de/dt = A_m e + xi``, ``||xi|| <= xi_max`` and ``V_e = e^T W e``,
    ``dV_e/dt <= -lambda_min(Q_W) ||e||^2 + 2 lambda_max(W) ||e|| xi_max`` (``Q_W = -(A_m^T W +
    W A_m) > 0``), so noise alone drives ``e`` into the level set of ``V_e`` through the ball of
    radius ``r_0 = 2 lambda_max(W) xi_max / lambda_min(Q_W)``, whose largest error is
    ``r_0 sqrt(cond W)``. The dead-zone starts adapting (``mu > 0``) only beyond that:
    ``delta e_0 = r_0 sqrt(cond W)``.

    Parameters
    ----------
    W : numpy.ndarray
        ``(..., n, n)`` the law's weight, ``P`` or ``P_nu^-1``.
    A_m : numpy.ndarray
        ``(..., n, n)`` error dynamics, ``A_cl`` or ``A_cl - L_nu``.
    noise_bound : float
        ``xi_max >= 0``; 0 gives ``e_0 = 0`` (no dead-zone).
    delta : float
        ``delta`` in ``(0, 1)``.

    Returns
    -------
    numpy.ndarray
        ``(...,)`` ``e_0``.
    """
    W = np.asarray(W, dtype=float)
    QW = -_sym(np.swapaxes(A_m, -1, -2) @ W + W @ A_m)
    ew = np.linalg.eigvalsh(W)
    eq = np.linalg.eigvalsh(QW)
    r0 = 2.0 * ew[..., -1] * noise_bound / eq[..., 0]
    return r0 * np.sqrt(ew[..., -1] / ew[..., 0]) / delta


def lyapunov_margin(A_m: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``max eig sym(A_m^T W + W A_m) / max eig W``, batched: < 0 where ``V = e^T W e`` decreases.

    The inequality the adaptive laws' proofs rest on (30.63), (30.103), in a form that can be
    checked between grid nodes with interpolated matrices (``W = P`` with ``A_m = A_cl``, or
    ``W = P_nu^-1`` with ``A_m = A_cl - L_nu``). At a node it is ``-lambda_min(Q_W) / lambda_max(W)``,
    minus the guaranteed decay rate of ``V_e``; a value >= 0, or a ``W`` that is not positive
    definite (reported as ``+inf``), means the interpolated law has lost its Lyapunov function.

    Parameters
    ----------
    A_m, W : numpy.ndarray
        ``(..., n, n)``.

    Returns
    -------
    numpy.ndarray
        ``(...,)`` in 1/s.
    """
    A_m, W = np.asarray(A_m, dtype=float), _sym(np.asarray(W, dtype=float))
    ew = np.linalg.eigvalsh(W)
    lhs = np.linalg.eigvalsh(_sym(np.swapaxes(A_m, -1, -2) @ W + W @ A_m))[..., -1]
    return np.where(ew[..., 0] > 0, lhs / np.where(ew[..., -1] > 0, ew[..., -1], 1.0), np.inf)


def adaptive_design(
    A_p: np.ndarray,
    B_p: np.ndarray,
    C_p: np.ndarray,
    D_p: np.ndarray,
    K_servo: np.ndarray,
    spec: AdaptiveSpec,
    *,
    cl_poles: np.ndarray | None = None,
) -> AdaptiveDesign:
    """Adaptive design data (30.63), (30.96)-(30.98), Table 30.3, (30.72) of one loop at ``N`` points.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        ``(N, n_p, n_p)``, ``(N, n_p, m)``, ``(N, p, n_p)``, ``(N, p, m)`` loop plants.
    K_servo : numpy.ndarray
        ``(N, m, p + n_p)`` stored baseline servo gain (``DesignResult.K_servo``), ``u_bl = -K_servo
        x``. NaN where the baseline was not designed.
    spec : AdaptiveSpec
        Mode, weights, regressor, rates and bounds.
    cl_poles : numpy.ndarray, optional
        ``(N, p + n_p)`` eigenvalues of ``A_cl = A - B K_servo`` where the caller has them (the
        baseline design's servo closed-loop poles, computed from the same matrix); rows with a
        non-finite entry are computed here.

    Returns
    -------
    AdaptiveDesign

    Raises
    ------
    DesignError
        Inconsistent array shapes (not for per-point failures: NaN inputs, a non-Hurwitz
        ``A_cl`` or an unsolved equation give ``designed = 0`` and a reason).
    """
    A_p, B_p, C_p, D_p, K = (np.asarray(a, dtype=float) for a in (A_p, B_p, C_p, D_p, K_servo))
    if A_p.ndim != 3 or A_p.shape[1] != A_p.shape[2]:
        raise DesignError(f"adaptive design: A_p has shape {A_p.shape}, expected (N, n_p, n_p)")
    N, n_p = A_p.shape[:2]
    m = B_p.shape[-1] if B_p.ndim == 3 else -1
    p = C_p.shape[1] if C_p.ndim == 3 else -1
    n = p + n_p
    for label, a, tail in (("B_p", B_p, (n_p, m)), ("C_p", C_p, (p, n_p)), ("D_p", D_p, (p, m)), ("K_servo", K, (m, n))):
        if a.ndim != 3 or a.shape != (N,) + tail:
            raise DesignError(f"adaptive design: {label} has shape {a.shape}, expected {(N,) + tail}")
    reg = spec.regressor
    if (len(reg.outputs), len(reg.states), len(reg.inputs)) != (p, n_p, m):
        raise DesignError(
            f"adaptive design: the regressor is for {len(reg.outputs)} outputs, {len(reg.states)} states and "
            f"{len(reg.inputs)} inputs, the plant has {p}, {n_p} and {m}"
        )
    Q, Q0 = np.asarray(spec.lyapunov_q, dtype=float), np.asarray(spec.q0, dtype=float)
    if Q.shape != (n, n) or Q0.shape != (n, n):
        raise DesignError(f"adaptive design: lyapunov_q {Q.shape} and q0 {Q0.shape}, expected ({n}, {n})")
    nu = float(spec.nu)

    reason = [""] * N
    ok = np.ones(N, dtype=bool)
    finite = np.ones(N, dtype=bool)
    for a in (A_p, B_p, C_p, D_p, K):
        finite &= np.isfinite(a).all(axis=(1, 2))
    for i in np.flatnonzero(~finite):
        ok[i] = False
        reason[i] = "plant or baseline gain not finite (no trim, linearization or baseline design here)"
    clean = [np.where(finite[:, None, None], a, 0.0) for a in (A_p, B_p, C_p, D_p, K)]
    A, B, B_c = servo_system(*clean[:4])
    K = clean[4]
    A_cl = A - B @ K
    # stable placeholder where not finite (never solved: kept for the stored A_cl's NaN rows)
    A_cl = np.where(finite[:, None, None], A_cl, -np.eye(n))
    a_cl_max = np.full(N, -1.0)
    known = np.zeros(N, bool) if cl_poles is None else finite & np.isfinite(cl_poles).all(axis=1)
    if known.any():
        a_cl_max[known] = np.asarray(cl_poles)[known].real.max(axis=1)
    todo = finite & ~known
    if todo.any():
        a_cl_max[todo] = np.linalg.eigvals(A_cl[todo]).real.max(axis=1)
    tol = HURWITZ_TOL * np.maximum(1.0, np.linalg.norm(A_cl, axis=(1, 2)))
    for i in np.flatnonzero(ok & ~(a_cl_max < -tol)):
        ok[i] = False
        reason[i] = (
            f"ideal closed loop A_cl = A - B K_servo is not Hurwitz (max Re eig {a_cl_max[i]:.4g}): no reference "
            "model for the adaptive law (30.84)"
        )
    A_cl = np.where(ok[:, None, None], A_cl, -np.eye(n))

    # Every equation below is solved only at the points still designed (idx): each point's
    # numbers are its own (batched LAPACK factors each matrix on its own), the others are NaN.
    idx = np.flatnonzero(ok)
    Ni = idx.size
    Ac, Bi = A_cl[idx], B[idx]

    # --- (30.63): A_cl^T P + P A_cl = -Q ---
    At = np.swapaxes(Ac, -1, -2)
    Qi = np.broadcast_to(Q, (Ni, n, n))
    P = _sym(lyap_sym(Ac, -Qi)) if Ni else np.zeros((0, n, n))
    AtP, PA = At @ P, P @ Ac
    # backward-error scale ||A'P|| + ||PA|| + ||Q||: the sum A'P + PA cancels to -Q, so scaling by it
    # would flag well-solved points whose P is large (ill-conditioned closed-loop eigenvectors)
    lyap_res = _rel(AtP + PA + Q, AtP, PA, Qi)

    # --- (30.97)-(30.98) ---
    r = nu / (nu + 1.0)
    Q_nu = Q0 + (nu + 1.0) / nu * np.eye(n)
    P_nu, ric_res = _dual_are(Ac, Q_nu, r) if Ni else (np.zeros((0, n, n)), np.zeros(0))
    P_nu = np.nan_to_num(P_nu)
    L_nu = (1.0 + 1.0 / nu) * P_nu
    A_nu = Ac - L_nu
    a_nu_max = np.linalg.eigvals(A_nu).real.max(axis=1) if Ni else np.zeros(0)
    p_min = np.linalg.eigvalsh(P)[:, 0] if Ni else np.zeros(0)
    p_nu_min = np.linalg.eigvalsh(P_nu)[:, 0] if Ni else np.zeros(0)
    PB = P @ Bi
    safe = np.where((p_nu_min > 0)[:, None, None], P_nu, np.eye(n))
    Pnu_inv_B = np.linalg.solve(safe, Bi)
    inv_res = np.linalg.norm(safe @ Pnu_inv_B - Bi, axis=(1, 2)) / np.maximum(1.0, np.linalg.norm(Bi, axis=(1, 2)))
    Pt = np.linalg.inv(safe)
    obs_terms = np.swapaxes(A_nu, -1, -2) @ Pt + Pt @ A_nu
    obs_q = np.eye(n) / r + Pt @ Q_nu @ Pt
    obs_res = _rel(obs_terms + obs_q, obs_terms, obs_q)

    checks = (
        (lyap_res <= RESIDUAL_TOL, lambda j: f"Lyapunov equation (30.63) residual {lyap_res[j]:.2g} > {RESIDUAL_TOL:g}"),
        (p_min > 0, lambda j: f"P of (30.63) not positive definite (min eig {p_min[j]:.3g})"),
        (ric_res <= RESIDUAL_TOL, lambda j: f"Riccati equation (30.97) residual {ric_res[j]:.2g} > {RESIDUAL_TOL:g} (nu = {nu:g})"),
        (p_nu_min > 0, lambda j: f"P_nu of (30.97) not positive definite (min eig {p_nu_min[j]:.3g})"),
        (a_nu_max < 0, lambda j: f"A_cl - L_nu not Hurwitz (max Re eig {a_nu_max[j]:.3g}), contradicting (30.102)"),
    )
    for passed, why in checks:
        for j in np.flatnonzero(ok[idx] & ~passed):
            ok[idx[j]] = False
            reason[idx[j]] = why(j)

    W, A_m = (P, Ac) if spec.mode == "mrac" else (Pt, A_nu)
    if spec.deadzone_e0 is not None:
        e0_i = np.full(Ni, float(spec.deadzone_e0))
    else:
        e0_i = dead_zone_radius(W, A_m, spec.noise_bound, spec.deadzone_delta) if Ni else np.zeros(0)

    def full(a: np.ndarray) -> np.ndarray:
        """``a`` at the points ``idx`` into an ``(N, ...)`` array, NaN at the others."""
        out = np.full((N,) + a.shape[1:], np.nan)
        out[idx] = a
        return out

    P, P_nu, L_nu, PB, Pnu_inv_B, e0 = (full(a) for a in (P, P_nu, L_nu, PB, Pnu_inv_B, e0_i))
    lyap_res, ric_res, obs_res, inv_res, p_min, p_nu_min, a_nu_max = (
        full(a) for a in (lyap_res, ric_res, obs_res, inv_res, p_min, p_nu_min, a_nu_max))
    th_max = theta_max_bound(K, reg, spec.lambda_min, spec.uncertainty_bound, spec.projection_epsilon)
    # a value no file may serve (schedgen.limits.MAX_TABLE_VALUE): every reader would refuse the file
    for name, arr in (("P", P), ("P_nu", P_nu), ("L_nu", L_nu), ("PB", PB), ("Pnu_inv_B", Pnu_inv_B), ("theta_max", th_max),
                      ("e0", e0), ("A", A), ("B", B), ("A_cl", A_cl), ("K_servo", K)):
        peak = np.abs(np.where(np.isfinite(arr), arr, 0.0)).reshape(N, -1).max(axis=1, initial=0.0)
        for i in np.flatnonzero(ok & (peak > MAX_TABLE_VALUE)):
            ok[i] = False
            reason[i] = (f"{name} entry of magnitude {peak[i]:.3g} > {MAX_TABLE_VALUE:g}, the largest a schedule holds "
                         "(check uncertainty_bound, lambda_min, the weights and the model's units)")

    bad = ~ok
    out = {
        "A": A, "B": B, "B_c": B_c, "K_servo": K, "A_cl": A_cl, "B_cl": B_c.copy(), "P": P, "P_nu": P_nu,
        "L_nu": L_nu, "PB": PB, "Pnu_inv_B": Pnu_inv_B, "theta_max": th_max, "e0": e0,
        "lyapunov_residual": lyap_res, "riccati_residual": ric_res, "observer_residual": obs_res,
        "inverse_residual": inv_res, "p_min_eig": p_min, "p_nu_min_eig": p_nu_min, "a_cl_max_real": a_cl_max,
        "a_nu_max_real": a_nu_max,
    }
    for key, val in out.items():
        val = np.array(val, dtype=float)
        val[bad] = np.nan
        out[key] = val
    return AdaptiveDesign(
        mode=spec.mode, nu=nu, designed=ok.astype(np.int8), reason=reason, regressor=reg,
        gamma=np.array(spec.gamma_vector), **out,
    )


def ideal_parameters(
    K_servo: np.ndarray, lam: np.ndarray, reg: Regressor, theta_d: np.ndarray | None = None
) -> np.ndarray:
    """Ideal parameters ``Theta*`` of the augmentation form, batched (module docstring).

    Parameters
    ----------
    K_servo : numpy.ndarray
        ``(..., m, n)`` baseline gain.
    lam : numpy.ndarray
        ``(..., m)`` diagonal of ``Lambda`` (> 0).
    reg : Regressor
        Regressor layout.
    theta_d : numpy.ndarray, optional
        ``(..., N_phi, m)`` matched uncertainty ``f = theta_d^T Phi`` in the same layout.

    Returns
    -------
    numpy.ndarray
        ``(..., N_phi, m)``: ``K_servo^T (Lambda^-1 - I)`` in the state block,
        ``-(Lambda^-1 - I)`` in the feed-forward block, plus ``theta_d``.
    """
    K = np.asarray(K_servo, dtype=float)
    lam = np.asarray(lam, dtype=float)
    lead = np.broadcast_shapes(K.shape[:-2], lam.shape[:-1])
    m = K.shape[-2]
    th = np.zeros(lead + (reg.size, m))
    idx = reg.slices()
    g = 1.0 / lam - 1.0
    if "state" in idx:
        th[..., idx["state"], :] = np.swapaxes(K, -1, -2) * g[..., None, :]
    if "feedforward" in idx:
        th[..., idx["feedforward"], :] = -np.eye(m) * g[..., None, :]
    if theta_d is not None:
        th = th + np.asarray(theta_d, dtype=float)
    return th
