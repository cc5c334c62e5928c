"""The environment's options on the command line, shared by the training, evaluation and trace commands.

:func:`add_scenario_options` adds them to a parser; :func:`env_config` turns the parsed arguments
into one typed :class:`envs.config.EnvConfig` (the estimator's options into its ``estimator``),
checked before anything runs; :func:`check_layout` reads a user's network once (sumolib, no SUMO
start), so that an unknown ``--tls-id`` is a usage error before any work.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

from envs.config import BACKENDS, GRANULARITIES, OBSERVATIONS
from estimation.checks import InputError
from estimation.cli import number_arg, positive_float, positive_int

OBSERVATION_CHOICES = OBSERVATIONS
ENV_OPTIONS = ("net_file", "route_file", "sumocfg", "tls_id", "begin_time", "episode_seconds", "delta_time",
               "granularity", "approach_length_m", "scenario", "sumo_binary", "backend", "min_green", "max_green",
               "sumo_gui")
ESTIMATOR_OPTIONS = ("sample_size", "rho_source", "model")


def controller_help() -> str:
    """The controllers' command-line names, for a ``--controller`` help text."""
    from agents import CONTROLLERS

    return ", ".join(CONTROLLERS)


def add_scenario_options(parser: argparse.ArgumentParser, without: tuple[str, ...] = ()) -> None:
    """The environment's scenario and estimator options (every default ``None``: the environment's own).

    :param parser: the parser to extend.
    :param without: options the command defines itself (``"model"`` ...).
    """
    from envs.resco import SCENARIOS
    from estimation.config import RHO_SOURCES
    from estimation.models import MODELS

    g = parser.add_argument_group("scenario (ProbeCountIntersection-v0 arguments)")
    g.add_argument("--scenario", choices=SCENARIOS,
                   help="one of RESCO's maps with RESCO's settings (needs: pip install 'probecount[resco]'); "
                        "other scenario options given override them (docs/resco.md)")
    g.add_argument("--sumo-binary", help="path of a sumo binary to run over TraCI (another SUMO version, e.g. 1.9.2)")
    g.add_argument("--sumo-gui", action="store_true", default=None,
                   help="watch the run in sumo-gui (over TraCI, probes in orange); needs a display: DISPLAY, or "
                        "xvfb-run -a")
    g.add_argument("--backend", choices=BACKENDS,
                   help="libsumo (in this process, fast), traci (SUMO in a process of its own) or auto (libsumo when "
                        "free; default). On RESCO's cologne1, libsumo does not reproduce an episode after a process's "
                        "first; TraCI does (docs/resco.md)")
    g.add_argument("--min-green", type=number_arg("--min-green", 0.0), help="shortest green (s, default 10)")
    g.add_argument("--max-green", type=positive_float("--max-green"), help="longest green (s, default 60)")
    g.add_argument("--net-file", help="bring your own network (.net.xml); needs --route-file")
    g.add_argument("--route-file", help="route file(s) for --net-file (comma-separated)")
    g.add_argument("--sumocfg", help="bring your own scenario as a SUMO configuration (instead of --net-file)")
    g.add_argument("--tls-id", help="the signal to control (default: the network's only one)")
    g.add_argument("--begin-time", type=number_arg("--begin-time", 0.0), help="simulation time the episode starts at (s)")
    g.add_argument("--episode-seconds", type=positive_float("--episode-seconds"), help="episode length (s, default 3600)")
    g.add_argument("--delta-time", type=positive_float("--delta-time"), help="seconds between decisions (default 5)")
    g.add_argument("--granularity", choices=GRANULARITIES,
                   help="one count per lane group (default) or per approach, in the observation and the estimators")
    g.add_argument("--approach-length", dest="approach_length_m", type=positive_float("--approach-length"),
                   help="how far upstream of its stop bar an approach reaches (m, default 400)")
    g.add_argument("--sample-size", type=positive_int("--sample-size"), help="n, probes per estimation interval (default 5)")
    g.add_argument("--rho-source", choices=RHO_SOURCES, help="fixed rho or a loop detector")
    if "model" not in without:
        g.add_argument("--model", choices=MODELS, help="the estimator's model (default paper)")


