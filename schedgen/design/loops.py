"""The ``[[design]]`` tables of a configuration: validated, frozen loop specifications.

A :class:`DesignLoop` names the loop plant's states, inputs and regulated outputs (30.11), the
reference model (30.12; :class:`ReferenceModelSpec`) and the LQR weights ``Q_I``, ``Q_x``,
``Q_ref``, ``R`` of the CARE (30.25). :func:`parse_design` is the one validation pass over them.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from schedgen._validate import (
    as_float_list,
    as_matrix_or_diagonal,
    as_str,
    as_str_list,
    as_table,
    check_keys,
    name_key,
    require,
    show,
    within,
)
from schedgen.design.tune_spec import TuneSpec, parse_tune
from schedgen.errors import ConfigError

__all__ = ["REFERENCE_TYPES", "ReferenceModelSpec", "DesignLoop", "parse_design"]

#: Reference-model types accepted in ``[design].reference_model.type``.
REFERENCE_TYPES: tuple[str, ...] = ("first_order", "second_order", "none", "lqr_servo")

#: Optional sub-tables of a loop besides its weights ("adaptive": chapter 30.5, design/adaptive/).
_EXTRA_KEYS: tuple[str, ...] = ("adaptive",)

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]{0,63}$")  # <= 64: C identifiers, file names of plots


@dataclass(frozen=True)
class ReferenceModelSpec:
    """The reference model of a design loop, as configured (30.12).

    Parameters
    ----------
    type : str
        One of :data:`REFERENCE_TYPES`:

        ``"first_order"``
            ``A_ref = -diag(1/tau)``, ``B_ref = diag(1/tau)``, ``C_ref = I``, ``D_ref = 0`` (30.30).
        ``"second_order"``
            Per output ``y_ref'' + 2 zeta w y_ref' + w^2 y_ref = w^2 r``, states
            ``(y_ref, y_ref')`` per output, unity DC gain.
        ``"none"``
            Servomechanism (Fig. 30.3): no reference states, ``y_ref = r`` (``D_ref = I``).
        ``"lqr_servo"``
            The ideal closed loop of the servomechanism LQR PI design (30.84)–(30.86); it
            depends on the grid point.
    time_constants : tuple of float, optional
        ``tau`` per output, s (``first_order`` only).
    natural_frequency : tuple of float, optional
        ``w`` per output, rad/s (``second_order`` only).
    damping : tuple of float, optional
        ``zeta`` per output, dimensionless (``second_order`` only).
    """

    type: str
    time_constants: tuple[float, ...] | None = None
    natural_frequency: tuple[float, ...] | None = None
    damping: tuple[float, ...] | None = None

    def n_states(self, n_outputs: int, n_plant_states: int) -> int:
        """Number of reference-model states for ``n_outputs`` outputs and ``n_plant_states``."""
        return {
            "first_order": n_outputs,
            "second_order": 2 * n_outputs,
            "none": 0,
            "lqr_servo": n_outputs + n_plant_states,
        }[self.type]

    def state_names(self, outputs: Sequence[str], plant_states: Sequence[str]) -> tuple[str, ...]:
        """Labels of the reference-model states (``"p_stab_ref"``, ``"e_beta_ref"``, ...)."""
        if self.type == "first_order":
            return tuple(f"{y}_ref" for y in outputs)
        if self.type == "second_order":
            return tuple(n for y in outputs for n in (f"{y}_ref", f"{y}_ref_dot"))
        if self.type == "lqr_servo":
            # the ideal closed loop's state (e_yI, x_p); "_ref" keeps them apart from plant labels
            return tuple(f"e_{y}_ref" for y in outputs) + tuple(f"{x}_ref" for x in plant_states)
        return ()


@dataclass(frozen=True, eq=False)
class DesignLoop:
    """One validated ``[[design]]`` table.

    Parameters
    ----------
    name : str
        Loop name, unique in the configuration.
    states : tuple of str
        Model state names fed back (the loop plant's ``x_p``, incremental about trim).
    inputs : tuple of str
        Model input names the loop drives (``u``).
    outputs : tuple of str
        Regulated outputs ``y_p``: model output or model state names.
    output_kinds : tuple of str
        ``"output"`` or ``"state"`` per regulated output: where the name was found (model
        outputs are looked up first).
    reference : ReferenceModelSpec
        The reference model.
    Q_I : numpy.ndarray
        ``(p, p)`` weight on the integrated tracking errors, positive definite.
    Q_x : numpy.ndarray
        ``(n_p, n_p)`` weight on the plant states, positive semidefinite.
    Q_ref : numpy.ndarray
        ``(n_ref, n_ref)`` weight on the reference-model states, positive semidefinite. It
        changes the Riccati solution but not the gains (see the module docstring).
    R : numpy.ndarray
        ``(m, m)`` input weight, positive definite.
    tune : TuneSpec or None
        The ``[design.tune]`` goals and weight ranges (:mod:`schedgen.design.tune`); ``None``: the
        weights are used as given.
    adaptive : AdaptiveSpec or None
        The validated ``[design.adaptive]`` table (chapter 30.5), or ``None`` without one.

    Notes
    -----
    The weight arrays are read-only; equality is identity (arrays do not compare as booleans).
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    output_kinds: tuple[str, ...]
    reference: ReferenceModelSpec
    Q_I: np.ndarray
    Q_x: np.ndarray
    Q_ref: np.ndarray
    R: np.ndarray
    tune: TuneSpec | None = None
    adaptive: Any = None  # AdaptiveSpec of the [design.adaptive] table, or None

    @property
    def n_ref(self) -> int:
        """Number of reference-model states."""
        return self.reference.n_states(len(self.outputs), len(self.states))

    @property
    def ref_states(self) -> tuple[str, ...]:
        """Labels of the reference-model states."""
        return self.reference.state_names(self.outputs, self.states)


@dataclass(frozen=True)
class _Names:
    states: Sequence[str]
    inputs: Sequence[str]
    outputs: Sequence[str]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _parse_reference(value: Any, where: str, p: int) -> ReferenceModelSpec:
    table = as_table(value, where)
    kind = as_str(require(table, "type", where), f"{where}.type", REFERENCE_TYPES)
    extra = {"first_order": ["time_constants"], "second_order": ["natural_frequency", "damping"]}.get(kind, [])
    check_keys(table, ["type", *extra], where)
    if kind == "first_order":
        tau = as_float_list(require(table, "time_constants", where), f"{where}.time_constants", length=p, positive=True)
        for i, t in enumerate(tau):
            within(t, f"{where}.time_constants[{i}]", 1e-4, 1e4, "s")
        return ReferenceModelSpec(kind, time_constants=tuple(tau))
    if kind == "second_order":
        w = as_float_list(require(table, "natural_frequency", where), f"{where}.natural_frequency", length=p, positive=True)
        z = as_float_list(require(table, "damping", where), f"{where}.damping", length=p, positive=True)
        for i, (wi, zi) in enumerate(zip(w, z)):
            within(wi, f"{where}.natural_frequency[{i}]", 1e-4, 1e4, "rad/s")
            within(zi, f"{where}.damping[{i}]", 1e-6, 1e3)
        return ReferenceModelSpec(kind, natural_frequency=tuple(w), damping=tuple(z))
    return ReferenceModelSpec(kind)


def _parse_outputs(value: Any, where: str, model: Any, states: list[str]) -> tuple[list[str], list[str]]:
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{where}: got {value!r}, expected a non-empty list of model output or state names")
    names = as_str_list(value, where)
    kinds = []
    for i, name in enumerate(names):
        if name in model.outputs:
            kinds.append("output")
        elif name in model.states:
            if name not in states:
                raise ConfigError(
                    f"{where}[{i}]: '{name}' is a model state but not one of this loop's states {states}; "
                    "add it to states (a regulated state must be fed back)"
                )
            kinds.append("state")
        else:
            raise ConfigError(
                f"{where}[{i}]: got '{name}', expected a model output {list(model.outputs)} "
                f"or a model state {list(model.states)}"
            )
    return names, kinds


def _parse_loop(table: Mapping[str, Any], where: str, model: Any) -> DesignLoop:
    check_keys(table, ["name", "states", "inputs", "outputs", "reference_model", "weights", "tune", *_EXTRA_KEYS], where)
    name = as_str(require(table, "name", where), f"{where}.name")
    if not _NAME_RE.match(name):
        raise ConfigError(
            f"{where}.name: got {show(name)}, expected a name of at most 64 letters, digits, '_' or '-' not "
            "starting with a digit (it names a group in the schedule file and C identifiers)"
        )
    states = as_str_list(require(table, "states", where), f"{where}.states", choices=list(model.states))
    inputs = as_str_list(require(table, "inputs", where), f"{where}.inputs", choices=list(model.inputs))
    outputs, kinds = _parse_outputs(require(table, "outputs", where), f"{where}.outputs", model, states)
    n_p, m, p = len(states), len(inputs), len(outputs)
    if p > m:
        raise ConfigError(
            f"{where}.outputs: got {p} outputs {outputs} for {m} inputs {inputs}, expected at most {m}: "
            "the rank condition (30.83) rank [[A_p, B_p], [C_p, D_p]] = n_p + p needs p <= m"
        )
    spec = _parse_reference(require(table, "reference_model", where), f"{where}.reference_model", p)
    n_ref = spec.n_states(p, n_p)

    w_where = f"{where}.weights"
    weights = as_table(require(table, "weights", where), w_where)
    check_keys(weights, ["integral", "state", "reference", "input"], w_where)
    try:
        q_i = as_matrix_or_diagonal(require(weights, "integral", w_where), f"{w_where}.integral", p, positive_definite=True)
    except ConfigError as exc:
        if "positive definite" not in str(exc):
            raise
        raise ConfigError(
            f"{exc}: an unweighted integrator is an unobservable mode at s = 0 and the Riccati equation has "
            "no stabilizing solution"
        ) from None
    q_x = as_matrix_or_diagonal(require(weights, "state", w_where), f"{w_where}.state", n_p)
    raw_ref = weights.get("reference", [0.0] * n_ref)
    q_ref = as_matrix_or_diagonal(raw_ref, f"{w_where}.reference", n_ref)
    r = as_matrix_or_diagonal(require(weights, "input", w_where), f"{w_where}.input", m, positive_definite=True)
    tune = parse_tune(table["tune"], f"{where}.tune", outputs, inputs, q_i, q_x) if "tune" in table else None
    if tune is not None and spec.type not in ("first_order", "second_order"):
        raise ConfigError(
            f"{where}.tune: reference_model type '{spec.type}' given, expected 'first_order' or 'second_order': the goals "
            "are measured against a reference model that the weights do not change"
        )
    adaptive = None
    if "adaptive" in table:
        from schedgen.design.adaptive.spec import parse_adaptive

        adaptive = parse_adaptive(table["adaptive"], f"{where}.adaptive", _Names(states, inputs, outputs))
    return DesignLoop(
        name=name,
        states=tuple(states),
        inputs=tuple(inputs),
        outputs=tuple(outputs),
        output_kinds=tuple(kinds),
        reference=spec,
        Q_I=_readonly(q_i),
        Q_x=_readonly(q_x),
        Q_ref=_readonly(q_ref),
        R=_readonly(r),
        tune=tune,
        adaptive=adaptive,
    )


def parse_design(raw: list, model: Any) -> list[DesignLoop]:
    """Validate the ``[[design]]`` tables of a configuration.

    Parameters
    ----------
    raw : list of dict
        The parsed ``[[design]]`` array of tables (``[]`` when the section is absent).
    model : schedgen.models.Model
        The aircraft model; only its ``states``, ``inputs`` and ``outputs`` name lists are used.

    Returns
    -------
    list of DesignLoop
        One per table, in order.

    Raises
    ------
    ConfigError
        One line naming the field (``design[1].weights.input``), the bad value and what is
        expected: unknown keys, wrong types, unknown names (listing the available ones), duplicate
        loop names, wrong lengths, non-positive time constants, a weight that is not positive
        (semi)definite, more outputs than inputs.
    """
    if not isinstance(raw, list):
        raise ConfigError(f"design: got {type(raw).__name__}, expected an array of tables ([[design]])")
    loops: list[DesignLoop] = []
    seen: dict[str, int] = {}
    for i, table in enumerate(raw):
        where = f"design[{i}]"
        loop = _parse_loop(as_table(table, where), where, model)
        # 'pitch' and 'Pitch' (or 'pitch-a' and 'pitch_a') are one C identifier in export-c and
        # one file name on case-insensitive file systems: unique up to case and '-'/'_'
        key = name_key(loop.name)
        if key in seen:
            j = seen[key]
            other = loops[j].name
            same = f"already used by design[{j}]" if other == loop.name else \
                f"which differs from design[{j}].name '{other}' only in case or '-'/'_'"
            raise ConfigError(f"{where}.name: got '{loop.name}', {same}; expected a unique loop name (names become "
                              "C identifiers and HDF5 groups, so they must differ in more than case or '-'/'_')")
        seen[key] = i
        loops.append(loop)
    return loops
