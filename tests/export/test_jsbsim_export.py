"""The schedule as a JSBSim FCS (schedgen.export.jsbsim), flown in JSBSim itself.

A c172x schedule (pitch nz loop and lateral p_stab/beta loop) is exported; JSBSim 1.3.3 flies the
aircraft with that system as its only FCS from schedgen's trim at a grid point, a step of the nz
command is applied, and the response is compared with an independent simulation of the imported
model under the documented law (scipy's adaptive RK45 at 1e-9, gains interpolated bilinearly
with scipy's RegularGridInterpolator from the HDF5 arrays).

Tolerance: 2 % of the step in nz and 2 % of the largest elevator excursion, over 3 s (observed:
0.3 %). The physics are the same (to 1e-8, see test_jsbsim_validation); the differences are
JSBSim's time discretization at 120 Hz: its states integrate with Adams-Bashforth, its FCS
integrators are trapezoidal, and the law reads accelerations/Nz and JSBSim's alpha-rate one frame
(8.3 ms) late, a phase lag of about 2 deg at the loop's 4 rad/s crossover.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import ROOT
from scipy.integrate import solve_ivp
from scipy.interpolate import RegularGridInterpolator
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.errors import DesignError
from schedgen.export.jsbsim import fcs_xml, write_fcs

jsbsim = pytest.importorskip("jsbsim")

from jsbsim_oracle import G0, R_FLAT

LOOPS = ["pitch", "lateral"]
STEP = 0.1  # g


@pytest.fixture(scope="module")
def schedule(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    text = (ROOT / "configs" / "c172x.toml").read_text()
    text = text.replace("altitude = { start = 1000.0, stop = 9000.0, num = 5 }", "altitude = [2000.0, 4000.0, 6000.0]")
    text = text.replace("airspeed = { start = 100.0, stop = 190.0, num = 7 }", "airspeed = [130.0, 150.0, 170.0]")
    cfg = d / "c.toml"
    cfg.write_text(text)
    out = d / "c172x.h5"
    res = CliRunner().invoke(app, ["run", str(cfg), "-o", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    return out


def _jsbsim_with(system_xml: str, workdir: Path):
    src = Path(jsbsim.get_default_root_dir()) / "aircraft" / "c172x" / "c172x.xml"
    tree = ET.parse(src)
    root = tree.getroot()
    for tag in ("flight_control", "autopilot", "system", "output"):
        for el in root.findall(tag):
            root.remove(el)
    root.insert(list(root).index(root.find("aerodynamics")), ET.fromstring(system_xml.split("?>", 1)[1]))
    out = workdir / "aircraft" / "c172x"
    out.mkdir(parents=True, exist_ok=True)
    tree.write(out / "c172x.xml")
    gm = G0 * R_FLAT * R_FLAT
    (workdir / "planet.xml").write_text(
        f'<?xml version="1.0"?><planet name="flat"><semimajor_axis unit="FT">{R_FLAT!r}</semimajor_axis>'
        f'<semiminor_axis unit="FT">{R_FLAT!r}</semiminor_axis><rotation_rate unit="RAD/SEC">0.0</rotation_rate>'
        f'<GM unit="FT3/SEC2">{gm!r}</GM><J2>0.0</J2></planet>'
    )
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    assert fdm.load_planet(str(workdir / "planet.xml"), False)
    pkg = Path(jsbsim.get_default_root_dir())
    assert fdm.load_model_with_paths("c172x", str(workdir / "aircraft"), str(pkg / "engine"), str(pkg / "systems"))
    fdm.disable_output()
    fdm["simulation/gravity-model"] = 0
    return fdm


class _Law:
    """The documented law, from the HDF5 arrays, gains interpolated bilinearly in (h, vt)."""

    def __init__(self, path: Path, loop: str) -> None:
        with h5py.File(path) as f:
            g = f["design"][loop]
            axes = (f["altitude"][()], f["airspeed"][()])
            self.f = {k: RegularGridInterpolator(axes, g[k][()]) for k in ("K_I", "K_Px", "K_Pxref", "x_trim", "u_trim", "y_trim")}
            self.A, self.B = g["A_ref"][0, 0], g["B_ref"][0, 0]
            self.C, self.D = g["C_ref"][0, 0], g["D_ref"][0, 0]
            dec = lambda v: [s.decode() if isinstance(s, bytes) else s for s in v]
            self.states, self.inputs, self.outputs = dec(g["loop_state"][()]), dec(g["loop_input"][()]), dec(g["loop_output"][()])

    def at(self, h: float, vt: float) -> dict[str, np.ndarray]:
        return {k: f([[h, vt]])[0] for k, f in self.f.items()}


def _simulate_ours(model, laws, x0, r_cmd, t_end):
    """Closed loop of the imported model with the documented law (continuous time)."""
    si = {n: i for i, n in enumerate(model.states)}
    oi = {n: i for i, n in enumerate(model.outputs)}
    ii = {n: i for i, n in enumerate(model.inputs)}
    u_base = None

    def split(z):
        x = z[: model.nx]
        k = model.nx
        parts = []
        for law in laws:
            ne, nr = len(law.outputs), law.A.shape[0]
            parts.append((z[k : k + ne], z[k + ne : k + ne + nr]))
            k += ne + nr
        return x, parts

    def inputs(x, parts):
        u = u_base.copy()
        for law, (e, xr) in zip(laws, parts, strict=True):
            g = law.at(x[si["h"]], x[si["vt"]])
            dx = np.array([x[si[s]] for s in law.states]) - g["x_trim"]
            um = g["u_trim"] - g["K_I"] @ e - g["K_Px"] @ dx - g["K_Pxref"] @ xr
            for n, v in zip(law.inputs, um, strict=True):
                u[ii[n]] = v
        return u

    def rhs(t, z):
        x, parts = split(z)
        u = inputs(x, parts)
        xdot = model.evaluate(x, u)
        y = model.evaluate_outputs(x, u)
        out = [xdot]
        for law, (e, xr), r in zip(laws, parts, r_cmd, strict=True):
            g = law.at(x[si["h"]], x[si["vt"]])
            yref = law.C @ xr + law.D @ r
            ep = np.array([y[oi[n]] if n in oi else x[si[n]] for n in law.outputs]) - g["y_trim"] - yref
            out += [ep, law.A @ xr + law.B @ r]
        return np.concatenate(out)

    u_base = x0[1]
    z0 = np.concatenate([x0[0], *[np.zeros(len(law.outputs) + law.A.shape[0]) for law in laws]])
    t = np.arange(0.0, t_end + 1e-9, 1.0 / 120.0)
    sol = solve_ivp(rhs, (0.0, t_end), z0, t_eval=t, rtol=1e-9, atol=1e-9, method="RK45")
    nz, el = [], []
    for z in sol.y.T:
        x, parts = split(z)
        u = inputs(x, parts)
        nz.append(model.evaluate_outputs(x, u)[oi["nz"]])
        el.append(u[ii["elevator"]])
    return sol.t, np.array(nz), np.array(el)


def test_exported_fcs_flies_like_schedgens_law(schedule, tmp_path):
    from schedgen.models.jsbsim import build

    model = build("c172x", mixture=1.0, **{"fcs/flap-pos-deg": 0.0})
    text = fcs_xml(schedule, LOOPS)
    fdm = _jsbsim_with(text, tmp_path)
    with h5py.File(schedule) as f:
        i, j = 1, 1  # the grid centre: 4000 ft, 150 ft/s
        x0, u0 = f["trim/x"][i, j], f["trim/u"][i, j]
    # JSBSim at schedgen's trim; its FCS outputs the trim inputs there
    fdm["ic/h-sl-ft"] = x0[11]
    fdm["ic/u-fps"] = x0[0] * math.cos(x0[1]) * math.cos(x0[2])
    fdm["ic/v-fps"] = x0[0] * math.sin(x0[2])
    fdm["ic/w-fps"] = x0[0] * math.sin(x0[1]) * math.cos(x0[2])
    fdm["ic/phi-rad"], fdm["ic/theta-rad"], fdm["ic/psi-rad"] = x0[3], x0[4], 0.0
    fdm["ic/p-rad_sec"], fdm["ic/q-rad_sec"], fdm["ic/r-rad_sec"] = x0[6], x0[7], x0[8]
    fdm["schedgen/hold"] = -1.0  # integrators at zero until the law is engaged
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    fdm["propulsion/magneto_cmd"] = 3
    fdm.suspend_integration()
    fdm.run()
    fdm.get_propulsion().get_steady_state()
    for _ in range(3):  # JSBSim's alpha-rate is the previous frame's: let it settle at trim
        fdm.run()
    fdm.resume_integration()
    # in trim: JSBSim's own accelerations are near zero (to the propeller speed its steady-state
    # iteration settles at, ~1e-6 relative) and the surfaces are schedgen's trim
    assert abs(fdm["accelerations/udot-ft_sec2"]) < 1e-3 and abs(fdm["accelerations/wdot-ft_sec2"]) < 1e-3
    assert abs(fdm["accelerations/qdot-rad_sec2"]) < 1e-4
    assert fdm["fcs/elevator-pos-rad"] == pytest.approx(math.radians(u0[1]), abs=1e-9)
    assert fdm["propulsion/engine/propeller-rpm"] == pytest.approx(x0[12], rel=1e-4)
    # engage, step the nz command and fly 3 s
    fdm["schedgen/hold"] = 0.0
    fdm["schedgen/pitch/command-0"] = STEP
    t_end = 3.0
    jt, jnz, jel = [0.0], [fdm["accelerations/Nz"]], [math.degrees(fdm["fcs/elevator-pos-rad"])]
    while fdm.get_sim_time() < t_end - 1e-9:
        fdm.run()
        jt.append(fdm.get_sim_time())
        jnz.append(fdm["accelerations/Nz"])
        jel.append(math.degrees(fdm["fcs/elevator-pos-rad"]))
    laws = [_Law(schedule, loop) for loop in LOOPS]
    x_ours = np.array(x0, dtype=float)
    x_ours[12] = fdm["propulsion/engine/propeller-rpm"]
    t, nz, el = _simulate_ours(model, laws, (x_ours, np.array(u0, dtype=float)), [np.array([STEP]), np.zeros(2)], t_end)
    jnz_i = np.interp(t, jt, jnz)
    jel_i = np.interp(t, jt, jel)
    nz_err = np.abs(jnz_i - nz).max() / STEP
    el_err = np.abs(jel_i - el).max() / np.abs(el - el[0]).max()
    # the command is followed (this design's nz response is slow: 69 % of the step after 3 s)
    assert 0.5 * STEP < nz[-1] - nz[0] < STEP and np.all(np.diff(nz[::30]) > 0)
    assert nz_err < 0.02 and el_err < 0.02, f"nz difference {nz_err:.1%} of the step, elevator {el_err:.1%}"
    print(f"\nexport: JSBSim vs schedgen law on the imported model, 3 s after a {STEP} g step: nz {nz_err:.2%} of the step, elevator {el_err:.2%}")


def test_export_errors_and_atomic_write(schedule, tmp_path):
    with pytest.raises(DesignError, match="no /design/nope"):
        fcs_xml(schedule, ["nope"])
    with pytest.raises(DesignError, match="at least one loop"):
        fcs_xml(schedule, [])
    out = write_fcs(schedule, ["pitch"], tmp_path / "fcs.xml")
    root = ET.parse(out).getroot()
    assert root.tag == "system" and not list(tmp_path.glob(".*.tmp"))
    names = {el.get("name") for el in root.iter() if el.get("name")}
    assert "schedgen/pitch/elevator" in names and "schedgen/trim/aileron" in names


def test_export_refuses_other_models(tmp_path, write_config):
    from conftest import SMALL_F16

    cfg = write_config(SMALL_F16)
    out = tmp_path / "f16.h5"
    res = CliRunner().invoke(app, ["trim", str(cfg), "-o", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    with pytest.raises(DesignError, match="model is 'f16', not a JSBSim aircraft"):
        fcs_xml(out, ["pitch"])


def test_export_jsbsim_cli(schedule, tmp_path):
    """``schedgen export-jsbsim``: every loop by default, the named ones with --loop, one-line errors."""
    out = tmp_path / "fcs.xml"
    res = CliRunner().invoke(app, ["export-jsbsim", str(schedule), "-o", str(out)])
    assert res.exit_code == 0, res.output
    names = {el.get("name") for el in ET.parse(out).getroot().iter() if el.get("name")}
    assert {"schedgen/pitch/elevator", "schedgen/lateral/aileron", "schedgen/lateral/rudder"} <= names
    res = CliRunner().invoke(app, ["export-jsbsim", str(schedule), "-o", str(out), "--loop", "pitch"])
    assert res.exit_code == 0, res.output
    names = {el.get("name") for el in ET.parse(out).getroot().iter() if el.get("name")}
    assert "schedgen/pitch/elevator" in names and "schedgen/lateral/aileron" not in names
    before = out.read_bytes()
    res = CliRunner().invoke(app, ["export-jsbsim", str(schedule), "-o", str(out), "--loop", "nope"])
    assert res.exit_code == 1 and res.output.count("\n") == 1 and "nope" in res.output
    assert out.read_bytes() == before
    res = CliRunner().invoke(app, ["export-jsbsim", str(tmp_path / "missing.h5"), "-o", str(out)])
    assert res.exit_code == 1 and res.output.startswith("error:")
