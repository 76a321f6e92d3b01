"""The scheduled model-following LQR PI law, all configured loops together on one aircraft.

What is computed, per loop and per point of a batch of N flight conditions (chapter 30.27, 30.38):

* the flight condition sigma (altitude, airspeed and any parameter axes) is read from the
  aircraft state; gains ``K_I, K_Px, K_Pxref``, reference model ``A_ref, B_ref, C_ref, D_ref``
  and trim values ``x_trim, u_trim, y_trim`` are looked up there (multilinear between nodes by
  default, :meth:`schedgen.schedule.lookup.Schedule.lookup`);
* reference model (30.12): ``d/dt x_ref = A_ref x_ref + B_ref r``, ``y_ref = C_ref x_ref + D_ref r``;
* tracking error (30.15-30.16) ``e = (y_p - y_trim) - y_ref`` and its integral (30.18)
  ``d/dt e_yI = e``;
* baseline input (30.27): ``u_bl = u_trim - K_I e_yI - K_Px (x_p - x_trim) - K_Pxref x_ref``;
* an optional augmentation (adaptive layer, METHOD §5) adds ``-Theta^T Phi``:
  ``u = u_bl - augmentation(...)`` (see :class:`Augmentation`); without one ``u = u_bl`` exactly;
* surface limits: the command is clipped to the model's input (position) limits; with an ideal
  actuator a rate limit slews the command at the controller sample (discrete form); actuator
  dynamics with their own position/rate limits are :class:`Actuators` (plant side);
* anti-windup by *conditional integration*: while an input of a loop is limited, the loop's
  integrator update is skipped whenever it would drive that input further into the limit.

Conventions (what the README's law leaves open)
-----------------------------------------------
Commands ``r`` are deviations from trim, in the output's unit. Trim outputs are not round numbers
(F-16 ``nz`` trim is 0.76-1.0 g): an absolute command ``y_abs`` is ``r = y_abs - y_trim(sigma)``.

The integrator is carried as ``e_yI = integral of e`` and applied as ``K_I(sigma) e_yI``, the
design's own state (the extended state (e_yI, x_p, x_ref) of 30.19 and the adaptive layer's
servo state). ``integral of K_I e`` would be bumpless when K_I changes with sigma; the two differ
by ``integral (dK_I/dt) e_yI``. Since ``K_I^T R K_I = Q_I`` (theorem, tested in the design
stage), a single-output loop has ``|K_I| = sqrt(Q_I / R)`` at every node and the forms agree
(up to interpolation between nodes of equal values); multi-output loops rotate K_I across the
envelope, so the forms differ while sigma moves with a non-zero integrator.

Initial states: ``e_yI = 0`` and ``x_ref = 0``; started at trim the law then commands
``u = u_trim`` (a bumpless start), and ``y_ref(0) = D_ref r(0)``.

Speed and altitude holds: a loop state or regulated output that is a scheduling variable (the
model variable read as the airspeed or altitude axis) would have ``x_trim(sigma) = x`` itself
(``vt - vt_trim(vt) = 0``). It is measured from its value at engagement instead, latched at the
first :meth:`ScheduledLaw.step` (:attr:`LawState.engage`); its command is a change from that
value. The C header and the JSBSim export latch it the same way.

Discrete form (what flight code runs, rate ``1/T``): the command is held over the period (ZOH);
``e_yI[k+1] = e_yI[k] + T e[k]`` (exact ZOH of the integrator for the held error) and
``x_ref[k+1] = Phi x_ref[k] + Gamma r[k]`` with ``[Phi, Gamma] = expm([[A_ref, B_ref], [0, 0]] T)``
(exact ZOH, computed by :func:`zoh` with a fixed scaling-and-squaring Taylor series that the
C header reproduces operation for operation).

Holes: ``holes="nearest"`` (default) reads a hole's values from its nearest designed node and
flags the point (:attr:`LawState.filled`); ``holes="stop"`` flags the point as failed in
:attr:`LawState.hole_stop` (the simulator stops that point, the others fly on). Outside the
grid the lookup clamps onto it and flags :attr:`LawState.outside`. Nothing raises mid-flight.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from schedgen.errors import ConfigError
from schedgen.models.base import AIRSPEED_NAMES, ALTITUDE_NAMES
from schedgen.schedule.gains import Gains, HoleFilledWarning
from schedgen.schedule.lookup import Schedule

if TYPE_CHECKING:
    from schedgen.analysis.margins.spec import Dynamics

__all__ = [
    "ANTI_WINDUP",
    "HOLE_POLICIES",
    "AIRSPEED_NAMES",
    "ALTITUDE_NAMES",
    "LoopSignals",
    "Augmentation",
    "LawState",
    "StepOutput",
    "LoopLaw",
    "ScheduledLaw",
    "Actuators",
    "zoh",
]

#: The anti-windup scheme, as recorded in the file (``/simulation`` attribute ``anti_windup``).
ANTI_WINDUP: str = ("conditional integration: while a loop's input is limited (position, or rate with an ideal actuator), "
                    "the loop's integrator update is skipped whenever it would drive that input further into the limit")

#: Accepted hole policies of the law.
HOLE_POLICIES: tuple[str, ...] = ("nearest", "stop")

_TAYLOR_TERMS = 16  # exp(M / 2^s) with |M / 2^s|_1 <= 0.5: truncation below 0.5^17 / 17! ~ 1e-20


def zoh(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization ``Phi = e^{A T}``, ``Gamma = int_0^T e^{A s} ds B``.

    Batched over leading dimensions. ``expm([[A, B], [0, 0]] T)`` by scaling and squaring of a
    16-term Taylor series (scale until the 1-norm is <= 0.5): accurate to a few ulp for the
    small, stable reference models here, and simple enough to be written the same way in C.

    Parameters
    ----------
    A : numpy.ndarray
        ``(..., n, n)``.
    B : numpy.ndarray
        ``(..., n, p)``.
    T : float
        Sample period, s.

    Returns
    -------
    Phi, Gamma : numpy.ndarray
        ``(..., n, n)``, ``(..., n, p)``.
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    n, p = A.shape[-1], B.shape[-1]
    lead = np.broadcast_shapes(A.shape[:-2], B.shape[:-2])
    if n == 0:
        return np.zeros((*lead, 0, 0)), np.zeros((*lead, 0, p))
    M = np.zeros((*lead, n + p, n + p))
    M[..., :n, :n] = A * T
    M[..., :n, n:] = B * T
    norm = np.abs(M).sum(axis=-2).max(axis=-1).max(initial=0.0)
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    X = M / (2.0**s)
    E = np.broadcast_to(np.eye(n + p), M.shape).copy()
    for j in range(_TAYLOR_TERMS, 0, -1):  # Horner: I + X/1 (I + X/2 (I + ... ))
        E = np.eye(n + p) + (X @ E) / j
    for _ in range(s):
        E = E @ E
    return E[..., :n, :n].copy(), E[..., :n, n:].copy()


# ------------------------------------------------------------------------------------------ hook


@dataclass(frozen=True)
class LoopSignals:
    """What an augmentation sees of one loop at one controller sample (batched over N points).

    Attributes
    ----------
    loop : str
        Loop name.
    x_servo : numpy.ndarray
        ``(N, p + n)`` servo state ``(e_yI, x_p - x_trim)`` (30.84): the regressor's state.
    x_ref : numpy.ndarray
        ``(N, n_ref)`` reference-model state.
    y_ref : numpy.ndarray
        ``(N, p)`` reference-model output.
    error : numpy.ndarray
        ``(N, p)`` tracking error ``(y_p - y_trim) - y_ref``.
    command : numpy.ndarray
        ``(N, p)`` command ``r`` (deviation from trim).
    u_baseline : numpy.ndarray
        ``(N, m)`` the baseline law's input ``u_bl`` (absolute, before limits).
    limited : numpy.ndarray
        ``(N, m)`` bool: the input was limited (position or rate) at the previous sample.
    gains : Gains
        The lookup at the current flight condition (``K_I``, ``K_Px``, ... ``u_trim``).
    point : dict of str to numpy.ndarray
        ``(N,)`` flight condition per schedule axis.
    """

    loop: str
    x_servo: np.ndarray
    x_ref: np.ndarray
    y_ref: np.ndarray
    error: np.ndarray
    command: np.ndarray
    u_baseline: np.ndarray
    limited: np.ndarray
    gains: Gains
    point: dict[str, np.ndarray]


class Augmentation(Protocol):
    """The adaptive-augmentation hook of :class:`ScheduledLaw` (METHOD §5).

    The law calls :meth:`reset` once from :meth:`ScheduledLaw.initial_state`, then
    :meth:`augment` once per loop per controller sample (discrete form, ``dt = T``), after the
    baseline input is computed and before limits; the returned term is *subtracted*:
    ``u = u_bl - augment(...)`` (``Theta^T Phi``). The object owns its state (``Theta``) and
    updates it inside :meth:`augment`; returning ``None`` means zero for that loop.
    """

    def reset(self, n_points: int) -> None:
        """Initialise the adaptive state for a batch of ``n_points``."""

    def augment(self, signals: LoopSignals, dt: float) -> np.ndarray | None:
        """``(N, m)`` additive term of loop ``signals.loop`` (subtracted from ``u_bl``)."""


# ------------------------------------------------------------------------------------------ state


@dataclass
class LawState:
    """The law's state for a batch of N points (updated in place by :meth:`ScheduledLaw.step`).

    Attributes
    ----------
    e_yI : dict of str to numpy.ndarray
        Loop -> ``(N, p)`` integrated tracking error.
    x_ref : dict of str to numpy.ndarray
        Loop -> ``(N, n_ref)`` reference-model state.
    u_applied : numpy.ndarray
        ``(N, m_driven)`` last command sent to the actuators (the rate limit's memory).
    limited : numpy.ndarray
        ``(N, m_driven)`` bool: limited at the last sample.
    parameters : dict of str to numpy.ndarray
        ``(N,)`` values of the schedule's parameter axes (constant during a flight).
    filled, outside, hole_stop : numpy.ndarray
        ``(N,)`` bool, sticky: a lookup used a filled hole / was clamped onto the grid / touched a
        hole under ``holes="stop"``.
    engage : dict of str to numpy.ndarray
        Loop -> ``(N, k)`` values at engagement of the loop's states, then outputs, that are a
        scheduling variable (:attr:`LoopLaw.engaged_states`); NaN until latched at the first step.
    """

    e_yI: dict[str, np.ndarray]
    x_ref: dict[str, np.ndarray]
    u_applied: np.ndarray
    limited: np.ndarray
    parameters: dict[str, np.ndarray]
    filled: np.ndarray
    outside: np.ndarray
    hole_stop: np.ndarray
    engage: dict[str, np.ndarray] = field(default_factory=dict)

    def copy(self) -> LawState:
        """A deep copy."""
        return LawState({k: v.copy() for k, v in self.e_yI.items()}, {k: v.copy() for k, v in self.x_ref.items()},
                        self.u_applied.copy(), self.limited.copy(), dict(self.parameters), self.filled.copy(),
                        self.outside.copy(), self.hole_stop.copy(), {k: v.copy() for k, v in self.engage.items()})


@dataclass(frozen=True)
class StepOutput:
    """One evaluation of the law.

    Attributes
    ----------
    u : numpy.ndarray
        ``(N, m_driven)`` command to the actuators (limited), in :attr:`ScheduledLaw.driven` order.
    u_unlimited : numpy.ndarray
        ``(N, m_driven)`` the law's input before limits.
    limited : numpy.ndarray
        ``(N, m_driven)`` bool.
    y_ref, error, y_trim : dict of str to numpy.ndarray
        Loop -> ``(N, p)``.
    d_e_yI, d_x_ref : dict of str to numpy.ndarray
        Loop -> time derivatives (continuous form; after anti-windup).
    point : dict of str to numpy.ndarray
        The flight condition used.
    gains : dict of str to Gains
        Loop -> the lookup used.
    engage : dict of str to numpy.ndarray
        Loop -> the engagement values used (latched into the state by :meth:`ScheduledLaw.step`).
    """

    u: np.ndarray
    u_unlimited: np.ndarray
    limited: np.ndarray
    y_ref: dict[str, np.ndarray]
    error: dict[str, np.ndarray]
    y_trim: dict[str, np.ndarray]
    d_e_yI: dict[str, np.ndarray]
    d_x_ref: dict[str, np.ndarray]
    point: dict[str, np.ndarray]
    gains: dict[str, Gains]
    engage: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class LoopLaw:
    """Index maps of one loop into the model's vectors.

    Attributes
    ----------
    name : str
    states, inputs, outputs : tuple of str
    state_index : numpy.ndarray
        Loop state -> model state index.
    input_slot : numpy.ndarray
        Loop input -> column of :attr:`ScheduledLaw.driven`.
    output_index : list of (str, int)
        Regulated output -> ``("output", model output index)`` or ``("state", model state index)``.
    n_ref : int
    engaged_states, engaged_outputs : numpy.ndarray
        Positions in the loop's states / regulated outputs of a scheduling variable (the airspeed
        or altitude the gains are looked up at): measured from its value at engagement, not from
        its trim at the current condition (which is the measurement itself).
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    state_index: np.ndarray
    input_slot: np.ndarray
    output_index: list[tuple[str, int]]
    n_ref: int
    engaged_states: np.ndarray
    engaged_outputs: np.ndarray


