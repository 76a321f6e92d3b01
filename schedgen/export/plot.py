"""Plots of a schedule file (matplotlib, the optional extra ``plot``; rendered with Agg).

:func:`plot_schedule` writes into a directory

* ``envelope.png``: the grid nodes over airspeed x altitude, feasible ones green, infeasible ones
  coloured by reason class (the trim stage's reason with the numbers masked), and per loop the
  feasible nodes that have no design;
* ``gains_<loop>.png``: a heat map of every entry of ``K_I``, ``K_Px`` and ``K_Pxref`` over the
  grid (holes grey);
* ``margins_<loop>.png`` (when ``/margins/<loop>`` exists): per input channel, ``|PM|`` and the
  lower gain margin with a contour line at the requirement.

For grids with more than two axes the maps are slices at the first value of every further axis;
the titles say so.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from schedgen.errors import SchedgenError, ScheduleFileError
from schedgen.schedule.file import check_schedule_file, decode_strings, reason_pattern

__all__ = ["plot_schedule", "reason_class"]

_GREY = "#d0d0d0"
# reason-class colours: no green, which means feasible
_CLASS_COLOURS = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:blue", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def _matplotlib() -> tuple[Any, Any]:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise SchedgenError("plot: matplotlib is not installed; pip install schedgen[plot]") from None
    return Figure, FigureCanvasAgg


def reason_class(text: str, width: int = 70) -> str:
    """A reason with the numbers masked (``#``), shortened to ``width`` characters: the legend key."""
    masked = reason_pattern(text)
    return masked if len(masked) <= width else masked[: width - 3] + "..."


def _edges(v: np.ndarray) -> np.ndarray:
    """Cell edges around node-centred values (half-way between nodes, mirrored at the ends)."""
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[:-1] + v[1:]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


class _File:
    """What the plots need from the file, sliced to altitude x airspeed."""

    def __init__(self, path: Path) -> None:
        check_schedule_file(path)
        try:
            with h5py.File(path, "r") as f:
                self.axes = [a for a in str(f.attrs["axes"]).split(",") if a]
                self.values = {a: f[a][()] for a in self.axes}
                self.units = {a: str(f[a].attrs.get("units", "")) for a in self.axes}
                self.sel = (slice(None), slice(None)) + (0,) * (len(self.axes) - 2)
                self.note = "".join(f", {a} = {self.values[a][0]:g} {self.units[a]} (first of {len(self.values[a])})"
                                    for a in self.axes[2:])
                self.feasible = f["trim/feasible"][()][self.sel].astype(bool)
                self.reason = decode_strings(f["trim/reason"][()])[self.sel]
                self.loops: dict[str, dict[str, Any]] = {}
                if "design" in f:
                    for name in f["design"]:
                        g = f["design"][name]
                        d = {k: g[k][()][self.sel] for k in ("K_I", "K_Px", "K_Pxref", "designed") if k in g}
                        d["reason"] = decode_strings(g["reason"][()])[self.sel] if "reason" in g else None
                        for lab in ("loop_state", "loop_input", "loop_output", "ref_state"):
                            d[lab] = list(decode_strings(g[lab][()])) if lab in g else []
                            d[lab + "_units"] = list(decode_strings(g[f"{lab}_units"][()])) if f"{lab}_units" in g else [""] * len(d[lab])
                        self.loops[name] = d
                self.margins: dict[str, dict[str, Any]] = {}
                if "margins" in f:
                    top = f["margins"]
                    req = (float(top.attrs.get("gain_margin_requirement_db", np.nan)),
                           float(top.attrs.get("phase_margin_requirement_deg", np.nan)))
                    for name in top:
                        g = top[name]
                        if not isinstance(g, h5py.Group):
                            continue
                        m = {k: g[k][()][self.sel] for k in ("input_pm_deg", "input_gm_lower_db", "input_gm_upper_db") if k in g}
                        m["loop_input"] = list(decode_strings(g["loop_input"][()])) if "loop_input" in g else []
                        m["requirement"] = req
                        self.margins[name] = m
        except (OSError, KeyError, ValueError) as exc:
            raise ScheduleFileError(f"plot: '{path}' cannot be read (truncated or corrupt?): {type(exc).__name__}: {exc}") from None

    @property
    def alt(self) -> np.ndarray:
        return self.values[self.axes[0]]

    @property
    def spd(self) -> np.ndarray:
        return self.values[self.axes[1]]

    def xlabel(self) -> str:
        return f"{self.axes[1]} [{self.units[self.axes[1]]}]"

    def ylabel(self) -> str:
        return f"{self.axes[0]} [{self.units[self.axes[0]]}]"


def _save(fig: Any, canvas_cls: Any, path: Path) -> Path:
    canvas_cls(fig)
    fig.savefig(path, dpi=110)
    return path


def _envelope(F: _File, Figure: Any, Canvas: Any, out: Path, name: str) -> Path:
    fig = Figure(figsize=(11, 6.5), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    S, A = np.meshgrid(F.spd, F.alt)
    ax.scatter(S[F.feasible], A[F.feasible], c="tab:green", marker="o", s=40, label="feasible trim", zorder=3)
    classes: dict[str, list[tuple[float, float]]] = {}
    for (i, j), ok in np.ndenumerate(F.feasible):
        if not ok:
            classes.setdefault(reason_class(str(F.reason[i, j])), []).append((F.spd[j], F.alt[i]))
    for k, (cls, pts) in enumerate(sorted(classes.items(), key=lambda kv: -len(kv[1]))):
        c = _CLASS_COLOURS[k % len(_CLASS_COLOURS)]
        ax.scatter(*zip(*pts), marker="s", s=55, color=c, label=f"infeasible ({len(pts)}): {cls}", zorder=3)
    markers = ["x", "+", "1", "2", "3", "4"]
    for k, (loop, d) in enumerate(F.loops.items()):
        if "designed" not in d:
            continue
        und = F.feasible & ~d["designed"].astype(bool)
        if und.any():
            why = reason_class(str(d["reason"][und][0])) if d["reason"] is not None else ""
            ax.scatter(S[und], A[und], marker=markers[k % len(markers)], s=80, color="k", zorder=4,
                       label=f"feasible, loop '{loop}' not designed ({int(und.sum())}): {why}")
    ax.set_xlabel(F.xlabel())
    ax.set_ylabel(F.ylabel())
    ax.set_title(f"{name}: envelope, {int(F.feasible.sum())}/{F.feasible.size} nodes feasible{F.note}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, ncol=1, frameon=False)
    return _save(fig, Canvas, out / "envelope.png")


def _heat(ax: Any, fig: Any, F: _File, Z: np.ndarray, title: str, cmap: str = "viridis", vmin: Any = None, vmax: Any = None) -> Any:
    ax.set_facecolor(_GREY)
    mesh = ax.pcolormesh(_edges(F.spd), _edges(F.alt), np.ma.masked_invalid(Z), cmap=cmap, shading="flat", vmin=vmin, vmax=vmax)
    fig.colorbar(mesh, ax=ax, shrink=0.9)
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=7)
    return mesh


def _gains(F: _File, loop: str, Figure: Any, Canvas: Any, out: Path, name: str) -> Path | None:
    d = F.loops[loop]
    panels = []
    cols_of = {"K_I": ("loop_output", "1/s"), "K_Px": ("loop_state", ""), "K_Pxref": ("ref_state", "")}
    for k in ("K_I", "K_Px", "K_Pxref"):
        if k not in d:
            continue
        Z = d[k]
        rows, rows_u = d["loop_input"], d["loop_input_units"]
        cl, extra = cols_of[k]
        cols, cols_u = d[cl], d[cl + "_units"]
        for i in range(Z.shape[-2]):
            for j in range(Z.shape[-1]):
                ru = rows_u[i] if i < len(rows_u) else ""
                cu = cols_u[j] if j < len(cols_u) else ""
                unit = f"{ru}/({cu} s)" if k == "K_I" else f"{ru}/{cu}"
                rn = rows[i] if i < len(rows) else str(i)
                cn = cols[j] if j < len(cols) else str(j)
                panels.append((f"{k}[{rn}, {cn}] [{unit}]", Z[..., i, j]))
    if not panels:
        return None
    nc = min(4, len(panels))
    nr = -(-len(panels) // nc)
    fig = Figure(figsize=(4.2 * nc, 3.3 * nr + 0.6), layout="constrained")
    for n, (title, Z) in enumerate(panels):
        ax = fig.add_subplot(nr, nc, n + 1)
        _heat(ax, fig, F, Z, title)
        if n % nc == 0:
            ax.set_ylabel(F.ylabel(), fontsize=8)
        if n >= len(panels) - nc:
            ax.set_xlabel(F.xlabel(), fontsize=8)
    fig.suptitle(f"{name}: loop '{loop}' gains over the grid (grey: no design){F.note}", fontsize=10)
    return _save(fig, Canvas, out / f"gains_{loop}.png")


def _requirement_line(ax: Any, S: np.ndarray, A: np.ndarray, Z: np.ndarray, level: float, above_ok: bool) -> None:
    """Contour at the requirement, or a note that it is met (missed) at every node."""
    if not np.isfinite(level) or not np.isfinite(Z).any():
        return
    lo, hi = np.nanmin(Z), np.nanmax(Z)
    if lo < level < hi and np.isfinite(Z).sum() >= 4:
        ax.contour(S, A, np.ma.masked_invalid(Z), levels=[level], colors="k", linewidths=1.5)
        return
    met = (lo >= level) if above_ok else (hi <= level)
    ax.text(0.98, 0.02, "requirement met at every node" if met else "requirement missed at every node",
            transform=ax.transAxes, ha="right", va="bottom", fontsize=8, bbox={"fc": "white", "alpha": 0.8})


def _margins(F: _File, loop: str, Figure: Any, Canvas: Any, out: Path, name: str) -> Path | None:
    m = F.margins[loop]
    gm_req, pm_req = m["requirement"]
    chans = m["loop_input"]
    if not chans or "input_pm_deg" not in m:
        return None
    fig = Figure(figsize=(9, 3.4 * len(chans) + 0.6), layout="constrained")
    S, A = np.meshgrid(F.spd, F.alt)
    for c, ch in enumerate(chans):
        pm = np.abs(m["input_pm_deg"][..., c])
        ax = fig.add_subplot(len(chans), 2, 2 * c + 1)
        _heat(ax, fig, F, pm, f"|phase margin| at input '{ch}' [deg]; line: {pm_req:g} deg requirement", cmap="RdYlGn",
              vmin=0.0, vmax=max(90.0, 2 * pm_req if np.isfinite(pm_req) else 90.0))
        _requirement_line(ax, S, A, pm, pm_req, above_ok=True)
        ax.set_ylabel(F.ylabel(), fontsize=8)
        ax.set_xlabel(F.xlabel(), fontsize=8)
        if "input_gm_lower_db" in m:
            gl = m["input_gm_lower_db"][..., c].astype(float)
            gl = np.where(np.isneginf(gl), -40.0, np.clip(gl, -40.0, 0.0))  # -inf: no lower crossover
            ax = fig.add_subplot(len(chans), 2, 2 * c + 2)
            _heat(ax, fig, F, gl, f"lower gain margin at input '{ch}' [dB] (<= -40 shown as -40); line: -{gm_req:g} dB",
                  cmap="RdYlGn_r", vmin=-40.0, vmax=0.0)
            _requirement_line(ax, S, A, gl, -gm_req, above_ok=False)
            ax.set_xlabel(F.xlabel(), fontsize=8)
    fig.suptitle(f"{name}: loop '{loop}' input margins (requirement +-{gm_req:g} dB, {pm_req:g} deg){F.note}", fontsize=10)
    return _save(fig, Canvas, out / f"margins_{loop}.png")


_SIM_MAPS: tuple[tuple[str, str], ...] = (
    ("rise_ratio", "rise time / reference rise time"), ("rise_time", "rise time [s]"),
    ("overshoot", "overshoot (fraction)"), ("settling_time", "settling time [s]"),
    ("steady_state_error", "steady-state error"), ("tracking_error_peak", "peak tracking error / amplitude"),
    ("tracking_error_rms", "rms tracking error / amplitude"),
)


def _map(ax: Any, fig: Any, F: _File, d: dict[str, Any], Z: np.ndarray, title: str, cmap: str = "viridis") -> None:
    """One metric over the envelope: a heat map for node scenarios, coloured markers for points."""
    if "point" not in d:
        _heat(ax, fig, F, Z[F.sel] if Z.ndim > 2 else Z, title, cmap)
    else:
        sc = ax.scatter(d[F.axes[1]], d[F.axes[0]], c=Z, s=60, cmap=cmap, edgecolors="k", linewidths=0.3)
        fig.colorbar(sc, ax=ax, shrink=0.9)
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=7)
    ax.set_xlabel(F.xlabel(), fontsize=7)
    ax.set_ylabel(F.ylabel(), fontsize=7)


def _simulation_maps(F: _File, scen: str, d: dict[str, Any], Figure: Any, Canvas: Any, out: Path, name: str) -> Path | None:
    """Envelope maps of every metric of one scenario: a row per commanded output (step-response
    metrics of completed flights), then the outcome (2 meets the requirements, 1 completed, 0
    stopped, NaN not flown), the saturation time of each input and the peak deviation of each
    output that was not commanded."""
    regs = list(d["regulated_output"])
    inputs = list(d["input"])
    amp = np.asarray(d["amplitude"])
    cmd = [j for j in range(len(regs)) if np.nanmax(np.abs(amp[..., j]), initial=0.0) > 0]
    other = [j for j in range(len(regs)) if j not in cmd]
    done = np.asarray(d["completed"]).astype(bool)
    cols = max(len(_SIM_MAPS), 1 + len(inputs) + len(other))
    rows = len(cmd) + 1
    fig = Figure(figsize=(3.6 * cols, 3.0 * rows), layout="constrained")
    for row, j in enumerate(cmd):
        for col, (key, label) in enumerate(_SIM_MAPS):
            ax = fig.add_subplot(rows, cols, row * cols + col + 1)
            if key == "rise_ratio":
                Z = np.asarray(d["rise_time"])[..., j] / np.asarray(d["reference_rise_time"])[..., j]
            else:
                Z = np.asarray(d[key])[..., j]
            _map(ax, fig, F, d, np.where(done, Z, np.nan), f"{scen}: {regs[j]} {label}")
    base = len(cmd) * cols
    outcome = np.where(np.asarray(d["flown"]).astype(bool),
                       done.astype(float) + np.asarray(d["meets_requirements"]).astype(float), np.nan)
    _map(fig.add_subplot(rows, cols, base + 1), fig, F, d, outcome, f"{scen}: 2 meets, 1 completed, 0 stopped", "RdYlGn")
    for k, u in enumerate(inputs):
        _map(fig.add_subplot(rows, cols, base + 2 + k), fig, F, d, np.asarray(d["saturation_time"])[..., k],
             f"{scen}: {u} saturation time [s]", "magma")
    for k, j in enumerate(other):
        _map(fig.add_subplot(rows, cols, base + 2 + len(inputs) + k), fig, F, d, np.asarray(d["peak_error"])[..., j],
             f"{scen}: {regs[j]} peak deviation (not commanded)", "magma")
    return _save(fig, Canvas, out / f"simulation_{scen}_maps.png")


def _step_overlays(F: _File, scen: str, d: dict[str, Any], Figure: Any, Canvas: Any, out: Path) -> list[Path]:
    """Per stored history point: each regulated output with its reference-model output and command,
    and the surfaces (the law's command and what the aircraft sees)."""
    h = d.get("history")
    if not isinstance(h, dict):
        return []
    t = np.asarray(h["time"])
    regs, drv = list(h["regulated_output"]), list(h["driven_input"])
    inputs = list(h["input"])
    units = dict(zip(regs, h.get("regulated_output_units", [""] * len(regs))))
    written = []
    for k, idx in enumerate(np.asarray(h["history_point"])):
        fig = Figure(figsize=(11, 2.4 * (len(regs) + 1)), layout="constrained")
        where = ", ".join(f"{a} {float(np.asarray(h[a])[k]):g}" for a in F.axes if a in h)
        for j, y in enumerate(regs):
            ax = fig.add_subplot(len(regs) + 1, 1, j + 1)
            ax.plot(t, h["y"][k, :, j], label=f"{y}", color="tab:blue")
            ax.plot(t, h["y_ref"][k, :, j], "--", label="reference model", color="tab:orange")
            ax.plot(t, h["command"][k, :, j], ":", label="command", color="k")
            ax.set_ylabel(f"{y} [{units.get(y, '')}]", fontsize=8)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="best")
        ax = fig.add_subplot(len(regs) + 1, 1, len(regs) + 1)
        for j, u in enumerate(drv):
            line = ax.plot(t, h["u_command"][k, :, j], ":", label=f"{u} command")[0]
            ax.plot(t, h["u"][k, :, inputs.index(u)], color=line.get_color(), label=f"{u}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("surfaces", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=2)
        fig.suptitle(f"{scen}, point {int(idx)} ({where}): {str(np.asarray(h['reason'])[k]) or 'completed'}", fontsize=9)
        written.append(_save(fig, Canvas, out / f"simulation_{scen}_point{int(idx)}.png"))
    return written


def plot_simulations(F: _File, path: Path, Figure: Any, Canvas: Any, out: Path) -> list[Path]:
    """Metric maps and step-response overlays of every stored scenario (nothing without ``/simulation``)."""
    from schedgen.schedule.file import read_simulation

    with h5py.File(path, "r") as f:
        if "simulation" not in f:
            return []
    written: list[Path] = []
    for scen, d in read_simulation(path).items():
        p = _simulation_maps(F, scen, d, Figure, Canvas, out, path.name)
        if p:
            written.append(p)
        written += _step_overlays(F, scen, d, Figure, Canvas, out)
    return written


def plot_schedule(path: str | Path, outdir: str | Path, loops: Sequence[str] | None = None) -> list[Path]:
    """Write the envelope map, gain heat maps and (if stored) margin maps and simulation plots of a schedule.

    Parameters
    ----------
    path : str or Path
        Schedule file (``/trim`` at least; gains and margins are plotted when present).
    outdir : str or Path
        Directory for the PNG files (created if missing).
    loops : sequence of str, optional
        Loops to plot (default: all).

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    SchedgenError
        matplotlib is not installed (``pip install schedgen[plot]``), or an unknown loop.
    ScheduleFileError
        The file cannot be read.
    """
    Figure, Canvas = _matplotlib()
    path, out = Path(path), Path(outdir)
    F = _File(path)
    names = list(F.loops) if loops is None else list(loops)
    unknown = [n for n in names if n not in F.loops]
    if unknown:
        raise SchedgenError(f"plot: no loop(s) {unknown} in '{path}'; available loops: {list(F.loops)}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SchedgenError(f"plot: cannot create '{out}': {exc.strerror or exc}") from None
    written = [_envelope(F, Figure, Canvas, out, path.name)]
    for loop in names:
        p = _gains(F, loop, Figure, Canvas, out, path.name)
        if p:
            written.append(p)
        if loop in F.margins:
            p = _margins(F, loop, Figure, Canvas, out, path.name)
            if p:
                written.append(p)
    written += plot_simulations(F, path, Figure, Canvas, out)
    return written
