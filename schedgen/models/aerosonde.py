"""The Aerosonde small UAV of Beard & McLain, with the propeller/motor model of its simulator.

Equations: R. W. Beard and T. W. McLain, *Small Unmanned Aircraft: Theory and Practice*,
2nd ed., Princeton University Press (chapters 3 and 4: flat-earth 6-DoF rigid body with 3-2-1
Euler angles; lift/drag with sigmoid stall blending; McLain's propeller/motor addendum).
Parameters: the set published with the book's companion simulator, ``randybeard/mavsim_public``,
``mavsim_python/parameters/aerosonde_parameters.py`` (mass 11 kg). The first-edition set (13.5 kg)
and a MATLAB file with other lateral coefficients also circulate; they are not used here.

Drag uses the quadratic polar ``C_D = C_Dp + (C_L0 + C_La alpha)^2 / (pi e AR)``, which is the
form that reproduces the book's chapter 4 check values (``C_D0`` and ``C_Da`` are kept in the
table for completeness but not used). No wind: airspeed equals ground speed.
"""

from __future__ import annotations

import math

import casadi as ca

from schedgen.errors import ModelError
from schedgen.models import atmosphere
from schedgen.models.base import Model
from schedgen.models.sixdof import FlightState, six_dof_trim

__all__ = ["PARAMETERS", "CITATION", "STATES", "INPUTS", "OUTPUTS", "build", "forces_and_moments"]

CITATION = (
    "R. W. Beard and T. W. McLain, Small Unmanned Aircraft: Theory and Practice, 2nd ed., "
    "Princeton University Press (ch. 3-4); parameters from the companion simulator "
    "randybeard/mavsim_public, mavsim_python/parameters/aerosonde_parameters.py"
)

_KV = (1.0 / 145.0) * 60.0 / (2.0 * math.pi)  # back-emf constant from 145 rpm/V (V s/rad)

#: The companion simulator's Aerosonde parameter set (SI units, angles in rad).
PARAMETERS: dict[str, float] = {
    # mass and inertia (kg, kg m^2)
    "mass": 11.0,
    "Jx": 0.8244,
    "Jy": 1.135,
    "Jz": 1.759,
    "Jxz": 0.1204,
    # geometry (m^2, m), Oswald efficiency, gravity (m/s^2)
    "S": 0.55,
    "b": 2.8956,
    "c": 0.18994,
    "e": 0.9,
    "g": 9.81,
    # longitudinal aerodynamics
    "C_L0": 0.23,
    "C_D0": 0.043,
    "C_m0": 0.0135,
    "C_La": 5.61,
    "C_Da": 0.03,
    "C_ma": -2.74,
    "C_Lq": 7.95,
    "C_Dq": 0.0,
    "C_mq": -38.21,
    "C_Lde": 0.13,
    "C_Dde": 0.0135,
    "C_mde": -0.99,
    "C_Dp": 0.0,
    # stall blending: sigmoid steepness and cut-off angle (rad)
    "M": 50.0,
    "alpha0": 0.47,
    # lateral aerodynamics
    "C_Y0": 0.0,
    "C_l0": 0.0,
    "C_n0": 0.0,
    "C_Yb": -0.98,
    "C_lb": -0.13,
    "C_nb": 0.073,
    "C_Yp": 0.0,
    "C_lp": -0.51,
    "C_np": 0.069,
    "C_Yr": 0.0,
    "C_lr": 0.25,
    "C_nr": -0.095,
    "C_Yda": 0.075,
    "C_lda": 0.17,
    "C_nda": -0.011,
    "C_Ydr": 0.19,
    "C_ldr": 0.0024,
    "C_ndr": -0.069,
    # propeller (diameter 20 in) and motor
    "D_prop": 20 * 0.0254,
    "K_V": _KV,
    "K_Q": _KV,
    "R_motor": 0.042,
    "i0": 1.5,
    "V_max": 12 * 3.7,
    "C_Q2": -0.01664,
    "C_Q1": 0.004970,
    "C_Q0": 0.005230,
    "C_T2": -0.1079,
    "C_T1": -0.06044,
    "C_T0": 0.09357,
}

