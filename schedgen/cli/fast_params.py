"""Option values parsed without pydantic when they are well formed (start-up cost of every command).

typer >= 0.20 coerces every command-line value through a pydantic ``TypeAdapter``: importing
pydantic (and through its plugin loader ``importlib.metadata``) and building the adapters costs
~0.1 s of CPU per command, a fifth of a 1-point ``schedgen run``. schedgen's options are plain
``str``, ``int``, ``float``, ``bool``, ``Path`` and enum values (or lists of them). For those,
:func:`install` gives each parameter a coercer that parses a well-formed value directly (an
integer literal inside the option's range, a decimal number, a path, an exact choice) and hands
anything else -- a malformed or out-of-range value, a type it does not know -- to typer's own
coercion, so errors and edge cases stay typer's (same messages, same exit code 2).

It uses typer's private parameter hook (``_TyperParameter._runtime_param``); with a typer that
has none (older or newer internals) :func:`install` does nothing and typer parses as usual.
"""

from __future__ import annotations

import enum
import re
from pathlib import Path
from typing import Any, get_args, get_origin

__all__ = ["install"]

_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")


class _Fallback(Exception):
    """The value is not one the fast path is sure about: typer decides."""


def _leaf(annotation: Any, info: Any):  # type: ignore[no-untyped-def]
    """A converter ``f(value) -> value`` for one value of ``annotation``, or None (typer's path)."""
    lo, hi = getattr(info, "min", None), getattr(info, "max", None)
    if getattr(info, "clamp", False):
        return None

    def in_range(x: Any) -> Any:
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise _Fallback
        return x

    if annotation is int:
        def to_int(v: Any) -> int:
            if isinstance(v, int) and not isinstance(v, bool):
                return in_range(v)
            if isinstance(v, str) and _INT.fullmatch(v):
                return in_range(int(v))
            raise _Fallback
        return to_int
    if annotation is float:
        def to_float(v: Any) -> float:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                return in_range(float(v))
            if isinstance(v, str) and _FLOAT.fullmatch(v):
                return in_range(float(v))
            raise _Fallback
        return to_float
    if lo is not None or hi is not None:
        return None
    if annotation is str:
        def to_str(v: Any) -> str:
            if isinstance(v, str):
                return v
            raise _Fallback
        return to_str
    if annotation is bool:
        def to_bool(v: Any) -> bool:
            if isinstance(v, bool):
                return v
            raise _Fallback
        return to_bool
    if annotation is Path:
        if any(getattr(info, k, False) for k in ("exists", "resolve_path", "allow_dash")) or \
                getattr(info, "path_type", None) is not None or not getattr(info, "file_okay", True) or \
                not getattr(info, "dir_okay", True) or getattr(info, "readable", True) is not True or \
                getattr(info, "writable", False) or getattr(info, "executable", False):
            return None

        def to_path(v: Any) -> Path:
            if isinstance(v, Path):
                return v
            if isinstance(v, str) and v:
                return Path(v)
            raise _Fallback
        return to_path
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum) and getattr(info, "case_sensitive", True):
        by_value = {str(m.value): m for m in annotation}

        def to_choice(v: Any) -> Any:
            if isinstance(v, annotation):
                return v
            if isinstance(v, str) and v in by_value:
                return by_value[v]
            raise _Fallback
        return to_choice
    return None


class _FastParam:
    """Duck-typed stand-in for typer's ``RuntimeParam``: fast when sure, typer's otherwise."""

    def __init__(self, param: Any, convert: Any, many: bool) -> None:
        self._param, self._convert, self._many = param, convert, many
        self._slow: Any = None

    def coerce(self, value: Any, param: Any, ctx: Any) -> Any:
        try:
            if value is None:
                if param.multiple or param.nargs == -1:
                    return ()
                return None
            if self._many:
                if not isinstance(value, (list, tuple)):
                    raise _Fallback
                return [self._convert(v) for v in value]
            return self._convert(value)
        except _Fallback:
            pass
        if self._slow is None:
            from typer._coercion import build_runtime_param

            self._slow = build_runtime_param(self._param.type_descriptor)
        return self._slow.coerce(value, param=param, ctx=ctx)


def _fast(param: Any) -> _FastParam | None:
    desc = getattr(param, "type_descriptor", None)
    if desc is None or getattr(desc, "file_annotation", None) is not None:
        return None
    info, annotation = desc.parameter_info, desc.annotation
    if getattr(info, "parser", None) is not None or getattr(info, "click_type", None) is not None:
        return None
    many = get_origin(annotation) is list
    if many:
        (annotation,) = get_args(annotation) or (None,)
    elif param.multiple or param.nargs != 1:
        return None
    convert = _leaf(annotation, info)
    return None if convert is None else _FastParam(param, convert, many)


def install() -> None:
    """Make typer's parameters (every command's, and the help options) use the fast coercer where
    it applies; idempotent."""
    try:
        from typer._coercion import build_runtime_param  # noqa: F401 - the fallback must exist
        from typer.core import _TyperParameter
    except ImportError:  # pragma: no cover - a typer without pydantic coercion
        return
    original = getattr(_TyperParameter, "get_runtime_param", None)
    if original is None or getattr(original, "_schedgen_fast", False):
        return

    def get_runtime_param(self: Any) -> Any:
        if getattr(self, "_runtime_param", None) is None:
            self._runtime_param = _fast(self)
        return self._runtime_param if self._runtime_param is not None else original(self)

    get_runtime_param._schedgen_fast = True  # type: ignore[attr-defined]
    _TyperParameter.get_runtime_param = get_runtime_param
