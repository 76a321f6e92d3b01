"""The ``[[simulate]]`` scenarios and the ``[rate_limits]`` table of a configuration.

A scenario flies the scheduled law (:mod:`schedgen.schedule.controller`) on the nonlinear model
at a set of points (METHOD §7): grid nodes, cell centres (trimmed there) or listed points, with
commands on regulated outputs (deviations from trim) and optional schedules of the inputs no loop
drives (throttle). A ``manoeuvre`` is one start point flown through a command/throttle sequence
while the flight condition moves and the gains are re-looked-up.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schedgen._validate import (
    as_float,
    as_float_list,
    as_int,
    as_str,
    as_table,
    check_keys,
    require,
    show,
    within,
)
from schedgen.errors import ConfigError

__all__ = ["MAX_SAMPLES", "MAX_SUBSTEPS", "MAX_RK4_STEPS", "MAX_FLIGHT_STEPS", "RISE_TIME_RATIO_RANGE",
           "TRACKING_ERROR_RANGE", "MAX_SIGNAL", "MIN_AMPLITUDE", "MAX_TIME", "RATE_RANGE", "RATE_LIMIT_RANGE", "SIGNAL_TYPES", "SCENARIO_TYPES", "Signal", "Requirements", "Scenario", "parse_simulate", "parse_rate_limits"]

#: Command / input signal forms.
SIGNAL_TYPES: tuple[str, ...] = ("step", "pulse", "doublet", "ramp", "table")
#: Scenario types.
SCENARIO_TYPES: tuple[str, ...] = ("steps", "manoeuvre")
#: Largest number of controller samples of one scenario (time histories are kept in memory).
MAX_SAMPLES: int = 200_000
#: Largest number of RK4 steps per controller period: the period map is one CasADi graph of that
#: many unrolled steps (a 1e-12 s ``max_step`` would build billions of nodes and exhaust memory).
MAX_SUBSTEPS: int = 1000
#: Largest number of RK4 steps of one flight (samples x steps per period): beyond it a flight runs for hours.
MAX_RK4_STEPS: int = 20_000_000
#: Largest total work of a config's flights: RK4 steps summed over every point flown, every scenario
#: and controller (points x samples x steps per period). A point-step costs about 5 us of CPU with
#: the law (the README's 708 F-16 flights of 2,000 steps: 7.4 s), so 1e9 is about 1.5 h of CPU,
#: as long as the largest grid a run accepts by default; ``where = "nodes"`` on a 20,000-point grid
#: flying 10 s at 100 Hz is 4e8. Beyond it a typo (``rate``, ``duration``, ``max_step``, a huge grid)
#: would start a flight stage of days after the whole design.
MAX_FLIGHT_STEPS: float = 1e9
#: CPU seconds per RK4 point-step (with the law), for the estimate in the refusal.
_SECONDS_PER_STEP: float = 5.2e-6
#: Accepted ``requirements.rise_time_ratio``: a rise time 100 x faster or slower than the reference
#: model's is no model following (1e-300 or 1e300 would pass or fail every point vacuously).
RISE_TIME_RATIO_RANGE: tuple[float, float] = (1e-2, 1e2)
#: Accepted ``requirements.tracking_error`` (peak error / |amplitude|): below 1e-6 of the step the
#: error is the trim's and integration's rounding, above 1e3 x the step it bounds nothing a flight
#: that completed can reach.
TRACKING_ERROR_RANGE: tuple[float, float] = (1e-6, 1e3)
#: Largest magnitude of a command or input signal (``amplitude``, table ``values``): a deviation
#: from trim, in the variable's unit. 1e6 is beyond any flight command in any unit system (1e6 deg/s,
#: 1e6 g, 1e6 ft); a 1e300 step overflowed the law's errors and integrators (the flight stopped 'not finite').
MAX_SIGNAL: float = 1e6
#: Smallest magnitude of a non-zero command ``amplitude``: below it a step is under the rounding of a
#: trimmed state (about 1e-16 of its value) and the trim's own residual, so every metric measured
#: relative to it is noise (a 1e-300 step reported a tracking error of 5e292 x amplitude).
MIN_AMPLITUDE: float = 1e-9
#: Largest magnitude of a signal's times (``start``, ``width``, ``repeat``, table ``times``), s:
#: 1e6 s (11.6 days) is beyond any flight; with ``duration <= MAX_SAMPLES / rate`` it bounds
#: every time the law compares with the flight's clock.
MAX_TIME: float = 1e6
#: Accepted controller ``rate``, Hz: below 1 Hz no law holds an aircraft's short-period mode (its
#: periods are seconds at most), above 1e5 Hz (a 10 us period) no flight computer samples, and the
#: discretized law (period T) loses digits like eps / T.
RATE_RANGE: tuple[float, float] = (1.0, 1e5)
#: Accepted ``[rate_limits]`` values, input unit per second (see :func:`parse_rate_limits`).
RATE_LIMIT_RANGE: tuple[float, float] = (1e-6, 1e6)
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]{0,63}$")  # <= 64: C identifiers, file names of plots
_KEYS = ("name", "type", "where", "duration", "rate", "commands", "inputs", "requirements", "histories",
         "max_step", "holes", "method", "scheduling", "uncertainty", "controllers")
#: Controllers a scenario can fly (``controllers = [...]``); results of ``"adaptive"`` are stored
#: in the group ``<name>_adaptive`` next to ``<name>`` (the baseline).
CONTROLLERS: tuple[str, ...] = ("baseline", "adaptive")


@dataclass(frozen=True)
class Signal:
    """One command or input signal, a deviation from trim in the variable's unit.

    ``step``: ``amplitude`` from ``start`` on. ``pulse``: ``amplitude`` during ``[start, start +
    width)``. ``doublet``: ``+amplitude`` for ``width`` then ``-amplitude`` for ``width``.
    ``ramp``: linear from 0 at ``start`` to ``amplitude`` at ``start + width``, then held.
    ``table``: piecewise linear through ``(times, values)``, held beyond the ends. ``repeat``
    (pulse, doublet): period after which the shape repeats.
    """

    kind: str
    amplitude: float = 0.0
    start: float = 0.0
    width: float = 0.0
    repeat: float | None = None
    times: tuple[float, ...] = ()
    values: tuple[float, ...] = ()

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Values at times ``t`` (array)."""
        t = np.asarray(t, float)
        if self.kind == "table":
            return np.interp(t, self.times, self.values)
        s = t - self.start
        if self.repeat is not None:
            s = np.where(s >= 0, np.mod(s, self.repeat), s)
        A, w = self.amplitude, self.width
        if self.kind == "step":
            return np.where(s >= 0, A, 0.0)
        if self.kind == "pulse":
            return np.where((s >= 0) & (s < w), A, 0.0)
        if self.kind == "doublet":
            return np.where((s >= 0) & (s < w), A, np.where((s >= w) & (s < 2 * w), -A, 0.0))
        return A * np.clip(s / w, 0.0, 1.0)  # ramp

    @property
    def first_window(self) -> tuple[float, float, float]:
        """``(t_start, t_end, level)`` of the first constant command level this signal sets up:
        where step-response metrics are measured (``t_end`` may be ``inf``)."""
        if self.kind == "table":
            v = np.asarray(self.values)
            k = int(np.argmax(v != v[0])) if np.any(v != v[0]) else 0
            return (self.times[max(k - 1, 0)], np.inf, float(v[-1] - v[0]))
        if self.kind in ("pulse", "doublet"):
            return (self.start, self.start + self.width, self.amplitude)
        return (self.start, np.inf, self.amplitude)


