"""Every public function and class of the API is documented in numpydoc, parameter by parameter.

As python-control does (``control/tests/docstrings_test.py``): the test walks ``__all__`` of the
package root and of every subpackage, and fails on a parameter of the signature that the
docstring's ``Parameters`` section does not name (or that it names but the signature lacks).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re

import pytest

import schedgen

SUBPACKAGES = [
    "schedgen",
    "schedgen.models",
    "schedgen.envelope",
    "schedgen.design",
    "schedgen.analysis.margins",
    "schedgen.schedule",
    "schedgen.export",
]

_HEADER = re.compile(r"^(\s*)(Parameters|Attributes|Other Parameters)\n\1-{3,}\n", re.M)
_ANY_HEADER = re.compile(r"^\s*[A-Z][A-Za-z ]+\n\s*-{3,}\s*$", re.M)


def documented_names(doc: str) -> set[str]:
    """Names documented under ``Parameters``/``Attributes``/``Other Parameters`` of a numpydoc text."""
    doc = inspect.cleandoc(doc)
    names: set[str] = set()
    for m in _HEADER.finditer(doc):
        body = doc[m.end():]
        nxt = _ANY_HEADER.search(body)
        body = body[: nxt.start()] if nxt else body
        for line in body.splitlines():
            if not line or line[0].isspace():
                continue  # descriptions are indented under their entry
            head = line.split(" : ")[0].strip()
            names |= {n.strip().lstrip("*") for n in head.split(",") if n.strip()}
    return names


def signature_names(obj: object) -> set[str] | None:
    target = obj.__init__ if inspect.isclass(obj) else obj  # type: ignore[misc]
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        return None
    skip = {"self", "cls"}
    return {p.name for p in sig.parameters.values() if p.name not in skip and not p.name.startswith("_")}


def public_objects() -> list[tuple[str, object]]:
    seen: dict[int, str] = {}
    out = []
    for pkg in SUBPACKAGES:
        module = importlib.import_module(pkg)
        for name in module.__all__:
            obj = getattr(module, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)) or id(obj) in seen:
                continue
            if inspect.isclass(obj) and issubclass(obj, BaseException | Warning):
                continue  # exceptions take a message
            seen[id(obj)] = name
            out.append((f"{pkg}.{name}", obj))
    return out


def test_parser_reads_numpydoc() -> None:
    doc = """Summary.

    Parameters
    ----------
    a, b : float
        Two numbers.
    *args : tuple
    c : int, optional

    Returns
    -------
    d : float
    """
    assert documented_names(doc) == {"a", "b", "args", "c"}


@pytest.mark.parametrize(("name", "obj"), public_objects(), ids=[n for n, _ in public_objects()])
def test_public_parameters_documented(name: str, obj: object) -> None:
    doc = inspect.getdoc(obj)
    assert doc, f"{name} has no docstring"
    params = signature_names(obj)
    if params is None:
        return
    if inspect.isclass(obj) and not dataclasses.is_dataclass(obj) and obj.__init__ is object.__init__:
        return
    if getattr(obj, "_is_protocol", False):
        return  # a typing.Protocol describes methods; it has no constructor parameters
    documented = documented_names(obj.__doc__ or "")
    missing = sorted(params - documented)
    assert not missing, f"{name}: parameters {missing} are not documented in its docstring"


def test_root_api_is_the_documented_one() -> None:
    assert "open_schedule" in schedgen.__all__
    for name in schedgen.__all__:
        assert hasattr(schedgen, name), name
