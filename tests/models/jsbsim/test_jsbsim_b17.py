"""Why JSBSim's B-17 trims nowhere, against JSBSim 1.3.3 itself.

The B-17's ``R-1820-97.xml`` (turbo-supercharged in the real aircraft) gives ``<maxmp>`` 48 inHg but
no supercharger (``<numboostspeeds>``). JSBSim's ``FGPiston`` sizes the fuel consumption (ISFC)
for 48 inHg and then limits the manifold pressure to 29.9 inHg, so the engine makes about half
of its 1200 hp (JSBSim: 626 hp at sea level, 200 ft/s, 1700 propeller rpm; 411 hp at 10,000 ft)
and no level flight trims: that is JSBSim's data, which the import reproduces (power to 1e-6
relative: both evaluate the same formula, observed 6e-15). A copy of the engine file at 29.9
inHg makes 1170 hp there and trims; JSBSim's ``do_trim`` agrees with schedgen's trim there.

JSBSim's trim is run with the governor held at schedgen's blade angle
(``constant-speed-mode`` 0): with the governor on, JSBSim 1.3.3's ``GetSteadyState`` (0.5 s
steps of a 1 deg/s-per-rpm governor) leaves the blade on a stop (12 deg at 1774 rpm, governed
1700) and ``do_trim`` fails ("udot doesn't appear to be trimmable") even where the aircraft trims.
Tolerances as test_jsbsim_aircraft_e2e's J-3 Cub (the two trims differ in definition, JSBSim's
beta = 0 with bank free against wings level, and JSBSim stops at ~1e-3 ft/s^2): throttle and
elevator (deg) 1e-3, alpha 1e-6 rad (observed 2e-6, 5e-6 deg, 3e-8 rad); JSBSim's accelerations
at schedgen's trim below its own trim tolerance, 2e-3 ft/s^2 and 1e-3 rad/s^2 (observed 6e-7,
2e-5); JSBSim's propeller settles at the trim's governed 1700 rpm to 1e-6 relative.
"""

from __future__ import annotations

import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

jsbsim = pytest.importorskip("jsbsim")

from jsbsim_oracle import Oracle

from schedgen.config import Condition, TrimOptions
from schedgen.envelope.trim import trim_grid
from schedgen.models.jsbsim.model import EnginePowerWarning, build_with_diagnostics

_POWER = ("propulsion/engine/power-hp", "propulsion/engine/map-inhg")


def _rated_copy(tmp_path: Path) -> Path:
    """The B-17 with only its engine file changed (``<maxmp>`` 29.9): the propeller file is the
    package's (each engine and thruster file is looked up on its own, as JSBSim does)."""
    pkg = Path(jsbsim.get_default_root_dir())
    ac = tmp_path / "B17"
    (ac / "Engines").mkdir(parents=True)
    shutil.copy(pkg / "aircraft" / "B17" / "B17.xml", ac / "B17.xml")
    text = (pkg / "engine" / "R-1820-97.xml").read_text()
    text, n = re.subn(r'(<maxmp unit="INHG">)\s*48\.0', r"\1 29.9", text)
    assert n == 1
    (ac / "Engines" / "R-1820-97.xml").write_text(text)
    return ac / "B17.xml"


def _manual_pitch(oracle: Oracle, blades: list[float]) -> None:
    for i, b in enumerate(blades):
        oracle.fdm[f"propulsion/engine[{i}]/constant-speed-mode"] = 0
        oracle.fdm[f"propulsion/engine[{i}]/blade-angle"] = b