@dataclass(frozen=True)
class Requirements:
    """Optional step-response requirements of a scenario.

    Parameters
    ----------
    rise_time_ratio : float, optional
        Each commanded output's 10-90 % rise time must be at most this times the reference
        model's own rise time.
    tracking_error : float, optional
        Peak ``|y - y_ref| / |amplitude|`` allowed, each commanded output.
    """

    rise_time_ratio: float | None = None
    tracking_error: float | None = None


@dataclass(frozen=True)
class Scenario:
    """One validated ``[[simulate]]`` table.

    Attributes
    ----------
    name : str
    kind : {"steps", "manoeuvre"}
    where : str or tuple of dict
        ``"nodes"``, ``"cell_centres"`` or points (axis name -> value).
    duration, rate : float
        s, Hz (controller rate; the plant is integrated with RK4 at ``<= max_step``).
    commands : dict of str to tuple of Signal
        Regulated output -> signals (summed); deviations from trim.
    inputs : dict of str to tuple of Signal
        Undriven model input -> signals added to its trim value.
    requirements : Requirements
    histories : tuple
        Points whose time histories are stored: flat point indices (int) or points (dict).
    max_step : float
        Largest RK4 step, s.
    holes : {"nearest", "stop"}
    method : {"linear", "nearest", "cubic"}
    scheduling : dict of str to str
        ``altitude`` / ``airspeed`` -> the model state or output the law reads as that grid axis
        (default: found by name, see :data:`schedgen.schedule.controller.AIRSPEED_NAMES`, else
        the state the trim sets to the axis, :func:`schedgen.models.base.trim_axis_states`).
    uncertainty : Uncertainty or None
        Lost effectiveness, matched terms, sensor noise (:mod:`.uncertainty`).
    controllers : tuple of str
        ``"baseline"`` and/or ``"adaptive"`` (:data:`CONTROLLERS`), flown side by side.
    """

    name: str
    kind: str
    where: Any
    duration: float
    rate: float
    commands: dict[str, tuple[Signal, ...]]
    inputs: dict[str, tuple[Signal, ...]] = field(default_factory=dict)
    requirements: Requirements = field(default_factory=Requirements)
    histories: tuple[Any, ...] = ()
    max_step: float = 0.005
    holes: str = "nearest"
    method: str = "linear"
    scheduling: dict[str, str] = field(default_factory=dict)
    uncertainty: Any = None
    controllers: tuple[str, ...] = ("baseline",)

    @property
    def period(self) -> float:
        """Controller period, s."""
        return 1.0 / self.rate

    @property
    def n_samples(self) -> int:
        """Controller samples (the last one at ``duration``)."""
        return int(round(self.duration * self.rate))

    @property
    def n_substeps(self) -> int:
        """RK4 steps per controller period (:func:`_substeps`)."""
        return _substeps(self.rate, self.max_step)


