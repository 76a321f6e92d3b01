"""The [design.tune] tuner: analytic first-order plant, conflicting goals, smoothness, storage, CLI."""

from types import SimpleNamespace

import h5py
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.optimize
from conftest import SMALL
from typer.testing import CliRunner

from schedgen.analysis import step_metrics as sm
from schedgen.analysis.margins.spec import parse_margins
from schedgen.cli import app
from schedgen.design.loops import parse_design
from schedgen.design.lqr_pi import design_points
from schedgen.design.reference import reference_model
from schedgen.design.tune import closed_loop, step_responses, tune_points
from schedgen.design.tune_spec import attach_margins
from schedgen.errors import ConfigError

NAMES = SimpleNamespace(states=["x", "v"], inputs=["u", "w"], outputs=["y"])


def first_order_loop(tune: dict, margins: dict | None = None, tau: float = 1.0):
    """A one-state loop ``x' = -a x + b u``, regulated output ``x``, first-order reference model."""
    table = {"name": "fo", "states": ["x"], "inputs": ["u"], "outputs": ["x"],
             "reference_model": {"type": "first_order", "time_constants": [tau]},
             "weights": {"integral": [1.0], "state": [0.0], "input": [1.0]}, "tune": tune}
    loops = parse_design([table], NAMES)
    return attach_margins(loops, parse_margins(margins, NAMES))[0]


def plants(a, b):
    a, b = np.atleast_1d(a).astype(float), np.atleast_1d(b).astype(float)
    N = a.size
    return -a.reshape(N, 1, 1), b.reshape(N, 1, 1), np.ones((N, 1, 1)), np.zeros((N, 1, 1))


def oracle_ratio(a: float, b: float, q: float, tau: float = 1.0) -> float:
    """Rise time over the reference model's, from scipy's CARE on the full extended system (e_I, x,
    x_ref) (30.19) and its modal step response: independent of schedgen's design and stepping."""
    At = np.array([[0.0, 1.0, -1.0], [0.0, -a, 0.0], [0.0, 0.0, -1.0 / tau]])
    Bt = np.array([[0.0], [b], [0.0]])
    P = scipy.linalg.solve_continuous_are(At, Bt, np.diag([q, 0.0, 0.0]), np.eye(1))
    K = Bt.T @ P
    t = np.linspace(0.0, 12.0 * tau, 24001)
    # unit step of the closed loop in modal form, x(t) = V diag((e^(lam t) - 1) / lam) V^-1 b
    # (stable, so no lam = 0): exact at every sample, and vectorized (scipy.signal.step steps
    # the 24,001 samples in a Python loop, ~0.1 s per call)
    lam, V = np.linalg.eig(At - Bt @ K)
    coef = np.linalg.solve(V, np.array([0.0, 0.0, 1.0 / tau]))
    y = ((np.expm1(np.outer(t, lam)) / lam) @ (V[1] * coef)).real
    ratio = float(sm.rise_time(t, y, 1.0) / (tau * np.log(9.0)))
    return 10.0 if np.isnan(ratio) else ratio  # not risen within 12 tau: slow


# ------------------------------------------------------------------------------------------ parsing


@pytest.mark.parametrize("tune, match", [
    ({"rise_time_ratio": 1.5, "integral_range": [[1.0, 10.0]], "bogus": 1}, "tune.bogus: unknown key"),
    ({"integral_range": [[1.0, 10.0]]}, "no goal"),
    ({"rise_time_ratio": 1.5}, "nothing to tune"),
    ({"rise_time_ratio": 1.5, "integral_range": [[10.0, 1.0]]}, r"integral_range\[0\]: got \[10, 1\]"),
    ({"rise_time_ratio": -1.0, "integral_range": [[1.0, 10.0]]}, "rise_time_ratio: got -1.0, expected a number > 0"),
    ({"tracking_error": 0.2, "integral_range": [[1.0, 10.0]], "margins": "yes"}, "margins: got 'yes'"),
    ({"tracking_error": 0.2, "integral_range": [1.0, 10.0]}, "integral_range: got"),
    ({"tracking_error": 0.2, "state_scale_range": [0.0, 10.0]}, "state_scale_range"),
])
def test_bad_tune_tables_are_one_line_errors(tune, match):
    with pytest.raises(ConfigError, match=match) as info:
        first_order_loop(tune)
    assert "\n" not in str(info.value)


