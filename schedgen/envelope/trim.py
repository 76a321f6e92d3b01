"""Trim a model over an envelope grid: vectorized Newton, continuation, bounded least squares.

Every point of an altitude x airspeed slice is solved at once: the residual and its Jacobian are
one CasADi function mapped over the points (compiled C code when cached, see
:mod:`schedgen.envelope.compiled`), and a damped Newton step is a batched linear solve. When that
code is compiled, the Newton and bounded least-squares iterations run point by point in C instead
(:mod:`schedgen.envelope.trim_kernel`: the same steps and tests; trims equal to rounding). Points
the first pass misses are restarted from their solved grid neighbours (continuation). What has
no trim inside the control limits then goes to a batched projected Levenberg-Marquardt solve of
``min |r|`` over the real limits from point-local starts (the model's guess and the first
pass's end point): it finds the trim Newton missed or names the limits that block it, and,
being point-local, gives a reason that does not depend on how the grid was chunked. A point is
*feasible* only when its residual is below tolerance, every input is inside its limits and
every state and output inside the model's validity range; otherwise it gets a reason a person
can act on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from schedgen.envelope import trim_kernel
from schedgen.envelope.conditions import Condition, TrimOptions
from schedgen.models import CONDITION, Model
from schedgen.models.base import is_throttle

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
        ``"newton"``, ``"continuation"`` or ``"bounded"`` per feasible point, ``""`` elsewhere.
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


def residual_only_function(fn: ca.Function) -> ca.Function:
    """The residuals of :func:`residual_function`'s ``fn`` without the Jacobian (the line search)."""
    zs, cs = ca.SX.sym("z", fn.size1_in(0)), ca.SX.sym("c", fn.size1_in(1))
    return ca.Function("trim_r", [zs, cs], [fn(zs, cs)[0]])


def _recipes(model: Model) -> list[tuple[str, list[str], Callable[[], ca.Function]]]:
    """``(name, parts, build)`` of the trim's two functions for :func:`~schedgen.envelope.compiled.cached`:
    found in the cache by how they are made and from which model, built (once) only if missing."""
    from schedgen.envelope.compiled import code_of, model_digest

    made: list[ca.Function] = []

    def residual() -> ca.Function:
        if not made:
            made.append(residual_function(model))
        return made[0]

    recipe = [code_of(residual_function), model_digest(model), str(len(CONDITION))]
    return [("trim_residual", recipe, residual),
            ("trim_r", [*recipe, code_of(residual_only_function)], lambda: residual_only_function(residual()))]


class _Functions:
    """The CasADi functions one model's trims need, built once per model (not per chunk)."""

    def __init__(self, model: Model) -> None:
        from schedgen.envelope.compiled import cached, cached_library, enabled, model_digest

        # generated C code when cached (bit-identical results, ~10x faster per evaluation)
        (ne, pe, be), (nr, pr, br) = _recipes(model)
        fe, fr = cached(ne, pe, be), cached(nr, pr, br)
        self.evaluate, self.residual = _Batched(fe), _Batched(fr)
        libs = cached_library(ne, pe), cached_library(nr, pr)
        #: the libraries still to come (a compile running in the background): functions() looks
        #: again, since the compiled code gives the same bits, only faster
        self.missing = [lib for f, lib in zip((fe, fr), libs) if f.class_name() != "External"] if enabled() else []
        # the per-point solves in C, calling those libraries or the VM functions (else None)
        self.native = trim_kernel.bind(fe, libs[0], fr, libs[1])
        # the model's own build and output functions compiled too (~5 ms of a 40 x 40 trim on
        # the VM): keyed by which one and the model's digest, which covers both
        digest = model_digest(model)
        self.build, self.outputs = (_Batched(cached(fn.name(), [what, digest], lambda fn=fn: fn))
                                    for what, fn in (("trim.build", model.trim.build), ("output_function", model.output_function)))


_CACHE: dict[int, tuple[Model, _Functions]] = {}


def functions(model: Model) -> _Functions:
    """The cached :class:`_Functions` of ``model`` (keyed by identity; the model is kept alive)."""
    hit = _CACHE.get(id(model))
    if hit is None or hit[0] is not model or (hit[1].missing and all(lib.is_file() for lib in hit[1].missing)):
        if len(_CACHE) > 64:
            _CACHE.clear()
        hit = _CACHE[id(model)] = (model, _Functions(model))
    return hit[1]


