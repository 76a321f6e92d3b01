"""JSBSim's standard atmosphere (``FGStandardAtmosphere``, standard day, dry air) in CasADi.

The 1976 U.S. Standard Atmosphere as JSBSim tabulates it: temperature linear in geopotential
altitude between the table's breakpoints, pressure from the hydrostatic law layer by layer
(Standard Atmosphere eqs. 33a/33b), density from the ideal gas law with JSBSim's gas constant
``R = R* / M_air`` (``R* = 8.31432`` J/(mol K) in JSBSim's slug-ft-Rankine units). The constants and
the geometric-to-geopotential conversion (radius 6356.766 km) are JSBSim's own, so that the model
sees the same air data as the simulator; the schedgen ISA module (``schedgen.atmosphere``) differs
from it in the last digits (gas constant, table). Temperature bias, gradients and humidity, which a
JSBSim user can set at run time, are not modelled (standard day).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["G0", "GAMMA", "P_SL", "RHO_SL", "R_DRY", "T_SL", "air_data", "density_altitude", "total_pressure"]

_FT = 0.3048
_KG_TO_SLUG = 0.06852168
_RSTAR = 8.31432 * _KG_TO_SLUG / (1.8 * _FT * _FT)
_MAIR = 28.9645 * _KG_TO_SLUG / 1000.0
#: Gas constant of dry air (ft lbf / (slug R)) and ratio of specific heats, as in JSBSim.
R_DRY = _RSTAR / _MAIR
GAMMA = 1.4
#: Standard gravity (ft/s^2) used by the hydrostatic law.
G0 = 9.80665 / _FT
#: Sea-level standard pressure (lbf/ft^2), temperature (R) and density (slug/ft^3).
P_SL = 2116.228
T_SL = 518.67
RHO_SL = P_SL / (R_DRY * T_SL)
_EARTH_RADIUS = 6356766.0 / _FT
#: Sutherland's law of JSBSim (``FGAtmosphere``): mu = beta T^1.5 / (S + T), slug/(ft s), T in R.
VISCOSITY_BETA = 2.269690e-08
SUTHERLAND = 198.72

#: Geopotential altitude (ft) and temperature (R) breakpoints of FGStandardAtmosphere.
_H = np.array([0.0, 36089.2388, 65616.7979, 104986.8766, 154199.4751, 167322.8346, 232939.6325, 278385.8268, 298556.4304])
_T = np.array([518.67, 389.97, 389.97, 411.57, 487.17, 487.17, 386.37, 336.5028, 336.5028])
_L = np.diff(_T) / np.diff(_H)


def _pressure_breakpoints() -> np.ndarray:
    p = [P_SL]
    for b in range(len(_H) - 1):
        dh = _H[b + 1] - _H[b]
        if _L[b] != 0.0:
            p.append(p[-1] * (_T[b] / (_T[b] + _L[b] * dh)) ** (G0 / (R_DRY * _L[b])))
        else:
            p.append(p[-1] * math.exp(-G0 * dh / (R_DRY * _T[b])))
    return np.array(p)


_P = _pressure_breakpoints()
_RHO = _P / (R_DRY * _T)


def _geopotential(h: ca.SX) -> ca.SX:
    return h * _EARTH_RADIUS / (_EARTH_RADIUS + h)


def _geometric(H: ca.SX) -> ca.SX:
    return H * _EARTH_RADIUS / (_EARTH_RADIUS - H)


def _layer_pressure(H: ca.SX, b: int) -> ca.SX:
    dh = H - _H[b]
    if _L[b] != 0.0:
        return _P[b] * (_T[b] / (_T[b] + _L[b] * dh)) ** (G0 / (R_DRY * _L[b]))
    return _P[b] * ca.exp(-G0 * dh / (R_DRY * _T[b]))


def air_data(h: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """Temperature (R), pressure (psf), density (slug/ft^3) and speed of sound (ft/s).

    Parameters
    ----------
    h : casadi.SX
        Geometric altitude above sea level (ft). Below sea level the first lapse rate is
        extrapolated and above the table's top the temperature is held, as JSBSim does.
    """
    H = _geopotential(h)
    # temperature: the table interpolated (held above the top), lapse extrapolated below 0
    T = ca.SX(_T[0]) + _L[0] * ca.fmin(H, _H[1])
    for b in range(1, len(_L)):
        if _L[b] != 0.0:
            T = T + _L[b] * ca.fmin(ca.fmax(H - _H[b], 0.0), _H[b + 1] - _H[b])
    # pressure: the layer that holds H (JSBSim picks the layer by the same comparisons)
    p = _layer_pressure(H, len(_L) - 1)
    for b in range(len(_L) - 2, -1, -1):
        p = ca.if_else(H < _H[b + 1], _layer_pressure(H, b), p)
    rho = p / (R_DRY * T)
    a = ca.sqrt(GAMMA * R_DRY * T)
    return T, p, rho, a


def density_altitude(rho: ca.SX) -> ca.SX:
    """JSBSim's density altitude (ft, geometric) of a density (``CalculateDensityAltitude``)."""
    def layer(b: int) -> ca.SX:
        if _L[b] != 0.0:
            return _H[b] + (_T[b] / _L[b]) * ((rho / _RHO[b]) ** (-1.0 / (1.0 + G0 / (R_DRY * _L[b]))) - 1.0)
        return _H[b] + (-R_DRY * _T[b] / G0) * ca.log(rho / _RHO[b])

    # the first layer b whose upper density breakpoint is at or below rho (JSBSim's search)
    out = layer(len(_L) - 1)
    for b in range(len(_L) - 2, -1, -1):
        out = ca.if_else(rho >= _RHO[b + 1], layer(b), out)
    return _geometric(out)


def total_pressure(mach: ca.SX, p: ca.SX) -> ca.SX:
    """Pitot total pressure (``FGAuxiliary::PitotTotalPressure``): isentropic below Mach 1,
    Rayleigh pitot formula above."""
    a = (GAMMA - 1.0) / 2.0
    b = GAMMA / (GAMMA - 1.0)
    c = 2.0 * b
    d = 1.0 / (GAMMA - 1.0)
    coeff = (0.5 * (GAMMA + 1.0)) ** b * ((GAMMA + 1.0) / (GAMMA - 1.0)) ** d
    sub = p * (1.0 + a * mach * mach) ** b
    sup = p * coeff * mach**c / (c * mach * mach - 1.0) ** d
    return ca.if_else(mach < 1.0, sub, sup)
