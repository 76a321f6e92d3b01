"""Aerodynamic forces and moments of a JSBSim ``<aerodynamics>`` section (``FGAerodynamics``).

Each ``<axis>`` sums its ``<function>`` values (lbf or lbf ft). Forces given in the wind system
(``DRAG``, ``SIDE``, ``LIFT``; drag and lift positive aft and up) are rotated to body axes with
JSBSim's ``Tw2b(alpha, beta)``; the body system ``X``/``Y``/``Z`` and the axial/normal system
(``AXIAL``, ``SIDE``, ``NORMAL``) and stability/wind moment frames are handled as in
``FGAerodynamics::Run``. Moments are about the aerodynamic reference point (``AERORP``, optionally
shifted by ``<aero_ref_pt_shift_x>``) and are transferred to the c.g. with ``M += r x F``;
functions with ``apply_at_cg="true"`` add forces without a moment. Mixed force systems, which
JSBSim only warns about, are rejected.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from schedgen.models.jsbsim.functions import Properties
from schedgen.models.jsbsim.xmlfile import Element

__all__ = ["AeroDef", "aero_forces", "aero_lift", "load_aero", "wind_to_body"]

_FORCE_AXES = {"DRAG": ("wind", 0), "SIDE": (None, 1), "LIFT": ("wind", 2), "X": ("body", 0), "Y": ("body", 1), "Z": ("body", 2),
               "AXIAL": ("axial", 0), "NORMAL": ("axial", 2)}  # fmt: skip
_MOMENT_AXES = {"ROLL": 0, "PITCH": 1, "YAW": 2}
_ALLOWED = {"axis", "function", "alphalimits", "hysteresis_limits", "aero_ref_pt_shift_x", "documentation", "description", "property"}


class AeroDef:
    """The parsed ``<aerodynamics>``: axis functions, frames, hysteresis limits, RP shift."""

    def __init__(self, el: Element) -> None:
        self.element = el
        for c in el.children:
            if c.name not in _ALLOWED:
                raise c.error(f"unsupported element <{c.name}> in <aerodynamics>")
        self.pre_functions = el.find_all("function")
        self.force: list[list[Element]] = [[], [], []]
        self.force_cg: list[list[Element]] = [[], [], []]
        self.moment: list[list[Element]] = [[], [], []]
        force_system: str | None = None
        moment_frame: str | None = None
        for ax in el.find_all("axis"):
            name = ax.attrib.get("name", "").strip().upper()
            frame = ax.attrib.get("frame", "").strip().upper()
            if name in _MOMENT_AXES:
                f = {"": "BODY"}.get(frame, frame)
                if f not in ("BODY", "STABILITY", "WIND"):
                    raise ax.error(f"unknown axis frame '{frame}'")
                if moment_frame is not None and moment_frame != f:
                    raise ax.error("mixed moment axis frames in one <aerodynamics> are not supported")
                moment_frame = f
                target = self.moment[_MOMENT_AXES[name]]
            elif name in _FORCE_AXES:
                system, _ = _FORCE_AXES[name]
                if system == "body":
                    f = {"": "BODY"}.get(frame, frame)
                    if f not in ("BODY", "STABILITY", "WIND"):
                        raise ax.error(f"unknown axis frame '{frame}'")
                    system = {"BODY": "body", "STABILITY": "stability", "WIND": "wind"}[f]
                if system is not None:
                    if force_system is not None and force_system != system:
                        raise ax.error(f"mixed force axis systems ({force_system} and {system}) are not supported")
                    force_system = system
                target = None
            else:
                raise ax.error(f"unknown axis '{name}'")
            for c in ax.children:
                if c.name == "function":
                    if target is not None:
                        target.append(c)
                    elif c.attrib.get("apply_at_cg") == "true":
                        self.force_cg[_FORCE_AXES[name][1]].append(c)
                    else:
                        self.force[_FORCE_AXES[name][1]].append(c)
                elif c.name not in ("description", "documentation"):
                    raise c.error(f"unsupported element <{c.name}> in <axis>")
        self.force_system = force_system or "wind"
        self.moment_frame = moment_frame or "BODY"
        self.hysteresis: tuple[float, float] | None = None
        hy = el.find("hysteresis_limits")
        if hy is not None:
            unit = hy.attrib.get("unit", "RAD")
            from schedgen.models.jsbsim.xmlfile import to_unit

            lo = to_unit(hy.find("min").number(), unit, "RAD", hy) if hy.find("min") is not None else 0.0  # type: ignore[union-attr]
            hi = to_unit(hy.find("max").number(), unit, "RAD", hy) if hy.find("max") is not None else 0.0  # type: ignore[union-attr]
            if lo != 0.0 and hi != 0.0:
                self.hysteresis = (lo, hi)
        shift = el.find("aero_ref_pt_shift_x")
        self.rp_shift = shift.find("function") if shift is not None else None
        if shift is not None and self.rp_shift is None:
            raise shift.error("<aero_ref_pt_shift_x> needs a <function>")

    def all_functions(self) -> list[Element]:
        """Every named function of the section (pre-functions and axis functions)."""
        out = list(self.pre_functions)
        for group in (*self.force, *self.force_cg, *self.moment):
            out.extend(group)
        return out


def load_aero(el: Element, props: Properties) -> AeroDef:
    """Parse ``<aerodynamics>`` and register its named functions as properties."""
    a = AeroDef(el)
    for f in a.all_functions():
        if "name" in f.attrib:
            props.define(f)
    return a


def wind_to_body(alpha: ca.SX, beta: ca.SX) -> ca.SX:
    """JSBSim's ``Tw2b`` (``FGAuxiliary::UpdateWindMatrices``)."""
    ca_, sa, cb, sb = ca.cos(alpha), ca.sin(alpha), ca.cos(beta), ca.sin(beta)
    return ca.vertcat(
        ca.horzcat(ca_ * cb, -ca_ * sb, -sa),
        ca.horzcat(sb, cb, 0),
        ca.horzcat(sa * cb, -sa * sb, ca_),
    )


