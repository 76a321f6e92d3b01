"""The ``[design.adaptive]`` table of a loop: mode, nu, Q and Q0, rates, bounds and modifications.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schedgen._validate import (
    as_float,
    as_float_list,
    as_matrix_or_diagonal,
    as_str,
    as_table,
    check_keys,
    require,
    within,
)
from schedgen.design.adaptive.regressor import (
    BLOCKS,
    MODES,
    MODIFICATIONS,
    LoopInfo,
    Regressor,
    make_regressor,
)
from schedgen.errors import ConfigError

#: Largest adaptation rate: beyond it one controller sample moves Theta by more than any surface
#: can follow (and the law's arithmetic overflows).
MAX_RATE = 1e12
_RATE_HINT = "an adaptation rate that large overflows the law in one sample"

__all__ = ['AdaptiveSpec', 'parse_adaptive']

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
        object.__setattr__(self, "gamma", {str(k): float(v) for k, v in dict(self.gamma).items()})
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
    nu = within(as_float(table.get("nu", 0.1), f"{where}.nu", positive=True), f"{where}.nu", 1e-6, 1e6)
    q = as_matrix_or_diagonal(table.get("lyapunov_q", [1.0] * n), f"{where}.lyapunov_q", n, positive_definite=True)
    q0 = as_matrix_or_diagonal(table.get("q0", [1.0] * n), f"{where}.q0", n)
    reg = make_regressor(table.get("regressor", ["state", "bias"]), outputs, states, inputs, f"{where}.regressor")
    present = [b for b in BLOCKS if b in reg.blocks]
    raw_gamma = require(table, "gamma", where)
    if isinstance(raw_gamma, Mapping):
        check_keys(raw_gamma, present, f"{where}.gamma")
        gamma = {}
        for b in present:
            gamma[b] = within(as_float(require(raw_gamma, b, f"{where}.gamma"), f"{where}.gamma.{b}", positive=True),
                              f"{where}.gamma.{b}", 0.0, MAX_RATE, hint=_RATE_HINT)
    else:
        g = within(as_float(raw_gamma, f"{where}.gamma", positive=True), f"{where}.gamma", 0.0, MAX_RATE, hint=_RATE_HINT)
        gamma = {b: g for b in present}
    lam = as_float(require(table, "lambda_min", where), f"{where}.lambda_min", positive=True)
    if lam > 1.0:
        raise ConfigError(f"{where}.lambda_min: got {lam!r}, expected a number in (0, 1] (worst-case effectiveness)")
    within(lam, f"{where}.lambda_min", 1e-6, 1.0, hint="theta_max grows as 1 / lambda_min")
    raw_bound = table.get("uncertainty_bound", 0.0)
    if isinstance(raw_bound, list):
        bound = tuple(as_float_list(raw_bound, f"{where}.uncertainty_bound", length=m, nonnegative=True))
    else:
        bound = (as_float(raw_bound, f"{where}.uncertainty_bound", nonnegative=True),) * m
    for i, b in enumerate(bound):
        within(b, f"{where}.uncertainty_bound" + (f"[{i}]" if isinstance(raw_bound, list) else ""), 0.0, 1e12)
    if lam == 1.0 and not any(bound):
        raise ConfigError(
            f"{where}.lambda_min: got 1.0 with uncertainty_bound 0, expected lambda_min < 1 or "
            "uncertainty_bound > 0 (the projection bound theta_max would be 0: nothing to adapt)"
        )
    eps = within(as_float(table.get("projection_epsilon", 0.1), f"{where}.projection_epsilon", positive=True),
                 f"{where}.projection_epsilon", 0.0, 1e3)
    noise = within(as_float(table.get("noise_bound", 0.0), f"{where}.noise_bound", nonnegative=True),
                   f"{where}.noise_bound", 0.0, 1e12)
    delta = as_float(table.get("deadzone_delta", 0.5), f"{where}.deadzone_delta", positive=True)
    if delta >= 1.0:
        raise ConfigError(f"{where}.deadzone_delta: got {delta!r}, expected a number in (0, 1) (30.72)")
    e0 = None
    if "deadzone_e0" in table:
        e0 = within(as_float(table["deadzone_e0"], f"{where}.deadzone_e0", positive=True), f"{where}.deadzone_e0", 0.0, 1e12)
        if "noise_bound" in table:
            raise ConfigError(f"{where}.deadzone_e0: given with noise_bound, expected one of the two")
    mod = as_str(table.get("modification", "none"), f"{where}.modification", MODIFICATIONS)
    sigma = within(as_float(table.get("sigma", 0.0), f"{where}.sigma", nonnegative=True), f"{where}.sigma", 0.0, 1e6)
    if mod != "none" and sigma <= 0.0:
        raise ConfigError(f"{where}.sigma: got {sigma!r}, expected a number > 0 with modification = {mod!r}")
    return AdaptiveSpec(
        mode=mode, nu=nu, lyapunov_q=_readonly(q), q0=_readonly(q0), regressor=reg, gamma=gamma,
        lambda_min=lam, uncertainty_bound=bound, projection_epsilon=eps, noise_bound=noise,
        deadzone_delta=delta, deadzone_e0=e0, modification=mod, sigma=sigma,
    )
