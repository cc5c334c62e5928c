"""Evaluate a controller on held-out traffic seeds (the library is :mod:`train.rollouts`).

```
python -m train.evaluate --controller fixed-oracle|fixed-detector|fixed-probe|max-pressure|longest-queue|actuated|ppo:PATH|dqn:PATH
       [--observation estimated|true|probe] [--lmp P] [--episodes K] [--seed S] [--json]
       [--greens G1,G2,...] [--network [--tls-ids ID,ID,...]] [scenario options: --scenario resco:NAME --sumo-binary PATH --net-file --route-file --tls-id --begin-time
       --episode-seconds --delta-time --sample-size --rho-source --model]
```

(also ``python train/evaluate.py`` and the ``probecount-evaluate`` entry point). Episode ``i``
resets with seed ``S+i`` for every controller, so all meet the same traffic; ``S`` and
``S+K-1`` must be below 2^32, where training seeds never are.

``--network`` (implied by a multi-signal ``--scenario`` such as ``resco:grid4x4``) runs the controller on
every signal of the network (the default: the arterial of :mod:`envs.arterial`), each signal its own
controller (:mod:`train.rollouts`: one loop for one signal or many), and reports the network-wide delay with a
per-signal breakdown (:mod:`train.figures`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, positive_int, run_command
from estimation.files import json_safe
from train.config import EVAL_SEED, SEED_SPACE, check_eval_seeds
from train.options import (
    OBSERVATION_CHOICES,
    add_scenario_options,
    check_layout,
    controller_help,
    env_config,
    runs_network,
)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="python -m train.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--controller", required=True,
                        help=controller_help())
    parser.add_argument("--observation", choices=OBSERVATION_CHOICES, default="estimated",
                        help="counts the controller sees (default estimated)")
    parser.add_argument("--lmp", type=lmp_arg(), default=0.3, help="probe share (default 0.3)")
    parser.add_argument("--episodes", type=positive_int("--episodes"), default=5, help="K (default 5)")
    parser.add_argument("--seed", type=number_arg("--seed", 0, SEED_SPACE - 1, integer=True), default=EVAL_SEED,
                        help=f"S: episode i resets with seed S+i (default {EVAL_SEED})")
    parser.add_argument("--greens", help="fixed: green durations (s), comma-separated, one per green phase")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--network", action="store_true",
                        help="every signal of the network, each its own controller (implied by a multi-signal "
                             "--scenario; default network: the arterial)")
    parser.add_argument("--tls-ids", help="with --network: the signals to control, comma-separated (default all)")
    add_scenario_options(parser)
    return parser


def parse_greens(text: str | None, controller: str) -> tuple[float, ...] | None:
    """``--greens``: the fixed plan's green durations, or ``None`` when not given.

    :param text: the option's value.
    :param controller: the ``--controller`` it goes with (``fixed`` or ``fixed-oracle`` only).
    :raises InputError: another controller, not numbers separated by commas, or a duration not above 0.
    """
    if text is None:
        return None
    if controller not in ("fixed", "fixed-oracle"):
        raise InputError("--greens: only for --controller fixed")
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"--greens: expected seconds separated by commas, got {text!r}") from None
    if not values or any(not (v > 0 and math.isfinite(v)) for v in values):
        raise InputError(f"--greens: durations must be > 0, got {text!r}")
    return values


def controller_and_env(args: argparse.Namespace, **controller_kwargs: Any) -> tuple[Any, Any]:
    """The controller and the environment's configuration of a command line, checked (one intersection).

    :param args: parsed arguments with ``controller``, ``observation``, ``lmp`` and the scenario options.
    :param controller_kwargs: passed to :func:`agents.make_controller`.
    :raises InputError: a bad scenario, network or controller.
    """
    env = env_config(args, observation=args.observation, lmp=args.lmp)
    check_layout(env)
    return checked_controller(args.controller, env.scenario, **controller_kwargs), env


def checked_controller(name: str, scenario: str | None = None, **controller_kwargs: Any) -> Any:
    """The controller of ``--controller NAME`` (:func:`agents.make_controller`) on ``scenario``'s defaults.

    :raises InputError: ``--controller: ...``, an unknown name or a model that cannot be loaded.
    """
    from agents import make_controller

    try:
        return make_controller(name, scenario, **controller_kwargs)
    except InputError as exc:
        raise InputError(f"--controller: {exc}") from None


LABELS = {"mean_delay_s": "mean delay per vehicle (s)", "mean_delay_completed_s": "  of completed trips only (s)",
          "mean_travel_time_s": "travel time, completed trips (s)", "mean_queue_veh": "mean queue (veh)",
          "throughput_veh": "throughput (veh)", "unfinished_veh": "still waiting at the end (veh)",
          "resco_delay_s": "RESCO's delay (s)"}
NETWORK_LABELS = {"mean_delay_s": "network delay per vehicle (s)",
                  "mean_delay_completed_s": "  of completed trips only (s)",
                  "mean_travel_time_s": "travel time, completed trips (s)", "throughput_veh": "completed trips (veh)",
                  "unfinished_veh": "still in or waiting at the end (veh)", "resco_delay_s": "RESCO's delay (s)"}


def figure_lines(result: dict[str, Any], labels: dict[str, str], width: int, tripinfo: bool) -> list[str]:
    """Each figure of ``labels`` with its 95% interval, one line each (RESCO's delay only where measured).

    :param result: :func:`train.rollouts.evaluate`'s.
    :param labels: the figures and their labels.
    :param width: the labels' column.
    :param tripinfo: whether RESCO's delay was measured.
    """
    return [f"  {label:{width}s} {result[key]:9.2f}   95% CI [{result[key + '_ci_low']:.2f}, "
            f"{result[key + '_ci_high']:.2f}]" for key, label in labels.items() if key != "resco_delay_s" or tripinfo]


def format_network(result: dict[str, Any], tripinfo: bool) -> list[str]:
    """The lines ``train.evaluate`` prints for a network: its figures and the per-signal breakdown.

    :param result: :func:`train.rollouts.evaluate`'s with ``network``.
    :param tripinfo: whether RESCO's delay was measured.
    """
    lines = figure_lines(result, NETWORK_LABELS, 36, tripinfo)
    lines.append(f"  {'per signal':36s} {'delay/served (s)':>16s} {'queue (veh)':>12s} {'throughput':>11s}")
    for tls, row in result["signals"].items():
        name = tls if len(tls) <= 36 else tls[:33] + "..."
        lines.append(f"  {name:36s} {row['delay_per_served_s']:16.2f} {row['mean_queue_veh']:12.2f} "
                     f"{row['throughput_veh']:11.0f}")
    return lines


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    check_eval_seeds("--seed", args.seed, args.episodes)
    greens = parse_greens(args.greens, args.controller)
    env = env_config(args, observation=args.observation, lmp=args.lmp)
    network = runs_network(args, env)
    kwargs = {"greens": greens} if greens else {}
    checked_controller(args.controller, env.scenario, **kwargs)
    from agents import controller_config, scenario_defaults
    from train.figures import STANDSTILL_S
    from train.options import set_single_thread
    from train.rollouts import evaluate

    set_single_thread()
    t0 = time.perf_counter()
    # one controller per signal; a model that does not fit a signal: InputError
    result = evaluate(args.controller, env, args.episodes, args.seed, network=network, tls_ids=args.tls_ids, **kwargs)
    arguments = controller_config(args.controller, env.scenario, **kwargs)  # what the controller was built with
    defaults = scenario_defaults(args.controller, env.scenario)
    result.update(controller=args.controller, controller_arguments=arguments, scenario_defaults=defaults,
                  observation=args.observation, lmp=args.lmp,
                  **({"network": True} if network else {}), env=env.to_dict(), wall_s=time.perf_counter() - t0)
    if args.json:
        print(json.dumps(json_safe(result)))
        return 0
    last = args.seed + args.episodes - 1
    if arguments:
        given = ", ".join(f"{k}={v!r}" + (f" (the env's delta_time, {env.delta_time:g} s)"
                                          if k == "decision_s" and v is None else "")
                          for k, v in arguments.items() if k != "greens")
        source = f" ({env.scenario}'s defaults: {', '.join(defaults)})" if defaults else ""
        print(f"controller arguments: {given}{source}")
    seeds = f"{result['episodes']} episodes, seeds {args.seed}..{last} ({result['wall_s']:.1f} s)"
    if network:
        print(f"{args.controller} on {len(result['signals'])} signals, observation {args.observation}, "
              f"LMP {args.lmp:g}: {seeds}")
        print("\n".join(format_network(result, env.tripinfo)))
        return 0
    print(f"{args.controller}, observation {args.observation}, LMP {args.lmp:g}: {seeds}")
    print("\n".join(figure_lines(result, LABELS, 32, env.tripinfo)))
    if result["standstill_episodes"]:
        longest = max(result["per_episode"]["longest_standstill_s"])
        print(f"  {result['standstill_episodes']} of {result['episodes']} episodes stood still over {STANDSTILL_S:.0f} s "
              f"(vehicles halted, none crossed a stop bar; longest {longest:.0f} s): a deadlocked junction or a "
              f"starved approach")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.evaluate``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
