"""Tests of the built-in Aerosonde model and the ISA atmosphere against independent oracles.

Oracles: the book's chapter 4 force/moment check (Beard & McLain, 2nd ed.), a trim solved here
with scipy (not schedgen's trim stage), central finite differences, and the published U.S.
Standard Atmosphere 1976 tables.
"""

from __future__ import annotations

import math
from decimal import Decimal

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import root

from schedgen.errors import ModelError
from schedgen.models import aerosonde, load
from schedgen.models import atmosphere as isa

BOOK_RHO = 1.2682
I_U, I_V, I_W, I_P, I_Q, I_R = 3, 4, 5, 9, 10, 11
ACCEL = [I_U, I_V, I_W, I_P, I_Q, I_R]


@pytest.fixture(scope="module")
def book_model():
    return aerosonde.build(density=BOOK_RHO)


@pytest.fixture(scope="module")
def isa_model():
    return aerosonde.build()


# --- 1. The book's chapter 4 check (case 1) ---------------------------------------------------

CASE1_X = np.array([0, 0, 0, 25.0, 0, 0, 0, 0, 0, 0, 0, 0])
CASE1_U = np.array([-0.2, 0.0, 0.005, 0.5])

# The published values are double-precision results of the same closed-form expressions, so
# they agree to rounding (~1e-15 relative); 1e-9 leaves room for a different but equivalent
# operation order (e.g. the cancellation-free propeller root) while catching any parameter or
# sign error, which would show at 1e-4 or above.
RTOL_BOOK = 1e-9


def test_book_case1_accelerations(book_model):
    xdot = book_model.evaluate(CASE1_X, CASE1_U)
    np.testing.assert_allclose(
        xdot[[I_U, I_V, I_W]], [-1.1008833637278692, 0.01882484375, 5.767612500567343], rtol=RTOL_BOOK
    )
    np.testing.assert_allclose(
        xdot[[I_P, I_Q, I_R]], [0.6021690003674433, 7.714919589234582, -0.08257466286924951], rtol=RTOL_BOOK
    )


def test_book_case1_thrust_forces_moments():
    thrust, torque, force, moment = (np.asarray(v, float).ravel() for v in aerosonde.forces_and_moments(BOOK_RHO)(CASE1_X, CASE1_U))
    # Negative thrust and torque: the propeller windmills at half throttle and 25 m/s.
    np.testing.assert_allclose(thrust, [-12.43072534597213], rtol=RTOL_BOOK)
    np.testing.assert_allclose(torque, [-0.49879620097737787], rtol=RTOL_BOOK)
    np.testing.assert_allclose(force, [-12.109717001006562, 0.20707328125, 63.44373750624077], rtol=RTOL_BOOK)
    np.testing.assert_allclose(moment, [0.5063701133123779, 8.75643373378125, -0.21774997963125006], rtol=RTOL_BOOK)


