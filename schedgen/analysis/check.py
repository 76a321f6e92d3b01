"""Check a schedule *between* its grid points: is the interpolated schedule still a good controller?

At the centre of every grid cell whose corners are all designed, the model is trimmed afresh and
linearized (model, condition and trim settings from the configuration stored in the file), the
loop plant is cut out as the design stage does (:func:`schedgen.design.cut_plant`), and the gains
interpolated there (multilinear :meth:`schedgen.schedule.lookup.Schedule.lookup`, the scheme a run-time
implementation uses) are applied:

* closed-loop stability: the eigenvalues of the extended closed loop (plant and integrators,
  ``d/dt [e; x] = ([[0, C_p], [0, A_p]] - [D_p; B_p] [K_I, K_Px]) [e; x]``; the reference model
  is stable and outside the loop, so it cannot change stability), stable when every eigenvalue
  has ``Re < -1e-10 (1 + |lambda|)``;
* the stability margins at the plant input (:func:`schedgen.analysis.margins.compute_margins` with the
  configuration's ``[margins]``: actuators, delays, requirement), loop at a time.

Loops with adaptive design data are also checked halfway between nodes (every edge midpoint, face
and cell centre): the interpolated ``P`` (or ``P_nu^-1``) must still satisfy the Lyapunov
inequality with the interpolated ``A_cl`` (or ``A_cl - L_nu``), :mod:`schedgen.analysis.adaptive_check`.

A cell *fails* when the interpolated loop is unstable there or misses the input gain/phase
margin requirement. For each failing cell the report says whether its corner nodes (with their
own design) meet the requirement, which separates an interpolation problem from a design that
already misses the requirement at the nodes. Cells whose centre cannot be trimmed are listed
separately (the schedule interpolates across a point where no steady flight exists).

A schedule made from linear models written elsewhere (``write_linear_models``: root attribute
``model = "external"``, no nonlinear model to re-trim) is checked against the *interpolated*
stored loop plants instead: at a cell centre the multilinear interpolation of ``A_p, B_p, C_p,
D_p`` (the mean of the cell's corners) meets the interpolated gains.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import h5py
import numpy as np

from schedgen.errors import ConfigError, SchedgenError, ScheduleFileError
from schedgen.schedule.lookup import Schedule, open_schedule

__all__ = ["STABILITY_TOL", "CellCheck", "LoopCheck", "CheckResult", "check_schedule", "format_report"]

#: An eigenvalue is stable when ``Re < -STABILITY_TOL * (1 + |lambda|)`` (as the margins stage).
STABILITY_TOL: float = 1e-10


@dataclass(frozen=True)
class CellCheck:
    """The check of one grid cell of one loop.

    Attributes
    ----------
    index : tuple of int
        Lower-corner node index per axis (the cell spans ``index`` to ``index + 1``).
    lower, upper : dict of str to float
        Axis values of the lower and upper corner.
    centre : dict of str to float
        Where the check was made.
    status : {"ok", "unstable", "margins", "untrimmable"}
    trim_reason : str
        Why the centre could not be trimmed (``status == "untrimmable"``), else ``''``.
    max_real : float
        Largest real part of the extended closed-loop eigenvalues, 1/s (NaN if untrimmable).
    margins : dict of str to numpy.ndarray
        Per input channel: ``input_gm_lower_db``, ``input_gm_upper_db``, ``input_pm_deg``,
        ``input_disk_margin`` (empty if untrimmable).
    failures : list of str
        The input requirements missed (empty when the cell passes).
    corners_meet : bool or None
        Whether every corner node meets the input requirement with its own design (None if the
        cell is not failing).
    """

    index: tuple[int, ...]
    lower: dict[str, float]
    upper: dict[str, float]
    centre: dict[str, float]
    status: str
    trim_reason: str = ""
    max_real: float = float("nan")
    margins: dict[str, np.ndarray] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)
    corners_meet: bool | None = None

    @property
    def failing(self) -> bool:
        """True for ``unstable`` and ``margins``."""
        return self.status in ("unstable", "margins")


@dataclass(frozen=True)
class LoopCheck:
    """All cells of one loop.

    Attributes
    ----------
    loop : str
    cells : list of CellCheck
        Checked cells (all corners designed), C order.
    skipped : int
        Cells with a corner that has no design (not checked: a lookup there raises anyway).
    inputs : tuple of str
    """

    loop: str
    cells: list[CellCheck]
    skipped: int
    inputs: tuple[str, ...]

    def count(self, status: str) -> int:
        """Number of cells with ``status``."""
        return sum(c.status == status for c in self.cells)

    @property
    def evaluated(self) -> int:
        """Cells whose interpolated loop was actually analysed (trimmed centre, every corner
        designed): ``ok``, ``unstable`` or ``margins``."""
        return sum(c.status != "untrimmable" for c in self.cells)

    def why_unchecked(self) -> str:
        """Why no cell was analysed (empty when some was): the cell counts by cause."""
        if self.evaluated:
            return ""
        n = self.skipped + len(self.cells)
        parts = [f"{self.skipped} with a corner that has no design"] if self.skipped else []
        if self.cells:
            parts.append(f"{len(self.cells)} whose centre cannot be trimmed")
        return f"{n} cell(s): " + ", ".join(parts) if n else "the grid has no cell"

    @property
    def failing(self) -> list[CellCheck]:
        """Cells that fail (unstable or missing the input-margin requirement)."""
        return [c for c in self.cells if c.failing]


@dataclass(frozen=True)
class CheckResult:
    """What :func:`check_schedule` found.

    Attributes
    ----------
    path : Path
    axes : tuple of str
    units : dict of str to str
    requirement : tuple of float
        ``(gain_margin_db, phase_margin_deg)``.
    loops : list of LoopCheck
    """

    path: Path
    axes: tuple[str, ...]
    units: dict[str, str]
    requirement: tuple[float, float]
    loops: list[LoopCheck]
    adaptive: list[Any] = field(default_factory=list)  # AdaptiveLoopCheck per loop with adaptive data

    @property
    def ok(self) -> bool:
        """True when no checked cell of any loop fails (adaptive Lyapunov inequality included)."""
        return not any(lc.failing for lc in self.loops) and not any(a.failing for a in self.adaptive)

    @property
    def unchecked(self) -> list[LoopCheck]:
        """Loops of which no cell was analysed: the check shows nothing about them (a vacuous pass)."""
        return [lc for lc in self.loops if not lc.evaluated]

    @property
    def passed(self) -> bool:
        """True when no cell fails *and* every loop had a cell analysed (``schedgen check`` exit 0)."""
        return self.ok and not self.unchecked

    def unchecked_message(self) -> str:
        """One line naming every loop of which no cell was analysed, and why (empty when none)."""
        if not self.unchecked:
            return ""
        why = "; ".join(f"loop '{lc.loop}': {lc.why_unchecked()}" for lc in self.unchecked)
        return (f"check: no cell could be checked for {len(self.unchecked)} loop(s) ({why}); nothing shows the "
                "interpolated gains meet the requirement there: expected at least one cell with all corners "
                "designed and a trimmable centre (exit code 3)")

    def loop(self, name: str) -> LoopCheck:
        """The check of loop ``name``."""
        for lc in self.loops:
            if lc.loop == name:
                return lc
        raise KeyError(name)


# ------------------------------------------------------------------------------------------ helpers


def _loop_spec(sched_loop: Any, model_outputs: Sequence[str]) -> SimpleNamespace:
    """What :func:`schedgen.design.cut_plant` needs of a loop, from the file's own labels (model
    outputs are looked up before states, as the config parser does)."""
    kinds = tuple("output" if y in model_outputs else "state" for y in sched_loop.outputs)
    return SimpleNamespace(states=sched_loop.states, inputs=sched_loop.inputs, outputs=sched_loop.outputs, output_kinds=kinds)


def _servo_closed_loop(A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray, K_I: np.ndarray,
                       K_Px: np.ndarray) -> np.ndarray:
    """``[[0, C_p], [0, A_p]] - [D_p; B_p] [K_I, K_Px]``, batched."""
    p, n = C_p.shape[-2:]
    lead = A_p.shape[:-2]
    At = np.zeros((*lead, p + n, p + n))
    At[..., :p, p:] = C_p
    At[..., p:, p:] = A_p
    Bt = np.concatenate([D_p, B_p], axis=-2)
    return At - Bt @ np.concatenate([K_I, K_Px], axis=-1)


def _input_failures(res: Any, i: int, inputs: Sequence[str]) -> list[str]:
    """The input-channel (and closed-loop) requirement failures of point ``i``, without the
    ``point N:`` prefix."""
    out = []
    for f in res.failures:
        if f.point == i and f.break_point in ("input", "closed_loop"):
            text = str(f)
            out.append(text.split(": ", 1)[1] if text.startswith("point ") else text)
    return out


def _fmt(point: dict[str, float]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in point.items())


# ------------------------------------------------------------------------------------------ the check


def check_schedule(path: str | Path, config: str | Path | None = None, loops: Sequence[str] | None = None) -> CheckResult:
    """Check the interpolated schedule at the centre of every fully designed grid cell.

    Parameters
    ----------
    path : str or Path
        A schedule with ``/design`` (``schedgen design``).
    config : str or Path, optional
        A configuration whose ``[margins]`` section (requirement, actuators, delays, sensors)
        replaces the one stored in the file. Model, grid, condition and trim settings always come
        from the stored configuration: the schedule was designed for them.
    loops : sequence of str, optional
        Only these loops (default: all).

    Returns
    -------
    CheckResult

    Raises
    ------
    ScheduleFileError
        The file cannot be read, or has no stored configuration.
    SchedgenError
        The stored configuration or ``config`` is invalid, or a loop is unknown.
    """
    from schedgen.analysis.margins import compute_margins
    from schedgen.config import (
        check_same_envelope,
        parse_analysis,
        parse_config,
        read_text,
    )
    from schedgen.design import cut_plant
    from schedgen.envelope.linearize import linearize
    from schedgen.envelope.trim import trim_grid
    from schedgen.schedule.file import check_model_names

    path = Path(path)
    sched: Schedule = open_schedule(path)
    external = sched.model == "external"
    if not external and not sched.config_text.strip():
        raise ScheduleFileError(f"check: '{path}' has no stored configuration (root attribute 'config'); cannot re-trim")
    if external:
        from schedgen.schedule.file import read_envelope

        _, spec = parse_analysis(read_text(config) if config is not None else sched.config_text, read_envelope(path))
    else:
        try:
            cfg = parse_config(sched.config_text, base_dir=path.parent)
        except ScheduleFileError:
            raise
        except SchedgenError as exc:  # not the user's config files: say which text it is
            raise ConfigError(f"check: the configuration stored in '{path}' (root attribute 'config') cannot be used: "
                              f"{exc}") from None
        if tuple(cfg.axis_names) != sched.axes:
            raise ScheduleFileError(f"check: the stored configuration's axes {list(cfg.axis_names)} differ from the file's {list(sched.axes)}")
        spec = cfg.margins
        if config is not None:
            model0 = cfg.model(**{a.name: float(a.values[0]) for a in cfg.axes[2:]})
            text = read_text(config)
            check_same_envelope(text, sched.config_text, f"check: --config '{config}'")  # only its [margins] is used
            _, spec = parse_analysis(text, model0)
    names = list(sched.loops) if loops is None else list(loops)
    for n in names:
        sched.loop(n)  # raises LookupError_ listing the loops

    # --- cells and their centres ---
    bp = [sched.breakpoints[a] for a in sched.axes]
    centres = [(v[:-1] + v[1:]) / 2 if len(v) > 1 else v.copy() for v in bp]
    n_cells = tuple(len(c) for c in centres)
    span = [1 if len(v) > 1 else 0 for v in bp]

    # --- trim and linearize at every centre (one trim_grid per parameter-axis combination) ---
    model = None
    shape = n_cells
    A = B = C = D = None
    feasible = np.zeros(shape, dtype=bool)
    reason = np.full(shape, "", dtype=object)
    extra = list(range(2, len(bp)))
    if external:
        feasible[...] = True
    for combo in itertools.product(*[range(n_cells[d]) for d in extra]) if not external else ():
        params = {sched.axes[d]: float(centres[d][k]) for d, k in zip(extra, combo)}
        model = cfg.model(**params)
        if A is None:
            check_model_names(path, model, "check")
        res = trim_grid(model, centres[0], centres[1], cfg.condition, cfg.trim)
        lin = linearize(model, res.x, res.u)
        if A is None:
            nx, nu, ny = model.nx, model.nu, model.ny
            A, B = np.full((*shape, nx, nx), np.nan), np.full((*shape, nx, nu), np.nan)
            C, D = np.full((*shape, ny, nx), np.nan), np.full((*shape, ny, nu), np.nan)
        sel = (slice(None), slice(None), *combo)
        sub = (n_cells[0], n_cells[1])
        A[sel] = lin.A.reshape(*sub, *lin.A.shape[1:])
        B[sel] = lin.B.reshape(*sub, *lin.B.shape[1:])
        C[sel] = lin.C.reshape(*sub, *lin.C.shape[1:])
        D[sel] = lin.D.reshape(*sub, *lin.D.shape[1:])
        feasible[sel] = res.feasible.reshape(sub).astype(bool)
        reason[sel] = np.array(res.reason, dtype=object).reshape(sub)
    assert model is not None or external

    lower_of = lambda idx: {a: float(v[i]) for a, v, i in zip(sched.axes, bp, idx)}  # noqa: E731
    upper_of = lambda idx: {a: float(v[i + s]) for a, v, i, s in zip(sched.axes, bp, idx, span)}  # noqa: E731
    centre_of = lambda idx: {a: float(c[i]) for a, c, i in zip(sched.axes, centres, idx)}  # noqa: E731

    results = []
    with h5py.File(path, "r") as f:  # stored loop plants, for the margins at the corner nodes
        for name in names:
            L = sched.loop(name)
            designed = L.designed
            # a cell is checked when all its corners are designed
            ok = np.ones(n_cells, dtype=bool)
            for corner in itertools.product(*[range(s + 1) for s in span]):
                ok &= designed[tuple(slice(c, c + n) for c, n in zip(corner, n_cells))]
            checked = [tuple(int(i) for i in idx) for idx in np.argwhere(ok)]
            cells: list[CellCheck] = []
            trimmed = [idx for idx in checked if feasible[idx]]
            if trimmed:
                ti = tuple(np.array(trimmed).T)
                if external:
                    A_p, B_p, C_p, D_p = _centre_plants(f["design"][name], ti, span)
                else:
                    loop = _loop_spec(L, model.outputs)
                    A_p, B_p, C_p, D_p = cut_plant(A[ti], B[ti], C[ti], D[ti], model, loop)
                q = {a: centres[d][ti[d]] for d, a in enumerate(sched.axes)}
                g = sched.lookup(name, fields=("K_I", "K_Px"), **q)
                K_I, K_Px = g.K_I, g.K_Px
                eig = np.linalg.eigvals(_servo_closed_loop(A_p, B_p, C_p, D_p, K_I, K_Px))
                max_real = eig.real.max(axis=-1)
                stable = (eig.real < -STABILITY_TOL * (1.0 + np.abs(eig))).all(axis=-1)
                mres = compute_margins(A_p, B_p, C_p, D_p, K_I, K_Px, L.inputs, L.states, spec)
                node_meets = _node_input_meets(f, name, L, spec, compute_margins)
            by_cell = {idx: k for k, idx in enumerate(trimmed)}
            for idx in checked:
                lo, hi, ce = lower_of(idx), upper_of(idx), centre_of(idx)
                if idx not in by_cell:
                    cells.append(CellCheck(idx, lo, hi, ce, "untrimmable", trim_reason=str(reason[idx])))
                    continue
                k = by_cell[idx]
                margins = {key: mres.arrays()[key][k].copy() for key in
                           ("input_gm_lower_db", "input_gm_upper_db", "input_pm_deg", "input_disk_margin")}
                fails = _input_failures(mres, k, L.inputs)
                if not stable[k]:
                    status = "unstable"
                    fails = [f"closed loop unstable: max Re(eig) = {max_real[k]:+.4g} 1/s"] + \
                            [x for x in fails if "closed loop unstable" not in x]
                elif fails:
                    status = "margins"
                else:
                    status = "ok"
                corners = None
                if status != "ok":
                    corners = all(node_meets[tuple(i + c for i, c in zip(idx, corner))]
                                  for corner in itertools.product(*[range(s + 1) for s in span]))
                cells.append(CellCheck(idx, lo, hi, ce, status, max_real=float(max_real[k]), margins=margins,
                                       failures=fails, corners_meet=corners))
            results.append(LoopCheck(name, cells, int(ok.size - ok.sum()), L.inputs))
    req = spec.requirements
    from schedgen.analysis.adaptive_check import check_adaptive

    return CheckResult(path, sched.axes, dict(sched.axis_units), (req.gain_margin_db, req.phase_margin_deg), results,
                       check_adaptive(sched, names))


def _centre_plants(g: h5py.Group, ti: tuple[np.ndarray, ...], span: Sequence[int]) -> list[np.ndarray]:
    """Stored loop plants interpolated (multilinear) at the centres of the cells ``ti``: the mean
    over each cell's corners."""
    corners = list(itertools.product(*[range(s + 1) for s in span]))
    out = []
    for k in ("A_p", "B_p", "C_p", "D_p"):
        a = g[k][()]
        out.append(sum(a[tuple(i + c for i, c in zip(ti, corner))] for corner in corners) / len(corners))
    return out