def test_tune_needs_a_fixed_reference_model():
    table = {"name": "s", "states": ["x"], "inputs": ["u"], "outputs": ["x"], "reference_model": {"type": "none"},
             "weights": {"integral": [1.0], "state": [0.0], "input": [1.0]},
             "tune": {"tracking_error": 0.2, "integral_range": [[1.0, 10.0]]}}
    with pytest.raises(ConfigError, match="design\\[0\\].tune: reference_model type 'none'"):
        parse_design([table], NAMES)


# ------------------------------------------------------------------------------------------ closed loop


def test_step_responses_match_solve_ivp():
    """The stepped closed loop with actuators against the ODE written out here and solve_ivp."""
    rng = np.random.default_rng(3)
    A = np.array([[-0.8, 1.0], [-2.0, -0.6]]) + 0.1 * rng.normal(size=(2, 2))
    B = np.array([[0.1, 0.0], [1.5, 0.4]])
    C = np.array([[1.0, 0.2]])
    D = np.array([[0.05, 0.0]])
    table = {"name": "t", "states": ["x", "v"], "inputs": ["u", "w"], "outputs": ["y"],
             "reference_model": {"type": "first_order", "time_constants": [0.7]},
             "weights": {"integral": [20.0], "state": [1.0, 1.0], "input": [1.0, 2.0]}}
    loop = parse_design([table], NAMES)[0]
    spec = parse_margins({"actuators": {"u": {"type": "first_order", "time_constant": 0.05},
                                        "w": {"type": "second_order", "natural_frequency": 30.0, "damping": 0.7}}}, NAMES)
    r = design_points(A[None], B[None], C[None], D[None], loop)
    Ar, Br, Cr, Dr = reference_model(loop.reference, 1)
    cl = closed_loop(A[None], B[None], C[None], D[None], r.K_I, r.K_Px, r.K_Pxref, Ar, Br, Cr, Dr, ["u", "w"], spec)
    tau, y, y_ref, u = step_responses(cl, 5.0, 500)
    KI, KP, KR = r.K_I[0], r.K_Px[0], r.K_Pxref[0]

    def f(_t, s):  # s = (e_I, x1, x2, x_ref, a_u, a_w, a_w')
        e, x, xr, au, aw, awd = s[0], s[1:3], s[3], s[4], s[5], s[6]
        uc = -KI[:, 0] * e - KP @ x - KR[:, 0] * xr
        us = np.array([au, aw])
        return np.concatenate([[C[0] @ x + D[0] @ us - xr], A @ x + B @ us, [(1.0 - xr) / 0.7],
                               [(uc[0] - au) / 0.05], [awd], [900.0 * (uc[1] - aw) - 2 * 0.7 * 30.0 * awd]])

    t = tau * 5.0
    sol = scipy.integrate.solve_ivp(f, (0.0, 5.0), np.zeros(7), t_eval=t, rtol=1e-10, atol=1e-12, method="Radau")
    s = sol.y
    y_ode = C[0] @ s[1:3] + D[0] @ s[[4, 5]]
    # exact ZOH stepping vs an implicit integrator at rtol 1e-10: agreement to ~1e-8 of the step
    np.testing.assert_allclose(y[0, 0, 0], y_ode, atol=1e-7)
    np.testing.assert_allclose(y_ref[0, 0, 0, 1:], s[3, 1:], atol=1e-7)
    np.testing.assert_allclose(u[0, :, 0], s[[4, 5]], atol=1e-7)


# ------------------------------------------------------------------------------------------ the tuner


def test_first_order_plant_integral_weight_is_found():
    """The smallest integral weight meeting rise time <= 1.2 x the reference model's, against the
    independent oracle, and the LQR bandwidth identity det(A_cl) = omega_n^2 = sqrt(b^2 q_I / r)."""
    a = np.array([0.5, 1.0, 2.0, -0.3])
    b = np.array([1.0, 2.0, 0.5, 1.0])
    loop = first_order_loop({"rise_time_ratio": 1.2, "margins": False, "integral_range": [[1e-2, 1e4]]})
    res, tr = tune_points(*plants(a, b), loop)
    assert (tr.tuned == 1).all() and (res.designed == 1).all()
    q = tr.weights_integral[:, 0, 0]
    for i in range(a.size):
        q_star = np.exp(scipy.optimize.brentq(lambda lq, i=i: oracle_ratio(a[i], b[i], np.exp(lq)) - 1.2, np.log(1e-2), np.log(1e4), xtol=1e-8))
        # rise time ~ q^(-1/4): the search aims 1 % inside the goal (4 % in q), and resolves its
        # crossing on a 40 ms step; the oracle's own rise time is at 0.5 ms. So q in [q*, 1.08 q*].
        assert q_star * 0.995 <= q[i] <= q_star * 1.08, (i, q[i], q_star)
        assert oracle_ratio(a[i], b[i], q[i]) <= 1.2 + 1e-3
        assert tr.rise_time_ratio[i, 0] == pytest.approx(oracle_ratio(a[i], b[i], q[i]), rel=2e-3)
    # symmetric root locus of the servo loop: s^4 - a^2 s^2 + b^2 q / r = 0, stable pair product
    np.testing.assert_allclose(np.linalg.det(res.A_cl), np.sqrt(b**2 * q), rtol=1e-9)


