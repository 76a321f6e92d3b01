"""The schedule file and its consumers' view of it.

- :mod:`~schedgen.schedule.file`: the HDF5 contract, the one writer and reader of the file;
- :mod:`~schedgen.schedule.lookup`: :func:`open_schedule`, :class:`Schedule` (interpolated lookups);
- :mod:`~schedgen.schedule.tables`: axes, per-axis stencils and hole filling;
- :mod:`~schedgen.schedule.gains`: :class:`Gains`, what a lookup returns;
- :mod:`~schedgen.schedule.control`: python-control objects of a loop at a flight condition
  (:meth:`Schedule.to_control`);
- :mod:`~schedgen.schedule.controller`: :class:`ScheduledLaw`, the scheduled law flown on the aircraft.
"""

from schedgen.schedule.control import ControlModels, loop_at_a_time, to_control
from schedgen.schedule.controller import (
    Actuators,
    Augmentation,
    LawState,
    LoopSignals,
    ScheduledLaw,
    StepOutput,
)
from schedgen.schedule.gains import (
    FIELDS,
    GAIN_FIELDS,
    FilledNode,
    Gains,
    HoleFilledWarning,
)
from schedgen.schedule.lookup import (
    EXTRAPOLATE_MODES,
    HOLE_MODES,
    METHODS,
    Schedule,
    ScheduleLoop,
    open_schedule,
)

__all__ = [
    "Actuators",
    "Augmentation",
    "LawState",
    "LoopSignals",
    "ScheduledLaw",
    "StepOutput",
    "EXTRAPOLATE_MODES",
    "ControlModels",
    "loop_at_a_time",
    "to_control",
    "FIELDS",
    "GAIN_FIELDS",
    "HOLE_MODES",
    "METHODS",
    "FilledNode",
    "Gains",
    "HoleFilledWarning",
    "Schedule",
    "ScheduleLoop",
    "open_schedule",
]
