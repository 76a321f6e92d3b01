"""Where a scenario flies: grid nodes (their stored trims), cell centres or listed points (trimmed there).

A point is flown when it trims and every loop has a design to look up there (at a node: the node
itself is designed; between nodes the law's hole policy covers a missing corner). Points that
cannot be flown are kept with ``ok = False`` and a reason, so results stay grid-shaped.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ScenarioPoints", "scenario_points"]


@dataclass(frozen=True)
class ScenarioPoints:
    """The start points of one scenario.

    Attributes
    ----------
    kind : {"nodes", "points"}
        ``"nodes"``: grid-shaped results; ``"points"``: over a ``point`` dimension.
    axes : list of (str, numpy.ndarray, str)
        The schedule's grid axes (name, breakpoints, unit).
    coords : dict of str to numpy.ndarray
        ``(P,)`` axis values of every point (C order over the grid for nodes).
    shape : tuple of int
        Grid shape for nodes, ``(P,)`` otherwise.
    x0, u0 : numpy.ndarray
        ``(P, nx)``, ``(P, nu)`` trim state and input (NaN where not ok).
    ok : numpy.ndarray
        ``(P,)`` bool: the point is flown.
    reason : list of str
        Why a point is not flown (``''`` where ok).
    """

    kind: str
    axes: list[tuple[str, np.ndarray, str]]
    coords: dict[str, np.ndarray]
    shape: tuple[int, ...]
    x0: np.ndarray
    u0: np.ndarray
    ok: np.ndarray
    reason: list[str]

    @property
    def n(self) -> int:
        """Number of points."""
        return self.ok.size


def _trim_at(config: Any, model_for: Any, axes: list[tuple[str, np.ndarray, str]], pts: list[dict[str, float]]) -> tuple:
    """Trim at arbitrary points, grouped by their parameter-axis values (one trim per point)."""
    from schedgen.envelope.trim import trim_grid

    P = len(pts)
    model = model_for({})
    x0, u0 = np.full((P, model.nx), np.nan), np.full((P, model.nu), np.nan)
    ok, reason = np.zeros(P, bool), [""] * P
    extra = [a for a, _, _ in axes[2:]]
    groups: dict[tuple[float, ...], list[int]] = {}
    for k, p in enumerate(pts):
        groups.setdefault(tuple(p[a] for a in extra), []).append(k)
    for key, members in groups.items():
        m = model_for(dict(zip(extra, key)))
        for k in members:
            res = trim_grid(m, np.array([pts[k]["altitude"]]), np.array([pts[k]["airspeed"]]), config.condition, config.trim)
            if res.feasible[0]:
                x0[k], u0[k], ok[k] = res.x[0], res.u[0], True
            else:
                reason[k] = f"trim infeasible: {res.reason[0]}"
    return x0, u0, ok, reason


def _trim_centres(config: Any, model_for: Any, axes: list[tuple[str, np.ndarray, str]]) -> tuple:
    """Trim at every cell centre (one batched trim per parameter-axis combination), C order."""
    from schedgen.envelope.trim import trim_grid

    centres = [(v[:-1] + v[1:]) / 2 if len(v) > 1 else v.copy() for _, v, _ in axes]
    shape = tuple(len(c) for c in centres)
    model = model_for({})
    x0, u0 = np.full((*shape, model.nx), np.nan), np.full((*shape, model.nu), np.nan)
    ok = np.zeros(shape, bool)
    reason = np.full(shape, "", dtype=object)
    extra = list(range(2, len(axes)))
    for combo in itertools.product(*[range(shape[d]) for d in extra]):
        m = model_for({axes[d][0]: float(centres[d][k]) for d, k in zip(extra, combo)})
        res = trim_grid(m, centres[0], centres[1], config.condition, config.trim)
        sel = (slice(None), slice(None), *combo)
        sub = shape[:2]
        x0[sel] = res.x.reshape(*sub, -1)
        u0[sel] = res.u.reshape(*sub, -1)
        ok[sel] = res.feasible.reshape(sub).astype(bool)
        reason[sel] = np.array([f"trim infeasible: {r}" if r else "" for r in res.reason], dtype=object).reshape(sub)
    grids = np.meshgrid(*centres, indexing="ij")
    coords = {a: g.ravel() for (a, _, _), g in zip(axes, grids)}
    return coords, x0.reshape(-1, model.nx), u0.reshape(-1, model.nu), ok.ravel(), list(reason.ravel())


def scenario_points(scenario: Any, config: Any, env: Any, schedule: Any, loops: list[str],
                    model_for: Any = None) -> ScenarioPoints:
    """The start points of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    config : Config
        Model, flight condition and trim settings (the schedule's own configuration).
    env : EnvelopeData
        Stored trims at the nodes.
    schedule : Schedule
    loops : list of str
        Loops flown together.
    model_for : callable, optional
        ``model_for(params)``: the model at these parameter-axis values (the others at their
        first breakpoint); default: loaded on every call. The simulation stage passes its cache
        (a JSBSim aircraft takes about 0.25 s to build).

    Returns
    -------
    ScenarioPoints
    """
    axes = [(a, schedule.breakpoints[a], schedule.axis_units[a]) for a in schedule.axes]

    if model_for is None:
        def model_for(params: dict[str, float]) -> Any:
            fixed = {a: float(v[0]) for a, v, _ in axes[2:]}
            return config.model(**{**fixed, **params})

    if scenario.where == "nodes":
        shape = schedule.shape
        grids = np.meshgrid(*[v for _, v, _ in axes], indexing="ij")
        coords = {a: g.ravel() for (a, _, _), g in zip(axes, grids)}
        designed = np.ones(shape, bool)
        why = np.full(shape, "", dtype=object)
        for name in loops:
            L = schedule.loop(name)
            for k in zip(*np.nonzero(~L.designed & designed)):
                why[k] = f"no design of loop '{name}': {L.reason[k]}"
            designed &= L.designed
        feasible = np.asarray(env.feasible).astype(bool)
        ok = (designed & feasible).ravel()
        reason = [r if not o else "" for r, o in zip(why.ravel(), ok)]
        x0 = np.asarray(env.x).reshape(-1, len(env.states)).copy()
        u0 = np.asarray(env.u).reshape(-1, len(env.inputs)).copy()
        return ScenarioPoints("nodes", axes, coords, shape, x0, u0, ok, reason)
    if scenario.where == "cell_centres":
        coords, x0, u0, ok, reason = _trim_centres(config, model_for, axes)
        return ScenarioPoints("points", axes, coords, (ok.size,), x0, u0, ok, reason)
    pts = list(scenario.where)
    x0, u0, ok, reason = _trim_at(config, model_for, axes, pts)
    coords = {a: np.array([p[a] for p in pts]) for a, _, _ in axes}
    return ScenarioPoints("points", axes, coords, (len(pts),), x0, u0, ok, reason)
