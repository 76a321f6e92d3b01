"""``schedgen init``: a commented starting configuration built from a model, that runs as written.

:func:`starter_config` loads the model (built-in name or ``FILE.py:factory``), lists its states,
inputs (with limits), outputs, parameters, units and validity ranges in comments, and chooses

* the grid: a coarse survey trims the model over a wide altitude x airspeed range in the model's
  units (Newton only, no NLP fallback: a survey, not the design grid) and keeps the altitudes and
  airspeeds where steady level flight exists, so most nodes of the written grid trim;
* the design loops: for the built-in models the pitch and lateral loops of ``configs/``; for any
  other model loops from the linearization at a trimmed point in the middle of the grid. Each
  non-throttle input regulates the angular rate it drives most relative to its own strongest
  effect (rates by their unit, or for a state without one: a state another attitude-like state
  integrates with about unit coefficient, as ``theta' = q``); the loop states are those rates and
  the states two-way coupled with them (``|A_ij A_ji|``, unit-free, at least a tenth of the
  strongest coupling: alpha with q, beta with p and r); regulated rates that share no coupled state
  are separate loops (longitudinal and lateral-directional at wings-level trim). The rudder's
  output is the sideslip where the model has one, the roll rate the stability-axis ``p_stab``
  where it is an output (30.29-30.41). Weights by Bryson's rule with a ``[design.tune]`` table
  (rise time and tracking goals against a first-order reference model) and one ``[[simulate]]``
  step per regulated output, flown at every node;
* ``[margins]`` with the MIL-F-9490D requirement and an example actuator per input (commented).

The text is validated with :func:`schedgen.config.parse_config` before it is returned.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from schedgen.cli.exit_codes import Quiet, as_typed
from schedgen.errors import SchedgenError

__all__ = ["starter_config", "register"]


def _is_throttle(name: str) -> bool:
    from schedgen.models.base import is_throttle  # casadi: not at CLI start

    return is_throttle(name)

# the loops of configs/f16.toml and configs/aerosonde.toml (tuned there)
_BUILTIN_LOOPS = {
    "f16": '''
# Pitch: track normal acceleration with the elevator on the short-period states (30.4).
[[design]]
name = "pitch"
states = ["alpha", "q"]
inputs = ["elevator"]
outputs = ["nz"]
reference_model = { type = "first_order", time_constants = [0.5] }   # s
[design.weights]
integral = [10.0]           # on the integrated nz error
state = [1000.0, 100.0]     # alpha, q
input = [1.0]               # elevator

# Lateral-directional: roll rate and sideslip with aileron and rudder (30.29-30.41).
[[design]]
name = "lateral"
states = ["beta", "p", "r"]
inputs = ["aileron", "rudder"]
outputs = ["p_stab", "beta"]
reference_model = { type = "first_order", time_constants = [0.5, 1.0] }
[design.weights]
integral = [2500.0, 2500.0]
state = [0.0, 100.0, 100.0]
input = [1.0, 1.0]
''',
    "aerosonde": '''
# Pitch: track angle of attack with the elevator on the short-period states (w, q).
[[design]]
name = "pitch"
states = ["w", "q"]
inputs = ["elevator"]
outputs = ["alpha"]
reference_model = { type = "second_order", natural_frequency = [4.0], damping = [0.8] }
[design.weights]
integral = [100.0]
state = [0.0, 0.01]
input = [1.0]

# Lateral-directional: roll rate and sideslip with aileron and rudder (30.29-30.41).
[[design]]
name = "lateral"
states = ["v", "p", "r"]
inputs = ["aileron", "rudder"]
outputs = ["p_stab", "beta"]
reference_model = { type = "first_order", time_constants = [0.3, 0.6] }
[design.weights]
integral = [10.0, 10.0]
state = [0.0, 0.1, 0.1]
input = [10.0, 10.0]
''',
}


def _survey_axes(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """Wide candidate altitude and airspeed values in the model's units."""
    alt_unit, spd_unit = model.altitude_unit.strip().lower(), model.airspeed_unit.strip().lower()
    alt_top = 50000.0 if alt_unit in ("ft", "feet", "foot") else 15000.0
    if spd_unit in ("ft/s", "fps", "ft s-1"):
        speeds = np.geomspace(60.0, 3000.0, 22)
    elif spd_unit in ("kn", "kt", "knot", "knots", "kts"):
        speeds = np.geomspace(20.0, 1200.0, 22)
    else:  # SI and anything else
        speeds = np.geomspace(8.0, 900.0, 22)
    return np.linspace(0.0, alt_top, 6), speeds


