"""JSBSim itself as the test oracle of the JSBSim import (needs the jsbsim package).

The aircraft is loaded into JSBSim with its own FCS, autopilot and systems replaced by a direct
"surface = gain x command" channel (the import bypasses the FCS, so the oracle must too), the
FCS-driven properties held at the import's parameter values, and, unless ``earth=True``, on a
*flat* planet: a non-rotating sphere of radius 1e12 ft whose GM gives the standard gravity at the
surface (gravity varies by 2h/R < 1e-7 over the envelope). JSBSim's own evaluation at a state is
read after ``run_ic`` with the engines at JSBSim's steady state (``GetSteadyState``) and one more
frame at zero time step; piston engines get no manifold-pressure lag (the import neglects it), so
that both evaluate the same physics at whatever propeller speed JSBSim's steady state ends with.
"""

from __future__ import annotations

import math
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

jsbsim = __import__("pytest").importorskip("jsbsim")

from schedgen.models.jsbsim.model import INPUT_PROPERTIES, find_aircraft

G0 = 9.80665 / 0.3048
R_FLAT = 1.0e12
SURFACE_DEG = 30.0  # deflection (deg) of one unit of JSBSim command
_CMDS = {
    "elevator": ("fcs/elevator-cmd-norm", "fcs/pitch-trim-cmd-norm"),
    "aileron": ("fcs/aileron-cmd-norm", "fcs/roll-trim-cmd-norm"),
    "rudder": ("fcs/rudder-cmd-norm", "fcs/yaw-trim-cmd-norm"),
}
_FCS_TIED = re.compile(
    r"^fcs/(elevator|rudder|flap|speedbrake|spoiler|left-aileron|right-aileron)-pos-(rad|deg|norm)$|^gear/gear-pos-norm$"
    r"|^fcs/(advance|mixture|throttle|feather)-(cmd|pos)-norm(\[\d+\])?$"
)


def _direct_fcs(aero_text: str, fixed: dict[str, float]) -> ET.Element:
    fc = ET.Element("flight_control", name="schedgen oracle: direct surfaces")
    for name, value in fixed.items():
        if name.startswith(("fcs/", "gear/", "systems/")) and not _FCS_TIED.match(name) and not name.endswith("/per-deg"):
            ET.SubElement(fc, "property", value=repr(value)).text = name
    ch = ET.SubElement(fc, "channel", name="direct")
    for inp, (cmd, trim) in _CMDS.items():
        s = ET.SubElement(ch, "summer", name=f"fcs/schedgen-{inp}-sum")
        ET.SubElement(s, "input").text = cmd
        ET.SubElement(s, "input").text = trim
        scaled = {}
        for key, value in fixed.items():
            if key.endswith("/per-deg"):
                prop = key[: -len("/per-deg")]
                surf = "rudder" if "rudder" in prop else "aileron" if "aileron" in prop else "elevator"
                if surf == inp:
                    scaled[prop] = (-1.0 if "right-aileron" in prop else 1.0) * value
        for k, (prop, factor) in enumerate([*INPUT_PROPERTIES[inp].items(), *scaled.items()]):
            # the FCS-held positions are always written (their mag- forms are read through them)
            tied = prop in ("fcs/elevator-pos-rad", "fcs/rudder-pos-rad", "fcs/left-aileron-pos-rad", "fcs/right-aileron-pos-rad")
            if not tied and re.search(re.escape(prop) + r"(?![-\w])", aero_text) is None:
                continue
            g = ET.SubElement(ch, "pure_gain", name=f"fcs/schedgen-{inp}-{k}")
            ET.SubElement(g, "input").text = f"fcs/schedgen-{inp}-sum"
            ET.SubElement(g, "gain").text = repr(SURFACE_DEG * factor)
            ET.SubElement(g, "output").text = prop
    return fc


