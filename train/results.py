"""The registry of committed results: every file under ``results/`` with the command that makes it
(``results/index.toml``), the runner that makes them again, and ``results/README.md``, generated from the
registry (``python -m train.report --readme``).

An entry of ``results/index.toml``::

    [[result]]
    name = "resco-cologne1"                      # what `python -m train.report NAME` runs
    command = "python -m train.sweep train/specs/resco-cologne1.toml --workers 1 --json"
    stdout = "results/resco/cologne1.json"       # the command's stdout is this file (else it writes `files` itself)
    files = ["results/resco/cologne1.json"]      # what the command writes, under results/
    docs = ["docs/resco.md"]                      # the docs that quote it (docs/numbers.toml ties the numbers)
    cost = "10 min on 2 cores"
    kind = "study"                                # or "timing" (a speed measurement) or "external" (needs a checkout
                                                  # outside this repository): `all` leaves both out

``command`` may be a list of commands, run in turn, their outputs gathered (each one's JSON lines, in order).
A command's leading ``python`` is this interpreter. ``stdout`` that ends in ``.json`` is stored indented: one JSON
object as it is, several lines of JSON (one object per line) as a list; lines that start no JSON value are left out. A ``timing`` result measures this
machine's speed: the docs quote one measurement, so ``all`` does not run it again (name it to). An ``external``
result runs code outside this repository (RESCO's own agents, from a checkout of RESCO and a venv of its own, as its
``cost`` says), so ``all`` leaves it out too; named, it runs once that code is in place.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from estimation.checks import InputError
from estimation.files import write_text

ROOT = Path(__file__).resolve().parent.parent
INDEX = Path("results") / "index.toml"
README = Path("results") / "README.md"
KINDS = ("study", "timing", "external")
# committed under results/ without a command of their own: the policies the comparison trains and reuses
UNREGISTERED = ("results/models/",)


@dataclass(frozen=True)
class Result:
    """One registered result.

    :param name: its name on the command line.
    :param commands: the commands that make it, in turn (run from the checkout's root; shell syntax, no shell).
    :param files: the files it writes, relative to the root.
    :param stdout: the file the command's standard output is written to, or ``""``.
    :param docs: the docs that quote it.
    :param cost: how long it takes, as measured.
    :param kind: ``study``, ``timing`` or ``external`` (its cost says what it needs outside the repository).
    :param note: what else to know (what it needs installed, what it cannot reproduce).
    """

    name: str
    commands: tuple[str, ...]
    files: tuple[str, ...]
    stdout: str = ""
    docs: tuple[str, ...] = ()
    cost: str = ""
    kind: str = "study"
    note: str = ""



def argv(command: str) -> list[str]:
    """A command as arguments, its leading ``python`` this interpreter."""
    args = shlex.split(command)
    return [sys.executable, *args[1:]] if args and args[0] == "python" else args


def load(root: Path = ROOT) -> list[Result]:
    """The registry, in file order; a malformed entry raises :class:`InputError`.

    :param root: the checkout.
    """
    path = root / INDEX
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{INDEX}: {exc}") from None
    out, seen = [], set()
    for i, entry in enumerate(data.get("result", [])):
        where = f"{INDEX}, result {i + 1}"
        unknown = set(entry) - {"name", "command", "files", "stdout", "docs", "cost", "kind", "note"}
        if unknown or not {"name", "command", "files"} <= set(entry):
            raise InputError(f"{where}: needs name, command and files; unknown keys {sorted(unknown)}")
        commands = entry["command"]
        if isinstance(commands, str):
            commands = [commands]
        if not commands or not all(isinstance(c, str) and c.strip() for c in commands):
            raise InputError(f"{where}: command is a command or a list of them")
        r = Result(entry["name"], tuple(commands), tuple(entry["files"]), entry.get("stdout", ""),
                   tuple(entry.get("docs", ())), entry.get("cost", ""), entry.get("kind", "study"),
                   entry.get("note", ""))
        if r.name in seen or r.name == "all":
            raise InputError(f"{where}: the name {r.name!r} is taken")
        if r.kind not in KINDS:
            raise InputError(f"{where}: kind must be one of {', '.join(KINDS)}, got {r.kind!r}")
        if r.stdout and r.stdout not in r.files:
            raise InputError(f"{where}: stdout {r.stdout} is not among its files")
        seen.add(r.name)
        out.append(r)
    return out


def select(results: list[Result], names: list[str]) -> list[Result]:
    """The results named (``all``: every ``study`` result), in registry order; an unknown name is an
    :class:`InputError`."""
    known = {r.name: r for r in results}
    for name in names:
        if name != "all" and name not in known:
            raise InputError(f"unknown result {name!r} (python -m train.report --list names them)")
    return [r for r in results if r.name in names or ("all" in names and r.kind == "study")]


def stored(text: str, path: str) -> str:
    """A command's standard output as the file stores it (JSON indented, JSON lines as one list)."""
    if not path.endswith(".json"):
        return text
    try:  # a line that does not start a JSON value is a message (SUMO's), not output
        objects = [json.loads(line) for line in text.splitlines() if line.lstrip()[:1] in ("{", "[")]
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: the command printed a line that is not JSON ({exc})") from None
    if not objects:
        raise InputError(f"{path}: the command printed no JSON")
    return json.dumps(objects[0] if len(objects) == 1 else objects, indent=1) + "\n"


def run(result: Result, root: Path = ROOT, log: Any = print) -> None:
    """Run a result's command from ``root``; its standard output goes to ``stdout`` when it has one (written
    only if the command succeeds). A failed command raises :class:`InputError`."""
    out = []
    for command in result.commands:
        log(f"[{result.name}] {command}" + (f" >> {result.stdout}" if result.stdout else ""))
        proc = subprocess.run(argv(command), cwd=root, stdout=subprocess.PIPE if result.stdout else None, text=True)
        if proc.returncode != 0:
            raise InputError(f"{result.name}: `{command}` exited with status {proc.returncode}")
        out.append(proc.stdout or "")
    if result.stdout:
        write_text(root / result.stdout, stored("".join(out), result.stdout))


def committed(root: Path = ROOT) -> list[str]:
    """The files under ``results/`` that the registry must name: every one but ``README.md``, ``index.toml``,
    the git-ignored cache and :data:`UNREGISTERED`."""
    out = []
    for path in sorted((root / "results").rglob("*")):
        rel = path.relative_to(root).as_posix()
        if path.is_file() and not path.name.startswith(".") and rel not in (README.as_posix(), INDEX.as_posix()) \
                and not rel.startswith(("results/cache/", *UNREGISTERED)):
            out.append(rel)
    return out


def problems(results: list[Result], root: Path = ROOT) -> list[str]:
    """What is wrong between the registry and ``results/``: files no entry names, files an entry names that are
    not there, and ``results/README.md`` not as the registry generates it."""
    named = {f for r in results for f in r.files}
    out = [f"{f}: committed but in no entry of {INDEX}" for f in committed(root) if f not in named]
    out += [f"{f}: named by {r.name} in {INDEX} but not there" for r in results for f in r.files
            if not (root / f).is_file()]
    readme = root / README
    if not readme.is_file() or readme.read_text() != readme_text(results):
        out.append(f"{README}: not the registry's (python -m train.report --readme writes it)")
    return out


def listing(results: list[Result]) -> list[str]:
    """``--list``: each result's name, kind and cost, then its commands (and where their output goes)."""
    out = []
    for r in results:
        out.append(f"{r.name}  [{r.kind}]" + (f"  {r.cost}" if r.cost else ""))
        out += [f"    {c}" + (f"  >> {r.stdout}" if r.stdout else "") for c in r.commands]
    return out


def readme_text(results: list[Result]) -> str:
    """``results/README.md``: every registered result with its command, files, cost and docs."""
    lines = ["# Committed results", "",
             f"Generated from `{INDEX}` by `python -m train.report --readme`; do not edit by hand. Every file here "
             "comes from the command beside it, run from the checkout's root (`python -m train.report NAME` runs "
             "one, `python -m train.report all` or `make report` every study result; the timing results measure "
             "the machine and are run only by name). `python -m train.report --check` checks every number that "
             "docs/numbers.toml ties to these files against the docs, without running anything. `results/models/` "
             "holds the comparison's trained policies (docs/comparison.md), `results/cache/` (not committed) "
             "simulations.", ""]
    for r in results:
        lines += [f"## {r.name}", "", "```", *r.commands, "```", ""]
        if r.stdout:
            lines += [f"(the standard output{' of each' if len(r.commands) > 1 else ''} to `{r.stdout}`)", ""]
        lines += [f"- files: {', '.join(f'`{f}`' for f in r.files)}"]
        if r.docs:
            lines += [f"- quoted in: {', '.join(r.docs)}"]
        lines += [f"- kind: {r.kind}" + (f"; cost: {r.cost}" if r.cost else "")]
        if r.note:
            lines += [f"- {r.note}"]
        lines += [""]
    return "\n".join(lines)
