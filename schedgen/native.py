"""Compiled native code on disk: the cache directory, the compiler and its flags, and pruning.

Shared by :mod:`schedgen.envelope.compiled` (CasADi-generated C of the models),
:mod:`schedgen.analysis.margins.kernel` (the margins' hand-written C) and
:mod:`schedgen.envelope.trim_kernel` (the trim's); casadi-free, so the margins can use it without
importing casadi.

Environment: ``SCHEDGEN_COMPILE`` (``0`` disables), ``SCHEDGEN_CACHE_DIR`` (default
``$XDG_CACHE_HOME/schedgen`` or ``~/.cache/schedgen``), ``CC`` (default ``cc``).
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["CACHE_KEEP", "FLAGS", "STALE_LOCK_S", "cache_dir", "compile_into", "compile_waiting", "compiler", "enabled", "kernel_library", "load_kernel", "prune", "start_detached"]

#: Without fast-math and without floating-point contraction (no fused multiply-add): compiled
#: code performs the source's operations in the source's order.
FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
#: A compile's lock (or left-over source) older than this is taken for one that died.
STALE_LOCK_S = 600.0
#: Compiled libraries kept in the cache (the most recently used).
CACHE_KEEP = 64
#: A compile taking longer is given up (the caller falls back to numpy or CasADi's VM).
COMPILE_TIMEOUT_S = 300.0


def cache_dir() -> Path:
    """Directory of the compiled libraries."""
    env = os.environ.get("SCHEDGEN_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "schedgen"


def compiler() -> str | None:
    """The C compiler (``CC``, default ``cc``) if it is on the path."""
    return shutil.which(os.environ.get("CC", "cc"))


def enabled() -> bool:
    """Whether compiled code is used and built (``SCHEDGEN_COMPILE`` not 0, a compiler present)."""
    return os.environ.get("SCHEDGEN_COMPILE", "1") != "0" and compiler() is not None


def compile_into(source: Path, lib: Path, flags: tuple[str, ...], keep_count: int | None = None) -> int:
    """Compile the C file ``source`` into the shared library ``lib``, atomically (built beside it,
    then renamed), and prune the cache around it; 0 on success, 1 without a compiler or when the
    compile fails."""
    import subprocess  # (imported here: only a build needs them)
    import tempfile

    cc = compiler()
    if cc is None:
        return 1
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        out = Path(tmp) / "lib.so"
        try:  # (bounded: a compiler that hangs must not hang a run waiting for it)
            done = subprocess.run([cc, *flags, str(source), "-o", str(out), "-lm"], check=False,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=COMPILE_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired):
            return 1
        if done.returncode != 0 or not out.is_file():
            return 1
        os.replace(out, lib)
    prune(lib.parent, keep_count, keep=lib)
    return 0


def compile_waiting(source: Path, lib: Path, flags: tuple[str, ...], wait_s: float = 60.0) -> bool:
    """Make sure ``lib`` is built from ``source``, compiling it in this process (blocking) when
    missing; True when ``lib`` is there afterwards.

    One process compiles at a time (the lock of :func:`start_detached`, holding the compiling
    process's id); the others wait for its library, up to ``wait_s``. A lock whose process is
    gone (killed while compiling) or older than :data:`STALE_LOCK_S` is taken over. Used for the
    hand-written kernels, small files that compile in well under a second: every process of a
    machine then takes the same (compiled) path from its first run, so results never differ by
    the path's rounding between a first and a second run."""
    if lib.is_file():
        return True
    if compiler() is None:
        return False
    lock = lib.with_suffix(".lock")
    deadline = time.monotonic() + wait_s
    while True:
        try:
            lib.parent.mkdir(parents=True, exist_ok=True)
            if lock.exists() and (time.time() - lock.stat().st_mtime > STALE_LOCK_S or not _holder_alive(lock)):
                lock.unlink(missing_ok=True)
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:  # another process compiles it: wait for its library
            if lib.is_file():
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
            continue
        except OSError:  # the cache cannot be written
            return False
        try:
            os.write(fd, str(os.getpid()).encode())
            return lib.is_file() or compile_into(source, lib, flags) == 0
        except OSError:
            return False
        finally:
            os.close(fd)
            lock.unlink(missing_ok=True)


def _holder_alive(lock: Path) -> bool:
    """Whether the process whose id a lock holds still runs (True when the lock holds no id yet,
    or one of another machine's or user's processes this one cannot tell)."""
    try:
        text = lock.read_text().strip()
    except OSError:
        return True
    if not text.isdigit():
        return True  # just created, the id not written yet (or a background compile's lock)
    try:
        os.kill(int(text), 0)
    except ProcessLookupError:
        return False
    except OSError:  # (permission: someone else's process)
        return True
    return True


def kernel_library(name: str, source: Path, flags: tuple[str, ...]) -> Path:
    """Where a hand-written kernel ``source`` compiled with ``flags`` is cached:
    ``NAME-<digest>.so``, named by the SHA-256 of the source, the flags and the platform (a
    changed source or flag is another library, never a stale one)."""
    import hashlib
    import platform
    import sys

    h = hashlib.sha256(source.read_bytes())
    h.update(f"|{' '.join(flags)}|{platform.machine()}|{sys.platform}".encode())
    return cache_dir() / f"{name}-{h.hexdigest()[:32]}.so"


def load_kernel(source: Path, lib: Path, flags: tuple[str, ...], bind: Callable[[Any], Any],
                build_missing: bool = True) -> Any:
    """A hand-written kernel's library, loaded with ctypes and given its signatures by ``bind``;
    compiled first from ``source`` (:func:`compile_waiting`) when missing and ``build_missing``.
    None when compiling is disabled, the compile fails, or the library is missing and not
    ``build_missing``. A library that does not load (damaged, foreign) is removed and built once
    more."""
    import ctypes

    if not enabled():
        return None
    for _ in range(2):
        if build_missing and not compile_waiting(source, lib, flags):
            return None
        if not lib.is_file():
            return None
        try:
            out = bind(ctypes.CDLL(str(lib)))
        except (OSError, AttributeError):
            lib.unlink(missing_ok=True)
            continue
        try:
            os.utime(lib)  # recently used: kept by prune()
        except OSError:
            pass
        return out
    return None


def start_detached(lib: Path, args: Callable[[Path], list[str]], env: dict[str, str] | None = None,
                   prepare: Callable[[], None] | None = None) -> None:
    """Start the background compile of ``lib`` unless one holds its lock (a lock older than
    :data:`STALE_LOCK_S` is taken for one that died): ``prepare()``, then the detached process
    ``args(lock)``, which removes the lock when it ends. Silent when the cache cannot be written."""
    try:
        lib.parent.mkdir(parents=True, exist_ok=True)
        lock = lib.with_suffix(".lock")
        if lock.exists() and time.time() - lock.stat().st_mtime > STALE_LOCK_S:
            lock.unlink(missing_ok=True)
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)  # one compile per library at a time
    except OSError:
        return
    import subprocess

    try:
        if prepare is not None:
            prepare()
        subprocess.Popen(args(lock), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True, env=env)
    except OSError:
        lock.unlink(missing_ok=True)
    finally:
        os.close(fd)


def prune(directory: Path, count: int | None = None, keep: Path | None = None) -> list[Path]:
    """Remove the least recently used libraries of ``directory`` beyond the newest ``count``
    (default :data:`CACHE_KEEP`; never ``keep``), and source or lock files left by compiles that
    died; returns what went."""
    count = CACHE_KEEP if count is None else count
    gone: list[Path] = []
    try:
        libs = sorted(directory.glob("*.so"), key=lambda p: p.stat().st_mtime, reverse=True)
        stale = [p for p in (*directory.glob("*.casadi"), *directory.glob("*.lock"))
                 if time.time() - p.stat().st_mtime > STALE_LOCK_S]
    except OSError:
        return gone
    for path in [p for p in libs[count:] if p != keep] + stale:
        try:
            path.unlink()
            gone.append(path)
        except OSError:
            pass
    return gone