def prepare(aircraft: str, workdir: Path, fixed: dict[str, float]) -> tuple[Path, str]:
    """Write the oracle copy of the aircraft under ``workdir/aircraft/NAME`` and a flat planet."""
    src = find_aircraft(aircraft)
    tree = ET.parse(src)
    root = tree.getroot()
    for tag in ("flight_control", "autopilot", "system", "output"):
        for el in root.findall(tag):
            root.remove(el)
    aero = root.find("aerodynamics")
    aero_text = ET.tostring(aero, encoding="unicode") if aero is not None else ""
    idx = list(root).index(aero) if aero is not None else len(root)
    root.insert(idx, _direct_fcs(aero_text, fixed))
    name = src.stem
    out = workdir / "aircraft" / name
    out.mkdir(parents=True, exist_ok=True)
    tree.write(out / f"{name}.xml")
    if (src.parent / "Engines").is_dir():  # the aircraft's own engine and thruster files
        shutil.copytree(src.parent / "Engines", out / "Engines", dirs_exist_ok=True)
    # piston engines with no manifold-pressure lag: JSBSim's MAP is then at its equilibrium at
    # every evaluation, as in the import (which neglects the lag), whatever the propeller speed
    engine_dirs = [src.parent / "Engines", Path(jsbsim.get_default_root_dir()) / "engine"]
    for eng in root.iter("engine"):
        ref = eng.get("file")
        found = next((d / f"{ref}.xml" for d in engine_dirs if ref and (d / f"{ref}.xml").is_file()), None)
        if found is None:
            continue
        etree = ET.parse(found)
        if etree.getroot().tag == "piston_engine":
            for lag in etree.getroot().findall("man-press-lag"):
                etree.getroot().remove(lag)
            ET.SubElement(etree.getroot(), "man-press-lag").text = "0.0"
            (out / "Engines").mkdir(exist_ok=True)
            etree.write(out / "Engines" / f"{ref}.xml")
    gm = G0 * R_FLAT * R_FLAT
    (workdir / "planet.xml").write_text(
        f'<?xml version="1.0"?>\n<planet name="flat"><semimajor_axis unit="FT">{R_FLAT!r}</semimajor_axis>'
        f'<semiminor_axis unit="FT">{R_FLAT!r}</semiminor_axis><rotation_rate unit="RAD/SEC">0.0</rotation_rate>'
        f'<GM unit="FT3/SEC2">{gm!r}</GM><J2>0.0</J2></planet>\n'
    )
    return workdir, name


