"""Tests of schedgen.design.adaptive against independent oracles.

Oracles: scipy's ``solve_continuous_lyapunov`` / ``solve_continuous_are`` in a direct per-point
loop; the independent eigenvalues of METHOD.md section 5 at the 10,000 ft / 500 ft/s lateral node
of ``configs/f16.toml``; the exact expansion of (30.97) divided by ``1 + 1/nu``; the chapter's
scalar example (30.42) as a hand-written ODE under ``solve_ivp`` and its published peak errors;
the Lyapunov identity ``dV/dt = -e^T Q_W e`` (30.69), (30.108) evaluated from the plant and
reference-model equations written out here; the properties of Table 30.3 (hypothesis).
"""

from __future__ import annotations

import re
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal
from conftest import ROOT
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.design import adaptive as ad
from schedgen.errors import ConfigError, DesignError

LATERAL = SimpleNamespace(states=("beta", "p", "r"), inputs=("aileron", "rudder"), outputs=("p_stab", "beta"))
NUS = (1.0, 0.1, 0.01, 0.001)


def spec_for(loop=LATERAL, **table):
    table.setdefault("gamma", 1.0)
    table.setdefault("lambda_min", 0.3)
    return ad.parse_adaptive(table, "design[1].adaptive", loop)


@pytest.fixture(scope="module")
def f16_loops(tmp_path_factory):
    """The lateral and pitch loops of configs/f16.toml with its shipped (untuned) weights, every grid
    point, as the pipeline stores them: METHOD §5's independent eigenvalues are for those weights."""
    d = tmp_path_factory.mktemp("f16")
    out, cfg = d / "f16.h5", d / "f16_untuned.toml"
    lines, skip = [], False
    for line in (ROOT / "configs" / "f16.toml").read_text().splitlines():
        skip = skip or line.strip() == "[design.tune]"
        if skip and not line.strip():
            skip = False
        if not skip:
            lines.append(line)
    cfg.write_text("\n".join(lines) + "\n")
    assert "[design.tune]" not in cfg.read_text()
    result = CliRunner().invoke(app, ["run", str(cfg), "-o", str(out), "--quiet", "--no-simulate"])
    assert result.exit_code == 0, result.output
    loops = {}
    with h5py.File(out) as f:
        for name in ("lateral", "pitch"):
            g = f[f"design/{name}"]
            alt, vt = g["altitude"][:], g["airspeed"][:]
            keys = ("A_p", "B_p", "C_p", "D_p", "K_servo", "A_cl", "B_cl", "designed", "K_Pxref", "A_ref", "B_ref",
                    "C_ref", "D_ref")
            data = {k: g[k][:] for k in keys}
            flat = {k: v.reshape((-1,) + v.shape[2:]) for k, v in data.items()}
            node = int(np.flatnonzero(alt == 10000.0)[0] * len(vt) + np.flatnonzero(vt == 500.0)[0])
            loops[name] = SimpleNamespace(node=node, ok=flat["designed"] == 1, **flat)
    return loops


@pytest.fixture(scope="module")
def f16_lateral(f16_loops):
    return f16_loops["lateral"]


def design_of(d, **table):
    return ad.adaptive_design(d.A_p, d.B_p, d.C_p, d.D_p, d.K_servo, spec_for(**table))


# --------------------------------------------------------------------------------------------
# Design data
# --------------------------------------------------------------------------------------------


def test_servo_system_blocks_with_feedthrough():
    rng = np.random.default_rng(0)
    Ap, Bp, Cp, Dp = rng.normal(size=(3, 3)), rng.normal(size=(3, 2)), rng.normal(size=(2, 3)), rng.normal(size=(2, 2))
    A, B, Bc = ad.servo_system(Ap[None], Bp[None], Cp[None], Dp[None])
    np.testing.assert_array_equal(A[0], np.block([[np.zeros((2, 2)), Cp], [np.zeros((3, 2)), Ap]]))
    np.testing.assert_array_equal(B[0], np.vstack([Dp, Bp]))  # [D_p; B_p], not [0; B_p]
    np.testing.assert_array_equal(Bc[0], np.vstack([-np.eye(2), np.zeros((3, 2))]))


def test_f16_node_matches_method_eigenvalues(f16_lateral):
    """METHOD.md section 5: eig(A_cl) and max Re eig(A_cl - L_nu) at 10,000 ft / 500 ft/s, Q = I.

    The independent computation behind METHOD's -2.06, -11.0, -101, -1001 used Q_0 = 0 (with
    Q_0 = I every value is 0.5 lower, see the next test); tolerances are half a unit of the last
    printed digit.
    """
    d = f16_lateral
    i = d.node
    des = design_of(d, q0=[0.0] * 5, nu=1.0)
    expected = np.array([-4.755 + 2.179j, -4.755 - 2.179j, -0.581 + 2.677j, -0.581 - 2.677j, -0.326])
    eig = np.linalg.eigvals(des.A_cl[i])
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(expected), atol=6e-4)
    np.testing.assert_allclose(des.A_cl[i], d.A_cl[i], rtol=1e-12, atol=1e-12)  # = design.py's A_cl
    np.testing.assert_array_equal(des.B_cl[i], d.B_cl[i])
    for nu, want, tol in zip(NUS, (-2.06, -11.0, -101.0, -1001.0), (0.005, 0.05, 0.5, 0.5)):
        des = design_of(d, q0=[0.0] * 5, nu=nu)
        assert abs(des.a_nu_max_real[i] - want) <= tol, (nu, des.a_nu_max_real[i])
        assert des.lyapunov_residual[i] <= 1e-14 and des.riccati_residual[i] <= 1e-14


def test_observer_spectrum_asymptotics(f16_lateral):
    """Theorem: with P_nu = I + nu' P_1 + O(nu'^2), P_1 = (A_cl + A_cl^T + Q_0)/2, nu' = nu/(1+nu),
    A_cl - L_nu = skew(A_cl) - Q_0/2 - (1/nu + 1) I + O(nu'), so for Q_0 = q I
    max Re eig = -1/nu - 1 - q/2 + O(nu'). At this node ||P_1|| ~ 5: O(nu') <= 25 nu'."""
    d = f16_lateral
    for q in (0.0, 1.0, 4.0):
        for nu in (0.01, 0.001):
            des = design_of(d, q0=[q] * 5, nu=nu)
            assert abs(des.a_nu_max_real[d.node] - (-1.0 / nu - 1.0 - q / 2)) <= 25 * nu / (1 + nu)


