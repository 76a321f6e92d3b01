"""Fly a scenario: the discrete scheduled law on the nonlinear model, all points of the scenario together.

Per controller sample ``t_k = k T`` (METHOD §7): measure ``y = h(x, u)`` with the surfaces held
over the last period, run :meth:`schedgen.schedule.controller.ScheduledLaw.step` (lookup at the
current flight condition, reference model, integrators, limits, anti-windup), hold its command,
integrate the aircraft and actuators over ``T`` (:class:`~.integrate.PlantIntegrator`, RK4 mapped
over points). Inputs no loop drives hold their trim plus the scenario's ``inputs`` schedule,
clipped to the model's limits. A point stops (and is frozen) when its state is not finite or
exceeds 1e9 in magnitude (``diverged``), when a state or output leaves the model's validity range
(``left the model's data range``, beyond it by more than 1 % of its width) or when the law's hole policy is ``stop`` and a lookup touched a
hole; the reason names the variable and the time. No point's failure stops the others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schedgen.analysis.simulate.integrate import PlantIntegrator
from schedgen.analysis.simulate.metrics import compute_metrics
from schedgen.models.base import model_scheduling_variables
from schedgen.schedule.controller import Actuators, ScheduledLaw

__all__ = ["DIVERGENCE_BOUND", "VALIDITY_SLACK", "Flight", "ScenarioResult", "fly", "simulate_scenario"]

#: A state beyond this magnitude (any unit) counts as diverged.
DIVERGENCE_BOUND: float = 1e9
#: Largest memory (bytes) the sampled time histories of one flight may take.
MEMORY_LIMIT: float = 4e9
#: A validity range is left when a variable is beyond it by more than this fraction of its width
#: (numerical drift at a range edge, e.g. a sea-level node at h = -1e-10 ft, is not a departure).
VALIDITY_SLACK: float = 0.01


@dataclass
class Flight:
    """Sampled time histories of N points (after a point stops, its samples are NaN).

    Attributes
    ----------
    time : numpy.ndarray
        ``(K + 1,)`` sample times, s.
    x : numpy.ndarray
        ``(N, K + 1, nx)`` aircraft state.
    u : numpy.ndarray
        ``(N, K + 1, nu)`` inputs the aircraft sees (surfaces after actuators, held inputs).
    u_command : numpy.ndarray
        ``(N, K + 1, m)`` the law's command (limited), driven inputs.
    limited : numpy.ndarray
        ``(N, K + 1, m)`` bool: the law's command was limited.
    y, y_ref, command, error : numpy.ndarray
        ``(N, K + 1, n_reg)`` regulated outputs as deviations from trim at the current condition
        (``e + y_ref``), reference-model outputs, commands, tracking errors.
    completed : numpy.ndarray
        ``(N,)`` bool.
    reason : list of str
    stop_time : numpy.ndarray
        ``(N,)`` time of the stop (NaN if completed).
    filled, outside : numpy.ndarray
        ``(N,)`` bool: a lookup used a filled hole / was clamped onto the grid.
    """

    time: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_command: np.ndarray
    limited: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    command: np.ndarray
    error: np.ndarray
    completed: np.ndarray
    reason: list[str]
    stop_time: np.ndarray
    filled: np.ndarray
    outside: np.ndarray


def _fmt_value(model: Any, name: str, value: float) -> str:
    unit = model.units.get(name, "")
    if unit == "rad":
        return f"{math.degrees(value):.4g} deg"
    return f"{value:.6g} {unit if unit != '1' else ''}".rstrip()


def fly(scenario: Any, law: ScheduledLaw, model: Any, actuators: Actuators, x0: np.ndarray, u0: np.ndarray,
        parameters: dict[str, np.ndarray] | None = None, dynamics: Any = None, outputs: Any = None,
        progress: Any = None, input_map: Any = None, noise: Any = None) -> Flight:
    """Fly ``scenario`` from trims ``x0`` (N, nx), ``u0`` (N, nu) with ``law``.

    Parameters
    ----------
    scenario : Scenario
    law : ScheduledLaw
    model : Model
        Names, units, input limits and validity ranges (and the dynamics unless given).
    actuators : Actuators
    x0, u0 : numpy.ndarray
    parameters : dict, optional
        ``(N,)`` values of the schedule's parameter axes.
    dynamics, outputs : casadi.Function, optional
        Replace the model's dynamics (e.g. :func:`~.integrate.linear_plant`).
    progress : callable, optional
        ``progress(samples_done, samples_total)``, called every 50 samples.
    input_map : casadi.Function, optional
        What the aircraft sees of the inputs (:func:`~.uncertainty.input_map`).
    noise : tuple of numpy.ndarray, optional
        ``(K + 1, N, nx)``, ``(K + 1, N, ny)`` sensor noise added to what the law measures.

    Returns
    -------
    Flight
    """
    N = x0.shape[0]
    T = scenario.period
    K = scenario.n_samples
    nx, nu = model.nx, model.nu
    plant = PlantIntegrator(dynamics or model.dynamics, outputs or model.output_function, law.driven_index,
                            actuators, T, scenario.max_step, input_map)
    di = law.driven_index
    lo = np.array([model.input_limits[u][0] for u in model.inputs])
    hi = np.array([model.input_limits[u][1] for u in model.inputs])
    reg = [(L.name, j, y) for L in law.loops for j, y in enumerate(L.outputs)]
    n_reg = len(reg)
    m = len(di)
    mem = N * (K + 1) * (nx + nu + 2 * m + 4 * n_reg) * 8
    if mem > MEMORY_LIMIT:
        from schedgen.errors import ConfigError

        raise ConfigError(f"simulate '{scenario.name}': {N} points x {K + 1} samples would keep {mem / 1e9:.1f} GB of "
                          f"time histories (limit {MEMORY_LIMIT / 1e9:.0f} GB); shorten the flight, lower the rate or fly fewer points")
    time = np.arange(K + 1) * T
    X = np.full((N, K + 1, nx), np.nan)
    U = np.full((N, K + 1, nu), np.nan)
    UC = np.full((N, K + 1, m), np.nan)
    LIM = np.zeros((N, K + 1, m), bool)
    Y, YR, R, E = (np.full((N, K + 1, n_reg), np.nan) for _ in range(4))
    # commands per loop, sampled: (K + 1, p) per loop, shared by all points
    cmd = {L.name: np.zeros((K + 1, len(L.outputs))) for L in law.loops}
    for name, j, y in reg:
        for sig in scenario.commands.get(y, ()):
            cmd[name][:, j] += sig(time)
    held = np.zeros((K + 1, nu))
    for u_name, sigs in scenario.inputs.items():
        for sig in sigs:
            held[:, model.inputs.index(u_name)] += sig(time)
    validity = [(n, ("state", model.states.index(n)) if n in model.states else ("output", model.outputs.index(n)), lim)
                for n, lim in model.validity.items()]

    state = law.initial_state(N, u_trim=u0[:, di], parameters=parameters)
    z = np.concatenate([x0, actuators.initial(u0[:, di])], axis=1)
    c = u0[:, di].copy()
    alive = np.isfinite(z).all(axis=1) & np.isfinite(u0).all(axis=1)
    reason = ["" if a else "no trim to start from" for a in alive]
    stop = np.full(N, np.nan)
    stop_k = np.where(alive, K + 1, 0)  # first sample that is not part of the flight
    uo = u0.copy()
    y, u_seen = plant.measure(z, c, uo)
    if not alive.any():
        return Flight(time, X, U, UC, LIM, Y, YR, R, E, alive.copy(), reason, stop, np.zeros(N, bool), np.zeros(N, bool))
    x_rest = np.where(alive[:, None], x0, x0[np.argmax(alive)])  # what stopped points show the law
    filled, outside = np.zeros(N, bool), np.zeros(N, bool)
    for k in range(K + 1):
        t = time[k]
        x = z[:, :nx]
        # --- stops: divergence, validity, holes (checked on the new sample) ---
        bad = alive & ~(np.isfinite(z).all(axis=1) & np.isfinite(y).all(axis=1) & (np.abs(z) < DIVERGENCE_BOUND).all(axis=1))
        for i in np.flatnonzero(bad):
            wrong = ~np.isfinite(z[i]) | (np.abs(z[i]) >= DIVERGENCE_BOUND)
            j = int(np.argmax(wrong))
            var = (model.states[j] if j < nx else f"actuator state {j - nx}") if wrong.any() else \
                model.outputs[int(np.argmax(~np.isfinite(y[i])))]
            reason[i] = f"diverged: {var} not finite or beyond {DIVERGENCE_BOUND:g} at t = {t:.3f} s"
            stop[i] = t
        alive &= ~bad
        for name, (kind, j), (vlo, vhi) in validity:
            v = (x if kind == "state" else y)[:, j]
            slack = VALIDITY_SLACK * (vhi - vlo)
            out = alive & ((v < vlo - slack) | (v > vhi + slack))
            for i in np.flatnonzero(out):
                side = "above" if v[i] > vhi else "below"
                reason[i] = (f"left the model's data range: {name} {_fmt_value(model, name, v[i])} {side} "
                             f"[{_fmt_value(model, name, vlo)}, {_fmt_value(model, name, vhi)}] at t = {t:.3f} s")
                stop[i] = t
            alive &= ~out
        stop_k[(stop_k > k) & ~alive] = k
        if not alive.any():
            break
        X[:, k], U[:, k] = x, u_seen
        # --- the law (every point evaluates; stopped points see their trim and are masked later) ---
        xs, ys = np.where(alive[:, None], x, x_rest), np.where(alive[:, None], y, np.nan_to_num(y))
        if noise is not None:
            xs, ys = xs + noise[0][k], ys + noise[1][k]
        r = {L.name: np.broadcast_to(cmd[L.name][k], (N, len(L.outputs))) for L in law.loops}
        out_ = law.step(state, xs, ys, r, T)
        filled[alive], outside[alive] = state.filled[alive], state.outside[alive]  # stopped points look up x_rest
        holes = alive & state.hole_stop
        for i in np.flatnonzero(holes):
            reason[i] = f"gain lookup touched a hole (holes = 'stop') at t = {t:.3f} s"
            stop[i] = t
            stop_k[i] = k
        alive &= ~holes
        UC[:, k], LIM[:, k] = out_.u, out_.limited
        col = 0
        for L in law.loops:
            p = len(L.outputs)
            sl = slice(col, col + p)
            YR[:, k, sl] = out_.y_ref[L.name]
            E[:, k, sl] = out_.error[L.name]
            Y[:, k, sl] = out_.error[L.name] + out_.y_ref[L.name]
            R[:, k, sl] = cmd[L.name][k]
            col += p
        if progress is not None and (k % 50 == 0 or k == K):
            progress(k, K)
        if k == K:
            break
        c = np.where(alive[:, None], out_.u, c)
        uo = np.clip(u0 + held[k], lo, hi)
        z_new, y_new, u_new = plant.step(z, c, uo)
        z = np.where(alive[:, None], z_new, z)
        y, u_seen = np.where(alive[:, None], y_new, y), np.where(alive[:, None], u_new, u_seen)
    for i in np.flatnonzero(stop_k <= K):  # samples from the stop on are not part of the flight
        ks = stop_k[i]
        for a in (X, U, UC, Y, YR, R, E):
            a[i, ks:] = np.nan
        LIM[i, ks:] = False
    completed = alive.copy()
    return Flight(time, X, U, UC, LIM, Y, YR, R, E, completed, reason, stop, filled, outside)


@dataclass
class ScenarioResult:
    """Metrics of one scenario at every point (and the histories kept).

    Attributes
    ----------
    scenario : Scenario
    points : ScenarioPoints
    regulated : list of str
        Regulated outputs (all loops, in loop order): the ``regulated_output`` dimension.
    commanded : list of bool
        Per regulated output: commanded in this scenario.
    states, inputs : list of str
        Model state and input names.
    driven : list of str
        Inputs the loops drive (the ``driven_input`` dimension of ``u_command``).
    units : dict of str to str
    metrics : dict of str to numpy.ndarray
        Name -> ``(P, ...)`` array (see :data:`schedgen.analysis.simulate.metrics.METRICS`).
    history_index : list of int
        Points whose histories are kept.
    history : Flight or None
        The histories of those points (a Flight over ``len(history_index)`` points).
    seconds : float
        Wall time of the flight.
    """

    scenario: Any
    points: Any
    regulated: list[str]
    commanded: list[bool]
    states: list[str]
    inputs: list[str]
    driven: list[str]
    units: dict[str, str]
    metrics: dict[str, np.ndarray]
    history_index: list[int] = field(default_factory=list)
    history: Flight | None = None
    seconds: float = 0.0

    def location(self, i: int) -> str:
        """``"altitude 0, airspeed 150"`` of point ``i``."""
        return ", ".join(f"{a} {self.points.coords[a][i]:g}" for a, _, _ in self.points.axes)

    @property
    def failures(self) -> list[tuple[int, str]]:
        """``(point, text)`` of every flown point that did not complete or misses a requirement."""
        out = []
        flown = self.metrics["flown"]
        for i in np.flatnonzero(flown & ~self.metrics["meets_requirements"]):
            out.append((int(i), self.metrics["reason"][i] or "misses the requirements"))
        return out


def _history_index(scenario: Any, points: Any, extra: list[Any]) -> list[int]:
    names = [a for a, _, _ in points.axes]
    out: list[int] = []
    for h in [*scenario.histories, *extra]:
        if isinstance(h, dict):
            span = np.array([max(float(np.ptp(v)), 1e-12) for _, v, _ in points.axes])
            d = sum(((points.coords[a] - h[a]) / s) ** 2 for a, s in zip(names, span))
            k = int(np.argmin(d))
        else:
            k = int(h)
            if k >= points.n:
                from schedgen.errors import ConfigError

                raise ConfigError(f"simulate '{scenario.name}'.histories: point {k} does not exist; "
                                  f"the scenario has {points.n} points (0..{points.n - 1})")
        if k not in out:
            out.append(k)
    return out


def simulate_scenario(scenario: Any, schedule: Any, model_for: Any, points: Any, actuators: dict[str, Any],
                      rate_limits: dict[str, float], loops: list[str] | None = None,
                      histories: list[Any] | None = None, progress: Any = None) -> ScenarioResult:
    """Fly one scenario at all its points and compute the metrics.

    Parameters
    ----------
    scenario : Scenario
    schedule : Schedule
    model_for : callable
        ``model_for(parameters: dict) -> Model`` (the parameter axes' values of a group of points).
    points : ScenarioPoints
    actuators : dict of str to Dynamics
        ``[margins.actuators]``.
    rate_limits : dict of str to float
        ``[rate_limits]``.
    loops : list of str, optional
        Loops flown together (default: all of the schedule).
    histories : list, optional
        Extra history points (indices or points), e.g. from ``--histories``.
    progress : callable, optional
        ``progress(scenario_name, samples_done, samples_total)``.

    Returns
    -------
    ScenarioResult
    """
    import time as _time

    t0 = _time.perf_counter()
    params_axes = [a for a, _, _ in points.axes[2:]]
    groups: dict[tuple[float, ...], list[int]] = {}
    for i in range(points.n):
        groups.setdefault(tuple(float(points.coords[a][i]) for a in params_axes), []).append(i)
    hist = _history_index(scenario, points, histories or [])
    flights: list[tuple[np.ndarray, Flight, Any]] = []
    law = None
    for key, members in groups.items():
        idx = np.array(members)
        model = model_for(dict(zip(params_axes, key)))
        # by name, else the states the trim sets to the axes (a user model's 'V_true'); the scenario's own first
        scheduling = {**model_scheduling_variables(model), **scenario.scheduling}
        base = ScheduledLaw(schedule, model.states, model.inputs, model.outputs, loops=loops, scheduling=scheduling)
        act = Actuators(base.driven, {u: actuators[u] for u in base.driven if u in actuators},
                        {u: model.input_limits[u] for u in base.driven},
                        {u: rate_limits[u] for u in base.driven if u in rate_limits})
        from schedgen.analysis.simulate.uncertainty import flight_options

        aug, imap, noise = flight_options(scenario, schedule, model, base, loops, points, idx)
        law = ScheduledLaw(schedule, model.states, model.inputs, model.outputs, loops=loops, method=scenario.method,
                           holes=scenario.holes, input_limits=model.input_limits, rate_limits=rate_limits,
                           ideal_actuator=act.ideal(), scheduling=scheduling, augmentation=aug)
        run = idx[points.ok[idx]]
        _check_scheduling(scenario, law, model, points, run)
        if run.size:
            fl = fly(scenario, law, model, act, points.x0[run], points.u0[run],
                     {a: points.coords[a][run] for a in params_axes},
                     progress=None if progress is None else (lambda d, n: progress(scenario.name, d, n)),
                     input_map=imap, noise=None if noise is None else noise(run.size))
            flights.append((run, fl, model))
    assert law is not None
    model = model_for({a: float(points.coords[a][0]) for a in params_axes})
    regulated = [y for L in law.loops for y in L.outputs]
    commanded = [y in scenario.commands for y in regulated]
    metrics = compute_metrics(scenario, points, flights, regulated, model, law)
    units = dict(model.units)
    h_flight = _gather_history(flights, hist, points.n) if hist else None
    return ScenarioResult(scenario, points, regulated, commanded, list(model.states), list(model.inputs), list(law.driven),
                          units, metrics,
                          hist, h_flight, _time.perf_counter() - t0)


def _check_scheduling(scenario: Any, law: ScheduledLaw, model: Any, points: Any, run: np.ndarray) -> None:
    """At the start points the variables the law schedules on must read the points' own altitude and
    airspeed (a wrong variable would fly every point with another point's gains)."""
    if not run.size:
        return
    from schedgen.errors import ConfigError

    x0, u0 = points.x0[run], points.u0[run]
    y0 = np.array([model.evaluate_outputs(a, b) for a, b in zip(x0[:1], u0[:1])])
    sigma = law.flight_condition(x0[:1], y0, {a: points.coords[a][run[:1]] for a, _, _ in points.axes[2:]})
    for axis in ("altitude", "airspeed"):
        if axis not in sigma:
            continue
        want, got = float(points.coords[axis][run[0]]), float(sigma[axis][0])
        if abs(got - want) > 1e-6 * max(1.0, abs(want)):
            kind, i = law._axis_source[axis]
            var = (model.states if kind == "state" else model.outputs)[i]
            raise ConfigError(f"simulate '{scenario.name}': the law reads {axis} from '{var}' = {got:g} at the point with "
                              f"{axis} {want:g}; set scheduling = {{ {axis} = \"...\" }} to the model variable that is the {axis}")


def _gather_history(flights: list[tuple[np.ndarray, Flight, Any]], hist: list[int], P: int) -> Flight | None:
    """The chosen points' histories as one Flight (NaN rows for points not flown)."""
    if not flights:
        return None
    ref = flights[0][1]
    H = len(hist)

    def blank(a: np.ndarray) -> np.ndarray:
        return np.full((H, *a.shape[1:]), np.nan) if a.dtype != bool else np.zeros((H, *a.shape[1:]), bool)

    names = ("x", "u", "u_command", "limited", "y", "y_ref", "command", "error")
    arrays = {n: blank(getattr(ref, n)) for n in names}
    completed, stop = np.zeros(H, bool), np.full(H, np.nan)
    reason, filled, outside = ["not flown"] * H, np.zeros(H, bool), np.zeros(H, bool)
    for run, fl, _ in flights:
        pos = {int(p): j for j, p in enumerate(run)}
        for h, p in enumerate(hist):
            if p in pos:
                j = pos[p]
                for n in names:
                    arrays[n][h] = getattr(fl, n)[j]
                completed[h], stop[h], reason[h] = fl.completed[j], fl.stop_time[j], fl.reason[j]
                filled[h], outside[h] = fl.filled[j], fl.outside[j]
    return Flight(ref.time, arrays["x"], arrays["u"], arrays["u_command"], arrays["limited"], arrays["y"],
                  arrays["y_ref"], arrays["command"], arrays["error"], completed, reason, stop, filled, outside)
