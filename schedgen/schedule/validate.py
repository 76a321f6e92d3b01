"""Validation of a schedule file against the HDF5 contract, before any command uses it.

Every reader (``design``, ``margins``, ``lookup``, ``check``, ``plot``, ``export-c`` and the Python
:func:`~schedgen.schedule.lookup.open_schedule`) calls :func:`validate_schedule`, so a tampered or
foreign file is refused with one line naming the dataset instead of a traceback, or, worse, of
wrong answers. What is checked:

- root: ``format``, the ``axes`` attribute, every axis a 1-D finite numeric dataset, strictly
  increasing (a reversed axis would make every interpolation silently wrong), labels ``/state``
  and ``/input`` (``/output`` optional) 1-D;
- ``/trim/feasible`` grid-shaped 0/1, ``/linear/A``, ``B`` (and ``C``, ``D``, ``/trim/x`` ...
  when present) of shape ``(*grid, ...)`` matching the labels, finite at feasible nodes;
- every ``/design/<loop>``: a group with its labels, ``designed`` grid-shaped 0/1 and never 1 at
  a node whose trim is infeasible, every gain, reference-model and trim field of shape
  ``(*grid, rows, cols)`` matching the loop's labels and finite at designed nodes, the served
  fields (gains, reference model, trims) of magnitude at most
  :data:`~schedgen.limits.MAX_TABLE_VALUE` there;
- every ``/margins/<loop>``: every margin dataset present, numeric and grid-shaped, the flags 0/1;
- label datasets: 1-D lists of distinct UTF-8 names; a loop's ``loop_input``/``loop_state``/
  ``loop_output`` are model inputs/states/outputs of the root ``/input``, ``/state``, ``/output``;
- ``/trim/x`` and ``/trim/u`` finite at feasible nodes (``design`` copies them into the trims);
- the root ``format_version`` is one this schedgen reads;
- every ``/simulation/<scenario>``: its labels, every metric present, numeric and shaped
  ``(*points, label)``, the flags 0/1, and the ``history`` group's arrays shaped
  ``(history_point, time, label)`` with ``history_point`` indices of flown points.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from schedgen.errors import ScheduleFileError
from schedgen.limits import MAX_TABLE_VALUE

__all__ = ["validate_schedule", "stale_margins", "DESIGN_FIELDS", "STAGE_DESIGN_FIELDS"]

FORMAT = "schedgen-schedule"
#: Version of the HDF5 layout this schedgen writes (and the newest it reads).
FORMAT_VERSION = 1

#: Per-node trailing dimensions of the design fields, as label-set names.
DESIGN_FIELDS: dict[str, tuple[str, ...]] = {
    "K_I": ("loop_input", "loop_output"), "K_Px": ("loop_input", "loop_state"), "K_Pxref": ("loop_input", "ref_state"),
    "A_ref": ("ref_state", "ref_state"), "B_ref": ("ref_state", "loop_output"), "C_ref": ("loop_output", "ref_state"),
    "D_ref": ("loop_output", "loop_output"), "x_trim": ("loop_state",), "u_trim": ("loop_input",),
    "y_trim": ("loop_output",),
}
#: Also required by the stages (``margins`` analyses the stored plant and gains; ``check`` uses
#: the plant); a lookup-only file may omit them.
STAGE_DESIGN_FIELDS: dict[str, tuple[str, ...]] = {
    "A_p": ("loop_state", "loop_state"), "B_p": ("loop_state", "loop_input"), "C_p": ("loop_output", "loop_state"),
    "D_p": ("loop_output", "loop_input"), "riccati_residual": (), "reason": (), "poles_real": ("pole",),
    "poles_imag": ("pole",), "A_cl": ("servo_state", "servo_state"), "B_cl": ("servo_state", "loop_output"),
    "K_servo": ("loop_input", "servo_state"),
}

#: Grid-shaped arrays of a ``/design/<loop>/adaptive`` group (read by :func:`schedgen.schedule.file.read_adaptive`).
ADAPTIVE_FIELDS: tuple[str, ...] = ("A", "B", "A_cl", "B_cl", "K_servo", "P", "P_nu", "L_nu", "PB", "Pnu_inv_B",
                                    "theta_max", "e0")

#: Optional ``[design.tune]`` outcome of a ``/design/<loop>`` group (float, grid first); its flags
#: are ``tuned`` and ``margins_met``.
TUNE_FLOAT_FIELDS: tuple[str, ...] = (
    "weights_integral", "weights_state", "weights_input", "state_scale", "rise_time", "reference_rise_time",
    "rise_time_ratio", "tracking_error_peak", "tracking_error_bound", "peak_input_per_command", "overshoot",
)

#: Datasets of every ``/margins/<loop>`` group (``input_*`` per loop input, ``output_*`` per
#: measured state, the others grid-shaped).
MARGIN_FIELDS: tuple[str, ...] = (
    "stable", "meets_requirements",
    *(f"{side}_{k}" for side in ("input", "output") for k in ("pm_deg", "gm_lower_db", "gm_upper_db", "crossover_rad_s",
                                                            "delay_margin_s", "disk_margin", "disk_gm_db", "disk_pm_deg")),
    *(f"multiloop_{side}_disk_{k}" for side in ("input", "output") for k in ("margin", "gm_db", "pm_deg")),
)
#: Per-point datasets of every ``/simulation/<scenario>`` group -> trailing label (``None``: per point).
SIMULATION_FIELDS: dict[str, str | None] = {
    **{k: "regulated_output" for k in ("rise_time", "reference_rise_time", "overshoot", "settling_time",
                                       "steady_state_error", "tracking_error_peak", "tracking_error_rms",
                                       "peak_error", "amplitude")},
    "saturation_time": "input", "state_min": "state", "state_max": "state",
    **{k: None for k in ("flown", "completed", "stop_time", "used_filled_hole", "left_grid", "meets_requirements",
                         "reason")},
}
SIMULATION_FLAGS = ("flown", "completed", "used_filled_hole", "left_grid", "meets_requirements")
#: Datasets of a scenario's ``history`` group -> trailing label (``None``: per history point).
HISTORY_FIELDS: dict[str, str | None] = {
    "x": "state", "u": "input", "u_command": "driven_input", "limited": "driven_input", "y": "regulated_output",
    "y_ref": "regulated_output", "command": "regulated_output", "error": "regulated_output", "completed": None,
    "reason": None,
}


class _Checker:
    def __init__(self, f: h5py.File, path: Path) -> None:
        self.f, self.path = f, path
        self.full = True  # the stages' readers: every dataset the stages use is required

    def fail(self, what: str, problem: str) -> None:
        raise ScheduleFileError(f"schedule: '{self.path}' {what}: {problem}; the file is damaged or was not written by schedgen")

    def groups(self, top: str, each: str, say_top: bool = False) -> Iterator[tuple[str, h5py.Group]]:
        """The subgroups of ``/top`` in turn (none when it is absent), one per ``each`` (loop,
        scenario), each checked to be a group as it comes; ``say_top`` names what ``/top`` holds in
        its own message too."""
        g = self.f.get(top)
        if g is None:
            return
        expected = f"is not a group (one group per {each} expected)"
        if not isinstance(g, h5py.Group):
            self.fail(f"/{top}", expected if say_top else "is not a group")
        for name, sub in g.items():
            if not isinstance(sub, h5py.Group):
                self.fail(f"/{top}/{name}", expected)
            yield name, sub

    def dataset(self, name: str, group: h5py.Group | None = None) -> h5py.Dataset:
        g = self.f if group is None else group
        obj = g.get(name)
        full = f"{g.name.rstrip('/')}/{name}"
        if obj is None:
            self.fail(full, "missing")
        if not isinstance(obj, h5py.Dataset):
            self.fail(full, f"is a {type(obj).__name__}, expected a dataset")
        return obj

    def numeric(self, ds: h5py.Dataset, shape: Sequence[int] | None = None, lead: Sequence[int] | None = None) -> np.ndarray:
        if ds.dtype.kind not in "biuf":
            self.fail(ds.name, f"has dtype {ds.dtype}, expected numbers")
        if shape is not None and tuple(ds.shape) != tuple(shape):
            self.fail(ds.name, f"has shape {tuple(ds.shape)}, expected {tuple(shape)}")
        if lead is not None and tuple(ds.shape[: len(lead)]) != tuple(lead):
            self.fail(ds.name, f"has shape {tuple(ds.shape)}, expected the grid {tuple(lead)} first")
        return ds[()]

    def floats(self, ds: h5py.Dataset, shape: Sequence[int] | None = None, lead: Sequence[int] | None = None) -> np.ndarray:
        """:meth:`numeric`, and of a floating-point dtype: schedgen writes every value (gains,
        models, trims, margins, metrics, axes) as float64, NaN marking a point without one. An
        integer or boolean table has no NaN for a hole and is another tool's file, not a schedule."""
        if ds.dtype.kind != "f":
            self.fail(ds.name, f"has dtype {ds.dtype}, expected floating-point numbers (float64, as schedgen writes)")
        return self.numeric(ds, shape, lead)

    def labels(self, name: str, group: h5py.Group | None = None) -> int:
        return len(self.names(name, group))

    def names(self, name: str, group: h5py.Group | None = None) -> list[str]:
        """A label dataset: a 1-D list of distinct UTF-8 names."""
        ds = self.dataset(name, group)
        if ds.ndim != 1:
            self.fail(ds.name, f"is {ds.ndim}-D, expected a 1-D list of names")
        if ds.dtype.kind not in "OSU" and ds.size:  # h5py stores an empty list as float64
            self.fail(ds.name, f"has dtype {ds.dtype}, expected a list of names (strings)")
        out = []
        for v in ds[()]:
            if isinstance(v, bytes):
                try:
                    v = v.decode()
                except UnicodeDecodeError:
                    self.fail(ds.name, f"holds {v[:20]!r}, expected UTF-8 names")
            out.append(str(v))
        if len(set(out)) != len(out):
            dup = next(n for n in out if out.count(n) > 1)
            self.fail(ds.name, f"names {dup!r} twice, expected distinct names")
        return out

    def subset(self, ds_name: str, names: list[str], allowed: list[str], what: str) -> None:
        bad = [n for n in names if n not in allowed]
        if bad:
            self.fail(ds_name, f"names {bad[0]!r}, which is not one of the file's {what} {allowed}")

    def strings(self, ds: h5py.Dataset, shape: tuple[int, ...] | None = None) -> None:
        if ds.dtype.kind not in "OSU":
            self.fail(ds.name, f"has dtype {ds.dtype}, expected text")
        if shape is not None and tuple(ds.shape) != tuple(shape):
            self.fail(ds.name, f"has shape {tuple(ds.shape)}, expected {tuple(shape)}")

    def flags(self, ds: h5py.Dataset, shape: tuple[int, ...]) -> np.ndarray:
        a = self.numeric(ds, shape)
        bad = ~np.isin(a, (0, 1))
        if bad.any():
            self.fail(ds.name, f"holds {a[bad].ravel()[0].item()!r}, expected 0 or 1")
        return a.astype(bool)

    def node(self, index: Sequence[int]) -> str:
        return ", ".join(f"{n} {v[i]:g}" for (n, v), i in zip(self.axes, index))

    def finite_at(self, ds: h5py.Dataset, data: np.ndarray, mask: np.ndarray, what: str,
                  bound: float | None = None) -> None:
        """Finite at every ``mask`` node (and, with ``bound``, of magnitude at most ``bound``)."""
        if data.dtype.kind not in "fiu" or not mask.any():
            return
        flat = data.reshape(*mask.shape, -1)
        bad = mask & ~np.isfinite(flat).all(axis=-1)
        if bad.any():
            i = tuple(int(x) for x in np.argwhere(bad)[0])
            self.fail(ds.name, f"is not finite (NaN or inf) at the {what} node {self.node(i)}")
        if bound is not None and flat.size:
            big = mask & (np.abs(flat) > bound).any(axis=-1)
            if big.any():
                i = tuple(int(x) for x in np.argwhere(big)[0])
                value = float(flat[i][np.argmax(np.abs(flat[i]))])
                self.fail(ds.name, f"holds {value:.6g} at the {what} node {self.node(i)}, expected a magnitude of at "
                                   f"most {bound:g} (no design has such values)")

    def sizes(self, names: list[str]) -> None:
        """No dataset declares more data than the file holds. schedgen writes every dataset whole
        and uncompressed, so a larger one is compressed or unallocated storage (a 10**10-point
        axis costs nothing on disk): reading it would exhaust memory.

        The same walk over the file notes the first dataset whose dimension scales disagree with
        the root ``axes`` ``names`` (:meth:`scales` reports it once the axes themselves are checked):
        one walk instead of two, and each scale's name looked up once (h5py's ``name`` is slow).
        """
        try:
            file_bytes = Path(self.f.filename).stat().st_size
        except (OSError, TypeError, ValueError):
            file_bytes = None  # an in-memory file: nothing to compare with
        limit = 2 * (file_bytes or 0) + 65536
        axes = {n: i for i, n in enumerate(names)}
        scale_names: dict[Any, str] = {}
        self._scale_mismatch: tuple[str, int, str] | None = None
        # h5py's low-level API: the high-level Dataset, dims and name objects the walk would make
        # for every dataset were half the cost of opening a schedule (0.19 s for a 2 x 2 file)
        from h5py import h5d, h5ds, h5i, h5o

        def text(raw: bytes) -> str:  # as h5py names objects: UTF-8, else the bytes' repr
            try:
                return raw.decode("utf-8")
            except UnicodeDecodeError:
                return str(raw)

        def scale_of(dsid: Any, i: int) -> str:
            if not h5ds.get_num_scales(dsid, i):
                return ""
            found: list[Any] = []
            h5ds.iterate(dsid, i, found.append, 0)
            sc = found[0]
            if sc not in scale_names:
                scale_names[sc] = text(h5i.get_name(sc))
            return scale_names[sc]

        def visit(raw: bytes, info: Any) -> tuple[str, str] | None:
            if info.type != h5o.TYPE_DATASET:
                return None
            name = text(raw)
            dsid = h5d.open(self.f.id, raw)
            shape = dsid.shape  # None for an empty (null) dataspace
            size = 0 if shape is None else int(np.prod(shape, dtype=np.float64))
            if self._scale_mismatch is None and name.rsplit("/", 1)[-1] not in axes:
                # (an axis: each stage group holds a copy of the axes as its scales)
                for i in range(min(dsid.rank, len(names))):
                    try:
                        scale = scale_of(dsid, i)
                    except (RuntimeError, OSError, KeyError, ValueError):  # a scale replaced by a plain dataset:
                        continue  # the label checks name it
                    base = scale.rsplit("/", 1)[-1]
                    if base in axes and axes[base] != i:
                        self._scale_mismatch = (name, i, scale)
                        break
            if file_bytes is not None:
                itemsize = dsid.dtype.itemsize
                declared = int(np.prod(shape, dtype=np.float64) * itemsize) if shape else itemsize
                if declared > limit:
                    return (f"/{name}", f"declares {shape} values ({declared / 1e9:.3g} GB), more than the "
                                        f"{file_bytes / 1e6:.3g} MB file holds (compressed or unallocated storage)")
                if size and dsid.get_storage_size() == 0:  # h5py create_dataset(shape=...) never written
                    return (f"/{name}", "was never written (no storage allocated: it would read as its fill value, "
                                        "e.g. zero gains at designed nodes)")
            return None

        def guarded(raw: bytes, info: Any) -> Any:
            try:
                return visit(raw, info)
            except Exception as exc:  # noqa: BLE001 - re-raised below, outside HDF5
                return exc

        # a problem stops the walk and is raised outside HDF5's callback (an exception raised in
        # one reaches the caller as a SystemError)
        problem = h5o.visit(self.f.id, guarded, info=True)
        if isinstance(problem, Exception):
            raise problem
        if problem is not None:
            self.fail(*problem)

    def links(self) -> None:
        """No external link: a schedule is one self-contained file. HDF5 would follow one into
        any other file (serving its data as this file's, or blocking on a FIFO)."""
        from h5py import h5l

        def visit(raw: bytes, info: Any) -> bytes | None:
            # H5Lvisit: every link once, into each group once (a group linked twice is walked once),
            # never through a soft or external link; nothing is opened. The first external link
            # stops the walk (it is read and reported outside HDF5's callback)
            return raw if info.type == h5l.TYPE_EXTERNAL else None

        raw = self.f.id.links.visit(visit, info=True)
        if raw is not None:
            filename, path = (x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x)
                              for x in self.f.id.links.get_val(raw))
            self.fail(f"/{raw.decode('utf-8', 'replace')}", f"is an external link to '{filename}' {path}; "
                                                            "expected data in this file")

    # -- the parts ----------------------------------------------------------------------------

    def root(self) -> tuple[int, ...]:
        f = self.f
        if f.attrs.get("format") != FORMAT:
            raise ScheduleFileError(f"schedule: '{self.path}' is not a schedgen schedule (no format='{FORMAT}' attribute)")
        version = f.attrs.get("format_version", FORMAT_VERSION)
        if isinstance(version, (bool, np.bool_)) or not isinstance(version, (int, np.integer)) \
                or not 1 <= int(version) <= FORMAT_VERSION:
            self.fail("root attribute 'format_version'", f"is {version!r}, expected an integer from 1 to {FORMAT_VERSION} "
                                                        "(a newer schedgen wrote it, or another tool)")
        raw = f.attrs.get("axes")
        if isinstance(raw, bytes):
            raw = raw.decode(errors="replace")
        if not isinstance(raw, str) or not [a for a in raw.split(",") if a]:
            self.fail("root attribute 'axes'", f"is {raw!r}, expected comma-separated grid axis names")
        names = [a for a in raw.split(",") if a]
        if len(set(names)) != len(names):
            self.fail("root attribute 'axes'", f"repeats a name: {names}")
        self.links()  # before anything is followed
        self.sizes(names)  # before any dataset is read
        self.axes: list[tuple[str, np.ndarray]] = []
        for name in names:
            ds = self.dataset(name)
            v = self.floats(ds)
            if v.ndim != 1 or v.size == 0:
                self.fail(ds.name, f"has shape {v.shape}, expected a non-empty 1-D axis")
            if not np.isfinite(v).all():
                self.fail(ds.name, "holds NaN or inf breakpoints")
            if (np.abs(v) > MAX_TABLE_VALUE).any():
                self.fail(ds.name, f"holds the breakpoint {float(v[np.argmax(np.abs(v) > MAX_TABLE_VALUE)]):g}, expected "
                                   f"breakpoints within +-{MAX_TABLE_VALUE:g}")
            d = np.diff(v.astype(float))
            if (d <= 0).any():
                k = int(np.argmax(d <= 0))
                self.fail(ds.name, f"is not strictly increasing ({v[k]:g} then {v[k + 1]:g}); "
                                   "axes must be sorted ascending")
            self.axes.append((name, v))
        self.scales(names)
        return tuple(len(v) for _, v in self.axes)

    def scales(self, names: list[str]) -> None:
        """The grid datasets' dimension scales agree with the root ``axes`` order: an edited
        ``axes`` on a square grid passes every shape check, and every lookup would then read
        the altitude breakpoints as airspeeds."""
        hit = getattr(self, "_scale_mismatch", None)  # found by the walk of :meth:`sizes`
        if hit is not None:
            name, i, scale = hit
            self.fail(f"/{name}", f"dimension {i} is scaled by {scale}, but the root attribute 'axes' "
                                  f"{','.join(names)!r} puts {names[i]!r} there")

    def envelope(self, grid: tuple[int, ...], required: bool) -> np.ndarray | None:
        f = self.f
        if not required and "linear" not in f:  # a lookup-only file: designs without the linear models
            trim = f.get("trim")
            if isinstance(trim, h5py.Group) and "feasible" in trim:
                return self.flags(self.dataset("feasible", trim), grid)
            return None
        self.model_names = {"state": self.names("state"), "input": self.names("input"),
                            "output": self.names("output") if "output" in f else []}
        nx, nu, ny = (len(self.model_names[k]) for k in ("state", "input", "output"))
        if "trim" not in f or not isinstance(f["trim"], h5py.Group):
            self.fail("/trim", "missing; was it written by 'schedgen trim'?")
        if "linear" not in f or not isinstance(f["linear"], h5py.Group):
            self.fail("/linear", "missing; was it written by 'schedgen trim'?")
        feasible = self.flags(self.dataset("feasible", f["trim"]), grid)
        for name, tail in (("A", (nx, nx)), ("B", (nx, nu)), ("C", (ny, nx)), ("D", (ny, nu))):
            if name in ("C", "D") and name not in f["linear"]:
                continue
            ds = self.dataset(name, f["linear"])
            self.finite_at(ds, self.floats(ds, (*grid, *tail)), feasible, "feasible")
        for name, tail in (("x", (nx,)), ("u", (nu,)), ("y", (ny,)), ("residual", ())):
            if name in f["trim"]:
                ds = self.dataset(name, f["trim"])
                data = self.floats(ds, (*grid, *tail))
                if name in ("x", "u"):  # the design stage copies them into every loop's trim
                    self.finite_at(ds, data, feasible, "feasible", MAX_TABLE_VALUE)
        for name in ("reason", "method"):
            if name in f["trim"]:
                ds = self.dataset(name, f["trim"])
                if tuple(ds.shape) != grid:
                    self.fail(ds.name, f"has shape {tuple(ds.shape)}, expected the grid {grid}")
        return feasible

    def design(self, grid: tuple[int, ...], feasible: np.ndarray | None) -> None:
        for name, g in self.groups("design", "loop"):
            upstream = g.attrs.get("trim_config_sha256")
            root = self.f.attrs.get("config_sha256")
            if not self.full and upstream is not None and root is not None and str(upstream) != str(root):
                raise ScheduleFileError(f"schedule: '{self.path}' {g.name}: was designed on another envelope (its "
                                        "trim_config_sha256 differs from the root config_sha256); run 'schedgen design' again")
            loop_names = {lab: self.names(lab, g) for lab in ("loop_state", "loop_input", "loop_output")}
            sizes = {lab: len(v) for lab, v in loop_names.items()}
            model = getattr(self, "model_names", None)
            if model is not None:
                self.subset(f"{g.name}/loop_state", loop_names["loop_state"], model["state"], "states")
                self.subset(f"{g.name}/loop_input", loop_names["loop_input"], model["input"], "inputs")
                self.subset(f"{g.name}/loop_output", loop_names["loop_output"], model["output"] + model["state"],
                            "outputs or states")
            sizes["ref_state"] = self.labels("ref_state", g) if "ref_state" in g else None  # type: ignore[assignment]
            designed = self.flags(self.dataset("designed", g), grid)
            hole = designed & ~feasible if feasible is not None else np.zeros(grid, dtype=bool)
            if hole.any():
                i = tuple(int(x) for x in np.argwhere(hole)[0])
                self.fail(f"{g.name}/designed", f"is 1 at the node {self.node(i)}, where the trim is infeasible "
                                                "(/trim/feasible = 0)")
            sizes["servo_state"] = sizes["loop_output"] + sizes["loop_state"]
            sizes["pole"] = None  # type: ignore[assignment]
            fields = dict(DESIGN_FIELDS)
            fields.update({k: v for k, v in STAGE_DESIGN_FIELDS.items() if self.full or k in g})
            for k, dims in fields.items():
                ds = self.dataset(k, g)
                if k == "reason":
                    if tuple(ds.shape) != grid:
                        self.fail(ds.name, f"has shape {tuple(ds.shape)}, expected the grid {grid}")
                    continue
                tail = None if any(sizes.get(d) is None for d in dims) else tuple(sizes[d] for d in dims)  # type: ignore[misc]
                data = self.floats(ds, (*grid, *tail) if tail is not None else None, lead=grid)
                if ds.ndim != len(grid) + len(dims):
                    self.fail(ds.name, f"has shape {tuple(ds.shape)}, expected {len(grid) + len(dims)} dimensions")
                if k in DESIGN_FIELDS:  # what lookups, the law and export-c serve
                    self.finite_at(ds, data, designed, "designed", MAX_TABLE_VALUE)
                elif k in ("A_p", "B_p", "C_p", "D_p"):
                    self.finite_at(ds, data, designed, "designed")
            for k in TUNE_FLOAT_FIELDS:
                if k in g:
                    self.floats(self.dataset(k, g), lead=grid)
            for k in ("tuned", "margins_met"):
                if k in g:
                    self.flags(self.dataset(k, g), grid)
            a = g.get("adaptive")
            if isinstance(a, h5py.Group):  # its shapes and values: schedule.file.read_adaptive, for its readers
                for k in (*ADAPTIVE_FIELDS, "gamma"):
                    ds = a.get(k)
                    if isinstance(ds, h5py.Dataset) and ds.dtype.kind != "f":
                        self.fail(ds.name, f"has dtype {ds.dtype}, expected floating-point numbers (float64, as schedgen writes)")

    def margins(self, grid: tuple[int, ...]) -> None:
        for name, g in self.groups("margins", "loop"):
            for k, ds in g.items():
                if k in ("stable", "meets_requirements") or k.startswith(("input_", "output_", "multiloop_")):
                    if not isinstance(ds, h5py.Dataset) or tuple(ds.shape[: len(grid)]) != grid:
                        shape = tuple(ds.shape) if isinstance(ds, h5py.Dataset) else "a group"
                        self.fail(f"{g.name}/{k}", f"has shape {shape}, expected the grid {grid} first")
            n_in, n_out = self.labels("loop_input", g), self.labels("loop_state", g)
            for k in MARGIN_FIELDS:
                ds = self.dataset(k, g)
                tail = (n_in,) if k.startswith("input_") else (n_out,) if k.startswith("output_") else ()
                if k in ("stable", "meets_requirements"):
                    self.flags(ds, grid)
                else:
                    self.floats(ds, (*grid, *tail))
            if "failures" in g:
                ds = self.dataset("failures", g)
                self.strings(ds, (ds.shape[0],) if ds.ndim == 1 else None)

    def simulation(self) -> None:
        for name, g in self.groups("simulation", "scenario", say_top=True):
            sizes = {lab: self.labels(lab, g) for lab in ("regulated_output", "input", "state")}
            lead = tuple(self.dataset("completed", g).shape)
            if not lead:
                self.fail(f"{g.name}/completed", "is a scalar, expected one flag per simulated point")
            for k, dim in SIMULATION_FIELDS.items():
                ds = self.dataset(k, g)
                shape = (*lead, sizes[dim]) if dim else lead
                if k in SIMULATION_FLAGS:
                    self.flags(ds, shape)
                elif k == "reason":
                    self.strings(ds, shape)
                else:
                    self.floats(ds, shape)
            if "failures" in g:
                ds = self.dataset("failures", g)
                self.strings(ds, (ds.shape[0],) if ds.ndim == 1 else None)
            flown = self.dataset("flown", g)[()].astype(bool).ravel()
            h = g.get("history")
            if h is None:
                continue
            if not isinstance(h, h5py.Group):
                self.fail(f"{g.name}/history", "is not a group")
            hs = {lab: self.labels(lab, h) for lab in ("regulated_output", "input", "driven_input", "state")}
            idx = self.numeric(self.dataset("history_point", h))
            if idx.ndim != 1 or idx.dtype.kind not in "iu" or (idx < 0).any() or (idx >= flown.size).any():
                self.fail(f"{h.name}/history_point", f"holds {idx!r:.60}, expected indices of the scenario's "
                                                     f"{flown.size} points")
            t = self.floats(self.dataset("time", h))
            if t.ndim != 1 or not np.isfinite(t).all() or (np.diff(t) <= 0).any():
                self.fail(f"{h.name}/time", "is not a finite, strictly increasing 1-D time axis")
            k, T = idx.size, t.size
            for key, dim in HISTORY_FIELDS.items():
                ds = self.dataset(key, h)
                shape = (k, T, hs[dim]) if dim else (k,)
                if key in ("completed", "limited"):
                    self.flags(ds, shape)
                elif key == "reason":
                    self.strings(ds, shape)
                else:
                    self.floats(ds, shape)