@pytest.mark.parametrize("nu", NUS)
def test_nodes_against_scipy(f16_lateral, nu):
    """Every node's residuals; scipy's per-point solvers as the oracle at every third node and the
    10,000 ft / 500 ft/s one (scipy's ARE costs ~3 ms a point)."""
    d = f16_lateral
    des = design_of(d, nu=nu, q0=[0.5, 1.0, 2.0, 1.0, 0.0])
    assert (des.designed == d.ok).all()
    n = 5
    Q0 = np.diag([0.5, 1.0, 2.0, 1.0, 0.0])
    Qn, Rn = Q0 + (nu + 1) / nu * np.eye(n), nu / (nu + 1) * np.eye(n)
    for i in sorted(set(np.flatnonzero(d.ok)[::3]) | {d.node}):
        Acl = d.A_cl[i]
        P = sla.solve_continuous_lyapunov(Acl.T, -np.eye(n))
        Pn = sla.solve_continuous_are(Acl.T, np.eye(n), Qn, Rn)  # dual form of (30.97)
        np.testing.assert_allclose(des.P[i], P, rtol=1e-10, atol=1e-10 * np.abs(P).max())
        np.testing.assert_allclose(des.P_nu[i], Pn, rtol=1e-9, atol=1e-9 * np.abs(Pn).max())
        np.testing.assert_allclose(des.L_nu[i], Pn @ np.linalg.inv(Rn), rtol=1e-9, atol=1e-9 * np.abs(Pn).max() / nu)
        B = np.vstack([d.D_p[i], d.B_p[i]])
        np.testing.assert_allclose(des.PB[i], P @ B, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(des.Pnu_inv_B[i], np.linalg.inv(Pn) @ B, rtol=1e-9, atol=1e-12)
        assert np.isclose(des.p_min_eig[i], np.linalg.eigvalsh(P)[0], rtol=1e-9)
        assert np.isclose(des.a_nu_max_real[i], np.linalg.eigvals(Acl - Pn / Rn[0, 0]).real.max(), rtol=1e-8)
    ok = d.ok
    assert (des.lyapunov_residual[ok] <= 1e-10).all() and (des.riccati_residual[ok] <= 1e-10).all()
    assert (des.observer_residual[ok] <= 1e-10).all() and (des.inverse_residual[ok] <= 1e-12).all()
    # "L_nu = (1 + 1/nu) P_nu exactly" (30.96), (30.99)
    np.testing.assert_array_equal(des.L_nu[ok], (1.0 + 1.0 / nu) * des.P_nu[ok])
    assert (des.p_min_eig[ok] > 0).all() and (des.p_nu_min_eig[ok] > 0).all()
    assert (des.a_cl_max_real[ok] < 0).all() and (des.a_nu_max_real[ok] < des.a_cl_max_real[ok]).all()
    assert np.isnan(des.P[~ok]).all() and all(des.reason[i] for i in np.flatnonzero(~ok))


def test_P_nu_tends_to_identity(f16_lateral):
    """The issue's bound ||P_nu - I|| <= 25 nu at the 10,000 ft / 500 ft/s node, and the exact
    asymptotics behind it at every node: dividing (30.97) by 1 + 1/nu gives
    P^2 = I + nu'(P A^T + A P + Q_0), nu' = nu/(1+nu), so ||P_nu - I - nu' P_1|| = O(nu'^2) with
    P_1 = (A_cl + A_cl^T + Q_0)/2. The constant is ~||P_1||^2 (second-order term), so the
    remainder is bounded by 2 (nu' ||P_1||)^2 once nu' ||P_1|| <= 0.1. (||P_1|| reaches ~75 at
    the fast sea-level nodes, where ||P_nu - I|| / nu is ~72 at nu = 0.001: a fixed 25 nu does not
    hold over the whole envelope.)"""
    d = f16_lateral
    ok = d.ok
    for q0 in (0.0, 1.0):
        for nu in (0.01, 0.001, 1e-4):
            des = design_of(d, nu=nu, q0=[q0] * 5)
            dev = np.linalg.norm(des.P_nu[d.node] - np.eye(5), 2)
            assert dev <= 25 * nu
            nup = nu / (1 + nu)
            P1 = 0.5 * (des.A_cl + np.swapaxes(des.A_cl, 1, 2)) + q0 / 2 * np.eye(5)
            p1 = np.linalg.norm(P1[ok], 2, axis=(1, 2))
            rem = np.linalg.norm(des.P_nu[ok] - np.eye(5) - nup * P1[ok], 2, axis=(1, 2))
            small = nup * p1 <= 0.1
            assert small.sum() >= (ok.sum() if nu <= 0.001 else 1)
            assert (rem[small] <= 2 * (nup * p1[small]) ** 2).all()


def test_pitch_loop_with_feedthrough(f16_loops):
    """The pitch loop regulates nz (D_p != 0): B = [D_p; B_p] must reproduce design.py's A_cl."""
    d = f16_loops["pitch"]
    pitch = SimpleNamespace(states=("alpha", "q"), inputs=("elevator",), outputs=("nz",))
    des = ad.adaptive_design(d.A_p, d.B_p, d.C_p, d.D_p, d.K_servo, spec_for(pitch, mode="observer", nu=0.05))
    ok = d.ok
    assert (des.designed == ok).all() and (np.abs(d.D_p[ok]) > 0).all()
    np.testing.assert_allclose(des.A_cl[ok], d.A_cl[ok], rtol=1e-12, atol=1e-12)
    assert (des.lyapunov_residual[ok] <= 1e-10).all() and (des.riccati_residual[ok] <= 1e-10).all()
    for i in np.flatnonzero(ok)[::10]:
        Pn = sla.solve_continuous_are(d.A_cl[i].T, np.eye(3), np.eye(3) * (1 + 21.0), np.eye(3) / 21.0)
        np.testing.assert_allclose(des.P_nu[i], Pn, rtol=1e-9, atol=1e-9 * np.abs(Pn).max())


def test_defective_closed_loop_and_extreme_nu():
    """A_cl = [[0, 1], [-1, -2]] (double eigenvalue -1, one eigenvector) for nu from 1e-6 to 1e6."""
    loop = SimpleNamespace(states=("x",), inputs=("u",), outputs=("y",))
    args = (np.zeros((1, 1, 1)), np.ones((1, 1, 1)), np.ones((1, 1, 1)), np.zeros((1, 1, 1)), np.array([[[1.0, 2.0]]]))
    for nu in (1e-6, 1e-3, 1.0, 1e3, 1e6):
        des = ad.adaptive_design(*args, spec_for(loop, nu=nu))
        Acl = np.array([[0.0, 1.0], [-1.0, -2.0]])
        np.testing.assert_array_equal(des.A_cl[0], Acl)
        r = nu / (1 + nu)
        Pn = sla.solve_continuous_are(Acl.T, np.eye(2), np.eye(2) * (1 + 1 / r), r * np.eye(2))
        np.testing.assert_allclose(des.P_nu[0], Pn, rtol=1e-9, atol=1e-12 * np.abs(Pn).max())  # round-off
        assert des.designed[0] == 1 and des.riccati_residual[0] <= 1e-10


def test_lyapunov_margin_at_and_between_nodes(f16_lateral):
    """At nodes -lambda_min(Q_W)/lambda_max(W) (Q_W = Q for mrac, 30.103's for the observer);
    between neighbouring airspeed nodes with linearly interpolated A_cl, P (eigvalsh oracle)."""
    d = f16_lateral
    des = design_of(d, nu=0.1, lyapunov_q=[1.0, 2.0, 3.0, 1.0, 1.0])
    ok = d.ok
    got = ad.lyapunov_margin(des.A_cl[ok], des.P[ok])
    want = -1.0 / np.linalg.eigvalsh(des.P[ok])[:, -1]  # lambda_min(Q) = 1
    np.testing.assert_allclose(got, want, rtol=1e-9)
    Pt = np.linalg.inv(des.P_nu[ok])
    Qw = np.eye(5) / (0.1 / 1.1) + Pt @ (np.eye(5) + 11.0 * np.eye(5)) @ Pt
    np.testing.assert_allclose(ad.lyapunov_margin(des.A_cl[ok] - des.L_nu[ok], Pt),
                               -np.linalg.eigvalsh(Qw)[:, 0] / np.linalg.eigvalsh(Pt)[:, -1], rtol=1e-8)
    pairs = [(i, i + 1) for i in range(len(ok) - 1) if ok[i] and ok[i + 1] and (i + 1) % 16]
    a, b = np.array(pairs).T
    Am, Pm = 0.5 * (des.A_cl[a] + des.A_cl[b]), 0.5 * (des.P[a] + des.P[b])
    mid = ad.lyapunov_margin(Am, Pm)
    for k in range(len(a)):
        lhs = Am[k].T @ Pm[k] + Pm[k] @ Am[k]
        assert np.isclose(mid[k], np.linalg.eigvalsh(lhs)[-1] / np.linalg.eigvalsh(Pm[k])[-1], rtol=1e-9)
    assert np.isinf(ad.lyapunov_margin(des.A_cl[[d.node]], -des.P[[d.node]])).all()


def test_failed_points_get_reasons_not_exceptions(f16_lateral):
    d = f16_lateral
    i = d.node
    idx = [i, i, i, i]
    Ap, Bp, Cp, Dp, K = (np.array(a[idx]) for a in (d.A_p, d.B_p, d.C_p, d.D_p, d.K_servo))
    Ap[1, 0, 0] = np.nan
    K[2] = 0.0  # open loop: integrators make A_cl singular, not Hurwitz
    K[3] = -K[3]  # destabilizing
    des = ad.adaptive_design(Ap, Bp, Cp, Dp, K, spec_for())
    np.testing.assert_array_equal(des.designed, [1, 0, 0, 0])
    assert "not finite" in des.reason[1]
    assert "not Hurwitz" in des.reason[2] and "not Hurwitz" in des.reason[3]
    for arr in (des.P, des.P_nu, des.L_nu, des.PB, des.theta_max, des.riccati_residual):
        assert np.isnan(arr[1:]).all()
    alone = design_of(SimpleNamespace(**{k: getattr(d, k)[[i]] for k in ("A_p", "B_p", "C_p", "D_p", "K_servo")}))
    np.testing.assert_array_equal(des.P_nu[0], alone.P_nu[0])


def test_bad_shapes_raise_design_error(f16_lateral):
    d = f16_lateral
    with pytest.raises(DesignError, match="K_servo"):
        ad.adaptive_design(d.A_p, d.B_p, d.C_p, d.D_p, d.K_servo[:, :, :4], spec_for())
    with pytest.raises(DesignError, match="regressor"):
        pitch = SimpleNamespace(states=("alpha", "q"), inputs=("elevator",), outputs=("nz",))
        ad.adaptive_design(d.A_p, d.B_p, d.C_p, d.D_p, d.K_servo, spec_for(pitch))


# --------------------------------------------------------------------------------------------
# Regressor
# --------------------------------------------------------------------------------------------


def test_regressor_vocabulary_and_values():
    reg = ad.make_regressor(
        ["state", "bias", "abs(beta) * p", {"abs": "p", "times": "r"}, "feedforward"],
        LATERAL.outputs, LATERAL.states, LATERAL.inputs,
    )
    assert reg.names == (
        "e_p_stab", "e_beta", "beta", "p", "r", "1", "abs(beta)*p", "abs(p)*r", "u_ff_aileron", "u_ff_rudder",
    )
    assert reg.blocks == ("state",) * 5 + ("bias", "nonlinear", "nonlinear", "feedforward", "feedforward")
    rng = np.random.default_rng(3)
    x, uff = rng.normal(size=(7, 4, 5)), rng.normal(size=(7, 4, 2))
    got = ad.phi(reg, x, uff)
    assert got.shape == (7, 4, 10)
    for a in range(7):
        for b in range(4):
            e1, e2, beta, p, r = x[a, b]
            want = [e1, e2, beta, p, r, 1.0, abs(beta) * p, abs(p) * r, *uff[a, b]]
            np.testing.assert_array_equal(got[a, b], want)
    gam = reg.gamma_vector({"state": 2.0, "bias": 3.0, "nonlinear": 5.0, "feedforward": 7.0})
    np.testing.assert_array_equal(gam, [2.0] * 5 + [3.0, 5.0, 5.0, 7.0, 7.0])
    with pytest.raises(DesignError, match="u_ff"):
        ad.phi(reg, x)


@pytest.mark.parametrize(
    "term, message",
    [
        ("abs(phi)*p", "'phi' is not a loop state"),
        ("abs(beta)*p*r", "expected 'state'"),
        ("__import__('os').system('true')", "expected 'state'"),
        ("beta*p", "expected 'state'"),
        ({"abs": "beta"}, "times: missing"),
        ({"abs": "beta", "times": "p", "x": 1}, "unknown key"),
        (3, "expected 'state'"),
    ],
)
def test_regressor_rejects_terms_outside_vocabulary(term, message):
    with pytest.raises(ConfigError, match="design\\[1\\].adaptive.regressor\\[1\\]") as err:
        spec_for(regressor=["state", term])
    assert message in str(err.value) and "\n" not in str(err.value)


# --------------------------------------------------------------------------------------------
# Projection bounds and ideal parameters
# --------------------------------------------------------------------------------------------


def test_ideal_parameters_lie_inside_projection_set(f16_lateral):
    d = f16_lateral
    reg = ad.make_regressor(["state", "bias", "abs(beta)*p", "feedforward"], LATERAL.outputs, LATERAL.states, LATERAL.inputs)
    K = d.K_servo[d.ok]
    lam_min, bound, eps = 0.25, np.array([3.0, 1.5]), 0.1
    tmax = ad.theta_max_bound(K, reg, lam_min, bound, eps)
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(200):
        lam = rng.uniform(lam_min, 1.0, size=(len(K), 2))
        lam[:, rng.integers(2)] = lam_min  # include the worst case
        td = rng.normal(size=(len(K), reg.size, 2))
        td *= bound / np.linalg.norm(td, axis=1)[:, None, :] * rng.uniform(0, 1, size=(len(K), 1, 2))
        th = ad.ideal_parameters(K, lam, reg, td)
        # the state block is K_servo^T (Lambda^-1 - I), the feed-forward block -(Lambda^-1 - I)
        np.testing.assert_allclose(th[:, :5] - td[:, :5], np.swapaxes(K, 1, 2) * (1 / lam - 1)[:, None, :])
        np.testing.assert_allclose(th[:, 7:] - td[:, 7:], -(1 / lam - 1)[:, None, :] * np.eye(2))
        # inside Omega_0 = {||theta|| <= theta_max / sqrt(1 + eps)} (Table 30.3)
        worst = max(worst, (np.linalg.norm(th, axis=1) * np.sqrt(1 + eps) / tmax).max())
    assert worst <= 1.0 + 1e-12
    assert worst > 0.9  # and the bound is not loose
    # the design stores the same bound
    des = design_of(d, regressor=["state", "bias", "abs(beta)*p", "feedforward"], lambda_min=lam_min,
                    uncertainty_bound=[3.0, 1.5])
    np.testing.assert_allclose(des.theta_max[d.ok], tmax)


def test_dead_zone_radius_bounds_the_noise_driven_error():
    """Independent check: the worst steady error of de/dt = A e + xi with ||xi|| <= xi_max is at
    most delta e_0 (sampled adversarial-ish noise through the exact ZOH map)."""
    A = np.array([[-1.0, 2.0], [0.0, -3.0]])
    P = sla.solve_continuous_lyapunov(A.T, -np.eye(2))
    e0 = ad.dead_zone_radius(P[None], A[None], 0.4, 0.5)[0]
    Ad, Bd = scipy.signal.cont2discrete((A, np.eye(2), np.eye(2), 0), 0.01)[:2]
    rng = np.random.default_rng(2)
    e, worst = np.zeros(2), 0.0
    for k in range(20000):
        # bang-bang noise aligned with P e (the direction that pumps V fastest), plus random flips
        xi = P @ e if k % 7 else rng.normal(size=2)
        xi = 0.4 * xi / max(np.linalg.norm(xi), 1e-12)
        e = Ad @ e + Bd @ xi
        worst = max(worst, np.linalg.norm(e))
    assert 0.2 * 0.5 * e0 < worst <= 0.5 * e0


# --------------------------------------------------------------------------------------------
# The law: sign, Lyapunov decrease, convergence
# --------------------------------------------------------------------------------------------


def _plant_and_model(des, i, lam, theta_d, reg, mode):
    """Right-hand sides written out from (30.81) and (30.84)/(30.91), independent of the library."""
    A, B, Bc, K, Acl = des.A[i], des.B[i], des.B_c[i], des.K_servo[i], des.A_cl[i]
    L = des.L_nu[i] if mode == "observer" else np.zeros_like(Acl)
    Lam = np.diag(lam)

    def xdot(x, theta, ycmd, uff):
        ph = ad.phi(reg, x, uff)
        u = -K @ x + uff - theta.T @ ph
        return A @ x + B @ Lam @ (u + theta_d.T @ ph) + Bc @ ycmd

    def xmdot(xm, x, ycmd, uff):
        return Acl @ xm + Bc @ ycmd + L @ (x - xm) + B @ uff

    return xdot, xmdot


@pytest.mark.parametrize("mode", ["mrac", "observer"])
def test_lyapunov_derivative_identity_fixes_the_sign(f16_lateral, mode):
    """At random states, dV/dt computed from the plant (30.81) and the law equals -e^T Q_W e
    exactly (30.69), (30.108) -- for Lambda != I and a feed-forward -- only with the '+' sign of
    theta_dot for u = u_bl - Theta^T Phi. Flipping the law's sign makes the identity fail."""
    d = f16_lateral
    i = d.node
    terms = ["state", "bias", "abs(beta)*p", "feedforward"]
    des = design_of(d, mode=mode, nu=0.1, regressor=terms, gamma={"state": 3.0, "bias": 0.5, "nonlinear": 2.0,
                                                                   "feedforward": 1.5})
    reg = des.regressor
    rng = np.random.default_rng(11)
    lam = np.array([0.3, 0.7])
    theta_d = rng.normal(size=(reg.size, 2))
    star = ad.ideal_parameters(des.K_servo[i], lam, reg, theta_d)
    xdot, xmdot = _plant_and_model(des, i, lam, theta_d, reg, mode)
    W = des.P[i] if mode == "mrac" else np.linalg.inv(des.P_nu[i])
    Gi = np.diag(1.0 / des.gamma)
    QW = -(des.A_m[i].T @ W + W @ des.A_m[i])
    for _ in range(20):
        x, xm = rng.normal(size=5), rng.normal(size=5)
        theta, ycmd, uff = rng.normal(size=(reg.size, 2)), rng.normal(size=2), rng.normal(size=2)
        e = x - xm
        ph = ad.phi(reg, x, uff)
        tdot = ad.theta_dot(theta[None], e[None], ph[None], des.WB[[i]], des.gamma)[0]
        edot = xdot(x, theta, ycmd, uff) - xmdot(xm, x, ycmd, uff)
        dth = theta - star
        vdot = 2 * e @ W @ edot + 2 * np.trace(np.diag(lam) @ dth.T @ Gi @ tdot)
        want = -e @ QW @ e
        assert want < 0
        assert abs(vdot - want) <= 1e-9 * (abs(want) + abs(2 * e @ W @ edot))
        wrong = 2 * e @ W @ edot - 2 * np.trace(np.diag(lam) @ dth.T @ Gi @ tdot)
        assert abs(wrong - want) > 1e-3 * abs(want)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_p=st.integers(1, 4), m=st.integers(1, 3), mode=st.sampled_from(ad.MODES),
       nu=st.sampled_from([1e-3, 0.05, 1.0, 20.0]))
