"""The ISA / 1976 US Standard Atmosphere below 20 km, for floats, numpy arrays and CasADi symbols.

Two layers of the standard (U.S. Standard Atmosphere, 1976, NOAA-S/T 76-1562; identical to the
ICAO Standard Atmosphere, Doc 7488/3, below 32 km) are modelled:

* troposphere, 0 to 11 km geopotential: temperature falls at 6.5 K/km from 288.15 K,
* lower stratosphere, 11 to 20 km geopotential: isothermal at 216.65 K.

Altitude arguments are **geometric** altitude in m by default. They are converted to geopotential
altitude ``H = r0 h / (r0 + h)`` with the standard's effective Earth radius ``r0 = 6356.766 km``,
which is how the 1976 standard defines its geometric-altitude tables. The approximations are
the standard's own: a latitude-independent sea-level gravity ``g0`` and a spherical Earth of
radius ``r0`` for the geopotential. Pass ``geopotential=True`` to give ``H`` directly (the two
differ by ``h**2 / r0``: 19 m at 11 km). Above 20 km the isothermal layer is extrapolated, which
the standard does not support (its next layer warms at 1 K/km); below sea level the tropospheric
lapse is extrapolated, as the standard does down to -5 km.

All functions use only ``fmin``, ``fmax``, ``exp``, ``sqrt`` and powers, so they accept a float,
a numpy array or a ``casadi.SX``/``MX``/``DM`` expression and return the same kind. There are no
branches: the layer switch is a clamp of the altitude, which keeps the expression graph small and
continuous across the tropopause.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any, TypeVar

import casadi as ca
import numpy as np

__all__ = [
    "G0",
    "R_AIR",
    "GAMMA_AIR",
    "T0",
    "P0",
    "RHO0",
    "LAPSE_RATE",
    "H_TROPOPAUSE",
    "H_TOP",
    "EARTH_RADIUS",
    "geopotential_altitude",
    "temperature",
    "pressure",
    "density",
    "speed_of_sound",
    "isa",
]

Altitude = TypeVar("Altitude", float, np.ndarray, ca.SX, ca.MX, ca.DM)

#: Standard sea-level gravity (m/s^2).
G0: float = 9.80665
#: Specific gas constant of dry air, R* / M0 = 8.31432 / 0.0289644 (J/(kg K)), as in the 1976 standard.
R_AIR: float = 287.05287
#: Ratio of specific heats of air.
GAMMA_AIR: float = 1.4
#: Sea-level temperature (K) and pressure (Pa).
T0: float = 288.15
P0: float = 101325.0
#: Sea-level density (kg/m^3), 1.2250 in the tables.
RHO0: float = P0 / (R_AIR * T0)
#: Tropospheric temperature lapse rate (K/m).
LAPSE_RATE: float = 0.0065
#: Geopotential altitude of the tropopause and of the top of the isothermal layer (m).
H_TROPOPAUSE: float = 11000.0
H_TOP: float = 20000.0
#: Effective Earth radius of the geopotential conversion (m).
EARTH_RADIUS: float = 6356766.0

_T11 = T0 - LAPSE_RATE * H_TROPOPAUSE  # 216.65 K
_EXPONENT = G0 / (R_AIR * LAPSE_RATE)  # 5.25588: troposphere p ~ T**_EXPONENT
_INV_SCALE_HEIGHT = G0 / (R_AIR * _T11)  # 1/m, isothermal layer p ~ exp(-dH / scale height)


def _ops(h: Any) -> ModuleType:
    """The module whose fmin/fmax/exp/sqrt fit the argument: casadi for symbols, numpy otherwise."""
    return ca if isinstance(h, (ca.SX, ca.MX, ca.DM)) else np


def geopotential_altitude(h: Altitude) -> Altitude:
    """Geopotential altitude from geometric altitude.

    Parameters
    ----------
    h : float, numpy.ndarray or casadi expression
        Geometric altitude (m).

    Returns
    -------
    Same type as ``h``
        ``H = r0 h / (r0 + h)`` (m), with ``r0`` = :data:`EARTH_RADIUS`.
    """
    return EARTH_RADIUS * h / (EARTH_RADIUS + h)


def _H(h: Altitude, geopotential: bool) -> Altitude:
    return h if geopotential else geopotential_altitude(h)


def temperature(h: Altitude, geopotential: bool = False) -> Altitude:
    """Static air temperature.

    Parameters
    ----------
    h : float, numpy.ndarray or casadi expression
        Altitude (m), geometric unless ``geopotential`` is true.
    geopotential : bool, optional
        Take ``h`` as geopotential altitude.

    Returns
    -------
    Same type as ``h``
        Temperature (K).
    """
    H = _H(h, geopotential)
    return T0 - LAPSE_RATE * _ops(H).fmin(H, H_TROPOPAUSE)


def pressure(h: Altitude, geopotential: bool = False) -> Altitude:
    """Static air pressure.

    Parameters
    ----------
    h : float, numpy.ndarray or casadi expression
        Altitude (m), geometric unless ``geopotential`` is true.
    geopotential : bool, optional
        Take ``h`` as geopotential altitude.

    Returns
    -------
    Same type as ``h``
        Pressure (Pa).
    """
    H = _H(h, geopotential)
    ops = _ops(H)
    # Tropospheric law up to the tropopause (clamped), times the isothermal decay above it.
    T = T0 - LAPSE_RATE * ops.fmin(H, H_TROPOPAUSE)
    return P0 * (T / T0) ** _EXPONENT * ops.exp(-_INV_SCALE_HEIGHT * ops.fmax(H - H_TROPOPAUSE, 0.0))


def density(h: Altitude, geopotential: bool = False) -> Altitude:
    """Air density from the ideal-gas law.

    Parameters
    ----------
    h : float, numpy.ndarray or casadi expression
        Altitude (m), geometric unless ``geopotential`` is true.
    geopotential : bool, optional
        Take ``h`` as geopotential altitude.

    Returns
    -------
    Same type as ``h``
        Density (kg/m^3).

    Examples
    --------
    >>> round(float(density(0.0)), 4)
    1.225
    """
    return pressure(h, geopotential) / (R_AIR * temperature(h, geopotential))


def speed_of_sound(h: Altitude, geopotential: bool = False) -> Altitude:
    """Speed of sound ``sqrt(gamma R T)``.

    Parameters
    ----------
    h : float, numpy.ndarray or casadi expression
        Altitude (m), geometric unless ``geopotential`` is true.
    geopotential : bool, optional
        Take ``h`` as geopotential altitude.

    Returns
    -------
    Same type as ``h``
        Speed of sound (m/s).
    """
    T = temperature(h, geopotential)
    return _ops(T).sqrt(GAMMA_AIR * R_AIR * T)


def isa(h: Altitude, geopotential: bool = False) -> tuple[Altitude, Altitude, Altitude, Altitude]:
    """Temperature, pressure, density and speed of sound at once (shares the subexpressions).

    Parameters
    ----------
    h : float, numpy.ndarray or casadi expression
        Altitude (m), geometric unless ``geopotential`` is true.
    geopotential : bool, optional
        Take ``h`` as geopotential altitude.

    Returns
    -------
    T, p, rho, a
        Temperature (K), pressure (Pa), density (kg/m^3), speed of sound (m/s).
    """
    T = temperature(h, geopotential)
    p = pressure(h, geopotential)
    return T, p, p / (R_AIR * T), _ops(T).sqrt(GAMMA_AIR * R_AIR * T)
