"""Weights tuned per point to time-domain and margin goals (``[design.tune]``; chapter 30.4).

The LQR PI design (30.14)–(30.28) turns weights into gains; this module chooses the weights. Per
grid point it searches the configured ranges of the diagonal integral weights ``Q_I[j, j]`` (one per
regulated output) and of a common multiplier on ``Q_x`` for the *smallest* weights — hence the
smallest gains and control effort — whose linear closed loop meets every goal of
:mod:`schedgen.design.tune_spec`: step rise time against the reference model's, peak model-following
error, peak surface per unit command, and the ``[margins]`` requirement with the actuators.

What is evaluated
-----------------
The closed loop of the plant (30.11), the actuators of ``[margins.actuators]`` (unit DC gain, first
or second order; the design does not see them), the integrators (30.18), the reference model
(30.12) and the law (30.27) ``u_c = -K_I e_yI - K_P^x x_p - K_P^xref x_ref`` (sensors and delays
enter the margin goal only). The response to a unit step on each command in turn is exact at the
samples: modal (one eigendecomposition per point, no time loop) where the eigenvectors are well
conditioned, else stepped by the zero-order-hold discretization ``exp([[A, B_r], [0, 0]] dt)``.
Metrics are :mod:`schedgen.analysis.step_metrics` — the definitions the simulator uses. Margins
are :func:`schedgen.analysis.margins.compute_margins` on the same gains. Closed-loop stability
with the actuators is always required.

The search
----------
Every candidate is a batched CARE: the servomechanism Riccati equation (30.25) on
``(A~_s, B~_s)`` (30.81) by the stable invariant subspace of its Hamiltonian (batched eigenvectors),
the reference-state gain from the Sylvester equation of the block-triangular CARE (see
:mod:`schedgen.design.lqr_pi`). Candidates are evaluated ``LEVELS`` at a time for all points at once
(log-spaced lattices), and every choice is interpolated between lattice values:

1. each free integral weight in turn (:data:`SWEEPS` passes): the smallest value at which its
   output's rise-time and tracking goals hold, capped by the largest at which the peak-input goal
   holds; where the goals are out of reach, the soft minimizer of the goal ratio below the cap;
2. margins: the largest fraction ``c`` of the way (in log) from the lower bounds to those weights
   at which a margin screen passes — loop-at-a-time gain and phase margins at the plant input and
   output on a fixed frequency grid (:data:`SCREEN_W`), required with 2 % to spare;
3. the state multiplier (if it may move): for each multiplier on a lattice, the integral weights
   on the line of step 2 as far as the goals need or the hard goals allow; the multiplier whose
   point has the smallest worst goal ratio over all outputs (soft minimum); then 1 and 2 again;
4. the exact check, :func:`~schedgen.analysis.margins.compute_margins`; where it fails, ``c`` is
   bisected on it.

Each choice is a threshold crossing or a soft minimum of metrics that vary continuously with the
plant, so the weights vary continuously between neighbouring grid points (no bound-to-bound
jumps); each point is tuned on its own data only, so results do not depend on the chunking of the
grid or the number of workers.

The final gains come from :func:`~schedgen.design.lqr_pi.design_points` with each point's weights
(exact CARE, checks and reasons as untuned), and the goals are re-evaluated on them with a finer
time step. A point meets its goals (``tuned = 1``) or its reason says which goal fails, by how
much, and what limits it: the weight range, the margins, or — for a single regulated output — a
right-half-plane zero ``z`` of the plant, which bounds the peak tracking error of *any* stabilizing
linear controller: ``y(z) = 0`` gives ``|e|_inf >= z |Y_ref(z)| = |G_ref(z)|`` for a unit step.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from schedgen.analysis import step_metrics as sm
from schedgen.analysis.margins.compute import compute_margins
from schedgen.analysis.margins.frequency import channel_response, channel_table
from schedgen.analysis.margins.spec import MarginsSpec
from schedgen.design.linalg import kron_solve
from schedgen.design.loops import DesignLoop
from schedgen.design.lqr_pi import DesignResult, design_points
from schedgen.design.reference import reference_model
from schedgen.design.systems import servo_system
from schedgen.design.tune_spec import TuneSpec

__all__ = ["LEVELS", "TUNE_FIELDS", "TuneResult", "closed_loop", "step_responses", "loop_step_metrics", "tune_points"]

#: Lattice values per coordinate and sweep.
LEVELS = 7
#: Lattice values of the state multiplier and of the integral-weight line in the 2-D state step.
STATE_LEVELS = 5
#: Samples per step response in the search, and in the final evaluation.
SEARCH_STEPS, FINAL_STEPS = 300, 1500
#: Eigenvector condition number above which a step response is stepped instead of modal.
MODAL_COND = 1e8
#: Regula falsi steps refining each speed-goal crossing.
REFINE = 5
#: Coordinate sweeps over several integral weights (a second one changed nothing on the F-16).
SWEEPS = 1
#: Bisection steps of the margin pull-back (after a first try at 0.9 of the way; resolution
#: 0.1 / 2^4 of the log range near the screen's choice, 0.9 / 2^4 below it).
BISECTIONS = 7


# --------------------------------------------------------------------------------------------
# Closed loop with actuators, step responses, metrics
# --------------------------------------------------------------------------------------------


def _actuators(inputs: Sequence[str], spec: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block-diagonal actuator realization ``(A_a, B_a, C_a)`` and a mask of ideal inputs."""
    blocks = []
    for name in inputs:
        d = spec.actuators.get(name) if spec is not None else None
        blocks.append(d.state_space() if d is not None else (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0))))
    m, na = len(inputs), sum(b[0].shape[0] for b in blocks)
    A, B, C = np.zeros((na, na)), np.zeros((na, m)), np.zeros((m, na))
    k = 0
    for i, (a, b, c) in enumerate(blocks):
        n = a.shape[0]
        A[k:k + n, k:k + n], B[k:k + n, i], C[i, k:k + n] = a, b[:, 0], c[0]
        k += n
    return A, B, C, np.array([b[0].shape[0] == 0 for b in blocks])


@dataclass(frozen=True)
class ClosedLoop:
    """``dz/dt = A z + B_r r`` on ``z = (e_yI, x_p, x_ref, x_act)``; ``y_p = C_y z``,
    ``y_ref = C_yref z + D_yref r``, surfaces ``u = C_u z`` (batched over points)."""

    A: np.ndarray
    B_r: np.ndarray
    C_y: np.ndarray
    C_yref: np.ndarray
    D_yref: np.ndarray
    C_u: np.ndarray


