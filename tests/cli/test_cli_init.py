"""``schedgen init``: a commented starting config from the model itself that runs as written, for
the built-in models and a user model (the README's example, from another directory)."""

from __future__ import annotations

import shutil

import h5py
import pytest
from conftest import ROOT
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.models import load

runner = CliRunner()


@pytest.mark.parametrize("model", ["f16", "aerosonde", "user", "schedgen.models.aerosonde:build"])
def test_init_then_run(tmp_path, model):
    """The last case is a 6-DoF model given by reference (not by built-in name): its loop is chosen
    from the linearization, as for any user model."""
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
    out = tmp_path / "my.h5"
    r = runner.invoke(app, ["run", str(cfg), "-o", str(out), "--quiet", "--workers", "1"])
    assert r.exit_code == 0, r.output
    with h5py.File(out) as f:
        feasible = f["trim/feasible"][()]
        assert feasible.mean() >= 0.6, feasible  # the grid is where the model trims
        loops = list(f["design"])
        assert loops
        for loop in loops:
            assert f[f"design/{loop}/designed"][()].sum() >= 0.6 * feasible.sum(), loop


def test_init_refuses_to_overwrite(tmp_path):
    cfg = tmp_path / "my.toml"
    cfg.write_text("keep me")
    r = runner.invoke(app, ["init", "-o", str(cfg)])
    assert r.exit_code == 1 and "exists" in r.output and cfg.read_text() == "keep me"
    r = runner.invoke(app, ["init", "-m", "nope", "-o", str(tmp_path / "x.toml")])
    assert r.exit_code == 1 and "unknown model 'nope'" in r.output and r.output.count("\n") == 1
    assert not (tmp_path / "x.toml").exists()


def test_shipped_user_model_config_runs(tmp_path):
    r = runner.invoke(app, ["run", str(ROOT / "configs" / "example_user_model.toml"), "-o", str(tmp_path / "u.h5"), "-q"])
    assert r.exit_code == 0, r.output
    assert "designed" in r.output
