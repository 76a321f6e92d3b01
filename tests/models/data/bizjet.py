"""A generic mid-size business jet, full 6-DoF in wind axes, SI units (test fixture).

Stability-derivative aerodynamics (illustrative numbers of a ~9 t twin-jet), thrust lapsing with
density ratio to the power 0.75, a centre-of-gravity parameter ``cg`` (fraction of the MAC,
shifting the pitching moment with the lift) usable as a grid axis. State names deliberately differ
from every built-in model and from schedgen's scheduling-name lists: the airspeed is ``V_true``
and the altitude ``height``.
"""

from __future__ import annotations

import casadi as ca

from schedgen.models import Model
from schedgen.models.atmosphere import density, speed_of_sound
from schedgen.models.sixdof import compose_by_names, six_dof_trim

STATES = ["V_true", "aoa", "sideslip", "bank", "pitch_att", "heading", "P", "Q", "R", "north_m", "east_m", "height"]
INPUTS = ["thr", "elev", "ail", "rud"]


def build(cg: float = 0.25, mass: float = 9000.0) -> Model:
    """Build the jet; ``cg`` in fractions of the MAC, ``mass`` in kg."""
    if not 0.1 <= cg <= 0.45:
        raise ValueError(f"cg {cg} outside [0.1, 0.45]")
    g, S, b, c = 9.80665, 30.0, 16.0, 2.0
    Ixx, Iyy, Izz, Ixz = 4.0e4, 7.0e4, 1.05e5, 1.5e3
    T0 = 2 * 17000.0  # N, sea-level static, two engines
    x = ca.SX.sym("x", 12)
    u = ca.SX.sym("u", 4)
    V, al, be, ph, th, ps, p, q, r, _, _, h = (x[i] for i in range(12))
    thr, de, da, dr = (u[i] for i in range(4))
    rho = density(h)
    qbar = 0.5 * rho * V**2
    ph_, qh, rh = p * b / (2 * V), q * c / (2 * V), r * b / (2 * V)
    CL = 0.2 + 5.5 * al + 6.0 * qh + 0.45 * de
    CD = 0.022 + 0.045 * CL**2
    CY = -0.75 * be + 0.18 * dr
    Cl = -0.09 * be - 0.45 * ph_ + 0.12 * rh + 0.11 * da + 0.015 * dr
    Cm = 0.03 - 0.9 * al - 14.0 * qh - 1.3 * de + (cg - 0.25) * CL
    Cn = 0.11 * be - 0.02 * ph_ - 0.18 * rh - 0.01 * da - 0.09 * dr
    thrust = T0 * thr * (rho / 1.225) ** 0.75
    # forces in body axes: aero in wind -> body, thrust along x body
    ca_, sa, cb, sb = ca.cos(al), ca.sin(al), ca.cos(be), ca.sin(be)
    D, Y, L = qbar * S * CD, qbar * S * CY, qbar * S * CL
    Xw, Yw, Zw = -D, Y, -L  # wind axes (approx: side force along wind y)
    Fx = ca_ * cb * Xw - ca_ * sb * Yw - sa * Zw + thrust
    Fy = sb * Xw + cb * Yw
    Fz = sa * cb * Xw - sa * sb * Yw + ca_ * Zw
    ub, vb, wb = V * ca_ * cb, V * sb, V * sa * cb
    cph, sph, cth, sth = ca.cos(ph), ca.sin(ph), ca.cos(th), ca.sin(th)
    udot = r * vb - q * wb - g * sth + Fx / mass
    vdot = p * wb - r * ub + g * sph * cth + Fy / mass
    wdot = q * ub - p * vb + g * cph * cth + Fz / mass
    Vdot = (ub * udot + vb * vdot + wb * wdot) / V
    aldot = (ub * wdot - wb * udot) / (ub**2 + wb**2)
    bedot = (V * vdot - vb * Vdot) / (V**2 * cb)
    Lm, Mm, Nm = qbar * S * b * Cl, qbar * S * c * Cm, qbar * S * b * Cn
    G = Ixx * Izz - Ixz**2
    pdot = (Izz * (Lm + (Iyy - Izz) * q * r + Ixz * p * q) + Ixz * (Nm + (Ixx - Iyy) * p * q - Ixz * q * r)) / G
    qdot = (Mm - (Ixx - Izz) * p * r - Ixz * (p**2 - r**2)) / Iyy
    rdot = (Ixz * (Lm + (Iyy - Izz) * q * r + Ixz * p * q) + Ixx * (Nm + (Ixx - Iyy) * p * q - Ixz * q * r)) / G
    phdot = p + ca.tan(th) * (q * sph + r * cph)
    thdot = q * cph - r * sph
    psdot = (q * sph + r * cph) / cth
    cps, sps = ca.cos(ps), ca.sin(ps)
    ndot = ub * cth * cps + vb * (sph * sth * cps - cph * sps) + wb * (cph * sth * cps + sph * sps)
    edot = ub * cth * sps + vb * (sph * sth * sps + cph * cps) + wb * (cph * sth * sps - sph * cps)
    hdot = ub * sth - vb * sph * cth - wb * cph * cth
    xdot = ca.vertcat(Vdot, aldot, bedot, phdot, thdot, psdot, pdot, qdot, rdot, ndot, edot, hdot)
    nz = -Fz / (mass * g) + thrust * 0  # thrust along x body does not load z
    ny = Fy / (mass * g)
    gam = ca.asin(hdot / V)
    p_stab = p * ca_ + r * sa
    mach = V / speed_of_sound(h)
    y = ca.vertcat(nz, ny, gam, p_stab, mach)
    roles = {"airspeed": "V_true", "alpha": "aoa", "beta": "sideslip", "phi": "bank", "theta": "pitch_att",
             "p": "P", "q": "Q", "r": "R", "altitude": "height"}
    trim = six_dof_trim(compose_by_names(STATES, roles), 4, INPUTS,
                        ["V_true", "aoa", "sideslip", "P", "Q", "R"], g,
                        guess=[0.05, 0.0, 0.4, 0.0, 0.0, 0.0],
                        lower=[-0.2, -0.3, 0.0, -0.35, -0.35, -0.5],
                        upper=[0.4, 0.3, 1.0, 0.35, 0.35, 0.5])
    units = {n: u_ for n, u_ in zip(STATES, ["m/s", "rad", "rad", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s", "m", "m", "m"])}
    units.update(thr="1", elev="rad", ail="rad", rud="rad", nz="g", ny="g", gamma_fp="rad", p_s="rad/s", mach="1",
                 cg="1", mass="kg")
    return Model(
        name="bizjet",
        states=list(STATES),
        inputs=list(INPUTS),
        outputs=["nz", "ny", "gamma_fp", "p_s", "mach"],
        units=units,
        dynamics=ca.Function("dynamics", [x, u], [xdot], ["x", "u"], ["xdot"]),
        output_function=ca.Function("outputs", [x, u], [y], ["x", "u"], ["y"]),
        input_limits={"thr": (0.0, 1.0), "elev": (-0.35, 0.35), "ail": (-0.35, 0.35), "rud": (-0.5, 0.5)},
        validity={"aoa": (-0.2, 0.3), "mach": (0.0, 0.85)},
        trim=trim,
        parameters={"cg": cg, "mass": mass},
        airspeed_unit="m/s",
        altitude_unit="m",
        citation="generic business jet (schedgen test fixture)",
    )
