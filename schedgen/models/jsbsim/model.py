"""A JSBSim aircraft (``fdm_config`` XML) as a schedgen :class:`~schedgen.models.Model`.

What is imported and how it maps to JSBSim (the tests compare it with JSBSim 1.3.3 itself):

* **Equations of motion**: flat, non-rotating Earth with constant gravity ``g0 = 9.80665 m/s^2``
  (32.174 ft/s^2), rigid body with JSBSim's full inertia matrix:
  ``d(u,v,w)/dt = F/m + g_body - (p,q,r) x (u,v,w)`` and
  ``d(p,q,r)/dt = J^-1 (M - (p,q,r) x J (p,q,r))`` (``FGAccelerations`` without the Earth-rate
  and J2-gravity terms; those differ from JSBSim's WGS84 rotating Earth by about 1e-3 g, which the
  tests quantify). States are SLJ's wind-axis set ``vt, alpha, beta`` (``alpha = atan2(w, u)``,
  ``beta = asin(v / vt)`` as JSBSim defines them), Euler angles, body rates, north/east/altitude
  and per propeller its speed ``rpm`` and, when governed, its blade angle ``prop_pitch``.
* **Air data**: JSBSim's standard atmosphere (standard day), no wind.
* **Aerodynamics**: every ``<function>`` of ``<aerodynamics>`` through the function language
  (:mod:`~schedgen.models.jsbsim.functions`). ``aero/alphadot-rad_sec`` and
  ``aero/betadot-rad_sec``, which JSBSim takes from the previous time step's accelerations, are
  solved in the continuous-time limit here: exactly when the equations are affine in them, by an
  unrolled Newton solve (to rounding) otherwise; ``aero/cl-squared`` likewise (the lift must not
  use it). The
  stall hysteresis ``aero/stall-hyst-norm`` is taken on the attached-flow branch (0 below
  ``hysteresis_limits/max``, 1 above). Ground effect uses the height above a terrain at sea level.
* **Propulsion**: see :mod:`~schedgen.models.jsbsim.propulsion` (turbine with direct thrust,
  piston with fixed-pitch, variable-pitch or constant-speed propeller). One ``throttle`` input
  drives every engine.
* **Not imported**: ground reactions (the model is airborne only), ``<external_reactions>``
  (hook, pushback: their magnitudes come from systems), buoyant forces (rejected), and all of
  ``<flight_control>``, ``<autopilot>`` and ``<system>``: **the aircraft's own FCS is bypassed**
  and the surfaces are model inputs. Only the surface travel is read from the FCS: the input
  limits are the range the FCS can write to the positions the aerodynamics reads
  (:func:`_surface_limits`; +-30 deg where it states none).

Inputs and the JSBSim properties they set (surface inputs in deg, JSBSim's positions in rad):

==========  =====  ==========================================================================
input       unit   properties (whichever the aerodynamics reads)
==========  =====  ==========================================================================
throttle    1      ``fcs/throttle-pos-norm[i]`` of every engine (turbine with augmentation
                   method 2: 1..2 is afterburner)
elevator    deg    ``fcs/elevator-pos-rad`` (= elevator pi/180), ``-deg``, ``fcs/mag-elevator-pos-rad``
aileron     deg    ``fcs/aileron-pos-rad``, ``fcs/effective-aileron-pos`` (rad),
                   ``fcs/left-aileron-pos-rad`` (= +aileron), ``fcs/right-aileron-pos-rad``
                   (= -aileron), their ``-deg`` and ``mag-`` forms
rudder      deg    ``fcs/rudder-pos-rad``, ``-deg``, ``fcs/mag-rudder-pos-rad``
==========  =====  ==========================================================================

Signs are JSBSim's (the value the aerodynamics reads). Any other FCS signal of a primary surface
(``fcs/elevator-pos-norm``, SAS sums) is an error. Every other ``fcs/...``, ``gear/...`` or
``systems/...`` property the aerodynamics reads (flaps, speed brake, leading-edge flaps, gear) is
held at a parameter value, 0 unless given: pass ``**{"fcs/flap-pos-deg": 10.0}``; the values used
are listed in ``Model.parameters``. The piston mixture is the parameter ``mixture`` (default 1):
the mixture lever at sea-level pressure, altitude-compensated as ``fcs/mixture-pos-norm =
mixture p / p_SL`` (what the c172x's "Automatic Mixture Control" system does with 2117 psf).
Further parameters: ``fcs/advance-cmd-norm[i]`` (governed propellers, default 1),
``propulsion/engine[i]/blade-angle`` (variable pitch without governor, default ``minpitch``),
``propulsion/engine[i]/reverser-angle-rad`` (default 0), tank contents
``propulsion/tank[i]/contents-lbs`` (index ``[0]`` is dropped, as JSBSim does). A property the
import cannot supply raises a one-line :class:`~schedgen.errors.ModelError` naming it, the
element that reads it and the file.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from schedgen.errors import ModelError
from schedgen.models.base import CONDITION, Model, TrimFormulation
from schedgen.models.jsbsim import atmosphere as atm
from schedgen.models.jsbsim.aero import AeroDef, aero_forces, aero_lift, load_aero
from schedgen.models.jsbsim.functions import Properties, normalize
from schedgen.models.jsbsim.mass import (
    MassProperties,
    mass_properties,
    structural_to_body,
)
from schedgen.models.jsbsim.propulsion import (
    MAXMP_UNBOOSTED,
    EngineDef,
    Flight,
    engine_forces,
    load_engines,
)
from schedgen.models.jsbsim.xmlfile import Element, parse_file
from schedgen.models.sixdof import attitude_from_condition

__all__ = ["G0", "INPUTS", "INPUT_PROPERTIES", "Aircraft", "build", "build_with_diagnostics", "find_aircraft", "aircraft_files", "load_aircraft"]

#: Gravity of the imported model (ft/s^2): JSBSim's standard gravity.
G0 = 9.80665 / 0.3048
INPUTS = ("throttle", "elevator", "aileron", "rudder")
_D2R = math.pi / 180.0

#: ``input -> {property: factor}``: the property value is ``factor * input`` (surfaces in deg).
INPUT_PROPERTIES: dict[str, dict[str, float]] = {
    "elevator": {"fcs/elevator-pos-rad": _D2R, "fcs/elevator-pos-deg": 1.0},
    "aileron": {
        "fcs/aileron-pos-rad": _D2R, "fcs/aileron-pos-deg": 1.0, "fcs/effective-aileron-pos": _D2R,
        "fcs/left-aileron-pos-rad": _D2R, "fcs/left-aileron-pos-deg": 1.0,
        "fcs/right-aileron-pos-rad": -_D2R, "fcs/right-aileron-pos-deg": -1.0,
    },
    "rudder": {"fcs/rudder-pos-rad": _D2R, "fcs/rudder-pos-deg": 1.0},
}  # fmt: skip
_MAGNITUDES = {
    "fcs/mag-elevator-pos-rad": ("elevator", _D2R), "fcs/mag-rudder-pos-rad": ("rudder", _D2R),
    "fcs/mag-left-aileron-pos-rad": ("aileron", _D2R), "fcs/mag-right-aileron-pos-rad": ("aileron", _D2R),
}  # fmt: skip
_IGNORED = {"fileheader", "ground_reactions", "flight_control", "autopilot", "system", "external_reactions", "input", "output"}
_ALLOWED = _IGNORED | {"metrics", "mass_balance", "propulsion", "aerodynamics", "property"}

STATES_BASE = ("vt", "alpha", "beta", "phi", "theta", "psi", "p", "q", "r", "north", "east", "h")
OUTPUTS = ("nz", "ny", "nx", "p_stab", "r_stab", "mach", "qbar", "gamma", "thrust")

_UNITS = {
    "vt": "ft/s", "alpha": "rad", "beta": "rad", "phi": "rad", "theta": "rad", "psi": "rad",
    "p": "rad/s", "q": "rad/s", "r": "rad/s", "north": "ft", "east": "ft", "h": "ft",
    "throttle": "1", "elevator": "deg", "aileron": "deg", "rudder": "deg",
    "nz": "g", "ny": "g", "nx": "g", "p_stab": "rad/s", "r_stab": "rad/s", "mach": "1", "qbar": "lbf/ft^2",
    "gamma": "rad", "thrust": "lbf", "mixture": "1",
}  # fmt: skip
_LONG = {
    "vt": "true airspeed", "alpha": "angle of attack", "beta": "sideslip angle", "phi": "roll angle",
    "theta": "pitch angle", "psi": "heading", "p": "body roll rate", "q": "body pitch rate", "r": "body yaw rate",
    "north": "north position", "east": "east position", "h": "altitude above sea level",
    "throttle": "throttle position of every engine (fcs/throttle-pos-norm)",
    "elevator": "elevator position (fcs/elevator-pos-rad in deg)", "aileron": "aileron position (fcs/aileron-pos-rad in deg)",
    "rudder": "rudder position (fcs/rudder-pos-rad in deg)",
    "nz": "normal load factor -Fz/(m g0) of all non-gravity forces (JSBSim accelerations/Nz)",
    "ny": "lateral load factor Fy/(m g0)", "nx": "axial load factor Fx/(m g0)",
    "p_stab": "stability-axis roll rate", "r_stab": "stability-axis yaw rate", "mach": "Mach number",
    "qbar": "dynamic pressure", "gamma": "flight path angle", "thrust": "total engine thrust",
    "mixture": "piston mixture at sea-level pressure (altitude-compensated)",
}  # fmt: skip


def _jsbsim_root() -> Path | None:
    try:
        import jsbsim  # type: ignore[import-not-found]
    except ImportError:
        return None
    return Path(jsbsim.get_default_root_dir())


def find_aircraft(name: str, base_dir: Path | None = None) -> Path:
    """The XML file of an aircraft: a name of the installed ``jsbsim`` package or a path.

    Raises
    ------
    ModelError
        If the file does not exist (for a name: if jsbsim is not installed or has no such aircraft).
    """
    if name.endswith(".xml") or "/" in name or "\\" in name:
        path = Path(name)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if not path.is_file():
            why = "is not a regular file (a directory, FIFO or device)" if path.exists() else "does not exist"
            raise ModelError(f"model.name: JSBSim aircraft file '{path}' {why}")
        return path
    root = _jsbsim_root()
    if root is None:
        raise ModelError(f"model.name: 'jsbsim:{name}' needs the jsbsim package (pip install 'schedgen[jsbsim]') or a path to the aircraft XML")
    path = root / "aircraft" / name / f"{name}.xml"
    if not path.is_file():
        have = sorted(p.name for p in (root / "aircraft").iterdir() if (p / f"{p.name}.xml").is_file())
        raise ModelError(f"model.name: jsbsim has no aircraft '{name}'; it has {', '.join(have)}")
    return path


def aircraft_files(name: str, base_dir: Path | None = None) -> list[Path]:
    """The aircraft XML of ``name`` (:func:`find_aircraft`) and the files it names (``file="..."``:
    engines and their thrusters, systems) found in its engine directories, beside it or in its
    ``Systems/``; ``[]`` when the aircraft is not found."""
    import re

    try:
        path = find_aircraft(name, base_dir)
        text = path.read_text(errors="replace")
    except (ModelError, OSError):
        return []
    out = [path]
    dirs = [*_engine_dir(path), path.parent, path.parent / "Systems"]  # engines, thrusters; system/FCS files
    for ref in dict.fromkeys(re.findall(r'\bfile\s*=\s*"([^"]+)"', text)):
        found = next((d / n for d in dirs for n in (f"{ref}.xml", ref) if (d / n).is_file()), None)
        if found is not None:
            out.append(found)
            engine = found.read_text(errors="replace")  # its thruster (propeller, nozzle) file
            for t in re.findall(r'<thruster[^>]*\bfile\s*=\s*"([^"]+)"', engine):
                hit = next((d / n for d in dirs for n in (f"{t}.xml", t) if (d / n).is_file()), None)
                if hit is not None and hit not in out:
                    out.append(hit)
    return out


def _engine_dir(aircraft_file: Path) -> list[Path]:
    out = [aircraft_file.parent / "Engines", aircraft_file.parent.parent.parent / "engine"]
    root = _jsbsim_root()
    if root is not None:
        out.append(root / "engine")
    return [p for p in out if p.is_dir()]


@dataclass
class Aircraft:
    """The parsed parts of an aircraft file the model needs."""

    file: Path
    name: str
    metrics: dict[str, float]
    rp: np.ndarray
    mass_balance: Element
    tanks: list[tuple[Element, float]]
    aero: Element
    engines: list[EngineDef]
    declared: dict[str, float]
    fcs: tuple[Element, ...] = ()  # components of <flight_control>, <autopilot>, <system> (for surface limits)


@functools.lru_cache(maxsize=16)
def _load_cached(path: str, mtime: float) -> Aircraft:
    return _parse(Path(path))


def load_aircraft(path: Path) -> Aircraft:
    """Parse an aircraft file (cached per file and modification time)."""
    return _load_cached(str(path.resolve()), path.stat().st_mtime)


def _parse(path: Path) -> Aircraft:
    root = parse_file(path)
    if root.name != "fdm_config":
        raise root.error("not a JSBSim aircraft file (expected <fdm_config>)")
    for c in root.children:
        if c.name not in _ALLOWED:
            raise c.error(f"unsupported element <{c.name}> (the import handles {', '.join(sorted(_ALLOWED - _IGNORED))})")
    met = root.find("metrics")
    mb = root.find("mass_balance")
    aero = root.find("aerodynamics")
    for el, what in ((met, "metrics"), (mb, "mass_balance"), (aero, "aerodynamics")):
        if el is None:
            raise root.error(f"missing <{what}>")
    assert met is not None and mb is not None and aero is not None
    metrics = {
        "Sw": met.child_value("wingarea", "FT2", 0.0), "bw": met.child_value("wingspan", "FT", 0.0),
        "cbar": met.child_value("chord", "FT", 0.0), "iw": met.child_value("wing_incidence", "RAD", 0.0),
        "Sh": met.child_value("htailarea", "FT2", 0.0), "lh": met.child_value("htailarm", "FT", 0.0),
        "Sv": met.child_value("vtailarea", "FT2", 0.0), "lv": met.child_value("vtailarm", "FT", 0.0),
    }  # fmt: skip
    rp = np.zeros(3)
    for loc in met.find_all("location"):
        if loc.attrib.get("name") == "AERORP":
            rp = np.array(loc.triplet("IN"))
    prop = root.find("propulsion")
    engines: list[EngineDef] = []
    tanks: list[tuple[Element, float]] = []
    if prop is not None:
        for c in prop.children:
            if c.name not in ("engine", "tank", "dump-rate", "refuel-rate", "property", "documentation"):
                raise c.error(f"unsupported element <{c.name}> in <propulsion>")
        dirs = _engine_dir(path)
        for eng in prop.find_all("engine"):
            ref = eng.attrib.get("file", "")
            if ref and not any((d / f"{ref}.xml").is_file() or (d / ref).is_file() for d in dirs):
                raise eng.error(f"engine file '{ref}.xml' not found in {[str(d) for d in dirs]}")
        engines = load_engines(prop, dirs or [path.parent])
        for t in prop.find_all("tank"):
            contents = t.child_value("contents", "LBS", 0.0)
            capacity = t.child_value("capacity", "LBS", 0.0)
            tanks.append((t, min(contents, capacity) if capacity > 0 else contents))
    declared: dict[str, float] = {}
    for holder in (root, aero, *(p for p in [prop] if p is not None)):
        for pr in holder.find_all("property"):
            declared[normalize(pr.text)] = float(pr.attrib.get("value", "0") or 0)
    return Aircraft(path, root.attrib.get("name", path.stem), metrics, rp, mb, tanks, aero, engines, declared, _fcs_components(root, path))


def _fcs_components(root: Element, path: Path) -> tuple[Element, ...]:
    """The components (in file order) of the aircraft's ``<flight_control>``, ``<autopilot>`` and
    ``<system>`` sections, inline or in their ``file`` (beside the aircraft, in ``Systems/`` or in
    the jsbsim package's ``systems/``); files that cannot be read are skipped (only the surface
    limits come from here)."""
    pkg = _jsbsim_root()
    dirs = [path.parent, path.parent / "Systems", *([pkg / "systems"] if pkg is not None else [])]
    out: list[Element] = []
    for sec in root.children:
        if sec.name not in ("flight_control", "autopilot", "system"):
            continue
        ref = sec.attrib.get("file", "").strip()
        if ref:
            found = next((d / n for d in dirs for n in (ref, f"{ref}.xml") if (d / n).is_file()), None)
            try:
                sec = parse_file(found) if found is not None else sec
            except ModelError:
                continue
        for channel in sec.find_all("channel"):
            out.extend(channel.children)
    return tuple(out)


_DEFAULT_ZERO = re.compile(r"^(fcs|gear|systems)/")
# FCS signals of the primary surfaces that are not the mapped positions (normalized positions,
# commands, SAS sums): holding them at 0 would silently remove a control, so they are errors
_SURFACE_SIGNAL = re.compile(r"^fcs/.*(elevator|aileron|rudder|stabilator|elevon|ruddervator)")


def _equations(
    ac: Aircraft, params: dict[str, float], extra: tuple[str, ...] = ()
) -> tuple[ca.SX, ca.SX, list[str], ca.SX, ca.SX, ca.Function, dict[str, float], dict[str, tuple[float, float]], MassProperties]:
    """SX expressions ``xdot(x, u)`` and ``y(x, u)`` with the state names and used parameters.

    Also returns a diagnostics function of ``(x, u, adot, bdot)`` with the explicit-rate body
    accelerations, forces and moments (for tests against JSBSim, which takes these rates from its
    previous time step) and the table ranges seen.
    """
    engine_states = _engine_state_names(ac)
    states = [*STATES_BASE, *(n for n, _, _ in engine_states)]
    x = ca.SX.sym("x", len(states))
    u = ca.SX.sym("u", len(INPUTS))
    adot, bdot = ca.SX.sym("adot"), ca.SX.sym("bdot")
    clsq = ca.SX.sym("clsq")  # aero/cl-squared: JSBSim's previous-step lift coefficient, squared
    vt, alpha, beta, phi, theta, psi, p, q, r, _n, _e, h = (x[i] for i in range(12))
    throttle, de, da, dr = (u[i] for i in range(4))
    used: dict[str, float] = {}

    # mass properties with the (possibly overridden) tank contents
    tanks = []
    for i, (t, contents) in enumerate(ac.tanks):
        key = normalize(f"propulsion/tank[{i}]/contents-lbs")  # tank 0 is propulsion/tank/contents-lbs
        c = float(params.get(key, contents))
        used[key] = c
        tanks.append((t, c))
    mp = mass_properties(ac.mass_balance, tanks)
    m = ac.metrics

    # air data and velocities (FGAuxiliary), no wind
    T, P, rho, a = atm.air_data(h)
    cb = ca.cos(beta)
    U, V, W = vt * ca.cos(alpha) * cb, vt * ca.sin(beta), vt * ca.sin(alpha) * cb
    uvw = ca.vertcat(U, V, W)
    pqr = ca.vertcat(p, q, r)
    qbar = 0.5 * rho * vt * vt
    mach = vt / a
    h_dot = U * ca.sin(theta) - V * ca.sin(phi) * ca.cos(theta) - W * ca.cos(phi) * ca.cos(theta)
    rp_body = structural_to_body(ac.rp, mp.cg)
    vmac_z = -ca.sin(theta) * rp_body[0] + ca.sin(phi) * ca.cos(theta) * rp_body[1] + ca.cos(phi) * ca.cos(theta) * rp_body[2]
    known: dict[str, Any] = {
        "aero/alpha-rad": alpha, "aero/alpha-deg": alpha / _D2R, "aero/beta-rad": beta, "aero/beta-deg": beta / _D2R,
        "aero/mag-beta-rad": ca.fabs(beta), "aero/mag-beta-deg": ca.fabs(beta) / _D2R,
        "aero/qbar-psf": qbar, "aero/qbarUW-psf": 0.5 * rho * (U * U + W * W), "aero/qbarUV-psf": 0.5 * rho * (U * U + V * V),
        "aero/qbar-area": m["Sw"] * qbar, "aero/cl-squared": clsq,
        "aero/Re": vt * m["cbar"] / (atm.VISCOSITY_BETA * T**1.5 / (atm.SUTHERLAND + T) / rho), "aero/bi2vel": m["bw"] / (2 * vt), "aero/ci2vel": m["cbar"] / (2 * vt),
        "aero/alpha-wing-rad": alpha + m["iw"],
        "aero/alphadot-rad_sec": adot, "aero/alphadot-deg_sec": adot / _D2R,
        "aero/betadot-rad_sec": bdot, "aero/betadot-deg_sec": bdot / _D2R,
        "aero/h_b-cg-ft": h / m["bw"], "aero/h_b-mac-ft": (h - vmac_z) / m["bw"],
        "velocities/vt-fps": vt, "velocities/mach": mach, "velocities/machU": U / a,
        "velocities/u-aero-fps": U, "velocities/v-aero-fps": V, "velocities/w-aero-fps": W,
        "velocities/u-fps": U, "velocities/v-fps": V, "velocities/w-fps": W,
        "velocities/p-aero-rad_sec": p, "velocities/q-aero-rad_sec": q, "velocities/r-aero-rad_sec": r,
        "velocities/p-rad_sec": p, "velocities/q-rad_sec": q, "velocities/r-rad_sec": r,
        "velocities/h-dot-fps": h_dot, "velocities/ve-fps": ca.sqrt(2 * qbar / atm.RHO_SL),
        "velocities/ve-kts": ca.sqrt(2 * qbar / atm.RHO_SL) / 1.6878098571,
        "attitude/phi-rad": phi, "attitude/theta-rad": theta, "attitude/psi-rad": psi,
        "attitude/roll-rad": phi, "attitude/pitch-rad": theta, "attitude/heading-true-rad": psi,
        "position/h-sl-ft": h, "position/h-agl-ft": h, "position/h-sl-meters": h * 0.3048,
        "atmosphere/rho-slugs_ft3": rho, "atmosphere/P-psf": P, "atmosphere/T-R": T, "atmosphere/a-fps": a,
        "atmosphere/density-altitude": atm.density_altitude(rho),
        "atmosphere/sigma": rho / atm.RHO_SL, "atmosphere/delta": P / atm.P_SL, "atmosphere/theta": T / atm.T_SL,
        "metrics/Sw-sqft": m["Sw"], "metrics/bw-ft": m["bw"], "metrics/cbarw-ft": m["cbar"], "metrics/iw-rad": m["iw"],
        "metrics/iw-deg": m["iw"] / _D2R, "metrics/Sh-sqft": m["Sh"], "metrics/lh-ft": m["lh"], "metrics/Sv-sqft": m["Sv"],
        "metrics/lv-ft": m["lv"],
        "metrics/lh-norm": m["lh"] / m["cbar"] if m["cbar"] else 0.0, "metrics/lv-norm": m["lv"] / m["cbar"] if m["cbar"] else 0.0,
        "metrics/vbarh-norm": m["lh"] * m["Sh"] / (m["cbar"] * m["Sw"]) if m["cbar"] and m["Sw"] else 0.0,
        "metrics/vbarv-norm": m["lv"] * m["Sv"] / (m["bw"] * m["Sw"]) if m["cbar"] and m["Sw"] else 0.0,
        "metrics/aero-rp-x-in": ac.rp[0], "metrics/aero-rp-y-in": ac.rp[1], "metrics/aero-rp-z-in": ac.rp[2],
        "inertia/weight-lbs": mp.weight, "inertia/mass-slugs": mp.mass,
        "inertia/cg-x-in": mp.cg[0], "inertia/cg-y-in": mp.cg[1], "inertia/cg-z-in": mp.cg[2],
    }  # fmt: skip
    surfaces = {"elevator": de, "aileron": da, "rudder": dr}
    for inp, props_ in INPUT_PROPERTIES.items():
        for name, factor in props_.items():
            known[name] = factor * surfaces[inp]
    for name, (inp, factor) in _MAGNITUDES.items():
        known[name] = factor * ca.fabs(surfaces[inp])
    for k in range(max(1, len(ac.engines))):
        known[f"fcs/throttle-pos-norm[{k}]"] = throttle
    for name, value in ac.declared.items():
        known[name] = ca.SX(float(params.get(name, value)))
        used[name] = float(params.get(name, value))
    aero_def = AeroDef(ac.aero)
    stall = ca.SX(0.0) if aero_def.hysteresis is None else ca.if_else(alpha > aero_def.hysteresis[1], 1.0, 0.0)
    known["aero/stall-hyst-norm"] = stall

    def fallback(name: str, where: Element) -> ca.SX:
        if name in params:
            used[name] = float(params[name])
            return ca.SX(float(params[name]))
        if _SURFACE_SIGNAL.match(name):
            scale_key = f"{name}/per-deg"
            if scale_key in params:
                # the user's scale of this FCS signal in deg of the surface input
                used[scale_key] = float(params[scale_key])
                surf = "rudder" if "rudder" in name else "aileron" if ("aileron" in name or "elevon" in name) else "elevator"
                sign = -1.0 if "right-aileron" in name else 1.0
                return sign * used[scale_key] * surfaces[surf]
            raise where.error(
                f"property '{name}' is a signal of the aircraft's FCS for a primary surface; the import maps the "
                "surface inputs to fcs/elevator-pos-rad, fcs/aileron-pos-rad (left/right, effective), fcs/rudder-pos-rad; "
                f"give its value per deg of the surface input as [model] parameters = {{ \"{scale_key}\" = ... }}"
            )
        if _DEFAULT_ZERO.match(name) and not name.endswith("-cmd-norm"):
            used[name] = 0.0
            return ca.SX(0.0)
        hint = ""
        if name.startswith(("accelerations/", "forces/", "moments/")):
            hint = " (it depends on the accelerations or forces of the previous time step)"
        raise where.error(f"property '{name}' is not supported by the schedgen JSBSim import{hint}; "
                          f"give it a constant value with [model] parameters = {{ \"{name}\" = ... }}")  # fmt: skip

    props = Properties(known, fallback)
    ranges = props.table_ranges

    # propulsion first: its thrust may be read by the aerodynamics
    p_total = atm.total_pressure(mach, P)
    mixture_sl = float(params.get("mixture", 1.0))
    if any(e.kind == "piston_engine" for e in ac.engines):
        used["mixture"] = mixture_sl
    mixture = mixture_sl * P / atm.P_SL
    flight = Flight(uvw=uvw, pqr=pqr, rho=rho, p=P, T=T, a=a, p_total=p_total, cg=mp.cg, throttle=throttle, mixture=mixture)
    f_prop, m_prop = ca.SX.zeros(3), ca.SX.zeros(3)
    thrust_total: ca.SX = ca.SX(0.0)
    state_dots: list[ca.SX] = []
    index = {n: i for i, n in enumerate(states)}
    warned: set[Path] = set()
    for e in ac.engines:
        for f in e.engine.find_all("function"):
            fname = f.attrib.get("name", "")
            key = f"propulsion/engine[{e.index}]/{fname}" if "/" not in fname else fname.replace("#", str(e.index))
            props.functions[normalize(key)] = (f, str(e.index))
        own = [x[index[n]] for n, eng, _ in engine_states if eng is e]
        rev_key = normalize(f"propulsion/engine[{e.index}]/reverser-angle-rad")
        reverser = float(params.get(rev_key, 0.0))
        if e.kind == "turbine_engine":
            used[rev_key] = reverser
        advance, blade = 1.0, None
        if e.constant_speed:
            adv_key = normalize(f"fcs/advance-cmd-norm[{e.index}]")
            advance = used[adv_key] = float(params.get(adv_key, 1.0))
        elif e.variable_pitch:
            blade_key = normalize(f"propulsion/engine[{e.index}]/blade-angle")
            blade = used[blade_key] = float(params.get(blade_key, e.thruster.child_value("minpitch", None, 0.0)))
        fb, mb, dots, thrust = engine_forces(e, flight, props, own, reverser, advance, blade)
        if e.kind == "piston_engine" and e.params["maxmp"] > MAXMP_UNBOOSTED and e.engine.file not in warned:
            warned.add(e.engine.file)  # once per engine file, not per engine
            _warn_capped_manifold(e, x, u, [index[n] for n, eng, _ in engine_states if eng is e])
        f_prop, m_prop = f_prop + fb, m_prop + mb
        thrust_total = thrust_total + thrust
        props.known[normalize(f"propulsion/engine[{e.index}]/thrust-lbs")] = thrust
        if e.kind == "turbine_engine":
            props.known[rev_key] = ca.SX(reverser)
        for key, expr in e.outputs.items():
            props.known[normalize(f"propulsion/engine[{e.index}]/{key}")] = expr
        if own:
            props.known[normalize(f"propulsion/engine[{e.index}]/propeller-rpm")] = own[0]
            props.known[normalize(f"propulsion/engine[{e.index}]/engine-rpm")] = own[0] * e.thruster.child_value("gearratio", None, 1.0)
            state_dots.extend(dots)

    load_aero(ac.aero, props)
    f_aero, m_aero = aero_forces(aero_def, props, alpha, beta, rp_body, m["cbar"])
    cl2: ca.SX = ca.SX(0.0)
    if ca.depends_on(ca.vertcat(f_aero, m_aero), clsq):
        # continuous-time limit of JSBSim's previous-step CL^2: exact when the lift does not use it
        lift = aero_lift(aero_def, props, alpha, beta, f_aero)
        if ca.depends_on(lift, clsq):
            raise ac.aero.error("the lift depends on aero/cl-squared (JSBSim's previous-step lift); this loop is not supported")
        cl2 = (lift / (qbar * m["Sw"])) ** 2

    # rigid body (FGAccelerations on a flat, non-rotating Earth)
    force = f_aero + f_prop
    moment = m_aero + m_prop
    J = ca.DM(mp.inertia)
    Jinv = ca.DM(np.linalg.inv(mp.inertia))
    sth, cth, sph, cph, sps, cps = ca.sin(theta), ca.cos(theta), ca.sin(phi), ca.cos(phi), ca.sin(psi), ca.cos(psi)
    g_body = G0 * ca.vertcat(-sth, sph * cth, cph * cth)

    def cross(a_: ca.SX, b_: ca.SX) -> ca.SX:
        return ca.vertcat(a_[1] * b_[2] - a_[2] * b_[1], a_[2] * b_[0] - a_[0] * b_[2], a_[0] * b_[1] - a_[1] * b_[0])

    uvw_dot = force / mp.mass + g_body - cross(pqr, uvw)
    pqr_dot = ca.mtimes(Jinv, moment - cross(pqr, ca.mtimes(J, pqr)))
    ud, vd, wd = uvw_dot[0], uvw_dot[1], uvw_dot[2]
    muw = U * U + W * W
    vt_dot = (U * ud + V * vd + W * wd) / vt
    alpha_dot = (U * wd - W * ud) / muw
    beta_dot = (vd * vt - V * vt_dot) / (vt * ca.sqrt(muw))
    qs_rc = q * sph + r * cph
    phi_dot = p + sth / cth * qs_rc
    theta_dot = q * cph - r * sph
    psi_dot = qs_rc / cth
    north_dot = U * cth * cps + V * (sph * sth * cps - cph * sps) + W * (cph * sth * cps + sph * sps)
    east_dot = U * cth * sps + V * (sph * sth * sps + cph * cps) + W * (cph * sth * sps - sph * cps)
    xdot_explicit = ca.vertcat(vt_dot, alpha_dot, beta_dot, phi_dot, theta_dot, psi_dot, pqr_dot, north_dot, east_dot, h_dot, *state_dots)

    # the model's own CL^2 (the diagnostics keep it an input, as JSBSim's previous-step value)
    xdot_m, force_m = ca.substitute(xdot_explicit, clsq, cl2), ca.substitute(force, clsq, cl2)
    # alphadot / betadot: the continuous-time limit of JSBSim's previous-step rates
    rates = ca.vertcat(adot, bdot)
    F = ca.vertcat(xdot_m[1], xdot_m[2])
    if ca.depends_on(F, rates):
        Jr = ca.jacobian(F, rates)
        if not ca.depends_on(Jr, rates):
            # affine (the usual CLadot, Cmadot terms): solved exactly
            F0 = ca.substitute(F, rates, ca.DM.zeros(2))
            sol = _solve2(ca.DM.eye(2) - Jr, F0)
        else:
            # non-linear (e.g. a cl-squared drag of a lift with an alphadot term): Newton's method
            # on z = F(z) from z = F(0), unrolled; the aero rate terms are small (|dF/dz| ~ 1e-2),
            # so 4 steps reach rounding (checked in the tests by the fixed-point residual)
            Ffun = ca.Function("rates_fixed_point", [x, u, rates], [F, Jr])
            z = ca.substitute(F, rates, ca.DM.zeros(2))
            for _ in range(4):
                Fz, Jz = Ffun(x, u, z)
                z = z - _solve2(ca.DM.eye(2) - Jz, z - Fz)
            sol = z
    else:
        sol = F  # the rates enter only the moments (or nothing): they are explicit
    xdot = ca.substitute(xdot_m, rates, sol)
    force_s, thrust_s = ca.substitute(force_m, rates, sol), ca.substitute(thrust_total, rates, sol)

    values = ca.vertcat(*[props.get(name, ac.aero) for name in extra]) if extra else ca.SX.zeros(0)
    diagnostics = ca.Function(
        "jsbsim_diagnostics", [x, u, adot, bdot, clsq],
        [uvw_dot, pqr_dot, f_aero, m_aero, f_prop, m_prop, xdot_explicit, values, cl2],
        ["x", "u", "adot", "bdot", "cl_squared"],
        ["uvw_dot", "pqr_dot", "f_aero", "m_aero", "f_prop", "m_prop", "xdot", "properties", "model_cl_squared"],
    )  # fmt: skip
    gamma = ca.asin(ca.fmin(1, ca.fmax(-1, h_dot / vt)))
    y = ca.vertcat(
        -force_s[2] / (mp.mass * G0), force_s[1] / (mp.mass * G0), force_s[0] / (mp.mass * G0),
        p * ca.cos(alpha) + r * ca.sin(alpha), r * ca.cos(alpha) - p * ca.sin(alpha), mach, qbar, gamma, thrust_s,
    )  # fmt: skip
    return x, u, states, xdot, y, diagnostics, used, ranges, mp


class EnginePowerWarning(UserWarning):
    """An engine of the aircraft makes much less than its rated power, as it does in JSBSim."""


def _warn_capped_manifold(e: EngineDef, x: ca.SX, u: ca.SX, own: list[int]) -> None:
    """Warn of a piston engine whose ``<maxmp>`` needs a supercharger it does not define.

    JSBSim's ``FGPiston`` sizes the fuel consumption (ISFC) for ``<maxmp>`` and then limits the
    manifold pressure to 29.9 inHg, so such an engine makes about ``29.9 / maxmp`` of the power
    its ``<maxhp>`` promises (the B-17's R-1820-97: 48 inHg, 626 of 1200 hp at sea level); the
    import reproduces it, and the aircraft may trim nowhere ('insufficient thrust'). The warning
    gives the full-throttle power at sea level and maxrpm, and what to change.
    """
    import warnings

    maxrpm = e.engine.child_value("maxrpm", None, 2800.0)
    gear = max(e.thruster.child_value("gearratio", None, 1.0), 0.001)
    x0 = np.zeros(x.numel())
    x0[0] = 1.0  # ft/s: static, but a finite airspeed for the air data
    x0[own[0]] = maxrpm / gear
    if len(own) > 1:
        x0[own[1]] = e.thruster.child_value("minpitch", None, 0.0)
    u0 = np.zeros(u.numel())
    u0[0] = 1.0
    hp = float(ca.Function("sl_power", [x, u], [e.outputs["power-hp"]])(x0, u0))
    file = e.engine.file.name
    maxhp = e.engine.child_value("maxhp", "HP", 200.0)
    warnings.warn(
        f"jsbsim: {file}: <maxmp> {e.params['maxmp']:g} inHg needs a supercharger the engine does not define "
        f"(<numboostspeeds>): JSBSim sizes its fuel consumption for {e.params['maxmp']:g} inHg and limits the manifold "
        f"pressure to {MAXMP_UNBOOSTED} inHg: at full throttle, sea level and {maxrpm:g} rpm it makes {hp:.0f} of its "
        f"<maxhp> {maxhp:g} hp, as in JSBSim, and less aloft, so the aircraft may trim nowhere ('insufficient thrust'); "
        f"for its rated power use a copy of the aircraft XML with a copy of {file} at <maxmp> {MAXMP_UNBOOSTED} in "
        "Engines/ beside it (README: JSBSim aircraft)",
        EnginePowerWarning,
        stacklevel=2,
    )


def _solve2(A: ca.SX, b: ca.SX) -> ca.SX:
    """``A^-1 b`` for a 2x2 system, written out (keeps the SX graph free of a linear solver)."""
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return ca.vertcat((A[1, 1] * b[0] - A[0, 1] * b[1]) / det, (A[0, 0] * b[1] - A[1, 0] * b[0]) / det)


def _parameter_key(name: str) -> str:
    """Canonical property name of a parameter: ``fcs.flap-pos-deg`` (the spelling for a grid axis,
    since HDF5 names cannot hold ``/``) is ``fcs/flap-pos-deg``; ``[0]`` indices are dropped."""
    if "/" not in name and "." in name:
        name = name.replace(".", "/")
    return normalize(name) if "/" in name else name


def build(aircraft: str, base_dir: Path | str | None = None, **parameters: float) -> Model:
    """Build the schedgen model of a JSBSim aircraft (see :func:`build_with_diagnostics`)."""
    return build_with_diagnostics(aircraft, base_dir, (), **parameters)[0]


def build_with_diagnostics(
    aircraft: str, base_dir: Path | str | None = None, properties: tuple[str, ...] = (), **parameters: float
) -> tuple[Model, ca.Function, MassProperties]:
    """Build the schedgen model of a JSBSim aircraft, with its diagnostics function.

    Parameters
    ----------
    aircraft : str
        Name of an aircraft of the installed jsbsim package (``"c172x"``) or path to its XML.
    base_dir : Path, optional
        Directory a relative path is taken from.
    properties : tuple of str, optional
        JSBSim property names (e.g. ``aero/coefficient/CLalpha``) whose values the diagnostics
        function also returns, as its output ``properties``.
    **parameters : float
        ``mixture`` (piston engines), tank contents ``propulsion/tank[i]/contents-lbs`` and fixed
        values of FCS-driven properties (e.g. ``fcs/flap-pos-deg``), see the module docstring.

    Returns
    -------
    model : Model
    diagnostics : casadi.Function
        ``(x, u, adot, bdot, cl_squared) -> (uvw_dot, pqr_dot, f_aero, m_aero, f_prop, m_prop,
        xdot, properties, model_cl_squared)``: body accelerations (ft/s^2, rad/s^2), aerodynamic and
        propulsive body forces (lbf) and moments about the c.g. (lbf ft), the state derivative and
        the values of ``properties``, with the alpha and beta rates and ``aero/cl-squared`` given
        (JSBSim takes them from its previous step); the last output is the model's own CL^2 at
        those rates.
    mass : MassProperties

    Raises
    ------
    ModelError
        For a missing file, an unsupported XML construct (one line naming the element and the
        file) or a property the import cannot supply.
    """
    path = find_aircraft(aircraft, Path(base_dir) if base_dir is not None else None)
    ac = load_aircraft(path)
    if not ac.engines:
        raise ModelError(f"jsbsim: {path}: the aircraft has no engine; gliders are not supported (the trim balances drag with thrust)")
    params: dict[str, float] = {}
    for k, v in parameters.items():
        try:
            value = float(v)
        except (TypeError, ValueError):
            raise ModelError(f"model.parameters.{k}: expected a number, got {v!r}") from None
        if not math.isfinite(value):
            raise ModelError(f"model.parameters.{k}: {value} is not a finite number")
        params[_parameter_key(k)] = value
    x, u, states, xdot, y, diagnostics, used, ranges, mp = _equations(ac, params, tuple(properties))
    unused = [k for k in params if k not in used]
    if unused:
        raise ModelError(f"model.parameters: {unused} are not used by JSBSim aircraft '{aircraft}'; it uses {sorted(used)}")
    dynamics = ca.Function("jsbsim_dynamics", [x, u], [xdot], ["x", "u"], ["xdot"])
    outputs = ca.Function("jsbsim_outputs", [x, u], [y], ["x", "u"], ["y"])
    for name, col in (("elevator", 1), ("aileron", 2), ("rudder", 3), ("throttle", 0)):
        if not ca.depends_on(xdot, u[col]):
            props = sorted(INPUT_PROPERTIES.get(name, {"fcs/throttle-pos-norm": 1.0}))
            raise ModelError(f"jsbsim: {path}: input '{name}' has no effect: the aircraft reads none of {props}")

    throttle_hi = 1.0
    throttle_lo = 0.0
    for e in ac.engines:
        if e.kind == "turbine_engine" and e.params.get("augmented") == 1.0 and e.params.get("augmethod") == 2.0:
            throttle_hi = 2.0
        if e.kind == "piston_engine":
            throttle_lo = max(throttle_lo, e.engine.child_value("minthrottle", None, 0.0))
            throttle_hi = min(throttle_hi, e.engine.child_value("maxthrottle", None, 1.0))
    limits = _surface_limits(ac, {k: v for k, v in used.items() if k.endswith("/per-deg")})
    input_limits = {"throttle": (throttle_lo, throttle_hi), **limits}

    validity: dict[str, tuple[float, float]] = {}
    for key, state, scale in (("aero/alpha-rad", "alpha", 1.0), ("aero/alpha-deg", "alpha", _D2R), ("aero/beta-rad", "beta", 1.0),
                              ("aero/beta-deg", "beta", _D2R), ("velocities/mach", "mach", 1.0)):  # fmt: skip
        if key in ranges:
            lo, hi = ranges[key][0] * scale, ranges[key][1] * scale
            if state in validity:
                lo, hi = min(lo, validity[state][0]), max(hi, validity[state][1])
            validity[state] = (lo, hi)
    engine_states = _engine_state_names(ac)
    units = dict(_UNITS)
    long_names = dict(_LONG)
    for name, e, kind in engine_states:
        if kind == "rpm":
            validity[name] = (0.8 * e.engine.child_value("idlerpm", None, 600.0), math.inf)
            units[name] = "rev/min"
            long_names[name] = f"propeller speed (propulsion/engine[{e.index}]/propeller-rpm)"
        else:
            validity[name] = (e.thruster.child_value("minpitch", None, 0.0), e.thruster.child_value("maxpitch", None, 0.0))
            units[name] = "deg"
            long_names[name] = f"governed propeller blade angle (propulsion/engine[{e.index}]/blade-angle)"

    governed = {}
    for e in ac.engines:
        if e.constant_speed:
            adv = used[normalize(f"fcs/advance-cmd-norm[{e.index}]")]
            lo_rpm, hi_rpm = e.thruster.child_value("minrpm"), e.thruster.child_value("maxrpm")
            governed[e.index] = lo_rpm + (hi_rpm - lo_rpm) * adv
    pistons_only = bool(ac.engines) and all(e.kind == "piston_engine" for e in ac.engines)
    trim = _trim_formulation(states, engine_states, input_limits, validity, governed, pistons_only)
    for k in used:
        units.setdefault(k, _property_unit(k))
        long_names.setdefault(k, f"JSBSim property {k}, held fixed (the FCS is bypassed)")
    model = Model(
        name=f"jsbsim:{aircraft}",
        states=states,
        inputs=list(INPUTS),
        outputs=list(OUTPUTS),
        units=units,
        dynamics=dynamics,
        output_function=outputs,
        input_limits=input_limits,
        validity=validity,
        trim=trim,
        parameters=dict(used),
        long_names=long_names,
        airspeed_unit="ft/s",
        altitude_unit="ft",
        citation=f"JSBSim aircraft '{ac.name}' ({path.name}), imported from its XML by schedgen.models.jsbsim; JSBSim: jsbsim.org",
    )
    return model, diagnostics, mp


#: Surface limit (deg) where the aircraft's FCS states none for the property its aerodynamics reads.
DEFAULT_SURFACE_LIMIT = 30.0


def _number(el: Element | None) -> float | None:
    try:
        return None if el is None else float(el.text.strip())
    except ValueError:  # a property reference: not a fixed bound
        return None


def _fcs_interval(components: tuple[Element, ...], prop: str, depth: int = 0) -> tuple[float, float]:
    """The range of values the aircraft's FCS can write to ``prop``: interval arithmetic through the
    component that writes it (the last one, as JSBSim runs them in order): ``aerosurface_scale``
    ``range`` x ``gain``, ``pure_gain``, ``summer`` (signed inputs, ``bias``) and ``actuator``
    (follows its input, less half a hysteresis or dead-band width), each cut by its numeric
    ``clipto``; ``(-inf, inf)`` where unknown. Inputs are taken as independent (the c172x's
    ``0.5 (left - right)`` aileron reaches both actuators' opposite stops at once, as it does)."""
    inf = (-math.inf, math.inf)
    writer = None
    for c in components:
        outputs = [normalize(o.text) for o in c.find_all("output")]
        if prop in outputs or normalize(c.attrib.get("name", "")) == prop:
            writer = c
    if writer is None or depth > 8:
        return inf

    def of_input(el: Element) -> tuple[float, float]:
        text = el.text.strip()
        sign = -1.0 if text.startswith("-") else 1.0
        try:
            v = float(text)
            return (v, v)
        except ValueError:
            lo, hi = _fcs_interval(components, normalize(text.lstrip("-")), depth + 1)
            return (lo, hi) if sign > 0 else (-hi, -lo)

    def scaled(iv: tuple[float, float], k: float) -> tuple[float, float]:
        if k == 0.0:
            return (0.0, 0.0)
        a, b = iv[0] * k, iv[1] * k
        return (min(a, b), max(a, b))

    gain = _number(writer.find("gain"))
    k = 1.0 if gain is None else gain
    inputs = writer.find_all("input")
    if writer.name == "aerosurface_scale":
        rng = writer.find("range")
        lo, hi = (_number(rng.find("min")), _number(rng.find("max"))) if rng is not None else (None, None)
        iv = scaled((-1.0 if lo is None else lo, 1.0 if hi is None else hi), k)  # JSBSim's default range is -1..1
    elif writer.name == "pure_gain" and len(inputs) == 1 and (writer.find("gain") is None or gain is not None):
        iv = scaled(of_input(inputs[0]), k)
    elif writer.name == "summer" and inputs:
        bias = _number(writer.find("bias")) or 0.0
        ivs = [of_input(i) for i in inputs]
        iv = (sum(a for a, _ in ivs) + bias, sum(b for _, b in ivs) + bias)
    elif writer.name == "actuator" and len(inputs) == 1:
        # the output follows the input; a hysteresis or dead band keeps it half its width short
        # of the input's extremes, and a bias shifts it (FGActuator)
        shrink = 0.5 * ((_number(writer.find("hysteresis_width")) or 0.0) + (_number(writer.find("deadband_width")) or 0.0))
        bias = _number(writer.find("bias")) or 0.0
        lo, hi = of_input(inputs[0])
        iv = (lo + shrink + bias, hi - shrink + bias)
    else:
        iv = inf
    clip = writer.find("clipto")
    if clip is not None and clip.attrib.get("type", "") != "cyclic":
        lo, hi = _number(clip.find("min")), _number(clip.find("max"))
        iv = (max(iv[0], lo) if lo is not None else iv[0], min(iv[1], hi) if hi is not None else iv[1])
    return iv


#: unit of a JSBSim property by its name's suffix (JSBSim's naming convention)
_SUFFIX_UNITS = {"deg": "deg", "rad": "rad", "norm": "1", "lbs": "lb", "ft": "ft", "fps": "ft/s", "psf": "lbf/ft^2",
                 "rpm": "rev/min", "kts": "kt", "sec": "s", "slugs": "slug", "hp": "hp", "inhg": "inHg"}


def _property_unit(name: str) -> str:
    """Unit of a held JSBSim property from its suffix (``fcs/flap-pos-deg``: deg), ``1`` otherwise."""
    if name.endswith("/per-deg"):
        return "1/deg"
    base = re.sub(r"\[\d+\]$", "", name.rsplit("/", 1)[-1])
    if base == "blade-angle":  # FGPropeller's pitch, deg
        return "deg"
    return _SUFFIX_UNITS.get(base.rsplit("-", 1)[-1].lower(), "1") if "-" in base else "1"


def _surface_limits(ac: Aircraft, scales: dict[str, float] | None = None) -> dict[str, tuple[float, float]]:
    """Surface limits (deg): the travel the aircraft's own FCS allows on the position properties its
    aerodynamics reads (intersected over them; :func:`_fcs_interval`), +-30 deg where it states none.

    ``scales`` are the user's ``<property>/per-deg`` scales of normalized surface signals.
    """
    read = set()
    for el in ac.aero.iter():
        if el.name in ("property", "independentVar") and el.text.strip():
            read.add(normalize(el.text.strip().lstrip("-")))
    for name, (inp, _) in _MAGNITUDES.items():
        if name in read:
            read.add(name.replace("mag-", ""))
    factors = {inp: dict(props) for inp, props in INPUT_PROPERTIES.items()}
    for key, value in (scales or {}).items():
        prop = key[: -len("/per-deg")]
        surf = "rudder" if "rudder" in prop else "aileron" if ("aileron" in prop or "elevon" in prop) else "elevator"
        factors[surf][prop] = (-1.0 if "right-aileron" in prop else 1.0) * value
    limits = {}
    for inp, props in factors.items():
        lo, hi = -math.inf, math.inf
        for prop, factor in props.items():
            if prop not in read or factor == 0.0:
                continue
            iv = _fcs_interval(ac.fcs, prop)
            if not all(map(math.isfinite, iv)) and prop.endswith(("-pos-rad", "-pos-deg")):
                # JSBSim ties X-pos-rad and X-pos-deg to one position: the FCS may write the other
                other, scale = (prop[:-3] + "deg", _D2R) if prop.endswith("rad") else (prop[:-3] + "rad", 1.0 / _D2R)
                iv = tuple(v * scale for v in _fcs_interval(ac.fcs, other))
            a, b = (v / factor for v in iv)
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        lo = -DEFAULT_SURFACE_LIMIT if not math.isfinite(lo) else lo
        hi = DEFAULT_SURFACE_LIMIT if not math.isfinite(hi) else hi
        if not lo < hi:
            raise ModelError(f"jsbsim: {ac.file}: the FCS allows no travel of the {inp} ({lo:g} to {hi:g} deg)")
        limits[inp] = (lo, hi)
    return limits


def _engine_state_names(ac: Aircraft) -> list[tuple[str, EngineDef, str]]:
    """``(state name, engine, kind)`` of the engines' states: ``rpm`` and ``prop_pitch``, with an
    index suffix when several propellers have them."""
    own = [(e, kind) for e in ac.engines for kind in e.states]
    n_prop = sum(1 for e in ac.engines if e.states)
    out = []
    prop_no = {e.index: k for k, e in enumerate(x for x in ac.engines if x.states)}
    for e, kind in own:
        base = "rpm" if kind == "rpm" else "prop_pitch"
        out.append((base if n_prop == 1 else f"{base}{prop_no[e.index]}", e, kind))
    return out


_RPM_PER_DEG = 50.0  # scale of a saturated governor's trim variable (rev/min per unit)


def _trim_formulation(
    states: list[str], engine_states: list[tuple[str, EngineDef, str]], input_limits: dict[str, tuple[float, float]],
    validity: dict[str, tuple[float, float]], governed_rpm: dict[int, float], fold_throttle: bool = False,
) -> TrimFormulation:
    """Steady flight: free ``alpha, beta``, the inputs and the engine states; the attitude
    from the flight condition (SLJ Sec. 3.6, :func:`~schedgen.models.sixdof.attitude_from_condition`).

    A fixed-pitch propeller brings its speed ``rpm`` as a free variable (residual ``rpm``). A
    governed one brings one variable ``governor_*`` instead of its speed and blade angle, on the
    governor's equilibrium set: below 0 the blade is on its fine stop and the speed
    ``50 rpm`` per unit below the governed speed, between 0 and the blade range the speed is the
    governed one and the blade at ``minpitch + governor``, above it the blade is on its coarse stop
    and the speed above. The blade-angle rate is then zero by construction and only the speed's
    residual remains (a square system without the complementarity of the saturated governor).

    With ``fold_throttle`` (piston engines only) the free variable ``throttle`` is folded at full
    throttle, ``throttle = 1 - |1 - z|``: JSBSim's throttle impedance ``(1 - throttle)^2`` is
    symmetric about 1, so the trim's search, which reaches beyond the input limits, found the
    mirror image of a trim (pa28, J-3 Cub: "throttle 1.08 above limits: insufficient thrust" for a
    trim at 0.92). Folded, that root is the trim itself; the residual is always evaluated at the
    built input, so every root is a true trim.
    """
    free_extra: list[str] = []
    for n, e, kind in engine_states:
        if kind == "rpm":
            free_extra.append(n if not e.constant_speed else "governor" + n[len("rpm"):])
    n_free = 2 + len(INPUTS) + len(free_extra)
    z = ca.SX.sym("z", n_free)
    c = ca.SX.sym("c", len(CONDITION))
    altitude, airspeed, gamma, turn_rate, pitch_rate = (c[i] for i in range(len(CONDITION)))
    alpha, beta = z[0], z[1]
    uu = z[2 : 2 + len(INPUTS)]
    if fold_throttle:
        uu = ca.vertcat(1.0 - ca.fabs(1.0 - uu[0]), uu[1:])
    phi, theta, p, q, r = attitude_from_condition(alpha, beta, airspeed, gamma, turn_rate, pitch_rate, G0)
    engine_x: list[ca.SX] = []
    k = 2 + len(INPUTS)
    a_lo, a_hi = validity.get("alpha", (-0.2, 0.5))
    lo = [a_lo, -0.5, *(input_limits[n][0] for n in INPUTS)]
    hi = [a_hi, 0.5, *(input_limits[n][1] for n in INPUTS)]
    guess = [0.05, 0.0, 0.5 * (input_limits["throttle"][0] + input_limits["throttle"][1]), 0.0, 0.0, 0.0]
    for _, e, kind in engine_states:
        idle, top = e.engine.child_value("idlerpm", None, 600.0), e.engine.child_value("maxrpm", None, 2800.0)
        if kind == "rpm" and not e.constant_speed:
            engine_x.append(z[k])
            k += 1
            lo.append(0.8 * idle)
            hi.append(1.5 * top)
            guess.append(0.8 * top)
        elif kind == "rpm":
            s_ = z[k]
            k += 1
            pmin, pmax = e.thruster.child_value("minpitch", None, 0.0), e.thruster.child_value("maxpitch", None, 0.0)
            span = pmax - pmin
            req = governed_rpm[e.index]
            engine_x.append(req + _RPM_PER_DEG * (ca.fmin(s_, 0.0) + ca.fmax(s_ - span, 0.0)))
            engine_x.append(pmin + ca.fmin(ca.fmax(s_, 0.0), span))
            lo.append((0.8 * idle - req) / _RPM_PER_DEG)
            hi.append(span + (1.5 * top - req) / _RPM_PER_DEG)
            guess.append(0.5 * span)
    xs = [airspeed, alpha, beta, phi, theta, ca.SX(0), p, q, r, ca.SX(0), ca.SX(0), altitude, *engine_x]
    build_fn = ca.Function("trim_build", [z, c], [ca.vertcat(*xs), uu], ["z", "c"], ["x", "u"])
    return TrimFormulation(
        free=["alpha", "beta", *INPUTS, *free_extra],
        build=build_fn,
        residuals=["vt", "alpha", "beta", "p", "q", "r", *(n for n, _, kind in engine_states if kind == "rpm")],
        guess=np.asarray(guess, dtype=float),
        lower=np.asarray(lo, dtype=float),
        upper=np.asarray(hi, dtype=float),
    )
