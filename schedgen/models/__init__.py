"""Aircraft models: the built-in F-16 and Aerosonde, and loading of user models.

A model reference is a built-in name (``"f16"``, ``"aerosonde"``), ``"package.module:factory"``,
``"path/to/file.py:factory"`` or a JSBSim aircraft, ``"jsbsim:c172x"`` (of the installed jsbsim
package) or ``"jsbsim:path/to/aircraft.xml"`` (see :mod:`schedgen.models.jsbsim`). A factory is a
callable ``factory(**parameters) -> Model``.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import importlib.util
import inspect
import io
import sys
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from schedgen.errors import ModelError
from schedgen.models.base import CONDITION, Model, TrimFormulation

__all__ = ["BUILTIN", "CONDITION", "Model", "TrimFormulation", "available", "load", "model_files", "resolve_factory"]

#: Built-in model names -> factory references.
BUILTIN: dict[str, str] = {
    "f16": "schedgen.models.f16:build",
    "aerosonde": "schedgen.models.aerosonde:build",
}


def available() -> list[str]:
    """Names of the built-in models."""
    return sorted(BUILTIN)


def _import_file(path: Path) -> Any:
    module_name = f"schedgen_user_model_{abs(hash(str(path.resolve())))}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise ModelError(f"model: cannot import '{path}' as a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    return module


def _reraise_interrupt(exc: BaseException) -> None:
    """A real Ctrl-C/SIGTERM (or a generator exit) propagates; a model raising them itself does not."""
    from schedgen import signals

    if isinstance(exc, KeyboardInterrupt) and signals.received():
        raise exc
    if isinstance(exc, GeneratorExit):
        raise exc


def _describe(exc: BaseException) -> str:
    if isinstance(exc, SystemExit):
        return f"it called sys.exit({exc.code!r})"
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def model_files(reference: str, base_dir: Path | None = None) -> list[Path]:
    """The files a model reference is read from, for the rule that no output may replace one:
    a ``path/file.py:factory``'s file, a ``jsbsim:`` aircraft's XML (a path, or the installed
    package's file of a name) and the engine and thruster files it names, a
    ``package.module:factory``'s source; ``[]`` for a built-in model or one that cannot be found
    (loading it reports that). The resume store's work tag digests them too.

    Parameters
    ----------
    reference : str
        The model reference of a config's ``[model] name``.
    base_dir : Path, optional
        Directory relative paths are taken from (the config's, or the schedule's).

    Returns
    -------
    list of Path
    """
    import importlib.util

    if reference in BUILTIN:
        return []
    base = Path(base_dir) if base_dir is not None else Path(".")
    if reference.startswith("jsbsim:"):
        from schedgen.models.jsbsim.model import aircraft_files

        return aircraft_files(reference[len("jsbsim:"):], base)
    module_ref = reference.rpartition(":")[0]
    if module_ref.endswith(".py"):
        path = Path(module_ref)
        return [path if path.is_absolute() else base / path]
    try:  # (a dotted name runs its parent packages' __init__, as importing it would)
        spec = importlib.util.find_spec(module_ref) if module_ref else None
    except (ImportError, ValueError):
        spec = None
    return [Path(spec.origin)] if spec is not None and spec.origin and spec.origin not in ("built-in", "frozen") else []


def resolve_factory(reference: str, base_dir: Path | None = None) -> Callable[..., Model]:
    """Find the factory a model reference names.

    Parameters
    ----------
    reference : str
        Built-in name, ``"package.module:factory"`` or ``"path/file.py:factory"``.
    base_dir : Path, optional
        Directory that relative file paths are taken from (the config file's directory).

    Raises
    ------
    ModelError
        Unknown name (the message lists the built-in ones), import failure, or missing factory.
    """
    if reference.startswith("jsbsim:"):
        from schedgen.models import jsbsim

        return functools.partial(jsbsim.build, reference[len("jsbsim:") :], base_dir)
    target = BUILTIN.get(reference, reference)
    if ":" not in target:
        raise ModelError(
            f"model.name: unknown model '{reference}'; expected one of {available()}, "
            "'package.module:factory', 'path/to/file.py:factory' or 'jsbsim:AIRCRAFT'"
        )
    module_ref, _, attr = target.rpartition(":")
    try:
        if module_ref.endswith(".py"):
            path = Path(module_ref)
            if not path.is_absolute() and base_dir is not None:
                path = base_dir / path
            if not path.is_file():
                why = "is not a regular file (a directory, FIFO or device)" if path.exists() else "does not exist"
                raise ModelError(f"model.name: file '{path}' of model '{reference}' {why}")
            module = _import_file(path)
        else:
            module = importlib.import_module(module_ref)
    except ModelError:
        raise
    except BaseException as exc:  # a user model may raise anything while importing, even SystemExit
        _reraise_interrupt(exc)
        raise ModelError(f"model.name: importing '{module_ref}' failed: {_describe(exc)}") from None
    factory = getattr(module, attr, None)
    if factory is None or not callable(factory):
        raise ModelError(f"model.name: '{module_ref}' has no callable '{attr}'")
    if not (inspect.isfunction(factory) or inspect.isclass(factory)) or \
            module_ref.split(".")[0] in getattr(sys, "stdlib_module_names", ()):
        # 'os:abort', 'pdb:set_trace', 'builtins:input' ... are callables, not model factories
        raise ModelError(f"model.name: '{reference}' is not a model factory (expected a Python function or class "
                         "of your own module that returns a schedgen.models.Model)")
    return factory


def load(name: str, base_dir: Path | None = None, **parameters: float) -> Model:
    """Load a model and bind its parameters.

    Parameters
    ----------
    name : str
        Built-in model name or factory reference (see module docstring).
    base_dir : Path, optional
        Directory relative file references are resolved against.
    **parameters
        Model parameters (e.g. ``xcg=0.3`` for the F-16).

    Returns
    -------
    Model

    Examples
    --------
    >>> from schedgen import models
    >>> f16 = models.load("f16", xcg=0.35)
    >>> f16.states[:3]
    ['vt', 'alpha', 'beta']
    """
    key = (name, tuple(sorted(parameters.items())))
    if name in BUILTIN and key in _LOADED:  # built once per process (config parsing, then chunks)
        return _LOADED[key]
    with _quiet(name):  # a user module that prints while imported
        factory = resolve_factory(name, base_dir)
    try:
        sig = inspect.signature(factory)
        accepts_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
        known = [p for p in sig.parameters if sig.parameters[p].kind in (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)]
    except (TypeError, ValueError):
        accepts_any, known = True, []
    unknown = [k for k in parameters if not accepts_any and k not in known]
    if unknown:
        raise ModelError(f"model.parameters: unknown parameter(s) {unknown} for model '{name}'; expected some of {known}")
    try:
        with _quiet(name):  # ... or while it builds (once per chunk: thousands of lines)
            model = factory(**parameters)
    except ModelError:
        raise
    except BaseException as exc:
        _reraise_interrupt(exc)
        raise ModelError(f"model '{name}': factory failed: {_describe(exc)}") from None
    if not isinstance(model, Model):
        raise ModelError(f"model '{name}': factory returned {type(model).__name__}, expected schedgen.models.Model")
    if name in BUILTIN:
        if len(_LOADED) > 64:
            _LOADED.clear()
        _LOADED[key] = model
    return model


@contextlib.contextmanager
def _quiet(name: str) -> Iterator[None]:
    """Count what a model prints on stdout/stderr while it loads; one warning line instead.

    Python warnings the model issues (e.g. the JSBSim import's note on an engine that cannot make
    its rated power) are not printed lines: they are passed on whole, each distinct one once.
    """
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield
    finally:
        lines = [line for line in buf.getvalue().splitlines() if line.strip()]
        if lines:
            warnings.warn(f"model '{name}' printed {len(lines):,} line(s) while loading, suppressed "
                          f"(first: {' '.join(lines[0].split())[:120]})", stacklevel=3)
        seen = set()
        for w in caught:
            if (w.category, str(w.message)) not in seen:
                seen.add((w.category, str(w.message)))
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


#: Built-in models already built in this process (models are immutable), by name and parameters.
_LOADED: dict[tuple[str, tuple[tuple[str, float], ...]], Model] = {}
