"""The batched plant integrator: aircraft plus actuators over one controller period, every point at once.

One controller period ``T`` with the law's command ``c`` held (ZOH) is ``n_sub`` classical RK4
steps of ``h = T / n_sub <= max_step`` on ``z = (x, a)``: ``dx/dt = f(x, u)`` (the model's CasADi
dynamics), ``da/dt`` the actuators (:class:`schedgen.schedule.controller.Actuators`), ``u`` the
surfaces from the actuators for driven inputs and the held values for the others. The period is
one CasADi function mapped over the N points (no per-point Python loop).
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["PlantIntegrator", "linear_plant"]


class PlantIntegrator:
    """Fixed-step RK4 over one controller period, batched over points.

    Parameters
    ----------
    dynamics : casadi.Function
        ``(x, u) -> xdot``.
    outputs : casadi.Function
        ``(x, u) -> y``.
    driven_index : numpy.ndarray
        Model input index of each actuator channel (the law's ``driven``).
    actuators : Actuators
    period : float
        Controller period T, s.
    max_step : float
        Largest RK4 step, s.
    """

    def __init__(self, dynamics: ca.Function, outputs: ca.Function, driven_index: np.ndarray, actuators: Any,
                 period: float, max_step: float) -> None:
        nx, nu = dynamics.size_in(0)[0], dynamics.size_in(1)[0]
        self.nx, self.nu, self.na = nx, nu, actuators.n_states
        self.nz = nx + self.na
        self.n_sub = max(1, math.ceil(period / max_step - 1e-9))
        h = period / self.n_sub
        m = len(driven_index)
        x, a, c, uo = ca.SX.sym("x", nx), ca.SX.sym("a", self.na), ca.SX.sym("c", m), ca.SX.sym("uo", nu)
        da, surf = actuators.expressions(a, c)
        pos = {int(k): j for j, k in enumerate(driven_index)}
        u = ca.vertcat(*[surf[pos[k]] if k in pos else uo[k] for k in range(nu)])
        z = ca.vertcat(x, a)
        rhs = ca.Function("rhs", [z, c, uo], [ca.vertcat(dynamics(x, u), da)])
        k1 = rhs(z, c, uo)
        k2 = rhs(z + h / 2 * k1, c, uo)
        k3 = rhs(z + h / 2 * k2, c, uo)
        k4 = rhs(z + h * k3, c, uo)
        rk4 = ca.Function("rk4", [z, c, uo], [z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        zs = ca.MX.sym("z", self.nz)
        cs, us = ca.MX.sym("c", m), ca.MX.sym("uo", nu)
        zk = zs
        for _ in range(self.n_sub):
            zk = rk4(zk, cs, us)
        self._period = ca.Function("period", [zs, cs, us], [zk])
        self._measure = ca.Function("measure", [z, c, uo], [outputs(x, u), u])
        self._maps: dict[tuple[str, int], ca.Function] = {}

    def _mapped(self, which: str, n: int) -> ca.Function:
        key = (which, n)
        if key not in self._maps:
            fn = self._period if which == "period" else self._measure
            self._maps[key] = fn.map(n)
        return self._maps[key]

    def step(self, z: np.ndarray, c: np.ndarray, uo: np.ndarray) -> np.ndarray:
        """``(N, nz)`` state one period later from ``z`` (N, nz), command ``c`` (N, m), held inputs ``uo`` (N, nu)."""
        out = self._mapped("period", z.shape[0])(z.T, c.T, uo.T)
        return np.asarray(out).T

    def measure(self, z: np.ndarray, c: np.ndarray, uo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outputs ``y`` (N, ny) and the full input vector ``u`` (N, nu) the aircraft sees."""
        y, u = self._mapped("measure", z.shape[0])(z.T, c.T, uo.T)
        return np.asarray(y).T, np.asarray(u).T


def linear_plant(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, x0: np.ndarray,
                 u0: np.ndarray, y0: np.ndarray) -> tuple[ca.Function, ca.Function]:
    """CasADi ``(x, u) -> xdot`` and ``(x, u) -> y`` of the linear model about ``(x0, u0, y0)``:
    ``xdot = A (x - x0) + B (u - u0)``, ``y = y0 + C (x - x0) + D (u - u0)`` (absolute variables)."""
    nx, nu = B.shape
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    dx, du = x - ca.DM(x0), u - ca.DM(u0)
    f = ca.Function("linear_dynamics", [x, u], [ca.mtimes(ca.DM(A), dx) + ca.mtimes(ca.DM(B), du)])
    g = ca.Function("linear_outputs", [x, u], [ca.DM(y0) + ca.mtimes(ca.DM(C), dx) + ca.mtimes(ca.DM(D), du)])
    return f, g