class _Batched:
    """A CasADi function evaluated over a batch of columns, by maps of a few cached sizes.

    Evaluated through a CasADi ``FunctionBuffer`` writing straight into numpy arrays: calling the
    map with numpy arguments converts every input and output element by element through DM
    (~150 us per call for a trim Jacobian of 100 points, against ~20 us for the evaluation).
    The numbers are the same function's, bit for bit; the arrays are laid out as ``np.asarray``
    of the DM outputs was, ``(rows, n * cols)``.
    """

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self._maps: dict[int, Any] = {}  # size (_bucket) -> (map, buffer, evaluate)
        self._dm_maps: dict[int, ca.Function] = {}
        # each output's nonzeros in column-major order within its dense (rows, cols) block
        self._out = []
        for i in range(fn.n_out()):
            sp = fn.sparsity_out(i)
            rows, cols = sp.get_triplet()
            lin = np.asarray(cols, dtype=np.intp) * sp.size1() + np.asarray(rows, dtype=np.intp)
            self._out.append((sp.size1(), sp.size2(), None if sp.is_dense() else lin))
        self._buffered = all(fn.sparsity_in(i).is_dense() and fn.size2_in(i) == 1 for i in range(fn.n_in()))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        n = args[0].shape[0]
        if not self._buffered or n == 0:
            return self._call_dm(n, args)
        # maps of a few sizes only: building a map costs about as much as evaluating it once (it
        # grows with its size) and the trim's batches take hundreds of sizes, so a batch is padded
        # (with copies of its last row) up to the next size with three significant bits (at most
        # 1/8 more rows); each column is evaluated by itself either way
        size = _bucket(n)
        hit = self._maps.get(size)
        if hit is None:
            mapped = self.fn.map(size)
            buf, evaluate = mapped.buffer()
            # the buffer keeps only pointers: arrays of its own, bound once, that every call of
            # this size copies into and out of (no binding or allocation per call). An (n, k)
            # C-ordered array is the mapped (k, n) input in CasADi's column-major layout.
            ins = [np.empty((size, self.fn.size1_in(i))) for i in range(self.fn.n_in())]
            res = [np.empty((size, r * c if lin is None else lin.size)) for r, c, lin in self._out]
            for i, a in enumerate(ins):
                buf.set_arg(i, memoryview(a))
            for i, a in enumerate(res):
                buf.set_res(i, memoryview(a))
            hit = self._maps[size] = (mapped, buf, evaluate, ins, res)
        _, _, evaluate, ins, res = hit
        for a, x in zip(ins, args):
            a[:n] = x
            a[n:] = x[-1]  # padding rows: copies of the last one (evaluated, never returned)
        evaluate()
        out = []
        for a, (r, c, lin) in zip(res, self._out):
            a = a[:n]
            if lin is not None:
                dense = np.zeros((n, r * c))
                dense[:, lin] = a
                a = dense
            out.append(np.array(a.reshape(n * c, r).T, order="C"))  # a copy: the buffer is reused
        return out

    def _call_dm(self, n: int, args: tuple[np.ndarray, ...]) -> list[np.ndarray]:
        if n not in self._dm_maps:
            self._dm_maps[n] = self.fn.map(n)
        out = self._dm_maps[n](*[a.T for a in args])
        if not isinstance(out, (list, tuple)):
            out = [out]
        return [np.asarray(o) for o in out]


#: Newton's backtracking steps t = 1/2, 1/4, 1/8, then 1/16 ... 1/2^11 (two batched evaluations at most).
_HALVINGS = (0.5 ** np.arange(1, 4), 0.5 ** np.arange(4, 12))
#: The bounded solve's damping ladder mu x (1, 10), then x (100 ... 10^9).
_DAMPINGS = (10.0 ** np.arange(2), 10.0 ** np.arange(2, 10))


def _bucket(n: int) -> int:
    """``n`` rounded up to three significant bits (``n`` itself up to 16): 16, 18, 20, ..., 30, 32, 36, ..."""
    if n <= 16:
        return n
    e = n.bit_length() - 4
    return -(-n >> e) << e


