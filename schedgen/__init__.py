"""schedgen: gain-scheduled model-following LQR PI design over a flight envelope.

The pipeline is config -> model -> trim -> linearize -> design -> margins -> schedule file; each
stage is a function of grid-shaped arrays, usable from Python as well as from the ``schedgen``
CLI. The public API is re-exported here (see ``__all__``) and documented in numpydoc; names are
imported on first use, so ``import schedgen`` stays cheap for a consumer that only looks up gains.

Subpackages by role: :mod:`schedgen.models`, :mod:`schedgen.envelope`, :mod:`schedgen.design`,
:mod:`schedgen.analysis`, :mod:`schedgen.schedule`, :mod:`schedgen.export`, :mod:`schedgen.run`
(orchestration) and :mod:`schedgen.cli`.
"""

from __future__ import annotations

import importlib
from typing import Any

# the version lives in one place, read by setuptools at build time (pyproject dynamic version):
# no importlib.metadata scan of site-packages on every start
from schedgen._version import __version__

#: Public name -> the module that defines it (imported lazily by :func:`__getattr__`).
_API: dict[str, str] = {
    # configuration and models
    "Config": "schedgen.config",
    "load_config": "schedgen.config",
    "parse_config": "schedgen.config",
    "Model": "schedgen.models",
    "TrimFormulation": "schedgen.models",
    "load_model": "schedgen.models",
    # envelope
    "trim_grid": "schedgen.envelope",
    "TrimResult": "schedgen.envelope",
    "linearize": "schedgen.envelope",
    "LinearModels": "schedgen.envelope",
    # design
    "DesignLoop": "schedgen.design",
    "DesignResult": "schedgen.design",
    "ReferenceModelSpec": "schedgen.design",
    "parse_design": "schedgen.design",
    "cut_plant": "schedgen.design",
    "reference_model": "schedgen.design",
    "design_points": "schedgen.design",
    "design_envelope": "schedgen.design",
    # analysis
    "MarginsSpec": "schedgen.analysis.margins",
    "MarginResult": "schedgen.analysis.margins",
    "parse_margins": "schedgen.analysis.margins",
    "compute_margins": "schedgen.analysis.margins",
    "disk_to_gain_phase": "schedgen.analysis.margins",
    "check_schedule": "schedgen.analysis.check",
    # the schedule
    "open_schedule": "schedgen.schedule",
    "Schedule": "schedgen.schedule",
    "Gains": "schedgen.schedule",
    "HoleFilledWarning": "schedgen.schedule",
    # exports
    "export_c": "schedgen.export",
    "plot_schedule": "schedgen.export",
    # errors
    "SchedgenError": "schedgen.errors",
    "ConfigError": "schedgen.errors",
    "ModelError": "schedgen.errors",
    "TrimError": "schedgen.errors",
    "DesignError": "schedgen.errors",
    "ScheduleFileError": "schedgen.errors",
    "LookupError_": "schedgen.errors",
}

#: Attribute names that differ from the defining module's own name.
_RENAMED: dict[str, str] = {"load_model": "load"}

__all__ = ["__version__", "pipeline", *_API]


def __getattr__(name: str) -> Any:
    if name == "pipeline":
        return importlib.import_module("schedgen.run.pipeline")
    if name in _API:
        value = getattr(importlib.import_module(_API[name]), _RENAMED.get(name, name))
        globals()[name] = value  # later accesses skip this hook
        return value
    raise AttributeError(f"module 'schedgen' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
