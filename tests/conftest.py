"""Shared fixtures: small configs written to a temporary directory."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

SMALL_F16 = """
[model]
name = "f16"
parameters = { xcg = 0.35 }
[grid]
altitude = [0.0, 20000.0, 40000.0]
airspeed = [150.0, 400.0, 700.0]
[condition]
flight_path_angle = 0.0
"""


@pytest.fixture
def write_config(tmp_path: Path):
    """Write TOML text to ``tmp_path/config.toml`` and return the path."""

    def _write(text: str, name: str = "config.toml") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return _write

DESIGN_LOOPS = """
[[design]]
name = "pitch"
states = ["alpha", "q"]
inputs = ["elevator"]
outputs = ["nz"]
reference_model = { type = "first_order", time_constants = [0.5] }
[design.weights]
integral = [10.0]
state = [0.0, 100.0]
input = [1.0]

[[design]]
name = "lateral"
states = ["beta", "p", "r"]
inputs = ["aileron", "rudder"]
outputs = ["p_stab", "beta"]
reference_model = { type = "first_order", time_constants = [0.5, 1.0] }
[design.weights]
integral = [2500.0, 2500.0]
state = [0.0, 100.0, 100.0]
input = [1.0, 1.0]
"""

MARGINS_SECTION = """
[margins]
requirements = { gain_margin_db = 6.0, phase_margin_deg = 45.0 }
[margins.actuators]
elevator = { type = "first_order", time_constant = 0.0495 }
"""

DESIGN_SECTIONS = DESIGN_LOOPS + MARGINS_SECTION
