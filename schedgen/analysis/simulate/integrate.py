"""The batched plant integrator: aircraft plus actuators over one controller period, every point at once.

One controller period ``T`` with the law's command ``c`` held (ZOH) is ``n_sub`` classical RK4
steps of ``h = T / n_sub <= max_step`` on ``z = (x, a)``: ``dx/dt = f(x, u)`` (the model's CasADi
dynamics), ``da/dt`` the actuators (:class:`schedgen.schedule.controller.Actuators`), ``u`` the
surfaces from the actuators for driven inputs and the held values for the others. The period is
one CasADi function mapped over the N points (no per-point Python loop). It also returns the
outputs and inputs at the period's end (the next sample's measurement, same held command).

Where a C compiler is found (``cc``/``gcc``), the RK4 step is compiled with CasADi's JIT
(``-O1``, about 1.5 s once per model and period, cached for the process): about 8x faster than
CasADi's virtual machine on the F-16. ``SCHEDGEN_NO_JIT=1`` switches it off. Batches of 32 points
or more are split over two threads.
"""

from __future__ import annotations

import math
import os
import shutil
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["PlantIntegrator", "linear_plant", "jit_available"]

_CACHE: dict[tuple[Any, ...], tuple[Any, ca.Function, ca.Function]] = {}


_JIT_DIR: list[str] = []


def _jit_directory() -> str:
    """A directory of this user's for CasADi's JIT sources and objects (in the system temp dir).

    Without it CasADi writes ``jit_tmp*.c`` and ``tmp_casadi_compiler_shell*`` into the working
    directory: litter in the user's directory, left behind when a run is killed, and a failure
    where the working directory is not writable. CasADi removes its files when the functions are
    unloaded (unique names: processes may share the directory).
    """
    if not _JIT_DIR:
        import tempfile

        path = os.path.join(tempfile.gettempdir(), f"schedgen-jit-{os.getuid() if hasattr(os, 'getuid') else 'user'}")
        os.makedirs(path, mode=0o700, exist_ok=True)
        _JIT_DIR.append(path)
    return _JIT_DIR[0] + os.sep


def jit_available() -> bool:
    """True when CasADi's JIT will be used (a C compiler on PATH and ``SCHEDGEN_NO_JIT`` unset)."""
    return os.environ.get("SCHEDGEN_NO_JIT", "") in ("", "0") and (shutil.which("gcc") or shutil.which("cc")) is not None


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
    input_map : casadi.Function, optional
        ``(x, u, uo) -> u'``: what the aircraft sees of the inputs (scenario uncertainty,
        :func:`~.uncertainty.input_map`); default ``u``.
    """

    def __init__(self, dynamics: ca.Function, outputs: ca.Function, driven_index: np.ndarray, actuators: Any,
                 period: float, max_step: float, input_map: ca.Function | None = None) -> None:
        self._input_map = input_map
        nx, nu = dynamics.size_in(0)[0], dynamics.size_in(1)[0]
        self.nx, self.nu, self.na = nx, nu, actuators.n_states
        self.ny = outputs.size_out(0)[0]
        self.nz = nx + self.na
        self.n_sub = max(1, math.ceil(period / max_step - 1e-9))
        h = period / self.n_sub
        key = (id(dynamics), id(outputs), tuple(int(k) for k in driven_index), repr(actuators), h, self.n_sub, jit_available(),
               id(input_map))
        hit = _CACHE.get(key)
        if hit is None:
            hit = (dynamics, outputs, *self._build(dynamics, outputs, driven_index, actuators, h), input_map)  # keep alive
            _CACHE[key] = hit
        self._advance, self._measure = hit[2], hit[3]
        self._maps: dict[tuple[str, int], tuple[Any, Any, Any]] = {}

    def _build(self, dynamics: ca.Function, outputs: ca.Function, driven_index: np.ndarray, actuators: Any,
               h: float) -> tuple[ca.Function, ca.Function]:
        nx, nu, m = self.nx, self.nu, len(driven_index)
        x, a, c, uo = ca.SX.sym("x", nx), ca.SX.sym("a", self.na), ca.SX.sym("c", m), ca.SX.sym("uo", nu)
        da, surf = actuators.expressions(a, c)
        pos = {int(k): j for j, k in enumerate(driven_index)}
        u = ca.vertcat(*[surf[pos[k]] if k in pos else uo[k] for k in range(nu)])
        if self._input_map is not None:
            u = self._input_map(x, u, uo)
        z = ca.vertcat(x, a)
        rhs = ca.Function("rhs", [z, c, uo], [ca.vertcat(dynamics(x, u), da)])
        k1 = rhs(z, c, uo)
        k2 = rhs(z + h / 2 * k1, c, uo)
        k3 = rhs(z + h / 2 * k2, c, uo)
        k4 = rhs(z + h * k3, c, uo)
        opts = {"jit": True, "compiler": "shell",
                "jit_options": {"flags": ["-O1"], "verbose": False, "directory": _jit_directory()}} if jit_available() else {}
        rk4 = ca.Function("rk4", [z, c, uo], [z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], opts)
        measure = ca.Function("measure", [z, c, uo], [outputs(x, u), u], opts)
        zs = ca.MX.sym("z", self.nz)
        cs, us = ca.MX.sym("c", m), ca.MX.sym("uo", nu)
        zk = zs
        for _ in range(self.n_sub):
            zk = rk4(zk, cs, us)
        y_end, u_end = measure(zk, cs, us)
        return ca.Function("period", [zs, cs, us], [zk, y_end, u_end]), measure

    def _mapped(self, which: str, n: int) -> tuple[Any, Any]:
        """The function mapped over ``n`` points and its zero-copy evaluation buffer (CasADi's
        column-major ``(k, n)`` is numpy's C-order ``(n, k)``: no transposes, no DM conversions)."""
        key = (which, n)
        if key not in self._maps:
            fn = self._advance if which == "period" else self._measure
            # two threads split the points (bit-identical results: the same function per point)
            threads = min(2, os.cpu_count() or 1)
            mapped = fn.map(n, "thread", threads) if threads > 1 and n >= 32 else fn.map(n)
            buf, run = mapped.buffer()
            self._maps[key] = (mapped, buf, run)
        return self._maps[key][1], self._maps[key][2]

    def _call(self, which: str, args: tuple[np.ndarray, ...], sizes: tuple[int, ...]) -> list[np.ndarray]:
        n = args[0].shape[0]
        buf, run = self._mapped(which, n)
        ins = [np.ascontiguousarray(a, dtype=float) for a in args]
        outs = [np.empty((n, k)) for k in sizes]
        for i, a in enumerate(ins):
            buf.set_arg(i, memoryview(a))
        for i, o in enumerate(outs):
            buf.set_res(i, memoryview(o))
        run()
        return outs

    def step(self, z: np.ndarray, c: np.ndarray, uo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """State ``(N, nz)`` one period later from ``z`` (N, nz), command ``c`` (N, m) and held inputs
        ``uo`` (N, nu), with the outputs ``y`` (N, ny) and inputs ``u`` (N, nu) there."""
        zn, y, u = self._call("period", (z, c, uo), (self.nz, self.ny, self.nu))
        return zn, y, u

    def measure(self, z: np.ndarray, c: np.ndarray, uo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outputs ``y`` (N, ny) and the full input vector ``u`` (N, nu) the aircraft sees."""
        y, u = self._call("measure", (z, c, uo), (self.ny, self.nu))
        return y, u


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
