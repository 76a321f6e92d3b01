"""Exports of a finished schedule: the C99 header (:mod:`~schedgen.export.c`), the JSBSim system
(:mod:`~schedgen.export.jsbsim`), plots (:mod:`~schedgen.export.plot`, :mod:`~schedgen.export.point`)
and the HTML report (:mod:`~schedgen.export.report`). python-control objects of a schedule are a
view of the schedule itself: :mod:`schedgen.schedule.control`.
"""

from schedgen.export.c import C_FIELDS, export_c, header_text
from schedgen.export.plot import plot_schedule
from schedgen.export.point import plot_point
from schedgen.export.report import write_report

__all__ = ["C_FIELDS", "export_c", "header_text", "plot_schedule", "plot_point", "write_report"]
