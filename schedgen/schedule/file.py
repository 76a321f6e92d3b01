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
import re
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
    "write_design",
    "write_margins",
    "read_design_groups",
    "ensure_scale",
    "grid_scales",
    "grid_location",
    "check_schedule_file",
    "decode_strings",
    "reason_pattern",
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
    with _replace_on_success(tmp, path, "w") as f:
        yield f


@contextlib.contextmanager
def _replace_on_success(tmp: str, path: Path, mode: str) -> Iterator[h5py.File]:
    """Open ``tmp``; on a clean exit rename it to ``path``, on any exception delete it."""
    try:
        with h5py.File(tmp, mode) as f:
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
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise ScheduleFileError(f"output: cannot copy '{path}' for the update: {exc.strerror or exc}") from exc
    with _replace_on_success(tmp, path, "r+") as f:
        yield f


# --------------------------------------------------------------------------- variables and scales


def ensure_scale(group: h5py.Group, name: str, values: Sequence[Any] | np.ndarray, units: str, long_name: str) -> h5py.Dataset:
    """Create (or return) a 1-D dimension scale ``name`` in ``group``."""
    if name in group:
        return group[name]
    values = np.asarray(values)
    if values.dtype.kind in "OUS":
        text = [s.decode() if isinstance(s, bytes) else str(s) for s in values]
        ds = group.create_dataset(name, data=np.array(text, dtype=object), dtype=STR)
    else:
        ds = group.create_dataset(name, data=values)
    ds.make_scale(name)
    ds.attrs["units"] = units
    ds.attrs["long_name"] = long_name
    return ds


def _find_scale(group: h5py.Group, name: str) -> h5py.Dataset:
    """The nearest dataset ``name`` in ``group`` or its ancestors (one lookup per level)."""
    g = group
    while True:
        try:  # one lookup (Group.get tests membership first, then opens: two)
            ds = g[name]
        except KeyError:
            ds = None
        if isinstance(ds, h5py.Dataset):
            return ds
        if g.name == "/":
            raise KeyError(f"no dimension scale '{name}' above {group.name}")
        g = g.parent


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
        h5py.h5ds.attach_scale(ds.id, _find_scale(group, dim).id, i)  # low-level: the dims API costs ~10x more
    ds.attrs["units"] = units
    ds.attrs["long_name"] = long_name
    for key, value in attrs.items():
        ds.attrs[key] = value
    return ds


# --------------------------------------------------------------------------- the envelope (trim + linear)


def grid_location(env: EnvelopeData, point: int) -> str:
    """``"altitude 5000, airspeed 150"`` for a flat (C-order) grid index."""
    idx = np.unravel_index(point, env.shape)
    return ", ".join(f"{name} {values[i]:g}" for (name, values, _), i in zip(env.axes, idx))


