"""The regressor vocabulary Phi(x) of the matched uncertainty f(x) = Theta^T Phi(x) (30.46, 30.87):
the servo state, a bias, the prefilter feed-forward and terms |x_i| x_j of plant states.
A fixed, validated vocabulary: nothing is ever evaluated.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from schedgen._validate import as_str, check_keys, require
from schedgen.errors import ConfigError, DesignError

__all__ = ['MODES', 'MODIFICATIONS', 'BLOCKS', 'RESIDUAL_TOL', 'HURWITZ_TOL', 'RegressorTerm', 'LoopInfo', 'Regressor', 'parse_regressor_term', 'make_regressor', 'phi']

MODES: tuple[str, ...] = ("mrac", "observer")
#: Robustness modifications of Table 30.2 besides the dead-zone and projection (always available).
MODIFICATIONS: tuple[str, ...] = ("none", "sigma", "e")
#: Regressor blocks, each with its own adaptation rate.
BLOCKS: tuple[str, ...] = ("state", "bias", "nonlinear", "feedforward")
#: A point whose relative residual of (30.63) or (30.97) exceeds this is marked not designed.
RESIDUAL_TOL: float = 1e-10
#: ``A_cl`` counts as Hurwitz when ``max Re eig < -HURWITZ_TOL * max(1, ||A_cl||_F)``.
HURWITZ_TOL: float = 1e-8

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_ABS_RE = re.compile(rf"^\s*abs\(\s*({_NAME})\s*\)\s*\*\s*({_NAME})\s*$")


# --------------------------------------------------------------------------------------------
# Regressor vocabulary
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RegressorTerm:
    """One term of the regressor ``Phi(x)`` (30.50), (30.89).

    Parameters
    ----------
    kind : str
        ``"state"`` (the whole servo state ``x = (e_yI, x_p)``, ``n`` entries), ``"bias"`` (the
        constant 1), ``"feedforward"`` (the baseline's feed-forward ``u_ff``, ``m`` entries:
        needed for exact matching under ``Lambda != I`` when the baseline has a command
        prefilter, see the module docstring) or ``"abs"`` (``|x_a| x_b`` of plant states).
    a, b : str, optional
        Plant state names of an ``"abs"`` term.
    """

    kind: str
    a: str | None = None
    b: str | None = None

    @property
    def block(self) -> str:
        """The rate block (one of :data:`BLOCKS`) the term belongs to."""
        return "nonlinear" if self.kind == "abs" else self.kind

    @property
    def label(self) -> str:
        """Canonical text of the term (``"abs(beta)*p"``, ``"state"``)."""
        return f"abs({self.a})*{self.b}" if self.kind == "abs" else self.kind


class LoopInfo(Protocol):
    """What :func:`parse_adaptive` needs to know about the loop (a ``DesignLoop`` qualifies)."""

    states: Sequence[str]
    inputs: Sequence[str]
    outputs: Sequence[str]


@dataclass(frozen=True)
class Regressor:
    """The regressor layout of a loop: terms and the names of the servo state and inputs.

    Parameters
    ----------
    terms : tuple of RegressorTerm
        In order; ``Phi`` stacks their entries in this order.
    outputs, states, inputs : tuple of str
        Regulated outputs ``y_p`` (the servo state starts with ``e_<y>``), plant states ``x_p``,
        inputs ``u``.
    """

    terms: tuple[RegressorTerm, ...]
    outputs: tuple[str, ...]
    states: tuple[str, ...]
    inputs: tuple[str, ...]

    @property
    def servo_states(self) -> tuple[str, ...]:
        """Labels of ``x = (e_yI, x_p)``."""
        return tuple(f"e_{y}" for y in self.outputs) + tuple(self.states)

    @property
    def names(self) -> tuple[str, ...]:
        """Label of every entry of ``Phi`` (``N_phi`` of them)."""
        out: list[str] = []
        for t in self.terms:
            if t.kind == "state":
                out += list(self.servo_states)
            elif t.kind == "bias":
                out.append("1")
            elif t.kind == "feedforward":
                out += [f"u_ff_{u}" for u in self.inputs]
            else:
                out.append(t.label)
        return tuple(out)

    @property
    def blocks(self) -> tuple[str, ...]:
        """Rate block of every entry of ``Phi``."""
        out: list[str] = []
        for t in self.terms:
            size = {"state": len(self.servo_states), "feedforward": len(self.inputs)}.get(t.kind, 1)
            out += [t.block] * size
        return tuple(out)

    @property
    def size(self) -> int:
        """``N_phi``, the number of regressor entries."""
        return len(self.blocks)

    def has(self, kind: str) -> bool:
        """Whether a term of ``kind`` is present."""
        return any(t.kind == kind for t in self.terms)

    def gamma_vector(self, gamma: Mapping[str, float]) -> np.ndarray:
        """The diagonal of ``Gamma``, ``(N_phi,)``, from per-block rates ``gamma[block]``."""
        return np.array([float(gamma[b]) for b in self.blocks])

    def slices(self) -> dict[str, list[int]]:
        """Indices of the ``Phi`` entries of each kind (``"state"``, ``"bias"``, ...)."""
        out: dict[str, list[int]] = {}
        k = 0
        for t in self.terms:
            size = {"state": len(self.servo_states), "feedforward": len(self.inputs)}.get(t.kind, 1)
            out.setdefault(t.label if t.kind == "abs" else t.kind, []).extend(range(k, k + size))
            k += size
        return out


def parse_regressor_term(value: Any, where: str, states: Sequence[str]) -> RegressorTerm:
    """Parse one regressor term: a keyword, ``"abs(a)*b"`` or ``{abs = "a", times = "b"}``.

    Parameters
    ----------
    value : str or dict
        ``"state"``, ``"bias"``, ``"feedforward"``, ``"abs(beta)*p"`` (whitespace allowed), or the
        table ``{abs = "beta", times = "p"}``. Nothing is evaluated: the text must match this
        fixed vocabulary.
    where : str
        Field path for error messages.
    states : sequence of str
        The loop's plant state names (the only names an ``abs`` term may use).

    Raises
    ------
    ConfigError
        Anything outside the vocabulary, or a state name that is not a loop state.
    """
    expected = (
        f"expected 'state', 'bias', 'feedforward', 'abs(a)*b' or {{abs = 'a', times = 'b'}} with a, b "
        f"loop states {list(states)}"
    )
    if isinstance(value, Mapping):
        check_keys(value, ["abs", "times"], where)
        a = as_str(require(value, "abs", where), f"{where}.abs")
        b = as_str(require(value, "times", where), f"{where}.times")
    elif isinstance(value, str):
        if value.strip() in ("state", "bias", "feedforward"):
            return RegressorTerm(value.strip())
        match = _ABS_RE.match(value)
        if not match:
            raise ConfigError(f"{where}: got {value!r}, {expected}")
        a, b = match.groups()
    else:
        raise ConfigError(f"{where}: got {value!r}, {expected}")
    for name in (a, b):
        if name not in states:
            raise ConfigError(f"{where}: got {value!r}: {name!r} is not a loop state; {expected}")
    return RegressorTerm("abs", a, b)


def make_regressor(
    terms: Sequence[str | Mapping[str, str] | RegressorTerm], outputs: Sequence[str], states: Sequence[str],
    inputs: Sequence[str], where: str = "regressor",
) -> Regressor:
    """Build a :class:`Regressor` from terms (strings, tables or :class:`RegressorTerm`).

    Raises
    ------
    ConfigError
        Unknown or duplicate terms, or an empty list.
    """
    if not isinstance(terms, (list, tuple)) or not terms:
        raise ConfigError(f"{where}: got {terms!r}, expected a non-empty list of regressor terms")
    parsed = [
        t if isinstance(t, RegressorTerm) else parse_regressor_term(t, f"{where}[{i}]", states)
        for i, t in enumerate(terms)
    ]
    labels = [t.label for t in parsed]
    for i, lab in enumerate(labels):
        if lab in labels[:i]:
            raise ConfigError(f"{where}[{i}]: got {lab!r} twice, expected distinct regressor terms")
    return Regressor(tuple(parsed), tuple(outputs), tuple(states), tuple(inputs))


def phi(reg: Regressor, x: np.ndarray, u_ff: np.ndarray | None = None) -> np.ndarray:
    """Evaluate the regressor ``Phi(x)`` (30.50), (30.89), batched.

    Parameters
    ----------
    reg : Regressor
        The layout.
    x : numpy.ndarray
        ``(..., n)`` servo state ``(e_yI, x_p)`` (plant states as deviations from trim).
    u_ff : numpy.ndarray, optional
        ``(..., m)`` baseline feed-forward (``-K_Pxref x_ref``); required when the regressor has
        a ``feedforward`` term.

    Returns
    -------
    numpy.ndarray
        ``(..., N_phi)``, entries labelled by ``reg.names``.
    """
    x = np.asarray(x, dtype=float)
    p = len(reg.outputs)
    n = p + len(reg.states)
    if x.shape[-1] != n:
        raise DesignError(f"phi: x has shape {x.shape}, expected (..., {n}) = (e_yI, x_p) of {reg.servo_states}")
    parts = []
    for t in reg.terms:
        if t.kind == "state":
            parts.append(x)
        elif t.kind == "bias":
            parts.append(np.ones(x.shape[:-1] + (1,)))
        elif t.kind == "feedforward":
            if u_ff is None:
                raise DesignError("phi: the regressor has a 'feedforward' term, expected u_ff")
            parts.append(np.broadcast_to(np.asarray(u_ff, dtype=float), x.shape[:-1] + (len(reg.inputs),)))
        else:
            ia, ib = p + reg.states.index(t.a), p + reg.states.index(t.b)
            parts.append((np.abs(x[..., ia]) * x[..., ib])[..., None])
    return np.concatenate(parts, axis=-1)