def _node_input_meets(f: h5py.File, name: str, L: Any, spec: Any, compute_margins: Any) -> np.ndarray:
    """Grid-shaped: does each designed node meet the input requirement with its own design?"""
    g = f["design"][name]
    shape = L.designed.shape
    n = L.designed.size
    if not all(k in g for k in ("A_p", "B_p", "C_p", "D_p")):
        return np.ones(shape, dtype=bool)  # no stored plant: cannot tell, do not blame the corners
    get = lambda k: g[k][()].reshape(n, *g[k].shape[len(shape):])  # noqa: E731
    idx = np.flatnonzero(L.designed.ravel())
    res = compute_margins(get("A_p")[idx], get("B_p")[idx], get("C_p")[idx], get("D_p")[idx],
                          get("K_I")[idx], get("K_Px")[idx], L.inputs, L.states, spec)
    meets = np.zeros(n, dtype=bool)
    bad = {f.point for f in res.failures if f.break_point in ("input", "closed_loop")}
    meets[idx] = [k not in bad for k in range(len(idx))]
    return meets.reshape(shape)


def format_report(result: CheckResult, limit: int = 30) -> list[str]:
    """The check as text lines: a summary per loop and the failing (then untrimmable) cells."""
    gm, pm = result.requirement
    u = result.units
    lines = [f"check: {result.path.name}: interpolated (multilinear) gains at cell centres; "
             f"input requirement +-{gm:g} dB, {pm:g} deg"]
    for lc in result.loops:
        lines.append(f"loop '{lc.loop}': {len(lc.cells)} cells checked ({lc.skipped} skipped: a corner has no design); "
                     f"{lc.count('unstable')} unstable, {lc.count('margins')} miss the input margins, "
                     f"{lc.count('untrimmable')} centres cannot be trimmed")
        shown = 0
        for c in lc.failing + [c for c in lc.cells if c.status == "untrimmable"]:
            if shown >= limit:
                rest = len(lc.failing) + lc.count("untrimmable") - shown
                lines.append(f"  ... and {rest} more")
                break
            shown += 1
            cell = " x ".join(f"{a} {c.lower[a]:g}-{c.upper[a]:g} {u.get(a, '')}".rstrip() for a in result.axes)
            if c.status == "untrimmable":
                lines.append(f"  UNTRIMMABLE cell {cell}: centre ({_fmt(c.centre)}): {c.trim_reason}")
                continue
            corners = "corners meet the requirement: the interpolation is the problem" if c.corners_meet \
                else "corners already miss it with their own designs"
            lines.append(f"  {c.status.upper()} cell {cell} (centre {_fmt(c.centre)}): " + "; ".join(c.failures)
                         + f" [{corners}]")
    from schedgen.analysis.adaptive_check import format_adaptive

    lines += format_adaptive(result.adaptive, result.axes, u, limit)
    bad = sum(len(lc.failing) for lc in result.loops) + sum(len(a.failing) for a in result.adaptive)
    if bad:
        lines.append(f"check: {bad} cell(s) fail")
    elif result.unchecked:  # not "all pass": nothing was checked there
        lines.append(f"check: no failing cell, but no cell checked for {[lc.loop for lc in result.unchecked]}")
    else:
        lines.append("check: all checked cells pass")
    return lines
