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
