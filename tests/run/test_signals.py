"""``schedgen.signals.deferred``: signals held over a block are delivered, once, when it ends."""

from __future__ import annotations

import os
import signal
import zipfile

import pytest

from schedgen.signals import Terminated, deferred, handle_sigterm, received


def test_sigterm_inside_the_block_is_raised_at_its_end_not_inside():
    reached_end_of_block = False
    with pytest.raises(Terminated), handle_sigterm():
        with deferred() as caught:
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGTERM)  # twice: delivered once
            assert caught == [signal.SIGTERM, signal.SIGTERM]
            reached_end_of_block = True
        pytest.fail("the held SIGTERM was not delivered when the block ended")
    assert reached_end_of_block


def test_ctrl_c_reaches_the_handler_that_was_in_place(tmp_path):
    # Without schedgen's handlers (Python API use) SIGINT is Python's default: KeyboardInterrupt.
    with pytest.raises(KeyboardInterrupt):
        with deferred(), zipfile.ZipFile(tmp_path / "a.zip", "w") as z, z.open("x", "w") as f:
            f.write(b"0" * 1000)
            os.kill(os.getpid(), signal.SIGINT)
            f.write(b"1" * 1000)
    # the archive was closed normally before the interrupt surfaced (it was not cut half-way)
    with zipfile.ZipFile(tmp_path / "a.zip") as z:
        assert z.read("x") == b"0" * 1000 + b"1" * 1000
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_nothing_held_means_nothing_raised_and_handlers_restored():
    with handle_sigterm():
        before = signal.getsignal(signal.SIGTERM)
        with deferred() as caught:
            pass
        assert caught == [] and not received()
        assert signal.getsignal(signal.SIGTERM) is before
