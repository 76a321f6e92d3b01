"""Tests of the built-in F-16 model and the table lookup, against independent oracles.

Oracles: the published values of Stevens, Lewis & Johnson, *Aircraft Control and Simulation*,
3rd ed. (Table 3.5-2 derivative check; Table 3.6-2 level trims at h = 0, xcg = 0.35; Table 3.6-3
trims at 502 ft/s, h = 0), a numpy re-implementation of the Fortran clamp-and-extrapolate lookup,
central finite differences, and the atmosphere formulas written out by hand. The trims are solved
here with scipy on ``model.dynamics`` directly, independent of schedgen's trim module.
"""

from __future__ import annotations

import math
from decimal import Decimal

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import least_squares

from schedgen import models
from schedgen.errors import ModelError
from schedgen.models import f16
from schedgen.models.tables import Axis, Table1D, Table2D

G = 32.17  # ft/s^2, the book's value
R2D = 57.29578  # the book's deg-per-rad factor for table lookups


@pytest.fixture(scope="module")
def m35() -> models.Model:
    return f16.build(xcg=0.35)


def tgear_book(thtl: float) -> float:
    """SLJ TGEAR, written out independently of the model."""
    return 64.94 * thtl if thtl <= 0.77 else 217.38 * thtl - 117.38


# --------------------------------------------------------------------------------------------
# 1. SLJ Table 3.5-2


TABLE_3_5_2_X = [500.0, 0.5, -0.2, -1.0, 1.0, -1.0, 0.7, -0.8, 0.9, 1000.0, 900.0, 10000.0, 90.0]
TABLE_3_5_2_U = [0.9, 20.0, -15.0, -20.0]
# as printed (strings, so that the number of printed digits sets the tolerance)
TABLE_3_5_2_XDOT = ["-75.23724", "-0.8813491", "-0.4759990", "2.505734", "0.3250820", "2.145926", "12.62679",
                    "0.9649671", "0.5809759", "342.4439", "-266.7707", "248.1241", "-58.68999"]  # fmt: skip


def test_table_3_5_2_derivatives() -> None:
    """xdot at the book's check point matches the printed values.

    Tolerance: two units in the last printed digit (7 significant figures, i.e. a few float32
    epsilons). The book computed in single precision, so the last digit is noisy: pow_dot is
    exactly -58.69 here but printed -58.68999 (1 unit), and q_dot is 0.96496692 in double
    precision with the same rounded c1..c9 but printed 0.9649671 (1.8 units; the exact inertias
    would give 0.9649047, 62 units off, and pdot 12.62427, 252 units off). All others are within
    1 unit.
    """
    model = f16.build(xcg=0.4)
    xdot = model.evaluate(np.array(TABLE_3_5_2_X), np.array(TABLE_3_5_2_U))
    for name, got, text in zip(model.states, xdot, TABLE_3_5_2_XDOT, strict=True):
        ulp = 10.0 ** Decimal(text).as_tuple().exponent
        assert abs(got - float(text)) <= 2 * ulp, f"{name}: {got!r} vs printed {text} (tolerance 2 x {ulp:g})"
    assert xdot[12] == pytest.approx(5.0 * (tgear_book(0.9) - 90.0), abs=1e-12)


# --------------------------------------------------------------------------------------------
# 2. Published trims, solved with scipy on model.dynamics


