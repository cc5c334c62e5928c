"""Evaluation rollouts: K episodes of one controller on K traffic seeds, with 95% confidence intervals.

```
python train/evaluate.py --controller fixed|max-pressure|longest-queue|actuated|ppo:PATH|dqn:PATH
       [--observation estimated|true|probe] [--lmp P] [--episodes K] [--seed S] [--json]
       [--greens G1,G2,...] [scenario options: --net-file --route-file --tls-id --begin-time
       --episode-seconds --delta-time --sample-size --rho-source --model]
```

Episode ``i`` resets the environment with ``seed=S+i`` whatever the controller, so every
controller meets the same traffic (and, at the same LMP, the same probe vehicles): the
differences come from the controller. A controller is deterministic (the SB3 policies act
deterministically), so the same arguments give the same figures.

Figures per episode: mean delay per vehicle over every vehicle due in the episode (a
completed trip's SUMO time loss plus its departure delay; a vehicle still in the network
or still waiting to be inserted at the end counts its delay so far, so that a controller
that never serves a movement cannot hide the vehicles it keeps waiting), the same over
completed trips only (SUMO's mean timeLoss, the environment's ``mean_delay_s``), mean
travel time of the completed trips, mean queue (halting vehicles on the approaches,
time-averaged), throughput (vehicles that crossed a stop bar) and the vehicles still
waiting at the end (in the network or not yet inserted). Each is reported as the mean over
episodes with a 95% confidence interval from the t distribution.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as `python train/evaluate.py`
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from train.common import (OBSERVATION_CHOICES, OneLineParser, UsageError, add_scenario_options, check_env_kwargs,
                          check_layout, fail, lmp_value, mean_ci, positive_int, scenario_kwargs)

METRICS = ("mean_delay_s", "mean_delay_completed_s", "mean_travel_time_s", "mean_queue_veh", "throughput_veh",
           "unfinished_veh")


def unfinished_delay(env: Any) -> tuple[float, int]:
    """Delay so far of the vehicles not finished at the end of the episode, and their number.

    A vehicle in the network counts its time loss plus its departure delay so far; a
    vehicle still waiting to be inserted counts its departure delay so far.

    :param env: the environment, after the episode's last step (SUMO still running).
    """
    api = env.unwrapped.sumo_api
    total, n = 0.0, 0
    for vid in api.vehicle.getIDList():
        total += float(api.vehicle.getTimeLoss(vid)) + float(api.vehicle.getDepartDelay(vid))
        n += 1
    for vid in api.simulation.getPendingVehicles():
        total += max(0.0, float(api.vehicle.getDepartDelay(vid)))
        n += 1
    return total, n


def episode_metrics(summary: dict[str, Any], unfinished: tuple[float, int] = (0.0, 0)) -> dict[str, float]:
    """The evaluation figures of one episode.

    ``mean_delay_s`` is over every vehicle due in the episode: a completed trip counts its
    time loss plus its departure delay, an unfinished one its delay so far (so a
    controller cannot lower it by never serving a movement);
    ``mean_delay_completed_s`` is SUMO's mean time loss of the completed trips only.

    :param summary: ``info["episode_summary"]`` of the last step.
    :param unfinished: from :func:`unfinished_delay`.
    """
    done = int(summary["completed_trips"])
    completed = 0.0
    if done:
        completed = done * (float(summary["mean_delay_s"]) + float(summary["mean_depart_delay_s"]))
    total_delay, n_unfinished = unfinished
    vehicles = done + n_unfinished
    return {
        "mean_delay_s": (completed + total_delay) / vehicles if vehicles else math.nan,
        "mean_delay_completed_s": float(summary["mean_delay_s"]),
        "mean_travel_time_s": float(summary["mean_travel_time_s"]),
        "mean_queue_veh": float(summary["mean_queue_veh"]),
        "throughput_veh": float(summary["throughput_veh"]),
        "unfinished_veh": float(summary["vehicles_in_network"] + summary["vehicles_waiting_to_depart"]),
        "completed_trips": float(done),
        "probe_share": float(summary["probe_share"]),
    }


def make_env(controller: Any, env_kwargs: dict[str, Any]) -> Any:
    """The environment for ``controller``: the user's arguments with the controller's overrides.

    :param controller: a :class:`agents.base.Controller`.
    :param env_kwargs: :class:`envs.config.EnvConfig` fields.
    """
    import gymnasium as gym

    import envs  # noqa: F401 - registers the environment

    config = check_env_kwargs(env_kwargs)
    kwargs = {**env_kwargs, **controller.env_overrides(config)}
    return gym.make(envs.ENV_ID, **kwargs)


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
    out: dict[str, Any] = episode_metrics(info["episode_summary"], unfinished_delay(env))
    out["seed"] = int(seed)
    if trace:
        out.update(time=times, true_counts=true, estimated_counts=est)
    return out


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Means and 95% confidence intervals over episodes.

    Keys: each of :data:`METRICS`, ``<metric>_ci_low`` and ``<metric>_ci_high``,
    ``episodes`` (the count), ``seeds`` and ``per_episode``.

    :param episodes: results of :func:`run_episode`.
    """
    out: dict[str, Any] = {}
    for key in METRICS:
        m, lo, hi = mean_ci([e[key] for e in episodes])
        out[key], out[f"{key}_ci_low"], out[f"{key}_ci_high"] = m, lo, hi
    out["episodes"] = len(episodes)
    out["seeds"] = [e["seed"] for e in episodes]
    out["per_episode"] = {key: [e[key] for e in episodes] for key in METRICS + ("completed_trips", "probe_share")}
    return out