@example(seed=113, n_p=4, m=1, mode="mrac", nu=1e-3)  # badly scaled: refused, as scipy misses the tolerance too
def test_random_plants_design_and_lyapunov_identity(seed, n_p, m, mode, nu):
    """Any plant with an LQR PI servo design: residuals, scipy agreement, and dV/dt = -e^T Q_W e
    for random Lambda, matched f and states (the sign of the law, for the whole class)."""
    rng = np.random.default_rng(seed)
    p = int(rng.integers(1, m + 1))
    Ap, Bp = rng.normal(size=(n_p, n_p)), rng.normal(size=(n_p, m))
    Cp, Dp = rng.normal(size=(p, n_p)), rng.normal(size=(p, m)) * rng.integers(0, 2)
    A, B, Bc = (a[0] for a in ad.servo_system(Ap[None], Bp[None], Cp[None], Dp[None]))
    try:
        K = B.T @ sla.solve_continuous_are(A, B, np.eye(n_p + p), np.eye(m))
    except (np.linalg.LinAlgError, ValueError):
        return  # no baseline for this draw
    n = n_p + p
    loop = SimpleNamespace(states=tuple(f"s{i}" for i in range(n_p)), inputs=tuple(f"u{i}" for i in range(m)),
                           outputs=tuple(f"y{i}" for i in range(p)))
    q = rng.uniform(0.1, 3.0, size=n)
    spec = spec_for(loop, mode=mode, nu=nu, lyapunov_q=list(q), regressor=["state", "bias", "abs(s0)*s0", "feedforward"],
                    gamma={"state": 2.0, "bias": 0.3, "nonlinear": 1.0, "feedforward": 5.0})
    des = ad.adaptive_design(Ap[None], Bp[None], Cp[None], Dp[None], K[None], spec)
    if np.linalg.eigvals(A - B @ K).real.max() >= -1e-6:
        assert des.designed[0] == 0 and "Hurwitz" in des.reason[0]
        return
    Acl = A - B @ K
    P = sla.solve_continuous_lyapunov(Acl.T, -np.diag(q))
    if not des.designed[0]:
        # refused only for residuals above the tolerance, and only where scipy's Bartels-Stewart
        # solve misses it too (badly scaled draws: |A_cl| 1.6e4, eigenvector condition 3e5)
        assert "residual" in des.reason[0], des.reason[0]
        res = Acl.T @ P + P @ Acl + np.diag(q)
        scale = max(1.0, np.linalg.norm(Acl.T @ P) + np.linalg.norm(P @ Acl) + np.linalg.norm(np.diag(q)))
        assert np.linalg.norm(res) / scale > ad.RESIDUAL_TOL / 10, des.reason[0]
        return
    r = nu / (1 + nu)
    Pn = sla.solve_continuous_are(Acl.T, np.eye(n), np.eye(n) * (1 + 1 / r), r * np.eye(n))
    np.testing.assert_allclose(des.P[0], P, rtol=1e-8, atol=1e-10 * np.abs(P).max())
    np.testing.assert_allclose(des.P_nu[0], Pn, rtol=1e-8, atol=1e-10 * np.abs(Pn).max())
    assert des.lyapunov_residual[0] <= 1e-10 and des.riccati_residual[0] <= 1e-10
    reg = des.regressor
    lam = rng.uniform(0.2, 1.0, size=m)
    theta_d = rng.normal(size=(reg.size, m))
    star = ad.ideal_parameters(K, lam, reg, theta_d)
    W = P if mode == "mrac" else np.linalg.inv(Pn)
    L = Pn / r if mode == "observer" else np.zeros((n, n))
    QW = -((Acl - L).T @ W + W @ (Acl - L))
    x, xm, theta = rng.normal(size=n), rng.normal(size=n), rng.normal(size=(reg.size, m))
    ycmd, uff = rng.normal(size=p), rng.normal(size=m)
    ph = ad.phi(reg, x, uff)
    u = -K @ x + uff - theta.T @ ph
    edot = (A @ x + B @ np.diag(lam) @ (u + theta_d.T @ ph) + Bc @ ycmd) - (Acl @ xm + Bc @ ycmd + L @ (x - xm) + B @ uff)
    e = x - xm
    tdot = ad.theta_dot(theta[None], e[None], ph[None], des.WB, des.gamma)[0]
    vdot = 2 * e @ W @ edot + 2 * np.trace(np.diag(lam) @ (theta - star).T @ np.diag(1 / des.gamma) @ tdot)
    scale = abs(2 * e @ W @ edot) + abs(e @ QW @ e)
    assert abs(vdot + e @ QW @ e) <= 1e-8 * scale


