"""The built-in F-16 model of Stevens, Lewis & Johnson (13 states, 4 inputs, imperial units).

Nonlinear flat-earth 6-DoF rigid-body model with the NASA TP-1538 wind-tunnel data, the
first-order engine power lag and the book's air-data routine, as in Stevens, B. L., Lewis, F. L.,
and Johnson, E. N., *Aircraft Control and Simulation*, 3rd ed., Wiley, 2015, Sec. 3.5-3.6 and
Appendix A. Data are packaged in ``data/f16_stevens_lewis.json`` (which records the variant and
the typos that were avoided). The moment equations use the book's rounded inertia constants
c1..c9, which reproduce the published derivative check (SLJ Table 3.5-2).

States ``x = (vt, alpha, beta, phi, theta, psi, p, q, r, north, east, h, pow)`` in ft/s, rad,
rad/s, ft and percent power; inputs ``u = (throttle, elevator, aileron, rudder)`` with throttle
in 0..1 and surfaces in deg. Parameter ``xcg``: c.g. position as a fraction of the mean
aerodynamic chord (the aerodynamic data are referred to ``xcgr = 0.35``).

Examples
--------
>>> from schedgen.models.f16 import build
>>> m = build(xcg=0.35)
>>> m.states[:3], m.inputs[0]
(['vt', 'alpha', 'beta'], 'throttle')
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from schedgen.errors import ModelError
from schedgen.models.base import Model
from schedgen.models.sixdof import FlightState, six_dof_trim
from schedgen.models.tables import Axis, Table1D, Table2D

__all__ = ["build", "load_data", "tgear", "STATES", "INPUTS", "OUTPUTS"]

STATES: tuple[str, ...] = ("vt", "alpha", "beta", "phi", "theta", "psi", "p", "q", "r", "north", "east", "h", "pow")
INPUTS: tuple[str, ...] = ("throttle", "elevator", "aileron", "rudder")
OUTPUTS: tuple[str, ...] = ("nz", "ny", "p_stab", "r_stab", "mach", "qbar", "gamma")

CITATION = (
    "Stevens, B. L., Lewis, F. L., and Johnson, E. N., Aircraft Control and Simulation, 3rd ed., "
    "Wiley, 2015, Sec. 3.5-3.6 and Appendix A (F-16 model); data from NASA TP-1538 (Nguyen et al., 1979)"
)

_UNITS: dict[str, str] = {
    "vt": "ft/s", "alpha": "rad", "beta": "rad", "phi": "rad", "theta": "rad", "psi": "rad",
    "p": "rad/s", "q": "rad/s", "r": "rad/s", "north": "ft", "east": "ft", "h": "ft", "pow": "percent",
    "throttle": "1", "elevator": "deg", "aileron": "deg", "rudder": "deg",
    "nz": "g", "ny": "g", "p_stab": "rad/s", "r_stab": "rad/s", "mach": "1", "qbar": "lbf/ft^2", "gamma": "rad",
    "xcg": "fraction of mean aerodynamic chord",
}  # fmt: skip

_LONG_NAMES: dict[str, str] = {
    "vt": "true airspeed", "alpha": "angle of attack", "beta": "sideslip angle",
    "phi": "roll angle", "theta": "pitch angle", "psi": "heading (yaw angle)",
    "p": "body roll rate", "q": "body pitch rate", "r": "body yaw rate",
    "north": "north position", "east": "east position", "h": "altitude",
    "pow": "engine power level",
    "throttle": "throttle setting", "elevator": "elevator deflection",
    "aileron": "aileron deflection", "rudder": "rudder deflection",
    "nz": "normal load factor at the c.g. (positive up, 1 in level flight)",
    "ny": "lateral load factor at the c.g. (positive right)",
    "p_stab": "stability-axis roll rate", "r_stab": "stability-axis yaw rate",
    "mach": "Mach number", "qbar": "dynamic pressure", "gamma": "flight path angle",
    "xcg": "longitudinal c.g. position",
}  # fmt: skip


@functools.cache
def load_data() -> dict[str, Any]:
    """The packaged F-16 data (tables, breakpoints, constants) as a dict.

    Returns
    -------
    dict
        Parsed ``schedgen/models/data/f16_stevens_lewis.json``. Do not modify it (it is cached).
    """
    path = Path(__file__).with_name("data") / "f16_stevens_lewis.json"
    if path.is_file():  # installed as files (as pip does): no importlib.resources machinery to import
        return json.loads(path.read_text(encoding="utf-8"))
    from importlib import resources  # e.g. a zipped install

    return json.loads(resources.files("schedgen.models").joinpath("data/f16_stevens_lewis.json").read_text(encoding="utf-8"))


def tgear(throttle: Any) -> Any:
    """Commanded engine power (percent) from the throttle setting (SLJ ``TGEAR``).

    Works on casadi symbols and on numbers (a float in, a float out).
    """
    d = load_data()["engine"]["tgear"]
    low = d["low_slope"] * throttle
    high = d["high_slope"] * throttle + d["high_offset"]
    if isinstance(throttle, (ca.SX, ca.MX, ca.DM)):
        return ca.if_else(throttle <= d["throttle_breakpoint"], low, high)
    return np.where(np.asarray(throttle) <= d["throttle_breakpoint"], low, high)[()]


def _rtau(dp: ca.SX, d: dict[str, float]) -> ca.SX:
    # 1.0 below dp_small, 0.1 above dp_large, linear between: the clamp of the linear law is the same
    return ca.fmin(d["rtau_small"], ca.fmax(d["rtau_large"], d["intercept"] + d["slope"] * dp))


def _pow_dot(power: ca.SX, cpow: ca.SX, d: dict[str, float], r: dict[str, float]) -> ca.SX:
    """Engine power lag (SLJ ``PDOT``), with afterburner light-off/cut-off targets."""
    thr = d["threshold_pct"]
    p_high = power >= thr
    target = ca.if_else(cpow >= thr, ca.if_else(p_high, cpow, d["ab_on_target_pct"]), ca.if_else(p_high, d["ab_off_target_pct"], cpow))
    rate = ca.if_else(p_high, d["fixed_rate_per_s"], _rtau(target - power, r))
    return rate * (target - power)


class _Tables:
    """All lookup tables of the model, built once from the packaged data."""

    def __init__(self, data: dict[str, Any]) -> None:
        aero = data["aero"]
        self.alpha = Axis(aero["alpha_deg"], "alpha_deg")
        el = Axis(aero["CX"]["breakpoints"]["el_deg"], "el_deg")
        assert aero["CM"]["breakpoints"]["el_deg"] == aero["CX"]["breakpoints"]["el_deg"]
        self.el = el
        self.cx = Table2D(el, self.alpha, aero["CX"]["values"])
        self.cm = Table2D(el, self.alpha, aero["CM"]["values"])
        self.cz0 = Table1D(self.alpha, aero["CZ"]["values"])
        # CL, CN are tabulated for |beta| and are odd in beta; their odd extension over
        # [-30, 30] deg is the same piecewise-linear function (the beta = 0 row is zero), but
        # has the correct derivative at beta = 0 (sign(beta) * f(|beta|) differentiates to 0 there)
        abs_beta = aero["CL"]["breakpoints"]["abs_beta_deg"]
        if abs_beta[0] != 0.0 or any(v != 0.0 for v in aero["CL"]["values"][0] + aero["CN"]["values"][0]):
            raise ModelError("f16 data: the CL/CN tables must start with a zero row at |beta| = 0")
        self.beta_odd = Axis([-b for b in reversed(abs_beta[1:])] + abs_beta, "beta_deg")
        self.cl = Table2D(self.beta_odd, self.alpha, self._odd(aero["CL"]["values"]))
        self.cn = Table2D(self.beta_odd, self.alpha, self._odd(aero["CN"]["values"]))
        self.beta = Axis(aero["DLDA"]["breakpoints"]["beta_deg"], "beta_deg")
        for name in ("DLDA", "DLDR", "DNDA", "DNDR"):
            assert aero[name]["breakpoints"]["beta_deg"] == aero["DLDA"]["breakpoints"]["beta_deg"]
        self.dlda = Table2D(self.beta, self.alpha, aero["DLDA"]["values"])
        self.dldr = Table2D(self.beta, self.alpha, aero["DLDR"]["values"])
        self.dnda = Table2D(self.beta, self.alpha, aero["DNDA"]["values"])
        self.dndr = Table2D(self.beta, self.alpha, aero["DNDR"]["values"])
        self.damp = {k: Table1D(self.alpha, v) for k, v in aero["DAMP"]["coefficients"].items()}
        thrust = data["engine"]["thrust"]
        self.alt = Axis(thrust["IDLE"]["breakpoints"]["alt_ft"], "alt_ft")
        self.mach = Axis(thrust["IDLE"]["breakpoints"]["mach"], "mach")
        self.idle = Table2D(self.alt, self.mach, thrust["IDLE"]["values"])
        self.mil = Table2D(self.alt, self.mach, thrust["MIL"]["values"])
        self.max = Table2D(self.alt, self.mach, thrust["MAX"]["values"])

    @staticmethod
    def _odd(values: list[list[float]]) -> np.ndarray:
        v = np.asarray(values, dtype=float)
        return np.vstack([-v[:0:-1], v])


@functools.cache
def _tables() -> _Tables:
    return _Tables(load_data())


def _atmosphere(vt: ca.SX, h: ca.SX, a: dict[str, float]) -> tuple[ca.SX, ca.SX]:
    """Mach number and dynamic pressure from the SLJ air-data routine ``ADC``."""
    tfac = 1 - a["tfac_slope_per_ft"] * h
    temp = ca.if_else(h >= a["tropopause_ft"], a["T_strat_R"], a["T0_R"] * tfac)
    rho = a["rho0_slug_ft3"] * tfac ** a["density_exponent"]
    mach = vt / ca.sqrt(a["gamma"] * a["R_gas_ft_lbf_slug_R"] * temp)
    qbar = 0.5 * rho * vt**2
    return mach, qbar


def _equations(x: ca.SX, u: ca.SX, xcg: float) -> tuple[ca.SX, ca.SX]:
    """State derivative and outputs of the F-16 at ``(x, u)`` as SX expressions."""
    d = load_data()
    t = _tables()
    mass, geo, aero = d["mass"], d["geometry"], d["aero"]
    g = mass["g_ft_s2"]
    rm = mass["inverse_mass_per_slug"]  # the book's 1/m (the published checks use it)
    c1, c2, c3, c4, c5, c6, c7, c8, c9 = mass["c1_to_c9"]
    hx = mass["hx_slug_ft2_s"]
    S, b, cbar, xcgr = geo["S_ft2"], geo["b_ft"], geo["cbar_ft"], geo["xcgr"]
    r2d = d["conventions"]["rad_to_deg"]

    vt, alpha, beta, phi, theta, psi, p, q, r, _north, _east, h, power = (x[i] for i in range(13))
    thtl, el, ail, rdr = (u[i] for i in range(4))
    alpha_deg, beta_deg = alpha * r2d, beta * r2d

    mach, qbar = _atmosphere(vt, h, d["atmosphere"])

    # engine: power lag towards the commanded power, thrust interpolated idle-mil-max
    eng = d["engine"]
    cpow = tgear(thtl)
    pow_dot = _pow_dot(power, cpow, eng["pdot"], eng["rtau"])
    b_alt, b_mach = t.alt.basis(h), t.mach.basis(mach)
    t_idle = t.idle(h, mach, b_alt, b_mach)
    t_mil = t.mil(h, mach, b_alt, b_mach)
    t_max = t.max(h, mach, b_alt, b_mach)
    sw = eng["thrust"]["mil_switch_pct"]
    thrust = ca.if_else(power < sw, t_idle + (t_mil - t_idle) * power / sw, t_mil + (t_max - t_mil) * (power - sw) / sw)

    # aerodynamic build-up; the alpha, beta and elevator bases are shared by all tables
    ba, bb, bbo, be = t.alpha.basis(alpha_deg), t.beta.basis(beta_deg), t.beta_odd.basis(beta_deg), t.el.basis(el)
    dail = ail / aero["ail_normalization_deg"]
    drdr = rdr / aero["rdr_normalization_deg"]
    cz_d, cy_d = aero["CZ"], aero["CY"]
    cx = t.cx(el, alpha_deg, be, ba)
    cz = t.cz0(alpha_deg, ba) * (1 - (beta_deg / cz_d["beta_scale_deg"]) ** 2) + cz_d["el_coefficient"] * el / cz_d["el_normalization_deg"]
    cy = (
        cy_d["beta_coefficient_per_deg"] * beta_deg
        + cy_d["ail_coefficient"] * ail / cy_d["ail_normalization_deg"]
        + cy_d["rdr_coefficient"] * rdr / cy_d["rdr_normalization_deg"]
    )
    cm = t.cm(el, alpha_deg, be, ba)
    cl = t.cl(beta_deg, alpha_deg, bbo, ba) + t.dlda(beta_deg, alpha_deg, bb, ba) * dail + t.dldr(beta_deg, alpha_deg, bb, ba) * drdr
    cn = t.cn(beta_deg, alpha_deg, bbo, ba) + t.dnda(beta_deg, alpha_deg, bb, ba) * dail + t.dndr(beta_deg, alpha_deg, bb, ba) * drdr
    dmp = {k: tab(alpha_deg, ba) for k, tab in t.damp.items()}
    cq = cbar * q / (2 * vt)
    b2v = b / (2 * vt)
    cx = cx + cq * dmp["CXq"]
    cy = cy + b2v * (dmp["CYr"] * r + dmp["CYp"] * p)
    cz = cz + cq * dmp["CZq"]
    cl = cl + b2v * (dmp["Clr"] * r + dmp["Clp"] * p)
    # moment transfer to the actual c.g. uses the total CZ, CY (after damping), as in the book
    cm = cm + cq * dmp["Cmq"] + cz * (xcgr - xcg)
    cn = cn + b2v * (dmp["Cnr"] * r + dmp["Cnp"] * p) - cy * (xcgr - xcg) * cbar / b

    # rigid body: translational accelerations in body axes, then wind-axis states
    cb = ca.cos(beta)
    U, V, W = vt * ca.cos(alpha) * cb, vt * ca.sin(beta), vt * ca.sin(alpha) * cb
    sth, cth, sph, cph, sps, cps = ca.sin(theta), ca.cos(theta), ca.sin(phi), ca.cos(phi), ca.sin(psi), ca.cos(psi)
    qs = qbar * S
    ay, az = rm * qs * cy, rm * qs * cz
    u_dot = r * V - q * W - g * sth + rm * (qs * cx + thrust)
    v_dot = p * W - r * U + g * cth * sph + ay
    w_dot = q * U - p * V + g * cth * cph + az
    uw2 = U * U + W * W
    vt_dot = (U * u_dot + V * v_dot + W * w_dot) / vt
    alpha_dot = (U * w_dot - W * u_dot) / uw2
    beta_dot = (vt * v_dot - V * vt_dot) * cb / uw2

    # Euler kinematics (3-2-1)
    qsph_rcph = q * sph + r * cph
    phi_dot = p + sth / cth * qsph_rcph
    theta_dot = q * cph - r * sph
    psi_dot = qsph_rcph / cth

    # moments with the book's rounded inertia combinations c1..c9 and engine momentum hx
    roll, pitch, yaw = qs * b * cl, qs * cbar * cm, qs * b * cn
    p_dot = (c1 * r + c2 * p) * q + c3 * roll + c4 * (yaw + hx * q)
    q_dot = c5 * p * r - c6 * (p * p - r * r) + c7 * (pitch - hx * r)
    r_dot = (c8 * p - c2 * r) * q + c4 * roll + c9 * (yaw + hx * q)

    # navigation (altitude positive up)
    north_dot = U * cth * cps + V * (sph * sth * cps - cph * sps) + W * (cph * sth * cps + sph * sps)
    east_dot = U * cth * sps + V * (sph * sth * sps + cph * cps) + W * (cph * sth * sps - sph * cps)
    h_dot = U * sth - V * sph * cth - W * cph * cth

    xdot = ca.vertcat(vt_dot, alpha_dot, beta_dot, phi_dot, theta_dot, psi_dot, p_dot, q_dot, r_dot, north_dot, east_dot, h_dot, pow_dot)

    # outputs: load factors are the aerodynamic specific force over g (thrust is along body x)
    nz = -az / g
    ny = ay / g
    p_stab = p * ca.cos(alpha) + r * ca.sin(alpha)
    r_stab = r * ca.cos(alpha) - p * ca.sin(alpha)
    gamma = ca.asin(ca.fmin(1, ca.fmax(-1, h_dot / vt)))  # clamp: rounding may leave |h_dot| > vt
    y = ca.vertcat(nz, ny, p_stab, r_stab, mach, qbar, gamma)
    return xdot, y


def build(xcg: float = 0.35) -> Model:
    """Build the F-16 model with the c.g. at ``xcg``.

    Parameters
    ----------
    xcg : float, default 0.35
        Longitudinal c.g. position, fraction of the mean aerodynamic chord (published cases use
        0.30, 0.35 and 0.38; the aerodynamic reference point is 0.35).

    Returns
    -------
    Model
        States, inputs and outputs as in the module docstring. Outputs: ``nz`` and ``ny`` are the
        aerodynamic specific force along body -z and +y in g, i.e. ``nz = -qbar S CZ / (m g)``
        (about 1 in level trim, positive when the lift pulls up), ``ny = qbar S CY / (m g)``;
        ``p_stab = p cos(alpha) + r sin(alpha)``, ``r_stab = r cos(alpha) - p sin(alpha)``;
        ``mach``, ``qbar`` from the book's atmosphere; ``gamma`` from ``h_dot = vt sin(gamma)``.

    Raises
    ------
    ModelError
        If ``xcg`` is not a finite number in [0, 1].
    """
    try:
        xcg = float(xcg)
    except (TypeError, ValueError):
        raise ModelError(f"model.parameters.xcg: expected a number (fraction of the mean aerodynamic chord), got {xcg!r}") from None
    if not (math.isfinite(xcg) and 0.0 <= xcg <= 1.0):
        raise ModelError(f"model.parameters.xcg: {xcg} is outside [0, 1] (fraction of the mean aerodynamic chord)")

    d = load_data()
    x = ca.SX.sym("x", len(STATES))
    u = ca.SX.sym("u", len(INPUTS))
    xdot, y = _equations(x, u, xcg)
    dynamics = ca.Function("f16_dynamics", [x, u], [xdot], ["x", "u"], ["xdot"])
    outputs = ca.Function("f16_outputs", [x, u], [y], ["x", "u"], ["y"])

    lim = d["controls"]
    input_limits = {
        "throttle": (lim["thtl_min"], lim["thtl_max"]),
        "elevator": (lim["el_min_deg"], lim["el_max_deg"]),
        "aileron": (lim["ail_min_deg"], lim["ail_max_deg"]),
        "rudder": (lim["rdr_min_deg"], lim["rdr_max_deg"]),
    }
    r2d = d["conventions"]["rad_to_deg"]
    alpha_bp, beta_bp = d["aero"]["alpha_deg"], d["aero"]["DLDA"]["breakpoints"]["beta_deg"]
    thrust = d["engine"]["thrust"]["IDLE"]["breakpoints"]
    # where the aero and thrust data are tabulated (angles in rad with the lookup's own factor)
    validity = {
        "alpha": (alpha_bp[0] / r2d, alpha_bp[-1] / r2d),
        "beta": (beta_bp[0] / r2d, beta_bp[-1] / r2d),
        "mach": (thrust["mach"][0], thrust["mach"][-1]),
        "h": (thrust["alt_ft"][0], thrust["alt_ft"][-1]),
    }

    def compose(flight: FlightState, uu: ca.SX) -> ca.SX:
        zero = ca.SX(0)
        # the engine is at equilibrium: power equals the commanded power, so pow_dot = 0
        return ca.vertcat(
            flight["airspeed"], flight["alpha"], flight["beta"], flight["phi"], flight["theta"], zero,
            flight["p"], flight["q"], flight["r"], zero, zero, flight["altitude"], tgear(uu[0]),
        )  # fmt: skip

    lo = [input_limits[n][0] for n in INPUTS]
    hi = [input_limits[n][1] for n in INPUTS]
    trim = six_dof_trim(
        compose,
        n_inputs=len(INPUTS),
        input_names=list(INPUTS),
        residuals=["vt", "alpha", "beta", "p", "q", "r"],
        g=d["mass"]["g_ft_s2"],
        guess=[0.1, 0.0, 0.3, -2.0, 0.0, 0.0],
        lower=[-0.17, -0.5, *lo],
        upper=[0.9, 0.5, *hi],
    )
    return Model(
        name="f16",
        states=list(STATES),
        inputs=list(INPUTS),
        outputs=list(OUTPUTS),
        units=dict(_UNITS),
        dynamics=dynamics,
        output_function=outputs,
        input_limits=input_limits,
        validity=validity,
        trim=trim,
        parameters={"xcg": xcg},
        long_names=dict(_LONG_NAMES),
        airspeed_unit="ft/s",
        altitude_unit="ft",
        citation=CITATION,
    )
