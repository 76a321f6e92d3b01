"""Step metrics against closed-form responses (first- and second-order systems)."""

import numpy as np
import pytest

from schedgen.analysis import step_metrics as sm

T = np.linspace(0.0, 20.0, 20001)  # dt = 1 ms: linear interpolation error ~dt^2 y'' << 1e-5 s


def first_order(tau, t=T):
    return 1.0 - np.exp(-t / tau)


def second_order(w, z, t=T):
    wd = w * np.sqrt(1 - z * z)
    return 1.0 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t))


def test_rise_time_of_first_order_is_tau_ln9():
    taus = np.array([0.5, 1.0, 2.0])
    y = np.stack([first_order(tau) for tau in taus])
    # theorem: 1 - exp(-t/tau) = 0.1, 0.9  ->  t_90 - t_10 = tau ln 9
    np.testing.assert_allclose(sm.rise_time(T, y, 1.0), taus * np.log(9.0), rtol=1e-6)


def test_amplitude_sign_and_scale():
    y = first_order(1.0)
    assert sm.rise_time(T, -3.0 * y, -3.0) == pytest.approx(np.log(9.0), rel=1e-6)
    assert sm.peak_per_unit(-3.0 * y, -3.0) == pytest.approx(y.max(), rel=1e-12)


def test_never_reaching_90_percent_is_nan():
    assert np.isnan(sm.rise_time(T, 0.85 * first_order(1.0), 1.0))
    assert np.isnan(sm.rise_time(T, first_order(100.0), 1.0))  # too slow for the window


def test_overshoot_of_second_order():
    z = 0.3
    y = second_order(2.0, z)
    # theorem: peak overshoot exp(-pi z / sqrt(1 - z^2))
    assert sm.overshoot(y, 1.0) == pytest.approx(np.exp(-np.pi * z / np.sqrt(1 - z * z)), rel=1e-5)
    assert sm.overshoot(first_order(1.0), 1.0) == 0.0


def test_settling_time_of_first_order():
    # |y - 1| = exp(-t / tau) <= 0.02  from  t = tau ln 50 on
    assert sm.settling_time(T, first_order(1.0), 1.0) == pytest.approx(np.log(50.0), abs=2e-3)
    assert np.isnan(sm.settling_time(T, first_order(10.0), 1.0))  # still outside at the end


def test_tracking_error_of_a_delayed_copy():
    tau, d = 0.5, 0.1
    y_ref = first_order(tau)
    y = np.where(T >= d, first_order(tau, T - d), 0.0)
    # max_t |y_ref(t) - y_ref(t - d)| = 1 - exp(-d / tau), reached at t = d
    assert sm.tracking_error_peak(y, y_ref, 1.0) == pytest.approx(1.0 - np.exp(-d / tau), rel=1e-9)
    rms = sm.tracking_error_rms(T, y, y_ref, 1.0)
    assert 0.0 < rms < sm.tracking_error_peak(y, y_ref, 1.0)


def test_batched_shapes_and_steady_state():
    y = np.stack([[first_order(0.5), 0.5 * first_order(0.5)]] * 3)  # (3, 2, T)
    assert sm.rise_time(T, y, 1.0).shape == (3, 2)
    np.testing.assert_allclose(sm.steady_state_error(y, 1.0), [[0.0, 0.5]] * 3, atol=1e-12)