class Oracle:
    """One JSBSim instance of a prepared aircraft."""

    def __init__(self, aircraft: str, workdir: Path, fixed: dict[str, float], earth: bool = False) -> None:
        root, name = prepare(aircraft, workdir, fixed)
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        if not earth:
            assert fdm.load_planet(str(root / "planet.xml"), False)
        pkg = Path(jsbsim.get_default_root_dir())
        assert fdm.load_model_with_paths(name, str(root / "aircraft"), str(pkg / "engine"), str(pkg / "systems"))
        fdm.disable_output()
        if not earth:
            fdm["simulation/gravity-model"] = 0
        self.fdm, self.fixed = fdm, fixed
        self.n_engines = fdm.get_propulsion().get_num_engines()
        self.mixture = fixed.get("mixture", 1.0)
        for k, v in fixed.items():
            if "/" in k and not k.endswith("/per-deg"):
                fdm[k] = v
        self._running = False

    def _set_state(self, x: np.ndarray, u: np.ndarray) -> None:
        fdm = self.fdm
        vt, alpha, beta, phi, theta, psi, p, q, r = x[:9]
        h = x[11]
        fdm["ic/lat-geod-deg"] = 0.0
        fdm["ic/long-gc-deg"] = 0.0
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm["ic/h-sl-ft"] = h
        fdm["ic/u-fps"] = vt * math.cos(alpha) * math.cos(beta)
        fdm["ic/v-fps"] = vt * math.sin(beta)
        fdm["ic/w-fps"] = vt * math.sin(alpha) * math.cos(beta)
        fdm["ic/phi-rad"], fdm["ic/theta-rad"], fdm["ic/psi-rad"] = phi, theta, psi
        fdm["ic/p-rad_sec"], fdm["ic/q-rad_sec"], fdm["ic/r-rad_sec"] = p, q, r
        for i in range(self.n_engines):
            fdm[f"fcs/throttle-cmd-norm[{i}]"] = u[0]
        for inp, col in (("elevator", 1), ("aileron", 2), ("rudder", 3)):
            fdm[_CMDS[inp][0]] = u[col] / SURFACE_DEG
            fdm[_CMDS[inp][1]] = 0.0

    def _mixture(self) -> None:
        for i in range(self.n_engines):
            self.fdm[f"fcs/mixture-cmd-norm[{i}]"] = self.mixture * self.fdm["atmosphere/P-psf"] / 2116.228

    def evaluate(self, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray | float]:
        """JSBSim's accelerations, forces and moments at ``(x, u)``, engines at steady state."""
        fdm = self.fdm
        self._set_state(x, u)
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        fdm["propulsion/magneto_cmd"] = 3
        self._mixture()
        fdm.suspend_integration()
        fdm.run()
        fdm.get_propulsion().get_steady_state()
        fdm.run()
        fdm.resume_integration()
        g = fdm.get_property_value

        def vec(*names: str) -> np.ndarray:
            return np.array([g(n) for n in names])

        return {
            "uvw_dot": vec("accelerations/udot-ft_sec2", "accelerations/vdot-ft_sec2", "accelerations/wdot-ft_sec2"),
            "pqr_dot": vec("accelerations/pdot-rad_sec2", "accelerations/qdot-rad_sec2", "accelerations/rdot-rad_sec2"),
            "f_aero": vec("forces/fbx-aero-lbs", "forces/fby-aero-lbs", "forces/fbz-aero-lbs"),
            "m_aero": vec("moments/l-aero-lbsft", "moments/m-aero-lbsft", "moments/n-aero-lbsft"),
            "f_prop": vec("forces/fbx-prop-lbs", "forces/fby-prop-lbs", "forces/fbz-prop-lbs"),
            "m_prop": vec("moments/l-prop-lbsft", "moments/m-prop-lbsft", "moments/n-prop-lbsft"),
            "f_total": vec("forces/fbx-total-lbs", "forces/fby-total-lbs", "forces/fbz-total-lbs"),
            "adot": g("aero/alphadot-rad_sec"),
            "bdot": g("aero/betadot-rad_sec"),
            "clsq": g("aero/cl-squared"),
            "rpm": g("propulsion/engine/propeller-rpm"),
            "get": g,
            "state": vec("velocities/vt-fps", "aero/alpha-rad", "aero/beta-rad", "attitude/phi-rad", "attitude/theta-rad",
                         "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec", "position/h-sl-ft"),
            "weight": g("inertia/weight-lbs"),
        }

    def mass(self) -> tuple[np.ndarray, np.ndarray]:
        """JSBSim's c.g. (structural, in) and inertia about it (slug ft^2)."""
        mb = self.fdm.get_mass_balance()
        with __import__("warnings").catch_warnings():
            __import__("warnings").simplefilter("ignore", PendingDeprecationWarning)
            return np.array(mb.get_xyz_cg(), dtype=float).ravel(), np.array(mb.get_J(), dtype=float)

    def trim(self, h: float, vt: float, throttle0: float = 0.5) -> dict[str, float] | None:
        """JSBSim's full trim (``do_trim(1)``) in wings-level flight at ``h`` (ft), ``vt`` (ft/s)."""
        fdm = self.fdm
        x = np.zeros(12)
        x[0], x[1], x[4], x[11] = vt, 0.05, 0.05, h
        self._set_state(x, np.array([throttle0, 0.0, 0.0, 0.0]))
        fdm["ic/gamma-deg"] = 0.0
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        fdm["propulsion/magneto_cmd"] = 3
        self._mixture()
        try:
            fdm.do_trim(1)
        except jsbsim.TrimFailureError:
            return None
        g = fdm.get_property_value
        return {
            "alpha": g("aero/alpha-rad"), "beta": g("aero/beta-rad"), "theta": g("attitude/theta-rad"), "phi": g("attitude/phi-rad"),
            "throttle": g("fcs/throttle-pos-norm"),
            "elevator": (g("fcs/elevator-cmd-norm") + g("fcs/pitch-trim-cmd-norm")) * SURFACE_DEG,
            "aileron": (g("fcs/aileron-cmd-norm") + g("fcs/roll-trim-cmd-norm")) * SURFACE_DEG,
            "rudder": (g("fcs/rudder-cmd-norm") + g("fcs/yaw-trim-cmd-norm")) * SURFACE_DEG,
            "rpm": g("propulsion/engine/propeller-rpm"),
            "udot": g("accelerations/udot-ft_sec2"), "wdot": g("accelerations/wdot-ft_sec2"), "qdot": g("accelerations/qdot-rad_sec2"),
            "vt": g("velocities/vt-fps"), "h": g("position/h-sl-ft"),
        }  # fmt: skip
