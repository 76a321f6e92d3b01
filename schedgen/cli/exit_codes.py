"""The exit-code policy of the ``schedgen`` command (documented in the README, tested in
``tests/cli/test_hostile.py``), and the command group that enforces it.

====  ===============================================================================
0     success
1     user error: bad config, bad or damaged file, unwritable output, a model that fails
      to load, out of memory -- always one line ``error: ...`` on stderr
2     usage error: unknown option, missing argument, bad option value (typer/click)
3     requirements not met: ``check`` found failing cells; ``run``/``margins`` (and
      ``simulate``) with ``--strict`` found points that miss the requirement
130   interrupted by Ctrl-C (SIGINT); finished chunks of ``run`` are kept
143   terminated by SIGTERM; same as 130 otherwise
====  ===============================================================================

No other code is ever returned: a user model that calls ``sys.exit(3)`` is a user error (1), and
an unexpected exception is reported in one line (exit 1; ``SCHEDGEN_DEBUG=1`` shows the traceback).
"""

from __future__ import annotations

import os
from typing import Any

import typer
from typer.core import TyperGroup
from typer.exceptions import TyperException

from schedgen.errors import SchedgenError
from schedgen.signals import Terminated, handle_sigterm

__all__ = ["OK", "USER_ERROR", "USAGE_ERROR", "REQUIREMENTS_NOT_MET", "INTERRUPTED", "TERMINATED",
           "interrupted_code", "fail", "SchedgenGroup"]

OK = 0
USER_ERROR = 1
USAGE_ERROR = 2
REQUIREMENTS_NOT_MET = 3
INTERRUPTED = 130
TERMINATED = 143


def interrupted_code(exc: BaseException) -> int:
    """143 for SIGTERM, 130 for Ctrl-C."""
    return TERMINATED if isinstance(exc, Terminated) else INTERRUPTED


def one_line(text: str, limit: int = 2000) -> str:
    """Collapse a message to one line (a user model's exception text may hold newlines) of at most
    ``limit`` characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 5] + " ..."


def fail(exc: BaseException | str, code: int = USER_ERROR) -> None:
    """Print ``error: <message>`` as one line on stderr and exit with ``code``."""
    typer.echo(f"error: {one_line(str(exc))}", err=True)
    raise typer.Exit(code)


class SchedgenGroup(TyperGroup):
    """The ``schedgen`` group: the last line of defence for the exit-code policy.

    Commands report their own errors; whatever escapes them becomes one line here: a
    :class:`SchedgenError` or ``MemoryError`` exit 1, Ctrl-C 130, SIGTERM 143, a ``SystemExit``
    raised by user code (not by typer) exit 1, anything else one ``internal error`` line, exit 1.
    """

    def main(self, *args: Any, **kwargs: Any) -> Any:
        from schedgen.cli.fast_params import install

        install()  # well-formed option values parsed without importing pydantic (typer >= 0.20)
        with handle_sigterm():
            return super().main(*args, **kwargs)

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except (typer.Exit, typer.Abort, TyperException):  # usage errors (2) and explicit exits
            raise
        except SchedgenError as exc:
            fail(exc)
        except KeyboardInterrupt as exc:
            typer.echo("\ninterrupted" + (" (SIGTERM)" if isinstance(exc, Terminated) else ""), err=True)
            raise typer.Exit(interrupted_code(exc)) from None
        except MemoryError:
            fail("out of memory; use a smaller grid (fewer points or fewer axes) or a machine with more memory")
        except BrokenPipeError:  # stdout closed early (schedgen lookup ... | head): typer exits quietly
            raise
        except OSError as exc:
            if exc.filename is None:
                raise_internal(exc)
            # a path the command was given cannot be used (name too long, symlink loop, no
            # permission, I/O error): the user's environment, not a bug
            from schedgen.safe_io import describe_os_error

            fail(f"cannot use '{exc.filename}': {describe_os_error(exc)}")
        except SystemExit as exc:
            # typer raises Exit, never SystemExit, inside a command: this came from user code
            fail(f"user code called sys.exit({exc.code!r}); schedgen stopped")
        except Exception as exc:  # noqa: BLE001 - the policy: never a traceback
            raise_internal(exc)
        return None


def raise_internal(exc: BaseException) -> None:
    """Report an unexpected exception as one ``internal error`` line (exit 1)."""
    if os.environ.get("SCHEDGEN_DEBUG"):
        raise exc
    where = ""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is not None:
        where = f" at {os.path.basename(tb.tb_frame.f_code.co_filename)}:{tb.tb_lineno}"
    fail(f"internal error: {type(exc).__name__}: {exc}{where} (a bug: please report it; "
         "SCHEDGEN_DEBUG=1 shows the traceback)")

