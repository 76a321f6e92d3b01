"""Aircraft-not-the-model uncertainty of a scenario: lost effectiveness, matched terms, sensor noise.

The ``uncertainty`` table of a ``[[simulate]]`` scenario (chapter 30.5, Fig. 30.8; the plant of
Table 30.1 ``dx/dt = A x + B Lambda (u + f(x))``):

``effectiveness = { aileron = 0.3, ... }``
    ``Lambda`` per driven input, in ``(0, 2]``: the aircraft sees ``u_trim + lambda (delta -
    u_trim)`` where ``delta`` is the surface (after the actuator): deviations from trim are scaled,
    so a trim stays a trim.
``matched = { aileron = { beta = 20.0, "abs(beta)*p" = 5.0 }, ... }``
    ``f(x) = Theta^T Phi(x)`` added at the plant input, before ``Lambda`` (``lambda (delta - u_trim
    + f_j(x))``). A term is a model state name (its value, absolute) or ``"abs(a)*b"`` of two
    model states; the coefficient is in input unit per term unit (deg/rad for ``beta`` on the
    aileron). Use states whose trim is zero (``beta``, ``p``, ``r`` in wings-level flight) so that
    the trim stays a trim. A fixed vocabulary: nothing is evaluated.
``noise = { p = 0.002, beta = 0.0005, ... }``, ``seed = 0``
    Bounded sensor noise on what the law measures: uniform in ``[-a, a]`` per sample, per point,
    per named model state or output, from ``numpy.random.default_rng(seed)`` (deterministic).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schedgen._validate import as_float, as_int, as_table, check_keys, within
from schedgen.errors import ConfigError

__all__ = ["Uncertainty", "parse_uncertainty", "input_map", "noise_samples"]

#: Largest ``matched`` coefficient magnitude and ``noise`` amplitude. A matched term of 1e6 input
#: units per term unit drives any surface to its limit at a 1e-6 excursion of its term, noise of
#: 1e6 (in the variable's unit) is no sensor (a 1e300 amplitude made every measurement overflow).
MAX_UNCERTAINTY: float = 1e6
_ABS = re.compile(r"^\s*abs\(\s*([A-Za-z_][A-Za-z0-9_]*)\s*\)\s*\*\s*([A-Za-z_][A-Za-z0-9_]*)\s*$")


@dataclass(frozen=True)
class Uncertainty:
    """A validated ``uncertainty`` table (module docstring).

    Attributes
    ----------
    effectiveness : dict of str to float
        Input -> ``lambda``.
    matched : dict of str to tuple of (str, str or None, float)
        Input -> terms ``(a, b, coefficient)``: ``b is None`` for the state ``a``, else ``|a| b``.
    noise : dict of str to float
        Model state or output -> amplitude (its unit).
    seed : int
    """

    effectiveness: dict[str, float] = field(default_factory=dict)
    matched: dict[str, tuple[tuple[str, str | None, float], ...]] = field(default_factory=dict)
    noise: dict[str, float] = field(default_factory=dict)
    seed: int = 0

    @property
    def changes_plant(self) -> bool:
        """True when the aircraft differs from the model (effectiveness or matched terms)."""
        return bool(self.matched) or any(v != 1.0 for v in self.effectiveness.values())


def parse_uncertainty(value: Any, where: str, model: Any, driven: Sequence[str]) -> Uncertainty:
    """Validate a scenario's ``uncertainty`` table.

    Raises
    ------
    ConfigError
        One line: unknown keys, an input no loop drives, ``lambda`` outside ``(0, 2]``, an unknown
        term or state, a negative noise amplitude, a coefficient or amplitude above
        :data:`MAX_UNCERTAINTY`.
    """
    t = as_table(value, where)
    check_keys(t, ["effectiveness", "matched", "noise", "seed"], where)
    eff = {}
    for u, v in as_table(t.get("effectiveness", {}), f"{where}.effectiveness").items():
        if u not in driven:
            raise ConfigError(f"{where}.effectiveness.{u}: expected an input driven by a loop {list(driven)}")
        lam = as_float(v, f"{where}.effectiveness.{u}", positive=True)
        if lam > 2.0:
            raise ConfigError(f"{where}.effectiveness.{u}: got {lam!r}, expected a number in (0, 2] (fraction of nominal)")
        eff[u] = lam
    matched = {}
    for u, terms in as_table(t.get("matched", {}), f"{where}.matched").items():
        w = f"{where}.matched.{u}"
        if u not in driven:
            raise ConfigError(f"{w}: expected an input driven by a loop {list(driven)}")
        out = []
        for term, c in as_table(terms, w).items():
            coef = as_float(c, f"{w}.{term}")
            if abs(coef) > MAX_UNCERTAINTY:
                raise ConfigError(f"{w}.{term}: got {coef:g}, expected a coefficient of magnitude at most {MAX_UNCERTAINTY:g} "
                                  "(input unit per term unit; larger saturates the surface at any excursion of the term)")
            m = _ABS.match(term)
            a, b = (m.group(1), m.group(2)) if m else (term, None)
            for s in (a, b):
                if s is not None and s not in model.states:
                    raise ConfigError(f"{w}: term {term!r} names '{s}', expected model states {list(model.states)} "
                                      "in a term 'STATE' or 'abs(STATE)*STATE'")
            out.append((a, b, coef))
        matched[u] = tuple(out)
    noise = {}
    for name, v in as_table(t.get("noise", {}), f"{where}.noise").items():
        if name not in model.states and name not in model.outputs:
            raise ConfigError(f"{where}.noise.{name}: expected a model state {list(model.states)} or output {list(model.outputs)}")
        noise[name] = within(as_float(v, f"{where}.noise.{name}", nonnegative=True), f"{where}.noise.{name}", 0.0,
                             MAX_UNCERTAINTY, getattr(model, "units", {}).get(name, ""), "no sensor is that noisy")
    seed = as_int(t.get("seed", 0), f"{where}.seed", minimum=0)
    if seed > 2**63 - 1:  # stored as an int64 attribute of the scenario group
        raise ConfigError(f"{where}.seed: got {seed}, expected an integer from 0 to 2**63 - 1")
    return Uncertainty(eff, matched, noise, seed)


_MAPS: dict[tuple[Any, ...], tuple[Any, Any]] = {}


def input_map(model: Any, driven_index: Sequence[int], unc: Uncertainty) -> Any:
    """CasADi ``(x, u, uo) -> u'``: the inputs the aircraft sees under ``unc``.

    ``uo`` holds the trim in the driven inputs' slots (the simulator's held-input vector), so
    ``u'_j = uo_j + lambda_j (u_j - uo_j + f_j(x))`` for driven inputs, ``u'_k = u_k`` otherwise.
    Cached per model and uncertainty (the compiled plant is cached per function).
    """
    key = (id(model), tuple(int(k) for k in driven_index), repr(unc))
    hit = _MAPS.get(key)
    if hit is None:
        hit = (model, _input_map(model, driven_index, unc))
        _MAPS[key] = hit
    return hit[1]


def _input_map(model: Any, driven_index: Sequence[int], unc: Uncertainty) -> Any:
    import casadi as ca

    nx, nu = model.nx, model.nu
    x, u, uo = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("uo", nu)
    out = [u[k] for k in range(nu)]
    for k in driven_index:
        name = model.inputs[int(k)]
        lam = unc.effectiveness.get(name, 1.0)
        f = 0
        for a, b, c in unc.matched.get(name, ()):
            xa = x[model.states.index(a)]
            f = f + c * (xa if b is None else ca.fabs(xa) * x[model.states.index(b)])
        out[int(k)] = uo[k] + lam * (u[k] - uo[k] + f)
    return ca.Function("uncertain_inputs", [x, u, uo], [ca.vertcat(*out)])


def noise_samples(unc: Uncertainty, model: Any, n_points: int, n_samples: int) -> tuple[np.ndarray, np.ndarray] | None:
    """``(K, N, nx)`` and ``(K, N, ny)`` sensor noise, uniform in ``[-a, a]``; ``None`` without noise."""
    if not any(unc.noise.values()):
        return None
    rng = np.random.default_rng(unc.seed)
    ax = np.zeros(model.nx)
    ay = np.zeros(len(model.outputs))
    for name, a in unc.noise.items():
        if name in model.states:
            ax[model.states.index(name)] = a
        if name in model.outputs:
            ay[list(model.outputs).index(name)] = a
    nx = rng.uniform(-1.0, 1.0, (n_samples, n_points, model.nx)) * ax
    ny = rng.uniform(-1.0, 1.0, (n_samples, n_points, len(model.outputs))) * ay
    return nx, ny


def per_controller(scenario: Any) -> list[Any]:
    """One scenario per controller: the baseline keeps the name, the adaptive one is ``<name>_adaptive``.

    Two groups in ``/simulation`` (rather than a ``controller`` dimension) keep every existing
    reader of a scenario group unchanged; the adaptive group's ``controller`` attribute says
    which it is, ``baseline_scenario`` names its twin.
    """
    import dataclasses

    out = []
    for c in getattr(scenario, "controllers", ("baseline",)):
        if c == "baseline":
            out.append(dataclasses.replace(scenario, controllers=("baseline",)))
        else:
            out.append(dataclasses.replace(scenario, name=f"{scenario.name}_adaptive", controllers=(c,)))
    return out


def flight_options(scenario: Any, schedule: Any, model: Any, law: Any, loops: Any, points: Any,
                   idx: np.ndarray) -> tuple[Any, Any, Any]:
    """``(augmentation, input_map, noise(n))`` of a scenario for one group of points.

    Raises
    ------
    ConfigError
        ``controllers`` has ``"adaptive"`` but no flown loop has adaptive design data.
    """
    aug = None
    if "adaptive" in getattr(scenario, "controllers", ()) and "baseline" not in scenario.controllers:
        from schedgen.schedule.adaptive_law import AdaptiveAugmentation

        names = [L.name for L in law.loops if L.name in schedule.adaptive_loops]
        if not names:
            raise ConfigError(f"simulate '{scenario.name}': controllers has \"adaptive\" but no flown loop has an adaptive "
                              "design; add [design.adaptive] to a loop and run 'schedgen design'")
        aug = AdaptiveAugmentation(schedule, names, method=scenario.method)
    unc = getattr(scenario, "uncertainty", None)
    if unc is None:
        return aug, None, None
    imap = input_map(model, law.driven_index, unc) if unc.changes_plant else None

    def noise(n: int) -> Any:
        return noise_samples(unc, model, n, scenario.n_samples + 1)

    return aug, imap, (noise if any(unc.noise.values()) else None)