def level_state(model: models.Model, z: np.ndarray, vt: float, h: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Wings-level, level flight: theta = alpha, beta = aileron = rudder = p = q = r = 0."""
    thtl, el, alpha = z
    x = np.array([vt, alpha, 0.0, 0.0, alpha, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, h, tgear_book(thtl)])
    return x, np.array([thtl, el, 0.0, 0.0])


def trim_level(model: models.Model, vt: float, guess: tuple[float, float, float]) -> np.ndarray:
    """Solve vt_dot = alpha_dot = q_dot = 0 for (throttle, elevator, alpha)."""

    def residual(z: np.ndarray) -> np.ndarray:
        return model.evaluate(*level_state(model, z, vt))[[0, 1, 7]]

    sol = least_squares(residual, guess, x_scale=[0.1, 1.0, 0.1], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.max(np.abs(residual(sol.x))) < 1e-10
    return sol.x


def test_trim_502_published(m35: models.Model) -> None:
    """SLJ Table 3.6-3 (nominal column): h = 0, vt = 502 ft/s, xcg = 0.35.

    Tolerance: half a unit in the last printed digit (the print is the rounded solution).
    """
    thtl, el, alpha = trim_level(m35, 502.0, (0.3, -2.0, 0.1))
    assert alpha == pytest.approx(0.03691, abs=0.5e-5)
    assert thtl == pytest.approx(0.1385, abs=0.5e-4)
    assert el == pytest.approx(-0.7588, abs=0.5e-4)
    # lateral-directional equations are in equilibrium too (symmetric flight)
    xdot = m35.evaluate(*level_state(m35, np.array([thtl, el, alpha]), 502.0))
    assert np.max(np.abs(xdot[[0, 1, 2, 3, 4, 5, 6, 7, 8, 11, 12]])) < 1e-9


@pytest.mark.parametrize(
    ("vt", "thtl", "alpha_deg", "el"),
    [
        (130.0, 0.816, 45.6, 20.1),  # beyond the last alpha breakpoint: needs extrapolation
        (140.0, 0.736, 40.3, -1.36),
        (200.0, 0.287, 19.7, 0.723),
        (300.0, 0.122, 8.49, -0.591),
        (800.0, 0.378, -0.045, -0.943),
    ],
)
def test_trim_table_3_6_2(m35: models.Model, vt: float, thtl: float, alpha_deg: float, el: float) -> None:
    """SLJ Table 3.6-2 level trims at h = 0, xcg = 0.35 (as transcribed in public test suites,
    e.g. FlightMechanicsSimulator.jl); printed to 3 significant digits.

    Tolerance: half a unit in the last printed digit, plus 1e-9 for the rounding of ties.
    """
    guess = (thtl, el, math.radians(alpha_deg))
    z = trim_level(m35, vt, guess)
    for got, ref in ((z[0], thtl), (math.degrees(z[2]), alpha_deg), (z[1], el)):
        half = 0.5 * 10.0 ** Decimal(str(ref)).normalize().as_tuple().exponent
        assert abs(got - ref) <= half + 1e-9, f"vt {vt}: {got} vs published {ref}"


def turn_state(z: np.ndarray, vt: float, psi_dot: float, gamma: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Coordinated turn state from (thtl, el, ail, rdr, alpha, beta), the SLJ constraints written out."""
    thtl, el, ail, rdr, a, b = z
    Gt = psi_dot * vt / G
    aa = 1 - Gt * math.tan(a) * math.sin(b)
    bb = math.sin(gamma) / math.cos(b)
    cc = 1 + Gt**2 * math.cos(b) ** 2
    num = (aa - bb**2) + bb * math.tan(a) * math.sqrt(cc * (1 - bb**2) + Gt**2 * math.sin(b) ** 2)
    phi = math.atan(Gt * math.cos(b) / math.cos(a) * num / (aa**2 - bb**2 * (1 + cc * math.tan(a) ** 2)))
    A = math.cos(a) * math.cos(b)
    B = math.sin(phi) * math.sin(b) + math.cos(phi) * math.sin(a) * math.cos(b)
    sg = math.sin(gamma)
    theta = math.atan2(A * B + sg * math.sqrt(A * A - sg * sg + B * B), A * A - sg * sg)
    p, q, r = -psi_dot * math.sin(theta), psi_dot * math.cos(theta) * math.sin(phi), psi_dot * math.cos(theta) * math.cos(phi)
    x = np.array([vt, a, b, phi, theta, 0.0, p, q, r, 0.0, 0.0, 0.0, tgear_book(thtl)])
    return x, np.array([thtl, el, ail, rdr])


def test_trim_coordinated_turn_published() -> None:
    """SLJ Table 3.6-3 (coordinated-turn column): 502 ft/s, h = 0, xcg = 0.3, psi_dot = 0.3 rad/s.

    Exercises p, q, r, the damping table, the c1..c9 moment equations and the lateral tables.
    Tolerance: half a unit in the last printed digit (beta printed 4.8e-4: 0.05e-4), except the
    aileron: 0.098893 here vs 0.09891 printed (1.7 units). The aileron is the least
    well-determined trim variable: 1.7e-5 deg of aileron is a roll acceleration of only 1.2e-5
    rad/s^2, within what the book's single-precision simplex trim leaves; we allow 2 units.
    """
    model = f16.build(xcg=0.3)

    def residual(z: np.ndarray) -> np.ndarray:
        return model.evaluate(*turn_state(z, 502.0, 0.3))[[0, 1, 2, 6, 7, 8]]

    sol = least_squares(residual, [0.8, -6.0, 0.0, 0.0, 0.25, 0.0], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.max(np.abs(residual(sol.x))) < 1e-10
    x, u = turn_state(sol.x, 502.0, 0.3)
    published = {
        "alpha": (x[1], 0.2485), "beta": (x[2], 4.8e-4), "phi": (x[3], 1.367), "theta": (x[4], 0.05185),
        "p": (x[6], -0.01555), "q": (x[7], 0.2934), "r": (x[8], 0.06071),
        "throttle": (u[0], 0.8499), "elevator": (u[1], -6.256), "aileron": (u[2], 0.09891), "rudder": (u[3], -0.4218),
    }  # fmt: skip
    for name, (got, ref) in published.items():
        unit = 10.0 ** Decimal(str(ref)).normalize().as_tuple().exponent
        tol = 2.0 * unit if name == "aileron" else 0.5 * unit
        assert abs(got - ref) <= tol + 1e-12, f"{name}: {got} vs published {ref}"


def test_trim_formulation_composes_the_state(m35: models.Model) -> None:
    """The model's trim.build places the free variables and condition where the model expects
    them (checked against the independently written turn state above)."""
    z_turn = np.array([0.849855, -6.25588, 0.0988932, -0.421785, 0.248485, 4.8085e-4])
    c = np.array([0.0, 502.0, 0.0, 0.3, 0.0])  # altitude, airspeed, gamma, turn rate, pitch rate
    zz = np.concatenate([z_turn[4:], z_turn[:4]])  # (alpha, beta, inputs)
    x, u = (np.asarray(v, dtype=float).ravel() for v in m35.trim.build(zz, c))
    x_ref, u_ref = turn_state(z_turn, 502.0, 0.3)
    np.testing.assert_allclose(x, x_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=0)
    assert m35.trim.free == ["alpha", "beta", "throttle", "elevator", "aileron", "rudder"]
    assert m35.trim.residuals == ["vt", "alpha", "beta", "p", "q", "r"]
    np.testing.assert_array_equal(m35.trim.lower, [-0.17, -0.5, 0.0, -25.0, -21.5, -30.0])
    np.testing.assert_array_equal(m35.trim.upper, [0.9, 0.5, 1.0, 25.0, 21.5, 30.0])
    np.testing.assert_array_equal(m35.trim.guess, [0.1, 0.0, 0.3, -2.0, 0.0, 0.0])


# --------------------------------------------------------------------------------------------
# 3. AD Jacobians vs central finite differences


def _jacobians(model: models.Model) -> ca.Function:
    x, u = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu)
    f = model.dynamics(x, u)
    return ca.Function("f16_jacobians", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u)])


