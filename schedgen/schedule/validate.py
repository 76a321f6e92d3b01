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
  ``(*grid, rows, cols)`` matching the loop's labels and finite at designed nodes;
- every ``/margins/<loop>``: grid-shaped datasets.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np

from schedgen.errors import ScheduleFileError

__all__ = ["validate_schedule", "stale_margins", "DESIGN_FIELDS", "STAGE_DESIGN_FIELDS"]

FORMAT = "schedgen-schedule"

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


class _Checker:
    def __init__(self, f: h5py.File, path: Path) -> None:
        self.f, self.path = f, path
        self.full = True  # the stages' readers: every dataset the stages use is required

    def fail(self, what: str, problem: str) -> None:
        raise ScheduleFileError(f"schedule: '{self.path}' {what}: {problem}; the file is damaged or was not written by schedgen")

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

    def labels(self, name: str, group: h5py.Group | None = None) -> int:
        ds = self.dataset(name, group)
        if ds.ndim != 1:
            self.fail(ds.name, f"is {ds.ndim}-D, expected a 1-D list of names")
        return int(ds.shape[0])

    def flags(self, ds: h5py.Dataset, shape: tuple[int, ...]) -> np.ndarray:
        a = self.numeric(ds, shape)
        bad = ~np.isin(a, (0, 1))
        if bad.any():
            self.fail(ds.name, f"holds {a[bad].ravel()[0]!r}, expected 0 or 1")
        return a.astype(bool)

    def node(self, index: Sequence[int]) -> str:
        return ", ".join(f"{n} {v[i]:g}" for (n, v), i in zip(self.axes, index))

    def finite_at(self, ds: h5py.Dataset, data: np.ndarray, mask: np.ndarray, what: str) -> None:
        if data.dtype.kind != "f" or not mask.any():
            return
        bad = mask & ~np.isfinite(data.reshape(*mask.shape, -1)).all(axis=-1)
        if bad.any():
            i = tuple(int(x) for x in np.argwhere(bad)[0])
            self.fail(ds.name, f"is not finite (NaN or inf) at the {what} node {self.node(i)}")

    # -- the parts ----------------------------------------------------------------------------

    def root(self) -> tuple[int, ...]:
        f = self.f
        if f.attrs.get("format") != FORMAT:
            raise ScheduleFileError(f"schedule: '{self.path}' is not a schedgen schedule (no format='{FORMAT}' attribute)")
        raw = f.attrs.get("axes")
        if isinstance(raw, bytes):
            raw = raw.decode(errors="replace")
        if not isinstance(raw, str) or not [a for a in raw.split(",") if a]:
            self.fail("root attribute 'axes'", f"is {raw!r}, expected comma-separated grid axis names")
        names = [a for a in raw.split(",") if a]
        if len(set(names)) != len(names):
            self.fail("root attribute 'axes'", f"repeats a name: {names}")
        self.axes: list[tuple[str, np.ndarray]] = []
        for name in names:
            ds = self.dataset(name)
            v = self.numeric(ds)
            if v.ndim != 1 or v.size == 0:
                self.fail(ds.name, f"has shape {v.shape}, expected a non-empty 1-D axis")
            if not np.isfinite(v).all():
                self.fail(ds.name, "holds NaN or inf breakpoints")
            d = np.diff(v.astype(float))
            if (d <= 0).any():
                k = int(np.argmax(d <= 0))
                self.fail(ds.name, f"is not strictly increasing ({v[k]:g} then {v[k + 1]:g}); "
                                   "axes must be sorted ascending")
            self.axes.append((name, v))
        return tuple(len(v) for _, v in self.axes)

    def envelope(self, grid: tuple[int, ...], required: bool) -> np.ndarray | None:
        f = self.f
        if not required and "linear" not in f:  # a lookup-only file: designs without the linear models
            trim = f.get("trim")
            if isinstance(trim, h5py.Group) and "feasible" in trim:
                return self.flags(self.dataset("feasible", trim), grid)
            return None
        nx, nu = self.labels("state"), self.labels("input")
        ny = self.labels("output") if "output" in f else 0
        if "trim" not in f or not isinstance(f["trim"], h5py.Group):
            self.fail("/trim", "missing; was it written by 'schedgen trim'?")
        if "linear" not in f or not isinstance(f["linear"], h5py.Group):
            self.fail("/linear", "missing; was it written by 'schedgen trim'?")
        feasible = self.flags(self.dataset("feasible", f["trim"]), grid)
        for name, tail in (("A", (nx, nx)), ("B", (nx, nu)), ("C", (ny, nx)), ("D", (ny, nu))):
            if name in ("C", "D") and name not in f["linear"]:
                continue
            ds = self.dataset(name, f["linear"])
            self.finite_at(ds, self.numeric(ds, (*grid, *tail)), feasible, "feasible")
        for name, tail in (("x", (nx,)), ("u", (nu,)), ("y", (ny,)), ("residual", ())):
            if name in f["trim"]:
                self.numeric(self.dataset(name, f["trim"]), (*grid, *tail))
        for name in ("reason", "method"):
            if name in f["trim"]:
                ds = self.dataset(name, f["trim"])
                if tuple(ds.shape) != grid:
                    self.fail(ds.name, f"has shape {tuple(ds.shape)}, expected the grid {grid}")
        return feasible

    def design(self, grid: tuple[int, ...], feasible: np.ndarray | None) -> None:
        top = self.f.get("design")
        if top is None:
            return
        if not isinstance(top, h5py.Group):
            self.fail("/design", "is not a group")
        for name, g in top.items():
            if not isinstance(g, h5py.Group):
                self.fail(f"/design/{name}", "is not a group (one group per loop expected)")
            upstream = g.attrs.get("trim_config_sha256")
            root = self.f.attrs.get("config_sha256")
            if not self.full and upstream is not None and root is not None and str(upstream) != str(root):
                raise ScheduleFileError(f"schedule: '{self.path}' {g.name}: was designed on another envelope (its "
                                        "trim_config_sha256 differs from the root config_sha256); run 'schedgen design' again")
            sizes = {lab: self.labels(lab, g) for lab in ("loop_state", "loop_input", "loop_output")}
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
                data = self.numeric(ds, (*grid, *tail) if tail is not None else None, lead=grid)
                if ds.ndim != len(grid) + len(dims):
                    self.fail(ds.name, f"has shape {tuple(ds.shape)}, expected {len(grid) + len(dims)} dimensions")
                if k in DESIGN_FIELDS or k in ("A_p", "B_p", "C_p", "D_p"):
                    self.finite_at(ds, data, designed, "designed")

    def margins(self, grid: tuple[int, ...]) -> None:
        top = self.f.get("margins")
        if top is None:
            return
        if not isinstance(top, h5py.Group):
            self.fail("/margins", "is not a group")
        for name, g in top.items():
            if not isinstance(g, h5py.Group):
                self.fail(f"/margins/{name}", "is not a group (one group per loop expected)")
            for k, ds in g.items():
                if k in ("stable", "meets_requirements") or k.startswith(("input_", "output_", "multiloop_")):
                    if not isinstance(ds, h5py.Dataset) or tuple(ds.shape[: len(grid)]) != grid:
                        shape = tuple(ds.shape) if isinstance(ds, h5py.Dataset) else "a group"
                        self.fail(f"{g.name}/{k}", f"has shape {shape}, expected the grid {grid} first")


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
