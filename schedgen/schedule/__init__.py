"""The schedule file and its consumers' view of it.

- :mod:`~schedgen.schedule.file`: the HDF5 contract, the one writer and reader of the file;
- :mod:`~schedgen.schedule.lookup`: :func:`open_schedule`, :class:`Schedule` (interpolated lookups);
- :mod:`~schedgen.schedule.tables`: axes, per-axis stencils and hole filling;
- :mod:`~schedgen.schedule.gains`: :class:`Gains`, what a lookup returns;
- :mod:`~schedgen.schedule.control`: python-control objects of a loop at a flight condition
  (:meth:`Schedule.to_control`);
- :mod:`~schedgen.schedule.controller`: :class:`ScheduledLaw`, the scheduled law flown on the aircraft.
"""

from __future__ import annotations

from schedgen._lazy import lazy_exports

# Names are imported on first use (PEP 562): a command that only writes a schedule (``schedgen
# run``) imports ``schedule.file`` without paying for the lookup, the law and python-control.
_EXPORTS = {
    "ControlModels": "control", "loop_at_a_time": "control", "to_control": "control",
    "Actuators": "controller", "Augmentation": "controller", "LawState": "controller",
    "LoopSignals": "controller", "ScheduledLaw": "controller", "StepOutput": "controller",
    "FIELDS": "gains", "GAIN_FIELDS": "gains", "FilledNode": "gains", "Gains": "gains",
    "HoleFilledWarning": "gains",
    "EXTRAPOLATE_MODES": "lookup", "HOLE_MODES": "lookup", "METHODS": "lookup", "Schedule": "lookup",
    "ScheduleLoop": "lookup", "open_schedule": "lookup",
}


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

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
