"""The ``[margins]`` table: requirements, actuator and sensor dynamics, delays and the disk skew.

Actuators, sensors and delays enter the margin analysis only (the design does not see them), which
is where real margins come from (METHOD §4). Default requirement MIL-F-9490D: 6 dB and 45 deg.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schedgen._validate import as_float, as_str, as_table, check_keys, within
from schedgen.errors import ConfigError
from schedgen.models.base import Model

__all__ = ["DYNAMICS_TYPES", "Dynamics", "Requirements", "MarginsSpec", "parse_margins"]

#: Accepted ``type`` values of an actuator or sensor table.
DYNAMICS_TYPES: tuple[str, ...] = ("first_order", "second_order")


@dataclass(frozen=True)
class Dynamics:
    """Unit-DC-gain actuator or sensor dynamics of one channel.

    Parameters
    ----------
    kind : {"first_order", "second_order"}
        ``a / (s + a)`` with ``a = 1 / time_constant``, or ``w^2 / (s^2 + 2 zeta w s + w^2)``.
    time_constant : float, optional
        s, first order only.
    natural_frequency : float, optional
        rad/s, second order only.
    damping : float, optional
        Damping ratio, second order only.
    """

    kind: str
    time_constant: float | None = None
    natural_frequency: float | None = None
    damping: float | None = None

    def coefficients(self) -> tuple[float, float, float]:
        """``(c0, c1, c2)`` of the response ``c0 / (c0 + c1 s + c2 s^2)``."""
        if self.kind == "first_order":
            return (1.0 / self.time_constant, 1.0, 0.0)
        w, z = self.natural_frequency, self.damping
        return (w * w, 2.0 * z * w, 1.0)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C)`` of a realization (no feedthrough)."""
        if self.kind == "first_order":
            a = 1.0 / self.time_constant
            return np.array([[-a]]), np.array([[a]]), np.array([[1.0]])
        w, z = self.natural_frequency, self.damping
        return np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]]), np.array([[0.0], [w * w]]), np.array([[1.0, 0.0]])


@dataclass(frozen=True)
class Requirements:
    """Margin requirement (default MIL-F-9490D).

    Parameters
    ----------
    gain_margin_db : float
        Required gain margin, dB, both ways: lower <= -gm and upper >= +gm.
    phase_margin_deg : float
        Required ``|PM|``, deg.
    """

    gain_margin_db: float = 6.0
    phase_margin_deg: float = 45.0


@dataclass(frozen=True)
class MarginsSpec:
    """The parsed ``[margins]`` section.

    Parameters
    ----------
    requirements : Requirements
        Gain and phase margin requirement.
    disk_skew : float
        Skew ``sigma`` of the disk margins, in [-1, 1] (0: balanced).
    actuators : dict
        ``input name -> Dynamics``; inputs not listed are ideal.
    delays : dict
        ``input name -> pure delay (s)`` at the plant input.
    sensors : dict
        ``state name -> Dynamics`` of the measurement; states not listed are measured ideally.
    sensor_delays : dict
        ``state name -> pure delay (s)`` of the measurement.
    """

    requirements: Requirements = field(default_factory=Requirements)
    disk_skew: float = 0.0
    actuators: dict[str, Dynamics] = field(default_factory=dict)
    delays: dict[str, float] = field(default_factory=dict)
    sensors: dict[str, Dynamics] = field(default_factory=dict)
    sensor_delays: dict[str, float] = field(default_factory=dict)


_SECTION_KEYS = ("requirements", "disk_skew", "actuators", "delays", "sensors", "sensor_delays")


def _check_name(name: str, names: Sequence[str], what: str, where: str) -> None:
    if name not in names:
        raise ConfigError(f"{where}.{name}: unknown {what} {name!r}; expected one of {list(names)}")


