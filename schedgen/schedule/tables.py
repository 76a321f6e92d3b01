"""Interpolation tables over the grid: axes, per-axis stencils (linear, nearest, cubic Hermite) and
hole filling (every hole holds a copy of its nearest designed node, so zero weights never meet NaN).

The schemes are described in :mod:`schedgen.schedule.lookup`.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence

import numpy as np

from schedgen.errors import LookupError_

__all__ = ["NODE_SNAP", "Axis", "hermite_tables", "stencil_scalar", "stencil_vector", "nearest_source", "node_table"]

#: A query within this fraction of its cell of a node is at the node (weights exactly 0 and 1):
#: an aircraft trimmed at a node reads its airspeed back with rounding (the Aerosonde's
#: ``sqrt(u^2 + v^2 + w^2)`` is 3.6e-15 m/s off), and a 1e-16 weight on a neighbour that is a
#: hole must not count as touching it. The values change by at most this fraction of a cell's
#: difference. The C header snaps the same way.
NODE_SNAP: float = 1e-12


class Axis:
    """One grid axis with the per-axis constants every scheme needs, precomputed once."""

    def __init__(self, name: str, values: np.ndarray, unit: str) -> None:
        self.name, self.unit = name, unit
        self.v = np.ascontiguousarray(values, dtype=float)
        self.n = len(self.v)
        self.list = self.v.tolist()  # bisect on a list is the fastest scalar search
        self.lo, self.hi = self.list[0], self.list[-1]
        self.h = np.diff(self.v)
        self.hlist = self.h.tolist()
        self.cubic = hermite_tables(self.v) if self.n >= 3 else None

    def range_text(self) -> str:
        return f"[{self.lo:g}, {self.hi:g}] {self.unit}".rstrip()


def hermite_tables(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per interval: stencil start and ``(4, S)`` matrix mapping ``(1, t, t^2, t^3)`` to node weights.

    The value on interval ``i`` is ``h00 f_i + h10 h m_i + h01 f_{i+1} + h11 h m_{i+1}`` with the
    slope ``m_j`` of the parabola through ``j`` and its neighbours (one-sided at the ends).
    """
    n = len(v)
    S = min(4, n)

    def slope(j: int) -> dict[int, float]:
        # derivative at v[j] of the parabola through three consecutive nodes containing j
        a = min(max(j - 1, 0), n - 3)
        x0, x1, x2 = v[a], v[a + 1], v[a + 2]
        x = v[j]
        # Lagrange basis derivatives at x
        return {
            a: ((x - x1) + (x - x2)) / ((x0 - x1) * (x0 - x2)),
            a + 1: ((x - x0) + (x - x2)) / ((x1 - x0) * (x1 - x2)),
            a + 2: ((x - x0) + (x - x1)) / ((x2 - x0) * (x2 - x1)),
        }

    starts = np.zeros(n - 1, dtype=np.intp)
    mats = np.zeros((n - 1, 4, S))
    # Hermite basis polynomials, coefficients of (1, t, t^2, t^3)
    h00, h10, h01, h11 = (1.0, 0.0, -3.0, 2.0), (0.0, 1.0, -2.0, 1.0), (0.0, 0.0, 3.0, -2.0), (0.0, 0.0, -1.0, 1.0)
    for i in range(n - 1):
        s = min(max(i - 1, 0), n - S)
        starts[i] = s
        h = v[i + 1] - v[i]
        contrib: dict[int, np.ndarray] = {}

        def add(node: int, poly: Sequence[float], scale: float) -> None:
            contrib.setdefault(node, np.zeros(4))
            contrib[node] += scale * np.asarray(poly)

        add(i, h00, 1.0)
        add(i + 1, h01, 1.0)
        for node, c in slope(i).items():
            add(node, h10, h * c)
        for node, c in slope(i + 1).items():
            add(node, h11, h * c)
        for node, c in contrib.items():
            mats[i, :, node - s] = c
    return starts, mats