def evaluate(controller: Any, env_kwargs: dict[str, Any], episodes: int, seed: int) -> dict[str, Any]:
    """``episodes`` episodes of ``controller`` on the reset seeds ``seed .. seed+episodes-1``.

    :param controller: a controller, or its command-line name (see :func:`agents.make_controller`).
    :param env_kwargs: :class:`envs.config.EnvConfig` fields.
    :param episodes: K.
    :param seed: S.
    """
    from agents import make_controller

    if isinstance(controller, str):
        controller = make_controller(controller)
    env = make_env(controller, env_kwargs)
    try:
        results = [run_episode(env, controller, seed + i) for i in range(episodes)]
    finally:
        env.close()
    return summarize(results)


def _job(job: dict[str, Any]) -> dict[str, Any]:
    """A worker's job: one controller, its episodes (see :func:`evaluate_many`)."""
    from train.common import set_single_thread

    set_single_thread()
    from agents import make_controller

    t0 = time.perf_counter()
    controller = make_controller(job["controller"], **job.get("controller_kwargs", {}))
    result = evaluate(controller, job["env_kwargs"], job["episodes"], job["seed"])
    result["wall_s"] = time.perf_counter() - t0
    return {**{k: v for k, v in job.items() if k != "controller_kwargs"}, **result}


def evaluate_many(jobs: list[dict[str, Any]], workers: int = 2, progress: Any = None) -> list[dict[str, Any]]:
    """Run evaluation jobs in ``workers`` processes (one SUMO each), results in job order.

    :param jobs: dicts with ``controller`` (a command-line name), ``env_kwargs``,
        ``episodes``, ``seed`` and optionally ``controller_kwargs``; other keys are copied
        to the result.
    :param workers: processes (1: run here, in this process).
    :param progress: called with each finished result, if given.
    """
    if workers <= 1:
        out = []
        for job in jobs:
            out.append(_job(job))
            if progress:
                progress(out[-1])
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    results: list[Any] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(_job, job): i for i, job in enumerate(jobs)}
        from concurrent.futures import as_completed

        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            if progress:
                progress(results[futures[fut]])
    return results


def json_safe(value: Any) -> Any:
    """``value`` with NaN and infinities as ``None`` (strict JSON) and numpy scalars as floats.

    :param value: nested dicts, lists and numbers.
    """
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    try:
        f = float(value)
    except (TypeError, ValueError):
        return str(value)
    return f if math.isfinite(f) else None


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python train/evaluate.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--controller", required=True,
                        help="fixed, max-pressure, longest-queue, actuated, ppo:PATH or dqn:PATH")
    parser.add_argument("--observation", choices=OBSERVATION_CHOICES, default="estimated",
                        help="counts the controller sees (default estimated)")
    parser.add_argument("--lmp", type=lmp_value, default=0.3, help="probe share (default 0.3)")
    parser.add_argument("--episodes", type=positive_int("--episodes"), default=5, help="K (default 5)")
    parser.add_argument("--seed", type=int, default=10_000, help="S: episode i resets with seed S+i (default 10000)")
    parser.add_argument("--greens", help="fixed: green durations (s), comma-separated, one per green phase")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    add_scenario_options(parser)
    return parser


def _greens(text: str | None) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"--greens: expected seconds separated by commas, got {text!r}") from None
    if not values or any(not (v > 0 and math.isfinite(v)) for v in values):
        raise UsageError(f"--greens: durations must be > 0, got {text!r}")
    return values


def controller_and_env_kwargs(args: argparse.Namespace, **controller_kwargs: Any) -> tuple[Any, dict[str, Any]]:
    """The controller and the environment's arguments of a command line, checked.

    :param args: parsed arguments with ``controller``, ``observation``, ``lmp`` and the scenario options.
    :param controller_kwargs: passed to :func:`agents.make_controller`.
    :raises UsageError: a bad scenario, network or controller.
    """
    env_kwargs = {"observation": args.observation, "lmp": args.lmp, **scenario_kwargs(args)}
    check_env_kwargs(env_kwargs)
    check_layout(env_kwargs)
    from agents import make_controller

    try:
        return make_controller(args.controller, **controller_kwargs), env_kwargs
    except ValueError as exc:
        raise UsageError(f"--controller: {exc}") from None


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        greens = _greens(args.greens)
        if greens is not None and args.controller != "fixed":
            raise UsageError("--greens: only for --controller fixed")
        controller, env_kwargs = controller_and_env_kwargs(args, **({"greens": greens} if greens else {}))
    except UsageError as exc:
        return fail(str(exc))
    from train.common import set_single_thread

    set_single_thread()
    t0 = time.perf_counter()
    try:
        result = evaluate(controller, env_kwargs, args.episodes, args.seed)
    except ValueError as exc:  # a model that does not fit the environment, bad greens ...
        return fail(str(exc))
    result.update(controller=args.controller, observation=args.observation, lmp=args.lmp,
                  env_kwargs=env_kwargs, wall_s=time.perf_counter() - t0)
    if args.json:
        print(json.dumps(json_safe(result)))
        return 0
    print(f"{args.controller}, observation {args.observation}, LMP {args.lmp:g}: {result['episodes']} episodes, "
          f"seeds {args.seed}..{args.seed + args.episodes - 1} ({result['wall_s']:.1f} s)")
    labels = {"mean_delay_s": "mean delay per vehicle (s)", "mean_delay_completed_s": "  of completed trips only (s)",
              "mean_travel_time_s": "travel time, completed trips (s)",
              "mean_queue_veh": "mean queue (veh)", "throughput_veh": "throughput (veh)",
              "unfinished_veh": "still waiting at the end (veh)"}
    for key, label in labels.items():
        print(f"  {label:32s} {result[key]:9.2f}   95% CI [{result[key + '_ci_low']:.2f}, {result[key + '_ci_high']:.2f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
