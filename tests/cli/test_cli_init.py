"""``schedgen init``: a commented starting config from the model itself that runs as written, for
the built-in models and a user model (the README's example, from another directory)."""

from __future__ import annotations

import importlib.util
import re
import shutil

import h5py
import numpy as np
import pytest
from conftest import ROOT
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.config import load_config
from schedgen.models import load

runner = CliRunner()


JSBSIM = pytest.param("jsbsim:737", marks=pytest.mark.skipif(importlib.util.find_spec("jsbsim") is None, reason="needs jsbsim"))


@pytest.mark.parametrize("model", ["f16", "aerosonde", "user", "schedgen.models.aerosonde:build", JSBSIM])
def test_init_then_run(tmp_path, model, monkeypatch):
    """``schedgen.models.aerosonde:build`` is a 6-DoF model given by reference (not by built-in
    name): its loop is chosen from the linearization, as for any user model. The 737's parameters
    are JSBSim property names (``propulsion/tank/contents-lbs``), which TOML must quote."""
    if model == "user":
        (tmp_path / "models").mkdir()
        shutil.copy(ROOT / "configs" / "example_user_model.py", tmp_path / "models" / "light.py")
        ref = str(tmp_path / "models" / "light.py") + ":build"
        m = load(ref)
    else:
        ref, m = model, load(model)
    (tmp_path / "cfg").mkdir()
    cfg = tmp_path / "cfg" / "my.toml"
    r = runner.invoke(app, ["init", "--model", ref, "-o", str(cfg)])
    assert r.exit_code == 0, r.output
    text = cfg.read_text()
    # built from the model: every state, input (with limits) and output is listed with its unit
    for name in [*m.states, *m.inputs, *m.outputs]:
        assert f"#   {name} [{m.units[name]}]" in text, name
    for name, (lo, hi) in m.input_limits.items():
        assert f"{lo:.6g} to {hi:.6g}" in text
    if model == "user":
        assert 'name = "../models/light.py:build"' in text  # relative to the config file
    # the written parameters are the model's own, every one by its name
    config = load_config(cfg)
    written = config.model_parameters
    assert written.keys() == m.parameters.keys()
    assert all(written[k] == pytest.approx(v, rel=1e-6) for k, v in m.parameters.items())  # 6 digits written
    assert all(sc.duration >= 5.0 for sc in config.simulate)  # long enough for a reference rise time or two
    # run as written, its flights 1 s long: that they fly is tested here, not their metrics (the
    # 5-8 s flights at every node were most of the test's time)
    run_cfg = tmp_path / "cfg" / "run.toml"
    run_cfg.write_text(re.sub(r"^duration = \S+", "duration = 1.0", text, flags=re.M))
    out = tmp_path / "my.h5"
    monkeypatch.setenv("SCHEDGEN_NO_JIT", "1")  # 100 samples: CasADi's VM beats a 1.5 s JIT compile
    r = runner.invoke(app, ["run", str(run_cfg), "-o", str(out), "--quiet", "--workers", "1"])
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        feasible = f["trim/feasible"][()]
        assert feasible.mean() >= 0.6, feasible  # the grid is where the model trims
        loops = list(f["design"])
        assert loops
        for loop in loops:
            assert f[f"design/{loop}/designed"][()].sum() >= 0.6 * feasible.sum(), loop
        if model in AUTO_LOOPS:
            assert sorted(f["simulation"]) == sorted(f"{y}_step" for *_, ys in AUTO_LOOPS[model].values() for y in ys)
    if model in AUTO_LOOPS:
        _check_auto_loops(load_config(cfg), m, AUTO_LOOPS[model])


#: The loops a flight-control engineer would start from (name: states, inputs, outputs): the
#: longitudinal short period with the elevator on q, the lateral-directional modes with aileron on
#: the stability-axis roll rate and rudder on sideslip, designed apart (decoupled at wings level).
AUTO_LOOPS = {
    "schedgen.models.aerosonde:build": {"pitch": (("w", "q"), ("elevator",), ("q",)),
                                        "lateral": (("v", "p", "r"), ("aileron", "rudder"), ("p_stab", "beta"))},
    "jsbsim:737": {"pitch": (("alpha", "q"), ("elevator",), ("q",)),
                   "lateral": (("beta", "p", "r"), ("aileron", "rudder"), ("p_stab", "beta"))},
}


