"""Gain lookup from a finished schedule: the run-time side of a schedgen HDF5 file.

::

    from schedgen.lookup import open_schedule
    sched = open_schedule("f16.h5")
    g = sched.lookup("lateral", altitude=10000.0, airspeed=500.0)
    g.K_I, g.K_Px, g.K_Pxref, g.x_trim, g.u_trim          # numpy arrays
    g = sched.lookup("lateral", altitude=alts, airspeed=speeds)   # arrays in -> leading dims out

Everything a lookup needs is read into memory once, at :func:`open_schedule`; a lookup is then
pure numpy (vectorized) or pure Python plus one small numpy dot (scalar).

Interpolation schemes
---------------------
Each scheme is separable: per axis a query becomes a start index and ``S`` weights on the
nodes ``start .. start + S - 1``; the N-D value is the tensor-product sum over the ``prod S``
stencil nodes. A stencil node whose weight is exactly zero is *not used* (a query on a grid node
or grid edge uses only the nodes it lies on).

``"linear"`` (default)
    Multilinear, ``S = 2``: what :class:`scipy.interpolate.RegularGridInterpolator` computes.
``"nearest"``
    ``S = 1``, the node nearest in the axis units; an exact midpoint goes to the lower node (as
    scipy's ``method="nearest"`` does).
``"cubic"``
    Tensor-product cubic Hermite, ``S = 4`` (3 at the ends of an axis, 2 on a two-point axis): on
    each interval the cubic matching the node values and node slopes, the slope at a node being the
    derivative of the parabola through it and its two neighbours (one-sided parabola at the ends of
    the axis). It is C1, local, linear in the data, exact at the nodes, and reproduces polynomials
    of degree <= 2 in each axis exactly (so the error is O(h^3)); it does **not** reproduce cubics
    and is not monotonicity-preserving (it may overshoot between nodes, as any cubic does).

At a grid node every scheme returns the stored values bit for bit.

Holes
-----
A hole is a node without a design (``/design/<loop>/designed == 0``: trim infeasible, design
impossible). Its stored gains are NaN and are never read: internally every hole holds a copy of
the values of its nearest designed node (Euclidean distance in grid-index space, each axis step
counting 1; ties go to the lowest C-order index) so that zero weights never meet NaN.

``holes="error"`` (default)
    A query whose used stencil contains a hole raises :class:`~schedgen.errors.LookupError_`
    naming the hole's axis values and why it is a hole.
``holes="nearest"``
    The hole's copy is used. The result says so: ``Gains.filled`` is True for each query that used
    a filled node, ``Gains.filled_nodes`` lists the filled nodes used (with the node each was filled
    from and the reason), and a :class:`HoleFilledWarning` is issued. Exactly what the C header of
    :mod:`schedgen.export_c` computes.
"""

from __future__ import annotations

import bisect
import itertools
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from schedgen.errors import LookupError_, ScheduleFileError
from schedgen.schedule import FORMAT, decode_strings

__all__ = [
    "FIELDS",
    "GAIN_FIELDS",
    "METHODS",
    "HOLE_MODES",
    "EXTRAPOLATE_MODES",
    "HoleFilledWarning",
    "FilledNode",
    "Gains",
    "ScheduleLoop",
    "Schedule",
    "open_schedule",
]

#: Every interpolated quantity of a loop, in table order.
FIELDS: tuple[str, ...] = ("K_I", "K_Px", "K_Pxref", "A_ref", "B_ref", "C_ref", "D_ref", "x_trim", "u_trim", "y_trim")
#: The feedback and feedforward gains.
GAIN_FIELDS: tuple[str, ...] = ("K_I", "K_Px", "K_Pxref")
METHODS: tuple[str, ...] = ("linear", "nearest", "cubic")
HOLE_MODES: tuple[str, ...] = ("error", "nearest")
EXTRAPOLATE_MODES: tuple[str, ...] = ("clamp", "error")

