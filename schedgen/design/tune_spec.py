"""The ``[design.tune]`` table of a loop: goals of the tuned design and the weights that may move.

Parsed by :func:`schedgen.design.loops.parse_design` (one validation pass, one-line errors); the
search itself is :mod:`schedgen.design.tune`. This module imports nothing from the design package
so that the loop parser can use it.

Goals (every one optional, at least one required), per commanded output, on the linear closed loop
with the ``[margins]`` actuators:

* ``rise_time_ratio`` — the output's 10–90 % step rise time over the reference model's own;
* ``tracking_error`` — peak ``|y_p - y_ref|`` over the step amplitude;
* ``peak_input`` — peak ``|u_i|`` (surface position, after the actuator) per unit command, in input
  units per output unit: ``p`` values (one bound for every input) or a ``p x m`` matrix;
* ``margins`` (default ``true``) — the ``[margins]`` gain/phase requirement at the plant input and
  output, with its actuators, sensors and delays.

Tunable weights, ``[min, max]`` ranges:

* ``integral_range`` — per output, the diagonal integral weight ``Q_I[j, j]`` (absolute value; a
  full ``weights.integral`` matrix is rescaled by the congruence ``S Q_I S``, ``S`` diagonal);
  ``min == max`` keeps that output's weight fixed;
* ``state_scale_range`` — a common multiplier on ``weights.state``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from schedgen._validate import as_float, as_float_list, as_table, check_keys
from schedgen.errors import ConfigError

__all__ = ["TUNE_KEYS", "TuneSpec", "parse_tune", "attach_margins"]

#: Keys accepted in ``[design.tune]``.
TUNE_KEYS: tuple[str, ...] = (
    "rise_time_ratio",
    "tracking_error",
    "peak_input",
    "margins",
    "integral_range",
    "state_scale_range",
    "horizon",
)


@dataclass(frozen=True, eq=False)
class TuneSpec:
    """One loop's validated ``[design.tune]`` table.

    Parameters
    ----------
    rise_time_ratio : float or None
        Largest allowed rise time over the reference model's, each commanded output.
    tracking_error : float or None
        Largest allowed peak ``|y - y_ref| / amplitude``, each commanded output.
    peak_input : numpy.ndarray or None
        ``(p, m)`` largest allowed peak ``|u_i|`` per unit command on output ``j``.
    margins : bool
        Whether the ``[margins]`` requirement is a goal.
    integral_range : numpy.ndarray
        ``(p, 2)`` bounds of each diagonal integral weight (``min == max``: fixed).
    state_scale_range : numpy.ndarray
        ``(2,)`` bounds of the state-weight multiplier (``[1, 1]``: fixed).
    horizon : float
        Step-response length in multiples of the slowest reference-model rise time.
    margins_spec : object or None
        The configuration's :class:`~schedgen.analysis.margins.spec.MarginsSpec`, attached by
        :mod:`schedgen.config` after ``[margins]`` is parsed (actuators for the step responses and
        the requirement).
    """

    rise_time_ratio: float | None
    tracking_error: float | None
    peak_input: np.ndarray | None
    margins: bool
    integral_range: np.ndarray
    state_scale_range: np.ndarray
    horizon: float = 8.0
    margins_spec: Any = None

    @property
    def tunable(self) -> list[tuple[str, int]]:
        """The moving parameters: ``("integral", j)`` per free output, ``("state", 0)``."""
        out = [("integral", j) for j in range(len(self.integral_range)) if self.integral_range[j, 0] < self.integral_range[j, 1]]
        if self.state_scale_range[0] < self.state_scale_range[1]:
            out.append(("state", 0))
        return out

    def describe(self, outputs: Sequence[str], inputs: Sequence[str]) -> str:
        """One line of the goals and ranges (stored on ``/design/<loop>``)."""
        goals = []
        if self.rise_time_ratio is not None:
            goals.append(f"rise_time_ratio <= {self.rise_time_ratio:g}")
        if self.tracking_error is not None:
            goals.append(f"tracking_error <= {self.tracking_error:g}")
        if self.peak_input is not None:
            goals.append("peak_input <= " + "; ".join(
                f"{u} per {y}: {self.peak_input[j, i]:g}" for j, y in enumerate(outputs) for i, u in enumerate(inputs)))
        if self.margins:
            goals.append("margins ([margins] requirement with actuators)")
        ranges = [f"integral[{y}] in [{lo:g}, {hi:g}]" for y, (lo, hi) in zip(outputs, self.integral_range)]
        ranges.append(f"state_scale in [{self.state_scale_range[0]:g}, {self.state_scale_range[1]:g}]")
        return "goals: " + ", ".join(goals) + "; weights: " + ", ".join(ranges)


#: Bounds of a tuned weight, as for ``[design.weights]`` (only ratios matter; beyond them the
#: Riccati equation loses the digits the design needs).
WEIGHT_RANGE = (1e-12, 1e12)


def _range(value: Any, where: str, scale: float = 1.0, what: str = "weight") -> tuple[float, float]:
    """A ``[min, max]`` pair whose ``scale`` multiples (the weights it gives) lie in :data:`WEIGHT_RANGE`."""
    lo, hi = as_float_list(value, where, length=2, positive=True)
    if lo > hi:
        raise ConfigError(f"{where}: got [{lo:g}, {hi:g}], expected [min, max] with min <= max")
    low, high = WEIGHT_RANGE
    if not (low <= lo * scale and hi * scale <= high):
        shown = f"[{low / scale:g}, {high / scale:g}]" if scale != 1.0 else f"[{low:g}, {high:g}]"
        raise ConfigError(f"{where}: got [{lo:g}, {hi:g}], expected values within {shown}: the {what} it gives must lie "
                          f"between {low:g} and {high:g}, like [design.weights] (only ratios of weights matter)")
    return lo, hi


def parse_tune(raw: Any, where: str, outputs: Sequence[str], inputs: Sequence[str], Q_I: np.ndarray,
               Q_x: np.ndarray | None = None) -> TuneSpec:
    """Validate a ``[design.tune]`` table.

    Parameters
    ----------
    raw : dict
        The parsed table.
    where : str
        Its dotted path for error messages (``"design[0].tune"``).
    outputs, inputs : sequence of str
        The loop's regulated outputs (``p``) and inputs (``m``).
    Q_I : numpy.ndarray
        The configured integral weight (its diagonal is the default of a fixed output).
    Q_x : numpy.ndarray, optional
        The configured state weight: ``state_scale_range`` times its largest entry must stay a weight.

    Returns
    -------
    TuneSpec

    Raises
    ------
    ConfigError
        Unknown keys, non-positive goals, a malformed range, no goal or nothing to tune.
    """
    table: Mapping[str, Any] = as_table(raw, where)
    check_keys(table, TUNE_KEYS, where)
    p, m = len(outputs), len(inputs)
    goal = lambda k: as_float(table[k], f"{where}.{k}", positive=True) if k in table else None  # noqa: E731
    rise, track = goal("rise_time_ratio"), goal("tracking_error")
    peak = None
    if "peak_input" in table:
        value = table["peak_input"]
        if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
            if len(value) != p:
                raise ConfigError(f"{where}.peak_input: got {len(value)} rows, expected one per output {list(outputs)}")
            peak = np.array([as_float_list(r, f"{where}.peak_input[{j}]", length=m, positive=True) for j, r in enumerate(value)])
        else:
            peak = np.repeat(np.array(as_float_list(value, f"{where}.peak_input", length=p, positive=True))[:, None], m, axis=1)
    margins = table.get("margins", True)
    if not isinstance(margins, bool):
        raise ConfigError(f"{where}.margins: got {margins!r}, expected true or false")
    if rise is None and track is None and peak is None:
        raise ConfigError(f"{where}: no goal; expected at least one of rise_time_ratio, tracking_error, peak_input")
    diag = np.diag(np.asarray(Q_I, dtype=float))
    integral = np.stack([diag, diag], axis=1)
    if "integral_range" in table:
        value = table["integral_range"]
        if not isinstance(value, list) or len(value) != p:
            raise ConfigError(f"{where}.integral_range: got {value!r}, expected {p} [min, max] pairs, one per output {list(outputs)}")
        integral = np.array([_range(v, f"{where}.integral_range[{j}]") for j, v in enumerate(value)])
    q_x_max = float(np.abs(np.asarray(Q_x, dtype=float)).max(initial=0.0)) if Q_x is not None else 0.0
    state = np.array(_range(table["state_scale_range"], f"{where}.state_scale_range", q_x_max or 1.0,
                            "largest state weight" if q_x_max else "multiplier")) if "state_scale_range" in table else np.ones(2)
    horizon = as_float(table.get("horizon", 8.0), f"{where}.horizon", positive=True)
    if not 2.0 <= horizon <= 100.0:
        raise ConfigError(f"{where}.horizon: got {horizon:g}, expected 2 to 100 reference-model rise times (the step is "
                          "sampled at 300 points while searching: beyond 100 a rise time falls between samples)")
    spec = TuneSpec(rise, track, peak, margins, integral, state, horizon)
    if not spec.tunable:
        raise ConfigError(f"{where}: nothing to tune; give integral_range with min < max for an output, or state_scale_range")
    return spec


def attach_margins(loops: list[Any], margins: Any) -> list[Any]:
    """The loops with the ``[margins]`` spec attached to their :class:`TuneSpec` (others unchanged)."""
    return [dataclasses.replace(loop, tune=dataclasses.replace(loop.tune, margins_spec=margins)) if loop.tune else loop
            for loop in loops]
