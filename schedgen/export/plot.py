"""Plots of a schedule file (matplotlib, the optional extra ``plot``; rendered with Agg).

:func:`plot_schedule` writes into a directory

* ``envelope.png``: the grid nodes over airspeed x altitude, feasible ones green, infeasible ones
  coloured by reason kind (legend: the reason with its numbers as ranges over the kind), and per
  loop the feasible nodes that have no design;
* ``gains_<loop>.png``: every entry of ``K_I``, ``K_Px`` and ``K_Pxref`` (with its unit) as lines
  against airspeed, one line per altitude (and per value of every further axis); holes break the
  lines;
* ``margins_<loop>.png`` (when ``/margins/<loop>`` exists): every stored margin kind at the plant
  input (lower and upper gain margin, phase margin, delay margin, disk margin) per input channel,
  the same at the measured states, and the multiloop disk margins (alpha and the gain and phase
  margins it implies); lines against airspeed per
  altitude, the requirement drawn, nodes that miss it marked and annotated with their value.

:func:`schedgen.export.point.plot_point` draws the loop at one flight condition (Bode, Nichols,
step response). Every file is written atomically (temporary file in the same directory, then
renamed): a reader never sees a half-written PNG.
"""

from __future__ import annotations

import functools
import itertools
import textwrap
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from schedgen.errors import SchedgenError, ScheduleFileError
from schedgen.export.figures import make_directory as _mkdir
from schedgen.export.figures import matplotlib_classes, plain_text, render_all, save_figure
from schedgen.safe_io import check_output
from schedgen.schedule.file import (
    check_schedule_file,
    decode_strings,
    locked_message,
    reason_pattern,
)
from schedgen.schedule.validate import stale_margins

__all__ = ["plot_schedule", "reason_class"]

_GREY = "#d0d0d0"
# reason-class colours: no green, which means feasible
_CLASS_COLOURS = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:blue", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
_CLIP_DB = 40.0  # gain margins beyond +-40 dB (or infinite: no crossover) are drawn at +-40 dB


_matplotlib = matplotlib_classes


def reason_class(text: str, width: int = 90) -> str:
    """A reason's kind (numbers masked): the key reasons are grouped by (not what is shown)."""
    masked = reason_pattern(text)
    return masked if len(masked) <= width else masked[: width - 3] + "..."


def _short(text: str, width: int = 90) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


