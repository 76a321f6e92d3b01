"""The pydantic-free option parsing (schedgen.cli.fast_params) against typer's own coercion.

Oracle: typer's pydantic ``TypeAdapter`` path (``typer._coercion.build_runtime_param``), run on the
same parameter with the same value. The fast path must give the identical value (type included)
or, where it is not sure, defer -- so the error (or the accepted value) is typer's.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

typer_coercion = pytest.importorskip("typer._coercion")

import typer.main  # noqa: E402

from schedgen.cli import app  # noqa: E402
from schedgen.cli.fast_params import _fast  # noqa: E402

VALUES = {
    "int": ["5", "0", "-3", "+7", "1", "8", "9", "1_000", " 5", "5 ", "1.0", "1.5", "abc", "", "99999999999999999999", 3, 0],
    "float": ["1e4", "500", "-0", ".5", "1.", "1e-3", "+2.5E+3", "nan", "inf", "1_0", " 2", "x", "", 3, 2.5],
    "str": ["abc", "", "-", "a b"],
    "Path": ["a/b.h5", "-", "", ".", "/tmp"],
    "enum": ["linear", "nearest", "cubic", "error", "clamp", "LINEAR", "foo", ""],
    "list": [("a",), ("a", "b"), ()],
    "bool": [True, False],
}


def _kind(param) -> str:
    ann = param.type_descriptor.annotation
    if getattr(ann, "__origin__", None) is list:
        return "list"
    if isinstance(ann, type) and issubclass(ann, __import__("enum").Enum):
        return "enum"
    return ann.__name__


def _outcome(runtime, value, param, ctx):
    try:
        out = runtime.coerce(value, param=param, ctx=ctx)
        return "ok", type(out), repr(out)
    except Exception as exc:  # noqa: BLE001 - the message is what is compared
        return "error", type(exc), str(exc)


def _params():
    group = typer.main.get_command(app)
    for name, command in group.commands.items():
        for param in command.params:
            yield name, command, param


@pytest.mark.parametrize("name,command,param", list(_params()), ids=lambda x: x if isinstance(x, str) else "")
def test_fast_coercion_is_typers(name, command, param):
    fast = _fast(param)
    kind = _kind(param)
    if fast is None:
        pytest.skip(f"{name} {param.name}: {kind} left to typer")
    ctx = typer.main.get_command(app).make_context("schedgen", [], resilient_parsing=True)
    sub = command.context_class(command, parent=ctx, info_name=name)
    slow = typer_coercion.build_runtime_param(param.type_descriptor)
    for value in VALUES[kind]:
        assert _outcome(fast, value, param, sub) == _outcome(slow, value, param, sub), (name, param.name, value)


def test_run_imports_no_pydantic(tmp_path):
    """A command given well-formed options parses them without importing pydantic (~0.1 s)."""
    code = ("import sys\nfrom schedgen.cli import app\n"
            "try:\n    app(['lookup', 'nofile.h5', '--loop', 'pitch', '--altitude', '1e4', '--airspeed', '500', "
            "'--method', 'nearest'])\nexcept SystemExit:\n    pass\n"
            "print('pydantic' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert "nofile.h5" in out.stderr
    assert out.stdout.strip().splitlines()[-1] == "False"
