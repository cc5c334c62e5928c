"""Controllers on every signal of a network (the network env, :mod:`envs.network`): rollouts and their figures.

Each signal gets its own controller (``make_controller(name)`` once per signal), reset with the signal's
view (:meth:`envs.network.ProbeCountNetworkEnv.junction`) and asked with the signal's own observation
and info, so fixed time, actuated and max pressure run network-wide exactly as they run on one
intersection. Episode ``i`` resets with seed ``S+i`` whatever the controller.

Figures per episode: network-wide, the delay of every vehicle of the episode (``mean_delay_s``: RESCO's
definition, a trip's timeLoss plus its departure delay, the unfinished ones included), the same over
completed trips, their travel time, the vehicles still waiting at the end, and with the env's ``tripinfo``
(RESCO's scenarios) RESCO's delay from SUMO's tripinfo file (``resco_delay_s``); per signal, the
vehicle-seconds of delay on its approaches per vehicle that crossed its stop bars (``delay_per_served_s``),
its time-averaged queue and its throughput. Each as a mean over episodes with a 95% interval.

``python -m train.evaluate --network ...`` (or a multi-signal ``--scenario``) runs :func:`evaluate_network`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from envs.config import EnvConfig
from train.stats import mean_ci

NETWORK_METRICS = ("mean_delay_s", "mean_delay_completed_s", "mean_travel_time_s", "throughput_veh", "unfinished_veh",
                   "resco_delay_s")
SIGNAL_METRICS = ("delay_per_served_s", "mean_queue_veh", "throughput_veh")


def is_network_config(config: EnvConfig) -> bool:
    """Whether ``config`` names a network of several signals to run as one (a RESCO map without one signal).

    :param config: the environment's configuration.
    """
    if config.scenario is None:
        return False
    from envs.resco import resco_map

    return resco_map(config.scenario).tls_id is None


def make_network_controller(spec: str, **kwargs: Any) -> Any:
    """A controller for one signal of a network: :func:`agents.make_controller`'s, except that a saved policy
    (``ppo:PATH``, ``dqn:PATH``) is a :class:`agents.shared.SharedPolicyController` (a policy trained on the
    network, observations padded as in training; or one trained on a single intersection of the same spaces).

    :param spec: the controller's command-line name.
    :param kwargs: the controller class's arguments.
    """
    from agents import make_controller
    from agents.sb3 import ALGORITHMS

    algo, sep, path = spec.partition(":")
    if sep and algo in ALGORITHMS and path:
        from agents.shared import SharedPolicyController

        return SharedPolicyController(path, algo=algo, **kwargs)
    return make_controller(spec, **kwargs)


def make_network_env(controller: Any, config: EnvConfig, tls_ids: Any = None) -> Any:
    """The network env for ``controller`` (its ``env_overrides`` apply to every signal).

    :param controller: a controller (its overrides are read; one controller class for every signal).
    :param config: the environment's configuration.
    :param tls_ids: the signals (``None``: every one).
    """
    import envs

    overrides = controller.env_overrides(config)
    return envs.parallel_env(config=replace(config, **overrides) if overrides else config, tls_ids=tls_ids)


def episode_network_metrics(summary: dict[str, Any]) -> dict[str, Any]:
    """One episode's figures from the network env's ``episode_summary``.

    :param summary: the last step's ``info[agent]["episode_summary"]``.
    """
    signals = {}
    for tls, s in summary["signals"].items():
        served = s["throughput_veh"]
        signals[tls] = {"delay_per_served_s": s["total_delay_s"] / served if served else math.nan,
                        "mean_queue_veh": float(s["mean_queue_veh"]), "throughput_veh": float(served)}
    return {
        "mean_delay_s": float(summary["mean_delay_all_s"]),
        "mean_delay_completed_s": float(summary["mean_delay_s"]),
        "mean_travel_time_s": float(summary["mean_travel_time_s"]),
        "throughput_veh": float(summary["completed_trips"]),
        "unfinished_veh": float(summary["vehicles_in_network"] + summary["vehicles_waiting_to_depart"]),
        "resco_delay_s": float(summary.get("resco_delay_s", math.nan)),
        "probe_share": float(summary["probe_share"]),
        "signals": signals,
    }


def run_network_episode(env: Any, controllers: dict[str, Any], seed: int) -> dict[str, Any]:
    """One episode, each signal driven by its controller.

    :param env: the network env.
    :param controllers: a controller per agent.
    :param seed: the reset seed.
    """
    observations, infos = env.reset(seed=int(seed))
    for agent, controller in controllers.items():
        controller.reset(env.junction(agent))
    last = infos
    while env.agents:
        actions = {a: controllers[a].act(observations[a], infos[a]) for a in env.agents}
        observations, _rewards, _terms, _truncs, infos = env.step(actions)
        last = infos
    out = episode_network_metrics(next(iter(last.values()))["episode_summary"])
    out["seed"] = int(seed)
    return out


def summarize_network(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Means and 95% intervals over episodes: network-wide (:data:`NETWORK_METRICS`, ``<metric>_ci_low`` and
    ``_ci_high``) and in ``signals`` per signal (:data:`SIGNAL_METRICS`, the same way).

    :param episodes: results of :func:`run_network_episode`.
    """
    out: dict[str, Any] = {}
    for key in NETWORK_METRICS:
        m, lo, hi = mean_ci([e[key] for e in episodes])
        out[key], out[f"{key}_ci_low"], out[f"{key}_ci_high"] = m, lo, hi
    signals: dict[str, dict[str, float]] = {}
    for tls in episodes[0]["signals"]:
        row: dict[str, float] = {}
        for key in SIGNAL_METRICS:
            m, lo, hi = mean_ci([e["signals"][tls][key] for e in episodes])
            row[key], row[f"{key}_ci_low"], row[f"{key}_ci_high"] = m, lo, hi
        signals[tls] = row
    out["signals"] = signals
    out["episodes"] = len(episodes)
    out["seeds"] = [e["seed"] for e in episodes]
    out["per_episode"] = {key: [e[key] for e in episodes] for key in NETWORK_METRICS + ("probe_share",)}
    return out


