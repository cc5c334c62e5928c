"""The seams between the rooms, checked on the source: no private name crosses a module, no controller
calls SUMO, no sys.path manipulation, one atomic writer, the paper's filter imports nothing of the
improved model, no import cycle inside a package, and every command is a module with an entry point."""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("estimation", "envs", "agents", "train", "benchmarks")


def sources(*folders: str) -> list[Path]:
    return sorted(p for folder in folders for p in (ROOT / folder).rglob("*.py"))


def tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def test_no_private_name_is_imported_across_modules():
    found = []
    for path in sources(*PACKAGES, "tests"):
        for node in ast.walk(tree(path)):
            if isinstance(node, ast.ImportFrom) and node.module != "__future__":
                found += [f"{path.relative_to(ROOT)}: {node.module}.{a.name}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]
    assert found == []


def test_no_sys_path_manipulation():
    found = []
    for path in sources(*PACKAGES):
        for node in ast.walk(tree(path)):
            if isinstance(node, ast.Attribute) and node.attr == "path" and isinstance(node.value, ast.Name) \
                    and node.value.id == "sys":
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert found == []


SUMO_NAMES = {"sumo_api", "trafficlight", "vehicle", "simulation", "setProgramLogic", "libsumo", "traci", "_sim"}


def test_no_controller_calls_sumo():
    found = []
    for path in sources("agents"):
        for node in ast.walk(tree(path)):
            name = node.attr if isinstance(node, ast.Attribute) else node.id if isinstance(node, ast.Name) else None
            if name in SUMO_NAMES:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name}")
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                found += [f"{path.relative_to(ROOT)}:{node.lineno}: import {m}" for m in mods
                          if m.split(".")[0] in ("libsumo", "traci", "sumolib", "envs")]
    assert found == []


def test_files_are_renamed_into_place_only_by_the_atomic_writer():
    """estimation/files.py renames files; the three netconvert builds rename their finished build folder."""
    allowed = {"estimation/files.py", "envs/scenario.py", "envs/arterial.py", "estimation/sim/approach.py"}
    found = []
    for path in sources(*PACKAGES):
        for node in ast.walk(tree(path)):
            if isinstance(node, ast.Attribute) and node.attr in ("replace", "rename") and isinstance(node.value, ast.Name) \
                    and node.value.id == "os" and str(path.relative_to(ROOT)) not in allowed:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert found == []


def runtime_imports(path: Path) -> set[str]:
    """Modules a file imports when it runs (imports under ``if TYPE_CHECKING:`` left out)."""
    out = set()
    module = tree(path)
    typing_only = {id(n) for node in ast.walk(module) if isinstance(node, ast.If)
                   and getattr(node.test, "id", None) == "TYPE_CHECKING" for n in ast.walk(node)}
    for node in ast.walk(module):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_the_papers_filter_depends_on_nothing_of_the_project_and_the_improved_model_only_on_it():
    assert {m for m in runtime_imports(ROOT / "estimation/kalman.py") if m.startswith("estimation")} == set()
    for path in sources("estimation/improved"):
        deps = {m for m in runtime_imports(path) if m.startswith("estimation")}
        assert deps <= {"estimation.kalman", "estimation.counting", "estimation.checks", "estimation.improved.measurements",
                        "estimation.improved.streaming", "estimation.improved.batch"}, (path, deps)


# -- import cycles -------------------------------------------------------------------------------------------------
ACYCLIC_PACKAGES = ("estimation", "envs", "agents", "train")  # packages whose modules import one another without a cycle


def module_names(root: Path, package: str) -> dict[str, Path]:
    """Every module of ``package`` (a folder under ``root``) by its dotted name; a package is its ``__init__.py``."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imported_names(path: Path, name: str) -> Iterator[str]:
    """The dotted names every import statement of a module reaches: at module level, under ``if TYPE_CHECKING:``
    and inside functions alike. ``from a import b`` gives ``a.b`` (a module ``b`` of package ``a``, or a name
    ``b`` of module ``a``); relative imports are resolved against the module ``name``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree(path)):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            yield from (f"{base}.{a.name}" if a.name != "*" else base for a in node.names)


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Which modules of ``package`` each of its modules imports (see :func:`imported_names`): a dotted name is the
    longest module of the package it starts with (``pkg.mod.func`` is ``pkg.mod``; ``pkg.Name`` is the package's
    ``__init__``). A module's own parent packages, which Python imports first, are not edges of the graph."""
    modules = module_names(root, package)
    graph = {}
    for name, path in modules.items():
        deps = set()
        for dotted in imported_names(path, name):
            parts = dotted.split(".")
            target = next((".".join(parts[:i]) for i in range(len(parts), 0, -1) if ".".join(parts[:i]) in modules),
                          None)
            if target is not None and target != name:
                deps.add(target)
        graph[name] = deps
    return graph


