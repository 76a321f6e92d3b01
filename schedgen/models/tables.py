"""Piecewise-linear table lookup with linear extrapolation, for CasADi SX and for plain numbers.

Aerodynamic and engine data tables (e.g. Stevens, Lewis & Johnson, *Aircraft Control and
Simulation*, 3rd ed., Appendix A) are interpolated linearly between breakpoints and extrapolated
linearly from the first and last interval outside them (the book's Fortran clamps the cell index
and then extrapolates). Here that function is written without branches as a sum of ramps:

.. math::

    f(x) = v_0 + s_0 (x - x_0) + \\sum_{i=1}^{n-2} (s_i - s_{i-1}) \\max(0, x - x_i)

with :math:`s_i` the slope of interval :math:`i`. The ramps ``1, x - x_0, max(0, x - x_i)`` form a
basis of the piecewise-linear functions on the breakpoints, so a 2-D (bilinear, tensor-product)
table is ``B_row(r)^T C B_col(c)`` with a constant coefficient matrix ``C``. The expression is
AD-friendly (one ``fmax`` per interior breakpoint, shared between all tables on the same axis)
and evaluates on SX/MX/DM as well as on floats and numpy arrays (elementwise).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["Axis", "Table1D", "Table2D", "ramp_coefficients"]


def _is_casadi(x: Any) -> bool:
    return isinstance(x, (ca.SX, ca.MX, ca.DM))


def _relu(x: Any) -> Any:
    """``max(0, x)`` on casadi symbols/matrices or on numbers/numpy arrays."""
    if _is_casadi(x):
        return ca.fmax(0, x)
    return np.maximum(0.0, x)


def _check_breakpoints(breakpoints: Sequence[float], what: str) -> np.ndarray:
    bp = np.asarray(breakpoints, dtype=float)
    if bp.ndim != 1 or bp.size < 2:
        raise ValueError(f"{what}: need at least two breakpoints in a 1-D sequence, got shape {bp.shape}")
    if not np.all(np.isfinite(bp)) or np.any(np.diff(bp) <= 0):
        raise ValueError(f"{what}: breakpoints must be finite and strictly increasing, got {bp.tolist()}")
    return bp


def ramp_coefficients(breakpoints: Sequence[float]) -> np.ndarray:
    """Matrix mapping breakpoint values to ramp-basis coefficients.

    Parameters
    ----------
    breakpoints : sequence of float
        Strictly increasing ``x_0 < ... < x_{n-1}``.

    Returns
    -------
    numpy.ndarray
        ``R`` of shape ``(n, n)`` such that ``f(x) = sum_k (R @ v)_k * basis_k(x)`` with the basis
        ``1, x - x_0, max(0, x - x_1), ..., max(0, x - x_{n-2})`` (see :class:`Axis`).
    """
    bp = _check_breakpoints(breakpoints, "ramp_coefficients")
    n = bp.size
    h = np.diff(bp)
    # slope of interval i as a linear map of the values: s_i = (v_{i+1} - v_i) / h_i
    S = np.zeros((n - 1, n))
    S[np.arange(n - 1), np.arange(n - 1)] = -1.0 / h
    S[np.arange(n - 1), np.arange(1, n)] = 1.0 / h
    R = np.zeros((n, n))
    R[0, 0] = 1.0
    R[1] = S[0]
    for i in range(1, n - 1):
        R[i + 1] = S[i] - S[i - 1]
    return R


class Axis:
    """The breakpoints of one table variable and its ramp basis.

    Parameters
    ----------
    breakpoints : sequence of float
        Strictly increasing breakpoints.
    name : str, optional
        Variable name, for messages.

    Notes
    -----
    Evaluate the basis once per symbol with :meth:`basis` and pass it to every table on this
    axis: the ``fmax`` nodes are then shared in the expression graph.
    """

    def __init__(self, breakpoints: Sequence[float], name: str = "x") -> None:
        self.name = name
        self.breakpoints = _check_breakpoints(breakpoints, f"axis '{name}'")
        self.coefficients = ramp_coefficients(self.breakpoints)
        #: largest size of each basis term on [x_0, x_{n-1}]
        self.magnitudes = np.concatenate([[1.0], self.breakpoints[-1] - self.breakpoints[:-1]])

    def __len__(self) -> int:
        return self.breakpoints.size

    def basis(self, x: Any) -> list[Any]:
        """The ramp basis ``[1, x - x_0, max(0, x - x_1), ..., max(0, x - x_{n-2})]`` at ``x``."""
        bp = self.breakpoints
        return _Basis([1.0, x - bp[0], *(_relu(x - xi) for xi in bp[1:-1])])


class _Basis(list):
    """A ramp basis (a list), with its terms stacked into one column when they are SX symbols,
    so that a table contracts it in one CasADi call (:func:`_contract`)."""

    __slots__ = ("vector",)

    def __init__(self, terms: list[Any]) -> None:
        super().__init__(terms)
        self.vector = ca.vertcat(*terms) if any(isinstance(t, ca.SX) for t in terms) else None


def _sparse(c: np.ndarray) -> ca.DM:
    """``c`` (1-D: as one row) as a DM holding only its nonzero entries, so that ``mtimes`` makes
    exactly the products :func:`_dot` makes (which skips the exact zeros, -0.0 too)."""
    return ca.sparsify(ca.DM(np.atleast_2d(c)))


def _symbolic(*bases: Sequence[Any]) -> bool:
    return all(isinstance(b, _Basis) and b.vector is not None for b in bases)


def _dot(coefficients: Sequence[Any], basis: Sequence[Any]) -> Any:
    """``sum_k c_k b_k`` for a ramp basis (``basis[0]`` is the constant 1), skipping exact zeros.

    Skipping zeros keeps the SX graph small (e.g. the zero rows of the odd beta tables).
    """
    total: Any = 0.0
    for k, (c, b) in enumerate(zip(coefficients, basis, strict=True)):
        if isinstance(c, (float, np.floating)) and c == 0.0:
            continue
        total = total + (c if k == 0 else c * b)
    return total


def _drop_roundoff(c: np.ndarray, magnitude: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Zero the coefficients that are rounding noise of an exact zero (e.g. the slope change at a
    breakpoint where the data are collinear), so that no spurious kink or graph node remains.

    ``magnitude`` is the largest size of each basis term over the breakpoint range, so that the
    threshold (1e-13 of the largest table value) is independent of the axes' units.
    """
    c = np.array(c, dtype=float)
    c[np.abs(c) * magnitude <= 1e-13 * float(np.abs(values).max(initial=0.0))] = 0.0
    return c