def _nice(v: float, up: bool) -> float:
    """Round to two significant figures, outwards (``up``) or inwards."""
    if v == 0:
        return 0.0
    e = 10 ** (math.floor(math.log10(abs(v))) - 1)
    return float((math.ceil(v / e) if up else math.floor(v / e)) * e)


def _choose_grid(model: Any) -> tuple[tuple[float, float], tuple[float, float], str]:
    from schedgen.config import Condition, TrimOptions
    from schedgen.envelope.trim import trim_grid

    alts, spds = _survey_axes(model)
    res = trim_grid(model, alts, spds, Condition(), TrimOptions(nlp_fallback=False))
    ok = np.asarray(res.feasible, bool).reshape(len(alts), len(spds))
    if not ok.any():
        raise SchedgenError(
            f"init: model '{model.name}' trims nowhere on the survey grid (altitude {alts[0]:g}-{alts[-1]:g} "
            f"{model.altitude_unit}, airspeed {spds[0]:g}-{spds[-1]:g} {model.airspeed_unit}); "
            "check its trim formulation, or write the [grid] by hand")
    rows = np.nonzero(ok.sum(axis=1) >= 2)[0] if (ok.sum(axis=1) >= 2).any() else np.nonzero(ok.any(axis=1))[0]
    alt_lo, alt_hi = float(alts[rows[0]]), float(alts[rows[-1]])
    base = ok[rows[0]]
    cols = np.nonzero(base)[0]
    # refine the band edges at the lowest kept altitude (the survey's steps are ~20 % apart)
    lo_c, hi_c = max(cols[0] - 1, 0), min(cols[-1] + 1, len(spds) - 1)
    fine = np.linspace(spds[lo_c], spds[hi_c], 30)
    fres = trim_grid(model, alts[rows[0]:rows[0] + 1], fine, Condition(), TrimOptions(nlp_fallback=False))
    fok = np.nonzero(np.asarray(fres.feasible, bool))[0]
    if fok.size:
        spd_lo, spd_hi = float(fine[fok[0]]), float(fine[fok[-1]])
    else:
        spd_lo, spd_hi = float(spds[cols[0]]), float(spds[cols[-1]])
    if spd_hi <= spd_lo:
        spd_hi = spd_lo * 1.3
    # keep inside the surveyed feasible band (the band edges are where trims stop existing)
    spd_lo, spd_hi = _nice(spd_lo * 1.05, True), _nice(spd_hi * 0.95, False)
    if spd_hi <= spd_lo:
        spd_hi = _nice(spd_lo * 1.3, True)
    if alt_hi <= alt_lo:
        alt_hi = alt_lo + (alts[1] - alts[0])
    note = (f"# survey: {int(ok.sum())}/{ok.size} trims on altitude {alts[0]:g}-{alts[-1]:g} {model.altitude_unit} x "
            f"airspeed {spds[0]:.4g}-{spds[-1]:.4g} {model.airspeed_unit}; kept the band where level flight trims")
    return (alt_lo, alt_hi), (spd_lo, spd_hi), note


#: Units of angles and of angular rates (a loop's regulated states and Bryson weights use them).
_ANGLE_UNITS = {"rad": 1.0, "radian": 1.0, "radians": 1.0, "deg": math.degrees(1.0), "degree": math.degrees(1.0),
                "degrees": math.degrees(1.0)}
