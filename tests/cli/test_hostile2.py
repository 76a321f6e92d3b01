"""Second hostile-input sweep (issue 13, cases the first suite did not have): one lean test per
failure class found. Every case asserts the exit code and a one-line stderr naming the field or
dataset; file cases also that the file is unchanged.
"""

from __future__ import annotations

import shutil
import time

import h5py
import numpy as np
import pytest
from conftest import (
    ADAPTIVE_SECTION,
    DESIGN_LOOPS,
    F16_2X2,
    ROOT,
    cli,
    digest,
    one_line,
)

import schedgen
import schedgen.schedule.file
from schedgen.cli.exit_codes import USAGE_ERROR, USER_ERROR
from schedgen.errors import ScheduleFileError

# 2 x 2 F-16 with an adaptive lateral loop, margins and one 1 s flight with a stored history
CONFIG = F16_2X2 + "\n" + DESIGN_LOOPS + ADAPTIVE_SECTION + """
[[simulate]]
name = "roll"
where = [{ altitude = 10000.0, airspeed = 500.0 }]
duration = 1.0
rate = 50.0
histories = [0]
[simulate.commands]
p_stab = { type = "step", amplitude = 0.3, start = 0.2 }
"""


@pytest.fixture(scope="module")
def sched(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile2")
    cfg = d / "c.toml"
    cfg.write_text(CONFIG)
    code, _, err = cli("run", cfg, "-o", d / "s.h5", "-q", "-j", "1")
    assert code == 0, err
    return d / "s.h5"


def _replace(name, fn):
    def tamper(f):
        data = fn(f[name][()])
        del f[name]
        f[name] = data
    return tamper


def _set_attr(path, key, value):
    def tamper(f):
        if value is None:
            del f[path].attrs[key]
        else:
            f[path].attrs[key] = value
    return tamper


def _delete(name):
    def tamper(f):
        del f[name]
    return tamper


# each broke plot/report (KeyError, IndexError, UnicodeDecodeError ...), check (ValueError), export-c
# and simulate (AssertionError, broadcasting), or silently flew the MRAC law for an observer design
TAMPER = [
    ("simulation metric missing", _delete("simulation/roll/rise_time"), "/simulation/roll/rise_time"),
    ("simulation metric mis-shaped", _replace("simulation/roll/rise_time", lambda d: d[:, :1]), "/simulation/roll/rise_time"),
    ("simulation not a group", lambda f: (f.__delitem__("simulation"), f.create_dataset("simulation", data=[1])), "/simulation"),
    ("history time NaN", _replace("simulation/roll/history/time", lambda d: d * np.nan), "/simulation/roll/history/time"),
    ("margin dataset missing", _delete("margins/pitch/input_pm_deg"), "/margins/pitch/input_pm_deg"),
    ("margin flags are text", _replace("margins/pitch/stable", lambda d: np.full(d.shape, b"y")), "/margins/pitch/stable"),
    ("loop input not a model input", _replace("design/pitch/loop_input", lambda d: np.array([b"flap"], dtype=object)),
     "/design/pitch/loop_input"),
    ("labels are numbers", _replace("design/pitch/loop_input", lambda d: np.array([1.0])), "/design/pitch/loop_input"),
    ("trim state NaN where feasible", _replace("trim/x", lambda d: d * np.nan), "/trim/x"),
    ("format from the future", lambda f: f.attrs.__setitem__("format_version", 99), "format_version"),
    ("adaptive gamma mis-shaped", _replace("design/lateral/adaptive/gamma", lambda d: d[:2]), "/adaptive/gamma"),
    ("adaptive mode missing", _set_attr("design/lateral/adaptive", "mode", None), "'mode'"),
]


@pytest.mark.parametrize("tamper, shown", [t[1:] for t in TAMPER], ids=[t[0] for t in TAMPER])
def test_tampered_groups_are_refused_by_every_reader(sched, tmp_path, tamper, shown):
    s = tmp_path / "s.h5"
    shutil.copyfile(sched, s)
    with h5py.File(s, "r+") as f:
        tamper(f)
    before = digest(s)
    commands = [("check", s), ("export-c", s, "-o", tmp_path / "g.h"), ("simulate", s, "-q")]
    if "adaptive" not in shown and "mode" not in shown:  # margins does not read the adaptive group
        commands.append(("margins", s))
    for args in commands:
        code, _, err = cli(*args)
        assert code == USER_ERROR, (args, err)
        one_line(err, shown)
    if "adaptive" in shown or "mode" in shown:  # the adaptive group is read by the lookup
        with pytest.raises(ScheduleFileError, match="adaptive"):
            schedgen.open_schedule(s)
    assert digest(s) == before and not (tmp_path / "g.h").exists()


@pytest.mark.parametrize("old, new, field", [
    ("rate = 50.0", "rate = 50.0\nmax_step = 1e-12", "simulate[0].max_step"),  # unrolled 2e10 RK4 steps: 16 GB
    ("start = 0.2 }", "start = 5.0 }", "simulate[0].commands.p_stab.start"),  # internal error (argmax of empty)
    ("gamma = 300.0", "gamma = 1e300", "design[1].adaptive.gamma"),  # overflow warnings flooded stderr
    ("lambda_min = 0.25", "lambda_min = 1e-300", "design[1].adaptive.lambda_min"),
    ('name = "f16"', 'name = "f16"\n[trim]\ntolerance = 1e-300', "trim.tolerance"),  # converged trims "infeasible"
])
def test_absurd_values_are_refused_before_any_work(tmp_path, old, new, field):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.replace(old, new, 1) if "tolerance" not in new else
                   CONFIG.replace("[grid]", "[trim]\ntolerance = 1e-300\n[grid]", 1))
    t0 = time.perf_counter()
    code, _, err = cli("run", cfg, "-o", tmp_path / "o.h5", "-q", "-j", "1")
    assert code == USER_ERROR and time.perf_counter() - t0 < 10
    one_line(err, field, "expected")
    assert not (tmp_path / "o.h5").exists()


