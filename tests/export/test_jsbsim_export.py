"""The schedule as a JSBSim FCS (schedgen.export.jsbsim), flown in JSBSim itself.

A c172x schedule (pitch nz loop and lateral p_stab/beta loop) is exported; JSBSim 1.3.3 flies the
aircraft with that system as its only FCS from schedgen's trim at a grid point (4000 ft, 150 ft/s)
and a step of one command is applied: 0.1 g of nz, 0.1 rad/s of p_stab, 0.02 rad of beta, and a
2 rad/s roll that drives the aileron into its limit (the c172x's own travel, 17.4 deg: clipping
and conditional integration are both exercised; with the former +-30 deg limits and a 3 rad/s roll,
the export without either missed by 5 deg of aileron, without the anti-windup alone by 1.2 deg
of rudder). The response is compared with ``schedgen
simulate`` of the same steps on the imported model at the same point (its stored time
histories), at JSBSim's frame rate: the scenarios' ``rate`` is 120 Hz, no actuators.

What differs is only the time discretization of the same law on the same physics (the import's
accelerations equal JSBSim's to 1e-8, test_jsbsim_validation):

* schedgen's law is the discrete one (README "The control law"): sampled at 120 Hz, the command
  held over the period (ZOH), ``e_yI += T e``, the reference model by its exact ZOH, the plant
  integrated by RK4 (two steps per period);
* the exported law is JSBSim's continuous-time components evaluated once a frame (120 Hz):
  trapezoidal integrators (a command step enters the reference model as a ramp over one frame,
  i.e. half a frame late), ``accelerations/Nz`` read one frame late (JSBSim computes it after the
  FCS), the anti-windup flag one frame late, and the plant integrated by JSBSim's defaults
  (rectangular Euler for the body rates and attitude, Adams-Bashforth 2 and 3 for the velocities
  and position).

Both are first order in the frame time T: flown at 120, 240 and 480 Hz (both), the commanded
outputs' differences halve with T (nz 2.8e-4, 1.4e-4, 6.8e-5 g; p_stab 3.4e-4, 1.7e-4, 8.4e-5 rad/s;
beta 8.3e-5, 4.2e-5, 2.1e-5 rad; the saturated roll's p_stab 1.0e-2, 5.1e-3, 2.5e-3 rad/s and
aileron 0.18, 0.09, 0.045 deg), and so do the surfaces': the two discretizations converge on one
continuous law. What does not shrink with T is a lateral coupling of the nz step, below 4e-5
rad/s of p_stab and 7e-4 deg of aileron (0.5 % of its excursion; not identified). Tolerances: 2 %
of the step for the commanded output, 2 % of the excursion (at least of a typical step: 0.1 g,
0.1 rad/s, 0.02 rad) for the outputs not commanded and 2 % of each surface's excursion (at least
0.05 deg); 2 % is about the largest difference a one-frame delay can make on the reference
model's steepest slope (T / tau = 8.3 ms / 0.6 s = 1.4 % of the step). The elevator also gets
1.5 x the integral of a one-frame-late Nz, |K_I| T max|dnz| (|K_I| = sqrt(10) deg/(g s) at every
node): in the saturated roll nz drops by 0.59 g and the pitch integrator accumulates that lag
(observed 0.014 deg against 0.016 predicted). Observed at 120 Hz: 0.28-0.42 % of the step, every
other signal within 1-61 % of its tolerance.

A second, independent oracle of both (the documented law in continuous time, integrated by
scipy's RK45 at 1e-9 with gains interpolated by scipy's RegularGridInterpolator from the HDF5
arrays) agrees with JSBSim's nz step to the same 2 %.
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
from schedgen.schedule.file import read_simulation

jsbsim = pytest.importorskip("jsbsim")

from jsbsim_oracle import G0, R_FLAT

LOOPS = ["pitch", "lateral"]
STEP = 0.1  # g
POINT = {"altitude": 4000.0, "airspeed": 150.0}  # the grid centre
T_END = 3.0
#: scenario -> (commanded output, JSBSim command property, amplitude, duration in s); the 2 rad/s
#: roll drives the aileron into its 17.4 deg limit after 0.95 s: clipping and conditional integration
STEPS = {
    "nz_step": ("nz", "schedgen/pitch/command-0", STEP, T_END),
    "roll_step": ("p_stab", "schedgen/lateral/command-0", 0.1, T_END),
    "sideslip_step": ("beta", "schedgen/lateral/command-1", 0.02, T_END),
    "roll_saturated": ("p_stab", "schedgen/lateral/command-0", 2.0, 1.5),
}
SIMULATE = "".join(
    f"""
