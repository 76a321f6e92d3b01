"""The schedgen exception hierarchy.

Every error a user can cause derives from :class:`SchedgenError`; the CLI prints its message as
one line and exits non-zero, so messages must name the field, the bad value and what was expected.
"""

__all__ = [
    "SchedgenError",
    "ConfigError",
    "ModelError",
    "TrimError",
    "DesignError",
    "ScheduleFileError",
    "LookupError_",
    "OutputError",
]


class SchedgenError(Exception):
    """Base class of all errors schedgen reports to a user."""


class ConfigError(SchedgenError):
    """The configuration file is malformed or inconsistent."""


class ModelError(SchedgenError):
    """A model cannot be loaded or does not satisfy the model contract."""


class TrimError(SchedgenError):
    """The trim stage cannot run (not raised for individual infeasible points)."""


class DesignError(SchedgenError):
    """The design or margins stage cannot run with the given inputs."""


class ScheduleFileError(SchedgenError):
    """A schedule (HDF5) file is missing, truncated, or not a schedgen file."""


class LookupError_(SchedgenError):
    """A gain lookup cannot be answered (outside the grid, or a hole in the schedule)."""


class OutputError(SchedgenError):
    """An output file cannot (or must not) be written: the message names the path and the cause."""
