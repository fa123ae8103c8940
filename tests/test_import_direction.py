"""Dependencies point one way: no import cycles (lazy imports included), and only the command
line imports ``hopper.commands``."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _modules() -> dict[str, Path]:
    out = {}
    for path in (SRC / "hopper").rglob("*.py"):
        name = ".".join(path.relative_to(SRC).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = path
    return out


def _dynamic_target(node: ast.Call) -> str | None:
    """The module named by ``importlib.import_module(...)`` or ``__import__(...)``: the string,
    or the constant head of an f-string up to its last dot (``f"hopper.commands.{x}"`` names
    ``hopper.commands``)."""
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
    if name not in ("import_module", "__import__") or not node.args:
        return None
    arg = node.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    if isinstance(arg, ast.JoinedStr) and arg.values:
        head = arg.values[0]
        if isinstance(head, ast.Constant) and isinstance(head.value, str) and "." in head.value:
            return head.value.rsplit(".", 1)[0]
    return None


def _parents(module: str) -> set[str]:
    parts = module.split(".")
    return {".".join(parts[:k]) for k in range(1, len(parts))}


def _imports(name: str, path: Path, known: set[str], text: str | None = None) -> set[str]:
    """Every module of the package that ``name`` imports anywhere in its file: at the top, inside
    functions (lazy), by ``importlib``, and the packages that importing a submodule runs (the
    ``__init__`` of ``a.b`` for ``import a.b.c``, unless ``name`` itself lies inside ``a.b``)."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(text if text is not None else path.read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module or ""
            found.add(module)
            found |= {f"{module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Call):
            target = _dynamic_target(node)
            if target is not None:
                found.add(target)
    own = _parents(name) | {name}
    found |= {p for m in list(found) for p in _parents(m)} - own
    return {m for m in found if m in known and m != name}


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: _imports(m, p, set(mods)) for m, p in mods.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles() -> None:
    assert _cycles(_graph()) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_only_the_command_line_imports_the_commands() -> None:
    graph = _graph()
    offenders = {
        m: sorted(d for d in deps if d.startswith("hopper.commands"))
        for m, deps in graph.items()
        if m != "hopper.cli" and not m.startswith("hopper.commands")
    }
    assert {m: d for m, d in offenders.items() if d} == {}


def test_the_import_finder_sees_every_kind_of_import() -> None:
    known = {"hopper", "hopper.a", "hopper.a.x", "hopper.b", "hopper.c", "hopper.commands",
             "hopper.commands.y", "hopper.d"}  # fmt: skip
    text = """
import importlib
from hopper.a.x import f
from . import b


def lazy():
    from hopper.c import g
    importlib.import_module(f"hopper.commands.{g}")
    return __import__("hopper.d")
"""
    found = _imports("hopper.m", SRC / "hopper" / "m.py", known, text)
    # hopper.a: importing hopper.a.x runs the package's __init__ first.
    assert found == {"hopper", "hopper.a", "hopper.a.x", "hopper.b", "hopper.c",
                     "hopper.commands", "hopper.d"}  # fmt: skip
    # The packages a module lies in are not imports of it (they are being imported already),
    # unless it names them.
    inner = SRC / "hopper" / "a" / "x.py"
    assert _imports("hopper.a.x", inner, known | {"hopper.a.w"}, "import hopper.a.w") == {
        "hopper.a.w"
    }
    assert _imports("hopper.a.x", inner, known, "from hopper.a import z") == {"hopper.a"}


def test_only_the_command_line_imports_the_commands_even_lazily() -> None:
    """``hopper.__main__`` goes through ``hopper.cli``; no other module names the commands."""
    graph = _graph()
    assert graph["hopper.__main__"] == {"hopper.cli"}
    assert "hopper.commands" in graph["hopper.cli"]


ROOT = SRC.parent
#: Files outside src/ that may import the commands: none.
COMMAND_IMPORT_EXCEPTIONS: set[str] = set()


def test_scripts_and_benchmarks_use_the_library_not_the_commands() -> None:
    known = set(_modules())
    offenders = {}
    for folder in ("scripts", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel in COMMAND_IMPORT_EXCEPTIONS:
                continue
            deps = _imports(f"{folder}.{path.stem}", path, known)
            bad = sorted(d for d in deps if d.startswith("hopper.commands"))
            if bad:
                offenders[rel] = bad
    assert offenders == {}


def test_commands_share_helpers_only_through_common_and_options() -> None:
    """A command module imports no other command's module (shared CLI helpers live in
    :mod:`hopper.commands.common` and :mod:`hopper.commands.options`)."""
    shared = {"hopper.commands", "hopper.commands.common", "hopper.commands.options"}
    graph = _graph()
    offenders = {
        m: sorted(d for d in deps if d.startswith("hopper.commands.") and d not in shared)
        for m, deps in graph.items()
        if m.startswith("hopper.commands.") and m not in shared
    }
    assert {m: d for m, d in offenders.items() if d} == {}