_RATE_UNITS = {"rad/s": 1.0, "rad s-1": 1.0, "deg/s": math.degrees(1.0), "deg s-1": math.degrees(1.0)}
#: Bryson's rule (Q = 1/x_max^2, R = 1/u_max^2): the largest deviations a starting design accepts,
#: in rad and rad/s (converted to the model's unit); an integrated tracking error's is that
#: deviation times _MAX_INTEGRAL_S.
_MAX_ANGLE = math.radians(5.0)
_MAX_RATE = math.radians(20.0)
_MAX_INTEGRAL_S = 0.5
#: Reference-model time constants (s) of the starting loops, by regulated variable (else 1 s).
_TAU = {"q": 0.5, "p": 0.5, "p_stab": 0.5, "r": 1.0, "beta": 1.0, "sideslip": 1.0}
#: Names taken for the sideslip angle (the rudder's regulated output where the model has one).
_SIDESLIP = re.compile(r"^(beta|sideslip|aos|ssa)$", re.IGNORECASE)


def _unit_scale(unit: str) -> tuple[str, float]:
    """``("angle" | "rate" | "", factor from rad or rad/s to the model's unit)``."""
    u = " ".join(unit.strip().lower().split())
    if u in _ANGLE_UNITS:
        return "angle", _ANGLE_UNITS[u]
    if u in _RATE_UNITS:
        return "rate", _RATE_UNITS[u]
    return "", 1.0


def _bryson_state(unit: str) -> float:
    """``1 / x_max^2`` of a state or output of this unit (1 for a unit that is neither angle nor rate)."""
    kind, f = _unit_scale(unit)
    return 1.0 / (f * (_MAX_ANGLE if kind == "angle" else _MAX_RATE)) ** 2 if kind else 1.0


#: Goals of the starting loops' per-point tuning, and the requirements of their step flights on the
#: nonlinear model (looser than the linear goal: the flight adds the nonlinearity the tuner omits).
_TUNE_RISE = 1.5
_TUNE_ERROR = 0.15
_FLY_ERROR = 0.2
#: Step amplitudes of the starting flights, in rad and rad/s (converted to the output's unit).
_STEP = {"angle": math.radians(2.0), "rate": math.radians(5.0)}


def _step_scenario(output: str, unit: str, taken: set[str]) -> str:
    """A ``[[simulate]]`` step of ``output`` at every node (empty for an output that is neither an
    angle nor an angular rate: no amplitude to choose). Its name, ``<output>_step`` made a valid
    scenario name (letters, digits, ``_``, ``-``; at most 64), is added to ``taken``."""
    kind, f = _unit_scale(unit)
    if not kind:
        return ""
    amp = _STEP[kind] * f
    tau = _TAU.get(output.lower(), 1.0)
    base = re.sub(r"[^A-Za-z0-9_-]", "_", output)[:50]
    name = _unique(f"{base if re.match(r'[A-Za-z_]', base) else f'y_{base}'}_step", taken)
    return f'''[[simulate]]     # a step of {output} at every node, flown on the nonlinear model
name = "{name}"
where = "nodes"
duration = {_g(max(5.0, 8.0 * tau))}
rate = 100.0
[simulate.commands]
{_toml_key(output)} = {{ type = "step", amplitude = {_g(amp)}, start = 0.5 }}   # {math.degrees(amp / f):g} deg{"/s" if kind == "rate" else ""}
[simulate.requirements]
rise_time_ratio = {_TUNE_RISE:g}
tracking_error = {_FLY_ERROR:g}'''


def _unique(base: str, taken: set[str]) -> str:
    """``base``, or ``base2``, ``base3``, ... the first not in ``taken``; added to ``taken``."""
    name, k = base, 2
    while name in taken:
        name, k = f"{base}{k}", k + 1
    taken.add(name)
    return name


