"""Stability margins at the plant input and output break points (METHOD §4).

- :mod:`~schedgen.analysis.margins.spec`: the ``[margins]`` table (requirements, actuators, sensors, delays);
- :mod:`~schedgen.analysis.margins.compute`: loop-at-a-time gain, phase, delay and disk margins and
  the all-loops-at-once disk margins, batched over points;
- :mod:`~schedgen.analysis.margins.frequency`: batched frequency responses, crossing and peak refinement;
- :mod:`~schedgen.analysis.margins.mu`: D-scaled upper bounds of mu;
- :mod:`~schedgen.analysis.margins.disk`: disk margin <-> gain and phase margin conversions;
- :mod:`~schedgen.analysis.margins.results`: :class:`MarginResult`, :class:`MarginFailure`, :data:`FIELDS`;
- :mod:`~schedgen.analysis.margins.grid`: every designed loop over the envelope.
"""

from schedgen.analysis.margins.compute import compute_margins
from schedgen.analysis.margins.disk import disk_to_gain_phase, gain_margin_to_disk
from schedgen.analysis.margins.grid import margins_envelope
from schedgen.analysis.margins.results import FIELDS, MarginFailure, MarginResult
from schedgen.analysis.margins.spec import (
    DYNAMICS_TYPES,
    Dynamics,
    MarginsSpec,
    Requirements,
    parse_margins,
)

__all__ = [
    "DYNAMICS_TYPES",
    "FIELDS",
    "Dynamics",
    "MarginFailure",
    "MarginResult",
    "MarginsSpec",
    "Requirements",
    "compute_margins",
    "disk_to_gain_phase",
    "gain_margin_to_disk",
    "margins_envelope",
    "parse_margins",
]