def test_a_diverging_flight_stops_with_its_reason_without_flooding_stderr(sched, tmp_path, monkeypatch):
    from schedgen.analysis.simulate import spec

    # a 1e300 command is refused by the config now (spec.MAX_SIGNAL); the flight's own defence
    # against a diverging state is tested with that bound lifted
    monkeypatch.setattr(spec, "_amplitude", lambda value, where, *least: value)
    s = tmp_path / "s.h5"
    shutil.copyfile(sched, s)
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.replace("amplitude = 0.3", "amplitude = 1e300")
                   .replace("histories = [0]", 'histories = [0]\ncontrollers = ["baseline", "adaptive"]'))
    code, out, err = cli("simulate", s, "-q", "--config", cfg)
    assert code == 0, err
    assert err.strip() == "", err[:500]  # was one numpy overflow warning per sample
    with h5py.File(s) as f:
        assert f["simulation/roll_adaptive/completed"][0] == 0
        assert "not finite" in f["simulation/roll_adaptive/reason"][0].decode()


MODEL = (ROOT / "configs" / "example_user_model.py").read_text()
MODEL_CFG = """
[model]
name = "m.py:build"
[grid]
altitude = [0.0, 1000.0]
airspeed = [35.0, 50.0]
[[design]]
name = "pitch"
states = ["alpha", "q"]
inputs = ["elevator"]
outputs = ["nz"]
reference_model = { type = "first_order", time_constants = [0.5] }
[design.weights]
integral = [10.0]
state = [0.0, 1.0]
input = [1.0]
"""


