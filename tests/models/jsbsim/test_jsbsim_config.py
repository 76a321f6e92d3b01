"""The worked JSBSim example: ``schedgen run configs/c172x.toml`` trims, designs and meets margins."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from conftest import ROOT
from typer.testing import CliRunner

from schedgen.cli import app

pytest.importorskip("jsbsim")


def test_c172x_config_runs_end_to_end(tmp_path):
    out = tmp_path / "c172x.h5"
    result = CliRunner().invoke(app, ["run", str(ROOT / "configs" / "c172x.toml"), "-o", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    with h5py.File(out) as f:
        assert f["trim/feasible"][...].all()
        assert np.nanmax(f["trim/residual"][...]) < 1e-8
        for loop in ("pitch", "lateral"):
            assert f[f"margins/{loop}/meets_requirements"][...].all()
        assert [s.decode() if isinstance(s, bytes) else s for s in f["state"][...]][-1] == "rpm"


def test_bad_jsbsim_parameter_is_one_line(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text((ROOT / "configs" / "c172x.toml").read_text().replace('"fcs/flap-pos-deg" = 0.0', '"fcs/flap-pos-dg" = 0.0'))
    result = CliRunner().invoke(app, ["run", str(cfg), "-o", str(tmp_path / "x.h5")])
    assert result.exit_code != 0
    assert "fcs/flap-pos-dg" in result.output and "Traceback" not in result.output


def test_property_axes_carry_the_units_of_jsbsim_names():
    """JSBSim's naming convention (FGPropertyManager: the suffix is the unit) gives the units of
    held properties and of property grid axes (written with dots): flaps in deg, tanks in lb."""
    from schedgen.config import parse_config

    text = (ROOT / "configs" / "c172x.toml").read_text().replace('"fcs/flap-pos-deg" = 0.0', '"propulsion/tank[1]/contents-lbs" = 50.0')
    text = text.replace("[grid]\n", '[grid]\n"fcs.flap-pos-deg" = [0.0, 10.0]\n')
    cfg = parse_config(text)
    assert [(a.name, a.unit) for a in cfg.axes] == [("altitude", "ft"), ("airspeed", "ft/s"), ("fcs.flap-pos-deg", "deg")]
    units = cfg.model(**{"fcs.flap-pos-deg": 0.0}).units
    assert units["propulsion/tank[1]/contents-lbs"] == "lb" and units["mixture"] == "1"
