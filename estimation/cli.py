"""What every command shares: a parser whose errors are one line, argument types built on
:mod:`estimation.checks`, and :func:`run_command`, which turns an :class:`InputError` into one line
on stderr and exit status 2, Ctrl-C into exit status 130 and a closed output pipe into a quiet exit 141.

Every command of the project is ``python -m <package>[.<module>] ...`` (and a ``[project.scripts]``
entry point) with a ``main(argv=None) -> int``.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

from estimation.checks import InputError, is_valid, requirement


class Parser(argparse.ArgumentParser):
    """argparse that raises :class:`InputError` instead of printing the usage and exiting."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse's hook
        raise InputError(message)


def subparsers(parser: argparse.ArgumentParser, **kwargs) -> argparse._SubParsersAction:
    """``parser.add_subparsers`` whose sub-parsers are :class:`Parser` too."""
    return parser.add_subparsers(parser_class=Parser, **kwargs)


def number_arg(option: str, low: float | None = None, high: float | None = None, *, low_open: bool = False,
               high_open: bool = False, integer: bool = False) -> Callable[[str], float]:
    """An argparse ``type`` for a number within bounds (see :func:`estimation.checks.number`).

    :param option: the option (argparse names it in the message: ``argument --lmp: must be ...``).
    :return: a function from the argument's text to its value; a bad one raises ``ArgumentTypeError``
        with ``"must be <what>, got <text>"``.
    """

    def parse(text: str) -> float:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            value = None
        if value is None or not is_valid(value, low, high, low_open, high_open, integer):
            raise argparse.ArgumentTypeError(
                f"must be {requirement(low, high, low_open, high_open, integer)}, got {text!r}")
        return value

    return parse


def positive_int(option: str) -> Callable[[str], int]:
    """An argparse ``type`` for an integer >= 1."""
    return number_arg(option, 1, integer=True)  # type: ignore[return-value]


def positive_float(option: str) -> Callable[[str], float]:
    """An argparse ``type`` for a number > 0."""
    return number_arg(option, 0.0, low_open=True)


def lmp_arg(option: str = "--lmp") -> Callable[[str], float]:
    """An argparse ``type`` for a market penetration rate in (0, 1]."""
    return number_arg(option, 0.0, 1.0, low_open=True)


def fail(message: object) -> int:
    """Print ``error: message`` on one line of stderr; return exit status 2."""
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
    return 2


def run_command(main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None) -> int:
    """Run a command's ``main``: an :class:`InputError` is one line on stderr and exit 2; Ctrl-C is exit 130; a
    closed output pipe (``| head``) ends it quietly with exit 141, as a shell's SIGPIPE would.

    :param main: the command's body, returning its exit status.
    :param argv: the arguments (default ``sys.argv[1:]``).
    """
    try:
        return int(main(argv))
    except InputError as exc:
        return fail(exc)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # what is still buffered for stdout would fail again when Python flushes it on exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
