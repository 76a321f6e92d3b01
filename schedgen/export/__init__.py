"""Exports of a finished schedule: the C99 header (:mod:`~schedgen.export.c`) and plots
(:mod:`~schedgen.export.plot`)."""

from schedgen.export.c import C_FIELDS, export_c, header_text
from schedgen.export.plot import plot_schedule

__all__ = ["C_FIELDS", "export_c", "header_text", "plot_schedule"]