def validate_schedule(f: h5py.File, path: str | Path, envelope: bool = True) -> tuple[int, ...]:
    """Check an open schedule file against the contract (module docstring); returns the grid shape.

    ``envelope=False`` (the lookup) accepts a file of designs without ``/trim`` and ``/linear``
    (they are checked when present).

    Raises
    ------
    ScheduleFileError
        One line naming the first offending dataset or attribute.
    """
    c = _Checker(f, Path(path))
    c.full = envelope
    try:
        grid = c.root()
        feasible = c.envelope(grid, envelope)
        c.design(grid, feasible)
        c.margins(grid)
        c.simulation()
    except ScheduleFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError, IndexError, RuntimeError) as exc:
        # h5py reports unreadable (truncated, corrupted) datasets as OSError and friends
        raise ScheduleFileError(f"schedule: '{path}' cannot be read (truncated or corrupt?): "
                                f"{type(exc).__name__}: {' '.join(str(exc).split())}") from None
    return grid



def stale_margins(f: h5py.File) -> list[str]:
    """Loops whose ``/margins/<loop>`` was computed for another design than the stored one.

    ``design`` removes such groups when it replaces a loop, so only a file changed by other tools
    (or an older schedgen) has them; readers that present margins refuse them.
    """
    out = []
    top = f.get("margins")
    if not isinstance(top, h5py.Group):
        return out
    for name, g in top.items():
        if not isinstance(g, h5py.Group):
            continue
        d = f.get(f"design/{name}")
        if d is None or ("design_id" in g.attrs and str(g.attrs["design_id"]) != str(d.attrs.get("design_id", ""))):
            out.append(name)
    return out
