"""Checks of user input, shared by every room: one error type and one number validator.

Configuration classes (``FilterConfig``, ``EnvConfig``, ``PPOConfig`` ...) validate their fields
with :func:`number` and :func:`choice` in ``__post_init__``; the commands' argument types wrap the
same functions (:mod:`estimation.cli`). A failed check raises :class:`InputError`, a ``ValueError``
whose message is one line naming what is wrong.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence


class InputError(ValueError):
    """Bad user input; its message is one line naming what is wrong and where."""


def requirement(low: float | None = None, high: float | None = None, low_open: bool = False,
                high_open: bool = False, integer: bool = False) -> str:
    """What a number must be, in words: ``"a number in (0, 1]"``, ``"an integer >= 1"``, ``"a finite number"``."""
    fmt = (lambda v: f"{int(v)}") if integer else (lambda v: f"{v:g}")
    kind = "an integer" if integer else "a number"
    if low is not None and high is not None:
        return f"{kind} in {'(' if low_open else '['}{fmt(low)}, {fmt(high)}{')' if high_open else ']'}"
    if low is not None:
        return f"{kind} {'>' if low_open else '>='} {fmt(low)}"
    if high is not None:
        return f"{kind} {'<' if high_open else '<='} {fmt(high)}"
    return kind if integer else "a finite number"


def is_valid(value: object, low: float | None = None, high: float | None = None, low_open: bool = False,
             high_open: bool = False, integer: bool = False) -> bool:
    """Whether ``value`` is a finite number (an integer with ``integer``; never a ``bool``) within the bounds;
    numpy scalars count as numbers."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral if integer else numbers.Real):
        return False
    v = float(value)
    if not math.isfinite(v):
        return False
    if low is not None and (v < low or (low_open and v <= low)):
        return False
    return not (high is not None and (v > high or (high_open and v >= high)))


def number(name: str, value: object, low: float | None = None, high: float | None = None, *,
           low_open: bool = False, high_open: bool = False, integer: bool = False) -> float:
    """``value`` if it is a finite number (an integer with ``integer``) within the bounds.

    :param name: what the value is, for the message (a field or an option).
    :param value: the value to check (``bool`` is refused: it is not a number here).
    :param low: lower bound, or ``None``.
    :param high: upper bound, or ``None``.
    :param low_open: the lower bound itself is refused.
    :param high_open: the upper bound itself is refused.
    :param integer: require an ``int``; the result is then an ``int``.
    :return: ``float(value)``, or ``int(value)`` with ``integer``.
    :raises InputError: ``"<name> must be <requirement>, got <value>"``.
    """
    if not is_valid(value, low, high, low_open, high_open, integer):
        raise InputError(f"{name} must be {requirement(low, high, low_open, high_open, integer)}, got {value!r}")
    return int(value) if integer else float(value)  # type: ignore[arg-type]


def choice(name: str, value: object, choices: Sequence[str]) -> str:
    """``value`` if it is one of ``choices``.

    :param name: what the value is, for the message.
    :param value: the value to check.
    :param choices: the valid values.
    :raises InputError: ``"<name> must be one of 'a', 'b'; got <value>"``.
    """
    if not isinstance(value, str) or value not in choices:
        raise InputError(f"{name} must be one of {', '.join(repr(c) for c in choices)}; got {value!r}")
    return value
