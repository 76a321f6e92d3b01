"""CasADi functions as compiled C code, cached on disk by the function's digest.

The trim residual and the linearization are evaluated millions of times on a large grid; the
CasADi virtual machine spends most of that time interpreting. :func:`compiled` returns the
function's generated C code, compiled once into a shared library in the cache directory and
keyed by the SHA-256 of the serialized function (so by the model and its parameters, the CasADi
version and the compiler flags). When the library is not there yet, the function itself (the VM)
is returned and a detached background process generates and compiles the code for the next run,
so the compile time never adds to a run's wall time. Without a C compiler, or with
``SCHEDGEN_COMPILE=0``, the VM is always used.

The code is compiled without fast-math and without floating-point contraction (no fused
multiply-add), so it performs the VM's operations in the VM's order: results are the same to the
last bit either way (tested on the built-in models).

The cache keeps the :data:`CACHE_KEEP` most recently used libraries (a library's modification
time is refreshed when it is loaded); each new compile removes the least recently used beyond
that, so editing a user model again and again does not fill the disk (a library is ~80 KB).

The pipeline's own functions (the trim residual and the linearization) are looked up by
:func:`cached` instead: keyed by how they are made (the code of the function that builds them, :func:`code_of`)
and from what (the serialized model functions, :func:`model_digest`), so that a run that finds
its libraries neither builds those functions nor serializes them (~0.05 s of a short run).
:func:`cached_library` names the library :func:`cached` loads, for the trim kernel
(:mod:`schedgen.envelope.trim_kernel`), which calls the compiled trim functions directly.

Environment: ``SCHEDGEN_COMPILE`` (``0`` disables), ``SCHEDGEN_CACHE_DIR`` (default
``$XDG_CACHE_HOME/schedgen`` or ``~/.cache/schedgen``), ``CC`` (default ``cc``).
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
import tempfile
import types
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import casadi as ca

from schedgen.native import FLAGS, cache_dir, compile_into, enabled, start_detached
from schedgen.native import compiler as _compiler
from schedgen.native import prune as _prune

__all__ = ["CACHE_KEEP", "cache_dir", "cache_now", "cached", "cached_library", "compiled", "compile_now", "enabled", "model_digest", "prune",
           "code_of"]

#: Compiled libraries kept in the cache (the most recently used).
CACHE_KEEP = 64


def _platform() -> bytes:
    return f"|{ca.__version__}|{' '.join(FLAGS)}|{platform.machine()}|{sys.platform}".encode()


def _key(fn: ca.Function) -> str:
    h = hashlib.sha256(fn.serialize().encode())
    h.update(_platform())
    return h.hexdigest()[:32]


def _library(fn: ca.Function) -> Path:
    return cache_dir() / f"{fn.name()}-{_key(fn)}.so"


def _load(lib: Path, name: str) -> ca.Function | None:
    """The function ``name`` of the cached library ``lib``, or None (missing, or damaged: removed)."""
    if not lib.is_file():
        return None
    try:
        ext = ca.external(name, str(lib))
    except RuntimeError:  # a damaged or foreign library: rebuild it
        lib.unlink(missing_ok=True)
        return None
    try:
        os.utime(lib)  # recently used: kept by prune()
    except OSError:  # a read-only cache
        pass
    return ext


def compiled(fn: ca.Function, background: bool = True) -> ca.Function:
    """``fn`` as compiled code if cached, else ``fn`` (starting a background compile if allowed).

    Parameters
    ----------
    fn : casadi.Function
    background : bool
        Start a detached compile when the library is missing (default) or not.

    Returns
    -------
    casadi.Function
        Same inputs, outputs and results as ``fn``.
    """
    if not enabled():
        return fn
    lib = _library(fn)
    ext = _load(lib, fn.name())
    if ext is not None:
        return ext
    if background:
        _start_background(fn, lib)
    return fn


_DIGESTS: dict[int, tuple[Any, str]] = {}


def model_digest(model: Any) -> str:
    """SHA-256 of everything of ``model`` the pipeline's functions are made from: its serialized
    dynamics, output and trim-build functions and its state, input, output and trim names
    (computed once per model object)."""
    hit = _DIGESTS.get(id(model))
    if hit is None or hit[0] is not model:
        h = hashlib.sha256()
        trim = getattr(model, "trim", None)
        for fn in (model.dynamics, model.output_function, getattr(trim, "build", None)):
            h.update(b"-" if fn is None else fn.serialize().encode())
            h.update(b"\0")
        names = (model.states, model.inputs, model.outputs, getattr(trim, "free", ()), getattr(trim, "residuals", ()))
        h.update(repr([list(n) for n in names]).encode())
        if len(_DIGESTS) > 64:
            _DIGESTS.clear()
        hit = _DIGESTS[id(model)] = (model, h.hexdigest())
    return hit[1]


def code_of(*functions: Any) -> str:
    """A digest of the code of ``functions``, for a :func:`cached` key: editing how a function
    is made changes its key. Built from the bytecode, names, constants (nested code included)
    and default arguments, with the interpreter's bytecode tag: what the source says, without
    reading and tokenizing the source file (``inspect.getsource``: ~8 ms the first time)."""

    def text(code: types.CodeType) -> str:
        parts = [code.co_code.hex(), repr(code.co_names), repr(code.co_varnames)]
        parts += [text(c) if isinstance(c, types.CodeType) else repr(c) for c in code.co_consts]
        return "|".join(parts)

    h = hashlib.sha256(str(sys.implementation.cache_tag).encode())
    for fn in functions:
        defaults = (getattr(fn, "__defaults__", None), getattr(fn, "__kwdefaults__", None))
        h.update(f"|{fn.__module__}.{fn.__qualname__}|{defaults!r}|{text(fn.__code__)}".encode())
    return h.hexdigest()


def cached(name: str, parts: Sequence[str], build: Callable[[], ca.Function], background: bool = True) -> ca.Function:
    """The function ``build()`` would return, as compiled code if cached, keyed by ``parts``.

    Like ``compiled(build())``, but the library is found by ``parts`` -- strings that together
    determine the function exactly: the code that builds it (:func:`code_of`)
    and what it is built from (:func:`model_digest`, sizes) -- with the CasADi version and the
    compiler flags. When the library is cached, ``build`` is not called: no function is built
    nor serialized. Otherwise ``build()`` is returned (and compiled in the background).

    Parameters
    ----------
    name : str
        The function's name (``build()`` must return a function of that name: the library's
        entry point).
    parts : sequence of str
    build : callable
    background : bool
        Start a detached compile when the library is missing (default) or not.
    """
    if not enabled():
        return build()
    lib = cached_library(name, parts)
    ext = _load(lib, name)
    if ext is not None:
        return ext
    fn = build()
    if fn.name() != name:
        raise ValueError(f"cached: build() made function '{fn.name()}', expected '{name}'")
    if background:
        _start_background(fn, lib)
    return fn


def cached_library(name: str, parts: Sequence[str]) -> Path:
    """The library :func:`cached` loads for ``name`` and ``parts`` (whether it exists or not):
    what code that calls the compiled function directly (the trim kernel) opens."""
    h = hashlib.sha256()
    for part in parts:
        h.update(part.encode())
        h.update(b"\0")
    h.update(_platform())
    return cache_dir() / f"{name}-r{h.hexdigest()[:31]}.so"  # "-r": keyed by recipe, not by the function


def cache_now(name: str, parts: Sequence[str], build: Callable[[], ca.Function]) -> int:
    """Compile ``build()`` into :func:`cached_library` ``(name, parts)`` in this process
    (blocking) unless it is there; 0 on success (1: disabled, no compiler, or the compile failed)."""
    if not enabled():
        return 1
    lib = cached_library(name, parts)
    if lib.is_file():
        return 0
    fn = build()
    if fn.name() != name:
        raise ValueError(f"cache_now: build() made function '{fn.name()}', expected '{name}'")
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        src = Path(tmp) / "fn.casadi"
        src.write_text(fn.serialize())
        return _build(src, lib)


def compile_now(fn: ca.Function) -> ca.Function:
    """Compile ``fn`` in this process (blocking) if needed; returns the compiled function, or
    ``fn`` when compiling is disabled or fails."""
    if not enabled():
        return fn
    lib = _library(fn)
    if not lib.is_file():
        with tempfile.TemporaryDirectory() as tmp:
            src = Path(tmp) / "fn.casadi"
            src.write_text(fn.serialize())
            if _build(src, lib) != 0:
                return fn
    return compiled(fn, background=False)


#: The environment of a background compile: one thread, and no compiles of its own (importing
#: the package imports the trim kernel's module, which would start the kernel's compile).
_QUIET_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "SCHEDGEN_COMPILE": "0"}


def _start_background(fn: ca.Function, lib: Path) -> None:
    src = lib.with_suffix(".casadi")

    def write_source() -> None:  # the function, serialized for the compiling process (atomically)
        tmp = src.with_name(f".{src.name}.{os.getpid()}")
        tmp.write_text(fn.serialize())
        os.replace(tmp, src)

    start_detached(lib, lambda lock: [sys.executable, "-m", "schedgen.envelope.compiled", str(src), str(lib), str(lock)],
                   env={**os.environ, **_QUIET_ENV}, prepare=write_source)


def _build(src: Path, lib: Path) -> int:
    """Generate C from a serialized function and compile it into ``lib`` (atomically)."""
    if _compiler() is None:
        return 1
    fn = ca.Function.deserialize(src.read_text())
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        gen = ca.CodeGenerator("fn.c", {"with_header": False})
        gen.add(fn)
        gen.generate(tmp + os.sep)
        return compile_into(Path(tmp) / "fn.c", lib, FLAGS, CACHE_KEEP)


def prune(directory: Path, count: int | None = None, keep: Path | None = None) -> list[Path]:
    """Remove the least recently used libraries of ``directory`` beyond the newest ``count``
    (default :data:`CACHE_KEEP`; never ``keep``), and source or lock files left by compiles that
    died; returns what went (:func:`schedgen.native.prune`)."""
    return _prune(directory, CACHE_KEEP if count is None else count, keep)


if __name__ == "__main__":  # the background compile: python -m schedgen.envelope.compiled SRC LIB LOCK
    _src, _lib, _lock = (Path(a) for a in sys.argv[1:4])
    try:
        with __import__("contextlib").suppress(Exception):
            os.nice(10)
        sys.exit(_build(_src, _lib))
    finally:
        _src.unlink(missing_ok=True)
        _lock.unlink(missing_ok=True)
