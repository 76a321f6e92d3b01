"""Third hostile-input sweep: one lean test per failure class found (and the leftovers of the
second). Every case asserts the exit code and a one-line stderr naming the field or dataset; file
cases also that nothing was written or the file is unchanged.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import DESIGN_LOOPS
from typer.testing import CliRunner

import schedgen
from schedgen.cli import app
from schedgen.cli.exit_codes import USAGE_ERROR, USER_ERROR
from schedgen.config import parse_config
from schedgen.errors import ConfigError, ScheduleFileError

runner = CliRunner()

HEAD = """
[model]
name = "f16"
parameters = { xcg = 0.35 }
[grid]
altitude = [0.0, 20000.0]
airspeed = [400.0, 600.0]
"""
# 2 x 2 F-16, the pitch loop and an adaptive (observer) lateral loop
CONFIG = HEAD + DESIGN_LOOPS + """[design.adaptive]
mode = "observer"
nu = 0.1
gamma = 300.0
lambda_min = 0.25
uncertainty_bound = 30.0
regressor = ["state", "bias"]
"""


def cli(*args):
    r = runner.invoke(app, [str(a) for a in args])
    return r.exit_code, r.stdout, r.stderr


def one_line(err: str, *needles: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def sched(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile3")
    (d / "c.toml").write_text(CONFIG)
    code, _, err = cli("run", d / "c.toml", "-o", d / "s.h5", "-q", "-j", "1", "--no-simulate")
    assert code == 0, err
    return d / "s.h5"


@pytest.fixture
def copy(sched, tmp_path):
    dst = tmp_path / "s.h5"
    shutil.copyfile(sched, dst)
    return dst


# ================================================================================ leftovers of the second sweep


@pytest.mark.parametrize("condition, field, shown", [
    ("turn_rate = 17453.3", "condition.turn_rate", "load factor of 2.17e+05 g"),  # 1e6 deg/s given as rad/s
    ("pitch_rate = 10.0", "condition.pitch_rate", "at most 100 g"),
    ("pitch_rate = -10.0", "condition.pitch_rate", "at most 100 g"),  # a push-over is bounded too
])
def test_untrimmable_condition_rates_are_refused(tmp_path, condition, field, shown):
    """Every point was trimmed, then infeasible (rudder at limit, residual 1e6): refused at parse."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(HEAD + f"[condition]\n{condition}\n")
    code, _, err = cli("trim", cfg, "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    one_line(err, field, shown, "slowest grid airspeed 400 ft/s")
    assert not (tmp_path / "o.h5").exists()


def test_hard_conditions_are_still_accepted():
    # a 9 g turn at 400 ft/s (0.72 rad/s), a 5 g pull-up, and a near-vertical climb: an aircraft
    # with thrust over weight trims at 89.9 deg (the example user model at 200 kg does)
    for condition in ("turn_rate = 0.72", "pitch_rate = 0.32", "flight_path_angle = 89.9\nturn_rate = 10.0"):
        cfg = parse_config(HEAD + f"[condition]\n{condition}\n")
        assert cfg.condition.turn_rate or cfg.condition.pitch_rate
    # the bound is in g of the model's own unit: 100 g at 40 m/s is 24.5 rad/s
    with pytest.raises(ConfigError, match="at most 100 g"):
        parse_config('[model]\nname = "aerosonde"\n[grid]\naltitude = [0.0]\nairspeed = [40.0]\n[condition]\nturn_rate = 25.0\n')
    parse_config('[model]\nname = "aerosonde"\n[grid]\naltitude = [0.0]\nairspeed = [40.0]\n[condition]\nturn_rate = 24.0\n')


GAIN = [("design/pitch/K_Px", "/design/pitch/K_Px"), ("design/lateral/u_trim", "/design/lateral/u_trim"),
        ("design/pitch/A_ref", "/design/pitch/A_ref"), ("design/lateral/adaptive/theta_max", "/adaptive/theta_max")]


@pytest.mark.parametrize("name, shown", GAIN, ids=[g[0] for g in GAIN])
def test_absurd_finite_gains_are_refused_by_every_reader(copy, tmp_path, name, shown):
    """1e300 at a designed node was served by lookup, export-c and check."""
    with h5py.File(copy, "r+") as f:
        d = f[name][()]
        d[1, 0] = 1e300
        f[name][...] = d
    before = digest(copy)
    for args in (("lookup", copy, "--altitude", "0", "--airspeed", "400"), ("export-c", copy, "-o", tmp_path / "g.h"),
                 ("check", copy)):
        code, _, err = cli(*args)
        assert code == USER_ERROR, (args, err)
        one_line(err, shown, "1e+300", "altitude 20000, airspeed 400", "at most 1e+12")
    with pytest.raises(ScheduleFileError, match="1e\\+300"):
        schedgen.open_schedule(copy)
    assert digest(copy) == before and not (tmp_path / "g.h").exists()


def test_a_design_beyond_the_served_bound_is_not_designed(monkeypatch):
    """The writer keeps to the readers' bound (designed = 0 with the reason, never a file every
    reader refuses). Within the config's own bounds (weights <= 1e12, R > 1e-12) a unit-scaled
    plant's gains stay below sqrt(1e12 / 1e-12) = 1e12, so the bound is shown with a lowered limit."""
    import tomllib

    from schedgen.design import lqr_pi
    from schedgen.design.loops import parse_design

    labels = type("Labels", (), {"states": ["alpha", "q"], "inputs": ["elevator"], "outputs": ["nz"]})
    loop = parse_design(tomllib.loads(DESIGN_LOOPS)["design"][:1], labels)[0]
    plant = (np.array([[[-1.0, 1.0], [0.0, -2.0]]]), np.array([[[0.0], [1.0]]]), np.array([[[1.0, 0.0]]]), np.zeros((1, 1, 1)))
    res = lqr_pi.design_points(*plant, loop)
    assert res.designed[0] == 1 and 5 < np.abs(res.K_Px).max() < 10  # K_Px 8.47, K_I sqrt(10)
    monkeypatch.setattr(lqr_pi, "MAX_TABLE_VALUE", 5.0)
    res = lqr_pi.design_points(*plant, loop)
    assert res.designed[0] == 0 and np.isnan(res.K_Px).all()
    assert res.reason[0].startswith("gain entry of magnitude 8.47 > 5, the largest a schedule holds")


@pytest.mark.parametrize("prefix, shown", [
    ("", "is empty"), ("2fast", "not a C identifier"), ("my-gains", "not a C identifier"), ("gäins", "not a C identifier"),
    ("_x", "not a C identifier"), ("static", "a C keyword"), ("a__b", "'__'"), ("gains_", "ending in '_'"),
    ("x" * 32, "longer than 31"),
])
def test_export_c_prefix_must_be_a_c_identifier(copy, tmp_path, prefix, shown):
    """'' gave '__pitch_lookup' (reserved), '2fast' and 'my-gains' were silently rewritten."""
    code, _, err = cli("export-c", copy, "-o", tmp_path / "g.h", "--prefix", prefix)
    assert code == USAGE_ERROR
    one_line(err, "--prefix", shown)
    assert not (tmp_path / "g.h").exists()
    with pytest.raises(schedgen.errors.LookupError_, match="--prefix"):
        schedgen.export.c.export_c(copy, tmp_path / "g.h", prefix=prefix)


def test_export_c_refuses_any_identifier_defined_twice(copy, tmp_path):
    """A loop 'pitch_lookup' next to 'pitch' is fine; an axis named 'axes' would define <P>_N_AXES
    twice (the header did not compile)."""
    from schedgen.export.c import _check_unique_identifiers

    with pytest.raises(schedgen.errors.LookupError_, match="'SCHEDGEN_N_AXES' would be defined twice"):
        _check_unique_identifiers("#define SCHEDGEN_N_AXES 2\n#define SCHEDGEN_N_AXES 3\n")
    with h5py.File(copy, "r+") as f:
        f.copy(f["design/pitch"], f["design"], name="pitch_lookup")
    code, _, err = cli("export-c", copy, "-o", tmp_path / "g.h")
    assert code == 0, err


def test_loop_names_differing_only_in_case_are_refused_at_parse():
    second = DESIGN_LOOPS.split("[[design]]")[2]
    for name in ("Pitch", "pitch", "PITCH"):
        text = HEAD + DESIGN_LOOPS + "[[design]]" + second.replace('name = "lateral"', f'name = "{name}"')
        with pytest.raises(ConfigError, match=r"design\[2\]\.name: got '" + name + "'"):
            parse_config(text)
    text = HEAD + DESIGN_LOOPS.replace('name = "lateral"', 'name = "pitch-a"').replace('name = "pitch"', 'name = "pitch_a"')
    with pytest.raises(ConfigError, match="only in case or '-'/'_'"):
        parse_config(text)


def test_lookup_prints_the_adaptive_data(sched):
    code, out, err = cli("lookup", sched, "--altitude", "10000", "--airspeed", "500")
    assert code == 0 and err == "", err
    assert "adaptive (observer" in out and "theta_max" in out and "L_nu" in out
    pitch, lateral = out.split("loop 'lateral'")
    assert "adaptive" not in pitch  # the pitch loop has none
    code, out, _ = cli("lookup", sched, "--altitude", "10000", "--airspeed", "500", "--json")
    doc = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    a = {d["loop"]: d for d in doc["loops"]}["lateral"]["adaptive"]
    ref = schedgen.open_schedule(sched).lookup_adaptive("lateral", altitude=10000.0, airspeed=500.0)
    assert a["mode"] == "observer" and a["spec"]["deadzone_e0"] is None
    np.testing.assert_array_equal(a["theta_max"]["values"], ref.theta_max)
    assert a["P"]["rows"] == a["P"]["columns"] == ["e_p_stab", "e_beta", "beta", "p", "r"]
    assert a["e0"]["values"] == float(ref.e0) and np.shape(ref.e0) == ()  # e0 at a scalar query raised TypeError
    assert "adaptive" not in {d["loop"]: d for d in doc["loops"]}["pitch"]
