"""The schedgen configuration: TOML text -> one validated, frozen :class:`Config`.

Validation happens in one pass before any solving: the model is loaded (so names can be checked)
and every section is checked; the first problem is reported as one line naming the field, the
bad value and what was expected.
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from schedgen import _validate as v
from schedgen.analysis.margins.spec import parse_margins
from schedgen.design.loops import parse_design
from schedgen.errors import ConfigError, SchedgenError
from schedgen.models import Model, load

__all__ = ["Axis", "Condition", "TrimOptions", "Config", "load_config", "parse_config", "parse_analysis", "read_text"]

TOP_LEVEL_KEYS = ("model", "grid", "condition", "trim", "design", "margins")


@dataclass(frozen=True)
class Axis:
    """One scheduling axis of the envelope grid.

    Parameters
    ----------
    name : str
        ``altitude``, ``airspeed`` or a model parameter name.
    values : numpy.ndarray
        Strictly increasing breakpoints, in ``unit``.
    unit : str
        Unit of the values (the model's).
    """

    name: str
    values: np.ndarray
    unit: str

    def __len__(self) -> int:
        return len(self.values)


@dataclass(frozen=True)
class Condition:
    """The steady flight condition trimmed at every grid point.

    Parameters
    ----------
    flight_path_angle_deg : float
        Climb angle gamma, deg (positive climbing).
    turn_rate : float
        Steady coordinated turn rate psi_dot, rad/s.
    pitch_rate : float
        Steady symmetric pull-up pitch rate, rad/s.
    """

    flight_path_angle_deg: float = 0.0
    turn_rate: float = 0.0
    pitch_rate: float = 0.0


@dataclass(frozen=True)
class TrimOptions:
    """Numerical settings of the trim stage.

    Parameters
    ----------
    tolerance : float
        A point is trimmed only when every residual acceleration is below this (model units/s).
    max_iterations : int
        Newton iterations per attempt.
    nlp_fallback : bool
        Bounded least-squares solve over the real limits (from point-local starts) where Newton finds
        no trim inside them: it may find the trim, else it names the limits that block it.
    """

    tolerance: float = 1e-8
    max_iterations: int = 40
    nlp_fallback: bool = True


@dataclass(frozen=True)
class Config:
    """A validated schedgen configuration.

    Attributes
    ----------
    text : str
        The configuration text as read (stored in the output file).
    sha256 : str
        Hex digest of ``text``.
    model_name : str
        Model reference (built-in name or factory reference).
    model_parameters : dict
        Fixed model parameters.
    axes : tuple of Axis
        ``altitude``, ``airspeed``, then any model-parameter axes.
    condition : Condition
    trim : TrimOptions
    design : list
        Validated design loops (:class:`schedgen.design.DesignLoop`).
    margins : object
        Validated margins settings (:class:`schedgen.analysis.margins.MarginsSpec`).
    base_dir : Path
        Directory of the config file (user model paths are relative to it).
    """

    text: str
    sha256: str
    model_name: str
    model_parameters: dict[str, float]
    axes: tuple[Axis, ...]
    condition: Condition
    trim: TrimOptions
    design: list[Any] = field(default_factory=list)
    margins: Any = None
    base_dir: Path = Path(".")

    @property
    def shape(self) -> tuple[int, ...]:
        """Grid shape, one entry per axis."""
        return tuple(len(a) for a in self.axes)

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Names of the axes in order."""
        return tuple(a.name for a in self.axes)

    def model(self, **axis_parameters: float) -> Model:
        """Load the model with the fixed parameters and any parameter-axis values."""
        return load(self.model_name, base_dir=self.base_dir, **{**self.model_parameters, **axis_parameters})


def _axis(raw: Any, where: str) -> np.ndarray:
    """An axis given as a list or as ``{start, stop, num}``."""
    if isinstance(raw, dict):
        v.check_keys(raw, ("start", "stop", "num"), where)
        start = v.as_float(v.require(raw, "start", where), f"{where}.start")
        stop = v.as_float(v.require(raw, "stop", where), f"{where}.stop")
        num = v.as_int(v.require(raw, "num", where), f"{where}.num", minimum=1)
        if num > 1 and stop <= start:
            raise ConfigError(f"{where}: stop {stop} <= start {start}; expected an increasing range")
        values = np.linspace(start, stop, num)
    elif isinstance(raw, list):
        if not raw:
            raise ConfigError(f"{where}: got an empty list, expected at least one value")
        values = np.array(v.as_float_list(raw, where))
    else:
        raise ConfigError(f"{where}: got {raw!r}, expected a list of numbers or {{ start, stop, num }}")
    if values.size > 1 and np.any(np.diff(values) <= 0):
        raise ConfigError(f"{where}: values {values.tolist()} are not strictly increasing")
    return values


def parse_config(text: str, base_dir: Path | None = None) -> Config:
    """Parse and validate configuration text.

    Parameters
    ----------
    text : str
        TOML text.
    base_dir : Path, optional
        Directory relative model paths are resolved against.

    Returns
    -------
    Config

    Raises
    ------
    ConfigError, ModelError
        On the first problem found, naming the field.
    """

    base_dir = base_dir or Path(".")
    raw = _parse_toml(text)

    model_t = v.as_table(v.require(raw, "model", ""), "model")
    v.check_keys(model_t, ("name", "parameters"), "model")
    model_name = v.as_str(v.require(model_t, "name", "model"), "model.name")
    params_t = v.as_table(model_t.get("parameters", {}), "model.parameters")
    parameters = {k: v.as_float(val, f"model.parameters.{k}") for k, val in params_t.items()}

    grid_t = v.as_table(v.require(raw, "grid", ""), "grid")
    for key in ("altitude", "airspeed"):
        v.require(grid_t, key, "grid")
    model = load(model_name, base_dir=base_dir, **parameters)
    axes = [
        Axis("altitude", _axis(grid_t["altitude"], "grid.altitude"), model.altitude_unit),
        Axis("airspeed", _axis(grid_t["airspeed"], "grid.airspeed"), model.airspeed_unit),
    ]
    if np.any(axes[1].values <= 0):
        raise ConfigError(f"grid.airspeed: values {axes[1].values.tolist()} must all be > 0 {model.airspeed_unit}")
    for key, val in grid_t.items():
        if key in ("altitude", "airspeed"):
            continue
        if key in parameters:
            raise ConfigError(f"grid.{key}: '{key}' is both a fixed model parameter and a grid axis; give it in one place")
        axis_values = _axis(val, f"grid.{key}")
        try:
            probe = load(model_name, base_dir=base_dir, **{**parameters, key: float(axis_values[0])})
        except SchedgenError as exc:
            raise ConfigError(
                f"grid.{key}: unknown key; extra grid axes must be model parameters ({exc})"
            ) from exc
        axes.append(Axis(key, axis_values, probe.units.get(key, "1")))

    cond_t = v.as_table(raw.get("condition", {}), "condition")
    v.check_keys(cond_t, ("flight_path_angle", "turn_rate", "pitch_rate"), "condition")
    condition = Condition(
        flight_path_angle_deg=v.as_float(cond_t.get("flight_path_angle", 0.0), "condition.flight_path_angle"),
        turn_rate=v.as_float(cond_t.get("turn_rate", 0.0), "condition.turn_rate"),
        pitch_rate=v.as_float(cond_t.get("pitch_rate", 0.0), "condition.pitch_rate"),
    )
    if abs(condition.flight_path_angle_deg) >= 90:
        raise ConfigError(f"condition.flight_path_angle: got {condition.flight_path_angle_deg}, expected |gamma| < 90 deg")
    if condition.turn_rate != 0 and condition.pitch_rate != 0:
        raise ConfigError(
            f"condition.pitch_rate: got {condition.pitch_rate} with turn_rate {condition.turn_rate}; "
            "a steady turn and a steady pull-up cannot be combined, set one of them to 0"
        )

    trim_t = v.as_table(raw.get("trim", {}), "trim")
    v.check_keys(trim_t, ("tolerance", "max_iterations", "nlp_fallback"), "trim")
    nlp = trim_t.get("nlp_fallback", True)
    if not isinstance(nlp, bool):
        raise ConfigError(f"trim.nlp_fallback: got {nlp!r}, expected true or false")
    trim = TrimOptions(
        tolerance=v.as_float(trim_t.get("tolerance", 1e-8), "trim.tolerance", positive=True),
        max_iterations=v.as_int(trim_t.get("max_iterations", 40), "trim.max_iterations", minimum=1),
        nlp_fallback=nlp,
    )

    design_raw = raw.get("design", [])
    if not isinstance(design_raw, list):
        raise ConfigError("design: expected [[design]] tables (an array of tables)")
    design = parse_design(design_raw, model)
    margins = parse_margins(raw.get("margins"), model)
    return Config(
        text=text,
        sha256=hashlib.sha256(text.encode()).hexdigest(),
        model_name=model_name,
        model_parameters=parameters,
        axes=tuple(axes),
        condition=condition,
        trim=trim,
        design=design,
        margins=margins,
        base_dir=base_dir,
    )


def _parse_toml(text: str) -> dict[str, Any]:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config: not valid TOML: {exc}") from exc
    v.check_keys(raw, TOP_LEVEL_KEYS, "")
    return raw


def parse_analysis(text: str, labels: Any) -> tuple[list[Any], Any]:
    """Parse only the ``[[design]]`` and ``[margins]`` sections against given names.

    This is what ``schedgen design`` and ``schedgen margins`` need: the names come from the
    schedule file (``labels`` has ``states``, ``inputs`` and ``outputs``), so linear models made
    elsewhere can be designed without the nonlinear model.

    Returns
    -------
    design : list of DesignLoop
    margins : MarginsSpec
    """

    raw = _parse_toml(text)
    design_raw = raw.get("design", [])
    if not isinstance(design_raw, list):
        raise ConfigError("design: expected [[design]] tables (an array of tables)")
    return parse_design(design_raw, labels), parse_margins(raw.get("margins"), labels)


def read_text(path: str | Path) -> str:
    """Read a configuration file's text, as a :class:`ConfigError` if it cannot be read."""
    path = Path(path)
    try:
        return path.read_text()
    except OSError as exc:
        raise ConfigError(f"config: cannot read '{path}': {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config: '{path}' is not a UTF-8 text file") from exc


def load_config(path: str | Path) -> Config:
    """Read and validate a configuration file.

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Raises
    ------
    ConfigError
        If the file cannot be read or is invalid.
    """
    path = Path(path)
    return parse_config(read_text(path), base_dir=path.parent)
