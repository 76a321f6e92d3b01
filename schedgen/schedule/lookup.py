"""Gain lookup from a finished schedule: the run-time side of a schedgen HDF5 file.

::

    from schedgen.schedule.lookup import open_schedule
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
    :mod:`schedgen.export.c` computes.
"""

from __future__ import annotations

import itertools
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from schedgen.errors import LookupError_, ScheduleFileError
from schedgen.schedule.file import FORMAT, decode_strings
from schedgen.schedule.gains import (
    FIELDS,
    GAIN_FIELDS,
    FilledNode,
    Gains,
    HoleFilledWarning,
    field_labels,
    format_point,
)
from schedgen.schedule.tables import (
    Axis,
    node_table,
    stencil_scalar,
    stencil_vector,
)
from schedgen.schedule.validate import validate_schedule

METHODS: tuple[str, ...] = ("linear", "nearest", "cubic")
HOLE_MODES: tuple[str, ...] = ("error", "nearest")
EXTRAPOLATE_MODES: tuple[str, ...] = ("clamp", "error")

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
    "schedule_from_design",
]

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
        return field_labels(name, self.states, self.inputs, self.outputs, self.ref_states, self.commands, self.units)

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
        if not isinstance(path, (str, os.PathLike)):
            raise ScheduleFileError(f"schedule: got {type(path).__name__} {path!r:.60}, expected a file path (str or Path)")
        self.path = Path(path)
        p = self.path
        if not p.is_file():
            from schedgen.schedule.file import not_a_file

            raise ScheduleFileError(not_a_file(p))
        from schedgen.schedule.file import probe_schedule

        probe_schedule(p)  # a file that would crash the HDF5 library: one line, not a crash
        try:
            with h5py.File(p, "r") as f:
                self._load(f)
        except (OSError, KeyError, ValueError, TypeError, IndexError) as exc:
            # h5py signals truncated/corrupt data as OSError (or KeyError on a damaged group)
            from schedgen.schedule.file import locked_message

            raise ScheduleFileError(locked_message(p, exc) or
                f"schedule: '{p}' cannot be read (not HDF5, truncated or corrupt?): {type(exc).__name__}: {exc}"
            ) from None

    # -- loading ----------------------------------------------------------------------------

    def _load(self, f: h5py.File) -> None:
        p = self.path
        validate_schedule(f, p, envelope=False)  # a tampered or foreign file: one line naming the dataset
        if f.attrs.get("format") != FORMAT:
            raise ScheduleFileError(f"schedule: '{p}' is not a schedgen schedule (no format='{FORMAT}' attribute)")
        names = [a for a in str(f.attrs.get("axes", "")).split(",") if a]
        if not names:
            raise ScheduleFileError(f"schedule: '{p}' has no 'axes' attribute listing the grid axes")
        self._axes = [Axis(a, f[a][()], str(f[a].attrs.get("units", ""))) for a in names]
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
        from schedgen.schedule.adaptive_lookup import adaptive_loop
        from schedgen.schedule.file import read_adaptive

        self._adaptive = {}  # loop -> AdaptiveTables (schedule/adaptive_lookup.py)
        for n in loop_names:
            data = read_adaptive(top[n], self.shape, f"'{p}' /design/{n}", self.breakpoints)
            if data is not None:
                self._adaptive[n] = adaptive_loop(self._loops[n], data)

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
        fields = {}
        for k in FIELDS:
            a = np.asarray(g[k][()], dtype=float)
            if a.shape[:D] != shape:
                raise ScheduleFileError(f"schedule: '{self.path}' /design/{name}/{k} has shape {a.shape}, grid is {shape}")
            # a designed node with non-finite values would silently poison every neighbour
            bad = designed & ~np.isfinite(a.reshape(*shape, -1)).all(axis=-1)
            if bad.any():
                i = tuple(int(x) for x in np.argwhere(bad)[0])
                raise ScheduleFileError(f"schedule: '{self.path}' /design/{name}/{k} is not finite at the designed node "
                                        f"{format_point(self._node_point(i))}")
            fields[k] = a
        raw, shapes, offsets, table, source = node_table(fields, designed)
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
        except (KeyError, TypeError):  # TypeError: an unhashable name
            raise LookupError_(f"lookup: no loop '{name}' in '{self.path}'; available loops: {list(self.loops)}") from None

    def to_control(self, loop: str, *, method: str = "linear", extrapolate: str = "clamp", holes: str = "error",
                   **point: float) -> Any:
        """python-control systems of ``loop`` at a flight condition: plant, controller, reference
        model and closed loop (:func:`schedgen.schedule.control.to_control`).

        Parameters
        ----------
        loop : str
            Loop name.
        method, extrapolate, holes : str
            As in :meth:`lookup`.
        **point : float
            One value per grid axis.

        Returns
        -------
        ControlModels
        """
        from schedgen.schedule.control import to_control

        return to_control(self, loop, method=method, extrapolate=extrapolate, holes=holes, **point)

    def __repr__(self) -> str:
        return f"Schedule('{self.path}', axes={list(self.axes)}, shape={self.shape}, loops={list(self.loops)})"

    def __enter__(self) -> Schedule:
        return self

    def __exit__(self, *exc: object) -> None:
        return None  # nothing is held open: the file was read whole at open

    # -- lookup ------------------------------------------------------------------------------

    def _check_query(self, method: str, extrapolate: str, holes: str, at: Mapping[str, Any]) -> None:
        """The options and axis keywords of a lookup call (one clear line for each mistake)."""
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
        self._check_query(method, extrapolate, holes, at)
        if fields is None:
            sel = FIELDS
        else:
            sel = tuple(dict.fromkeys(fields))
            unknown = [k for k in sel if k not in FIELDS]
            if unknown:
                raise LookupError_(f"lookup: unknown field(s) {unknown}; expected some of {list(FIELDS)}")
        if not L.any_designed:
            raise LookupError_(f"lookup: loop '{loop}' has no designed node in '{self.path.name}' (e.g. "
                               f"{format_point(self._flat_point(0))}: {L.reason.ravel()[0]})")
        values = [at[a] for a in self.axes]
        for k, (a, v) in enumerate(zip(self.axes, values)):
            if type(v) is int:  # a Python int beyond the float range would raise OverflowError below
                try:
                    values[k] = float(v)
                except OverflowError:
                    raise LookupError_(f"lookup: {a} = an integer of {len(str(abs(v)))} digits is not a finite "
                                       "number (beyond the float range)") from None
        for v in values:
            if type(v) is not float and (not isinstance(v, (int, float)) or isinstance(v, bool)):
                return self._vector(L, values, method, extrapolate, holes, sel)
        return self._scalar(L, values, method, extrapolate, holes, sel)

    def _scalar(self, L: ScheduleLoop, q: list[float], method: str, extrapolate: str, holes: str,
                sel: tuple[str, ...]) -> Gains:
        per_axis = [stencil_scalar(ax, v, method, extrapolate) for ax, v in zip(self._axes, q)]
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
        where = format_point({a: float(np.ravel(v)[0]) if np.ndim(v) else float(v) for a, v in point.items()})
        extra = f" ({n_queries} queries touch holes)" if n_queries > 1 else ""
        raise LookupError_(
            f"lookup '{L.name}': the query at {where} needs the node {format_point(self._flat_point(k))}, which has no design"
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

    _CHUNK = 16384  # queries per block: keeps the gathered (chunk, F) rows in cache

    @staticmethod
    def _query_array(axis: str, value: Any) -> np.ndarray:
        """A query value as a float array; anything but real numbers is a :class:`LookupError_`
        (complex would lose its imaginary part, None/objects/strings/booleans are not positions)."""
        what = type(value).__name__
        try:
            a = np.asarray(value)
        except Exception:  # noqa: BLE001 - ragged nested sequences and the like
            a = np.asarray(None, dtype=object)
        if a.dtype.kind == "O" and isinstance(value, int) and not isinstance(value, bool):
            raise LookupError_(f"lookup: {axis} = an integer of {len(str(abs(value)))} digits is not a finite number "
                               "(beyond the float range)")
        if a.dtype.kind not in "iuf":
            kind = {"c": "complex", "b": "boolean", "O": "object", "U": "string", "S": "bytes"}.get(a.dtype.kind, str(a.dtype))
            raise LookupError_(f"lookup: {axis} = {what} ({kind} values): expected a real number or an array of real numbers")
        return a.astype(float, copy=False)

    def _vector(self, L: ScheduleLoop, values: list[Any], method: str, extrapolate: str, holes: str,
                sel: tuple[str, ...]) -> Gains:
        return self._gather(L, self._stencil(values, method, extrapolate), holes, sel, method)

    def _stencil(self, values: list[Any], method: str, extrapolate: str) -> tuple[Any, ...]:
        """Per-query base node, constant corner offsets and corner weights (shared by every loop)."""
        try:
            arrays = np.broadcast_arrays(*[self._query_array(a, v) for a, v in zip(self.axes, values)])
        except ValueError as exc:
            raise LookupError_(f"lookup: query arrays for {list(self.axes)} do not broadcast: {exc}") from None
        lead = arrays[0].shape
        if arrays[0].size > MAX_QUERY_POINTS:  # broadcasting (N, 1) with (1, N): refuse before allocating
            raise LookupError_(f"lookup: the query arrays broadcast to {arrays[0].size:,} points {lead}; expected at most "
                               f"{MAX_QUERY_POINTS:,} per call (look up in batches)")
        qs = [a.ravel() for a in arrays]
        M = qs[0].size
        per_axis = [stencil_vector(ax, q, method, extrapolate) for ax, q in zip(self._axes, qs)]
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
        return arrays, lead, qs, M, outside, base, offs, wcols

    def _gather(self, L: ScheduleLoop, stencil: tuple[Any, ...], holes: str, sel: tuple[str, ...], method: str) -> Gains:
        arrays, lead, qs, M, outside, base, offs, wcols = stencil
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

    @property
    def adaptive_loops(self) -> tuple[str, ...]:
        """Loops with adaptive design data (``/design/<loop>/adaptive``)."""
        return tuple(self._adaptive)

    def lookup_adaptive(self, loop: str, *, method: str = "linear", extrapolate: str = "clamp", holes: str = "error",
                        **at: Any) -> Any:
        """Interpolate a loop's adaptive design data (chapter 30.5) at query points (arrays).

        Same schemes, extrapolation and hole policies as :meth:`lookup`; returns an
        :class:`schedgen.schedule.adaptive_lookup.AdaptiveLookup` (``A``, ``B``, ``A_cl``, ``B_cl``,
        ``K_servo``, ``P``, ``P_nu``, ``L_nu``, ``PB``, ``Pnu_inv_B``, ``theta_max``, ``e0``, ``WB``,
        ``L``, ``gamma``, ``mode``, ``spec``).

        Raises
        ------
        LookupError_
            Unknown loop, a loop without adaptive data, bad axes, or a hole with ``holes="error"``.
        """
        from schedgen.schedule.adaptive_lookup import lookup_adaptive

        return lookup_adaptive(self, loop, method=method, extrapolate=extrapolate, holes=holes, **at)

    def lookup_loops(self, loops: Sequence[str], *, method: str = "linear", extrapolate: str = "clamp",
                     holes: str = "error", **at: Any) -> dict[str, Gains]:
        """:meth:`lookup` of several loops at the same (array) query: the stencil is computed once.

        Every field of every loop is returned; the arguments are those of :meth:`lookup` (arrays only).

        Returns
        -------
        dict of str to Gains
        """
        if isinstance(loops, (str, bytes)) or not isinstance(loops, Iterable):  # 'pitch' would be loops 'p', 'i', ...
            raise LookupError_(f"lookup_loops: got {loops!r}, expected a list of loop names, e.g. ['pitch']")
        Ls = [self.loop(n) for n in loops]
        self._check_query(method, extrapolate, holes, at)
        for L in Ls:
            if not L.any_designed:
                raise LookupError_(f"lookup: loop '{L.name}' has no designed node in '{self.path.name}'")
        stencil = self._stencil([at[a] for a in self.axes], method, extrapolate)
        return {L.name: self._gather(L, stencil, holes, FIELDS, method) for L in Ls}


#: Most query points of one lookup call: each point gathers every field of its cell's corners.
MAX_QUERY_POINTS = 2_000_000


def schedule_from_design(env: Any, designs: Sequence[Any], control_law: str, name: str = "in-memory") -> Schedule:
    """A :class:`Schedule` of designs still in memory (what ``schedgen run`` flies before writing).

    The envelope and designs are written with the file contract's own writers into an HDF5 file
    that lives in memory only, and loaded from it: exactly what a lookup of the written file gives.
    """
    from schedgen.schedule.file import write_design, write_envelope

    sched = Schedule.__new__(Schedule)
    sched.path = Path(name)
    with h5py.File(f"{name}-{id(sched)}.h5", "w", driver="core", backing_store=False) as f:
        write_envelope(f, env)
        write_design(f, env, designs, control_law)
        sched._load(f)
    return sched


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