class _File:
    """What the plots need from the file (whole grids; the envelope map slices altitude x airspeed)."""

    def __init__(self, path: Path) -> None:
        check_schedule_file(path)
        try:
            with h5py.File(path, "r") as f:
                stale = stale_margins(f)
                if stale:
                    raise ScheduleFileError(f"plot: '{path}' /margins/{stale[0]} was computed for another design of "
                                            "that loop (or for none); run 'schedgen margins' again")
                self._read(f)
        except (OSError, KeyError, ValueError) as exc:
            raise ScheduleFileError(locked_message(path, exc, "plot") or
                                f"plot: '{path}' cannot be read (truncated or corrupt?): {type(exc).__name__}: {exc}") from None

    def _read(self, f: h5py.File) -> None:
        self.axes = [a for a in str(f.attrs["axes"]).split(",") if a]
        self.values = {a: f[a][()] for a in self.axes}
        self.units = {a: str(f[a].attrs.get("units", "")) for a in self.axes}
        self.sel = (slice(None), slice(None)) + (0,) * (len(self.axes) - 2)
        self.note = "".join(f", {a} = {self.values[a][0]:g} {self.units[a]} (first of {len(self.values[a])})"
                            for a in self.axes[2:])
        self.feasible_all = f["trim/feasible"][()].astype(bool)
        self.feasible = self.feasible_all[self.sel]
        self.reason = decode_strings(f["trim/reason"][()])[self.sel]
        self.loops: dict[str, dict[str, Any]] = {}
        if "design" in f:
            for name in f["design"]:
                g = f["design"][name]
                d = {k: g[k][()] for k in ("K_I", "K_Px", "K_Pxref", "designed") if k in g}
                d["reason"] = decode_strings(g["reason"][()])[self.sel] if "reason" in g else None
                for lab in ("loop_state", "loop_input", "loop_output", "ref_state"):
                    d[lab] = list(decode_strings(g[lab][()])) if lab in g else []
                    d[lab + "_units"] = list(decode_strings(g[f"{lab}_units"][()])) if f"{lab}_units" in g else [""] * len(d[lab])
                self.loops[name] = d
        self.margins: dict[str, dict[str, Any]] = {}
        if "margins" in f:
            top = f["margins"]
            self.requirement = (float(top.attrs.get("gain_margin_requirement_db", np.nan)),
                                float(top.attrs.get("phase_margin_requirement_deg", np.nan)))
            for name in top:
                g = top[name]
                if not isinstance(g, h5py.Group):
                    continue
                m = {k: g[k][()] for k in g if isinstance(g[k], h5py.Dataset) and g[k].ndim >= len(self.axes)
                     and g[k].dtype.kind == "f" and k not in self.axes}
                keys = list(m)
                m["long_names"] = {k: str(g[k].attrs.get("long_name", k)) for k in keys}
                m["units"] = {k: str(g[k].attrs.get("units", "")) for k in keys}
                for lab in ("loop_input", "loop_state"):
                    m[lab] = list(decode_strings(g[lab][()])) if lab in g else []
                self.margins[name] = m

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

    def _unit(self, axis: str) -> str:
        u = self.units.get(axis, "")
        return "" if u == "1" else u

    def series(self) -> list[tuple[tuple[Any, ...], str, dict[str, Any]]]:
        """One line per altitude and per value of every further axis: (index, label, style)."""
        others = [0] + list(range(2, len(self.axes)))
        combos = list(itertools.product(*[range(len(self.values[self.axes[d]])) for d in others]))
        n_alt = len(self.alt)
        cmap_vals = np.linspace(0.05, 0.95, max(n_alt, 1))
        styles = ["-", "--", ":", "-."]
        out = []
        for combo in combos:
            idx: list[Any] = [combo[0], slice(None), *combo[1:]]
            label = ", ".join(f"{self.axes[d]} {self.values[self.axes[d]][k]:g} {self._unit(self.axes[d])}".rstrip()
                              for d, k in zip(others, combo))
            extra = combo[1:]
            style = {"color": _viridis(cmap_vals[combo[0]]),
                     "linestyle": styles[(sum(extra) if extra else 0) % len(styles)]}
            out.append((tuple(idx), label, style))
        return out


def _viridis(x: float) -> Any:
    from matplotlib import colormaps

    return colormaps["viridis"](x)


