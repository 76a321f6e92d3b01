"""Exact linearization of a model at many trim points (CasADi algorithmic differentiation).

``A = df/dx``, ``B = df/du``, ``C = dh/dx``, ``D = dh/du`` are one CasADi function mapped over the
points, so the Jacobians are exact to round-off and cost one vectorized call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from schedgen.limits import MAX_TABLE_VALUE
from schedgen.models import Model

__all__ = ["LinearModels", "jacobian_function", "linearize", "drop_non_finite"]


@dataclass(frozen=True)
class LinearModels:
    """Linear models ``dx = A dx + B du``, ``dy = C dx + D du`` about N operating points.

    Parameters
    ----------
    A : numpy.ndarray
        ``(N, nx, nx)`` state Jacobian ``df/dx``.
    B : numpy.ndarray
        ``(N, nx, nu)`` input Jacobian ``df/du``.
    C : numpy.ndarray
        ``(N, ny, nx)`` output Jacobian ``dh/dx``.
    D : numpy.ndarray
        ``(N, ny, nu)`` output feedthrough ``dh/du``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def jacobian_function(model: Model) -> ca.Function:
    """``(x, u) -> (A, B, C, D)`` by algorithmic differentiation of the model.

    Parameters
    ----------
    model : schedgen.models.Model
        The model whose dynamics and outputs are differentiated.

    Returns
    -------
    casadi.Function
        Exact Jacobians (30.3–30.8) at one point; map it over points for a batch.
    """
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    f = model.dynamics(x, u)
    h = model.output_function(x, u)
    return ca.Function(
        "linearization",
        [x, u],
        [ca.jacobian(f, x), ca.jacobian(f, u), ca.jacobian(h, x), ca.jacobian(h, u)],
        ["x", "u"],
        ["A", "B", "C", "D"],
    )


_CACHE: dict[int, tuple[Model, object]] = {}


def _jacobians(model: Model):  # type: ignore[no-untyped-def]
    """The model's batched :func:`jacobian_function`, built once per model (not per chunk)."""
    from schedgen.envelope.compiled import cached, model_digest, code_of
    from schedgen.envelope.trim import _Batched

    hit = _CACHE.get(id(model))
    if hit is None or hit[0] is not model:
        if len(_CACHE) > 64:
            _CACHE.clear()
        fn = cached("linearization", [code_of(jacobian_function), model_digest(model)], lambda: jacobian_function(model))
        hit = _CACHE[id(model)] = (model, _Batched(fn))
    return hit[1]


def linearize(model: Model, x: np.ndarray, u: np.ndarray) -> LinearModels:
    """Linearize ``model`` at each row of ``x`` (N, nx) and ``u`` (N, nu).

    Rows containing NaN (infeasible points) give NaN matrices.

    Parameters
    ----------
    model : schedgen.models.Model
        The nonlinear model.
    x : numpy.ndarray
        ``(N, nx)`` states of the operating points (trims).
    u : numpy.ndarray
        ``(N, nu)`` inputs of the operating points.

    Returns
    -------
    LinearModels
    """
    x = np.atleast_2d(np.asarray(x, float))
    u = np.atleast_2d(np.asarray(u, float))
    n = len(x)
    nx, nu, ny = model.nx, model.nu, model.ny
    out = LinearModels(
        A=np.full((n, nx, nx), np.nan), B=np.full((n, nx, nu), np.nan),
        C=np.full((n, ny, nx), np.nan), D=np.full((n, ny, nu), np.nan),
    )
    good = np.flatnonzero(np.isfinite(x).all(axis=1) & np.isfinite(u).all(axis=1))
    if good.size == 0:
        return out
    results = _jacobians(model)(x[good], u[good])
    for target, value, rows in zip((out.A, out.B, out.C, out.D), results, (nx, nx, ny, ny)):
        cols = target.shape[2]
        # map() concatenates the per-point matrices horizontally: (rows, N * cols).
        target[good] = np.asarray(value).reshape(rows, good.size, cols).transpose(1, 0, 2)
    return out


