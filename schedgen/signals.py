"""Signals: SIGTERM is handled like Ctrl-C, and worker processes never outlive their parent.

``SIGTERM`` raises :class:`Terminated` (a :class:`KeyboardInterrupt`), so every code path that
keeps finished work on Ctrl-C keeps it on ``kill`` too; the CLI exits 143 for it (130 for Ctrl-C).
:func:`received` tells a genuine interruption apart from a user model that raises
``KeyboardInterrupt`` itself. :func:`worker_init` is the initializer of schedgen's worker
processes: default SIGTERM, and exit as soon as the parent process is gone (Linux
``PR_SET_PDEATHSIG`` plus a polling thread elsewhere), instead of waiting forever for work.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "received", "handle_sigterm", "worker_init"]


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
