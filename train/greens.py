"""``python -m train.greens --controller C [--observation O] [--lmp P] [--episodes K] [--seed S] [scenario options]
[--json]``: how often a controller shows each green and for how long (also the ``probecount-greens`` entry point).

The signal's side of a controller's delay: per green phase, the times it was shown in an hour, its mean
duration and its share of the episode, the mean over K episodes from reset seed S. A green's start is read
from the observation's time in phase at the controller's decisions, its end where the next yellow begins.
docs/comparison.md uses it to ask why PPO trails SUMO's actuated program.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from typing import Any

from estimation.checks import InputError
from estimation.cli import run_command
from estimation.files import json_safe
from train.config import check_eval_seeds


def green_service(env: Any, controller: Any, seed: int) -> dict[str, list[float]]:
    """One episode: per green, ``shown`` (times), ``green_s`` (seconds in all) and ``episode_s``.

    A green's start is read at each decision from the observation's time in phase; it ends where the next
    green's yellow and all-red (the configuration's) begin, or at the episode's end.

    :param env: the environment (made by :func:`train.rollouts.make_env` for this controller).
    :param controller: the controller.
    :param seed: the reset seed.
    """
    from agents.base import green_elapsed_s

    obs, info = env.reset(seed=int(seed))
    controller.reset(env)
    cfg = env.unwrapped.config
    transition_s = cfg.yellow_time + cfg.all_red_time
    n = int(env.action_space.n)
    begin = float(info["sim_time"])
    runs: list[tuple[int, float]] = []  # (green, start), in order
    done = False
    while True:
        if not info["in_transition"]:
            green, start = int(info["phase"]), float(info["sim_time"]) - green_elapsed_s(obs, cfg.max_green)
            if not runs or runs[-1][0] != green or abs(runs[-1][1] - start) > 0.5:  # float32 time in phase
                runs.append((green, start))
        if done:
            break
        obs, _reward, terminated, truncated, info = env.step(controller.act(obs, info))
        done = terminated or truncated
    end = float(info["sim_time"])
    shown, green_s = [0] * n, [0.0] * n
    for i, (green, start) in enumerate(runs):
        stop = runs[i + 1][1] - transition_s if i + 1 < len(runs) else end
        shown[green] += 1
        green_s[green] += max(0.0, stop - max(start, begin))
    return {"shown": shown, "green_s": green_s, "episode_s": end - begin}


def summarize(episodes: list[dict[str, list[float]]]) -> list[dict[str, float]]:
    """Per green: ``shown_per_h``, ``mean_green_s`` and ``share`` (of the episodes' time), over the episodes."""
    hours = sum(e["episode_s"] for e in episodes) / 3600.0
    out = []
    for g in range(len(episodes[0]["shown"])):
        shown = sum(e["shown"][g] for e in episodes)
        seconds = sum(e["green_s"][g] for e in episodes)
        out.append({"green": g, "shown_per_h": shown / hours, "mean_green_s": seconds / shown if shown else 0.0,
                    "share": seconds / (3600.0 * hours)})
    return out


def _main(argv: Sequence[str] | None) -> int:
    from train.evaluate import build_parser, controller_and_env, parse_greens
    from train.options import set_single_thread
    from train.rollouts import make_env

    parser = build_parser()
    parser.prog, parser.description = "python -m train.greens", __doc__.split("\n\n")[0]
    args = parser.parse_args(argv)
    check_eval_seeds("--seed", args.seed, args.episodes)
    if args.network or args.tls_ids is not None:
        raise InputError("--network, --tls-ids: one signal only here (the greens of one controller)")
    greens = parse_greens(args.greens, args.controller)
    controller, config = controller_and_env(args, **({"greens": greens} if greens else {}))
    set_single_thread()
    env = make_env(controller, config)
    try:
        service = summarize([green_service(env, controller, args.seed + i) for i in range(args.episodes)])
    finally:
        env.close()
    if args.json:
        print(json.dumps(json_safe({"controller": args.controller, "observation": args.observation, "lmp": args.lmp,
                                    "episodes": args.episodes, "seed": args.seed, "greens": service})))
        return 0
    print(f"{args.controller}, observation {args.observation}: {args.episodes} episodes, "
          f"seeds {args.seed}..{args.seed + args.episodes - 1}")
    for g in service:
        print(f"  green {g['green']}: shown {g['shown_per_h']:5.1f} times an hour, mean {g['mean_green_s']:5.1f} s, "
              f"{100 * g['share']:4.1f} % of the time")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.greens``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