def test_theta_zero_and_zero_error_is_the_baseline(f16_lateral):
    des = design_of(f16_lateral, regressor=["state", "bias", "abs(beta)*p"])
    N, k = des.n_points, des.regressor.size
    th = np.zeros((N, k, 2))
    ph = np.random.default_rng(0).normal(size=(N, k))
    tdot = ad.theta_dot(th, np.zeros((N, 5)), ph, np.nan_to_num(des.WB), des.gamma,
                        theta_max=np.nan_to_num(des.theta_max, nan=1.0), sigma=0.1, e_sigma=0.1)
    assert not tdot.any() and not ad.augmentation(th, ph).any()


@pytest.mark.parametrize("mode, rate", [("mrac", 5000.0), ("observer", 200.0)])
def test_mimo_error_goes_to_zero_and_V_decreases(f16_lateral, mode, rate):
    """F-16 lateral node, Lambda = I, f = Theta*^T Phi: the continuous law under solve_ivp.

    V = e^T W e + tr(Delta^T Gamma^-1 Delta) never increases, V(0) - V(T) equals the integral of
    e^T Q_W e (30.69), (30.108), and e decays (Barbalat, 30.71). Rates: ||P B|| ~ 0.04 against
    ||P_nu^-1 B|| ~ 1.4 here, hence 25x the mrac rate for a comparable effective rate."""
    d = f16_lateral
    i = d.node
    des = design_of(d, mode=mode, nu=0.5, regressor=["state", "bias", "abs(beta)*p"], gamma=rate)
    reg = des.regressor
    n, k = 5, reg.size
    theta_d = np.zeros((k, 2))
    theta_d[5] = [1.0, -0.5]  # bias, deg
    theta_d[6] = [40.0, 10.0]  # |beta| p, deg s / rad^2
    theta_d[2:5] = [[5.0, -2.0], [1.0, 0.5], [-1.0, 2.0]]  # plant-state moments, deg per rad (/s)
    xdot, xmdot = _plant_and_model(des, i, np.ones(2), theta_d, reg, mode)
    W = des.P[i] if mode == "mrac" else np.linalg.inv(des.P_nu[i])
    QW = -(des.A_m[i].T @ W + W @ des.A_m[i])
    WB, uff = des.WB[[i]], np.zeros(2)

    def ycmd(t):
        p = 0.2 * np.sin(0.9 * t) + 0.15 * np.sin(2.3 * t) + 0.1 * np.sin(4.1 * t)
        return np.array([p, 0.02 * np.sin(0.5 * t) + 0.015 * np.sin(1.7 * t)])

    def rhs(t, s):
        x, xm, th = s[:n], s[n : 2 * n], s[2 * n :].reshape(k, 2)
        tdot = ad.theta_dot(th[None], (x - xm)[None], ad.phi(reg, x)[None], WB, des.gamma)[0]
        return np.concatenate([xdot(x, th, ycmd(t), uff), xmdot(xm, x, ycmd(t), uff), tdot.ravel()])

    t = np.linspace(0, 60, 2401)
    sol = solve_ivp(rhs, (0, 60), np.zeros(2 * n + 2 * k), t_eval=t, rtol=1e-9, atol=1e-12, method="DOP853")
    assert sol.success
    x, xm, th = sol.y[:n].T, sol.y[n : 2 * n].T, sol.y[2 * n :].T.reshape(-1, k, 2)
    e = x - xm
    dth = th - theta_d
    V = np.einsum("ti,ij,tj->t", e, W, e) + np.einsum("tkm,k,tkm->t", dth, 1.0 / des.gamma, dth)
    assert (np.diff(V) <= 1e-9 * V[0]).all()
    dissipated = np.trapezoid(np.einsum("ti,ij,tj->t", e, QW, e), t)
    assert abs((V[0] - V[-1]) - dissipated) <= 0.01 * dissipated
    enorm = np.linalg.norm(e, axis=1)
    window = [enorm[(t >= a) & (t < a + 10)].max() for a in (10, 50)]
    assert window[1] <= 0.12 * enorm.max() and window[1] <= 0.7 * window[0]


