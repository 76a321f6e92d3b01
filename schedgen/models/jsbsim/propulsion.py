"""JSBSim engines and thrusters as CasADi expressions (``FGTurbine``, ``FGPiston``, ``FGPropeller``).

Supported engines, each with the thruster JSBSim pairs it with:

* ``<turbine_engine>`` with a ``<direct>`` thruster (reverser angle: parameter
  ``propulsion/engine[i]/reverser-angle-rad``, default 0). The spools are taken **at equilibrium**:
  ``N2 = idle + throttle (max - idle)``, so ``thrust = (T_idle + (T_mil - T_idle) throttle^2)
  (1 - bleed)`` with the ``IdleThrust``/``MilThrust`` tables of Mach and density altitude — the
  formula JSBSim itself evaluates while trimming (``FGTurbine::Trim``). JSBSim's spool-up is a
  rate limiter (``Seek`` at a constant %/s), which has no linearization; it is not modelled. With
  ``<augmethod> 2`` a throttle between 1 and 2 blends in the ``AugThrust`` table (afterburner),
  as in JSBSim; with method 1 the afterburner switches on above 99 % throttle (JSBSim's switch,
  a discontinuity); augmentation by method 0 (a separate property, off by default) and water
  injection (off until commanded) are off.
* ``<piston_engine>`` (unboosted) with a fixed-pitch, variable-pitch (blade angle: parameter
  ``propulsion/engine[i]/blade-angle``, default ``minpitch``) or constant-speed ``<propeller>``
  (the governor's blade angle is a **state** ``prop_pitch``, driven at 1 deg/s per rpm of error
  towards ``minrpm + advance (maxrpm - minrpm)``, ``advance`` = parameter ``fcs/advance-cmd-norm``,
  default 1, and held at ``minpitch``/``maxpitch`` when the governor saturates, as ``FGPropeller``
  does; feathering and reverse are off). The propeller speed is a
  **state** (``rpm``, integrated from the torque balance ``(P_engine - P_required) / (I omega)``
  as ``FGPropeller::Calculate`` does); the manifold pressure is at its equilibrium (JSBSim's
  ``man-press-lag`` of about 1 s is neglected), the engine is running with both magnetos on, and
  the mixture is a parameter (see :mod:`schedgen.models.jsbsim.model`). Thrust, torque reaction,
  P-factor (shift of the thrust line) and the gyroscopic moment of the propeller are included.

Anything else (rockets, turboprops, electric motors, nozzles, rotors, boosted engines) raises a :class:`~schedgen.errors.ModelError` naming the element.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from schedgen.models.jsbsim.functions import Properties
from schedgen.models.jsbsim.mass import structural_to_body
from schedgen.models.jsbsim.xmlfile import Element, parse_file

__all__ = ["ENGINE_KINDS", "MAXMP_UNBOOSTED", "EngineDef", "Flight", "engine_forces", "load_engines"]

#: Engine element names the import understands.
ENGINE_KINDS = ("turbine_engine", "piston_engine")

_HP_FTLBS = 550.0  # hptoftlbssec
_PSF_PA = 47.88  # psftopa
_INHG_PA = 3386.38  # inhgtopa
_FT_M = 0.3048  # fttom
_IN3_M3 = (1.0 / 12.0) ** 3 / (1.0 / 0.3048**3)  # in3tom3
_STD_PRESSURE = 101320.73  # FGPiston's standard_pressure (Pa)
_R_AIR = 287.3  # FGPiston's gas constant (J/(kg K))


@dataclass
class EngineDef:
    """One engine of the aircraft: its definition, thruster definition and placement."""

    index: int
    kind: str
    engine: Element
    thruster: Element
    placement: Element  # the aircraft file's <thruster> element (location, orient, sense, ...)
    params: dict[str, float] = field(default_factory=dict)
    #: engine properties computed with the forces (``propulsion/engine[i]/NAME``), for the aero
    outputs: dict[str, ca.SX] = field(default_factory=dict)

    @property
    def has_rpm_state(self) -> bool:
        """Whether the engine brings a propeller-speed state."""
        return self.thruster.name == "propeller"

    @property
    def variable_pitch(self) -> bool:
        """A propeller whose blade angle can change (``minpitch`` != ``maxpitch``)."""
        t = self.thruster
        return t.name == "propeller" and t.child_value("minpitch", None, 0.0) != t.child_value("maxpitch", None, 0.0)

    @property
    def constant_speed(self) -> bool:
        """A governed propeller (JSBSim: ``<maxrpm>`` given, or ``<constspeed>`` 1)."""
        t = self.thruster
        if not self.variable_pitch:
            return False
        cs = 1.0 if t.find("maxrpm") is not None else 0.0
        return t.child_value("constspeed", None, cs) != 0.0

    @property
    def states(self) -> list[str]:
        """The engine's own states: ``rpm`` for a propeller, plus ``pitch`` for a governed one."""
        if not self.has_rpm_state:
            return []
        return ["rpm", "pitch"] if self.constant_speed else ["rpm"]


