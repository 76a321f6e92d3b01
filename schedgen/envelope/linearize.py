"""Exact linearization of a model at many trim points (CasADi algorithmic differentiation).

``A = df/dx``, ``B = df/du``, ``C = dh/dx``, ``D = dh/du`` are one CasADi function mapped over the
points, so the Jacobians are exact to round-off and cost one vectorized call.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from schedgen.models import Model

__all__ = ["LinearModels", "jacobian_function", "linearize"]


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
    from schedgen.envelope.compiled import compiled
    from schedgen.envelope.trim import _Batched

    hit = _CACHE.get(id(model))
    if hit is None or hit[0] is not model:
        if len(_CACHE) > 64:
            _CACHE.clear()
        hit = _CACHE[id(model)] = (model, _Batched(compiled(jacobian_function(model))))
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
