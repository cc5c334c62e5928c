"""``python -m train.headways [--seed S] [--drivers mixed|one] [--json]``: the saturated discharge headways of
the environment's default scenario (also the ``probecount-headways`` entry point).

One hour of the default scenario under its own actuated program, with SUMO seed ``S`` (default 0): the
headways at the stop bars of the four through-and-right lanes, from the 5th vehicle of a standing queue on
(the measure of :func:`estimation.sim.headways.measure_sumo_headways`; ``python -m estimation.sim headways``
measures the study's approach). ``--drivers one`` runs the scenario with one vehicle type for every vehicle
(the traffic before the driver mix).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence

from estimation.cli import Parser, number_arg, run_command

DRIVERS = {"mixed": "heterogeneous drivers", "one": "one vehicle type"}


def env_headways(seed: int = 0, drivers: str = "mixed", cache_dir: str | None = None) -> tuple:
    """The headways of the default scenario: ``(HeadwayStats, per-lane dict, label)``.

    :param seed: SUMO's seed.
    :param drivers: ``"mixed"`` (the scenario's driver mix) or ``"one"`` (one vehicle type).
    :param cache_dir: where the scenario's files are built (default the env's cache).
    """
    from envs.scenario import APPROACHES, ScenarioConfig, approach_edge, build_scenario
    from estimation.sim.headways import measure_sumo_headways

    cfg = ScenarioConfig() if drivers == "mixed" else ScenarioConfig(drivers=None)
    files = build_scenario(cfg, cache_dir)
    lanes = [f"{approach_edge(a)}_0" for a in APPROACHES]
    stats, per_lane = measure_sumo_headways(files.net_file, files.route_file, lanes, seed=seed,
                                            end_s=cfg.begin_time + cfg.episode_seconds, begin_s=cfg.begin_time)
    label = (f"env default scenario: through-and-right lanes {', '.join(lanes)}, its actuated program, "
             f"{DRIVERS[drivers]}, {cfg.episode_seconds:g} s, SUMO seed {seed}")
    return stats, per_lane, label


def build_parser() -> Parser:
    p = Parser(prog="python -m train.headways", description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=number_arg("--seed", 0, 2**31 - 1, integer=True), default=0,
                   help="SUMO's seed (default 0)")
    p.add_argument("--drivers", choices=list(DRIVERS), default="mixed",
                   help="the scenario's driver mix (default) or one vehicle type for all")
    p.add_argument("--cache-dir", default=None, help="where the scenario's files are built (default the env's cache)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    stats, per_lane, label = env_headways(args.seed, args.drivers, args.cache_dir)
    if args.json:
        print(json.dumps({"scenario": "env", "label": label, **stats.to_dict(), "lanes": per_lane}))
        return 0
    print(label)
    print(f"saturated discharge headways (5th queued vehicle on): {stats.line()}")
    for lane, s in per_lane.items():
        print(f"  {lane}: mean {s['mean_s']:.3f} s, SD {s['sd_s']:.3f} s, {s['count']} headways")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.headways``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
