"""User aircraft the bundled examples do not cover (fixtures in tests/models/data/).

* ``bizjet.py``: a 6-DoF business jet in SI units whose airspeed and altitude states are called
  ``V_true`` and ``height`` (no name schedgen knows), with a ``cg`` parameter as a grid axis;
* ``longbody.py``: a longitudinal transport in body axes (``u, w, q, theta, zd``) whose trim
  formulation has no turn.

Oracles: the trim formulation itself (which state it sets to the grid airspeed), and the
model's own equations (a turn it cannot represent).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import cli, one_line

DATA = Path(__file__).parent / "data"

BIZJET = """
[model]
name = "bizjet.py:build"
[grid]
altitude = [0.0, 6000.0]
airspeed = [150.0, 200.0]
cg = [0.2, 0.3]
[[design]]
name = "pitch"
states = ["aoa", "Q"]
inputs = ["elev"]
outputs = ["nz"]
reference_model = { type = "first_order", time_constants = [0.5] }
[design.weights]
integral = [10.0]
state = [10.0, 10.0]
input = [100.0]
"""

SIM = """
[[simulate]]
name = "nz"
where = "nodes"
duration = 1.0
rate = 50.0
[simulate.commands]
nz = { type = "step", amplitude = 0.1, start = 0.2 }
"""


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("user_aircraft")
    for f in ("bizjet.py", "longbody.py"):
        shutil.copy(DATA / f, d / f)
    return d


def test_condition_the_trim_formulation_ignores_is_refused(work):
    """longbody's build(z, c) never reads the turn rate: a turn would silently trim level flight."""
    text = ('[model]\nname = "longbody.py:build"\n[grid]\naltitude = [0.0]\nairspeed = [150.0, 200.0]\n'
            "[condition]\nturn_rate = 0.1\n")
    (work / "turn.toml").write_text(text)
    code, _, err = cli("trim", work / "turn.toml", "-o", work / "turn.h5")
    assert code == 1
    one_line(err, "condition.turn_rate", "0.1 rad/s", "does not use it", "c[3]")
    assert not (work / "turn.h5").exists()
    # what it does read (a climb) is accepted, and trims the climb asked for
    (work / "climb.toml").write_text(text.replace("turn_rate = 0.1", "flight_path_angle = 2.0"))
    code, _, err = cli("trim", work / "climb.toml", "-o", work / "climb.h5")
    assert code == 0, err
    with h5py.File(work / "climb.h5") as f:
        x = f["trim/x"][()]  # u, w, q, theta, zd: theta - atan2(w, u) is the flight path angle
    np.testing.assert_allclose(x[..., 3] - np.arctan2(x[..., 1], x[..., 0]), np.radians(2.0), atol=1e-12)


def test_airspeed_state_found_from_the_trim_not_its_name(work):
    """The jet's 'V_true' and 'height' are the grid axes (its trim sets them to c[1], c[0]): init
    keeps them out of its starting loops; a loop may regulate them (a speed hold)."""
    code, _, err = cli("init", "-m", f"{work / 'bizjet.py'}:build", "-o", work / "init.toml")
    assert code == 0, err
    init = (work / "init.toml").read_text()
    loops = init[init.index("[[design]]"):init.index("[margins]")]
    assert '"V_true"' not in loops and '"height"' not in loops  # the starting loop used to regulate V_true
    assert '"thr"' not in loops  # a throttle by its common short name (was a control of the starting loop)
    bad = BIZJET.replace('outputs = ["nz"]', 'outputs = ["V_true"]').replace('"aoa", "Q"]', '"V_true", "aoa", "Q"]')
    bad = bad.replace("state = [10.0, 10.0]", "state = [1.0, 10.0, 10.0]")
    (work / "bad.toml").write_text(bad)
    code, _, err = cli("run", work / "bad.toml", "-o", work / "bad.h5", "-q", "--no-simulate")  # a speed hold
    assert code == 0, err
    # simulate finds the scheduling variables without a 'scheduling =' table
    (work / "jet.toml").write_text(BIZJET + SIM)
    code, out, err = cli("run", work / "jet.toml", "-o", work / "jet.h5", "-q")
    assert code == 0, err + out
    with h5py.File(work / "jet.h5") as f:
        assert f["simulation/nz/completed"][()].all()


def test_throttle_by_its_short_name_is_a_thrust_limit(work):
    """A climb beyond the jet's thrust: the reason names the thrust, as for an input 'throttle'."""
    (work / "climb_jet.toml").write_text('[model]\nname = "bizjet.py:build"\n[grid]\naltitude = [12000.0]\n'
                                         'airspeed = [240.0]\n[condition]\nflight_path_angle = 4.0\n')
    code, _, err = cli("trim", work / "climb_jet.toml", "-o", work / "climb_jet.h5")
    assert code == 0, err
    with h5py.File(work / "climb_jet.h5") as f:
        reason = f["trim/reason"][()].ravel()[0].decode()
    assert reason.startswith("thr 1.") and reason.endswith("above limits [0, 1]: insufficient thrust"), reason


def test_no_trim_names_the_trim_bound_that_blocks_it(work):
    """At 15 km and 80 m/s the jet needs alpha beyond its formulation's 0.4 rad: say so (it said
    'no solution within the limits', naming none)."""
    (work / "slow.toml").write_text('[model]\nname = "bizjet.py:build"\n[grid]\naltitude = [15000.0]\n'
                                    'airspeed = [80.0]\n')
    code, _, err = cli("trim", work / "slow.toml", "-o", work / "slow.h5")
    assert code == 0, err
    with h5py.File(work / "slow.h5") as f:
        reason = f["trim/reason"][()].ravel()[0].decode()
    assert reason.startswith("no trim: residual ") and "with alpha 22.9 deg at the trim formulation's bound" in reason, reason


