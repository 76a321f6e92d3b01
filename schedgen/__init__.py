"""schedgen: gain-scheduled model-following LQR PI design over a flight envelope.

The pipeline is trim -> linearize -> design -> margins -> schedule file; each stage is a
function of grid-shaped arrays and is usable from Python as well as from the ``schedgen`` CLI.
"""

# the version lives in one place, read by setuptools at build time (pyproject dynamic version):
# no importlib.metadata scan of site-packages on every start
from schedgen._version import __version__

from schedgen.schedule.lookup import open_schedule  # noqa: E402  (needs __version__ set first)

__all__ = ["__version__", "open_schedule"]
