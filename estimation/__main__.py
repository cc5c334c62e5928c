"""``python -m estimation estimate TRIPS.csv --rho R | --lmp P [options]``: run the estimator on a trips CSV.

The filter's rho is the LMP the user assumes (``--rho``), as for a probe-only user, who cannot
know the realized probe share without counting every vehicle; with ``--lmp`` the probes are
drawn at that LMP and rho defaults to it. Bad input gets one line on stderr naming the file,
line and column, and exit status 2; no output file is written unless the run succeeds. The
estimates CSV writes every number so that it reads back to the same float.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from estimation.batch import BatchResult, draw_probes, run_batch
from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, positive_int, run_command, subparsers
from estimation.config import MODELS, RHO_SOURCES, FilterConfig
from estimation.files import write_csv
from estimation.trips import read_trips_csv

OUT_COLUMNS = ["time", "interval", "probe_arrivals", "probe_departures", "travel_time", "prior", "posterior",
               "gain", "variance", "truth", "updated"]


def _interval(text: str) -> str | float:
    if text == "variable":
        return text
    try:
        return number_arg("--interval", 0.0, low_open=True)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be 'variable' or a positive number of seconds, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="python -m estimation", description="Probe-vehicle Kalman-filter vehicle-count estimation.")
    sub = subparsers(parser, dest="command", required=True)
    est = sub.add_parser("estimate", help="estimate the vehicle count on one approach from a trips CSV")
    est.add_argument("trips", metavar="TRIPS.csv", help="columns vehicle_id,entry_time,exit_time[,is_probe][,middle_time]")
    est.add_argument("--model", choices=MODELS, default="paper", help="the paper's filter or the improved one")
    est.add_argument("--rho", type=lmp_arg("--rho"),
                     help="the LMP the filter assumes (required with the file's is_probe column; default --lmp)")
    est.add_argument("--sample-size", type=positive_int("--sample-size"), default=5,
                     help="n, probes per variable interval (default 5)")
    est.add_argument("--interval", type=_interval, default="variable", help="'variable' or a fixed length in seconds")
    est.add_argument("--rho-source", choices=RHO_SOURCES, default="fixed", help="fixed rho or a loop detector (Eq. 16)")
    est.add_argument("--cycle", type=number_arg("--cycle", 0.0, low_open=True), default=None,
                     help="signal cycle length (s), used by --model improved")
    est.add_argument("--green", type=number_arg("--green", 0.0, low_open=True), default=None,
                     help="seconds of each cycle in which the stop bar discharges (green plus yellow); with --cycle "
                          "it enables the improved model's queue measurement (needs middle_time)")
    est.add_argument("--green-start", type=number_arg("--green-start"), default=0.0,
                     help="time of one green onset (s, default 0)")
    est.add_argument("--lmp", type=lmp_arg(), help="draw probe samples at this LMP, ignoring is_probe")
    est.add_argument("--samples", type=positive_int("--samples"), default=1,
                     help="number of probe samples with --lmp (default 1)")
    est.add_argument("--seed", type=number_arg("--seed", 0, integer=True), default=0,
                     help="seed of the probe draws (default 0)")
    est.add_argument("--out", help="write one row per estimation instant (single probe set only)")
    est.add_argument("--json", action="store_true", help="print a JSON summary")
    return parser


def run(args: argparse.Namespace) -> tuple[dict, BatchResult]:
    """The estimate command's work; returns its summary and the batch result."""
    n = args.sample_size
    if args.lmp is None and args.samples != 1:
        raise InputError("--samples: needs --lmp (the file's is_probe column is one probe set)")
    if args.out and args.samples != 1:
        raise InputError("--out: writes one probe set's estimates; use --samples 1")
    if args.lmp is None and args.rho is None:
        raise InputError("--rho: give the LMP the filter assumes (the file's realized probe share needs every "
                         "vehicle, which a probe-only user does not have), or draw probes with --lmp")
    trips = read_trips_csv(args.trips)
    if args.lmp is not None:
        probes = draw_probes(len(trips), args.lmp, args.samples, np.random.default_rng(args.seed))
        rho = args.lmp if args.rho is None else args.rho
    else:
        if trips.is_probe is None:
            raise InputError(f"{args.trips}:1: missing column 'is_probe' (or draw probes with --lmp)")
        probes = trips.is_probe[None, :]
        rho = args.rho
        if not trips.is_probe.any():
            raise InputError(f"{args.trips}: column 'is_probe': no probe vehicles in the file")
        if args.interval == "variable" and trips.is_probe.sum() < n:
            raise InputError(f"{args.trips}: column 'is_probe': {int(trips.is_probe.sum())} probes, fewer than the sample size {n}")
    if args.rho_source == "middle" and trips.middle is None:
        raise InputError(f"{args.trips}:1: missing column 'middle_time' (needed by --rho-source middle)")
    config = FilterConfig(rho=rho, model=args.model, sample_size=n, interval=args.interval,
                          rho_source=args.rho_source, cycle_s=args.cycle, green_s=args.green,
                          green_start_s=args.green_start)
    result = run_batch(trips, probes, config)
    summary = result.summary()
    if summary["samples_with_estimates"] == 0:
        if config.variable:
            raise InputError(f"{args.trips}: no probe sample has {n} probe exits: nothing to estimate")
        raise InputError(f"{args.trips}: --interval {args.interval:g} s is longer than the trips: nothing to estimate")
    summary.update({"model": args.model, "rho": rho, "sample_size": n, "interval": args.interval,
                    "rho_source": args.rho_source, "lmp": args.lmp, "vehicles": len(trips)})
    return summary, result


def estimate_rows(result: BatchResult) -> list[list]:
    """One row per estimation instant of the first probe set, floats written as ``repr`` (read back exactly)."""
    rows = []
    for k in np.flatnonzero(result.valid[0]):
        rows.append([repr(float(result.time[0, k])), repr(float(result.interval[0, k])),
                     int(result.probe_arrivals[0, k]), int(result.probe_departures[0, k]),
                     repr(float(result.travel_time[0, k])), repr(float(result.prior[0, k])),
                     repr(float(result.posterior[0, k])), repr(float(result.gain[0, k])),
                     repr(float(result.variance[0, k])), int(result.truth[0, k]), int(result.updated[0, k])])
    return rows


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    summary, result = run(args)
    if args.out:
        write_csv(args.out, OUT_COLUMNS, estimate_rows(result))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['vehicles']} vehicles, model {summary['model']}, rho {summary['rho']:g}, n {summary['sample_size']}, "
              f"interval {summary['interval']}, {summary['samples']} probe sample(s)")
        def num(key: str, fmt: str) -> str:
            return "n/a" if summary.get(key) is None else format(summary[key], fmt)

        print(f"RRMSE {num('rrmse', '.1f')} %, RMSE {num('rmse', '.2f')} veh, {summary['estimates']:.1f} estimates, "
              f"mean interval {num('mean_interval_s', '.1f')} s, max {num('max_interval_s', '.1f')} s")
        print(f"every second (what a controller reads): RRMSE {num('grid_rrmse', '.1f')} %, "
              f"RMSE {num('grid_rmse', '.2f')} veh, bias {num('grid_bias', '+.2f')} veh")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m estimation``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
