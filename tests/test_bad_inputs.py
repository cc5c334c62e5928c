"""Bad command lines: one line on stderr, exit status 2, nothing on stdout, never a traceback, on every command.

The property test builds each command's real parser and draws command lines from its own options: some good
options (valid values, the required ones), plus one element that its parser refuses (an unknown option, a value
its type refuses, a choice it does not offer, an option without its value, a flag given a value, or a required
argument left out). Each is run through the command's ``main`` in this process; parsing fails before any work
starts, so nothing here starts SUMO. A few fixed bad lines also run as real processes (``python -m ...``), and the
controller arguments a class does not take are named, with the controller.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]

# command -> (its module, how to build its parser)
COMMANDS = {
    "estimation": ("estimation.__main__", lambda m: m.build_parser()),
    "estimation.reproduce": ("estimation.reproduce", lambda m: m.build_parser()),
    "estimation.sim": ("estimation.sim.__main__", lambda m: m.build_parser()),
    "train.ppo": ("train.ppo", lambda m: m.build_parser()),
    "train.dqn": ("train.dqn", lambda m: importlib.import_module("train.ppo").build_parser("python -m train.dqn", "dqn")),
    "train.evaluate": ("train.evaluate", lambda m: m.build_parser()),
    "train.compare": ("train.compare", lambda m: m.build_parser()),
    "train.trace": ("train.trace", lambda m: m.build_parser()),
    "train.accuracy": ("train.accuracy", lambda m: m.build_parser()),
    "train.headways": ("train.headways", lambda m: m.build_parser()),
    "train.sweep": ("train.sweep", lambda m: m.build_parser()),
    "train.tune": ("train.tune", lambda m: m.build_parser()),
    "train.greens": ("train.greens", lambda m: importlib.import_module("train.evaluate").build_parser()),
}
CANDIDATES = ("1", "2", "0.5", "10", "0", "100", "0.3", "3600", "x")  # values tried until an option's type takes one
TEXT = st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=12)


def parser_of(command: str) -> argparse.ArgumentParser:
    module, build = COMMANDS[command]
    return build(importlib.import_module(module))


def accepts(action: argparse.Action, text: str) -> bool:
    """Whether the parser takes ``text`` as a value of ``action`` (its type, then its choices)."""
    try:
        value = action.type(text) if callable(action.type) else text
    except (argparse.ArgumentTypeError, ValueError, TypeError):
        return False
    return action.choices is None or value in action.choices


def good_value(action: argparse.Action) -> str | None:
    if action.choices is not None:
        return str(next(iter(action.choices)))
    return next((c for c in CANDIDATES if accepts(action, c)), None)


def takes_value(action: argparse.Action) -> bool:
    return action.nargs != 0


def tokens(action: argparse.Action, value: str | None = None) -> list[str]:
    """An option with a good value (or ``value``), or a positional's value."""
    if not takes_value(action):
        return [action.option_strings[-1]]
    value = good_value(action) if value is None else value
    return [action.option_strings[-1], value] if action.option_strings else [value]


@st.composite
def bad_command_lines(draw: st.DrawFn) -> tuple[str, list[str], str]:
    command = draw(st.sampled_from(sorted(COMMANDS)))
    parser = parser_of(command)
    prefix: list[str] = []
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if subs:
        name = draw(st.sampled_from(sorted(subs[0].choices)))
        prefix, parser = [name], subs[0].choices[name]
    actions = [a for a in parser._actions if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]
    positionals = [a for a in actions if not a.option_strings]
    options = [a for a in actions if a.option_strings and (not takes_value(a) or good_value(a) is not None)]
    required = [a for a in options if a.required]
    chosen = draw(st.lists(st.sampled_from(options), max_size=4)) if options else []
    parts = [tokens(a) for a in required + chosen]
    kinds = ["unknown option"]
    typed = [a for a in options if takes_value(a) and (callable(a.type) or a.choices is not None)]
    valued = [a for a in options if takes_value(a)]
    flags = [a for a in options if not takes_value(a) and a.option_strings[-1].startswith("--")]
    kinds += ["refused value"] * bool(typed) + ["missing value"] * bool(valued) + ["flag with a value"] * bool(flags)
    kinds += ["missing positional"] * bool(positionals or required)
    kind = draw(st.sampled_from(kinds))
    if kind == "unknown option":
        bad = ["--zz-" + draw(st.text("abcdefgh-", min_size=1, max_size=8))]
    elif kind == "refused value":
        action = draw(st.sampled_from(typed))
        bad = tokens(action, draw(TEXT.filter(lambda t, a=action: not accepts(a, t))))
    elif kind == "flag with a value":
        bad = [draw(st.sampled_from(flags)).option_strings[-1] + "=" + draw(st.text("01xy", min_size=1, max_size=3))]
    if kind == "missing positional":  # every required argument left out
        parts = [tokens(a) for a in chosen if not a.required]
        argv = prefix + [t for p in parts for t in p]
        return command, argv, kind
    parts.insert(draw(st.integers(0, len(parts))), bad) if kind != "missing value" else None
    argv = prefix + [t for p in parts for t in p] + [t for a in positionals for t in tokens(a)]
    if kind == "missing value":  # an option that takes a value, last, without it
        argv = prefix + [t for a in positionals for t in tokens(a)] + [t for p in parts for t in p]
        argv.append(draw(st.sampled_from(valued)).option_strings[-1])
    return command, argv, kind