def _load_ref(el: Element, directories: Path | list[Path], what: str) -> Element:
    """The element a ``file=`` attribute names (``file.xml`` in the first of ``directories`` that
    has it, each file looked up on its own as JSBSim's ``FGPropulsion::FindFullPathName`` does),
    or ``el`` itself if inline."""
    ref = el.attrib.get("file")
    if ref is None:
        kids = [c for c in el.children if c.name not in ("location", "orient", "feed", "thruster", "sense", "p_factor", "pointing")]
        if len(kids) != 1:
            raise el.error(f"expected a 'file' attribute or one inline {what} definition")
        return kids[0]
    dirs = [directories] if isinstance(directories, Path) else list(directories)
    name = ref if ref.endswith(".xml") else ref + ".xml"
    path = next((d / name for d in dirs if (d / name).is_file()), None)
    if path is None:
        raise el.error(f"{what} file '{name}' does not exist in {', '.join(str(d) for d in dirs)}")
    return parse_file(path)


def load_engines(propulsion: Element, engine_dir: Path | list[Path]) -> list[EngineDef]:
    """Parse the ``<engine>`` elements of ``<propulsion>`` and their engine/thruster files.

    ``engine_dir`` is the directory, or the directories in search order, of the engine and
    thruster files; each file is taken from the first directory that has it (an aircraft's own
    ``Engines/`` may hold a modified engine file and leave its propeller to the package's).

    Raises
    ------
    ModelError
        For unsupported engine or thruster types, naming the element and the file.
    """
    out = []
    for i, eng in enumerate(propulsion.find_all("engine")):
        definition = _load_ref(eng, engine_dir, "engine")
        if definition.name not in ENGINE_KINDS:
            raise definition.error(f"engine type <{definition.name}> is not supported (supported: {', '.join(ENGINE_KINDS)})")
        placement = eng.find("thruster")
        if placement is None:
            raise eng.error("engine without a <thruster>")
        thruster = _load_ref(placement, engine_dir, "thruster")
        want = "direct" if definition.name == "turbine_engine" else "propeller"
        if thruster.name != want:
            raise thruster.error(f"a <{definition.name}> with a <{thruster.name}> thruster is not supported (expected <{want}>)")
        d = EngineDef(i, definition.name, definition, thruster, placement)
        (_check_turbine if d.kind == "turbine_engine" else _check_piston)(d)
        out.append(d)
    return out


def _check_turbine(d: EngineDef) -> None:
    e = d.engine
    p = d.params
    p["milthrust"] = e.child_value("milthrust", "LBS", 10000.0)
    p["maxthrust"] = e.child_value("maxthrust", "LBS", 10000.0)
    p["bleed"] = e.child_value("bleed", None, 0.0)
    p["augmented"] = e.child_value("augmented", None, 0.0)
    p["augmethod"] = e.child_value("augmethod", None, 0.0)
    p["idlen2"] = e.child_value("idlen2", None, 60.0)
    p["maxn2"] = e.child_value("maxn2", None, 100.0)
    names = {f.attrib.get("name", "") for f in e.find_all("function")}
    for needed in ("IdleThrust", "MilThrust") + (("AugThrust",) if p["augmented"] == 1.0 else ()):
        if needed not in names:
            raise e.error(f"turbine without a '{needed}' function")


#: FGPiston's limit on ``<maxmp>`` of an engine without supercharger (inHg)
MAXMP_UNBOOSTED = 29.9


