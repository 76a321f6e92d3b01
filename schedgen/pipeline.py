"""The pipeline as Python calls: trim -> linearize -> design -> margins -> schedule file.

Each function here is what one CLI command does, usable from a notebook just the same::

    from schedgen import pipeline
    cfg = pipeline.load_config("configs/f16.toml")
    env = pipeline.trim_envelope(cfg)
    pipeline.write_trim(env, "f16.h5")
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from schedgen import schedule
from schedgen.config import Config, load_config, parse_analysis, parse_config
from schedgen.design import CONTROL_LAW, DesignLoop, DesignResult, cut_plant, design_points
from schedgen.linearize import linearize
from schedgen.schedule import EnvelopeData, atomic_new_file, atomic_update, read_envelope, write_envelope
from schedgen.trim import trim_grid

__all__ = [
    "StageTiming",
    "LoopDesign",
    "load_config",
    "parse_config",
    "parse_analysis",
    "read_envelope",
    "trim_envelope",
    "write_trim",
    "design_envelope",
    "write_design",
]

Progress = Callable[[int, int], None]


@dataclass
class StageTiming:
    """Wall time and point count of one pipeline stage (for the CLI summary)."""

    stage: str
    seconds: float
    points: int
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def rate(self) -> float:
        """Points per second."""
        return self.points / self.seconds if self.seconds > 0 else float("inf")


def trim_envelope(config: Config, progress: Progress | None = None, timings: list[StageTiming] | None = None) -> EnvelopeData:
    """Trim and linearize the model at every grid point of ``config``.

    Parameter axes beyond altitude and airspeed (e.g. the F-16's ``xcg``) are handled by loading
    the model once per parameter combination.

    Parameters
    ----------
    config : Config
    progress : callable, optional
        ``progress(done, total)`` over all grid points.
    timings : list, optional
        Receives a :class:`StageTiming` for ``trim`` and ``linearize``.

    Returns
    -------
    EnvelopeData
    """
    alt, spd = config.axes[0].values, config.axes[1].values
    extra = config.axes[2:]
    shape = config.shape
    n_slice = len(alt) * len(spd)
    total = int(np.prod(shape))
    model = config.model(**{a.name: float(a.values[0]) for a in extra})
    nx, nu, ny = model.nx, model.nu, model.ny
    x = np.full((*shape, nx), np.nan)
    u = np.full((*shape, nu), np.nan)
    y = np.full((*shape, ny), np.nan)
    A = np.full((*shape, nx, nx), np.nan)
    B = np.full((*shape, nx, nu), np.nan)
    C = np.full((*shape, ny, nx), np.nan)
    D = np.full((*shape, ny, nu), np.nan)
    feasible = np.zeros(shape, np.int8)
    residual = np.full(shape, np.nan)
    reason = np.full(shape, "", dtype=object)
    method = np.full(shape, "", dtype=object)
    t_trim = t_lin = 0.0
    done = 0
    for count, combo in enumerate(itertools.product(*[range(len(a)) for a in extra])):
        if count:  # the first combination's model is already loaded
            model = config.model(**{a.name: float(a.values[i]) for a, i in zip(extra, combo)})
        t0 = time.perf_counter()
        offset = done
        res = trim_grid(model, alt, spd, config.condition, config.trim,
                        progress=(lambda d, n, o=offset: progress(o + d, total)) if progress else None)
        t1 = time.perf_counter()
        lin = linearize(model, res.x, res.u)
        t2 = time.perf_counter()
        t_trim += t1 - t0
        t_lin += t2 - t1
        sel = (slice(None), slice(None), *combo)
        x[sel] = res.x.reshape(len(alt), len(spd), nx)
        u[sel] = res.u.reshape(len(alt), len(spd), nu)
        y[sel] = res.y.reshape(len(alt), len(spd), ny)
        A[sel] = lin.A.reshape(len(alt), len(spd), nx, nx)
        B[sel] = lin.B.reshape(len(alt), len(spd), nx, nu)
        C[sel] = lin.C.reshape(len(alt), len(spd), ny, nx)
        D[sel] = lin.D.reshape(len(alt), len(spd), ny, nu)
        feasible[sel] = res.feasible.reshape(len(alt), len(spd))
        residual[sel] = res.residual.reshape(len(alt), len(spd))
        reason[sel] = np.array(res.reason, dtype=object).reshape(len(alt), len(spd))
        method[sel] = np.array(res.method, dtype=object).reshape(len(alt), len(spd))
        done += n_slice
    if timings is not None:
        timings.append(StageTiming("trim", t_trim, total))
        timings.append(StageTiming("linearize", t_lin, int(feasible.sum())))
    units = dict(model.units)
    return EnvelopeData(
        axes=[(a.name, a.values, a.unit) for a in config.axes],
        states=list(model.states), inputs=list(model.inputs), outputs=list(model.outputs),
        units=units, long_names={n: model.long_name(n) for n in units},
        x=x, u=u, y=y, feasible=feasible, reason=reason, residual=residual, method=method,
        A=A, B=B, C=C, D=D, model=config.model_name, config_text=config.text, config_sha256=config.sha256,
    )


def write_trim(env: EnvelopeData, path: str | Path) -> Path:
    """Write the trim and linear models to a new schedule file (atomically)."""
    path = Path(path)
    with atomic_new_file(path) as f:
        write_envelope(f, env)
    return path


@dataclass(frozen=True)
class LoopDesign:
    """One loop's design over the grid (flattened points) with its design plant and trim values."""

    result: DesignResult
    A_p: np.ndarray
    B_p: np.ndarray
    C_p: np.ndarray
    D_p: np.ndarray
    x_trim: np.ndarray
    u_trim: np.ndarray
    y_trim: np.ndarray


def design_envelope(env: EnvelopeData, loops: list[DesignLoop], timings: list[StageTiming] | None = None) -> list[LoopDesign]:
    """Design every loop at every feasible point of ``env`` (reads only feasibility and linear models).

    Parameters
    ----------
    env : EnvelopeData
    loops : list of DesignLoop
    timings : list, optional
        Receives one :class:`StageTiming` ``design`` over all loops.

    Returns
    -------
    list of LoopDesign
        One per loop, in order; arrays flattened over the grid (C order).
    """
    n = env.feasible.size
    flat = lambda a: a.reshape(n, *a.shape[env.feasible.ndim:])  # noqa: E731
    A, B, C, D = flat(env.A), flat(env.B), flat(env.C), flat(env.D)
    x, u, y = flat(env.x), flat(env.u), flat(env.y)
    infeasible = flat(env.feasible) == 0
    t0 = time.perf_counter()
    out = []
    for loop in loops:
        A_p, B_p, C_p, D_p = cut_plant(A, B, C, D, env, loop)
        for M in (A_p, B_p, C_p, D_p):
            M[infeasible] = np.nan  # infeasible points are holes, never designs
        res = design_points(A_p, B_p, C_p, D_p, loop)
        reason = ["trim infeasible" if infeasible[k] else r for k, r in enumerate(res.reason)]
        res = dataclasses.replace(res, reason=reason)
        si = [env.states.index(s) for s in loop.states]
        ui = [env.inputs.index(i) for i in loop.inputs]
        y_trim = np.stack([y[:, env.outputs.index(o)] if kind == "output" else x[:, env.states.index(o)]
                           for o, kind in zip(loop.outputs, loop.output_kinds)], axis=1)
        out.append(LoopDesign(res, A_p, B_p, C_p, D_p, x[:, si], u[:, ui], y_trim))
    if timings is not None:
        timings.append(StageTiming("design", time.perf_counter() - t0, int((~infeasible).sum()) * len(loops),
                                   {"loops": len(loops)}))
    return out


def write_design(path: str | Path, env: EnvelopeData, designs: list[LoopDesign]) -> None:
    """Replace the design groups of an existing schedule file (atomically)."""
    with atomic_update(path) as f:
        schedule.write_design(f, env, designs, CONTROL_LAW)