def _power(model, diag, oracle: Oracle, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(schedgen, JSBSim) engine-0 power (hp) and manifold pressure (inHg) at JSBSim's steady
    propeller speed for the blade angles in ``x``."""
    _manual_pitch(oracle, [x[13 + 2 * i] for i in range(4)])
    j = oracle.evaluate(x, u)
    for i in range(4):
        x[12 + 2 * i] = j["get"](f"propulsion/engine[{i}]/propeller-rpm")
    ours = np.asarray(diag(x, u, j["adot"], j["bdot"], j["clsq"])[7]).ravel()
    return ours, np.array([j["get"](p) for p in _POWER])


def test_stock_b17_makes_the_power_jsbsim_gives_it_and_says_why(tmp_path):
    with pytest.warns(EnginePowerWarning, match=r"R-1820-97\.xml: <maxmp> 48 inHg .* 29\.9 inHg.*of its <maxhp> 1200 hp") as got:
        stock, diag, _mass = build_with_diagnostics("B17", properties=_POWER)
    assert len([w for w in got if w.category is EnginePowerWarning]) == 1  # once, not once per engine
    with warnings.catch_warnings():
        warnings.simplefilter("error", EnginePowerWarning)  # the rated copy has nothing to warn of
        rated, diag_r, _ = build_with_diagnostics(str(_rated_copy(tmp_path)), properties=_POWER)
    x = np.zeros(stock.nx)
    x[0], x[1], x[4], x[11] = 200.0, 0.1, 0.1, 0.0
    x[13::2] = 15.0
    u = np.array([1.0, 0.0, 0.0, 0.0])
    ours, theirs = _power(stock, diag, Oracle("B17", tmp_path / "stock", dict(stock.parameters)), x.copy(), u)
    np.testing.assert_allclose(ours, theirs, rtol=1e-6)
    ours_r, theirs_r = _power(rated, diag_r, Oracle(str(_rated_copy(tmp_path / "r")), tmp_path / "rated", dict(rated.parameters)), x.copy(), u)
    np.testing.assert_allclose(ours_r, theirs_r, rtol=1e-6)
    # the same manifold pressure, about half the power: JSBSim's ISFC sized for 48 inHg (observed
    # 594 against 1296 hp at a 15 deg blade, where the weaker engine also turns slower)
    assert theirs[1] == pytest.approx(theirs_r[1], rel=0.02) and 0.4 < theirs[0] / theirs_r[0] < 0.6, (theirs, theirs_r)
    res = trim_grid(stock, np.array([10000.0]), np.array([250.0]), Condition(0.0, 0.0, 0.0), TrimOptions())
    assert not res.feasible[0] and "insufficient thrust" in res.reason[0]


def test_b17_with_an_engine_at_29_9_inhg_trims_as_jsbsim(tmp_path):
    path = _rated_copy(tmp_path)
    model, _diag, _mass = build_with_diagnostics(str(path))
    h, v = 10000.0, 250.0
    res = trim_grid(model, np.array([h]), np.array([v]), Condition(0.0, 0.0, 0.0), TrimOptions())
    assert res.feasible[0], res.reason[0]
    x, u = res.x[0], res.u[0]
    blades = [x[13 + 2 * i] for i in range(4)]
    assert all(12.0 < b < 30.0 for b in blades) and np.allclose(x[12::2], 1700.0)  # governed, off its stops
    oracle = Oracle(str(path), tmp_path / "oracle", dict(model.parameters))
    _manual_pitch(oracle, blades)
    theirs = oracle.trim(h, v, 0.7)
    assert theirs is not None, "JSBSim's do_trim failed with the blades at schedgen's trim"
    assert u[0] == pytest.approx(theirs["throttle"], abs=1e-3)
    assert u[1] == pytest.approx(theirs["elevator"], abs=1e-3)
    assert x[1] == pytest.approx(theirs["alpha"], abs=1e-6)
    oracle2 = Oracle(str(path), tmp_path / "oracle2", dict(model.parameters))
    _manual_pitch(oracle2, blades)
    j = oracle2.evaluate(x, u)
    assert j["rpm"] == pytest.approx(1700.0, rel=1e-6)
    assert np.abs(j["uvw_dot"]).max() < 2e-3 and np.abs(j["pqr_dot"]).max() < 1e-3, (j["uvw_dot"], j["pqr_dot"])
