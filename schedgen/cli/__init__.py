"""The ``schedgen`` command line: thin typer commands over the Python API.

``stages`` holds the commands that compute (trim, design, margins, run); ``consumers`` those that
read a finished schedule (lookup, check, plot, export-c); ``simulate`` flies it. Domain errors become one line on stderr
and a non-zero exit; the README lists the exit codes.
"""

import atexit
import gc

from schedgen.cli import consumers as _consumers
from schedgen.cli import init as _init
from schedgen.cli import jsbsim as _jsbsim
from schedgen.cli import report as _report
from schedgen.cli import simulate as _simulate
from schedgen.cli.stages import app

_consumers.register(app)
_simulate.register(app)
_jsbsim.register(app)
_report.register(app)
_init.register(app)

# A command's process ends when it returns: move every object to the permanent generation first,
# so the interpreter's final garbage collections (~30 ms after a run: casadi, numpy and h5py
# objects) skip them; memory is the system's again anyway, and exit handlers still run.
atexit.register(gc.freeze)

__all__ = ["app"]
