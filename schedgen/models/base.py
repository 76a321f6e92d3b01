"""The model contract: named states, inputs, outputs and parameters with units, and CasADi dynamics.

A :class:`Model` is what every stage of schedgen consumes. It is immutable; parameters are bound
when the model is built (``schedgen.models.load(name, **parameters)``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from schedgen.errors import ModelError

__all__ = ["AIRSPEED_NAMES", "ALTITUDE_NAMES", "CONDITION", "Model", "TrimFormulation", "model_scheduling_variables",
           "scheduling_variables", "THROTTLE_PATTERN", "is_throttle", "trim_axis_states"]

#: Names and order of the flight-condition vector ``c`` handed to a trim formulation.
#: Angles are in rad and rates in rad/s here (the config takes the flight path angle in deg).
CONDITION: tuple[str, ...] = ("altitude", "airspeed", "flight_path_angle", "turn_rate", "pitch_rate")

#: Model state/output names recognised as the airspeed and altitude scheduling variables (the
#: first one a model has is the variable the scheduled law reads as that grid axis).
AIRSPEED_NAMES: tuple[str, ...] = ("vt", "va", "airspeed", "tas", "V")
ALTITUDE_NAMES: tuple[str, ...] = ("h", "altitude", "alt")


#: Input names taken for a throttle (thrust lever, power setting): ``schedgen init`` keeps them out
#: of its starting loop and a trim reason at their limit says "thrust", not "authority".
THROTTLE_PATTERN = re.compile(r"throttle|thrust|power|^pow$|^pla$|^tla$|rpm|^dt$|^delta_t$|^thr$|^thl$|^dth$|^delta_th$",
                              re.IGNORECASE)


def is_throttle(name: str) -> bool:
    """Whether an input name is taken for a throttle (:data:`THROTTLE_PATTERN`)."""
    return bool(THROTTLE_PATTERN.search(name))


def scheduling_variables(states: list[str] | tuple[str, ...], outputs: list[str] | tuple[str, ...],
                         trim: TrimFormulation | None = None, output_function: ca.Function | None = None) -> dict[str, str]:
    """``axis -> model variable`` the scheduled law reads as ``altitude`` and ``airspeed`` by default.

    The first of :data:`ALTITUDE_NAMES` / :data:`AIRSPEED_NAMES` that is a state or an output;
    with ``trim`` (and the model's ``output_function``), an axis no such name is found for is the
    variable the trim sets to that axis' value itself (a user model's ``V_true``, ``height``, an
    output ``Vinf`` of a body-axis model: see :func:`trim_axis_states`). Axes without one are
    left out.
    """
    out = {}
    by_trim = trim_axis_states(trim, list(states), output_function, list(outputs)) if trim is not None else {}
    for axis, names in (("altitude", ALTITUDE_NAMES), ("airspeed", AIRSPEED_NAMES)):
        found = next((n for n in names if n in states or n in outputs), by_trim.get(axis))
        if found is not None:
            out[axis] = found
    return out


def model_scheduling_variables(model: Any) -> dict[str, str]:
    """:func:`scheduling_variables` of a model: its states and outputs, and its trim formulation
    and output function where it has them (what the scheduled law, the C header and the JSBSim
    export read as the grid axes)."""
    return scheduling_variables(model.states, model.outputs, getattr(model, "trim", None),
                                getattr(model, "output_function", None))


def trim_axis_states(trim: TrimFormulation, states: list[str], output_function: ca.Function | None = None,
                     outputs: list[str] | None = None) -> dict[str, str]:
    """``axis -> variable`` for the variable a trim formulation sets to the grid's altitude / airspeed.

    A state equal to ``c[0]`` (altitude) or ``c[1]`` (airspeed) at two unrelated evaluations of
    ``trim.build`` is that axis whatever it is called (what ``compose_by_names`` does with the
    roles ``altitude`` and ``airspeed``); failing a state, an output within 1e-12 relative of it
    there (``sqrt(u^2 + w^2)`` of a body-axis model, ``-zd``). A build that cannot be evaluated
    gives none.
    """
    hits: dict[str, list[set[int]]] = {"altitude": [], "airspeed": []}
    hits_y: dict[str, list[set[int]]] = {"altitude": [], "airspeed": []}
    try:
        # two unrelated probes, fixed (the answer is the same every run, and numpy.random, ~5 ms
        # to import, is not needed): altitude and airspeed off any round number, the free
        # variables moved from the guess by different small amounts
        for altitude, airspeed, phase in ((1371.913, 163.727, 1.0), (1826.351, 121.119, 2.5)):
            z = np.asarray(trim.guess, float) + 0.01 * np.cos(phase + 1.7 * np.arange(len(trim.free)))
            c = np.concatenate([[altitude, airspeed], np.zeros(len(CONDITION) - 2)])
            x, u = (np.asarray(v, float).ravel() for v in trim.build(z, c))
            y = np.asarray(output_function(x, u), float).ravel() if output_function is not None and outputs else np.zeros(0)
            for k, axis in enumerate(("altitude", "airspeed")):
                hits[axis].append({i for i in range(min(x.size, len(states))) if x[i] == c[k]})
                hits_y[axis].append({i for i in range(min(y.size, len(outputs or ()))) if abs(y[i] - c[k]) <= 1e-12 * c[k]})
    except Exception:  # not evaluable numerically: names only
        return {}
    found = {}
    for axis in ("altitude", "airspeed"):
        ix, iy = set.intersection(*hits[axis]), set.intersection(*hits_y[axis])
        if ix:
            found[axis] = states[min(ix)]
        elif iy and outputs:
            found[axis] = outputs[min(iy)]
    return found


@dataclass(frozen=True)
class TrimFormulation:
    """How a model is trimmed at a flight condition.

    Parameters
    ----------
    free : list of str
        Names of the free trim variables ``z`` (e.g. alpha, beta and the inputs).
    build : casadi.Function
        ``(z, c) -> (x, u)``: the full state and input vectors from the free variables and the
        flight condition ``c`` (ordered as :data:`CONDITION`).
    residuals : list of str
        State names whose derivatives must vanish at a trim (as many as ``free``).
    guess : numpy.ndarray
        Default starting value of ``z``.
    lower, upper : numpy.ndarray
        Bounds on ``z`` used by the bounded NLP fallback.
    """

    free: list[str]
    build: ca.Function
    residuals: list[str]
    guess: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        nz = len(self.free)
        if len(self.residuals) != nz:
            raise ModelError(
                f"trim formulation: {len(self.residuals)} residuals for {nz} free variables; "
                "a square Newton trim needs as many residuals as free variables"
            )
        for label, arr in (("guess", self.guess), ("lower", self.lower), ("upper", self.upper)):
            if np.shape(arr) != (nz,):
                raise ModelError(f"trim formulation: '{label}' has shape {np.shape(arr)}, expected ({nz},)")


@dataclass(frozen=True)
class Model:
    """A nonlinear aircraft model ``xdot = f(x, u)``, ``y = h(x, u)``.

    Parameters
    ----------
    name : str
        Model name (``"f16"``, ``"aerosonde"`` or the user's factory reference).
    states, inputs, outputs : list of str
        Names, in vector order.
    units : dict
        Unit string for every state, input, output and parameter name.
    dynamics : casadi.Function
        ``(x, u) -> xdot`` with parameters bound.
    output_function : casadi.Function
        ``(x, u) -> y``.
    input_limits : dict
        ``input name -> (lower, upper)`` in the input's unit.
    validity : dict
        ``state or output name -> (lower, upper)``: where the model's data hold. A trim outside
        is reported infeasible.
    trim : TrimFormulation
        How to trim the model at a flight condition.
    parameters : dict
        Bound parameter values.
    long_names : dict
        Human-readable description per name (optional, defaults to the name).
    airspeed_unit, altitude_unit : str
        Units of the grid axes ``airspeed`` and ``altitude``.
    citation : str
        Where the model and its data come from.
    """

    name: str
    states: list[str]
    inputs: list[str]
    outputs: list[str]
    units: dict[str, str]
    dynamics: ca.Function
    output_function: ca.Function
    input_limits: dict[str, tuple[float, float]]
    validity: dict[str, tuple[float, float]]
    trim: TrimFormulation
    parameters: dict[str, float] = field(default_factory=dict)
    long_names: dict[str, str] = field(default_factory=dict)
    airspeed_unit: str = "m/s"
    altitude_unit: str = "m"
    citation: str = ""

    def __post_init__(self) -> None:
        self.check()

    @property
    def nx(self) -> int:
        """Number of states."""
        return len(self.states)

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return len(self.inputs)

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return len(self.outputs)

    def long_name(self, name: str) -> str:
        """Description of a state, input, output or parameter (the name when none is given)."""
        return self.long_names.get(name, name)

    def check(self) -> None:
        """Verify the model contract: shapes of the functions, units and limits for every name.

        Raises
        ------
        ModelError
            Naming the first inconsistency found.
        """
        where = f"model '{self.name}'"
        for label, names in (("states", self.states), ("inputs", self.inputs), ("outputs", self.outputs)):
            for n in names:  # names label datasets, config keys, C comments and plot axes
                if not isinstance(n, str) or not n.strip() or n != n.strip() or any(ord(ch) < 32 or ord(ch) == 127 for ch in n):
                    raise ModelError(f"{where}: {label} name {n!r} is not a name; expected non-empty text without "
                                     "control characters or leading/trailing spaces")
            if len(set(names)) != len(names):
                raise ModelError(f"{where}: duplicate names in {label}: {names}")
        kinds = {}
        for label, names in (("states", self.states), ("inputs", self.inputs), ("outputs", self.outputs)):
            for n in names:  # 'outputs = ["alpha"]', [simulate] noise and validity look names up across kinds
                if n in kinds:
                    raise ModelError(f"{where}: '{n}' is both one of the {kinds[n]} and one of the {label}; "
                                     "expected distinct names (config entries name them without saying which)")
                kinds[n] = label
        for label, fn, n_out in (("dynamics", self.dynamics, self.nx), ("output_function", self.output_function, self.ny)):
            if not isinstance(fn, ca.Function):
                raise ModelError(f"{where}: {label} is {type(fn).__name__}, expected a casadi.Function (x, u) -> ...")
            if fn.n_in() != 2 or fn.n_out() != 1:
                raise ModelError(f"{where}: {label} has {fn.n_in()} inputs and {fn.n_out()} outputs, expected (x, u) -> one vector")
            shapes = [fn.size_in(0), fn.size_in(1), fn.size_out(0)]
            expected = [(self.nx, 1), (self.nu, 1), (n_out, 1)]
            if shapes != expected:
                raise ModelError(f"{where}: {label} has shapes (x {shapes[0]}, u {shapes[1]}) -> {shapes[2]}, expected {expected}")
        missing = [n for n in self.states + self.inputs + self.outputs if n not in self.units]
        if missing:
            raise ModelError(f"{where}: no unit for {missing}")
        missing = [n for n in self.inputs if n not in self.input_limits]
        if missing:
            raise ModelError(f"{where}: no input limits for {missing}")
        unknown = [n for n in self.input_limits if n not in self.inputs]
        if unknown:
            raise ModelError(f"{where}: input limits for unknown inputs {unknown}; expected some of {self.inputs}")
        unknown = [n for n in self.validity if n not in self.states and n not in self.outputs]
        if unknown:
            raise ModelError(f"{where}: validity range for unknown names {unknown}")
        # a NaN or crossed range makes every trim "infeasible" with a misleading reason
        for label, ranges in (("input_limits", self.input_limits), ("validity", self.validity)):
            for n, rng in ranges.items():
                try:
                    lo, hi = (float(v) for v in rng)
                except (TypeError, ValueError):
                    raise ModelError(f"{where}: {label}['{n}'] is {rng!r}, expected (low, high) numbers") from None
                if np.isnan(lo) or np.isnan(hi) or lo > hi:
                    raise ModelError(f"{where}: {label}['{n}'] is ({lo:g}, {hi:g}), expected low <= high (not NaN)")
        t = self.trim
        for label, arr in (("guess", t.guess), ("lower", t.lower), ("upper", t.upper)):
            if np.isnan(np.asarray(arr, dtype=float)).any() or (label == "guess" and not np.isfinite(arr).all()):
                raise ModelError(f"{where}: trim.{label} is {np.asarray(arr).tolist()}, expected "
                                 + ("finite numbers" if label == "guess" else "numbers (not NaN)"))
        crossed = [t.free[i] for i in np.flatnonzero(np.asarray(t.lower, float) > np.asarray(t.upper, float))]
        if crossed:
            raise ModelError(f"{where}: trim.lower > trim.upper for {crossed}; expected lower <= upper")
        bad = [n for n in self.trim.residuals if n not in self.states]
        if bad:
            raise ModelError(f"{where}: trim residuals name unknown states {bad}")
        b = self.trim.build
        if b.n_in() != 2 or b.n_out() != 2 or b.size_out(0) != (self.nx, 1) or b.size_out(1) != (self.nu, 1):
            raise ModelError(f"{where}: trim.build must be (z, c) -> (x[{self.nx}], u[{self.nu}])")

    def evaluate(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Evaluate ``xdot = f(x, u)`` numerically at one point."""
        return np.asarray(self.dynamics(x, u), dtype=float).ravel()

    def evaluate_outputs(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Evaluate ``y = h(x, u)`` numerically at one point."""
        return np.asarray(self.output_function(x, u), dtype=float).ravel()
