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
from schedgen.design.tune_spec import attach_margins
from schedgen.envelope.conditions import Condition, TrimOptions
from schedgen.errors import ConfigError, SchedgenError
from schedgen.limits import MAX_AXIS_POINTS, MAX_TABLE_VALUE
from schedgen.models import Model, load

__all__ = ["Axis", "Condition", "TrimOptions", "Config", "load_config", "parse_config", "parse_analysis", "parse_simulation",
           "parse_simulate_sections", "read_text"]

TOP_LEVEL_KEYS = ("model", "grid", "condition", "trim", "design", "margins", "rate_limits", "simulate")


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
    rate_limits : dict
        ``[rate_limits]``: input name -> largest surface rate (input unit / s), for simulation.
    simulate : list
        Validated ``[[simulate]]`` scenarios (:class:`schedgen.analysis.simulate.Scenario`).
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
    rate_limits: dict[str, float] = field(default_factory=dict)
    simulate: list[Any] = field(default_factory=list)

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
        if num > MAX_AXIS_POINTS:
            raise ConfigError(f"{where}.num: got {num}, expected at most {MAX_AXIS_POINTS:,} breakpoints on one axis")
        if num > 1 and stop <= start:
            raise ConfigError(f"{where}: stop {stop} <= start {start}; expected an increasing range")
        if num == 1 and stop != start:  # linspace would keep start alone and drop stop silently
            raise ConfigError(f"{where}: num = 1 with start {start:g} and stop {stop:g} would keep only the start; "
                              f"expected num >= 2, or a one-point axis as a list [{start!r}]")
        values = np.linspace(start, stop, num)
    elif isinstance(raw, list):
        if not raw:
            raise ConfigError(f"{where}: got an empty list, expected at least one value")
        values = np.array(v.as_float_list(raw, where))
    else:
        raise ConfigError(f"{where}: got {raw!r}, expected a list of numbers or {{ start, stop, num }}")
    big = np.abs(values) > MAX_TABLE_VALUE
    if big.any():  # the lookups' interpolation (b - a) would overflow; no envelope needs more in any unit
        raise ConfigError(f"{where}: value {float(values[np.argmax(big)]):g} is beyond {MAX_TABLE_VALUE:g} in magnitude; "
                          f"expected breakpoints within +-{MAX_TABLE_VALUE:g} (in the model's unit)")
    if values.size > 1 and np.any(np.diff(values) <= 0):
        k = int(np.argmax(np.diff(values) <= 0))
        shown = f"values {values.tolist()}" if values.size <= 8 else f"the {values.size} values"
        why = " (the breakpoints are closer than the numbers' resolution: fewer points or a wider range)" \
            if isinstance(raw, dict) else ""
        raise ConfigError(f"{where}: {shown} are not strictly increasing (value {k} is {float(values[k])!r}, value {k + 1} "
                          f"{float(values[k + 1])!r}){why}")
    return values


#: Largest steady load factor (g) a ``[condition]`` may ask for. No winged vehicle sustains more:
#: fighters are limited to about 9 g, aerobatic aircraft to about 10-12 g, air-to-air missiles
#: manoeuvre at up to about 60 g. Beyond it every grid point would be infeasible.
MAX_LOAD_FACTOR = 100.0

#: Standard gravity in the airspeed unit per second (unknown units are taken as SI).
_G0_BY_SPEED_UNIT = {"ft/s": 32.174049, "fps": 32.174049, "ft s-1": 32.174049, "m/s": 9.80665, "m s-1": 9.80665,
                     "km/h": 35.30394, "kt": 19.06260, "kn": 19.06260, "kts": 19.06260, "knot": 19.06260,
                     "knots": 19.06260, "mph": 21.93685}