def import_groups(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of two or more modules (Tarjan): every module of one is imported, through the
    others, by every other."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while not group or group[-1] != v:
                group.append(stack.pop())
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(groups)


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One import cycle through each of :func:`import_groups`: ``[a, b, ..., a]``."""
    return [cycle_through(graph, group) for group in import_groups(graph)]


def cycle_through(graph: dict[str, set[str]], group: list[str]) -> list[str]:
    """One import cycle from the first module of a strongly connected ``group`` back to it (breadth first)."""
    start, members = group[0], set(group)
    came: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & members):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(came[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if w not in came:
                    came[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"not a cycle: {group}")


@pytest.mark.parametrize("package", ACYCLIC_PACKAGES)
def test_no_import_cycle_inside_the_package(package):
    graph = import_graph(ROOT, package)
    assert import_cycles(graph) == [], f"modules that import one another: {import_groups(graph)}"


def test_the_filter_configuration_imports_no_model():
    """Each model checks its own parameters, so ``FilterConfig`` needs none of them (TYPE_CHECKING imports too)."""
    assert import_graph(ROOT, "estimation")["estimation.config"] <= {"estimation.checks"}


def test_the_cycle_checker_sees_every_kind_of_import(tmp_path):
    """A cycle made by each import form is found; parent packages and outside modules are not edges."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "from pkg.a import A\n",
        "a.py": "import os\nfrom typing import TYPE_CHECKING\nA = 1\nif TYPE_CHECKING:\n    from pkg.sub import b\n",
        "sub/__init__.py": "",
        "sub/b.py": "def f():\n    from . import c\n",
        "sub/c.py": "from ..d import D\n",
        "d.py": "import pkg.a as a\nD = 2\n",
        "e.py": "from pkg import A\n",  # the package's __init__: no cycle, nothing imports e
    }
    for name, text in files.items():
        (pkg / name).write_text(text)
    graph = import_graph(tmp_path, "pkg")
    assert graph["pkg.a"] == {"pkg.sub.b"} and graph["pkg.sub.b"] == {"pkg.sub.c"}
    assert graph["pkg.sub.c"] == {"pkg.d"} and graph["pkg.e"] == {"pkg"} and graph["pkg.sub"] == set()
    assert import_cycles(graph) == [["pkg.a", "pkg.sub.b", "pkg.sub.c", "pkg.d", "pkg.a"]]
    (pkg / "a.py").write_text("A = 1\n")
    assert import_cycles(import_graph(tmp_path, "pkg")) == []


COMMANDS = {"probecount-estimate": "estimation.__main__", "probecount-reproduce": "estimation.reproduce",
            "probecount-sim": "estimation.sim.__main__", "probecount-train": "train.ppo",
            "probecount-dqn": "train.dqn",
            "probecount-evaluate": "train.evaluate", "probecount-compare": "train.compare",
            "probecount-trace": "train.trace", "probecount-accuracy": "train.accuracy",
            "probecount-headways": "train.headways", "probecount-sweep": "train.sweep",
            "probecount-tune": "train.tune", "probecount-greens": "train.greens"}


@pytest.mark.parametrize("script,module", sorted(COMMANDS.items()))
def test_every_command_is_an_entry_point_with_main(script, module):
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts[script] == f"{module}:main"
    mains = [n for n in tree(ROOT / (module.replace(".", "/") + ".py")).body
             if isinstance(n, ast.FunctionDef) and n.name == "main"]
    assert len(mains) == 1 and mains[0].args.args[0].arg == "argv"


def test_pyproject_license_is_an_spdx_expression():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT"


def test_no_class_borrows_another_classes_methods():
    """A class body never takes a function from another class (``name = Other.method``), nor forwards unknown
    attributes through ``__getattr__``: shared behaviour lives in one object that both use."""
    found = []
    for path in sources(*PACKAGES):
        module = tree(path)
        modules = {(a.asname or a.name).split(".")[0] for n in ast.walk(module) if isinstance(n, ast.Import)
                   for a in n.names}
        for node in ast.walk(module):
            if not isinstance(node, ast.ClassDef):
                continue
            for item in node.body:
                if isinstance(item, ast.Assign) and isinstance(item.value, ast.Attribute) \
                        and isinstance(item.value.value, ast.Name) and item.value.value.id not in modules:
                    found.append(f"{path.relative_to(ROOT)}:{item.lineno}: {node.name} takes "
                                 f"{item.value.value.id}.{item.value.attr}")
                if isinstance(item, ast.FunctionDef) and item.name == "__getattr__":
                    found.append(f"{path.relative_to(ROOT)}:{item.lineno}: {node.name}.__getattr__")
    assert found == []


def test_no_file_of_the_environment_is_over_400_lines():
    long = {str(p.relative_to(ROOT)): n for p in sources("envs") if (n := len(p.read_text().splitlines())) > 400}
    assert long == {}
