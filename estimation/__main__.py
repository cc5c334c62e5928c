"""``python -m estimation estimate TRIPS.csv [options]``: run the estimator on a trips CSV.

Bad input gets one line on stderr naming the file, line and column, and exit status 2;
no output file is written unless the run succeeds.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from estimation.batch import draw_probes, run_batch
from estimation.config import MODELS, RHO_SOURCES, FilterConfig
from estimation.trips import InputError, read_trips_csv, write_atomic_csv

OUT_COLUMNS = ["time", "interval", "probe_arrivals", "probe_departures", "travel_time", "prior", "posterior",
               "gain", "variance", "truth", "updated"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage otherwise)
        raise InputError(message)


def _interval(text: str) -> str | float:
    if text == "variable":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--interval: expected 'variable' or seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"--interval: must be a positive number of seconds, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m estimation", description="Probe-vehicle Kalman-filter vehicle-count estimation.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    est = sub.add_parser("estimate", help="estimate the vehicle count on one approach from a trips CSV")
    est.add_argument("trips", metavar="TRIPS.csv", help="columns vehicle_id,entry_time,exit_time[,is_probe][,middle_time]")
    est.add_argument("--model", choices=MODELS, default="paper", help="the paper's filter or the improved one")
    est.add_argument("--rho", type=float, help="the filter's rho (default: --lmp if sampling, else the file's probe share)")
    est.add_argument("--sample-size", type=int, default=None, help="n, probes per variable interval (default 5)")
    est.add_argument("--interval", type=_interval, default="variable", help="'variable' or a fixed length in seconds")
    est.add_argument("--rho-source", choices=RHO_SOURCES, default="fixed", help="fixed rho or a loop detector (Eq. 16)")
    est.add_argument("--cycle", type=float, default=None, help="signal cycle length (s), used by --model improved")
    est.add_argument("--green", type=float, default=None,
                     help="seconds of each cycle in which the stop bar discharges (green plus yellow); with --cycle "
                          "it enables the improved model's queue measurement (needs middle_time)")
    est.add_argument("--green-start", type=float, default=0.0, help="time of one green onset (s, default 0)")
    est.add_argument("--lmp", type=float, help="draw probe samples at this LMP, ignoring is_probe")
    est.add_argument("--samples", type=int, default=1, help="number of probe samples with --lmp (default 1)")
    est.add_argument("--seed", type=int, default=0, help="seed of the probe draws (default 0)")
    est.add_argument("--out", help="write one row per estimation instant (single probe set only)")
    est.add_argument("--json", action="store_true", help="print a JSON summary")
    return parser


def run(args: argparse.Namespace) -> dict:
    n = 5 if args.sample_size is None else args.sample_size
    if n < 1:
        raise InputError(f"--sample-size: must be >= 1, got {n}")
    if args.lmp is not None and not 0.0 < args.lmp <= 1.0:
        raise InputError(f"--lmp: must be in (0, 1], got {args.lmp:g}")
    if args.samples < 1:
        raise InputError(f"--samples: must be >= 1, got {args.samples}")
    if args.rho is not None and not 0.0 < args.rho <= 1.0:
        raise InputError(f"--rho: must be in (0, 1], got {args.rho:g}")
    if args.lmp is None and args.samples != 1:
        raise InputError("--samples: needs --lmp (the file's is_probe column is one probe set)")
    if args.out and args.samples != 1:
        raise InputError("--out: writes one probe set's estimates; use --samples 1")
    trips = read_trips_csv(args.trips)
    if args.lmp is not None:
        probes = draw_probes(len(trips), args.lmp, args.samples, np.random.default_rng(args.seed))
        rho = args.lmp if args.rho is None else args.rho
    else:
        if trips.is_probe is None:
            raise InputError(f"{args.trips}:1: missing column 'is_probe' (or draw probes with --lmp)")
        probes = trips.is_probe[None, :]
        share = float(trips.is_probe.mean())
        rho = share if args.rho is None else args.rho
        if share == 0.0:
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
        raise InputError(f"{args.trips}: no probe sample has {n} probe exits: nothing to estimate")
    summary.update({"model": args.model, "rho": rho, "sample_size": n, "interval": args.interval,
                    "rho_source": args.rho_source, "lmp": args.lmp, "vehicles": len(trips)})
    if args.out:
        valid = result.valid[0]
        rows = []
        for k in np.flatnonzero(valid):
            rows.append([f"{result.time[0, k]:.3f}", f"{result.interval[0, k]:.3f}", int(result.probe_arrivals[0, k]),
                         int(result.probe_departures[0, k]), f"{result.travel_time[0, k]:.6g}",
                         f"{result.prior[0, k]:.6g}", f"{result.posterior[0, k]:.6g}", f"{result.gain[0, k]:.6g}",
                         f"{result.variance[0, k]:.6g}", int(result.truth[0, k]), int(result.updated[0, k])])
        write_atomic_csv(args.out, OUT_COLUMNS, rows)
    return summary


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        summary = run(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['vehicles']} vehicles, model {summary['model']}, rho {summary['rho']:g}, n {summary['sample_size']}, "
              f"interval {summary['interval']}, {summary['samples']} probe sample(s)")
        print(f"RRMSE {summary['rrmse']:.1f} %, RMSE {summary['rmse']:.2f} veh, {summary['estimates']:.1f} estimates, "
              f"mean interval {summary['mean_interval_s']:.1f} s, max {summary['max_interval_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
