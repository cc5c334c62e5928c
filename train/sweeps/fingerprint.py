"""The fingerprint of the code a sweep's cell runs: what :attr:`train.sweeps.cells.Cell.key` hashes besides the cell's
configuration, so that changed code makes new cells instead of reusing results it did not compute.

A cell's result depends on :func:`train.sweeps.cells.run_cell` and everything it imports of the project. The
fingerprint is the project's version and a sha256 over the source of those modules: the modules of the packages
``envs``, ``estimation``, ``agents`` and ``train`` reachable from ``train.sweeps.cells`` by their ``import``
statements (those inside functions too, read from the source with :mod:`ast`, nothing imported), each package's
``__init__.py`` on the way, and the data files of those packages (``estimation/data/``), except :data:`UNHASHED`
(the env's pictures and window). Modules a cell never imports (the commands, the report, the sweep runner and its
summary, the benchmarks) and the docs are not in it, so editing them keeps every stored cell; a comment or a
docstring changed in a module that is in it makes new cells (the hash is of the text, not of what it does).
Installed libraries (SUMO, torch, stable-baselines3) are not in it: their versions are in a training run's
``config.json``.
"""

from __future__ import annotations

import ast
import functools
import hashlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("envs", "estimation", "agents", "train")
ENTRY = "train.sweeps.cells"
# modules a cell imports whose changes change none of its numbers: the env's pictures and window (the tests
# check that the frames, the window and sumo-gui leave every observation, reward and info as they were)
UNHASHED = ("envs/render.py", "envs/window.py")


def module_file(root: Path, module: str) -> Path | None:
    """The source file of a project module (``a.b`` is ``a/b.py`` or ``a/b/__init__.py``), or ``None``.

    :param root: the project's folder.
    :param module: the dotted name.
    """
    base = root.joinpath(*module.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def imported_modules(root: Path, module: str, path: Path) -> set[str]:
    """The project modules ``path`` (the source of ``module``) imports, wherever the ``import`` statement is.

    :param root: the project's folder.
    :param module: the module's dotted name.
    :param path: its source file.
    """
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            # "from a import b": b is a submodule of a, or a name a defines
            names = [target] + [f"{target}.{alias.name}" for alias in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] in PACKAGES and module_file(root, name) is not None:
                out.add(name)
    return out


def closure(root: Path = ROOT, entry: str = ENTRY) -> list[Path]:
    """The source files of ``entry`` and of every project module it reaches by imports (and the packages'
    ``__init__.py`` on the way: importing ``a.b`` runs ``a/__init__.py``), sorted, without :data:`UNHASHED`.

    :param root: the project's folder.
    :param entry: the dotted name of the module to start from.
    """
    seen: set[str] = set()
    todo = [entry]
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        parts = module.split(".")
        todo += [".".join(parts[:k]) for k in range(1, len(parts))]  # its packages
        path = module_file(root, module)
        if path is not None:
            todo += sorted(imported_modules(root, module, path) - seen)
    files = {module_file(root, m) for m in seen}
    return sorted((p for p in files if p is not None and p.relative_to(root).as_posix() not in UNHASHED),
                  key=lambda p: p.relative_to(root).as_posix())


def data_files(root: Path, files: list[Path]) -> list[Path]:
    """The data files (``<package>/data/*``) of the top-level packages among ``files``."""
    packages = sorted({p.relative_to(root).parts[0] for p in files})
    return sorted(f for pkg in packages for f in (root / pkg / "data").glob("*") if f.is_file())


def source_hash(root: Path = ROOT, entry: str = ENTRY) -> str:
    """sha256 (16 hex digits) of the paths and contents of :func:`closure`'s files and their packages' data files.

    :param root: the project's folder.
    :param entry: the module a cell runs.
    """
    files = closure(root, entry)
    digest = hashlib.sha256()
    for path in files + data_files(root, files):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def project_version(root: Path = ROOT) -> str:
    """The project's version: ``pyproject.toml``'s in a checkout, else the installed package's."""
    pyproject = root / "pyproject.toml"
    if pyproject.is_file():
        import tomllib

        version = tomllib.loads(pyproject.read_text()).get("project", {}).get("version")
        if version:
            return str(version)
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("probecount")
    except PackageNotFoundError:
        return "unknown"


@functools.cache
def code_fingerprint() -> dict[str, str]:
    """``{"version": the project's version, "source": source_hash()}`` of the code this process runs (computed once
    per process, from the files as they are then)."""
    return {"version": project_version(), "source": source_hash()}