def stencil_scalar(ax: Axis, q: float, method: str, extrapolate: str) -> tuple[int, list[float], bool]:
    """Start index, weights and the outside flag of one scalar query on one axis (pure Python)."""
    if not math.isfinite(q):
        raise LookupError_(f"lookup: {ax.name} = {q} is not a finite number")
    outside = q < ax.lo or q > ax.hi
    if outside:
        if extrapolate == "error":
            raise LookupError_(f"lookup: {ax.name} = {q:g} is outside the grid range {ax.range_text()}")
        q = ax.lo if q < ax.lo else ax.hi
    n = ax.n
    if n == 1:
        return 0, [1.0], outside
    i = bisect.bisect_right(ax.list, q) - 1
    if i > n - 2:
        i = n - 2
    t = (q - ax.list[i]) / ax.hlist[i]
    t = 0.0 if t < NODE_SNAP else 1.0 if t > 1.0 - NODE_SNAP else t
    if method == "linear":
        return i, [1.0 - t, t], outside
    if method == "nearest":
        return (i if t <= 0.5 else i + 1), [1.0], outside
    if ax.cubic is None:  # two nodes: the cubic scheme is linear
        return i, [1.0 - t, t], outside
    if t == 0.0 or t == 1.0:  # exactly on a node: exact weights (no round-off in sum of coefficients)
        return i + int(t), [1.0], outside
    starts, mats = ax.cubic
    t2 = t * t
    w = mats[i].T @ (1.0, t, t2, t2 * t)
    return int(starts[i]), w.tolist(), outside