def _central(fun, v: np.ndarray, steps: np.ndarray) -> np.ndarray:
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(v)
        e[i] = h
        cols.append((fun(v + e) - fun(v - e)) / (2 * h))
    return np.column_stack(cols)


@pytest.mark.parametrize(
    ("x", "u"),
    [
        # the Table 3.5-2 point with h moved off the 10,000 ft thrust breakpoint
        ([500.0, 0.5, -0.2, -1.0, 1.0, -1.0, 0.7, -0.8, 0.9, 1000.0, 900.0, 12000.0, 90.0], [0.9, 20.0, -15.0, -20.0]),
        # near the 502 ft/s trim, beta = 0 exactly (the CL, CN derivatives there must not vanish)
        ([502.0, 0.0369, 0.0, 0.0, 0.0369, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.0], [0.1385, -0.7588, 0.0, 0.0]),
        # low-power branch with a large power error (rtau on its linear segment), in a turn
        ([300.0, 0.2, 0.05, 0.3, 0.1, 0.2, 0.1, 0.2, -0.1, 0.0, 0.0, 20500.0, 20.0], [0.9, -3.0, 4.0, 6.0]),
    ],
)
def test_jacobians_match_finite_differences(m35: models.Model, x: list[float], u: list[float]) -> None:
    """casadi's AD Jacobians vs central differences.

    Points avoid table breakpoints and branch switches by more than the step. Step: 1e-6 times
    max(1, |v_i|) (central differences: truncation ~h^2, rounding ~1e-16 |f| / h ~ 1e-8 at the
    scale of vt_dot; observed errors are below 5e-8). Tolerance: 1e-6 relative plus 1e-8 times the
    largest Jacobian entry (1 + max|J|) absolute.
    """
    x, u = np.array(x), np.array(u)
    A, B = (np.asarray(v) for v in _jacobians(m35)(x, u))
    A_fd = _central(lambda xx: m35.evaluate(xx, u), x, 1e-6 * np.maximum(1.0, np.abs(x)))
    B_fd = _central(lambda uu: m35.evaluate(x, uu), u, 1e-6 * np.maximum(1.0, np.abs(u)))
    for J, J_fd in ((A, A_fd), (B, B_fd)):
        np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-8 * (1.0 + np.abs(J_fd).max()))