# (row label set, column label set) of each field; None: a vector
_DIMS: dict[str, tuple[str, str | None]] = {
    "K_I": ("input", "output"), "K_Px": ("input", "state"), "K_Pxref": ("input", "ref_state"),
    "A_ref": ("ref_state", "ref_state"), "B_ref": ("ref_state", "command"), "C_ref": ("output", "ref_state"),
    "D_ref": ("output", "command"), "x_trim": ("state", None), "u_trim": ("input", None), "y_trim": ("output", None),
}


class HoleFilledWarning(UserWarning):
    """A lookup with ``holes="nearest"`` used a node filled from its nearest designed node."""


@dataclass(frozen=True)
class FilledNode:
    """A hole used by a lookup and the designed node its values were copied from.

    Attributes
    ----------
    node : dict of str to float
        Axis values of the hole.
    source : dict of str to float
        Axis values of the designed node whose values it holds.
    reason : str
        Why the node is a hole.
    """

    node: dict[str, float]
    source: dict[str, float]
    reason: str

    def __str__(self) -> str:
        return f"{_fmt_point(self.node)} (filled from {_fmt_point(self.source)}; hole because: {self.reason})"


def _fmt_point(point: dict[str, float]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in point.items())


class Gains:
    """Interpolated design quantities of one loop at one or many query points.

    Arrays have the broadcast shape of the query arrays as leading dimensions (none for scalar
    queries), then the field's own shape. The control law they belong to is :attr:`control_law`.
    The arrays are views into one block computed by the lookup (sliced on access, so a scalar
    lookup costs only what it computes).

    Attributes
    ----------
    loop : str
    K_I : numpy.ndarray
        ``(..., m, p)`` integral gain, rows :attr:`inputs`, columns :attr:`outputs`.
    K_Px : numpy.ndarray
        ``(..., m, n)`` state gain, columns :attr:`states`.
    K_Pxref : numpy.ndarray
        ``(..., m, n_ref)`` reference-state gain, columns :attr:`ref_states`.
    A_ref, B_ref, C_ref, D_ref : numpy.ndarray
        Reference model ``(..., n_ref, n_ref)``, ``(..., n_ref, p)``, ``(..., p, n_ref)``, ``(..., p, p)``.
    x_trim, u_trim, y_trim : numpy.ndarray
        ``(..., n)``, ``(..., m)``, ``(..., p)`` trim values of the loop states, inputs and outputs.
        Fields not requested with ``fields=`` are empty arrays.
    point : dict of str to numpy.ndarray or float
        The query, per axis, as given (before clamping).
    outside : numpy.ndarray or bool
        True where the query was outside the grid and was clamped onto it.
    filled : numpy.ndarray or bool
        True where a filled hole was used (only possible with ``holes="nearest"``).
    filled_nodes : list of FilledNode
        The filled holes used by any query of this call.
    method : str
    states, inputs, outputs, ref_states, commands : tuple of str
        Labels of ``x_p``, ``u``, ``y_p``, ``x_ref`` and the commands ``r``.
    units : dict of str to str
        Unit of every label above.
    control_law : str
    """

    __slots__ = ("_loop", "_data", "_layout", "_lead", "point", "outside", "filled", "filled_nodes", "method")

    def __init__(self, loop: ScheduleLoop, data: np.ndarray, layout: list[tuple[str, int, int]], lead: tuple[int, ...],
                 point: dict[str, Any], outside: Any, filled: Any, filled_nodes: list[FilledNode], method: str) -> None:
        self._loop, self._data, self._layout, self._lead = loop, data, layout, lead
        self.point, self.outside, self.filled, self.filled_nodes, self.method = point, outside, filled, filled_nodes, method

    def get(self, name: str) -> np.ndarray:
        """Field ``name`` of :data:`FIELDS` (also available as an attribute)."""
        shape = self._loop.shapes[name]
        for key, a, b in self._layout:
            if key == name:
                return self._data[..., a:b].reshape(*self._lead, *shape)
        if name not in FIELDS:
            raise KeyError(name)
        return np.empty((*self._lead, *(0 for _ in shape)))

    K_I = property(lambda self: self.get("K_I"), doc="Integral gain ``(..., m, p)``.")
    K_Px = property(lambda self: self.get("K_Px"), doc="State gain ``(..., m, n)``.")
    K_Pxref = property(lambda self: self.get("K_Pxref"), doc="Reference-state gain ``(..., m, n_ref)``.")
    A_ref = property(lambda self: self.get("A_ref"), doc="Reference model A ``(..., n_ref, n_ref)``.")
    B_ref = property(lambda self: self.get("B_ref"), doc="Reference model B ``(..., n_ref, p)``.")
    C_ref = property(lambda self: self.get("C_ref"), doc="Reference model C ``(..., p, n_ref)``.")
    D_ref = property(lambda self: self.get("D_ref"), doc="Reference model D ``(..., p, p)``.")
    x_trim = property(lambda self: self.get("x_trim"), doc="Trim loop states ``(..., n)``.")
    u_trim = property(lambda self: self.get("u_trim"), doc="Trim loop inputs ``(..., m)``.")
    y_trim = property(lambda self: self.get("y_trim"), doc="Trim regulated outputs ``(..., p)``.")
    loop = property(lambda self: self._loop.name, doc="Loop name.")
    states = property(lambda self: self._loop.states, doc="Loop state labels.")
    inputs = property(lambda self: self._loop.inputs, doc="Loop input labels.")
    outputs = property(lambda self: self._loop.outputs, doc="Regulated output labels.")
    ref_states = property(lambda self: self._loop.ref_states, doc="Reference-model state labels.")
    commands = property(lambda self: self._loop.commands, doc="Command labels.")
    units = property(lambda self: self._loop.units, doc="Unit of every label.")
    control_law = property(lambda self: self._loop.control_law, doc="The control law the gains belong to.")

    def labels(self, name: str) -> tuple[list[str], list[str]]:
        """Row and column labels of field ``name`` (each ``"label [unit]"``; no columns for vectors)."""
        return self._loop.labels(name)

    @staticmethod
    def field_unit(name: str) -> str:
        """The unit of field ``name`` as text (``"input unit / state unit"`` for ``K_Px``)."""
        return _field_unit(name)

    def as_dict(self) -> dict[str, np.ndarray]:
        """Every field by name."""
        return {name: self.get(name) for name in FIELDS}

    def __repr__(self) -> str:
        where = _fmt_point(self.point) if not self._lead else f"{self._lead} queries"
        return f"Gains(loop={self.loop!r}, {where}, method={self.method!r}, filled={self.filled_nodes != []})"