def drop_non_finite(res: Any, lin: LinearModels, model: Model) -> tuple[Any, LinearModels]:
    """Mark infeasible the trims whose outputs or linear model are not finite, or whose trim values
    exceed :data:`~schedgen.limits.MAX_TABLE_VALUE` (no schedule may hold them).

    A model whose dynamics or outputs give NaN/inf away from the trim residuals (a state
    derivative or an output the trim does not constrain) trims "successfully"; its linear model
    would then reach the design stage (a misleading rank-condition failure) and the schedule
    file, which every reader refuses. Such points get ``feasible = 0`` and a reason naming the
    first non-finite row.

    Parameters
    ----------
    res : schedgen.envelope.trim.TrimResult
    lin : LinearModels
        Of ``res`` (same points).
    model : schedgen.models.Model

    Returns
    -------
    (TrimResult, LinearModels)
        Copies with those points' values set to NaN.
    """
    import dataclasses

    ok = np.asarray(res.feasible) == 1
    rows = {"A": (lin.A, model.states, "d{}/dt"), "B": (lin.B, model.states, "d{}/dt"),
            "C": (lin.C, model.outputs, "{}"), "D": (lin.D, model.outputs, "{}")}
    bad_rows = {k: ~np.isfinite(m).all(axis=2) for k, (m, _, _) in rows.items()}  # (N, rows)
    y_bad = ~np.isfinite(np.asarray(res.y, float))
    # a trim value no schedule may hold (schedgen.limits.MAX_TABLE_VALUE: readers refuse the file)
    values = {"state": np.asarray(res.x, float), "input": np.asarray(res.u, float), "output": np.asarray(res.y, float)}
    huge = {k: np.abs(np.where(np.isfinite(a), a, 0.0)) > MAX_TABLE_VALUE for k, a in values.items()}
    bad = ok & (np.any([b.any(axis=1) for b in bad_rows.values()], axis=0) | y_bad.any(axis=1)
                | np.any([h.any(axis=1) for h in huge.values()], axis=0))
    if not bad.any():
        return res, lin
    reason, feasible = list(res.reason), np.array(res.feasible, copy=True)
    x, u, y = (np.array(a, dtype=float, copy=True) for a in (res.x, res.u, res.y))
    A, B, C, D = (np.array(a, copy=True) for a in (lin.A, lin.B, lin.C, lin.D))
    names = {"state": model.states, "input": model.inputs, "output": model.outputs}
    for i in np.flatnonzero(bad):
        kind = next((k for k, h in huge.items() if h[i].any()), None)
        if kind is not None:
            j = int(np.argmax(huge[kind][i]))
            value = float(values[kind][i, j])
            reason[i] = (f"trim value out of range: {kind} {names[kind][j]} = {value:.3g}, beyond the {MAX_TABLE_VALUE:g} "
                         "a schedule holds; check the grid and the model's units")
            feasible[i] = 0
            x[i] = u[i] = y[i] = np.nan
            A[i] = B[i] = C[i] = D[i] = np.nan
            continue
        if y_bad[i].any():
            what = f"output {model.outputs[int(np.argmax(y_bad[i]))]} at the trim"
        else:
            k = next(k for k in "ABCD" if bad_rows[k][i].any())
            _, names, fmt = rows[k]
            what = f"the linear model ({k} row {fmt.format(names[int(np.argmax(bad_rows[k][i]))])})"
        reason[i] = f"model not finite: {what} is NaN or inf; check the model's dynamics and outputs"
        feasible[i] = 0
        x[i] = u[i] = y[i] = np.nan
        A[i] = B[i] = C[i] = D[i] = np.nan
    return (dataclasses.replace(res, x=x, u=u, y=y, feasible=feasible, reason=reason),
            LinearModels(A=A, B=B, C=C, D=D))