def test_book_case1_kinematics(book_model):
    # All angles zero: position rates are the body velocity, Euler rates are the body rates.
    xdot = book_model.evaluate(CASE1_X, CASE1_U)
    np.testing.assert_allclose(xdot[:3], [25.0, 0.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(xdot[6:9], [0.0, 0.0, 0.0], atol=1e-14)


# --- 2. Wings-level trim solved with scipy ----------------------------------------------------


def _trim_point(z: np.ndarray, airspeed: float, altitude: float) -> tuple[np.ndarray, np.ndarray]:
    """Wings-level, level-flight state and input from z = (alpha, beta, inputs) (theta = alpha)."""
    a, b = z[0], z[1]
    x = np.zeros(12)
    x[2] = -altitude
    x[[I_U, I_V, I_W]] = airspeed * np.array([np.cos(a) * np.cos(b), np.sin(b), np.sin(a) * np.cos(b)])
    x[7] = a
    return x, np.asarray(z[2:], float)


def _solve_trim(model, airspeed: float = 25.0, altitude: float = 100.0) -> np.ndarray:
    def residual(z):
        return model.evaluate(*_trim_point(z, airspeed, altitude))[ACCEL]

    sol = root(residual, model.trim.guess, method="hybr", options={"xtol": 1e-13})
    assert sol.success, sol.message
    return sol.x


# The companion simulator's chapter 5 trim at Va = 25 m/s, gamma = 0, as printed by its
# compute_trim (u = 24.968743, w = 1.249755 m/s; delta = (-0.124778, 0.001836, -0.000303,
# 0.676752)). It is a least-squares fit leaving a w-dot residual of ~0.01 m/s^2, i.e. alpha is
# off by ~1e-4 rad; so the comparison allows 5e-4 rad on angles and deflections and 1e-3 on
# throttle, an order of magnitude above that error and far below any model error.
COMPANION_TRIM = {"alpha": math.atan2(1.249755, 24.968743), "elevator": -0.124778, "aileron": 0.001836, "rudder": -0.000303, "throttle": 0.676752}


def test_trim_wings_level_book_density(book_model):
    z = _solve_trim(book_model)
    x, u = _trim_point(z, 25.0, 100.0)
    xdot = book_model.evaluate(x, u)
    # Newton on smooth expressions of O(1-100) magnitude converges to rounding.
    assert np.max(np.abs(xdot[ACCEL])) < 1e-10
    # Steady level flight: no climb, no attitude change.
    assert abs(xdot[2]) < 1e-10 and np.max(np.abs(xdot[6:9])) < 1e-12
    # The propeller torque (~0.7 N m at trim) must be balanced by a small aileron.
    assert 1e-4 < abs(z[3]) < 0.01
    names = ["alpha", "beta", *book_model.inputs]
    for name, ref in COMPANION_TRIM.items():
        tol = 1e-3 if name == "throttle" else 5e-4
        assert abs(z[names.index(name)] - ref) < tol, (name, z[names.index(name)], ref)
    # The trim lies inside the model's declared validity and input limits.
    y = dict(zip(book_model.outputs, book_model.evaluate_outputs(x, u)))
    for name, (lo, hi) in book_model.validity.items():
        assert lo <= y[name] <= hi, name
    for name, value in zip(book_model.inputs, u):
        lo, hi = book_model.input_limits[name]
        assert lo <= value <= hi, name


def test_trim_formulation_builds_the_same_point(isa_model):
    # schedgen's six_dof_trim composition must give exactly the state the test builds by hand
    # (wings level: phi = 0, theta = alpha), so a trim of the formulation is a trim of the model.
    z = _solve_trim(isa_model, 25.0, 100.0)
    c = [100.0, 25.0, 0.0, 0.0, 0.0]
    x_b, u_b = (np.asarray(v, float).ravel() for v in isa_model.trim.build(z, c))
    x, u = _trim_point(z, 25.0, 100.0)
    np.testing.assert_allclose(x_b, x, atol=1e-12)
    np.testing.assert_allclose(u_b, u, atol=0)
    idx = [isa_model.states.index(n) for n in isa_model.trim.residuals]
    assert np.max(np.abs(isa_model.evaluate(x_b, u_b)[idx])) < 1e-10
    y = dict(zip(isa_model.outputs, isa_model.evaluate_outputs(x_b, u_b)))
    assert y["h"] == pytest.approx(100.0) and abs(y["gamma"]) < 1e-12 and y["va"] == pytest.approx(25.0)


def test_trim_climb_condition_has_the_commanded_flight_path(isa_model):
    # A 5 deg climb through the shared formulation: the gamma output must read back the condition.
    gamma = math.radians(5.0)
    c = [500.0, 22.0, gamma, 0.0, 0.0]
    idx = [isa_model.states.index(n) for n in isa_model.trim.residuals]

    def residual(z):
        x, u = isa_model.trim.build(z, c)
        return np.asarray(isa_model.dynamics(x, u), float).ravel()[idx]

    sol = root(residual, isa_model.trim.guess, method="hybr", options={"xtol": 1e-13})
    assert sol.success
    x, u = isa_model.trim.build(sol.x, c)
    y = dict(zip(isa_model.outputs, np.asarray(isa_model.output_function(x, u), float).ravel()))
    assert y["gamma"] == pytest.approx(gamma, abs=1e-10)
    assert sol.x[-1] > 0.6771  # climbing needs more throttle than the level trim at 25 m/s


# --- 3. AD Jacobians against central differences ----------------------------------------------

X_GENERIC = np.array([10.0, -5.0, -320.0, 22.0, 1.5, 2.0, 0.1, 0.08, 0.3, 0.05, -0.03, 0.04])
U_GENERIC = np.array([-0.08, 0.01, -0.005, 0.6])


def _central_jacobian(f, v0: np.ndarray, step: np.ndarray) -> np.ndarray:
    cols = []
    for j in range(v0.size):
        e = np.zeros_like(v0)
        e[j] = step[j]
        cols.append((f(v0 + e) - f(v0 - e)) / (2 * step[j]))
    return np.column_stack(cols)


@pytest.mark.parametrize("density", [None, BOOK_RHO], ids=["isa", "fixed"])
@pytest.mark.parametrize("which", ["dynamics", "output_function"])
def test_jacobians_match_central_differences(density, which):
    model = aerosonde.build(density=density)
    fn = getattr(model, which)
    x, u = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu)
    out = fn(x, u)
    jac = ca.Function("ad_jacobians", [x, u], [ca.jacobian(out, x), ca.jacobian(out, u)])
    jx, ju = (np.asarray(m, float) for m in jac(X_GENERIC, U_GENERIC))

    def f(xv, uv):
        return np.asarray(fn(xv, uv), float).ravel()

    # Relative step 1e-5 (absolute for small entries): central-difference truncation ~ h^2 * f'''
    # ~ 1e-10 and rounding ~ eps * |f| / h ~ 1e-9 for |f| ~ 100, so 1e-6 relative plus 1e-6
    # absolute is far above FD noise yet far below any wrong derivative term.
    hx = 1e-5 * np.maximum(1.0, np.abs(X_GENERIC))
    hu = 1e-5 * np.maximum(1.0, np.abs(U_GENERIC))
    fd_x = _central_jacobian(lambda v: f(v, U_GENERIC), X_GENERIC, hx)
    fd_u = _central_jacobian(lambda v: f(X_GENERIC, v), U_GENERIC, hu)
    np.testing.assert_allclose(jx, fd_x, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ju, fd_u, rtol=1e-6, atol=1e-6)


def test_isa_model_depends_on_altitude_through_density(isa_model, book_model):
    # With ISA density the accelerations depend on pd; with a fixed density they must not.
    x, u = ca.SX.sym("x", 12), ca.SX.sym("u", 4)
    for model, depends in ((isa_model, True), (book_model, False)):
        d = np.asarray(ca.Function("d", [x, u], [ca.jacobian(model.dynamics(x, u), x)[:, 2]])(X_GENERIC, U_GENERIC), float)
        assert (np.max(np.abs(d)) > 1e-6) == depends


def test_graph_stays_small(isa_model):
    # It is mapped over thousands of grid points: guard against an accidental blow-up.
    assert isa_model.dynamics.n_instructions() < 1000


# --- 4. ISA atmosphere against the published tables ---------------------------------------------

# U.S. Standard Atmosphere, 1976 (NOAA-S/T 76-1562), Part 4, table by geometric altitude
# (SI units), values as printed (5 significant figures for p and rho, 3 decimals for T).
# The tolerance is half a unit in the last printed digit: the tables are our model rounded.
GEOMETRIC_TABLE = [
    # h (m), T (K), p (Pa), rho (kg/m^3)
    (0.0, "288.150", "1.01325e5", "1.2250"),
    (1000.0, "281.651", "8.9876e4", "1.1117"),
    (5000.0, "255.676", "5.4048e4", "0.73643"),
    (11000.0, "216.774", "2.2700e4", "0.36480"),
    (20000.0, "216.650", "5.5293e3", "0.088910"),
]

# Layer-base values of the same standard at geopotential 11 and 20 km (its Table 4) and the
# ICAO/ISA tables by geopotential altitude: 216.65 K; 2.2632e4 and 5.4749e3 Pa; 0.36392 and
# 0.088035 kg/m^3; speeds of sound 340.294 and 295.07 m/s. The pressures are compared at the
# tables' five figures: the 7-figure layer-base values (22632.06, 5474.889 Pa) differ from the
# ideal-gas evaluation with R = 287.05287 J/(kg K) by ~1e-6 relative (rounding of the constants).
GEOPOTENTIAL_TABLE = [
    (0.0, "288.15", "101325", "1.2250", "340.294"),
    (11000.0, "216.65", "2.2632e4", "0.36392", "295.07"),
    (20000.0, "216.65", "5.4749e3", "0.088035", "295.07"),
]


def _half_unit(printed: str) -> float:
    """Half a unit in the last digit of a printed table value."""
    return 0.5 * 10.0 ** Decimal(printed).as_tuple().exponent


def _close_to_table(value: float, printed: str) -> None:
    assert abs(value - float(printed)) <= _half_unit(printed) * (1 + 1e-9), (value, printed)


@pytest.mark.parametrize(("h", "T", "p", "rho"), GEOMETRIC_TABLE)
def test_isa_geometric_table(h, T, p, rho):
    _close_to_table(isa.temperature(h), T)
    _close_to_table(isa.pressure(h), p)
    _close_to_table(isa.density(h), rho)


@pytest.mark.parametrize(("H", "T", "p", "rho", "a"), GEOPOTENTIAL_TABLE)
def test_isa_geopotential_layer_values(H, T, p, rho, a):
    _close_to_table(isa.temperature(H, geopotential=True), T)
    _close_to_table(isa.pressure(H, geopotential=True), p)
    _close_to_table(isa.density(H, geopotential=True), rho)
    _close_to_table(isa.speed_of_sound(H, geopotential=True), a)


def test_isa_types_and_consistency():
    hs = np.array([0.0, 3000.0, 11000.0, 15000.0])
    h = ca.SX.sym("h")
    f = ca.Function("isa", [h], list(isa.isa(h)))
    for hv in hs:
        num = isa.isa(float(hv))
        sym = [float(v) for v in f(hv)]
        # Same formulas evaluated by casadi and numpy: equal to rounding.
        np.testing.assert_allclose(sym, num, rtol=1e-14)
    rho = isa.density(hs)
    assert isinstance(rho, np.ndarray) and rho.shape == hs.shape
    assert np.all(np.diff(rho) < 0)
    assert isinstance(isa.density(1000.0), float)
    # Continuous across the tropopause (the layer switch is a clamp, not a jump).
    H11 = isa.H_TROPOPAUSE
    for fun in (isa.temperature, isa.pressure, isa.density):
        assert fun(H11 - 1e-6, geopotential=True) == pytest.approx(fun(H11 + 1e-6, geopotential=True), rel=1e-9)


def test_isa_density_model_equals_fixed_density_at_minus_pd(isa_model):
    for h in (0.0, 100.0, 2500.0, 12000.0):
        x = X_GENERIC.copy()
        x[2] = -h
        fixed = aerosonde.build(density=float(isa.density(h)))
        # Identical expressions apart from where rho comes from: equal to rounding.
        np.testing.assert_allclose(isa_model.evaluate(x, U_GENERIC), fixed.evaluate(x, U_GENERIC), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(isa_model.evaluate_outputs(x, U_GENERIC), fixed.evaluate_outputs(x, U_GENERIC), rtol=1e-12, atol=1e-13)


# --- 5. Loading and the model contract ----------------------------------------------------------


def test_load_builtin():
    m = load("aerosonde")
    m.check()
    assert m.states == ["pn", "pe", "pd", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r"]
    assert m.inputs == ["elevator", "aileron", "rudder", "throttle"]
    assert m.outputs == ["va", "alpha", "beta", "gamma", "p_stab", "r_stab", "qbar", "h"]
    assert "density" not in m.parameters and m.units["density"] == "kg/m^3"
    assert m.units["throttle"] == "1" and m.units["qbar"] == "Pa"
    assert all(m.long_name(n) != n for n in m.states + m.inputs + m.outputs)
    assert m.input_limits["elevator"] == pytest.approx((-math.radians(30), math.radians(30)))
    assert m.input_limits["throttle"] == (0.0, 1.0)
    assert m.trim.residuals == ["u", "v", "w", "p", "q", "r"]
    assert m.trim.free == ["alpha", "beta", "elevator", "aileron", "rudder", "throttle"]
    assert "Beard" in m.citation and m.airspeed_unit == "m/s" and m.altitude_unit == "m"


def test_load_with_density():
    m = load("aerosonde", density=1.2682)
    m.check()
    assert m.parameters == {"density": 1.2682}
    np.testing.assert_allclose(m.evaluate(CASE1_X, CASE1_U)[I_Q], 7.714919589234582, rtol=RTOL_BOOK)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_bad_density_is_a_model_error(bad):
    with pytest.raises(ModelError, match="density"):
        load("aerosonde", density=bad)


def test_unknown_parameter_is_rejected():
    with pytest.raises(ModelError, match="unknown parameter"):
        load("aerosonde", xcg=0.3)


def test_stability_axis_rates(book_model):
    x = X_GENERIC.copy()
    y = dict(zip(book_model.outputs, book_model.evaluate_outputs(x, U_GENERIC)))
    a = math.atan2(x[I_W], x[I_U])
    p, r = x[I_P], x[I_R]
    assert y["p_stab"] == pytest.approx(p * math.cos(a) + r * math.sin(a), rel=1e-14)
    assert y["r_stab"] == pytest.approx(r * math.cos(a) - p * math.sin(a), rel=1e-14)
    assert y["qbar"] == pytest.approx(0.5 * BOOK_RHO * np.sum(x[3:6] ** 2), rel=1e-14)
    assert y["beta"] == pytest.approx(math.asin(x[I_V] / np.linalg.norm(x[3:6])), rel=1e-14)