def given_options(args: argparse.Namespace) -> list[str]:
    """The scenario options given on the command line, as ``--option`` names."""
    return [f"--{n.replace('_', '-')}" for n in ENV_OPTIONS + ESTIMATOR_OPTIONS if getattr(args, n, None) is not None]


def env_config(args: argparse.Namespace, **fields: Any) -> Any:
    """The environment's configuration: ``fields`` with the scenario options that were given.

    :param args: parsed arguments (of a parser extended by :func:`add_scenario_options`).
    :param fields: other :class:`envs.config.EnvConfig` fields (``observation``, ``lmp`` ...).
    :return: the :class:`envs.config.EnvConfig`.
    :raises InputError: the environment refuses them (its message).
    """
    from envs.config import EnvConfig

    env = {n: getattr(args, n) for n in ENV_OPTIONS if getattr(args, n, None) is not None}
    estimator = {n: getattr(args, n) for n in ESTIMATOR_OPTIONS
                 if isinstance(getattr(args, n, None), (int, float, str))}  # a command's own --model list is not one
    if estimator:
        env["estimator"] = estimator  # its rho follows the LMP
    if env.get("scenario") is not None:  # the options given win over the scenario's settings, default or not
        from envs.resco import SCENARIO_FIELDS

        env["scenario_overrides"] = tuple(n for n in env if n in SCENARIO_FIELDS)
    if env.get("sumo_gui") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError("--sumo-gui: sumo-gui needs a display and DISPLAY is not set (without one: xvfb-run -a "
                         "python -m ...)")
    try:
        return EnvConfig(**{**fields, **env})
    except TypeError as exc:
        raise InputError(str(exc)) from None


def check_layout(config: Any) -> None:
    """Read a user's network once (no SUMO start) so that a bad network or signal is a usage error now.

    :param config: an :class:`envs.config.EnvConfig`.
    :raises InputError: the network or the signal is not usable.
    """
    if config.net_file is None and config.sumocfg is None:
        from envs.scenario import TLS_ID

        if config.tls_id not in (None, TLS_ID):
            raise InputError(f"tls_id {config.tls_id!r} is not a traffic light of the default intersection; "
                             f"valid choices: {TLS_ID}")
        return
    from envs.layout_reader import read_layout

    try:
        if config.sumocfg is not None:
            from envs.sumo import read_sumocfg

            net_file = read_sumocfg(config.sumocfg)[0]
        else:
            net_file = os.path.abspath(config.net_file)
        read_layout(net_file, config.tls_id)
    except Exception as exc:  # noqa: BLE001 - sumolib raises several kinds on a bad file
        raise InputError(str(exc)) from None


def is_network_config(config: Any) -> bool:
    """Whether ``config`` names a network of several signals to run as one (a RESCO map without one signal).

    :param config: an :class:`envs.config.EnvConfig`.
    """
    if config.scenario is None:
        return False
    from envs.resco import resco_map

    return resco_map(config.scenario).tls_id is None


def runs_network(args: argparse.Namespace, config: Any) -> bool:
    """Whether a command line runs every signal of a network (``--network``, or a multi-signal ``--scenario``), its
    signal options checked; one intersection's network is read as :func:`check_layout` does.

    :param args: parsed arguments with ``network`` and ``tls_ids``.
    :param config: their :class:`envs.config.EnvConfig`.
    :raises InputError: ``--tls-id`` on a network, ``--tls-ids`` on one intersection, or a bad network or signal.
    """
    network = bool(args.network) or is_network_config(config)
    if network and config.tls_id is not None and config.scenario is None:
        raise InputError("--tls-id: with --network give --tls-ids")
    if not network:
        if args.tls_ids is not None:
            raise InputError("--tls-ids: only with --network (one signal: --tls-id)")
        check_layout(config)
    return network


def set_single_thread() -> None:
    """One torch thread per process (several SUMO workers share the cores)."""
    import torch

    torch.set_num_threads(1)