def _check_piston(d: EngineDef) -> None:
    e, t = d.engine, d.thruster
    if e.find("numboostspeeds") is not None and e.child_value("numboostspeeds") > 0:
        raise e.error("boosted (supercharged) piston engines are not supported")
    # JSBSim sizes the fuel consumption (ISFC) for <maxmp> and then caps <maxmp> at 29.9 inHg: an
    # engine whose rated manifold pressure needs a supercharger it does not define (the B-17's
    # turbocharged R-1820-97: 48 inHg) makes only part of its <maxhp>, in JSBSim as here
    d.params["maxmp"] = e.child_value("maxmp", "INHG", 28.5)
    for tab in e.find_all("table"):
        if tab.attrib.get("name") not in ("MIXTURE", "COMBUSTION"):
            raise tab.error(f"unknown piston engine table '{tab.attrib.get('name')}'")
    if d.constant_speed and (t.find("maxrpm") is None or t.find("minrpm") is None):
        raise t.error("a constant-speed propeller needs <minrpm> and <maxrpm>")
    names = {tab.attrib.get("name", "") for tab in t.find_all("table")}
    for needed in ("C_THRUST", "C_POWER"):
        if needed not in names:
            raise t.error(f"propeller without a '{needed}' table")
    unknown = names - {"C_THRUST", "C_POWER", "CT_MACH", "CP_MACH"}
    if unknown:
        raise t.error(f"unknown propeller table '{min(unknown)}'")


@dataclass
class Flight:
    """The flight-condition expressions the engines need (JSBSim units: ft, s, lbf, slug, R)."""

    uvw: ca.SX  # body air velocity (ft/s)
    pqr: ca.SX  # body rates (rad/s)
    rho: ca.SX
    p: ca.SX  # static pressure (psf)
    T: ca.SX  # temperature (R)
    a: ca.SX  # speed of sound (ft/s)
    p_total: ca.SX  # pitot total pressure (psf)
    cg: np.ndarray  # structural c.g. (in)
    throttle: ca.SX
    mixture: ca.SX


