"""Design per grid point: loop specifications, reference models and the model-following LQR PI law.

- :mod:`~schedgen.design.loops`: the ``[[design]]`` tables (:class:`DesignLoop`, :func:`parse_design`);
- :mod:`~schedgen.design.systems`: loop plant (30.11), servomechanism (30.81), extended system (30.14–30.21);
- :mod:`~schedgen.design.reference`: reference models (30.12, 30.13, 30.30, 30.84–30.86);
- :mod:`~schedgen.design.lqr_pi`: existence checks, CARE (30.25), gains (30.26–30.28);
- :mod:`~schedgen.design.tune_spec`, :mod:`~schedgen.design.tune`: ``[design.tune]`` goals, and the
  weights tuned per point to them (imported on use: the tuner needs the margins stage);
- :mod:`~schedgen.design.grid`: every loop at every feasible trim point.
"""

from schedgen.design.grid import LoopDesign, design_envelope
from schedgen.design.loops import (
    REFERENCE_TYPES,
    DesignLoop,
    ReferenceModelSpec,
    parse_design,
)
from schedgen.design.lqr_pi import (
    CONTROL_LAW,
    EXISTENCE_TOL,
    RESIDUAL_TOL,
    DesignResult,
    design_points,
)
from schedgen.design.reference import reference_model
from schedgen.design.systems import cut_plant, extended_system, servo_system

__all__ = [
    "CONTROL_LAW",
    "EXISTENCE_TOL",
    "REFERENCE_TYPES",
    "RESIDUAL_TOL",
    "DesignLoop",
    "DesignResult",
    "LoopDesign",
    "ReferenceModelSpec",
    "cut_plant",
    "design_envelope",
    "design_points",
    "extended_system",
    "parse_design",
    "reference_model",
    "servo_system",
]