def _parse_dynamics(value: Any, where: str) -> Dynamics:
    table = as_table(value, where)
    kind = as_str(table.get("type"), f"{where}.type", DYNAMICS_TYPES) if "type" in table else None
    if kind is None:
        raise ConfigError(f"{where}.type: missing; expected one of {list(DYNAMICS_TYPES)}")
    if kind == "first_order":
        check_keys(table, ["type", "time_constant"], where)
        if "time_constant" not in table:
            raise ConfigError(f"{where}.time_constant: missing; a first_order dynamics needs a time constant (s) > 0")
        tau = as_float(table["time_constant"], f"{where}.time_constant", positive=True)
        within(tau, f"{where}.time_constant", 1e-6, 1e3, "s", "omit the entry for an ideal (instantaneous) element")
        return Dynamics(kind, time_constant=tau)
    check_keys(table, ["type", "natural_frequency", "damping"], where)
    for key in ("natural_frequency", "damping"):
        if key not in table:
            raise ConfigError(f"{where}.{key}: missing; a second_order dynamics needs natural_frequency (rad/s) > 0 and damping > 0")
    return Dynamics(
        kind,
        natural_frequency=within(as_float(table["natural_frequency"], f"{where}.natural_frequency", positive=True),
                                 f"{where}.natural_frequency", 1e-3, 1e6, "rad/s",
                                 "omit the entry for an ideal (instantaneous) element"),
        damping=within(as_float(table["damping"], f"{where}.damping", positive=True), f"{where}.damping", 1e-6, 1e3),
    )


def parse_margins(raw: Mapping[str, Any] | None, model: Model) -> MarginsSpec:
    """Validate the ``[margins]`` section of a configuration.

    Parameters
    ----------
    raw : dict or None
        The parsed TOML table; ``None`` (section missing) gives the defaults.
    model : Model
        Supplies the input and state names the actuator and sensor tables may use.

    Returns
    -------
    MarginsSpec

    Raises
    ------
    ConfigError
        One line naming the field, the bad value and what was expected.
    """
    if raw is None:
        return MarginsSpec()
    table = as_table(raw, "margins")
    check_keys(table, _SECTION_KEYS, "margins")

    requirements = Requirements()
    if "requirements" in table:
        req = as_table(table["requirements"], "margins.requirements")
        check_keys(req, ["gain_margin_db", "phase_margin_deg"], "margins.requirements")
        gm = within(as_float(req.get("gain_margin_db", 6.0), "margins.requirements.gain_margin_db", nonnegative=True),
                    "margins.requirements.gain_margin_db", 0.0, 200.0, "dB")
        pm = within(as_float(req.get("phase_margin_deg", 45.0), "margins.requirements.phase_margin_deg", nonnegative=True),
                    "margins.requirements.phase_margin_deg", 0.0, 180.0, "deg")
        if pm > 180.0:
            raise ConfigError(f"margins.requirements.phase_margin_deg: got {pm}, expected a number in [0, 180]")
        requirements = Requirements(gm, pm)

    skew = 0.0
    if "disk_skew" in table:
        skew = as_float(table["disk_skew"], "margins.disk_skew")
        if not -1.0 <= skew <= 1.0:
            raise ConfigError(f"margins.disk_skew: got {skew}, expected a number in [-1, 1] (0: balanced)")

    def dyn_table(key: str, names: Sequence[str], what: str) -> dict[str, Dynamics]:
        out: dict[str, Dynamics] = {}
        if key in table:
            sub = as_table(table[key], f"margins.{key}")
            for name, value in sub.items():
                _check_name(name, names, what, f"margins.{key}")
                out[name] = _parse_dynamics(value, f"margins.{key}.{name}")
        return out

    def delay_table(key: str, names: Sequence[str], what: str) -> dict[str, float]:
        out: dict[str, float] = {}
        if key in table:
            sub = as_table(table[key], f"margins.{key}")
            for name, value in sub.items():
                _check_name(name, names, what, f"margins.{key}")
                out[name] = within(as_float(value, f"margins.{key}.{name}", nonnegative=True), f"margins.{key}.{name}", 0.0, 1e3, "s")
        return out

    return MarginsSpec(
        requirements=requirements,
        disk_skew=skew,
        actuators=dyn_table("actuators", model.inputs, "input"),
        delays=delay_table("delays", model.inputs, "input"),
        sensors=dyn_table("sensors", model.states, "state"),
        sensor_delays=delay_table("sensor_delays", model.states, "state"),
    )
