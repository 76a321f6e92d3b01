"""Import of JSBSim aircraft (``fdm_config`` XML) as schedgen models.

``schedgen.models.load("jsbsim:c172x")`` builds the model of an aircraft of the installed
``jsbsim`` package; ``load("jsbsim:path/to/aircraft.xml")`` one from a file. See
:mod:`schedgen.models.jsbsim.model` for what is imported, the input-to-property mapping and the
limits of the import.
"""

from schedgen.models.jsbsim.model import (
    G0,
    INPUT_PROPERTIES,
    INPUTS,
    build,
    find_aircraft,
)

__all__ = ["G0", "INPUTS", "INPUT_PROPERTIES", "build", "find_aircraft"]
