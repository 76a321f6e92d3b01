"""python-control objects of a scheduled loop at one flight condition.

At a query point the loop plant ``(A_p, B_p, C_p, D_p)`` stored with the design and the gains,
reference model and trim values are interpolated with the lookup's own scheme (the same
stencils and weights as :meth:`schedgen.schedule.lookup.Schedule.lookup`; holes follow its
``holes`` rule). :func:`to_control` returns them as python-control state-space systems with
named signals:

* ``plant``: ``d/dt x_p = A_p x_p + B_p u``, outputs the plant states ``x_p`` (named as the loop
  states) and the regulated outputs ``y_<output> = C_p x_p + D_p u`` (deviations from trim, 30.11);
* ``controller``: the LQR PI law with its reference model (30.13, 30.27): states ``e_<output>``
  (integrated tracking errors) and the reference-model states; inputs the commands, ``x_p`` and
  ``y_<output>``; outputs the plant inputs ``u = -K_I e_yI - K_Px x_p - K_Pxref x_ref`` and the
  reference outputs ``<output>_ref = C_ref x_ref + D_ref r``;
* ``reference``: the reference model alone, commands -> ``<output>_ref``;
* ``closed_loop``: the plant and the law connected by signal name (:func:`control.interconnect`),
  commands -> ``y_<output>``, ``<output>_ref`` and ``u``; the ideal model-following loop of
  30.28, without actuators or delays (the hook for a nonlinear simulation is
  :func:`schedgen.export.point.plot_point`'s ``simulate`` argument).

:func:`loop_at_a_time` evaluates the loops broken at the plant input with the ``[margins]``
actuators and delays (what the margins stage analyses), one channel at a time:
``L_i = 1 / S_ii - 1``, ``S = (I + L_I)^-1``, ``L_I = -K(jw) H(jw)`` in the negative-feedback sign
convention of :mod:`schedgen.analysis.margins.compute`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from schedgen.errors import LookupError_, SchedgenError

__all__ = ["ControlModels", "to_control", "loop_at_a_time", "loop_plant"]

PLANT_FIELDS = ("A_p", "B_p", "C_p", "D_p")


@dataclass(frozen=True)
class ControlModels:
    """One loop at one flight condition, as python-control systems (module docstring).

    Attributes
    ----------
    plant, controller, reference, closed_loop : control.StateSpace
    gains : Gains
        The interpolated gains, reference model and trim values (:class:`schedgen.schedule.gains.Gains`).
    A_p, B_p, C_p, D_p : numpy.ndarray
        The interpolated loop plant.
    point : dict of str to float
    commands, outputs : list of str
        Input names of ``closed_loop`` and its regulated-output names (``y_<output>``).
    """

    plant: Any
    controller: Any
    reference: Any
    closed_loop: Any
    gains: Any
    A_p: np.ndarray
    B_p: np.ndarray
    C_p: np.ndarray
    D_p: np.ndarray
    point: dict[str, float]
    commands: list[str]
    outputs: list[str]


def _control() -> Any:
    try:
        import control
    except ImportError:  # a runtime dependency; only a broken install lacks it
        raise SchedgenError("to_control: python-control is not installed; pip install control") from None
    return control


def loop_plant(schedule: Any, loop: str, *, method: str = "linear", extrapolate: str = "clamp", holes: str = "error",
               **point: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The stored loop plant ``(A_p, B_p, C_p, D_p)`` interpolated at ``point`` like the gains.

    Holes are filled from the nearest designed node (as the lookup does); whether a query may use
    one is decided by the gain lookup, which runs first in :func:`to_control`.

    Parameters
    ----------
    schedule : Schedule
        An open schedule.
    loop : str
        Loop name.
    method, extrapolate : str
        As in :meth:`Schedule.lookup` (the same stencils and weights).
    holes : str
        Accepted for symmetry with :func:`to_control`; holes are always filled here.
    **point : float
        One value per grid axis.

    Returns
    -------
    tuple of numpy.ndarray
        ``(A_p, B_p, C_p, D_p)`` at the point (deviations from trim).
    """
    from schedgen.schedule.file import read_design_groups
    from schedgen.schedule.tables import Axis, stencil_scalar

    L = schedule.loop(loop)
    stored = read_design_groups(schedule.path, [loop])[loop]
    missing = [k for k in PLANT_FIELDS if k not in stored]
    if missing:
        raise LookupError_(f"to_control: '{schedule.path}' /design/{loop} lacks {missing}")
    axes = [Axis(a, schedule.breakpoints[a], schedule.axis_units.get(a, "")) for a in schedule.axes]
    per_axis = [stencil_scalar(ax, float(point[ax.name]), method, extrapolate) for ax in axes]
    src = L.source.ravel()
    n = L.designed.size
    out = []
    for k in PLANT_FIELDS:
        a = np.asarray(stored[k], float)
        flat = a.reshape(n, *a.shape[L.designed.ndim:])[src]
        table = flat.reshape(a.shape)
        value = np.zeros(a.shape[L.designed.ndim:])
        for combo in np.ndindex(*[len(w) for _, w, _ in per_axis]):
            w = np.prod([per_axis[d][1][j] for d, j in enumerate(combo)])
            if w != 0.0:
                value = value + w * table[tuple(per_axis[d][0] + j for d, j in enumerate(combo))]
        out.append(value)
    return out[0], out[1], out[2], out[3]