def _substeps(rate: float, max_step: float) -> int:
    """RK4 steps per controller period at ``rate`` Hz with steps of at most ``max_step`` s."""
    return max(1, math.ceil(1.0 / (rate * max_step) - 1e-9))


def _amplitude(value: float, where: str, nonzero_at_least: float = 0.0) -> float:
    if value != 0 and abs(value) < nonzero_at_least:
        raise ConfigError(f"{where}: got {value:g}, expected 0 or a magnitude of at least {nonzero_at_least:g} (a deviation "
                          "from trim in the variable's unit: a smaller step is below the trim's rounding and residual)")
    return within(value, where, -MAX_SIGNAL, MAX_SIGNAL, hint="a deviation from trim in the variable's unit; "
                  f"beyond {MAX_SIGNAL:g} it is no flight command (and overflows the law's error integrators)")


def _time(value: float, where: str, low: float = -MAX_TIME) -> float:
    return within(value, where, low, MAX_TIME, "s", f"beyond {MAX_TIME:g} s (11.6 days) it is no flight's time")


def _signal(value: Any, where: str, duration: float, period: float) -> Signal:
    t = as_table(value, where)
    kind = as_str(require(t, "type", where), f"{where}.type", SIGNAL_TYPES)
    if kind == "table":
        check_keys(t, ["type", "times", "values"], where)
        times = as_float_list(require(t, "times", where), f"{where}.times")
        values = as_float_list(require(t, "values", where), f"{where}.values", length=len(times))
        if not times or np.any(np.diff(times) <= 0):
            raise ConfigError(f"{where}.times: got {times}, expected a non-empty strictly increasing list of s")
        for k, v in enumerate(times):
            _time(v, f"{where}.times[{k}]")
        for k, v in enumerate(values):
            _amplitude(v, f"{where}.values[{k}]")
        return Signal(kind, times=tuple(times), values=tuple(values))
    keys = ["type", "amplitude", "start"] + (["width"] if kind != "step" else []) + (["repeat"] if kind in ("pulse", "doublet") else [])
    check_keys(t, keys, where)
    amp = _amplitude(as_float(require(t, "amplitude", where), f"{where}.amplitude"), f"{where}.amplitude", MIN_AMPLITUDE)
    start = as_float(t.get("start", 0.0), f"{where}.start", nonnegative=True)
    if start >= duration:
        raise ConfigError(f"{where}.start: got {start:g} s, expected a time before the end of the flight "
                          f"(duration {duration:g} s): the {kind} would never be applied")
    width = _time(as_float(require(t, "width", where), f"{where}.width", positive=True), f"{where}.width", 0.0) \
        if kind != "step" else 0.0
    # the law samples its commands once per controller period: a shorter pulse or doublet half may
    # fall between two samples (never applied), a repeat shorter than two periods aliases
    tol = 1e-9 * period
    if kind in ("pulse", "doublet") and width < period - tol:
        raise ConfigError(f"{where}.width: got {width:g} s, expected at least the controller period {period:g} s "
                          f"(the law samples the command once per period: a shorter {kind} may never be applied)")
    repeat = None
    if "repeat" in t:
        repeat = _time(as_float(t["repeat"], f"{where}.repeat", positive=True), f"{where}.repeat", 0.0)
        span = 2 * width if kind == "doublet" else width
        if repeat < span:
            raise ConfigError(f"{where}.repeat: got {repeat}, expected a period >= the {kind}'s length {span:g} s")
        if repeat < 2 * period - tol:
            raise ConfigError(f"{where}.repeat: got {repeat:g} s, expected at least two controller periods "
                              f"({2 * period:g} s): sampled once per period, a faster repeat aliases")
    return Signal(kind, amp, start, width, repeat)