def _field_unit(name: str) -> str:
    return {
        "K_I": "input unit / (output unit * s)", "K_Px": "input unit / state unit",
        "K_Pxref": "input unit / reference-state unit", "A_ref": "1/s", "B_ref": "mixed", "C_ref": "mixed",
        "D_ref": "1", "x_trim": "state units", "u_trim": "input units", "y_trim": "output units",
    }[name]


def _field_labels(name, states, inputs, outputs, ref_states, commands, units) -> tuple[list[str], list[str]]:  # type: ignore[no-untyped-def]
    sets = {"input": inputs, "output": outputs, "state": states, "ref_state": ref_states, "command": commands}
    rows, cols = _DIMS[name]

    def lab(names: Sequence[str]) -> list[str]:
        return [f"{n} [{units.get(n, '') or '1'}]" for n in names]

    return lab(sets[rows]), (lab(sets[cols]) if cols else [])


# ------------------------------------------------------------------------------------------ axes


class _Axis:
    """One grid axis with the per-axis constants every scheme needs, precomputed once."""

    def __init__(self, name: str, values: np.ndarray, unit: str) -> None:
        self.name, self.unit = name, unit
        self.v = np.ascontiguousarray(values, dtype=float)
        self.n = len(self.v)
        self.list = self.v.tolist()  # bisect on a list is the fastest scalar search
        self.lo, self.hi = self.list[0], self.list[-1]
        self.h = np.diff(self.v)
        self.hlist = self.h.tolist()
        self.cubic = _hermite_tables(self.v) if self.n >= 3 else None

    def range_text(self) -> str:
        return f"[{self.lo:g}, {self.hi:g}] {self.unit}".rstrip()


