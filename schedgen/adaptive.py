"""Adaptive augmentation of the LQR PI baseline: design data and adaptive laws (chapter 30.5).

What is computed, in the chapter's equation numbers
---------------------------------------------------
Servo system (30.81) of a loop on ``x = (e_yI, x_p)`` (``n = p + n_p`` states, ``m`` inputs):

    dx/dt = A x + B Lambda (u + f(x)) + B_c y_cmd,
    A = [[0, C_p], [0, A_p]],  B = [D_p; B_p],  B_c = [-I; 0],

with ``B = [D_p; B_p]`` (not the chapter's ``[0; B_p]``: a regulated output such as ``nz`` has
``D_p != 0``), ``Lambda`` diagonal > 0 unknown (lost control effectiveness) and
``f(x) = Theta_d^T Phi_d(x)`` a matched uncertainty. The baseline ``u_bl = -K_servo x`` is the
stored servomechanism gain, and its ideal closed loop ``A_cl = A - B K_servo``, ``B_cl = B_c``
(30.84)-(30.86) is the adaptive reference model.

Per grid point (batched over a leading axis ``N``, :func:`adaptive_design`):

* ``P`` of the Lyapunov equation ``A_cl^T P + P A_cl = -Q`` (30.63) -- the MRAC law's weight;
* ``P_nu`` of the ARE ``P_nu A_cl^T + A_cl P_nu - P_nu R_nu^-1 P_nu + Q_nu = 0`` (30.97) with
  ``Q_nu = Q_0 + (nu+1)/nu I``, ``R_nu = nu/(nu+1) I`` (30.98), and the observer gain
  ``L_nu = P_nu R_nu^-1 = (1 + 1/nu) P_nu`` (30.96), (30.99) -- the observer-based law's data;
* the products the laws need, ``P B`` and ``P_nu^-1 B``; the residual of every equation; ``min
  eig P``, ``max Re eig A_cl``, ``max Re eig (A_cl - L_nu)`` (30.100);
* the projection bounds ``theta_max`` per input channel (Table 30.3) and the dead-zone radius
  ``e_0`` (30.72).

The adaptive law (Tables 30.1-30.4), batched over points (:func:`theta_dot`,
:func:`theta_step`)::

    u       = u_bl - Theta^T Phi(x)                                  (augmentation form)
    dTheta  = mu(||e||) Proj_Gamma(Theta, Phi e^T W B - sigma Theta - sigma_e ||e^T W B|| Theta)
    W       = P (mode "mrac", Table 30.1)  or  P_nu^-1 (mode "observer", Table 30.4)
    e       = x - x_m,  dx_m/dt = A_cl x_m + B_cl y_cmd + L (x - x_m) + B u_ff,
    L       = 0 ("mrac")  or  L_nu ("observer", 30.91).

Sign convention (derived, and tested in ``tests/test_adaptive.py``)
-------------------------------------------------------------------
Writing ``A = A_cl + B K_servo`` and ``u = -K_servo x + u_ff - Theta^T Phi`` in (30.81)::

    dx/dt = A_cl x + B u_ff + B_c y_cmd + B Lambda (Theta*^T Phi - Theta^T Phi),
    Theta*^T Phi = (Lambda^-1 - I) K_servo x - (Lambda^-1 - I) u_ff + Theta_d^T Phi_d.

So the ideal parameters are ``K_servo^T (Lambda^-1 - I)`` on the state block,
``-(Lambda^-1 - I)`` on the feed-forward block and ``Theta_d`` elsewhere
(:func:`ideal_parameters`); ``Theta = 0`` is the baseline exactly. With ``Delta = Theta -
Theta*`` the error obeys ``de/dt = A_m e - B Lambda Delta^T Phi`` (``A_m = A_cl - L``), which is
(30.93)-(30.95); the Lyapunov function ``V = e^T W e + tr(Lambda Delta^T Gamma^-1 Delta)``
(30.62), (30.104) has::

    dV/dt = -e^T Q_W e - 2 e^T W B Lambda Delta^T Phi + 2 tr(Lambda Delta^T Gamma^-1 dTheta),

``Q_W = -(A_m^T W + W A_m)`` (``= Q`` by 30.63, ``= R_nu^-1 + P_nu^-1 Q_nu P_nu^-1`` by 30.103).
Since ``tr(Lambda Delta^T Phi e^T W B) = e^T W B Lambda Delta^T Phi``, the choice
``dTheta = +Gamma Phi e^T W B`` cancels the cross term and ``dV/dt = -e^T Q_W e <= 0`` (30.69),
(30.108). This is the sign of Table 30.1's ``Theta`` law and of (30.107), because both write the
uncertainty as ``-Theta^T Phi`` in ``u``. The chapter's gains ``K_x``, ``K_r`` of (30.56)-(30.57)
enter ``u`` with a *plus* sign (``u = +K_x^T x``), hence their *minus* laws (30.68); (30.87)-(30.92)
instead write ``A_ref = A - B Lambda K_x^T`` and absorb ``K_x`` into ``Theta`` with a minus sign in
``u`` -- the form used here, with ``Theta(0) = 0`` instead of ``Theta(0) = K_lqr``. (30.93)'s
``Theta - Theta^T`` is a typo for ``Theta - Theta*``.

Discrete time (the controller at rate ``1/dt``)
------------------------------------------------
:func:`theta_step` is forward Euler of the continuous law at the sample (what a flight computer
does with ``e[k]``, ``Phi[k]``: the law is a pure integrator), followed by a radial clip onto
``||theta|| <= theta_max`` that removes the ``O(dt^2)`` outward drift of an Euler step along the
projection boundary. The reference model is *not* Euler-stepped: :func:`discrete_reference` /
:func:`reference_step` give its exact sampled-data form (surfaces held over the sample), stable
for any ``nu`` and equal to the sampled baseline loop, so ``Theta(0) = 0`` with the nominal
aircraft reproduces the baseline at every sample.

Solvers
-------
Both matrix equations are solved batched over points with numpy: the Lyapunov equation (30.63) by
its Kronecker (vectorized) form, one ``n^2 x n^2`` solve per point (``n <= ~10`` here); the ARE
(30.97) from the stable eigenvectors of its Hamiltonian ``[[A_cl^T, -R_nu^-1], [-Q_nu, -A_cl]]``
(the dual CARE with ``a = A_cl^T``, ``b = I``) followed by two Newton-Kleinman steps (Kronecker
Lyapunov solves) that take the residual to round-off. Any point whose relative residual is still
above :data:`RESIDUAL_TOL` is re-solved with :func:`scipy.linalg.solve_continuous_are` (Schur
method on the dual form) before it is judged.

Units
-----
Everything is in the loop's model units (angles rad, rates rad/s, surfaces deg, time s). ``Q``,
``Q_0`` (default identity) make ``V`` a pure number in those units; the rate ``Gamma_k`` of
regressor block ``k`` then has units ``([u] / [Phi_k])**2`` per unit of ``V``: e.g. deg^2/rad^2
for an angle entry of the state block, deg^2 for the bias. "The same Gamma" in both modes is not
the same effective rate: ``P`` and ``P_nu^-1`` weight ``e`` very differently (``P_nu -> I`` as
``nu -> 0``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Protocol

import numpy as np
import scipy.linalg

from schedgen._validate import (
    as_float,
    as_float_list,
    as_matrix_or_diagonal,
    as_str,
    as_table,
    check_keys,
    require,
)
from schedgen.errors import ConfigError, DesignError

__all__ = [
    "MODES",
    "MODIFICATIONS",
    "BLOCKS",
    "RESIDUAL_TOL",
    "HURWITZ_TOL",
    "RegressorTerm",
    "Regressor",
    "AdaptiveSpec",
    "AdaptiveDesign",
    "LoopInfo",
    "parse_adaptive",
    "parse_regressor_term",
    "make_regressor",
    "servo_system",
    "adaptive_design",
    "theta_max_bound",
    "dead_zone_radius",
    "lyapunov_margin",
    "ideal_parameters",
    "phi",
    "augmentation",
    "projection",
    "dead_zone",
    "theta_dot",
    "theta_step",
    "reference_derivative",
    "reference_zoh",
    "DiscreteReference",
    "discrete_reference",
    "reference_step",
    "law_coefficients",
]

#: Adaptive modes: Table 30.1 (``mrac``) and Table 30.4 (``observer``).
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


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class AdaptiveSpec:
    """A validated ``[design.adaptive]`` table of one loop.

    Parameters
    ----------
    mode : str
        ``"mrac"`` (Table 30.1, ``W = P``) or ``"observer"`` (Table 30.4, ``W = P_nu^-1``).
    nu : float
        ``nu > 0`` of (30.98); used by ``observer`` (``P_nu``, ``L_nu`` are computed either way).
    lyapunov_q : numpy.ndarray
        ``(n, n)`` ``Q > 0`` of (30.63), ``n = p + n_p``.
    q0 : numpy.ndarray
        ``(n, n)`` ``Q_0 >= 0`` of (30.98).
    regressor : Regressor
        Terms of ``Phi``.
    gamma : dict
        Rate per block present (keys from :data:`BLOCKS`), > 0; units in the module docstring.
    lambda_min : float
        Worst-case control effectiveness, in ``(0, 1]``.
    uncertainty_bound : tuple of float
        Per input, a bound >= 0 on the column norm ``||Theta_d[:, j]||`` of the matched
        uncertainty (input units per regressor unit).
    projection_epsilon : float
        ``epsilon > 0`` of Table 30.3 (the boundary layer between ``Omega_0`` and ``Omega_1``).
    noise_bound : float
        Bound >= 0 on the process noise ``||xi||`` (units of ``dx/dt``) that sets the dead-zone
        radius (:func:`dead_zone_radius`); 0 disables the dead-zone unless ``deadzone_e0`` is set.
    deadzone_delta : float
        ``delta`` in ``(0, 1)`` of (30.72).
    deadzone_e0 : float or None
        An explicit ``e_0`` (e.g. from a sensor-noise bound), overriding ``noise_bound``.
    modification : str
        ``"none"``, ``"sigma"`` or ``"e"`` (Table 30.2).
    sigma : float
        Coefficient of the modification, > 0 unless ``modification == "none"``.
    """

    mode: str
    nu: float
    lyapunov_q: np.ndarray
    q0: np.ndarray
    regressor: Regressor
    gamma: Mapping[str, float]
    lambda_min: float
    uncertainty_bound: tuple[float, ...]
    projection_epsilon: float = 0.1
    noise_bound: float = 0.0
    deadzone_delta: float = 0.5
    deadzone_e0: float | None = None
    modification: str = "none"
    sigma: float = 0.0
    gamma_vector: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "gamma", MappingProxyType(dict(self.gamma)))
        object.__setattr__(self, "gamma_vector", _readonly(self.regressor.gamma_vector(self.gamma)))


_KEYS = (
    "mode", "nu", "lyapunov_q", "q0", "regressor", "gamma", "lambda_min", "uncertainty_bound",
    "projection_epsilon", "noise_bound", "deadzone_delta", "deadzone_e0", "modification", "sigma",
)


def _readonly(a: Any) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def parse_adaptive(table: Any, where: str, loop_info: LoopInfo) -> AdaptiveSpec:
    """Validate the ``[design.adaptive]`` table of a loop.

    Parameters
    ----------
    table : dict
        The parsed table. Keys (defaults in brackets): ``mode`` ["mrac"] | "observer"; ``nu``
        [0.1], > 0; ``lyapunov_q`` [identity], diagonal list or ``n x n`` matrix, > 0; ``q0``
        [identity], >= 0; ``regressor`` [["state", "bias"]]; ``gamma`` (required), a number for
        every block or a table ``{state = .., bias = .., nonlinear = .., feedforward = ..}``
        naming every block present, > 0; ``lambda_min`` (required), in (0, 1];
        ``uncertainty_bound`` [0], a number or one per input, >= 0; ``projection_epsilon``
        [0.1], > 0; ``noise_bound`` [0], >= 0; ``deadzone_delta`` [0.5], in (0, 1);
        ``deadzone_e0``, > 0; ``modification`` ["none"] | "sigma" | "e"; ``sigma`` [0], > 0 when
        a modification is chosen.
    where : str
        Field path of the table, e.g. ``"design[1].adaptive"``.
    loop_info : LoopInfo
        The loop's ``states``, ``inputs`` and ``outputs`` (a ``DesignLoop`` will do).

    Returns
    -------
    AdaptiveSpec

    Raises
    ------
    ConfigError
        One line naming the field, the bad value and what was expected.
    """
    table = as_table(table, where)
    check_keys(table, _KEYS, where)
    states, inputs, outputs = (tuple(getattr(loop_info, k)) for k in ("states", "inputs", "outputs"))
    n, m = len(outputs) + len(states), len(inputs)
    mode = as_str(table.get("mode", "mrac"), f"{where}.mode", MODES)
    nu = as_float(table.get("nu", 0.1), f"{where}.nu", positive=True)
    q = as_matrix_or_diagonal(table.get("lyapunov_q", [1.0] * n), f"{where}.lyapunov_q", n, positive_definite=True)
    q0 = as_matrix_or_diagonal(table.get("q0", [1.0] * n), f"{where}.q0", n)
    reg = make_regressor(table.get("regressor", ["state", "bias"]), outputs, states, inputs, f"{where}.regressor")
    present = [b for b in BLOCKS if b in reg.blocks]
    raw_gamma = require(table, "gamma", where)
    if isinstance(raw_gamma, Mapping):
        check_keys(raw_gamma, present, f"{where}.gamma")
        gamma = {}
        for b in present:
            gamma[b] = as_float(require(raw_gamma, b, f"{where}.gamma"), f"{where}.gamma.{b}", positive=True)
    else:
        g = as_float(raw_gamma, f"{where}.gamma", positive=True)
        gamma = {b: g for b in present}
    lam = as_float(require(table, "lambda_min", where), f"{where}.lambda_min", positive=True)
    if lam > 1.0:
        raise ConfigError(f"{where}.lambda_min: got {lam!r}, expected a number in (0, 1] (worst-case effectiveness)")
    raw_bound = table.get("uncertainty_bound", 0.0)
    if isinstance(raw_bound, list):
        bound = tuple(as_float_list(raw_bound, f"{where}.uncertainty_bound", length=m, nonnegative=True))
    else:
        bound = (as_float(raw_bound, f"{where}.uncertainty_bound", nonnegative=True),) * m
    if lam == 1.0 and not any(bound):
        raise ConfigError(
            f"{where}.lambda_min: got 1.0 with uncertainty_bound 0, expected lambda_min < 1 or "
            "uncertainty_bound > 0 (the projection bound theta_max would be 0: nothing to adapt)"
        )
    eps = as_float(table.get("projection_epsilon", 0.1), f"{where}.projection_epsilon", positive=True)
    noise = as_float(table.get("noise_bound", 0.0), f"{where}.noise_bound", nonnegative=True)
    delta = as_float(table.get("deadzone_delta", 0.5), f"{where}.deadzone_delta", positive=True)
    if delta >= 1.0:
        raise ConfigError(f"{where}.deadzone_delta: got {delta!r}, expected a number in (0, 1) (30.72)")
    e0 = None
    if "deadzone_e0" in table:
        e0 = as_float(table["deadzone_e0"], f"{where}.deadzone_e0", positive=True)
        if "noise_bound" in table:
            raise ConfigError(f"{where}.deadzone_e0: given with noise_bound, expected one of the two")
    mod = as_str(table.get("modification", "none"), f"{where}.modification", MODIFICATIONS)
    sigma = as_float(table.get("sigma", 0.0), f"{where}.sigma", nonnegative=True)
    if mod != "none" and sigma <= 0.0:
        raise ConfigError(f"{where}.sigma: got {sigma!r}, expected a number > 0 with modification = {mod!r}")
    return AdaptiveSpec(
        mode=mode, nu=nu, lyapunov_q=_readonly(q), q0=_readonly(q0), regressor=reg, gamma=gamma,
        lambda_min=lam, uncertainty_bound=bound, projection_epsilon=eps, noise_bound=noise,
        deadzone_delta=delta, deadzone_e0=e0, modification=mod, sigma=sigma,
    )


# --------------------------------------------------------------------------------------------
# Design data per point
# --------------------------------------------------------------------------------------------


def servo_system(
    A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A = [[0, C_p], [0, A_p]]``, ``B = [D_p; B_p]``, ``B_c = [-I; 0]`` (30.81), batched.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        ``(..., n_p, n_p)``, ``(..., n_p, m)``, ``(..., p, n_p)``, ``(..., p, m)``.

    Returns
    -------
    A, B, B_c : numpy.ndarray
        ``(..., n, n)``, ``(..., n, m)``, ``(..., n, p)`` with ``n = p + n_p``.
    """
    p, n_p = C_p.shape[-2:]
    lead = np.broadcast_shapes(A_p.shape[:-2], C_p.shape[:-2])
    A = np.zeros(lead + (p + n_p, p + n_p))
    A[..., :p, p:] = C_p
    A[..., p:, p:] = A_p
    B = np.concatenate(
        [np.broadcast_to(D_p, lead + D_p.shape[-2:]), np.broadcast_to(B_p, lead + B_p.shape[-2:])], axis=-2
    )
    B_c = np.zeros(lead + (p + n_p, p))
    B_c[..., :p, :] = -np.eye(p)
    return A, B, B_c


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def _lyap(A1: np.ndarray, A2: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``A1 X + X A2 = rhs`` for ``X``, batched, by the Kronecker form."""
    N, n1, _ = A1.shape
    n2 = A2.shape[-1]
    # row-major vec: vec(A1 X) = (A1 kron I) vec X, vec(X A2) = (I kron A2^T) vec X
    K = np.einsum("nij,kl->nikjl", A1, np.eye(n2)) + np.einsum("ij,nlk->nikjl", np.eye(n1), A2)
    return np.linalg.solve(K.reshape(N, n1 * n2, n1 * n2), rhs.reshape(N, n1 * n2, 1)).reshape(N, n1, n2)


def _rel(res: np.ndarray, *terms: np.ndarray) -> np.ndarray:
    """``||res||_F / max(1, sum ||term||_F)`` per point."""
    scale = sum(np.linalg.norm(t, axis=(-2, -1)) for t in terms)
    return np.linalg.norm(res, axis=(-2, -1)) / np.maximum(1.0, scale)


def _are_terms(X: np.ndarray, A: np.ndarray, Q: np.ndarray, rinv: float) -> tuple[np.ndarray, ...]:
    lin = X @ np.swapaxes(A, -1, -2) + A @ X
    quad = rinv * (X @ X)
    return lin - quad + Q, lin, quad


def _dual_are(A: np.ndarray, Q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``X A^T + A X - X X / r + Q = 0`` (30.97 with ``R = r I``), batched.

    Stable eigenvectors of the Hamiltonian, two Newton-Kleinman steps, scipy's Schur solver where
    the residual is still not at round-off. Returns ``X`` and the relative residual.
    """
    N, n, _ = A.shape
    rinv = 1.0 / r
    H = np.zeros((N, 2 * n, 2 * n))
    H[:, :n, :n] = np.swapaxes(A, -1, -2)
    H[:, :n, n:] = -rinv * np.eye(n)
    H[:, n:, :n] = -Q
    H[:, n:, n:] = -A
    X = np.zeros((N, n, n))
    try:
        w, V = np.linalg.eig(H)
        order = np.argsort(w.real, axis=-1)[:, :n]
        Vs = np.take_along_axis(V, order[:, None, :], axis=-1)
        X = _sym(np.linalg.solve(np.swapaxes(Vs[:, :n], -1, -2), np.swapaxes(Vs[:, n:], -1, -2)).real)
        X = np.swapaxes(X, -1, -2)
        for _ in range(2):
            res = _are_terms(X, A, Q, rinv)[0]
            Ac = A - rinv * X
            X = _sym(X + _lyap(Ac, np.swapaxes(Ac, -1, -2), -res))
    except np.linalg.LinAlgError:
        X = np.full((N, n, n), np.nan)
    X = np.where(np.isfinite(X), X, np.nan)
    rel = _rel(*_are_terms(np.nan_to_num(X), A, Q, rinv))
    rel = np.where(np.isfinite(X).all((1, 2)), rel, np.inf)
    for i in np.flatnonzero(~(rel <= RESIDUAL_TOL)):
        try:
            Xi = scipy.linalg.solve_continuous_are(A[i].T, np.eye(n), Q, r * np.eye(n))
        except (np.linalg.LinAlgError, ValueError):
            continue
        X[i] = _sym(Xi)
        rel[i] = _rel(*_are_terms(X[i : i + 1], A[i : i + 1], Q, rinv))[0]
    return X, rel


@dataclass(frozen=True, eq=False)
class AdaptiveDesign:
    """Adaptive design data of one loop at ``N`` points (module docstring for the equations).

    Where ``designed[i] == 0`` every per-point array is NaN and ``reason[i]`` says why.

    Parameters
    ----------
    mode : str
        ``"mrac"`` or ``"observer"``.
    nu : float
        ``nu`` of (30.98).
    A, B, B_c : numpy.ndarray
        ``(N, n, n)``, ``(N, n, m)``, ``(N, n, p)`` servo system (30.81).
    K_servo : numpy.ndarray
        ``(N, m, n)`` baseline gain, ``u_bl = -K_servo x``.
    A_cl, B_cl : numpy.ndarray
        ``(N, n, n)``, ``(N, n, p)`` ideal closed loop (30.84)-(30.86), ``B_cl = B_c``.
    P : numpy.ndarray
        ``(N, n, n)`` solution of (30.63).
    P_nu, L_nu : numpy.ndarray
        ``(N, n, n)`` solution of (30.97) and ``L_nu = (1 + 1/nu) P_nu`` (30.96).
    PB, Pnu_inv_B : numpy.ndarray
        ``(N, n, m)`` ``P B`` and ``P_nu^-1 B``.
    theta_max : numpy.ndarray
        ``(N, m)`` projection bound per input channel (:func:`theta_max_bound`).
    e0 : numpy.ndarray
        ``(N,)`` dead-zone radius ``e_0`` of (30.72) (0: no dead-zone).
    lyapunov_residual, riccati_residual : numpy.ndarray
        ``(N,)`` relative residuals ``||res||_F / max(1, sum of ||terms||_F)`` of (30.63) and
        (30.97).
    observer_residual : numpy.ndarray
        ``(N,)`` relative residual of (30.103), ``A_nu^T P~ + P~ A_nu + R_nu^-1 + P~ Q_nu P~ = 0``
        with ``P~ = P_nu^-1``, the inequality the observer law's proof uses.
    inverse_residual : numpy.ndarray
        ``(N,)`` ``||P_nu (P_nu^-1 B) - B||_F / max(1, ||B||_F)``.
    p_min_eig, p_nu_min_eig : numpy.ndarray
        ``(N,)`` smallest eigenvalue of ``P`` and ``P_nu`` (> 0).
    a_cl_max_real, a_nu_max_real : numpy.ndarray
        ``(N,)`` ``max Re eig A_cl`` and ``max Re eig (A_cl - L_nu)`` (30.100), < 0.
    designed : numpy.ndarray
        ``(N,)`` int8, 1 where every equation was solved within :data:`RESIDUAL_TOL`.
    reason : list of str
        Per point, ``''`` or why not designed.
    regressor : Regressor
        Layout of ``Phi``.
    gamma : numpy.ndarray
        ``(N_phi,)`` diagonal of ``Gamma``.
    """

    mode: str
    nu: float
    A: np.ndarray
    B: np.ndarray
    B_c: np.ndarray
    K_servo: np.ndarray
    A_cl: np.ndarray
    B_cl: np.ndarray
    P: np.ndarray
    P_nu: np.ndarray
    L_nu: np.ndarray
    PB: np.ndarray
    Pnu_inv_B: np.ndarray
    theta_max: np.ndarray
    e0: np.ndarray
    lyapunov_residual: np.ndarray
    riccati_residual: np.ndarray
    observer_residual: np.ndarray
    inverse_residual: np.ndarray
    p_min_eig: np.ndarray
    p_nu_min_eig: np.ndarray
    a_cl_max_real: np.ndarray
    a_nu_max_real: np.ndarray
    designed: np.ndarray
    reason: list[str]
    regressor: Regressor
    gamma: np.ndarray

    @property
    def n_points(self) -> int:
        """Number of points ``N``."""
        return len(self.designed)

    @property
    def WB(self) -> np.ndarray:
        """``(N, n, m)`` the law's ``W B``: ``P B`` (mrac) or ``P_nu^-1 B`` (observer)."""
        return self.PB if self.mode == "mrac" else self.Pnu_inv_B

    @property
    def L(self) -> np.ndarray:
        """``(N, n, n)`` reference-model error feedback: 0 (mrac) or ``L_nu`` (observer, 30.91)."""
        return np.zeros_like(self.L_nu) if self.mode == "mrac" else self.L_nu

    @property
    def A_m(self) -> np.ndarray:
        """``(N, n, n)`` error dynamics ``A_cl - L`` (30.95)."""
        return self.A_cl - self.L


def theta_max_bound(
    K_servo: np.ndarray, reg: Regressor, lambda_min: float, uncertainty_bound: Sequence[float] | float, eps: float
) -> np.ndarray:
    """Projection bound ``theta_max`` per input channel (Table 30.3), batched.

    ``theta_max_j = sqrt(1 + eps) [(1/lambda_min - 1) sqrt(s ||K_servo[j, :]||^2 + f) + b_j]``,
    with ``s = 1`` if the regressor has the ``state`` term, ``f = 1`` if it has ``feedforward``
    (else 0) and ``b_j`` the bound on ``||Theta_d[:, j]||``. Column ``j`` of the ideal parameters
    (:func:`ideal_parameters`) is ``(1/lambda_j - 1) [K_servo[j, :]^T; -e_j]`` plus
    ``Theta_d[:, j]``, so its norm is at most the bracket for every ``lambda_j`` in
    ``[lambda_min, 1]``; the factor ``sqrt(1 + eps)`` puts it inside ``Omega_0 = {||theta|| <=
    theta_max / sqrt(1 + eps)}``, where Table 30.3's convex inequality holds.

    Parameters
    ----------
    K_servo : numpy.ndarray
        ``(..., m, n)`` baseline gain.
    reg : Regressor
        Regressor layout.
    lambda_min : float
        Worst-case effectiveness in ``(0, 1]``.
    uncertainty_bound : float or sequence of float
        ``b_j`` (scalar or ``(m,)``).
    eps : float
        Projection tolerance ``epsilon``.

    Returns
    -------
    numpy.ndarray
        ``(..., m)``.
    """
    K = np.asarray(K_servo, dtype=float)
    s = 1.0 if reg.has("state") else 0.0
    f = 1.0 if reg.has("feedforward") else 0.0
    kn2 = (K**2).sum(axis=-1)
    return math.sqrt(1.0 + eps) * ((1.0 / lambda_min - 1.0) * np.sqrt(s * kn2 + f) + np.asarray(uncertainty_bound, dtype=float))


def dead_zone_radius(W: np.ndarray, A_m: np.ndarray, noise_bound: float, delta: float) -> np.ndarray:
    """Dead-zone radius ``e_0`` of (30.72) from a process-noise bound, batched.

    With ``de/dt = A_m e + xi``, ``||xi|| <= xi_max`` and ``V_e = e^T W e``,
    ``dV_e/dt <= -lambda_min(Q_W) ||e||^2 + 2 lambda_max(W) ||e|| xi_max`` (``Q_W = -(A_m^T W +
    W A_m) > 0``), so noise alone drives ``e`` into the level set of ``V_e`` through the ball of
    radius ``r_0 = 2 lambda_max(W) xi_max / lambda_min(Q_W)``, whose largest error is
    ``r_0 sqrt(cond W)``. The dead-zone starts adapting (``mu > 0``) only beyond that:
    ``delta e_0 = r_0 sqrt(cond W)``.

    Parameters
    ----------
    W : numpy.ndarray
        ``(..., n, n)`` the law's weight, ``P`` or ``P_nu^-1``.
    A_m : numpy.ndarray
        ``(..., n, n)`` error dynamics, ``A_cl`` or ``A_cl - L_nu``.
    noise_bound : float
        ``xi_max >= 0``; 0 gives ``e_0 = 0`` (no dead-zone).
    delta : float
        ``delta`` in ``(0, 1)``.

    Returns
    -------
    numpy.ndarray
        ``(...,)`` ``e_0``.
    """
    W = np.asarray(W, dtype=float)
    QW = -_sym(np.swapaxes(A_m, -1, -2) @ W + W @ A_m)
    ew = np.linalg.eigvalsh(W)
    eq = np.linalg.eigvalsh(QW)
    r0 = 2.0 * ew[..., -1] * noise_bound / eq[..., 0]
    return r0 * np.sqrt(ew[..., -1] / ew[..., 0]) / delta


def lyapunov_margin(A_m: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``max eig sym(A_m^T W + W A_m) / max eig W``, batched: < 0 where ``V = e^T W e`` decreases.

    The inequality the adaptive laws' proofs rest on (30.63), (30.103), in a form that can be
    checked between grid nodes with interpolated matrices (``W = P`` with ``A_m = A_cl``, or
    ``W = P_nu^-1`` with ``A_m = A_cl - L_nu``). At a node it is ``-lambda_min(Q_W) / lambda_max(W)``,
    minus the guaranteed decay rate of ``V_e``; a value >= 0, or a ``W`` that is not positive
    definite (reported as ``+inf``), means the interpolated law has lost its Lyapunov function.

    Parameters
    ----------
    A_m, W : numpy.ndarray
        ``(..., n, n)``.

    Returns
    -------
    numpy.ndarray
        ``(...,)`` in 1/s.
    """
    A_m, W = np.asarray(A_m, dtype=float), _sym(np.asarray(W, dtype=float))
    ew = np.linalg.eigvalsh(W)
    lhs = np.linalg.eigvalsh(_sym(np.swapaxes(A_m, -1, -2) @ W + W @ A_m))[..., -1]
    return np.where(ew[..., 0] > 0, lhs / np.where(ew[..., -1] > 0, ew[..., -1], 1.0), np.inf)


def adaptive_design(
    A_p: np.ndarray,
    B_p: np.ndarray,
    C_p: np.ndarray,
    D_p: np.ndarray,
    K_servo: np.ndarray,
    spec: AdaptiveSpec,
) -> AdaptiveDesign:
    """Adaptive design data (30.63), (30.96)-(30.98), Table 30.3, (30.72) of one loop at ``N`` points.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        ``(N, n_p, n_p)``, ``(N, n_p, m)``, ``(N, p, n_p)``, ``(N, p, m)`` loop plants.
    K_servo : numpy.ndarray
        ``(N, m, p + n_p)`` stored baseline servo gain (``DesignResult.K_servo``), ``u_bl = -K_servo
        x``. NaN where the baseline was not designed.
    spec : AdaptiveSpec
        Mode, weights, regressor, rates and bounds.

    Returns
    -------
    AdaptiveDesign

    Raises
    ------
    DesignError
        Inconsistent array shapes (not for per-point failures: NaN inputs, a non-Hurwitz
        ``A_cl`` or an unsolved equation give ``designed = 0`` and a reason).
    """
    A_p, B_p, C_p, D_p, K = (np.asarray(a, dtype=float) for a in (A_p, B_p, C_p, D_p, K_servo))
    if A_p.ndim != 3 or A_p.shape[1] != A_p.shape[2]:
        raise DesignError(f"adaptive design: A_p has shape {A_p.shape}, expected (N, n_p, n_p)")
    N, n_p = A_p.shape[:2]
    m = B_p.shape[-1] if B_p.ndim == 3 else -1
    p = C_p.shape[1] if C_p.ndim == 3 else -1
    n = p + n_p
    for label, a, tail in (("B_p", B_p, (n_p, m)), ("C_p", C_p, (p, n_p)), ("D_p", D_p, (p, m)), ("K_servo", K, (m, n))):
        if a.ndim != 3 or a.shape != (N,) + tail:
            raise DesignError(f"adaptive design: {label} has shape {a.shape}, expected {(N,) + tail}")
    reg = spec.regressor
    if (len(reg.outputs), len(reg.states), len(reg.inputs)) != (p, n_p, m):
        raise DesignError(
            f"adaptive design: the regressor is for {len(reg.outputs)} outputs, {len(reg.states)} states and "
            f"{len(reg.inputs)} inputs, the plant has {p}, {n_p} and {m}"
        )
    Q, Q0 = np.asarray(spec.lyapunov_q, dtype=float), np.asarray(spec.q0, dtype=float)
    if Q.shape != (n, n) or Q0.shape != (n, n):
        raise DesignError(f"adaptive design: lyapunov_q {Q.shape} and q0 {Q0.shape}, expected ({n}, {n})")
    nu = float(spec.nu)

    reason = [""] * N
    ok = np.ones(N, dtype=bool)
    finite = np.ones(N, dtype=bool)
    for a in (A_p, B_p, C_p, D_p, K):
        finite &= np.isfinite(a).all(axis=(1, 2))
    for i in np.flatnonzero(~finite):
        ok[i] = False
        reason[i] = "plant or baseline gain not finite (no trim, linearization or baseline design here)"
    clean = [np.where(finite[:, None, None], a, 0.0) for a in (A_p, B_p, C_p, D_p, K)]
    A, B, B_c = servo_system(*clean[:4])
    K = clean[4]
    A_cl = A - B @ K
    # stable placeholder where not finite keeps every batched solve well posed
    A_cl = np.where(finite[:, None, None], A_cl, -np.eye(n))
    a_cl_max = np.linalg.eigvals(A_cl).real.max(axis=1)
    tol = HURWITZ_TOL * np.maximum(1.0, np.linalg.norm(A_cl, axis=(1, 2)))
    for i in np.flatnonzero(ok & ~(a_cl_max < -tol)):
        ok[i] = False
        reason[i] = (
            f"ideal closed loop A_cl = A - B K_servo is not Hurwitz (max Re eig {a_cl_max[i]:.4g}): no reference "
            "model for the adaptive law (30.84)"
        )
    A_cl = np.where(ok[:, None, None], A_cl, -np.eye(n))

    # --- (30.63): A_cl^T P + P A_cl = -Q ---
    At = np.swapaxes(A_cl, -1, -2)
    P = _sym(_lyap(At, A_cl, -np.broadcast_to(Q, (N, n, n))))
    lyap_terms = At @ P + P @ A_cl
    lyap_res = _rel(lyap_terms + Q, lyap_terms, np.broadcast_to(Q, (N, n, n)))

    # --- (30.97)-(30.98) ---
    r = nu / (nu + 1.0)
    Q_nu = Q0 + (nu + 1.0) / nu * np.eye(n)
    P_nu, ric_res = _dual_are(A_cl, Q_nu, r)
    P_nu = np.nan_to_num(P_nu)
    L_nu = (1.0 + 1.0 / nu) * P_nu
    A_nu = A_cl - L_nu
    a_nu_max = np.linalg.eigvals(A_nu).real.max(axis=1)
    p_min = np.linalg.eigvalsh(P)[:, 0]
    p_nu_min = np.linalg.eigvalsh(P_nu)[:, 0]
    PB = P @ B
    safe = np.where((p_nu_min > 0)[:, None, None], P_nu, np.eye(n))
    Pnu_inv_B = np.linalg.solve(safe, B)
    inv_res = np.linalg.norm(safe @ Pnu_inv_B - B, axis=(1, 2)) / np.maximum(1.0, np.linalg.norm(B, axis=(1, 2)))
    Pt = np.linalg.inv(safe)
    obs_terms = np.swapaxes(A_nu, -1, -2) @ Pt + Pt @ A_nu
    obs_q = np.eye(n) / r + Pt @ Q_nu @ Pt
    obs_res = _rel(obs_terms + obs_q, obs_terms, obs_q)

    checks = (
        (lyap_res <= RESIDUAL_TOL, lambda i: f"Lyapunov equation (30.63) residual {lyap_res[i]:.2g} > {RESIDUAL_TOL:g}"),
        (p_min > 0, lambda i: f"P of (30.63) not positive definite (min eig {p_min[i]:.3g})"),
        (ric_res <= RESIDUAL_TOL, lambda i: f"Riccati equation (30.97) residual {ric_res[i]:.2g} > {RESIDUAL_TOL:g} (nu = {nu:g})"),
        (p_nu_min > 0, lambda i: f"P_nu of (30.97) not positive definite (min eig {p_nu_min[i]:.3g})"),
        (a_nu_max < 0, lambda i: f"A_cl - L_nu not Hurwitz (max Re eig {a_nu_max[i]:.3g}), contradicting (30.102)"),
    )
    for passed, why in checks:
        for i in np.flatnonzero(ok & ~passed):
            ok[i] = False
            reason[i] = why(i)

    W, A_m = (P, A_cl) if spec.mode == "mrac" else (Pt, A_nu)
    if spec.deadzone_e0 is not None:
        e0 = np.full(N, float(spec.deadzone_e0))
    else:
        e0 = dead_zone_radius(W, A_m, spec.noise_bound, spec.deadzone_delta)
    th_max = theta_max_bound(K, reg, spec.lambda_min, spec.uncertainty_bound, spec.projection_epsilon)

    bad = ~ok
    out = {
        "A": A, "B": B, "B_c": B_c, "K_servo": K, "A_cl": A_cl, "B_cl": B_c.copy(), "P": P, "P_nu": P_nu,
        "L_nu": L_nu, "PB": PB, "Pnu_inv_B": Pnu_inv_B, "theta_max": th_max, "e0": e0,
        "lyapunov_residual": lyap_res, "riccati_residual": ric_res, "observer_residual": obs_res,
        "inverse_residual": inv_res, "p_min_eig": p_min, "p_nu_min_eig": p_nu_min, "a_cl_max_real": a_cl_max,
        "a_nu_max_real": a_nu_max,
    }
    for key, val in out.items():
        val = np.array(val, dtype=float)
        val[bad] = np.nan
        out[key] = val
    return AdaptiveDesign(
        mode=spec.mode, nu=nu, designed=ok.astype(np.int8), reason=reason, regressor=reg,
        gamma=np.array(spec.gamma_vector), **out,
    )


def ideal_parameters(
    K_servo: np.ndarray, lam: np.ndarray, reg: Regressor, theta_d: np.ndarray | None = None
) -> np.ndarray:
    """Ideal parameters ``Theta*`` of the augmentation form, batched (module docstring).

    Parameters
    ----------
    K_servo : numpy.ndarray
        ``(..., m, n)`` baseline gain.
    lam : numpy.ndarray
        ``(..., m)`` diagonal of ``Lambda`` (> 0).
    reg : Regressor
        Regressor layout.
    theta_d : numpy.ndarray, optional
        ``(..., N_phi, m)`` matched uncertainty ``f = theta_d^T Phi`` in the same layout.

    Returns
    -------
    numpy.ndarray
        ``(..., N_phi, m)``: ``K_servo^T (Lambda^-1 - I)`` in the state block,
        ``-(Lambda^-1 - I)`` in the feed-forward block, plus ``theta_d``.
    """
    K = np.asarray(K_servo, dtype=float)
    lam = np.asarray(lam, dtype=float)
    lead = np.broadcast_shapes(K.shape[:-2], lam.shape[:-1])
    m = K.shape[-2]
    th = np.zeros(lead + (reg.size, m))
    idx = reg.slices()
    g = 1.0 / lam - 1.0
    if "state" in idx:
        th[..., idx["state"], :] = np.swapaxes(K, -1, -2) * g[..., None, :]
    if "feedforward" in idx:
        th[..., idx["feedforward"], :] = -np.eye(m) * g[..., None, :]
    if theta_d is not None:
        th = th + np.asarray(theta_d, dtype=float)
    return th


# --------------------------------------------------------------------------------------------
# The adaptive law
# --------------------------------------------------------------------------------------------


def augmentation(theta: np.ndarray, phi_x: np.ndarray) -> np.ndarray:
    """The adaptive term ``Theta^T Phi``, ``(..., m)``; the control is ``u = u_bl - Theta^T Phi``.

    Parameters
    ----------
    theta : numpy.ndarray
        ``(..., N_phi, m)``.
    phi_x : numpy.ndarray
        ``(..., N_phi)``.
    """
    return np.einsum("...km,...k->...m", theta, phi_x)


def projection(
    theta: np.ndarray, y: np.ndarray, theta_max: np.ndarray, eps: float, gamma: np.ndarray | None = None
) -> np.ndarray:
    """``Proj(theta, Gamma y)`` of Table 30.3, column-wise, batched.

    ``f(theta) = ((1 + eps) ||theta||^2 - theta_max^2) / (eps theta_max^2)``; where ``f > 0`` and
    ``(Gamma y)^T grad f > 0`` the result is ``Gamma y - Gamma grad f grad f^T Gamma y f /
    (grad f^T Gamma grad f)``, else ``Gamma y``.

    Parameters
    ----------
    theta : numpy.ndarray
        ``(..., N_phi, m)`` parameters; column ``j`` is projected with ``theta_max[..., j]``.
    y : numpy.ndarray
        ``(..., N_phi, m)`` the unprojected direction (without ``Gamma``).
    theta_max : numpy.ndarray
        ``(..., m)`` bounds (> 0; ``inf`` disables the projection of that column).
    eps : float
        ``epsilon > 0``.
    gamma : numpy.ndarray, optional
        ``(N_phi,)`` diagonal of ``Gamma`` (default identity).

    Returns
    -------
    numpy.ndarray
        ``(..., N_phi, m)``.

    Notes
    -----
    The test against the gradient uses ``Gamma y`` (``y^T Gamma grad f``), which is the
    condition under which the move leaves the set; it equals Table 30.3's ``y^T grad f`` test
    with ``Gamma`` pulled out of ``y``. On ``f = 1`` (``||theta|| = theta_max``) the outward
    component vanishes: ``grad f^T Proj = (1 - f) grad f^T Gamma y = 0``.
    """
    theta = np.asarray(theta, dtype=float)
    g = np.ones(theta.shape[-2]) if gamma is None else np.asarray(gamma, dtype=float)
    gy = g[:, None] * np.asarray(y, dtype=float)
    tmax = np.asarray(theta_max, dtype=float)[..., None, :]
    finite = np.isfinite(tmax)
    t2 = np.where(finite, tmax**2, 1.0)
    f = np.where(finite, ((1.0 + eps) * (theta**2).sum(axis=-2, keepdims=True) - t2) / (eps * t2), 0.0)
    grad = 2.0 * (1.0 + eps) / (eps * t2) * theta
    out_dot = (grad * gy).sum(axis=-2, keepdims=True)
    denom = (grad * g[:, None] * grad).sum(axis=-2, keepdims=True)
    active = finite & (f > 0) & (out_dot > 0)
    corr = g[:, None] * grad * (np.where(active, out_dot * f, 0.0) / np.where(active, denom, 1.0))
    return np.where(active, gy - corr, gy)


def dead_zone(e_norm: np.ndarray, e0: np.ndarray | float, delta: float) -> np.ndarray:
    """``mu(||e||) = max(0, min(1, (||e|| - delta e0) / ((1 - delta) e0)))`` (30.72); 1 where ``e0 == 0``."""
    e_norm, e0 = np.asarray(e_norm, dtype=float), np.asarray(e0, dtype=float)
    safe = np.where(e0 > 0, e0, 1.0)
    mu = np.clip((e_norm - delta * safe) / ((1.0 - delta) * safe), 0.0, 1.0)
    return np.where(e0 > 0, mu, 1.0)


def law_coefficients(spec: AdaptiveSpec) -> dict[str, float]:
    """Keyword arguments ``sigma``, ``e_sigma``, ``delta``, ``eps`` of :func:`theta_dot` for a spec."""
    return {
        "sigma": spec.sigma if spec.modification == "sigma" else 0.0,
        "e_sigma": spec.sigma if spec.modification == "e" else 0.0,
        "delta": spec.deadzone_delta,
        "eps": spec.projection_epsilon,
    }


def theta_dot(
    theta: np.ndarray,
    e: np.ndarray,
    phi_x: np.ndarray,
    WB: np.ndarray,
    gamma: np.ndarray,
    *,
    theta_max: np.ndarray | None = None,
    eps: float = 0.1,
    e0: np.ndarray | float = 0.0,
    delta: float = 0.5,
    sigma: np.ndarray | float = 0.0,
    e_sigma: np.ndarray | float = 0.0,
) -> np.ndarray:
    """The continuous adaptive law, batched over points (Tables 30.1-30.4).

    ``dTheta/dt = mu(||e||) Proj(Theta, Gamma [Phi e^T W B - sigma Theta - e_sigma ||e^T W B||
    Theta])`` for the augmentation form ``u = u_bl - Theta^T Phi`` (sign derived in the module
    docstring).

    Parameters
    ----------
    theta : numpy.ndarray
        ``(N, N_phi, m)`` current estimates.
    e : numpy.ndarray
        ``(N, n)`` tracking error ``x - x_m``.
    phi_x : numpy.ndarray
        ``(N, N_phi)`` regressor ``Phi(x)``.
    WB : numpy.ndarray
        ``(N, n, m)`` ``P B`` (mrac) or ``P_nu^-1 B`` (observer), :attr:`AdaptiveDesign.WB`.
    gamma : numpy.ndarray
        ``(N_phi,)`` diagonal of ``Gamma`` (> 0).
    theta_max : numpy.ndarray, optional
        ``(N, m)`` projection bounds; ``None`` or ``inf`` entries: no projection.
    eps : float
        Projection tolerance.
    e0 : numpy.ndarray or float
        ``(N,)`` dead-zone radius (0: no dead-zone).
    delta : float
        Dead-zone ``delta`` of (30.72).
    sigma, e_sigma : numpy.ndarray or float
        ``(N,)`` coefficients of the sigma- and e-modifications (Table 30.2); 0 disables.

    Returns
    -------
    numpy.ndarray
        ``(N, N_phi, m)``.
    """
    theta = np.asarray(theta, dtype=float)
    e = np.asarray(e, dtype=float)
    ewb = np.einsum("...i,...im->...m", e, WB)  # e^T W B, (N, m)
    y = np.asarray(phi_x, dtype=float)[..., :, None] * ewb[..., None, :]
    sig = np.asarray(sigma, dtype=float) + np.asarray(e_sigma, dtype=float) * np.linalg.norm(ewb, axis=-1)
    y = y - sig[..., None, None] * theta
    if theta_max is None:
        rate = np.asarray(gamma, dtype=float)[:, None] * y
    else:
        rate = projection(theta, y, theta_max, eps, gamma)
    mu = dead_zone(np.linalg.norm(e, axis=-1), e0, delta)
    return mu[..., None, None] * rate


def theta_step(
    theta: np.ndarray,
    e: np.ndarray,
    phi_x: np.ndarray,
    WB: np.ndarray,
    gamma: np.ndarray,
    dt: float,
    *,
    theta_max: np.ndarray | None = None,
    clip: bool = True,
    **kw: Any,
) -> np.ndarray:
    """One controller-rate step of the law: forward Euler of :func:`theta_dot`, then a radial clip.

    ``Theta_{k+1} = Theta_k + dt * theta_dot(Theta_k, e_k, Phi_k)``. Forward Euler is what a
    sampled controller does with the quantities it has at the sample (``e_k``, ``Phi_k``): the
    law is a pure integrator, so no implicit solve is needed, and it is exactly the C step
    function. The projection makes the continuous law leave ``Omega_1`` invariant, but an Euler
    step along the boundary's tangent grows ``||theta||`` by ``O(dt^2)``; with ``clip`` each column
    is then scaled back onto ``||theta|| <= theta_max`` (a no-op inside ``Omega_1``). Keep
    ``dt * gamma * (sigma + e_sigma ||e^T W B||) < 1`` so the leakage terms do not overshoot.

    Parameters
    ----------
    theta, e, phi_x, WB, gamma, theta_max, kw
        As for :func:`theta_dot`.
    dt : float
        Controller sample time, s.
    clip : bool
        Clip each column to ``||theta|| <= theta_max`` after the step.

    Returns
    -------
    numpy.ndarray
        ``(N, N_phi, m)``.
    """
    new = np.asarray(theta, dtype=float) + dt * theta_dot(theta, e, phi_x, WB, gamma, theta_max=theta_max, **kw)
    if clip and theta_max is not None:
        norm = np.linalg.norm(new, axis=-2)
        tmax = np.asarray(theta_max, dtype=float)
        scale = np.where(norm > tmax, tmax / np.where(norm > 0, norm, 1.0), 1.0)
        new = new * scale[..., None, :]
    return new


def reference_derivative(
    x_m: np.ndarray,
    x: np.ndarray,
    y_cmd: np.ndarray,
    A_cl: np.ndarray,
    B_cl: np.ndarray,
    L: np.ndarray | None = None,
    B: np.ndarray | None = None,
    u_ff: np.ndarray | None = None,
) -> np.ndarray:
    """``dx_m/dt = A_cl x_m + B_cl y_cmd + L (x - x_m) + B u_ff`` (30.84), (30.91), batched.

    Parameters
    ----------
    x_m, x : numpy.ndarray
        ``(N, n)`` reference-model and servo states.
    y_cmd : numpy.ndarray
        ``(N, p)`` command of the servo system (the prefiltered ``y_ref`` of the baseline).
    A_cl, B_cl : numpy.ndarray
        ``(N, n, n)``, ``(N, n, p)``.
    L : numpy.ndarray, optional
        ``(N, n, n)`` error feedback (``L_nu`` for the observer mode).
    B, u_ff : numpy.ndarray, optional
        ``(N, n, m)`` and ``(N, m)``: the baseline's feed-forward through the nominal ``B``.
    """
    def mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("...ij,...j->...i", M, v)

    d = mv(A_cl, x_m) + mv(B_cl, y_cmd)
    if L is not None:
        d = d + mv(L, np.asarray(x) - x_m)
    if B is not None and u_ff is not None:
        d = d + mv(B, u_ff)
    return d


def reference_zoh(A_m: np.ndarray, B_in: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization of the reference model, batched.

    ``x_m[k+1] = Ad x_m[k] + Bd w[k]`` for ``dx_m/dt = A_m x_m + B_in w`` with ``w`` held over the
    step. A generic helper (:func:`discrete_reference` uses it); prefer it to Euler: ``A_cl - L_nu``
    has eigenvalues near ``-1/nu`` (e.g. -1001 at ``nu = 0.001``), far beyond Euler's stability
    limit at controller rates.

    Parameters
    ----------
    A_m : numpy.ndarray
        ``(..., n, n)``.
    B_in : numpy.ndarray
        ``(..., n, k)``.
    dt : float
        Sample time, s.

    Returns
    -------
    Ad, Bd : numpy.ndarray
        ``(..., n, n)``, ``(..., n, k)``.
    """
    A_m, B_in = np.asarray(A_m, dtype=float), np.asarray(B_in, dtype=float)
    n, k = B_in.shape[-2:]
    lead = np.broadcast_shapes(A_m.shape[:-2], B_in.shape[:-2])
    M = np.zeros(lead + (n + k, n + k))
    M[..., :n, :n] = A_m * dt
    M[..., :n, n:] = B_in * dt
    E = scipy.linalg.expm(M)
    return E[..., :n, :n], E[..., :n, n:]



@dataclass(frozen=True, eq=False)
class DiscreteReference:
    """The adaptive reference model at the controller rate (:func:`discrete_reference`).

    ``x_m[k+1] = Ad x[k] + Bd u[k] + Bcd y_cmd[k] - Phi_L e[k] - G_L (u[k] - u_m[k])`` with
    ``e = x - x_m`` and ``u_m[k] = -K_servo x_m[k] + u_ff[k]``.

    Parameters
    ----------
    Ad, Bd, Bcd : numpy.ndarray
        ``(N, n, n)``, ``(N, n, m)``, ``(N, n, p)``: ZOH of the nominal servo system ``(A, [B, B_c])``.
    Phi_L, G_L : numpy.ndarray
        ``(N, n, n)``, ``(N, n, m)``: ZOH of ``(A - L, B)``.
    K_servo : numpy.ndarray
        ``(N, m, n)``.
    dt : float
        Sample time, s.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Bcd: np.ndarray
    Phi_L: np.ndarray
    G_L: np.ndarray
    K_servo: np.ndarray
    dt: float

    def take(self, index: Any) -> DiscreteReference:
        """The matrices at some points (``index`` as for numpy's first axis, e.g. ``[i]``)."""
        return DiscreteReference(
            self.Ad[index], self.Bd[index], self.Bcd[index], self.Phi_L[index], self.G_L[index],
            self.K_servo[index], self.dt,
        )


def discrete_reference(des: AdaptiveDesign, dt: float) -> DiscreteReference:
    """Exact sampled-data form of the reference model (30.84)/(30.91) for a controller at ``dt``.

    Within a sample the surfaces are held (``u[k]``, and ``u_m[k] = -K_servo x_m[k] + u_ff[k]`` for
    the model's own baseline). The model ``dx_m/dt = A x_m + B u_m + B_c y_cmd + L (x - x_m)``
    needs ``x(t)`` inside the sample; it is taken as the nominal prediction
    ``dx^/dt = A x^ + B u[k] + B_c y_cmd[k]``, ``x^(0) = x[k]``. Then ``x^ - x_m`` obeys
    ``(A - L)(x^ - x_m) + B (u[k] - u_m[k])`` exactly, which gives the update of
    :class:`DiscreteReference`. Consequences: for mode ``mrac`` (``L = 0``) it is the sampled-data
    baseline loop ``x_m[k+1] = Ad x_m + Bd u_m + Bcd y_cmd``; with ``Lambda = I``, ``f = 0`` and a
    linear plant ``e[k] = 0`` at every sample, so ``Theta`` stays 0 -- the baseline exactly, also in
    discrete time (a discretized ``A_cl`` model would carry the ``O(dt)`` difference between
    continuous and sampled feedback); for the observer ``Phi_L = exp((A - L_nu) dt)`` stays a
    contraction for small ``nu`` (eigenvalues near ``-1/nu``) where Euler would diverge; and as
    ``dt -> 0`` the update tends to (30.91).

    Parameters
    ----------
    des : AdaptiveDesign
        Design data (``mode`` decides ``L``); NaN points give NaN matrices.
    dt : float
        Controller sample time, s.

    Returns
    -------
    DiscreteReference
    """
    A, B, Bc, L = des.A, des.B, des.B_c, des.L
    m = B.shape[-1]
    Ad, BB = reference_zoh(np.nan_to_num(A), np.nan_to_num(np.concatenate([B, Bc], axis=-1)), dt)
    Phi_L, G_L = reference_zoh(np.nan_to_num(A - L), np.nan_to_num(B), dt)
    Bd, Bcd = BB[..., :m].copy(), BB[..., m:].copy()
    bad = des.designed == 0
    for a in (Ad, Bd, Bcd, Phi_L, G_L):
        a[bad] = np.nan
    return DiscreteReference(Ad=Ad, Bd=Bd, Bcd=Bcd, Phi_L=Phi_L, G_L=G_L, K_servo=des.K_servo, dt=float(dt))


def reference_step(
    ref: DiscreteReference, x_m: np.ndarray, x: np.ndarray, u: np.ndarray, y_cmd: np.ndarray,
    u_ff: np.ndarray | None = None,
) -> np.ndarray:
    """One sample of the discrete reference model (:func:`discrete_reference`), batched.

    Parameters
    ----------
    ref : DiscreteReference
        Matrices, ``(N, ...)``.
    x_m, x : numpy.ndarray
        ``(N, n)`` model and servo states at sample ``k``.
    u : numpy.ndarray
        ``(N, m)`` input applied to the plant over the sample (baseline + adaptive, after limits).
    y_cmd : numpy.ndarray
        ``(N, p)`` servo command (the baseline's prefiltered ``y_ref``).
    u_ff : numpy.ndarray, optional
        ``(N, m)`` the baseline's feed-forward (default 0).

    Returns
    -------
    numpy.ndarray
        ``(N, n)`` ``x_m[k+1]``.
    """
    def mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("...ij,...j->...i", M, v)

    u_m = -mv(ref.K_servo, x_m) + (0.0 if u_ff is None else u_ff)
    return mv(ref.Ad, x) + mv(ref.Bd, u) + mv(ref.Bcd, y_cmd) - mv(ref.Phi_L, x - x_m) - mv(ref.G_L, u - u_m)
