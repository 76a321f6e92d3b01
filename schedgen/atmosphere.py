"""Compatibility alias: ``schedgen.atmosphere`` is :mod:`schedgen.models.atmosphere`."""

import sys

from schedgen.models import atmosphere as _atmosphere

sys.modules[__name__] = _atmosphere
