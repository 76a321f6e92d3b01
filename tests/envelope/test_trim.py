"""Trim over the envelope: published F-16 trims, residuals recomputed from the model, reasons.

Oracles: the published SLJ level trim (Sec. 3.6) and, for every stored point, the model itself
re-evaluated at the stored (x, u) -- not the solver's own residual.
"""

import math

import numpy as np
import pytest
from conftest import ROOT

from schedgen.config import Condition, TrimOptions
from schedgen.envelope.trim import trim_grid
from schedgen.models import load

TOL = TrimOptions().tolerance


@pytest.fixture(scope="module")
def f16():
    return load("f16", xcg=0.35)


@pytest.fixture(scope="module")
def f16_envelope(f16):
    alts = np.array([0.0, 10000.0, 20000.0, 30000.0, 40000.0])
    speeds = np.array([130.0, 150.0, 250.0, 400.0, 600.0, 900.0])
    return alts, speeds, trim_grid(f16, alts, speeds, Condition())


def accelerations(model, x, u):
    xdot = model.evaluate(x, u)
    return xdot[[model.states.index(n) for n in model.trim.residuals]]


def test_f16_published_level_trim(f16):
    # SLJ 3rd ed. Sec. 3.6: h = 0, vt = 502 ft/s, xcg = 0.35 -> alpha 0.03691 rad,
    # throttle 0.1385, elevator -0.7588 deg. Printed to 4 significant digits: half a unit in
    # the last printed digit is the tolerance.
    r = trim_grid(f16, np.array([0.0]), np.array([502.0]), Condition())
    assert r.feasible[0] == 1
    x, u = r.x[0], r.u[0]
    assert x[f16.states.index("alpha")] == pytest.approx(0.03691, abs=5e-6)
    assert u[0] == pytest.approx(0.1385, abs=5e-5)
    assert u[1] == pytest.approx(-0.7588, abs=5e-5)
    # wings level and symmetric: beta, aileron, rudder vanish (to solver precision)
    assert abs(x[f16.states.index("beta")]) < 1e-9 and abs(u[2]) < 1e-9 and abs(u[3]) < 1e-9


def test_every_feasible_point_is_an_equilibrium(f16, f16_envelope):
    alts, speeds, r = f16_envelope
    assert r.feasible.sum() > 10
    for k in np.flatnonzero(r.feasible):
        acc = accelerations(f16, r.x[k], r.u[k])
        assert np.abs(acc).max() < TOL, (k, acc)
        # the condition is what was asked for: altitude, airspeed, wings level, theta = alpha
        i, j = divmod(k, len(speeds))
        x = r.x[k]
        assert x[f16.states.index("h")] == alts[i] and x[f16.states.index("vt")] == speeds[j]
        assert x[f16.states.index("phi")] == pytest.approx(0.0, abs=1e-12)
        assert x[f16.states.index("theta")] == pytest.approx(x[f16.states.index("alpha")], abs=1e-9)
        # inputs inside limits
        for name, value in zip(f16.inputs, r.u[k]):
            lo, hi = f16.input_limits[name]
            assert lo <= value <= hi
        assert r.reason[k] == ""


