"""JSBSim aircraft the other tests do not fly end to end, against JSBSim 1.3.3 itself.

Piston trims near full throttle: JSBSim's throttle impedance ``(1 - throttle)^2`` is symmetric
about full throttle, and the trim's search (which reaches beyond the input limits to report a
trim there) converged to the mirror image of a trim inside the limits and called it
"throttle 1.08 above limits: insufficient thrust" (J-3 Cub at 146.7 ft/s, 13 of the pa28's 40
``schedgen init`` points). The oracle is JSBSim: its ``do_trim`` trims the J-3 Cub there below
full throttle, schedgen's trim agrees with it (throttle to 1e-3: the two trims differ in
definition, JSBSim's beta = 0 with bank free against schedgen's wings level, observed 4.5e-4;
the mirror image was 0.16 off), and JSBSim's accelerations at schedgen's trim are below JSBSim's
own trim tolerance (2e-3 ft/s^2, 1e-3 rad/s^2: one JSBSim frame carries its lagged alpha rate,
6e-5 rad/s, with which the model reproduces JSBSim's accelerations to 1e-7).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from jsbsim_oracle import Oracle

from schedgen.config import Condition, TrimOptions
from schedgen.envelope.trim import trim_grid
from schedgen.models.jsbsim.model import build_with_diagnostics


def _trim(model, h: float, v: float):
    return trim_grid(model, np.array([h]), np.array([v]), Condition(0.0, 0.0, 0.0), TrimOptions())


def test_piston_trim_near_full_throttle_is_found_inside_the_limits(tmp_path):
    model, _diag, _mass = build_with_diagnostics("J3Cub")
    oracle = Oracle("J3Cub", tmp_path, dict(model.parameters))
    h, v = 1000.0, 146.6667
    theirs = oracle.trim(h, v)
    assert theirs is not None and 0.9 < theirs["throttle"] < 1.0  # JSBSim: a trim below full throttle
    res = _trim(model, h, v)
    assert res.feasible[0], res.reason[0]
    x, u = res.x[0], res.u[0]
    assert u[0] <= 1.0
    assert u[0] == pytest.approx(theirs["throttle"], abs=1e-3)
    assert u[1] == pytest.approx(theirs["elevator"], abs=1e-3)  # deg
    assert x[1] == pytest.approx(theirs["alpha"], abs=1e-6)  # rad
    j = oracle.evaluate(x, u)
    assert j["rpm"] == pytest.approx(x[12], rel=1e-6)  # JSBSim's propeller settles at the trim's speed
    assert np.abs(j["uvw_dot"]).max() < 2e-3 and np.abs(j["pqr_dot"]).max() < 1e-3, (j["uvw_dot"], j["pqr_dot"])


def test_governed_piston_trims_where_init_put_its_grid():
    """The pa28 (governed propeller at full advance, 2700 rpm): JSBSim's engine does not run at
    full advance in the oracle, so the check is the trim's own residual, evaluated at the built
    input (not at Newton's free variable), and the throttle inside the limits."""
    model, _diag, _mass = build_with_diagnostics("pa28")
    res = _trim(model, 2500.0, 174.286)
    assert res.feasible[0], res.reason[0]
    x, u = res.x[0], res.u[0]
    assert model.input_limits["throttle"][0] <= u[0] <= 1.0
    assert np.abs(model.evaluate(x, u)[[0, 1, 2, 6, 7, 8, 12, 13]]).max() < 1e-8


@pytest.mark.parametrize(("name", "h", "v"), [("A320", 20000.0, 700.0), ("T37", 15000.0, 400.0)])
def test_jet_trims_agree_with_jsbsim_do_trim(name, h, v, tmp_path):
    """Twin jets that the validation tests do not trim: schedgen's trim (wings level, beta free)
    is JSBSim's (beta = 0, bank free) for a symmetric aircraft, up to the first-order effect of
    the residual ``do_trim`` stops at, |J^-1 r| (observed: alpha 2e-6 rad, throttle 4e-5, elevator
    2.4e-4 deg at the A320's point); bound 2 |J^-1 r| + 1e-9, as test_jsbsim_validation's."""
    from test_jsbsim_validation import _jsbsim_style_residual

    model, _diag, _mass = build_with_diagnostics(name)
    t = Oracle(name, tmp_path, dict(model.parameters)).trim(h, v)
    assert t is not None, f"JSBSim's do_trim failed at {h} ft, {v} ft/s"
    zj = np.array([t["alpha"], t["phi"], t["throttle"], t["elevator"], t["aileron"], t["rudder"]])
    r, jac = (np.asarray(a) for a in _jsbsim_style_residual(model)(zj, np.array([h, v])))
    bound = 2.0 * np.abs(np.linalg.solve(jac, r.ravel())) + 1e-9 * (1 + np.abs(zj))
    res = _trim(model, h, v)
    assert res.feasible[0] and res.residual[0] < 1e-8, res.reason[0]
    ours = np.array([res.x[0, 1], res.x[0, 3], *res.u[0]])
    assert np.all(np.abs(ours - zj) <= bound), (ours, zj, bound)
    assert abs(res.x[0, 2]) < 1e-9 and abs(res.x[0, 4] - t["theta"]) <= bound[0]  # beta 0, theta = alpha


A320_CONFIG = """
[model]
name = "jsbsim:A320"
[grid]
altitude = [15000.0, 20000.0, 25000.0]
airspeed = [600.0, 700.0, 800.0]
[[design]]
name = "pitch"
states = ["alpha", "q"]
inputs = ["elevator"]
outputs = ["nz"]
reference_model = { type = "first_order", time_constants = [1.0] }
[design.weights]
integral = [10.0]
state = [100.0, 100.0]
input = [1.0]
[[simulate]]
name = "nz_step"
where = [{ altitude = 20000.0, airspeed = 700.0 }]
duration = 2.0
rate = 120.0
histories = [0]
[simulate.commands]
nz = { type = "step", amplitude = 0.05, start = 0.0 }
"""


def test_a320_exported_fcs_flies_like_schedgen_simulate(tmp_path):
    """A twin jet (two engines, two tanks, reversers held, ft/s) flown by its exported pitch loop
    in JSBSim against ``schedgen simulate`` at 120 Hz. Tolerances as test_jsbsim_export's c172x
    (module docstring there): 2 % of the step in nz and of the elevator's excursion: the two
    discretizations of one law (observed: nz 0.41 % of the step, elevator 0.50 %)."""
    import math
    import shutil
    import xml.etree.ElementTree as ET
    from pathlib import Path

    import jsbsim
    from conftest import cli
    from jsbsim_oracle import G0, R_FLAT

    from schedgen.export.jsbsim import fcs_xml
    from schedgen.models.jsbsim.model import find_aircraft
    from schedgen.schedule.file import read_simulation

    cfg, h5 = tmp_path / "a320.toml", tmp_path / "a320.h5"
    cfg.write_text(A320_CONFIG)
    assert cli("run", str(cfg), "-o", str(h5), "--quiet")[0] == 0
    with pytest.MonkeyPatch.context() as mp:  # one point: CasADi's VM beats a JIT compile
        mp.setenv("SCHEDGEN_NO_JIT", "1")
        assert cli("simulate", str(h5), "--quiet")[0] == 0
    hist = read_simulation(h5)["nz_step"]["history"]
    X, U, UC = hist["x"][0], hist["u"][0], hist["u_command"][0]
    model, _diag, _mass = build_with_diagnostics("A320")
    seen = U.copy()
    seen[:, 1] = UC[:, 0]
    ours_nz = np.array([model.evaluate_outputs(x, u)[model.outputs.index("nz")] for x, u in zip(X, seen)])

    src = find_aircraft("A320")
    tree = ET.parse(src)
    root = tree.getroot()
    for tag in ("flight_control", "autopilot", "system", "output"):
        for el in root.findall(tag):
            root.remove(el)
    root.insert(list(root).index(root.find("aerodynamics")), ET.fromstring(fcs_xml(h5, ["pitch"]).split("?>", 1)[1]))
    out = tmp_path / "aircraft" / "A320"
    out.mkdir(parents=True)
    tree.write(out / "A320.xml")
    if (src.parent / "Engines").is_dir():
        shutil.copytree(src.parent / "Engines", out / "Engines")
    gm = G0 * R_FLAT * R_FLAT
    (tmp_path / "planet.xml").write_text(
        f'<?xml version="1.0"?><planet name="flat"><semimajor_axis unit="FT">{R_FLAT!r}</semimajor_axis>'
        f'<semiminor_axis unit="FT">{R_FLAT!r}</semiminor_axis><rotation_rate unit="RAD/SEC">0.0</rotation_rate>'
        f'<GM unit="FT3/SEC2">{gm!r}</GM><J2>0.0</J2></planet>'
    )
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.set_dt(1.0 / 120.0)
    assert fdm.load_planet(str(tmp_path / "planet.xml"), False)
    pkg = Path(jsbsim.get_default_root_dir())
    assert fdm.load_model_with_paths("A320", str(tmp_path / "aircraft"), str(pkg / "engine"), str(pkg / "systems"))
    fdm.disable_output()
    fdm["simulation/gravity-model"] = 0
    x0 = X[0]
    fdm["ic/h-sl-ft"] = x0[11]
    fdm["ic/u-fps"], fdm["ic/v-fps"] = x0[0] * math.cos(x0[1]) * math.cos(x0[2]), x0[0] * math.sin(x0[2])
    fdm["ic/w-fps"] = x0[0] * math.sin(x0[1]) * math.cos(x0[2])
    fdm["ic/phi-rad"], fdm["ic/theta-rad"], fdm["ic/psi-rad"] = x0[3], x0[4], 0.0
    fdm["schedgen/hold"] = -1.0
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    fdm.suspend_integration()
    fdm.run()
    fdm.get_propulsion().get_steady_state()
    fdm.run()
    fdm.resume_integration()
    fdm.run_ic()  # again with the engines running (see test_jsbsim_export)
    assert abs(fdm["accelerations/udot-ft_sec2"]) < 1e-4 and abs(fdm["accelerations/qdot-rad_sec2"]) < 1e-6  # in trim
    # the exported trim throttle on both engines (to 1e-8: JSBSim's altitude on the 1e12 ft planet
    # is resolved to ~4e-5 ft, and the table's throttle changes by 1.3e-5 per ft)
    assert fdm["fcs/throttle-pos-norm[1]"] == pytest.approx(U[0, 0], abs=1e-8)
    fdm["schedgen/hold"] = 0.0
    fdm["schedgen/pitch/command-0"] = 0.05
    nz, el = [fdm["accelerations/Nz"]], [math.degrees(fdm["fcs/elevator-pos-rad"])]
    while fdm.get_sim_time() < 2.0 - 1e-9:
        fdm.run()
        nz.append(fdm["accelerations/Nz"])
        el.append(math.degrees(fdm["fcs/elevator-pos-rad"]))
    nz, el = np.array(nz), np.array(el)
    assert len(nz) == len(ours_nz)
    assert 0.3 * 0.05 < ours_nz[-1] - ours_nz[0] < 0.05  # the command is followed
    print(f"\nA320 export vs simulate: nz {np.abs(nz - ours_nz).max() / 0.05:.2%} of the step, elevator "
          f"{np.abs(el - UC[:, 0]).max() / np.ptp(UC[:, 0]):.2%} of its excursion")
    assert np.abs(nz - ours_nz).max() < 0.02 * 0.05
    assert np.abs(el - UC[:, 0]).max() < 0.02 * max(np.ptp(UC[:, 0]), 0.05)


def test_init_help_names_jsbsim_aircraft():
    """``schedgen init --help`` listed only built-ins and FILE.py:factory for --model."""
    from conftest import cli

    code, out, _ = cli("init", "--help")
    assert code == 0 and "jsbsim:AIRCRAFT" in " ".join(out.split())