def test_conflicting_goals_are_reported_not_relaxed():
    """Fast tracking through a slow actuator conflicts with the margins: the margins stay met and
    the point says which goal fails and that the margins limit it; without the margin goal the same
    time-domain goals are met."""
    goals = {"rise_time_ratio": 1.1, "tracking_error": 0.1, "integral_range": [[1e-2, 1e6]]}
    act = {"actuators": {"u": {"type": "first_order", "time_constant": 0.1}}}
    a, b = np.array([1.0, 2.0]), np.array([1.0, 1.0])
    _, tr = tune_points(*plants(a, b), first_order_loop(goals, act))
    assert (tr.tuned == 0).all()
    assert (tr.margins_met == 1).all()
    for k in range(2):
        assert "tracking_error x" in tr.tune_reason[k] and "limited by the margins" in tr.tune_reason[k]
        assert tr.tracking_error_peak[k, 0] > 0.1
    _, free = tune_points(*plants(a, b), first_order_loop({**goals, "margins": False}, act))
    assert (free.tuned == 1).all() and (free.tracking_error_peak <= 0.1).all()
    assert (free.weights_integral > tr.weights_integral).all()


def test_peak_input_bound_is_kept():
    goals = {"tracking_error": 0.05, "margins": False, "integral_range": [[1e-2, 1e6]]}
    _, free = tune_points(*plants([1.0], [1.0]), first_order_loop(goals))
    assert free.tuned[0] == 1 and free.peak_input_per_command[0, 0, 0] > 1.15  # needs ~1.18 per unit command
    _, tr = tune_points(*plants([1.0], [1.0]), first_order_loop({**goals, "peak_input": [1.1]}))
    assert tr.tuned[0] == 0 and "tracking_error x" in tr.tune_reason[0] and "limited by peak_input" in tr.tune_reason[0]
    assert tr.peak_input_per_command[0, 0, 0] <= 1.1  # the search aims 1 % inside the bound


def test_weights_vary_smoothly_over_a_family_of_plants():
    """Neighbouring plants get neighbouring weights, including where the margins take over."""
    a = np.linspace(-0.5, 3.0, 15)
    b = 1.0 + 0.3 * a
    goals = {"rise_time_ratio": 1.1, "tracking_error": 0.15, "integral_range": [[1e-2, 1e6]]}
    act = {"actuators": {"u": {"type": "first_order", "time_constant": 0.08}}}
    _, tr = tune_points(*plants(a, b), first_order_loop(goals, act))
    lq = np.log10(tr.weights_integral[:, 0, 0])
    assert tr.tuned.any() and not tr.tuned.all()  # both regimes occur
    assert np.ptp(lq) > 0.5  # the weights do move
    assert np.abs(np.diff(lq)).max() < 0.1 * 8.0  # no step above a tenth of the 8-decade range


# ------------------------------------------------------------------------------------------ pipeline


TUNED_SMALL = SMALL.replace("""state = [0.0, 100.0]
input = [1.0]
""", """state = [0.0, 100.0]
input = [1.0]
[design.tune]
rise_time_ratio = 1.5
tracking_error = 0.5
integral_range = [[1.0, 1e4]]
""") + """
[margins]
[margins.actuators]
elevator = { type = "first_order", time_constant = 0.0495 }
"""