def _check_auto_loops(config, model, expected):
    """Loop structure as expected; Bryson's weights from the model's own limits and units: R = 1 /
    (half the input range)^2, Q = 1 / (5 deg)^2 on angles, 1 / (20 deg/s)^2 on rates (rad here)."""
    import math

    got = {d.name: (tuple(d.states), tuple(d.inputs), tuple(d.outputs)) for d in config.design}
    assert got == expected
    for d in config.design:
        half = [0.5 * (model.input_limits[u][1] - model.input_limits[u][0]) for u in d.inputs]
        assert np.diag(d.R) == pytest.approx([1.0 / h**2 for h in half], rel=1e-5)  # 6 digits written
        rad = {"rad": math.radians(5.0), "m/s": None, "rad/s": math.radians(20.0)}
        q = [1.0 / rad[model.units[x]] ** 2 if rad[model.units[x]] else 1.0 for x in d.states]
        assert np.diag(d.Q_x) == pytest.approx(q, rel=1e-5)
        assert d.tune is not None and d.tune.tracking_error == 0.15


def test_init_refuses_to_overwrite(tmp_path):
    cfg = tmp_path / "my.toml"
    cfg.write_text("keep me")
    r = runner.invoke(app, ["init", "-o", str(cfg)])
    assert r.exit_code == 1 and "exists" in r.output and cfg.read_text() == "keep me"
    r = runner.invoke(app, ["init", "-m", "nope", "-o", str(tmp_path / "x.toml")])
    assert r.exit_code == 1 and "unknown model 'nope'" in r.output and r.output.count("\n") == 1
    assert not (tmp_path / "x.toml").exists()


def test_shipped_user_model_config_runs(tmp_path):
    r = runner.invoke(app, ["run", str(ROOT / "configs" / "example_user_model.toml"), "-o", str(tmp_path / "u.h5")])
    assert r.exit_code == 0, r.output
    assert "designed" in r.output


@pytest.mark.skipif(importlib.util.find_spec("jsbsim") is None, reason="needs jsbsim")
def test_init_jsbsim_aircraft_file_is_named_relative_to_the_config(tmp_path, monkeypatch):
    """``--model jsbsim:PATH.xml`` given relative to the working directory is written relative to
    the config (where ``[model] name`` is resolved), as a user model file is."""
    import jsbsim

    (tmp_path / "ac").mkdir()
    (tmp_path / "cfg").mkdir()
    shutil.copy(f"{jsbsim.get_default_root_dir()}/aircraft/c172x/c172x.xml", tmp_path / "ac" / "c172x.xml")
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["init", "--model", "jsbsim:ac/c172x.xml", "-o", "cfg/my.toml"])
    assert r.exit_code == 0, r.output
    assert 'name = "jsbsim:../ac/c172x.xml"' in (tmp_path / "cfg" / "my.toml").read_text()
    assert load_config(tmp_path / "cfg" / "my.toml").model().name.endswith("c172x.xml")


def test_starting_flight_names_are_valid_and_distinct():
    """Output names a model may have (a dot, a leading digit, non-ASCII) give valid, distinct
    scenario names; amplitudes in the output's unit (5 deg/s, 2 deg)."""
    import re

    from schedgen.cli.init import _step_scenario

    taken: set[str] = set()
    texts = [_step_scenario(y, u, taken) for y, u in (("p.stab", "rad/s"), ("p_stab", "rad/s"), ("1q", "deg/s"), ("β", "deg"))]
    names = [re.search(r'^name = "(.*)"$', t, re.M).group(1) for t in texts]
    assert len(set(names)) == 4 and all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]{0,63}", n) for n in names), names
    amps = [float(re.search(r"amplitude = ([^,]+),", t).group(1)) for t in texts]
    assert amps == pytest.approx([np.radians(5.0), np.radians(5.0), 5.0, 2.0], rel=1e-5)
    assert _step_scenario("thrust", "lbf", taken) == ""  # neither angle nor rate: no step written