def test_a_factory_parameter_without_default_comes_from_the_grid(work):
    """``def build(mass)`` with mass a grid axis (README: any parameter may be an axis): the config
    parse built the model without the axes first and failed with 'missing ... mass'."""
    src = (DATA / "longbody.py").read_text()
    (work / "nodefault.py").write_text(src.replace("def build(mass: float = 60000.0)", "def build(mass: float)"))
    text = ('[model]\nname = "nodefault.py:build"\n[grid]\naltitude = [0.0]\nairspeed = [150.0]\n'
            "mass = [50000.0, 70000.0]\n")
    (work / "nodefault.toml").write_text(text)
    code, _, err = cli("trim", work / "nodefault.toml", "-o", work / "nodefault.h5")
    assert code == 0, err
    with h5py.File(work / "nodefault.h5") as f:
        assert f["trim/feasible"][()].all()
        np.testing.assert_array_equal(f["mass"][()], [50000.0, 70000.0])
    # without the axis the factory's own error stands
    (work / "nodefault2.toml").write_text(text.replace("mass = [50000.0, 70000.0]\n", ""))
    code, _, err = cli("trim", work / "nodefault2.toml", "-o", work / "nodefault2.h5")
    assert code == 1
    one_line(err, "missing 1 required positional argument: 'mass'")


def test_jet_lookup_between_nodes_is_trilinear_and_check_runs(work):
    """The jet's altitude x airspeed x cg schedule: a lookup inside the cell is the trilinear
    interpolation of the stored node gains (numpy here), and check re-trims the cell centre."""
    import json

    (work / "jet3.toml").write_text(BIZJET)
    code, _, err = cli("run", work / "jet3.toml", "-o", work / "jet3.h5", "-q")
    assert code == 0, err
    q = {"altitude": 1500.0, "airspeed": 190.0, "cg": 0.23}
    code, out, err = cli("lookup", work / "jet3.h5", "--loop", "pitch", "--altitude", q["altitude"],
                         "--airspeed", q["airspeed"], "--at", f"cg={q['cg']}", "--json")
    assert code == 0, err
    got = np.array(json.loads(out)["loops"][0]["K_Px"]["values"])
    with h5py.File(work / "jet3.h5") as f:
        K = f["design/pitch/K_Px"][()]  # (2, 2, 2, 1, 2)
        t = [(q[a] - f[a][0]) / (f[a][1] - f[a][0]) for a in ("altitude", "airspeed", "cg")]
    want = sum((t[0] if i else 1 - t[0]) * (t[1] if j else 1 - t[1]) * (t[2] if k else 1 - t[2]) * K[i, j, k]
               for i in (0, 1) for j in (0, 1) for k in (0, 1))
    np.testing.assert_allclose(got, want, rtol=1e-12)  # same weights, summed in another order
    code, out, err = cli("check", work / "jet3.h5")
    assert code in (0, 3), err
    assert "loop 'pitch': 1 cells checked" in out and "0 centres cannot be trimmed" in out, out


def test_body_axis_model_schedules_on_the_outputs_its_trim_sets(work):
    """longbody has no airspeed/altitude state: its outputs Vinf = |(u, w)| and hgt = -zd read the
    grid axes at every trim, so simulate needs no 'scheduling' table (and a loop on Vinf, a speed
    hold, is designed)."""
    text = ('[model]\nname = "longbody.py:build"\n[grid]\naltitude = [0.0, 3000.0]\nairspeed = [150.0, 200.0]\n'
            '[[design]]\nname = "pitch"\nstates = ["w", "q"]\ninputs = ["de"]\noutputs = ["nz"]\n'
            'reference_model = { type = "first_order", time_constants = [0.5] }\n'
            '[design.weights]\nintegral = [10.0]\nstate = [0.001, 10.0]\ninput = [100.0]\n')
    (work / "body.toml").write_text(text + SIM)
    code, out, err = cli("run", work / "body.toml", "-o", work / "body.h5", "-q")
    assert code == 0, err + out
    with h5py.File(work / "body.h5") as f:
        assert f["simulation/nz/completed"][()].all()
    (work / "body_bad.toml").write_text(text.replace('outputs = ["nz"]', 'outputs = ["Vinf"]'))
    code, _, err = cli("run", work / "body_bad.toml", "-o", work / "body_bad.h5", "-q", "--no-simulate")  # a speed hold on an output
    assert code == 0, err


def test_a_models_warnings_while_loading_are_passed_on_whole(work):
    """What a model prints while it loads is counted in one warning; a Python warning it issues
    (the JSBSim import's note on an engine that cannot make its rated power) is its own message,
    whole and once, not a truncated 'printed' line."""
    import warnings

    from schedgen.models import load

    long = "the model's own note " + "x" * 200
    (work / "noisy.py").write_text(
        "import importlib.util, warnings\n\n\ndef build():\n    print('hello')\n"
        f"    for _ in range(3):\n        warnings.warn({long!r})\n"
        f"    spec = importlib.util.spec_from_file_location('noisy_bizjet', {str(work / 'bizjet.py')!r})\n"
        "    mod = importlib.util.module_from_spec(spec)\n    spec.loader.exec_module(mod)\n    return mod.build()\n"
    )
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        load(f"{work / 'noisy.py'}:build")
    texts = [str(w.message) for w in got]
    assert texts.count(long) == 1, texts
    assert [t for t in texts if t != long] == ["model '%s' printed 1 line(s) while loading, suppressed (first: hello)" % f"{work / 'noisy.py'}:build"]
