"""The adaptive law at run time (Tables 30.1–30.4): augmentation, projection (Table 30.3), dead-zone
(30.72), sigma- and e-modification (Table 30.2), and the MRAC / observer reference models.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from schedgen.design.adaptive.data import AdaptiveDesign
from schedgen.design.adaptive.spec import AdaptiveSpec

__all__ = ['augmentation', 'projection', 'dead_zone', 'law_coefficients', 'theta_dot', 'theta_step', 'reference_derivative', 'reference_zoh', 'DiscreteReference', 'discrete_reference', 'reference_step']

# --------------------------------------------------------------------------------------------
# The adaptive law
# --------------------------------------------------------------------------------------------


def augmentation(theta: np.ndarray, phi_x: np.ndarray) -> np.ndarray:
    """The adaptive term ``Theta^T Phi``, ``(..., m)``; the control is ``u = u_bl - Theta^T Phi``.

    Parameters
    ----------
    theta : numpy.ndarray
        ``(..., N_phi, m)``.
    phi_x : numpy.ndarray
        ``(..., N_phi)``.
    """
    return np.einsum("...km,...k->...m", theta, phi_x)


def projection(
    theta: np.ndarray, y: np.ndarray, theta_max: np.ndarray, eps: float, gamma: np.ndarray | None = None
) -> np.ndarray:
    """``Proj(theta, Gamma y)`` of Table 30.3, column-wise, batched.

    ``f(theta) = ((1 + eps) ||theta||^2 - theta_max^2) / (eps theta_max^2)``; where ``f > 0`` and
    ``(Gamma y)^T grad f > 0`` the result is ``Gamma y - Gamma grad f grad f^T Gamma y f /
    (grad f^T Gamma grad f)``, else ``Gamma y``.

    Parameters
    ----------
    theta : numpy.ndarray
        ``(..., N_phi, m)`` parameters; column ``j`` is projected with ``theta_max[..., j]``.
    y : numpy.ndarray
        ``(..., N_phi, m)`` the unprojected direction (without ``Gamma``).
    theta_max : numpy.ndarray
        ``(..., m)`` bounds (> 0; ``inf`` disables the projection of that column).
    eps : float
        ``epsilon > 0``.
    gamma : numpy.ndarray, optional
        ``(N_phi,)`` diagonal of ``Gamma`` (default identity).

    Returns
    -------
    numpy.ndarray
        ``(..., N_phi, m)``.

    Notes
    -----
    The test against the gradient uses ``Gamma y`` (``y^T Gamma grad f``), which is the
    condition under which the move leaves the set; it equals Table 30.3's ``y^T grad f`` test
    with ``Gamma`` pulled out of ``y``. On ``f = 1`` (``||theta|| = theta_max``) the outward
    component vanishes: ``grad f^T Proj = (1 - f) grad f^T Gamma y = 0``.
    """
    theta = np.asarray(theta, dtype=float)
    g = np.ones(theta.shape[-2]) if gamma is None else np.asarray(gamma, dtype=float)
    gy = g[:, None] * np.asarray(y, dtype=float)
    tmax = np.asarray(theta_max, dtype=float)[..., None, :]
    finite = np.isfinite(tmax)
    t2 = np.where(finite, tmax**2, 1.0)
    f = np.where(finite, ((1.0 + eps) * (theta**2).sum(axis=-2, keepdims=True) - t2) / (eps * t2), 0.0)
    grad = 2.0 * (1.0 + eps) / (eps * t2) * theta
    out_dot = (grad * gy).sum(axis=-2, keepdims=True)
    denom = (grad * g[:, None] * grad).sum(axis=-2, keepdims=True)
    active = finite & (f > 0) & (out_dot > 0)
    corr = g[:, None] * grad * (np.where(active, out_dot * f, 0.0) / np.where(active, denom, 1.0))
    return np.where(active, gy - corr, gy)


def dead_zone(e_norm: np.ndarray, e0: np.ndarray | float, delta: float) -> np.ndarray:
    """``mu(||e||) = max(0, min(1, (||e|| - delta e0) / ((1 - delta) e0)))`` (30.72); 1 where ``e0 == 0``."""
    e_norm, e0 = np.asarray(e_norm, dtype=float), np.asarray(e0, dtype=float)
    safe = np.where(e0 > 0, e0, 1.0)
    mu = np.clip((e_norm - delta * safe) / ((1.0 - delta) * safe), 0.0, 1.0)
    return np.where(e0 > 0, mu, 1.0)


def law_coefficients(spec: AdaptiveSpec) -> dict[str, float]:
    """Keyword arguments ``sigma``, ``e_sigma``, ``delta``, ``eps`` of :func:`theta_dot` for a spec."""
    return {
        "sigma": spec.sigma if spec.modification == "sigma" else 0.0,
        "e_sigma": spec.sigma if spec.modification == "e" else 0.0,
        "delta": spec.deadzone_delta,
        "eps": spec.projection_epsilon,
    }


def theta_dot(
    theta: np.ndarray,
    e: np.ndarray,
    phi_x: np.ndarray,
    WB: np.ndarray,
    gamma: np.ndarray,
    *,
    theta_max: np.ndarray | None = None,
    eps: float = 0.1,
    e0: np.ndarray | float = 0.0,
    delta: float = 0.5,
    sigma: np.ndarray | float = 0.0,
    e_sigma: np.ndarray | float = 0.0,
) -> np.ndarray:
    """The continuous adaptive law, batched over points (Tables 30.1-30.4).

    ``dTheta/dt = mu(||e||) Proj(Theta, Gamma [Phi e^T W B - sigma Theta - e_sigma ||e^T W B||
    Theta])`` for the augmentation form ``u = u_bl - Theta^T Phi`` (sign derived in the module
    docstring).

    Parameters
    ----------
    theta : numpy.ndarray
        ``(N, N_phi, m)`` current estimates.
    e : numpy.ndarray
        ``(N, n)`` tracking error ``x - x_m``.
    phi_x : numpy.ndarray
        ``(N, N_phi)`` regressor ``Phi(x)``.
    WB : numpy.ndarray
        ``(N, n, m)`` ``P B`` (mrac) or ``P_nu^-1 B`` (observer), :attr:`AdaptiveDesign.WB`.
    gamma : numpy.ndarray
        ``(N_phi,)`` diagonal of ``Gamma`` (> 0).
    theta_max : numpy.ndarray, optional
        ``(N, m)`` projection bounds; ``None`` or ``inf`` entries: no projection.
    eps : float
        Projection tolerance.
    e0 : numpy.ndarray or float
        ``(N,)`` dead-zone radius (0: no dead-zone).
    delta : float
        Dead-zone ``delta`` of (30.72).
    sigma, e_sigma : numpy.ndarray or float
        ``(N,)`` coefficients of the sigma- and e-modifications (Table 30.2); 0 disables.

    Returns
    -------
    numpy.ndarray
        ``(N, N_phi, m)``.
    """
    theta = np.asarray(theta, dtype=float)
    e = np.asarray(e, dtype=float)
    ewb = np.einsum("...i,...im->...m", e, WB)  # e^T W B, (N, m)
    y = np.asarray(phi_x, dtype=float)[..., :, None] * ewb[..., None, :]
    sig = np.asarray(sigma, dtype=float) + np.asarray(e_sigma, dtype=float) * np.linalg.norm(ewb, axis=-1)
    y = y - sig[..., None, None] * theta
    if theta_max is None:
        rate = np.asarray(gamma, dtype=float)[:, None] * y
    else:
        rate = projection(theta, y, theta_max, eps, gamma)
    mu = dead_zone(np.linalg.norm(e, axis=-1), e0, delta)
    return mu[..., None, None] * rate


def theta_step(
    theta: np.ndarray,
    e: np.ndarray,
    phi_x: np.ndarray,
    WB: np.ndarray,
    gamma: np.ndarray,
    dt: float,
    *,
    theta_max: np.ndarray | None = None,
    clip: bool = True,
    **kw: Any,
) -> np.ndarray:
    """One controller-rate step of the law: forward Euler of :func:`theta_dot`, then a radial clip.

    ``Theta_{k+1} = Theta_k + dt * theta_dot(Theta_k, e_k, Phi_k)``. Forward Euler is what a
    sampled controller does with the quantities it has at the sample (``e_k``, ``Phi_k``): the
    law is a pure integrator, so no implicit solve is needed, and it is exactly the C step
    function. The projection makes the continuous law leave ``Omega_1`` invariant, but an Euler
    step along the boundary's tangent grows ``||theta||`` by ``O(dt^2)``; with ``clip`` each column
    is then scaled back onto ``||theta|| <= theta_max`` (a no-op inside ``Omega_1``). Keep
    ``dt * gamma * (sigma + e_sigma ||e^T W B||) < 1`` so the leakage terms do not overshoot.

    Parameters
    ----------
    theta, e, phi_x, WB, gamma, theta_max, kw
        As for :func:`theta_dot`.
    dt : float
        Controller sample time, s.
    clip : bool
        Clip each column to ``||theta|| <= theta_max`` after the step.

    Returns
    -------
    numpy.ndarray
        ``(N, N_phi, m)``.
    """
    new = np.asarray(theta, dtype=float) + dt * theta_dot(theta, e, phi_x, WB, gamma, theta_max=theta_max, **kw)
    if clip and theta_max is not None:
        norm = np.linalg.norm(new, axis=-2)
        tmax = np.asarray(theta_max, dtype=float)
        scale = np.where(norm > tmax, tmax / np.where(norm > 0, norm, 1.0), 1.0)
        new = new * scale[..., None, :]
    return new


def reference_derivative(
    x_m: np.ndarray,
    x: np.ndarray,
    y_cmd: np.ndarray,
    A_cl: np.ndarray,
    B_cl: np.ndarray,
    L: np.ndarray | None = None,
    B: np.ndarray | None = None,
    u_ff: np.ndarray | None = None,
) -> np.ndarray:
    """``dx_m/dt = A_cl x_m + B_cl y_cmd + L (x - x_m) + B u_ff`` (30.84), (30.91), batched.

    Parameters
    ----------
    x_m, x : numpy.ndarray
        ``(N, n)`` reference-model and servo states.
    y_cmd : numpy.ndarray
        ``(N, p)`` command of the servo system (the prefiltered ``y_ref`` of the baseline).
    A_cl, B_cl : numpy.ndarray
        ``(N, n, n)``, ``(N, n, p)``.
    L : numpy.ndarray, optional
        ``(N, n, n)`` error feedback (``L_nu`` for the observer mode).
    B, u_ff : numpy.ndarray, optional
        ``(N, n, m)`` and ``(N, m)``: the baseline's feed-forward through the nominal ``B``.
    """
    def mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("...ij,...j->...i", M, v)

    d = mv(A_cl, x_m) + mv(B_cl, y_cmd)
    if L is not None:
        d = d + mv(L, np.asarray(x) - x_m)
    if B is not None and u_ff is not None:
        d = d + mv(B, u_ff)
    return d


def reference_zoh(A_m: np.ndarray, B_in: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization of the reference model, batched.

    ``x_m[k+1] = Ad x_m[k] + Bd w[k]`` for ``dx_m/dt = A_m x_m + B_in w`` with ``w`` held over the
    step. A generic helper (:func:`discrete_reference` uses it); prefer it to Euler: ``A_cl - L_nu``
    has eigenvalues near ``-1/nu`` (e.g. -1001 at ``nu = 0.001``), far beyond Euler's stability
    limit at controller rates.

    Parameters
    ----------
    A_m : numpy.ndarray
        ``(..., n, n)``.
    B_in : numpy.ndarray
        ``(..., n, k)``.
    dt : float
        Sample time, s.

    Returns
    -------
    Ad, Bd : numpy.ndarray
        ``(..., n, n)``, ``(..., n, k)``.
    """
    A_m, B_in = np.asarray(A_m, dtype=float), np.asarray(B_in, dtype=float)
    n, k = B_in.shape[-2:]
    lead = np.broadcast_shapes(A_m.shape[:-2], B_in.shape[:-2])
    M = np.zeros(lead + (n + k, n + k))
    M[..., :n, :n] = A_m * dt
    M[..., :n, n:] = B_in * dt
    import scipy.linalg  # only the discrete form needs it (config parsing imports this package)

    E = scipy.linalg.expm(M)
    return E[..., :n, :n], E[..., :n, n:]