def stencil_vector(ax: Axis, q: np.ndarray, method: str, extrapolate: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start index (M,), weights (M, S) and the outside flag (M,) of one axis."""
    if not np.isfinite(q).all():
        bad = q[~np.isfinite(q)][0]
        raise LookupError_(f"lookup: {ax.name} = {bad} is not a finite number")
    outside = (q < ax.lo) | (q > ax.hi)
    if outside.any():
        if extrapolate == "error":
            v = q[outside][0]
            raise LookupError_(f"lookup: {ax.name} = {v:g} is outside the grid range {ax.range_text()}"
                               + (f" ({int(outside.sum())} queries outside)" if outside.sum() > 1 else ""))
        q = np.clip(q, ax.lo, ax.hi)
    M = q.shape[0]
    if ax.n == 1:
        return np.zeros(M, np.intp), np.ones((M, 1)), outside
    i = np.searchsorted(ax.v, q, side="right") - 1
    np.minimum(i, ax.n - 2, out=i)
    t = (q - ax.v[i]) / ax.h[i]  # division, not * 1/h: t is exactly 1 at the last node
    t[t < NODE_SNAP] = 0.0
    t[t > 1.0 - NODE_SNAP] = 1.0
    if method == "nearest":
        return i + (t > 0.5), np.ones((M, 1)), outside
    if method == "linear" or ax.cubic is None:
        w = np.empty((M, 2))
        np.subtract(1.0, t, out=w[:, 0])
        w[:, 1] = t
        return i, w, outside
    starts, mats = ax.cubic
    tp = np.stack([np.ones_like(t), t, t * t, t * t * t], axis=1)
    w = np.einsum("mk,mks->ms", tp, mats[i])
    s = starts[i]
    # exactly on a node: exact unit weights (the coefficient sums need not round to 0 and 1)
    on = (t == 0.0) | (t == 1.0)
    if on.any():
        node = i[on] + (t[on] == 1.0)
        w[on] = 0.0
        w[on, node - s[on]] = 1.0
    return s, w, outside


#: (hole, designed node) pairs up to which :func:`nearest_source` measures every pair.
BRUTE_PAIRS = 4_000_000


def nearest_source(designed: np.ndarray) -> np.ndarray:
    """Flat index of the nearest designed node of every node (grid-index Euclidean distance).

    Ties go to the lowest C-order index. Squared distances are integers, so they are compared
    exactly. Up to :data:`BRUTE_PAIRS` (hole, designed node) pairs every pair is measured (in
    blocks; ~10 ms at the limit, and no scipy import, which costs a lookup's start ~0.4 s);
    beyond, a k-d tree over the designed nodes answers every hole at once (O(N log N), not
    O(holes x designed)), and where all ``k`` returned candidates are equally near (ties may go
    on beyond them) every node at that distance is collected and the lowest index taken.
    """
    shape = designed.shape
    flat = np.asarray(designed).ravel() != 0
    good = np.flatnonzero(flat)
    holes = np.flatnonzero(~flat)
    src = np.arange(flat.size)
    if good.size == 0:
        return np.full(shape, -1, dtype=np.intp)
    if holes.size == 0:
        return src.reshape(shape)
    coords = np.indices(shape).reshape(len(shape), -1).T  # (N, D) integer grid indices
    if holes.size * good.size <= BRUTE_PAIRS:
        gc = coords[good]
        step = max(1, (1 << 20) // good.size)  # about a million pairs per block
        for a in range(0, holes.size, step):
            hs = holes[a : a + step]
            d2 = ((coords[hs][:, None, :] - gc[None, :, :]) ** 2).sum(axis=2)
            src[hs] = good[np.argmin(d2, axis=1)]  # the first minimum: the lowest index (good is sorted)
        return src.reshape(shape)
    from scipy.spatial import cKDTree  # only for many holes on a large grid

    tree = cKDTree(coords[good].astype(float))
    k = min(good.size, 8)
    hc = coords[holes]
    _, j = tree.query(hc.astype(float), k=k)
    j = j.reshape(holes.size, k)
    cand = good[j]
    d2 = ((coords[cand] - hc[:, None, :]) ** 2).sum(axis=2)
    best = d2.min(axis=1)
    out = np.where(d2 == best[:, None], cand, np.iinfo(np.intp).max).min(axis=1)
    for q in np.flatnonzero((d2 == best[:, None]).all(axis=1) & (k < good.size)):
        ids = good[np.asarray(tree.query_ball_point(hc[q].astype(float), math.sqrt(best[q]) * (1 + 1e-9)), dtype=np.intp)]
        dq = ((coords[ids] - hc[q]) ** 2).sum(axis=1)
        out[q] = ids[dq == dq.min()].min()
    src[holes] = out
    return src.reshape(shape)


def node_table(fields: Mapping[str, np.ndarray], designed: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, tuple[int, ...]],
                                                                                 dict[str, tuple[int, int]], np.ndarray, np.ndarray]:
    """Pack grid-shaped per-node ``fields`` into one ``(nodes, width)`` table for the lookups.

    Each field's values at a node are one column range of the table (its ``offsets``); every
    node's row is taken from its nearest designed node (:func:`nearest_source`: holes serve their
    neighbour's values). Returns the fields as given (``raw``), their per-node ``shapes``, the
    ``offsets``, the ``table`` and the ``source`` index (all zeros and -1 when nothing is designed:
    every lookup raises before reading it).
    """
    grid = designed.shape
    n_nodes = int(np.prod(grid))
    raw, shapes, offsets, cols, at = {}, {}, {}, [], 0
    for k, a in fields.items():
        raw[k], shapes[k] = a, a.shape[len(grid):]
        width = int(np.prod(shapes[k], dtype=np.int64))
        offsets[k] = (at, at + width)
        cols.append(a.reshape(n_nodes, width))
        at += width
    table = np.concatenate(cols, axis=1)
    source = nearest_source(designed)
    flat_src = source.ravel()
    table = np.ascontiguousarray(table[flat_src]) if (flat_src >= 0).all() else np.zeros_like(table)
    return raw, shapes, offsets, table, source