def _signals(value: Any, where: str, duration: float, period: float) -> tuple[Signal, ...]:
    if isinstance(value, list):
        if not value:
            raise ConfigError(f"{where}: got an empty list, expected a signal table or a list of them")
        return tuple(_signal(v, f"{where}[{i}]", duration, period) for i, v in enumerate(value))
    return (_signal(value, where, duration, period),)


def _point(value: Any, where: str, axes: Mapping[str, tuple[float, float, str]]) -> dict[str, float]:
    t = as_table(value, where)
    check_keys(t, list(axes), where)
    point = {}
    for name, (lo, hi, unit, *_) in axes.items():
        v = as_float(require(t, name, where), f"{where}.{name}")
        if not lo - 1e-9 * max(1.0, abs(lo)) <= v <= hi + 1e-9 * max(1.0, abs(hi)):
            raise ConfigError(f"{where}.{name}: got {v:g}, outside the grid [{lo:g}, {hi:g}] {unit}".rstrip()
                              + "; expected a point inside the envelope")
        point[name] = v
    return point


def _point_count(where: Any, axes: Mapping[str, tuple]) -> int | None:
    """How many points a scenario flies, when the config tells (a point list, or the grid's
    nodes / cell centres when ``axes`` carries each axis's breakpoint count as a 4th entry)."""
    if isinstance(where, tuple):
        return len(where)
    counts = [a[3] for a in axes.values() if len(a) > 3]
    if not axes or len(counts) != len(axes):
        return None
    return int(np.prod(counts if where == "nodes" else [max(n - 1, 1) for n in counts]))  # a 1-point axis: its node


