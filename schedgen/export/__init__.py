"""Exports of a finished schedule: the C99 header (:mod:`~schedgen.export.c`), plots
(:mod:`~schedgen.export.plot`, :mod:`~schedgen.export.point`), the HTML report
(:mod:`~schedgen.export.report`) and python-control objects (:mod:`~schedgen.export.control`)."""

from schedgen.export.c import C_FIELDS, export_c, header_text
from schedgen.export.control import ControlModels, loop_at_a_time, to_control
from schedgen.export.plot import plot_point, plot_schedule
from schedgen.export.report import write_report

__all__ = ["C_FIELDS", "export_c", "header_text", "plot_schedule", "plot_point", "write_report", "ControlModels",
           "to_control", "loop_at_a_time"]
