"""schedgen: gain-scheduled model-following LQR PI design over a flight envelope.

The pipeline is trim -> linearize -> design -> margins -> schedule file; each stage is a
function of grid-shaped arrays and is usable from Python as well as from the ``schedgen`` CLI.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("schedgen")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from schedgen.schedule.lookup import open_schedule  # noqa: E402  (needs __version__ set first)

__all__ = ["__version__", "open_schedule"]
