"""Tests of schedgen.analysis.margins against independent oracles.

Oracles: python-control (``stability_margins``, ``disk_margins``) on loops built independently with
state-space interconnections; the published disk-margin conversions (MATLAB ``dm2gm``); the LQR
guarantee; direct numpy evaluation of the loop with delays; brute-force mu for 2 x 2 blocks.
"""

from __future__ import annotations

import types
import warnings

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from schedgen.analysis.margins import (
    FIELDS,
    Dynamics,
    MarginsSpec,
    Requirements,
    compute_margins,
    disk_to_gain_phase,
    gain_margin_to_disk,
    parse_margins,
)
from schedgen.errors import ConfigError

INPUTS = ["u0", "u1"]
STATES = ["x0", "x1", "x2"]


def lqr_pi(A, B, C, D=None, q=1.0, r=(1.0, 2.0)):
    """Model-following-free LQR PI gains (servomechanism) from scipy's CARE."""
    n, m = B.shape
    p = C.shape[0]
    D = np.zeros((p, m)) if D is None else D
    At = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Bt = np.vstack([B, D])
    R = np.diag(r[:m])
    P = sla.solve_continuous_are(At, Bt, q * np.eye(n + p), R)
    K = np.linalg.solve(R, Bt.T @ P)
    return K[:, n:], K[:, :n]


@pytest.fixture(scope="module")
def plant():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 2))
    C = rng.normal(size=(2, 3))
    KI, KPx = lqr_pi(A, B, C)
    return A, B, C, np.zeros((2, 2)), KI, KPx


def run(plant, spec=None, **kw):
    A, B, C, D, KI, KPx = plant
    return compute_margins(A[None], B[None], C[None], D[None], KI[None], KPx[None], INPUTS, STATES, spec, **kw)


def ct_loops(plant, lag=None):
    """Loop transfer matrices at the input and the output, built with python-control."""
    A, B, C, D, KI, KPx = plant
    n, m = B.shape
    P = ct.ss(A, B, np.eye(n), 0)
    K = ct.ss(-D @ KI, C - D @ KPx, -KI, -KPx)  # x_m -> u_c
    act = ct.ss([], [], [], np.eye(m))
    if lag is not None:  # first-order lag on input 0
        act = ct.append(ct.ss([[-1.0 / lag]], [[1.0 / lag]], [[1.0]], 0), ct.ss([], [], [], [[1.0]]))
    return -(K * P * act), -(P * act * K)


def loop_at_a_time(L, i):
    """SISO loop of channel i with the other channels closed (python-control feedback)."""
    q = L.ninputs
    E = np.eye(q)
    E[i, i] = 0.0
    return ct.feedback(L, ct.ss([], [], [], E))[i, i]


def ct_margins(Li):
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(Li, returnall=True)
    # python-control lists k -> 0 at w = 0 (integrators) and spurious crossings where |L| is at
    # rounding level (k > 1e8, i.e. 160 dB); neither is a gain margin
    gm = np.atleast_1d(gm)
    gm = gm[(gm > 1e-8) & (gm < 1e8)]
    lower = 20 * np.log10(gm[gm < 1].max()) if (gm < 1).any() else -np.inf
    upper = 20 * np.log10(gm[gm > 1].min()) if (gm > 1).any() else np.inf
    pm, wgc = np.atleast_1d(pm), np.atleast_1d(wgc)
    j = np.argmin(np.abs(pm))
    delay = np.min(np.radians(pm % 360) / wgc)  # delay margin: the most critical crossover
    return lower, upper, pm[j], wgc[j], delay


