"""A longitudinal-only transport in body axes (u, w, q, theta, z_down), SI units (test fixture).

Unusual on purpose: no airspeed or altitude *state* (the airspeed is the output ``Vinf``, the
altitude the output ``hgt`` from the down position ``zd``), body-axis velocities instead of wind
axes, extra outputs (``nz``, ``fpa``, ``aoa``) and inputs ``dT`` (throttle) and ``de`` (rad).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from schedgen.models import CONDITION, Model, TrimFormulation
from schedgen.models.atmosphere import density


def build(mass: float = 60000.0) -> Model:
    """Build the model; ``mass`` in kg."""
    g, S, c, Iyy, T0 = 9.80665, 120.0, 4.2, 3.5e6, 2.4e5
    x = ca.SX.sym("x", 5)  # u, w, q, theta, zd
    uu = ca.SX.sym("u", 2)  # dT, de
    u, w, q, th, zd = (x[i] for i in range(5))
    dT, de = uu[0], uu[1]
    h = -zd
    V = ca.sqrt(u**2 + w**2)
    al = ca.atan2(w, u)
    qbar = 0.5 * density(h) * V**2
    CL = 0.25 + 5.2 * al + 0.35 * de + 7.0 * q * c / (2 * V)
    CD = 0.02 + 0.04 * CL**2
    Cm = 0.05 - 1.1 * al - 1.4 * de - 18.0 * q * c / (2 * V)
    L, D = qbar * S * CL, qbar * S * CD
    X = -D * ca.cos(al) + L * ca.sin(al) + T0 * dT * (density(h) / 1.225) ** 0.8
    Z = -D * ca.sin(al) - L * ca.cos(al)
    xdot = ca.vertcat(X / mass - g * ca.sin(th) - q * w,
                      Z / mass + g * ca.cos(th) + q * u,
                      qbar * S * c * Cm / Iyy,
                      q,
                      -u * ca.sin(th) + w * ca.cos(th))
    nz = -Z / (mass * g)
    fpa = th - al
    y = ca.vertcat(V, h, nz, fpa, al)
    # trim: z = (alpha, dT, de); residuals udot, wdot, qdot
    z = ca.SX.sym("z", 3)
    cc = ca.SX.sym("c", len(CONDITION))
    Vc, hc, gam, qc = cc[1], cc[0], cc[2], cc[4]
    x_trim = ca.vertcat(Vc * ca.cos(z[0]), Vc * ca.sin(z[0]), qc, z[0] + gam, -hc)
    trim = TrimFormulation(free=["aoa", "dT", "de"], build=ca.Function("b", [z, cc], [x_trim, z[1:]]),
                           residuals=["u", "w", "q"], guess=np.array([0.05, 0.4, 0.0]),
                           lower=np.array([-0.2, 0.0, -0.4]), upper=np.array([0.35, 1.0, 0.4]))
    return Model(
        name="longbody", states=["u", "w", "q", "theta", "zd"], inputs=["dT", "de"],
        outputs=["Vinf", "hgt", "nz", "fpa", "aoa"],
        units={"u": "m/s", "w": "m/s", "q": "rad/s", "theta": "rad", "zd": "m", "dT": "1", "de": "rad",
               "Vinf": "m/s", "hgt": "m", "nz": "g", "fpa": "rad", "aoa": "rad", "mass": "kg"},
        dynamics=ca.Function("f", [x, uu], [xdot]), output_function=ca.Function("h", [x, uu], [y]),
        input_limits={"dT": (0.0, 1.0), "de": (-0.4, 0.4)}, validity={"aoa": (-0.15, 0.3)},
        trim=trim, parameters={"mass": mass}, airspeed_unit="m/s", altitude_unit="m",
        citation="longitudinal body-axis transport (schedgen test fixture)")
