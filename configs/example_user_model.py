"""A user model for schedgen: a longitudinal point-mass-plus-pitch aircraft (SI units).

Use it from a config with ``[model] name = "example_user_model.py:build"`` (paths are relative to
the config file). It shows the whole model contract in one page: named states, inputs and
outputs with units, input limits, a validity range, CasADi dynamics and a trim formulation of
its own (free alpha, throttle, elevator; residuals vt_dot, alpha_dot, q_dot).

The aerodynamics are a textbook linear lift/quadratic drag model of a light aircraft; the numbers
are illustrative, not a particular airframe.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from schedgen.models import CONDITION, Model, TrimFormulation
from schedgen.models.atmosphere import density


def build(mass: float = 1200.0) -> Model:
    """Build the model; ``mass`` in kg is its one parameter."""
    g, S, cbar, Iyy, T_max = 9.81, 16.2, 1.5, 1800.0, 3500.0
    CL0, CLa, CD0, k, Cm0, Cma, Cmq, Cmde = 0.25, 5.0, 0.03, 0.05, 0.04, -0.8, -12.0, -1.1
    x = ca.SX.sym("x", 5)  # vt, alpha, q, theta, h
    u = ca.SX.sym("u", 2)  # throttle, elevator (rad)
    vt, alpha, q, theta, h = (x[i] for i in range(5))
    throttle, elevator = u[0], u[1]
    qbar = 0.5 * density(h) * vt**2
    CL = CL0 + CLa * alpha
    lift, drag = qbar * S * CL, qbar * S * (CD0 + k * CL**2)
    moment = qbar * S * cbar * (Cm0 + Cma * alpha + Cmq * q * cbar / (2 * vt) + Cmde * elevator)
    thrust = T_max * throttle
    gamma = theta - alpha
    xdot = ca.vertcat(
        (thrust * ca.cos(alpha) - drag) / mass - g * ca.sin(gamma),
        q - (lift + thrust * ca.sin(alpha)) / (mass * vt) + g * ca.cos(gamma) / vt,
        moment / Iyy,
        q,
        vt * ca.sin(gamma),
    )
    nz = (lift + thrust * ca.sin(alpha)) / (mass * g)

    # Trim: z = (alpha, throttle, elevator); theta = alpha + gamma, q = pitch rate.
    z = ca.SX.sym("z", 3)
    c = ca.SX.sym("c", len(CONDITION))
    x_trim = ca.vertcat(c[1], z[0], c[4], z[0] + c[2], c[0])
    trim = TrimFormulation(
        free=["alpha", "throttle", "elevator"],
        build=ca.Function("build", [z, c], [x_trim, z[1:]]),
        residuals=["vt", "alpha", "q"],
        guess=np.array([0.05, 0.3, 0.0]),
        lower=np.array([-0.2, 0.0, -0.5]),
        upper=np.array([0.4, 1.0, 0.5]),
    )
    return Model(
        name="example_user_model",
        states=["vt", "alpha", "q", "theta", "h"],
        inputs=["throttle", "elevator"],
        outputs=["nz"],
        units={"vt": "m/s", "alpha": "rad", "q": "rad/s", "theta": "rad", "h": "m",
               "throttle": "1", "elevator": "rad", "nz": "g", "mass": "kg"},
        dynamics=ca.Function("dynamics", [x, u], [xdot], ["x", "u"], ["xdot"]),
        output_function=ca.Function("outputs", [x, u], [nz], ["x", "u"], ["y"]),
        input_limits={"throttle": (0.0, 1.0), "elevator": (-0.4, 0.4)},
        validity={"alpha": (-0.15, 0.3)},
        trim=trim,
        parameters={"mass": mass},
        airspeed_unit="m/s",
        altitude_unit="m",
        citation="illustrative light-aircraft longitudinal model (schedgen example)",
    )
