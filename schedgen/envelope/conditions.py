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
        Bounded least-squares solve over the real limits (from point-local starts) where Newton finds
        no trim inside them: it may find the trim, else it names the limits that block it.
    """

    tolerance: float = 1e-8
    max_iterations: int = 40
    nlp_fallback: bool = True
