"""The result of a lookup: interpolated gains, reference model and trim values, with labels and units."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from schedgen.schedule.lookup import ScheduleLoop

__all__ = ["FIELDS", "GAIN_FIELDS", "HoleFilledWarning", "FilledNode", "Gains", "field_labels", "format_point"]

#: Every interpolated quantity of a loop, in table order.
FIELDS: tuple[str, ...] = ("K_I", "K_Px", "K_Pxref", "A_ref", "B_ref", "C_ref", "D_ref", "x_trim", "u_trim", "y_trim")
#: The feedback and feedforward gains.
GAIN_FIELDS: tuple[str, ...] = ("K_I", "K_Px", "K_Pxref")

# (row label set, column label set) of each field; None: a vector
_DIMS: dict[str, tuple[str, str | None]] = {
    "K_I": ("input", "output"), "K_Px": ("input", "state"), "K_Pxref": ("input", "ref_state"),
    "A_ref": ("ref_state", "ref_state"), "B_ref": ("ref_state", "command"), "C_ref": ("output", "ref_state"),
    "D_ref": ("output", "command"), "x_trim": ("state", None), "u_trim": ("input", None), "y_trim": ("output", None),
}


class HoleFilledWarning(UserWarning):
    """A lookup with ``holes="nearest"`` used a node filled from its nearest designed node."""


@dataclass(frozen=True)
class FilledNode:
    """A hole used by a lookup and the designed node its values were copied from.

    Attributes
    ----------
    node : dict of str to float
        Axis values of the hole.
    source : dict of str to float
        Axis values of the designed node whose values it holds.
    reason : str
        Why the node is a hole.
    """

    node: dict[str, float]
    source: dict[str, float]
    reason: str

    def __str__(self) -> str:
        return f"{format_point(self.node)} (filled from {format_point(self.source)}; hole because: {self.reason})"


def format_point(point: dict[str, float]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in point.items())


class Gains:
    """Interpolated design quantities of one loop at one or many query points.

    Arrays have the broadcast shape of the query arrays as leading dimensions (none for scalar
    queries), then the field's own shape. The control law they belong to is :attr:`control_law`.
    The arrays are views into one block computed by the lookup (sliced on access, so a scalar
    lookup costs only what it computes).

    Built by :meth:`schedgen.schedule.Schedule.lookup`, not by users.

    Parameters
    ----------
    loop : ScheduleLoop
        The loop the values belong to (the :attr:`loop` attribute is its name).
    data : numpy.ndarray
        ``(..., F)`` interpolated table values of the requested fields.
    layout : list of tuple
        ``(field, start, stop)``: the columns of ``data`` holding each field.
    lead : tuple of int
        Leading (query) shape of every field.
    point, outside, filled, filled_nodes, method
        As the attributes of the same names.

    Attributes
    ----------
    loop : str
    K_I : numpy.ndarray
        ``(..., m, p)`` integral gain, rows :attr:`inputs`, columns :attr:`outputs`.
    K_Px : numpy.ndarray
        ``(..., m, n)`` state gain, columns :attr:`states`.
    K_Pxref : numpy.ndarray
        ``(..., m, n_ref)`` reference-state gain, columns :attr:`ref_states`.
    A_ref, B_ref, C_ref, D_ref : numpy.ndarray
        Reference model ``(..., n_ref, n_ref)``, ``(..., n_ref, p)``, ``(..., p, n_ref)``, ``(..., p, p)``.
    x_trim, u_trim, y_trim : numpy.ndarray
        ``(..., n)``, ``(..., m)``, ``(..., p)`` trim values of the loop states, inputs and outputs.
        Fields not requested with ``fields=`` are empty arrays.
    point : dict of str to numpy.ndarray or float
        The query, per axis, as given (before clamping).
    outside : numpy.ndarray or bool
        True where the query was outside the grid and was clamped onto it.
    filled : numpy.ndarray or bool
        True where a filled hole was used (only possible with ``holes="nearest"``).
    filled_nodes : list of FilledNode
        The filled holes used by any query of this call.
    method : str
    states, inputs, outputs, ref_states, commands : tuple of str
        Labels of ``x_p``, ``u``, ``y_p``, ``x_ref`` and the commands ``r``.
    units : dict of str to str
        Unit of every label above.
    control_law : str
    """

    __slots__ = ("_loop", "_data", "_layout", "_lead", "point", "outside", "filled", "filled_nodes", "method")

    def __init__(self, loop: ScheduleLoop, data: np.ndarray, layout: list[tuple[str, int, int]], lead: tuple[int, ...],
                 point: dict[str, Any], outside: Any, filled: Any, filled_nodes: list[FilledNode], method: str) -> None:
        self._loop, self._data, self._layout, self._lead = loop, data, layout, lead
        self.point, self.outside, self.filled, self.filled_nodes, self.method = point, outside, filled, filled_nodes, method

    def get(self, name: str) -> np.ndarray:
        """Field ``name`` of :data:`FIELDS` (also available as an attribute)."""
        shape = self._loop.shapes[name]
        for key, a, b in self._layout:
            if key == name:
                return self._data[..., a:b].reshape((*self._lead, *shape))  # a tuple: () for a scalar field at a scalar query
        if name not in FIELDS:
            raise KeyError(name)
        return np.empty((*self._lead, *(0 for _ in shape)))

    K_I = property(lambda self: self.get("K_I"), doc="Integral gain ``(..., m, p)``.")
    K_Px = property(lambda self: self.get("K_Px"), doc="State gain ``(..., m, n)``.")
    K_Pxref = property(lambda self: self.get("K_Pxref"), doc="Reference-state gain ``(..., m, n_ref)``.")
    A_ref = property(lambda self: self.get("A_ref"), doc="Reference model A ``(..., n_ref, n_ref)``.")
    B_ref = property(lambda self: self.get("B_ref"), doc="Reference model B ``(..., n_ref, p)``.")
    C_ref = property(lambda self: self.get("C_ref"), doc="Reference model C ``(..., p, n_ref)``.")
    D_ref = property(lambda self: self.get("D_ref"), doc="Reference model D ``(..., p, p)``.")
    x_trim = property(lambda self: self.get("x_trim"), doc="Trim loop states ``(..., n)``.")
    u_trim = property(lambda self: self.get("u_trim"), doc="Trim loop inputs ``(..., m)``.")
    y_trim = property(lambda self: self.get("y_trim"), doc="Trim regulated outputs ``(..., p)``.")
    loop = property(lambda self: self._loop.name, doc="Loop name.")
    states = property(lambda self: self._loop.states, doc="Loop state labels.")
    inputs = property(lambda self: self._loop.inputs, doc="Loop input labels.")
    outputs = property(lambda self: self._loop.outputs, doc="Regulated output labels.")
    ref_states = property(lambda self: self._loop.ref_states, doc="Reference-model state labels.")
    commands = property(lambda self: self._loop.commands, doc="Command labels.")
    units = property(lambda self: self._loop.units, doc="Unit of every label.")
    control_law = property(lambda self: self._loop.control_law, doc="The control law the gains belong to.")

    def labels(self, name: str) -> tuple[list[str], list[str]]:
        """Row and column labels of field ``name`` (each ``"label [unit]"``; no columns for vectors)."""
        return self._loop.labels(name)

    @staticmethod
    def field_unit(name: str) -> str:
        """The unit of field ``name`` as text (``"input unit / state unit"`` for ``K_Px``)."""
        return _field_unit(name)

    def as_dict(self) -> dict[str, np.ndarray]:
        """Every field by name."""
        return {name: self.get(name) for name in FIELDS}

    def __repr__(self) -> str:
        where = format_point(self.point) if not self._lead else f"{self._lead} queries"
        return f"Gains(loop={self.loop!r}, {where}, method={self.method!r}, filled={self.filled_nodes != []})"


def _field_unit(name: str) -> str:
    return {
        "K_I": "input unit / (output unit * s)", "K_Px": "input unit / state unit",
        "K_Pxref": "input unit / reference-state unit", "A_ref": "1/s", "B_ref": "mixed", "C_ref": "mixed",
        "D_ref": "1", "x_trim": "state units", "u_trim": "input units", "y_trim": "output units",
    }[name]


def field_labels(name, states, inputs, outputs, ref_states, commands, units) -> tuple[list[str], list[str]]:  # type: ignore[no-untyped-def]
    sets = {"input": inputs, "output": outputs, "state": states, "ref_state": ref_states, "command": commands}
    rows, cols = _DIMS[name]

    def lab(names: Sequence[str]) -> list[str]:
        return [f"{n} [{units.get(n, '') or '1'}]" for n in names]

    return lab(sets[rows]), (lab(sets[cols]) if cols else [])