def test_roll_moment_derivative_at_zero_sideslip(m35: models.Model) -> None:
    """d(p_dot)/d(beta) at beta = 0 is the dihedral effect, not 0 (a sign(beta)*f(|beta|) graph
    would differentiate to 0 there)."""
    x = np.array([502.0, 0.0369, 0.0, 0.0, 0.0369, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.0])
    u = np.array([0.1385, -0.7588, 0.0, 0.0])
    A = np.asarray(_jacobians(m35)(x, u)[0])
    h = 1e-7
    e = np.zeros(13)
    e[2] = h
    one_sided = (m35.evaluate(x + e, u) - m35.evaluate(x, u)) / h
    assert A[6, 2] < -1.0  # stable dihedral: negative roll acceleration for positive sideslip
    assert A[6, 2] == pytest.approx(one_sided[6], rel=1e-5)
    assert A[8, 2] == pytest.approx(one_sided[8], rel=1e-5)


# --------------------------------------------------------------------------------------------
# 4. Table lookup vs the Fortran clamp-and-extrapolate rule


def fortran_1d(bp: np.ndarray, v: np.ndarray, x: float) -> float:
    """Cell index clamped to the first/last interval, then linear in that cell (extrapolating)."""
    k = int(np.clip(np.searchsorted(bp, x, side="right") - 1, 0, len(bp) - 2))
    t = (x - bp[k]) / (bp[k + 1] - bp[k])
    return float(v[k] + t * (v[k + 1] - v[k]))


def fortran_2d(rb: np.ndarray, cb: np.ndarray, v: np.ndarray, r: float, c: float) -> float:
    i = int(np.clip(np.searchsorted(rb, r, side="right") - 1, 0, len(rb) - 2))
    j = int(np.clip(np.searchsorted(cb, c, side="right") - 1, 0, len(cb) - 2))
    tr = (r - rb[i]) / (rb[i + 1] - rb[i])
    tc = (c - cb[j]) / (cb[j + 1] - cb[j])
    lo = v[i, j] + tc * (v[i, j + 1] - v[i, j])
    hi = v[i + 1, j] + tc * (v[i + 1, j + 1] - v[i + 1, j])
    return float(lo + tr * (hi - lo))


def test_table1d_matches_fortran_rule() -> None:
    """Random non-uniform tables at random points, 40 % of them outside the breakpoints;
    the ramp sum and the loop agree to rounding (1e-12 relative to the data scale)."""
    rng = np.random.default_rng(1)
    for n in (2, 3, 7, 12):
        bp = np.cumsum(rng.uniform(0.2, 3.0, n)) - 5.0
        v = rng.normal(size=n)
        t = Table1D(bp, v)
        span = bp[-1] - bp[0]
        xs = rng.uniform(bp[0] - 0.7 * span, bp[-1] + 0.7 * span, 200)
        xs = np.concatenate([xs, bp])  # also exactly at the breakpoints
        ref = np.array([fortran_1d(bp, v, x) for x in xs])
        np.testing.assert_allclose(t(xs), ref, rtol=0, atol=1e-12 * (1 + np.abs(ref).max()))
        # casadi numeric and symbolic evaluation give the same numbers
        sx = ca.SX.sym("x")
        fun = ca.Function("t", [sx], [t(sx)])
        np.testing.assert_allclose(np.asarray(fun(ca.DM(xs).T)).ravel(), ref, atol=1e-12 * (1 + np.abs(ref).max()))
        assert float(t(ca.DM(xs[0]))) == pytest.approx(ref[0], abs=1e-12)