def grid_scales(group: h5py.Group, env: EnvelopeData, labels: Sequence[str] = ()) -> None:
    """Give ``group`` its own copies of the grid axes (and of the root ``labels`` scales), so that
    it opens on its own (xarray ``group=...``) with coordinates, not bare dimensions."""
    for name, values, unit in env.axes:
        ensure_scale(group, name, values, unit, f"grid axis: {name}")
    root = group.file
    for name in labels:
        ensure_scale(group, name, root[name][()].astype(object), "1", str(root[name].attrs["long_name"]))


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
    grid_scales(trim, env, ["state", "input", "output"])
    write_variable(trim, "x", env.x, [*grid, "state"], "see /state_units", "trimmed state vector (NaN where infeasible)")
    write_variable(trim, "u", env.u, [*grid, "input"], "see /input_units", "trimmed input vector (NaN where infeasible)")
    write_variable(trim, "y", env.y, [*grid, "output"], "see /output_units", "model outputs at trim (NaN where infeasible)")
    write_variable(trim, "feasible", env.feasible.astype(np.int8), grid, "1", "1 where the point is a valid trim, else 0")
    write_variable(trim, "reason", env.reason, grid, "1", "why the point is not a valid trim ('' where feasible)")
    write_variable(trim, "residual", env.residual, grid, "model units / s",
                   "largest absolute trim residual (accelerations) at the solution")
    write_variable(trim, "method", env.method, grid, "1", "solver that found the trim (newton, continuation, bounded)")
    lin = f.create_group("linear")
    lin.attrs["long_name"] = "linear models at the trim points: xdot = A dx + B du, y = C dx + D du (deviations from trim)"
    grid_scales(lin, env, ["state", "state_wrt", "input", "output"])
    write_variable(lin, "A", env.A, [*grid, "state", "state_wrt"], "mixed (see /state_units)", "df/dx at trim")
    write_variable(lin, "B", env.B, [*grid, "state", "input"], "mixed (see /state_units, /input_units)", "df/du at trim")
    write_variable(lin, "C", env.C, [*grid, "output", "state"], "mixed (see /output_units)", "dh/dx at trim")
    write_variable(lin, "D", env.D, [*grid, "output", "input"], "mixed (see /output_units)", "dh/du at trim")


def decode_strings(values: Any) -> np.ndarray:
    """Variable-length strings as read by h5py (bytes) -> an object array of str, same shape."""
    return np.vectorize(lambda v: v.decode() if isinstance(v, bytes) else str(v), otypes=[object])(values)


def reason_pattern(text: str) -> str:
    """A stored reason with its numbers masked as ``#``: the key that counts reasons by kind."""
    return re.sub(r"-?\d+(\.\d+)?(e[-+]?\d+)?", "#", text).strip()


def _labels(f: h5py.File, name: str) -> list[str]:
    return list(decode_strings(f[name][()]))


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
    group.attrs["config"] = text
    group.attrs["config_sha256"] = hashlib.sha256(text.encode()).hexdigest()
    group.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    group.attrs["schedgen_version"] = __version__


def _unit_labels(group: h5py.Group, dim: str, names: Sequence[str], units: dict[str, str], what: str) -> None:
    ensure_scale(group, dim, list(names), "1", f"{what} names")
    ds = group.create_dataset(f"{dim}_units", data=np.array([units.get(n, "") for n in names], dtype=object), dtype=STR)
    ds.dims[0].attach_scale(group[dim])
    ds.attrs["units"] = "1"
    ds.attrs["long_name"] = f"units of each {what}"