[[simulate]]
name = "{name}"
where = [{{ altitude = {POINT["altitude"]}, airspeed = {POINT["airspeed"]} }}]
duration = {duration}
rate = 120.0
histories = [0]
[simulate.commands]
{out} = {{ type = "step", amplitude = {amp}, start = 0.0 }}
"""
    for name, (out, _, amp, duration) in STEPS.items()
)  # no [margins.actuators]: the exported FCS writes the surfaces directly, as the import reads them


@pytest.fixture(scope="module")
def schedule(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    text = (ROOT / "configs" / "c172x.toml").read_text()
    text = text.replace("altitude = { start = 1000.0, stop = 9000.0, num = 5 }", "altitude = [2000.0, 4000.0, 6000.0]")
    text = text.replace("airspeed = { start = 100.0, stop = 190.0, num = 7 }", "airspeed = [130.0, 150.0, 170.0]")
    cfg = d / "c.toml"
    cfg.write_text(text)
    out = d / "c172x.h5"
    # one worker: the 9 points do not pay for a second process building the JSBSim model again
    res = CliRunner().invoke(app, ["run", str(cfg), "-o", str(out), "--quiet", "-j", "1"])
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def simulated(schedule, tmp_path_factory):
    """``schedgen simulate`` of the three steps (ideal actuators, 120 Hz): the stored histories."""
    d = tmp_path_factory.mktemp("simulate")
    path = d / "c172x.h5"
    path.write_bytes(schedule.read_bytes())
    (d / "sim.toml").write_text(SIMULATE)
    with pytest.MonkeyPatch.context() as mp:  # one point: CasADi's VM beats a 1.5 s JIT compile
        mp.setenv("SCHEDGEN_NO_JIT", "1")
        res = CliRunner().invoke(app, ["simulate", str(path), "--config", str(d / "sim.toml"), "--quiet"])
    assert res.exit_code == 0, res.output
    return {name: g["history"] for name, g in read_simulation(path).items()}


@pytest.fixture(scope="module")
def model():
    from schedgen.models.jsbsim import build

    return build("c172x", mixture=1.0, **{"fcs/flap-pos-deg": 0.0})


def _jsbsim_with(system_xml: str, workdir: Path, dt: float = 1.0 / 120.0):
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
    fdm.set_dt(dt)  # before the model: JSBSim's FCS integrators take the time step when they are loaded
    assert fdm.load_planet(str(workdir / "planet.xml"), False)
    pkg = Path(jsbsim.get_default_root_dir())
    assert fdm.load_model_with_paths("c172x", str(workdir / "aircraft"), str(pkg / "engine"), str(pkg / "systems"))
    fdm.disable_output()
    fdm["simulation/gravity-model"] = 0
    return fdm


def _jsbsim_in_trim(system_xml: str, workdir: Path, x0: np.ndarray, u0: np.ndarray, dt: float = 1.0 / 120.0):
    """JSBSim with the exported FCS at schedgen's trim ``x0``, ``u0`` (c172x states and inputs)."""
    fdm = _jsbsim_with(system_xml, workdir, dt)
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
    # again, now with the engine running: run_ic seeds the Adams-Bashforth history of the
    # velocities with the derivatives at the IC, and the first run_ic saw the engine stopped (no
    # thrust: a 0.01 ft/s jump of u in the first frame, 1.5e-4 g of nz, without this)
    fdm.run_ic()
    # in trim: JSBSim's own accelerations are near zero (to the propeller speed its steady-state
    # iteration settles at, ~1e-6 relative) and the surfaces are schedgen's trim
    assert abs(fdm["accelerations/udot-ft_sec2"]) < 1e-3 and abs(fdm["accelerations/wdot-ft_sec2"]) < 1e-3
    assert abs(fdm["accelerations/qdot-rad_sec2"]) < 1e-4
    assert fdm["fcs/elevator-pos-rad"] == pytest.approx(math.radians(u0[1]), abs=1e-9)
    assert fdm["propulsion/engine/propeller-rpm"] == pytest.approx(x0[12], rel=1e-4)
    return fdm


