"""Signals: SIGTERM is handled like Ctrl-C, and worker processes never outlive their parent.

``SIGTERM`` raises :class:`Terminated` (a :class:`KeyboardInterrupt`), so every code path that
keeps finished work on Ctrl-C keeps it on ``kill`` too; the CLI exits 143 for it (130 for Ctrl-C).
:func:`received` tells a genuine interruption apart from a user model that raises
``KeyboardInterrupt`` itself. :func:`deferred` holds both signals over code that must not be
cut half-way (a file being written, the parent's bookkeeping of its worker pool) and delivers
them when it ends. :func:`worker_init` is the initializer of schedgen's worker
processes: default SIGTERM, and exit as soon as the parent process is gone (Linux
``PR_SET_PDEATHSIG`` plus a polling thread elsewhere), instead of waiting forever for work.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "received", "handle_sigterm", "deferred", "worker_init"]


class Terminated(KeyboardInterrupt):
    """The process received SIGTERM."""


_received: list[int] = []


def received() -> bool:
    """True once SIGINT or SIGTERM reached this process (while :func:`handle_sigterm` is active)."""
    return bool(_received)


def _on_term(signum: int, frame: object) -> None:
    _received.append(signum)
    raise Terminated()


def _on_int(signum: int, frame: object) -> None:
    _received.append(signum)
    raise KeyboardInterrupt()


@contextlib.contextmanager
def handle_sigterm() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` and SIGINT :class:`KeyboardInterrupt`
    (both recorded for :func:`received`); the previous handlers are restored afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old_term = signal.signal(signal.SIGTERM, _on_term)
    old_int = signal.getsignal(signal.SIGINT)
    if old_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_int)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if old_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, old_int)
        _received.clear()


@contextlib.contextmanager
def deferred() -> Iterator[list[int]]:
    """Hold SIGINT and SIGTERM for the block; deliver them when it ends.

    An exception raised by a signal handler can land between any two bytecodes: inside a
    ``zipfile`` being written (which then fails on close with an unrelated ``ValueError``) or in
    ``concurrent.futures`` code that holds a lock. Within the block a signal is only recorded, in
    the yielded list, which a loop can poll to stop at a point of its choosing; when the block
    ends the handlers in place before are restored and each recorded signal is raised again
    (:func:`signal.raise_signal`), so it reaches them as if it had arrived then. Outside the
    main thread (where handlers cannot be set) the block runs unprotected.

    Yields
    ------
    list of int
        The signal numbers received so far within the block.
    """
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return

    def hold(signum: int, frame: object) -> None:
        caught.append(signum)

    old = {s: signal.signal(s, hold) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield caught
    finally:
        for s, handler in old.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        for s in dict.fromkeys(caught):
            signal.raise_signal(s)


def _die_with_parent(parent: int) -> None:
    """Linux: have the kernel kill this process when its parent dies; elsewhere poll for it."""
    with contextlib.suppress(Exception):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        import time

        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="schedgen-parent-watch", daemon=True).start()


def worker_init(parent: int) -> None:
    """Initializer of a worker process started by ``parent`` (its pid)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _received.clear()
    _die_with_parent(parent)