def to_control(schedule: Any, loop: str, *, method: str = "linear", extrapolate: str = "clamp", holes: str = "error",
               **point: float) -> ControlModels:
    """python-control systems of ``loop`` at a flight condition (module docstring).

    Parameters
    ----------
    schedule : Schedule
        An open schedule (:func:`schedgen.open_schedule`).
    loop : str
        Loop name.
    method, extrapolate, holes : str
        As in :meth:`Schedule.lookup`.
    **point : float
        One value per grid axis, e.g. ``altitude=10000.0, airspeed=500.0``.

    Returns
    -------
    ControlModels

    Raises
    ------
    LookupError_
        As :meth:`Schedule.lookup` (unknown loop or axis, hole, outside the grid).
    """
    ct = _control()
    g = schedule.lookup(loop, method=method, extrapolate=extrapolate, holes=holes, **point)
    if np.ndim(g.K_I) != 2:
        raise LookupError_("to_control: give one scalar value per grid axis")
    A_p, B_p, C_p, D_p = loop_plant(schedule, loop, method=method, extrapolate=extrapolate, holes=holes, **point)
    states, inputs, outs = list(g.states), list(g.inputs), list(g.outputs)
    n, m, p = len(states), len(inputs), len(outs)
    ref_states, commands = list(g.ref_states), list(g.commands)
    nr = len(ref_states)
    y_names = [f"y_{y}" for y in outs]
    ref_out = [f"{y}_ref" for y in outs]
    plant = ct.ss(A_p, B_p, np.vstack([np.eye(n), C_p]), np.vstack([np.zeros((n, m)), D_p]),
                  inputs=inputs, outputs=[*states, *y_names], states=states, name="plant")
    K_I, K_Px, K_Pxref = g.K_I, g.K_Px, g.K_Pxref
    A_ref, B_ref, C_ref, D_ref = g.A_ref, g.B_ref, g.C_ref, g.D_ref
    # controller states (e_yI, x_ref); inputs (r, x_p, y_p); outputs (u, y_ref)
    Ak = np.block([[np.zeros((p, p)), -C_ref], [np.zeros((nr, p)), A_ref]])
    Bk = np.block([[-D_ref, np.zeros((p, n)), np.eye(p)], [B_ref, np.zeros((nr, n)), np.zeros((nr, p))]])
    Ck = np.block([[-K_I, -K_Pxref], [np.zeros((p, p)), C_ref]])
    Dk = np.block([[np.zeros((m, p)), -K_Px, np.zeros((m, p))], [D_ref, np.zeros((p, n)), np.zeros((p, p))]])
    controller = ct.ss(Ak, Bk, Ck, Dk, inputs=[*commands, *states, *y_names], outputs=[*inputs, *ref_out],
                       states=[*(f"e_{y}" for y in outs), *ref_states], name="controller")
    reference = ct.ss(A_ref, B_ref, C_ref, D_ref, inputs=commands, outputs=ref_out, states=ref_states, name="reference")
    # The closed loop is connected from three pieces (reference model with its states as outputs,
    # the PI law, the plant) rather than from ``controller``: python-control's algebraic-loop test
    # iterates (number of systems + 1) times, too few for plant D_p -> y_p -> integrator with two.
    ref_full = ct.ss(A_ref, B_ref, np.vstack([C_ref, np.eye(nr)]), np.vstack([D_ref, np.zeros((nr, p))]),
                     inputs=commands, outputs=[*ref_out, *(f"xr_{r}" for r in ref_states)], states=ref_states,
                     name="reference_model")
    law = ct.ss(np.zeros((p, p)), np.hstack([-np.eye(p), np.zeros((p, nr + n)), np.eye(p)]), -K_I,
                np.hstack([np.zeros((m, p)), -K_Pxref, -K_Px, np.zeros((m, p))]),
                inputs=[*ref_out, *(f"xr_{r}" for r in ref_states), *states, *y_names], outputs=inputs,
                states=[f"e_{y}" for y in outs], name="pi_law")
    closed = ct.interconnect([plant, ref_full, law], inputs=commands, outputs=[*y_names, *ref_out, *inputs],
                             name="closed_loop")
    return ControlModels(plant, controller, reference, closed, g, A_p, B_p, C_p, D_p,
                         {k: float(v) for k, v in point.items()}, commands, y_names)