def test_table2d_matches_fortran_rule() -> None:
    rng = np.random.default_rng(2)
    for nr, nc in ((2, 2), (5, 12), (7, 3)):
        rb = np.cumsum(rng.uniform(0.5, 2.0, nr)) * 1000.0  # different units on the two axes
        cb = np.cumsum(rng.uniform(0.1, 0.3, nc))
        v = rng.normal(size=(nr, nc))
        t = Table2D(rb, cb, v)
        rs = rng.uniform(rb[0] - 0.5 * (rb[-1] - rb[0]), rb[-1] + 0.5 * (rb[-1] - rb[0]), 300)
        cs = rng.uniform(cb[0] - 0.5 * (cb[-1] - cb[0]), cb[-1] + 0.5 * (cb[-1] - cb[0]), 300)
        ref = np.array([fortran_2d(rb, cb, v, r, c) for r, c in zip(rs, cs, strict=True)])
        np.testing.assert_allclose(t(rs, cs), ref, rtol=0, atol=1e-11 * (1 + np.abs(ref).max()))
        r_sym, c_sym = ca.SX.sym("r"), ca.SX.sym("c")
        fun = ca.Function("t", [r_sym, c_sym], [t(r_sym, c_sym)])
        got = np.asarray(fun.map(len(rs))(rs[None, :], cs[None, :])).ravel()
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11 * (1 + np.abs(ref).max()))


def test_table_rejects_bad_breakpoints() -> None:
    with pytest.raises(ValueError, match="strictly increasing"):
        Axis([0.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="at least two"):
        Axis([1.0])
    with pytest.raises(ValueError, match="expected"):
        Table2D([0.0, 1.0], [0.0, 1.0, 2.0], np.zeros((3, 2)))


def test_f16_tables_match_packaged_data_with_fortran_rule() -> None:
    """Every F-16 table (as the model builds it) against the loop rule on the packaged values,
    with CL, CN as sign(beta) * table(alpha, |beta|) and sign(0) = +1 as in the book."""
    data = f16.load_data()
    tabs = f16._tables()
    aero = data["aero"]
    alpha_bp = np.array(aero["alpha_deg"])
    rng = np.random.default_rng(3)
    alphas = np.concatenate([rng.uniform(-20.0, 55.0, 150), [45.6, -10.0, 45.0, 0.0]])
    betas = np.concatenate([rng.uniform(-40.0, 40.0, 150), [0.0, 30.0, -30.0, 5.0]])
    els = np.concatenate([rng.uniform(-30.0, 30.0, 150), [0.0, 24.0, -25.0, 25.0]])

    def check(table, axes_values, raw, rb, cb, odd=False):
        r, c = axes_values
        got = table(r, c)
        if odd:
            ref = [np.where(b >= 0, 1.0, -1.0) * fortran_2d(rb, cb, raw, abs(b), a) for b, a in zip(r, c, strict=True)]
        else:
            ref = [fortran_2d(rb, cb, raw, rr, cc) for rr, cc in zip(r, c, strict=True)]
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14)

    for name, tab in (("CX", tabs.cx), ("CM", tabs.cm)):
        t = aero[name]
        check(tab, (els, alphas), np.array(t["values"]), np.array(t["breakpoints"]["el_deg"]), alpha_bp)
    for name, tab in (("CL", tabs.cl), ("CN", tabs.cn)):
        t = aero[name]
        check(tab, (betas, alphas), np.array(t["values"]), np.array(t["breakpoints"]["abs_beta_deg"]), alpha_bp, odd=True)
    for name, tab in (("DLDA", tabs.dlda), ("DLDR", tabs.dldr), ("DNDA", tabs.dnda), ("DNDR", tabs.dndr)):
        t = aero[name]
        check(tab, (betas, alphas), np.array(t["values"]), np.array(t["breakpoints"]["beta_deg"]), alpha_bp)
    ref = [fortran_1d(alpha_bp, np.array(aero["CZ"]["values"]), a) for a in alphas]
    np.testing.assert_allclose(tabs.cz0(alphas), ref, atol=1e-14)
    for coef, vals in aero["DAMP"]["coefficients"].items():
        ref = [fortran_1d(alpha_bp, np.array(vals), a) for a in alphas]
        np.testing.assert_allclose(tabs.damp[coef](alphas), ref, atol=1e-13, err_msg=coef)
    thrust = data["engine"]["thrust"]
    alts, machs = rng.uniform(-5000.0, 60000.0, 100), rng.uniform(-0.1, 1.3, 100)
    for key, tab in (("IDLE", tabs.idle), ("MIL", tabs.mil), ("MAX", tabs.max)):
        t = thrust[key]
        check_vals = [fortran_2d(np.array(t["breakpoints"]["alt_ft"]), np.array(t["breakpoints"]["mach"]), np.array(t["values"]), h, mm) for h, mm in zip(alts, machs, strict=True)]
        np.testing.assert_allclose(tab(alts, machs), check_vals, rtol=0, atol=1e-9)
    # the Fortran's own example: alpha 45.6 deg uses the 40..45 interval extended
    cz = aero["CZ"]["values"]
    assert float(tabs.cz0(45.6)) == pytest.approx(cz[11] + 0.12 * (cz[11] - cz[10]), abs=1e-13)