STATES = ["pn", "pe", "pd", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r"]
INPUTS = ["elevator", "aileron", "rudder", "throttle"]
OUTPUTS = ["va", "alpha", "beta", "gamma", "p_stab", "r_stab", "qbar", "h"]

_UNITS = {
    "pn": "m", "pe": "m", "pd": "m",
    "u": "m/s", "v": "m/s", "w": "m/s",
    "phi": "rad", "theta": "rad", "psi": "rad",
    "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "elevator": "rad", "aileron": "rad", "rudder": "rad", "throttle": "1",
    "va": "m/s", "alpha": "rad", "beta": "rad", "gamma": "rad",
    "p_stab": "rad/s", "r_stab": "rad/s", "qbar": "Pa", "h": "m",
    "density": "kg/m^3",
}  # fmt: skip

_LONG_NAMES = {
    "pn": "north position", "pe": "east position", "pd": "down position",
    "u": "body x velocity", "v": "body y velocity", "w": "body z velocity",
    "phi": "roll angle", "theta": "pitch angle", "psi": "yaw angle",
    "p": "body roll rate", "q": "body pitch rate", "r": "body yaw rate",
    "elevator": "elevator deflection", "aileron": "aileron deflection",
    "rudder": "rudder deflection", "throttle": "throttle setting (0 to 1)",
    "va": "airspeed", "alpha": "angle of attack", "beta": "sideslip angle",
    "gamma": "flight path angle", "p_stab": "stability-axis roll rate",
    "r_stab": "stability-axis yaw rate", "qbar": "dynamic pressure", "h": "altitude",
    "density": "air density (ISA at altitude -pd when not given)",
}  # fmt: skip

_SURFACE_LIMIT = math.radians(30.0)


def _air_data(x: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Airspeed, angle of attack and sideslip from the body velocities (no wind)."""
    u, v, w = x[3], x[4], x[5]
    va = ca.sqrt(u**2 + v**2 + w**2)
    return va, ca.atan2(w, u), ca.asin(v / va)


def _density(x: ca.SX, density: float | None) -> ca.SX | float:
    return atmosphere.density(-x[2]) if density is None else density


def _propulsion(va: ca.SX, throttle: ca.SX, rho: ca.SX | float) -> tuple[ca.SX, ca.SX]:
    """Thrust (N) and propeller torque (N m) from the motor/propeller speed balance."""
    P = PARAMETERS
    D, kq, R = P["D_prop"], P["K_Q"], P["R_motor"]
    two_pi = 2.0 * math.pi
    v_in = P["V_max"] * throttle
    a = rho * D**5 * P["C_Q0"] / two_pi**2
    b = rho * D**4 * P["C_Q1"] * va / two_pi + kq**2 / R
    c = rho * D**3 * P["C_Q2"] * va**2 - kq * v_in / R + kq * P["i0"]
    # Positive root of a W^2 + b W + c = 0 in the cancellation-free form (b > 0 always).
    omega = -2.0 * c / (b + ca.sqrt(b**2 - 4.0 * a * c))
    # rho n^2 D^k C(J) expanded in omega, with J = 2 pi va / (omega D): no division by omega,
    # so the expressions stay finite when the propeller stops.
    n_va = omega * va / two_pi  # n^2 J D
    n2 = (omega / two_pi) ** 2
    thrust = rho * (P["C_T2"] * D**2 * va**2 + P["C_T1"] * D**3 * n_va + P["C_T0"] * D**4 * n2)
    torque = rho * (P["C_Q2"] * D**3 * va**2 + P["C_Q1"] * D**4 * n_va + P["C_Q0"] * D**5 * n2)
    return thrust, torque


def _forces_moments(x: ca.SX, u: ca.SX, density: float | None) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """Thrust, propeller torque, body force (3) and body moment (3), gravity included in the force."""
    P = PARAMETERS
    phi, theta = x[6], x[7]
    p, q, r = x[9], x[10], x[11]
    de, da, dr, dt = u[0], u[1], u[2], u[3]
    rho = _density(x, density)
    va, alpha, beta = _air_data(x)
    qbar_s = 0.5 * rho * va**2 * P["S"]
    b, c = P["b"], P["c"]
    aspect = b**2 / P["S"]

    # Sigmoid blend from the linear lift curve to flat-plate lift beyond +-alpha0.
    e_minus = ca.exp(-P["M"] * (alpha - P["alpha0"]))
    e_plus = ca.exp(P["M"] * (alpha + P["alpha0"]))
    sigma = (1 + e_minus + e_plus) / ((1 + e_minus) * (1 + e_plus))
    cl_lin = P["C_L0"] + P["C_La"] * alpha
    cl = (1 - sigma) * cl_lin + sigma * 2 * ca.sign(alpha) * ca.sin(alpha) ** 2 * ca.cos(alpha)
    cd = P["C_Dp"] + cl_lin**2 / (math.pi * P["e"] * aspect)
    qn = c * q / (2 * va)
    pn_, rn_ = b * p / (2 * va), b * r / (2 * va)
    lift = qbar_s * (cl + P["C_Lq"] * qn + P["C_Lde"] * de)
    drag = qbar_s * (cd + P["C_Dq"] * qn + P["C_Dde"] * de)

    thrust, torque = _propulsion(va, dt, rho)
    mg = P["mass"] * P["g"]
    ca_, sa = ca.cos(alpha), ca.sin(alpha)
    fx = -mg * ca.sin(theta) - ca_ * drag + sa * lift + thrust
    fy = mg * ca.cos(theta) * ca.sin(phi) + qbar_s * (
        P["C_Y0"] + P["C_Yb"] * beta + P["C_Yp"] * pn_ + P["C_Yr"] * rn_ + P["C_Yda"] * da + P["C_Ydr"] * dr
    )
    fz = mg * ca.cos(theta) * ca.cos(phi) - sa * drag - ca_ * lift
    ell = qbar_s * b * (
        P["C_l0"] + P["C_lb"] * beta + P["C_lp"] * pn_ + P["C_lr"] * rn_ + P["C_lda"] * da + P["C_ldr"] * dr
    ) - torque  # the propeller's reaction torque rolls the airframe
    m = qbar_s * c * (P["C_m0"] + P["C_ma"] * alpha + P["C_mq"] * qn + P["C_mde"] * de)
    n = qbar_s * b * (
        P["C_n0"] + P["C_nb"] * beta + P["C_np"] * pn_ + P["C_nr"] * rn_ + P["C_nda"] * da + P["C_ndr"] * dr
    )
    return thrust, torque, ca.vertcat(fx, fy, fz), ca.vertcat(ell, m, n)


def _inertia_constants() -> list[float]:
    """Beard & McLain's Gamma, Gamma_1 .. Gamma_8 (eq. 3.13)."""
    P = PARAMETERS
    jx, jy, jz, jxz = P["Jx"], P["Jy"], P["Jz"], P["Jxz"]
    g = jx * jz - jxz**2
    return [
        g,
        jxz * (jx - jy + jz) / g,
        (jz * (jz - jy) + jxz**2) / g,
        jz / g,
        jxz / g,
        (jz - jx) / jy,
        jxz / jy,
        ((jx - jy) * jx + jxz**2) / g,
        jx / g,
    ]


def _dynamics(x: ca.SX, u: ca.SX, density: float | None) -> ca.SX:
    _, _, force, moment = _forces_moments(x, u, density)
    G = _inertia_constants()
    ub, vb, wb = x[3], x[4], x[5]
    phi, theta, psi = x[6], x[7], x[8]
    p, q, r = x[9], x[10], x[11]
    mass = PARAMETERS["mass"]
    cph, sph, cth, sth, cps, sps = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta), ca.cos(psi), ca.sin(psi)
    # NED position rates: body velocity rotated by the 3-2-1 Euler rotation.
    pn_dot = cth * cps * ub + (sph * sth * cps - cph * sps) * vb + (cph * sth * cps + sph * sps) * wb
    pe_dot = cth * sps * ub + (sph * sth * sps + cph * cps) * vb + (cph * sth * sps - sph * cps) * wb
    pd_dot = -sth * ub + sph * cth * vb + cph * cth * wb
    u_dot = r * vb - q * wb + force[0] / mass
    v_dot = p * wb - r * ub + force[1] / mass
    w_dot = q * ub - p * vb + force[2] / mass
    phi_dot = p + (sph * q + cph * r) * sth / cth
    theta_dot = cph * q - sph * r
    psi_dot = (sph * q + cph * r) / cth
    ell, m, n = moment[0], moment[1], moment[2]
    p_dot = G[1] * p * q - G[2] * q * r + G[3] * ell + G[4] * n
    q_dot = G[5] * p * r - G[6] * (p**2 - r**2) + m / PARAMETERS["Jy"]
    r_dot = G[7] * p * q - G[1] * q * r + G[4] * ell + G[8] * n
    return ca.vertcat(pn_dot, pe_dot, pd_dot, u_dot, v_dot, w_dot, phi_dot, theta_dot, psi_dot, p_dot, q_dot, r_dot)


def _outputs(x: ca.SX, u: ca.SX, density: float | None) -> ca.SX:
    va, alpha, beta = _air_data(x)
    phi, theta = x[6], x[7]
    p, r = x[9], x[11]
    # Climb rate -pd_dot over airspeed (no wind, so inertial and air-relative paths coincide).
    h_dot = ca.sin(theta) * x[3] - ca.sin(phi) * ca.cos(theta) * x[4] - ca.cos(phi) * ca.cos(theta) * x[5]
    gamma = ca.asin(h_dot / va)
    ca_, sa = ca.cos(alpha), ca.sin(alpha)
    qbar = 0.5 * _density(x, density) * va**2
    return ca.vertcat(va, alpha, beta, gamma, p * ca_ + r * sa, r * ca_ - p * sa, qbar, -x[2])


def _symbols() -> tuple[ca.SX, ca.SX]:
    return ca.SX.sym("x", len(STATES)), ca.SX.sym("u", len(INPUTS))


def forces_and_moments(density: float | None = None) -> ca.Function:
    """The propulsion and total body forces and moments, for checks against the book.

    Parameters
    ----------
    density : float, optional
        Air density (kg/m^3); ``None`` uses the ISA density at altitude ``-pd``.

    Returns
    -------
    casadi.Function
        ``(x, u) -> (thrust [N], torque [N m], force [3, N], moment [3, N m])``. The force
        includes gravity; the roll moment includes the propeller reaction ``-torque``.
    """
    x, u = _symbols()
    thrust, torque, force, moment = _forces_moments(x, u, density)
    return ca.Function(
        "aerosonde_forces_moments", [x, u], [thrust, torque, force, moment],
        ["x", "u"], ["thrust", "torque", "force", "moment"],
    )  # fmt: skip


def _compose(flight: FlightState, u: ca.SX) -> ca.SX:
    """Trim state: body velocity from (airspeed, alpha, beta), origin position, heading north."""
    V, a, b = flight["airspeed"], flight["alpha"], flight["beta"]
    zero = ca.SX(0)
    return ca.vertcat(
        zero, zero, -flight["altitude"],
        V * ca.cos(a) * ca.cos(b), V * ca.sin(b), V * ca.sin(a) * ca.cos(b),
        flight["phi"], flight["theta"], zero,
        flight["p"], flight["q"], flight["r"],
    )  # fmt: skip


def build(density: float | None = None) -> Model:
    """Build the Aerosonde model.

    Parameters
    ----------
    density : float, optional
        Air density (kg/m^3) held constant over the envelope. ``None`` (default) uses the ISA
        density at altitude ``-pd`` (see :mod:`schedgen.models.atmosphere`), symbolic in the state.
        The book's checks use 1.2682.

    Returns
    -------
    Model
        States ``pn, pe, pd, u, v, w, phi, theta, psi, p, q, r``; inputs ``elevator, aileron,
        rudder`` (rad) and ``throttle`` (0 to 1).

    Examples
    --------
    >>> m = build(density=1.2682)
    >>> m.inputs
    ['elevator', 'aileron', 'rudder', 'throttle']
    """
    if density is not None:
        density = float(density)
        if not (math.isfinite(density) and density > 0):
            raise ModelError(f"model.parameters.density: {density!r} is not a positive density in kg/m^3")
    x, u = _symbols()
    dynamics = ca.Function("aerosonde_dynamics", [x, u], [_dynamics(x, u, density)], ["x", "u"], ["xdot"])
    outputs = ca.Function("aerosonde_outputs", [x, u], [_outputs(x, u, density)], ["x", "u"], ["y"])
    lim = _SURFACE_LIMIT
    trim = six_dof_trim(
        _compose,
        n_inputs=len(INPUTS),
        input_names=INPUTS,
        residuals=["u", "v", "w", "p", "q", "r"],
        g=PARAMETERS["g"],
        guess=[0.05, 0.0, -0.1, 0.0, 0.0, 0.6],
        lower=[-0.3, -0.5, -lim, -lim, -lim, 0.0],
        upper=[0.5, 0.5, lim, lim, lim, 1.0],
    )
    # An ISA model has no fixed density, so none is recorded (a NaN would defeat equality checks).
    parameters = {} if density is None else {"density": density}
    return Model(
        name="aerosonde",
        states=list(STATES),
        inputs=list(INPUTS),
        outputs=list(OUTPUTS),
        units=dict(_UNITS),
        dynamics=dynamics,
        output_function=outputs,
        input_limits={"elevator": (-lim, lim), "aileron": (-lim, lim), "rudder": (-lim, lim), "throttle": (0.0, 1.0)},
        validity={"alpha": (-0.25, 0.35), "beta": (-0.35, 0.35), "va": (10.0, 40.0)},
        trim=trim,
        parameters=parameters,
        long_names=dict(_LONG_NAMES),
        airspeed_unit="m/s",
        altitude_unit="m",
        citation=CITATION,
    )