def closed_loop(A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray, K_I: np.ndarray, K_Px: np.ndarray,
                K_Pxref: np.ndarray, A_ref: np.ndarray, B_ref: np.ndarray, C_ref: np.ndarray, D_ref: np.ndarray,
                inputs: Sequence[str], margins_spec: Any = None) -> ClosedLoop:
    """The LQR PI closed loop (30.11, 30.12, 30.18, 30.27) with the ``[margins]`` actuators.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        ``(N, n, n)``, ``(N, n, m)``, ``(N, p, n)``, ``(N, p, m)`` loop plants.
    K_I, K_Px, K_Pxref : numpy.ndarray
        ``(N, m, p)``, ``(N, m, n)``, ``(N, m, n_ref)`` gains (:data:`~schedgen.design.CONTROL_LAW`).
    A_ref, B_ref, C_ref, D_ref : numpy.ndarray
        Reference model, ``(N, ...)`` or broadcastable.
    inputs : sequence of str
        Loop input names (to find their actuators).
    margins_spec : MarginsSpec, optional
        Its ``actuators`` shape the commanded inputs; inputs without one are ideal.

    Returns
    -------
    ClosedLoop
    """
    A_a, B_a, C_a, ideal = _actuators(inputs, margins_spec)
    N, n, m = B_p.shape
    p, nr, na = C_p.shape[1], np.shape(A_ref)[-1], A_a.shape[0]
    nz = p + n + nr + na
    e, x, xr, xa = slice(0, p), slice(p, p + n), slice(p + n, p + n + nr), slice(p + n + nr, nz)
    K = np.concatenate([K_I, K_Px, np.broadcast_to(K_Pxref, (N, m, nr))], axis=2)
    Uc = np.zeros((N, m, nz))
    Uc[:, :, : p + n + nr] = -K  # commanded input u_c
    U = np.zeros((N, m, nz))
    U[:, :, xa] = C_a
    U += ideal[None, :, None] * Uc  # surface position: actuator output, or u_c for an ideal input
    Cy = np.zeros((N, p, nz))
    Cy[:, :, x] = C_p
    Cy += D_p @ U
    Cyr = np.zeros((N, p, nz))
    Cyr[:, :, xr] = np.broadcast_to(C_ref, (N, p, nr))
    Dyr = np.broadcast_to(D_ref, (N, p, p)).copy()
    A = np.zeros((N, nz, nz))
    Br = np.zeros((N, nz, p))
    A[:, e, :] = Cy - Cyr
    Br[:, e, :] = -Dyr
    A[:, x, :] = B_p @ U
    A[:, x, x] += A_p
    A[:, xr, xr] = np.broadcast_to(A_ref, (N, nr, nr))
    Br[:, xr, :] = np.broadcast_to(B_ref, (N, nr, p))
    A[:, xa, :] = B_a @ Uc
    A[:, xa, xa] += A_a
    return ClosedLoop(A, Br, Cy, Cyr, Dyr, U)


_PADE6 = np.array([1.0, 1 / 2, 5 / 44, 1 / 66, 1 / 792, 1 / 15840, 1 / 665280])


def _expm(M: np.ndarray) -> np.ndarray:
    """Batched matrix exponential: [6/6] Pade with scaling and squaring, each matrix scaled to a
    1-norm <= 1/2 (truncation error below 1e-16) on its own, so a result does not depend on the
    other matrices of the batch."""
    norm = np.abs(M).sum(axis=-2).max(axis=-1)
    sq = np.where(norm > 0.5, np.ceil(np.log2(np.maximum(norm, 0.5) / 0.5)), 0.0).astype(int)
    X = M / (2.0 ** sq)[:, None, None]
    eye = np.broadcast_to(np.eye(M.shape[-1]), M.shape)
    Xk, num, den = eye, _PADE6[0] * eye, _PADE6[0] * eye
    for k in range(1, 7):
        Xk = Xk @ X
        num = num + _PADE6[k] * Xk
        den = den + (-1) ** k * _PADE6[k] * Xk
    E = np.linalg.solve(den, num)
    for k in range(int(sq.max(initial=0))):
        E = np.where((k < sq)[:, None, None], E @ E, E)
    return E


