"""One episode's estimation instants on one approach: what the filter did, next to the truth.

```
python -m train.trace --controller max-pressure|fixed|longest-queue|actuated|ppo:PATH|dqn:PATH
       [--observation estimated] [--lmp P] [--seed S] [--approach A] [--json]
       [scenario options: --net-file --route-file --tls-id --begin-time --episode-seconds
       --delta-time --sample-size --rho-source --model ...]
```

The environment runs with one estimator per approach (``--granularity approach``, the trace's
default and only choice): the filter of the paper's setting.

Runs one episode (reset seed S) with the controller and prints, for every estimation instant
t_k of approach A's streaming estimator: the interval, the probe arrivals A and departures
Dp in it, the prior and posterior counts, the gain, the variance, and the true count at the
first decision at or after t_k (at most ``--delta-time`` later); and the share of the
approach's probe exits that left out of queue order, which the ``improved`` model's FIFO
measurement assumes never happens. It is the tool for asking
why a controller on estimated counts did what it did, e.g. which update left an estimate
far from the truth and how long it stayed there.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, run_command
from train.config import EVAL_SEED
from train.options import OBSERVATION_CHOICES, add_scenario_options, controller_help

COLUMNS = ("time_s", "interval_s", "probe_arrivals", "probe_departures", "prior", "posterior", "gain", "variance",
           "true_count")


def trace(controller: Any, config: Any, seed: int, approach: int) -> dict[str, Any]:
    """One episode; the estimation instants of ``approach`` with the true count at each.

    :param controller: a controller, or its command-line name.
    :param config: the environment's :class:`envs.config.EnvConfig`.
    :param seed: the reset seed.
    :param approach: the approach index.
    :raises ValueError: ``approach`` is not an approach of the scenario.
    """
    import numpy as np

    from agents import make_controller
    from train.rollouts import make_signals, run_episode

    if isinstance(controller, str):
        controller = make_controller(controller, config.scenario)
    env = make_signals(controller, config)
    try:
        n = env.unwrapped.n_approaches
        if not 0 <= approach < n:
            raise InputError(f"--approach: the scenario has approaches 0..{n - 1}, got {approach}")
        env.unwrapped.record_events = True
        episode = run_episode(env, dict.fromkeys(env.possible_agents, controller), seed, trace=True).as_dict()
        records = env.unwrapped.estimators[approach].records
        exits = [(e[2], e[4]) for e in env.unwrapped.probe_events if e[0] == "exited" and e[1] == approach]
    finally:
        env.close()
    times = np.asarray(episode["time"])
    true = np.asarray(episode["true_counts"])[:, approach]
    rows = []
    for rec in records:
        i = int(np.searchsorted(times, rec.time, side="left"))
        rows.append({"time_s": rec.time, "interval_s": rec.interval, "probe_arrivals": rec.probe_arrivals,
                     "probe_departures": rec.probe_departures, "prior": rec.prior, "posterior": rec.posterior,
                     "gain": rec.gain, "variance": rec.variance,
                     "true_count": float(true[i]) if i < len(true) else None})
    return {"approach": approach, "seed": seed, "mean_delay_s": episode["mean_delay_s"],
            "probe_exits": len(exits), "out_of_order_exit_share": out_of_order_share(exits), "rows": rows}


def out_of_order_share(exits: list[tuple[float, float]]) -> float | None:
    """The share of probe exits that overtook: left while a probe that entered earlier was
    still on the approach (queue order broken), i.e. entered before the latest entry among
    the probes that left at an earlier time.

    :param exits: ``(exit time, entry time)`` per probe, in exit order.
    """
    if not exits:
        return None
    latest_before, latest, last_t, overtaking = -float("inf"), -float("inf"), None, 0
    for t, entry in exits:
        if t != last_t:
            latest_before, last_t = latest, t
        overtaking += entry < latest_before
        latest = max(latest, entry)
    return overtaking / len(exits)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="python -m train.trace", description=__doc__.split("\n\n")[0])
    parser.add_argument("--controller", required=True,
                        help=controller_help())
    parser.add_argument("--observation", choices=OBSERVATION_CHOICES, default="estimated",
                        help="counts the controller sees (default estimated)")
    parser.add_argument("--lmp", type=lmp_arg(), default=0.3, help="probe share (default 0.3)")
    parser.add_argument("--seed", type=number_arg("--seed", 0, integer=True), default=EVAL_SEED,
                        help=f"the episode's reset seed (default {EVAL_SEED})")
    parser.add_argument("--approach", type=number_arg("--approach", 0, integer=True), default=0,
                        help="approach index (default 0)")
    parser.add_argument("--json", action="store_true", help="print the instants as JSON")
    add_scenario_options(parser)
    return parser


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    from train.evaluate import controller_and_env
    from train.options import set_single_thread

    controller, config = controller_and_env(args)
    if args.granularity is None:  # one approach's filter, as the paper's
        config = replace(config, granularity="approach")
    elif config.granularity != "approach":
        raise InputError("--granularity: the trace follows one approach's filter; give --granularity approach "
                         "(its default)")
    set_single_thread()
    result = trace(controller, config, args.seed, args.approach)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{args.controller}, LMP {args.lmp:g}, seed {args.seed}, approach {args.approach}: "
          f"{len(result['rows'])} estimation instants; episode mean delay {result['mean_delay_s']:.1f} s")
    share = result["out_of_order_exit_share"]
    print(f"{result['probe_exits']} probe exits, "
          f"{'-' if share is None else f'{100 * share:.1f}%'} of them out of queue order (overtaking an earlier entry)")
    print("  ".join(f"{c:>16s}" for c in COLUMNS))
    for row in result["rows"]:
        cells = [f"{row[c]:16.2f}" if isinstance(row[c], float) else f"{row[c]!s:>16s}" for c in COLUMNS]
        print("  ".join(cells))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.trace``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
