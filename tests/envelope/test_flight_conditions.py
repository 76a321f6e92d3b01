"""Trims at and beyond the envelope edges, and in climbs, turns and pull-ups.

Oracles: the packaged data's own ranges (the F-16 engine deck's altitude and Mach breakpoints),
the SLJ air-data formula for the Mach number by hand, and the steady-flight kinematics (psi_dot,
h_dot, theta_dot) re-evaluated from the model at the stored trim.
"""

import math

import numpy as np
import pytest

from schedgen.config import Condition
from schedgen.envelope.trim import trim_grid
from schedgen.models import load
from schedgen.models.f16 import load_data


@pytest.fixture(scope="module")
def f16():
    return load("f16", xcg=0.35)


def _reasons(model, alts, speeds, condition=None):
    r = trim_grid(model, np.array(alts, float), np.array(speeds, float), condition or Condition())
    keys = [(a, v) for a in alts for v in speeds]
    return r, dict(zip(keys, r.reason))


def test_f16_above_the_engine_deck_is_named(f16):
    # The thrust tables end at 50,000 ft; above it every trim is outside the data. The solver's
    # best point there is an artefact (the extrapolated deck gives less thrust at full throttle
    # than at idle above 55,000 ft: the old reason said "excess thrust at idle"; at 150,000 ft the
    # book's density formula is not real: "the model is not finite at any start").
    top = load_data()["engine"]["thrust"]["IDLE"]["breakpoints"]["alt_ft"][-1]
    assert top == 50000.0
    alts = [55000.0, 70000.0, 150000.0]
    r, reasons = _reasons(f16, alts, [600.0])
    assert not r.feasible.any()
    for a in alts:
        assert reasons[(a, 600.0)] == f"h {a:.2g} ft above model data range [0, 5e+04] ft", reasons[(a, 600.0)]


def test_f16_below_sea_level_and_beyond_mach_one_are_named(f16):
    # Negative altitudes and Mach above the deck's last breakpoint (1.0) are outside the data,
    # whether or not a solver reaches an (extrapolated) trim there. Mach by hand: SLJ's air data,
    # isothermal 390 R above 35,000 ft, a = sqrt(1.4 * 1716.3 * T).
    mach_top = load_data()["engine"]["thrust"]["IDLE"]["breakpoints"]["mach"][-1]
    assert mach_top == 1.0
    r, reasons = _reasons(f16, [-2000.0, 45000.0], [120.0, 1200.0])
    assert not r.feasible.any()
    for v in (120.0, 1200.0):
        assert "h -2000 ft below model data range [0, 5e+04] ft" in reasons[(-2000.0, v)], reasons[(-2000.0, v)]
    mach = 1200.0 / math.sqrt(1.4 * 1716.3 * 390.0)
    assert reasons[(45000.0, 1200.0)] == f"mach {mach:.3g} above model data range [0, 1]"


def test_aerosonde_airspeed_outside_its_data_is_named():
    # The Aerosonde's data cover va 10..40 m/s. At 5, 9, 41 and 60 m/s the old reasons were the
    # bounded solve's "elevator -30 deg at limit" / "throttle 1 at limit: insufficient thrust".
    m = load("aerosonde")
    lo, hi = m.validity["va"]
    r, reasons = _reasons(m, [0.0], [5.0, 9.0, 41.0, 60.0])
    assert not r.feasible.any()
    for v in (5.0, 9.0):
        assert reasons[(0.0, v)] == f"va {v:g} m/s below model data range [{lo:g}, {hi:g}] m/s"
    for v in (41.0, 60.0):
        assert reasons[(0.0, v)] == f"va {v:g} m/s above model data range [{lo:g}, {hi:g}] m/s"


def test_inside_the_data_reasons_are_unchanged(f16):
    # the envelope's own limits still speak where the condition is inside the data
    _, reasons = _reasons(f16, [30000.0, 50000.0], [250.0, 600.0])
    assert "throttle 1.159 above limits [0, 1]: insufficient thrust" in reasons[(30000.0, 250.0)]
    assert reasons[(50000.0, 600.0)] == ""


