"""The margins' compiled kernel: mu bounds of 3 x 3 matrices in C (``mu3.c``), loaded with ctypes.

The D-scaling Newton search of :func:`~schedgen.analysis.margins.mu.mu_polish` is sequential per
matrix (a few dozen steps, each a handful of arithmetic on nine complex entries): batched numpy
spends nearly all of it in per-call overhead. ``mu3.c`` is the numpy code of ``mu.py`` for
``q = 3`` transcribed operation for operation, one matrix at a time; the numpy code stays the
reference, the fallback, and the tests' oracle (tests/analysis/test_margin_kernel.py).

The library is built and cached like :mod:`schedgen.envelope.compiled`'s (:mod:`schedgen.native`): in its cache directory,
named by the SHA-256 of the C source, the compiler flags and the platform, and compiled by a
detached background process the first time it is missing (that run, and any run without a C
compiler or with ``SCHEDGEN_COMPILE=0``, uses numpy). Whether the kernel is used is settled once,
when this module is imported, so forked pipeline workers all take the same path as their parent.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from schedgen.native import FLAGS, STALE_LOCK_S, cache_dir, compiler, enabled, prune

__all__ = ["LIB", "SOURCE", "build", "library_path", "load", "mu3_polish", "mu3_upper"]

#: The C source of the kernel.
SOURCE = Path(__file__).with_name("mu3.c")

_dbl = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
_u8 = np.ctypeslib.ndpointer(np.uint8, flags="C_CONTIGUOUS")
_dbl_or_null = ctypes.c_void_p


def library_path() -> Path:
    """Where the compiled kernel is cached (named by the digest of source, flags and platform)."""
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(f"|{' '.join(FLAGS)}|{platform.machine()}|{sys.platform}".encode())
    return cache_dir() / f"margins_mu3-{h.hexdigest()[:32]}.so"


def _bind(lib: ctypes.CDLL) -> ctypes.CDLL:
    lib.mu3_upper.argtypes = [ctypes.c_long, _dbl, _dbl]
    lib.mu3_upper.restype = None
    lib.mu3_polish.argtypes = [ctypes.c_long, _dbl, _dbl_or_null, ctypes.c_int, ctypes.c_double, _dbl_or_null,
                               ctypes.c_int, _dbl, _dbl, _u8]
    lib.mu3_polish.restype = None
    return lib


def load(background: bool = True) -> ctypes.CDLL | None:
    """The kernel library if it is cached (else None, starting a background compile if allowed).

    Parameters
    ----------
    background : bool
        Start a detached compile when the library is missing (default) or not.

    Returns
    -------
    ctypes.CDLL or None
        None when compiling is disabled (``SCHEDGEN_COMPILE=0``, no compiler) or the library is
        not built yet: callers then use numpy.
    """
    if not enabled():
        return None
    lib = library_path()
    if lib.is_file():
        try:
            out = _bind(ctypes.CDLL(str(lib)))
        except (OSError, AttributeError):  # a damaged or foreign library: rebuild it
            lib.unlink(missing_ok=True)
        else:
            try:
                os.utime(lib)  # recently used: kept by prune()
            except OSError:
                pass
            return out
    if background:
        _start_background(lib)
    return None


def build(lib: Path | None = None) -> int:
    """Compile the kernel into ``lib`` (default :func:`library_path`) in this process, atomically;
    returns 0 on success."""
    cc = compiler()
    lib = library_path() if lib is None else lib
    if cc is None:
        return 1
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        out = Path(tmp) / "mu3.so"
        done = subprocess.run([cc, *FLAGS, str(SOURCE), "-o", str(out), "-lm"], check=False,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if done.returncode != 0 or not out.is_file():
            return 1
        os.replace(out, lib)
    prune(lib.parent, keep=lib)
    return 0


def _start_background(lib: Path) -> None:
    try:
        lib.parent.mkdir(parents=True, exist_ok=True)
        lock = lib.with_suffix(".lock")
        if lock.exists() and time.time() - lock.stat().st_mtime > STALE_LOCK_S:
            lock.unlink(missing_ok=True)
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)  # one compile at a time
    except OSError:
        return
    try:
        subprocess.Popen([sys.executable, "-m", "schedgen.analysis.margins.kernel", str(lib), str(lock)],
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    except OSError:
        lock.unlink(missing_ok=True)
    finally:
        os.close(fd)


def _ptr(a: np.ndarray | None) -> int | None:
    return None if a is None else a.ctypes.data


def mu3_upper(lib: ctypes.CDLL, M: np.ndarray) -> np.ndarray:
    """:func:`~schedgen.analysis.margins.mu.mu_upper` of a (K, 3, 3) batch by the kernel."""
    M = np.ascontiguousarray(M, dtype=complex)
    out = np.empty(M.shape[0])
    lib.mu3_upper(M.shape[0], M.view(np.float64).reshape(-1), out)
    return out


def mu3_polish(lib: ctypes.CDLL, M: np.ndarray, iters: int, x0: np.ndarray | None, rtol: float,
               below: np.ndarray | None, restart: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~schedgen.analysis.margins.mu.mu_polish` of a (K, 3, 3) batch by the kernel: bounds,
    scalings and a mask of the matrices the kernel left to numpy (an ill-defined top pair)."""
    M = np.ascontiguousarray(M, dtype=complex)
    K = M.shape[0]
    x0c = None if x0 is None else np.ascontiguousarray(x0, dtype=float)
    bc = None if below is None else np.ascontiguousarray(np.broadcast_to(below, (K,)), dtype=float)
    out, x, ok = np.empty(K), np.empty((K, 3)), np.empty(K, np.uint8)
    lib.mu3_polish(K, M.view(np.float64).reshape(-1), _ptr(x0c), int(iters), float(rtol), _ptr(bc), int(bool(restart)),
                   out, x.reshape(-1), ok)
    return out, x, ok == 0


#: The kernel for this process (None: numpy). Settled at import (module docstring).
LIB: ctypes.CDLL | None = load() if __name__ != "__main__" else None


if __name__ == "__main__":  # the background compile: python -m schedgen.analysis.margins.kernel LIB LOCK
    _lib, _lock = (Path(a) for a in sys.argv[1:3])
    try:
        try:
            os.nice(10)
        except OSError:
            pass
        sys.exit(build(_lib))
    finally:
        _lock.unlink(missing_ok=True)
