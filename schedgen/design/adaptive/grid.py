"""The adaptive design data of one loop over the grid (the design stage's adaptive step).

Per grid point, where the baseline LQR PI design exists: the servo system (30.81) from the loop
plant, the ideal closed loop ``A_cl = A - B K_servo`` (30.84)-(30.86) from the stored baseline
gain, ``P`` of (30.63), ``P_nu``/``L_nu`` of (30.96)-(30.98), ``P B``, ``P_nu^-1 B``, the
projection bounds and the dead-zone radius (:func:`schedgen.design.adaptive.adaptive_design`).
Points without a baseline design are not designed here either (``designed = 0`` with the
baseline's reason).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schedgen.design.adaptive.data import AdaptiveDesign, adaptive_design
from schedgen.design.adaptive.spec import AdaptiveSpec

__all__ = ["AdaptiveGrid", "adaptive_points"]


@dataclass(frozen=True, eq=False)
class AdaptiveGrid:
    """A loop's adaptive design data over the grid and the table it was computed from.

    Parameters
    ----------
    design : AdaptiveDesign
        Per-point data (flattened grid, C order).
    spec : AdaptiveSpec
        The validated ``[design.adaptive]`` table.
    """

    design: AdaptiveDesign
    spec: AdaptiveSpec = field(metadata={"per_point": False})


def adaptive_points(A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray, result: Any,
                    spec: AdaptiveSpec, cl_poles: np.ndarray | None = None) -> AdaptiveGrid:
    """Adaptive design data at every point of a loop's baseline design.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        ``(N, ...)`` loop plant (NaN at infeasible points).
    result : DesignResult
        The baseline design at the same points (``K_servo``, ``designed``, ``reason``).
    spec : AdaptiveSpec
        The loop's ``[design.adaptive]`` table.
    cl_poles : numpy.ndarray, optional
        ``(N, p + n_p)`` eigenvalues of the baseline's ``A_cl`` where known (NaN rows: computed
        here; :func:`~schedgen.design.adaptive.adaptive_design`).

    Returns
    -------
    AdaptiveGrid
        ``design.designed = 0`` wherever the baseline is not designed (reason: the baseline's).
    """
    base_ok = np.asarray(result.designed).astype(bool)
    K = np.where(base_ok[:, None, None], np.asarray(result.K_servo, dtype=float), np.nan)
    des = adaptive_design(A_p, B_p, C_p, D_p, K, spec, cl_poles=cl_poles)
    reason = list(des.reason)
    for i in np.flatnonzero(~base_ok):
        reason[i] = f"no baseline design: {result.reason[i]}" if result.reason[i] else "no baseline design"
    object.__setattr__(des, "reason", reason)
    return AdaptiveGrid(des, spec)
