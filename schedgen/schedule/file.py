"""The schedule file: the one module that writes and reads schedgen's HDF5 contract.

Layout (documented in the README): root dimension scales for the grid axes (``altitude``,
``airspeed`` and any parameter axes) and the labels ``state``, ``state_wrt``, ``input``,
``output``; groups ``/trim``, ``/linear``, ``/design/<loop>``, ``/margins/<loop>``, ``/simulation/<scenario>``. Every axis of
every dataset has a dimension scale, every variable has ``units`` and ``long_name``, flags are
int8, so the file opens in xarray (``engine="h5netcdf"``), h5dump, MATLAB and C alike.

The file follows the netCDF-4 / CF conventions (``Conventions = "CF-1.10"`` at the root, checked
with ``ncdump -h`` and xarray's ``decode_cf``): int8 flags carry ``flag_values`` and
``flag_meanings``, float variables whose NaN marks a hole carry ``_FillValue = NaN``, the grid
axes ``altitude`` and ``airspeed`` carry their CF ``standard_name``, and ``units`` is only ever a
real unit string. Arrays whose elements have different units (a state vector, a gain matrix)
have no ``units`` attribute; their ``element_units`` attribute says how each element's unit
follows from the label units (``/state_units`` ...), CF's way of leaving such a variable unitless.

Writes are atomic (:mod:`schedgen.safe_io`): a file is built in memory and written to a temporary
name, then renamed; a stage that adds a group to an existing file works on an in-memory copy.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import functools
import os
import re
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from schedgen import __version__
from schedgen.errors import ScheduleFileError
from schedgen.limits import MAX_TABLE_VALUE
from schedgen.safe_io import atomic_hdf5
from schedgen.schedule.validate import ADAPTIVE_FIELDS, FORMAT_VERSION

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "EnvelopeData",
    "atomic_new_file",
    "atomic_update",
    "write_envelope",
    "check_loop_names",
    "locked_message",
    "read_envelope",
    "write_variable",
    "check_model_names",
    "schedule_inputs",
    "refresh_design_ids",
    "design_ids",
    "write_design",
    "write_adaptive",
    "read_adaptive",
    "ADAPTIVE_FIELDS",
    "write_margins",
    "read_design_groups",
    "write_simulation",
    "write_region",
    "write_failures",
    "read_simulation",
    "ensure_scale",
    "grid_scales",
    "grid_location",
    "check_schedule_file",
    "decode_strings",
    "reason_pattern",
]

FORMAT = "schedgen-schedule"
STR = h5py.string_dtype()
#: The CF conventions version the file follows (root attribute ``Conventions``).
CONVENTIONS = "CF-1.10"
#: CF standard names of grid axes that have one.
STANDARD_NAMES = {"altitude": "altitude", "airspeed": "platform_speed_wrt_air"}
#: ``flag_meanings`` of the int8 flags, by dataset name (values are 0 and 1).
FLAG_MEANINGS = {
    "feasible": "infeasible feasible",
    "designed": "not_designed designed",
    "stable": "unstable stable",
    "meets_requirements": "fails_requirements meets_requirements",
    "tuned": "goals_not_met goals_met",
    "margins_met": "margins_not_met margins_met",
    "completed": "stopped completed",
    "flown": "not_flown flown",
    "used_filled_hole": "designed_nodes_only used_filled_hole",
    "left_grid": "inside_grid left_grid",
}
# words that are units although longer than the symbols the unit test below accepts
_UNIT_WORDS = {"percent", "degree", "degrees", "radian", "radians", "second", "seconds", "meter", "meters",
               "metre", "metres", "knot", "knots", "kelvin", "newton", "pascal", "kilogram", "celsius"}


def is_unit(text: str) -> bool:
    """Whether ``text`` reads as a unit expression (``"ft/s"``, ``"lbf/ft^2"``, ``"1"``), not prose.

    A unit expression is built of numbers, the operators ``* / ^ ( ) . -`` and symbols of at most
    six letters (or a unit word such as ``percent``); ``"mixed"``, ``"see /state_units"`` or
    ``"fraction of mean aerodynamic chord"`` are not units.

    Parameters
    ----------
    text : str

    Returns
    -------
    bool
    """
    text = text.strip()
    if not text or not re.fullmatch(r"[A-Za-z0-9_^*/().+\- %]+", text):
        return False
    words = re.findall(r"[A-Za-z_]+", text)
    if any(w.lower() in ("see", "mixed", "unit", "units", "of") for w in words):
        return False
    return all(len(w) <= 6 or w.lower() in _UNIT_WORDS for w in words)


def set_units(obj: h5py.Dataset | h5py.h5d.DatasetID, units: str) -> None:
    """Set ``units`` when it is a unit; otherwise record it as ``element_units`` (mixed-unit array).

    Parameters
    ----------
    obj : h5py.Dataset or h5py.h5d.DatasetID
    units : str
        A unit, or how each element's unit follows from the label units.
    """
    _set_attr(obj, "units" if is_unit(units) else "element_units", units)


@dataclass(frozen=True)
class EnvelopeData:
    """Trim and linear models over the whole grid (what ``schedgen trim`` writes).

    Arrays are grid-shaped: ``shape = (n_altitude, n_airspeed, *extra axes)``.

    Attributes
    ----------
    axes : list of (name, values, unit)
    states, inputs, outputs : list of str
    units, long_names : dict
        Per state/input/output name.
    x, u, y : numpy.ndarray
        (*shape, nx), (*shape, nu), (*shape, ny); NaN where infeasible.
    feasible : numpy.ndarray
        (*shape) int8.
    reason : numpy.ndarray
        (*shape) object array of str.
    residual : numpy.ndarray
        (*shape).
    method : numpy.ndarray
        (*shape) object array of str.
    A, B, C, D : numpy.ndarray
        (*shape, nx, nx), (*shape, nx, nu), (*shape, ny, nx), (*shape, ny, nu).
    model : str
        Model reference.
    config_text, config_sha256 : str
    """

    axes: list[tuple[str, np.ndarray, str]]
    states: list[str]
    inputs: list[str]
    outputs: list[str]
    units: dict[str, str]
    long_names: dict[str, str]
    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    feasible: np.ndarray
    reason: np.ndarray
    residual: np.ndarray
    method: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    model: str
    config_text: str
    config_sha256: str

    @property
    def shape(self) -> tuple[int, ...]:
        """Grid shape."""
        return self.feasible.shape

    @property
    def axis_names(self) -> list[str]:
        """Grid axis names in order."""
        return [a[0] for a in self.axes]


# --------------------------------------------------------------------------- atomic writes


@contextlib.contextmanager
def atomic_new_file(path: str | Path, inputs: Sequence[str | Path] = ()) -> Iterator[h5py.File]:
    """Build a new HDF5 file in memory; write it to ``path`` whole, atomically, only on success.

    ``inputs`` are the files the command read: ``path`` must not be one of them
    (:func:`schedgen.safe_io.check_output` has the other rules: no directory, device or read-only
    target; a full disk leaves the previous file intact).
    """
    with atomic_hdf5(path, inputs) as f:
        yield f


@contextlib.contextmanager
def atomic_update(path: str | Path) -> Iterator[h5py.File]:
    """Modify an in-memory copy of an existing schedule and write it over the original on success.

    A file that passes validation can still be damaged where only a change meets it (an object
    header of a group to replace): the HDF5 library's error is then one line naming the file, not
    an internal error; the file is left as it was."""
    from schedgen.errors import SchedgenError

    path = Path(path)
    check_schedule_file(path)
    with atomic_hdf5(path, base=path) as f:
        try:
            yield f
        except SchedgenError:
            raise
        except (KeyError, OSError, RuntimeError, ValueError, TypeError) as exc:
            raise ScheduleFileError(f"schedule: '{path}' cannot be updated (truncated or corrupt?): {type(exc).__name__}: "
                                    f"{' '.join(str(exc).split())[:300]}; the file is unchanged") from None


# --------------------------------------------------------------------------- low-level writing
#
# A schedule holds ~200 datasets and ~600 attributes. h5py's high-level calls
# (``Group.create_dataset``, ``attrs[...] = ...``, ``Dataset.dims``) spend 50-200 us each in
# Python around a few HDF5 calls, ~0.1 s for a one-point file. The helpers below make the same
# HDF5 calls with the same arguments h5py makes (the same datatypes, dataspaces and creation
# properties, so the file's content is the same), and reuse the datatype objects.

_TYPES: dict[tuple[Any, str, bool], Any] = {}
_SPACES: dict[tuple[int, ...], Any] = {}


def _htype(dtype: np.dtype, logical: bool) -> Any:
    """``h5t.py_create(dtype, logical)``, made once per dtype (a variable-length string dtype
    differs from the plain object dtype only in its metadata, hence the key)."""
    key = (dtype, str(dtype.metadata), logical)
    tid = _TYPES.get(key)
    if tid is None:
        tid = _TYPES[key] = h5py.h5t.py_create(dtype, logical=logical)
    return tid


def _space(shape: tuple[int, ...]) -> Any:
    """A simple dataspace of ``shape`` (HDF5 copies it into each object made with it)."""
    sid = _SPACES.get(shape)
    if sid is None:
        sid = _SPACES[shape] = h5py.h5s.create_simple(shape)
    return sid


def _oid(obj: Any) -> Any:
    """The low-level id attributes of ``obj`` are made on (a file's: its root group's, as h5py)."""
    if isinstance(obj, h5py.File):
        return obj["/"].id
    return obj.id if isinstance(obj, h5py.HLObject) else obj


def _as_array(value: Any, dtype: Any = None) -> np.ndarray:
    """``value`` as h5py's ``array_for_new_object`` makes it: text as a variable-length string
    (UTF-8 for ``str``, ASCII for ``bytes``), a non-array in the ``dtype`` asked for, an array as
    it is (C-contiguous)."""
    if isinstance(value, str):
        as_dtype = STR
    elif isinstance(value, bytes):
        as_dtype = h5py.string_dtype("ascii")
    else:
        as_dtype = dtype if dtype is not None and not isinstance(value, np.ndarray) else None
    data = np.asarray(value, order="C", dtype=as_dtype)
    return data if as_dtype is None else data.view(dtype=as_dtype)


def _set_attr(obj: Any, name: str, value: Any, fresh: bool = False) -> None:
    """``obj.attrs[name] = value`` as h5py does it (``AttributeManager.create``): the value as
    h5py's ``array_for_new_object`` makes it, stored with ``py_create``'s logical type over a
    simple dataspace of its shape, an existing attribute of that name deleted first (``fresh``:
    ``obj`` was just made here and has none). Values other than text and plain numbers go
    through h5py itself."""
    data = _as_array(value)
    dtype = data.dtype
    if dtype.subdtype is not None or dtype.names is not None or dtype == np.float16 or not (
            dtype.kind in "biuf" or (dtype.kind == "O" and h5py.check_string_dtype(dtype) is not None)):
        if not isinstance(obj, h5py.HLObject):
            obj = h5py.Dataset(obj) if isinstance(obj, h5py.h5d.DatasetID) else h5py.Group(obj)
        obj.attrs[name] = value
        return
    oid, key = _oid(obj), name.encode()
    if not fresh and h5py.h5a.exists(oid, key):
        h5py.h5a.delete(oid, key)
    attr = h5py.h5a.create(oid, key, _htype(dtype, True), _space(data.shape))
    try:
        attr.write(data, mtype=_htype(dtype, False))
    except BaseException:
        attr.close()
        h5py.h5a.delete(oid, key)
        raise
    attr.close()


class _Attrs:
    """``_Attrs(obj)[name] = value``: :func:`_set_attr` with the ``attrs[...] =`` spelling."""

    __slots__ = ("obj",)

    def __init__(self, obj: Any) -> None:
        self.obj = obj

    def __setitem__(self, name: str, value: Any) -> None:
        _set_attr(self.obj, name, value)


_DCPLS: dict[bool, Any] = {}


def _dcpl(fill: bool) -> Any:
    """The dataset creation property list h5py makes for ``create_dataset`` without chunks or
    filters (with ``fillvalue=NaN`` if ``fill``): once each (HDF5 copies it into the dataset)."""
    dcpl = _DCPLS.get(fill)
    if dcpl is None:
        dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
        if fill:
            dcpl.set_fill_value(np.array(np.nan))
        dcpl.set_obj_track_times(False)
        dcpl.set_attr_creation_order(0)
        _DCPLS[fill] = dcpl
    return dcpl


def _new_dataset(group: h5py.Group, name: str, data: np.ndarray, dtype: Any = None, fill: bool = False) -> Any:
    """``group.create_dataset(name, data=data, dtype=dtype[, fillvalue=NaN])`` as h5py makes it
    (``make_new_dset`` without chunks or filters: its creation property list, :func:`_dcpl`, and
    the data written whole), returning the low-level dataset id."""
    data = _as_array(data, dtype)
    dtype = data.dtype if dtype is None else np.dtype(dtype)
    dsid = h5py.h5d.create(group.id, name.encode(), _htype(dtype, True), _space(data.shape), dcpl=_dcpl(fill))
    dsid.write(h5py.h5s.ALL, h5py.h5s.ALL, data)
    return dsid


_SCOPE = threading.local()


def _scale_cache() -> dict[tuple[int, str, str], Any] | None:
    """The dimension scales the running writer has found or made, ``(file number, group path,
    name) -> low-level dataset id``; ``None`` outside a writer (:func:`_writer`)."""
    return getattr(_SCOPE, "scales", None)


def _writer(fn: Any) -> Any:
    """Run ``fn`` with a scale cache (:func:`_scale_cache`) for its duration: the cache lives
    for one public write call (a nested call shares its caller's), so it never outlives a change
    to the file made by anyone else; every deletion inside clears it (:func:`_delete`)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if _scale_cache() is not None:
            return fn(*args, **kwargs)
        _SCOPE.scales = {}
        try:
            return fn(*args, **kwargs)
        finally:
            _SCOPE.scales = None

    return wrapper


def _delete(parent: h5py.Group, name: str) -> None:
    """``del parent[name]``, forgetting the scales found so far (the object may have held one)."""
    del parent[name]
    cache = _scale_cache()
    if cache:
        cache.clear()


def _make_scale(group: h5py.Group, name: str, values: Sequence[Any] | np.ndarray, units: str, long_name: str) -> Any:
    """The body of :func:`ensure_scale` for a scale not in ``group`` yet; its low-level id."""
    values = np.asarray(values)
    if values.dtype.kind in "OUS":
        text = [s.decode() if isinstance(s, bytes) else str(s) for s in values]
        dsid = _new_dataset(group, name, np.array(text, dtype=object), STR)
    else:
        dsid = _new_dataset(group, name, values)
    h5py.h5ds.set_scale(dsid, name.encode())
    cache = _scale_cache()
    if cache is not None:  # the nearest scale of this name is now this one, for this group and below
        for key in [k for k in cache if k[2] == name]:
            del cache[key]
        cache[(group.id.fileno, group.name, name)] = dsid
    if values.dtype.kind in "OUS":
        _set_attr(dsid, "units", units, fresh=True)
    elif is_unit(units):
        _set_attr(dsid, "units", units, fresh=True)
        if name in STANDARD_NAMES:
            _set_attr(dsid, "standard_name", STANDARD_NAMES[name], fresh=True)
    else:  # an axis whose unit is a description (e.g. "fraction of mean aerodynamic chord")
        _set_attr(dsid, "units", "1", fresh=True)
        _set_attr(dsid, "units_description", units, fresh=True)
    _set_attr(dsid, "long_name", long_name, fresh=True)
    return dsid


# --------------------------------------------------------------------------- variables and scales


@_writer
def ensure_scale(group: h5py.Group, name: str, values: Sequence[Any] | np.ndarray, units: str, long_name: str) -> h5py.Dataset:
    """Create (or return) a 1-D dimension scale ``name`` in ``group``."""
    if name.encode() in group.id:
        return group[name]
    return h5py.Dataset(_make_scale(group, name, values, units, long_name))


def _ensure_scale(group: h5py.Group, name: str, values: Sequence[Any] | np.ndarray, units: str, long_name: str) -> None:
    """:func:`ensure_scale` without making a ``Dataset`` object of the result."""
    if name.encode() not in group.id:
        _make_scale(group, name, values, units, long_name)


def _find_scale(group: h5py.Group, name: str) -> Any:
    """The nearest dataset ``name`` in ``group`` or its ancestors, as a low-level dataset id.

    Absolute paths from the group's name upwards, tested with ``H5Lexists`` (a parent ``Group``
    object costs ~25 us to make, a failed lookup raises inside h5py); remembered for ``group``
    by the running writer (:func:`_scale_cache`)."""
    cache, where = _scale_cache(), group.name
    key = (group.id.fileno, where, name)
    hit = cache.get(key) if cache is not None else None
    if hit is not None:
        return hit
    parts = where.rstrip("/").split("/")  # "/design/pitch" -> ["", "design", "pitch"]
    for k in range(len(parts), 0, -1):
        path = ("/".join(parts[:k]) + "/" + name).encode()
        if group.id.links.exists(path):
            try:
                hit = h5py.h5d.open(group.id, path)
            except (KeyError, ValueError, RuntimeError):  # not a dataset (a group of that name)
                continue
            if cache is not None:
                cache[key] = hit
            return hit
    raise KeyError(f"no dimension scale '{name}' above {group.name}")


@_writer
def write_variable(
    group: h5py.Group, name: str, data: np.ndarray, dims: Sequence[str], units: str, long_name: str, **attrs: Any
) -> h5py.Dataset:
    """Write a dataset with its dimension scales attached (looked up in ``group`` and its parents).

    Boolean data are stored as int8 and object arrays as variable-length strings. Float data get
    ``_FillValue = NaN`` (NaN marks the points without a value), int8 flags listed in
    :data:`FLAG_MEANINGS` their ``flag_values``/``flag_meanings``, and ``units`` is written only
    when it is a unit (:func:`set_units`).
    """
    return h5py.Dataset(_write_variable(group, name, data, dims, units, long_name, **attrs))


def _write_variable(group: h5py.Group, name: str, data: np.ndarray, dims: Sequence[str], units: str, long_name: str,
                    **attrs: Any) -> Any:
    """:func:`write_variable`, returning the low-level dataset id."""
    data = np.asarray(data)
    if data.ndim != len(dims):
        raise ValueError(f"{group.name}/{name}: {data.ndim}-D data for dims {list(dims)}")
    if name.encode() in group.id:
        _delete(group, name)
    if data.dtype == bool:
        data = data.astype(np.int8)
    if data.dtype.kind in "OUS":
        dsid = _new_dataset(group, name, data.astype(object), STR)
    elif data.dtype.kind == "f":
        dsid = _new_dataset(group, name, data, fill=True)
        _set_attr(dsid, "_FillValue", np.array(np.nan, dtype=data.dtype), fresh=True)
    else:
        dsid = _new_dataset(group, name, data)
    for i, dim in enumerate(dims):
        h5py.h5ds.attach_scale(dsid, _find_scale(group, dim), i)  # low-level: the dims API costs ~10x more
    _set_attr(dsid, "units" if is_unit(units) else "element_units", units, fresh=True)  # set_units
    if data.dtype == np.int8 and name in FLAG_MEANINGS:
        _set_attr(dsid, "flag_values", np.array([0, 1], dtype=np.int8), fresh=True)
        _set_attr(dsid, "flag_meanings", FLAG_MEANINGS[name], fresh=True)
    _set_attr(dsid, "long_name", long_name, fresh=True)
    for key, value in attrs.items():
        _set_attr(dsid, key, value)
    return dsid


# --------------------------------------------------------------------------- the envelope (trim + linear)


def grid_location(env: EnvelopeData, point: int) -> str:
    """``"altitude 5000, airspeed 150"`` for a flat (C-order) grid index."""
    idx = np.unravel_index(point, env.shape)
    return ", ".join(f"{name} {values[i]:g}" for (name, values, _), i in zip(env.axes, idx))


@_writer
def grid_scales(group: h5py.Group, env: EnvelopeData, labels: Sequence[str] = ()) -> None:
    """Give ``group`` its own copies of the grid axes (and of the root ``labels`` scales), so that
    it opens on its own (xarray ``group=...``) with coordinates, not bare dimensions."""
    for name, values, unit in env.axes:
        _ensure_scale(group, name, values, unit, f"grid axis: {name}")
    root = group.file
    for name in labels:
        _ensure_scale(group, name, root[name][()].astype(object), "1", str(root[name].attrs["long_name"]))


@_writer
def write_envelope(f: h5py.File, env: EnvelopeData) -> None:
    """Write root metadata, ``/trim`` and ``/linear`` into an open (new) file."""
    _Attrs(f)["Conventions"] = CONVENTIONS
    _Attrs(f)["format"] = FORMAT
    _Attrs(f)["format_version"] = FORMAT_VERSION
    _Attrs(f)["schedgen_version"] = __version__
    _Attrs(f)["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    _Attrs(f)["model"] = env.model
    _Attrs(f)["config"] = env.config_text
    _Attrs(f)["config_sha256"] = env.config_sha256
    _Attrs(f)["axes"] = ",".join(env.axis_names)  # grid axis order, for readers that skip dimension scales
    for name, values, unit in env.axes:
        _ensure_scale(f, name, values, unit, f"grid axis: {name}")
    label_sets = (("state", env.states), ("state_wrt", env.states), ("input", env.inputs), ("output", env.outputs))
    for dim, names in label_sets:
        what = "state (derivative of)" if dim == "state" else ("state (with respect to)" if dim == "state_wrt" else dim)
        _ensure_scale(f, dim, names, "1", f"{what} names")
    for dim, names in (("state", env.states), ("input", env.inputs), ("output", env.outputs)):
        ds = _new_dataset(f, f"{dim}_units", np.array([env.units[n] for n in names], dtype=object), STR)
        h5py.h5ds.attach_scale(ds, _find_scale(f, dim), 0)
        _Attrs(ds)["units"] = "1"
        _Attrs(ds)["long_name"] = f"units of each {dim}"
    grid = env.axis_names
    trim = f.create_group("trim")
    _Attrs(trim)["long_name"] = "trim points over the envelope grid"
    grid_scales(trim, env, ["state", "input", "output"])
    _write_variable(trim, "x", env.x, [*grid, "state"], "/state_units[state]", "trimmed state vector (NaN where infeasible)")
    _write_variable(trim, "u", env.u, [*grid, "input"], "/input_units[input]", "trimmed input vector (NaN where infeasible)")
    _write_variable(trim, "y", env.y, [*grid, "output"], "/output_units[output]", "model outputs at trim (NaN where infeasible)")
    _write_variable(trim, "feasible", env.feasible.astype(np.int8), grid, "1", "1 where the point is a valid trim, else 0")
    _write_variable(trim, "reason", env.reason, grid, "1", "why the point is not a valid trim ('' where feasible)")
    _write_variable(trim, "residual", env.residual, grid, "unit of the state / s, state by state",
                   "largest absolute trim residual (accelerations) at the solution")
    _write_variable(trim, "method", env.method, grid, "1", "solver that found the trim (newton, continuation, bounded)")
    lin = f.create_group("linear")
    _Attrs(lin)["long_name"] = "linear models at the trim points: xdot = A dx + B du, y = C dx + D du (deviations from trim)"
    grid_scales(lin, env, ["state", "state_wrt", "input", "output"])
    _write_variable(lin, "A", env.A, [*grid, "state", "state_wrt"], "/state_units[state] / (/state_units[state_wrt] s)",
                   "df/dx at trim")
    _write_variable(lin, "B", env.B, [*grid, "state", "input"], "/state_units[state] / (/input_units[input] s)",
                   "df/du at trim")
    _write_variable(lin, "C", env.C, [*grid, "output", "state"], "/output_units[output] / /state_units[state]",
                   "dh/dx at trim")
    _write_variable(lin, "D", env.D, [*grid, "output", "input"], "/output_units[output] / /input_units[input]",
                   "dh/du at trim")


def decode_strings(values: Any) -> np.ndarray:
    """Variable-length strings as read by h5py (bytes) -> an object array of str, same shape."""
    # errors="replace": a damaged reason or failure text must not stop a reader (names are checked
    # as UTF-8 by schedgen.schedule.validate)
    return np.vectorize(lambda v: v.decode(errors="replace") if isinstance(v, bytes) else str(v), otypes=[object])(values)


def locked_message(path: str | Path, exc: BaseException, what: str = "schedule") -> str | None:
    """The error line when ``exc`` (raised opening ``path``) is HDF5's file lock held by another
    program writing the file -- not damage, as "truncated or corrupt?" would say -- else None."""
    text = str(exc)
    if "unable to lock file" not in text:
        return None
    return (f"{what}: '{path}' is open for writing in another program (its HDF5 file lock is held); close it there "
            "(e.g. an h5py.File opened with 'a' or 'r+') and run again")


def not_a_file(path: Path) -> str:
    """Why ``path`` is not a schedule file to read: missing, a directory, or not a regular file."""
    if not path.exists():
        if path.is_symlink():  # exists() follows the link: say why it leads nowhere
            try:
                path.resolve(strict=True)
            except RuntimeError:
                return f"schedule: '{path}' is a symbolic link loop, expected an HDF5 schedule file"
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    return f"schedule: '{path}' is a symbolic link loop, expected an HDF5 schedule file"
            return f"schedule: '{path}' is a symbolic link to '{os.readlink(path)}', which does not exist"
        return f"schedule: file '{path}' does not exist"
    kind = "a directory" if path.is_dir() else "not a regular file"
    return f"schedule: '{path}' is {kind}, expected an HDF5 schedule file"


def schedule_inputs(path: str | Path) -> list[Path]:
    """The files a command reading the schedule ``path`` depends on, which its outputs must not
    replace: the schedule and the model file(s) of its stored ``model`` reference (relative to
    the schedule's directory, as ``check`` and ``simulate`` load it). A file that cannot be read
    gives just ``[path]`` (the command's own reading reports it)."""
    from schedgen.models import model_files

    path = Path(path)
    try:
        probe_schedule(path)
        with h5py.File(path, "r") as f:
            model = f.attrs.get("model", "")
        model = model.decode(errors="replace") if isinstance(model, bytes) else str(model)
        return [path, *model_files(model, path.parent)] if model else [path]
    except Exception:  # noqa: BLE001 - not HDF5, missing, a directory ...: reported by the reader
        return [path]


def check_model_names(path: str | Path, model: Any, what: str) -> None:
    """Refuse a schedule whose ``/state``, ``/input``, ``/output`` are not the names of the model
    its stored configuration loads (a tampered file, or one whose user model file was edited):
    ``check`` and ``simulate`` re-trim and fly that model with the file's gains by these names."""
    with h5py.File(path, "r") as f:
        for label, names in (("state", model.states), ("input", model.inputs), ("output", model.outputs)):
            if label not in f:
                continue
            stored = [str(x) for x in decode_strings(f[label][()])]
            if stored != list(names):
                raise ScheduleFileError(f"{what}: '{path}' /{label} is {stored}, but model '{model.name}' of its stored "
                                        f"configuration has {list(names)}; the file was changed or the model was edited")


def reason_pattern(text: str) -> str:
    """A stored reason with its numbers masked as ``#``: the key that counts reasons by kind."""
    return re.sub(r"-?\d+(\.\d+)?(e[-+]?\d+)?", "#", text).strip()


def _labels(f: h5py.File, name: str) -> list[str]:
    return list(decode_strings(f[name][()]))


#: Files :func:`probe_schedule` read: (real path, inode, size, mtime) -> the error line ('' if none).
_PROBED: dict[tuple[str, int, int, int], str] = {}
#: Larger files are not probed (their double read would cost more than it guards).
PROBE_MAX_BYTES = 512_000_000


def probe_schedule(path: str | Path) -> None:
    """Read every dataset and attribute of ``path`` once in a forked child process, before this
    process touches the file with HDF5.

    Some damage -- a flipped byte in an object header or in the heap that holds the
    variable-length strings -- makes the HDF5 library crash (SIGSEGV) instead of raising: that
    crash ends the child, and here it is one error line. Damage in a dataset the validation does
    not read (a unit list, a reason) is an HDF5 error in the child, also one line here, before any
    command has computed anything. Not done where ``fork`` is unavailable, in a process running
    other threads (forking those is unsafe), for a file larger than :data:`PROBE_MAX_BYTES`, with
    ``SCHEDGEN_PROBE=0`` in the environment (it costs about 0.1 s per file), or twice for the same
    unchanged file; a file that cannot be opened is left to the readers (they say why: locked, not
    HDF5 ...). External and soft links are not followed.

    Raises
    ------
    ScheduleFileError
        The HDF5 library crashed reading the file, or could not read part of it.
    """
    import stat
    import threading
    import time

    if not hasattr(os, "fork") or threading.active_count() > 1 or os.environ.get("SCHEDGEN_PROBE", "1") == "0":
        return
    try:
        st = os.stat(path)
    except OSError:
        return  # the reader says why
    key = (os.path.realpath(path), st.st_ino, st.st_size, st.st_mtime_ns)
    if not stat.S_ISREG(st.st_mode) or st.st_size > PROBE_MAX_BYTES or _PROBED.get(key) == "":
        return
    if key in _PROBED:
        raise ScheduleFileError(_PROBED[key])
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child (its coverage is not collected)
        code = 0
        try:
            os.close(r)
            import faulthandler

            faulthandler.disable()  # a crash here is reported by the parent, not as a Python dump
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 2)
            problem = _read_everything(path)
            if problem:
                os.write(w, problem.encode("utf-8", "replace")[:2000])
                code = 3
        except BaseException:  # noqa: BLE001 - anything else is the readers' to report
            pass
        os._exit(code)  # no atexit handlers: the parent's open files are the parent's
    os.close(w)
    deadline = time.monotonic() + 120.0
    status = None
    while status is None:
        done, st_ = os.waitpid(pid, os.WNOHANG)
        if done:
            status = st_
        elif time.monotonic() > deadline:  # a very slow file system: leave the file to the readers
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            os.close(r)
            return
        else:
            time.sleep(0.002)
    with os.fdopen(r, "rb") as fh:
        problem = fh.read().decode("utf-8", "replace")
    message = ""
    if os.WIFSIGNALED(status):
        message = (f"schedule: '{path}' is corrupt: the HDF5 library crashed reading it (signal {os.WTERMSIG(status)}); "
                   "write it again with schedgen")
    elif os.WIFEXITED(status) and os.WEXITSTATUS(status) == 3 and problem:
        message = f"schedule: '{path}' cannot be read (truncated or corrupt?): {problem}"
    _PROBED[key] = message
    if message:
        raise ScheduleFileError(message)


def _read_everything(path: str | Path) -> str:
    """Every dataset of the file (those no larger than the file: the readers refuse the others
    before reading them), every attribute name and the groups' attribute values; ``"/name:
    error"`` of the first that cannot be read, ``""`` if all can. A file HDF5 cannot open raises
    (the readers report that)."""
    limit = 2 * os.stat(path).st_size + 65536
    # on h5py's low-level API (a high-level object per dataset cost ~0.3 ms: 0.2 s for a
    # schedule of 600 datasets, paid by every command that opens one)
    with h5py.File(path, "r") as f:
        found: list[str] = []

        def attributes(oid: Any, values: bool) -> None:
            for k in range(h5py.h5a.get_num_attrs(oid)):
                attr = h5py.h5a.open(oid, index=k)  # its header: the name, type and space
                try:
                    if values and attr.shape is not None:  # (None: an empty attribute, no value)
                        out = np.empty(attr.shape, dtype=attr.dtype)
                        attr.read(out)
                finally:
                    attr.close()

        def visit(name: bytes) -> Any:
            try:
                oid = h5py.h5o.open(f.id, name)
                try:
                    if isinstance(oid, h5py.h5d.DatasetID):
                        attributes(oid, False)  # the names walk every attribute header; the values
                        dtype = oid.dtype       # are units and scale references, 80 % of the cost
                        shape = oid.shape  # (None: an empty dataset, no values)
                        if shape is not None and int(np.prod(shape, dtype=np.int64)) * dtype.itemsize <= limit:
                            out = np.empty(shape, dtype=dtype)
                            if out.size:
                                oid.read(h5py.h5s.ALL, h5py.h5s.ALL, out)
                    elif isinstance(oid, h5py.h5g.GroupID):
                        attributes(oid, True)  # a group's attributes: the provenance, the config text
                finally:
                    oid.close()
            except Exception as exc:  # noqa: BLE001 - HDF5's errors of a damaged object
                found.append(f"/{name.decode(errors='replace')}: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}")
                return True  # stop the walk
            return None

        try:
            attributes(f.id, True)
            h5py.h5o.visit(f.id, visit)
        except Exception as exc:  # noqa: BLE001 - a damaged group met by the walk itself
            found.append(f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}")
        return found[0] if found else ""


@contextlib.contextmanager
def damaged_as_error(path: str | Path) -> Iterator[None]:
    """HDF5's errors while reading a validated file (damage in a dataset validation does not read:
    a unit list, a reason) as one :class:`ScheduleFileError` line naming the file."""
    from schedgen.errors import SchedgenError

    try:
        yield
    except SchedgenError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise ScheduleFileError(f"schedule: '{path}' cannot be read (truncated or corrupt?): {type(exc).__name__}: "
                                f"{' '.join(str(exc).split())[:300]}") from None


def check_schedule_file(path: str | Path) -> None:
    """Raise :class:`ScheduleFileError` unless ``path`` is a readable schedgen schedule that holds
    to the contract (:func:`schedgen.schedule.validate.validate_schedule`)."""
    path = Path(path)
    if not path.is_file():
        raise ScheduleFileError(not_a_file(path))
    probe_schedule(path)
    from schedgen.schedule.validate import validate_schedule

    try:
        with h5py.File(path, "r") as f:
            validate_schedule(f, path)  # the whole contract: shapes, axes, flags, finite gains
    except OSError as exc:
        raise ScheduleFileError(locked_message(path, exc) or
                                f"schedule: '{path}' is not a readable HDF5 file (truncated or corrupt?): {exc}") from exc


def read_envelope(path: str | Path) -> EnvelopeData:
    """Read what :func:`write_envelope` wrote (the design stage needs only feasible and linear).

    Raises
    ------
    ScheduleFileError
        If the file is missing, not HDF5, or not a schedgen schedule.
    """
    check_schedule_file(path)
    try:
        return _read_envelope(path)
    except (OSError, KeyError, ValueError) as exc:
        raise ScheduleFileError(f"schedule: '{path}' cannot be read (truncated or damaged?): {exc}") from exc


def _read_envelope(path: str | Path) -> EnvelopeData:
    with h5py.File(path, "r") as f:
        axes_names = [a for a in str(f.attrs["axes"]).split(",") if a]
        axes = [(a, f[a][()], str(f[a].attrs.get("units", ""))) for a in axes_names]
        states, inputs = _labels(f, "state"), _labels(f, "input")
        outputs = _labels(f, "output") if "output" in f else []
        units = {}
        for dim, names in (("state", states), ("input", inputs), ("output", outputs)):
            if f"{dim}_units" in f:
                units.update(zip(names, [s.decode() if isinstance(s, bytes) else s for s in f[f"{dim}_units"][()]]))
        shape = tuple(len(a[1]) for a in axes)
        trim, lin = f["trim"], f["linear"]

        def get(g: h5py.Group, name: str, fallback_shape: tuple[int, ...]) -> np.ndarray:
            return g[name][()] if name in g else np.full(fallback_shape, np.nan)

        def strings(g: h5py.Group, name: str) -> np.ndarray:
            if name not in g:
                return np.full(shape, "", dtype=object)
            return decode_strings(g[name][()])

        return EnvelopeData(
            axes=axes, states=states, inputs=inputs, outputs=outputs, units=units, long_names={},
            x=get(trim, "x", (*shape, len(states))), u=get(trim, "u", (*shape, len(inputs))),
            y=get(trim, "y", (*shape, len(outputs))), feasible=trim["feasible"][()].astype(np.int8),
            reason=strings(trim, "reason"), residual=get(trim, "residual", shape), method=strings(trim, "method"),
            A=lin["A"][()], B=lin["B"][()],
            C=get(lin, "C", (*shape, len(outputs), len(states))), D=get(lin, "D", (*shape, len(outputs), len(inputs))),
            model=str(f.attrs.get("model", "")), config_text=str(f.attrs.get("config", "")),
            config_sha256=str(f.attrs.get("config_sha256", "")),
        )


# --------------------------------------------------------------------------- design


def _provenance(group: h5py.Group, env: EnvelopeData, config_text: str | None) -> None:
    """Record which config a stage used (it may differ from the root one: ``--config``)."""
    import hashlib

    text = env.config_text if config_text is None else config_text
    _Attrs(group)["config"] = text
    _Attrs(group)["config_sha256"] = hashlib.sha256(text.encode()).hexdigest()
    _Attrs(group)["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    _Attrs(group)["schedgen_version"] = __version__


def _unit_labels(group: h5py.Group, dim: str, names: Sequence[str], units: dict[str, str], what: str) -> None:
    _ensure_scale(group, dim, list(names), "1", f"{what} names")
    ds = _new_dataset(group, f"{dim}_units", np.array([units.get(n, "") for n in names], dtype=object), STR)
    h5py.h5ds.attach_scale(ds, _find_scale(group, dim), 0)
    _Attrs(ds)["units"] = "1"
    _Attrs(ds)["long_name"] = f"units of each {what}"


def _design_id(g: h5py.Group) -> str:
    """Digest of a design group's gains and provenance: what its margins were computed from."""
    import hashlib

    h = hashlib.sha256(str(g.attrs.get("config_sha256", "")).encode())
    for k in ("K_I", "K_Px", "K_Pxref", "designed"):
        h.update(np.ascontiguousarray(g[k][()]).tobytes())
    return h.hexdigest()


def design_ids(f: h5py.File) -> dict[str, str]:
    """``/design/<loop>`` -> its ``design_id`` (a digest of gains, flags and config): what a stage
    that read the designs compares before writing results computed from them."""
    top = f.get("design")
    if not isinstance(top, h5py.Group):
        return {}
    return {n: str(g.attrs.get("design_id", "")) for n, g in top.items() if isinstance(g, h5py.Group)}


@_writer
def refresh_design_ids(f: h5py.File) -> None:
    """Recompute every ``/design/<loop>`` ``design_id`` and copy it to ``/margins/<loop>``.

    A streamed run lays the groups out before their regions are filled, so the digest taken at
    layout time is of the stand-ins; this takes it again once every region is written.
    """
    for name, g in (f["design"].items() if "design" in f else ()):
        if isinstance(g, h5py.Group) and "K_I" in g:
            _Attrs(g)["design_id"] = _design_id(g)
            m = f.get(f"margins/{name}")
            if isinstance(m, h5py.Group):
                _Attrs(m)["design_id"] = g.attrs["design_id"]


def _same_envelope(f: h5py.File, env: EnvelopeData, stage: str) -> None:
    """Refuse to add results computed from ``env`` to a file whose envelope is another one (it
    was replaced, e.g. by a 'schedgen trim -o' of the same file, while the stage ran)."""
    root = f.attrs.get("config_sha256")
    if root is not None and env.config_sha256 and str(root) != env.config_sha256:
        raise ScheduleFileError(f"{stage}: the envelope of the schedule was replaced by another command while this one "
                                f"ran (its config_sha256 changed); run 'schedgen {stage}' again (the file is unchanged)")


def check_loop_names(f: h5py.File, names: Sequence[str]) -> None:
    """Refuse loop ``names`` to be designed into ``f`` when one differs from a loop already in
    the file only in case or '-'/'_' (a ``--config`` loop 'Pitch' next to the file's 'pitch':
    export-c could never export both, see :func:`schedgen._validate.name_key`).

    Parameters
    ----------
    f : h5py.File
        The schedule, open.
    names : sequence of str
        The loops about to be designed (a loop of the same name is replaced, not a clash).

    Raises
    ------
    ScheduleFileError
        Naming both loops.
    """
    from schedgen._validate import name_key

    top = f.get("design")
    if not isinstance(top, h5py.Group):
        return
    for name in names:
        twin = next((old for old in top if old != name and name_key(old) == name_key(name)), None)
        if twin is not None:
            raise ScheduleFileError(f"design: loop '{name}' differs from the file's loop '{twin}' only in case or "
                                    f"'-'/'_'; use the name '{twin}' to replace it, or another name (the file is unchanged)")


@_writer
def write_design(f: h5py.File, env: EnvelopeData, designs: Sequence[Any], control_law: str,
                 config_text: str | None = None) -> list[str]:
    """Write one ``/design/<loop>`` group per design, replacing exactly those loops.

    ``designs``: :class:`schedgen.design.grid.LoopDesign`. Other loops already in the file are
    kept; the margins of a replaced loop are removed unless the new design is identical to the one
    they were computed for (same ``design_id``: gains, flags and config digest).
    Gains are grid-shaped: ``K_I`` (*grid, loop_input, loop_output), ``K_Px`` (*grid,
    loop_input, loop_state), ``K_Pxref`` (*grid, loop_input, ref_state).

    Returns
    -------
    list of str
        One ``note: removed ...`` line per group removed.
    """
    _same_envelope(f, env, "design")
    notes: list[str] = []
    new = [d.result.name for d in designs]
    if "design" in f:
        top = f["design"]
        check_loop_names(f, new)  # checked again here: another command may have added a loop meanwhile
        for name in new:
            if name in top:
                _delete(top, name)
        for name in list(top):  # a loop designed on another envelope no longer matches /trim and /linear
            upstream = top[name].attrs.get("trim_config_sha256") if isinstance(top[name], h5py.Group) else None
            if upstream is not None and str(upstream) != env.config_sha256:
                _delete(top, name)
                notes.append(f"note: removed /design/{name}: it was designed on another envelope "
                             "(trim config digest differs); run 'schedgen design' with a config that has it")
                if "margins" in f and name in f["margins"]:
                    _delete(f["margins"], name)
        listed = [n for n in str(top.attrs.get("loops", "")).split(",") if n and n in top]
        kept = listed + [n for n in top if n not in listed]
    else:
        top = f.create_group("design")
        kept = []
    # margins of a replaced loop stay only if the new design is the one they were computed for
    # (same gains and config digest: re-running 'design' unchanged must not discard them)
    old_ids = {name: str(f["margins"][name].attrs.get("design_id", "")) for name in new
               if "margins" in f and isinstance(f["margins"].get(name), h5py.Group)}
    _Attrs(top)["control_law"] = control_law
    _Attrs(top)["long_name"] = "model-following LQR PI designs, one group per loop"
    _Attrs(top)["loops"] = ",".join(kept + new)
    _provenance(top, env, config_text)
    grid, shape = env.axis_names, env.shape
    units = dict(env.units)
    for d in designs:
        res = d.result
        g = top.create_group(res.name)
        _Attrs(g)["control_law"] = control_law
        _provenance(g, env, config_text)  # per loop: loops of different configs may share the file
        _Attrs(g)["trim_config_sha256"] = env.config_sha256  # the upstream the design was computed from
        grid_scales(g, env)
        ref_units = {}
        for name in res.ref_states:
            # labels are "<y>_ref", "<y>_ref_dot" (second order), "e_<y>_ref" (lqr_servo integrator)
            base, per_s = (name[:-8], True) if name.endswith("_ref_dot") else (name[:-4], False)
            if base.startswith("e_") and base[2:] in res.loop_outputs:
                unit, per_s = units.get(base[2:], ""), False
                unit = f"{unit} s" if unit else "s"
            else:
                unit = units.get(base, "")
            ref_units[name] = f"{unit}/s" if per_s else unit
        _unit_labels(g, "loop_state", res.loop_states, units, "loop plant state")
        _ensure_scale(g, "loop_state_wrt", list(res.loop_states), "1", "loop plant state (with respect to) names")
        _unit_labels(g, "loop_input", res.loop_inputs, units, "loop input")
        _unit_labels(g, "loop_output", res.loop_outputs, units, "regulated output")
        _unit_labels(g, "command", [f"{y}_cmd" for y in res.loop_outputs],
                     {f"{y}_cmd": units.get(y, "") for y in res.loop_outputs}, "command (one per regulated output)")
        _unit_labels(g, "ref_state", res.ref_states, ref_units, "reference-model state")
        _ensure_scale(g, "ref_state_wrt", list(res.ref_states), "1", "reference-model state (with respect to) names")
        servo = [f"e_{y}" for y in res.loop_outputs] + list(res.loop_states)
        _ensure_scale(g, "servo_state", servo, "1", "servomechanism extended state (e_yI, x_p) names")
        _ensure_scale(g, "servo_state_wrt", servo, "1", "servomechanism extended state (with respect to) names")
        n_poles = res.poles.shape[-1]
        _ensure_scale(g, "pole", np.arange(n_poles), "1", "closed-loop pole index (sorted by real part)")

        def grid_shaped(a: np.ndarray) -> np.ndarray:
            return np.asarray(a).reshape(*shape, *np.asarray(a).shape[1:])

        def put(name: str, data: np.ndarray, dims: list[str], unit: str, long_name: str) -> None:
            _write_variable(g, name, grid_shaped(data), [*grid, *dims], unit, long_name)

        put("K_I", res.K_I, ["loop_input", "loop_output"], "loop_input_units[loop_input] / (loop_output_units[loop_output] s)",
            "integral gain on the integrated tracking error e_yI")
        put("K_Px", res.K_Px, ["loop_input", "loop_state"], "loop_input_units[loop_input] / loop_state_units[loop_state]",
            "proportional gain on the plant state deviation from trim")
        put("K_Pxref", res.K_Pxref, ["loop_input", "ref_state"], "loop_input_units[loop_input] / ref_state_units[ref_state]",
            "feedforward gain on the reference-model state")
        put("A_ref", res.A_ref, ["ref_state", "ref_state_wrt"], "1/s", "reference model state matrix")
        put("B_ref", res.B_ref, ["ref_state", "command"], "ref_state_units[ref_state] / (command_units[command] s)", "reference model command input matrix")
        put("C_ref", res.C_ref, ["loop_output", "ref_state"], "loop_output_units[loop_output] / ref_state_units[ref_state]", "reference model output matrix")
        put("D_ref", res.D_ref, ["loop_output", "command"], "1", "reference model feedthrough")
        put("poles_real", res.poles.real, ["pole"], "1/s", "closed-loop poles, real part (eig of A~ - B~K)")
        put("poles_imag", res.poles.imag, ["pole"], "rad/s", "closed-loop poles, imaginary part")
        put("riccati_residual", res.riccati_residual, [], "1", "relative residual of the CARE (30.25)")
        put("designed", res.designed.astype(np.int8), [], "1", "1 where a design exists and was computed")
        put("reason", np.array(res.reason, dtype=object), [], "1", "why no design ('' where designed)")
        put("A_cl", res.A_cl, ["servo_state", "servo_state_wrt"], "1/s",
            "ideal closed loop of the servomechanism design, A~ - B~K (30.84-30.86)")
        put("B_cl", res.B_cl, ["servo_state", "command"], "1", "command input of the ideal closed loop")
        put("K_servo", res.K_servo, ["loop_input", "servo_state"], "loop_input_units[loop_input] / (unit of servo_state)", "servomechanism gain (K_I, K_Px)")
        for name, data, dims in (("A_p", d.A_p, ["loop_state", "loop_state_wrt"]), ("B_p", d.B_p, ["loop_state", "loop_input"]),
                                 ("C_p", d.C_p, ["loop_output", "loop_state"]), ("D_p", d.D_p, ["loop_output", "loop_input"])):
            put(name, data, dims, f"{dims[0]}_units[{dims[0]}] / {dims[1]} unit" + (" / s" if name in ("A_p", "B_p") else ""), f"design plant {name[0]} matrix (deviations from trim)")
        for name, data, dims in (("x_trim", d.x_trim, ["loop_state"]), ("u_trim", d.u_trim, ["loop_input"]),
                                 ("y_trim", d.y_trim, ["loop_output"])):
            put(name, data, dims, f"{dims[0]}_units[{dims[0]}]", f"trim value of the loop's {dims[0].split('_')[1]}s")
        if getattr(d, "tune", None) is not None:
            _write_tune(g, d.tune, put)
        if getattr(d, "adaptive", None) is not None:
            write_adaptive(g, env, d.adaptive, servo, units)
        _Attrs(g)["design_id"] = _design_id(g)
    for name, old_id in old_ids.items():
        if old_id != str(top[name].attrs["design_id"]):
            _delete(f["margins"], name)
            notes.append(f"note: removed /margins/{name}: it was computed for the design this command replaced; "
                         "run 'schedgen margins' to recompute it")
    if "margins" in f and not len(f["margins"]):
        _delete(f, "margins")
    return notes


def _write_tune(g: h5py.Group, tune: Any, put: Any) -> None:
    """The ``[design.tune]`` outcome of one loop (:class:`schedgen.design.tune.TuneResult`) into its group."""
    from schedgen.design.tune import TUNE_FIELDS

    _Attrs(g)["tune_goals"] = tune.goals
    for dim in ("loop_output", "loop_input"):
        _ensure_scale(g, f"{dim}_wrt", [str(v.decode() if isinstance(v, bytes) else v) for v in g[dim][()]], "1",
                     f"{dim.replace('_', ' ')} (with respect to) names")
    put("weights_integral", tune.weights_integral, ["loop_output", "loop_output_wrt"], "1 / (loop_output unit * s)^2",
        "integral weight Q_I used at this point (CARE 30.25; tuned)")
    put("weights_state", tune.weights_state, ["loop_state", "loop_state_wrt"], "1 / loop_state unit^2",
        "state weight Q_x used at this point (weights.state x state_scale)")
    put("weights_input", tune.weights_input, ["loop_input", "loop_input_wrt"], "1 / loop_input unit^2",
        "input weight R used at this point")
    put("state_scale", tune.state_scale, [], "1", "multiplier applied to weights.state")
    for name, (unit, long_name) in TUNE_FIELDS.items():
        data = _tune_values(tune, name)
        dims = {1: [], 2: ["loop_output"], 3: ["loop_output", "loop_input"]}[data.ndim]
        put(name, data, dims, unit, long_name)


def _tune_values(tune: Any, name: str) -> np.ndarray:
    """A TuneResult field as stored: reasons as text ('' for None), the goal flags as int8."""
    data = np.asarray(getattr(tune, name))
    if data.dtype.kind == "O":
        return np.array(["" if v is None else str(v) for v in data], dtype=object)
    return data.astype(np.int8) if name in ("tuned", "margins_met") else data


def read_design_groups(path: str | Path, loops: Sequence[str], command: str = "margins") -> dict[str, dict[str, Any]]:
    """Every dataset of ``/design/<loop>`` for the named loops (strings decoded, labels as lists).

    ``command`` names the caller in the error messages.

    Raises
    ------
    DesignError
        If the file has no design, or not for one of the loops.
    """
    from schedgen.errors import DesignError

    check_schedule_file(path)
    out: dict[str, dict[str, Any]] = {}
    with damaged_as_error(path), h5py.File(path, "r") as f:
        if "design" not in f:
            raise DesignError(f"{command}: '{path}' has no /design group; run 'schedgen design' first")
        for name in loops:
            if name not in f["design"]:
                raise DesignError(f"{command}: '{path}' has no /design/{name}; run 'schedgen design' with this config first")
            g = f["design"][name]
            data: dict[str, Any] = {}
            for key, ds in g.items():
                if not isinstance(ds, h5py.Dataset):  # e.g. the adaptive/ subgroup
                    continue
                value = ds[()]
                data[key] = decode_strings(value) if value.dtype.kind in "OS" else value
            for dim in ("loop_state", "loop_input", "loop_output"):
                data[dim] = list(data[dim])
            out[name] = data
    return out


# --------------------------------------------------------------------------- margins


@_writer
def write_margins(f: h5py.File, env: EnvelopeData, designs: Sequence[Any], results: Sequence[Any], spec: Any,
                  fields: dict[str, tuple[str, str]], config_text: str | None = None) -> list[str]:
    """Write one ``/margins/<loop>`` group per result, replacing exactly those loops.

    ``results``: :class:`schedgen.analysis.margins.MarginResult`. Margins of other loops already
    in the file are kept when they were computed with the same requirement, actuators, sensors
    and delays (the ``/margins`` attributes describe every group); otherwise they are removed.
    Each group records the ``design_id`` of the design it was computed for.

    Returns
    -------
    list of str
        One ``note: removed ...`` line per group removed.
    """
    notes: list[str] = []
    spec_attrs = {
        "gain_margin_requirement_db": spec.requirements.gain_margin_db,
        "phase_margin_requirement_deg": spec.requirements.phase_margin_deg,
        "disk_skew": spec.disk_skew,
        "actuators": "; ".join(f"{k}: {v}" for k, v in spec.actuators.items()) or "ideal",
        "delays_s": "; ".join(f"{k}: {v}" for k, v in spec.delays.items()) or "none",
        "sensors": "; ".join(f"{k}: {v}" for k, v in spec.sensors.items()) or "ideal",
        "sensor_delays_s": "; ".join(f"{k}: {v}" for k, v in spec.sensor_delays.items()) or "none",
    }
    _same_envelope(f, env, "margins")
    for d in designs:  # the gains analysed must be the ones stored now (not replaced meanwhile)
        g = f.get(f"design/{d.result.name}")
        stored = None if g is None or "K_I" not in g else np.asarray(g["K_I"][()]).reshape(np.shape(d.result.K_I))
        if stored is None or not np.array_equal(stored, np.asarray(d.result.K_I), equal_nan=True):
            raise ScheduleFileError(f"margins: /design/{d.result.name} of '{f.filename}' was replaced by another command "
                                    "while the margins were computed; run 'schedgen margins' again (the file is unchanged)")
    new = [d.result.name for d in designs]
    if "margins" in f:
        top = f["margins"]
        same_spec = all(str(top.attrs.get(k, "")) == str(v) for k, v in spec_attrs.items())
        for name in list(top):
            if name in new:
                _delete(top, name)
            elif not same_spec:
                _delete(top, name)
                notes.append(f"note: removed /margins/{name}: it was computed with another [margins] section "
                             "(requirement, actuators, sensors or delays); run 'schedgen margins' with a config "
                             "that designs it to recompute it")
            elif str(top[name].attrs.get("design_id", "")) != str(f.get(f"design/{name}", top).attrs.get("design_id", "")) \
                    or f"design/{name}" not in f:
                _delete(top, name)
                notes.append(f"note: removed /margins/{name}: it was computed for another design of that loop; "
                             "run 'schedgen margins' to recompute it")
    else:
        top = f.create_group("margins")
    _Attrs(top)["long_name"] = "stability margins at the plant input and output break points, one group per loop"
    _provenance(top, env, config_text)
    for k, v in spec_attrs.items():
        _Attrs(top)[k] = v
    grid, shape = env.axis_names, env.shape
    for d, res in zip(designs, results):
        g = top.create_group(d.result.name)
        _provenance(g, env, config_text)
        design_group = f.get(f"design/{d.result.name}")
        if design_group is not None and "design_id" in design_group.attrs:
            _Attrs(g)["design_id"] = design_group.attrs["design_id"]  # the upstream these margins belong to
        grid_scales(g, env)
        _ensure_scale(g, "loop_input", list(d.result.loop_inputs), "1", "loop input names (break points at the plant input)")
        _ensure_scale(g, "loop_state", list(d.result.loop_states), "1", "measured plant state names (break points at the plant output)")
        for name, (unit, long_name) in fields.items():
            data = np.asarray(getattr(res, name))
            dims = [*grid] + (["loop_input"] if name.startswith("input_") else ["loop_state"] if name.startswith("output_") else [])
            data = data.reshape(*shape, *data.shape[1:])
            if name in ("stable", "meets_requirements"):
                data = data.astype(np.int8)
            _write_variable(g, name, data, dims, unit, long_name)
        write_failures(g, env, res.failures)
    return notes


@_writer
def write_failures(g: h5py.Group, env: EnvelopeData, failures: Sequence[Any]) -> None:
    """(Re)write ``failures`` of one ``/margins/<loop>`` group: one located line per failure."""
    for name in ("failures", "failure"):
        if name in g:
            _delete(g, name)
    lines = [f"{grid_location(env, x.point)}: {str(x).split(': ', 1)[1]}" for x in failures]
    ds = _new_dataset(g, "failures", np.array(lines, dtype=object), STR)
    _ensure_scale(g, "failure", np.arange(len(lines)), "1", "failure index")
    h5py.h5ds.attach_scale(ds, _find_scale(g, "failure"), 0)
    _Attrs(ds)["units"] = "1"
    _Attrs(ds)["long_name"] = "requirement failures, one line each, located by grid axis values"


# --------------------------------------------------------------------------- streamed writing


def _region_sources(env: Any, designs: Sequence[Any], margins: Sequence[Any]) -> dict[str, Any]:
    """Every grid-shaped dataset path and the per-point array it holds (the layout's rule: a
    dataset is named after the field of the object it comes from; ``poles`` is split into
    ``poles_real`` and ``poles_imag``)."""
    out: dict[str, Any] = {}
    for name in ("x", "u", "y", "feasible", "reason", "residual", "method"):
        out[f"trim/{name}"] = getattr(env, name)
    for name in ("A", "B", "C", "D"):
        out[f"linear/{name}"] = getattr(env, name)
    for d in designs:
        res, loop = d.result, d.result.name
        for fld in res.__dataclass_fields__:
            value = getattr(res, fld)
            if fld == "poles":
                out[f"design/{loop}/poles_real"], out[f"design/{loop}/poles_imag"] = value.real, value.imag
            elif isinstance(value, (np.ndarray, list)) and fld not in ("loop_states", "loop_inputs", "loop_outputs", "ref_states"):
                out[f"design/{loop}/{fld}"] = value
        for fld in ("A_p", "B_p", "C_p", "D_p", "x_trim", "u_trim", "y_trim"):
            out[f"design/{loop}/{fld}"] = getattr(d, fld)
        if getattr(d, "tune", None) is not None:
            from schedgen.design.tune import TUNE_FIELDS

            for fld in ("weights_integral", "weights_state", "weights_input", "state_scale", *TUNE_FIELDS):
                out[f"design/{loop}/{fld}"] = _tune_values(d.tune, fld)
        if getattr(d, "adaptive", None) is not None:
            for fld in ADAPTIVE_GRID_FIELDS:
                out[f"design/{loop}/adaptive/{fld}"] = getattr(d.adaptive.design, fld)
    for d, res in zip(designs, margins):
        for fld in res.__dataclass_fields__:
            value = getattr(res, fld)
            if isinstance(value, np.ndarray):
                out[f"margins/{d.result.name}/{fld}"] = value
    return out


def grid_datasets(f: h5py.File, shape: tuple[int, ...]) -> list[str]:
    """Paths of the datasets of ``f`` whose leading dimensions are the grid ``shape``."""
    found: list[str] = []
    first = str(f.attrs["axes"]).split(",")[0]

    def visit(name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset) and obj.ndim >= len(shape) and obj.shape[: len(shape)] == shape \
                and len(obj.dims[0]) and obj.dims[0][0].name.endswith("/" + first):
            found.append(name)

    f.visititems(visit)
    return found


def write_region(f: h5py.File, index: tuple[Any, ...], env: Any, designs: Sequence[Any], margins: Sequence[Any]) -> None:
    """Write one chunk's results into the grid region ``index`` of a file whose datasets exist.

    ``env`` is the chunk's :class:`EnvelopeData` (grid-shaped over the chunk), ``designs`` and
    ``margins`` its per-loop results (flat over the chunk's points, in C order of the region).
    The file was laid out beforehand by :func:`write_envelope`, :func:`write_design` and
    :func:`write_margins` on full-grid placeholders; :func:`check_region_coverage` verifies that
    every grid dataset they made is written here.
    """
    cshape = env.feasible.shape
    for path, value in _region_sources(env, designs, margins).items():
        ds = f[path]
        data = np.asarray(value, dtype=object) if isinstance(value, list) else np.asarray(value)
        data = data.reshape(*cshape, *data.shape[1:]) if data.shape[: len(cshape)] != cshape else data
        if data.dtype == bool:
            data = data.astype(np.int8)
        ds[index] = data


def check_region_coverage(f: h5py.File, env: Any, designs: Sequence[Any], margins: Sequence[Any]) -> None:
    """Raise ``RuntimeError`` if a grid dataset of ``f`` is not written by :func:`write_region`."""
    covered = set(_region_sources(env, designs, margins))
    missing = [p for p in grid_datasets(f, env.feasible.shape) if p not in covered]
    if missing:
        raise RuntimeError(f"streamed write does not cover datasets {missing}")


# --------------------------------------------------------------------------- simulation


def _scenario_text(sc: Any) -> dict[str, Any]:
    def sig(s: Any) -> str:
        if s.kind == "table":
            return f"table(times={list(s.times)}, values={list(s.values)})"
        extra = f", width {s.width:g}" if s.kind != "step" else ""
        rep = f", repeat {s.repeat:g}" if s.repeat else ""
        return f"{s.kind}(amplitude {s.amplitude:g}, start {s.start:g}{extra}{rep})"

    where = sc.where if isinstance(sc.where, str) else "; ".join(", ".join(f"{k}={v:g}" for k, v in p.items()) for p in sc.where)
    req = sc.requirements
    return {
        "type": sc.kind, "where": where, "duration_s": sc.duration, "rate_hz": sc.rate, "max_step_s": sc.max_step,
        "holes": sc.holes, "method": sc.method,
        "commands": "; ".join(f"{y}: " + " + ".join(sig(s) for s in sigs) for y, sigs in sc.commands.items()) or "none",
        "inputs": "; ".join(f"{u}: trim + " + " + ".join(sig(s) for s in sigs) for u, sigs in sc.inputs.items()) or "trim",
        "rise_time_ratio_requirement": req.rise_time_ratio if req.rise_time_ratio is not None else np.nan,
        "tracking_error_requirement": req.tracking_error if req.tracking_error is not None else np.nan,
        **_controller_text(sc),
    }


def _controller_text(sc: Any) -> dict[str, Any]:
    """``controller`` (baseline | adaptive), its twin's group and the uncertainty, as attributes."""
    ctl = tuple(getattr(sc, "controllers", ("baseline",)))
    out: dict[str, Any] = {"controller": ctl[0]}
    if ctl[0] == "adaptive" and sc.name.endswith("_adaptive"):
        out["baseline_scenario"] = sc.name[: -len("_adaptive")]
    unc = getattr(sc, "uncertainty", None)
    if unc is not None:
        out["effectiveness"] = "; ".join(f"{k}: {v:g}" for k, v in unc.effectiveness.items()) or "nominal"
        out["matched"] = "; ".join(f"{u}: " + " + ".join(f"{c:g} {a if b is None else f'abs({a})*{b}'}" for a, b, c in terms)
                                   for u, terms in unc.matched.items()) or "none"
        out["noise"] = "; ".join(f"{k}: +-{v:g}" for k, v in unc.noise.items()) or "none"
        out["noise_seed"] = int(unc.seed)
    return out


def _unit_of(kind: str, dim: str | None) -> str:
    if kind == "output":
        return "see regulated_output_units"
    if kind == "state":
        return "see state_units"
    return {"": "1"}.get(kind, kind)


@_writer
def write_simulation(f: h5py.File, results: Sequence[Any], metrics: dict[str, tuple[str | None, str, str]],
                     config_text: str, anti_windup: str = "", keep_others: bool = False) -> None:
    """Replace ``/simulation`` with one group per scenario (``results``: :class:`schedgen.analysis.simulate.ScenarioResult`).

    With ``keep_others`` only the groups of these scenarios are replaced and the file's other
    scenarios stay (``schedgen simulate --scenario``).

    Grid-shaped over the axes for ``where = "nodes"``, over a ``point`` dimension (with one
    coordinate variable per axis, named in each variable's ``coordinates`` attribute) otherwise;
    ``history/`` holds the chosen points' time histories over ``(history_point, time, ...)``.
    """
    import hashlib

    if "simulation" in f and not keep_others:
        _delete(f, "simulation")
    top = f.require_group("simulation")
    for res in results:
        if res.scenario.name in top:
            _delete(top, res.scenario.name)
    _Attrs(top)["long_name"] = "closed-loop simulations of the scheduled law on the nonlinear model, one group per scenario"
    _Attrs(top)["config"] = config_text
    _Attrs(top)["config_sha256"] = hashlib.sha256(config_text.encode()).hexdigest()
    _Attrs(top)["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    _Attrs(top)["schedgen_version"] = __version__
    _Attrs(top)["anti_windup"] = anti_windup
    _Attrs(top)["scenarios"] = ",".join(dict.fromkeys([*[n for n in top if n not in {r.scenario.name for r in results}],
                                                     *[r.scenario.name for r in results]]))
    for res in results:
        sc, pts = res.scenario, res.points
        g = top.create_group(sc.name)
        for key, value in _scenario_text(sc).items():
            _Attrs(g)[key] = value
        _Attrs(g)["seconds"] = res.seconds
        names = [a for a, _, _ in pts.axes]
        for name, values, unit in pts.axes:
            if pts.kind == "nodes":
                _ensure_scale(g, name, values, unit, f"grid axis: {name}")
        if pts.kind == "nodes":
            lead, extra_attrs = names, {}
        else:
            _ensure_scale(g, "point", np.arange(pts.n), "1", "simulated point index")
            for name, _, unit in pts.axes:
                _write_variable(g, name, pts.coords[name], ["point"], unit, f"{name} of the point")
            lead, extra_attrs = ["point"], {"coordinates": " ".join(names)}
        _unit_labels(g, "regulated_output", res.regulated, res.units, "regulated output")
        _unit_labels(g, "input", res.inputs, res.units, "model input")
        _unit_labels(g, "state", res.states, res.units, "model state")
        shape = pts.shape
        for name, (dim, kind, long_name) in metrics.items():
            data = np.asarray(res.metrics[name])
            if data.dtype == bool:
                data = data.astype(np.int8)
            if data.dtype == object:
                data = np.array([str(x) for x in data.ravel()], dtype=object)
            data = data.reshape(*shape, *data.shape[1:])
            _write_variable(g, name, data, [*lead, *([dim] if dim else [])], _unit_of(kind, dim), long_name, **extra_attrs)
        failures = [f"{res.location(i)}: {text}" for i, text in res.failures]
        ds = _new_dataset(g, "failures", np.array(failures, dtype=object), STR)
        _ensure_scale(g, "failure", np.arange(len(failures)), "1", "failure index")
        h5py.h5ds.attach_scale(ds, _find_scale(g, "failure"), 0)
        _Attrs(ds)["units"] = "1"
        _Attrs(ds)["long_name"] = "points that did not complete or miss the requirements, one line each"
        fl = res.history
        if fl is None or not res.history_index:
            continue
        h = g.create_group("history")
        _Attrs(h)["long_name"] = "time histories of the chosen points"
        _ensure_scale(h, "time", fl.time, "s", "time since the start of the scenario")
        idx = np.array(res.history_index)
        _ensure_scale(h, "history_point", idx, "1", "index of the point in the scenario (C order over the grid for nodes)")
        for name, _, unit in pts.axes:
            _write_variable(h, name, pts.coords[name][idx], ["history_point"], unit, f"{name} of the point")
        _unit_labels(h, "regulated_output", res.regulated, res.units, "regulated output")
        _unit_labels(h, "input", res.inputs, res.units, "model input")
        _unit_labels(h, "driven_input", res.driven, res.units, "input driven by a loop")
        _unit_labels(h, "state", res.states, res.units, "model state")
        co = {"coordinates": " ".join(names)}
        hp = ["history_point", "time"]
        _write_variable(h, "x", fl.x, [*hp, "state"], "see state_units", "aircraft state", **co)
        _write_variable(h, "u", fl.u, [*hp, "input"], "see input_units", "inputs the aircraft sees (surfaces after actuators)", **co)
        _write_variable(h, "u_command", fl.u_command, [*hp, "driven_input"], "see driven_input_units",
                       "the law's command to the actuators (after position and rate limits)", **co)
        _write_variable(h, "limited", fl.limited.astype(np.int8), [*hp, "driven_input"], "1",
                       "1 where the law's command was limited", **co)
        for name, long_name in (("y", "regulated output, deviation from trim at the current flight condition"),
                                ("y_ref", "reference-model output"), ("command", "command r (deviation from trim)"),
                                ("error", "tracking error y - y_ref")):
            _write_variable(h, name, getattr(fl, name), [*hp, "regulated_output"], "see regulated_output_units", long_name, **co)
        _write_variable(h, "completed", fl.completed.astype(np.int8), ["history_point"], "1", "1 where the flight completed", **co)
        _write_variable(h, "reason", np.array(fl.reason, dtype=object), ["history_point"], "1", "why the flight stopped", **co)


def read_simulation(path: str | Path) -> dict[str, dict[str, Any]]:
    """Every dataset and attribute of ``/simulation/<scenario>`` (and ``history/``), as numpy arrays.

    Raises
    ------
    ScheduleFileError
        If the file has no ``/simulation`` group.
    """
    check_schedule_file(path)
    out: dict[str, dict[str, Any]] = {}
    with damaged_as_error(path), h5py.File(path, "r") as f:
        if "simulation" not in f:
            raise ScheduleFileError(f"schedule: '{path}' has no /simulation group; run 'schedgen simulate' first")
        for name, g in f["simulation"].items():
            data: dict[str, Any] = {"attrs": dict(g.attrs)}

            def grab(group: h5py.Group, into: dict[str, Any]) -> None:
                for key, ds in group.items():
                    if isinstance(ds, h5py.Group):
                        sub: dict[str, Any] = {"attrs": dict(ds.attrs)}
                        grab(ds, sub)
                        into[key] = sub
                        continue
                    value = ds[()]
                    into[key] = decode_strings(value) if value.dtype.kind in "OS" else value

            grab(g, data)
            out[name] = data
    return out


# --------------------------------------------------------------------------- adaptive augmentation

# (ADAPTIVE_FIELDS, the interpolated per-node fields read by :func:`read_adaptive`, live in
# schedgen.schedule.validate, which checks their dtypes without importing this module.)


def _regressor_units(reg: Any, servo_units: dict[str, str], units: dict[str, str]) -> list[str]:
    out = []
    for name in reg.names:
        if name in servo_units:
            out.append(servo_units[name])
        elif name == "1":
            out.append("1")
        elif name.startswith("u_ff_"):
            out.append(units.get(name[5:], ""))
        else:  # abs(a)*b
            a, b = name[4:].split(")*")
            out.append(f"{units.get(a, '')}*{units.get(b, '')}")
    return out


#: Grid-shaped datasets of ``/design/<loop>/adaptive``, each named after its AdaptiveDesign field.
ADAPTIVE_GRID_FIELDS = ("A", "B", "A_cl", "B_cl", "K_servo", "P", "P_nu", "L_nu", "PB", "Pnu_inv_B", "theta_max", "e0",
                        "lyapunov_residual", "riccati_residual", "observer_residual", "inverse_residual", "p_min_eig",
                        "p_nu_min_eig", "a_cl_max_real", "a_nu_max_real", "designed", "reason")


@_writer
def write_adaptive(g: h5py.Group, env: EnvelopeData, grid: Any, servo: Sequence[str], units: dict[str, str]) -> None:
    """Write ``/design/<loop>/adaptive`` (chapter 30.5) into the loop's design group ``g``.

    ``grid``: :class:`schedgen.design.adaptive.grid.AdaptiveGrid`. Datasets (grid-shaped, NaN
    where ``designed == 0``): servo system ``A``, ``B`` (30.81); ``A_cl``, ``B_cl``, ``K_servo``
    (the reference model of the law, 30.84-30.86); ``P`` (30.63); ``P_nu``, ``L_nu`` (30.96-30.98);
    ``PB``, ``Pnu_inv_B``; ``theta_max`` per input (Table 30.3); ``e0`` (30.72); the residuals
    and eigenvalue ranges; ``designed``/``reason``; ``gamma`` per regressor entry. The spec is
    stored as attributes of the group.
    """
    des, spec = grid.design, grid.spec
    if "adaptive" in g:
        _delete(g, "adaptive")
    a = g.create_group("adaptive")
    _Attrs(a)["long_name"] = "adaptive augmentation design data (MRAC Table 30.1, observer-based MRAC Table 30.4)"
    grid_scales(a, env)
    p = len(des.regressor.outputs)
    servo_units = {}
    for k, name in enumerate(servo):
        y = des.regressor.outputs[k] if k < p else None
        servo_units[name] = (f"{units.get(y, '')} s".strip() if y is not None else units.get(name, ""))
    _unit_labels(a, "servo_state", list(servo), servo_units, "servo state (e_yI, x_p)")
    _ensure_scale(a, "servo_state_wrt", list(servo), "1", "servo state (with respect to) names")
    _unit_labels(a, "loop_input", list(des.regressor.inputs), units, "loop input")
    _unit_labels(a, "command", [f"{y}_cmd" for y in des.regressor.outputs],
                 {f"{y}_cmd": units.get(y, "") for y in des.regressor.outputs}, "command (one per regulated output)")
    reg_names = list(des.regressor.names)
    _unit_labels(a, "regressor", reg_names, dict(zip(reg_names, _regressor_units(des.regressor, servo_units, units))),
                 "regressor entry of Phi(x)")
    grid_dims, shape = env.axis_names, env.shape

    def put(name: str, data: np.ndarray, dims: list[str], unit: str, long_name: str, **attrs: Any) -> None:
        data = np.asarray(data)
        _write_variable(a, name, data.reshape(*shape, *data.shape[1:]), [*grid_dims, *dims], unit, long_name, **attrs)

    ss = ["servo_state", "servo_state_wrt"]
    sq = "1 / (servo_state_units[servo_state] * servo_state_units[servo_state_wrt])"
    put("A", des.A, ss, "servo_state_units[servo_state] / (servo_state_units[servo_state_wrt] s)", "servo system state matrix [[0, C_p], [0, A_p]] (30.81)")
    put("B", des.B, ["servo_state", "loop_input"], "servo_state_units[servo_state] / (loop_input_units[loop_input] s)", "servo system input matrix [D_p; B_p] (30.81)")
    put("A_cl", des.A_cl, ss, "servo_state_units[servo_state] / (servo_state_units[servo_state_wrt] s)", "reference model of the adaptive law: ideal closed loop A - B K_servo (30.84-30.86)")
    put("B_cl", des.B_cl, ["servo_state", "command"], "servo_state_units[servo_state] / (command_units[command] s)", "reference model command input [-I; 0] (30.81)")
    put("K_servo", des.K_servo, ["loop_input", "servo_state"], "loop_input_units[loop_input] / servo_state_units[servo_state]", "baseline servo gain, u_bl = -K_servo x")
    put("P", des.P, ss, sq, "solution of the Lyapunov equation A_cl^T P + P A_cl = -Q (30.63)")
    put("P_nu", des.P_nu, ss, "servo_state_units[servo_state] * servo_state_units[servo_state_wrt]", "solution of the observer ARE (30.97) with Q_nu, R_nu of (30.98)")
    put("L_nu", des.L_nu, ss, "servo_state_units[servo_state] / (servo_state_units[servo_state_wrt] s)", "observer error feedback L_nu = P_nu R_nu^-1 = (1 + 1/nu) P_nu (30.96)")
    put("PB", des.PB, ["servo_state", "loop_input"], "1 / (servo_state_units[servo_state] * loop_input_units[loop_input] s)", "P B, the MRAC law's weight (Table 30.1)")
    put("Pnu_inv_B", des.Pnu_inv_B, ["servo_state", "loop_input"], "1 / (servo_state_units[servo_state] * loop_input_units[loop_input] s)", "P_nu^-1 B, the observer law's weight (30.107)")
    put("theta_max", des.theta_max, ["loop_input"], "loop_input_units[loop_input] / (unit of regressor)", "projection bound on each column of Theta (Table 30.3)")
    put("e0", des.e0, [], "unit of servo state norm", "dead-zone radius e_0 of (30.72) (0: no dead-zone)")
    for name, long_name in (("lyapunov_residual", "relative residual of (30.63)"), ("riccati_residual", "relative residual of (30.97)"),
                            ("observer_residual", "relative residual of (30.103)"), ("inverse_residual", "relative residual of P_nu (P_nu^-1 B) = B")):
        put(name, getattr(des, name), [], "1", long_name)
    put("p_min_eig", des.p_min_eig, [], "unit of P", "smallest eigenvalue of P (> 0)")
    put("p_nu_min_eig", des.p_nu_min_eig, [], "unit of P_nu", "smallest eigenvalue of P_nu (> 0)")
    put("a_cl_max_real", des.a_cl_max_real, [], "1/s", "max real part of eig A_cl (< 0)")
    put("a_nu_max_real", des.a_nu_max_real, [], "1/s", "max real part of eig (A_cl - L_nu) (30.100, < 0)")
    put("designed", des.designed.astype(np.int8), [], "1", "1 where every adaptive design equation was solved")
    put("reason", np.array(des.reason, dtype=object), [], "1", "why no adaptive design ('' where designed)")
    gds = _write_variable(a, "gamma", np.asarray(des.gamma), ["regressor"], "(loop_input unit / regressor_units[regressor])^2",
                         "adaptation rate Gamma (diagonal) per regressor entry")
    _Attrs(gds)["block"] = ",".join(des.regressor.blocks)
    _Attrs(a)["mode"] = spec.mode
    _Attrs(a)["nu"] = spec.nu
    _Attrs(a)["lyapunov_q"] = np.asarray(spec.lyapunov_q)
    _Attrs(a)["q0"] = np.asarray(spec.q0)
    _Attrs(a)["regressor"] = ",".join(t.label for t in spec.regressor.terms)
    for block, value in spec.gamma.items():
        _Attrs(a)[f"gamma_{block}"] = float(value)
    _Attrs(a)["lambda_min"] = spec.lambda_min
    _Attrs(a)["uncertainty_bound"] = np.asarray(spec.uncertainty_bound, dtype=float)
    _Attrs(a)["projection_epsilon"] = spec.projection_epsilon
    _Attrs(a)["noise_bound"] = spec.noise_bound
    _Attrs(a)["deadzone_delta"] = spec.deadzone_delta
    _Attrs(a)["deadzone_e0"] = np.nan if spec.deadzone_e0 is None else float(spec.deadzone_e0)
    _Attrs(a)["modification"] = spec.modification
    _Attrs(a)["sigma"] = spec.sigma


def read_adaptive(g: h5py.Group, shape: tuple[int, ...], where: str,
                  axes: dict[str, np.ndarray] | None = None) -> dict[str, Any] | None:
    """The ``adaptive`` subgroup of a ``/design/<loop>`` group, or ``None`` if it has none.

    Returns ``{"fields": {name: grid-shaped array}, "designed", "reason", "gamma", "regressor"
    (entry names), "attrs", "labels" (name lists of ``servo_state``, ``loop_input``, ``command``,
    ``regressor``), "units" (per field)}``; validated (every field present, grid-shaped, finite
    and of magnitude at most :data:`~schedgen.limits.MAX_TABLE_VALUE` where designed). ``axes``
    (name -> breakpoints, in grid order) names a bad node by its flight condition.

    Raises
    ------
    ScheduleFileError
        A field missing, mis-shaped or not finite at a designed node.
    """
    from schedgen.errors import ScheduleFileError

    if "adaptive" not in g:
        return None
    a = g["adaptive"]
    need = (*ADAPTIVE_FIELDS, "designed", "reason", "gamma", "regressor")
    missing = [k for k in need if k not in a or not isinstance(a[k], h5py.Dataset)]
    if missing:
        raise ScheduleFileError(f"schedule: {where}/adaptive lacks {missing}")
    labels = {}
    for lab in ("servo_state", "loop_input", "command", "regressor"):
        ds = a.get(lab)
        if not isinstance(ds, h5py.Dataset) or ds.ndim != 1:
            raise ScheduleFileError(f"schedule: {where}/adaptive/{lab}: missing or not a 1-D list of names")
        labels[lab] = int(ds.shape[0])
    ns, m, p = labels["servo_state"], labels["loop_input"], labels["command"]
    tails = {"A": (ns, ns), "B": (ns, m), "A_cl": (ns, ns), "B_cl": (ns, p), "K_servo": (m, ns), "P": (ns, ns),
             "P_nu": (ns, ns), "L_nu": (ns, ns), "PB": (ns, m), "Pnu_inv_B": (ns, m), "theta_max": (m,), "e0": ()}
    attrs = {k: (v.decode(errors="replace") if isinstance(v, bytes) else v) for k, v in a.attrs.items()}
    _check_adaptive_attrs(attrs, f"{where}/adaptive")
    designed = np.asarray(a["designed"][()])
    if designed.shape != tuple(shape) or not np.isin(designed, (0, 1)).all():
        raise ScheduleFileError(f"schedule: {where}/adaptive/designed has shape {designed.shape} and values "
                                f"{np.unique(designed)[:4]}, expected 0/1 flags over the grid {tuple(shape)}")
    designed = designed.astype(bool)
    fields = {}
    for k in ADAPTIVE_FIELDS:
        if a[k].dtype.kind != "f":  # as schedgen writes them (an integer table has no NaN for a hole)
            raise ScheduleFileError(f"schedule: {where}/adaptive/{k} has dtype {a[k].dtype}, expected "
                                    "floating-point numbers (float64, as schedgen writes)")
        v = np.asarray(a[k][()], dtype=float)
        if v.shape != (*shape, *tails[k]):
            raise ScheduleFileError(f"schedule: {where}/adaptive/{k} has shape {v.shape}, expected "
                                    f"{(*shape, *tails[k])} (grid, then its labels)")
        if not np.isfinite(v[designed]).all():
            raise ScheduleFileError(f"schedule: {where}/adaptive/{k} is not finite at a designed node")
        big = designed & (np.abs(v.reshape(*shape, -1)) > MAX_TABLE_VALUE).any(axis=-1)
        if big.any():
            i = tuple(int(x) for x in np.argwhere(big)[0])
            value = float(v[i].ravel()[np.argmax(np.abs(v[i].ravel()))])
            node = ", ".join(f"{n} {b[j]:g}" for (n, b), j in zip(axes.items(), i)) if axes else f"index {i}"
            raise ScheduleFileError(f"schedule: {where}/adaptive/{k} holds {value:.6g} at the designed node {node}, "
                                    f"expected a magnitude of at most {MAX_TABLE_VALUE:g} (no design has such values)")
        fields[k] = v
    gamma = a["gamma"]
    if gamma.dtype.kind != "f":
        raise ScheduleFileError(f"schedule: {where}/adaptive/gamma has dtype {gamma.dtype}, expected "
                                "floating-point numbers (float64, as schedgen writes)")
    if tuple(gamma.shape) != (labels["regressor"],) \
            or not (np.isfinite(gamma[()]).all() and (gamma[()] > 0).all()):
        raise ScheduleFileError(f"schedule: {where}/adaptive/gamma has shape {tuple(gamma.shape)}, expected "
                                f"{labels['regressor']} positive rates, one per regressor entry")
    names = {lab: [str(x) for x in decode_strings(a[lab][()])] for lab in labels}
    units = {}
    for k in ADAPTIVE_FIELDS:
        u = a[k].attrs.get("units", a[k].attrs.get("element_units", ""))
        units[k] = u.decode(errors="replace") if isinstance(u, bytes) else str(u)
    return {
        "fields": fields, "designed": designed, "reason": decode_strings(a["reason"][()]).reshape(shape),
        "gamma": np.asarray(a["gamma"][()], dtype=float), "regressor": names["regressor"],
        "attrs": attrs, "labels": names, "units": units,
    }


def _check_adaptive_attrs(attrs: dict[str, Any], where: str) -> None:
    """The stored ``[design.adaptive]`` spec that the law, C export and check read: present and valid
    (a missing ``mode`` must not silently fly the other law)."""
    from schedgen.errors import ScheduleFileError

    def bad(key: str, expected: str) -> None:
        raise ScheduleFileError(f"schedule: {where} attribute '{key}': got {attrs.get(key, 'nothing')!r}, expected {expected}")

    if str(attrs.get("mode")) not in ("mrac", "observer"):
        bad("mode", "'mrac' or 'observer'")
    if str(attrs.get("modification")) not in ("none", "sigma", "e"):
        bad("modification", "'none', 'sigma' or 'e'")
    if not isinstance(attrs.get("regressor"), str) or not attrs["regressor"]:
        bad("regressor", "the comma-separated regressor terms")
    for key, low, high in (("sigma", 0.0, np.inf), ("deadzone_delta", 0.0, 1.0), ("projection_epsilon", 0.0, np.inf)):
        v = attrs.get(key)
        try:
            ok = v is not None and not isinstance(v, (str, bool)) and low <= float(v) <= high and np.isfinite(float(v))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            bad(key, f"a finite number in [{low:g}, {high:g}]")
