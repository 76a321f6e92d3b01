"""Margins of a loop whose regulated output has a feedthrough (``nz``: ``D_p != 0``).

The law integrates the *measured* output ``y = C_p x + D_p u_a``, ``u_a`` the surface position
after the actuator and the delay (what ``schedgen simulate`` flies and the tuner's closed loop
models). So the feedthrough belongs to the plant side of the input break point. Before the fix
the margins put it on the controller side (``D_p u_c``, the command): with a 0.05 s actuator and
a 20 ms delay this short-period plant's input phase margin was reported as 36.6 deg where the
loop flown has 21.7 deg (51.2 for 38.8 without the delay); on the bundled F-16's pitch loop the
error was 2-6 deg the other way.

Oracles: python-control's ``stability_margins`` on the loop assembled here with ``ss``
interconnections (plant with outputs ``(x, y)``, actuator, controller from ``(x, y)``), and a
dense numpy frequency sweep refined with ``brentq`` where a delay makes the loop irrational.
"""

from __future__ import annotations

import types

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import brentq

from schedgen.analysis.margins import Dynamics, MarginsSpec, compute_margins

TAU, DELAY = 0.05, 0.02
A = np.array([[-1.2, 0.95], [-6.0, -1.4]])  # alpha, q: a short period
B = np.array([[-0.12], [-14.0]])  # elevator
C = np.array([[16.0, 0.0]])  # nz per alpha
D = np.array([[-1.9]])  # nz per elevator: the feedthrough


@pytest.fixture(scope="module")
def gains():
    """LQR PI gains from scipy's CARE on the servo system (x, e_yI), B~ = [B; D]."""
    At = np.block([[A, np.zeros((2, 1))], [C, np.zeros((1, 1))]])
    Bt = np.vstack([B, D])
    R = np.array([[1.0]])
    P = sla.solve_continuous_are(At, Bt, np.diag([1.0, 1.0, 3.0]), R)
    K = np.linalg.solve(R, Bt.T @ P)
    return K[:, 2:], K[:, :2]  # K_I, K_Px


def _margins(gains, spec):
    KI, KPx = gains
    return compute_margins(A[None], B[None], C[None], D[None], KI[None], KPx[None], ["elev"], ["alpha", "q"], spec)


def _loop_response(gains, w, delay=0.0):
    """L_I(jw) = -K(jw) G(jw) a(jw): controller [-K_Px, -K_I/s] on the measured (x, y)."""
    KI, KPx = gains
    s = 1j * np.asarray(w, float)
    a = np.exp(-s * delay) / (TAU * s + 1.0)
    X = np.array([np.linalg.solve(sk * np.eye(2) - A, B)[:, 0] for sk in s])  # (F, 2)
    Y = X @ C.T[:, 0] + D[0, 0]
    return (KPx[0] @ X.T + KI[0, 0] * Y / s) * a  # minus the controller's minus signs


def test_input_margins_match_python_control(gains):
    KI, KPx = gains
    plant = ct.ss(A, B, np.vstack([np.eye(2), C]), np.vstack([np.zeros((2, 1)), D]))
    act = ct.tf([1.0], [TAU, 1.0])
    ctrl = ct.ss(np.zeros((1, 1)), np.hstack([np.zeros((1, 2)), np.eye(1)]), -KI, np.hstack([-KPx, np.zeros((1, 1))]))
    L = -ctrl * plant * act
    gm, pm, _, _, wgc, _ = ct.stability_margins(L)
    res = _margins(gains, MarginsSpec(actuators={"elev": Dynamics("first_order", time_constant=TAU)}))
    # both exact evaluations of one rational loop (crossings refined to rounding): 1e-6 relative
    assert res.input_pm_deg[0, 0] == pytest.approx(pm, rel=1e-6)
    assert 38.0 < pm < 39.5
    assert res.input_crossover_rad_s[0, 0] == pytest.approx(wgc, rel=1e-6)
    assert np.isinf(gm) and np.isinf(res.input_gm_upper_db[0, 0]) and np.isneginf(res.input_gm_lower_db[0, 0])
    assert np.linalg.eigvals(ct.ss(ct.feedback(L, 1)).A).real.max() < 0 and res.stable[0] == 1


