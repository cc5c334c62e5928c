"""Evaluation rollouts: K episodes of one controller on K traffic seeds, with 95% confidence intervals.

Episode ``i`` resets the environment with ``seed=S+i`` whatever the controller, so every
controller meets the same traffic (and, at the same LMP, the same probe vehicles): the
differences come from the controller. A controller is deterministic (the SB3 policies act
deterministically), so the same arguments give the same figures.

Figures per episode, from the environment's ``episode_summary``: mean delay per vehicle over
every vehicle due in the episode (``mean_delay_all_s``: a controller that never serves a
movement cannot hide the vehicles it keeps waiting), the same over completed trips only
(SUMO's mean timeLoss), mean travel time of the completed trips, mean queue (halting vehicles
on the approaches, time-averaged), throughput (vehicles that crossed a stop bar) and the
vehicles still waiting at the end (in the network or not yet inserted), and, with the env's ``tripinfo``
(RESCO's scenarios), RESCO's delay (``resco_delay_s``; NaN otherwise). Each is reported as the
mean over episodes with a 95% confidence interval from the t distribution.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from envs.config import EnvConfig
from train.stats import mean_ci

METRICS = ("mean_delay_s", "mean_delay_completed_s", "mean_travel_time_s", "mean_queue_veh", "throughput_veh",
           "unfinished_veh", "resco_delay_s")
STANDSTILL_S = 300.0  # an episode with a longer standstill (no stop-bar crossing while vehicles halt) is counted


def episode_metrics(summary: dict[str, Any]) -> dict[str, float]:
    """The evaluation figures of one episode.

    :param summary: ``info["episode_summary"]`` of the last step.
    """
    return {
        "mean_delay_s": float(summary["mean_delay_all_s"]),
        "mean_delay_completed_s": float(summary["mean_delay_s"]),
        "mean_travel_time_s": float(summary["mean_travel_time_s"]),
        "mean_queue_veh": float(summary["mean_queue_veh"]),
        "throughput_veh": float(summary["throughput_veh"]),
        "unfinished_veh": float(summary["vehicles_in_network"] + summary["vehicles_waiting_to_depart"]),
        "resco_delay_s": float(summary.get("resco_delay_s", math.nan)),  # with the env's tripinfo only
        "completed_trips": float(summary["completed_trips"]),
        "probe_share": float(summary["probe_share"]),
        "longest_standstill_s": float(summary.get("longest_standstill_s", math.nan)),  # single intersections
    }


def make_env(controller: Any, config: EnvConfig) -> Any:
    """The environment for ``controller``: the user's configuration with the controller's overrides.

    :param controller: a :class:`agents.base.Controller`.
    :param config: the environment's configuration.
    """
    import gymnasium as gym

    import envs

    return gym.make(envs.ENV_ID, config=config, **controller.env_overrides(config))


def run_episode(env: Any, controller: Any, seed: int, trace: bool = False) -> dict[str, Any]:
    """One episode; returns its figures (and, with ``trace``, the counts at every decision).

    :param env: the environment (made by :func:`make_env` for this controller).
    :param controller: the controller.
    :param seed: the reset seed (traffic and probe draws).
    :param trace: also return ``time``, ``true_counts`` and ``estimated_counts`` per decision.
    """
    obs, info = env.reset(seed=int(seed))
    controller.reset(env)
    times, true, est = [], [], []
    done = False
    while not done:
        obs, _reward, terminated, truncated, info = env.step(controller.act(obs, info))
        done = terminated or truncated
        if trace:
            times.append(info["sim_time"])
            true.append(info["true_counts"].tolist())
            est.append(info["estimated_counts"].tolist())
    out: dict[str, Any] = episode_metrics(info["episode_summary"])
    out["seed"] = int(seed)
    if trace:
        out.update(time=times, true_counts=true, estimated_counts=est)
    return out


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Means and 95% confidence intervals over episodes.

    Keys: each of :data:`METRICS`, ``<metric>_ci_low`` and ``<metric>_ci_high``,
    ``episodes`` (the count), ``seeds``, ``per_episode``, and ``standstill_episodes``: the episodes whose
    longest standstill (no vehicle crossed a stop bar while vehicles halted) passed :data:`STANDSTILL_S`,
    a junction deadlocked or an approach starved.

    :param episodes: results of :func:`run_episode`.
    """
    out: dict[str, Any] = {}
    for key in METRICS:
        m, lo, hi = mean_ci([e[key] for e in episodes])
        out[key], out[f"{key}_ci_low"], out[f"{key}_ci_high"] = m, lo, hi
    out["episodes"] = len(episodes)
    out["seeds"] = [e["seed"] for e in episodes]
    out["per_episode"] = {key: [e[key] for e in episodes] for key in METRICS + ("completed_trips", "probe_share")}
    out["per_episode"]["longest_standstill_s"] = [e.get("longest_standstill_s", math.nan) for e in episodes]
    out["standstill_episodes"] = sum(1 for e in episodes if e.get("longest_standstill_s", 0.0) > STANDSTILL_S)
    return out


def evaluate(controller: Any, config: EnvConfig, episodes: int, seed: int) -> dict[str, Any]:
    """``episodes`` episodes of ``controller`` on the reset seeds ``seed .. seed+episodes-1``.

    :param controller: a controller, or its command-line name (see :func:`agents.make_controller`).
    :param config: the environment's configuration.
    :param episodes: K.
    :param seed: S.
    """
    from agents import make_controller

    if isinstance(controller, str):
        controller = make_controller(controller)
    env = make_env(controller, config)
    try:
        results = [run_episode(env, controller, seed + i) for i in range(episodes)]
    finally:
        env.close()
    return summarize(results)


@dataclass(frozen=True)
class EvalJob:
    """One controller evaluated on one environment configuration.

    :param controller: the controller's command-line name (see :func:`agents.make_controller`).
    :param env: the environment's configuration.
    :param episodes: K.
    :param seed: S, the first reset seed.
    """

    controller: str
    env: EnvConfig
    episodes: int
    seed: int


def run_job(job: EvalJob) -> dict[str, Any]:
    """A worker's job: :func:`evaluate` with the job's settings, and its wall time (``wall_s``)."""
    from agents import make_controller
    from train.options import set_single_thread

    set_single_thread()
    t0 = time.perf_counter()
    controller = make_controller(job.controller)
    result = evaluate(controller, job.env, job.episodes, job.seed)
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