def _doublet(t):
    return np.array([0.3 if (t % 10) < 1 else (-0.3 if (t % 10) < 2 else 0.0), 0.0])


def _closed_loop(d, i, des, lam, theta_d, adaptive, dt=0.01, T=10.0, zoh_plant=False, coeff=None):
    """The baseline model-following LQR PI (prefilter A_ref.., u_ff = -K_Pxref x_ref) on the linear
    servo system (30.81) with effectiveness lam and f = theta_d^T Phi, 100 Hz, surfaces held over
    a sample; the plant by RK4 (or its exact ZOH, scipy, when f = 0). Returns p_stab, u, max |Theta|."""
    reg = des.regressor
    A, B, Bc, K = des.A[i], des.B[i], des.B_c[i], des.K_servo[i]
    n, m = B.shape
    Bl = B @ np.diag(lam)
    Adr, Bdr = scipy.signal.cont2discrete((d.A_ref[i], d.B_ref[i], d.C_ref[i], d.D_ref[i]), dt)[:2]
    Adp, Bdp = scipy.signal.cont2discrete((A, np.hstack([Bl, Bc]), np.eye(n), 0), dt)[:2]
    ref = ad.discrete_reference(des, dt)
    x, xr, xm, th = np.zeros(n), np.zeros(2), np.zeros(n), np.zeros((1, reg.size, m))
    steps = round(T / dt)
    ps, us, thmax = np.zeros(steps), np.zeros((steps, m)), 0.0
    for k in range(steps):
        r = _doublet(k * dt)
        y_ref = d.C_ref[i] @ xr + d.D_ref[i] @ r
        u_ff = -d.K_Pxref[i] @ xr
        ph = ad.phi(reg, x, u_ff)
        u = -K @ x + u_ff - ad.augmentation(th, ph[None])[0]
        ps[k], us[k] = d.C_p[i][0] @ x[2:] + d.D_p[i][0] @ u, u
        if adaptive:
            th_next = ad.theta_step(th, (x - xm)[None], ph[None], des.WB[[i]], des.gamma, dt,
                                    theta_max=des.theta_max[[i]], **(coeff or {}))
            xm = ad.reference_step(ref.take([i]), xm[None], x[None], u[None], y_ref[None], u_ff[None])[0]
            th = th_next
            thmax = max(thmax, float(np.abs(th).max()))
        if zoh_plant:
            x = Adp @ x + Bdp @ np.concatenate([u, y_ref])
        else:
            def f(xx, u=u, u_ff=u_ff, y_ref=y_ref):
                return A @ xx + Bl @ (u + theta_d.T @ ad.phi(reg, xx, u_ff)) + Bc @ y_ref
            x = _rk4(lambda tt, v: f(v), x, 0.0, dt)
        xr = Adr @ xr + Bdr @ r
    return ps, us, thmax


@pytest.mark.parametrize("mode", ["mrac", "observer"])
def test_nominal_aircraft_discrete_adaptive_is_the_baseline(f16_loops, mode):
    """Lambda = I, f = 0: with the discrete reference model Theta stays at round-off and the
    adaptive loop's samples equal the baseline's (plant by scipy's exact ZOH), in both modes."""
    d = f16_loops["lateral"]
    i = d.node
    terms = ["state", "bias", "abs(beta)*p", "feedforward"]
    des = design_of(d, mode=mode, nu=0.1, gamma=1000.0, regressor=terms, lambda_min=0.25)
    zero = np.zeros((des.regressor.size, 2))
    base, ub, _ = _closed_loop(d, i, des, np.ones(2), zero, False, zoh_plant=True)
    adap, ua, thmax = _closed_loop(d, i, des, np.ones(2), zero, True, zoh_plant=True)
    assert thmax <= 1e-12
    np.testing.assert_allclose(adap, base, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-10)
    assert np.abs(base).max() > 0.1