def parse_simulate(raw: Any, model: Any, regulated: Mapping[str, str], axes: Mapping[str, tuple[float, float, str]],
                   driven: Sequence[str]) -> list[Scenario]:
    """Validate the ``[[simulate]]`` tables.

    Parameters
    ----------
    raw : list of dict or None
        The parsed array of tables.
    model : object
        Has ``states``, ``inputs``, ``outputs`` name lists.
    regulated : dict of str to str
        Regulated output -> the loop regulating it.
    axes : dict of str to (float, float, str[, int])
        Grid axis -> (lowest, highest breakpoint, unit[, breakpoint count]): listed points must
        lie inside; with the counts, ``histories`` indices are checked against the points flown.
    driven : sequence of str
        Inputs driven by a loop (they cannot be scheduled in ``inputs``).

    Returns
    -------
    list of Scenario

    Raises
    ------
    ConfigError
        One line naming the field, the value and what was expected.
    """
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ConfigError("simulate: expected [[simulate]] tables (an array of tables)")
    out: list[Scenario] = []
    seen: set[str] = set()
    for i, table in enumerate(raw):
        w = f"simulate[{i}]"
        t = as_table(table, w)
        check_keys(t, _KEYS, w)
        name = as_str(require(t, "name", w), f"{w}.name")
        if not _NAME_RE.match(name):
            raise ConfigError(f"{w}.name: got {show(name)}, expected at most 64 letters, digits, '_' or '-' not starting "
                              "with a digit (it names a group in the schedule file)")
        if name in seen:
            raise ConfigError(f"{w}.name: got '{name}', already used; expected a unique scenario name")
        seen.add(name)
        kind = as_str(t.get("type", "steps"), f"{w}.type", SCENARIO_TYPES)
        where_raw = require(t, "where", w)
        if isinstance(where_raw, str):
            where: Any = as_str(where_raw, f"{w}.where", ("nodes", "cell_centres"))
        elif isinstance(where_raw, list) and where_raw:
            where = tuple(_point(p, f"{w}.where[{k}]", axes) for k, p in enumerate(where_raw))
        else:
            raise ConfigError(f"{w}.where: got {where_raw!r}, expected \"nodes\", \"cell_centres\" or a non-empty list "
                              "of points like [{altitude = 10000.0, airspeed = 500.0}]")
        if kind == "manoeuvre" and (isinstance(where, str) or len(where) != 1):
            raise ConfigError(f"{w}.where: a manoeuvre starts from one point; got {where_raw!r}, expected "
                              "[{altitude = ..., airspeed = ...}]")
        duration = as_float(require(t, "duration", w), f"{w}.duration", positive=True)
        rate = within(as_float(require(t, "rate", w), f"{w}.rate", positive=True), f"{w}.rate", *RATE_RANGE, "Hz",
                      "the controller rate: no law sampled slower holds an aircraft's short period, no flight computer "
                      "samples faster")
        if duration * rate < 1:
            raise ConfigError(f"{w}.duration: {duration:g} s at {rate:g} Hz is less than one controller period")
        if duration * rate > MAX_SAMPLES:
            raise ConfigError(f"{w}.duration: {duration:g} s at {rate:g} Hz is {duration * rate:.3g} controller samples; "
                              f"expected at most {MAX_SAMPLES:,} (shorten the flight or lower the rate)")
        max_step = as_float(t.get("max_step", 0.005), f"{w}.max_step", positive=True)
        if "max_step" in t and max_step > (1.0 + 1e-9) / rate:  # the default 0.005 s is one step per period above 200 Hz
            raise ConfigError(f"{w}.max_step: got {max_step:g} s, expected at most the controller period {1.0 / rate:g} s "
                              f"(rate {rate:g} Hz): the plant takes at least one RK4 step per period, so a longer step "
                              "is never taken")
        n_sub = _substeps(rate, max_step)
        if n_sub > MAX_SUBSTEPS:
            raise ConfigError(f"{w}.max_step: {max_step:g} s at {rate:g} Hz is {n_sub:,} RK4 steps per controller period; "
                              f"expected at most {MAX_SUBSTEPS:,} (max_step >= {1.0 / (rate * MAX_SUBSTEPS):.3g} s)")
        if duration * rate * n_sub > MAX_RK4_STEPS:
            raise ConfigError(f"{w}.max_step: {max_step:g} s over {duration:g} s is {duration * rate * n_sub:.3g} RK4 steps "
                              f"per flight; expected at most {MAX_RK4_STEPS:,} (raise max_step or shorten the flight)")
        cmds_t = as_table(t.get("commands", {}), f"{w}.commands")
        commands = {}
        for y, val in cmds_t.items():
            if y not in regulated:
                known = y in model.outputs or y in model.states
                raise ConfigError(
                    f"{w}.commands.{y}: " + (f"'{y}' is not regulated by any loop; regulated outputs are {list(regulated)}"
                                             if known else f"unknown output '{y}'; expected a regulated output {list(regulated)}")
                )
            commands[y] = _signals(val, f"{w}.commands.{y}", duration, 1.0 / rate)
        inputs_t = as_table(t.get("inputs", {}), f"{w}.inputs")
        inputs = {}
        for u, val in inputs_t.items():
            if u not in model.inputs:
                raise ConfigError(f"{w}.inputs.{u}: unknown input '{u}'; expected one of {list(model.inputs)}")
            if u in driven:
                raise ConfigError(f"{w}.inputs.{u}: '{u}' is driven by a loop; only inputs no loop drives "
                                  f"({[x for x in model.inputs if x not in driven]}) can be scheduled")
            inputs[u] = _signals(val, f"{w}.inputs.{u}", duration, 1.0 / rate)
        req_t = as_table(t.get("requirements", {}), f"{w}.requirements")
        check_keys(req_t, ["rise_time_ratio", "tracking_error"], f"{w}.requirements")
        req = Requirements(*(
            within(as_float(req_t[k], f"{w}.requirements.{k}", positive=True), f"{w}.requirements.{k}", *bounds,
                   hint=hint) if k in req_t else None
            for k, bounds, hint in (
                ("rise_time_ratio", RISE_TIME_RATIO_RANGE, "the largest rise time over the reference model's"),
                ("tracking_error", TRACKING_ERROR_RANGE, "the peak |y - y_ref| over the command's |amplitude|"))))
        hist_raw = t.get("histories", [0] if kind == "manoeuvre" else [])
        if not isinstance(hist_raw, list):
            raise ConfigError(f"{w}.histories: got {hist_raw!r}, expected a list of point indices or points")
        histories: list[Any] = []
        for k, h in enumerate(hist_raw):
            if isinstance(h, Mapping):
                histories.append(_point(h, f"{w}.histories[{k}]", axes))
            else:
                histories.append(as_int(h, f"{w}.histories[{k}]", minimum=0))
                n_points = _point_count(where, axes)
                if n_points is not None and histories[-1] >= n_points:  # found here, not after the whole run
                    raise ConfigError(f"{w}.histories[{k}]: point {histories[-1]} does not exist; the scenario has "
                                      f"{n_points} points (0..{n_points - 1})")
        holes = as_str(t.get("holes", "nearest"), f"{w}.holes", ("nearest", "stop"))
        method = as_str(t.get("method", "linear"), f"{w}.method", ("linear", "nearest", "cubic"))
        sch_t = as_table(t.get("scheduling", {}), f"{w}.scheduling")
        check_keys(sch_t, ["altitude", "airspeed"], f"{w}.scheduling")
        scheduling = {}
        for axis, var in sch_t.items():
            var = as_str(var, f"{w}.scheduling.{axis}")
            if var not in model.states and var not in model.outputs:
                raise ConfigError(f"{w}.scheduling.{axis}: got '{var}', expected a model state {list(model.states)} "
                                  f"or output {list(model.outputs)}")
            scheduling[axis] = var
        unc = None
        if "uncertainty" in t:
            from schedgen.analysis.simulate.uncertainty import parse_uncertainty

            unc = parse_uncertainty(t["uncertainty"], f"{w}.uncertainty", model, driven)
        ctl_raw = t.get("controllers", ["baseline"])
        if not isinstance(ctl_raw, list) or not ctl_raw:
            raise ConfigError(f"{w}.controllers: got {ctl_raw!r}, expected a non-empty list of {list(CONTROLLERS)}")
        controllers = tuple(dict.fromkeys(as_str(c, f"{w}.controllers[{k}]", CONTROLLERS) for k, c in enumerate(ctl_raw)))
        out.append(Scenario(name, kind, where, duration, rate, commands, inputs, req, tuple(histories), max_step, holes,
                            method, scheduling, unc, controllers))
    _check_flight_work(out, axes)
    names = {sc.name for sc in out}
    for k, sc in enumerate(out):
        if "adaptive" in sc.controllers and f"{sc.name}_adaptive" in names:
            raise ConfigError(f"simulate[{k}].controllers: the adaptive results of '{sc.name}' go to '{sc.name}_adaptive', "
                              "which is another scenario's name; expected distinct names")
    return out