def _loop_name(inputs: list[str], states: list[str], taken: set[str]) -> str:
    """``pitch`` / ``lateral`` by the inputs' or states' names, else ``loop``; numbered if taken
    (and added to ``taken``)."""
    text = " ".join(inputs).lower()
    if re.search(r"elev|pitch|stab|canard", text) or ("q" in states and "p" not in states):
        name = "pitch"
    elif re.search(r"ail|rud|roll|yaw", text) or "p" in states:
        name = "lateral"
    else:
        name = "loop"
    return _unique(name, taken)


def _auto_loop(model: Any, alt: tuple[float, float], spd: tuple[float, float]) -> tuple[str, str]:
    """Starting loops from the linearization at the middle of the grid (module docstring): the
    ``[[design]]`` text and that of their ``[[simulate]]`` steps."""
    from schedgen.config import Condition, TrimOptions
    from schedgen.envelope.linearize import linearize
    from schedgen.envelope.trim import trim_grid
    from schedgen.models.base import model_scheduling_variables

    a_mid = np.array([alt[0], 0.5 * (alt[0] + alt[1])])
    s_mid = np.linspace(spd[0], spd[1], 5)
    res = trim_grid(model, a_mid, s_mid, Condition(), TrimOptions())
    ok = np.nonzero(np.asarray(res.feasible, bool))[0]
    if ok.size == 0:
        return "\n# No trim found in the middle of the grid: add [[design]] loops by hand (see the README).\n", ""
    k = ok[len(ok) // 2]
    lin = linearize(model, res.x[k:k + 1], res.u[k:k + 1])
    A, B = lin.A[0], lin.B[0]
    controls = [j for j, n in enumerate(model.inputs) if not _is_throttle(n)] or list(range(model.nu))
    scale = np.abs(B[:, controls]).max() or 1.0
    nx, units = model.nx, model.units
    # rate-like states: angular rates by their unit; for a state without a unit, one that another
    # state integrates with about unit coefficient (theta' = q, psi' = r / cos theta), that other
    # state feeding back (an attitude angle, through gravity or the kinematics; not a position)
    feeds_back = [bool(np.abs(np.delete(A[:, j], j)).max() > 0) if nx > 1 else False for j in range(nx)]

    def rate_like(i: int) -> bool:
        unit = units.get(model.states[i], "").strip()
        if unit:
            return _unit_scale(unit)[0] == "rate"
        return any(j != i and feeds_back[j] and 0.8 <= abs(A[j, i]) <= 1.25 for j in range(nx))

    # never the variables the gains are scheduled on (a loop cannot use them: design/loops.py)
    banned = {model.states.index(v) for v in model_scheduling_variables(model).values() if v in model.states}
    # each control regulates the rate it drives most relative to its own strongest effect, greedily
    # on that share (so the rudder gets r where it also rolls the aircraft); then, for controls
    # left, any state that feeds back
    primary: dict[int, int] = {}
    pools = ([i for i in range(nx) if rate_like(i) and i not in banned],
             [i for i in range(nx) if feeds_back[i] and i not in banned])
    for pool in pools:
        pairs = []
        for j in (j for j in controls if j not in primary):
            col = np.abs(B[:, j])
            cand = [i for i in pool if col[i] > 1e-9 * scale and i not in primary.values()]
            top = max((col[i] for i in cand), default=0.0)
            pairs += [(col[i] / top, j, i) for i in cand]
        for _, j, i in sorted(pairs, key=lambda t: (-t[0], t[1], t[2])):
            if j not in primary and i not in primary.values():
                primary[j] = i
    if not primary:
        return "\n# The inputs drive no state at the trimmed point: add [[design]] loops by hand.\n", ""
    # states two-way coupled with a regulated one: |A_ij A_ji| (1/s^2, unit-free) at least a tenth of
    # the strongest such coupling of that state (alpha with q, beta with p and r; not positions)
    group = {}
    for i in primary.values():
        prod = np.array([abs(A[i, j] * A[j, i]) if j != i and j not in banned else 0.0 for j in range(nx)])
        group[i] = {i} | ({j for j in range(nx) if prod[j] >= 0.1 * prod.max()} if prod.max() > 0 else set())
    # one loop per set of regulated states linked through shared coupled states (longitudinal and
    # lateral-directional at wings-level trim)
    comps: list[set[int]] = []
    for i in primary.values():
        linked = [c for c in comps if any(group[i] & group[o] for o in c)]
        comps = [c for c in comps if c not in linked] + [set().union({i}, *linked)]
    comps.sort(key=lambda c: min(j for j, i in primary.items() if i in c))
    q = lambda names: "[" + ", ".join(f'"{n}"' for n in names) + "]"  # noqa: E731
    num = lambda vals: "[" + ", ".join(_g(v) for v in vals) + "]"  # noqa: E731
    at = f"{s_mid[k % len(s_mid)]:.4g} {model.airspeed_unit}"
    text = [f"""
# Starting loops from the linearization at a trimmed point (airspeed {at}): each
# non-throttle input regulates the angular rate it drives most, with the states two-way coupled
# with it; loops that share no state are designed apart. Weights by Bryson's rule, 1 / (largest
# deviation)^2: {math.degrees(_MAX_ANGLE):g} deg, {math.degrees(_MAX_RATE):g} deg/s, half an input's range, {_MAX_INTEGRAL_S:g} s times the output's for an
# integrated error; [design.tune] then raises them per point to meet its goals. A starting point:
# check the states, outputs and goals against your aircraft."""]
    taken: set[str] = set()
    scenarios: list[str] = []
    flight_names: set[str] = set()
    for comp in comps:
        ins = sorted(j for j, i in primary.items() if i in comp)
        s_names = [model.states[i] for i in sorted(set().union(*(group[i] for i in comp)))]
        y_names = []
        sideslip = next((n for n in (*s_names, *model.outputs) if _SIDESLIP.match(n)), None)
        for j in ins:
            y = model.states[primary[j]]
            if y.lower() == "r" and sideslip and sideslip not in y_names:
                y = sideslip  # sideslip with the rudder (turn coordination), as in 30.29-30.41
            elif y == "p" and "p_stab" in model.outputs:
                y = "p_stab"  # roll about the velocity vector
            y_names.append(y)
        u_names = [model.inputs[j] for j in ins]
        spans = [0.5 * (model.input_limits[n][1] - model.input_limits[n][0]) for n in u_names]
        r_w = [1.0 / h**2 if math.isfinite(h) and h > 0 else 1.0 for h in spans]
        q_w = [_bryson_state(units.get(n, "")) for n in s_names]
        qi_w = [_bryson_state(units.get(n, "")) / _MAX_INTEGRAL_S**2 for n in y_names]
        name = _loop_name(u_names, s_names, taken)
        text.append(f'''[[design]]
name = "{name}"
states = {q(s_names)}
inputs = {q(u_names)}
outputs = {q(y_names)}     # model outputs or states, no more than inputs
reference_model = {{ type = "first_order", time_constants = {num([_TAU.get(n.lower(), 1.0) for n in y_names])} }}   # s
[design.weights]
integral = {num(qi_w)}     # Q on the integrated tracking errors
state = {num(q_w)}        # Q on {", ".join(s_names)}
input = {num(r_w)}        # R on {", ".join(u_names)}
[design.tune]     # per point: the smallest weights whose linear closed loop meets these goals
rise_time_ratio = {_TUNE_RISE:g}     # 10-90 % rise time <= this x the reference model's
tracking_error = {_TUNE_ERROR:g}      # peak |y - y_ref| <= this x the step (the flights below allow {_FLY_ERROR:g})
integral_range = [{", ".join(f"[{_g(v)}, {_g(v * 1e4)}]" for v in qi_w)}]
state_scale_range = [0.01, 100.0]''')
        scenarios += [_step_scenario(y, units.get(y, ""), flight_names) for y in y_names]
    return "\n\n".join(text) + "\n", "\n\n".join(s for s in scenarios if s)


def _fmt(v: float) -> str:
    return f"{v:.6g}" if "e" not in f"{v:.6g}" else repr(float(v))


def _g(v: float) -> str:
    """Six significant digits as a TOML float (``131.312``, ``5.25249e+06``, ``5.0``)."""
    t = f"{v:.6g}"
    return t if any(c in t for c in ".en") else t + ".0"


def _float(v: float) -> str:
    s = _fmt(v)
    return s if any(c in s for c in ".en") else s + ".0"


def _toml_str(text: str) -> str:
    """A TOML basic string (JSON's escapes are TOML's): a path with quotes or backslashes stays one string."""
    return json.dumps(text, ensure_ascii=False)


def _toml_key(name: str) -> str:
    """A bare TOML key when it may be one, else quoted (JSBSim names such as ``fcs/flap-pos-deg``)."""
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else _toml_str(name)


def starter_config(model: str = "f16", output_dir: str | Path = ".") -> str:
    """A commented starting configuration for ``model`` that ``schedgen run`` accepts as written.

    Parameters
    ----------
    model : str
        Built-in model name (``"f16"``, ``"aerosonde"``), ``"path/file.py:factory"`` or
        ``"jsbsim:AIRCRAFT"`` (a JSBSim aircraft name or ``.xml`` path).
    output_dir : str or Path
        Directory the config will be written to: a model file path is written relative to it.

    Returns
    -------
    str
        TOML text (validated with :func:`schedgen.config.parse_config`).

    Raises
    ------
    SchedgenError
        The model cannot be loaded, or trims nowhere on the survey grid.
    """
    from schedgen.config import parse_config
    from schedgen.models import BUILTIN, load

    output_dir = Path(output_dir)
    ref = model

    def relative(path: Path) -> str:  # the config names files relative to itself
        try:
            return Path(__import__("os").path.relpath(path, output_dir.resolve())).as_posix()
        except ValueError:  # another drive
            return path.as_posix()

    aircraft = model[len("jsbsim:"):] if model.startswith("jsbsim:") else ""
    if model not in BUILTIN and ".py:" in model:
        file, _, factory = model.rpartition(":")
        path = Path(file).resolve()
        ref = f"{relative(path)}:{factory}"
        m = load(str(path) + ":" + factory)
    elif aircraft.endswith(".xml") or "/" in aircraft or "\\" in aircraft:  # an aircraft file, not a name
        path = Path(aircraft).resolve()
        ref = f"jsbsim:{relative(path)}"
        m = load(f"jsbsim:{path}")
    else:
        m = load(model)
    alt, spd, survey = _choose_grid(m)
    u = m.units
    lines = [f"# schedgen configuration for model '{m.name}', written by 'schedgen init'.",
             f"# {m.citation}" if m.citation else "#",
             f"# Units are the model's: altitude {m.altitude_unit}, airspeed {m.airspeed_unit}.", "#",
             "# States (name [unit]: description):"]
    lines += [f"#   {n} [{u.get(n, '')}]: {m.long_name(n)}" for n in m.states]
    lines.append("# Inputs (limits):")
    lines += [f"#   {n} [{u.get(n, '')}]: {m.long_name(n)}; {_fmt(m.input_limits[n][0])} to {_fmt(m.input_limits[n][1])}"
              for n in m.inputs]
    lines.append("# Outputs:" if m.outputs else "# Outputs: none")
    lines += [f"#   {n} [{u.get(n, '')}]: {m.long_name(n)}" for n in m.outputs]
    if m.validity:
        lines.append("# Validity of the model data (trims outside are infeasible):")
        lines += [f"#   {n}: {_fmt(lo)} to {_fmt(hi)} {u.get(n, '')}".rstrip() for n, (lo, hi) in m.validity.items()]
    params = dict(m.parameters)
    lines += ["", "[model]", f"name = {_toml_str(ref)}"]
    if params:
        inner = ", ".join(f"{_toml_key(k)} = {_float(v)}" for k, v in params.items())
        units = ", ".join(f"{k} in {u.get(k, '?')}" for k in params)
        lines.append(f"parameters = {{ {inner} }}   # {units}; any parameter may also be a grid axis")
    else:
        lines.append("# parameters = { }   # fixed model parameters (none set: the model's defaults)")
    lines += ["", "[grid]", survey,
              f"altitude = {{ start = {_float(alt[0])}, stop = {_float(alt[1])}, num = 5 }}   # {m.altitude_unit}",
              f"airspeed = {{ start = {_float(spd[0])}, stop = {_float(spd[1])}, num = 8 }}   # {m.airspeed_unit}, true airspeed",
              "", "[condition]",
              "flight_path_angle = 0.0    # deg, steady climb (+) or descent (-)",
              "turn_rate = 0.0            # rad/s, steady coordinated turn",
              "pitch_rate = 0.0           # rad/s, steady pull-up (not with turn_rate)",
              "", "[trim]", "tolerance = 1e-8           # largest residual acceleration of a trim",
              "max_iterations = 40", "nlp_fallback = true        # bounded IPOPT where Newton fails"]
    builtin = next((k for k, v in BUILTIN.items() if model == k), None)
    loops, flights = (_BUILTIN_LOOPS[builtin], "") if builtin in _BUILTIN_LOOPS else _auto_loop(m, alt, spd)
    lines.append(loops.rstrip())
    lines += ["", "# Margins: MIL-F-9490D requirement; actuators, delays and sensors enter the analysis only.",
              "[margins]", "requirements = { gain_margin_db = 6.0, phase_margin_deg = 45.0 }", "disk_skew = 0.0",
              "[margins.actuators]   # per input; omitted inputs are ideal, e.g."]
    for n in m.inputs:
        if not _is_throttle(n):
            lines.append(f'# {n} = {{ type = "first_order", time_constant = 0.05 }}   # s')
    lines += ["[margins.delays]      # s, pure delay at the plant input, e.g."]
    lines += [f"# {n} = 0.01" for n in m.inputs if not _is_throttle(n)][:1]
    if flights:
        lines += ["", "# Flights of the scheduled loops on the nonlinear model (README, 'Flying the schedule').", flights]
    text = "\n".join(lines) + "\n"
    parse_config(text, base_dir=output_dir)  # validated as written
    return text


def register(app: typer.Typer) -> None:
    """Add ``init`` to ``app``."""

    @app.command()
    def init(
        output: Annotated[Path, typer.Option("--output", "-o", help="Config file to write (TOML), e.g. my.toml.")],
        model: Annotated[str, typer.Option("--model", "-m", help="Built-in model (f16, aerosonde), FILE.py:factory, or jsbsim:AIRCRAFT (a JSBSim aircraft name or .xml).")] = "f16",
        force: Annotated[bool, typer.Option("--force", help="Replace an existing file.")] = False,
        quiet: Quiet = False,
    ) -> None:
        """Write a commented starting config built from the model's states, inputs, outputs, limits and units."""
        from schedgen.cli.consumers import _fail
        from schedgen.export.report import _write_atomic
        from schedgen.safe_io import check_output, file_name

        try:
            file_name(as_typed(output), "init")
            if output.is_dir():
                raise SchedgenError(f"init: output '{output}' is a directory; give a file name such as {output / 'my.toml'}")
            if output.exists() and not force:
                raise SchedgenError(f"init: '{output}' exists; choose another name or give --force")
            directory = output.parent if str(output.parent) else Path(".")
            if not directory.is_dir():
                raise SchedgenError(f"init: directory '{directory}' does not exist")
            from schedgen.models import model_files

            inputs = model_files(model)  # '-m mine.py:build -o mine.py --force' replaced the model with its config
            check_output(output, inputs, "init")
            text = starter_config(model, directory)
            try:
                _write_atomic(output, text, "init", inputs)
            except OSError as exc:
                raise SchedgenError(f"init: cannot write '{output}': {exc.strerror or exc}") from None
        except SchedgenError as exc:
            _fail(exc)
        if not quiet:
            typer.echo(f"wrote {output}; run it with: schedgen run {output} -o {output.with_suffix('.h5').name}")