def write_design(f: h5py.File, env: EnvelopeData, designs: Sequence[Any], control_law: str, config_text: str | None = None) -> None:
    """Replace ``/design`` with one group per loop (``designs``: :class:`schedgen.run.pipeline.LoopDesign`).

    Gains are grid-shaped: ``K_I`` (*grid, loop_input, loop_output), ``K_Px`` (*grid, loop_input,
    loop_state), ``K_Pxref`` (*grid, loop_input, ref_state).
    """
    if "design" in f:
        del f["design"]
    top = f.create_group("design")
    top.attrs["control_law"] = control_law
    top.attrs["long_name"] = "model-following LQR PI designs, one group per loop"
    top.attrs["loops"] = ",".join(d.result.name for d in designs)
    _provenance(top, env, config_text)
    grid, shape = env.axis_names, env.shape
    units = dict(env.units)
    for d in designs:
        res = d.result
        g = top.create_group(res.name)
        g.attrs["control_law"] = control_law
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
        ensure_scale(g, "loop_state_wrt", list(res.loop_states), "1", "loop plant state (with respect to) names")
        _unit_labels(g, "loop_input", res.loop_inputs, units, "loop input")
        _unit_labels(g, "loop_output", res.loop_outputs, units, "regulated output")
        _unit_labels(g, "command", [f"{y}_cmd" for y in res.loop_outputs],
                     {f"{y}_cmd": units.get(y, "") for y in res.loop_outputs}, "command (one per regulated output)")
        _unit_labels(g, "ref_state", res.ref_states, ref_units, "reference-model state")
        ensure_scale(g, "ref_state_wrt", list(res.ref_states), "1", "reference-model state (with respect to) names")
        servo = [f"e_{y}" for y in res.loop_outputs] + list(res.loop_states)
        ensure_scale(g, "servo_state", servo, "1", "servomechanism extended state (e_yI, x_p) names")
        ensure_scale(g, "servo_state_wrt", servo, "1", "servomechanism extended state (with respect to) names")
        n_poles = res.poles.shape[-1]
        ensure_scale(g, "pole", np.arange(n_poles), "1", "closed-loop pole index (sorted by real part)")

        def grid_shaped(a: np.ndarray) -> np.ndarray:
            return np.asarray(a).reshape(*shape, *np.asarray(a).shape[1:])

        def put(name: str, data: np.ndarray, dims: list[str], unit: str, long_name: str) -> None:
            write_variable(g, name, grid_shaped(data), [*grid, *dims], unit, long_name)

        put("K_I", res.K_I, ["loop_input", "loop_output"], "loop_input unit / (loop_output unit * s)",
            "integral gain on the integrated tracking error e_yI")
        put("K_Px", res.K_Px, ["loop_input", "loop_state"], "loop_input unit / loop_state unit",
            "proportional gain on the plant state deviation from trim")
        put("K_Pxref", res.K_Pxref, ["loop_input", "ref_state"], "loop_input unit / ref_state unit",
            "feedforward gain on the reference-model state")
        put("A_ref", res.A_ref, ["ref_state", "ref_state_wrt"], "1/s", "reference model state matrix")
        put("B_ref", res.B_ref, ["ref_state", "command"], "mixed", "reference model command input matrix")
        put("C_ref", res.C_ref, ["loop_output", "ref_state"], "mixed", "reference model output matrix")
        put("D_ref", res.D_ref, ["loop_output", "command"], "1", "reference model feedthrough")
        put("poles_real", res.poles.real, ["pole"], "1/s", "closed-loop poles, real part (eig of A~ - B~K)")
        put("poles_imag", res.poles.imag, ["pole"], "rad/s", "closed-loop poles, imaginary part")
        put("riccati_residual", res.riccati_residual, [], "1", "relative residual of the CARE (30.25)")
        put("designed", res.designed.astype(np.int8), [], "1", "1 where a design exists and was computed")
        put("reason", np.array(res.reason, dtype=object), [], "1", "why no design ('' where designed)")
        put("A_cl", res.A_cl, ["servo_state", "servo_state_wrt"], "1/s",
            "ideal closed loop of the servomechanism design, A~ - B~K (30.84-30.86)")
        put("B_cl", res.B_cl, ["servo_state", "command"], "1", "command input of the ideal closed loop")
        put("K_servo", res.K_servo, ["loop_input", "servo_state"], "mixed", "servomechanism gain (K_I, K_Px)")
        for name, data, dims in (("A_p", d.A_p, ["loop_state", "loop_state_wrt"]), ("B_p", d.B_p, ["loop_state", "loop_input"]),
                                 ("C_p", d.C_p, ["loop_output", "loop_state"]), ("D_p", d.D_p, ["loop_output", "loop_input"])):
            put(name, data, dims, "mixed", f"design plant {name[0]} matrix (deviations from trim)")
        for name, data, dims in (("x_trim", d.x_trim, ["loop_state"]), ("u_trim", d.u_trim, ["loop_input"]),
                                 ("y_trim", d.y_trim, ["loop_output"])):
            put(name, data, dims, f"see {dims[0]}_units", f"trim value of the loop's {dims[0].split('_')[1]}s")