def _envelope(F: _File, Figure: Any, out: Path, name: str) -> Path:
    from schedgen.schedule.reasons import summarize_reasons

    fig = Figure(figsize=(11, 6.5), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    S, A = np.meshgrid(F.spd, F.alt)
    ax.scatter(S[F.feasible], A[F.feasible], c="tab:green", marker="o", s=40, label="feasible trim", zorder=3)
    classes: dict[str, list[tuple[tuple[float, float], str]]] = {}
    for (i, j), ok in np.ndenumerate(F.feasible):
        if not ok:
            text = str(F.reason[i, j])
            classes.setdefault(reason_class(text), []).append(((F.spd[j], F.alt[i]), text))
    for k, (_, members) in enumerate(sorted(classes.items(), key=lambda kv: -len(kv[1]))):
        c = _CLASS_COLOURS[k % len(_CLASS_COLOURS)]
        shown = summarize_reasons([t for _, t in members], split=False)[0][0]
        ax.scatter(*zip(*[p for p, _ in members]), marker="s", s=55, color=c,
                   label=f"infeasible ({len(members)}): {_short(shown)}", zorder=3)
    markers = ["x", "+", "1", "2", "3", "4"]
    for k, (loop, d) in enumerate(F.loops.items()):
        if "designed" not in d:
            continue
        und = F.feasible & ~d["designed"][F.sel].astype(bool)
        if und.any():
            why = _short(str(d["reason"][und][0])) if d["reason"] is not None else ""
            ax.scatter(S[und], A[und], marker=markers[k % len(markers)], s=80, color="k", zorder=4,
                       label=f"feasible, loop '{loop}' not designed ({int(und.sum())}): {why}")
    ax.set_xlabel(F.xlabel())
    ax.set_ylabel(F.ylabel())
    ax.set_title(f"{name}: envelope, {int(F.feasible.sum())}/{F.feasible.size} nodes feasible{F.note}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, ncol=1, frameon=False)
    return save_figure(fig, out / "envelope.png")


def _lines(ax: Any, F: _File, Z: np.ndarray, legend: bool) -> None:
    """``Z`` grid-shaped: one line per series against airspeed (NaN breaks the line)."""
    for idx, label, style in F.series():
        ax.plot(F.spd, Z[idx], marker=".", markersize=4, label=label if legend else None, **style)
    ax.grid(True, alpha=0.3)
    ax.tick_params(labelsize=7)


def _grid_figure(Figure: Any, n: int, ncols: int, width: float = 4.4, height: float = 3.0) -> tuple[Any, int, int]:
    # a fixed layout: matplotlib's constrained layout costs more than the drawing with many panels
    nc = max(1, min(ncols, n))
    nr = -(-n // nc)
    H = height * nr + 1.4
    fig = Figure(figsize=(width * nc, H))
    fig.subplots_adjust(left=0.06, right=0.98, top=1.0 - 0.95 / H, bottom=1.05 / H, hspace=0.55, wspace=0.28)
    return fig, nr, nc


def _panel_title(text: str) -> str:
    """A panel title wrapped to its panel's width (fixed layout: nothing else keeps it off its neighbours')."""
    return textwrap.fill(text, 56)


def _suptitle(fig: Any, text: str) -> None:
    """The figure title in the fixed top margin of :func:`_grid_figure` (above the first row's titles)."""
    fig.suptitle(text, fontsize=10, y=1.0 - 0.3 / fig.get_figheight(), va="top")


def _series_legend(fig: Any, ax: Any, F: _File) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(8, len(labels)), fontsize=7, frameon=False)


def _gains(F: _File, loop: str, Figure: Any, out: Path, name: str) -> Path | None:
    d = F.loops[loop]
    panels = []
    cols_of = {"K_I": "loop_output", "K_Px": "loop_state", "K_Pxref": "ref_state"}
    for k in ("K_I", "K_Px", "K_Pxref"):
        if k not in d:
            continue
        Z = d[k]
        rows, rows_u = d["loop_input"], d["loop_input_units"]
        cl = cols_of[k]
        cols, cols_u = d[cl], d[cl + "_units"]
        for i in range(Z.shape[-2]):
            for j in range(Z.shape[-1]):
                ru = (rows_u[i] if i < len(rows_u) else "") or "1"
                cu = (cols_u[j] if j < len(cols_u) else "") or "1"
                unit = f"{ru}/({cu} s)" if k == "K_I" else f"{ru}/{cu}"
                rn = rows[i] if i < len(rows) else str(i)
                cn = cols[j] if j < len(cols) else str(j)
                panels.append((f"{k}[{rn}, {cn}]  [{unit}]", Z[..., i, j]))
    if not panels:
        return None
    fig, nr, nc = _grid_figure(Figure, len(panels), 4)
    first = None
    for n, (title, Z) in enumerate(panels):
        ax = fig.add_subplot(nr, nc, n + 1)
        _lines(ax, F, Z, legend=n == 0)
        ax.set_title(_panel_title(title), fontsize=8)
        first = first or ax
        if n >= len(panels) - nc:
            ax.set_xlabel(F.xlabel(), fontsize=8)
    _series_legend(fig, first, F)
    _suptitle(fig, f"{name}: loop '{loop}' gains against {F.axes[1]}, one line per {F.axes[0]}"
                 + (f" and {', '.join(F.axes[2:])}" if len(F.axes) > 2 else "") + " (gaps: no design)")
    return save_figure(fig, out / f"gains_{loop}.png")


# (stored suffix, label, unit, requirement rule) for the per-channel kinds, in plot order
_KINDS = (
    ("gm_lower_db", "lower gain margin", "dB", "gm_lower"),
    ("gm_upper_db", "upper gain margin", "dB", "gm_upper"),
    ("pm_deg", "phase margin", "deg", "pm"),
    ("delay_margin_s", "delay margin", "s", None),
    ("disk_margin", "disk margin alpha", "1", None),
    ("disk_gm_db", "disk gain margin", "dB", "gm_upper"),
    ("disk_pm_deg", "disk phase margin", "deg", "pm"),
)


def _requirement(rule: str | None, req: tuple[float, float]) -> tuple[float, str] | None:
    """(level, 'above'|'below'|'abs'): the value must lie above (below) the level, or |value| above."""
    gm, pm = req
    if rule == "gm_lower":
        return -gm, "below"
    if rule == "gm_upper":
        return gm, "above"
    if rule == "pm":
        return pm, "abs"
    return None


def _misses(Z: np.ndarray, level: float, how: str) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        if how == "below":
            return ~np.isnan(Z) & ~(Z <= level)
        if how == "above":
            return ~np.isnan(Z) & ~(Z >= level)
        return ~np.isnan(Z) & ~(np.abs(Z) >= level)


def _margin_panel(ax: Any, F: _File, Z: np.ndarray, title: str, unit: str, rule: str | None, legend: bool) -> int:
    """Lines of one margin kind; the requirement as a red dashed line; missing nodes marked."""
    Z = np.asarray(Z, float)
    shown = Z
    if unit == "dB":
        shown = np.clip(np.where(np.isposinf(Z), _CLIP_DB, np.where(np.isneginf(Z), -_CLIP_DB, Z)), -_CLIP_DB, _CLIP_DB)
    _lines(ax, F, shown, legend)
    req = _requirement(rule, F.requirement) if hasattr(F, "requirement") else None
    n_bad = 0
    if req is not None and np.isfinite(req[0]):
        level, how = req
        ax.axhline(level, color="tab:red", linestyle="--", linewidth=1.2)
        if how == "abs":
            ax.axhline(-level, color="tab:red", linestyle="--", linewidth=1.2)
        bad = _misses(Z, level, how)
        n_bad = int(bad.sum())
        if n_bad:
            spd = np.broadcast_to(F.spd.reshape((1, -1) + (1,) * (Z.ndim - 2)), Z.shape)
            xs, ys, vs = spd[bad], shown[bad], Z[bad]
            ax.scatter(xs, ys, marker="x", s=60, color="tab:red", zorder=5, linewidths=1.8)
            order = np.argsort(np.abs(vs - level))[::-1][:8]  # annotate the worst few
            for k in order:
                ax.annotate(f"{vs[k]:.3g}", (xs[k], ys[k]), textcoords="offset points", xytext=(3, 4), fontsize=6,
                            color="tab:red")
    ax.set_title(_panel_title(title + (f"  ({n_bad} node(s) miss the requirement)" if n_bad else "")), fontsize=8,
                 color="tab:red" if n_bad else "black")
    return n_bad


def _margins(F: _File, loop: str, Figure: Any, out: Path, name: str) -> Path | None:
    m = F.margins[loop]
    panels: list[tuple[str, np.ndarray, str, str | None]] = []
    for pre, lab, where in (("input", "loop_input", "input"), ("output", "loop_state", "state")):
        for suffix, label, unit, rule in _KINDS:
            key = f"{pre}_{suffix}"
            if key not in m:
                continue
            for c, ch in enumerate(m[lab]):
                clip = f" (beyond +-{_CLIP_DB:g} or none: drawn at +-{_CLIP_DB:g})" if unit == "dB" else ""
                panels.append((f"{label} at {where} '{ch}' [{unit}]{clip}", m[key][..., c], unit, rule))
    for pre in ("multiloop_input", "multiloop_output"):
        where = "plant input" if "input" in pre else "measured states"
        for suffix, label, unit, rule in (("disk_margin", "disk margin alpha", "1", None),
                                          ("disk_gm_db", "disk gain margin", "dB", "gm_upper"),
                                          ("disk_pm_deg", "disk phase margin", "deg", "pm")):
            if f"{pre}_{suffix}" in m:
                panels.append((f"multiloop {label}, all loops at the {where} [{unit}]", m[f"{pre}_{suffix}"], unit, rule))
    if not panels:
        return None
    fig, nr, nc = _grid_figure(Figure, len(panels), 4)
    first = None
    total = 0
    for n, (title, Z, unit, rule) in enumerate(panels):
        ax = fig.add_subplot(nr, nc, n + 1)
        total += _margin_panel(ax, F, Z, title, unit, rule, legend=n == 0)
        first = first or ax
        if n >= len(panels) - nc:
            ax.set_xlabel(F.xlabel(), fontsize=8)
    _series_legend(fig, first, F)
    gm, pm = F.requirement
    _suptitle(fig, f"{name}: loop '{loop}' margins against {F.axes[1]}; requirement (red dashed) gain margin "
                 f"+-{gm:g} dB, |phase margin| >= {pm:g} deg; x: nodes that miss it{F.note if len(F.axes) > 2 else ''}")
    return save_figure(fig, out / f"margins_{loop}.png")


_SIM_MAPS: tuple[tuple[str, str], ...] = (
    ("rise_ratio", "rise time / reference rise time"), ("rise_time", "rise time [s]"),
    ("overshoot", "overshoot (fraction)"), ("settling_time", "settling time [s]"),
    ("steady_state_error", "steady-state error"), ("tracking_error_peak", "peak tracking error / amplitude"),
    ("tracking_error_rms", "rms tracking error / amplitude"),
)


def _edges(v: np.ndarray) -> np.ndarray:
    """Cell edges around node-centred values (half-way between nodes, mirrored at the ends)."""
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[:-1] + v[1:]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _heat(ax: Any, fig: Any, F: _File, Z: np.ndarray, title: str, cmap: str = "viridis") -> Any:
    """A metric over altitude x airspeed nodes, one cell per node, NaN grey."""
    ax.set_facecolor(_GREY)
    mesh = ax.pcolormesh(_edges(F.spd), _edges(F.alt), np.ma.masked_invalid(Z), cmap=cmap, shading="flat")
    fig.colorbar(mesh, ax=ax, shrink=0.9)
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=7)
    return mesh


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


def _simulation_maps(F: _File, scen: str, d: dict[str, Any], Figure: Any, out: Path, name: str) -> Path | None:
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
    # a fixed layout (constrained layout: 3 s of CPU per figure of ~30 panels and colour bars, 60 %
    # of it); the spacing leaves room for each panel's colour bar and the next panel's labels
    W, H = 3.6 * cols, 3.0 * rows + 0.2
    fig = Figure(figsize=(W, H))
    fig.subplots_adjust(left=0.75 / W, right=1.0 - 0.5 / W, top=1.0 - 0.3 / H, bottom=0.5 / H, hspace=0.38, wspace=0.45)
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
    return save_figure(fig, out / f"simulation_{scen}_maps.png")


def _step_overlays(F: _File, scen: str, d: dict[str, Any], Figure: Any, out: Path) -> list[Path]:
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
        written.append(save_figure(fig, out / f"simulation_{scen}_point{int(idx)}.png"))
    return written


def simulation_jobs(F: _File, path: Path, Figure: Any, out: Path) -> list[Callable[[], Any]]:
    """Figure jobs (:func:`~schedgen.export.figures.render_all`) of every stored scenario: its metric
    maps and its step-response overlays (none without ``/simulation``)."""
    from schedgen.schedule.file import read_simulation

    with h5py.File(path, "r") as f:
        if "simulation" not in f:
            return []
    jobs: list[Callable[[], Any]] = []
    for scen, d in read_simulation(path).items():
        jobs.append(functools.partial(_simulation_maps, F, scen, d, Figure, out, path.name))
        jobs.append(functools.partial(_step_overlays, F, scen, d, Figure, out))
    return jobs


@plain_text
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
    Figure, _ = matplotlib_classes()
    path, out = Path(path), Path(outdir)
    F = _File(path)
    names = list(F.loops) if loops is None else list(loops)
    unknown = [n for n in names if n not in F.loops]
    if unknown:
        raise SchedgenError(f"plot: no loop(s) {unknown} in '{path}'; available loops: {list(F.loops)}")
    if not out.exists() and out.parent.is_dir():
        check_output(out, [path], "plot")  # its parent must be a writable directory (mode bits, for root too)
    _mkdir(out)
    planned = [out / "envelope.png"] + [out / f"{kind}_{n}.png" for n in names for kind in ("gains", "margins")]
    for target in planned:  # every target checked before the first is written
        check_output(target, [path], "plot")
    jobs: list[Callable[[], Any]] = [functools.partial(_envelope, F, Figure, out, path.name)]
    for loop in names:
        jobs.append(functools.partial(_gains, F, loop, Figure, out, path.name))
        if loop in F.margins:
            jobs.append(functools.partial(_margins, F, loop, Figure, out, path.name))
    jobs += simulation_jobs(F, path, Figure, out)
    written: list[Path] = []
    for r in render_all(jobs):  # a Path, None (nothing to draw) or a list of paths
        written += r if isinstance(r, list) else [r] if r else []
    return written