def step_responses(cl: ClosedLoop, t_end: np.ndarray | float, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit-step responses on every command, exact at the samples.

    By the closed loop's modal decomposition where its eigenvectors are well conditioned, else by
    the zero-order-hold discretization ``exp([[A, B_r], [0, 0]] dt)`` stepped (exact for a step).

    Parameters
    ----------
    cl : ClosedLoop
    t_end : float or numpy.ndarray
        Horizon, s, common or ``(N,)`` per point.
    n_steps : int
        Samples after ``t = 0``.

    Returns
    -------
    tau : numpy.ndarray
        ``(n_steps + 1,)`` normalized time ``t / t_end`` in [0, 1] (``t = tau * t_end``).
    y, y_ref : numpy.ndarray
        ``(N, p, p_cmd, n_steps + 1)`` regulated output and reference output (unit step on the
        command on axis 2, applied at ``t = 0``).
    u : numpy.ndarray
        ``(N, m, p_cmd, n_steps + 1)`` surface positions.
    """
    N, nz, p = cl.B_r.shape
    T = n_steps + 1
    t = np.broadcast_to(np.asarray(t_end, dtype=float), (N,))[:, None] * np.linspace(0.0, 1.0, T)  # (N, T)
    O = np.concatenate([cl.C_y, cl.C_yref, cl.C_u], axis=1)  # all outputs in one batched product
    Y = np.empty((N, O.shape[1], p, T))
    # modal form: z(t) = V diag(expm1(lambda t) / lambda) V^-1 B_r (no time loop); points whose
    # eigenvectors are ill-conditioned (near-defective) are stepped exactly instead
    with np.errstate(all="ignore"):
        lam, V = np.linalg.eig(cl.A)
        modal = (np.linalg.cond(V) < MODAL_COND) & (np.abs(lam) > 1e-12).all(axis=1)
    k = np.flatnonzero(modal)
    if k.size:
        W = np.linalg.solve(V[k], cl.B_r[k].astype(complex))  # (K, nz, p)
        lk = lam[k][:, :, None]
        mu = np.exp(lk * t[k, 1][:, None, None])  # one sample's growth; powers by a running product
        powers = np.concatenate([np.ones_like(mu), np.cumprod(np.broadcast_to(mu, (k.size, nz, T - 1)), axis=-1)], axis=-1)
        phi = (powers - 1.0) / lk  # (K, nz, T): integral of exp(lambda s) over [0, t]
        OV = O[k] @ V[k]  # (K, q, nz)
        for c in range(p):
            Y[k, :, c, :] = ((OV * W[:, None, :, c]) @ phi).real
    k = np.flatnonzero(~modal)
    if k.size:
        dt = t[k, 1]
        M = np.zeros((k.size, nz + p, nz + p))
        M[:, :nz, :nz] = cl.A[k] * dt[:, None, None]
        M[:, :nz, nz:] = cl.B_r[k] * dt[:, None, None]
        E = _expm(M)
        Phi, Gam = E[:, :nz, :nz], E[:, :nz, nz:]
        Z = np.empty((T, k.size, nz, p))
        z = np.zeros((k.size, nz, p))
        Z[0] = z
        for i in range(1, T):
            z = Phi @ z + Gam
            Z[i] = z
        Y[k] = np.moveaxis(O[k][None] @ Z, 0, -1)
    q = cl.C_y.shape[1]
    y, y_ref, u = Y[:, :q], Y[:, q : 2 * q] + cl.D_yref[:, :, :, None], Y[:, 2 * q :]
    y_ref[..., 0] = 0.0  # the step starts at t = 0+: before it the command is zero
    return np.linspace(0.0, 1.0, n_steps + 1), y, y_ref, u


@dataclass(frozen=True)
class StepMetrics:
    """Goal metrics of unit steps on each command (:mod:`schedgen.analysis.step_metrics`)."""

    rise_time: np.ndarray  # (N, p)
    reference_rise_time: np.ndarray  # (N, p)
    tracking_error: np.ndarray  # (N, p)
    peak_input: np.ndarray  # (N, p, m): per command j, input i
    overshoot: np.ndarray  # (N, p)

    @property
    def rise_time_ratio(self) -> np.ndarray:
        """Rise time over the reference model's (``inf`` where the output never reaches 90 %)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(np.isnan(self.rise_time), np.inf, self.rise_time / self.reference_rise_time)


def loop_step_metrics(cl: ClosedLoop, t_end: np.ndarray, n_steps: int) -> StepMetrics:
    """Step metrics of every command's own output (rise time ratio, tracking error, peak inputs)."""
    tau, y, y_ref, u = step_responses(cl, t_end, n_steps)
    p = y.shape[1]
    own = np.arange(p)
    yd, yrd = y[:, own, own], y_ref[:, own, own]  # (N, p, T)
    t_end = np.broadcast_to(np.asarray(t_end, dtype=float), (y.shape[0],))
    rt = sm.rise_time(tau, yd, 1.0) * t_end[:, None]
    rtr = sm.rise_time(tau, yrd, 1.0) * t_end[:, None]
    te = sm.tracking_error_peak(yd, yrd, 1.0)
    peak = sm.peak_per_unit(u, 1.0).transpose(0, 2, 1)  # (N, p_cmd, m)
    return StepMetrics(rt, rtr, te, peak, sm.overshoot(yd, 1.0))


# --------------------------------------------------------------------------------------------
# Batched servomechanism CARE for the search
# --------------------------------------------------------------------------------------------


def _search_gains(A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray, Q_s: np.ndarray, R: np.ndarray,
                  A_ref: np.ndarray, C_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(K_I, K_Px, K_Pxref, ok)`` of the LQR PI design with per-point weights ``Q_s`` (30.25–30.28).

    The stable invariant subspace of the servomechanism Hamiltonian from batched eigenvectors
    (accurate enough to rank candidates; the chosen weights are redesigned exactly).
    """
    At, Bt = servo_system(A_p, B_p, C_p, D_p)
    N, ns, _ = At.shape
    p, nr = C_p.shape[1], A_ref.shape[-1]
    Rinv = np.linalg.inv(R)
    G = Bt @ Rinv @ Bt.transpose(0, 2, 1)
    H = np.block([[At, -G], [-Q_s, -At.transpose(0, 2, 1)]])
    with np.errstate(all="ignore"):
        lam, V = np.linalg.eig(H)
        order = np.argsort(lam.real, axis=1)[:, :ns]
        Vs = np.take_along_axis(V, order[:, None, :], axis=2)
        ok = np.take_along_axis(lam.real, order, axis=1).max(axis=1) < 0
        ok &= np.linalg.cond(Vs[:, :ns]) < 1e12
        X1 = np.where(ok[:, None, None], Vs[:, :ns], np.eye(ns))
        P = np.linalg.solve(X1.transpose(0, 2, 1), Vs[:, ns:].transpose(0, 2, 1)).transpose(0, 2, 1).real
        P = 0.5 * (P + P.transpose(0, 2, 1))
        Ks = Rinv @ Bt.transpose(0, 2, 1) @ P
        A_cl = At - Bt @ Ks
        ok &= np.isfinite(Ks).all(axis=(1, 2))
        K_ref = np.zeros((N, B_p.shape[2], nr))
        if nr:
            A12 = np.zeros((N, ns, nr))
            A12[:, :p, :] = -np.broadcast_to(C_ref, (N, p, nr))
            Ar = np.broadcast_to(A_ref, (N, nr, nr))
            P12 = kron_solve(np.where(ok[:, None, None], A_cl, -np.eye(ns)).transpose(0, 2, 1), Ar, -P @ A12)
            K_ref = Rinv @ Bt.transpose(0, 2, 1) @ P12
    return Ks[:, :, :p], Ks[:, :, p:], K_ref, ok & np.isfinite(K_ref).all(axis=(1, 2))


# --------------------------------------------------------------------------------------------
# The tuner
# --------------------------------------------------------------------------------------------

#: ``field -> (unit, long name)`` of the per-point tuning results written to ``/design/<loop>``
#: (dimensions: grid, then ``loop_output`` for per-output fields, ``loop_output, loop_input`` for
#: ``peak_input_per_command``).
TUNE_FIELDS: dict[str, tuple[str, str]] = {
    "tuned": ("1", "1 where the tuned design meets every [design.tune] goal, else 0"),
    "tune_reason": ("1", "which goal is not met, by how much and what limits it ('' where tuned)"),
    "rise_time": ("s", "10-90% rise time of the output for a step on its own command (linear closed loop with actuators)"),
    "reference_rise_time": ("s", "10-90% rise time of the reference model output for the same step"),
    "rise_time_ratio": ("1", "rise_time / reference_rise_time (inf: 90% not reached within the horizon)"),
    "tracking_error_peak": ("1", "peak |y_p - y_ref| / step amplitude for a step on the output's own command"),
    "tracking_error_bound": ("1", "lower bound of tracking_error_peak for any linear controller from right-half-plane "
                                  "plant zeros, |G_ref(z)| (single-output loops; 0 if no such zero, NaN otherwise)"),
    "peak_input_per_command": ("loop_input unit / loop_output unit", "peak |surface position| per unit step command"),
    "overshoot": ("1", "max(y_p) / step - 1, clipped at 0"),
    "margins_met": ("1", "1 where the [margins] requirement is met at the plant input and output with the actuators"),
}


@dataclass(frozen=True, eq=False)
class TuneResult:
    """Per-point outcome of :func:`tune_points` (arrays over ``N`` points; NaN where not designed).

    Parameters
    ----------
    weights_integral, weights_state, weights_input : numpy.ndarray
        ``(N, p, p)``, ``(N, n, n)``, ``(N, m, m)`` the weights actually used (``Q_I``, ``Q_x``, ``R``).
    state_scale : numpy.ndarray
        ``(N,)`` multiplier applied to ``weights.state``.
    rise_time, reference_rise_time, rise_time_ratio, tracking_error_peak, tracking_error_bound, overshoot : numpy.ndarray
        ``(N, p)`` goal metrics achieved (:data:`TUNE_FIELDS`).
    peak_input_per_command : numpy.ndarray
        ``(N, p, m)``.
    margins_met, tuned : numpy.ndarray
        ``(N,)`` int8.
    tune_reason : numpy.ndarray
        ``(N,)`` object array of str, ``''`` where tuned.
    goals : str
        The goals and weight ranges in one line.
    """

    weights_integral: np.ndarray
    weights_state: np.ndarray
    weights_input: np.ndarray
    state_scale: np.ndarray
    rise_time: np.ndarray
    reference_rise_time: np.ndarray
    rise_time_ratio: np.ndarray
    tracking_error_peak: np.ndarray
    tracking_error_bound: np.ndarray
    peak_input_per_command: np.ndarray
    overshoot: np.ndarray
    margins_met: np.ndarray
    tuned: np.ndarray
    tune_reason: np.ndarray
    goals: str


#: Frequencies of the margin screen in the search (log-spaced, rad/s); the final check is
#: :func:`~schedgen.analysis.margins.compute_margins`.
SCREEN_W = np.logspace(-1.5, 2.5, 80)
#: The screen must show ``required / achieved <= SCREEN_TARGET`` (e.g. 45.9 deg for 45): the
#: search sits on the margin boundary, so a little room keeps the exact check from failing.
SCREEN_TARGET = 0.98
#: The search aims at time-domain goal ratios <= SEARCH_TARGET: its coarser time step (SEARCH_STEPS)
#: must not leave a design just short of a goal in the final evaluation (FINAL_STEPS).
SEARCH_TARGET = 0.99


def plant_response(A_p: np.ndarray, B_p: np.ndarray, inputs: Sequence[str], states: Sequence[str], spec: Any) -> np.ndarray:
    """``H(jw)`` from commanded inputs to measured states (actuators, delays, plant, sensors) on
    :data:`SCREEN_W`, ``(N, F, n, m)``: what the margin screen needs of the plant, computed once."""
    n = A_p.shape[1]
    a = actuator_response(inputs, spec)
    sn = channel_response(*channel_table(states, spec.sensors, spec.sensor_delays), SCREEN_W, True)  # (F, n)
    jw = 1j * SCREEN_W[None, :, None, None]
    with np.errstate(all="ignore"):
        G = np.linalg.solve(jw * np.eye(n) - np.nan_to_num(A_p)[:, None], np.nan_to_num(B_p)[:, None].astype(complex))
    return sn[None, :, :, None] * G * a[None, :, None, :]


def actuator_response(inputs: Sequence[str], spec: Any) -> np.ndarray:
    """Actuators and delays of the ``[margins]`` spec on :data:`SCREEN_W`, ``(F, m)``."""
    return channel_response(*channel_table(inputs, spec.actuators, spec.delays), SCREEN_W, True)


def _margin_ratio(H: np.ndarray, C_p: np.ndarray, D_p: np.ndarray, K_I: np.ndarray, K_Px: np.ndarray, spec: Any,
                  act: np.ndarray) -> np.ndarray:
    """Screen of the ``[margins]`` requirement: ``max(required / achieved)`` over the loop-at-a-time
    gain and phase margins at the plant input and output (``<= 1`` met; ``inf`` unstable).

    The loops of :mod:`schedgen.analysis.margins.compute` (``L_i = 1 / S_ii - 1``, actuators,
    sensors, delays) on the fixed grid :data:`SCREEN_W`, crossings linearly interpolated — cheap and
    close; the chosen design is checked with ``compute_margins``. ``H`` is :func:`plant_response`,
    ``act`` :func:`actuator_response` (the feedthrough ``D_p`` acts on the actuated inputs).
    """
    N, _, n, m = H.shape
    req = spec.requirements
    jw = 1j * SCREEN_W[None, :, None, None]
    # controller (x_m, u_a) -> u_c: e' = C x_m + D u_a, u_c = -K_I e - K_Px x_m (as compute_margins)
    Kc = -K_I[:, None] @ (C_p[:, None] / jw) - K_Px[:, None]
    Ku = -K_I[:, None] @ (D_p[:, None] / jw)
    SI = np.linalg.inv(np.eye(m) - Kc @ H - Ku * act[None, :, None, :])
    SO = np.eye(n) + H @ SI @ Kc
    worst = np.zeros(N)
    with np.errstate(all="ignore"):
        for S in (SI, SO):
            L = 1.0 / np.diagonal(S, axis1=2, axis2=3) - 1.0  # (N, F, channels)
            mag, lg = np.abs(L), np.log(np.abs(L))
            # gain crossings: |L| = 1 -> phase margin |angle(-L)|
            gc = (lg[:, :-1] > 0) != (lg[:, 1:] > 0)
            f = np.clip(lg[:, :-1] / (lg[:, :-1] - lg[:, 1:]), 0.0, 1.0)
            ph0, ph1 = np.angle(-L[:, :-1]), np.angle(-L[:, 1:])
            dph = np.angle(np.exp(1j * (ph1 - ph0)))
            pm = np.degrees(np.abs(ph0 + f * dph))
            pm = np.where(gc, pm, np.inf).min(axis=(1, 2))
            # phase crossings: Im L = 0 with Re L < 0 -> gain margins
            im = L.imag
            pc = ((im[:, :-1] > 0) != (im[:, 1:] > 0)) & ((L.real[:, :-1] < 0) | (L.real[:, 1:] < 0))
            g = np.clip(im[:, :-1] / (im[:, :-1] - im[:, 1:]), 0.0, 1.0)
            lgc = lg[:, :-1] + g * (lg[:, 1:] - lg[:, :-1])
            db = 20.0 / np.log(10.0) * lgc  # |L| in dB at the crossing
            low = np.where(pc & (db > 0), db, np.inf).min(axis=(1, 2))  # gain reduction margin
            up = np.where(pc & (db <= 0), -db, np.inf).min(axis=(1, 2))
            r = np.maximum.reduce([req.phase_margin_deg / pm, req.gain_margin_db / low, req.gain_margin_db / up])
            worst = np.maximum(worst, np.where(np.isfinite(mag).all(axis=(1, 2)), r, np.inf))
    return worst


def _horizon(spec: TuneSpec, A_ref: np.ndarray) -> float:
    """Step length: ``horizon`` x the slowest reference-model mode's first-order 10-90 % rise time."""
    lam = np.linalg.eigvals(A_ref) if A_ref.size else np.array([-1.0])
    return spec.horizon * np.log(9.0) / float(np.min(np.abs(lam.real)))


class _Evaluator:
    """Goal ratios of candidate weights at the points (everything batched over candidates x points)."""

    def __init__(self, plant: tuple[np.ndarray, ...], loop: DesignLoop, ref: tuple[np.ndarray, ...], t_end: float):
        self.plant, self.loop, self.ref, self.t_end = plant, loop, ref, t_end
        self.spec: TuneSpec = loop.tune  # type: ignore[assignment]
        self.H = plant_response(plant[0], plant[1], loop.inputs, loop.states, self.spec.margins_spec) if self.spec.margins else None
        self.act = actuator_response(loop.inputs, self.spec.margins_spec) if self.spec.margins else None

    def weights(self, log_w: np.ndarray, log_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Q_I`` (congruence-scaled to the diagonal ``10^log_w``) and ``Q_x * 10^log_s``."""
        QI = np.asarray(self.loop.Q_I)
        d = np.sqrt(np.diag(QI))
        S = np.sqrt(10.0 ** log_w) / d  # (..., p)
        return S[..., :, None] * QI * S[..., None, :], (10.0 ** log_s)[..., None, None] * np.asarray(self.loop.Q_x)

    def __call__(self, idx: np.ndarray, log_w: np.ndarray, log_s: np.ndarray, n_steps: int = SEARCH_STEPS,
                 screen: bool = True) -> tuple[StepMetrics, np.ndarray, np.ndarray | None]:
        """Metrics at points ``idx`` (flat, repeated per candidate) with weights ``(log_w, log_s)``."""
        A_p, B_p, C_p, D_p = (a[idx] for a in self.plant)
        QI, Qx = self.weights(log_w, log_s)
        p, n = QI.shape[-1], Qx.shape[-1]
        Q_s = np.zeros((len(idx), p + n, p + n))
        Q_s[:, :p, :p], Q_s[:, p:, p:] = QI, Qx
        A_ref, B_ref, C_ref, D_ref = self.ref
        K_I, K_Px, K_ref, ok = _search_gains(A_p, B_p, C_p, D_p, Q_s, np.asarray(self.loop.R), A_ref, C_ref)
        K_I, K_Px, K_ref = (np.where(ok[:, None, None], k, 0.0) for k in (K_I, K_Px, K_ref))
        cl = closed_loop(A_p, B_p, C_p, D_p, K_I, K_Px, K_ref, A_ref, B_ref, C_ref, D_ref, self.loop.inputs,
                         self.spec.margins_spec)
        stable = np.linalg.eigvals(cl.A).real.max(axis=1) < 0
        margin = None
        if self.spec.margins and screen:
            margin = _margin_ratio(self.H[idx], C_p, D_p, K_I, K_Px, self.spec.margins_spec, self.act)
        return loop_step_metrics(cl, self.t_end, n_steps), ok & stable, margin

    def ratios(self, m: StepMetrics, ok: np.ndarray, margin: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """``(speed, hard)`` goal ratios per output (``<= 1`` met): max of the rise-time and
        tracking ratios; max of the peak-input ratios and the margin screen; ``inf`` where the
        candidate is invalid."""
        s = self.spec
        speed = np.zeros(m.rise_time.shape)
        if s.rise_time_ratio is not None:
            speed = np.maximum(speed, m.rise_time_ratio / s.rise_time_ratio)
        if s.tracking_error is not None:
            speed = np.maximum(speed, m.tracking_error / s.tracking_error)
        speed = speed / SEARCH_TARGET
        peak = np.zeros_like(speed) if s.peak_input is None else (m.peak_input / s.peak_input).max(axis=2) / SEARCH_TARGET
        if margin is not None:
            peak = np.maximum(peak, margin[:, None] / SCREEN_TARGET)
        bad = ~ok[:, None]
        return np.where(bad | ~np.isfinite(speed), np.inf, speed), np.where(bad, np.inf, peak)


def _threshold(levels: np.ndarray, speed: np.ndarray, hard: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per point: the smallest level where ``speed <= 1`` (interpolated), capped by the largest where
    ``hard <= 1``; if ``speed`` never reaches 1 below the cap, the soft minimizer of the piecewise
    linear ``speed`` over ``[levels[0], cap]``.

    ``levels`` ``(L,)`` increasing; ``speed``, ``hard`` ``(L, N)``. Every branch moves continuously
    with the metrics, so the chosen weight does too. Also returns the ``(N, 4)`` brackets
    ``(x_lo, x_hi, f_lo, f_hi)`` of the speed crossings (NaN rows elsewhere) for refinement.
    """
    L, N = speed.shape
    out = np.empty(N)
    brackets = np.full((N, 4), np.nan)
    for i in range(N):
        s, q = speed[:, i], hard[:, i]
        ok_q = q <= 1.0
        if not ok_q[0]:
            out[i] = levels[0]
            continue
        cap = levels[-1]
        if not ok_q.all():
            k = int(np.argmin(ok_q))  # first level beyond the hard goals
            cap = _cross(levels[k - 1], levels[k], q[k - 1], q[k])
        met = np.flatnonzero((s <= 1.0) & (levels <= cap))
        if met.size:
            k = met[0]
            out[i] = levels[0] if k == 0 else _cross(levels[k - 1], levels[k], s[k - 1], s[k])
            if k > 0 and np.isfinite(s[k - 1]):
                brackets[i] = levels[k - 1], levels[k], s[k - 1], s[k]
            continue
        below = levels < cap
        nodes = np.append(levels[below], cap)
        k = min(int(below.sum()), L - 1)
        s_cap = s[k] if not below.sum() or k == 0 else float(np.interp(cap, levels[k - 1 : k + 1], s[k - 1 : k + 1]))
        if not np.isfinite(s_cap):
            s_cap = s[k - 1] if k > 0 else np.inf
        out[i] = _argmin_refined(nodes, np.append(s[below], s_cap))
    return out, brackets


def _cross(x0: float, x1: float, f0: float, f1: float) -> float:
    """Where the line through ``(x0, f0)``, ``(x1, f1)`` crosses 1 (``f0 <= 1 < f1``); ``x0`` when
    ``f1`` is not finite (an unstable candidate: stay on the side known to be stable)."""
    if not np.isfinite(f1) or not np.isfinite(f0) or f0 == f1:
        return x0
    return float(x0 + np.clip((1.0 - f0) / (f1 - f0), 0.0, 1.0) * (x1 - x0))


#: Temperature of the soft minimum, relative to the best value on the lattice.
SOFTMIN_T = 0.05


def _argmin_refined(levels: np.ndarray, f: np.ndarray) -> float:
    """A soft minimizer of ``f`` on the lattice: levels weighted by ``exp(-(f / f_min - 1) / T)``.

    Unlike the lattice argmin it moves continuously when ``f`` changes continuously (two nearly
    equal minima far apart share the weight instead of jumping from one to the other), which keeps
    the chosen weights smooth between neighbouring grid points.
    """
    fin = np.isfinite(f)
    if not fin.any():
        return float(levels[0])
    fmin = float(f[fin].min())
    rel = (f - fmin) / max(abs(fmin), 1e-12)
    w = np.where(fin, np.exp(-np.minimum(rel / SOFTMIN_T, 700.0)), 0.0)
    return float((w * levels).sum() / w.sum())


def _rhp_zero_bound(A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray, ref: tuple[np.ndarray, ...]) -> np.ndarray:
    """``max |G_ref(z)|`` over right-half-plane transmission zeros ``z`` of SISO loop plants."""
    N, n, m = B_p.shape
    p = C_p.shape[1]
    out = np.full((N, p), np.nan)
    if p != 1 or m != 1:
        return out
    A_ref, B_ref, C_ref, D_ref = ref
    E = np.zeros((n + 1, n + 1))
    E[:n, :n] = np.eye(n)
    for i in range(N):
        M = np.block([[A_p[i], B_p[i]], [C_p[i], D_p[i]]])
        if not np.isfinite(M).all():
            continue
        with np.errstate(all="ignore"):
            z = scipy.linalg.eigvals(M, E)
        z = z[np.isfinite(z) & (z.real > 1e-9 * max(1.0, np.abs(A_p[i]).max()))]
        best = 0.0
        for zk in z:
            g = C_ref @ np.linalg.solve(zk * np.eye(A_ref.shape[0]) - A_ref, B_ref) + D_ref if A_ref.size else D_ref
            best = max(best, float(abs(g[0, 0])))
        out[i, 0] = best
    return out


def tune_points(A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray, loop: DesignLoop) -> tuple[DesignResult, TuneResult]:
    """Design one loop at ``N`` points with weights tuned to its ``[design.tune]`` goals.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        Loop plants as for :func:`~schedgen.design.lqr_pi.design_points` (NaN: not designed).
    loop : DesignLoop
        With ``loop.tune`` set (its ``margins_spec`` supplies actuators and the margin requirement).

    Returns
    -------
    DesignResult
        As :func:`design_points` would give with each point's tuned weights.
    TuneResult
        The weights used, the goal metrics achieved, ``tuned`` and the reasons.
    """
    spec = loop.tune
    if spec is None:
        raise ValueError(f"design '{loop.name}': no [design.tune] table")
    if spec.margins_spec is None:  # not attached by the config parser: the [margins] defaults
        spec = dataclasses.replace(spec, margins_spec=MarginsSpec())
        loop = dataclasses.replace(loop, tune=spec)
    A_p, B_p, C_p, D_p = (np.asarray(a, dtype=float) for a in (A_p, B_p, C_p, D_p))
    N, n, m = B_p.shape
    p = C_p.shape[1]
    base = design_points(A_p, B_p, C_p, D_p, loop)  # existence checks and reasons at the given weights
    ref = tuple(np.asarray(reference_model(loop.reference, p)[k]) for k in range(4))
    t_end = _horizon(spec, ref[0])
    ev = _Evaluator((A_p, B_p, C_p, D_p), loop, ref, t_end)
    valid = np.flatnonzero(base.designed == 1)
    lo_w, hi_w = np.log10(spec.integral_range[:, 0]), np.log10(spec.integral_range[:, 1])
    lo_s, hi_s = np.log10(spec.state_scale_range)
    nv = valid.size
    log_w = np.tile(lo_w, (nv, 1))
    log_s = np.full(nv, np.clip(0.0, lo_s, hi_s))

    integral = [j for kind, j in spec.tunable if kind == "integral"]
    pulled = np.zeros(nv, dtype=bool)  # integral weights lowered for the margins

    def lattice(cand_w: np.ndarray, cand_s: np.ndarray, screen: bool) -> tuple[np.ndarray, np.ndarray]:
        """Goal ratios ``(speed, hard)``, each ``(L, nv, p)``, of ``L`` candidates per point."""
        metrics, ok, margin = ev(np.tile(valid, LEVELS), cand_w.reshape(-1, p), cand_s.reshape(-1), screen=screen)
        return tuple(r.reshape(LEVELS, nv, p) for r in ev.ratios(metrics, ok, margin))  # type: ignore[return-value]

    def integral_sweeps() -> None:
        # each free integral weight: the smallest meeting its output's speed goals (peak-input cap)
        for _ in range(SWEEPS if len(integral) > 1 else 1):
            for j in integral:
                levels = np.linspace(lo_w[j], hi_w[j], LEVELS)
                cand_w = np.repeat(log_w[None], LEVELS, axis=0)
                cand_w[:, :, j] = levels[:, None]
                speed, hard = lattice(cand_w, np.repeat(log_s[None], LEVELS, axis=0), screen=False)
                log_w[:, j], br = _threshold(levels, speed[:, :, j], hard[:, :, j])
                refine(j, br)

    def refine(j: int, br: np.ndarray) -> None:
        # Illinois regula falsi on the speed crossing; ends on the side that meets the goals
        sel = np.flatnonzero(np.isfinite(br[:, 0]))
        if not sel.size:
            return
        x0, x1 = br[sel, 0].copy(), br[sel, 1].copy()
        g0, g1 = br[sel, 2] - 1.0, br[sel, 3] - 1.0  # g0 > 0 >= g1
        for _ in range(REFINE):
            x = np.where(g1 != g0, x0 - g0 / (g1 - g0) * (x1 - x0), 0.5 * (x0 + x1))
            x = np.clip(x, x0, x1)
            cand = log_w[sel].copy()
            cand[:, j] = x
            metrics, ok, _ = ev(valid[sel], cand, log_s[sel], screen=False)
            g = np.minimum(ev.ratios(metrics, ok, None)[0][:, j], 1e6) - 1.0
            high = g > 0.0
            # Illinois: halve the kept end's value when the same side moves again
            g1 = np.where(high, 0.5 * g1, g)
            x1 = np.where(high, x1, x)
            g0 = np.where(high, g, 0.5 * g0)
            x0 = np.where(high, x, x0)
        log_w[sel, j] = x1

    def ray() -> None:
        # margins: the largest fraction c of the way (in log) from the lower bounds that passes the screen
        if not spec.margins or not integral:
            return
        c = np.linspace(0.0, 1.0, LEVELS)
        cand_w = lo_w + c[:, None, None] * (log_w - lo_w)[None]
        _, hard = lattice(cand_w, np.repeat(log_s[None], LEVELS, axis=0), screen=True)
        h = hard.max(axis=2)
        frac = np.ones(nv)
        for i in range(nv):
            bad = np.flatnonzero(~(h[:, i] <= 1.0))
            if bad.size:
                k = bad[0]
                frac[i] = 0.0 if k == 0 else _cross(c[k - 1], c[k], h[k - 1, i], h[k, i])
        log_w[:] = lo_w + frac[:, None] * (log_w - lo_w)
        pulled[:] |= frac < 1.0

    def state_step(target: np.ndarray) -> np.ndarray:
        # each state multiplier with the integral weights on the ray from their lower bounds to
        # `target`, as far as the hard goals allow (or as needed): the multiplier whose best point
        # on its ray has the smallest worst goal ratio (soft minimum)
        L = STATE_LEVELS
        levels = np.linspace(lo_s, hi_s, L)
        c = np.linspace(0.0, 1.0, L)
        cand_w = np.broadcast_to(lo_w + c[:, None, None] * (target - lo_w)[None], (L, L, nv, p))  # (Ls, Lc, nv, p)
        cand_s = np.broadcast_to(levels[:, None, None], (L, L, nv))
        metrics, ok, margin = ev(np.tile(valid, L * L), cand_w.reshape(-1, p), cand_s.reshape(-1), screen=True)
        speed, hard = (r.reshape(L, L, nv, p) for r in ev.ratios(metrics, ok, margin))
        worst, h = speed.max(axis=3), hard.max(axis=3)  # (Ls, Lc, nv)
        f = np.full((L, nv), np.inf)
        for a in range(L):
            x, _ = _threshold(c, worst[a], h[a])  # smallest c meeting the goals, else best below the cap
            for i in range(nv):
                if h[a, 0, i] <= 1.0:
                    f[a, i] = np.interp(x[i], c, np.where(np.isfinite(worst[a, :, i]), worst[a, :, i], 1e6))
        return np.array([_argmin_refined(levels, f[:, i]) for i in range(nv)])

    if nv:
        integral_sweeps()
        target = log_w.copy()
        ray()
        if ("state", 0) in spec.tunable:
            log_s = state_step(target)
            integral_sweeps()
            ray()

    def design_at(lw: np.ndarray, ls: np.ndarray, idx: np.ndarray) -> list[DesignResult]:
        QI, Qx = ev.weights(lw, ls)
        return [design_points(A_p[k:k + 1], B_p[k:k + 1], C_p[k:k + 1], D_p[k:k + 1],
                              dataclasses.replace(loop, Q_I=QI[i], Q_x=Qx[i])) for i, k in enumerate(idx)]

    def margins_of(results: list[DesignResult], idx: np.ndarray) -> np.ndarray:
        if not spec.margins or not idx.size:
            return np.ones(idx.size, dtype=bool)
        K_I = np.concatenate([r.K_I for r in results])
        K_Px = np.concatenate([r.K_Px for r in results])
        mr = compute_margins(A_p[idx], B_p[idx], C_p[idx], D_p[idx], K_I, K_Px, loop.inputs, loop.states, spec.margins_spec)
        return mr.meets_requirements == 1

    # --- margins (compute_margins): pull the integral weights back toward their lower bounds ---
    def margins_ok(lw: np.ndarray, ls: np.ndarray, idx: np.ndarray) -> np.ndarray:
        if not spec.margins or not idx.size:
            return np.ones(idx.size, dtype=bool)
        QI, Qx = ev.weights(lw, ls)
        Q_s = np.zeros((idx.size, p + n, p + n))
        Q_s[:, :p, :p], Q_s[:, p:, p:] = QI, Qx
        K_I, K_Px, _, ok = _search_gains(A_p[idx], B_p[idx], C_p[idx], D_p[idx], Q_s, np.asarray(loop.R), ref[0], ref[2])
        mr = compute_margins(A_p[idx], B_p[idx], C_p[idx], D_p[idx], np.where(ok[:, None, None], K_I, np.nan), K_Px,
                             loop.inputs, loop.states, spec.margins_spec)
        return (mr.meets_requirements == 1) & ok

    results = design_at(log_w, log_s, valid)
    met = margins_of(results, valid)
    fail = np.flatnonzero(~met)
    if fail.size:
        target = log_w[fail].copy()
        # the screen is close: most failures pass a little lower, so try 0.9 of the way first
        near = margins_ok(lo_w + 0.9 * (target - lo_w), log_s[fail], valid[fail])
        lo_f, hi_f = np.where(near, 0.9, 0.0), np.where(near, 1.0, 0.9)
        for _ in range(BISECTIONS - 3):
            c = 0.5 * (lo_f + hi_f)
            good = margins_ok(lo_w + c[:, None] * (target - lo_w), log_s[fail], valid[fail])
            lo_f, hi_f = np.where(good, c, lo_f), np.where(good, hi_f, c)
        log_w[fail] = lo_w + lo_f[:, None] * (target - lo_w)
        pulled[fail] = True
        redone = design_at(log_w[fail], log_s[fail], valid[fail])
        met[fail] = margins_of(redone, valid[fail])
        for i, k in enumerate(fail):
            results[k] = redone[i]
        # never worse than the configured weights: where those meet the margins and the tuned do not
        still = fail[~met[fail]]
        if still.size:
            cfg_w = np.log10(np.diag(np.asarray(loop.Q_I)))
            keep = margins_of([design_at(cfg_w[None], np.zeros(1), valid[[k]])[0] for k in still], valid[still])
            for k in still[keep]:
                log_w[k], log_s[k] = cfg_w, 0.0
                results[k] = design_at(cfg_w[None], np.zeros(1), valid[[k]])[0]
                met[k] = True

    # --- assemble the final design and evaluate the goals on it ---
    out = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    out["reason"] = list(base.reason)
    for name in ("K_I", "K_Px", "K_Pxref", "poles", "riccati_residual", "designed", "A_cl", "K_servo"):
        arr = np.array(out[name], copy=True)
        for i, k in enumerate(valid):
            arr[k] = getattr(results[i], name)[0]
        out[name] = arr
    for i, k in enumerate(valid):
        out["reason"][k] = results[i].reason[0]
    result = DesignResult(**out)

    nan = np.nan
    QI_all, Qx_all = np.full((N, p, p), nan), np.full((N, n, n), nan)
    scale = np.full(N, nan)
    if nv:
        QI_all[valid], Qx_all[valid] = ev.weights(log_w, log_s)
        scale[valid] = 10.0 ** log_s
    R_all = np.where((result.designed == 1)[:, None, None], np.asarray(loop.R)[None], nan)
    fields = {k: np.full((N, p), nan) for k in ("rise_time", "reference_rise_time", "tracking_error_peak", "overshoot")}
    peak_all = np.full((N, p, m), nan)
    ok_final = np.flatnonzero(result.designed == 1)
    cl_stable = np.zeros(N, dtype=bool)
    if ok_final.size:
        cl = closed_loop(A_p[ok_final], B_p[ok_final], C_p[ok_final], D_p[ok_final], result.K_I[ok_final],
                         result.K_Px[ok_final], result.K_Pxref[ok_final], *ref, loop.inputs, spec.margins_spec)
        fm = loop_step_metrics(cl, t_end, FINAL_STEPS)
        cl_stable[ok_final] = np.linalg.eigvals(cl.A).real.max(axis=1) < 0
        fields["rise_time"][ok_final], fields["reference_rise_time"][ok_final] = fm.rise_time, fm.reference_rise_time
        fields["tracking_error_peak"][ok_final], fields["overshoot"][ok_final] = fm.tracking_error, fm.overshoot
        peak_all[ok_final] = fm.peak_input
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(np.isnan(fields["rise_time"]) & ~np.isnan(fields["reference_rise_time"]), np.inf,
                         fields["rise_time"] / fields["reference_rise_time"])
    bound = _rhp_zero_bound(A_p, B_p, C_p, D_p, ref)
    margins_met = np.zeros(N, dtype=np.int8)
    margins_met[valid] = met
    margins_met[result.designed != 1] = 0

    tuned = np.zeros(N, dtype=np.int8)
    reasons = [""] * N
    at_upper = np.zeros((N, p), dtype=bool)
    if nv:
        at_upper[valid] = log_w >= hi_w - 1e-9
    pulled_all = np.zeros(N, dtype=bool)
    pulled_all[valid] = pulled
    for k in range(N):
        if result.designed[k] != 1:
            reasons[k] = f"not designed: {result.reason[k]}"
            continue
        why = [] if cl_stable[k] else ["closed loop with the actuators unstable"]
        for j, y in enumerate(loop.outputs):
            if spec.rise_time_ratio is not None and not ratio[k, j] <= spec.rise_time_ratio:
                why.append(f"rise_time_ratio {y} {ratio[k, j]:.3g} > {spec.rise_time_ratio:g}")
            if spec.tracking_error is not None and not fields["tracking_error_peak"][k, j] <= spec.tracking_error:
                text = f"tracking_error {y} {fields['tracking_error_peak'][k, j]:.3g} > {spec.tracking_error:g}"
                if bound[k, j] > spec.tracking_error:
                    text += f" (a right-half-plane plant zero bounds it to >= {bound[k, j]:.3g} for any linear controller)"
                why.append(text)
            if spec.peak_input is not None:
                for i, u in enumerate(loop.inputs):
                    if not peak_all[k, j, i] <= spec.peak_input[j, i]:
                        why.append(f"peak_input {u} per {y} {peak_all[k, j, i]:.3g} > {spec.peak_input[j, i]:g}")
        if spec.margins and not margins_met[k]:
            why.append("margins: [margins] requirement not met even at the lower integral weights")
        if why:
            if pulled_all[k]:
                why.append("limited by the margins (integral weights lowered to meet them)")
            if spec.peak_input is not None and (peak_all[k] >= 0.97 * spec.peak_input).any():
                why.append("limited by peak_input (at its bound)")
            upper = [y for j, y in enumerate(loop.outputs) if at_upper[k, j] and ("integral", j) in spec.tunable]
            if upper:
                why.append(f"limited by integral_range: weight at its maximum for {', '.join(upper)}")
            reasons[k] = "; ".join(why)
        else:
            tuned[k] = 1
    tr = TuneResult(
        weights_integral=QI_all, weights_state=Qx_all, weights_input=R_all, state_scale=scale,
        rise_time=fields["rise_time"], reference_rise_time=fields["reference_rise_time"], rise_time_ratio=ratio,
        tracking_error_peak=fields["tracking_error_peak"], tracking_error_bound=bound, peak_input_per_command=peak_all,
        overshoot=fields["overshoot"], margins_met=margins_met, tuned=tuned, tune_reason=np.array(reasons, dtype=object),
        goals=spec.describe(loop.outputs, loop.inputs),
    )
    return result, tr
