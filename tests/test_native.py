"""schedgen.native: the first process that misses a hand-written kernel compiles it while the
others wait, and nothing a machine can throw at that (a compile killed half-way, a compiler
that hangs, a cache that cannot be written) hangs or breaks a run: it falls back to numpy."""

import os
import subprocess
import sys
import time

import pytest

from schedgen import native
from schedgen.analysis.margins import kernel

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler")

SOURCE = "double twice(double x) { return 2.0 * x; }\n"


@pytest.fixture
def src(tmp_path):
    path = tmp_path / "k.c"
    path.write_text(SOURCE)
    return path


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_lock_left_by_a_killed_compile_is_taken_over(src, tmp_path):
    lib = tmp_path / "cache" / "k.so"
    lib.parent.mkdir()
    lib.with_suffix(".lock").write_text(str(_dead_pid()))  # its process is gone
    t = time.monotonic()
    assert native.compile_waiting(src, lib, native.FLAGS, wait_s=30.0)
    assert lib.is_file() and not lib.with_suffix(".lock").exists()
    assert time.monotonic() - t < 20.0  # compiled, not waited out


def test_a_live_compile_is_waited_for_not_repeated(src, tmp_path):
    lib = tmp_path / "cache" / "k.so"
    lib.parent.mkdir()
    lib.with_suffix(".lock").write_text(str(os.getpid()))  # a live holder that never finishes
    t = time.monotonic()
    assert not native.compile_waiting(src, lib, native.FLAGS, wait_s=0.3)
    assert 0.3 <= time.monotonic() - t < 5.0 and not lib.exists()


def test_a_hanging_compiler_is_given_up(src, tmp_path, monkeypatch):
    cc = tmp_path / "slowcc"
    cc.write_text("#!/bin/sh\nsleep 30\n")
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setattr(native, "COMPILE_TIMEOUT_S", 0.5)
    t = time.monotonic()
    assert native.compile_into(src, tmp_path / "k.so", native.FLAGS) == 1
    assert time.monotonic() - t < 10.0


def test_an_unwritable_cache_means_numpy(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    monkeypatch.setenv("SCHEDGEN_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setenv("SCHEDGEN_COMPILE", "1")
    assert kernel.load() is None  # no exception, no library: the margins take numpy