@pytest.mark.parametrize("condition", [Condition(30.0), Condition(-10.0), Condition(0.0, 0.3), Condition(15.0, -0.2),
                                       Condition(0.0, 0.0, 0.1)])
def test_f16_steady_condition_kinematics(f16, condition):
    # h_dot = V sin(gamma), psi_dot = turn rate, phi_dot = 0, theta_dot = pitch rate, from the
    # model's own state derivative at the stored trims (independent of the trim formulation).
    speeds = [400.0, 600.0, 800.0]
    r = trim_grid(f16, np.array([5000.0]), np.array(speeds), condition)
    assert r.feasible.any()
    gamma = math.radians(condition.flight_path_angle_deg)
    S = f16.states
    for k in np.flatnonzero(r.feasible):
        xdot = f16.evaluate(r.x[k], r.u[k])
        assert xdot[S.index("h")] == pytest.approx(speeds[k] * math.sin(gamma), abs=1e-8 * speeds[k])
        assert xdot[S.index("psi")] == pytest.approx(condition.turn_rate, abs=1e-10)
        assert xdot[S.index("phi")] == pytest.approx(0.0, abs=1e-10)
        assert xdot[S.index("theta")] == pytest.approx(condition.pitch_rate, abs=1e-10)


def test_f16_too_slow_names_the_stall_data(f16):
    # 120 ft/s at sea level needs more lift than the data give below alpha = 45 deg (the last
    # aerodynamic breakpoint). The old reason named the elevator stop only; the best point the
    # bounded solve reaches lies past the data, and the reason says so.
    top = load_data()["aero"]["alpha_deg"][-1]
    assert top == 45.0
    _, reasons = _reasons(f16, [0.0], [120.0])
    text = reasons[(0.0, 120.0)]
    assert text.startswith("no trim: residual ") and "elevator 25 deg at limit" in text, text
    assert "; best point outside the data: alpha " in text and "deg above model data range [-10, 45] deg" in text, text


@pytest.mark.parametrize("alpha_deg, gamma_deg", [(-2.0, 89.0), (-1.2, 89.9), (3.0, -88.0), (5.0, 30.0), (-1.0, -30.0)])
def test_wings_level_pitch_is_alpha_plus_gamma(alpha_deg, gamma_deg):
    # wings level, no sideslip: theta = alpha + gamma by hand. SLJ's tan(theta) formula evaluated
    # with atan2(num, den) put theta 180 deg off when |gamma - alpha| > 90 deg (a near-vertical
    # climb at negative alpha): 87 deg came out as -93 deg.
    import casadi as ca

    from schedgen.models.sixdof import attitude_from_condition

    a, g = math.radians(alpha_deg), math.radians(gamma_deg)
    phi, theta, p, q, r = (float(v) for v in attitude_from_condition(ca.DM(a), ca.DM(0.0), ca.DM(500.0), ca.DM(g),
                                                                        ca.DM(0.0), ca.DM(0.0), 32.17))
    assert theta == pytest.approx(a + g, abs=1e-12)
    assert (phi, p, q, r) == (0.0, 0.0, 0.0, 0.0)


def test_turn_pitch_satisfies_the_rate_of_climb_constraint():
    # SLJ rate-of-climb constraint sin(gamma) = a sin(theta) - b cos(theta), a = cos(alpha) cos(beta),
    # b = sin(phi) sin(beta) + cos(phi) sin(alpha) cos(beta), with theta on the branch near alpha + gamma
    import casadi as ca

    from schedgen.models.sixdof import attitude_from_condition

    for alpha, beta, gamma, omega in [(-0.03, 0.01, math.radians(88.5), 0.05), (0.2, -0.02, math.radians(-70.0), 0.3),
                                      (0.05, 0.0, math.radians(10.0), 0.2)]:
        phi, theta, *_ = (float(v) for v in attitude_from_condition(ca.DM(alpha), ca.DM(beta), ca.DM(600.0), ca.DM(gamma),
                                                                     ca.DM(omega), ca.DM(0.0), 32.17))
        a = math.cos(alpha) * math.cos(beta)
        b = math.sin(phi) * math.sin(beta) + math.cos(phi) * math.sin(alpha) * math.cos(beta)
        assert a * math.sin(theta) - b * math.cos(theta) == pytest.approx(math.sin(gamma), abs=1e-12)
        assert abs(theta - (alpha + gamma)) < math.radians(30.0)  # not the other root, 180 deg away