def _newton(
    F: _Functions, z0: np.ndarray, c: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float, max_iter: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Damped Newton on all rows at once (by the compiled kernel, :mod:`~schedgen.envelope.trim_kernel`,
    when there is one). Returns z, max|r| and a converged mask."""
    if F.native is not None and len(z0):
        out = F.native.newton(z0, c, lo, hi, tol, max_iter)
        if out is not None:
            return out
    evaluate, residual = F.evaluate, F.residual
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
        # Full steps first; rows that do not descend try t = 1/2, ..., 1/2^11 in one batched call
        # and take the largest t that descends (what halving one at a time would find).
        trial = np.clip(z[idx] + step, lo, hi)
        mt = np.linalg.norm(residual(trial, c[idx])[0].T, axis=1)
        ok = np.isfinite(mt) & (mt <= (1 - 1e-4) * merit)
        z[idx[ok]] = trial[ok]
        p = np.flatnonzero(~ok)
        for ts in _HALVINGS:  # two batched calls at most
            if not p.size:
                break
            trial = np.clip(z[idx[p]][:, None, :] + ts[None, :, None] * step[p][:, None, :], lo, hi).reshape(-1, nz)
            mt = np.linalg.norm(residual(trial, np.repeat(c[idx[p]], ts.size, axis=0))[0].T, axis=1).reshape(p.size, ts.size)
            good = np.isfinite(mt) & (mt <= (1 - 1e-4 * ts[None, :]) * merit[p][:, None])
            first = np.argmax(good, axis=1)
            found = good.any(axis=1)
            z[idx[p[found]]] = trial.reshape(p.size, ts.size, nz)[found, first[found]]
            p = p[~found]
        active[idx[p]] = False  # no descent: stalled
    r = residual(z, c)[0].T
    res = np.abs(r).max(axis=1)
    res[~np.isfinite(res)] = np.inf
    return z, res, res < tol


def _bounded_lsq(
    F: _Functions, z0: np.ndarray, c: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float, max_iter: int = 60,
) -> tuple[np.ndarray, np.ndarray]:
    """``min |r(z, c)|`` over the box ``[lo, hi]`` for every row at once (projected Levenberg-Marquardt).

    Variables at a bound whose gradient points out of the box are held there; the others take
    a damped Gauss-Newton step, clipped to the box, with backtracking. Each row's iterates depend
    only on that row. Returns ``z`` and ``max|r|`` at it (by the compiled kernel when there is one).
    """
    if F.native is not None and len(z0):
        out = F.native.bounded_lsq(z0, c, lo, hi, tol, max_iter)
        if out is not None:
            return out
    evaluate, residual = F.evaluate, F.residual
    n, nz = z0.shape
    z = np.clip(z0.copy(), lo, hi)
    mu = np.full(n, 1e-6)
    res = np.full(n, np.inf)
    active = np.ones(n, bool)
    span = hi - lo
    lo_in, hi_in = lo + 1e-12 * span, hi - 1e-12 * span  # at a bound within 1e-12 of the span
    eye = np.eye(nz)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        r, jac = evaluate(z[idx], c[idx])
        r = r.T
        jac = jac.reshape(nz, idx.size, nz).transpose(1, 0, 2)
        norm = np.abs(r).max(axis=1)
        good = np.isfinite(norm) & np.isfinite(jac).all(axis=(1, 2))
        res[idx] = np.where(good, norm, np.inf)
        done = ~good | (norm < tol)
        active[idx[done]] = False
        idx, r, jac = idx[~done], r[~done], jac[~done]
        if idx.size == 0:
            break
        g = np.einsum("kij,ki->kj", jac, r)
        zi = z[idx]
        held = ((zi <= lo_in) & (g > 0)) | ((zi >= hi_in) & (g < 0))
        Jf = np.where(held[:, None, :], 0.0, jac)
        JtJ = Jf.transpose(0, 2, 1) @ Jf
        scale = np.maximum(np.einsum("kii->ki", JtJ), 1e-12 * np.abs(JtJ).max(axis=(1, 2), initial=0.0)[:, None] + 1e-300)
        merit = 0.5 * (r * r).sum(axis=1)
        rhs = -np.where(held, 0.0, g)
        # the damping ladder mu, 10 mu, ..., 10^9 mu in one batched call: the least damping that
        # lowers the merit wins
        moved = np.zeros(idx.size, bool)
        gain = np.zeros(idx.size)
        p = None  # the first ladder takes every row (no gathers), the second the rows left
        for ladder in _DAMPINGS:  # two batched calls at most
            if p is not None and not p.size:
                break
            L = ladder.size
            if p is None:
                ip, JtJ_p, scale_p, rhs_p, zi_p, merit_p = idx, JtJ, scale, rhs, zi, merit
            else:
                ip, JtJ_p, scale_p, rhs_p, zi_p, merit_p = idx[p], JtJ[p], scale[p], rhs[p], zi[p], merit[p]
            mus = mu[ip][:, None] * ladder[None, :]
            M = JtJ_p[:, None] + (mus[:, :, None] * scale_p[:, None, :])[..., None] * eye
            step = _solve(M.reshape(-1, nz, nz), np.repeat(rhs_p, L, axis=0))
            trial = np.clip(np.repeat(zi_p, L, axis=0) + step, lo, hi)
            rt = residual(trial, np.repeat(c[ip], L, axis=0))[0].T
            mt = (0.5 * (rt * rt).sum(axis=1)).reshape(len(ip), L)
            good = np.isfinite(mt) & (mt < merit_p[:, None] * (1 - 1e-10))
            found = good.any(axis=1)
            fi = np.flatnonzero(found)
            first = np.argmax(good[fi], axis=1)
            q = fi if p is None else p[fi]
            z[ip[fi]] = trial.reshape(len(ip), L, nz)[fi, first]
            mu[ip[fi]] = np.maximum(mus[fi, first] * 0.2, 1e-12)
            gain[q] = merit[q] - mt[fi, first]
            moved[q] = True
            p = np.flatnonzero(~found) if p is None else p[~found]
        # no decrease at any damping, or a negligible one: a (local) minimum in the box
        active[idx[~moved | (gain <= 1e-9 * merit)]] = False
    r = residual(z, c)[0].T
    res = np.abs(r).max(axis=1)
    return z, np.where(np.isfinite(res), res, np.inf)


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
    if is_throttle(name):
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
    # (name, values, lo, hi, what) per check, in message order; NaN fails every check
    checks = [(name, u[:, j], *model.input_limits[name], "limits") for j, name in enumerate(model.inputs)]
    checks += [(name, x[:, model.states.index(name)] if name in model.states else y[:, model.outputs.index(name)], lo, hi,
                "model data range") for name, (lo, hi) in model.validity.items()]
    fails = [~((v >= lo) & (v <= hi)) for _, v, lo, hi, _ in checks]
    reasons = [""] * len(x)
    # the messages only where a check fails (most points pass all of them)
    for k in np.flatnonzero(np.logical_or.reduce(fails)) if fails else ():
        reasons[k] = "; ".join(_limit_reason(model, name, v[k], lo, hi, what)
                               for (name, v, lo, hi, what), bad in zip(checks, fails) if bad[k])
    return reasons


def _condition_outside(model: Model, F: _Functions, c: np.ndarray) -> dict[int, str]:
    """Points whose flight condition alone puts a validity-range variable outside the model's data.

    A variable is set by the condition at a point when it takes the same value for very different
    free variables (the formulation's guess, lower and upper bounds and an interior mix): the
    F-16's ``h`` and ``mach``, the Aerosonde's ``va``. Beyond their data range no trim can be
    valid, and what a solver reports there is an artefact of extrapolated data (above 50,000 ft the
    F-16's extrapolated engine deck gives less thrust at full throttle than at idle: "excess
    thrust at idle"). Returns point index -> the violations, e.g. ``h 5.5e+04 ft above model data
    range [0, 5e+04] ft``.
    """
    tf = model.trim
    if not model.validity or not len(c):
        return {}
    lo, hi = tf.lower.astype(float), tf.upper.astype(float)
    samples = (tf.guess.astype(float), lo, hi, 0.3 * lo + 0.7 * hi)
    bounds = np.array(list(model.validity.values()), dtype=float).reshape(-1, 2)

    def values(z: np.ndarray, cc: np.ndarray) -> np.ndarray:
        x, u = F.build(np.tile(z, (len(cc), 1)), cc)
        x, u = x.T.copy(), u.T.copy()
        y = F.outputs(x, u)[0].T
        return np.stack([x[:, model.states.index(n)] if n in model.states else y[:, model.outputs.index(n)]
                         for n in model.validity], axis=1)

    v0 = values(samples[0], c)
    # only a point whose first sample is outside a range can be reported: the other samples (is
    # the variable fixed by the condition?) are evaluated there only, row by row the same numbers
    with np.errstate(invalid="ignore"):
        outside = (v0 < bounds[:, 0]) | (v0 > bounds[:, 1])
    rows = np.flatnonzero(outside.any(axis=1))
    if not rows.size:
        return {}
    v = np.stack([v0[rows]] + [values(z, c[rows]) for z in samples[1:]])  # (sample, point, variable)
    with np.errstate(invalid="ignore"):
        fixed = np.isfinite(v).all(axis=0) & (np.ptp(v, axis=0) <= 1e-12 * np.maximum(1.0, np.abs(v[0])))
    out: dict[int, list[str]] = {}
    for j, (name, (vlo, vhi)) in enumerate(model.validity.items()):
        for q in np.flatnonzero(fixed[:, j] & outside[rows, j]):
            out.setdefault(int(rows[q]), []).append(_limit_reason(model, name, float(v[0, q, j]), vlo, vhi, "model data range"))
    return {k: "; ".join(parts) for k, parts in sorted(out.items())}


def _neighbours(shape: tuple[int, int], k: int) -> list[int]:
    i, j = divmod(k, shape[1])
    out = []
    for di, dj in ((0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1)):
        a, b = i + di, j + dj
        if 0 <= a < shape[0] and 0 <= b < shape[1]:
            out.append(a * shape[1] + b)
    return out


def _explain(model: Model, z: np.ndarray, res: float, lo: np.ndarray, hi: np.ndarray) -> str:
    """Why the best bounded least-squares point ``z`` (residual ``res``) is no trim: the inputs it
    holds at a limit (the real limits, never Newton's widened box), and the other free variables
    (alpha, beta) it holds at the trim formulation's bound."""
    at_limit = []
    for k, name in enumerate(model.trim.free):
        span = hi[k] - lo[k]
        if not min(abs(z[k] - lo[k]), abs(z[k] - hi[k])) < 1e-6 * span:
            continue
        # six_dof_trim's alpha and beta are in rad whatever the model calls its states
        val, unit = _fmt(model, name, z[k]) if name in model.units or name not in ("alpha", "beta") else \
            (f"{math.degrees(z[k]):.3g}", "deg")
        where = "limit" if name in model.inputs else "the trim formulation's bound"
        note = f"{name} {val}{' ' + unit if unit and unit != '1' else ''} at {where}"
        if name in model.inputs and is_throttle(name):
            note += ": insufficient thrust" if z[k] >= hi[k] - 1e-6 * span else ": excess thrust at idle"
        at_limit.append(note)
    if not np.isfinite(res):
        return "no trim found: the model is not finite at any start"
    if at_limit:
        return f"no trim: residual {res:.2g} with " + "; ".join(at_limit)
    return f"no trim: no solution within the limits (best residual {res:.2g})"


def _real_box(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """The formulation's bounds with the inputs' real limits."""
    tf = model.trim
    lo, hi = tf.lower.astype(float).copy(), tf.upper.astype(float).copy()
    for k, name in enumerate(tf.free):
        if name in model.inputs:
            lo[k], hi[k] = model.input_limits[name]
    return lo, hi


def _in_limits(model: Model, u: np.ndarray) -> np.ndarray:
    ok = np.ones(len(u), bool)
    for j, name in enumerate(model.inputs):
        lo, hi = model.input_limits[name]
        ok &= (u[:, j] >= lo) & (u[:, j] <= hi)
    return ok


def _in_range(model: Model, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    ok = np.ones(len(x), bool)
    for name, (lo, hi) in model.validity.items():
        v = x[:, model.states.index(name)] if name in model.states else y[:, model.outputs.index(name)]
        ok &= (v >= lo) & (v <= hi)
    return ok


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
    n = len(c)
    F = functions(model)
    lo, hi = _search_box(model)
    tol, iters = options.tolerance, options.max_iterations

    # Pass 1: every point from the model's default guess, all at once.
    z, res, ok = _newton(F, np.tile(tf.guess, (n, 1)), c, lo, hi, tol, iters)
    method = np.where(ok, "newton", "").astype(object)
    z_pass1 = z.copy()  # point-local: every row of pass 1 depends on its own point only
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
        zr, rr, okr = _newton(F, np.array(starts), c[rows], lo, hi, tol, iters)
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

    # Pass 3: explain (and possibly solve) what has no trim inside the limits, by a bounded
    # least-squares solve over the real limits from point-local starts only (the model's guess
    # and pass 1's end point), so that a reason never depends on how the grid was chunked.
    # A Newton trim beyond an input limit is quoted as such ("throttle 1.159 above limits") only
    # when pass 1 found it (point-local) and the model is inside its data range there; otherwise
    # its numbers are artefacts of the widened search box and the bounded solve explains instead.
    if progress:
        progress(n, n)
    x, u = F.build(z, c)
    x, u = x.T.copy(), u.T.copy()
    y = F.outputs(x, u)[0].T.copy()
    limits_ok, range_ok = _in_limits(model, u), _in_range(model, x, y)
    # continuation's trims depend on which neighbours a chunk holds: never quoted beyond limits
    explain = ~ok | (~limits_ok & (~range_ok | (method != "newton")))
    bounded_reason: dict[int, str] = {}
    if options.nlp_fallback and explain.any():
        e = np.flatnonzero(explain)
        blo, bhi = _real_box(model)
        starts = np.concatenate([np.tile(tf.guess, (e.size, 1)), z_pass1[e]])
        zb, rb = _bounded_lsq(F, starts, np.concatenate([c[e], c[e]]), blo, bhi, tol)
        second = rb[e.size:] < rb[: e.size]
        zb = np.where(second[:, None], zb[e.size:], zb[: e.size])
        rb = np.where(second, rb[e.size:], rb[: e.size])
        found = rb < tol
        if found.any():  # a trim inside the limits that Newton missed
            k = e[found]
            xb, ub = F.build(zb[found], c[k])
            xb, ub = xb.T.copy(), ub.T.copy()
            x[k], u[k], y[k] = xb, ub, F.outputs(xb, ub)[0].T
            z[k], res[k], ok[k] = zb[found], rb[found], True
            method[k] = "bounded"
        miss = np.flatnonzero(~found)
        if miss.size:  # where the best point leaves the model's data (alpha past the stall data)
            xm, um = F.build(zb[miss], c[e[miss]])
            xm, um = xm.T.copy(), um.T.copy()
            ym = F.outputs(xm, um)[0].T
            u_ok = np.tile([sum(model.input_limits[n]) / 2 for n in model.inputs], (miss.size, 1))
            outside = feasibility(model, xm, u_ok, ym)  # validity ranges only: the inputs are in limits
        for i, q in enumerate(miss):
            k = int(e[q])
            bounded_reason[k] = _explain(model, zb[q], float(rb[q]), blo, bhi)
            if outside[i] and np.isfinite(rb[q]):
                bounded_reason[k] += f"; best point outside the data: {outside[i]}"
            ok[k] = False
            if np.isfinite(rb[q]):
                res[k] = rb[q]
    reason = feasibility(model, x, u, y)
    for k in range(n):
        if k in bounded_reason:
            reason[k] = bounded_reason[k]
        elif not ok[k]:
            reason[k] = f"no trim: Newton did not converge (best residual {res[k]:.2g})"
    # a flight condition outside the model's data is the reason, whatever the solver found there
    for k, text in _condition_outside(model, F, c).items():
        reason[k] = text
    feasible = np.array([ok[k] and not reason[k] for k in range(n)], dtype=np.int8)
    bad = feasible == 0
    # the solver of a trim, where there is one: what continuation finds at a point without a
    # trim depends on which neighbours its chunk holds, and nothing of it is kept
    method[bad] = ""
    x[bad], u[bad], y[bad] = np.nan, np.nan, np.nan
    res = np.where(np.isfinite(res), res, np.nan)
    return TrimResult(x=x, u=u, y=y, feasible=feasible, reason=reason, residual=res, method=list(method))