def _fly_jsbsim(fdm, command: str, amplitude: float, t_end: float) -> dict[str, np.ndarray]:
    """Engage the law, step ``command`` and fly; per frame (after the frame's FCS and forces):
    nz, p_stab, beta, vt (JSBSim's) and the surfaces in deg."""
    fdm["schedgen/hold"] = 0.0
    fdm[command] = amplitude
    rec = []

    def sample() -> None:
        a, p, r = fdm["aero/alpha-rad"], fdm["velocities/p-rad_sec"], fdm["velocities/r-rad_sec"]
        rec.append((fdm.get_sim_time(), fdm["accelerations/Nz"], p * math.cos(a) + r * math.sin(a), fdm["aero/beta-rad"],
                    math.degrees(fdm["fcs/elevator-pos-rad"]), math.degrees(fdm["fcs/effective-aileron-pos"]),
                    math.degrees(fdm["fcs/rudder-pos-rad"]), fdm["velocities/vt-fps"]))

    sample()
    while fdm.get_sim_time() < t_end - 1e-9:
        fdm.run()
        sample()
    a = np.array(rec)
    return dict(zip(("time", "nz", "p_stab", "beta", "elevator", "aileron", "rudder", "vt"), a.T))


@pytest.mark.parametrize("scenario", list(STEPS))
def test_exported_fcs_flies_like_schedgen_simulate(schedule, simulated, model, scenario, tmp_path):
    """JSBSim with the exported FCS against ``schedgen simulate`` (same point, command, 120 Hz)."""
    out, command, amplitude, duration = STEPS[scenario]
    h = simulated[scenario]
    assert bool(h["completed"][0])
    X, U, UC = h["x"][0], h["u"][0], h["u_command"][0]
    driven = [str(n) for n in h["driven_input"]]
    # JSBSim frame k records the state after k frames and the forces of the surfaces its FCS set
    # in that frame: schedgen's state at sample k with the command of sample k (ideal actuators:
    # the surfaces of the period that follows)
    seen = U.copy()
    seen[:, [model.inputs.index(n) for n in driven]] = UC
    y = np.array([model.evaluate_outputs(x, u) for x, u in zip(X, seen)])
    ours = {"nz": y[:, model.outputs.index("nz")], "p_stab": y[:, model.outputs.index("p_stab")],
            "beta": X[:, model.states.index("beta")], **{n: UC[:, j] for j, n in enumerate(driven)}}
    fdm = _jsbsim_in_trim(fcs_xml(schedule, LOOPS), tmp_path, X[0], U[0])
    jsb = _fly_jsbsim(fdm, command, amplitude, duration)
    assert np.allclose(jsb["time"], h["time"], atol=1e-9)
    # the command is followed (the designs are slow: nz 69 %, p_stab 89 %, beta 52 % of the step after 3 s)
    resp = ours[out] - ours[out][0]
    assert 0.4 * amplitude < resp[-1] < amplitude
    err = {k: np.abs(jsb[k] - ours[k]).max() for k in ours}
    # tolerances (module docstring): 2 % of the step for the commanded output; 2 % of the excursion
    # (at least of a typical step) for the others; 2 % of the excursion (at least 0.05 deg) for the
    # surfaces, and for the elevator at least 1.5 x what integrating a one-frame-late Nz makes:
    # |K_I| T max|dnz|, |K_I| = sqrt(Q_I / R) = sqrt(10) deg/(g s) at every node (K_I' R K_I = Q_I)
    typical = {"nz": 0.1, "p_stab": 0.1, "beta": 0.02}
    tol = {k: 0.02 * (amplitude if k == out else max(np.ptp(ours[k]), typical[k])) for k in typical}
    tol |= {k: 0.02 * max(np.ptp(ours[k]), 0.05) for k in driven}
    tol["elevator"] = max(tol["elevator"], 1.5 * math.sqrt(10.0) * (h["time"][1] - h["time"][0]) * np.ptp(ours["nz"]))
    print(f"\nexport vs schedgen simulate, {scenario} ({amplitude:g}): {out} {err[out] / amplitude:.2%} of the step; "
          + ", ".join(f"{k} {err[k]:.1e} ({err[k] / tol[k]:.0%} of tol)" for k in tol if k != out))
    assert all(err[k] < tol[k] for k in tol), {k: (err[k], tol[k]) for k in tol}
    if scenario == "roll_saturated":  # both clip the aileron at the model's limit
        lo, hi = model.input_limits["aileron"]
        assert ours["aileron"].max() == hi and h["limited"][0].any()
        assert jsb["aileron"].max() == pytest.approx(hi, abs=1e-9)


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