def run_main(command: str, argv: list[str]) -> tuple[int, str, str]:
    main = importlib.import_module(COMMANDS[command][0]).main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(bad_command_lines())
def test_no_bad_command_line_ends_in_a_traceback(case):
    command, argv, kind = case
    status, out, err = run_main(command, argv)
    lines = err.strip().splitlines()
    assert (status, out, len(lines)) == (2, "", 1), (command, argv, kind, out, err)
    assert lines[0].startswith("error: ") and "Traceback" not in err


def test_every_command_of_the_docs_is_covered():
    documented = {"estimation", "estimation.reproduce", "estimation.sim", "train.ppo", "train.dqn", "train.evaluate",
                  "train.compare", "train.trace", "train.accuracy", "train.headways", "train.sweep", "train.tune",
                  "train.greens"}
    assert set(COMMANDS) == documented
    scripts = (ROOT / "pyproject.toml").read_text()
    for command in COMMANDS:  # each is an entry point too, the same main
        assert f'"{COMMANDS[command][0].removesuffix(".__main__")}' in scripts.replace(":main", ""), command


def run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    base = {"PYTHONPATH": str(ROOT), "PATH": os.environ.get("PATH", "/usr/bin:/bin")}
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=ROOT,
                          env={**base, **(env or {})}, timeout=120)


def one_line_exit_2(proc: subprocess.CompletedProcess, *words: str) -> str:
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and proc.stdout == "" and len(lines) == 1, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr and all(w in lines[0] for w in words), lines[0]
    return lines[0]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_bad_option_as_a_real_process_is_one_line_and_exit_2(command):
    one_line_exit_2(run(command, "--zz-nope"))  # the commands with subcommands ask for one first


@pytest.mark.parametrize("command", ["train.evaluate", "train.trace", "train.greens", "train.accuracy"])
def test_a_controller_argument_it_does_not_take_names_the_controller_and_the_argument(command):
    line = one_line_exit_2(run(command, "--controller", 'max-pressure:{"nope": 1}'), "max-pressure", "'nope'",
                           "switch_threshold")
    assert "__init__" not in line and "_CountController" not in line


def test_make_controller_names_what_a_class_takes():
    from agents import controller_arguments, make_controller
    from agents.pressure import MaxPressureController
    from estimation.checks import InputError

    assert controller_arguments(MaxPressureController) == ("switch_threshold", "max_red_s", "min_waiting",
                                                           "hold_departures")
    with pytest.raises(InputError, match=r"actuated takes no argument 'a' \(its arguments: none\)"):
        make_controller('actuated:{"a": 1}')
    fixed_takes = r"greens, plan, max_cycle, target_saturation, saturation_flow_veh_h"
    with pytest.raises(InputError, match=rf"fixed takes no argument 'zz' \(its arguments: {fixed_takes}\)"):
        make_controller('fixed:{"zz": 2}')
    assert make_controller('max-pressure:{"switch_threshold": 0}').switch_threshold == 0.0


def test_a_sweep_spec_with_such_a_controller_is_refused_naming_it(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('[sweep]\ncontrollers = [\'max-pressure:{"nope": 1}\']\n')
    one_line_exit_2(run("train.sweep", str(spec), "--out", str(tmp_path / "out")), "max-pressure", "'nope'")
    assert not (tmp_path / "out").exists()

