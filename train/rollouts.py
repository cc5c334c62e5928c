"""Evaluation rollouts: K episodes of a controller on K traffic seeds, on one intersection or every signal of a
network, with 95% confidence intervals.

One loop drives both (:func:`run_episode`): each signal has its own controller, reset with its junction
(:class:`envs.junction.Junction`, the facts a controller reads) after every reset and asked with the signal's own
observation and info. The network env (:class:`envs.network.ProbeCountNetworkEnv`) has a junction per signal;
the single-intersection env is the one-junction case, behind :class:`OneSignalEnv`, which gives it the network
env's parallel dict interface. So fixed time, actuated, max pressure and a saved policy run network-wide exactly
as they run on one intersection.

Episode ``i`` resets the environment with ``seed=S+i`` whatever the controller, so every controller meets the
same traffic (and, at the same LMP, the same probe vehicles): the differences come from the controller. A
controller is deterministic (the SB3 policies act deterministically), so the same arguments give the same
figures. The figures are :mod:`train.figures`'s: network-wide, with the signal's queue, throughput and
standstill on one intersection and the per-signal breakdown on a network.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from envs.config import EnvConfig
from estimation.checks import InputError
from train.figures import EpisodeFigures, Evaluation, Trace


class OneSignalEnv:
    """The single-intersection env with the network env's parallel dict interface: one agent, its signal id.

    :param env: a ProbeCountIntersection-v0 environment (possibly wrapped).
    """

    def __init__(self, env: Any) -> None:
        self.env = env
        self.tls = env.unwrapped.junction.tls_id
        self.possible_agents = [self.tls]
        self.agents: list[str] = []

    @property
    def unwrapped(self) -> Any:
        """The intersection env itself."""
        return self.env.unwrapped

    def junction(self, agent: str) -> Any:
        """The intersection's junction (its facts, what a controller is reset with).

        :param agent: its signal id.
        """
        if agent != self.tls:
            raise InputError(f"{agent!r} is not the intersection's signal ({self.tls!r})")
        return self.env.unwrapped.junction

    def reset(self, seed: int | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed)
        self.agents = [self.tls]
        return {self.tls: obs}, {self.tls: info}

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        obs, reward, terminated, truncated, info = self.env.step(actions[self.tls])
        if terminated or truncated:
            self.agents = []
        a = self.tls
        return {a: obs}, {a: reward}, {a: terminated}, {a: truncated}, {a: info}

    def summary(self) -> Any:
        """The episode's typed summary (:class:`envs.results.EpisodeSummary`)."""
        return self.env.unwrapped.summary()

    def close(self) -> None:
        self.env.close()


def make_env(controller: Any, config: EnvConfig) -> Any:
    """The single-intersection environment for ``controller``: the user's configuration with its overrides.

    :param controller: a :class:`agents.base.Controller`.
    :param config: the environment's configuration.
    """
    import gymnasium as gym

    import envs

    return gym.make(envs.ENV_ID, config=config, **controller.env_overrides(config))


def make_signals(controller: Any, config: EnvConfig, network: bool = False, tls_ids: Any = None) -> Any:
    """The environment for ``controller`` with the parallel dict interface: the network env, or the single
    intersection's behind :class:`OneSignalEnv`.

    :param controller: a controller (its overrides apply to every signal).
    :param config: the environment's configuration.
    :param network: every signal of the network (the network env), else one intersection.
    :param tls_ids: with ``network``: the signals (``None``: every one).
    """
    if not network:
        if tls_ids is not None:
            raise InputError("tls_ids: only for a network (one signal: the configuration's tls_id)")
        return OneSignalEnv(make_env(controller, config))
    import envs

    overrides = controller.env_overrides(config)
    return envs.parallel_env(config=replace(config, **overrides) if overrides else config, tls_ids=tls_ids)


def run_episode(env: Any, controllers: Mapping[str, Any], seed: int, trace: bool = False) -> EpisodeFigures:
    """One episode, each signal driven by its controller; returns its figures (and, with ``trace``, each signal's
    counts at every decision).

    :param env: the environment (:func:`make_signals`).
    :param controllers: a controller per agent (signal id).
    :param seed: the reset seed (traffic and probe draws).
    :param trace: also record ``time``, ``true_counts`` and ``estimated_counts`` per decision.
    """
    observations, infos = env.reset(seed=int(seed))
    for agent, controller in controllers.items():
        controller.reset(env.junction(agent))
    traces = {a: Trace([], [], []) for a in controllers} if trace else None
    while env.agents:
        actions = {a: controllers[a].act(observations[a], infos[a]) for a in env.agents}
        observations, _rewards, _terms, _truncs, infos = env.step(actions)
        if traces is not None:
            for a, t in traces.items():
                t.time.append(infos[a]["sim_time"])
                t.true_counts.append(infos[a]["true_counts"].tolist())
                t.estimated_counts.append(infos[a]["estimated_counts"].tolist())
    return EpisodeFigures.of(env.summary(), seed, traces)