def _check_load_factor(condition: Condition, slowest: float, unit: str) -> None:
    """Refuse a turn or pull-up rate no aircraft can fly steadily at any grid airspeed.

    The normal load factor of the steady condition at airspeed V: a coordinated turn at rate
    omega, climbing at gamma, needs n = cos(gamma) sqrt(1 + (omega V / g)^2) (the centripetal
    omega V cos(gamma) and the weight's normal component g cos(gamma) are perpendicular); a
    symmetric pull-up at pitch rate q needs n = cos(gamma) + q V / g. Both grow with V, so the
    slowest grid airspeed asks the least: when even it needs more than :data:`MAX_LOAD_FACTOR`,
    no point can be trimmed. A rate that is merely hard (a 9 g turn) is trimmed, and its points
    are infeasible with their own reasons where the model runs out of lift or thrust.
    """
    g = _G0_BY_SPEED_UNIT.get(unit.strip().lower(), 9.80665)
    gamma = np.radians(condition.flight_path_angle_deg)
    with np.errstate(over="ignore"):
        for key, rate in (("turn_rate", condition.turn_rate), ("pitch_rate", condition.pitch_rate)):
            if rate == 0:
                continue
            if key == "turn_rate":
                n = float(np.cos(gamma) * np.hypot(1.0, rate * slowest / g))
                limit = float(np.sqrt((MAX_LOAD_FACTOR / np.cos(gamma)) ** 2 - 1.0) * g / slowest)
            else:
                n = float(abs(np.cos(gamma) + rate * slowest / g))
                limit = float((MAX_LOAD_FACTOR - np.sign(rate) * np.cos(gamma)) * g / slowest)
            if not n <= MAX_LOAD_FACTOR:
                what = ("a steady coordinated turn" if key == "turn_rate" else
                        "a steady pull-up" if rate > 0 else "a steady push-over")
                raise ConfigError(
                    f"condition.{key}: got {rate:g} rad/s; {what} at the slowest grid airspeed {slowest:g} {unit} "
                    f"needs a load factor of {n:.3g} g, expected at most {MAX_LOAD_FACTOR:g} g (|{key}| <= "
                    f"{limit:.3g} rad/s there; no winged vehicle sustains more, so no grid point could be trimmed; "
                    "the rate is in rad/s, not deg/s)")


