"""Design over the envelope: every loop at every feasible trim point (the grid-level design stage).

Cuts each loop plant out of the stored linearizations (30.11), marks infeasible trims as holes and
runs :func:`~schedgen.design.lqr_pi.design_points` (or, for a loop with ``[design.tune]``, the tuner
:func:`~schedgen.design.tune.tune_points`); the result carries the plant and the trim
values the scheduled law needs (``x_trim``, ``u_trim``, ``y_trim``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from schedgen.design.loops import DesignLoop
from schedgen.design.lqr_pi import DesignResult, design_points_with_servo_poles
from schedgen.design.systems import cut_plant

if TYPE_CHECKING:
    from schedgen.schedule.file import EnvelopeData

__all__ = ["LoopDesign", "design_envelope"]


@dataclass(frozen=True)
class LoopDesign:
    """One loop's design over the grid (flattened points) with its design plant and trim values.

    Parameters
    ----------
    result : DesignResult
        Gains, reference model and diagnostics at every point.
    A_p, B_p, C_p, D_p : numpy.ndarray
        ``(N, n_p, n_p)``, ``(N, n_p, m)``, ``(N, p, n_p)``, ``(N, p, m)`` loop plant (30.11), NaN at
        infeasible points.
    x_trim, u_trim, y_trim : numpy.ndarray
        ``(N, n_p)``, ``(N, m)``, ``(N, p)`` trim values of the loop's states, inputs and regulated
        outputs (the law works in deviations from them).
    tune : TuneResult, optional
        The ``[design.tune]`` outcome (weights used, goal metrics, flags) when the loop is tuned.
    adaptive : AdaptiveDesign or None
        The adaptive augmentation's design data (30.63), (30.96)-(30.98) when the loop has a
        ``[design.adaptive]`` table.
    """

    result: DesignResult
    A_p: np.ndarray
    B_p: np.ndarray
    C_p: np.ndarray
    D_p: np.ndarray
    x_trim: np.ndarray
    u_trim: np.ndarray
    y_trim: np.ndarray
    tune: Any = None  # schedgen.design.tune.TuneResult where the loop has [design.tune]
    adaptive: Any = None  # AdaptiveGrid where the loop has a [design.adaptive] table (design/adaptive/grid.py)


def design_envelope(env: EnvelopeData, loops: list[DesignLoop]) -> list[LoopDesign]:
    """Design every loop at every feasible point of ``env`` (reads only feasibility and linear models).

    Parameters
    ----------
    env : EnvelopeData
    loops : list of DesignLoop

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
    trim_reason = flat(env.reason)
    out = []
    for loop in loops:
        A_p, B_p, C_p, D_p = cut_plant(A, B, C, D, env, loop)
        for M in (A_p, B_p, C_p, D_p):
            M[infeasible] = np.nan  # infeasible points are holes, never designs
        tuned = None
        cl_poles = None  # the servo closed loop's eigenvalues, for the adaptive design
        if loop.tune is not None:
            from schedgen.design.tune import (
                tune_points,  # the tuner imports the margins stage
            )

            res, tuned = tune_points(A_p, B_p, C_p, D_p, loop)
        else:
            res, cl_poles = design_points_with_servo_poles(A_p, B_p, C_p, D_p, loop)
        reason = [f"trim infeasible: {trim_reason[k]}" if infeasible[k] else r for k, r in enumerate(res.reason)]
        res = dataclasses.replace(res, reason=reason)
        si = [env.states.index(s) for s in loop.states]
        ui = [env.inputs.index(i) for i in loop.inputs]
        y_trim = np.stack([y[:, env.outputs.index(o)] if kind == "output" else x[:, env.states.index(o)]
                           for o, kind in zip(loop.outputs, loop.output_kinds)], axis=1)
        ad = None
        if getattr(loop, "adaptive", None) is not None:  # on the final (possibly tuned) baseline
            from schedgen.design.adaptive.grid import adaptive_points

            ad = adaptive_points(A_p, B_p, C_p, D_p, res, loop.adaptive, cl_poles)
        if tuned is not None:
            tuned = dataclasses.replace(tuned, tune_reason=np.array(
                [f"trim infeasible: {trim_reason[k]}" if infeasible[k] else r for k, r in enumerate(tuned.tune_reason)], dtype=object))
        out.append(LoopDesign(res, A_p, B_p, C_p, D_p, x[:, si], u[:, ui], y_trim, tuned, ad))
    return out
