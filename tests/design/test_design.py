"""Tests of schedgen.design.lqr_pi: model-following LQR PI (chapter 30.11–30.41, 30.81–30.86).

Oracles are independent of the module: the tests assemble the extended system (30.14)–(30.21)
and the closed loops themselves and call scipy directly. Tolerances are stated where used.
"""

from __future__ import annotations

import copy
import re
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schedgen.design import (
    CONTROL_LAW,
    DesignLoop,
    DesignResult,
    ReferenceModelSpec,
    cut_plant,
    design_points,
    parse_design,
    reference_model,
)
from schedgen.errors import ConfigError

# --------------------------------------------------------------------------------------------
# An F-16-like lateral-directional model (Stevens & Lewis style numbers, 502 ft/s, alpha ~ 2.1 deg),
# states (beta, phi, p, r) in rad, rad/s (body axes), inputs (aileron, rudder) in deg.
# --------------------------------------------------------------------------------------------
ALPHA = 0.0368
A_FULL = np.array(
    [
        [-0.3220, 0.0640, 0.0364, -0.9917],
        [0.0, 0.0, 1.0, 0.0037],
        [-30.6492, 0.0, -3.6784, 0.6646],
        [8.5396, 0.0, -0.0254, -0.4764],
    ]
)
B_FULL = np.array([[0.0003, 0.0008], [0.0, 0.0], [-0.7333, 0.1315], [-0.0319, -0.0620]])
# outputs: stability-axis roll rate, a duplicate of it (for the rank test) and a lateral
# acceleration-like output with direct feedthrough (D != 0)
C_FULL = np.array(
    [
        [0.0, 0.0, np.cos(ALPHA), np.sin(ALPHA)],
        [0.0, 0.0, 2.0 * np.cos(ALPHA), 2.0 * np.sin(ALPHA)],
        [-5.0, 0.0, 0.1, 0.3],
    ]
)
D_FULL = np.array([[0.0, 0.0], [0.0, 0.0], [0.02, 0.3]])
MODEL = SimpleNamespace(
    states=["beta", "phi", "p", "r"], inputs=["aileron", "rudder"], outputs=["p_stab", "p_stab2", "ny"]
)

LATERAL = {
    "name": "lateral",
    "states": ["beta", "p", "r"],
    "inputs": ["aileron", "rudder"],
    "outputs": ["p_stab", "beta"],
    "reference_model": {"type": "first_order", "time_constants": [0.5, 1.0]},
    "weights": {"integral": [10.0, 10.0], "state": [0.0, 0.0, 0.0], "reference": [0.0, 0.0], "input": [1.0, 1.0]},
}

REFERENCES = {
    "first_order": {"type": "first_order", "time_constants": [0.5, 1.0]},
    "second_order": {"type": "second_order", "natural_frequency": [3.0, 2.0], "damping": [0.7, 0.9]},
    "none": {"type": "none"},
    "lqr_servo": {"type": "lqr_servo"},
}


def loop_from(**changes) -> DesignLoop:
    raw = copy.deepcopy(LATERAL)
    for key, value in changes.items():
        if key in ("integral", "state", "reference", "input"):
            raw["weights"][key] = value
        else:
            raw[key] = value
    if "reference_model" in changes and "reference" not in changes:
        raw["weights"].pop("reference")
    (loop,) = parse_design([raw], MODEL)
    return loop


def lateral_plant(loop: DesignLoop):
    return cut_plant(A_FULL[None], B_FULL[None], C_FULL[None], D_FULL[None], MODEL, loop)


def build_extended(A_p, B_p, C_p, D_p, A_r, B_r, C_r, D_r):
    """The test's own assembly of (30.19): x~ = (e_yI, x_p, x_ref)."""
    p, n_p, n_r, m = C_p.shape[0], A_p.shape[0], A_r.shape[0], B_p.shape[1]
    At = np.block(
        [
            [np.zeros((p, p)), C_p, -C_r],
            [np.zeros((n_p, p)), A_p, np.zeros((n_p, n_r))],
            [np.zeros((n_r, p)), np.zeros((n_r, n_p)), A_r],
        ]
    )
    Bt = np.vstack([D_p, B_p, np.zeros((n_r, m))])
    Br = np.vstack([-D_r, np.zeros((n_p, p)), B_r])
    return At, Bt, Br