# ---------------------------------------------------------------------------------------------
# Disk-margin conversions: MATLAB dm2gm documentation values (4-5 digits published)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "alpha, sigma, lo, hi, pm",
    [
        (0.5, 0.0, 0.6, 1.6667, 28.0725),
        (0.75, 0.0, 0.4545, 2.2, 41.11),
        (0.6, 0.75, 0.6066, 2.2632, 34.2267),
        (0.75, -0.5, 0.3684, 1.9231, 41.7908),
    ],
)
def test_disk_to_gain_phase_published(alpha, sigma, lo, hi, pm):
    g_lo, g_hi, phase = disk_to_gain_phase(alpha, sigma)
    # tolerance: half a unit in the last published digit
    assert g_lo == pytest.approx(lo, abs=5e-5)
    assert g_hi == pytest.approx(hi, abs=5e-5)
    assert phase == pytest.approx(pm, abs=5e-3 if pm == 41.11 else 5e-5)


def test_gain_margin_to_disk():
    assert gain_margin_to_disk(6.0) == pytest.approx(0.6646, abs=5e-5)  # published, 4 digits
    alpha = np.array([0.1, 0.6646, 1.5])
    _, hi, _ = disk_to_gain_phase(alpha, 0.0)
    np.testing.assert_allclose(gain_margin_to_disk(20 * np.log10(hi)), alpha, rtol=1e-12)  # exact inverse


# ---------------------------------------------------------------------------------------------
# Agreement with python-control
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("lag", [None, 0.05])
def test_against_python_control(plant, lag):
    spec = MarginsSpec(actuators={"u0": Dynamics("first_order", time_constant=lag)}) if lag else None
    res = run(plant, spec)
    assert res.stable[0] == 1
    L_in, L_out = ct_loops(plant, lag)
    for pre, L, q in (("input", L_in, 2), ("output", L_out, 3)):
        for i in range(q):
            Li = loop_at_a_time(L, i)
            lower, upper, pm, wgc, delay = ct_margins(Li)
            # python-control finds crossings from polynomial roots: agreement to ~1e-8 relative
            assert getattr(res, f"{pre}_gm_lower_db")[0, i] == pytest.approx(lower, rel=1e-6, abs=1e-6)
            assert getattr(res, f"{pre}_gm_upper_db")[0, i] == pytest.approx(upper, rel=1e-6, abs=1e-6)
            assert getattr(res, f"{pre}_pm_deg")[0, i] == pytest.approx(pm, rel=1e-6)
            assert getattr(res, f"{pre}_crossover_rad_s")[0, i] == pytest.approx(wgc, rel=1e-6)
            assert getattr(res, f"{pre}_delay_margin_s")[0, i] == pytest.approx(delay, rel=1e-6)
            # disk_margins samples the given grid (~50,000 points per decade at the peak): the
            # peak is flat to second order, so the sampled minimum is within ~1e-8 of the true one
            dm, dgm, dpm = ct.disk_margins(Li, _disk_peak_grid(Li))
            assert getattr(res, f"{pre}_disk_margin")[0, i] == pytest.approx(dm, rel=1e-5)
            assert getattr(res, f"{pre}_disk_gm_db")[0, i] == pytest.approx(dgm, rel=1e-5)
            assert getattr(res, f"{pre}_disk_pm_deg")[0, i] == pytest.approx(dpm, rel=1e-5)


def _disk_peak_grid(Li, lo=-5.0, hi=3.0):
    """Frequencies for python-control's ``disk_margins`` of the SISO loop ``Li``: 100 per decade
    over 10^lo..10^hi rad/s (down to ~DC: some disk-margin suprema sit at w -> 0), and 4,001 over
    the two coarse steps either side of the highest ``|1/(1 + L) - 1/2|`` (the balanced disk
    margin's peak, located here only: the margin itself is python-control's on this grid). A
    peak the locator misses gives python-control a larger margin than the true one, which fails
    the comparison: it cannot pass wrongly. As dense at the peak as 50,000 points per decade
    everywhere, at 1/8 of the 40,001-point cost."""
    w = np.logspace(lo, hi, int(100 * (hi - lo)) + 1)
    L = np.asarray(Li(1j * w)).reshape(-1)
    k = int(np.argmax(np.abs(1.0 / (1.0 + L) - 0.5)))
    a, b = np.log10(w[max(k - 2, 0)]), np.log10(w[min(k + 2, len(w) - 1)])
    return np.union1d(w, np.logspace(a, b, 4001))


