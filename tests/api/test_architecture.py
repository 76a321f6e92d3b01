"""The package tree is the architecture: no import cycles, orchestration on top, explicit APIs.

Imports are read from the source (``ast``), not by importing, so a lazy import inside a function
counts just as a module-level one: a cycle hidden that way is still a cycle.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import schedgen

PACKAGE = Path(schedgen.__file__).resolve().parent
#: Modules that exist only so that old import paths keep working.
ALIASES = {"schedgen.pipeline", "schedgen.atmosphere"}
#: Layers allowed to import the orchestration package ``schedgen.run``.
ABOVE_RUN = ("schedgen.run", "schedgen.cli")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


MODULES = _modules()


def _imports(name: str, path: Path, *, module_level_only: bool) -> set[str]:
    """schedgen modules imported by ``name`` (``from pkg import mod`` resolves to ``pkg.mod``)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):  # annotations only: `if TYPE_CHECKING:` imports never run
        if isinstance(node, ast.If) and getattr(node.test, "id", getattr(node.test, "attr", "")) == "TYPE_CHECKING":
            node.body = []
    nodes = tree.body if module_level_only else list(ast.walk(tree))
    out: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("schedgen")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("schedgen"):
            for a in node.names:
                full = f"{node.module}.{a.name}"
                out.add(full if full in MODULES else node.module)
    return {m for m in out if m in MODULES and m != name}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (c := visit(m)):
                return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (c := visit(n)):
            return c
    return None


def _parents(name: str) -> set[str]:
    """Importing ``a.b.c`` runs ``a/__init__`` and ``a.b/__init__`` first."""
    parts = name.split(".")
    return {".".join(parts[:k]) for k in range(1, len(parts))} - {"schedgen"}


def test_no_import_cycles() -> None:
    # every import, module level or inside a function, except the package root's lazy API table
    graph = {}
    for name, path in MODULES.items():
        if name == "schedgen" or name in ALIASES:
            continue
        deps = _imports(name, path, module_level_only=False)
        # importing a.b.c also runs a.b's __init__, unless it is a package the importer lives in
        with_parents = deps.union(*(_parents(d) for d in deps))
        graph[name] = {d for d in with_parents if d in MODULES} - _parents(name) - {name, "schedgen"}
    assert _cycle(graph) is None, f"import cycle: {' -> '.join(_cycle(graph) or [])}"


def test_cycle_detector_finds_a_cycle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_nothing_below_orchestration_imports_it() -> None:
    offenders = []
    for name, path in MODULES.items():
        if name.startswith(ABOVE_RUN) or name in ALIASES or name == "schedgen":
            continue
        bad = {m for m in _imports(name, path, module_level_only=False) if m.startswith("schedgen.run")}
        offenders += [f"{name} imports {m}" for m in sorted(bad)]
    assert not offenders, offenders


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n not in ALIASES and not n.endswith("__main__")))
def test_every_module_declares_its_api(name: str) -> None:
    tree = ast.parse(MODULES[name].read_text())
    declared = any(getattr(t, "id", "") == "__all__"
                   for n in tree.body if isinstance(n, (ast.Assign, ast.AnnAssign))
                   for t in (n.targets if isinstance(n, ast.Assign) else [n.target]))
    is_private = name.rsplit(".", 1)[-1].startswith("_")
    assert declared or is_private or name in ("schedgen.run",), f"{name} has no __all__"


@pytest.mark.parametrize("name", sorted(n for n in MODULES if n not in ALIASES and not n.endswith("__main__")))
def test_all_names_exist(name: str) -> None:
    module = importlib.import_module(name)
    missing = [n for n in getattr(module, "__all__", []) if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ lists undefined names {missing}"


def test_old_import_paths_keep_working() -> None:
    import schedgen.atmosphere
    import schedgen.pipeline
    from schedgen import open_schedule, pipeline
    from schedgen.models import load

    assert open_schedule is importlib.import_module("schedgen.schedule.lookup").open_schedule
    assert pipeline is importlib.import_module("schedgen.run.pipeline")
    assert schedgen.pipeline is pipeline
    assert load is schedgen.load_model
    assert schedgen.atmosphere.density is importlib.import_module("schedgen.models.atmosphere").density
