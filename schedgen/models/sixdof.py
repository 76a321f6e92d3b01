"""The shared 6-DoF trim formulation (steady wings-level, climbing, turning or pulling-up flight).

Free variables are ``alpha``, ``beta`` and every model input. The attitude follows from the
flight condition: the bank angle from the turn-coordination constraint and the pitch angle from
the rate-of-climb constraint (Stevens, Lewis & Johnson, *Aircraft Control and Simulation*, 3rd
ed., Sec. 3.6), and the body rates from the turn rate (and, for a symmetric pull-up, the pitch
rate). A model says where these quantities go in its state vector through a ``compose`` callable.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from schedgen.errors import ModelError
from schedgen.models.base import CONDITION, TrimFormulation

__all__ = ["FlightState", "six_dof_trim", "compose_by_names", "attitude_from_condition"]

#: Symbols handed to ``compose``: airspeed, alpha, beta, phi, theta, p, q, r, altitude.
FlightState = dict[str, ca.SX]

ROLES = ("airspeed", "alpha", "beta", "phi", "theta", "p", "q", "r", "altitude")


def attitude_from_condition(
    alpha: ca.SX, beta: ca.SX, airspeed: ca.SX, gamma: ca.SX, turn_rate: ca.SX, pitch_rate: ca.SX, g: float
) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    """Bank, pitch and body rates of a steady coordinated turn / climb / pull-up.

    Implements the SLJ turn-coordination constraint (phi) and rate-of-climb constraint (theta);
    with zero turn rate they reduce to phi = 0 and theta = alpha + gamma (for beta = 0).

    Returns
    -------
    phi, theta, p, q, r : casadi.SX
    """
    G = turn_rate * airspeed / g
    b = ca.sin(gamma) / ca.cos(beta)
    a = 1 - G * ca.tan(alpha) * ca.sin(beta)
    c = 1 + G**2 * ca.cos(beta) ** 2
    num = (a - b**2) + b * ca.tan(alpha) * ca.sqrt(c * (1 - b**2) + G**2 * ca.sin(beta) ** 2)
    den = a**2 - b**2 * (1 + c * ca.tan(alpha) ** 2)
    phi = ca.atan(G * ca.cos(beta) / ca.cos(alpha) * num / den)
    ca_ = ca.cos(alpha) * ca.cos(beta)
    cb_ = ca.sin(phi) * ca.sin(beta) + ca.cos(phi) * ca.sin(alpha) * ca.cos(beta)
    sg = ca.sin(gamma)
    # SLJ's tan(theta) = (a b + sg root) / (a^2 - sg^2) loses the quadrant when |gamma - alpha| > 90
    # deg (a steep climb at negative alpha: theta came out 180 deg off). Its numerator and
    # denominator are sin(theta) and cos(theta) times (a root + b sg), which changes sign there;
    # these two are sin(theta) and cos(theta) times a^2 + b^2 > 0: theta = atan2(b, a) + asin(sg / R).
    root = ca.sqrt(ca_**2 + cb_**2 - sg**2)
    theta = ca.atan2(ca_ * sg + cb_ * root, ca_ * root - cb_ * sg)
    p = -turn_rate * ca.sin(theta)
    q = turn_rate * ca.cos(theta) * ca.sin(phi) + pitch_rate
    r = turn_rate * ca.cos(theta) * ca.cos(phi)
    return phi, theta, p, q, r


def six_dof_trim(
    compose: Callable[[FlightState, ca.SX], ca.SX],
    n_inputs: int,
    input_names: Sequence[str],
    residuals: Sequence[str],
    g: float,
    guess: Sequence[float],
    lower: Sequence[float],
    upper: Sequence[float],
) -> TrimFormulation:
    """Build the shared 6-DoF trim formulation for a model.

    Parameters
    ----------
    compose : callable
        ``compose(flight, u) -> x``: the model's state vector (casadi SX) from the symbols in
        ``flight`` (keys ``airspeed, alpha, beta, phi, theta, p, q, r, altitude``) and the
        input vector ``u``. States not fixed by the condition (positions, heading, engine
        state at equilibrium) are set here.
    n_inputs : int
        Number of model inputs (all are free trim variables).
    input_names : sequence of str
        Names of the inputs, used to name the free variables.
    residuals : sequence of str
        The six state names whose derivatives must vanish (translational and angular
        accelerations, in whatever coordinates the model uses).
    g : float
        Gravitational acceleration in the model's units.
    guess, lower, upper : sequence of float
        Start value and bounds of ``z = (alpha, beta, inputs...)`` (alpha, beta in rad).

    Returns
    -------
    TrimFormulation
    """
    if len(residuals) != 2 + n_inputs:
        raise ModelError(f"six_dof_trim: {len(residuals)} residuals for {2 + n_inputs} free variables (alpha, beta, inputs)")
    z = ca.SX.sym("z", 2 + n_inputs)
    c = ca.SX.sym("c", len(CONDITION))
    altitude, airspeed, gamma, turn_rate, pitch_rate = (c[i] for i in range(len(CONDITION)))
    alpha, beta = z[0], z[1]
    u = z[2:]
    phi, theta, p, q, r = attitude_from_condition(alpha, beta, airspeed, gamma, turn_rate, pitch_rate, g)
    flight: FlightState = dict(airspeed=airspeed, alpha=alpha, beta=beta, phi=phi, theta=theta, p=p, q=q, r=r, altitude=altitude)
    x = compose(flight, u)
    build = ca.Function("trim_build", [z, c], [x, u], ["z", "c"], ["x", "u"])
    return TrimFormulation(
        free=["alpha", "beta", *input_names],
        build=build,
        residuals=list(residuals),
        guess=np.asarray(guess, dtype=float),
        lower=np.asarray(lower, dtype=float),
        upper=np.asarray(upper, dtype=float),
    )


def compose_by_names(states: Sequence[str], roles: Mapping[str, str]) -> Callable[[FlightState, ca.SX], ca.SX]:
    """A ``compose`` for a wind-axis model whose states include the roles by name.

    Parameters
    ----------
    states : sequence of str
        The model's state names, in order.
    roles : mapping
        ``role -> state name`` for the roles ``airspeed, alpha, beta, phi, theta, p, q, r,
        altitude``; roles that are absent are not states of the model. Other states are zero.

    Returns
    -------
    callable
        Suitable as the ``compose`` argument of :func:`six_dof_trim`.
    """
    unknown_roles = [k for k in roles if k not in ROLES]
    if unknown_roles:
        raise ModelError(f"compose_by_names: unknown roles {unknown_roles}; expected some of {list(ROLES)}")
    missing = [v for v in roles.values() if v not in states]
    if missing:
        raise ModelError(f"compose_by_names: roles name states {missing} that are not in {list(states)}")
    index = {name: i for i, name in enumerate(states)}

    def compose(flight: FlightState, u: ca.SX) -> ca.SX:
        entries = [ca.SX(0)] * len(states)
        for role, name in roles.items():
            entries[index[name]] = flight[role]
        return ca.vertcat(*entries)

    return compose
