"""A schedgen schedule as a JSBSim ``<system>``: the LQR PI model-following law as JSBSim components.

For every exported loop the law of the schedule (``/design`` attribute ``control_law``, chapter
eqs. 30.11-30.41) is written as JSBSim flight-control components, evaluated every frame:

* ``schedgen/<loop>/command-<i>`` (properties the user sets): the command ``r`` as a deviation
  from the trim value of output ``i``, in the output's unit;
* the reference model ``d/dt x_ref = A_ref x_ref + B_ref r``, ``y_ref = C_ref x_ref + D_ref r``:
  one ``<fcs_function>`` per state derivative and one ``<integrator>`` (trapezoidal) per state;
* the output-error integrators ``d/dt e_yI = (y - y_trim) - y_ref`` (all integrators run while
  the property ``schedgen/hold`` is 0, freeze while it is positive and are held at zero while it
  is negative: JSBSim integrates FCS components even when its integration is suspended, e.g.
  during ``run_ic``, so hold them until the law is engaged);
* the input ``u = u_trim - K_I e_yI - K_Px (x_p - x_p_trim) - K_Pxref x_ref``
  (``schedgen/<loop>/<input>-unlimited``), in the model's units (surfaces in deg), clipped to the
  model's input limits (``schedgen/<loop>/<input>``, a ``<clipto>``), then written to the JSBSim
  properties the aircraft's aerodynamics reads, with the factors of
  :data:`~schedgen.models.jsbsim.model.INPUT_PROPERTIES`;
* anti-windup by conditional integration, as in :class:`schedgen.schedule.controller.ScheduledLaw`:
  ``schedgen/<loop>/windup`` is 1 while, for one of the loop's inputs, the integrator update's
  change of it (``-K_I e``) has the sign of its excess over the limit; the loop's error
  integrators are frozen while it is set (their trigger ``schedgen/<loop>/e-trigger``). JSBSim runs
  the components in order, so the integrators see the previous frame's flag.

Not exported: ``[rate_limits]`` and ``[margins.actuators]`` (the aircraft's actuators are JSBSim's
to model; this system writes the surface positions directly, as the import reads them).
JSBSim's components take the time step when the aircraft is loaded: set ``dt`` before loading it.

Every gain, trim value and reference-model entry that varies over the envelope is a JSBSim
``<table>`` of ``position/h-sl-ft`` (rows) and ``velocities/vt-fps`` (columns) with the schedule's
grid as breakpoints: JSBSim interpolates bilinearly inside the grid (schedgen's multilinear
lookup) and holds the edge values outside it. Grid points without a design are filled with the
nearest designed point (listed in a comment of the file). Inputs no exported loop drives are held
at their trim at engagement (the scheduled trim while ``schedgen/hold`` is negative, then held, as
``schedgen simulate`` holds them at its start trim), and the fixed parameters of the imported model (flaps, mixture
law, ...) are written too. The pilot's throttle lever still reaches an undriven throttle, as a
change from engagement: ``fcs/throttle-pos-norm[k] = clip(trim at engagement + fcs/throttle-cmd-norm[k]
- its value at engagement)`` for every engine (exactly the latched trim while the lever is not
moved). Undriven surfaces stay latched: a normalized stick command becomes degrees through the
bypassed FCS's own scaling (c172x: elevator -28..23 deg for -1..1, ailerons -20..15 deg per side,
differential, then clipped by the actuators), of which the model keeps only the resulting travel
(elevator +-19.5 deg): no unambiguous gain. The system **replaces the aircraft's own FCS** (load it as the
aircraft's only ``<flight_control>``/``<system>``, as the import bypasses the original FCS).

Measured signals: model states and outputs map to JSBSim properties (:data:`SIGNALS`); ``nz`` is
``accelerations/Nz``, which JSBSim computes after the FCS, so the law sees it one frame late.

A loop state or output that is a scheduling variable (``vt``, ``h``: a speed or altitude hold) is
measured from its value at engagement, as in the Python law and the C header: a ``<switch>``
``schedgen/<loop>/engage-<name>`` follows it while ``schedgen/hold`` is negative and keeps its
last value from then on (it reads its own output: the previous frame's), in place of its trim.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from schedgen.errors import DesignError, ScheduleFileError
from schedgen.models.jsbsim.model import INPUT_PROPERTIES, find_aircraft
from schedgen.safe_io import atomic_text, check_output
from schedgen.schedule.file import read_design_groups, read_envelope, schedule_inputs

__all__ = ["HOLD", "SIGNALS", "fcs_xml", "write_fcs"]

#: Model state/output -> JSBSim property expression (in the model's units).
SIGNALS: dict[str, str] = {
    "vt": "velocities/vt-fps", "alpha": "aero/alpha-rad", "beta": "aero/beta-rad", "phi": "attitude/phi-rad",
    "theta": "attitude/theta-rad", "psi": "attitude/psi-rad", "p": "velocities/p-rad_sec", "q": "velocities/q-rad_sec",
    "r": "velocities/r-rad_sec", "h": "position/h-sl-ft", "nz": "accelerations/Nz", "ny": "accelerations/Ny",
    "nx": "accelerations/Nx", "mach": "velocities/mach", "qbar": "aero/qbar-psf", "gamma": "flight-path/gamma-rad",
    "rpm": "propulsion/engine/propeller-rpm", "prop_pitch": "propulsion/engine/blade-angle",
}  # fmt: skip
_COMPOSITE = {"p_stab", "r_stab"}
_ALT, _VT = "position/h-sl-ft", "velocities/vt-fps"
#: Integrator trigger: 0 runs the law's integrators, a positive value freezes them, a negative
#: value holds them at zero (JSBSim's integrator ``<trigger>``), e.g. until the law is engaged.
HOLD = "schedgen/hold"


def _fill_holes(values: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """``values`` (grid x ...) with the undesigned grid points replaced by the nearest designed one."""
    out = np.array(values, dtype=float)
    good = np.argwhere(ok)
    for idx in np.argwhere(~ok):
        nearest = good[np.argmin(((good - idx) ** 2).sum(axis=1))]
        out[tuple(idx)] = out[tuple(nearest)]
    return out


class _Writer:
    """Builds the XML of one system; numbers written with 17 significant digits (exact doubles)."""

    def __init__(self, alt: np.ndarray, vt: np.ndarray) -> None:
        self.alt, self.vt = alt, vt

    def value(self, grid: np.ndarray) -> ET.Element:
        """A constant ``<value>`` if ``grid`` is uniform, else a 2-D ``<table>`` over the envelope."""
        if np.all(grid == grid.flat[0]):
            v = ET.Element("value")
            v.text = repr(float(grid.flat[0]))
            return v
        t = ET.Element("table")
        ET.SubElement(t, "independentVar", lookup="row").text = _ALT
        ET.SubElement(t, "independentVar", lookup="column").text = _VT
        rows = ["        " + " ".join(f"{v!r:>24}" for v in self.vt.tolist())]
        for i, a in enumerate(self.alt.tolist()):
            rows.append(f"{a!r:>8} " + " ".join(f"{float(v)!r:>24}" for v in grid[i]))
        ET.SubElement(t, "tableData").text = "\n" + "\n".join(rows) + "\n"
        return t

    @staticmethod
    def prop(name: str, sign: float = 1.0) -> ET.Element:
        p = ET.Element("property")
        p.text = ("-" if sign < 0 else "") + name
        return p


def _signal(name: str) -> ET.Element:
    """The function element measuring a model state or output in JSBSim."""
    if name in SIGNALS:
        p = ET.Element("property")
        p.text = SIGNALS[name]
        return p
    if name in _COMPOSITE:
        # p_stab = p cos(alpha) + r sin(alpha); r_stab = r cos(alpha) - p sin(alpha)
        a, b = ("velocities/p-rad_sec", "velocities/r-rad_sec") if name == "p_stab" else ("velocities/r-rad_sec", "velocities/p-rad_sec")
        s = ET.Element("sum" if name == "p_stab" else "difference")
        for rate, trig in ((a, "cos"), (b, "sin")):
            prod = ET.SubElement(s, "product")
            ET.SubElement(prod, "property").text = rate
            ET.SubElement(ET.SubElement(prod, trig), "property").text = "aero/alpha-rad"
        return s
    if name == "thrust":
        raise DesignError("export-jsbsim: the output 'thrust' has no single JSBSim property; use another loop output")
    raise DesignError(f"export-jsbsim: the model variable '{name}' has no JSBSim property (known: {sorted([*SIGNALS, *_COMPOSITE])})")


def _function(parent: ET.Element, name: str, body: ET.Element, output: str | None = None) -> None:
    fc = ET.SubElement(parent, "fcs_function", name=name)
    fn = ET.SubElement(fc, "function")
    fn.append(body)
    if output is not None:
        ET.SubElement(fc, "output").text = output


def _sum_of_products(w: _Writer, terms: list[tuple[np.ndarray, ET.Element]]) -> ET.Element:
    """``sum_k c_k(envelope) signal_k``, leaving out coefficients that are zero everywhere."""
    s = ET.Element("sum")
    ET.SubElement(s, "value").text = "0.0"
    for grid, signal in terms:
        if np.all(grid == 0.0):
            continue
        prod = ET.SubElement(s, "product")
        prod.append(w.value(grid))
        prod.append(signal)
    return s


def _aero_properties(model_name: str) -> tuple[str, int]:
    """The aircraft's ``<aerodynamics>`` text (to find the properties it reads) and its number of
    engines, from the schedule's model reference ``jsbsim:...``."""
    if not model_name.startswith("jsbsim:"):
        raise DesignError(f"export-jsbsim: the schedule's model is '{model_name}', not a JSBSim aircraft ('jsbsim:NAME')")
    from schedgen.models.jsbsim.model import load_aircraft

    ac = load_aircraft(find_aircraft(model_name[len("jsbsim:") :]))
    text = "\n".join(el.text for el in ac.aero.iter())
    return text, len(ac.engines)