@pytest.mark.parametrize("mode, nu", [("mrac", 0.1), ("observer", 0.1), ("observer", 0.001)])
def test_discrete_reference_tends_to_the_continuous_model(f16_lateral, mode, nu):
    """(x_m[k+1] - x_m[k]) / dt -> dx_m/dt of (30.84)/(30.91) as dt -> 0 (first order), for the
    plant moving along its nominal trajectory; for the observer Phi_L is a contraction even at
    nu = 0.001."""
    d = f16_lateral
    i = d.node
    des = design_of(d, mode=mode, nu=nu)
    rng = np.random.default_rng(8)
    x, xm, y, uff = rng.normal(size=5), rng.normal(size=5), rng.normal(size=2), rng.normal(size=2)
    u = -des.K_servo[i] @ x + uff + rng.normal(size=2)
    cont = ad.reference_derivative(xm[None], x[None], y[None], des.A_cl[[i]], des.B_cl[[i]], L=des.L[[i]],
                                   B=des.B[[i]], u_ff=uff[None])[0]
    errs = []
    for dt in (1e-4, 1e-5):
        ref = ad.discrete_reference(des, dt)
        nxt = ad.reference_step(ref.take([i]), xm[None], x[None], u[None], y[None], uff[None])[0]
        errs.append(np.linalg.norm((nxt - xm) / dt - cont) / np.linalg.norm(cont))
    assert errs[1] < 5e-3 and 0.08 < errs[1] / errs[0] < 0.12  # O(dt)
    if mode == "observer":  # (for mrac Phi_L = exp(A dt) keeps the integrators' unit eigenvalues)
        ref = ad.discrete_reference(des, 0.01)
        assert np.abs(np.linalg.eigvals(ref.Phi_L[i])).max() < 1.0


def test_degraded_lateral_loop_recovers_the_ideal_response(f16_loops):
    """Lambda = 0.3 I and a matched roll/yaw moment uncertainty (roll damping loss, |beta| p, yaw
    stiffness loss, in surface-equivalent deg), roll-rate doublets: the adaptive p_stab error
    against the ideal closed loop (Lambda = I, f = 0, baseline) falls well below the baseline's
    -- with the feed-forward regressor; without it the prefilter's feed-forward, scaled by
    Lambda, is not matched and MRAC recovers little. (bench/adaptive_lateral_preview.py sweeps
    Gamma.)"""
    d = f16_loops["lateral"]
    i = d.node
    lam = np.array([0.3, 0.3])
    ratios = {}
    for mode, gamma, terms in (("mrac", 2000.0, "ff"), ("observer", 1000.0, "ff"), ("mrac", 2000.0, "no ff")):
        regs = ["state", "bias", "abs(beta)*p"] + (["feedforward"] if terms == "ff" else [])
        des = design_of(d, mode=mode, nu=0.1, gamma=gamma, regressor=regs, lambda_min=0.25, uncertainty_bound=30.0)
        idx = des.regressor.slices()
        theta_d = np.zeros((des.regressor.size, 2))
        theta_d[idx["state"][3], 0] = 2.5  # deg aileron per rad/s of p
        theta_d[idx["abs(beta)*p"][0], 0] = 20.0
        theta_d[idx["state"][2], 1] = 20.0  # deg rudder per rad of beta
        ideal, _, _ = _closed_loop(d, i, des, np.ones(2), np.zeros_like(theta_d), False)
        base, _, _ = _closed_loop(d, i, des, lam, theta_d, False)
        adap, _, _ = _closed_loop(d, i, des, lam, theta_d, True)
        ratios[mode, terms] = np.sqrt(np.mean((adap - ideal) ** 2) / np.mean((base - ideal) ** 2))
    assert ratios["mrac", "ff"] <= 0.45 and ratios["observer", "ff"] <= 0.3, ratios
    assert ratios["mrac", "no ff"] >= 0.7, ratios


# --------------------------------------------------------------------------------------------
# Scalar examples of the chapter
# --------------------------------------------------------------------------------------------


def _square(t):
    return np.where((t % 10.0) < 5.0, 1.0, -1.0)


def _rk4(f, s, t, dt):
    k1 = f(t, s)
    k2 = f(t + dt / 2, s + dt / 2 * k1)
    k3 = f(t + dt / 2, s + dt / 2 * k2)
    k4 = f(t + dt, s + dt * k3)
    return s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_scalar_example_30_42_observer_feedback():
    """(30.42), (30.74): a = 1, b = 3, a_ref = -4, b_ref = 4, gamma = 10, +-1 square wave of
    period 10 s. Batched over k_e = 0, 10, 40 with the library's law and reference model
    (Theta = -(k_x, k_r), Phi = (x, r), W B = 1 so the law is exactly 30.42's). Oracles: the
    chapter's peak errors 0.55, 0.34, 0.15 (to +-0.005) and a hand-written 30.42 under solve_ivp."""
    a, b, ar, br, g = 1.0, 3.0, -4.0, 4.0, 10.0
    ke = np.array([0.0, 10.0, 40.0])
    N = len(ke)
    WB = np.ones((N, 1, 1))
    gam = np.array([g, g])

    def rhs(t, s, r):
        x, xm, th = s[:, 0], s[:, 1], s[:, 2:].reshape(N, 2, 1)
        ph = np.stack([x, np.full(N, r)], axis=1)
        u = -ad.augmentation(th, ph)[:, 0]
        xmd = ad.reference_derivative(xm[:, None], x[:, None], np.full((N, 1), r), np.full((N, 1, 1), ar),
                                      np.full((N, 1, 1), br), L=ke[:, None, None])[:, 0]
        tdot = ad.theta_dot(th, (x - xm)[:, None], ph, WB, gam)
        return np.concatenate([(a * x + b * u)[:, None], xmd[:, None], tdot.reshape(N, 2)], axis=1)

    dt, T = 0.0025, 10.0
    s = np.zeros((N, 4))
    peak_e, peak_u, peak_ideal = np.zeros(N), np.zeros(N), np.zeros(N)
    xi = 0.0  # the open-loop ideal model x_ref ideal (30.84), for the error to the ideal model
    for k in range(round(T / dt)):
        t = k * dt
        r = float(_square(t + dt / 2))  # steps are aligned with the switches
        peak_u = np.maximum(peak_u, np.abs(s[:, 2] * s[:, 0] + s[:, 3] * r))  # u = -Theta^T Phi at t+
        s = _rk4(lambda tt, ss, r=r: rhs(tt, ss, r), s, t, dt)
        xi = _rk4(lambda tt, v, r=r: ar * v + br * r, xi, t, dt)
        peak_e = np.maximum(peak_e, np.abs(s[:, 0] - s[:, 1]))
        peak_ideal = np.maximum(peak_ideal, np.abs(s[:, 0] - xi))
    np.testing.assert_allclose(peak_e, [0.55, 0.34, 0.15], atol=0.005)

    # independent: 30.42 with (30.74) as written in the chapter, k_x' = -g x e, k_r' = -g r e
    for j, kej in enumerate(ke):
        def f(t, z, kej=kej):
            x, xr, kx, kr, xid = z
            r = 1.0 if (t % 10.0) < 5.0 else -1.0
            e = x - xr
            return [a * x + b * (kx * x + kr * r), ar * xr + br * r + kej * e, -g * x * e, -g * r * e, ar * xid + br * r]
        tt = np.linspace(0, T, 4001)
        sol = solve_ivp(f, (0, T), np.zeros(5), t_eval=tt, max_step=0.005, rtol=1e-9, atol=1e-12)
        x, xr, kx, kr, xid = sol.y
        assert abs(np.abs(x - xr).max() - peak_e[j]) <= 2e-3
        assert abs(np.abs(x - xid).max() - peak_ideal[j]) <= 2e-3
        u = (kx * x + kr * _square(tt))[:-1]  # [0, T): at T the square wave has switched
        assert abs(np.abs(u).max() - peak_u[j]) <= 5e-3
    # the error to the observer-like model falls with k_e; to the *ideal* model it grows, and the
    # early control activity falls (x_ref is pulled toward x)
    assert peak_e[0] > peak_e[1] > peak_e[2]
    assert peak_ideal[0] < peak_ideal[1] < peak_ideal[2]
    assert peak_u[0] > peak_u[1] > peak_u[2]