def read_design_groups(path: str | Path, loops: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Every dataset of ``/design/<loop>`` for the named loops (strings decoded, labels as lists).

    Raises
    ------
    DesignError
        If the file has no design, or not for one of the loops.
    """
    from schedgen.errors import DesignError

    check_schedule_file(path)
    out: dict[str, dict[str, Any]] = {}
    with h5py.File(path, "r") as f:
        if "design" not in f:
            raise DesignError(f"margins: '{path}' has no /design group; run 'schedgen design' first")
        for name in loops:
            if name not in f["design"]:
                raise DesignError(f"margins: '{path}' has no /design/{name}; run 'schedgen design' with this config first")
            g = f["design"][name]
            data: dict[str, Any] = {}
            for key, ds in g.items():
                value = ds[()]
                data[key] = decode_strings(value) if value.dtype.kind in "OS" else value
            for dim in ("loop_state", "loop_input", "loop_output"):
                data[dim] = list(data[dim])
            out[name] = data
    return out


# --------------------------------------------------------------------------- margins


def write_margins(f: h5py.File, env: EnvelopeData, designs: Sequence[Any], results: Sequence[Any], spec: Any,
                  fields: dict[str, tuple[str, str]], config_text: str | None = None) -> None:
    """Replace ``/margins`` with one group per loop (``results``: :class:`schedgen.analysis.margins.MarginResult`)."""
    if "margins" in f:
        del f["margins"]
    top = f.create_group("margins")
    top.attrs["long_name"] = "stability margins at the plant input and output break points, one group per loop"
    _provenance(top, env, config_text)
    top.attrs["gain_margin_requirement_db"] = spec.requirements.gain_margin_db
    top.attrs["phase_margin_requirement_deg"] = spec.requirements.phase_margin_deg
    top.attrs["disk_skew"] = spec.disk_skew
    top.attrs["actuators"] = "; ".join(f"{k}: {v}" for k, v in spec.actuators.items()) or "ideal"
    top.attrs["delays_s"] = "; ".join(f"{k}: {v}" for k, v in spec.delays.items()) or "none"
    top.attrs["sensors"] = "; ".join(f"{k}: {v}" for k, v in spec.sensors.items()) or "ideal"
    top.attrs["sensor_delays_s"] = "; ".join(f"{k}: {v}" for k, v in spec.sensor_delays.items()) or "none"
    grid, shape = env.axis_names, env.shape
    for d, res in zip(designs, results):
        g = top.create_group(d.result.name)
        grid_scales(g, env)
        ensure_scale(g, "loop_input", list(d.result.loop_inputs), "1", "loop input names (break points at the plant input)")
        ensure_scale(g, "loop_state", list(d.result.loop_states), "1", "measured plant state names (break points at the plant output)")
        for name, (unit, long_name) in fields.items():
            data = np.asarray(getattr(res, name))
            dims = [*grid] + (["loop_input"] if name.startswith("input_") else ["loop_state"] if name.startswith("output_") else [])
            data = data.reshape(*shape, *data.shape[1:])
            if name in ("stable", "meets_requirements"):
                data = data.astype(np.int8)
            write_variable(g, name, data, dims, unit, long_name)
        write_failures(g, env, res.failures)


def write_failures(g: h5py.Group, env: EnvelopeData, failures: Sequence[Any]) -> None:
    """(Re)write ``failures`` of one ``/margins/<loop>`` group: one located line per failure."""
    for name in ("failures", "failure"):
        if name in g:
            del g[name]
    lines = [f"{grid_location(env, x.point)}: {str(x).split(': ', 1)[1]}" for x in failures]
    ds = g.create_dataset("failures", data=np.array(lines, dtype=object), dtype=STR)
    ensure_scale(g, "failure", np.arange(len(lines)), "1", "failure index")
    ds.dims[0].attach_scale(g["failure"])
    ds.attrs["units"] = "1"
    ds.attrs["long_name"] = "requirement failures, one line each, located by grid axis values"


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