def test_multiloop_input_matches_brute_force_mu(plant):
    """For 2 x 2 complex diagonal structure mu(M) = max_theta rho(M diag(1, e^{j theta}))."""
    res = run(plant)
    L_in, _ = ct_loops(plant)
    S = ct.feedback(ct.ss([], [], [], np.eye(2)), L_in)
    w = np.logspace(-2, 2, 4001)
    M = np.moveaxis(S(1j * w), -1, 0) - 0.5 * np.eye(2)
    theta = np.linspace(0, 2 * np.pi, 721)
    Q = np.exp(1j * theta)
    # eigenvalues of M diag(1, q): rho via the 2 x 2 characteristic polynomial
    tr = M[:, None, 0, 0] + M[:, None, 1, 1] * Q
    det = (M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0])[:, None] * Q
    disc = np.sqrt(tr**2 - 4 * det)
    rho = np.maximum(np.abs(tr + disc), np.abs(tr - disc)) / 2
    mu = rho.max()
    alpha = res.multiloop_input_disk_margin[0]
    # the bound is >= mu; the brute force is sampled (0.5 deg, 1000/decade), so it may sit
    # slightly below the true peak
    assert 1 / alpha >= mu * (1 - 1e-9)
    assert 1 / alpha == pytest.approx(mu, rel=2e-4)
    # all loops at once can never beat one loop at a time
    assert alpha <= res.input_disk_margin[0].min() * (1 + 1e-12)


def test_multiloop_output_bounds(plant):
    """3 x 3: mu >= max_i |M_ii|, and the peak equals a scipy-optimized D-scaled bound."""
    from scipy.optimize import minimize

    res = run(plant)
    _, L_out = ct_loops(plant)
    S = ct.feedback(ct.ss([], [], [], np.eye(3)), L_out)
    w = np.logspace(-2, 2, 300)
    M = np.moveaxis(S(1j * w), -1, 0) - 0.5 * np.eye(3)

    def bound(Mk):
        f = lambda x: np.linalg.norm(np.diag(np.exp(np.r_[0, x])) @ Mk @ np.diag(np.exp(-np.r_[0, x])), 2)
        return minimize(f, np.zeros(2), method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-12}).fun

    # the optimized bound is at most the unscaled norm (D = I): samples are optimized from the
    # highest norm down, and those whose norm is below the best bound so far cannot raise the peak
    norms = np.linalg.norm(M, 2, axis=(1, 2))
    peak_opt = 0.0
    for k in np.argsort(-norms):
        if norms[k] <= peak_opt:
            break
        peak_opt = max(peak_opt, bound(M[k]))
    ours = 1 / res.multiloop_output_disk_margin[0]
    assert ours >= np.abs(np.diagonal(M, axis1=1, axis2=2)).max()
    # the 300-point test grid samples the peak, so it may sit below it by ~1e-3
    assert ours >= peak_opt * (1 - 1e-6)
    assert ours == pytest.approx(peak_opt, rel=3e-3)


