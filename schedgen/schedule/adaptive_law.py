"""The adaptive augmentation at run time: the :class:`~schedgen.schedule.controller.ScheduledLaw` hook.

What is computed, per loop with ``/design/<loop>/adaptive`` data, per controller sample ``k``
(batched over N points; chapter 30.5, Tables 30.1-30.4, METHOD §5):

* the design data at the current flight condition (``lookup_adaptive``, interpolated like the
  gains): servo system ``A = [[0, C_p], [0, A_p]]``, ``B = [D_p; B_p]`` (30.81), ``W B`` (``P B``
  for ``mrac``, ``P_nu^-1 B`` for ``observer``), ``L`` (0 or ``L_nu``), ``theta_max``, ``e0``;
* the servo state ``x = (e_yI, x_p - x_trim)`` (the controller's own), the baseline deviation
  ``u_bl - u_trim = -K_servo x + u_ff`` with ``K_servo = [K_I, K_Px]`` (looked up with the gains)
  and the prefilter feed-forward ``u_ff = -K_Pxref x_ref``;
* ``Phi = Phi(x, u_ff)`` (the stored regressor), ``e = x - x_m``;
* the adaptive term ``Theta_k^T Phi_k``, subtracted by the law: ``u = u_bl - Theta^T Phi``
  (augmentation form; ``Theta(0) = 0`` is the baseline exactly);
* ``Theta_{k+1} = theta_step(...)`` -- forward Euler of ``dTheta/dt = mu(||e||) Proj(Theta, Gamma
  (Phi e^T W B - sigma Theta - sigma_e ||e^T W B|| Theta))`` then a radial clip onto
  ``||theta_j|| <= theta_max_j`` (:func:`schedgen.design.adaptive.theta_step`);
* the reference model (30.84)/(30.91) one sample ahead, in the *controller-consistent* sampled
  form: ``x_m[k+1] = F x[k] + G u[k] + H y_cmd[k] - F_L (x[k] - x_m[k]) - G_L (u[k] - u_m[k])``,
  ``u_m = -K_servo x_m + u_ff``. ``F, G, H`` step the nominal servo system exactly as the
  controller does: the plant block by exact ZOH of ``(A_p, B_p)``, the integrator block by the
  controller's own ``e_yI += T (C_p x_p + D_p u - y_cmd)``; ``F_L = F + (e^{(A-L)T} - e^{AT})``,
  ``G_L`` likewise (``F_L = F`` for ``mrac``). Hence with ``Lambda = I``, ``f = 0`` and a linear
  plant (no actuator dynamics, ``D_p = 0`` or measured with the held input) ``x[k] = x_m[k]`` at
  every sample, ``e = 0`` and ``Theta`` stays exactly 0; as ``T -> 0`` it tends to (30.91).

The continuous form of the same law is :meth:`AdaptiveAugmentation.rates`
(``dTheta/dt`` and ``dx_m/dt`` of (30.84)/(30.91)); the hook itself runs at the controller rate.
The command ``u[k]`` given to the reference model is the law's (before surface limits).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from schedgen.design.adaptive import law as alaw
from schedgen.design.adaptive.regressor import make_regressor, phi
from schedgen.errors import ConfigError
from schedgen.schedule.controller import LoopSignals, zoh
from schedgen.schedule.lookup import Schedule

__all__ = ["AdaptiveAugmentation"]


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", M, v)


class AdaptiveAugmentation:
    """MRAC / observer-based MRAC augmentation of the scheduled baseline (the law's hook).

    Parameters
    ----------
    schedule : Schedule
        A schedule with ``/design/<loop>/adaptive`` data for the loops to augment.
    loops : sequence of str, optional
        Loops to augment (default: every loop with adaptive data). Other loops get no term.
    method : str
        Lookup interpolation (as the law's).
    gamma_scale : float
        Multiplies the stored ``Gamma`` (to study rates without redesigning); 1 by default.

    Attributes
    ----------
    theta : dict of str to numpy.ndarray
        Loop -> ``(N, N_phi, m)`` current estimates.
    x_m : dict of str to numpy.ndarray
        Loop -> ``(N, n)`` reference-model state.
    history : dict of str to list
        Loop -> ``||Theta||_F`` per sample (``(N,)`` each) when ``record`` is True.
    """

    def __init__(self, schedule: Schedule, loops: Sequence[str] | None = None, *, method: str = "linear",
                 gamma_scale: float = 1.0, record: bool = False) -> None:
        have = schedule.adaptive_loops
        names = list(have) if loops is None else list(loops)
        for n in names:
            if n not in have:
                raise ConfigError(f"adaptive: loop '{n}' has no adaptive design in '{schedule.path}' "
                                  f"(loops with one: {list(have)}); add [design.adaptive] to it and run 'schedgen design'")
        if not (np.isfinite(gamma_scale) and gamma_scale > 0):
            raise ConfigError(f"adaptive: gamma_scale got {gamma_scale!r}, expected a number > 0")
        self.schedule, self.loops, self.method, self.record = schedule, tuple(names), method, record
        self._reg, self._gamma, self._coef = {}, {}, {}
        for n in names:
            t = schedule._adaptive[n]
            L = schedule.loop(n)
            self._reg[n] = make_regressor([s for s in str(t.attrs["regressor"]).split(",") if s], L.outputs, L.states, L.inputs,
                                          f"/design/{n}/adaptive regressor")
            self._gamma[n] = np.asarray(t.gamma, float) * float(gamma_scale)
            a = t.attrs
            mod, sig = str(a.get("modification", "none")), float(a.get("sigma", 0.0))
            self._coef[n] = {"sigma": sig if mod == "sigma" else 0.0, "e_sigma": sig if mod == "e" else 0.0,
                             "delta": float(a.get("deadzone_delta", 0.5)), "eps": float(a.get("projection_epsilon", 0.1))}
        self.theta: dict[str, np.ndarray] = {}
        self.x_m: dict[str, np.ndarray] = {}
        self.history: dict[str, list[np.ndarray]] = {}
        self._started: dict[str, bool] = {}

    def reset(self, n_points: int) -> None:
        """``Theta = 0`` (the baseline), reference models started at the first sample's state."""
        for n in self.loops:
            self.theta[n] = np.zeros((n_points, self._reg[n].size, len(self._reg[n].inputs)))
            self.x_m[n] = np.zeros((n_points, len(self._reg[n].servo_states)))
            self._started[n] = False
            self.history[n] = []

    # -- pieces ------------------------------------------------------------------------------

    def _data(self, s: LoopSignals) -> Any:
        import warnings

        from schedgen.schedule.gains import HoleFilledWarning

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HoleFilledWarning)
            return self.schedule.lookup_adaptive(s.loop, method=self.method, extrapolate="clamp", holes="nearest",
                                                 **{k: np.asarray(v, float) for k, v in s.point.items()})

    @staticmethod
    def _servo_terms(s: LoopSignals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        g = s.gains
        K = np.concatenate([g.K_I, g.K_Px], axis=-1)
        x = s.x_servo
        u_dev = s.u_baseline - g.u_trim
        return x, K, u_dev + _mv(K, x)  # x, K_servo, u_ff

    def discrete_reference(self, ad: Any, K: np.ndarray, dt: float) -> alaw.DiscreteReference:
        """The controller-consistent sampled reference model (module docstring) at the looked-up data."""
        A, B = ad.A, ad.B
        p = ad.B_cl.shape[-1]
        A_p, B_p, C_p, D_p = A[..., p:, p:], B[..., p:, :], A[..., :p, p:], B[..., :p, :]
        n = A.shape[-1]
        N = A.shape[0]
        Phi_p, Gam_p = zoh(A_p, B_p, dt)
        F = np.zeros((N, n, n))
        F[:, :p, :p] = np.eye(p)
        F[:, :p, p:] = dt * C_p
        F[:, p:, p:] = Phi_p
        G = np.concatenate([dt * D_p, Gam_p], axis=1)
        H = np.zeros((N, n, p))
        H[:, :p, :] = -dt * np.eye(p)
        if ad.mode == "mrac":
            F_L, G_L = F, G
        else:
            E0, G0 = zoh(A, B, dt)
            E1, G1 = zoh(A - ad.L, B, dt)
            F_L, G_L = F + (E1 - E0), G + (G1 - G0)
        return alaw.DiscreteReference(Ad=F, Bd=G, Bcd=H, Phi_L=F_L, G_L=G_L, K_servo=K, dt=float(dt))

    # -- the hook ----------------------------------------------------------------------------

    def augment(self, signals: LoopSignals, dt: float) -> np.ndarray | None:
        """``(N, m)`` ``Theta_k^T Phi_k`` of loop ``signals.loop``; advances ``Theta`` and ``x_m``."""
        name = signals.loop
        if name not in self._reg:
            return None
        ad = self._data(signals)
        x, K, u_ff = self._servo_terms(signals)
        if not self._started[name]:
            self.x_m[name] = x.copy()
            self._started[name] = True
        reg = self._reg[name]
        ph = phi(reg, x, u_ff)
        th = self.theta[name]
        term = alaw.augmentation(th, ph)
        e = x - self.x_m[name]
        u = (signals.u_baseline - signals.gains.u_trim) - term
        ref = self.discrete_reference(ad, K, dt)
        self.x_m[name] = alaw.reference_step(ref, self.x_m[name], x, u, signals.y_ref, u_ff)
        c = self._coef[name]
        self.theta[name] = alaw.theta_step(th, e, ph, ad.WB, self._gamma[name], dt, theta_max=ad.theta_max, e0=ad.e0,
                                           **c)
        if self.record:
            self.history[name].append(np.linalg.norm(self.theta[name], axis=(1, 2)))
        return term

    def rates(self, signals: LoopSignals, x_m: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous form: ``(dTheta/dt, dx_m/dt)`` of (30.84)/(30.91) and Tables 30.1-30.4.

        ``dx_m/dt = A_cl x_m + B_cl y_cmd + L (x - x_m) + B u_ff`` with ``A_cl = A - B K_servo``
        (``K_servo`` looked up with the gains).
        """
        name = signals.loop
        ad = self._data(signals)
        x, K, u_ff = self._servo_terms(signals)
        A_cl = ad.A - ad.B @ K
        ph = phi(self._reg[name], x, u_ff)
        c = self._coef[name]
        dth = alaw.theta_dot(theta, x - x_m, ph, ad.WB, self._gamma[name], theta_max=ad.theta_max, e0=ad.e0, **c)
        dxm = alaw.reference_derivative(x_m, x, signals.y_ref, A_cl, ad.B_cl, ad.L, ad.B, u_ff)
        return dth, dxm