def evaluation(controller: Any, config: EnvConfig, episodes: int, seed: int, network: bool = False,
               tls_ids: Any = None, **controller_kwargs: Any) -> Evaluation:
    """``episodes`` episodes on the reset seeds ``seed .. seed+episodes-1``, each signal its own controller.

    :param controller: the controller's command-line name (see :func:`agents.make_controller`: one is made per
        signal), or a controller (one intersection only).
    :param config: the environment's configuration.
    :param episodes: K.
    :param seed: S.
    :param network: every signal of the network (:func:`make_signals`), else one intersection.
    :param tls_ids: with ``network``: the signals (``None``: every one; RESCO's lights on its Ingolstadt maps).
    :param controller_kwargs: the controller class's arguments (with a name).
    """
    from agents import make_controller

    scenario = config.scenario  # its defaults (agents.scenario_defaults): RESCO's guard-free form on its maps
    first = make_controller(controller, scenario, **controller_kwargs) if isinstance(controller, str) else controller
    env = make_signals(first, config, network, tls_ids)
    try:
        agents = list(env.possible_agents)
        if len(agents) > 1 and not isinstance(controller, str):
            raise InputError(f"{len(agents)} signals: give the controller's name, one controller is made per signal")
        controllers = {a: first if i == 0 else make_controller(controller, scenario, **controller_kwargs)
                       for i, a in enumerate(agents)}
        for a, c in controllers.items():  # a controller that checks its fit to the signal: now, before SUMO starts
            check = getattr(c, "check", None)
            if callable(check):
                check(env.junction(a))
        results = tuple(run_episode(env, controllers, seed + i) for i in range(episodes))
    finally:
        env.close()
    return Evaluation(results, network=network)


def evaluate(controller: Any, config: EnvConfig, episodes: int, seed: int, network: bool = False, tls_ids: Any = None,
             **controller_kwargs: Any) -> dict[str, Any]:
    """:func:`evaluation`'s figures as a dict (:meth:`train.figures.Evaluation.as_dict`: one intersection's, or the
    network's with the per-signal breakdown).

    :param controller: a controller, or its command-line name (see :func:`agents.make_controller`).
    :param config: the environment's configuration.
    :param episodes: K.
    :param seed: S.
    :param network: every signal of the network, each its own controller.
    :param tls_ids: with ``network``: the signals (``None``: every one).
    :param controller_kwargs: the controller class's arguments (with a name).
    """
    return evaluation(controller, config, episodes, seed, network, tls_ids, **controller_kwargs).as_dict()


@dataclass(frozen=True)
class EvalJob:
    """One controller evaluated on one environment configuration.

    :param controller: the controller's command-line name (see :func:`agents.make_controller`).
    :param env: the environment's configuration.
    :param episodes: K.
    :param seed: S, the first reset seed.
    :param network: every signal of the network, each its own controller.
    :param tls_ids: with ``network``: the signals (``None``: every one).
    """

    controller: str
    env: EnvConfig
    episodes: int
    seed: int
    network: bool = False
    tls_ids: tuple[str, ...] | None = None


def run_job(job: EvalJob) -> dict[str, Any]:
    """A worker's job: :func:`evaluate` with the job's settings, and its wall time (``wall_s``)."""
    from train.options import set_single_thread

    set_single_thread()
    t0 = time.perf_counter()
    result = evaluate(job.controller, job.env, job.episodes, job.seed, job.network, job.tls_ids)
    result["wall_s"] = time.perf_counter() - t0
    return result


def evaluate_many(jobs: list[EvalJob], workers: int = 2, progress: Any = None) -> list[dict[str, Any]]:
    """Run evaluation jobs in ``workers`` processes (one SUMO each), results in job order.

    :param jobs: the jobs.
    :param workers: processes (1: run here, in this process).
    :param progress: called with ``(job, result)`` as each job finishes, if given.
    """
    if workers <= 1:
        out = []
        for job in jobs:
            out.append(run_job(job))
            if progress:
                progress(job, out[-1])
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: list[Any] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
        for fut in as_completed(futures):
            i = futures[fut]
            results[i] = fut.result()
            if progress:
                progress(jobs[i], results[i])
    return results
