"""The seams between the rooms, checked on the source: no private name crosses a module, no controller
calls SUMO, no sys.path manipulation, one atomic writer, the paper's filter imports nothing of the
improved model, and every command is a module with an entry point."""

from __future__ import annotations

import ast
import tomllib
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
    allowed = {"estimation/files.py", "envs/scenario.py", "envs/arterial.py", "estimation/sim/network.py"}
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