def match_poles(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between two pole sets after optimal pairing."""
    cost = np.abs(a[:, None] - b[None, :])
    i, j = scipy.optimize.linear_sum_assignment(cost)
    return float(cost[i, j].max())


def point(res: DesignResult, name: str, i: int = 0) -> np.ndarray:
    return getattr(res, name)[i]


# --------------------------------------------------------------------------------------------
# Plant cut and the chapter's lateral example (30.29)–(30.41)
# --------------------------------------------------------------------------------------------


def test_cut_plant_selects_rows_and_state_outputs():
    loop = loop_from()
    A_p, B_p, C_p, D_p = lateral_plant(loop)
    idx = [0, 2, 3]
    np.testing.assert_array_equal(A_p[0], A_FULL[np.ix_(idx, idx)])
    np.testing.assert_array_equal(B_p[0], B_FULL[idx])
    np.testing.assert_array_equal(C_p[0], [[0.0, np.cos(ALPHA), np.sin(ALPHA)], [1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(D_p[0], np.zeros((2, 2)))
    # batched over arbitrary leading dims
    A4 = np.broadcast_to(A_FULL, (2, 3, 4, 4))
    out = cut_plant(A4, np.broadcast_to(B_FULL, (2, 3, 4, 2)), np.broadcast_to(C_FULL, (2, 3, 3, 4)),
                    np.broadcast_to(D_FULL, (2, 3, 3, 2)), MODEL, loop)
    assert [o.shape for o in out] == [(2, 3, 3, 3), (2, 3, 3, 2), (2, 3, 2, 3), (2, 3, 2, 2)]


def test_lateral_gains_match_independent_care():
    """K = R^-1 B~^T P (30.37) with P from scipy's CARE on the test's own extended system.

    Nonzero state and reference weights and a full R exercise every block. Tolerance 1e-8
    relative: both sides are backward-stable solutions of a well-conditioned 7-state CARE
    (condition ~1e3 here), so agreement is expected to ~1e-12.
    """
    R = np.array([[1.0, 0.2], [0.2, 2.0]])
    loop = loop_from(state=[1.0, 0.1, 0.5], reference=[0.3, 0.7], input=R.tolist())
    A_p, B_p, C_p, D_p = (a[0] for a in lateral_plant(loop))
    res = design_points(*lateral_plant(loop), loop)
    assert res.designed.tolist() == [1] and res.reason == [""]

    tau = np.array([0.5, 1.0])
    A_r, B_r, C_r, D_r = -np.diag(1 / tau), np.diag(1 / tau), np.eye(2), np.zeros((2, 2))  # (30.30)
    At, Bt, _ = build_extended(A_p, B_p, C_p, D_p, A_r, B_r, C_r, D_r)
    Q = np.diag([10.0, 10.0, 1.0, 0.1, 0.5, 0.3, 0.7])
    P = scipy.linalg.solve_continuous_are(At, Bt, Q, R)
    K = np.linalg.solve(R, Bt.T @ P)
    K_got = np.hstack([point(res, "K_I"), point(res, "K_Px"), point(res, "K_Pxref")])
    np.testing.assert_allclose(K_got, K, rtol=0, atol=1e-8 * np.abs(K).max())
    assert res.K_I.shape == (1, 2, 2) and res.K_Px.shape == (1, 2, 3) and res.K_Pxref.shape == (1, 2, 2)
    # the servomechanism gains are the (e_yI, x_p) part of K (block-triangular CARE)
    np.testing.assert_allclose(point(res, "K_servo"), K[:, :5], rtol=0, atol=1e-8 * np.abs(K).max())

    # residual: round-off level (well below the module's 1e-8 acceptance threshold)
    assert res.riccati_residual[0] < 1e-12
    # closed-loop poles = eig(A~ - B~ K), open left half plane; 1e-8 covers eigenvalue round-off
    poles = np.linalg.eigvals(At - Bt @ K)
    assert res.poles.shape == (1, 7) and np.iscomplexobj(res.poles)
    assert match_poles(res.poles[0], poles) < 1e-8
    assert poles.real.max() < 0
    # the reference model's eigenvalues appear unchanged (uncontrollable, stable modes)
    assert match_poles(res.poles[0][np.isin(np.round(res.poles[0], 8), [-2.0, -1.0])], np.array([-2.0, -1.0])) < 1e-8
    assert res.ref_states == ("p_stab_ref", "beta_ref")
    assert res.loop_states == ("beta", "p", "r") and res.loop_outputs == ("p_stab", "beta")


def test_reference_weight_does_not_change_gains():
    """Q_ref enters only P22 of the block-triangular CARE, never K (documented in the module)."""
    a = design_points(*lateral_plant(loop_from(reference=[0.0, 0.0])), loop_from(reference=[0.0, 0.0]))
    b = design_points(*lateral_plant(loop_from(reference=[50.0, 5.0])), loop_from(reference=[50.0, 5.0]))
    for name in ("K_I", "K_Px", "K_Pxref"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-10, atol=1e-12)


def test_control_law_constant_states_sign_convention():
    assert CONTROL_LAW.startswith("u = u_trim - K_I e_yI - K_Px (x_p - x_p_trim) - K_Pxref x_ref")
    assert "d/dt e_yI = y_p - y_ref" in CONTROL_LAW


# --------------------------------------------------------------------------------------------
# Step tracking and DC gain
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ref", sorted(REFERENCES))
@pytest.mark.parametrize("outputs", [["p_stab", "beta"], ["p_stab", "ny"]], ids=["D0", "Dny"])
def test_step_commands_tracked_with_zero_steady_state_error(ref, outputs):
    """Closed loop of plant + reference model + integrators, assembled here from the gains.

    u = -K_I e_yI - K_Px x_p - K_Pxref x_ref (increments about trim), d/dt e_yI = y_p - y_ref.
    Exact step response x(T) = A^-1 (e^{AT} - I) B_r r by expm, with T = 30 / |slowest pole| so
    the transient is below e^-30 ~ 1e-13; tolerance 1e-8 for round-off in the expm of a stiff
    matrix. Also the 'Dny' case has D_p != 0 (lateral acceleration output).
    """
    loop = loop_from(outputs=outputs, reference_model=REFERENCES[ref], state=[0.1, 0.1, 0.1])
    A_p, B_p, C_p, D_p = (a[0] for a in lateral_plant(loop))
    res = design_points(*lateral_plant(loop), loop)
    assert res.designed[0] == 1, res.reason
    A_r, B_r, C_r, D_r = (point(res, n) for n in ("A_ref", "B_ref", "C_ref", "D_ref"))
    At, Bt, Br = build_extended(A_p, B_p, C_p, D_p, A_r, B_r, C_r, D_r)
    K = np.hstack([point(res, "K_I"), point(res, "K_Px"), point(res, "K_Pxref")])
    Acl = At - Bt @ K
    slow = np.abs(np.linalg.eigvals(Acl).real).min()
    T = 30.0 / slow
    p, n_p = 2, 3
    for i in range(p):
        r = np.eye(p)[i]
        x = np.linalg.solve(Acl, (scipy.linalg.expm(Acl * T) - np.eye(len(Acl))) @ (Br @ r))
        u = -K @ x
        y_p = C_p @ x[p : p + n_p] + D_p @ u
        np.testing.assert_allclose(y_p, r, rtol=0, atol=1e-8)


@pytest.mark.parametrize("ref", sorted(REFERENCES))
def test_reference_models_have_unity_dc_gain(ref):
    """-C_ref A_ref^-1 B_ref + D_ref = I (30.13); lqr_servo also with D_p != 0."""
    for outputs in (["p_stab", "beta"], ["p_stab", "ny"]):
        loop = loop_from(outputs=outputs, reference_model=REFERENCES[ref])
        res = design_points(*lateral_plant(loop), loop)
        A_r, B_r, C_r, D_r = (point(res, n) for n in ("A_ref", "B_ref", "C_ref", "D_ref"))
        dc = D_r - (C_r @ np.linalg.solve(A_r, B_r) if A_r.size else 0.0)
        np.testing.assert_allclose(dc, np.eye(2), rtol=0, atol=1e-10)
        if A_r.size:
            assert np.linalg.eigvals(A_r).real.max() < 0  # Hurwitz
        assert len(res.ref_states) == A_r.shape[0]


def test_reference_model_formulas():
    A, B, C, D = reference_model(ReferenceModelSpec("first_order", time_constants=(0.5, 2.0)), 2)
    np.testing.assert_array_equal(A, np.diag([-2.0, -0.5]))
    np.testing.assert_array_equal(B, np.diag([2.0, 0.5]))
    np.testing.assert_array_equal(C, np.eye(2))
    np.testing.assert_array_equal(D, np.zeros((2, 2)))
    A, B, C, D = reference_model(ReferenceModelSpec("second_order", natural_frequency=(3.0,), damping=(0.5,)), 1)
    # y'' + 2 zeta w y' + w^2 y = w^2 r: characteristic polynomial s^2 + 3 s + 9
    np.testing.assert_allclose(np.poly(A), [1.0, 3.0, 9.0])
    A, B, C, D = reference_model(ReferenceModelSpec("none"), 2)
    assert A.shape == (0, 0) and B.shape == (0, 2) and C.shape == (2, 0)
    np.testing.assert_array_equal(D, np.eye(2))


# --------------------------------------------------------------------------------------------
# Return-difference identity at s = 0
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "states,outputs,state,R",
    [
        (["beta", "p", "r"], ["p_stab", "beta"], [0.0, 0.0, 0.0], [1.0, 1.0]),
        (["beta", "p", "r"], ["p_stab", "beta"], [3.0, 0.2, 1.0], [[1.0, 0.3], [0.3, 0.5]]),
        (["beta", "p", "r"], ["p_stab"], [0.0, 0.0, 0.0], [2.0, 0.5]),  # p < m
        (["beta", "p", "r"], ["p_stab", "ny"], [0.5, 0.0, 0.0], [1.0, 4.0]),  # D_p != 0
        (["beta", "phi", "p", "r"], ["phi", "beta"], [0.0, 0.0, 0.0, 0.0], [1.0, 1.0]),  # pole at 0
    ],
    ids=["QI_only", "Qx_fullR", "p<m", "D!=0", "pole_at_origin"],
)
@pytest.mark.parametrize("ref", ["none", "first_order", "lqr_servo"])
def test_integral_gain_identity(states, outputs, state, R, ref):
    """K_I^T R K_I = Q_I, for the servomechanism and the model-following K_I alike.

    Return-difference route (what was asked): Kalman's identity for the LQR on (A~_s, B~_s),
    Q = blkdiag(Q_I, Q_x), L(s) = K (sI - A~_s)^-1 B~_s, G_p(s) = C_p (sI - A_p)^-1 B_p + D_p:
    (I + L(-s))^T R (I + L(s)) = R + G_p(-s)^T Q_I G_p(s) / (-s^2) + (Q_x term, finite at 0), and
    L(s) = K_I G_p(s)/s + K_Px (sI - A_p)^-1 B_p. Multiplying by -s^2 and letting s -> 0 (finite
    when A_p has no pole at 0) gives G0^T (K_I^T R K_I - Q_I) G0 = 0, G0 = D_p - C_p A_p^-1 B_p,
    and the rank condition (30.83) makes G0 full row rank p <= m, hence the identity.

    The statement is in fact more general: the integrators feed nothing, so the first block
    column of A~ is zero and the (e_yI, e_yI) block of the CARE (30.25) reads
    0 + 0 + Q_I - (P B~)_e R^-1 (B~^T P)_e = 0 with (B~^T P)_e = R K_I, i.e. exactly
    K_I^T R K_I = Q_I whenever the stabilizing solution exists: for any Q_x, any reference model,
    any R > 0, and also with plant poles at the origin (the last case, with phi). Tolerance 1e-9
    relative to |Q_I|: CARE round-off.
    """
    p = len(outputs)
    ref_model = {"type": ref, **({"time_constants": [0.5] * p} if ref == "first_order" else {})}
    loop = loop_from(states=states, outputs=outputs, state=state, input=R, integral=[10.0, 3.0][:p], reference_model=ref_model)
    A_full = A_FULL.copy()
    if "phi" in states:
        A_full[0, 1] = 0.0  # drop the gravity term: phi becomes a pure integrator (pole at 0)
    plant = cut_plant(A_full[None], B_FULL[None], C_FULL[None], D_FULL[None], MODEL, loop)
    has_origin_pole = np.abs(np.linalg.eigvals(plant[0][0])).min() < 1e-12
    assert has_origin_pole == ("phi" in states)
    res = design_points(*plant, loop)
    assert res.designed[0] == 1, res.reason
    K_I = point(res, "K_I")
    np.testing.assert_allclose(K_I.T @ loop.R @ K_I, loop.Q_I, rtol=0, atol=1e-9 * np.abs(loop.Q_I).max())


# --------------------------------------------------------------------------------------------
# Property test over random plants
# --------------------------------------------------------------------------------------------


@st.composite
def random_plants(draw):
    n_p = draw(st.integers(2, 5))
    m = draw(st.integers(1, 3))
    p = draw(st.integers(1, m))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n_p, n_p))
    B = rng.normal(size=(n_p, m))
    C = rng.normal(size=(p, n_p))
    D = rng.normal(size=(p, m)) if draw(st.booleans()) else np.zeros((p, m))
    return A, B, C, D


@settings(max_examples=40, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_plants(), st.sampled_from(["none", "first_order", "lqr_servo"]))
def test_property_random_plants_design_hurwitz(plant, ref):
    """Designed points have a Hurwitz closed loop and a round-off-level Riccati residual.

    Generic Gaussian plants are controllable and satisfy the rank condition; the test checks
    that independently (Kalman rank, smallest singular value) and then requires designed = 1.
    """
    A, B, C, D = plant
    n_p, m = B.shape
    p = C.shape[0]
    model = SimpleNamespace(states=[f"x{i}" for i in range(n_p)], inputs=[f"u{i}" for i in range(m)],
                            outputs=[f"y{i}" for i in range(p)])
    refm = {"type": ref, **({"time_constants": [0.3] * p} if ref == "first_order" else {})}
    (loop,) = parse_design(
        [{"name": "rnd", "states": model.states, "inputs": model.inputs, "outputs": model.outputs,
          "reference_model": refm, "weights": {"integral": [1.0] * p, "state": [0.1] * n_p, "input": [1.0] * m}}],
        model,
    )
    res = design_points(A[None], B[None], C[None], D[None], loop)
    ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n_p)])
    well_posed = (
        np.linalg.svd(ctrb, compute_uv=False)[-1] > 1e-4 * np.linalg.norm(ctrb)
        and np.linalg.svd(np.block([[A, B], [C, D]]), compute_uv=False)[-1] > 1e-4
    )
    if well_posed:
        assert res.designed[0] == 1, res.reason[0]
    if res.designed[0]:
        assert res.poles[0].real.max() < 0
        assert np.linalg.eigvals(res.A_cl[0]).real.max() < 0
        assert res.riccati_residual[0] < 1e-9
        K_I = res.K_I[0]  # the (e_yI, e_yI) block of the CARE, see test_integral_gain_identity
        np.testing.assert_allclose(K_I.T @ K_I, np.eye(p), rtol=0, atol=1e-7)
    else:
        assert res.reason[0] and np.isnan(res.K_I[0]).all()


# --------------------------------------------------------------------------------------------
# Existence failures: designed = 0 with a reason, no exception
# --------------------------------------------------------------------------------------------


def test_existence_failures_are_per_point():
    loop = loop_from(outputs=["p_stab", "beta"])
    A_p, B_p, C_p, D_p = lateral_plant(loop)
    A = np.repeat(A_p, 4, axis=0)
    B = np.repeat(B_p, 4, axis=0)
    C = np.repeat(C_p, 4, axis=0)
    D = np.repeat(D_p, 4, axis=0)
    # point 1: an unstable mode (r with +0.5, decoupled) that no input reaches
    A[1] = np.diag([-1.0, -2.0, 0.5])
    B[1] = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    # point 2: a stable uncontrollable mode is fine (stabilizable)
    A[2] = np.diag([-1.0, -2.0, -0.5])
    B[2] = B[1]
    # point 3: not finite (infeasible trim)
    A[3, 0, 0] = np.nan
    res = design_points(A, B, C, D, loop)
    assert res.designed.tolist() == [1, 0, 1, 0]
    assert "not stabilizable" in res.reason[1] and "'r'" in res.reason[1] and "0.5" in res.reason[1]
    assert "not finite" in res.reason[3]
    assert res.reason[0] == res.reason[2] == ""
    for i in (1, 3):
        assert np.isnan(res.K_I[i]).all() and np.isnan(res.K_Px[i]).all() and np.isnan(res.poles[i]).all()
        assert np.isnan(res.riccati_residual[i]) and np.isnan(res.K_servo[i]).all()
    assert np.isfinite(res.K_I[[0, 2]]).all()


def test_rank_condition_failure_names_outputs():
    """p_stab2 = 2 p_stab: dependent output rows, rank [[A_p, B_p], [C_p, D_p]] = 4 < 5 (30.83)."""
    loop = loop_from(outputs=["p_stab", "p_stab2"])
    res = design_points(*lateral_plant(loop), loop)
    assert res.designed[0] == 0
    msg = res.reason[0]
    assert "rank condition (30.83) fails: rank 4 < 5" in msg
    assert "'p_stab'" in msg and "'p_stab2'" in msg and "['aileron', 'rudder']" in msg
    assert np.isnan(res.K_I).all()


def test_rank_condition_failure_with_integrating_state():
    """phi a pure integrator of p (gravity term dropped): a constant p_stab command cannot be held
    in steady state (phi would ramp), so (30.83) fails and the reason names p_stab."""
    loop = loop_from(states=["beta", "phi", "p", "r"], state=[0.0] * 4)
    A_full = A_FULL.copy()
    A_full[0, 1] = 0.0
    res = design_points(*cut_plant(A_full[None], B_FULL[None], C_FULL[None], D_FULL[None], MODEL, loop), loop)
    assert res.designed[0] == 0
    assert res.reason[0].startswith("rank condition (30.83) fails: rank 5 < 6: output(s) ['p_stab']")


def test_unweighted_imaginary_axis_mode_fails_with_hint():
    """An undamped oscillator (x2, x3) neither regulated nor weighted: the Hamiltonian has
    eigenvalues +-j, no stabilizing CARE solution exists (scipy returns a non-stabilizing one)."""
    model = SimpleNamespace(states=["x1", "x2", "x3"], inputs=["u1", "u2"], outputs=[])
    (loop,) = parse_design(
        [{"name": "osc", "states": model.states, "inputs": model.inputs, "outputs": ["x1"],
          "reference_model": {"type": "none"}, "weights": {"integral": [1.0], "state": [0.0] * 3, "input": [1.0, 1.0]}}],
        model,
    )
    A = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    B = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    C, D = np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 2))
    res = design_points(A[None], B[None], C[None], D[None], loop)
    assert res.designed[0] == 0
    # LAPACK builds differ on this Hamiltonian: scipy returns a non-stabilizing solution (then
    # checked: "not stabilizing") or fails to reorder it ("no stabilizing solution"); either way
    # the point is refused and the hint names the unweighted oscillator's states
    assert re.search(r"not stabilizing|no stabilizing solution", res.reason[0]), res.reason[0]
    assert "weights.state" in res.reason[0] and "'x2'" in res.reason[0]
    # weighting the oscillator makes the design exist
    (loop2,) = parse_design(
        [{"name": "osc", "states": model.states, "inputs": model.inputs, "outputs": ["x1"],
          "reference_model": {"type": "none"}, "weights": {"integral": [1.0], "state": [0.0, 1.0, 1.0], "input": [1.0, 1.0]}}],
        model,
    )
    assert design_points(A[None], B[None], C[None], D[None], loop2).designed[0] == 1


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


def test_parse_valid_config():
    raw = copy.deepcopy(LATERAL)
    raw["weights"]["state"] = [[1.0, 0.1, 0.0], [0.1, 1.0, 0.0], [0.0, 0.0, 1.0]]
    servo = copy.deepcopy(LATERAL) | {"name": "servo", "reference_model": {"type": "lqr_servo"}}
    servo["weights"] = {"integral": [1.0, 1.0], "state": [0.0] * 3, "input": [1.0, 1.0]}
    loops = parse_design([raw, servo], MODEL)
    assert [lp.name for lp in loops] == ["lateral", "servo"]
    assert loops[0].output_kinds == ("output", "state")
    assert loops[0].Q_x[0, 1] == 0.1 and not loops[0].Q_x.flags.writeable
    assert loops[1].n_ref == 5 and loops[1].Q_ref.shape == (5, 5) and not loops[1].Q_ref.any()
    assert parse_design([], MODEL) == []


def _mutate(path, value):
    raw = copy.deepcopy(LATERAL)
    *parents, last = path
    target = raw
    for key in parents:
        target = target[key]
    if value is KeyError:
        del target[last]
    else:
        target[last] = value
    return [raw]


CONFIG_ERRORS = [
    (_mutate(["gains"], 1), r"^design\[0\]\.gains: unknown key"),
    (_mutate(["reference_model", "type"], "third_order"), r"^design\[0\]\.reference_model\.type: got 'third_order', expected one of"),
    (_mutate(["reference_model", "damping"], [0.7, 0.7]), r"^design\[0\]\.reference_model\.damping: unknown key"),
    (_mutate(["reference_model", "time_constants"], [0.0, 1.0]), r"^design\[0\]\.reference_model\.time_constants\[0\]: got 0\.0, expected a number > 0"),
    (_mutate(["reference_model", "time_constants"], [0.5]), r"^design\[0\]\.reference_model\.time_constants: got 1 values .*expected 2"),
    (_mutate(["weights", "input"], [1.0, 1.0, 1.0]), r"^design\[0\]\.weights\.input: got 3 values \[1\.0, 1\.0, 1\.0\], expected 2$"),
    (_mutate(["weights", "input"], [1.0, 0.0]), r"^design\[0\]\.weights\.input: .*positive definite"),
    (_mutate(["weights", "input"], [[1.0, 2.0], [2.0, 1.0]]), r"^design\[0\]\.weights\.input: .*positive definite"),
    (_mutate(["weights", "input"], [[1.0, 0.5], [0.0, 1.0]]), r"^design\[0\]\.weights\.input: .*not symmetric"),
    (_mutate(["weights", "integral"], [10.0, 0.0]), r"^design\[0\]\.weights\.integral: .*positive definite.*integrator"),
    (_mutate(["weights", "reference"], [0.0, 0.0, 0.0]), r"^design\[0\]\.weights\.reference: got 3 values"),
    (_mutate(["weights", "state"], "big"), r"^design\[0\]\.weights\.state: got 'big'"),
    (_mutate(["weights", "input"], KeyError), r"^design\[0\]\.weights\.input: missing"),
    (_mutate(["weights"], KeyError), r"^design\[0\]\.weights: missing"),
    (_mutate(["states"], ["beta", "yaw_rate", "r"]), r"^design\[0\]\.states\[1\]: got 'yaw_rate', expected one of \['beta', 'phi', 'p', 'r'\]"),
    (_mutate(["inputs"], ["aileron", "elevator"]), r"^design\[0\]\.inputs\[1\]: got 'elevator', expected one of \['aileron', 'rudder'\]"),
    (_mutate(["outputs"], ["p_stab", "nz"]), r"^design\[0\]\.outputs\[1\]: got 'nz', expected a model output \['p_stab', 'p_stab2', 'ny'\] or a model state"),
    (_mutate(["outputs"], ["phi", "beta"]), r"^design\[0\]\.outputs\[0\]: 'phi' is a model state but not one of this loop's states"),
    (_mutate(["outputs"], ["p_stab", "beta", "ny"]), r"^design\[0\]\.outputs: got 3 outputs .* expected at most 2: .*30\.83"),
    (_mutate(["states"], ["beta", "beta"]), r"^design\[0\]\.states: .*distinct"),
    (_mutate(["name"], 3), r"^design\[0\]\.name: got 3, expected a string"),
    (_mutate(["name"], "lat/eral"), r"^design\[0\]\.name: got 'lat/eral'"),
    (_mutate(["reference_model"], "first_order"), r"^design\[0\]\.reference_model: got 'first_order', expected a table"),
    ([copy.deepcopy(LATERAL), copy.deepcopy(LATERAL)], r"^design\[1\]\.name: got 'lateral', already used by design\[0\]"),
    ([LATERAL, 5], r"^design\[1\]: got 5, expected a table"),
    (LATERAL, r"^design: got dict, expected an array of tables"),
]


@pytest.mark.parametrize("raw,pattern", CONFIG_ERRORS, ids=[p for _, p in CONFIG_ERRORS])
def test_config_errors_name_the_field(raw, pattern):
    with pytest.raises(ConfigError, match=pattern) as info:
        parse_design(raw, MODEL)
    assert "\n" not in str(info.value)


def test_second_order_and_none_reference_weight_lengths():
    loop = loop_from(reference_model=REFERENCES["second_order"])
    assert loop.n_ref == 4 and loop.ref_states == ("p_stab_ref", "p_stab_ref_dot", "beta_ref", "beta_ref_dot")
    with pytest.raises(ConfigError, match=r"design\[0\]\.weights\.reference: got 2 values .*expected 0"):
        parse_design(_mutate(["reference_model"], {"type": "none"}), MODEL)


@pytest.mark.parametrize(("text", "key", "var", "states"), [
    ('name = "f16"\nparameters = { xcg = 0.35 }', "outputs", "vt", ["vt", "q"]),
    ('name = "f16"\nparameters = { xcg = 0.35 }', "states", "h", ["h", "q"]),
    ('name = "aerosonde"', "outputs", "va", ["w", "q"]),
])
def test_a_loop_on_a_scheduling_variable_is_designed(text, key, var, states):
    """Accepted (speed and altitude holds), and the identity that makes the law measure such a
    variable from engagement (schedgen.schedule.controller, tests/schedule/
    test_scheduling_variable_loops.py): every trim's scheduling variable *is* the grid value it was
    trimmed at (checked on the stored trims), so ``var - var_trim(sigma)`` with sigma read from the
    aircraft would be 0 between nodes too (the trim is multilinear in sigma, exact on a line)."""
    from schedgen.config import parse_config
    from schedgen.run.pipeline import trim_envelope

    names = ", ".join(f'"{s}"' for s in states)
    loop = (f'[[design]]\nname = "x"\nstates = [{names}]\ninputs = ["elevator", "throttle"]\n'
            f'outputs = ["{var if key == "outputs" else "q"}"]\nreference_model = {{ type = "first_order", time_constants = [1.0] }}\n'
            '[design.weights]\nintegral = [1.0]\nstate = [1.0, 1.0]\ninput = [1.0, 1.0]\n')
    base = f"[model]\n{text}\n[grid]\naltitude = [500.0, 1500.0]\nairspeed = [20.0, 25.0]\n"
    if "f16" in text:
        base = base.replace("[20.0, 25.0]", "[400.0, 500.0]").replace("[500.0, 1500.0]", "[5000.0, 15000.0]")
    cfg = parse_config(base + loop)
    assert var in (cfg.design[0].outputs if key == "outputs" else cfg.design[0].states)
    env = trim_envelope(parse_config(base))
    axis = 0 if var == "h" else 1
    k = env.states.index(var) if var in env.states else None
    values = env.x[..., k] if k is not None else env.y[..., env.outputs.index(var)]
    grid = np.meshgrid(env.axes[0][1], env.axes[1][1], indexing="ij")[axis]
    ok = np.asarray(env.feasible, bool)
    assert ok.sum() >= 3 and np.allclose(values[ok], grid[ok], rtol=1e-12, atol=0.0)