# ------------------------------------------------------------------------------------------ the law


def _find(names: Sequence[str], where: Sequence[tuple[str, Sequence[str]]], what: str, given: str | None) -> tuple[str, int]:
    candidates = [given] if given else list(names)
    for name in candidates:
        for kind, labels in where:
            if name in labels:
                return kind, list(labels).index(name)
    if given:
        raise ConfigError(f"simulate: scheduling variable '{given}' for {what} is not a model state or output")
    raise ConfigError(f"simulate: no model state or output named one of {list(names)} to schedule {what} on; "
                      f"set scheduling = {{ {what} = \"NAME\" }} in the scenario")


class ScheduledLaw:
    """The scheduled law of every (or the named) loop of a schedule, batched over N points.

    Parameters
    ----------
    schedule : Schedule
        An open schedule (:func:`schedgen.schedule.open_schedule`).
    states, inputs, outputs : sequence of str
        The aircraft model's state, input and output names (vector order).
    loops : sequence of str, optional
        Loops to run (default: all). They must drive distinct inputs.
    method : {"linear", "nearest", "cubic"}
        Lookup interpolation (linear by default: nearest-node lookup jumps the surfaces at every
        cell crossing).
    holes : {"nearest", "stop"}
        Hole policy (module docstring).
    input_limits : dict of str to (float, float), optional
        Position limits per driven input (the model's ``input_limits``); missing: unlimited.
    rate_limits : dict of str to float, optional
        Rate limit per driven input, unit/s, applied here for inputs whose actuator is ideal
        (``ideal_actuator``); actuators with dynamics apply theirs in :class:`Actuators`.
    ideal_actuator : dict of str to bool, optional
        Input -> True when it has no actuator dynamics (default True for all).
    scheduling : dict of str to str, optional
        ``{"altitude": name, "airspeed": name}``: the model state/output read as each grid axis
        (default: the first of :data:`ALTITUDE_NAMES` / :data:`AIRSPEED_NAMES` found; an output
        named ``h`` of a model whose state is ``pd`` works).
    augmentation : Augmentation, optional
        The adaptive hook; ``None``: the baseline law exactly.

    Attributes
    ----------
    driven : tuple of str
        Model inputs driven by the loops, in loop order.
    driven_index : numpy.ndarray
        Their model input indices.
    loops : tuple of LoopLaw
    axes : tuple of str
        The schedule's axes.
    """

    def __init__(self, schedule: Schedule, states: Sequence[str], inputs: Sequence[str], outputs: Sequence[str], *,
                 loops: Sequence[str] | None = None, method: str = "linear", holes: str = "nearest",
                 input_limits: Mapping[str, tuple[float, float]] | None = None,
                 rate_limits: Mapping[str, float] | None = None, ideal_actuator: Mapping[str, bool] | None = None,
                 scheduling: Mapping[str, str] | None = None, augmentation: Augmentation | None = None) -> None:
        if holes not in HOLE_POLICIES:
            raise ConfigError(f"simulate: holes {holes!r} unknown; expected one of {list(HOLE_POLICIES)}")
        self.schedule, self.method, self.holes, self.augmentation = schedule, method, holes, augmentation
        self.states, self.inputs, self.outputs = tuple(states), tuple(inputs), tuple(outputs)
        names = list(schedule.loops) if loops is None else list(loops)
        driven: list[str] = []
        checked: list[tuple[Any, np.ndarray, list[tuple[str, int]]]] = []  # (loop, input slots, output index)
        for name in names:
            L = schedule.loop(name)
            for u in L.inputs:
                if u not in self.inputs:
                    raise ConfigError(f"simulate: loop '{name}' drives '{u}', which is not a model input {list(self.inputs)}")
                if u in driven:
                    raise ConfigError(f"simulate: input '{u}' is driven by two loops; each input needs exactly one loop")
            for x in L.states:
                if x not in self.states:
                    raise ConfigError(f"simulate: loop '{name}' feeds back '{x}', which is not a model state")
            oi = []
            for y in L.outputs:
                if y in self.outputs:
                    oi.append(("output", self.outputs.index(y)))
                elif y in self.states:
                    oi.append(("state", self.states.index(y)))
                else:
                    raise ConfigError(f"simulate: loop '{name}' regulates '{y}', which is not a model output or state")
            checked.append((L, np.arange(len(driven), len(driven) + len(L.inputs)), oi))
            driven += list(L.inputs)
        self.driven = tuple(driven)
        self.driven_index = np.array([self.inputs.index(u) for u in driven], dtype=int)
        lim = input_limits or {}
        self.u_min = np.array([lim.get(u, (-np.inf, np.inf))[0] for u in driven], dtype=float)
        self.u_max = np.array([lim.get(u, (-np.inf, np.inf))[1] for u in driven], dtype=float)
        ideal = ideal_actuator or {}
        rates = rate_limits or {}
        self.rate_max = np.array([rates.get(u, np.inf) if ideal.get(u, True) else np.inf for u in driven], dtype=float)
        self.axes = schedule.axes
        sch = dict(scheduling or {})
        where = (("state", self.states), ("output", self.outputs))
        self._axis_source = {
            "altitude": _find(ALTITUDE_NAMES, where, "altitude", sch.get("altitude")),
            "airspeed": _find(AIRSPEED_NAMES, where, "airspeed", sch.get("airspeed")),
        }
        # a loop variable that is a scheduling variable: its trim at the measured condition is the
        # measurement itself (vt_trim(vt) = vt), so it is measured from engagement (speed and
        # altitude holds): the C header does the same (export/c.py)
        sched_names = {(self.states if kind == "state" else self.outputs)[i] for kind, i in self._axis_source.values()}
        self.loops = tuple(
            LoopLaw(L.name, L.states, L.inputs, L.outputs, np.array([self.states.index(x) for x in L.states]), slots, oi,
                    len(L.ref_states), np.array([k for k, x in enumerate(L.states) if x in sched_names], int),
                    np.array([k for k, y in enumerate(L.outputs) if y in sched_names], int))
            for L, slots, oi in checked)
        self._zoh_cache: dict[str, tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]] = {}

    # -- helpers -----------------------------------------------------------------------------

    def flight_condition(self, x: np.ndarray, y: np.ndarray, parameters: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``(N,)`` value of every schedule axis at aircraft states ``x`` (N, nx) / outputs ``y`` (N, ny)."""
        point: dict[str, np.ndarray] = {}
        for axis in self.axes:
            if axis in self._axis_source:
                kind, i = self._axis_source[axis]
                point[axis] = (x if kind == "state" else y)[:, i]
            else:
                point[axis] = np.broadcast_to(np.asarray(parameters[axis], float), (x.shape[0],))
        return point

    def _measure(self, L: LoopLaw, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.stack([(y if kind == "output" else x)[:, i] for kind, i in L.output_index], axis=-1)

    def _lookup_all(self, point: Mapping[str, np.ndarray], state: LawState) -> dict[str, Gains]:
        """Every loop's lookup at once (one stencil), holes filled, flags recorded in ``state``."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HoleFilledWarning)
            out = self.schedule.lookup_loops([L.name for L in self.loops], method=self.method, extrapolate="clamp",
                                             holes="nearest", **point)
        for g in out.values():
            filled = np.asarray(g.filled, bool).reshape(-1)
            if self.holes == "stop":
                state.hole_stop |= filled
            state.filled |= filled
            state.outside |= np.asarray(g.outside, bool).reshape(-1)
        return out

    def initial_state(self, n_points: int, u_trim: np.ndarray | None = None,
                      parameters: Mapping[str, Any] | None = None) -> LawState:
        """``e_yI = 0``, ``x_ref = 0``; the rate limiter starts at ``u_trim`` (N, m_driven).

        ``parameters`` gives the value (scalar or ``(N,)``) of every parameter axis of the schedule.
        Scheduling variables a loop regulates or feeds back are latched at the first :meth:`step`
        (engagement).
        """
        params = {}
        for axis in self.axes:
            if axis in self._axis_source:
                continue
            if not parameters or axis not in parameters:
                raise ConfigError(f"simulate: the schedule has axis '{axis}'; give its value in parameters")
            params[axis] = np.broadcast_to(np.asarray(parameters[axis], float), (n_points,)).copy()
        m = len(self.driven)
        u0 = np.full((n_points, m), np.nan) if u_trim is None else np.array(u_trim, float).reshape(n_points, m)
        if self.augmentation is not None:
            self.augmentation.reset(n_points)
        return LawState(
            e_yI={L.name: np.zeros((n_points, len(L.outputs))) for L in self.loops},
            x_ref={L.name: np.zeros((n_points, L.n_ref)) for L in self.loops},
            u_applied=u0, limited=np.zeros((n_points, m), bool), parameters=params,
            filled=np.zeros(n_points, bool), outside=np.zeros(n_points, bool), hole_stop=np.zeros(n_points, bool),
            engage={L.name: np.full((n_points, L.engaged_states.size + L.engaged_outputs.size), np.nan) for L in self.loops},
        )

    # -- the law -----------------------------------------------------------------------------

    def evaluate(self, state: LawState, x: np.ndarray, y: np.ndarray, commands: Mapping[str, np.ndarray],
                 dt: float | None = None) -> StepOutput:
        """The law at one instant: inputs and (continuous-form) derivatives; ``state`` is not advanced.

        Parameters
        ----------
        state : LawState
        x : numpy.ndarray
            ``(N, nx)`` aircraft state (absolute).
        y : numpy.ndarray
            ``(N, ny)`` aircraft outputs (absolute).
        commands : dict of str to numpy.ndarray
            Loop -> ``(N, p)`` command ``r`` (deviation from trim); a missing loop means zero.
        dt : float, optional
            Controller period; when given the rate limit slews from ``state.u_applied`` by at
            most ``rate * dt`` and the augmentation is called with ``dt``. ``None``: continuous
            form (no slew; an augmentation is not allowed).

        Returns
        -------
        StepOutput

        Notes
        -----
        The input does not depend on ``y`` (only the tracking error and so the integrator
        derivative do). With output feedthrough (``D != 0``, e.g. F-16 ``nz`` on the elevator) a
        continuous-form caller evaluates once for ``u``, measures ``y(x, u)`` and evaluates again
        for the derivatives; the discrete form measures with the surfaces of the last period.
        """
        N = x.shape[0]
        point = self.flight_condition(x, y, state.parameters)
        m = len(self.driven)
        u = np.empty((N, m))
        y_ref, err, y_trim, dxr, engage = {}, {}, {}, {}, {}
        if dt is None and self.augmentation is not None:
            raise ConfigError("simulate: the augmentation hook runs in the discrete form only (give dt)")
        lookups = self._lookup_all(point, state)
        for L in self.loops:
            g = lookups[L.name]
            r = commands.get(L.name)
            r = np.zeros((N, len(L.outputs))) if r is None else np.broadcast_to(r, (N, len(L.outputs)))
            xr, eI = state.x_ref[L.name], state.e_yI[L.name]
            yr = _mv(g.C_ref, xr) + _mv(g.D_ref, r)
            xl, yl = x[:, L.state_index], self._measure(L, x, y)
            x_op, y_op = g.x_trim, g.y_trim
            ks = L.engaged_states.size
            if ks + L.engaged_outputs.size:
                # the operating point of a scheduling variable: its value at engagement (latched by
                # step; before that, the measurement: the deviation a first sample sees is zero)
                now = np.concatenate([xl[:, L.engaged_states], yl[:, L.engaged_outputs]], axis=1)
                held = state.engage.get(L.name)
                eng = now if held is None else np.where(np.isnan(held), now, held)
                x_op, y_op = x_op.copy(), y_op.copy()
                x_op[:, L.engaged_states], y_op[:, L.engaged_outputs] = eng[:, :ks], eng[:, ks:]
                engage[L.name] = eng
            dx = xl - x_op
            e = (yl - y_op) - yr
            ub = g.u_trim - _mv(g.K_I, eI) - _mv(g.K_Px, dx) - _mv(g.K_Pxref, xr)
            if self.augmentation is not None:
                sig = LoopSignals(L.name, np.concatenate([eI, dx], axis=1), xr, yr, e, np.asarray(r), ub,
                                  state.limited[:, L.input_slot], g, point)
                extra = self.augmentation.augment(sig, float(dt))  # type: ignore[arg-type]
                if extra is not None:
                    ub = ub - np.asarray(extra, float).reshape(N, len(L.inputs))
            u[:, L.input_slot] = ub
            y_ref[L.name], err[L.name], y_trim[L.name] = yr, e, y_op
            dxr[L.name] = _mv(g.A_ref, xr) + _mv(g.B_ref, r)
        u_lim = np.clip(u, self.u_min, self.u_max)
        if dt is not None:
            step = self.rate_max * dt
            prev = np.where(np.isfinite(state.u_applied), state.u_applied, u_lim)
            # only where a rate limit exists: prev + (u - prev) != u in floating point, and a spurious
            # "limited" flag would hold the integrator (conditional integration) for nothing
            u_lim = np.where(np.isfinite(step), prev + np.clip(u_lim - prev, -step, step), u_lim)
        excess = u - u_lim
        limited = excess != 0.0
        deI = {}
        for L in self.loops:
            e = err[L.name]
            # conditional integration: skip the update when it pushes a limited input further out
            du = -_mv(lookups[L.name].K_I, e)  # the input change the integrator update would cause
            ex = excess[:, L.input_slot]
            windup = ((ex > 0) & (du > 0)) | ((ex < 0) & (du < 0))
            hold = windup.any(axis=1)
            deI[L.name] = np.where(hold[:, None], 0.0, e)
        return StepOutput(u_lim, u, limited, y_ref, err, y_trim, deI, dxr, point, lookups, engage)

    def step(self, state: LawState, x: np.ndarray, y: np.ndarray, commands: Mapping[str, np.ndarray],
             dt: float) -> StepOutput:
        """The discrete law at one sample: compute the held command and advance ``state`` by ``dt``.

        ``e_yI += dt * e`` (conditioned, see :meth:`evaluate`), ``x_ref = Phi x_ref + Gamma r``
        (exact ZOH of the reference model looked up at this sample). Returns what
        :meth:`evaluate` returns; ``state`` is updated in place.
        """
        out = self.evaluate(state, x, y, commands, dt)
        N = x.shape[0]
        for L in self.loops:
            state.e_yI[L.name] = state.e_yI[L.name] + dt * out.d_e_yI[L.name]
            if L.n_ref:
                g = out.gains[L.name]
                Phi, Gam = self._discrete_ref(L.name, g.A_ref, g.B_ref, dt)
                r = commands.get(L.name)
                r = np.zeros((N, len(L.outputs))) if r is None else np.broadcast_to(r, (N, len(L.outputs)))
                state.x_ref[L.name] = _mv(Phi, state.x_ref[L.name]) + _mv(Gam, r)
        state.u_applied = out.u.copy()
        state.limited = out.limited.copy()
        for name, eng in out.engage.items():
            state.engage[name] = eng.copy()
        return out

    def _discrete_ref(self, name: str, A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """ZOH of the looked-up reference model. First- and second-order reference models are the
        same at every node, so interpolated ones agree to round-off: then one discretization
        (of the first row) serves the batch and is cached."""
        A0, B0 = A[0], B[0]
        tol = 1e-13 * (1.0 + np.abs(A0).max(initial=0.0) + np.abs(B0).max(initial=0.0))
        if np.abs(A - A0).max(initial=0.0) <= tol and np.abs(B - B0).max(initial=0.0) <= tol:
            hit = self._zoh_cache.get(name)
            if hit is None or hit[2] != dt or not (np.array_equal(hit[0], A0) and np.array_equal(hit[1], B0)):
                Phi, Gam = zoh(A0, B0, dt)
                hit = (A0.copy(), B0.copy(), dt, Phi, Gam)
                self._zoh_cache[name] = hit
            return hit[3], hit[4]
        return zoh(A, B, dt)


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product ``(N, a, b) @ (N, b) -> (N, a)`` (zero-size safe)."""
    if M.shape[-1] == 0:
        return np.zeros((*np.broadcast_shapes(M.shape[:-2], v.shape[:-1]), M.shape[-2]))
    return np.einsum("...ij,...j->...i", M, v)


# ------------------------------------------------------------------------------------------ actuators


@dataclass(frozen=True)
class Actuators:
    """Surface actuators of the driven inputs, written as CasADi expressions for the plant integrator.

    Per input, with command ``c`` (already position-limited by the law), position limits
    ``[lo, hi]`` and rate limit ``R`` (``inf``: none):

    * ideal (no ``[margins.actuators]`` entry): no state, surface ``= c`` (the law slews ``c``);
    * first order ``tau``: ``d delta/dt = clip((c - delta) / tau, -R, R)``;
    * second order ``w, zeta``: states ``(delta, v)``, ``dv/dt = w^2 (c - delta) - 2 zeta w v``,
      ``d delta/dt = clip(v, -R, R)``;

    the surface the aircraft sees is ``clip(delta, lo, hi)``. Forms and parameters are those of
    :class:`schedgen.analysis.margins.Dynamics` (the ``[margins.actuators]`` table), so the
    simulated loop has the actuators the margins were computed with.

    Parameters
    ----------
    inputs : tuple of str
        Driven inputs, in the law's order.
    dynamics : dict of str to Dynamics
    limits : dict of str to (float, float)
    rates : dict of str to float
    """

    inputs: tuple[str, ...]
    dynamics: dict[str, Dynamics] = field(default_factory=dict)
    limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    rates: dict[str, float] = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        """Number of actuator states."""
        return sum(self._order(u) for u in self.inputs)

    def _order(self, u: str) -> int:
        d = self.dynamics.get(u)
        return 0 if d is None else (1 if d.kind == "first_order" else 2)

    def ideal(self) -> dict[str, bool]:
        """Input -> True when it has no actuator dynamics."""
        return {u: self._order(u) == 0 for u in self.inputs}

    def initial(self, surfaces: np.ndarray) -> np.ndarray:
        """``(N, n_states)`` actuator states at rest at ``surfaces`` (N, m_driven)."""
        cols = []
        for j, u in enumerate(self.inputs):
            k = self._order(u)
            if k >= 1:
                cols.append(surfaces[:, j])
            if k == 2:
                cols.append(np.zeros(surfaces.shape[0]))
        return np.stack(cols, axis=1) if cols else np.zeros((surfaces.shape[0], 0))

    def expressions(self, a: Any, c: Any) -> tuple[Any, Any]:
        """CasADi ``(d a/dt, surfaces)`` for actuator states ``a`` and commands ``c``."""
        import casadi as ca

        da, surf, at = [], [], 0
        for j, u in enumerate(self.inputs):
            lo, hi = self.limits.get(u, (-np.inf, np.inf))
            R = self.rates.get(u, np.inf)
            d = self.dynamics.get(u)
            if d is None:
                surf.append(c[j])
                continue
            delta = a[at]
            if d.kind == "first_order":
                da.append(_clip(ca, (c[j] - delta) / d.time_constant, -R, R))
                at += 1
            else:
                v = a[at + 1]
                w, z = d.natural_frequency, d.damping
                da += [_clip(ca, v, -R, R), w * w * (c[j] - delta) - 2.0 * z * w * v]
                at += 2
            surf.append(_clip(ca, delta, lo, hi))
        return (ca.vertcat(*da) if da else ca.SX(0, 1)), ca.vertcat(*surf)


def _clip(ca: Any, v: Any, lo: float, hi: float) -> Any:
    if np.isfinite(hi):
        v = ca.fmin(v, hi)
    if np.isfinite(lo):
        v = ca.fmax(v, lo)
    return v
