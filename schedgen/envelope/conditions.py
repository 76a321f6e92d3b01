"""What the trim stage is asked for: the steady flight condition and the numerical settings.

They live with the stage (not in :mod:`schedgen.config`, which parses them) so that the stages
never import the configuration layer.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Condition", "TrimOptions"]


@dataclass(frozen=True)
class Condition:
    """The steady flight condition trimmed at every grid point.

    Parameters
    ----------
    flight_path_angle_deg : float
        Climb angle gamma, deg (positive climbing).
    turn_rate : float
        Steady coordinated turn rate psi_dot, rad/s.
    pitch_rate : float
        Steady symmetric pull-up pitch rate, rad/s.
    """

    flight_path_angle_deg: float = 0.0
    turn_rate: float = 0.0
    pitch_rate: float = 0.0


@dataclass(frozen=True)
class TrimOptions:
    """Numerical settings of the trim stage.

    Parameters
    ----------
    tolerance : float
        A point is trimmed only when every residual acceleration is below this (model units/s).
    max_iterations : int
        Newton iterations per attempt.
    nlp_fallback : bool
        Try a bounded IPOPT solve from several starts where Newton fails.
    """

    tolerance: float = 1e-8
    max_iterations: int = 40
    nlp_fallback: bool = True
