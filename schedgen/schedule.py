"""The schedule file: the one module that writes and reads schedgen's HDF5 contract.

Layout (documented in the README): root dimension scales for the grid axes (``altitude``,
``airspeed`` and any parameter axes) and the labels ``state``, ``state_wrt``, ``input``,
``output``; groups ``/trim``, ``/linear``, ``/design/<loop>``, ``/margins/<loop>``. Every axis of
every dataset has a dimension scale, every variable has ``units`` and ``long_name``, flags are
int8, so the file opens in xarray (``engine="h5netcdf"``), h5dump, MATLAB and C alike.

Writes are atomic: a new file is written to a temporary name and renamed; a stage that adds a
group to an existing file works on a copy and renames it over the original.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from schedgen import __version__
from schedgen.errors import ScheduleFileError

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "EnvelopeData",
    "atomic_new_file",
    "atomic_update",
    "write_envelope",
    "read_envelope",
    "write_variable",
    "ensure_scale",
    "check_schedule_file",
]

FORMAT = "schedgen-schedule"
FORMAT_VERSION = 1
STR = h5py.string_dtype()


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
def atomic_new_file(path: str | Path) -> Iterator[h5py.File]:
    """Open a temporary HDF5 file beside ``path``; rename it to ``path`` only on success."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise ScheduleFileError(f"output: directory '{directory}' does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise ScheduleFileError(f"output: cannot write to '{directory}': {exc.strerror or exc}") from exc
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_update(path: str | Path) -> Iterator[h5py.File]:
    """Modify a copy of an existing schedule and rename it over the original on success."""
    path = Path(path)
    check_schedule_file(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "r+") as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# --------------------------------------------------------------------------- variables and scales


def ensure_scale(group: h5py.Group, name: str, values: Sequence[Any] | np.ndarray, units: str, long_name: str) -> h5py.Dataset:
    """Create (or return) a 1-D dimension scale ``name`` in ``group``."""
    if name in group:
        return group[name]
    values = np.asarray(values)
    if values.dtype.kind in "OUS":
        ds = group.create_dataset(name, data=np.array([str(s) for s in values], dtype=object), dtype=STR)
    else:
        ds = group.create_dataset(name, data=values)
    ds.make_scale(name)
    ds.attrs["units"] = units
    ds.attrs["long_name"] = long_name
    return ds


def _find_scale(group: h5py.Group, name: str) -> h5py.Dataset:
    g: h5py.Group | None = group
    while g is not None:
        if name in g and isinstance(g[name], h5py.Dataset):
            return g[name]
        g = g.parent if g.name != "/" else None
    raise KeyError(f"no dimension scale '{name}' above {group.name}")


def write_variable(
    group: h5py.Group, name: str, data: np.ndarray, dims: Sequence[str], units: str, long_name: str, **attrs: Any
) -> h5py.Dataset:
    """Write a dataset with its dimension scales attached (looked up in ``group`` and its parents).

    Boolean data are stored as int8 and object arrays as variable-length strings.
    """
    data = np.asarray(data)
    if data.ndim != len(dims):
        raise ValueError(f"{group.name}/{name}: {data.ndim}-D data for dims {list(dims)}")
    if name in group:
        del group[name]
    if data.dtype == bool:
        data = data.astype(np.int8)
    if data.dtype.kind in "OUS":
        ds = group.create_dataset(name, data=data.astype(object), dtype=STR)
    else:
        ds = group.create_dataset(name, data=data)
    for i, dim in enumerate(dims):
        ds.dims[i].attach_scale(_find_scale(group, dim))
    ds.attrs["units"] = units
    ds.attrs["long_name"] = long_name
    for key, value in attrs.items():
        ds.attrs[key] = value
    return ds


# --------------------------------------------------------------------------- the envelope (trim + linear)