def test_f16_near_vertical_climb_and_dive(f16):
    # Near-vertical flight: the climb trims where the thrust suffices (T/W ~ 1 at sea level, 400 and
    # 700 ft/s) with theta = alpha + gamma and h_dot = V sin(gamma); 900 ft/s needs more than full
    # throttle; a vertical dive needs less than idle. The old code found no trim at 89.9 deg ("no
    # solution", "excess thrust at idle") and called the dive "insufficient thrust".
    speeds = [400.0, 700.0, 900.0]
    r, reasons = _reasons(f16, [0.0], speeds, Condition(89.9))
    assert r.feasible.tolist() == [1, 1, 0], reasons
    assert reasons[(0.0, 900.0)].endswith("above limits [0, 1]: insufficient thrust"), reasons
    S = f16.states
    for k in (0, 1):
        x = r.x[k]
        assert x[S.index("theta")] == pytest.approx(x[S.index("alpha")] + math.radians(89.9), abs=1e-12)
        xdot = f16.evaluate(x, r.u[k])
        assert xdot[S.index("h")] == pytest.approx(speeds[k] * math.sin(math.radians(89.9)), rel=1e-9)
    r, reasons = _reasons(f16, [0.0], speeds, Condition(-89.9))
    assert not r.feasible.any()
    for v in speeds:
        assert reasons[(0.0, v)].endswith("excess thrust at idle"), reasons


def _body_to_ned(phi, theta, psi):
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    return np.array([[ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
                     [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
                     [-st, sf * ct, cf * ct]])


@pytest.mark.parametrize("turn_rate", [0.2, 0.36])
def test_f16_level_turn_bank_by_hand(f16, turn_rate):
    # A coordinated level turn banks the lift by mu with tan(mu) = V omega / g (the wind-axis bank;
    # the Euler phi differs by alpha), with no side force (ny = 0). mu from the trim's Euler angles,
    # alpha and beta through the direction cosines (NED); 0.36 rad/s at 600-800 ft/s is 6.8-9.0 g.
    g = load_data()["mass"]["g_ft_s2"]
    speeds = [400.0, 600.0, 800.0]
    r = trim_grid(f16, np.array([0.0]), np.array(speeds), Condition(0.0, turn_rate))
    assert r.feasible.sum() >= 2
    S = f16.states
    for k in np.flatnonzero(r.feasible):
        d = dict(zip(S, r.x[k]))
        a, b = d["alpha"], d["beta"]
        C = _body_to_ned(d["phi"], d["theta"], d["psi"])
        xw = C @ np.array([math.cos(a) * math.cos(b), math.sin(b), math.sin(a) * math.cos(b)])
        yw = C @ np.array([-math.cos(a) * math.sin(b), math.cos(b), -math.sin(a) * math.sin(b)])
        yh = np.cross([0.0, 0.0, 1.0], xw)
        yh /= np.linalg.norm(yh)
        mu = math.atan2(yw @ np.cross(xw, yh), yw @ yh)
        assert math.degrees(mu) == pytest.approx(math.degrees(math.atan(speeds[k] * turn_rate / g)), abs=1e-3)
        assert xw[2] == pytest.approx(0.0, abs=1e-12)  # level: the velocity is horizontal
        assert r.y[k][f16.outputs.index("ny")] == pytest.approx(0.0, abs=1e-9)