def _stab_to_body(alpha: ca.SX) -> ca.SX:
    c, s = ca.cos(alpha), ca.sin(alpha)
    return ca.vertcat(ca.horzcat(c, 0, -s), ca.horzcat(0, 1, 0), ca.horzcat(s, 0, c))


def _value(f: Element, props: Properties) -> ca.SX:
    if "name" in f.attrib:
        return props.get(f.attrib["name"], f)
    from schedgen.models.jsbsim.functions import function_value

    return function_value(f, props)


def _sum(fs: list[Element], props: Properties) -> ca.SX:
    out = ca.SX(0.0)
    for f in fs:
        out = out + _value(f, props)
    return out


def _to_body(native: ca.SX, system: str, alpha: ca.SX, beta: ca.SX) -> ca.SX:
    if system == "body":
        return native
    if system == "wind":
        return ca.mtimes(wind_to_body(alpha, beta), ca.vertcat(-native[0], native[1], -native[2]))
    if system == "axial":
        return ca.vertcat(-native[0], native[1], -native[2])
    # stability
    return ca.mtimes(_stab_to_body(alpha), ca.vertcat(-native[0], native[1], -native[2]))


def aero_forces(a: AeroDef, props: Properties, alpha: ca.SX, beta: ca.SX, rp_body: np.ndarray, chord: float) -> tuple[ca.SX, ca.SX]:
    """Body-axis aerodynamic force (lbf) and moment about the c.g. (lbf ft).

    Parameters
    ----------
    rp_body : numpy.ndarray
        Body-axis position (ft) of the aerodynamic reference point relative to the c.g.
    chord : float
        Mean aerodynamic chord (ft), the unit of the reference-point shift.
    """
    native = ca.vertcat(*(_sum(g, props) for g in a.force))
    native_cg = ca.vertcat(*(_sum(g, props) for g in a.force_cg))
    forces = _to_body(native, a.force_system, alpha, beta)
    forces_cg = _to_body(native_cg, a.force_system, alpha, beta)
    m = ca.vertcat(*(_sum(g, props) for g in a.moment))
    if a.moment_frame == "STABILITY":
        m = ca.mtimes(_stab_to_body(alpha), m)
    elif a.moment_frame == "WIND":
        m = ca.mtimes(wind_to_body(alpha, beta), m)
    shift = ca.SX(0.0) if a.rp_shift is None else _value(a.rp_shift, props) * chord
    r = ca.vertcat(rp_body[0] - shift, rp_body[1], rp_body[2])
    moment = m + ca.vertcat(r[1] * forces[2] - r[2] * forces[1], r[2] * forces[0] - r[0] * forces[2], r[0] * forces[1] - r[1] * forces[0])
    return forces + forces_cg, moment


def aero_lift(a: AeroDef, props: Properties, alpha: ca.SX, beta: ca.SX, forces: ca.SX) -> ca.SX:
    """The aerodynamic lift (lbf, positive up in wind axes): the ``LIFT`` sums themselves for the
    wind system (so that a drag using ``aero/cl-squared`` does not enter it symbolically), else
    ``-(Tb2w F)_z`` of the body forces."""
    if a.force_system == "wind":
        return _sum(a.force[2], props) + _sum(a.force_cg[2], props)
    return -ca.mtimes(wind_to_body(alpha, beta).T, forces)[2]
