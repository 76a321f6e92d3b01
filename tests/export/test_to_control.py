"""python-control interop: ``Schedule.to_control`` at a flight condition.

Oracles: the closed loop's step response from python-control against an expm-based step of the
closed loop assembled here from the stored matrices (an independent computation); the
loop-at-a-time responses against the margins stage's phase margin and crossover frequency at a
node; the reference model's unit DC gain (a theorem: 30.6 reference models have unity DC gain).
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import scipy.linalg

from schedgen.errors import LookupError_
from schedgen.schedule.lookup import open_schedule


@pytest.fixture(scope="module")
def sched(small_schedule):
    return open_schedule(small_schedule)


def _expm_step(A, B, C, D, t):
    """y(t) for a unit step on every input at once: augmented expm, exact for LTI systems."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    out = []
    for tk in t:
        E = scipy.linalg.expm(M * tk)
        x = E[:n, n:] @ np.ones(m)
        out.append(C @ x + D @ np.ones(m))
    return np.array(out)


def test_closed_loop_step_matches_independent_expm(sched):
    import control as ct

    point = {"altitude": 10000.0, "airspeed": 450.0}  # between nodes: interpolated gains and plant
    cm = sched.to_control("lateral", **point)
    # assemble the closed loop here from the stored node matrices, interpolated bilinearly by hand
    with h5py.File(sched.path) as f:
        g = f["design/lateral"]
        alt, spd = f["altitude"][()], f["airspeed"][()]
        i, j = np.searchsorted(alt, point["altitude"]) - 1, np.searchsorted(spd, point["airspeed"]) - 1
        ta = (point["altitude"] - alt[i]) / (alt[i + 1] - alt[i])
        ts = (point["airspeed"] - spd[j]) / (spd[j + 1] - spd[j])

        def interp(k):
            a = g[k][()]
            return ((1 - ta) * (1 - ts) * a[i, j] + ta * (1 - ts) * a[i + 1, j] + (1 - ta) * ts * a[i, j + 1]
                    + ta * ts * a[i + 1, j + 1])

        Ap, Bp, Cp, Dp, KI, KPx, KPr, Ar, Br, Cr, Dr = (interp(k) for k in (
            "A_p", "B_p", "C_p", "D_p", "K_I", "K_Px", "K_Pxref", "A_ref", "B_ref", "C_ref", "D_ref"))
    n, m, p, nr = Ap.shape[0], Bp.shape[1], Cp.shape[0], Ar.shape[0]
    # x = (x_p, e, x_ref); u = -K_Px x_p - K_I e - K_Pxref x_ref
    K = np.hstack([KPx, KI, KPr])
    Aol = np.zeros((n + p + nr, n + p + nr))
    Aol[:n, :n] = Ap
    Aol[n:n + p, :n] = Cp
    Aol[n:n + p, n + p:] = -Cr
    Aol[n + p:, n + p:] = Ar
    Bu = np.vstack([Bp, Dp, np.zeros((nr, m))])
    Acl = Aol - Bu @ K
    Br_full = np.vstack([np.zeros((n, p)), -Dr, Br])
    Ccl = np.hstack([Cp, np.zeros((p, p + nr))]) - Dp @ K
    t = np.linspace(0.0, 4.0, 41)
    ours = _expm_step(Acl, Br_full, Ccl, np.zeros((p, p)), t)
    resp = ct.step_response(cm.closed_loop, T=t)
    y_names = list(cm.closed_loop.output_labels)
    theirs = sum(resp.outputs[[y_names.index(y) for y in cm.outputs], k, :] for k in range(p)).T
    # both exact LTI solutions (expm vs python-control's discretization of the same system): agree to
    # round-off scaled by the response size
    np.testing.assert_allclose(theirs, ours, rtol=1e-7, atol=1e-9 * np.abs(ours).max())
    # the reference model reaches unity DC gain and the loop tracks it (integral action)
    np.testing.assert_allclose(ct.dcgain(cm.reference), np.eye(p), atol=1e-9)
    np.testing.assert_allclose(ct.dcgain(cm.closed_loop)[:p, :p], np.eye(p), atol=1e-7)