def test_packaged_data_records_source_and_variant() -> None:
    data = f16.load_data()
    src = data["source"]
    assert "Stevens" in src["citation"] and "Appendix A" in src["citation"] and "TP-1538" in src["citation"]
    assert "-0.416" in src["variant"] and any("AeroBench" in t for t in src["typos_avoided"])
    assert data["aero"]["CZ"]["values"][3] == -0.416 and data["aero"]["CZ"]["values"][6] == -1.366
    assert data["engine"]["thrust"]["IDLE"]["values"][1][3] == -710.0
    assert data["mass"]["c1_to_c9"][0] == -0.770


# --------------------------------------------------------------------------------------------
# 5. Outputs


def _y(model: models.Model, x: np.ndarray, u: np.ndarray) -> dict[str, float]:
    return dict(zip(model.outputs, model.evaluate_outputs(x, u), strict=True))


def test_nz_is_one_g_in_level_trim(m35: models.Model) -> None:
    """In level trim the aerodynamic specific force along -z_body balances g cos(theta):
    nz = cos(alpha) (= 0.9993 at 502 ft/s) exactly, so nz is about 1 and positive up."""
    thtl, el, alpha = trim_level(m35, 502.0, (0.3, -2.0, 0.1))
    x, u = level_state(m35, np.array([thtl, el, alpha]), 502.0)
    y = _y(m35, x, u)
    assert y["nz"] == pytest.approx(math.cos(alpha), abs=1e-10)
    assert y["nz"] == pytest.approx(1.0, abs=1e-3)
    assert y["ny"] == pytest.approx(0.0, abs=1e-12)
    assert y["gamma"] == pytest.approx(0.0, abs=1e-12)


def test_stability_axis_rates_and_air_data(m35: models.Model) -> None:
    """p_stab, r_stab by their formulas; mach, qbar by the SLJ ADC formulas, below and above
    the tropopause; ny from the hand-computed side-force coefficient (p = r = 0, so no damping)."""
    for h in (10000.0, 12345.0, 41000.0):
        vt, alpha, beta = 612.0, 0.21, 0.07
        x = np.array([vt, alpha, beta, 0.1, 0.3, 0.0, 0.0, 0.15, 0.0, 0.0, 0.0, h, 40.0])
        u = np.array([0.5, -2.0, 3.0, -4.0])
        y = _y(m35, x, u)
        tfac = 1.0 - 0.703e-5 * h
        temp = 519.0 * tfac if h < 35000.0 else 390.0
        rho = 2.377e-3 * tfac**4.14
        assert y["mach"] == pytest.approx(vt / math.sqrt(1.4 * 1716.3 * temp), rel=1e-14)
        assert y["qbar"] == pytest.approx(0.5 * rho * vt**2, rel=1e-14)
        cy = -0.02 * beta * R2D + 0.021 * 3.0 / 20.0 + 0.086 * (-4.0) / 30.0
        assert y["ny"] == pytest.approx(y["qbar"] * 300.0 * cy * 1.57e-3 / G, rel=1e-12)
    x = np.array([400.0, 0.3, 0.1, 0.4, 0.2, 0.5, 0.7, -0.2, 0.9, 0.0, 0.0, 5000.0, 30.0])
    y = _y(m35, x, np.array([0.3, 0.0, 0.0, 0.0]))
    assert y["p_stab"] == pytest.approx(0.7 * math.cos(0.3) + 0.9 * math.sin(0.3), rel=1e-14)
    assert y["r_stab"] == pytest.approx(0.9 * math.cos(0.3) - 0.7 * math.sin(0.3), rel=1e-14)