class Table1D:
    """A 1-D piecewise-linear table with linear extrapolation.

    Parameters
    ----------
    axis : Axis or sequence of float
        Breakpoints.
    values : sequence of float
        ``values[i]`` belongs to breakpoint ``i``.

    Examples
    --------
    >>> t = Table1D([0.0, 1.0, 3.0], [0.0, 1.0, 2.0])
    >>> float(t(2.0)), float(t(4.0)), float(t(-1.0))
    (1.5, 2.5, -1.0)
    """

    def __init__(self, axis: Axis | Sequence[float], values: Sequence[float]) -> None:
        self.axis = axis if isinstance(axis, Axis) else Axis(axis)
        v = np.asarray(values, dtype=float)
        if v.shape != (len(self.axis),):
            raise ValueError(f"Table1D on axis '{self.axis.name}': {v.shape} values for {len(self.axis)} breakpoints")
        self.values = v
        self.coefficients = _drop_roundoff(self.axis.coefficients @ v, self.axis.magnitudes, v)
        self._row: ca.DM | None = None  # the coefficients as a sparse row, made on first symbolic use

    def __call__(self, x: Any, basis: Sequence[Any] | None = None) -> Any:
        """Value at ``x`` (or at the point whose :meth:`Axis.basis` is ``basis``)."""
        basis = self.axis.basis(x) if basis is None else basis
        if _symbolic(basis) and self.coefficients[1:].any():
            # one sparse product: the same SX graph as _dot (same products, summed in the same
            # order; tests/models compare the serialized functions) at ~1/20 of its Python calls
            if self._row is None:
                self._row = _sparse(self.coefficients)
            return ca.mtimes(self._row, basis.vector)
        return _dot(self.coefficients, basis)


class Table2D:
    """A 2-D table, bilinear in each cell, linearly extrapolated in both variables.

    Parameters
    ----------
    rows, cols : Axis or sequence of float
        Breakpoints of the row and the column variable.
    values : array_like
        ``values[i][j]`` belongs to ``(rows[i], cols[j])``.
    """

    def __init__(self, rows: Axis | Sequence[float], cols: Axis | Sequence[float], values: Any) -> None:
        self.rows = rows if isinstance(rows, Axis) else Axis(rows, "row")
        self.cols = cols if isinstance(cols, Axis) else Axis(cols, "col")
        v = np.asarray(values, dtype=float)
        if v.shape != (len(self.rows), len(self.cols)):
            raise ValueError(
                f"Table2D on axes ('{self.rows.name}', '{self.cols.name}'): values of shape {v.shape}, "
                f"expected ({len(self.rows)}, {len(self.cols)})"
            )
        self.values = v
        # tensor product: f(r, c) = B_r(r)^T (R_r V R_c^T) B_c(c)
        self.coefficients = _drop_roundoff(
            self.rows.coefficients @ v @ self.cols.coefficients.T, np.outer(self.rows.magnitudes, self.cols.magnitudes), v
        )
        self._rows: tuple[list[int], ca.DM] | None = None  # nonzero rows, and those rows sparse (symbolic use)

    def __call__(
        self,
        row: Any,
        col: Any,
        row_basis: Sequence[Any] | None = None,
        col_basis: Sequence[Any] | None = None,
    ) -> Any:
        """Value at ``(row, col)``; precomputed bases may be passed to share them between tables."""
        br = self.rows.basis(row) if row_basis is None else row_basis
        bc = self.cols.basis(col) if col_basis is None else col_basis
        if _symbolic(br, bc) and (self.coefficients[1:].any() or self.coefficients[0, 1:].any()):
            # the two contractions below as one sparse product and one dot over the nonzero rows:
            # the same SX graph (see Table1D.__call__)
            if self._rows is None:
                rows = np.flatnonzero(self.coefficients.any(axis=1))
                self._rows = (rows.tolist(), _sparse(self.coefficients[rows]))
            rows, inner = self._rows
            return ca.dot(ca.mtimes(inner, bc.vector), br.vector if len(rows) == len(br) else br.vector[rows])
        # contract the column basis per row, then the row basis
        inner = [_dot(c_row, bc) for c_row in self.coefficients]
        return _dot(inner, br)