def write_envelope(f: h5py.File, env: EnvelopeData) -> None:
    """Write root metadata, ``/trim`` and ``/linear`` into an open (new) file."""
    f.attrs["format"] = FORMAT
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["schedgen_version"] = __version__
    f.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    f.attrs["model"] = env.model
    f.attrs["config"] = env.config_text
    f.attrs["config_sha256"] = env.config_sha256
    f.attrs["axes"] = ",".join(env.axis_names)  # grid axis order, for readers that skip dimension scales
    for name, values, unit in env.axes:
        ensure_scale(f, name, values, unit, f"grid axis: {name}")
    label_sets = (("state", env.states), ("state_wrt", env.states), ("input", env.inputs), ("output", env.outputs))
    for dim, names in label_sets:
        what = "state (derivative of)" if dim == "state" else ("state (with respect to)" if dim == "state_wrt" else dim)
        ensure_scale(f, dim, names, "1", f"{what} names")
    for dim, names in (("state", env.states), ("input", env.inputs), ("output", env.outputs)):
        ds = f.create_dataset(f"{dim}_units", data=np.array([env.units[n] for n in names], dtype=object), dtype=STR)
        ds.dims[0].attach_scale(f[dim])
        ds.attrs["units"] = "1"
        ds.attrs["long_name"] = f"units of each {dim}"
    grid = env.axis_names
    trim = f.create_group("trim")
    trim.attrs["long_name"] = "trim points over the envelope grid"
    write_variable(trim, "x", env.x, [*grid, "state"], "see /state_units", "trimmed state vector (NaN where infeasible)")
    write_variable(trim, "u", env.u, [*grid, "input"], "see /input_units", "trimmed input vector (NaN where infeasible)")
    write_variable(trim, "y", env.y, [*grid, "output"], "see /output_units", "model outputs at trim (NaN where infeasible)")
    write_variable(trim, "feasible", env.feasible.astype(np.int8), grid, "1", "1 where the point is a valid trim, else 0")
    write_variable(trim, "reason", env.reason, grid, "1", "why the point is not a valid trim ('' where feasible)")
    write_variable(trim, "residual", env.residual, grid, "model units / s",
                   "largest absolute trim residual (accelerations) at the solution")
    write_variable(trim, "method", env.method, grid, "1", "solver that found the trim (newton, continuation, ipopt)")
    lin = f.create_group("linear")
    lin.attrs["long_name"] = "linear models at the trim points: xdot = A dx + B du, y = C dx + D du (deviations from trim)"
    write_variable(lin, "A", env.A, [*grid, "state", "state_wrt"], "mixed (see /state_units)", "df/dx at trim")
    write_variable(lin, "B", env.B, [*grid, "state", "input"], "mixed (see /state_units, /input_units)", "df/du at trim")
    write_variable(lin, "C", env.C, [*grid, "output", "state_wrt"], "mixed (see /output_units)", "dh/dx at trim")
    write_variable(lin, "D", env.D, [*grid, "output", "input"], "mixed (see /output_units)", "dh/du at trim")


def _labels(f: h5py.File, name: str) -> list[str]:
    return [s.decode() if isinstance(s, bytes) else str(s) for s in f[name][()]]


def check_schedule_file(path: str | Path) -> None:
    """Raise :class:`ScheduleFileError` unless ``path`` is a readable schedgen schedule."""
    path = Path(path)
    if not path.is_file():
        raise ScheduleFileError(f"schedule: file '{path}' does not exist")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise ScheduleFileError(f"schedule: '{path}' is not a schedgen schedule (no format='{FORMAT}' attribute)")
            for needed in ("trim/feasible", "linear/A"):
                if needed not in f:
                    raise ScheduleFileError(f"schedule: '{path}' lacks /{needed}; was it written by 'schedgen trim'?")
    except OSError as exc:
        raise ScheduleFileError(f"schedule: '{path}' is not a readable HDF5 file (truncated or corrupt?): {exc}") from exc


def read_envelope(path: str | Path) -> EnvelopeData:
    """Read what :func:`write_envelope` wrote (the design stage needs only feasible and linear).

    Raises
    ------
    ScheduleFileError
        If the file is missing, not HDF5, or not a schedgen schedule.
    """
    check_schedule_file(path)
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
            return np.vectorize(lambda s: s.decode() if isinstance(s, bytes) else s, otypes=[object])(g[name][()])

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
