"""Shared fixtures and builders: small configs and schedules made with the real pipeline."""

import hashlib
import os
from pathlib import Path

# One BLAS thread (set before numpy loads; subprocesses inherit it): the suite's matrices are at
# most a few dozen wide, where OpenBLAS's second thread only spins (test_adaptive: 19 s of CPU
# with it, 14 s without, the same wall time) and competes with the tests' own worker processes.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest

# The suite never starts background compiles of model code (tests/envelope/test_compiled.py
# compiles into its own temporary cache on purpose).
os.environ.setdefault("SCHEDGEN_COMPILE", "0")
# Nor does it read every schedule once in a forked child before opening it (~0.1 s a file, about
# 20 s of the suite): the tests of that probe (test_hostile5) switch it on.
os.environ.setdefault("SCHEDGEN_PROBE", "0")
# Nor JIT-compiles its flights' RK4 steps (gcc, about 1.5 s a model): its flights are a few points
# for a second or two, faster on CasADi's virtual machine. test_simulate's
# test_jit_flies_as_the_virtual_machine switches it on and compares.
os.environ.setdefault("SCHEDGEN_NO_JIT", "1")

from hypothesis import settings

from schedgen.run import pipeline

# Property tests draw the same examples on every run (CI must not pass or fail by chance);
# HYPOTHESIS_PROFILE=explore draws new ones, for a search by hand.
settings.register_profile("schedgen", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "schedgen"))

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

# The F-16's pitch (nz) loop of configs/f16.toml, with its untuned weights
PITCH_LOOP = """
[[design]]
name = "pitch"
states = ["alpha", "q"]
inputs = ["elevator"]
outputs = ["nz"]
reference_model = { type = "first_order", time_constants = [0.5] }
[design.weights]
integral = [10.0]
state = [1000.0, 100.0]
input = [1.0]
"""

# The F-16's lateral-directional loop of configs/f16.toml, with its untuned weights
LATERAL_LOOP = """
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
""" + LATERAL_LOOP

MARGINS_SECTION = """
[margins]
requirements = { gain_margin_db = 6.0, phase_margin_deg = 45.0 }
[margins.actuators]
elevator = { type = "first_order", time_constant = 0.0495 }
"""

DESIGN_SECTIONS = DESIGN_LOOPS + MARGINS_SECTION

# An observer-based MRAC table for the last of DESIGN_LOOPS (lateral), as in configs/f16.toml
ADAPTIVE_SECTION = """[design.adaptive]
mode = "observer"
nu = 0.1
gamma = 300.0
lambda_min = 0.25
uncertainty_bound = 30.0
regressor = ["state", "bias"]
"""

# 2 x 2 F-16, every point designed: the head of the hostile-input tests' configs
F16_2X2 = """
[model]
name = "f16"
parameters = { xcg = 0.35 }
[grid]
altitude = [0.0, 20000.0]
airspeed = [400.0, 600.0]
"""

# 3 x 4: the slow high corner is infeasible (3 holes), the rest designed
SMALL = """
[model]
name = "f16"
parameters = { xcg = 0.35 }
[grid]
altitude = [0.0, 20000.0, 40000.0]
airspeed = [150.0, 350.0, 550.0, 750.0]
[condition]
flight_path_angle = 0.0
""" + DESIGN_LOOPS

SMALL_3D = """
[model]
name = "f16"
[grid]
altitude = [0.0, 20000.0, 40000.0]
airspeed = [150.0, 350.0, 550.0, 750.0]
xcg = [0.3, 0.35]
[condition]
flight_path_angle = 0.0
""" + DESIGN_LOOPS


#: 2 x 2 F-16 with the pitch loop and an adaptive (observer) lateral loop: the hostile sweeps' schedule.
ADAPTIVE_2X2 = F16_2X2 + DESIGN_LOOPS + ADAPTIVE_SECTION


@pytest.fixture(scope="session")
def adaptive_2x2(tmp_path_factory) -> Path:
    """:data:`ADAPTIVE_2X2` run once per session (no scenarios); copy it before changing it."""
    d = tmp_path_factory.mktemp("adaptive_2x2")
    (d / "c.toml").write_text(ADAPTIVE_2X2)
    code, _, err = cli("run", d / "c.toml", "-o", d / "s.h5", "-q", "-j", "1", "--no-simulate")
    assert code == 0, err
    return d / "s.h5"


@pytest.fixture(scope="session")
def small_schedule(tmp_path_factory) -> Path:
    """:data:`SMALL` trimmed and designed once per session (no margins); copy it before changing it."""
    return build_schedule(tmp_path_factory.mktemp("small"), SMALL)


@pytest.fixture(scope="session")
def small_3d_schedule(tmp_path_factory) -> Path:
    """:data:`SMALL_3D` trimmed and designed once per session (no margins); copy it before changing it."""
    return build_schedule(tmp_path_factory.mktemp("small_3d"), SMALL_3D)


def build_schedule(directory: Path, text: str, name: str = "sched.h5") -> Path:
    """Trim and design ``text`` into ``directory/name`` with the real pipeline."""
    cfg_path = directory / (name + ".toml")
    cfg_path.write_text(text)
    cfg = pipeline.load_config(cfg_path)
    env = pipeline.trim_envelope(cfg)
    path = directory / name
    pipeline.write_trim(env, path)
    pipeline.write_design(path, env, pipeline.design_envelope(env, cfg.design))
    return path


def c_array(a) -> str:
    """A C initializer ``{v0, v1, ...}`` of ``a`` flattened, every value exactly (``repr``)."""
    return "{" + ", ".join(repr(float(v)) for v in np.ravel(a)) + "}"


def cli(*args):
    """(exit code, stdout, stderr) of an in-process ``schedgen`` call."""
    from typer.testing import CliRunner

    from schedgen.cli import app

    r = CliRunner().invoke(app, [str(a) for a in args])
    return r.exit_code, r.stdout, r.stderr


def one_line(err: str, *needles: str) -> str:
    """Assert ``err`` is one line, no traceback, containing every needle; return it. No internal
    error either, unless ``"internal error"`` is one of the needles (the test provokes one)."""
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err, err
    assert "internal error" not in err or "internal error" in needles, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def refused(text: str, *shown: str) -> str:
    """Assert the config ``text`` is refused when parsed (a ConfigError) in one line with every
    ``shown`` in it; return the line."""
    from schedgen.config import parse_config
    from schedgen.errors import ConfigError

    with pytest.raises(ConfigError) as exc:
        parse_config(text)
    line = str(exc.value)
    assert "\n" not in line, line
    for s in shown:
        assert s in line, (s, line)
    return line


def messages(err: str) -> str:
    """The error, warning and note lines of ``err`` (a command run without ``-q``: its progress
    lines dropped); asserts there is no traceback."""
    assert "Traceback" not in err, err
    keep = ("error:", "warning:", "note:", "strict:", "internal error")
    return "\n".join(line for line in err.splitlines() if line.startswith(keep))


def digest(path: Path) -> str:
    """SHA-256 of a file (to show it was left untouched)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()