def test_a_model_with_non_finite_derivatives_or_outputs_gives_infeasible_points(tmp_path):
    """h-dot or nz NaN (not trim residuals): the trims converged and the NaN linear models reached
    the file, which every reader then refused as damaged."""
    for k, (old, new, row) in enumerate((("        vt * ca.sin(gamma),\n", "        vt * ca.sin(gamma) * float('nan'),\n", "dh/dt"),
                                         ("    nz = (lift", "    nz = float('nan') * vt + 0 * (lift", "output nz"))):
        assert old in MODEL
        (tmp_path / f"m{k}.py").write_text(MODEL.replace(old, new, 1))
        (tmp_path / "c.toml").write_text(MODEL_CFG.replace("m.py", f"m{k}.py"))
        out = tmp_path / f"o{k}.h5"
        code, _, err = cli("run", tmp_path / "c.toml", "-o", out, "-q", "-j", "1")
        assert code == 0, err
        with h5py.File(out) as f:
            assert f["trim/feasible"][()].sum() == 0
            assert row in f["trim/reason"][0, 0].decode() and "model not finite" in f["trim/reason"][0, 0].decode()
        schedgen.schedule.file.check_schedule_file(out)  # the file itself is valid
        code, _, err = cli("lookup", out, "--altitude", "0", "--airspeed", "40")
        assert code == USER_ERROR
        one_line(err, "no designed node", "model not finite")