def test_input_margins_with_delay_match_a_direct_sweep(gains):
    spec = MarginsSpec(actuators={"elev": Dynamics("first_order", time_constant=TAU)}, delays={"elev": DELAY})
    res = _margins(gains, spec)
    w = np.logspace(-2, 3, 20001)
    mag = np.abs(_loop_response(gains, w, DELAY))
    k = np.flatnonzero(np.diff(np.sign(mag - 1.0)))
    assert k.size == 1  # one gain crossover
    wc = brentq(lambda x: abs(_loop_response(gains, [x], DELAY)[0]) - 1.0, w[k[0]], w[k[0] + 1], xtol=1e-14)
    pm = np.degrees(np.angle(-_loop_response(gains, [wc], DELAY)[0]))
    assert res.input_crossover_rad_s[0, 0] == pytest.approx(wc, rel=1e-7)
    assert res.input_pm_deg[0, 0] == pytest.approx(pm, abs=1e-6)
    assert 21.0 < pm < 22.5
    # the upper gain margin at the phase crossover (Im L = 0, Re L < 0), as -20 log10 |L|
    Lw = _loop_response(gains, w, DELAY)
    k = np.flatnonzero((np.diff(np.sign(Lw.imag)) != 0) & (Lw.real[:-1] < 0))
    wp = brentq(lambda x: _loop_response(gains, [x], DELAY)[0].imag, w[k[0]], w[k[0] + 1], xtol=1e-14)
    gm = -20 * np.log10(abs(_loop_response(gains, [wp], DELAY)[0]))
    assert res.input_gm_upper_db[0, 0] == pytest.approx(gm, abs=1e-6)


def test_output_margins_close_the_feedthrough_on_the_plant_side(gains):
    """Broken at a measured state, the other state and the u_a -> D_p path closed: the law
    forms y from the measured states and the surface positions, ``C_p x_m + D_p u_a``."""
    KI, KPx = gains
    spec = MarginsSpec(actuators={"elev": Dynamics("first_order", time_constant=TAU)})
    res = _margins(gains, spec)
    for i in range(2):
        wc = res.output_crossover_rad_s[0, i]
        s = 1j * wc
        a = 1.0 / (TAU * s + 1.0)
        Gx = np.linalg.solve(s * np.eye(2) - A, B) * a  # measured states per commanded input
        Kx, Ku = -KPx - KI @ C / s, -KI @ D / s  # u_c = Kx x_m + Ku u_a
        Keff = np.linalg.solve(np.eye(1) - Ku * a, Kx)  # the u_a path closed: x_m -> u_c
        Lo = -Gx @ Keff  # output loop transfer (negative-feedback sign)
        S = np.linalg.inv(np.eye(2) + Lo)
        Li = 1.0 / S[i, i] - 1.0
        assert abs(Li) == pytest.approx(1.0, abs=1e-8)
        assert np.degrees(np.angle(-Li)) == pytest.approx(res.output_pm_deg[0, i], abs=1e-6)


def test_loop_at_a_time_and_tuning_screen_see_the_same_loop(gains):
    """``schedule.control.loop_at_a_time`` (Bode/Nichols plots) and the tuner's margin screen."""
    from schedgen.design.tune import (
        SCREEN_W,
        _margin_ratio,
        actuator_response,
        plant_response,
    )
    from schedgen.schedule.control import loop_at_a_time

    KI, KPx = gains
    spec = MarginsSpec(actuators={"elev": Dynamics("first_order", time_constant=TAU)}, delays={"elev": DELAY})
    res = _margins(gains, spec)
    g = types.SimpleNamespace(K_I=KI, K_Px=KPx, inputs=["elev"], states=["alpha", "q"])
    models = types.SimpleNamespace(gains=g, A_p=A, B_p=B, C_p=C, D_p=D)
    w = np.array([res.input_crossover_rad_s[0, 0], 3.7])
    np.testing.assert_allclose(loop_at_a_time(models, w, spec)[:, 0], _loop_response(gains, w, DELAY), rtol=1e-12)
    H = plant_response(A[None], B[None], ["elev"], ["alpha", "q"], spec)
    ratio = _margin_ratio(H, C[None], D[None], KI[None], KPx[None], spec, actuator_response(["elev"], spec))[0]
    exact = max(45.0 / abs(res.input_pm_deg[0, 0]), 45.0 / np.abs(res.output_pm_deg[0]).min(),
                6.0 / res.input_gm_upper_db[0, 0], 6.0 / np.abs(res.output_gm_upper_db[0]).min())
    assert SCREEN_W.size == 80
    # the screen interpolates crossings linearly on its 80-point grid: within 1 % here
    assert ratio == pytest.approx(exact, rel=0.01)