@dataclass(frozen=True, eq=False)
class DiscreteReference:
    """The adaptive reference model at the controller rate (:func:`discrete_reference`).

    ``x_m[k+1] = Ad x[k] + Bd u[k] + Bcd y_cmd[k] - Phi_L e[k] - G_L (u[k] - u_m[k])`` with
    ``e = x - x_m`` and ``u_m[k] = -K_servo x_m[k] + u_ff[k]``.

    Parameters
    ----------
    Ad, Bd, Bcd : numpy.ndarray
        ``(N, n, n)``, ``(N, n, m)``, ``(N, n, p)``: ZOH of the nominal servo system ``(A, [B, B_c])``.
    Phi_L, G_L : numpy.ndarray
        ``(N, n, n)``, ``(N, n, m)``: ZOH of ``(A - L, B)``.
    K_servo : numpy.ndarray
        ``(N, m, n)``.
    dt : float
        Sample time, s.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Bcd: np.ndarray
    Phi_L: np.ndarray
    G_L: np.ndarray
    K_servo: np.ndarray
    dt: float

    def take(self, index: Any) -> DiscreteReference:
        """The matrices at some points (``index`` as for numpy's first axis, e.g. ``[i]``)."""
        return DiscreteReference(
            self.Ad[index], self.Bd[index], self.Bcd[index], self.Phi_L[index], self.G_L[index],
            self.K_servo[index], self.dt,
        )


def discrete_reference(des: AdaptiveDesign, dt: float) -> DiscreteReference:
    """Exact sampled-data form of the reference model (30.84)/(30.91) for a controller at ``dt``.

    Within a sample the surfaces are held (``u[k]``, and ``u_m[k] = -K_servo x_m[k] + u_ff[k]`` for
    the model's own baseline). The model ``dx_m/dt = A x_m + B u_m + B_c y_cmd + L (x - x_m)``
    needs ``x(t)`` inside the sample; it is taken as the nominal prediction
    ``dx^/dt = A x^ + B u[k] + B_c y_cmd[k]``, ``x^(0) = x[k]``. Then ``x^ - x_m`` obeys
    ``(A - L)(x^ - x_m) + B (u[k] - u_m[k])`` exactly, which gives the update of
    :class:`DiscreteReference`. Consequences: for mode ``mrac`` (``L = 0``) it is the sampled-data
    baseline loop ``x_m[k+1] = Ad x_m + Bd u_m + Bcd y_cmd``; with ``Lambda = I``, ``f = 0`` and a
    linear plant ``e[k] = 0`` at every sample, so ``Theta`` stays 0 -- the baseline exactly, also in
    discrete time (a discretized ``A_cl`` model would carry the ``O(dt)`` difference between
    continuous and sampled feedback); for the observer ``Phi_L = exp((A - L_nu) dt)`` stays a
    contraction for small ``nu`` (eigenvalues near ``-1/nu``) where Euler would diverge; and as
    ``dt -> 0`` the update tends to (30.91).

    Parameters
    ----------
    des : AdaptiveDesign
        Design data (``mode`` decides ``L``); NaN points give NaN matrices.
    dt : float
        Controller sample time, s.

    Returns
    -------
    DiscreteReference
    """
    A, B, Bc, L = des.A, des.B, des.B_c, des.L
    m = B.shape[-1]
    Ad, BB = reference_zoh(np.nan_to_num(A), np.nan_to_num(np.concatenate([B, Bc], axis=-1)), dt)
    Phi_L, G_L = reference_zoh(np.nan_to_num(A - L), np.nan_to_num(B), dt)
    Bd, Bcd = BB[..., :m].copy(), BB[..., m:].copy()
    bad = des.designed == 0
    for a in (Ad, Bd, Bcd, Phi_L, G_L):
        a[bad] = np.nan
    return DiscreteReference(Ad=Ad, Bd=Bd, Bcd=Bcd, Phi_L=Phi_L, G_L=G_L, K_servo=des.K_servo, dt=float(dt))


def reference_step(
    ref: DiscreteReference, x_m: np.ndarray, x: np.ndarray, u: np.ndarray, y_cmd: np.ndarray,
    u_ff: np.ndarray | None = None,
) -> np.ndarray:
    """One sample of the discrete reference model (:func:`discrete_reference`), batched.

    Parameters
    ----------
    ref : DiscreteReference
        Matrices, ``(N, ...)``.
    x_m, x : numpy.ndarray
        ``(N, n)`` model and servo states at sample ``k``.
    u : numpy.ndarray
        ``(N, m)`` input applied to the plant over the sample (baseline + adaptive, after limits).
    y_cmd : numpy.ndarray
        ``(N, p)`` servo command (the baseline's prefiltered ``y_ref``).
    u_ff : numpy.ndarray, optional
        ``(N, m)`` the baseline's feed-forward (default 0).

    Returns
    -------
    numpy.ndarray
        ``(N, n)`` ``x_m[k+1]``.
    """
    def mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("...ij,...j->...i", M, v)

    u_m = -mv(ref.K_servo, x_m) + (0.0 if u_ff is None else u_ff)
    return mv(ref.Ad, x) + mv(ref.Bd, u) + mv(ref.Bcd, y_cmd) - mv(ref.Phi_L, x - x_m) - mv(ref.G_L, u - u_m)
