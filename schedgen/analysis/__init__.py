"""Analysis of a designed schedule: stability margins (:mod:`~schedgen.analysis.margins`) and the
between-node check (:mod:`~schedgen.analysis.check`).
"""

from schedgen.analysis.check import (
    CellCheck,
    CheckResult,
    LoopCheck,
    check_schedule,
    format_report,
)

__all__ = ["CellCheck", "CheckResult", "LoopCheck", "check_schedule", "format_report"]
