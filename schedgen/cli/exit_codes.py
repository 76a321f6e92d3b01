"""The exit-code policy of the ``schedgen`` command (documented in the README, tested in
``tests/cli/test_hostile.py``), and the command group that enforces it.

====  ===============================================================================
0     success
1     user error: bad config, bad or damaged file, unwritable output, a model that fails
      to load, out of memory -- always one line ``error: ...`` on stderr
2     usage error: unknown option, missing argument, bad option value (typer/click)
3     requirements not met: ``check`` found failing cells (or a loop with no cell it could
      check: no pass without a check); ``run``/``margins`` (and
      ``simulate``) with ``--strict`` found points that miss the requirement
130   interrupted by Ctrl-C (SIGINT); finished chunks of ``run`` are kept
143   terminated by SIGTERM; same as 130 otherwise
====  ===============================================================================

No other code is ever returned: a user model that calls ``sys.exit(3)`` is a user error (1), and
an unexpected exception is reported in one line (exit 1; ``SCHEDGEN_DEBUG=1`` shows the traceback).
"""

from __future__ import annotations

import enum
import math
import os
import sys
import typing
from pathlib import Path
from typing import Any

import typer
from typer.core import TyperGroup
from typer.exceptions import TyperException

from schedgen.errors import SchedgenError
from schedgen.signals import Terminated, handle_sigterm

__all__ = ["Quiet", "OK", "USER_ERROR", "USAGE_ERROR", "REQUIREMENTS_NOT_MET", "INTERRUPTED", "TERMINATED",
           "interrupted_code", "fail", "OptionValueError", "option_number", "SchedgenGroup"]

#: The ``--quiet`` / ``-q`` option of every command that writes a file: nothing but errors on the
#: terminal (no progress, summaries, tables, notes or ``wrote`` lines); the exit code tells the
#: outcome (3 with ``--strict`` or from ``check`` still says why on one line).
Quiet = typing.Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors (no progress, summaries, "
                                            "tables or notes); the exit code tells the outcome.")]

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


class OptionValueError(SchedgenError):
    """A command-line option value schedgen parses itself (``--at NAME=VALUE``, ``--histories``,
    a non-finite ``--altitude``) is malformed: a usage error (exit 2), like those typer finds."""


def fail(exc: BaseException | str, code: int = USER_ERROR) -> None:
    """Print ``error: <message>`` as one line on stderr and exit with ``code`` (always
    :data:`USAGE_ERROR` for an :class:`OptionValueError`)."""
    if isinstance(exc, OptionValueError):
        code = USAGE_ERROR
    typer.echo(f"error: {one_line(str(exc))}", err=True)
    raise typer.Exit(code)


def option_number(text: str, where: str) -> float:
    """``text`` of the option ``where`` as a finite float, or an :class:`OptionValueError` naming
    the option, the value and what was expected (``0x10``, ``nan``, ``inf``, ``1e999`` refused).

    Parameters
    ----------
    text : str
        The value as given on the command line.
    where : str
        The option, as the error line names it (``"lookup: --at altitude"``).
    """
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise OptionValueError(f"{where}: got {text!r}, expected a finite number")
    return value


# recent typer vendors click as typer._click; older typer uses click itself
try:
    from typer._click import exceptions as _click
except ImportError:  # pragma: no cover - older typer
    import click as _click


def _given(param: Any, argv: list[str]) -> str | None:
    """The text given on the command line for ``param`` (its last occurrence), if found."""
    found = None
    opts = [*getattr(param, "opts", []), *getattr(param, "secondary_opts", [])]
    for i, token in enumerate(argv):
        for opt in opts:
            if token == opt and i + 1 < len(argv):
                found = argv[i + 1]
            elif opt.startswith("--") and token.startswith(opt + "="):
                found = token[len(opt) + 1:]
            elif not opt.startswith("--") and token.startswith(opt) and len(token) > len(opt):
                found = token[len(opt):]
    return found


def _expected(param: Any, message: str) -> str:
    """What ``param`` accepts, in words (``an integer from 1 to 8``, ``one of [...]``)."""
    desc = getattr(param, "type_descriptor", None)
    kind = getattr(desc, "annotation", None) if desc is not None else None
    if kind is None:  # older typer: a click type
        kind = {"integer": int, "integer range": int, "float": float, "float range": float}.get(
            getattr(getattr(param, "type", None), "name", ""))
    lo, hi = getattr(param, "min", None), getattr(param, "max", None)
    if kind in (int, float):
        what = "an integer" if kind is int else "a finite number"
        if lo is not None and hi is not None:
            return f"{what} from {lo} to {hi}"
        return what + (f" >= {lo}" if lo is not None else "") + (f" <= {hi}" if hi is not None else "")
    if isinstance(kind, type) and issubclass(kind, enum.Enum):
        return f"one of {[str(m.value) for m in kind]}"
    return message[0].lower() + message[1:] if message else "a valid value"


