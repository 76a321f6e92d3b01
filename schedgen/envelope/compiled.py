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

Environment: ``SCHEDGEN_COMPILE`` (``0`` disables), ``SCHEDGEN_CACHE_DIR`` (default
``$XDG_CACHE_HOME/schedgen`` or ``~/.cache/schedgen``), ``CC`` (default ``cc``).
"""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

from schedgen.native import FLAGS, cache_dir, enabled
from schedgen.native import STALE_LOCK_S as _STALE_LOCK_S
from schedgen.native import compiler as _compiler
from schedgen.native import prune as _prune

__all__ = ["CACHE_KEEP", "cache_dir", "compiled", "compile_now", "enabled", "prune"]

#: Compiled libraries kept in the cache (the most recently used).
CACHE_KEEP = 64


def _key(fn: ca.Function) -> str:
    h = hashlib.sha256(fn.serialize().encode())
    h.update(f"|{ca.__version__}|{' '.join(FLAGS)}|{platform.machine()}|{sys.platform}".encode())
    return h.hexdigest()[:32]


def _library(fn: ca.Function) -> Path:
    return cache_dir() / f"{fn.name()}-{_key(fn)}.so"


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
    if lib.is_file():
        try:
            ext = ca.external(fn.name(), str(lib))
        except RuntimeError:  # a damaged or foreign library: rebuild it
            lib.unlink(missing_ok=True)
        else:
            try:
                os.utime(lib)  # recently used: kept by prune()
            except OSError:  # a read-only cache
                pass
            return ext
    if background:
        _start_background(fn, lib)
    return fn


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


def _start_background(fn: ca.Function, lib: Path) -> None:
    try:
        lib.parent.mkdir(parents=True, exist_ok=True)
        lock = lib.with_suffix(".lock")
        if lock.exists() and time.time() - lock.stat().st_mtime > _STALE_LOCK_S:
            lock.unlink(missing_ok=True)
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)  # one compile per library at a time
    except OSError:
        return
    try:
        src = lib.with_suffix(".casadi")
        tmp = src.with_name(f".{src.name}.{os.getpid()}")
        tmp.write_text(fn.serialize())
        os.replace(tmp, src)
        subprocess.Popen(
            [sys.executable, "-m", "schedgen.envelope.compiled", str(src), str(lib), str(lock)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True, env={**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"},
        )
    except OSError:
        lock.unlink(missing_ok=True)
    finally:
        os.close(fd)


def _build(src: Path, lib: Path) -> int:
    """Generate C from a serialized function and compile it into ``lib`` (atomically)."""
    cc = _compiler()
    if cc is None:
        return 1
    fn = ca.Function.deserialize(src.read_text())
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        gen = ca.CodeGenerator("fn.c", {"with_header": False})
        gen.add(fn)
        gen.generate(tmp + os.sep)
        out = Path(tmp) / "fn.so"
        done = subprocess.run([cc, *FLAGS, str(Path(tmp) / "fn.c"), "-o", str(out), "-lm"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if done.returncode != 0 or not out.is_file():
            return 1
        os.replace(out, lib)
    prune(lib.parent, keep=lib)
    return 0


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