def test_run_stores_tuning_and_summarizes(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(TUNED_SMALL)
    out = tmp_path / "s.h5"
    result = CliRunner().invoke(app, ["run", str(cfg), "-o", str(out), "-j", "1"])
    assert result.exit_code == 0, result.output
    assert "tune 'pitch': " in result.output and "designed points meet all goals" in result.output
    check = CliRunner().invoke(app, ["check", str(out)])  # tuned gains, interpolated between nodes
    assert check.exit_code == 0 and "all checked cells pass" in check.output, check.output
    with h5py.File(out, "r") as f:
        g = f["design/pitch"]
        assert "[design.tune]" in f["design"].attrs["config"]
        assert "rise_time_ratio <= 1.5" in g.attrs["tune_goals"]
        assert "tune" not in "".join(f["design/lateral"].keys())  # untuned loop: nothing added
        shape = f["trim/feasible"].shape
        assert g["weights_integral"].shape == (*shape, 1, 1)
        assert g["tuned"].dtype == np.int8 and g["margins_met"].dtype == np.int8
        for name in ("weights_integral", "weights_state", "weights_input", "rise_time", "tracking_error_peak",
                     "rise_time_ratio", "tuned", "tune_reason", "peak_input_per_command"):
            ds = g[name]
            assert ({"units", "element_units"} & set(ds.attrs)) and "long_name" in ds.attrs  # CF: element_units for mixed units
            assert all(len(dim) == 1 for dim in ds.dims), name  # every axis has a dimension scale
        designed = g["designed"][()] == 1
        tuned = g["tuned"][()]
        ratio = g["rise_time_ratio"][()][..., 0]
        te = g["tracking_error_peak"][()][..., 0]
        reasons = g["tune_reason"][()]
        assert ((tuned == 1) == (designed & (ratio <= 1.5) & (te <= 0.5) & (g["margins_met"][()] == 1))).all()
        assert all(r == b"" or r == "" for r in reasons[tuned == 1])
        # the margins stage analysed the tuned gains: same verdict
        np.testing.assert_array_equal(g["margins_met"][()][designed], f["margins/pitch/meets_requirements"][()][designed])
        # the stored gains are the design with the stored weights (redesigned at one point)
        i = np.argwhere(designed)[0]
        A, B, C, D = (g[k][tuple(i)][None] for k in ("A_p", "B_p", "C_p", "D_p"))
        loop = parse_design([{"name": "pitch", "states": ["alpha", "q"], "inputs": ["elevator"], "outputs": ["nz"],
                              "reference_model": {"type": "first_order", "time_constants": [0.5]},
                              "weights": {"integral": g["weights_integral"][tuple(i)].tolist(),
                                          "state": g["weights_state"][tuple(i)].tolist(),
                                          "input": g["weights_input"][tuple(i)].tolist()}}],
                            SimpleNamespace(states=["alpha", "q"], inputs=["elevator"], outputs=["nz"]))[0]
        r = design_points(A, B, C, D, loop)
        np.testing.assert_allclose(r.K_I[0], g["K_I"][tuple(i)], rtol=1e-10)
        np.testing.assert_allclose(r.K_Px[0], g["K_Px"][tuple(i)], rtol=1e-10)


def test_chunking_does_not_change_the_tuning(tmp_path):
    """Each point is tuned on its own data: chunks of one altitude row give the same file."""
    from schedgen.run import pipeline

    cfg_path = tmp_path / "c.toml"
    cfg_path.write_text(TUNED_SMALL)
    cfg = pipeline.load_config(cfg_path)
    one = pipeline.run(cfg, tmp_path / "one.h5", workers=1)
    rows = pipeline.run(cfg, tmp_path / "rows.h5", workers=1, chunk_points=4)
    a, b = one.designs[0].tune, rows.designs[0].tune
    for name in ("weights_integral", "rise_time_ratio", "tracking_error_peak", "tuned", "margins_met"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(one.designs[0].result.K_I, rows.designs[0].result.K_I)


def test_expm_matches_scipy_and_does_not_depend_on_the_batch():
    from schedgen.design.tune import _expm

    rng = np.random.default_rng(1)
    M = rng.normal(size=(40, 7, 7)) * rng.uniform(0.01, 30.0, size=(40, 1, 1))
    ref = scipy.linalg.expm(M)
    scale = np.maximum(1.0, np.abs(ref).max(axis=(1, 2), keepdims=True))
    assert np.max(np.abs(_expm(M) - ref) / scale) < 1e-11  # squaring amplifies round-off ~2^s eps
    np.testing.assert_array_equal(_expm(M[:3]), _expm(M)[:3])