def test_flight_path_angle(m35: models.Model) -> None:
    """Wings level with beta = 0: gamma = theta - alpha; and gamma agrees with h_dot = vt sin(gamma)."""
    x = np.array([500.0, 0.05, 0.0, 0.0, 0.05 + 0.2, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1000.0, 20.0])
    u = np.array([0.3, -1.0, 0.0, 0.0])
    assert _y(m35, x, u)["gamma"] == pytest.approx(0.2, abs=1e-12)
    x = np.array([500.0, 0.1, 0.2, 0.5, -0.3, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 1000.0, 20.0])
    gamma = _y(m35, x, u)["gamma"]
    assert 500.0 * math.sin(gamma) == pytest.approx(m35.evaluate(x, u)[11], rel=1e-12)


# --------------------------------------------------------------------------------------------
# 6. Loading, contract, parameters


def test_load_and_contract() -> None:
    model = models.load("f16")
    model.check()
    assert model.name == "f16"
    assert model.states == ["vt", "alpha", "beta", "phi", "theta", "psi", "p", "q", "r", "north", "east", "h", "pow"]
    assert model.inputs == ["throttle", "elevator", "aileron", "rudder"]
    assert {"nz", "ny", "p_stab", "r_stab", "mach", "qbar", "gamma"} <= set(model.outputs)
    assert model.parameters == {"xcg": 0.35}
    assert model.units["throttle"] == "1" and model.units["qbar"] == "lbf/ft^2" and model.units["nz"] == "g"
    assert model.units["xcg"] == "fraction of mean aerodynamic chord"
    assert all(model.long_name(n) != n for n in model.states + model.inputs + model.outputs)
    assert model.input_limits == {"throttle": (0.0, 1.0), "elevator": (-25.0, 25.0), "aileron": (-21.5, 21.5), "rudder": (-30.0, 30.0)}
    assert model.validity["alpha"] == pytest.approx((math.radians(-10.0), math.radians(45.0)), rel=1e-6)
    assert model.validity["beta"] == pytest.approx((math.radians(-30.0), math.radians(30.0)), rel=1e-6)
    assert model.validity["mach"] == (0.0, 1.0) and model.validity["h"] == (0.0, 50000.0)
    assert model.airspeed_unit == "ft/s" and model.altitude_unit == "ft"
    assert "Stevens" in model.citation
    assert model.dynamics.name() == "f16_dynamics"
    assert model.dynamics.name_in() == ["x", "u"] and model.dynamics.name_out() == ["xdot"]


def test_xcg_parameter_is_bound() -> None:
    """Moving the c.g. aft by 0.05 cbar changes the pitching moment by CZ * 0.05 (and nothing
    else at p = r = 0 with beta = 0)."""
    aft, nominal = models.load("f16", xcg=0.4), models.load("f16", xcg=0.35)
    assert aft.parameters == {"xcg": 0.4}
    assert models.load("f16", xcg=0.3).parameters == {"xcg": 0.3}
    x = np.array([502.0, 0.1, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 20.0])
    u = np.array([0.3, -1.0, 0.0, 0.0])
    d_aft, d_nom = aft.evaluate(x, u), nominal.evaluate(x, u)
    qs = nominal.evaluate_outputs(x, u)[nominal.outputs.index("qbar")] * 300.0
    cz = -nominal.evaluate_outputs(x, u)[nominal.outputs.index("nz")] * G / (1.57e-3 * qs)
    assert d_aft[7] - d_nom[7] == pytest.approx(1.792e-5 * qs * 11.32 * cz * (0.35 - 0.4), rel=1e-10)
    np.testing.assert_array_equal(np.delete(d_aft, 7), np.delete(d_nom, 7))


