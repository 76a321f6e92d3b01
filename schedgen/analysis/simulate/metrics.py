"""Step-response and envelope metrics of a flown scenario, vectorized over points.

For each commanded regulated output the metrics are measured on its *first command window*
(:attr:`~.spec.Signal.first_window`: from the first signal's start to the end of its first level
— a step's whole remaining flight, a pulse's or doublet's first width — clipped to the duration)
with amplitude ``A`` (that level), on the output as a deviation from trim ``y = e + y_ref``:

* ``rise_time``: 10 % to 90 % of ``A`` (first crossings, linear interpolation between samples);
  ``reference_rise_time`` the same on the reference model's output ``y_ref``;
* ``overshoot``: ``max(0, max(y sign A) / |A| - 1)`` over the window;
* ``settling_time``: from the window start to the last exit from the ``|y - A| <= 0.02 |A|`` band
  (NaN if still outside at the window's end);
* ``steady_state_error``: ``y - A`` at the window's end (output unit);
* ``tracking_error_peak``, ``tracking_error_rms``: ``max |e|`` and ``rms(e)`` over the whole flight,
  divided by ``|A|``;

for every regulated output ``peak_error`` = ``max |e|`` (output unit: shows coupling into outputs
not commanded); per model input ``saturation_time`` (s with the law's command limited or the
input at a position limit); per model state ``state_min``, ``state_max``.
``meets_requirements``: completed and, for every commanded output, ``rise_time <= ratio *
reference_rise_time`` and ``tracking_error_peak <= tracking_error`` (a NaN rise time fails).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from schedgen.analysis import step_metrics as sm

__all__ = ["METRICS", "SETTLING_BAND", "compute_metrics"]

#: Settling band, fraction of |A|.
SETTLING_BAND: float = 0.02

#: name -> (dimension: "regulated_output" | "input" | "state" | None, unit kind, long name).
#: Unit kind: "output" (the output's unit), "1", "s", "state", "input", "" (strings).
METRICS: dict[str, tuple[str | None, str, str]] = {
    "rise_time": ("regulated_output", "s", "10-90 % rise time of the output's first command window"),
    "reference_rise_time": ("regulated_output", "s", "10-90 % rise time of the reference model's output"),
    "overshoot": ("regulated_output", "1", "overshoot beyond the command amplitude, fraction of |amplitude|"),
    "settling_time": ("regulated_output", "s", "time to stay within 2 % of the amplitude (NaN: not settled)"),
    "steady_state_error": ("regulated_output", "output", "output minus amplitude at the end of the first command window"),
    "tracking_error_peak": ("regulated_output", "1", "peak |y - y_ref| over the flight / |amplitude|"),
    "tracking_error_rms": ("regulated_output", "1", "rms of y - y_ref over the flight / |amplitude|"),
    "peak_error": ("regulated_output", "output", "peak |y - y_ref| over the flight (also for outputs not commanded)"),
    "amplitude": ("regulated_output", "output", "amplitude of the first command window (0: not commanded)"),
    "saturation_time": ("input", "s", "time the input was limited (law's command limited or surface at a position limit)"),
    "state_min": ("state", "state", "smallest value of the state during the flight"),
    "state_max": ("state", "state", "largest value of the state during the flight"),
    "flown": (None, "1", "1 where the point was flown (it trims and has a design)"),
    "completed": (None, "1", "1 where the flight reached the end of the scenario"),
    "stop_time": (None, "s", "when the flight stopped (NaN if completed or not flown)"),
    "used_filled_hole": (None, "1", "1 where a gain lookup used a hole filled from the nearest designed node"),
    "left_grid": (None, "1", "1 where the flight condition left the grid (lookups clamped onto it)"),
    "meets_requirements": (None, "1", "1 where the flight completed and met the scenario's requirements"),
    "reason": (None, "", "why the flight stopped, was not flown, or which requirement it misses ('' if it passes)"),
}


def _window_metrics(t: np.ndarray, y: np.ndarray, yr: np.ndarray, e: np.ndarray, ts: float, te: float, A: float) -> dict[str, np.ndarray]:
    N, K = y.shape
    k0 = int(np.searchsorted(t, ts - 1e-12))
    k1 = int(min(np.searchsorted(t, te - 1e-12) - 1, K - 1)) if np.isfinite(te) else K - 1
    k1 = max(k1, k0)
    a = abs(A)
    out: dict[str, np.ndarray] = {}
    if a == 0 or k0 >= K:  # no command, or a window that opens after the last sample: nothing to measure
        nan = np.full(N, np.nan)
        return {k: nan.copy() for k in ("rise_time", "reference_rise_time", "overshoot", "settling_time",
                                        "steady_state_error", "tracking_error_peak", "tracking_error_rms")}
    # the first command window, measured with the shared definitions of schedgen.analysis.step_metrics
    # (the tuner's linear metrics use the same functions)
    w = slice(k0, k1 + 1)
    out["rise_time"] = sm.rise_time(t[w], y[:, w], A)
    out["reference_rise_time"] = sm.rise_time(t[w], yr[:, w], A)
    out["overshoot"] = sm.overshoot(y[:, w], A)
    out["settling_time"] = sm.settling_time(t[w], y[:, w], A, t0=ts, band=SETTLING_BAND)
    out["steady_state_error"] = y[:, k1] - A
    fin = np.isfinite(e)
    out["tracking_error_peak"] = np.nanmax(np.abs(np.where(fin, e, np.nan)), axis=1) / a
    out["tracking_error_rms"] = np.sqrt(np.nanmean(np.where(fin, e, np.nan) ** 2, axis=1)) / a
    return out


def compute_metrics(scenario: Any, points: Any, flights: list[tuple[np.ndarray, Any, Any]], regulated: list[str],
                    model: Any, law: Any) -> dict[str, np.ndarray]:
    """Every metric of :data:`METRICS` over the scenario's points ``(P, ...)`` (NaN where not flown)."""
    import warnings

    P = points.n
    nreg, nu, nx = len(regulated), model.nu, model.nx
    M: dict[str, np.ndarray] = {k: np.full((P, nreg), np.nan) for k, (d, _, _) in METRICS.items() if d == "regulated_output"}
    M["saturation_time"] = np.full((P, nu), np.nan)
    M["state_min"], M["state_max"] = np.full((P, nx), np.nan), np.full((P, nx), np.nan)
    M["flown"] = np.zeros(P, bool)
    M["completed"] = np.zeros(P, bool)
    M["stop_time"] = np.full(P, np.nan)
    M["used_filled_hole"] = np.zeros(P, bool)
    M["left_grid"] = np.zeros(P, bool)
    reason = np.array([r for r in points.reason], dtype=object)
    lo = np.array([model.input_limits[u][0] for u in model.inputs])
    hi = np.array([model.input_limits[u][1] for u in model.inputs])
    windows = []
    for y in regulated:
        sigs = scenario.commands.get(y, ())
        if not sigs:
            windows.append(None)
            continue
        first = min(sigs, key=lambda s: s.first_window[0])
        ts, te, A = first.first_window
        later = [s.first_window[0] for s in sigs if s.first_window[0] > ts]
        te = min([te, *later, scenario.duration + 1e-9])
        windows.append((ts, te, A))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices of stopped points
        for run, fl, _ in flights:
            t = fl.time
            for j, win in enumerate(windows):
                M["peak_error"][run, j] = np.nanmax(np.abs(fl.error[:, :, j]), axis=1)
                if win is None:
                    M["amplitude"][run, j] = 0.0
                    continue
                ts, te, A = win
                M["amplitude"][run, j] = A
                for k, v in _window_metrics(t, fl.y[:, :, j], fl.y_ref[:, :, j], fl.error[:, :, j], ts, te, A).items():
                    M[k][run, j] = v
            T = t[1] - t[0] if t.size > 1 else 0.0
            at_limit = (np.abs(fl.u - lo) <= 1e-9 * (1 + np.abs(lo))) | (np.abs(fl.u - hi) <= 1e-9 * (1 + np.abs(hi)))
            lim = at_limit.copy()
            lim[:, :, law.driven_index] |= fl.limited
            M["saturation_time"][run] = lim.sum(axis=1) * T
            M["state_min"][run] = np.nanmin(fl.x, axis=1)
            M["state_max"][run] = np.nanmax(fl.x, axis=1)
            M["flown"][run] = True
            M["completed"][run] = fl.completed
            M["stop_time"][run] = fl.stop_time
            M["used_filled_hole"][run] = fl.filled
            M["left_grid"][run] = fl.outside
            for j, i in enumerate(run):
                reason[i] = fl.reason[j]
    meets = M["completed"].copy()
    req = scenario.requirements
    for i in np.flatnonzero(M["completed"]):
        fails = []
        for j, y in enumerate(regulated):
            if windows[j] is None:
                continue
            rt, rr, te = M["rise_time"][i, j], M["reference_rise_time"][i, j], M["tracking_error_peak"][i, j]
            if req.rise_time_ratio is not None and not (rt <= req.rise_time_ratio * rr):
                fails.append(f"{y} rise time {rt:.3g} s > {req.rise_time_ratio:g} x reference {rr:.3g} s"
                             if np.isfinite(rt) else f"{y} never reaches 90 % of the command")
            if req.tracking_error is not None and not (te <= req.tracking_error):
                fails.append(f"{y} peak tracking error {te:.3g} x amplitude > {req.tracking_error:g}")
        if fails:
            meets[i] = False
            reason[i] = "; ".join(fails)
    M["meets_requirements"] = meets
    M["reason"] = reason
    return M
