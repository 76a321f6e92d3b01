"""Check the adaptive design data between grid nodes: does the interpolated law keep its Lyapunov function?

Halfway between neighbouring nodes -- every edge midpoint, face centre and cell centre whose
interpolation nodes all have adaptive design data -- the stored matrices
are interpolated as the run-time law does (multilinear :meth:`Schedule.lookup_adaptive`) and the
inequality the adaptive law's proof rests on is evaluated with
:func:`schedgen.design.adaptive.lyapunov_margin`:

* ``mrac`` (Table 30.1, 30.63): ``A_cl^T P + P A_cl < 0`` with interpolated ``P`` and ``A_cl``;
* ``observer`` (Table 30.4, 30.103): ``A_nu^T W + W A_nu < 0`` with ``W = P_nu^-1`` of the
  interpolated ``P_nu`` and ``A_nu = A_cl - L_nu`` interpolated.

``margin = max eig sym(A_m^T W + W A_m) / max eig W`` (1/s): negative where ``V = e^T W e`` still
decreases. A midpoint fails when the margin of the loop's configured mode is ``>= 0``; the other
mode's margin is reported alongside (the data of both are stored).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from schedgen.design.adaptive.data import lyapunov_margin

__all__ = ["AdaptiveCellCheck", "AdaptiveLoopCheck", "check_adaptive", "format_adaptive"]


@dataclass(frozen=True)
class AdaptiveCellCheck:
    """One cell: lower corner index, centre, and the margins of both modes (1/s)."""

    index: tuple[int, ...]
    lower: dict[str, float]
    upper: dict[str, float]
    centre: dict[str, float]
    mrac_margin: float
    observer_margin: float
    failing: bool


@dataclass(frozen=True)
class AdaptiveLoopCheck:
    """All cells of one loop with adaptive data (``mode`` decides which margin must be < 0)."""

    loop: str
    mode: str
    cells: list[AdaptiveCellCheck]
    skipped: int

    @property
    def failing(self) -> list[AdaptiveCellCheck]:
        """Cells where the mode's inequality fails."""
        return [c for c in self.cells if c.failing]


def _midpoints(bp: list[np.ndarray]) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """Every point halfway between neighbouring nodes along one or more axes (edge midpoints, face and
    cell centres), as ``(lower index, span)`` with ``span[d] = 1`` where axis ``d`` is halved."""
    out = []
    per_axis = [[(i, 0) for i in range(len(v))] + [(i, 1) for i in range(len(v) - 1)] for v in bp]
    for combo in itertools.product(*per_axis):
        span = tuple(s for _, s in combo)
        if any(span):
            out.append((tuple(i for i, _ in combo), span))
    return out


def check_adaptive(sched: Any, loops: list[str]) -> list[AdaptiveLoopCheck]:
    """The interpolated Lyapunov inequality halfway between nodes (every edge midpoint, face and cell
    centre whose stencil nodes all have adaptive data) of every loop with adaptive data."""
    bp = [sched.breakpoints[a] for a in sched.axes]
    mids = _midpoints(bp)
    out = []
    for name in loops:
        if name not in sched.adaptive_loops:
            continue
        t = sched._adaptive[name]
        designed = t.loop.designed
        usable = []
        for idx, span in mids:
            corners = itertools.product(*[range(s + 1) for s in span])
            if all(designed[tuple(i + c for i, c in zip(idx, corner))] for corner in corners):
                usable.append((idx, span))
        mode = str(t.attrs.get("mode", "mrac"))
        cells = []
        if usable:
            q = {a: np.array([bp[d][i[d]] + 0.5 * s[d] * (bp[d][i[d] + s[d]] - bp[d][i[d]]) for i, s in usable])
                 for d, a in enumerate(sched.axes)}
            g = sched.lookup_adaptive(name, **q)
            m_mrac = lyapunov_margin(g.A_cl, g.P)
            Pn = 0.5 * (g.P_nu + np.swapaxes(g.P_nu, -1, -2))
            ev = np.linalg.eigvalsh(Pn)[..., 0]
            W = np.linalg.inv(np.where((ev > 0)[:, None, None], Pn, np.eye(Pn.shape[-1])))
            m_obs = np.where(ev > 0, lyapunov_margin(g.A_cl - g.L_nu, W), np.inf)
            for k, (i, s) in enumerate(usable):
                lo = {a: float(v[j]) for a, v, j in zip(sched.axes, bp, i)}
                hi = {a: float(v[j + sd]) for a, v, j, sd in zip(sched.axes, bp, i, s)}
                ce = {a: float(q[a][k]) for a in sched.axes}
                mine = m_mrac[k] if mode == "mrac" else m_obs[k]
                cells.append(AdaptiveCellCheck(i, lo, hi, ce, float(m_mrac[k]), float(m_obs[k]), not bool(mine < 0)))
        out.append(AdaptiveLoopCheck(name, mode, cells, len(mids) - len(usable)))
    return out


def format_adaptive(checks: list[AdaptiveLoopCheck], axes: tuple[str, ...], units: dict[str, str], limit: int = 30) -> list[str]:
    """Report lines: per loop a summary, then each failing cell with both margins."""
    lines = []
    for lc in checks:
        other = "observer" if lc.mode == "mrac" else "mrac"
        n_other = sum(1 for c in lc.cells if not ((c.observer_margin if other == "observer" else c.mrac_margin) < 0))
        lines.append(f"adaptive '{lc.loop}' ({lc.mode}): {len(lc.cells)} midpoints between nodes checked ({lc.skipped} skipped); "
                     f"{len(lc.failing)} lose the Lyapunov inequality with interpolated matrices"
                     f" ({other} data: {n_other})")
        for c in lc.failing[:limit]:
            cell = ", ".join((f"{a} {c.lower[a]:g}" if c.lower[a] == c.upper[a] else f"{a} {c.lower[a]:g}-{c.upper[a]:g}")
                             + f" {units.get(a, '')}".rstrip() for a in axes)
            lines.append(f"  LYAPUNOV midpoint {cell}: max eig sym(A_m^T W + W A_m) / max eig W = "
                         f"{c.mrac_margin if lc.mode == 'mrac' else c.observer_margin:+.4g} 1/s >= 0 "
                         f"(mrac {c.mrac_margin:+.3g}, observer {c.observer_margin:+.3g})")
        if len(lc.failing) > limit:
            lines.append(f"  ... and {len(lc.failing) - limit} more")
    return lines
