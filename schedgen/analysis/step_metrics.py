"""Step-response metrics of sampled responses, batched over any leading dimensions (pure numpy).

One definition shared by the tuner (linear closed loop, :mod:`schedgen.design.tune`) and the
simulator (nonlinear aircraft), so that "rise time" and "tracking error" mean the same thing
wherever schedgen reports them. Every function takes samples on the last axis, times ``t`` of the
same length (increasing, common to the batch), the step's start time ``t0`` and its amplitude.
Responses are deviations from the pre-step value (trim) in the command's units.

Definitions (``a`` the step amplitude, ``y`` the response, ``y_ref`` the reference model's):

* **rise time** — ``t_90 - t_10``, the first times ``y / a`` reaches 0.1 and 0.9 (the 10–90 %
  rise time of the step), linearly interpolated between samples. NaN if ``y / a`` never reaches
  0.9 within the samples (too slow, or the wrong sign).
* **overshoot** — ``max(y / a) - 1`` clipped at 0: the peak beyond the step, as a fraction of it.
* **settling time** — the last time ``|y / a - 1| > band`` (default 2 %), measured from ``t0``;
  0 if never outside, NaN if still outside at the last sample.
* **steady-state error** — ``(a - y[-1]) / a`` at the last sample.
* **tracking error, peak** — ``max |y - y_ref| / |a|`` (the model-following error, issue 10).
* **tracking error, rms** — ``sqrt(mean((y - y_ref)^2)) / |a|`` over ``t >= t0``.
* **peak per unit command** — ``max |u| / |a|`` (e.g. surface activity for a unit command).

The reference model's own rise time is :func:`rise_time` applied to ``y_ref``; the tuner's goal
``rise_time_ratio`` is ``rise_time(y) / rise_time(y_ref)``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "rise_time",
    "overshoot",
    "settling_time",
    "steady_state_error",
    "tracking_error_peak",
    "tracking_error_rms",
    "peak_per_unit",
]


def _normalized(y: np.ndarray, amplitude: np.ndarray | float) -> np.ndarray:
    a = np.asarray(amplitude, dtype=float)
    return np.asarray(y, dtype=float) / a[..., None]


def _first_crossing(t: np.ndarray, z: np.ndarray, level: float) -> np.ndarray:
    """First time ``z`` reaches ``level`` (upward), linearly interpolated; NaN if never."""
    above = z >= level
    k = np.argmax(above, axis=-1)
    hit = np.take_along_axis(above, k[..., None], axis=-1)[..., 0]
    km = np.maximum(k - 1, 0)
    z0 = np.take_along_axis(z, km[..., None], axis=-1)[..., 0]
    z1 = np.take_along_axis(z, k[..., None], axis=-1)[..., 0]
    t0, t1 = t[km], t[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(z1 > z0, (level - z0) / (z1 - z0), 0.0)
    out = np.where(k == 0, t[0], t0 + np.clip(frac, 0.0, 1.0) * (t1 - t0))
    return np.where(hit, out, np.nan)


def rise_time(t: np.ndarray, y: np.ndarray, amplitude: np.ndarray | float, low: float = 0.1, high: float = 0.9) -> np.ndarray:
    """10–90 % rise time of a step response (s).

    Parameters
    ----------
    t : numpy.ndarray
        ``(T,)`` sample times, s.
    y : numpy.ndarray
        ``(..., T)`` response as deviation from its pre-step value.
    amplitude : float or numpy.ndarray
        Step amplitude, broadcastable to ``y.shape[:-1]`` (nonzero).
    low, high : float
        Fractions of the step that start and end the rise.

    Returns
    -------
    numpy.ndarray
        ``(...)`` rise time ``t_high - t_low``; NaN where ``y / amplitude`` never reaches ``high``.
    """
    t = np.asarray(t, dtype=float)
    z = _normalized(y, amplitude)
    return _first_crossing(t, z, high) - _first_crossing(t, z, low)


def overshoot(y: np.ndarray, amplitude: np.ndarray | float) -> np.ndarray:
    """``max(y / a) - 1`` clipped at 0 (fraction of the step)."""
    return np.maximum(np.nanmax(_normalized(y, amplitude), axis=-1, initial=-np.inf) - 1.0, 0.0)


def settling_time(t: np.ndarray, y: np.ndarray, amplitude: np.ndarray | float, t0: float = 0.0, band: float = 0.02) -> np.ndarray:
    """Time after ``t0`` of the last sample with ``|y / a - 1| > band``; NaN if outside at the end."""
    t = np.asarray(t, dtype=float)
    out = ~(np.abs(_normalized(y, amplitude) - 1.0) <= band)  # a non-finite sample counts as outside
    out &= t >= t0
    T = out.shape[-1]
    last = T - 1 - np.argmax(out[..., ::-1], axis=-1)
    any_out = out.any(axis=-1)
    settle = np.where(any_out, t[np.minimum(last + 1, T - 1)] - t0, 0.0)
    return np.where(any_out & (last == T - 1), np.nan, settle)


def steady_state_error(y: np.ndarray, amplitude: np.ndarray | float) -> np.ndarray:
    """``(a - y[-1]) / a`` at the last sample (fraction of the step)."""
    return 1.0 - _normalized(y, amplitude)[..., -1]


def tracking_error_peak(y: np.ndarray, y_ref: np.ndarray, amplitude: np.ndarray | float) -> np.ndarray:
    """``max_t |y - y_ref| / |a|``: peak model-following error as a fraction of the step."""
    return np.max(np.abs(np.asarray(y) - np.asarray(y_ref)), axis=-1) / np.abs(np.asarray(amplitude, dtype=float))


def tracking_error_rms(t: np.ndarray, y: np.ndarray, y_ref: np.ndarray, amplitude: np.ndarray | float, t0: float = 0.0) -> np.ndarray:
    """``sqrt(mean_{t >= t0} (y - y_ref)^2) / |a|`` (samples weighted equally)."""
    sel = np.asarray(t) >= t0
    e = (np.asarray(y) - np.asarray(y_ref))[..., sel]
    return np.sqrt(np.mean(e * e, axis=-1)) / np.abs(np.asarray(amplitude, dtype=float))


def peak_per_unit(u: np.ndarray, amplitude: np.ndarray | float) -> np.ndarray:
    """``max_t |u| / |a|``: e.g. peak surface deflection per unit command."""
    return np.max(np.abs(np.asarray(u)), axis=-1) / np.abs(np.asarray(amplitude, dtype=float))