#: The raw arguments of the running ``schedgen`` command (set by :class:`SchedgenGroup`).
ARGV: list[str] = []


class _Opts:
    def __init__(self, opts: tuple[str, ...]) -> None:
        self.opts, self.secondary_opts = list(opts), []


def as_typed(value: Any, opts: tuple[str, ...] = ("-o", "--output")) -> Any:
    """An output option ``value`` (a Path) as it was typed when the text ends with '/': pathlib
    drops the slash, so '-o results/' would write a file named 'results' (checked by
    :func:`schedgen.safe_io.check_output`, which refuses such a name for a file)."""
    text = _given(_Opts(opts), ARGV)
    if text is not None and text.endswith(("/", os.sep)) and Path(text) == Path(value):
        return text
    return value


def usage_line(exc: Any, argv: list[str]) -> str:
    """One line for a click/typer usage error: for a bad option value the option, the value and
    what it accepts (``--altitude: got '0x10', expected a finite number``); otherwise click's
    message; with the command's ``--help`` hint."""
    ctx = getattr(exc, "ctx", None)
    hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
    param = getattr(exc, "param", None)
    if isinstance(exc, _click.BadParameter) and not isinstance(exc, _click.MissingParameter) and param is not None:
        name = param.name if getattr(param, "param_type_name", "") == "argument" else \
            " / ".join([*param.opts, *param.secondary_opts])
        value = _given(param, argv)
        got = f"got {value!r}, " if value is not None else "got an invalid value, "
        return f"{name}: {got}expected {_expected(param, exc.message)}{hint}"
    return exc.format_message() + hint


def exit_now(code: Any) -> None:
    """End the process with exit status ``code`` as the interpreter would after ``SystemExit``
    -- exit handlers run, standard streams flushed -- but without its final teardown, which
    frees every module and object one by one (~20-30 ms after a run: casadi, numpy, h5py) for an
    address space the system reclaims anyway.

    Returns (and the caller lets the interpreter exit as usual) whenever that would not be the
    same: another thread still running or a thread exit hook registered (``concurrent.futures``
    joins its workers there), a status that is not an integer, a stream that cannot be flushed.
    """
    import threading

    if code is None:
        code = 0
    if isinstance(code, bool) or not isinstance(code, int) or threading.active_count() > 1 \
            or getattr(threading, "_threading_atexits", None):
        return
    import atexit

    atexit._run_exitfuncs()  # noqa: SLF001 - what Py_Finalize runs first (and then clears)
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except (OSError, ValueError):  # a closed pipe (| head): the interpreter reports it as usual
        return
    os._exit(code & 0xFF if code >= 0 else code % 256)


class SchedgenGroup(TyperGroup):
    """The ``schedgen`` group: the last line of defence for the exit-code policy.

    Commands report their own errors; whatever escapes them becomes one line here: a
    :class:`SchedgenError` or ``MemoryError`` exit 1, Ctrl-C 130, SIGTERM 143, a ``SystemExit``
    raised by user code (not by typer) exit 1, anything else one ``internal error`` line, exit 1.
    """

    def main(self, args: Any = None, *rest: Any, **kwargs: Any) -> Any:
        from schedgen.cli.fast_params import install

        install()  # well-formed option values parsed without importing pydantic (typer >= 0.20)
        # the raw arguments: a bad option value's error line quotes the value given
        self._argv = [str(a) for a in (sys.argv[1:] if args is None else args)]
        ARGV[:] = self._argv
        try:
            with handle_sigterm():
                return super().main(args, *rest, **kwargs)
        except SystemExit as exc:
            if args is None:  # the process's own command line (the console script, python -m)
                exit_now(exc.code)
            raise

    def _usage_error(self, exc: Any) -> None:
        """A usage error as one ``error:`` line, exit 2 (click printed usage, hint and message
        on three lines); ``schedgen`` alone still prints the help."""
        if type(exc).__name__ == "NoArgsIsHelpError":
            raise exc
        fail(usage_line(exc, getattr(self, "_argv", [])), USAGE_ERROR)

    def make_context(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().make_context(*args, **kwargs)
        except _click.UsageError as exc:  # an unknown option of schedgen itself
            self._usage_error(exc)
            raise  # pragma: no cover - _usage_error exits

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except _click.UsageError as exc:  # unknown command or option, missing or bad value
            self._usage_error(exc)
        except (typer.Exit, typer.Abort, TyperException):  # explicit exits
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

