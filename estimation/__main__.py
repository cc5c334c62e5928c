"""``python -m estimation estimate TRIPS.csv --rho R | --lmp P [options]``: run the estimator on a trips CSV.

The filter's rho is the LMP the user assumes (``--rho``), as for a probe-only user, who cannot
know the realized probe share without counting every vehicle; with ``--lmp`` the probes are
drawn at that LMP and rho defaults to it. Bad input gets one line on stderr naming the file,
line and column (or the option), and exit status 2; no output file is written unless the run succeeds.
``--out`` names a file, never a folder; ``--green`` needs ``--cycle``, and in a batch run the trips'
``middle_time`` (the improved model's queue measurement reads it), so that no option is silently
ignored. The estimates CSV writes every number so that it reads back to the same float.

With ``--trajectories FILE`` the run is streaming: per probe sample, the model's streaming estimator
(``make_estimator(config, t_0, stretch)``, so a model built on positions gets them) is fed, in time order, the
probes' entries and exits from TRIPS.csv, their position reports from FILE (``probe_position``, an anonymous
probe number, never the vehicle id), the signal from ``--cycle``/``--green``/``--green-start`` when both of the
first two are given (``signal_changed``; green at offsets [0, green) of each cycle from the onset), and
``advance(t)`` every second; ``estimate()`` is then scored against the truth on the batch run's grid (every
second from the first entry to the last exit: ``grid_rrmse``, ``grid_rmse``, ``grid_bias``). FILE is a CSV
``vehicle_id,time,distance_to_stop_bar,speed[,lane]`` or SUMO's ``--fcd-output`` with ``--net NET.xml``
(distance = lane length - pos on the approach edge, ``--approach EDGE`` or the edge the probes were on before
their exit; rows elsewhere are off the stretch). Only the probes' rows are kept; every row is checked
(:mod:`estimation.probe_tracks`). The stretch is ``--length`` (default: the approach edge's length from
``--net``; required for a CSV), ``--lanes`` (default: the edge's lanes from ``--net``, else 1) and
``--jam-spacing``. ``--out`` then writes ``time,estimate,truth,variance`` every grid second of the one probe sample
(``variance``: the model's own, of the estimate; ``--json`` adds the share of seconds whose truth lies in its 95 %
band, ``grid_calibration_pct``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from estimation.batch import BatchResult, draw_probes, run_batch, score_grid
from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, positive_int, run_command, subparsers
from estimation.config import RHO_SOURCES, FilterConfig, Stretch
from estimation.files import check_output_file, json_safe, write_csv
from estimation.models import MODELS, check_config, get_model
from estimation.probe_tracks import SignalPlan, StreamingRun, read_trajectories, run_streaming
from estimation.trips import read_trips_csv

STREAM_OUT_COLUMNS = ["time", "estimate", "truth", "variance"]
TRAJECTORY_OPTIONS = ("net", "approach", "length", "lanes", "jam_spacing")
JAM_SPACING_M = 7.5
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
    est.add_argument("--model", choices=tuple(MODELS), default="paper", help="the paper's filter or the improved one")
    est.add_argument("--rho", type=lmp_arg("--rho"),
                     help="the LMP the filter assumes (required with the file's is_probe column; default --lmp)")
    est.add_argument("--sample-size", type=positive_int("--sample-size"), default=5,
                     help="n, probes per variable interval (default 5)")
    est.add_argument("--interval", type=_interval, default="variable", help="'variable' or a fixed length in seconds")
    est.add_argument("--rho-source", choices=RHO_SOURCES, default="fixed", help="fixed rho or a loop detector (Eq. 16)")
    est.add_argument("--cycle", type=number_arg("--cycle", 0.0, low_open=True), default=None,
                     help="signal cycle length (s), used by --model improved")
    est.add_argument("--green", type=number_arg("--green", 0.0, low_open=True), default=None,
                     help="seconds of each cycle in which the stop bar discharges (green plus yellow); needs --cycle; "
                          "enables the improved model's queue measurement, which needs the trips' middle_time (with "
                          "--trajectories, also the signal the estimator is told)")
    est.add_argument("--green-start", type=number_arg("--green-start"), default=0.0,
                     help="time of one green onset (s, default 0)")
    est.add_argument("--lmp", type=lmp_arg(), help="draw probe samples at this LMP, ignoring is_probe")
    est.add_argument("--samples", type=positive_int("--samples"), default=1,
                     help="number of probe samples with --lmp (default 1)")
    est.add_argument("--seed", type=number_arg("--seed", 0, integer=True), default=0,
                     help="seed of the probe draws (default 0)")
    est.add_argument("--out", help="write one row per estimation instant (single probe set only); with "
                                    "--trajectories, time,estimate,truth,variance every second")
    est.add_argument("--json", action="store_true", help="print a JSON summary")
    traj = est.add_argument_group(
        "probe trajectories (streaming run)",
        "With --trajectories each probe sample runs through the model's streaming estimator: the probes' entries "
        "and exits (TRIPS.csv), their positions (FILE; only probes' rows are kept, every row is checked), the "
        "signal (--cycle and --green) and advance(t) every second, scored every second like the batch run.")
    traj.add_argument("--trajectories", metavar="FILE",
                      help="CSV vehicle_id,time,distance_to_stop_bar,speed[,lane] (lane: index on the stretch, 0 the "
                           "rightmost, default 0), or SUMO --fcd-output XML (needs --net); in the clock of TRIPS.csv, "
                           "a probe's row counts while entry_time <= time < exit_time")
    traj.add_argument("--net", metavar="NET.xml",
                      help="SUMO network of an FCD file: a row on lane L of the approach edge is at distance "
                           "length(L) - pos from the stop bar, with lane index(L); rows on other edges are off the "
                           "stretch and ignored")
    traj.add_argument("--approach", metavar="EDGE",
                      help="the FCD approach edge, the one ending at the stop bar (default: the edge most probes "
                           "were on at their last row before their exit time; with --samples, probes of any sample)")
    traj.add_argument("--length", type=number_arg("--length", 0.0, low_open=True), default=None,
                      help="stretch length (m), upstream observer to stop bar (default: the approach edge's "
                           "length from --net; required for a CSV)")
    traj.add_argument("--lanes", type=positive_int("--lanes"), default=None,
                      help="lanes of the stretch (default: the approach edge's from --net, else 1)")
    traj.add_argument("--jam-spacing", type=number_arg("--jam-spacing", 0.0, low_open=True), default=None,
                      help="space per vehicle in a standing queue (m, default 7.5)")
    return parser


def run(args: argparse.Namespace) -> tuple[dict, BatchResult | StreamingRun]:
    """The estimate command's work; returns its summary and the batch result (the streaming run's with
    ``--trajectories``)."""
    n = args.sample_size
    if args.out:
        check_output_file(args.out, "--out")
    if args.green is not None and args.cycle is None:
        raise InputError("--green: needs --cycle (the green is the part of each cycle in which the stop bar discharges)")
    if args.trajectories is None:
        for name in TRAJECTORY_OPTIONS:
            if getattr(args, name) is not None:
                raise InputError(f"--{name.replace('_', '-')}: needs --trajectories (the stretch of a streaming run)")
        if getattr(get_model(args.model), "streaming", None) is not None:
            raise InputError(f"--model {args.model}: is built on probe positions; give them with --trajectories FILE")
    if args.lmp is None and args.samples != 1:
        raise InputError("--samples: needs --lmp (the file's is_probe column is one probe set)")
    if args.out and args.samples != 1:
        raise InputError("--out: writes one probe set's estimates; use --samples 1")
    if args.lmp is None and args.rho is None:
        raise InputError("--rho: give the LMP the filter assumes (the file's realized probe share needs every "
                         "vehicle, which a probe-only user does not have), or draw probes with --lmp")
    rho = args.lmp if args.rho is None else args.rho
    config = FilterConfig(rho=rho, model=args.model, sample_size=n, interval=args.interval,
                          rho_source=args.rho_source, cycle_s=args.cycle, green_s=args.green,
                          green_start_s=args.green_start)
    check_config(config)
    trips = read_trips_csv(args.trips)
    if args.lmp is not None:
        probes = draw_probes(len(trips), args.lmp, args.samples, np.random.default_rng(args.seed))
    else:
        if trips.is_probe is None:
            raise InputError(f"{args.trips}:1: missing column 'is_probe' (or draw probes with --lmp)")
        probes = trips.is_probe[None, :]
        if not trips.is_probe.any():
            raise InputError(f"{args.trips}: column 'is_probe': no probe vehicles in the file")
        if args.interval == "variable" and trips.is_probe.sum() < n:
            raise InputError(f"{args.trips}: column 'is_probe': {int(trips.is_probe.sum())} probes, fewer than the sample size {n}")
    if args.rho_source == "middle" and trips.middle is None:
        raise InputError(f"{args.trips}:1: missing column 'middle_time' (needed by --rho-source middle)")
    if args.green is not None and trips.middle is None and args.trajectories is None:
        raise InputError(f"{args.trips}:1: missing column 'middle_time' (needed by --green: the improved model's "
                         "queue measurement tells the queued probes by it)")
    if args.trajectories is not None:
        return _run_streaming(args, trips, probes, config)
    result = run_batch(trips, probes, config)
    result.grid = score_grid(result)
    summary = result.summary()
    if summary["samples_with_estimates"] == 0:
        if config.variable:
            raise InputError(f"{args.trips}: no probe sample has {n} probe exits: nothing to estimate")
        raise InputError(f"{args.trips}: --interval {args.interval:g} s is longer than the trips: nothing to estimate")
    summary.update({"model": args.model, "rho": rho, "sample_size": n, "interval": args.interval,
                    "rho_source": args.rho_source, "lmp": args.lmp, "vehicles": len(trips)})
    return summary, result


def _run_streaming(args: argparse.Namespace, trips, probes: np.ndarray, config: FilterConfig) -> tuple[dict, StreamingRun]:
    """The streaming run on the probe trajectories (see the module docstring)."""
    traj = read_trajectories(args.trajectories, trips, probes.any(axis=0), lanes=args.lanes, net=args.net,
                             approach=args.approach)
    length = args.length if args.length is not None else traj.length_m
    if length is None:
        raise InputError("--length: give the stretch length (m), upstream observer to stop bar (a trajectory CSV "
                         "does not carry it; a SUMO FCD file with --net does)")
    lanes = args.lanes if args.lanes is not None else (traj.lanes or 1)
    for track in traj.tracks.values():
        if len(track) and int(track.lane.max()) >= lanes:
            raise InputError(f"{traj.source}: a probe reports lane {int(track.lane.max())} of the approach "
                             f"{traj.approach!r}, but the stretch has {lanes} lane(s) (--lanes)")
    spacing = JAM_SPACING_M if args.jam_spacing is None else args.jam_spacing
    stretch = Stretch(length_m=length, lanes=lanes, jam_spacing_m=spacing,
                      **({} if traj.speed_limit_mps is None else {"speed_limit_mps": traj.speed_limit_mps}))
    signal = None
    if args.cycle is not None and args.green is not None:
        signal = SignalPlan(cycle_s=args.cycle, green_s=args.green, green_start_s=args.green_start)
    result = run_streaming(trips, probes, config, traj, stretch, signal)
    summary = result.summary()
    summary.update({"model": config.model, "rho": config.rho, "sample_size": config.sample_size,
                    "interval": args.interval, "rho_source": config.rho_source, "lmp": args.lmp,
                    "vehicles": len(trips), "mode": "streaming", "trajectories": traj.source,
                    "trajectory_rows": traj.rows, "approach": traj.approach, "signal": signal is not None,
                    "stretch": {"length_m": stretch.length_m, "lanes": stretch.lanes,
                                "jam_spacing_m": stretch.jam_spacing_m, "speed_limit_mps": stretch.speed_limit_mps}})
    return summary, result


def stream_rows(result: StreamingRun) -> list[list]:
    """One row per grid second of the first probe set: time, estimate, truth, variance (floats as ``repr``)."""
    grid = result.grid
    return [[repr(float(t)), repr(float(e)), repr(float(y)), repr(float(v))]
            for t, e, y, v in zip(grid.time, grid.estimate[0], grid.truth, grid.variance[0])]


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


def _num(summary: dict, key: str, fmt: str) -> str:
    return "n/a" if summary.get(key) is None else format(summary[key], fmt)


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    summary, result = run(args)
    if args.out:
        columns, rows = ((STREAM_OUT_COLUMNS, stream_rows(result)) if isinstance(result, StreamingRun)
                         else (OUT_COLUMNS, estimate_rows(result)))
        try:
            write_csv(args.out, columns, rows)
        except OSError as exc:  # what check_output_file cannot see before the run (permissions, a full disk)
            raise InputError(f"--out: cannot write {args.out} ({exc.strerror or exc})") from None
    if args.json:
        print(json.dumps(json_safe(summary)))
    elif isinstance(result, StreamingRun):
        print(f"{summary['vehicles']} vehicles, model {summary['model']}, rho {summary['rho']:g}, n {summary['sample_size']}, "
              f"interval {summary['interval']}, {summary['samples']} probe sample(s), streaming")
        where = "" if summary["approach"] is None else f" on approach {summary['approach']}"
        print(f"trajectories {summary['trajectories']}: {summary['position_reports']:.1f} probe position reports"
              f"{where} (stretch {summary['stretch']['length_m']:g} m, {summary['stretch']['lanes']} lane(s))")
        print(f"every second (what a controller reads): RRMSE {_num(summary, 'grid_rrmse', '.1f')} %, "
              f"RMSE {_num(summary, 'grid_rmse', '.2f')} veh, bias {_num(summary, 'grid_bias', '+.2f')} veh, "
              f"truth in the estimate's 95 % band {_num(summary, 'grid_calibration_pct', '.1f')} % of the seconds")
    else:
        print(f"{summary['vehicles']} vehicles, model {summary['model']}, rho {summary['rho']:g}, n {summary['sample_size']}, "
              f"interval {summary['interval']}, {summary['samples']} probe sample(s)")
        print(f"RRMSE {_num(summary, 'rrmse', '.1f')} %, RMSE {_num(summary, 'rmse', '.2f')} veh, "
              f"{summary['estimates']:.1f} estimates, mean interval {_num(summary, 'mean_interval_s', '.1f')} s, "
              f"max {_num(summary, 'max_interval_s', '.1f')} s")
        print(f"every second (what a controller reads): RRMSE {_num(summary, 'grid_rrmse', '.1f')} %, "
              f"RMSE {_num(summary, 'grid_rmse', '.2f')} veh, bias {_num(summary, 'grid_bias', '+.2f')} veh")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m estimation``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
