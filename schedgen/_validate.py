"""Small helpers for validating parsed TOML tables with field-named, one-line errors.

Every helper takes ``where``, the dotted path of the field (``"design[0].weights.input"``), and
raises :class:`~schedgen.errors.ConfigError` naming that field, the bad value and what was
expected.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from schedgen.errors import ConfigError

__all__ = [
    "check_keys",
    "require",
    "as_table",
    "as_str",
    "as_float",
    "as_int",
    "as_float_list",
    "as_str_list",
    "as_matrix_or_diagonal",
    "within",
    "show",
    "name_key",
]


def show(value: Any) -> str:
    """``repr(value)`` cut to 80 characters: an error line never echoes a 100 kB value."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def check_keys(table: Mapping[str, Any], allowed: Iterable[str], where: str) -> None:
    """Reject keys of ``table`` that are not in ``allowed``."""
    allowed = list(allowed)
    unknown = [k for k in table if k not in allowed]
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"{prefix}{unknown[0]}: unknown key; expected one of {allowed}")


def require(table: Mapping[str, Any], key: str, where: str) -> Any:
    """Return ``table[key]`` or fail naming the missing field."""
    if key not in table:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"{prefix}{key}: missing; this field is required")
    return table[key]


def as_table(value: Any, where: str) -> Mapping[str, Any]:
    """A TOML table (dict)."""
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: got {show(value)}, expected a table")
    return value


def as_str(value: Any, where: str, choices: Iterable[str] | None = None) -> str:
    """A string, optionally one of ``choices``."""
    if not isinstance(value, str):
        raise ConfigError(f"{where}: got {show(value)}, expected a string")
    if choices is not None:
        choices = list(choices)
        if value not in choices:
            raise ConfigError(f"{where}: got {show(value)}, expected one of {choices}")
    return value


def as_float(value: Any, where: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """A finite number (ints accepted), optionally > 0 or >= 0."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**1023:
        # beyond the float range (math.isfinite would raise OverflowError); shown by its size:
        # repr of a 5000-digit int raises ValueError in Python >= 3.11
        raise ConfigError(f"{where}: got an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits, "
                          "expected a finite number")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}: got {show(value)}, expected a finite number")
    if positive and value <= 0:
        raise ConfigError(f"{where}: got {show(value)}, expected a number > 0")
    if nonnegative and value < 0:
        raise ConfigError(f"{where}: got {show(value)}, expected a number >= 0")
    return float(value)


def as_int(value: Any, where: str, *, minimum: int | None = None) -> int:
    """An integer, optionally at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where}: got {show(value)}, expected an integer")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{where}: got {value}, expected an integer >= {minimum}")
    return value


def as_float_list(
    value: Any, where: str, *, length: int | None = None, positive: bool = False, nonnegative: bool = False
) -> list[float]:
    """A list of finite numbers, optionally of a given length."""
    if not isinstance(value, list):
        raise ConfigError(f"{where}: got {show(value)}, expected a list of numbers")
    if length is not None and len(value) != length:
        raise ConfigError(f"{where}: got {len(value)} values {show(value)}, expected {length}")
    return [as_float(v, f"{where}[{i}]", positive=positive, nonnegative=nonnegative) for i, v in enumerate(value)]


def as_str_list(value: Any, where: str, *, choices: Iterable[str] | None = None, nonempty: bool = True) -> list[str]:
    """A list of distinct strings, each optionally one of ``choices``."""
    if not isinstance(value, list) or (nonempty and not value):
        raise ConfigError(f"{where}: got {show(value)}, expected a non-empty list of names")
    names = [as_str(v, f"{where}[{i}]", choices) for i, v in enumerate(value)]
    if len(set(names)) != len(names):
        raise ConfigError(f"{where}: got {show(value)}, expected distinct names")
    return names


def as_matrix_or_diagonal(value: Any, where: str, n: int, *, positive_definite: bool = False) -> np.ndarray:
    """A weight matrix: a list of ``n`` diagonal entries, or an ``n x n`` symmetric matrix.

    The matrix must be positive semidefinite (positive definite when ``positive_definite``).
    """
    if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
        rows = [as_float_list(row, f"{where}[{i}]", length=n) for i, row in enumerate(value)]
        if len(rows) != n:
            raise ConfigError(f"{where}: got a {len(rows)}-row matrix, expected {n} x {n}")
        mat = np.array(rows)
        if not np.allclose(mat, mat.T, rtol=1e-12, atol=1e-12):
            raise ConfigError(f"{where}: matrix {show(value)} is not symmetric")
    else:
        mat = np.diag(as_float_list(value, where, length=n, nonnegative=True))
    big = float(np.abs(mat).max(initial=0.0))
    if big > 1e12:
        raise ConfigError(f"{where}: an entry of {big:g} is above 1e+12 (the Riccati solver would overflow); "
                          "scale all weights down together: only their ratios matter")
    eig = np.linalg.eigvalsh(mat) if n else np.zeros(0)
    tol = 1e-12 * max(1.0, float(np.abs(mat).max(initial=0.0)))
    if positive_definite and (eig <= tol).any():
        raise ConfigError(f"{where}: got {show(value)}, expected a positive definite weight (all entries > 0)")
    if (eig < -tol).any():
        raise ConfigError(f"{where}: got {show(value)}, expected a positive semidefinite weight")
    return mat


def within(value: float, where: str, low: float, high: float, unit: str = "", hint: str = "") -> float:
    """Refuse a finite but physically absurd number (e.g. a 1e-300 s time constant): the numerics
    of the stages are only meaningful between ``low`` and ``high``."""
    if not low <= value <= high:
        u = f" {unit}" if unit else ""
        raise ConfigError(f"{where}: got {value:g}{u}, expected a value between {low:g} and {high:g}{u}"
                          + (f"; {hint}" if hint else ""))
    return value


def name_key(name: str) -> str:
    """The key under which two loop names are the same: case and '-'/'_' ignored ('pitch',
    'Pitch' and 'PITCH' are one C identifier in export-c and one file on case-insensitive file
    systems)."""
    return name.lower().replace("-", "_")