def _orient(placement: Element) -> np.ndarray:
    """The thruster's body transform from ``<orient>`` roll/pitch/yaw (``FGForce::UpdateCustomTransformMatrix``)."""
    o = placement.find("orient")
    r = p = y = 0.0
    if o is not None:
        unit = o.attrib.get("unit", "RAD")
        from schedgen.models.jsbsim.xmlfile import to_unit

        vals = {}
        for k in ("roll", "pitch", "yaw"):
            c = o.find(k)
            vals[k] = 0.0 if c is None else to_unit(c.number(), unit, "RAD", c)
        r, p, y = vals["roll"], vals["pitch"], vals["yaw"]
    if placement.find("pointing") is not None:
        raise placement.find("pointing").error("<pointing> thrusters are not supported")  # type: ignore[union-attr]
    cp, sp, cr, sr, cy, sy = math.cos(p), math.sin(p), math.cos(r), math.sin(r), math.cos(y), math.sin(y)
    return np.array(
        [
            [cp * cy, sr * sp * cy - cr * sy, cr * cy * sp + sr * sy],
            [cp * sy, sr * sp * sy + cr * cy, cr * sy * sp - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def _location(placement: Element) -> np.ndarray:
    loc = placement.find("location")
    if loc is None:
        raise placement.error("thruster without a <location>")
    return np.array(loc.triplet("IN"))


def _cross(a: Any, b: Any) -> ca.SX:
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _internal_table(t: Element, name: str, x: ca.SX, y: ca.SX | None = None) -> ca.SX | None:
    """An ``<table name=... type="internal">`` of a thruster or engine: of ``x`` (1-D) or of
    ``(x, y)`` (2-D, rows ``x``, columns ``y``)."""
    from schedgen.models.jsbsim.functions import _numbers, _table2d

    for tab in t.find_all("table"):
        if tab.attrib.get("name") == name:
            data = tab.find("tableData")
            if data is None:
                raise tab.error("table without <tableData>")
            two_d = any(len(r) != 2 for r in _numbers(data))
            if two_d and y is None:
                raise tab.error(f"table {name} has two variables; this (fixed-pitch) propeller expects one")
            if not two_d and y is not None:
                raise tab.error(f"table {name} of a variable-pitch propeller needs the blade angle as its column variable")
            return _table2d(data, x, y, 2 if two_d else 1)
    return None


def engine_forces(
    d: EngineDef, flight: Flight, props: Properties, states: list[ca.SX], reverser: float = 0.0, advance: float = 1.0,
    blade: float | None = None,
) -> tuple[ca.SX, ca.SX, list[ca.SX], ca.SX]:
    """Body force (lbf), moment about the c.g. (lbf ft), engine-state derivatives and thrust.

    Parameters
    ----------
    d : EngineDef
    flight : Flight
    props : Properties
        Resolver for the engine's table functions (registered by the caller with prefix ``index``).
    states : list of casadi.SX
        The engine's states (:attr:`EngineDef.states`): propeller speed (rev/min) and, governed,
        blade angle (deg).
    reverser : float
        Thrust reverser angle (rad) of a direct thruster.
    advance : float
        Propeller lever of a governed propeller (0..1): governed speed ``minrpm + advance (maxrpm - minrpm)``.
    blade : float, optional
        Blade angle (deg) of a variable-pitch propeller without governor (default ``minpitch``).
    """
    T_b = _orient(d.placement)
    loc = _location(d.placement)
    if d.kind == "turbine_engine":
        thrust = math.cos(reverser) * _turbine_thrust(d, flight, props)  # FGThruster::Calculate
        f_b = ca.mtimes(ca.DM(T_b), ca.vertcat(thrust, 0, 0))
        r = structural_to_body(loc, flight.cg)
        return f_b, _cross(ca.DM(r), f_b), [], thrust
    t = d.thruster
    rpm = states[0]
    if d.constant_speed:
        pitch = states[1]
    elif d.variable_pitch:
        pitch = ca.SX(t.child_value("minpitch", None, 0.0) if blade is None else blade)
    else:
        pitch = None
    lo, hi = t.child_value("minpitch", None, 0.0), t.child_value("maxpitch", None, 0.0)
    blade_eff = None if pitch is None else ca.fmin(ca.fmax(pitch, lo), hi)  # the blade never passes its stops
    f_b, moment, rpm_dot, thrust = _piston_propeller(d, flight, rpm, T_b, loc, blade_eff)
    dots = [rpm_dot]
    if d.constant_speed:
        # FGPropeller::GetPowerRequired: the governor moves the blade at 1 deg/s per rpm of error
        rpm_req = t.child_value("minrpm") + (t.child_value("maxrpm") - t.child_value("minrpm")) * advance
        err = rpm - rpm_req
        # the blade stops at its limits (JSBSim clamps it): a saturated governor holds still
        assert pitch is not None
        stopped = ca.logic_or(ca.logic_and(pitch <= lo, err < 0), ca.logic_and(pitch >= hi, err > 0))
        dots.append(ca.if_else(stopped, 0.0, err))
    return f_b, moment, dots, thrust


def _turbine_thrust(d: EngineDef, flight: Flight, props: Properties) -> ca.SX:
    p = d.params
    pre = f"propulsion/engine[{d.index}]"
    idle = p["milthrust"] * props.get(f"{pre}/IdleThrust", d.engine)
    mil = (p["milthrust"] - idle) * props.get(f"{pre}/MilThrust", d.engine)
    thr = ca.fmin(flight.throttle, 1.0)
    thrust = (idle + mil * thr * thr) * (1.0 - p["bleed"])
    if p["augmented"] == 1.0 and p["augmethod"] == 1.0:
        # automatic afterburner: on above 99 % throttle with N2 above 97 % (a switch, as in JSBSim)
        n2 = p["idlen2"] + thr * (p["maxn2"] - p["idlen2"])
        on = ca.logic_and(thr > 0.99, n2 > 97.0)
        thrust = ca.if_else(on, p["maxthrust"] * props.get(f"{pre}/AugThrust", d.engine), thrust)
    if p["augmented"] == 1.0 and p["augmethod"] == 2.0:
        aug = ca.fmin(ca.fmax(flight.throttle - 1.0, 0.0), 1.0)
        thrust = thrust + (p["maxthrust"] * props.get(f"{pre}/AugThrust", d.engine) - thrust) * aug
    return thrust


def _piston_propeller(
    d: EngineDef, fl: Flight, rpm: ca.SX, T_b: np.ndarray, loc: np.ndarray, pitch: ca.SX | None
) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    e, t, pl = d.engine, d.thruster, d.placement
    # --- engine constants (FGPiston constructor defaults and file values)
    minmp = e.child_value("minmp", "INHG", 6.5)
    maxmp = e.child_value("maxmp", "INHG", 28.5)
    displacement = e.child_value("displacement", "IN3", 360.0)
    maxhp = e.child_value("maxhp", "HP", 200.0)
    friction_hp = e.child_value("static-friction", "HP", 1.5)
    cycles = e.child_value("cycles", None, 4.0)
    idlerpm = e.child_value("idlerpm", None, 600.0)
    maxrpm = e.child_value("maxrpm", None, 2800.0)
    isfc = e.child_value("bsfc", "LBS/HP*HR", -1.0)
    ve = e.child_value("volumetric-efficiency", None, 0.85)
    cr = e.child_value("compression-ratio", None, 8.5)
    stroke = e.child_value("stroke", "IN", 4.375)
    z_airbox = e.child_value("air-intake-impedance-factor", None, -999.0)
    ram_factor = e.child_value("ram-air-factor", None, 1.0)
    fmep_dyn = e.child_value("dynamic-fmep", "PA", 18400.0)
    fmep_static = e.child_value("static-fmep", "PA", 46500.0)
    peak_mps = e.child_value("peak-piston-speed", None, 100.0)
    displacement_si = displacement * _IN3_M3
    rated_mps = maxrpm * stroke / 360.0
    if isfc < 0:
        pmep0 = (29.92 - maxmp) * _INHG_PA * ve
        fmep0 = fmep_dyn * rated_mps * _FT_M + fmep_static
        hp_loss = (pmep0 + fmep0) * displacement_si * maxrpm / (cycles * 22371)
        isfc = (1.1 * displacement * maxrpm * ve * (maxmp / 29.92)) / (9411 * (maxhp + hp_loss - friction_hp))
    maxmp = min(maxmp, MAXMP_UNBOOSTED)
    min_map, max_map = minmp * _INHG_PA, maxmp * _INHG_PA
    if z_airbox < 0.0:
        ze0 = peak_mps / rated_mps
        z_airbox = _STD_PRESSURE * ze0 / max_map - ze0
    z_throttle = (peak_mps / ((idlerpm * stroke) / 360.0)) * (_STD_PRESSURE / min_map - 1.0) - z_airbox
    # --- engine state at this flight condition (FGPiston::Calculate, running, magnetos 3)
    gear = t.child_value("gearratio", None, 1.0)
    gear = max(gear, 0.001)
    engine_rpm = rpm * gear
    p_amb = fl.p * _PSF_PA
    p_ram = (fl.p_total * _PSF_PA - p_amb) * ram_factor + p_amb
    T_amb = fl.T / 1.8
    mps = engine_rpm * stroke / 360.0
    zt = (1.0 - fl.throttle) ** 2 * z_throttle
    ze = ca.if_else(mps > 0, peak_mps / mps, 999999.0)
    MAP = p_ram * ze / (ze + z_airbox + zt)  # equilibrium of the manifold-pressure lag
    pmep = (MAP - p_amb) * ve
    gam = 1.3
    mratio = ca.fmin(ca.if_else(MAP < 1.0, cr, p_amb / MAP), cr)
    ve_loss = (gam - 1.0) / gam + (cr - mratio) / (gam * (cr - 1.0))
    v_dot_air = displacement_si * (engine_rpm / 60.0) / 2.0 * ve * ve_loss
    m_dot_air = v_dot_air * MAP / (_R_AIR * T_amb)
    equivalence = 1.3 * fl.mixture * 101325.0 / p_amb
    m_dot_fuel = m_dot_air * equivalence / 14.7
    fuel_pph = m_dot_fuel * 2.2046 * 3600.0
    me = _mixture_table(e, equivalence / 14.7)
    fmep = -fmep_dyn * mps * _FT_M - fmep_static
    ihp = fuel_pph / isfc * me - friction_hp
    pumping_hp = (pmep + fmep) * displacement_si * engine_rpm / (cycles * 22371)
    power = (ihp + pumping_hp) * _HP_FTLBS
    power = ca.if_else(engine_rpm <= 0.1, ca.fmax(power, 0.0), power)
    # --- propeller (FGPropeller::Calculate), fixed pitch
    ixx = max(t.child_value("ixx", "SLUG*FT2", 1e-6), 1e-6)
    diameter = max(t.child_value("diameter", "FT", 0.001), 0.001)
    ct_factor = t.child_value("ct_factor", None, 1.0)
    cp_factor = t.child_value("cp_factor", None, 1.0)
    sense = 1.0 if pl.child_value("sense", None, 1.0) >= 0.0 else -1.0
    p_factor = pl.child_value("p_factor", None, 0.0)
    sense_mult = -1.0 if float(t.attrib.get("version", "0") or 0) > 1.0 else 1.0
    r_prop = structural_to_body(loc, fl.cg)
    local_v = ca.mtimes(ca.DM(T_b.T), fl.uvw + _cross(fl.pqr, ca.DM(r_prop)))
    vel = local_v[0]
    rps = rpm / 60.0
    area = 0.25 * diameter * diameter * math.pi
    vtip = rps * diameter * math.pi
    tip_mach = ca.sqrt(vtip * vtip + vel * vel) / fl.a
    J = ca.if_else(rps > 0.01, vel / (diameter * rps), vel / diameter)
    ct_table, cp_table = _internal_table(t, "C_THRUST", J, pitch), _internal_table(t, "C_POWER", J, pitch)
    assert ct_table is not None and cp_table is not None  # checked by load_engines
    ct = ct_table * ct_factor
    ct_mach = _internal_table(t, "CT_MACH", tip_mach)
    if ct_mach is not None:
        ct = ct * ct_mach
    thrust = ct * rps * rps * diameter**4 * fl.rho
    cp = cp_table * cp_factor
    cp_mach = _internal_table(t, "CP_MACH", tip_mach)
    if cp_mach is not None:
        cp = cp * cp_mach
    local_rps = ca.fmax(rps, 0.01)
    power_required = cp * local_rps**3 * diameter**5 * fl.rho
    omega = rps * 2.0 * math.pi
    excess_torque = ca.if_else(omega > 0.01, (power - power_required) / omega, power - power_required)
    rpm_dot = excess_torque / ixx / (2.0 * math.pi) * 60.0
    # P-factor: the thrust acts off the shaft by an amount proportional to the inflow angle
    acting = [ca.SX(loc[0]), ca.SX(loc[1]), ca.SX(loc[2])]
    vel2sum = vel * ca.fabs(vel) + 2.0 * thrust / (fl.rho * area)
    vind = ca.if_else(vel2sum > 0.0, 0.5 * (-vel + ca.sqrt(ca.fabs(vel2sum))), 0.5 * (-vel - ca.sqrt(ca.fabs(vel2sum))))
    d.outputs = {"prop-induced-velocity_fps": vind, "thrust-coefficient": ct, "advance-ratio": J, "helical-tip-Mach": tip_mach, "propeller-power-ftlbps": power_required, "engine-rpm": engine_rpm,
                 "power-hp": power / _HP_FTLBS, "map-pa": MAP, "map-inhg": MAP / _INHG_PA}  # fmt: skip
    if p_factor > 0.0001:
        tang = ca.sqrt(local_v[1] ** 2 + local_v[2] ** 2)
        angle = ca.atan2(tang, vel + vind)
        factor = ca.if_else(tang > 0.0001, sense * p_factor * angle / ca.fmax(tang, 0.0001), 0.0)
        acting[1] = acting[1] + factor * local_v[2]
        acting[2] = acting[2] + factor * local_v[1]
    f_b = ca.mtimes(ca.DM(T_b), ca.vertcat(thrust, 0, 0))
    torque = ca.vertcat(-sense * power / ca.fmax(0.01, omega), 0, 0)
    h = ca.vertcat(ixx * omega * sense * sense_mult, 0, 0)
    m_n = _cross(fl.pqr, ca.mtimes(ca.DM(T_b), h)) + ca.mtimes(ca.DM(T_b), torque)
    d_acting = (ca.vertcat(*acting) - ca.DM(fl.cg)) / 12.0
    r_act = ca.vertcat(-d_acting[0], d_acting[1], -d_acting[2])
    moment = m_n + _cross(r_act, f_b)
    return f_b, moment, rpm_dot, thrust


_MIXTURE_DEFAULT = [
    (0.05000, 0.00000), (0.05137, 0.00862), (0.05179, 0.21552), (0.05430, 0.48276), (0.05842, 0.70690),
    (0.06312, 0.83621), (0.06942, 0.93103), (0.07786, 1.00000), (0.08845, 1.00000), (0.09270, 0.98276),
    (0.10120, 0.93103), (0.11455, 0.72414), (0.12158, 0.45690), (0.12435, 0.23276), (0.12500, 0.00000),
]  # fmt: skip


def _mixture_table(e: Element, fuel_air: ca.SX) -> ca.SX:
    got = _internal_table(e, "MIXTURE", fuel_air)
    if got is not None:
        return got
    from schedgen.models.jsbsim.functions import clamped_table_1d

    return clamped_table_1d([a for a, _ in _MIXTURE_DEFAULT], [b for _, b in _MIXTURE_DEFAULT], fuel_air, e)