def _hermite_tables(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


# ------------------------------------------------------------------------------------------ loops


@dataclass(eq=False)
class ScheduleLoop:
    """One loop of a schedule, in memory.

    Attributes
    ----------
    name : str
    states, inputs, outputs, ref_states, commands : tuple of str
    units : dict of str to str
    control_law : str
    designed : numpy.ndarray
        Grid-shaped bool.
    reason : numpy.ndarray
        Grid-shaped object array: ``''`` where designed, else why it is a hole (for ``trim
        infeasible`` the trim stage's reason is appended).
    shapes : dict of str to tuple
        Per-node shape of every field of :data:`FIELDS`.
    source : numpy.ndarray
        Grid-shaped flat index of the node each node's table row comes from (itself where designed,
        the nearest designed node for a hole; -1 everywhere if nothing is designed).
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    ref_states: tuple[str, ...]
    commands: tuple[str, ...]
    units: dict[str, str]
    control_law: str
    designed: np.ndarray
    reason: np.ndarray
    shapes: dict[str, tuple[int, ...]]
    source: np.ndarray
    _raw: dict[str, np.ndarray] = field(repr=False)
    _table: np.ndarray = field(repr=False)  # (n_nodes, F), holes filled
    _offsets: dict[str, tuple[int, int]] = field(repr=False)
    _sub: dict[tuple[str, ...], tuple[np.ndarray, list[tuple[str, int, int]]]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.any_designed = bool(self.designed.any())
        self.designed_list = self.designed.ravel().tolist()  # for the scalar path (list indexing is fastest)

    def nodes(self, name: str) -> np.ndarray:
        """Stored values of field ``name`` at every node, grid-shaped, NaN at holes (a copy)."""
        return self._raw[name].copy()

    def filled_nodes(self, name: str) -> np.ndarray:
        """Values of field ``name`` at every node with holes filled from the nearest designed node."""
        a, b = self._offsets[name]
        return self._table[:, a:b].reshape(*self.designed.shape, *self.shapes[name]).copy()

    def labels(self, name: str) -> tuple[list[str], list[str]]:
        """Row and column labels (``"label [unit]"``) of field ``name``."""
        return _field_labels(name, self.states, self.inputs, self.outputs, self.ref_states, self.commands, self.units)

    def table(self, fields: tuple[str, ...]) -> tuple[np.ndarray, list[tuple[str, int, int]]]:
        """Contiguous ``(n_nodes, F)`` table of just ``fields`` (cached) and their column ranges."""
        if fields not in self._sub:
            cols, layout, at = [], [], 0
            for name in fields:
                a, b = self._offsets[name]
                cols.append(self._table[:, a:b])
                layout.append((name, at, at + b - a))
                at += b - a
            self._sub[fields] = (np.ascontiguousarray(np.concatenate(cols, axis=1)), layout)
        return self._sub[fields]


def _nearest_source(designed: np.ndarray) -> np.ndarray:
    """Flat index of the nearest designed node of every node (grid-index Euclidean distance)."""
    shape = designed.shape
    idx = np.indices(shape).reshape(len(shape), -1).T.astype(float)  # (N, D)
    flat = designed.ravel()
    good = np.flatnonzero(flat)
    src = np.arange(flat.size)
    if good.size == 0:
        return np.full(shape, -1, dtype=np.intp)
    for k in np.flatnonzero(~flat):
        d2 = ((idx[good] - idx[k]) ** 2).sum(axis=1)
        src[k] = good[int(np.argmin(d2))]  # argmin: first minimum = lowest C-order index
    return src.reshape(shape)


# ------------------------------------------------------------------------------------------ the schedule


def _text(values: Any) -> list[str]:
    return list(decode_strings(values).ravel())


class Schedule:
    """A schedgen schedule file loaded for lookups (see :func:`open_schedule`).

    Attributes
    ----------
    path : Path
    axes : tuple of str
        Grid axis names, in file order; :meth:`lookup` takes one keyword per axis.
    breakpoints : dict of str to numpy.ndarray
    axis_units : dict of str to str
    shape : tuple of int
    loops : tuple of str
        Loop names, in file order.
    control_law : str
    model, config_text, config_sha256, created, schedgen_version : str
        Provenance from the file's root attributes.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        p = self.path
        if not p.is_file():
            raise ScheduleFileError(f"schedule: file '{p}' does not exist")
        try:
            with h5py.File(p, "r") as f:
                self._load(f)
        except (OSError, KeyError, ValueError, TypeError, IndexError) as exc:
            # h5py signals truncated/corrupt data as OSError (or KeyError on a damaged group)
            raise ScheduleFileError(
                f"schedule: '{p}' cannot be read (not HDF5, truncated or corrupt?): {type(exc).__name__}: {exc}"
            ) from None

    # -- loading ----------------------------------------------------------------------------

    def _load(self, f: h5py.File) -> None:
        p = self.path
        if f.attrs.get("format") != FORMAT:
            raise ScheduleFileError(f"schedule: '{p}' is not a schedgen schedule (no format='{FORMAT}' attribute)")
        names = [a for a in str(f.attrs.get("axes", "")).split(",") if a]
        if not names:
            raise ScheduleFileError(f"schedule: '{p}' has no 'axes' attribute listing the grid axes")
        self._axes = [_Axis(a, f[a][()], str(f[a].attrs.get("units", ""))) for a in names]
        self.axes = tuple(names)
        self._axis_set = set(names)
        self.breakpoints = {a.name: a.v.copy() for a in self._axes}
        self.axis_units = {a.name: a.unit for a in self._axes}
        self.shape = tuple(a.n for a in self._axes)
        self._strides = [int(np.prod(self.shape[d + 1:], dtype=np.int64)) for d in range(len(self.shape))]
        self.model = str(f.attrs.get("model", ""))
        self.config_text = str(f.attrs.get("config", ""))
        self.config_sha256 = str(f.attrs.get("config_sha256", ""))
        self.created = str(f.attrs.get("created", ""))
        self.schedgen_version = str(f.attrs.get("schedgen_version", ""))
        if "design" not in f:
            raise ScheduleFileError(f"schedule: '{p}' has no /design group; run 'schedgen design' first")
        top = f["design"]
        self.control_law = str(top.attrs.get("control_law", ""))
        listed = [s for s in str(top.attrs.get("loops", "")).split(",") if s]
        loop_names = [n for n in listed if n in top] + [n for n in top if n not in listed]
        trim_reason = np.array(_text(f["trim/reason"][()]), dtype=object).reshape(self.shape) if "trim/reason" in f \
            else np.full(self.shape, "", dtype=object)
        self._loops = {n: self._load_loop(top[n], n, trim_reason) for n in loop_names}
        self.loops = tuple(self._loops)

    def _load_loop(self, g: h5py.Group, name: str, trim_reason: np.ndarray) -> ScheduleLoop:
        shape, D = self.shape, len(self.shape)
        missing = [k for k in (*FIELDS, "designed", "loop_state", "loop_input", "loop_output") if k not in g]
        if missing:
            raise ScheduleFileError(f"schedule: '{self.path}' /design/{name} lacks {missing}")

        def labels(dim: str) -> tuple[str, ...]:
            return tuple(_text(g[dim][()])) if dim in g else ()

        def units(dim: str, names: Sequence[str]) -> dict[str, str]:
            return dict(zip(names, _text(g[f"{dim}_units"][()]))) if f"{dim}_units" in g else {}

        states, inputs, outputs = labels("loop_state"), labels("loop_input"), labels("loop_output")
        ref_states, commands = labels("ref_state"), labels("command") or tuple(f"{y}_cmd" for y in outputs)
        unit_map = {**units("loop_state", states), **units("loop_input", inputs), **units("loop_output", outputs),
                    **units("ref_state", ref_states)}
        for y, c in zip(outputs, commands):
            unit_map.setdefault(c, unit_map.get(y, ""))
        designed = g["designed"][()].astype(bool)
        if designed.shape != shape:
            raise ScheduleFileError(f"schedule: '{self.path}' /design/{name}/designed has shape {designed.shape}, grid is {shape}")
        reason = np.array(_text(g["reason"][()]), dtype=object).reshape(shape) if "reason" in g \
            else np.full(shape, "not designed", dtype=object)
        for k in zip(*np.nonzero(~designed)):
            r = reason[k] or "not designed"
            if r == "trim infeasible" and trim_reason[k]:
                r = f"trim infeasible: {trim_reason[k]}"
            reason[k] = r
        reason[designed] = ""
        raw, shapes, offsets, cols, at = {}, {}, {}, [], 0
        n_nodes = int(np.prod(shape))
        for k in FIELDS:
            a = np.asarray(g[k][()], dtype=float)
            if a.shape[:D] != shape:
                raise ScheduleFileError(f"schedule: '{self.path}' /design/{name}/{k} has shape {a.shape}, grid is {shape}")
            # a designed node with non-finite values would silently poison every neighbour
            bad = designed & ~np.isfinite(a.reshape(*shape, -1)).all(axis=-1)
            if bad.any():
                i = tuple(int(x) for x in np.argwhere(bad)[0])
                raise ScheduleFileError(f"schedule: '{self.path}' /design/{name}/{k} is not finite at the designed node "
                                        f"{_fmt_point(self._node_point(i))}")
            raw[k], shapes[k] = a, a.shape[D:]
            width = int(np.prod(a.shape[D:], dtype=np.int64))
            offsets[k] = (at, at + width)
            cols.append(a.reshape(n_nodes, width))
            at += width
        table = np.concatenate(cols, axis=1)
        source = _nearest_source(designed)
        flat_src = source.ravel()
        if (flat_src >= 0).all():
            table = np.ascontiguousarray(table[flat_src])
        else:
            table = np.zeros_like(table)  # nothing designed: every lookup raises before reading it
        return ScheduleLoop(name=name, states=states, inputs=inputs, outputs=outputs, ref_states=ref_states,
                            commands=commands, units=unit_map, control_law=str(g.attrs.get("control_law", self.control_law)),
                            designed=designed, reason=reason, shapes=shapes, source=source, _raw=raw, _table=table,
                            _offsets=offsets)

    # -- helpers -----------------------------------------------------------------------------

    def _node_point(self, index: Sequence[int]) -> dict[str, float]:
        return {a.name: float(a.v[i]) for a, i in zip(self._axes, index)}

    def _flat_point(self, k: int) -> dict[str, float]:
        return self._node_point(np.unravel_index(int(k), self.shape))

    def loop(self, name: str) -> ScheduleLoop:
        """The in-memory loop ``name``.

        Raises
        ------
        LookupError_
            If the file has no such loop (the message lists the available ones).
        """
        try:
            return self._loops[name]
        except KeyError:
            raise LookupError_(f"lookup: no loop '{name}' in '{self.path}'; available loops: {list(self.loops)}") from None

    def __repr__(self) -> str:
        return f"Schedule('{self.path}', axes={list(self.axes)}, shape={self.shape}, loops={list(self.loops)})"

    def __enter__(self) -> Schedule:
        return self

    def __exit__(self, *exc: object) -> None:
        return None  # nothing is held open: the file was read whole at open

    # -- lookup ------------------------------------------------------------------------------

    def lookup(
        self,
        loop: str,
        *,
        method: str = "linear",
        extrapolate: str = "clamp",
        holes: str = "error",
        fields: Iterable[str] | None = None,
        **at: Any,
    ) -> Gains:
        """Interpolate one loop's gains, reference model and trim values at query points.

        Parameters
        ----------
        loop : str
            Loop name (see :attr:`loops`).
        method : {"linear", "nearest", "cubic"}
            Interpolation scheme (module docstring).
        extrapolate : {"clamp", "error"}
            Outside the grid: clamp each axis onto its range, or raise.
        holes : {"error", "nearest"}
            What to do when the used stencil contains a node without a design (module docstring).
        fields : iterable of str, optional
            Compute only these of :data:`FIELDS` (the others are returned as empty arrays); faster
            for large vectorized calls that need only the gains.
        **at : float or array_like
            One keyword per grid axis (:attr:`axes`), broadcast together.

        Returns
        -------
        Gains

        Raises
        ------
        LookupError_
            Unknown loop, missing or unknown axis keyword, non-finite query, a query outside the
            grid with ``extrapolate="error"``, a hole in the stencil with ``holes="error"``, or a
            loop with no designed node at all.
        """
        L = self.loop(loop)
        if method not in METHODS:
            raise LookupError_(f"lookup: method {method!r} unknown; expected one of {list(METHODS)}")
        if extrapolate not in EXTRAPOLATE_MODES:
            raise LookupError_(f"lookup: extrapolate {extrapolate!r} unknown; expected one of {list(EXTRAPOLATE_MODES)}")
        if holes not in HOLE_MODES:
            raise LookupError_(f"lookup: holes {holes!r} unknown; expected one of {list(HOLE_MODES)}")
        if at.keys() != self._axis_set:
            missing = [a for a in self.axes if a not in at]
            extra = [a for a in at if a not in self.axes]
            raise LookupError_(
                f"lookup: the grid axes of '{self.path.name}' are {list(self.axes)}; give one keyword per axis"
                + (f" (missing {missing})" if missing else "") + (f" (unknown {extra})" if extra else "")
            )
        if fields is None:
            sel = FIELDS
        else:
            sel = tuple(dict.fromkeys(fields))
            unknown = [k for k in sel if k not in FIELDS]
            if unknown:
                raise LookupError_(f"lookup: unknown field(s) {unknown}; expected some of {list(FIELDS)}")
        if not L.any_designed:
            raise LookupError_(f"lookup: loop '{loop}' has no designed node in '{self.path.name}' (e.g. "
                               f"{_fmt_point(self._flat_point(0))}: {L.reason.ravel()[0]})")
        values = [at[a] for a in self.axes]
        for v in values:
            if type(v) is not float and (not isinstance(v, (int, float)) or isinstance(v, bool)):
                return self._vector(L, values, method, extrapolate, holes, sel)
        return self._scalar(L, values, method, extrapolate, holes, sel)

    # scalar path: pure Python per axis, one small dot for the values (microseconds)
    def _axis_scalar(self, ax: _Axis, q: float, method: str, extrapolate: str) -> tuple[int, list[float], bool]:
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

    def _scalar(self, L: ScheduleLoop, q: list[float], method: str, extrapolate: str, holes: str,
                sel: tuple[str, ...]) -> Gains:
        per_axis = [self._axis_scalar(ax, v, method, extrapolate) for ax, v in zip(self._axes, q)]
        idx: list[int] = [0]
        wts: list[float] = [1.0]
        for (s, w, _), stride in zip(per_axis, self._strides):
            idx = [k + (s + j) * stride for k in idx for j in range(len(w))]
            wts = [a * b for a in wts for b in w]
        used = [(k, w) for k, w in zip(idx, wts) if w != 0.0]
        designed = L.designed_list
        hole_nodes = [k for k, _ in used if not designed[k]]
        if hole_nodes and holes == "error":
            self._raise_hole(L, hole_nodes[0], dict(zip(self.axes, q)), len(hole_nodes))
        table, layout = L.table(sel)
        if len(used) == 1:
            row = table[used[0][0]].copy()  # exactly the stored values
        else:
            row = np.array([w for _, w in used]) @ table.take([k for k, _ in used], axis=0)
        filled = self._filled_list(L, hole_nodes) if hole_nodes else []
        if filled:
            self._warn(L, filled)
        return Gains(L, row, layout, (), dict(zip(self.axes, q)), any(o for _, _, o in per_axis), bool(hole_nodes),
                     filled, method)

    def _raise_hole(self, L: ScheduleLoop, k: int, point: dict[str, Any], count: int, n_queries: int = 1) -> None:
        where = _fmt_point({a: float(np.ravel(v)[0]) if np.ndim(v) else float(v) for a, v in point.items()})
        extra = f" ({n_queries} queries touch holes)" if n_queries > 1 else ""
        raise LookupError_(
            f"lookup '{L.name}': the query at {where} needs the node {_fmt_point(self._flat_point(k))}, which has no design"
            f" ({L.reason.ravel()[k]}){extra}; use holes='nearest' to fill it from the nearest designed node"
        )

    def _filled_list(self, L: ScheduleLoop, flat_holes: Iterable[int]) -> list[FilledNode]:
        src = L.source.ravel()
        return [FilledNode(self._flat_point(k), self._flat_point(src[k]), str(L.reason.ravel()[k]))
                for k in sorted(set(int(x) for x in flat_holes))]

    @staticmethod
    def _warn(L: ScheduleLoop, filled: list[FilledNode]) -> None:
        more = f" and {len(filled) - 1} more" if len(filled) > 1 else ""
        warnings.warn(f"lookup '{L.name}': used filled hole {filled[0]}{more}", HoleFilledWarning, stacklevel=4)

    # vectorized path
    def _axis_vector(self, ax: _Axis, q: np.ndarray, method: str, extrapolate: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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

    _CHUNK = 16384  # queries per block: keeps the gathered (chunk, F) rows in cache

    def _vector(self, L: ScheduleLoop, values: list[Any], method: str, extrapolate: str, holes: str,
                sel: tuple[str, ...]) -> Gains:
        try:
            arrays = np.broadcast_arrays(*[np.asarray(v, dtype=float) for v in values])
        except ValueError as exc:
            raise LookupError_(f"lookup: query arrays for {list(self.axes)} do not broadcast: {exc}") from None
        lead = arrays[0].shape
        qs = [a.ravel() for a in arrays]
        M = qs[0].size
        per_axis = [self._axis_vector(ax, q, method, extrapolate) for ax, q in zip(self._axes, qs)]
        outside = np.zeros(M, dtype=bool)
        base = np.zeros(M, dtype=np.intp)
        for (s, _, o), stride in zip(per_axis, self._strides):
            outside |= o
            base += s * stride
        # tensor-product stencil: constant offsets and per-query weights
        offs, wcols = [], []
        for combo in itertools.product(*[range(w.shape[1]) for _, w, _ in per_axis]):
            offs.append(sum(j * st for j, st in zip(combo, self._strides)))
            w = per_axis[0][1][:, combo[0]]
            for d in range(1, len(combo)):
                w = w * per_axis[d][1][:, combo[d]]
            wcols.append(w)
        designed = L.designed.ravel()
        touched = np.zeros(M, dtype=bool)
        hole_ids: set[int] = set()
        if not designed.all():
            for off, w in zip(offs, wcols):
                h = ~designed[base + off] & (w != 0.0)
                if h.any():
                    touched |= h
                    hole_ids.update(np.unique(base[h] + off).tolist())
            if touched.any() and holes == "error":
                j = int(np.argmax(touched))
                k = next(int(base[j] + off) for off, w in zip(offs, wcols) if w[j] != 0.0 and not designed[base[j] + off])
                self._raise_hole(L, k, {a: q[j] for a, q in zip(self.axes, qs)}, 1, int(touched.sum()))
        table, layout = L.table(sel)
        F = table.shape[1]
        res = np.empty((M, F))
        tmp = np.empty((min(M, self._CHUNK), F))
        for a in range(0, M, self._CHUNK):
            b = min(M, a + self._CHUNK)
            acc = res[a:b]
            t = tmp[: b - a]
            bb = base[a:b]
            np.take(table, bb + offs[0], axis=0, out=acc, mode="clip")
            acc *= wcols[0][a:b, None]
            for off, w in zip(offs[1:], wcols[1:]):
                np.take(table, bb + off, axis=0, out=t, mode="clip")
                t *= w[a:b, None]
                acc += t
        filled = self._filled_list(L, hole_ids)
        if filled:
            self._warn(L, filled)
        point = {a: arr for a, arr in zip(self.axes, arrays)}
        return Gains(L, res, layout, lead, point, outside.reshape(lead), touched.reshape(lead), filled, method)


def open_schedule(path: str | Path) -> Schedule:
    """Open a schedgen schedule for gain lookups (everything is read into memory now).

    Parameters
    ----------
    path : str or Path
        A schedule file with a ``/design`` group (``schedgen design``).

    Returns
    -------
    Schedule

    Raises
    ------
    ScheduleFileError
        If the file does not exist, is not HDF5, is truncated or corrupt, is not a schedgen
        schedule, or has no designs.
    """
    return Schedule(path)
