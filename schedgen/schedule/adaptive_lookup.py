"""Lookup of the adaptive design data of ``/design/<loop>/adaptive`` (chapter 30.5).

The adaptive law's scheduled matrices (servo system ``A``, ``B``; reference model ``A_cl``,
``B_cl``; baseline ``K_servo``; ``P``, ``P_nu``, ``L_nu``, ``P B``, ``P_nu^-1 B``; ``theta_max``;
``e0``) are interpolated between nodes exactly like the gains (same stencils, same hole
policy: :meth:`schedgen.schedule.lookup.Schedule.lookup`), through
:meth:`Schedule.lookup_adaptive`. ``Theta`` is a state of the law, never a table.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from schedgen.design.adaptive.data import ModeMatrices
from schedgen.errors import LookupError_
from schedgen.schedule.file import ADAPTIVE_FIELDS
from schedgen.schedule.tables import node_table

if TYPE_CHECKING:
    from schedgen.schedule.lookup import Schedule, ScheduleLoop

__all__ = ["ADAPTIVE_FIELDS", "ADAPTIVE_DIMS", "AdaptiveTables", "AdaptiveLookup", "adaptive_loop", "lookup_adaptive"]


@dataclass(frozen=True, eq=False)
class AdaptiveTables:
    """A loop's adaptive data in memory: the interpolation table and the law's constants.

    Attributes
    ----------
    loop : ScheduleLoop
        Table of :data:`ADAPTIVE_FIELDS` in the layout the lookup's gather uses.
    gamma : numpy.ndarray
        ``(N_phi,)`` diagonal of ``Gamma``.
    regressor : list of str
        Entry names of ``Phi``.
    attrs : dict
        The ``[design.adaptive]`` spec as stored (mode, nu, epsilon, delta, modification, sigma, ...).
    names : dict
        Label lists ``servo_state``, ``loop_input``, ``command``, ``regressor``.
    units : dict
        Per field of :data:`ADAPTIVE_FIELDS`, its unit (or how each element's unit follows from the labels').
    """

    loop: Any
    gamma: np.ndarray
    regressor: list[str]
    attrs: dict[str, Any]
    names: dict[str, list[str]] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)


#: Row and column label sets of each adaptive field (``()``: a scalar per node).
ADAPTIVE_DIMS: dict[str, tuple[str, ...]] = {
    "A": ("servo_state", "servo_state"), "B": ("servo_state", "loop_input"), "A_cl": ("servo_state", "servo_state"),
    "B_cl": ("servo_state", "command"), "K_servo": ("loop_input", "servo_state"), "P": ("servo_state", "servo_state"),
    "P_nu": ("servo_state", "servo_state"), "L_nu": ("servo_state", "servo_state"), "PB": ("servo_state", "loop_input"),
    "Pnu_inv_B": ("servo_state", "loop_input"), "theta_max": ("loop_input",), "e0": (),
}


def adaptive_loop(base: ScheduleLoop, data: Mapping[str, Any]) -> AdaptiveTables:
    """Build the in-memory adaptive tables of a loop from :func:`schedgen.schedule.file.read_adaptive`."""
    ScheduleLoop = type(base)  # the lookup's own loop record (no import back into schedule/lookup.py)
    designed = np.asarray(data["designed"], bool)
    shape = designed.shape
    raw, shapes, offsets, table, source = node_table({k: np.asarray(data["fields"][k], float) for k in ADAPTIVE_FIELDS},
                                                     designed)
    reason = np.array(data["reason"], dtype=object).reshape(shape)
    reason[designed] = ""
    reason[~designed & (reason == "")] = "no adaptive design"
    L = ScheduleLoop(name=base.name, states=base.states, inputs=base.inputs, outputs=base.outputs,
                     ref_states=base.ref_states, commands=base.commands, units=base.units, control_law=base.control_law,
                     designed=designed, reason=reason, shapes=shapes, source=source, _raw=raw, _table=table,
                     _offsets=offsets)
    return AdaptiveTables(L, np.asarray(data["gamma"], float), list(data["regressor"]), dict(data["attrs"]),
                          dict(data.get("labels", {})), dict(data.get("units", {})))


class AdaptiveLookup(ModeMatrices):
    """Interpolated adaptive matrices of one loop (attribute per field of :data:`ADAPTIVE_FIELDS`).

    ``A``, ``A_cl``, ``P``, ``P_nu``, ``L_nu``: ``(..., n, n)``; ``B``, ``PB``, ``Pnu_inv_B``:
    ``(..., n, m)``; ``B_cl``: ``(..., n, p)``; ``K_servo``: ``(..., m, n)``; ``theta_max``:
    ``(..., m)``; ``e0``: ``(...)``. ``WB`` and ``L`` are the mode's law weight and reference-model
    error feedback. Also: ``gamma``, ``regressor``, ``mode``, ``spec`` (stored attributes),
    ``outside``, ``filled``.
    """

    def __init__(self, gains: Any, tables: AdaptiveTables) -> None:
        self._g, self.tables = gains, tables
        self.gamma, self.regressor, self.spec = tables.gamma, tables.regressor, tables.attrs
        self.mode = str(tables.attrs.get("mode", "mrac"))
        self.outside, self.filled, self.point = gains.outside, gains.filled, gains.point

    def labels(self, name: str) -> tuple[list[str], list[str]]:
        """Row and column labels of field ``name`` (no columns for vectors, neither for ``e0``)."""
        dims = ADAPTIVE_DIMS[name]
        sets = [list(self.tables.names.get(d, [])) for d in dims]
        return (sets[0] if sets else [], sets[1] if len(sets) > 1 else [])

    def field_unit(self, name: str) -> str:
        """The stored unit of field ``name`` (element units in terms of the label units for matrices)."""
        return self.tables.units.get(name, "")

    def __getattr__(self, name: str) -> np.ndarray:
        if name in ADAPTIVE_FIELDS:
            return self._g.get(name)
        raise AttributeError(name)


def lookup_adaptive(sched: Schedule, loop: str, *, method: str = "linear", extrapolate: str = "clamp",
                    holes: str = "error", **at: Any) -> AdaptiveLookup:
    """:meth:`Schedule.lookup_adaptive` (see there)."""
    sched.loop(loop)
    tables = sched._adaptive.get(loop)
    if tables is None:
        raise LookupError_(f"lookup: loop '{loop}' of '{sched.path}' has no adaptive design "
                           "(add a [design.adaptive] table to the loop and run 'schedgen design')")
    sched._check_query(method, extrapolate, holes, at)  # options and axis keywords, as the gains' lookup
    if not tables.loop.any_designed:
        raise LookupError_(f"lookup: loop '{loop}' has no adaptive design at any node of '{sched.path.name}'")
    stencil = sched._stencil([at[a] for a in sched.axes], method, extrapolate)  # it checks the values
    g = sched._gather(tables.loop, stencil, holes, ADAPTIVE_FIELDS, method)
    return AdaptiveLookup(g, tables)