def test_parameter_drift_and_robustness_modifications():
    """a_ref = -1, b = 1, gamma = 10, theta* = 0, xi = 0.2 sin 0.7t + 0.2 sin 3.1t, 2,000 s.
    Five laws batched as five points of the library's discrete law (forward Euler at 10 Hz, the
    plant by RK4 in between with Theta held): plain, sigma-mod, e-mod, dead-zone (e_0 from the
    noise bound 0.4 via dead_zone_radius), projection (theta_max = 2, without the clip, so the
    operator alone keeps the bound)."""
    ar, b, g, dt, T = -1.0, 1.0, 10.0, 0.1, 2000.0
    p = 0.5  # (30.63) with q = 1: 2 a_ref p = -1
    N = 5
    WB = np.full((N, 1, 1), p * b)
    e0 = np.zeros(N)
    e0[3] = ad.dead_zone_radius(np.array([[[p]]]), np.array([[[ar]]]), 0.4, 0.5)[0]
    assert np.isclose(e0[3], 0.8)  # r_0 = 2 * 0.5 * 0.4 / 1, delta = 0.5
    sigma = np.array([0.0, 0.1, 0.0, 0.0, 0.0])
    e_sigma = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    tmax = np.array([[np.inf], [np.inf], [np.inf], [np.inf], [2.0]])
    th = np.zeros((N, 1, 1))
    x = np.zeros(N)

    def xi(t):
        return 0.2 * np.sin(0.7 * t) + 0.2 * np.sin(3.1 * t)

    hist = []
    steps = int(T / dt)
    for k in range(steps):
        t = k * dt
        th = ad.theta_step(th, x[:, None], x[:, None], WB, np.array([g]), dt, theta_max=tmax, clip=False,
                           eps=0.1, e0=e0, delta=0.5, sigma=sigma, e_sigma=e_sigma)
        a_cl = ar - b * th[:, 0, 0]
        x = _rk4(lambda tt, v, a_cl=a_cl: a_cl * v + xi(tt), x, t, dt)
        if k % 100 == 99:
            hist.append(th[:, 0, 0].copy())
    hist = np.array(hist)  # every 10 s
    plain, sig, emod, dz, proj = hist.T
    assert plain[-1] > 9.0 and (np.diff(plain) >= 0).all()  # drifts (~ t^(1/3), no limit)
    assert plain[-1] - plain[len(plain) // 2] > 1.5
    for bounded in (sig, emod):
        assert bounded.max() < 1.0 and abs(bounded[-1] - bounded[len(bounded) // 2]) < 0.05
    assert not dz.any()  # frozen: |e| stays below delta e_0
    assert np.abs(proj).max() <= 2.0 * (1 + 1e-4) and proj.max() > 2.0 / np.sqrt(1.1)


# --------------------------------------------------------------------------------------------
# Projection operator (Table 30.3), dead-zone, modifications, discrete step
# --------------------------------------------------------------------------------------------

vec = st.lists(st.floats(-3, 3, allow_nan=False), min_size=3, max_size=3).map(np.array)


@settings(max_examples=200, deadline=None)
@given(theta=vec, y=vec, star=vec, gam=st.lists(st.floats(0.1, 10), min_size=3, max_size=3).map(np.array),
       tmax=st.floats(0.5, 5), eps=st.floats(0.01, 1.0))
def test_projection_properties(theta, y, star, gam, tmax, eps):
    # theta in Omega_1, theta* in Omega_0
    if np.linalg.norm(theta) > tmax:
        theta = theta / np.linalg.norm(theta) * tmax * 0.999999
    if np.linalg.norm(star) > tmax / np.sqrt(1 + eps):
        star = star / np.linalg.norm(star) * tmax / np.sqrt(1 + eps)
    pr = ad.projection(theta[None, :, None], y[None, :, None], np.array([[tmax]]), eps, gam)[0, :, 0]
    f = ((1 + eps) * theta @ theta - tmax**2) / (eps * tmax**2)
    grad = 2 * (1 + eps) * theta / (eps * tmax**2)
    if f <= 0 or (gam * y) @ grad <= 0:
        np.testing.assert_array_equal(pr, gam * y)  # identity inside / when moving inward
    else:
        want = gam * y - gam * grad * (grad @ (gam * y)) * f / (grad @ (gam * grad))
        np.testing.assert_allclose(pr, want, rtol=1e-12, atol=1e-12)
        assert grad @ pr <= (1 - f) * grad @ (gam * y) + 1e-9  # outward part scaled by (1 - f)
    # the convex inequality (theta - theta*)^T (Gamma^-1 Proj(theta, Gamma y) - y) <= 0
    assert (theta - star) @ (pr / gam - y) <= 1e-9 * (1 + np.abs(y).max())


def test_projection_on_boundary_removes_outward_component():
    theta = np.array([3.0, 4.0])  # ||theta|| = 5 = theta_max: f = 1
    y = np.array([1.0, 2.0])
    pr = ad.projection(theta[None, :, None], y[None, :, None], np.array([[5.0]]), 0.2)[0, :, 0]
    np.testing.assert_allclose(pr @ theta, 0.0, atol=1e-14)
    np.testing.assert_allclose(pr, y - theta * (y @ theta) / 25.0)
    inward = -y
    pr = ad.projection(theta[None, :, None], inward[None, :, None], np.array([[5.0]]), 0.2)[0, :, 0]
    np.testing.assert_array_equal(pr, inward)
    # columns are projected independently, each with its own bound; inf disables
    th = np.array([[[3.0, 30.0], [4.0, 40.0]]])
    yy = np.array([[[1.0, 1.0], [2.0, 2.0]]])
    pr = ad.projection(th, yy, np.array([[5.0, np.inf]]), 0.2)
    np.testing.assert_allclose(pr[0, :, 0] @ th[0, :, 0], 0.0, atol=1e-14)
    np.testing.assert_array_equal(pr[0, :, 1], yy[0, :, 1])


def test_continuous_projection_keeps_theta_in_omega_1():
    """Table 30.3: theta(0) in Omega_0 => theta(t) in Omega_1, under an adversarial outward y."""
    tmax, eps = 2.0, 0.1
    gam = np.array([0.5, 3.0, 1.0])

    def rhs(t, th):
        y = np.array([np.sin(t), 2 + np.cos(3 * t), 1.0]) * 5
        return ad.projection(th[None, :, None], y[None, :, None], np.array([[tmax]]), eps, gam)[0, :, 0]

    sol = solve_ivp(rhs, (0, 20), np.zeros(3), rtol=1e-8, atol=1e-10)
    norms = np.linalg.norm(sol.y, axis=0)
    assert norms.max() <= tmax * (1 + 1e-4) and norms.max() > tmax / np.sqrt(1 + eps)


def test_dead_zone_30_72():
    mu = ad.dead_zone(np.array([0.0, 0.3, 0.4, 0.6, 0.8, 2.0]), 0.8, 0.5)
    np.testing.assert_allclose(mu, [0.0, 0.0, 0.0, 0.5, 1.0, 1.0])
    np.testing.assert_array_equal(ad.dead_zone(np.array([0.0, 1e-9]), 0.0, 0.5), [1.0, 1.0])


def test_modifications_and_discrete_step_by_hand():
    rng = np.random.default_rng(4)
    N, k, m, n = 3, 4, 2, 5
    th, e, ph, WB = rng.normal(size=(N, k, m)), rng.normal(size=(N, n)), rng.normal(size=(N, k)), rng.normal(size=(N, n, m))
    gam = np.array([1.0, 2.0, 3.0, 4.0])
    sig, esig = np.array([0.0, 0.3, 0.0]), np.array([0.0, 0.0, 0.7])
    got = ad.theta_dot(th, e, ph, WB, gam, sigma=sig, e_sigma=esig)
    for i in range(N):
        ewb = e[i] @ WB[i]
        want = np.diag(gam) @ (np.outer(ph[i], ewb) - sig[i] * th[i] - esig[i] * np.linalg.norm(ewb) * th[i])
        np.testing.assert_allclose(got[i], want, rtol=1e-13)
    step = ad.theta_step(th, e, ph, WB, gam, 0.01, sigma=sig, e_sigma=esig)
    np.testing.assert_allclose(step, th + 0.01 * got, rtol=1e-14)
    tmax = np.full((N, m), 1.0)
    big = ad.theta_step(th * 10, e, ph, WB, gam, 0.5, theta_max=tmax)
    assert (np.linalg.norm(big, axis=1) <= 1.0 + 1e-12).all()
    spec = spec_for(modification="e", sigma=0.2, deadzone_delta=0.3, projection_epsilon=0.05)
    assert ad.law_coefficients(spec) == {"sigma": 0.0, "e_sigma": 0.2, "delta": 0.3, "eps": 0.05}


def test_reference_zoh_matches_scipy_cont2discrete(f16_lateral):
    d = f16_lateral
    des = design_of(d, mode="observer", nu=0.001)
    i = d.node
    B_in = np.concatenate([des.L_nu, des.B_cl, des.B], axis=-1)
    Ad, Bd = ad.reference_zoh(des.A_m[[i, i]], B_in[[i, i]], 0.01)
    ref = ad.discrete_reference(des, 0.01)
    Adp, Bdp = scipy.signal.cont2discrete((des.A[i], np.hstack([des.B[i], des.B_c[i]]), np.eye(5), 0), 0.01)[:2]
    np.testing.assert_allclose(ref.Ad[i], Adp, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(np.hstack([ref.Bd[i], ref.Bcd[i]]), Bdp, rtol=1e-10, atol=1e-13)
    assert np.isnan(ref.Ad[~d.ok]).all()
    ref = scipy.signal.cont2discrete((des.A_m[i], B_in[i], np.eye(5), 0), 0.01, method="zoh")
    np.testing.assert_allclose(Ad[1], ref[0], rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(Bd[1], ref[1], rtol=1e-10, atol=1e-12)
    assert np.abs(np.linalg.eigvals(Ad[0])).max() < 1  # where Euler (|1 + dt lambda| ~ 9) is not


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


def test_parse_adaptive_defaults_and_full_table():
    spec = spec_for()
    assert spec.mode == "mrac" and spec.nu == 0.1 and spec.modification == "none"
    np.testing.assert_array_equal(spec.lyapunov_q, np.eye(5))
    np.testing.assert_array_equal(spec.q0, np.eye(5))
    assert spec.regressor.names[-1] == "1" and spec.uncertainty_bound == (0.0, 0.0)
    spec = spec_for(
        mode="observer", nu=0.01, lyapunov_q=[1, 2, 3, 4, 5], q0=[0.0] * 5,
        regressor=["state", "bias", "abs(beta)*p"], gamma={"state": 2.0, "bias": 0.5, "nonlinear": 7.0},
        lambda_min=0.5, uncertainty_bound=[1.0, 2.0], projection_epsilon=0.2, noise_bound=0.01,
        deadzone_delta=0.25, modification="sigma", sigma=0.05,
    )
    np.testing.assert_array_equal(spec.gamma_vector, [2.0] * 5 + [0.5, 7.0])
    assert spec.uncertainty_bound == (1.0, 2.0) and spec.deadzone_delta == 0.25
    with pytest.raises(ValueError):
        spec.lyapunov_q[0, 0] = 3.0  # read-only


W = "design[1].adaptive"


@pytest.mark.parametrize(
    "table, field, expect",
    [
        ({"nu": 0.0}, f"{W}.nu", "> 0"),
        ({"nu": -1.0}, f"{W}.nu", "> 0"),
        ({"gamma": 0.0}, f"{W}.gamma", "> 0"),
        ({"gamma": {"state": 1.0, "bias": -2.0}}, f"{W}.gamma.bias", "> 0"),
        ({"gamma": {"state": 1.0}}, f"{W}.gamma.bias", "missing"),
        ({"gamma": {"state": 1.0, "bias": 1.0, "nonlinear": 1.0}}, f"{W}.gamma.nonlinear", "unknown key"),
        ({"lambda_min": 0.0}, f"{W}.lambda_min", "> 0"),
        ({"lambda_min": 1.5}, f"{W}.lambda_min", "(0, 1]"),
        ({"lambda_min": 1.0}, f"{W}.lambda_min", "nothing to adapt"),
        ({"regressor": ["state", "abs(phi)*p"]}, f"{W}.regressor[1]", "not a loop state"),
        ({"regressor": ["bias", "bias"]}, f"{W}.regressor[1]", "twice"),
        ({"regressor": []}, f"{W}.regressor", "non-empty"),
        ({"mode": "l1"}, f"{W}.mode", "['mrac', 'observer']"),
        ({"modification": "sigma"}, f"{W}.sigma", "> 0"),
        ({"modification": "leak"}, f"{W}.modification", "['none', 'sigma', 'e']"),
        ({"lyapunov_q": [1.0, 1.0, 0.0, 1.0, 1.0]}, f"{W}.lyapunov_q", "positive definite"),
        ({"lyapunov_q": [1.0, 1.0]}, f"{W}.lyapunov_q", "expected 5"),
        ({"q0": [1.0, -1.0, 1.0, 1.0, 1.0]}, f"{W}.q0[1]", ">= 0"),
        ({"uncertainty_bound": [1.0]}, f"{W}.uncertainty_bound", "expected 2"),
        ({"uncertainty_bound": -1.0}, f"{W}.uncertainty_bound", ">= 0"),
        ({"projection_epsilon": 0.0}, f"{W}.projection_epsilon", "> 0"),
        ({"deadzone_delta": 1.0}, f"{W}.deadzone_delta", "(0, 1)"),
        ({"deadzone_e0": 0.1, "noise_bound": 0.1}, f"{W}.deadzone_e0", "one of the two"),
        ({"noise_bound": "big"}, f"{W}.noise_bound", "finite number"),
        ({"rate": 1.0}, f"{W}.rate", "unknown key"),
    ],
)
def test_bad_specs_name_the_field(table, field, expect):
    table = {"gamma": 1.0, "lambda_min": 0.3, **table}
    with pytest.raises(ConfigError) as err:
        ad.parse_adaptive(table, W, LATERAL)
    msg = str(err.value)
    assert msg.startswith(field + ":") and expect in msg and "\n" not in msg


def test_missing_required_keys():
    for key in ("gamma", "lambda_min"):
        table = {"gamma": 1.0, "lambda_min": 0.3}
        del table[key]
        with pytest.raises(ConfigError, match="^" + re.escape(f"{W}.{key}: missing")):
            ad.parse_adaptive(table, W, LATERAL)
    with pytest.raises(ConfigError, match="^" + re.escape(f"{W}: got")):
        ad.parse_adaptive([1, 2], W, LATERAL)


def test_closed_loop_poles_given_by_the_caller(f16_lateral):
    """cl_poles (the baseline design's eigenvalues of A_cl): a_cl_max_real is their largest real
    part (oracle: LAPACK on the stored A_cl, independently of the adaptive code), rows with NaN
    are computed, and a pole the caller says is unstable makes the point undesigned."""
    d = f16_lateral
    ok = d.ok
    lam = np.full((len(ok), d.A_cl.shape[-1]), np.nan, complex)
    lam[ok] = np.linalg.eigvals(d.A_cl[ok])
    lam[np.flatnonzero(ok)[::2]] = np.nan  # half of them left to the adaptive design
    spec = spec_for()
    des = ad.adaptive_design(d.A_p, d.B_p, d.C_p, d.D_p, d.K_servo, spec, cl_poles=lam)
    assert (des.designed == ok).all()
    np.testing.assert_allclose(des.a_cl_max_real[ok], np.linalg.eigvals(d.A_cl[ok]).real.max(axis=1), rtol=1e-12)
    bad = lam.copy()
    i = np.flatnonzero(ok)[1]
    bad[i, 0] = 0.5  # an unstable pole
    des = ad.adaptive_design(d.A_p, d.B_p, d.C_p, d.D_p, d.K_servo, spec, cl_poles=bad)
    assert des.designed[i] == 0 and "not Hurwitz" in des.reason[i]
    assert (des.designed[ok] == 1).sum() == ok.sum() - 1