def loop_at_a_time(models: ControlModels, w: np.ndarray, spec: Any = None) -> np.ndarray:
    """Loop-at-a-time responses ``L_i(jw)`` broken at the plant input, shape ``(len(w), m)``.

    Parameters
    ----------
    models : ControlModels
    w : numpy.ndarray
        Frequencies, rad/s.
    spec : MarginsSpec, optional
        Actuators and delays at the plant input (and sensors at the states) as in the margins
        stage; ideal when omitted.

    Returns
    -------
    numpy.ndarray
        Complex; negative-feedback convention: the channel's closed loop is ``L_i / (1 + L_i)``,
        the phase margin ``angle(-L_i)`` at ``|L_i| = 1``.
    """
    g = models.gains
    A, B, C, D = models.A_p, models.B_p, models.C_p, models.D_p
    K_I, K_Px = g.K_I, g.K_Px
    n, m = B.shape
    w = np.asarray(w, float)
    jw = 1j * w[:, None, None]

    from schedgen.analysis.margins.frequency import channel_response, channel_table

    def channels(names: Any, dyn: dict, delays: dict) -> np.ndarray:
        return channel_response(*channel_table(names, dyn or {}, delays or {}), w, True)

    act = channels(g.inputs, getattr(spec, "actuators", {}), getattr(spec, "delays", {}))
    sens = channels(g.states, getattr(spec, "sensors", {}), getattr(spec, "sensor_delays", {}))
    P = np.linalg.solve(jw * np.eye(n) - A, np.broadcast_to(B.astype(complex), (w.size, n, m)))
    H = sens[:, :, None] * P * act[:, None, :]
    # controller with r = 0 (as the margins stage): d/dt e = C_p x_m + D_p u_a, u_c = -K_I e - K_Px x_m,
    # u_a the actuated inputs (the regulated output is measured on the aircraft)
    Kc = -K_I @ (C / jw) - K_Px
    LI = -Kc @ H - (-K_I @ (D / jw)) * act[:, None, :]
    S = np.linalg.inv(np.eye(m) + LI)
    return 1.0 / np.diagonal(S, axis1=1, axis2=2) - 1.0