def test_exported_fcs_flies_like_the_continuous_law(schedule, simulated, model, tmp_path):
    """The independent oracle: the documented law in continuous time (scipy RK45) against JSBSim."""
    h = simulated["nz_step"]
    x0, u0 = h["x"][0, 0], h["u"][0, 0]
    fdm = _jsbsim_in_trim(fcs_xml(schedule, LOOPS), tmp_path, x0, u0)
    jsb = _fly_jsbsim(fdm, "schedgen/pitch/command-0", STEP, T_END)
    laws = [_Law(schedule, loop) for loop in LOOPS]
    x_ours = np.array(x0, dtype=float)
    x_ours[12] = fdm["propulsion/engine/propeller-rpm"]
    t, nz, el = _simulate_ours(model, laws, (x_ours, np.array(u0, dtype=float)), [np.array([STEP]), np.zeros(2)], T_END)
    jnz_i = np.interp(t, jsb["time"], jsb["nz"])
    jel_i = np.interp(t, jsb["time"], jsb["elevator"])
    nz_err = np.abs(jnz_i - nz).max() / STEP
    el_err = np.abs(jel_i - el).max() / np.abs(el - el[0]).max()
    assert 0.5 * STEP < nz[-1] - nz[0] < STEP and np.all(np.diff(nz[::30]) > 0)
    assert nz_err < 0.02 and el_err < 0.02, f"nz difference {nz_err:.1%} of the step, elevator {el_err:.1%}"
    print(f"\nexport: JSBSim vs the continuous law (RK45), 3 s after a {STEP} g step: nz {nz_err:.2%} of the step, elevator {el_err:.2%}")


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
    # the law's input limits (the model's: the c172x's elevator actuator clips at +-0.34 rad) and its anti-windup flag
    clip = next(el for el in root.iter("pure_gain") if el.get("name") == "schedgen/pitch/elevator").find("clipto")
    assert (float(clip.findtext("min")), float(clip.findtext("max"))) == pytest.approx((-math.degrees(0.34), math.degrees(0.34)), abs=1e-12)
    assert {"schedgen/pitch/elevator-unlimited", "schedgen/pitch/windup", "schedgen/pitch/e-trigger"} <= names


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


SPEED_LOOP = """
[[design]]
name = "speed"
states = ["vt", "alpha", "q", "theta"]
inputs = ["elevator"]
outputs = ["vt"]
reference_model = { type = "first_order", time_constants = [3.0] }
[design.weights]
integral = [1.0]
state = [0.1, 100.0, 100.0, 10.0]
input = [1.0]

[[simulate]]
name = "speed_step"
where = [{ altitude = 4000.0, airspeed = 150.0 }]
duration = 5.0
rate = 120.0
histories = [0]
[simulate.commands]
vt = { type = "step", amplitude = 5.0, start = 0.0 }
"""


