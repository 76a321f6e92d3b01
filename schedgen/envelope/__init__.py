"""The flight envelope: trim over the grid (METHOD §1) and exact AD linearization (METHOD §2)."""

from schedgen.envelope.linearize import LinearModels, jacobian_function, linearize
from schedgen.envelope.trim import (
    TrimResult,
    condition_matrix,
    feasibility,
    residual_function,
    trim_grid,
)

__all__ = [
    "LinearModels",
    "TrimResult",
    "condition_matrix",
    "feasibility",
    "jacobian_function",
    "linearize",
    "residual_function",
    "trim_grid",
]
