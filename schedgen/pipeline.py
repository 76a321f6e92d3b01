"""Compatibility alias: ``schedgen.pipeline`` is :mod:`schedgen.run.pipeline`."""

import sys

from schedgen.run import pipeline as _pipeline

sys.modules[__name__] = _pipeline