def test_exported_speed_hold_flies_like_schedgen_simulate(model, tmp_path):
    """A speed hold on the elevator (pitch to speed, the throttle held): the loop's vt is measured
    from its value at engagement in both (the export's latch ``schedgen/speed/engage-vt``), and the
    undriven throttle is held at its trim at engagement in both. JSBSim's vt rise after a 5 ft/s
    step against ``schedgen simulate``'s: 2 % of the step (the one-frame lags of the module
    docstring; observed 0.3 %)."""
    text = (ROOT / "configs" / "c172x.toml").read_text()
    text = text.replace("altitude = { start = 1000.0, stop = 9000.0, num = 5 }", "altitude = [4000.0, 6000.0]")
    text = text.replace("airspeed = { start = 100.0, stop = 190.0, num = 7 }", "airspeed = [150.0, 170.0]")  # the point is a node
    text = text[:text.index('[[design]]\nname = "pitch"')] + text[text.index('[[design]]\nname = "lateral"'):] + SPEED_LOOP
    (tmp_path / "c.toml").write_text(text)
    out = tmp_path / "s.h5"
    with pytest.MonkeyPatch.context() as mp:  # one point: CasADi's VM beats a 1.5 s JIT compile
        mp.setenv("SCHEDGEN_NO_JIT", "1")
        res = CliRunner().invoke(app, ["run", str(tmp_path / "c.toml"), "-o", str(out), "--quiet", "-j", "1"])
    assert res.exit_code == 0, res.output
    xml = fcs_xml(out, ["lateral", "speed"])
    assert 'name="schedgen/speed/engage-vt"' in xml
    h = read_simulation(out)["speed_step"]["history"]
    X, U = h["x"][0], h["u"][0]
    vt_ours = X[:, model.states.index("vt")]
    fdm = _jsbsim_in_trim(xml, tmp_path / "jsb", X[0], U[0])
    vt_jsb = _fly_jsbsim(fdm, "schedgen/speed/command-0", 5.0, 5.0)["vt"]
    assert vt_jsb.size == vt_ours.size
    rise_ours, rise_jsb = vt_ours - vt_ours[0], vt_jsb - vt_jsb[0]
    assert rise_ours[-1] > 0.6 * 5.0  # the hold acts (0.86 of the step at 5 s; without the latch vt - vt_trim(vt) = 0: no response)
    err = np.abs(rise_jsb - rise_ours).max()
    print(f"\nspeed hold, export vs schedgen simulate: {err / 5.0:.2%} of the step")
    assert err < 0.02 * 5.0


def test_pilot_throttle_passes_through_as_a_change(schedule, simulated, model, tmp_path):
    """The undriven throttle (pitch and lateral loops: no speed loop) with the pilot's lever
    ``fcs/throttle-cmd-norm[0]``: the engine's ``fcs/throttle-pos-norm[0]`` is the trim latched at
    engagement plus the lever's change since engagement, clipped to the throttle's limits. The
    oracle is arithmetic (1e-9: a sum and a difference of doubles near 1); with the lever untouched
    the difference is exactly 0.0, so the engine sees the latched trim bit for bit (==), as before
    the pass-through, and a lever moved before engagement changes nothing."""
    h = simulated["nz_step"]
    x0, u0 = h["x"][0, 0], h["u"][0, 0]
    fdm = _jsbsim_in_trim(fcs_xml(schedule, LOOPS), tmp_path, x0, u0)
    lever, pos = "fcs/throttle-cmd-norm[0]", "fcs/throttle-pos-norm[0]"
    fdm[lever] = 0.3  # before engagement: followed by the engagement latch, no change
    fdm.run()
    assert fdm[pos] == fdm["schedgen/trim/throttle-scheduled"]
    assert fdm[pos] == pytest.approx(u0[model.inputs.index("throttle")], abs=1e-9)  # the grid node's trim
    fdm["schedgen/hold"] = 0.0
    seen, trim = [], []
    for _ in range(30):  # untouched: the latched trim, bit for bit
        fdm.run()
        seen.append(fdm[pos])
        trim.append(fdm["schedgen/trim/throttle"])
    assert seen == trim and len(set(trim)) == 1
    latched, rpm0 = trim[0], fdm["propulsion/engine/propeller-rpm"]
    fdm[lever] = 0.3 + 0.1
    for _ in range(30):
        fdm.run()
        assert fdm[pos] == pytest.approx(latched + 0.1, abs=1e-9)
    rpm1 = fdm["propulsion/engine/propeller-rpm"]
    assert rpm1 > rpm0 + 10.0  # the engine takes it (0.25 s)
    lo, hi = model.input_limits["throttle"]
    for to, expected in ((0.3 + 2.0, hi), (0.3 - 2.0, lo), (0.3, latched)):
        fdm[lever] = to
        fdm.run()
        assert fdm[pos] == expected  # clipped to the limits; back to the engagement lever: the trim exactly
    print(f"\npilot throttle: trim {latched:.6f}, +0.1 lever -> {latched + 0.1:.6f}, rpm {rpm0:.1f} -> {rpm1:.1f} after 0.25 s; clipped to [{lo:g}, {hi:g}]")
