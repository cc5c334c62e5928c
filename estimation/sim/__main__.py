"""Command line of the simulation layer.

``python -m estimation.sim calibrate [--duration S] [--seed K] [--cache-dir DIR | --no-cache]``
    Simulate the calibration run and print SUMO's saturation flow and capacity next to the
    paper's 1800 and 855 veh/h with the relative errors; exit 0 if both are within 5%, else 1.

``python -m estimation.sim simulate --length L (--vc X | --flow F) [--seed K] [--duration S]
[--warmup S] [--offset S] [--out CSV] [--cache-dir DIR]``
    Simulate (or load from the cache) one scenario, print a summary, optionally copy the
    trips CSV to ``--out``.

``python -m estimation.sim timing``
    Print the downstream signal plan.

``python -m estimation.sim bench [--length L] [--vc X] [--duration S]``
    Time one scenario from an empty (temporary) cache.

``python -m estimation.sim headways [--seed K] [--vc X] [--duration S]
[--arrivals metered|unmetered] [--drivers mixed|one] [--json] [--cache-dir DIR]``
    Measure the saturated queue discharge headways at the stop bar (the 5th queued vehicle on,
    every green) and print their mean, SD and count, on the study's 400 m approach at v/c
    ``X`` (default 1.2, the calibration run; cached like every scenario). The env's default
    scenario: ``python -m train.headways``.

Errors are one line on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence

from estimation.checks import InputError
from estimation.cli import Parser, number_arg, run_command, subparsers


def _calibrate(args: argparse.Namespace) -> int:
    from estimation.sim.calibrate import calibrate

    started = time.perf_counter()
    if args.no_cache:
        with tempfile.TemporaryDirectory(prefix="calibrate-") as tmp:
            result = calibrate(args.duration, args.seed, cache_dir=tmp)
    else:
        result = calibrate(args.duration, args.seed, cache_dir=args.cache_dir)
    print(f"calibration run: 400 m, v/c 1.2, {args.duration:g} s after warm-up, seed {args.seed}")
    print(result.report())
    ok = abs(result.saturation_error) <= 0.05 and abs(result.capacity_error) <= 0.05
    print(f"{'within' if ok else 'NOT within'} 5% of the paper ({time.perf_counter() - started:.1f} s)")
    return 0 if ok else 1


def _scenario(args: argparse.Namespace):
    from estimation.sim.run import Scenario, vc_scenario

    common = {"duration_s": args.duration, "warmup_s": args.warmup, "offset_s": args.offset}
    if (args.vc is None) == (args.flow is None):
        raise InputError("give exactly one of --vc and --flow")
    if args.vc is not None:
        return vc_scenario(args.length, args.vc, args.seed, **common)
    return Scenario(args.length, args.flow, args.seed, **common)


def _simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from estimation.sim.run import load_meta, simulate_scenario, trips_path
    from estimation.trips import write_trips_csv

    scenario = _scenario(args)
    started = time.perf_counter()
    trips = simulate_scenario(scenario, args.cache_dir)
    elapsed = time.perf_counter() - started
    meta = load_meta(scenario, args.cache_dir)
    grid = np.arange(0.0, scenario.duration_s, 1.0)
    counts = trips.truth(grid)
    print(f"{scenario.label()}: {len(trips)} vehicles, mean on approach {counts.mean():.1f} (max {counts.max():.0f}), "
          f"mean travel time {trips.travel_time.mean():.1f} s; simulation {meta['wall_s']:.1f} s, this call {elapsed:.1f} s")
    print(f"trips: {trips_path(scenario, args.cache_dir)}")
    if args.out:
        write_trips_csv(trips, args.out)
        print(f"written: {args.out}")
    return 0


def _timing(args: argparse.Namespace) -> int:
    from estimation.sim.approach import DEFAULT_OFFSET_S, downstream_timing

    t = downstream_timing(args.warmup)
    print(f"downstream signal: cycle {t.cycle_s:g} s, green {t.green_s:g} s, yellow {t.yellow_s:g} s, red {t.red_s:g} s, "
          f"green starts at {t.green_start_s:g} s (mod cycle) in the trips' time; upstream green {DEFAULT_OFFSET_S:g} s earlier")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from estimation.sim.run import load_meta, simulate_scenario, vc_scenario

    scenario = vc_scenario(args.length, args.vc, args.seed, duration_s=args.duration)
    with tempfile.TemporaryDirectory(prefix="bench-") as tmp:
        started = time.perf_counter()
        trips = simulate_scenario(scenario, tmp)
        elapsed = time.perf_counter() - started
        meta = load_meta(scenario, tmp)
    print(f"{scenario.label()}: {len(trips)} vehicles; {elapsed:.2f} s from an empty cache "
          f"(SUMO run and network build inside the worker: {meta['wall_s']:.2f} s)")
    return 0


_DRIVERS = {"mixed": "heterogeneous drivers", "one": "one vehicle type"}


def _headways(args: argparse.Namespace) -> int:
    import json

    from estimation.sim.calibrate import study_headways

    seed = args.seed if args.seed is not None else 1
    vc = args.vc if args.vc is not None else 1.2
    duration = args.duration if args.duration is not None else 3600.0
    arrivals = args.arrivals or "metered"
    options = {"upstream_signal": arrivals == "metered"}
    if args.drivers == "one":
        from estimation.sim.approach import ONE_TYPE_VTYPE

        options.update(drivers=None, vtype=ONE_TYPE_VTYPE)
    calibration, stats = study_headways(duration, seed, vc, cache_dir=args.cache_dir, **options)
    per_lane = {"approach_0": {"mean_s": stats.mean_s, "sd_s": stats.sd_s, "count": stats.count}}
    label = (f"study: 400 m, v/c {vc:g}, {arrivals} arrivals, {_DRIVERS[args.drivers]}, {duration:g} s after "
             f"warm-up, seed {seed}; capacity {calibration.capacity_veh_h:.0f} veh/h")
    if args.json:
        print(json.dumps({"scenario": "study", "label": label, **stats.to_dict(), "lanes": per_lane}))
    else:
        print(label)
        print(f"saturated discharge headways (5th queued vehicle on): {stats.line()}")
        if len(per_lane) > 1:
            for lane, s in per_lane.items():
                print(f"  {lane}: mean {s['mean_s']:.3f} s, SD {s['sd_s']:.3f} s, {s['count']} headways")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The command's parser (its options, for ``--help`` and the tests)."""
    from estimation.sim.run import DEFAULT_CACHE_DIR, DEFAULT_DURATION_S, DEFAULT_WARMUP_S

    parser = Parser(prog="python -m estimation.sim", description="SUMO simulation of the test approach")
    sub = subparsers(parser, dest="command", required=True)

    p = sub.add_parser("calibrate", help="measure saturation flow and capacity against the paper's")
    p.add_argument("--duration", type=float, default=3600.0, help="measured window in s (default 3600)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--cache-dir", default=DEFAULT_CACHE_DIR)
    p.add_argument("--no-cache", action="store_true", help="simulate in a temporary folder")
    p.set_defaults(func=_calibrate)

    p = sub.add_parser("simulate", help="simulate (or load) one scenario")
    p.add_argument("--length", type=float, required=True, help="approach length in m")
    p.add_argument("--vc", type=float, help="demand as v/c of 855 veh/h")
    p.add_argument("--flow", type=float, help="demand in veh/h")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--duration", type=float, default=DEFAULT_DURATION_S)
    p.add_argument("--warmup", type=float, default=DEFAULT_WARMUP_S)
    p.add_argument("--offset", type=float, default=None, help="downstream minus upstream green onset, s")
    p.add_argument("--out", help="also write the trips CSV here")
    p.add_argument("--cache-dir", default=DEFAULT_CACHE_DIR)
    p.set_defaults(func=_simulate)

    p = sub.add_parser("timing", help="print the downstream signal plan")
    p.add_argument("--warmup", type=float, default=DEFAULT_WARMUP_S)
    p.set_defaults(func=_timing)

    p = sub.add_parser("bench", help="time one scenario from an empty cache")
    p.add_argument("--length", type=float, default=400.0)
    p.add_argument("--vc", type=float, default=1.1)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--duration", type=float, default=DEFAULT_DURATION_S)
    p.set_defaults(func=_bench)

    p = sub.add_parser("headways", help="measure the saturated discharge headways at the stop bar")
    p.add_argument("--seed", type=number_arg("--seed", 0, 2**32 - 1, integer=True), default=None,
                   help="seed of the arrivals, drivers and SUMO (default 1)")
    p.add_argument("--vc", type=number_arg("--vc", 0.0, 2.0, low_open=True), default=None,
                   help="demand as v/c of 855 veh/h (default 1.2)")
    p.add_argument("--duration", type=number_arg("--duration", 600.0, 86400.0), default=None,
                   help="measured window in s (default 3600)")
    p.add_argument("--arrivals", choices=["metered", "unmetered"], default=None,
                   help="arrivals through the upstream signal (default) or straight onto the approach")
    p.add_argument("--drivers", choices=["mixed", "one"], default="mixed",
                   help="the heterogeneous driver mix (default) or one vehicle type for all")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--cache-dir", default=None, help=f"simulation cache (default {DEFAULT_CACHE_DIR})")
    p.set_defaults(func=_headways)

    return parser


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "offset", "absent") is None:
        from estimation.sim.approach import DEFAULT_OFFSET_S

        args.offset = DEFAULT_OFFSET_S
    try:
        return int(args.func(args))
    except RuntimeError as exc:  # SUMO or netconvert failed
        raise InputError(str(exc)) from None


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m estimation.sim``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
