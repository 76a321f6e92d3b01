"""Trim a model over an envelope grid: vectorized Newton, continuation, IPOPT fallback.

Every point of an altitude x airspeed slice is solved at once: the residual and its Jacobian are
one CasADi function mapped over the points, and a damped Newton step is a batched linear solve.
Points the first pass misses are restarted from their solved grid neighbours (continuation);
what is still unsolved goes to a bounded NLP (IPOPT) from several starts. A point is *feasible*
only when its residual is below tolerance, every input is inside its limits and every state and
output inside the model's validity range; otherwise it gets a reason a person can act on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from schedgen.envelope.conditions import Condition, TrimOptions
from schedgen.models import CONDITION, Model

__all__ = ["TrimResult", "trim_grid", "condition_matrix", "residual_function", "feasibility"]

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class TrimResult:
    """Trim of one altitude x airspeed slice, flattened in C order (altitude major).

    Attributes
    ----------
    x, u, y : numpy.ndarray
        States (N, nx), inputs (N, nu), outputs (N, ny); NaN where infeasible.
    feasible : numpy.ndarray
        (N,) int8, 1 where the point is a valid trim.
    reason : list of str
        Empty where feasible, else why not.
    residual : numpy.ndarray
        (N,) largest absolute trim residual at the returned solution (NaN if none).
    method : list of str
        ``"newton"``, ``"continuation"``, ``"ipopt"`` or ``""`` per point.
    """

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    feasible: np.ndarray
    reason: list[str]
    residual: np.ndarray
    method: list[str]


def condition_matrix(altitudes: np.ndarray, airspeeds: np.ndarray, condition: Condition) -> np.ndarray:
    """Flight-condition vectors of every grid point, (N, 5) ordered as :data:`CONDITION`.

    Parameters
    ----------
    altitudes : numpy.ndarray
        Altitude breakpoints (the grid's first axis), in the model's unit.
    airspeeds : numpy.ndarray
        True airspeed breakpoints (second axis), in the model's unit.
    condition : schedgen.config.Condition
        Flight path angle, turn rate and pitch rate shared by every point.

    Returns
    -------
    numpy.ndarray
        ``(len(altitudes) * len(airspeeds), 5)``, altitude-major (C order).
    """
    alt, spd = np.meshgrid(altitudes, airspeeds, indexing="ij")
    n = alt.size
    c = np.empty((n, len(CONDITION)))
    c[:, 0] = alt.ravel()
    c[:, 1] = spd.ravel()
    c[:, 2] = math.radians(condition.flight_path_angle_deg)
    c[:, 3] = condition.turn_rate
    c[:, 4] = condition.pitch_rate
    return c


def residual_function(model: Model) -> ca.Function:
    """``(z, c) -> (r, J)``: trim residuals of the free variables and their exact Jacobian.

    Parameters
    ----------
    model : schedgen.models.Model
        The model and its trim formulation (free variables ``z``, residual states).

    Returns
    -------
    casadi.Function
        Residuals ``r`` (the derivatives of the formulation's residual states) and ``dr/dz``.
    """
    tf = model.trim
    z = ca.SX.sym("z", len(tf.free))
    c = ca.SX.sym("c", len(CONDITION))
    x, u = tf.build(z, c)
    xdot = model.dynamics(x, u)
    idx = [model.states.index(n) for n in tf.residuals]
    r = xdot[idx]
    return ca.Function("trim_residual", [z, c], [r, ca.jacobian(r, z)], ["z", "c"], ["r", "J"])


class _Batched:
    """A CasADi function evaluated over a batch of columns, with the map cached per size."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self._maps: dict[int, ca.Function] = {}

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        n = args[0].shape[0]
        if n not in self._maps:
            self._maps[n] = self.fn.map(n)
        out = self._maps[n](*[a.T for a in args])
        if not isinstance(out, (list, tuple)):
            out = [out]
        return [np.asarray(o) for o in out]


def _newton(
    evaluate: _Batched, residual: _Batched, z0: np.ndarray, c: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float, max_iter: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Damped Newton on all rows at once. Returns z, max|r| and a converged mask."""
    nz = z0.shape[1]
    z = np.clip(z0.copy(), lo, hi)
    active = np.ones(len(z), bool)
    res = np.full(len(z), np.inf)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        r, jac = evaluate(z[idx], c[idx])
        r = r.T
        jac = jac.reshape(nz, idx.size, nz).transpose(1, 0, 2)
        norm = np.abs(r).max(axis=1)
        norm[~np.isfinite(norm)] = np.inf
        res[idx] = norm
        done = norm < tol
        active[idx[done]] = False
        keep = ~done & np.isfinite(norm) & np.isfinite(jac).all(axis=(1, 2))
        active[idx[~done & ~keep]] = False  # NaN residual: this start is lost
        idx, r, jac, norm = idx[keep], r[keep], jac[keep], norm[keep]
        if idx.size == 0:
            break
        step = _solve(jac, -r)
        # Backtracking on the 2-norm of the residual; rows that cannot decrease stop.
        merit = np.linalg.norm(r, axis=1)
        t = np.ones(idx.size)
        pending = np.ones(idx.size, bool)
        for _ in range(12):
            p = np.flatnonzero(pending)
            if p.size == 0:
                break
            trial = np.clip(z[idx[p]] + t[p, None] * step[p], lo, hi)
            rt = residual(trial, c[idx[p]])[0].T
            mt = np.linalg.norm(rt, axis=1)
            ok = np.isfinite(mt) & (mt <= (1 - 1e-4 * t[p]) * merit[p])
            z[idx[p[ok]]] = trial[ok]
            pending[p[ok]] = False
            t[p[~ok]] *= 0.5
        active[idx[pending]] = False  # no descent: stalled
    r = residual(z, c)[0].T
    res = np.abs(r).max(axis=1)
    res[~np.isfinite(res)] = np.inf
    return z, res, res < tol


def _solve(jac: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Batched linear solve with a least-squares fallback for singular rows."""
    try:
        return np.linalg.solve(jac, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.empty_like(rhs)
        for k in range(len(rhs)):
            out[k] = np.linalg.lstsq(jac[k], rhs[k], rcond=None)[0]
        return out


def _search_box(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Newton's box: the formulation's bounds, widened for inputs so that a trim beyond a
    control limit is still found (and then reported as such) rather than missed."""
    tf = model.trim
    lo, hi = tf.lower.astype(float).copy(), tf.upper.astype(float).copy()
    for k, name in enumerate(tf.free):
        if name in model.inputs:
            span = hi[k] - lo[k]
            lo[k] -= 2 * span
            hi[k] += 2 * span
    return lo, hi


def _fmt(model: Model, name: str, value: float) -> tuple[str, str]:
    """A value and its unit for a message, angles in deg."""
    unit = model.units.get(name, "")
    if unit == "rad":
        return f"{math.degrees(value):.3g}", "deg"
    return f"{value:.4g}", unit


def _limit_reason(model: Model, name: str, value: float, lo: float, hi: float, what: str) -> str:
    val, unit = _fmt(model, name, value)
    lo_s, _ = _fmt(model, name, lo)
    hi_s, _ = _fmt(model, name, hi)
    unit_s = f" {unit}" if unit and unit != "1" else ""
    side = "above" if value > hi else "below"
    text = f"{name} {val}{unit_s} {side} {what} [{lo_s}, {hi_s}]{unit_s}"
    if name == "throttle":
        text += ": insufficient thrust" if value > hi else ": excess thrust at idle"
    elif what == "limits":
        text += f": insufficient {name} authority"
    return text


def feasibility(model: Model, x: np.ndarray, u: np.ndarray, y: np.ndarray) -> list[str]:
    """Why each solved point is not a valid trim ('' where it is).

    Checks every input against its limits and every state/output with a validity range.

    Parameters
    ----------
    model : schedgen.models.Model
        Supplies input limits and validity ranges.
    x, u, y : numpy.ndarray
        ``(N, nx)``, ``(N, nu)``, ``(N, ny)`` states, inputs and outputs of the solved points.

    Returns
    -------
    list of str
        Per point, ``''`` or the reasons joined by ``'; '``.
    """
    reasons = []
    for k in range(len(x)):
        problems = []
        for j, name in enumerate(model.inputs):
            lo, hi = model.input_limits[name]
            if not lo <= u[k, j] <= hi:
                problems.append(_limit_reason(model, name, u[k, j], lo, hi, "limits"))
        for name, (lo, hi) in model.validity.items():
            value = x[k, model.states.index(name)] if name in model.states else y[k, model.outputs.index(name)]
            if not lo <= value <= hi:
                problems.append(_limit_reason(model, name, value, lo, hi, "model data range"))
        reasons.append("; ".join(problems))
    return reasons


def _neighbours(shape: tuple[int, int], k: int) -> list[int]:
    i, j = divmod(k, shape[1])
    out = []
    for di, dj in ((0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1)):
        a, b = i + di, j + dj
        if 0 <= a < shape[0] and 0 <= b < shape[1]:
            out.append(a * shape[1] + b)
    return out


class _TrimNLP:
    """Bounded least-squares trim ``min 1/2 |r(z, c)|^2`` over the real control limits (IPOPT).

    Built once per model with the flight condition as a parameter; its optimum, where no exact
    trim exists, shows which limit blocks the trim.
    """

    def __init__(self, model: Model, fn: ca.Function) -> None:
        tf = model.trim
        # SX (not MX): IPOPT's derivative evaluations then run on one flat expression graph.
        z = ca.SX.sym("z", len(tf.free))
        c = ca.SX.sym("c", len(CONDITION))
        r = fn(z, c)[0]
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.mu_strategy": "adaptive", "ipopt.max_iter": 60, "ipopt.tol": 1e-10}
        self.solver = ca.nlpsol("trim_nlp", "ipopt", {"x": z, "p": c, "f": 0.5 * ca.sumsqr(r)}, opts)
        self.model, self.fn = model, fn
        self.lo, self.hi = tf.lower.astype(float).copy(), tf.upper.astype(float).copy()
        for k, name in enumerate(tf.free):
            if name in model.inputs:
                self.lo[k], self.hi[k] = model.input_limits[name]

    def solve(self, z_starts: list[np.ndarray], c: np.ndarray, tol: float) -> tuple[np.ndarray, float, str]:
        """Best ``z`` over the starts, its largest residual and, if it is no trim, why not."""
        model, lo, hi = self.model, self.lo, self.hi
        best_z, best_r, best_f = None, math.inf, []
        for z0 in z_starts:
            if not np.isfinite(z0).all():
                continue
            try:
                sol = self.solver(x0=np.clip(z0, lo, hi), p=c, lbx=lo, ubx=hi)
            except RuntimeError:
                continue
            zs = np.asarray(sol["x"]).ravel()
            rs = float(np.abs(np.asarray(self.fn(zs, c)[0])).max())
            if not np.isfinite(rs):
                continue
            best_f.append(float(sol["f"]))
            if rs < best_r:
                best_z, best_r = zs, rs
            # Done on success, or when two starts end in the same (infeasible) optimum.
            if best_r < tol or (len(best_f) >= 2 and abs(best_f[-1] - min(best_f[:-1])) <= 1e-6 * max(best_f[-1], 1e-300)):
                break
        if best_z is None:
            return np.full(len(lo), np.nan), math.inf, "no trim found: every solver start failed"
        if best_r < tol:
            return best_z, best_r, ""
        at_limit = []
        for k, name in enumerate(model.trim.free):
            span = hi[k] - lo[k]
            if name in model.inputs and min(abs(best_z[k] - lo[k]), abs(best_z[k] - hi[k])) < 1e-6 * span:
                val, unit = _fmt(model, name, best_z[k])
                note = f"{name} {val}{' ' + unit if unit and unit != '1' else ''} at limit"
                if name == "throttle":
                    note += ": insufficient thrust" if best_z[k] >= hi[k] - 1e-6 * span else ": excess thrust at idle"
                at_limit.append(note)
        if at_limit:
            return best_z, best_r, f"no trim: residual {best_r:.2g} with " + "; ".join(at_limit)
        return best_z, best_r, f"no trim: Newton and IPOPT did not converge (best residual {best_r:.2g})"


def trim_grid(
    model: Model,
    altitudes: np.ndarray,
    airspeeds: np.ndarray,
    condition: Condition,
    options: TrimOptions | None = None,
    progress: Progress | None = None,
) -> TrimResult:
    """Trim ``model`` at every altitude x airspeed point.

    Parameters
    ----------
    model : Model
    altitudes, airspeeds : numpy.ndarray
        Grid axes in the model's units.
    condition : Condition
        Climb angle, turn rate or pull-up rate applied at every point.
    options : TrimOptions, optional
    progress : callable, optional
        ``progress(done, total)`` called as points are settled.

    Returns
    -------
    TrimResult
        Flattened in C order over (altitude, airspeed).
    """
    options = options or TrimOptions()
    tf = model.trim
    shape = (len(altitudes), len(airspeeds))
    c = condition_matrix(np.asarray(altitudes, float), np.asarray(airspeeds, float), condition)
    n, nz = len(c), len(tf.free)
    fn = residual_function(model)
    evaluate = _Batched(fn)
    zs, cs = ca.SX.sym("z", nz), ca.SX.sym("c", len(CONDITION))
    residual = _Batched(ca.Function("trim_r", [zs, cs], [fn(zs, cs)[0]]))  # no Jacobian: line search
    lo, hi = _search_box(model)
    tol, iters = options.tolerance, options.max_iterations

    # Pass 1: every point from the model's default guess, all at once.
    z, res, ok = _newton(evaluate, residual, np.tile(tf.guess, (n, 1)), c, lo, hi, tol, iters)
    method = np.where(ok, "newton", "").astype(object)
    if progress:
        progress(int(ok.sum()), n)

    # Pass 2: continuation — restart unsolved points from each solved neighbour in turn.
    tried: set[tuple[int, int]] = set()
    while True:
        starts, rows = [], []
        for k in np.flatnonzero(~ok):
            for nb in _neighbours(shape, int(k)):
                if ok[nb] and (k, nb) not in tried:
                    tried.add((int(k), nb))
                    starts.append(z[nb])
                    rows.append(int(k))
        if not rows:
            break
        zr, rr, okr = _newton(evaluate, residual, np.array(starts), c[rows], lo, hi, tol, iters)
        progressed = False
        for q, k in enumerate(rows):
            if okr[q] and not ok[k]:
                z[k], res[k], ok[k], method[k] = zr[q], rr[q], True, "continuation"
                progressed = True
            elif not ok[k] and rr[q] < res[k]:
                z[k], res[k] = zr[q], rr[q]
        if progress:
            progress(int(ok.sum()), n)
        if not progressed:
            break

    # Pass 3: bounded NLP from several starts for what Newton could not solve.
    nlp_reason: dict[int, str] = {}
    unsolved = np.flatnonzero(~ok)
    if options.nlp_fallback and unsolved.size:
        nlp = _TrimNLP(model, fn)
        for k in unsolved:
            starts = [z[nb] for nb in _neighbours(shape, int(k)) if ok[nb]][:2] + [tf.guess, z[k]]
            zk, rk, why = nlp.solve(starts, c[k], tol)
            if tol <= rk < 1e-3:  # IPOPT stops on its own tolerance: polish a near-trim with Newton
                zp, rp, okp = _newton(evaluate, residual, zk[None], c[k : k + 1], lo, hi, tol, iters)
                if okp[0]:
                    zk, rk = zp[0], rp[0]
            if rk < tol:
                z[k], res[k], ok[k], method[k] = zk, rk, True, "ipopt"
            else:
                nlp_reason[int(k)] = why
                if np.isfinite(rk):
                    res[k] = rk

    if progress:
        progress(n, n)
    build = _Batched(tf.build)
    x, u = build(z, c)
    x, u = x.T.copy(), u.T.copy()
    y = _Batched(model.output_function)(x, u)[0].T.copy()
    reason = feasibility(model, x, u, y)
    for k in range(n):
        if not ok[k]:
            reason[k] = nlp_reason.get(k) or f"no trim: Newton did not converge (best residual {res[k]:.2g})"
    feasible = np.array([ok[k] and not reason[k] for k in range(n)], dtype=np.int8)
    bad = feasible == 0
    x[bad], u[bad], y[bad] = np.nan, np.nan, np.nan
    res = np.where(np.isfinite(res), res, np.nan)
    return TrimResult(x=x, u=u, y=y, feasible=feasible, reason=reason, residual=res, method=list(method))