# ---------------------------------------------------------------------------------------------
# The LQR guarantee
# ---------------------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 4), m=st.integers(1, 2))
def test_lqr_guarantee(seed, n, m):
    """Ideal actuators, diagonal R, D_p = 0: PM >= 60 deg, GM in (-6 dB, +inf) at each input."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(m, n))
    r = tuple(10.0 ** rng.uniform(-1, 1, size=m))
    try:
        KI, KPx = lqr_pi(A, B, C, q=10.0 ** rng.uniform(-1, 1), r=r)
    except (np.linalg.LinAlgError, ValueError):
        return  # (nearly) unstabilizable draw: no design to test
    res = compute_margins(A[None], B[None], C[None], np.zeros((1, m, m)), KI[None], KPx[None],
                          [f"u{i}" for i in range(m)], [f"x{i}" for i in range(n)])
    assert res.stable[0] == 1
    # the guarantee is exact; 1e-6 allows for the CARE solution's rounding
    assert (np.abs(res.input_pm_deg[0]) >= 60.0 - 1e-6).all()
    assert (res.input_gm_lower_db[0] <= -20 * np.log10(2) + 1e-6).all()
    assert np.isinf(res.input_gm_upper_db[0]).all()


# ---------------------------------------------------------------------------------------------
# Delays and lags against direct evaluation
# ---------------------------------------------------------------------------------------------


def numpy_loop(plant, w, i, lag=None, tau=0.0):
    """Loop-at-a-time L_i(jw) at input i by the Schur complement, evaluated directly."""
    A, B, C, D, KI, KPx = plant
    n, m = B.shape
    s = 1j * w
    P = np.linalg.solve(s * np.eye(n) - A, B)
    act = np.ones(m, complex)
    if lag is not None:
        act[0] = 1 / (1 + lag * s)
    act[0] *= np.exp(-s * tau)
    K = -KI @ C / s - KPx  # D_p = 0
    L = -K @ P @ np.diag(act)
    r = [k for k in range(m) if k != i]
    return L[i, i] - L[i, r] @ np.linalg.solve(np.eye(m - 1) + L[np.ix_(r, r)], L[r, i])


def test_delay_lowers_phase_margin_by_w_tau(plant):
    tau = 0.05
    base = run(plant)
    res = run(plant, MarginsSpec(delays={"u0": tau}))
    # a delay in the broken channel only rotates L_0: same crossover, PM lower by w_c tau
    wc = base.input_crossover_rad_s[0, 0]
    assert res.input_crossover_rad_s[0, 0] == pytest.approx(wc, rel=1e-9)
    assert res.input_pm_deg[0, 0] == pytest.approx(base.input_pm_deg[0, 0] - np.degrees(wc * tau), rel=1e-9)
    assert res.input_delay_margin_s[0, 0] == pytest.approx(base.input_delay_margin_s[0, 0] - tau, rel=1e-9)
    # direct evaluation of the delayed loop at the reported crossover
    L = numpy_loop(plant, res.input_crossover_rad_s[0, 0], 0, tau=tau)
    assert abs(L) == pytest.approx(1.0, abs=1e-9)
    assert np.degrees(np.angle(-L)) == pytest.approx(res.input_pm_deg[0, 0], abs=1e-7)


def test_lag_and_delay_against_direct_evaluation(plant):
    lag, tau = 0.05, 0.02
    base = run(plant)
    res = run(plant, MarginsSpec(actuators={"u0": Dynamics("first_order", time_constant=lag)}, delays={"u0": tau}))
    for i in range(2):
        wc = res.input_crossover_rad_s[0, i]
        L = numpy_loop(plant, wc, i, lag=lag, tau=tau)
        assert abs(L) == pytest.approx(1.0, abs=1e-9)  # it is a crossover of the true loop
        assert np.degrees(np.angle(-L)) == pytest.approx(res.input_pm_deg[0, i], abs=1e-7)
    assert res.input_pm_deg[0, 0] < base.input_pm_deg[0, 0]
    # the lag's and delay's phase at the new crossover: the loop without them there has that much more
    wc = res.input_crossover_rad_s[0, 0]
    L0 = numpy_loop(plant, wc, 0)
    extra = np.degrees(np.arctan(wc * lag) + wc * tau)
    assert np.degrees(np.angle(-L0)) - res.input_pm_deg[0, 0] == pytest.approx(extra, abs=1e-7)


def test_delay_beyond_delay_margin_is_unstable(plant):
    dm = run(plant).input_delay_margin_s[0, 0]
    ok = run(plant, MarginsSpec(delays={"u0": 0.95 * dm}))
    bad = run(plant, MarginsSpec(delays={"u0": 1.05 * dm}))
    assert ok.stable[0] == 1 and ok.input_delay_margin_s[0, 0] == pytest.approx(0.05 * dm, rel=1e-7)
    assert bad.stable[0] == 0 and bad.meets_requirements[0] == 0
    assert bad.input_pm_deg[0, 0] == 0.0 and bad.multiloop_input_disk_margin[0] == 0.0
    assert bad.failures[0].break_point == "closed_loop"


# ---------------------------------------------------------------------------------------------
# Grid independence, NaN rows, instability, requirements
# ---------------------------------------------------------------------------------------------


def test_grid_independence(plant):
    spec = MarginsSpec(actuators={"u1": Dynamics("second_order", natural_frequency=20.0, damping=0.3)}, delays={"u0": 0.01})
    results = [run(plant, spec, n_frequencies=nf) for nf in (60, 200, 800)]
    for name in FIELDS:
        ref = getattr(results[-1], name)
        for r in results[:-1]:
            # refined crossings (1e-11 in log w) and peaks: far below any engineering digit
            np.testing.assert_allclose(getattr(r, name), ref, rtol=1e-8, atol=1e-10, err_msg=name)


def test_nan_rows_and_batch(plant):
    A, B, C, D, KI, KPx = (np.repeat(x[None], 3, axis=0) for x in plant)
    A[1, 0, 0] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = compute_margins(A, B, C, D, KI, KPx, INPUTS, STATES)
    for name in FIELDS:
        v = getattr(res, name)
        if name in ("stable", "meets_requirements"):
            assert v.dtype == np.int8 and v[1] == 0
        else:
            assert np.isnan(v[1]).all(), name
            np.testing.assert_array_equal(v[0], v[2])
    single = run(plant)
    np.testing.assert_allclose(res.input_pm_deg[0], single.input_pm_deg[0], rtol=1e-12)
    assert all(f.point != 1 for f in res.failures)


def test_unstable_closed_loop_gives_zero_margins(plant):
    A, B, C, D, KI, KPx = plant
    res = run((A, B, C, D, -KI, -KPx))
    assert res.stable[0] == 0 and res.meets_requirements[0] == 0
    assert (res.input_gm_upper_db == 0).all() and (res.output_pm_deg == 0).all()
    assert (res.input_disk_margin == 0).all() and np.isnan(res.input_crossover_rad_s).all()
    assert str(res.failures[0]) == "point 0: closed loop unstable"


def test_requirements_and_failures(plant):
    dm = run(plant).input_delay_margin_s[0, 0]
    res = run(plant, MarginsSpec(delays={"u0": 0.8 * dm}))
    assert res.stable[0] == 1 and res.meets_requirements[0] == 0
    fail = [f for f in res.failures if f.break_point == "input" and f.channel == "u0" and f.quantity == "pm_deg"]
    assert fail and fail[0].value == pytest.approx(res.input_pm_deg[0, 0])
    assert "phase margin" in str(fail[0]) and "short by" in str(fail[0])
    lenient = run(plant, MarginsSpec(requirements=Requirements(0.0, 0.0)))
    assert lenient.meets_requirements[0] == 1 and lenient.failures == []


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------

MODEL = types.SimpleNamespace(inputs=["elevator", "aileron"], states=["alpha", "q"])


def test_parse_full_section():
    spec = parse_margins(
        {
            "requirements": {"gain_margin_db": 4.5, "phase_margin_deg": 30.0},
            "disk_skew": 0.25,
            "actuators": {
                "elevator": {"type": "first_order", "time_constant": 0.0495},
                "aileron": {"type": "second_order", "natural_frequency": 69.1, "damping": 0.707},
            },
            "delays": {"elevator": 0.01},
            "sensors": {"q": {"type": "first_order", "time_constant": 0.01}},
            "sensor_delays": {"alpha": 0.02},
        },
        MODEL,
    )
    assert spec.requirements.gain_margin_db == 4.5 and spec.disk_skew == 0.25
    assert spec.actuators["aileron"].coefficients() == pytest.approx((69.1**2, 2 * 0.707 * 69.1, 1.0))
    assert spec.delays == {"elevator": 0.01} and spec.sensor_delays == {"alpha": 0.02}
    assert parse_margins(None, MODEL) == MarginsSpec()


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"bogus": 1}, r"margins\.bogus: unknown key"),
        ({"requirements": {"gm": 6}}, r"margins\.requirements\.gm: unknown key"),
        ({"requirements": {"phase_margin_deg": 200}}, r"phase_margin_deg: got 200"),
        ({"disk_skew": 2.0}, r"margins\.disk_skew: got 2\.0, expected a number in \[-1, 1\]"),
        ({"actuators": {"rudder": {"type": "first_order", "time_constant": 0.1}}},
         r"margins\.actuators\.rudder: unknown input 'rudder'; expected one of \['elevator', 'aileron'\]"),
        ({"actuators": {"elevator": {"type": "first_order", "time_constant": 0.0}}},
         r"margins\.actuators\.elevator\.time_constant: got 0\.0, expected a number > 0"),
        ({"actuators": {"elevator": {"type": "first_order"}}}, r"elevator\.time_constant: missing"),
        ({"actuators": {"elevator": {"type": "third_order"}}}, r"elevator\.type: got 'third_order', expected one of"),
        ({"actuators": {"elevator": {"time_constant": 0.1}}}, r"elevator\.type: missing"),
        ({"actuators": {"aileron": {"type": "second_order", "natural_frequency": 69.1, "damping": 0.0}}},
         r"margins\.actuators\.aileron\.damping: got 0\.0, expected a number > 0"),
        ({"actuators": {"aileron": {"type": "second_order", "natural_frequency": 69.1, "damping": 0.7, "tau": 1}}},
         r"margins\.actuators\.aileron\.tau: unknown key"),
        ({"delays": {"elevator": -0.01}}, r"margins\.delays\.elevator: got -0\.01, expected a number >= 0"),
        ({"delays": {"flap": 0.01}}, r"margins\.delays\.flap: unknown input"),
        ({"sensors": {"theta": {"type": "first_order", "time_constant": 0.1}}},
         r"margins\.sensors\.theta: unknown state 'theta'; expected one of \['alpha', 'q'\]"),
        ({"sensor_delays": {"q": "fast"}}, r"margins\.sensor_delays\.q: got 'fast', expected a finite number"),
        ({"actuators": 3}, r"margins\.actuators: got 3, expected a table"),
    ],
)
def test_config_errors(raw, match):
    with pytest.raises(ConfigError, match=match):
        parse_margins(raw, MODEL)


# ---------------------------------------------------------------------------------------------
# Features narrower than the coarse grid (F-16 lateral loop, configs/f16.toml at xcg 0.35)
# ---------------------------------------------------------------------------------------------

# Five designed points of the lateral loop (aileron, rudder; beta, p, r) of a 40 x 40 run of
# configs/f16.toml without tuning, where the 120-frequency coarse grid once hid a feature: a
# |L| > 1 bump 3 % wide near the Dutch roll (rudder delay margin 0.53 s reported as 4.52 s), a
# phase crossing (output gain margin 27.8 dB reported as 40.7 dB), and two peaks of the
# multiloop bound under one peak of Osborne's (disk margin 0.614 reported as 0.631).
LATERAL = "data/f16_lateral_points.npz"
LAG = 0.0495  # s, the configs' first-order actuators


@pytest.fixture(scope="module")
def lateral():
    from pathlib import Path

    d = np.load(Path(__file__).parent / LATERAL)
    mats = [d[k] for k in ("A_p", "B_p", "C_p", "D_p", "K_I", "K_Px")]
    spec = MarginsSpec(actuators={k: Dynamics("first_order", time_constant=LAG) for k in d["inputs"]})
    return mats, list(d["inputs"]), list(d["states"]), spec


def ct_loops_lagged(A, B, C, D, KI, KPx):
    """Input and output loop transfer matrices with a first-order lag on every input."""
    n, m = B.shape
    P = ct.ss(A, B, np.eye(n), 0)
    K = ct.ss(-D @ KI, C - D @ KPx, -KI, -KPx)
    act = ct.ss(-np.eye(m) / LAG, np.eye(m) / LAG, np.eye(m), 0)
    return -(K * P * act), -(P * act * K)


@pytest.mark.parametrize("i", [0, 1], ids=["delay-margin-bump", "hidden-phase-crossing"])
def test_crossings_between_coarse_samples_match_python_control(lateral, i):
    mats, inputs, states, spec = lateral
    res = compute_margins(*(x[i : i + 1] for x in mats), inputs, states, spec)
    L_in, L_out = ct_loops_lagged(*(x[i] for x in mats))
    for pre, L, q in (("input", L_in, 2), ("output", L_out, 3)):
        for ch in range(q):
            lower, upper, pm, wgc, delay = ct_margins(loop_at_a_time(L, ch))
            # python-control: crossings from polynomial roots (as in test_against_python_control)
            assert getattr(res, f"{pre}_gm_lower_db")[0, ch] == pytest.approx(lower, rel=1e-6, abs=1e-6)
            assert getattr(res, f"{pre}_gm_upper_db")[0, ch] == pytest.approx(upper, rel=1e-6, abs=1e-6)
            assert getattr(res, f"{pre}_pm_deg")[0, ch] == pytest.approx(pm, rel=1e-6)
            assert getattr(res, f"{pre}_delay_margin_s")[0, ch] == pytest.approx(delay, rel=1e-6)


def _optimized_bound_peaks(S, lo: float, hi: float, q: int = 3, samples: int = 121) -> list[float]:
    """Local maxima over ``[lo, hi]`` rad/s of ``inf_D sigma_max(D (S - I/2) D^-1)`` (q x q), by
    scipy alone: Nelder-Mead on log D (numpy's SVD) on log-spaced frequencies, warm-started
    along them, then Brent's bounded search in log w around each sampled local maximum."""
    from scipy.optimize import minimize, minimize_scalar

    x = [np.zeros(q - 1)]

    def bound(w: float, tol: tuple[float, float] = (1e-10, 1e-14)) -> float:
        Mk = S(1j * w) - 0.5 * np.eye(q)

        def f(y):
            d = np.exp(np.r_[0.0, y])
            return np.linalg.norm(d[:, None] * Mk / d[None, :], 2)

        r = minimize(f, x[0], method="Nelder-Mead", options={"xatol": tol[0], "fatol": tol[1], "maxiter": 8000})
        x[0] = r.x
        return float(r.fun)

    # the samples only locate the local maxima (to ~1e-8 relative, far inside the gaps between
    # them); every peak's value is then found at the full tolerances
    t = np.linspace(np.log(lo), np.log(hi), samples)
    vals = np.array([bound(np.exp(tk), (1e-5, 1e-9)) for tk in t])
    peaks = []
    for k in np.nonzero((vals[1:-1] > vals[:-2]) & (vals[1:-1] > vals[2:]))[0] + 1:
        r = minimize_scalar(lambda tt: -bound(np.exp(tt)), bounds=(t[k - 1], t[k + 1]), method="bounded",
                            options={"xatol": 1e-9})
        peaks.append(max(-r.fun, bound(np.exp(t[k]))))
    return peaks


# (point, coarse frequencies): 2, two peaks of the optimized bound (1.40 and 1.86 rad/s) under
# one of Osborne's; 5, two peaks within 2e-4 of each other, the higher between coarse samples
# (once reported 1.8e-4 optimistic); 6, on a 480-frequency grid Osborne's peak sits several grid
# steps from the optimized one (once 2.5e-5 optimistic).
@pytest.mark.parametrize("i, n_freq", [(2, 120), (5, 120), (6, 480)], ids=["two-peaks", "twin-peaks", "walk"])
def test_multiloop_peak_is_the_highest_of_two(lateral, i, n_freq):
    """The 3-loop multiloop disk margin against an independent scipy search of both peaks of the
    optimized D-scaled bound: within 1e-8 relative (the oracle's Nelder-Mead and Brent
    tolerances; measured 1e-10), never optimistic beyond that."""
    mats, inputs, states, spec = lateral
    res = compute_margins(*(x[i : i + 1] for x in mats), inputs, states, spec, n_frequencies=n_freq)
    _, L_out = ct_loops_lagged(*(x[i] for x in mats))
    S = ct.feedback(ct.ss([], [], [], np.eye(3)), L_out)
    peaks = _optimized_bound_peaks(lambda s: np.asarray(S(s)), 1.2, 2.2)
    assert len(peaks) == 2  # the two peaks the coarse search has to tell apart
    ours = 1.0 / res.multiloop_output_disk_margin[0]
    assert ours == pytest.approx(max(peaks), rel=1e-8)


def test_four_loop_multiloop_margin_against_scipy():
    """Four loops at the output break point (beta, p, r, phi; a roll-angle loop of the F-16): the
    optimized bound's peak against the independent scipy search over 1e-2..1e2 rad/s."""
    from pathlib import Path

    d = np.load(Path(__file__).parent / "data/f16_lateral4_point.npz")
    mats = [d[k] for k in ("A_p", "B_p", "C_p", "D_p", "K_I", "K_Px")]
    spec = MarginsSpec(actuators={k: Dynamics("first_order", time_constant=LAG) for k in d["inputs"]})
    res = compute_margins(*mats, list(d["inputs"]), list(d["states"]), spec)
    _, L_out = ct_loops_lagged(*(x[0] for x in mats))
    S = ct.feedback(ct.ss([], [], [], np.eye(4)), L_out)
    peaks = _optimized_bound_peaks(lambda s: np.asarray(S(s)), 1e-2, 1e2, q=4, samples=161)
    assert 1.0 / res.multiloop_output_disk_margin[0] == pytest.approx(max(peaks), rel=1e-8)


def test_multiloop_input_peak_off_the_coarse_maximum(lateral):
    """2 x 2 (exact mu by brute force, as in test_multiloop_input_matches_brute_force_mu): the
    supremum sits at a sampled local maximum other than the highest sample."""
    mats, inputs, states, spec = lateral
    i = 3
    res = compute_margins(*(x[i : i + 1] for x in mats), inputs, states, spec)
    L_in, _ = ct_loops_lagged(*(x[i] for x in mats))
    S = ct.feedback(ct.ss([], [], [], np.eye(2)), L_in)
    Q = np.exp(1j * np.linspace(0, 2 * np.pi, 1441))

    def brute_mu(w):  # max over theta of rho(M diag(1, e^{j theta})), per frequency
        M = np.moveaxis(S(1j * w), -1, 0) - 0.5 * np.eye(2)
        tr = M[:, None, 0, 0] + M[:, None, 1, 1] * Q
        det = (M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0])[:, None] * Q
        disc = np.sqrt(tr**2 - 4 * det)
        return (np.maximum(np.abs(tr + disc), np.abs(tr - disc)) / 2).max(axis=1)

    # 200/decade, then 4,000/decade over two coarse steps either side of every local maximum
    # within 10 % of the highest (denser there than the 8,001 points over four decades it replaces)
    w = np.logspace(-2, 2, 801)
    coarse = brute_mu(w)
    peaks = [k for k in range(1, len(w) - 1) if coarse[k] >= coarse[k - 1] and coarse[k] >= coarse[k + 1]
             and coarse[k] >= 0.9 * coarse.max()]
    assert len(peaks) >= 2  # the case: more than one candidate peak
    mu = max(coarse.max(), *(brute_mu(np.logspace(np.log10(w[k - 2]), np.log10(w[min(k + 2, len(w) - 1)]), 81)).max()
                             for k in peaks))
    ours = 1.0 / res.multiloop_input_disk_margin[0]
    # Osborne is exact for 2 x 2; the sampled brute force (4000/decade at the peaks, 0.25 deg) sits below
    assert ours >= mu * (1 - 1e-9)
    assert ours == pytest.approx(mu, rel=1e-5)