def _check_flight_work(scenarios: Sequence[Scenario], axes: Mapping[str, tuple]) -> None:
    """Refuse scenarios whose RK4 steps over every point flown exceed :data:`MAX_FLIGHT_STEPS`
    (when the point counts are known: listed points, or the grid's breakpoint counts)."""
    work = []
    for k, sc in enumerate(scenarios):
        n_points = _point_count(sc.where, axes)
        if n_points is None:
            continue
        n_sub = sc.n_substeps
        work.append((float(n_points) * sc.n_samples * n_sub * len(sc.controllers), k, sc, n_points, n_sub))
    total = sum(w[0] for w in work)
    if total <= MAX_FLIGHT_STEPS:
        return
    steps, k, sc, n_points, n_sub = max(work, key=lambda w: w[0])
    where = sc.where if isinstance(sc.where, str) else "the listed points"
    ctl = f" x {len(sc.controllers)} controllers" if len(sc.controllers) > 1 else ""
    hours = total * _SECONDS_PER_STEP / 3600
    raise ConfigError(
        f"simulate[{k}]: '{sc.name}' flies {n_points:,} points ({where}) x {sc.n_samples:,} samples x {n_sub:,} RK4 steps "
        f"per period{ctl} = {steps:.3g} point-steps ({total:.3g} for all {len(scenarios)} scenario(s), about {hours:.2g} h "
        f"of CPU); expected at most {MAX_FLIGHT_STEPS:,.0f}: fly listed points or cell_centres of a coarser grid, "
        "shorten the flight, lower the rate or raise max_step")


def parse_rate_limits(raw: Any, model: Any) -> dict[str, float]:
    """The ``[rate_limits]`` table: input name -> largest surface rate, input unit per second.

    Rates lie in :data:`RATE_LIMIT_RANGE`: below 1e-6 unit/s a surface is frozen at its trim for
    any flight (a 1e-300 rate is not a rate limit but a stuck surface), above 1e6 unit/s it is
    no limit on any real surface (omit the entry: unlimited).
    """
    if raw is None:
        return {}
    t = as_table(raw, "rate_limits")
    out = {}
    for name, value in t.items():
        if name not in model.inputs:
            raise ConfigError(f"rate_limits.{name}: unknown input {name!r}; expected one of {list(model.inputs)}")
        unit = getattr(model, "units", {}).get(name, "")
        out[name] = within(as_float(value, f"rate_limits.{name}", positive=True), f"rate_limits.{name}",
                           *RATE_LIMIT_RANGE, f"{unit}/s" if unit else "unit/s",
                           "slower freezes the surface at trim; omit the entry for no rate limit")
    return out