def test_loop_at_a_time_matches_margins_stage(sched):
    """At a node, |L_i(j w_c)| = 1 and angle(-L_i) = PM at the margins stage's crossover."""
    from schedgen.analysis.margins import compute_margins
    from schedgen.analysis.margins.spec import MarginsSpec
    from schedgen.schedule.control import loop_at_a_time

    cm = sched.to_control("pitch", altitude=20000.0, airspeed=550.0)
    spec = MarginsSpec()
    res = compute_margins(cm.A_p[None], cm.B_p[None], cm.C_p[None], cm.D_p[None], cm.gains.K_I[None],
                          cm.gains.K_Px[None], list(cm.gains.inputs), list(cm.gains.states), spec)
    wc, pm = res.input_crossover_rad_s[0, 0], res.input_pm_deg[0, 0]
    L = loop_at_a_time(cm, np.array([wc]), spec)[0, 0]
    assert abs(L) == pytest.approx(1.0, abs=1e-8)
    assert np.degrees(np.angle(-L)) == pytest.approx(pm, abs=1e-6)


def test_to_control_errors(sched):
    with pytest.raises(LookupError_, match="no loop 'yaw'"):
        sched.to_control("yaw", altitude=0.0, airspeed=350.0)
    with pytest.raises(LookupError_, match="no design"):
        sched.to_control("pitch", altitude=40000.0, airspeed=150.0)
    from schedgen.schedule.gains import HoleFilledWarning

    with pytest.warns(HoleFilledWarning):
        cm = sched.to_control("pitch", altitude=40000.0, airspeed=150.0, holes="nearest")
    assert np.isfinite(cm.A_p).all()


def test_gain_margin_failures_name_their_frequency(sched):
    """A gain-margin failure's frequency is a phase crossover: there L_i (independently evaluated
    here) is real and negative and -20 log10 |L_i| is the reported margin; PM failures name the
    gain crossover."""
    from schedgen.analysis.margins import compute_margins
    from schedgen.analysis.margins.spec import MarginsSpec, Requirements

    spec = MarginsSpec(requirements=Requirements(40.0, 89.0))  # strict: the margins fail
    checked = set()
    for loop, point in (("pitch", dict(altitude=0.0, airspeed=150.0)), ("pitch", dict(altitude=10000.0, airspeed=550.0)),
                        ("lateral", dict(altitude=0.0, airspeed=150.0))):
        cm = sched.to_control(loop, **point)
        g = cm.gains
        res = compute_margins(cm.A_p[None], cm.B_p[None], cm.C_p[None], cm.D_p[None], g.K_I[None], g.K_Px[None],
                              list(g.inputs), list(g.states), spec)
        checked |= _check_failure_frequencies(cm, spec, [f for f in res.failures if f.break_point == "input"])
    # no DC gain margin at these square loops: with the measured output's feedthrough on the plant
    # side, every input channel's loop (others closed) has the integrators' |L_i(0)| = inf
    assert checked == {"pm_deg", "gm_lower_db"}


def _check_failure_frequencies(cm, spec, fails):
    from schedgen.schedule.control import loop_at_a_time

    checked = set()
    for f in fails:
        assert np.isfinite(f.frequency_rad_s), f
        assert "rad/s" in str(f)
        if f.frequency_rad_s == 0.0:
            checked.add(f.quantity + " at DC")
            continue
        L = loop_at_a_time(cm, np.array([f.frequency_rad_s]), spec)[0, list(cm.gains.inputs).index(f.channel)]
        if f.quantity == "pm_deg":
            assert abs(L) == pytest.approx(1.0, abs=1e-8)
        else:
            assert abs(L.imag) <= 1e-6 * abs(L) and L.real < 0
            assert -20 * np.log10(abs(L)) == pytest.approx(f.value, abs=1e-7)
        checked.add(f.quantity)
    return checked