@pytest.mark.parametrize("old, new, shown", [
    ('"elevator": (-0.4, 0.4)', '"elevator": (float("nan"), 0.4)', "input_limits['elevator']"),
    ('"elevator": (-0.4, 0.4)}', '"elevator": (-0.4, 0.4), "flap": (0.0, 1.0)}', "unknown inputs ['flap']"),
    ("upper=np.array([0.4, 1.0, 0.5])", "upper=np.array([-0.4, 1.0, 0.5])", "trim.lower > trim.upper"),
    ("guess=np.array([0.05, 0.3, 0.0])", "guess=np.array([0.05, np.nan, 0.0])", "trim.guess"),
])
def test_model_contract_numbers_are_checked(tmp_path, old, new, shown):
    """Each made every point infeasible with a misleading reason ('below limits [nan, 22.9]')."""
    assert old in MODEL
    (tmp_path / "m.py").write_text(MODEL.replace(old, new, 1))
    (tmp_path / "c.toml").write_text(MODEL_CFG)
    code, _, err = cli("trim", tmp_path / "c.toml", "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    one_line(err, "model", shown)


def test_a_model_that_prints_while_loading_is_one_warning(tmp_path):
    noisy = MODEL.replace("def build(mass: float = 1200.0) -> Model:\n",
                          "def build(mass: float = 1200.0) -> Model:\n    import sys\n"
                          "    for _ in range(3000):\n        print('model noise', file=sys.stderr)\n        print('more')\n", 1)
    (tmp_path / "m.py").write_text(noisy)
    (tmp_path / "c.toml").write_text(MODEL_CFG)
    code, out, err = cli("trim", tmp_path / "c.toml", "-o", tmp_path / "o.h5", "-q", "-j", "1")
    assert code == 0
    one_line(err, "warning", "printed", "suppressed")
    assert "more" not in out


def test_unusable_paths_are_one_line(sched, tmp_path):
    long = tmp_path / ("x" * 300 + ".h5")  # ENAMETOOLONG escaped as an internal error
    code, _, err = cli("run", tmp_path / "none.toml", "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    (tmp_path / "c.toml").write_text(CONFIG)
    for args in (("trim", tmp_path / "c.toml", "-o", long, "-q"), ("report", sched, "-o", long.with_suffix(".html"))):
        code, _, err = cli(*args)
        assert code == USER_ERROR, err
        one_line(err, "file name too long")
    code, _, err = cli("lookup", tmp_path, "--altitude", "0", "--airspeed", "400")  # said "does not exist"
    assert code == USER_ERROR
    one_line(err, "is a directory")
    assert cli("check", sched, "--limit", "-1")[0] == USAGE_ERROR


def test_init_writes_a_valid_config_for_a_jsbsim_aircraft(tmp_path):
    pytest.importorskip("jsbsim")
    out = tmp_path / "c172.toml"
    code, _, err = cli("init", "-o", out, "-m", "jsbsim:c172x")  # its unquoted 'fcs/flap-pos-deg' was not TOML
    assert code == 0, err
    from schedgen.config import parse_config

    cfg = parse_config(out.read_text(), base_dir=tmp_path)
    assert "fcs/flap-pos-deg" in cfg.model_parameters


def test_jsbsim_xml_entity_bomb_is_refused_not_expanded(tmp_path):
    """Nested entities (billion laughs) hung the import for minutes; an external one is refused too."""
    levels = "".join(f'<!ENTITY l{i} "{f"&l{i - 1};" * 10}">' for i in range(1, 10))
    (tmp_path / "bomb.xml").write_text(f'<?xml version="1.0"?><!DOCTYPE x [<!ENTITY l0 "lol">{levels}]>'
                                       '<fdm_config name="b"><metrics>&l9;</metrics></fdm_config>')
    (tmp_path / "ext.xml").write_text('<?xml version="1.0"?><!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/passwd">]>'
                                      '<fdm_config name="e"><metrics>&e;</metrics></fdm_config>')
    for name, shown in (("bomb", "refers to other entities"), ("ext", "external entity")):
        cfg = tmp_path / f"{name}.toml"
        cfg.write_text(f'[model]\nname = "jsbsim:{name}.xml"\n[grid]\naltitude = [0.0]\nairspeed = [100.0]\n')
        t0 = time.perf_counter()
        code, _, err = cli("trim", cfg, "-o", tmp_path / "o.h5", "-q")
        assert code == USER_ERROR and time.perf_counter() - t0 < 10
        one_line(err, f"{name}.xml", "<!ENTITY", shown)


def test_simulating_a_loop_designed_nowhere_names_the_loop(tmp_path):
    """Was 'lookup: loop 'pitch' has no designed node in 'in-memory'' after the whole run."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.replace('inputs = ["elevator"]', 'inputs = ["throttle"]'))  # nz by throttle: rank fails
    code, _, err = cli("run", cfg, "-o", tmp_path / "o.h5", "-q", "-j", "1")
    assert code == USER_ERROR
    one_line(err, "simulate: loop 'pitch' has no designed point", "rank condition", "--no-simulate",
             f"the schedule (without /simulation) was written to '{tmp_path / 'o.h5'}'")
    with h5py.File(tmp_path / "o.h5") as f:  # the whole design is kept (hostile6 checks it against a clean run)
        assert "design" in f and "simulation" not in f


def test_python_lookup_refuses_a_broadcast_that_would_exhaust_memory(sched):
    s = schedgen.open_schedule(sched)
    with pytest.raises(schedgen.errors.LookupError_, match="broadcast to 10,000,000,000 points"):
        s.lookup("pitch", altitude=np.zeros((100_000, 1)), airspeed=np.full((1, 100_000), 500.0))  # was MemoryError
    assert s.lookup("pitch", altitude=np.zeros(3), airspeed=500.0).K_I.shape == (3, 1, 1)


def test_redesign_with_the_same_config_keeps_the_margins(sched, tmp_path):
    """Re-running 'design' unchanged removed every /margins group (same gains, same design_id)."""
    s = tmp_path / "s.h5"
    shutil.copyfile(sched, s)
    with h5py.File(s) as f:
        pm = f["margins/lateral/input_pm_deg"][()]
    code, _, err = cli("design", s)
    assert code == 0 and "removed" not in err, err
    with h5py.File(s) as f:
        assert sorted(f["margins"]) == ["lateral", "pitch"]
        np.testing.assert_array_equal(f["margins/lateral/input_pm_deg"][()], pm)
        assert f["margins/pitch"].attrs["design_id"] == f["design/pitch"].attrs["design_id"]