def _comment(text: str) -> ET.Element:
    """An XML comment of ``text`` (a file name, a model reference): '--' may not occur in one
    (ElementTree writes it as given, and 'my--schedule.h5' made the whole file invalid XML),
    nor a control character."""
    text = "".join(ch if ch.isprintable() else " " for ch in text)
    while "--" in text:
        text = text.replace("--", "- -")
    return ET.Comment(f" {text.rstrip('-')} ")

def fcs_xml(schedule: str | Path, loops: Sequence[str], parameters: dict[str, float] | None = None) -> str:
    """The JSBSim ``<system>`` XML of the named loops of a schedule.

    Parameters
    ----------
    schedule : path
        A schedgen HDF5 schedule of a JSBSim aircraft (model ``jsbsim:...``) over altitude (ft)
        and true airspeed (ft/s).
    loops : sequence of str
        Design loops to export (each drives its inputs; no input may be driven by two loops).
    parameters : dict, optional
        Fixed model parameters to write as properties (default: those of the schedule's model,
        rebuilt from its config).

    Returns
    -------
    str
        The XML text.

    Raises
    ------
    ScheduleFileError, DesignError
        For a file that is not a schedule, a missing loop, a schedule of another model or over
        other axes, a loop variable without a JSBSim property, or an input driven twice.
    """
    env = read_envelope(schedule)  # checks the file against the schedule contract
    if not loops:
        raise DesignError("export-jsbsim: name at least one loop (--loop NAME)")
    axes = env.axis_names
    if axes != ["altitude", "airspeed"]:
        raise DesignError(f"export-jsbsim: the schedule's grid axes are {axes}; only altitude x airspeed can be exported")
    model_name = env.model
    alt, vt = env.axes[0][1], env.axes[1][1]
    inputs, u_trim_all, feasible = list(env.inputs), env.u, env.feasible.astype(bool)
    aero_text, n_engines = _aero_properties(model_name)
    model = _stored_model(model_name, env.config_text, schedule)
    from schedgen.models.base import model_scheduling_variables

    scheduling = frozenset(model_scheduling_variables(model).values())
    if parameters is None:
        parameters = dict(model.parameters)
    designs = read_design_groups(schedule, list(loops), "export-jsbsim")
    w = _Writer(np.asarray(alt, dtype=float), np.asarray(vt, dtype=float))
    root = ET.Element("system", name=f"schedgen: {', '.join(loops)}")
    root.append(_comment(f"generated by schedgen from {Path(schedule).name}: model {model_name}, loops {', '.join(loops)}"))
    ET.SubElement(root, "property", value="0.0").text = HOLD
    driven: dict[str, str] = {}
    for loop in loops:
        d = designs[loop]
        for name in d["loop_input"]:
            if name in driven:
                raise DesignError(f"export-jsbsim: input '{name}' is driven by loops '{driven[name]}' and '{loop}'")
            driven[name] = loop
        ok = d["designed"].astype(bool)
        if not ok.any():
            raise DesignError(f"export-jsbsim: loop '{loop}' has no designed point")
        holes = [f"({alt[i]:g}, {vt[j]:g})" for i, j in np.argwhere(~ok)]
        if holes:
            root.append(_comment(f"loop {loop}: no design at (altitude, airspeed) {', '.join(holes)}: nearest designed point used"))
        for cmd in range(len(d["loop_output"])):
            ET.SubElement(root, "property", value="0.0").text = f"schedgen/{loop}/command-{cmd}"
        ch = ET.SubElement(root, "channel", name=f"schedgen {loop}")
        _loop_channel(ch, w, loop, d, ok, model.input_limits, scheduling)
    # inputs of no exported loop: their trim at engagement (the scheduled trim while HOLD < 0,
    # then held, as schedgen simulate holds them at the trim it starts from)
    hold = ET.SubElement(root, "channel", name="schedgen trim inputs and fixed parameters")
    for k, name in enumerate(inputs):
        if name in driven:
            continue
        _function(hold, f"schedgen/trim/{name}-scheduled", w.value(_fill_holes(u_trim_all[..., k], feasible)))
        _latch(hold, f"schedgen/trim/{name}", f"schedgen/trim/{name}-scheduled")
    scaled: dict[str, dict[str, float]] = {}  # FCS surface signals with a user scale (per deg)
    for key, value in parameters.items():
        if key.endswith("/per-deg"):
            prop = key[: -len("/per-deg")]
            surf = "rudder" if "rudder" in prop else "aileron" if ("aileron" in prop or "elevon" in prop) else "elevator"
            scaled.setdefault(surf, {})[prop] = (-1.0 if "right-aileron" in prop else 1.0) * float(value)
    for name in inputs:
        if name == "throttle" and name not in driven and n_engines >= 1:
            _pilot_throttle(hold, n_engines, model.input_limits["throttle"])
            continue
        loop_prop = f"schedgen/{driven[name]}/{name}" if name in driven else f"schedgen/trim/{name}"
        _write_input(hold, name, loop_prop, aero_text, n_engines, scaled.get(name, {}))
    for name, value in sorted(parameters.items()):
        if name == "mixture":
            # the import's altitude-compensated mixture: mixture * p / p_SL
            body = ET.Element("product")
            ET.SubElement(body, "value").text = repr(float(value) / 2116.228)
            ET.SubElement(body, "property").text = "atmosphere/P-psf"
            _function(hold, "schedgen/fixed/mixture", body)
            for k in range(max(1, n_engines)):
                g = ET.SubElement(hold, "pure_gain", name=f"schedgen/fixed/mixture-out-{k}")
                ET.SubElement(g, "input").text = "schedgen/fixed/mixture"
                ET.SubElement(g, "gain").text = "1.0"
                ET.SubElement(g, "output").text = f"fcs/mixture-pos-norm[{k}]"
        elif name.startswith(("fcs/", "gear/", "systems/")) and not name.endswith("/per-deg"):
            v = ET.Element("value")
            v.text = repr(float(value))
            _function(hold, "schedgen/fixed/" + re.sub(r"[^\w-]", "-", name), v, name)
    ET.indent(root, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _stored_model(model_name: str, config_text: str, schedule: str | Path) -> Any:
    """The schedule's model as built from its stored config's [model] (fixed parameters, input limits)."""
    import tomllib

    try:
        cfg = tomllib.loads(config_text) if config_text else {}
    except tomllib.TOMLDecodeError as exc:
        raise ScheduleFileError(f"export-jsbsim: the config stored in '{schedule}' cannot be parsed: {exc}") from exc
    from schedgen.models.jsbsim.model import build

    given = {k: float(v) for k, v in cfg.get("model", {}).get("parameters", {}).items()}
    # a relative aircraft path is the config's, taken from the schedule's directory (as check and simulate do)
    return build(model_name[len("jsbsim:") :], Path(schedule).parent, **given)


def _latch(ch: ET.Element, prop: str, source: str) -> str:
    """A ``<switch>`` ``prop`` that follows the property ``source`` while HOLD < 0 and keeps its
    last value once the law is engaged (it reads its own output: the previous frame's)."""
    sw = ET.SubElement(ch, "switch", name=prop)
    ET.SubElement(sw, "default", value=prop)
    test = ET.SubElement(sw, "test", logic="AND", value=source)
    test.text = f"\n{HOLD} lt 0.0\n"
    return prop


def _pilot_throttle(ch: ET.Element, n_engines: int, limits: tuple[float, float]) -> None:
    """The undriven throttle with the pilot's lever passed through as a change from engagement:
    ``fcs/throttle-pos-norm[k] = clip(trim + (lever_k - lever_k at engagement))`` for every engine
    ``k``, the lever ``fcs/throttle-cmd-norm[k]`` (JSBSim's, kept by FGFCS without the aircraft's
    FCS) and its engagement value latched as the trim is (:func:`_latch`). With the lever untouched
    the difference is exactly 0.0, so the engine sees the latched trim bit for bit."""
    lo, hi = (float(v) for v in limits)
    for k in range(n_engines):
        lever = f"fcs/throttle-cmd-norm[{k}]"
        engaged = _latch(ch, f"schedgen/pilot/throttle-cmd-engage-{k}", lever)
        body = ET.Element("sum")
        body.append(_Writer.prop("schedgen/trim/throttle"))
        change = ET.SubElement(body, "difference")
        change.append(_Writer.prop(lever))
        change.append(_Writer.prop(engaged))
        _function(ch, f"schedgen/pilot/throttle-{k}-unlimited", body)
        clipped = ET.SubElement(ch, "pure_gain", name=f"schedgen/pilot/throttle-{k}")
        ET.SubElement(clipped, "input").text = f"schedgen/pilot/throttle-{k}-unlimited"
        ET.SubElement(clipped, "gain").text = "1.0"
        clip = ET.SubElement(clipped, "clipto")
        ET.SubElement(clip, "min").text = repr(lo)
        ET.SubElement(clip, "max").text = repr(hi)
        ET.SubElement(clipped, "output").text = f"fcs/throttle-pos-norm[{k}]"


def _loop_channel(ch: ET.Element, w: _Writer, loop: str, d: dict[str, Any], ok: np.ndarray,
                  limits: dict[str, tuple[float, float]], scheduling: frozenset[str] = frozenset()) -> None:
    states, outs, inps = d["loop_state"], d["loop_output"], d["loop_input"]
    nref = d["A_ref"].shape[-1]
    g = {k: _fill_holes(d[k], ok) for k in ("K_I", "K_Px", "K_Pxref", "A_ref", "B_ref", "C_ref", "D_ref", "x_trim", "u_trim", "y_trim")}
    base = f"schedgen/{loop}"
    held: dict[str, ET.Element] = {}

    def operating_point(name: str, table: np.ndarray) -> ET.Element:
        """The trim of ``name`` at the measured condition, or its engagement value (a scheduling variable)."""
        if name not in scheduling:
            return w.value(table)
        if name not in SIGNALS:
            raise DesignError(f"export-jsbsim: loop '{loop}' holds the scheduling variable '{name}', which has no JSBSim property")
        if name not in held:
            held[name] = _Writer.prop(_latch(ch, f"{base}/engage-{name}", SIGNALS[name]))
        return held[name]

    def cmd(i: int) -> ET.Element:
        return _Writer.prop(f"{base}/command-{i}")

    # reference model states: derivative functions, then trapezoidal integrators
    for j in range(nref):
        terms = [(g["A_ref"][..., j, k], _Writer.prop(f"{base}/xref-{k}")) for k in range(nref)]
        terms += [(g["B_ref"][..., j, i], cmd(i)) for i in range(len(outs))]
        _function(ch, f"{base}/xref-dot-{j}", _sum_of_products(w, terms))
    for j in range(nref):
        it = ET.SubElement(ch, "integrator", name=f"{base}/xref-{j}")
        ET.SubElement(it, "input").text = f"{base}/xref-dot-{j}"
        ET.SubElement(it, "c1").text = "1.0"
        ET.SubElement(it, "trigger").text = HOLD
    # output errors: (y - y_trim) - y_ref, integrated
    for i, out in enumerate(outs):
        yref = [(g["C_ref"][..., i, k], _Writer.prop(f"{base}/xref-{k}")) for k in range(nref)]
        yref += [(g["D_ref"][..., i, m], cmd(m)) for m in range(len(outs))]
        body = ET.Element("difference")
        body.append(_signal(out))
        body.append(operating_point(out, g["y_trim"][..., i]))
        body.append(_sum_of_products(w, yref))
        _function(ch, f"{base}/e-dot-{i}", body)
    # the error integrators' trigger: -1 (held at zero) while HOLD < 0, else max(HOLD, windup):
    # conditional integration freezes them while the last frame's windup flag is set (below)
    trig = ET.Element("ifthen")
    lt = ET.SubElement(trig, "lt")
    lt.append(_Writer.prop(HOLD))
    ET.SubElement(lt, "value").text = "0.0"
    ET.SubElement(trig, "value").text = "-1.0"
    mx = ET.SubElement(trig, "max")
    mx.append(_Writer.prop(HOLD))
    mx.append(_Writer.prop(f"{base}/windup"))
    _function(ch, f"{base}/e-trigger", trig)
    for i in range(len(outs)):
        it = ET.SubElement(ch, "integrator", name=f"{base}/e-{i}")
        ET.SubElement(it, "input").text = f"{base}/e-dot-{i}"
        ET.SubElement(it, "c1").text = "1.0"
        ET.SubElement(it, "trigger").text = f"{base}/e-trigger"
    # state deviations
    for k, s in enumerate(states):
        body = ET.Element("difference")
        body.append(_signal(s))
        body.append(operating_point(s, g["x_trim"][..., k]))
        _function(ch, f"{base}/dx-{k}", body)
    # the law: u = u_trim - K_I e - K_Px dx - K_Pxref x_ref
    for m, name in enumerate(inps):
        body = ET.Element("difference")
        body.append(w.value(g["u_trim"][..., m]))
        body.append(_sum_of_products(w,
            [(g["K_I"][..., m, i], _Writer.prop(f"{base}/e-{i}")) for i in range(len(outs))]
            + [(g["K_Px"][..., m, k], _Writer.prop(f"{base}/dx-{k}")) for k in range(len(states))]
            + [(g["K_Pxref"][..., m, j], _Writer.prop(f"{base}/xref-{j}")) for j in range(nref)]
        ))  # fmt: skip
        _function(ch, f"{base}/{name}-unlimited", body)
        lo, hi = limits.get(name, (-np.inf, np.inf))
        lo, hi = max(float(lo), -1e300), min(float(hi), 1e300)  # an unbounded input: finite numbers for JSBSim
        clipped = ET.SubElement(ch, "pure_gain", name=f"{base}/{name}")
        ET.SubElement(clipped, "input").text = f"{base}/{name}-unlimited"
        ET.SubElement(clipped, "gain").text = "1.0"
        clip = ET.SubElement(clipped, "clipto")
        ET.SubElement(clip, "min").text = repr(float(lo))
        ET.SubElement(clip, "max").text = repr(float(hi))
    # conditional integration (schedgen.schedule.controller.ANTI_WINDUP): windup while, for some
    # input, the integrator update's change of it, -K_I e, has the sign of its excess over the limit
    flags = []
    for m, name in enumerate(inps):
        prod = ET.Element("product")
        excess = ET.SubElement(prod, "difference")
        excess.append(_Writer.prop(f"{base}/{name}-unlimited"))
        excess.append(_Writer.prop(f"{base}/{name}"))
        prod.append(_sum_of_products(w, [(g["K_I"][..., m, i], _Writer.prop(f"{base}/e-dot-{i}")) for i in range(len(outs))]))
        flag = ET.Element("lt")  # excess * (K_I e) < 0  <=>  excess * (-K_I e) > 0
        flag.append(prod)
        ET.SubElement(flag, "value").text = "0.0"
        flags.append(flag)
    if len(flags) == 1:
        windup = flags[0]
    else:
        windup = ET.Element("or")
        windup.extend(flags)
    _function(ch, f"{base}/windup", windup)


def _write_input(ch: ET.Element, name: str, source: str, aero_text: str, n_engines: int, scaled: dict[str, float]) -> None:
    """Write model input ``name`` (property ``source``, model units) to the JSBSim properties
    (``scaled``: extra FCS signals of this surface with their factor per deg)."""
    if name == "throttle":
        targets = {f"fcs/throttle-pos-norm[{k}]": 1.0 for k in range(max(1, n_engines))}
    else:
        # FGFCS's own positions are always written: their mag- forms are derived from them
        tied = ("fcs/elevator-pos-rad", "fcs/rudder-pos-rad", "fcs/left-aileron-pos-rad", "fcs/right-aileron-pos-rad")
        targets = {
            p: f for p, f in INPUT_PROPERTIES.get(name, {}).items() if p in tied or re.search(re.escape(p) + r"(?![-\w])", aero_text)
        }
        targets.update(scaled)
        if not targets:
            raise DesignError(f"export-jsbsim: input '{name}' maps to no property the aircraft's aerodynamics reads")
    for k, (prop, factor) in enumerate(targets.items()):
        g = ET.SubElement(ch, "pure_gain", name=f"{source}-out-{k}")
        ET.SubElement(g, "input").text = source
        ET.SubElement(g, "gain").text = repr(float(factor))
        ET.SubElement(g, "output").text = prop


def write_fcs(schedule: str | Path, loops: Sequence[str], out: str | Path, parameters: dict[str, float] | None = None) -> Path:
    """Write :func:`fcs_xml` to ``out`` atomically (temporary file, then rename).

    Parameters
    ----------
    schedule : path
        The schedgen HDF5 schedule of a JSBSim aircraft.
    loops : sequence of str
        Design loops to export.
    out : path
        The XML file to write; never the schedule itself, a directory, a device or a read-only file.
    parameters : dict, optional
        Fixed model parameters to write as properties (see :func:`fcs_xml`).

    Returns
    -------
    pathlib.Path
        ``out``.
    """
    check_output(out, schedule_inputs(schedule), "export-jsbsim")  # before any work: not the schedule nor the aircraft
    return atomic_text(out, fcs_xml(schedule, loops, parameters), schedule_inputs(schedule), "export-jsbsim")

