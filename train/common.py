"""What the training, evaluation and comparison commands share: the scenario options, the
one-line error parser, the repository path setup and Student-t confidence intervals.

Nothing here starts SUMO or reads the environment variables at import.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
OBSERVATION_CHOICES = ("estimated", "true", "probe")
SCENARIO_OPTIONS = ("net_file", "route_file", "tls_id", "begin_time", "episode_seconds", "delta_time",
                    "sample_size", "rho_source", "model")


class UsageError(ValueError):
    """A bad command-line argument: one line on stderr, exit status 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse that raises :class:`UsageError` instead of printing the usage and exiting."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse's hook
        raise UsageError(message)


def fail(message: str) -> int:
    """Print ``error: message`` on one line of stderr and return exit status 2.

    :param message: what was wrong.
    """
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
    return 2


def _positive(kind: type, name: str):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a {kind.__name__}, got {text!r}") from None
        if not (value > 0) or (kind is float and not math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"{name}: must be > 0, got {text!r}")
        return value

    return parse


def _non_negative_float(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {text!r}") from None
        if not (value >= 0) or not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name}: must be >= 0, got {text!r}")
        return value

    return parse


def lmp_value(text: str) -> float:
    """argparse type of an LMP: a number in (0, 1].

    :param text: the argument.
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--lmp: expected a number in (0, 1], got {text!r}") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"--lmp: must be in (0, 1], got {text!r}")
    return value


def positive_int(name: str):
    """argparse type of an integer > 0.

    :param name: the option, for the message.
    """
    return _positive(int, name)


def positive_float(name: str):
    """argparse type of a number > 0.

    :param name: the option, for the message.
    """
    return _positive(float, name)


def add_scenario_options(parser: argparse.ArgumentParser, defaults: bool = True) -> None:
    """The environment's scenario options (all default to the environment's own defaults).

    :param parser: the parser to extend.
    :param defaults: ``False`` leaves every default ``None`` (to tell what was given).
    """
    g = parser.add_argument_group("scenario (ProbeCountIntersection-v0 arguments)")
    g.add_argument("--net-file", help="bring your own network (.net.xml); needs --route-file")
    g.add_argument("--route-file", help="route file(s) for --net-file (comma-separated)")
    g.add_argument("--tls-id", help="the signal to control (default: the network's only one)")
    g.add_argument("--begin-time", type=_non_negative_float("--begin-time"), help="simulation time the episode starts at (s)")
    g.add_argument("--episode-seconds", type=positive_float("--episode-seconds"), help="episode length (s, default 3600)")
    g.add_argument("--delta-time", type=positive_float("--delta-time"), help="seconds between decisions (default 5)")
    g.add_argument("--sample-size", type=positive_int("--sample-size"), help="n, probes per estimation interval (default 5)")
    g.add_argument("--rho-source", choices=("fixed", "entrance", "middle", "exit"), help="fixed rho or a loop detector")
    g.add_argument("--model", choices=("paper", "improved"), help="the estimator's model (default paper)")


def scenario_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """Environment keyword arguments from the scenario options that were given.

    :param args: parsed arguments (of a parser extended by :func:`add_scenario_options`).
    """
    out = {}
    for name in SCENARIO_OPTIONS:
        value = getattr(args, name, None)
        if value is not None:
            out[name] = value
    return out


def check_env_kwargs(kwargs: dict[str, Any]) -> Any:
    """Validate environment arguments before anything runs (no SUMO start).

    :param kwargs: :class:`envs.config.EnvConfig` fields.
    :return: the :class:`envs.config.EnvConfig`.
    :raises UsageError: the environment refuses them (its message, on one line).
    """
    from envs.config import EnvConfig

    try:
        return EnvConfig(**kwargs)
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from None


def check_layout(kwargs: dict[str, Any]) -> None:
    """Read a user's network once (sumolib, no SUMO start), so that an unknown ``--tls-id``
    is a usage error before any work.

    :param kwargs: :class:`envs.config.EnvConfig` fields.
    :raises UsageError: the network or the signal is not usable.
    """
    if kwargs.get("net_file") is None:
        return
    from envs.network import read_layout

    try:
        read_layout(os.path.abspath(kwargs["net_file"]), kwargs.get("tls_id"))
    except Exception as exc:  # noqa: BLE001 - sumolib raises several kinds on a bad file
        raise UsageError(str(exc)) from None


def t_quantile(p: float, df: int) -> float:
    """Quantile of Student's t distribution (bisection on its CDF; no scipy needed).

    :param p: probability in (0, 1).
    :param df: degrees of freedom (>= 1).
    """
    if not 0.0 < p < 1.0 or df < 1:
        raise ValueError(f"t_quantile needs 0 < p < 1 and df >= 1; got p={p}, df={df}")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)

    def cdf(x: float) -> float:
        # I_{df/(df+x^2)}(df/2, 1/2) is the two-sided tail; evaluated by Simpson on the pdf
        return 0.5 + _t_integral(x, df)

    lo, hi = 0.0, 1.0
    while cdf(hi) < p:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if cdf(mid) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _t_integral(x: float, df: int, n: int = 2000) -> float:
    """Integral of the t pdf from 0 to x (Simpson's rule on the substitution x = tan(theta))."""
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    # with x = sqrt(df) tan(u): pdf dx = C sqrt(df) cos(u)^(df-1) du
    top = math.atan(x / math.sqrt(df))
    h = top / n
    total = 0.0
    for i in range(n + 1):
        u = i * h
        f = math.cos(u) ** (df - 1)
        total += f * (1 if i in (0, n) else (4 if i % 2 else 2))
    return math.exp(log_c) * math.sqrt(df) * total * h / 3.0


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and the two ends of its ``level`` confidence interval (t distribution over the values).

    One value gives an interval of NaN width; NaN values are left out.

    :param values: per-episode figures.
    :param level: confidence level.
    """
    xs = [float(v) for v in values if not math.isnan(float(v))]
    if not xs:
        return math.nan, math.nan, math.nan
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, math.nan, math.nan
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))
    half = t_quantile(0.5 + level / 2, len(xs) - 1) * sd / math.sqrt(len(xs))
    return m, m - half, m + half


def set_single_thread() -> None:
    """One torch thread per process (several SUMO workers share two cores)."""
    import torch

    torch.set_num_threads(1)