@pytest.mark.parametrize("bad", ["aft", float("nan"), 1.5])
def test_bad_xcg_is_reported(bad: object) -> None:
    with pytest.raises(ModelError, match="xcg"):
        models.load("f16", xcg=bad)
    with pytest.raises(ModelError, match="unknown parameter"):
        models.load("f16", mass=1.0)


def test_tgear_numeric_and_symbolic() -> None:
    for thtl in (0.0, 0.5, 0.77, 0.7700001, 1.0):
        assert f16.tgear(thtl) == pytest.approx(tgear_book(thtl), abs=1e-12)
        assert float(f16.tgear(ca.DM(thtl))) == pytest.approx(tgear_book(thtl), abs=1e-12)


def test_power_lag_branches(m35: models.Model) -> None:
    """SLJ PDOT in each of its four branches, written out by hand."""

    def rtau(dp: float) -> float:
        return 1.0 if dp <= 25 else 0.1 if dp >= 50 else 1.9 - 0.036 * dp

    x = np.array([400.0, 0.1, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1000.0, 0.0])
    for thtl, power in ((0.9, 80.0), (0.9, 30.0), (0.3, 70.0), (0.3, 5.0), (0.5, 0.0)):
        c = tgear_book(thtl)
        if c >= 50:
            target, rate = (c, 5.0) if power >= 50 else (60.0, rtau(60.0 - power))
        else:
            target, rate = (40.0, 5.0) if power >= 50 else (c, rtau(c - power))
        x[12] = power
        got = m35.evaluate(x, np.array([thtl, 0.0, 0.0, 0.0]))[12]
        assert got == pytest.approx(rate * (target - power), rel=1e-12)


def test_mapped_evaluation_matches_single(m35: models.Model) -> None:
    rng = np.random.default_rng(4)
    X = np.array(TABLE_3_5_2_X)[:, None] * rng.uniform(0.9, 1.1, (13, 50))
    U = np.array(TABLE_3_5_2_U)[:, None] * rng.uniform(0.9, 1.1, (4, 50))
    mapped = np.asarray(m35.dynamics.map(50)(X, U))
    for k in (0, 17, 49):
        np.testing.assert_allclose(mapped[:, k], m35.evaluate(X[:, k], U[:, k]), rtol=1e-14, atol=1e-12)


def test_symbolic_tables_build_the_term_by_term_graph() -> None:
    """On SX symbols a table contracts its basis in one sparse product (fast to build); the
    graph is the one the plain term-by-term sum makes (a plain list basis takes that path), so
    evaluation, derivatives and the compiled-code cache key are unchanged. Tables with zero rows,
    zero columns, a constant-only row and a constant-only table are included."""
    rng = np.random.default_rng(3)
    r, c = ca.SX.sym("r"), ca.SX.sym("c")
    rb, cb = [0.0, 1.0, 2.5, 4.0], [-3.0, -1.0, 0.0, 2.0, 5.0]
    cases = [rng.normal(size=(4, 5)), np.outer([1.0, 2.0, 3.0, 4.0], [0.0, 1.0, 1.0, 0.0, 2.0]),
             np.tile([1.0, 2.0, 3.0, 4.0, 5.0], (4, 1)), np.tile([[1.0], [2.0], [2.0], [5.0]], (1, 5)),
             np.full((4, 5), 2.0), np.zeros((4, 5))]
    for v in cases:
        t2 = Table2D(rb, cb, v)
        fast = t2(r, c)
        slow = t2(r, c, list(t2.rows.basis(r)), list(t2.cols.basis(c)))
        f_fast, f_slow = (ca.Function("t", [r, c], [ca.SX(e)]) for e in (fast, slow))
        assert f_fast.serialize() == f_slow.serialize()
        t1 = Table1D(rb, v[:, 1])
        f_fast, f_slow = (ca.Function("t", [r], [ca.SX(e)]) for e in (t1(r), t1(r, list(t1.axis.basis(r)))))
        assert f_fast.serialize() == f_slow.serialize()