def test_infeasible_points_have_reasons_and_nan(f16_envelope):
    alts, speeds, r = f16_envelope
    bad = np.flatnonzero(r.feasible == 0)
    assert bad.size > 0
    for k in bad:
        assert r.reason[k]
        assert np.isnan(r.x[k]).all() and np.isnan(r.u[k]).all()
    reasons = dict(zip([(alts[k // len(speeds)], speeds[k % len(speeds)]) for k in range(len(r.reason))], r.reason))
    # 130 ft/s at sea level trims at alpha ~ 45.6 deg, past the last aero breakpoint: reported
    assert "alpha 45.6 deg above model data range" in reasons[(0.0, 130.0)]
    # 250 ft/s at 30,000 ft needs more than full throttle
    assert "throttle 1.159 above limits [0, 1]: insufficient thrust" in reasons[(30000.0, 250.0)]
    # 150 ft/s at 40,000 ft: no trim at all within the limits
    assert reasons[(40000.0, 150.0)].startswith("no trim")


def test_climb_and_turn_constraints(f16):
    # Independent check from the navigation/kinematic equations of the model itself:
    # a 5 deg climb has h_dot = vt sin(gamma); a coordinated turn has psi_dot = turn rate.
    gamma = 5.0
    r = trim_grid(f16, np.array([10000.0]), np.array([500.0]), Condition(flight_path_angle_deg=gamma))
    assert r.feasible[0] == 1
    xdot = f16.evaluate(r.x[0], r.u[0])
    assert xdot[f16.states.index("h")] == pytest.approx(500.0 * math.sin(math.radians(gamma)), rel=1e-9)
    assert np.abs(accelerations(f16, r.x[0], r.u[0])).max() < TOL

    r = trim_grid(f16, np.array([0.0]), np.array([502.0]), Condition(turn_rate=0.3))
    assert r.feasible[0] == 1
    xdot = f16.evaluate(r.x[0], r.u[0])
    assert xdot[f16.states.index("psi")] == pytest.approx(0.3, rel=1e-9)
    assert xdot[f16.states.index("phi")] == pytest.approx(0.0, abs=1e-9)
    assert xdot[f16.states.index("theta")] == pytest.approx(0.0, abs=1e-9)
    assert np.abs(accelerations(f16, r.x[0], r.u[0])).max() < TOL
    # a coordinated turn leaves no net lateral specific force: ny ~ 0
    y = f16.evaluate_outputs(r.x[0], r.u[0])
    assert abs(y[f16.outputs.index("ny")]) < 0.05


def test_aerosonde_trim_equilibrium():
    model = load("aerosonde")
    r = trim_grid(model, np.array([0.0, 1000.0]), np.array([20.0, 25.0, 30.0]), Condition())
    assert r.feasible.all()
    for k in range(len(r.reason)):
        assert np.abs(accelerations(model, r.x[k], r.u[k])).max() < TOL
        # the propeller torque needs a small, non-zero aileron in wings-level flight
        assert 1e-5 < abs(r.u[k][model.inputs.index("aileron")]) < 0.05


def test_user_model_with_own_trim_formulation():

    path = ROOT / "configs" / "example_user_model.py"
    model = load(f"{path}:build", mass=1000.0)
    r = trim_grid(model, np.array([0.0]), np.array([40.0]), Condition(flight_path_angle_deg=2.0))
    assert r.feasible[0] == 1
    xdot = model.evaluate(r.x[0], r.u[0])
    assert np.abs(xdot[:3]).max() < TOL
    assert xdot[4] == pytest.approx(40.0 * math.sin(math.radians(2.0)), rel=1e-9)


def test_compose_by_names_places_each_role():
    import casadi as ca

    from schedgen.errors import ModelError
    from schedgen.models.sixdof import ROLES, compose_by_names

    states = ["h", "vt", "alpha", "beta", "phi", "theta", "p", "q", "r", "fuel"]
    roles = {"airspeed": "vt", "altitude": "h", **{r: r for r in ROLES if r not in ("airspeed", "altitude")}}
    compose = compose_by_names(states, roles)
    values = {role: float(k + 1) for k, role in enumerate(ROLES)}
    x = np.asarray(ca.evalf(compose({r: ca.SX(v) for r, v in values.items()}, ca.SX(0, 1)))).ravel()
    for role, name in roles.items():
        assert x[states.index(name)] == values[role]
    assert x[states.index("fuel")] == 0.0  # states without a role are zero
    with pytest.raises(ModelError, match="unknown roles"):
        compose_by_names(states, {"speed": "vt"})
    with pytest.raises(ModelError, match="not in"):
        compose_by_names(states, {"airspeed": "V"})


def test_reasons_do_not_depend_on_chunking_and_quote_no_search_box_values():
    """Infeasibility reasons are a property of the point: the same with 1, 2 or 6 altitude rows
    per chunk (continuation sees different neighbours), as are the solver labels and residuals
    (a point without a trim has no solver: what continuation reached there depended on the
    chunk, e.g. 'continuation' at 15,172 ft, 150 ft/s of a 30 x 30 grid in chunks of 512 and ''
    in chunks of 64), and no control deflection is quoted
    beyond its limits (the values Newton's widened search box allows are not a trim)."""
    import re

    from schedgen.run import pipeline

    text = """
[model]
name = "f16"
[grid]
altitude = { start = 20000.0, stop = 40000.0, num = 6 }
airspeed = { start = 150.0, stop = 450.0, num = 8 }
xcg = [0.35, 0.38]
"""
    cfg = pipeline.parse_config(text)
    envs = [pipeline.trim_envelope(cfg, chunk_points=k) for k in (8, 16, 48)]
    assert (envs[0].feasible == 0).sum() >= 10
    for env in envs[1:]:
        np.testing.assert_array_equal(env.feasible, envs[0].feasible)
        np.testing.assert_array_equal(env.reason, envs[0].reason)
        np.testing.assert_array_equal(env.method, envs[0].method)  # a solver only where a trim is
        np.testing.assert_array_equal(env.residual, envs[0].residual)
    assert set(envs[0].method[envs[0].feasible == 0].ravel()) == {""}
    for reason in envs[0].reason.ravel():
        assert not re.search(r"(elevator|aileron|rudder) -?[\d.]+ deg (above|below) limits", reason), reason