def _check_condition_used(condition: Condition, model: Any, model_name: str) -> None:
    """Refuse a non-zero condition the model's trim formulation ignores.

    A user's trim ``build(z, c)`` may leave out elements of ``c`` (a longitudinal model has no
    turn). Trimmed anyway, every point would be the condition without it, stored and designed as
    the condition asked for: a silent wrong result. The structural Jacobian of ``build`` says
    which elements it reads.
    """
    import casadi as ca

    from schedgen.models.base import CONDITION

    try:
        b = model.trim.build
        used = np.zeros(len(CONDITION), bool)
        for out in range(b.n_out()):
            used |= np.asarray(ca.DM(b.jac_sparsity(out, 1), 1.0)).any(axis=0)
    except Exception:  # a formulation CasADi cannot analyse: nothing to say, the trim decides
        return
    for key, value, unit in (("flight_path_angle", condition.flight_path_angle_deg, "deg"),
                             ("turn_rate", condition.turn_rate, "rad/s"), ("pitch_rate", condition.pitch_rate, "rad/s")):
        if value != 0 and not used[CONDITION.index(key)]:
            raise ConfigError(f"condition.{key}: got {value:g} {unit}, but the trim formulation of model '{model_name}' "
                              f"does not use it (its build(z, c) never reads c[{CONDITION.index(key)}], '{key}'), so every "
                              "point would be trimmed as if it were 0; expected 0 for this model, or a formulation that "
                              "uses it (schedgen.models.sixdof.six_dof_trim)")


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

    if not isinstance(text, str):  # bytes, None, a path: say so instead of an AttributeError
        raise ConfigError(f"config: got {type(text).__name__}, expected the TOML text as str (load_config reads a file)")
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
    first: dict[str, float] = {}  # parameters only the grid gives: their first values, for a factory without defaults
    try:
        model = load(model_name, base_dir=base_dir, **parameters)
    except SchedgenError as exc:
        first = {key: float(_axis(val, f"grid.{key}")[0]) for key, val in grid_t.items()
                 if key not in ("altitude", "airspeed") and key not in parameters}
        if not first:
            raise
        try:  # def build(cg, mass) with cg a grid axis: the grid supplies it
            model = load(model_name, base_dir=base_dir, **parameters, **first)
        except SchedgenError:
            raise exc from None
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
        # every value when few, else the ends (and the middle): a value outside the parameter's
        # range is reported as such, not as an unknown key
        probes = axis_values if axis_values.size <= 16 else axis_values[[0, axis_values.size // 2, -1]]
        probe = None
        for value in probes:
            try:
                probe = load(model_name, base_dir=base_dir, **{**parameters, **first, key: float(value)})
            except SchedgenError as exc:
                if "unknown parameter" in str(exc):
                    raise ConfigError(f"grid.{key}: unknown key; extra grid axes must be model parameters ({exc})") from None
                raise ConfigError(f"grid.{key}: value {float(value):g} is not accepted by model '{model_name}': {exc}") from None
        assert probe is not None
        # a JSBSim property axis is written with dots ("fcs.flap-pos-deg" for fcs/flap-pos-deg)
        axes.append(Axis(key, axis_values, probe.units.get(key, probe.units.get(key.replace(".", "/"), "1"))))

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
    _check_load_factor(condition, float(axes[1].values[0]), model.airspeed_unit)
    _check_condition_used(condition, model, model_name)

    trim_t = v.as_table(raw.get("trim", {}), "trim")
    v.check_keys(trim_t, ("tolerance", "max_iterations", "nlp_fallback"), "trim")
    nlp = trim_t.get("nlp_fallback", True)
    if not isinstance(nlp, bool):
        raise ConfigError(f"trim.nlp_fallback: got {nlp!r}, expected true or false")
    max_iterations = v.as_int(trim_t.get("max_iterations", 40), "trim.max_iterations", minimum=1)
    if max_iterations > 10_000:
        raise ConfigError(f"trim.max_iterations: got {max_iterations}, expected at most 10000 "
                          "(Newton converges in tens of iterations or not at all)")
    trim = TrimOptions(
        tolerance=v.within(v.as_float(trim_t.get("tolerance", 1e-8), "trim.tolerance", positive=True), "trim.tolerance",
                           1e-12, 1e-2, hint="a residual acceleration above 0.01 is not a steady flight; below 1e-12 "
                           "the rounding error of the model's accelerations would mark converged trims infeasible"),
        max_iterations=max_iterations,
        nlp_fallback=nlp,
    )

    design_raw = raw.get("design", [])
    if not isinstance(design_raw, list):
        raise ConfigError("design: expected [[design]] tables (an array of tables)")
    design = parse_design(design_raw, model)
    margins = parse_margins(raw.get("margins"), model)
    design = attach_margins(design, margins)
    rate_limits, simulate = parse_simulation(raw, model, design, {a.name: (float(a.values[0]), float(a.values[-1]), a.unit, len(a))
                                                                  for a in axes})
    if not any(loop.adaptive is not None for loop in design):  # found now, not after the whole run
        for k, sc in enumerate(simulate):
            if "adaptive" in sc.controllers:
                raise ConfigError(f"simulate[{k}].controllers: got {list(sc.controllers)}, but no [[design]] loop has a "
                                  "[design.adaptive] table; expected [\"baseline\"], or add [design.adaptive] to a loop")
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
        rate_limits=rate_limits,
        simulate=simulate,
    )


def parse_simulation(raw: dict[str, Any], model: Any, design: list[Any],
                     axes: dict[str, tuple[float, float, str]]) -> tuple[dict[str, float], list[Any]]:
    """Parse ``[rate_limits]`` and ``[[simulate]]`` against the model's names, the loops'
    regulated outputs and driven inputs, and the grid's range (``axes``: name -> (lo, hi, unit))."""
    from schedgen.analysis.simulate.spec import parse_rate_limits, parse_simulate

    regulated = {y: loop.name for loop in design for y in loop.outputs}
    driven = [u for loop in design for u in loop.inputs]
    if raw.get("simulate") and not design:
        raise ConfigError("simulate: [[simulate]] needs [[design]] loops to fly; the config has none")
    return parse_rate_limits(raw.get("rate_limits"), model), parse_simulate(raw.get("simulate"), model, regulated, axes, driven)


def _parse_toml(text: str) -> dict[str, Any]:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config: not valid TOML: {exc}") from exc
    except RecursionError:
        raise ConfigError("config: not valid TOML: arrays or tables nested too deeply") from None
    except ValueError as exc:  # int() of a literal beyond Python's 4300-digit limit, raised by tomllib
        raise ConfigError(f"config: not valid TOML: an integer literal too long to read ({str(exc).split(';')[0]}); "
                          "expected a number of at most a few hundred digits") from None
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
    margins = parse_margins(raw.get("margins"), labels)
    return attach_margins(parse_design(design_raw, labels), margins), margins


#: The sections of a config that define the trimmed envelope (what ``trim`` computes).
ENVELOPE_SECTIONS: tuple[str, ...] = ("model", "grid", "condition", "trim")


def check_same_envelope(text: str, stored: str, where: str) -> None:
    """Refuse a ``--config`` whose envelope sections (:data:`ENVELOPE_SECTIONS`) differ from those
    of the configuration stored with the schedule: ``design`` and ``margins`` use the file's
    trimmed envelope and read only ``[[design]]`` and ``[margins]``, so another ``[grid]`` or
    ``[model]`` would silently not be used -- while the stage records that config as its own.

    Parameters
    ----------
    text : str
        The ``--config`` text.
    stored : str
        The configuration stored in the schedule (root attribute ``config``; may be empty).
    where : str
        How the error line names the two (``"design: --config 'c.toml'"``).

    Raises
    ------
    ConfigError
        Naming the first section that differs. A section absent from either side is not compared.
    """
    if not stored.strip():
        return
    new, old = _parse_toml(text), _parse_toml(stored)
    for key in ENVELOPE_SECTIONS:
        if key in new and key in old and new[key] != old[key]:
            raise ConfigError(f"{where}: [{key}] differs from the one the schedule was trimmed with "
                              f"({v.show(new[key])} vs {v.show(old[key])}); this command uses the file's envelope and "
                              f"only the config's [[design]] and [margins]: remove [{key}] from it, or run 'schedgen run' "
                              "for a new envelope")


def parse_simulate_sections(text: str, model: Any, loops: Any, axes: dict[str, tuple[float, float, str]]) -> tuple[Any, dict[str, float], list[Any]]:
    """Parse only ``[margins]`` (its actuators), ``[rate_limits]`` and ``[[simulate]]`` of ``text``.

    This is what ``schedgen simulate --config`` needs: the model comes from the schedule's own
    configuration, the loops (``name``, ``inputs``, ``outputs``) and grid range from the file.

    Returns
    -------
    margins : MarginsSpec
    rate_limits : dict of str to float
    scenarios : list of Scenario
    """
    raw = _parse_toml(text)
    return parse_margins(raw.get("margins"), model), *parse_simulation(raw, model, list(loops), axes)


def read_text(path: str | Path) -> str:
    """Read a configuration file's text, as a :class:`ConfigError` if it cannot be read."""
    path = Path(path)
    try:
        if path.exists() and not path.is_file():  # a FIFO would block forever, a device never end
            kind = "a directory" if path.is_dir() else "not a regular file"
            raise ConfigError(f"config: '{path}' is {kind}; expected a TOML file")
        return path.read_text(encoding="utf-8").removeprefix("\ufeff")  # a BOM (Windows editors) is not TOML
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
    if not isinstance(path, (str, Path)):
        raise ConfigError(f"config: got {type(path).__name__} {path!r:.60}, expected a file path (str or Path)")
    path = Path(path)
    return parse_config(read_text(path), base_dir=path.parent)
