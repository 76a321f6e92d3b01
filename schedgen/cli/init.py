"""``schedgen init``: a commented starting configuration built from a model, that runs as written.

:func:`starter_config` loads the model (built-in name or ``FILE.py:factory``), lists its states,
inputs (with limits), outputs, parameters, units and validity ranges in comments, and chooses

* the grid: a coarse survey trims the model over a wide altitude x airspeed range in the model's
  units (Newton only, no NLP fallback: a survey, not the design grid) and keeps the altitudes and
  airspeeds where steady level flight exists, so most nodes of the written grid trim;
* the design loops: for the built-in models the pitch and lateral loops of ``configs/``; for any
  other model one loop from the linearization at a trimmed point in the middle of the grid: the
  non-throttle inputs; per input the regulated output: the rate-like state (one that another state
  integrates with unit coefficient, as ``theta' = q``) it drives most (largest ``|B|``); the loop
  states: those and the states two-way coupled with them (``|A_ij A_ji|``, unit-free, at least a
  tenth of the strongest coupling: alpha with q, beta with p and r); unit LQR weights and a 1 s
  first-order reference model per output;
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


def _auto_loop(model: Any, alt: tuple[float, float], spd: tuple[float, float]) -> str:
    """One loop from the linearization at the middle of the grid (module docstring)."""
    from schedgen.config import Condition, TrimOptions
    from schedgen.envelope.linearize import linearize
    from schedgen.envelope.trim import trim_grid

    a_mid = np.array([alt[0], 0.5 * (alt[0] + alt[1])])
    s_mid = np.linspace(spd[0], spd[1], 5)
    res = trim_grid(model, a_mid, s_mid, Condition(), TrimOptions())
    ok = np.nonzero(np.asarray(res.feasible, bool))[0]
    if ok.size == 0:
        return "\n# No trim found in the middle of the grid: add [[design]] loops by hand (see the README).\n"
    k = ok[len(ok) // 2]
    lin = linearize(model, res.x[k:k + 1], res.u[k:k + 1])
    A, B = lin.A[0], lin.B[0]
    controls = [j for j, n in enumerate(model.inputs) if not _is_throttle(n)] or list(range(model.nu))
    scale = np.abs(B[:, controls]).max() or 1.0
    nx = model.nx
    # rate-like states: integrated with unit coefficient by another state (theta' = q, phi' = p, ...);
    # their B entries share a unit class (angular acceleration per input unit), so they compare
    # (an attitude angle, which feeds back through gravity: not a position such as north' = vt)
    feeds_back = [bool(np.abs(np.delete(A[:, j], j)).max() > 0) if nx > 1 else False for j in range(nx)]
    rates = [i for i in range(nx)
             if any(j != i and feeds_back[j] and abs(abs(A[j, i]) - 1.0) < 1e-6 for j in range(nx))]
    # never the variables the gains are scheduled on (a loop cannot use them: design/loops.py)
    from schedgen.models.base import scheduling_variables

    banned = {model.states.index(v) for v in scheduling_variables(model.states, model.outputs, model.trim, model.output_function).values() if v in model.states}
    primary: list[int] = []
    for j in controls:
        col = np.abs(B[:, j])
        pool = [i for i in rates if col[i] > 1e-9 * scale and i not in banned] or [i for i in range(nx) if i not in banned]
        order = [i for i in sorted(pool, key=lambda i: -col[i]) if col[i] > 1e-9 * scale and i not in primary]
        if order:
            primary.append(int(order[0]))
    # states two-way coupled with a regulated one: |A_ij A_ji| (1/s^2, unit-free) at least a tenth of
    # the strongest such coupling of that state (alpha with q, beta with p and r; not positions)
    states = list(primary)
    for i in primary:
        prod = np.array([abs(A[i, j] * A[j, i]) if j != i and j not in banned else 0.0 for j in range(nx)])
        if prod.max() > 0:
            states += [j for j in range(nx) if prod[j] >= 0.1 * prod.max() and j not in states]
    states = sorted(set(states))
    outputs = primary[: len(controls)]
    if not outputs:
        return "\n# The inputs drive no state at the trimmed point: add [[design]] loops by hand.\n"
    q = lambda names: "[" + ", ".join(f'"{n}"' for n in names) + "]"  # noqa: E731
    ones = lambda n: "[" + ", ".join(["1.0"] * n) + "]"  # noqa: E731
    s_names = [model.states[i] for i in states]
    u_names = [model.inputs[j] for j in controls]
    y_names = [model.states[i] for i in outputs]
    return f'''
# A starting loop chosen from the linearization at a trimmed point (airspeed {s_mid[k % len(s_mid)]:.4g}
# {model.airspeed_unit}): the non-throttle inputs, the states they drive most directly (regulated
# outputs) and the states two-way coupled with those. Tune states, outputs and weights to your aircraft.
[[design]]
name = "loop"
states = {q(s_names)}
inputs = {q(u_names)}
outputs = {q(y_names)}     # model outputs or states, no more than inputs
reference_model = {{ type = "first_order", time_constants = {"[" + ", ".join(["1.0"] * len(y_names)) + "]"} }}   # s
[design.weights]
integral = {ones(len(y_names))}     # Q on the integrated tracking errors
state = {ones(len(s_names))}        # Q on {", ".join(s_names)}
input = {ones(len(u_names))}        # R on {", ".join(u_names)}
'''


def _fmt(v: float) -> str:
    return f"{v:.6g}" if "e" not in f"{v:.6g}" else repr(float(v))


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
    loops = _BUILTIN_LOOPS.get(builtin or "", "") or _auto_loop(m, alt, spd)
    lines.append(loops.rstrip())
    lines += ["", "# Margins: MIL-F-9490D requirement; actuators, delays and sensors enter the analysis only.",
              "[margins]", "requirements = { gain_margin_db = 6.0, phase_margin_deg = 45.0 }", "disk_skew = 0.0",
              "[margins.actuators]   # per input; omitted inputs are ideal, e.g."]
    for n in m.inputs:
        if not _is_throttle(n):
            lines.append(f'# {n} = {{ type = "first_order", time_constant = 0.05 }}   # s')
    lines += ["[margins.delays]      # s, pure delay at the plant input, e.g."]
    lines += [f"# {n} = 0.01" for n in m.inputs if not _is_throttle(n)][:1]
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