def evaluate_network(controller: str, config: EnvConfig, episodes: int, seed: int, tls_ids: Any = None,
                     **controller_kwargs: Any) -> dict[str, Any]:
    """``episodes`` episodes of ``controller`` on every signal, reset seeds ``seed .. seed+episodes-1``.

    :param controller: the controller's command-line name (:func:`make_network_controller`), one per signal.
    :param config: the environment's configuration.
    :param episodes: K.
    :param seed: S.
    :param tls_ids: the signals (``None``: every one; RESCO's lights on its Ingolstadt maps).
    :param controller_kwargs: the controller class's arguments.
    """
    first = make_network_controller(controller, **controller_kwargs)
    env = make_network_env(first, config, tls_ids)
    try:
        controllers = {a: first if i == 0 else make_network_controller(controller, **controller_kwargs)
                       for i, a in enumerate(env.possible_agents)}
        results = [run_network_episode(env, controllers, seed + i) for i in range(episodes)]
    finally:
        env.close()
    return summarize_network(results)


def format_network(result: dict[str, Any], tripinfo: bool) -> list[str]:
    """The lines ``train.evaluate`` prints for a network.

    :param result: :func:`evaluate_network`'s.
    :param tripinfo: whether RESCO's delay was measured.
    """
    labels = {"mean_delay_s": "network delay per vehicle (s)", "mean_delay_completed_s": "  of completed trips only (s)",
              "mean_travel_time_s": "travel time, completed trips (s)", "throughput_veh": "completed trips (veh)",
              "unfinished_veh": "still in or waiting at the end (veh)", "resco_delay_s": "RESCO's delay (s)"}
    lines = []
    for key, label in labels.items():
        if key == "resco_delay_s" and not tripinfo:
            continue
        lines.append(f"  {label:36s} {result[key]:9.2f}   95% CI [{result[key + '_ci_low']:.2f}, "
                     f"{result[key + '_ci_high']:.2f}]")
    lines.append(f"  {'per signal':36s} {'delay/served (s)':>16s} {'queue (veh)':>12s} {'throughput':>11s}")
    for tls, row in result["signals"].items():
        name = tls if len(tls) <= 36 else tls[:33] + "..."
        lines.append(f"  {name:36s} {row['delay_per_served_s']:16.2f} {row['mean_queue_veh']:12.2f} "
                     f"{row['throughput_veh']:11.0f}")
    return lines
