"""Mass, centre of gravity and inertia of a JSBSim aircraft (``FGMassBalance``, ``FGTank``).

Weight = empty weight + point masses + tank contents; the c.g. is the weight-averaged structural
location; the inertia about the c.g. is the empty aircraft's ``<ixx>..<iyz>`` plus the
parallel-axis terms of the empty mass, every point mass and every tank, plus the tanks' own
"shrinking snowball" sphere inertia ``0.4 m r^2`` (liquid tanks with a radius), exactly as JSBSim
sums them. The structural frame (x aft, y right, z up, inches) maps to body axes
(x forward, y right, z down, feet) by ``StructuralToBody``. Fuel burn is not modelled: the mass
properties are those of the loaded file (pass tank contents as model parameters to change them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schedgen.models.jsbsim.xmlfile import Element

__all__ = ["SLUG_PER_LB", "MassProperties", "mass_properties", "structural_to_body"]

#: JSBSim's ``lbtoslug`` (1 / 32.174049).
SLUG_PER_LB = 1.0 / 32.174049


@dataclass(frozen=True)
class MassProperties:
    """Weight (lbf), mass (slug), c.g. (structural frame, in) and inertia about the c.g. (slug ft^2)."""

    weight: float
    mass: float
    cg: np.ndarray
    inertia: np.ndarray


def structural_to_body(r: np.ndarray, cg: np.ndarray) -> np.ndarray:
    """Body-axis offset (ft) from the c.g. of a structural location ``r`` (in)."""
    d = (np.asarray(r, dtype=float) - cg) / 12.0
    return np.array([-d[0], d[1], -d[2]])


def _pointmass_inertia(mass: float, r: np.ndarray, cg: np.ndarray) -> np.ndarray:
    v = structural_to_body(r, cg)
    xx, yy, zz = mass * v * v
    xy, xz, yz = -mass * v[0] * v[1], -mass * v[0] * v[2], -mass * v[1] * v[2]
    return np.array([[yy + zz, xy, xz], [xy, xx + zz, yz], [xz, yz, xx + yy]])


def _inertia_matrix(el: Element) -> np.ndarray:
    """``<ixx>``..``<iyz>`` of an element as JSBSim's body-frame matrix (``ReadInertiaMatrix``)."""
    i = {k: el.child_value(k, "SLUG*FT2", 0.0) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
    if el.attrib.get("negated_crossproduct_inertia") == "false":
        return np.array([[i["ixx"], i["ixy"], -i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [-i["ixz"], i["iyz"], i["izz"]]])
    return np.array([[i["ixx"], -i["ixy"], i["ixz"]], [-i["ixy"], i["iyy"], -i["iyz"]], [i["ixz"], -i["iyz"], i["izz"]]])


def _shape_inertia(form: Element, weight: float) -> np.ndarray:
    """Own inertia of a shaped point mass (``PointMass::CalculateShapeInertia``); an unknown shape
    has none, as in JSBSim."""
    r = form.child_value("radius", "FT", 0.0)
    length = form.child_value("length", "FT", 0.0)
    m = weight * SLUG_PER_LB
    shape = form.attrib.get("shape", "")
    if shape == "tube":
        return np.diag([m * r * r, m / 12 * (6 * r * r + length * length), m / 12 * (6 * r * r + length * length)])
    if shape == "cylinder":
        return np.diag([m / 2 * r * r, m / 12 * (3 * r * r + length * length), m / 12 * (3 * r * r + length * length)])
    if shape == "sphere":
        return np.eye(3) * (m / 3 * r * r * 2)
    if shape == "ball":
        return np.eye(3) * (m / 5 * r * r * 2)
    return np.zeros((3, 3))


def _location(el: Element, name: str | None = None) -> np.ndarray:
    for loc in el.find_all("location"):
        if name is None or loc.attrib.get("name") == name:
            return np.array(loc.triplet("IN"))
    raise el.error(f"missing <location{'' if name is None else f' name={name!r}'}>")


def mass_properties(mass_balance: Element, tanks: list[tuple[Element, float]]) -> MassProperties:
    """Mass properties from ``<mass_balance>`` and the tanks with their contents (lbf).

    Raises
    ------
    ModelError
        For solid-propellant tanks, which are not supported, and for missing locations.
    """
    empty = mass_balance.child_value("emptywt", "LBS", 0.0)
    has_cg = any(loc.attrib.get("name") == "CG" for loc in mass_balance.find_all("location"))
    base_cg = _location(mass_balance, "CG") if has_cg else np.zeros(3)  # JSBSim's default
    masses: list[tuple[float, np.ndarray, np.ndarray]] = []  # weight, location, own inertia
    for pm in mass_balance.find_all("pointmass"):
        w = pm.child_value("weight", "LBS")
        form = pm.find("form")
        own = _inertia_matrix(pm) if form is None else _shape_inertia(form, w)
        masses.append((w, _location(pm), own))
    for tank, contents in tanks:
        if tank.find("grain_config") is not None:
            raise tank.error("solid-propellant tanks (<grain_config>) are not supported")
        loc = _location(tank)
        drain = tank.find("drain_location")
        capacity = tank.child_value("capacity", "LBS", 0.0)
        if drain is not None and capacity > 0.0:
            d = np.array(drain.triplet("IN"))
            loc = d + (contents / capacity) * (loc - d)
        radius = tank.child_value("radius", "IN", 0.0)
        factor = tank.child_value("inertia_factor", None, 1.0)
        own = np.eye(3) * (contents * SLUG_PER_LB * factor * 0.4 * radius * radius / 144.0) if radius > 0.0 else np.zeros((3, 3))
        masses.append((contents, loc, own))
    weight = empty + sum(w for w, _, _ in masses)
    if weight <= 0.0:
        raise mass_balance.error(f"total weight {weight} lbf is not positive")
    cg = (empty * base_cg + sum((w * r for w, r, _ in masses), np.zeros(3))) / weight
    J = _inertia_matrix(mass_balance) + _pointmass_inertia(SLUG_PER_LB * empty, base_cg, cg)
    for w, r, own in masses:
        J = J + _pointmass_inertia(SLUG_PER_LB * w, r, cg) + own
    return MassProperties(weight=weight, mass=SLUG_PER_LB * weight, cg=cg, inertia=J)
