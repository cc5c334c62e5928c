"""The probes' tracks for the streaming ``estimate`` run: trajectory files read, and replayed as the message stream
a streaming estimator is fed (the data; the model built on it is :mod:`estimation.trajectory`).

A trajectory file is one of two formats (told apart by content: XML starts with ``<``):

- **CSV** with the header ``vehicle_id,time,distance_to_stop_bar,speed[,lane]``: a vehicle's distance to the
  stretch's stop bar (m) and speed (m/s) at a time (s, the clock of TRIPS.csv), ``lane`` the lane index of the
  stretch (0: rightmost; default 0, must be below the stretch's lanes). Every row is on the stretch.
- **SUMO FCD** (``sumo --fcd-output``: ``<fcd-export><timestep time=".."><vehicle id=".." lane=".." pos=".."
  speed=".."/>``), which needs the network (``--net NET.xml``): a row on lane L of the approach edge (the
  edge whose end is the stop bar) has ``distance = length(L) - pos`` and lane index ``index(L)``; rows on any
  other edge or on a junction's internal lane are off the stretch and ignored. The approach edge is
  ``--approach EDGE``, or else found from the probes' own rows: the edge most probes were on at their last row
  before their exit time (with ``--lmp --samples K``, the vehicles that are a probe in any of the K samples; a
  sample's estimator is still given its own probes' rows only).

What is read, and what is refused:

- Every row is checked, whoever's it is (so an error never depends on which vehicles a draw made probes): a
  malformed file (not XML, a missing column or attribute, a value that is not a number, a negative distance or
  speed, a lane that is not an integer lane of the stretch), a row on the stretch of a vehicle that is not in
  TRIPS.csv, or a vehicle whose times do not increase from row to row is an :class:`InputError` naming the file,
  the line and what is wrong.
- Only the probes' rows are kept (:func:`read_trajectories`'s ``keep``); a non-probe's values never reach an
  estimator. A probe's row counts only while the probe is on the stretch by TRIPS.csv, ``entry_time <= time <
  exit_time`` (the stream gives its exit before any report at that time).

:func:`messages` turns trips, one probe set, the kept tracks and the signal plan into the calls a streaming
estimator receives, in time order (ties: entries, exits and loop counts, then positions, then the signal),
with ``advance(t)`` at every grid second. A probe is an anonymous number (probes numbered by entry time), never
its vehicle id. :func:`run_streaming` feeds them to ``make_estimator(config, t_0, stretch)``, one estimator per
probe set, and scores ``estimate()`` after each ``advance`` on the batch run's grid (:func:`grid_times`) with
:class:`estimation.batch.GridScore`: with the paper's model it is the batch run's score.

The clock of the file must be the one of TRIPS.csv (no shift is applied).
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from xml.parsers import expat

import numpy as np

from estimation.batch import GRID_STEP_S, GridScore
from estimation.checks import InputError
from estimation.config import FilterConfig, Stretch
from estimation.files import csv_records
from estimation.streaming import make_estimator
from estimation.trips import Trips

CSV_COLUMNS = ("vehicle_id", "time", "distance_to_stop_bar", "speed")
Message = tuple  # (method name, *arguments) of a streaming estimator


@dataclass(frozen=True)
class Track:
    """One vehicle's reports on the stretch, in time order (arrays of one length)."""

    time: np.ndarray
    distance: np.ndarray
    speed: np.ndarray
    lane: np.ndarray

    def __len__(self) -> int:
        return int(self.time.shape[0])


@dataclass(frozen=True)
class Trajectories:
    """The kept vehicles' tracks of a trajectory file.

    :param source: the file.
    :param tracks: by vehicle index of the trips, only the kept vehicles that have rows on the stretch.
    :param rows: rows of the file (every vehicle's).
    :param approach: the approach edge (FCD), else ``None``.
    :param length_m: the approach edge's length (FCD), else ``None``.
    :param lanes: the approach edge's lanes (FCD), else ``None``.
    :param speed_limit_mps: the approach edge's speed (FCD), else ``None``.
    """

    source: str
    tracks: dict[int, Track]
    rows: int
    approach: str | None = None
    length_m: float | None = None
    lanes: int | None = None
    speed_limit_mps: float | None = None
    kept_rows: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kept_rows", sum(len(t) for t in self.tracks.values()))


def _number(text: str | None, where: str, what: str, low: float | None = None) -> float:
    try:
        value = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"{where}: {what}: not a number: {text!r}") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: {what}: not a finite number: {text!r}")
    if low is not None and value < low:
        raise InputError(f"{where}: {what}: must be >= {low:g}, got {text!r}")
    return value


class _Collector:
    """Checks the rows' vehicles and times; keeps the kept vehicles' rows."""

    def __init__(self, path: str, trips: Trips, keep: np.ndarray) -> None:
        self.path = path
        self.index = {vid: i for i, vid in enumerate(trips.vehicle_id.tolist())}
        self.keep = keep
        self.last: dict[str, tuple[float, int]] = {}
        self.rows = 0
        self.kept: dict[int, list[tuple]] = {}

    def time_order(self, vid: str, t: float, line: int) -> None:
        prev = self.last.get(vid)
        if prev is not None and t <= prev[0]:
            raise InputError(f"{self.path}:{line}: vehicle {vid!r}: time {t:g} does not increase "
                             f"(after {prev[0]:g} on line {prev[1]})")
        self.last[vid] = (t, line)
        self.rows += 1

    def vehicle(self, vid: str, line: int) -> int:
        i = self.index.get(vid)
        if i is None:
            raise InputError(f"{self.path}:{line}: vehicle {vid!r} is not in the trips file")
        return i


def _tracks(kept: dict[int, list[tuple]], trips: Trips) -> dict[int, Track]:
    """Rows (time, distance, speed, lane) of each kept vehicle while it is on the stretch by the trips."""
    out = {}
    for i, rows in kept.items():
        rows = [r for r in rows if trips.entry[i] <= r[0] < trips.exit[i]]
        if rows:
            t, d, v, lane = (np.array(c) for c in zip(*rows))
            out[i] = Track(time=t.astype(float), distance=d.astype(float), speed=v.astype(float),
                           lane=lane.astype(int))
    return out


def read_trajectories(path: str | os.PathLike, trips: Trips, keep: np.ndarray, *, lanes: int | None = None,
                      net: str | os.PathLike | None = None, approach: str | None = None) -> Trajectories:
    """Read a trajectory file (CSV or SUMO FCD, see the module docstring) for the vehicles of ``trips``.

    :param path: the file.
    :param trips: the approach's trips (the vehicles a row may belong to, and when each is on the stretch).
    :param keep: which vehicles' rows to keep (V,) bool: the probes; the others' rows are checked, never kept.
    :param lanes: the stretch's lanes (CSV: a lane index must be below it; default 1).
    :param net: the SUMO network (required for FCD).
    :param approach: the approach edge of FCD (default: found from the kept vehicles' rows).
    :raises InputError: the file or the network is bad (one line naming the file, the line and what is wrong).
    """
    path = str(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file")
    keep = np.asarray(keep, dtype=bool)
    if keep.shape != (len(trips),):
        raise ValueError(f"keep has shape {keep.shape} for {len(trips)} vehicles")
    try:
        with open(path, "rb") as handle:
            head = handle.read(4096).lstrip(b"\xef\xbb\xbf \t\r\n")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if head.startswith(b"<"):
        if net is None:
            raise InputError(f"{path}: a SUMO FCD file needs the network (--net NET.xml) for the lane lengths")
        return _read_fcd(path, trips, keep, str(net), approach)
    if net is not None or approach is not None:
        raise InputError(f"{path}: --net and --approach are for SUMO FCD files; this is not XML (a CSV file "
                         "gives distance_to_stop_bar itself)")
    return _read_csv(path, trips, keep, 1 if lanes is None else int(lanes))


def _read_csv(path: str, trips: Trips, keep: np.ndarray, lanes: int) -> Trajectories:
    rows = _Collector(path, trips, keep)
    for line, row, col in csv_records(path, CSV_COLUMNS, "a CSV or SUMO FCD file", ",".join(CSV_COLUMNS) + "[,lane]"):
        where = f"{path}:{line}"
        vid = row[col["vehicle_id"]].strip()
        i = rows.vehicle(vid, line)
        t = _number(row[col["time"]], where, "column 'time'")
        d = _number(row[col["distance_to_stop_bar"]], where, "column 'distance_to_stop_bar'", 0.0)
        v = _number(row[col["speed"]], where, "column 'speed'", 0.0)
        lane = 0
        if "lane" in col:
            text = row[col["lane"]].strip()
            if not text.isdigit() or int(text) >= lanes:
                raise InputError(f"{where}: column 'lane': expected a lane index 0 to {lanes - 1} of the "
                                 f"{lanes}-lane stretch (--lanes), found {text!r}")
            lane = int(text)
        rows.time_order(vid, t, line)
        if keep[i]:
            rows.kept.setdefault(i, []).append((t, d, v, lane))
    if rows.rows == 0:
        raise InputError(f"{path}:2: no rows in the file")
    return Trajectories(source=path, tracks=_tracks(rows.kept, trips), rows=rows.rows)


@dataclass(frozen=True)
class _Lane:
    edge: str
    index: int
    length: float


def read_net_lanes(net: str) -> tuple[dict[str, _Lane], dict[str, tuple[float, int, float]]]:
    """The network's lanes (internal ones left out) and its edges' (length, lanes, speed), read with sumolib."""
    if not os.path.isfile(net):
        raise InputError(f"{net}: no such file")
    import sumolib

    try:
        network = sumolib.net.readNet(net)
    except Exception as exc:  # sumolib raises the XML parser's errors and its own
        raise InputError(f"{net}: not a SUMO network ({' '.join(str(exc).split()) or type(exc).__name__})") from None
    lanes, edges = {}, {}
    for edge in network.getEdges():
        for lane in edge.getLanes():
            lanes[lane.getID()] = _Lane(edge.getID(), int(lane.getIndex()), float(lane.getLength()))
        edges[edge.getID()] = (max(float(la.getLength()) for la in edge.getLanes()), int(edge.getLaneNumber()),
                               float(edge.getSpeed()))
    if not lanes:
        raise InputError(f"{net}: no edges in the network")
    return lanes, edges


def _read_fcd(path: str, trips: Trips, keep: np.ndarray, net: str, approach: str | None) -> Trajectories:
    lanes, edges = read_net_lanes(net)
    if approach is not None and approach not in edges:
        raise InputError(f"--approach: edge {approach!r} is not in {net}")
    rows = _Collector(path, trips, keep)
    kept: dict[int, list[tuple]] = {}  # (time, lane id, pos, speed)
    unknown: dict[str, tuple[int, str]] = {}  # edge -> first (line, vehicle) of a vehicle not in the trips
    parser = expat.ParserCreate()
    state = {"time": None, "root": False}

    def start(name: str, attrs: dict[str, str]) -> None:
        line = parser.CurrentLineNumber
        where = f"{path}:{line}"
        if not state["root"]:
            if name != "fcd-export":
                raise InputError(f"{where}: expected a SUMO FCD file (<fcd-export>), found <{name}>")
            state["root"] = True
        elif name == "timestep":
            state["time"] = _number(attrs.get("time"), where, "<timestep> attribute 'time'")
        elif name == "vehicle":
            if state["time"] is None:
                raise InputError(f"{where}: <vehicle> outside a <timestep>")
            for key in ("id", "lane", "pos", "speed"):
                if key not in attrs:
                    raise InputError(f"{where}: <vehicle> without attribute {key!r}")
            vid, lane_id = attrs["id"], attrs["lane"]
            pos = _number(attrs["pos"], where, f"vehicle {vid!r}: attribute 'pos'")
            speed = _number(attrs["speed"], where, f"vehicle {vid!r}: attribute 'speed'", 0.0)
            t = float(state["time"])
            rows.time_order(vid, t, line)
            if lane_id.startswith(":"):
                return  # a junction's internal lane: off the stretch
            lane = lanes.get(lane_id)
            if lane is None:
                raise InputError(f"{where}: vehicle {vid!r}: lane {lane_id!r} is not in {net}")
            i = rows.index.get(vid)
            if i is None:
                unknown.setdefault(lane.edge, (line, vid))
            elif keep[i]:
                kept.setdefault(i, []).append((t, lane_id, pos, speed))

    def end(name: str) -> None:
        if name == "timestep":
            state["time"] = None

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        with open(path, "rb") as handle:
            parser.ParseFile(handle)
    except expat.ExpatError as exc:
        raise InputError(f"{path}:{exc.lineno}: not well-formed XML ({expat.errors.messages[exc.code]})") from None
    if rows.rows == 0:
        raise InputError(f"{path}: no <vehicle> rows in the file")
    if approach is None:
        approach = _find_approach(path, kept, lanes, trips)
    if approach in unknown:
        line, vid = unknown[approach]
        raise InputError(f"{path}:{line}: vehicle {vid!r} is on the approach {approach!r} but not in the trips file")
    on_stretch: dict[int, list[tuple]] = {}
    for i, rs in kept.items():
        for t, lane_id, pos, speed in rs:
            lane = lanes[lane_id]
            if lane.edge == approach:
                on_stretch.setdefault(i, []).append((t, max(lane.length - pos, 0.0), speed, lane.index))
    length, n_lanes, speed_limit = edges[approach]
    return Trajectories(source=path, tracks=_tracks(on_stretch, trips), rows=rows.rows, approach=approach,
                        length_m=length, lanes=n_lanes, speed_limit_mps=speed_limit)


def _find_approach(path: str, kept: dict[int, list[tuple]], lanes: dict[str, _Lane], trips: Trips) -> str:
    """The edge most kept vehicles were on at their last row before their exit time (the stop bar's edge)."""
    votes: Counter[str] = Counter()
    for i, rs in kept.items():
        before = [r for r in rs if r[0] < trips.exit[i]]
        if before:
            votes[lanes[before[-1][1]].edge] += 1
    if not votes:
        raise InputError(f"{path}: no probe has a row before its exit time: cannot find the approach edge; "
                         "give --approach EDGE")
    return votes.most_common(1)[0][0]


@dataclass(frozen=True)
class SignalPlan:
    """The stretch's stop bar discharges at offsets ``[0, green_s)`` of each cycle from ``green_start_s``."""

    cycle_s: float
    green_s: float
    green_start_s: float = 0.0

    def is_green(self, t: float) -> bool:
        return (t - self.green_start_s) % self.cycle_s < self.green_s

    def changes(self, t0: float, t1: float) -> list[tuple[float, bool]]:
        """The state at ``t0``, then every change in ``(t0, t1]``."""
        out = [(float(t0), self.is_green(t0))]
        if self.green_s >= self.cycle_s:
            return out  # always green
        k = math.floor((t0 - self.green_start_s) / self.cycle_s)
        while True:
            onset = self.green_start_s + k * self.cycle_s
            if onset > t1:
                return out
            for t, green in ((onset, True), (onset + self.green_s, False)):
                if t0 < t <= t1:
                    out.append((float(t), green))
            k += 1


def messages(trips: Trips, probe: np.ndarray, trajectories: Trajectories | None, grid: np.ndarray,
             signal: SignalPlan | None = None, loop: np.ndarray | None = None) -> Iterator[Message]:
    """The calls a streaming estimator receives for one probe set, in time order.

    Each is ``(method, *arguments)``: ``("probe_entered", t)``, ``("probe_exited", t, entry, middle)``,
    ``("loop_passed", t, 1, is_probe)`` (with ``loop``, every vehicle's loop time, for a ``rho_source``),
    ``("probe_position", t, number, distance_m, speed_mps, lane)``, ``("signal_changed", t, green)`` and
    ``("advance", t)`` at each grid time after every event up to it. Ties: entries, exits and loop counts, then
    positions, then the signal. Events after the grid's last time are not given.

    :param probe: which vehicles are probes (V,) bool.
    :param trajectories: the kept tracks (a vehicle that is not a probe here is never read from it).
    :param grid: the times at which the estimate is read, increasing.
    """
    probe = np.asarray(probe, dtype=bool)
    events: list[tuple] = []
    order = sorted(np.flatnonzero(probe).tolist(), key=lambda i: (float(trips.entry[i]), i))
    for number, i in enumerate(order):
        entry, exit_ = float(trips.entry[i]), float(trips.exit[i])
        middle = None if trips.middle is None else float(trips.middle[i])
        events.append((entry, 0, 0, ("probe_entered", entry)))
        events.append((exit_, 0, 1, ("probe_exited", exit_, entry, middle)))
        track = None if trajectories is None else trajectories.tracks.get(i)
        if track is not None:
            for t, d, v, lane in zip(track.time.tolist(), track.distance.tolist(), track.speed.tolist(),
                                     track.lane.tolist()):
                events.append((t, 1, number, ("probe_position", t, number, d, v, lane)))
    if loop is not None:
        for i, t in enumerate(np.asarray(loop, dtype=float).tolist()):
            events.append((t, 0, 2, ("loop_passed", t, 1, int(probe[i]))))
    if signal is not None and len(grid):
        for t, green in signal.changes(float(grid[0]), float(grid[-1])):
            events.append((t, 2, 0, ("signal_changed", t, green)))
    events.sort(key=lambda e: e[:3])
    k = 0
    for g in np.asarray(grid, dtype=float).tolist():
        while k < len(events) and events[k][0] <= g:
            yield events[k][3]
            k += 1
        yield ("advance", g)


def grid_times(trips: Trips, step: float = GRID_STEP_S) -> np.ndarray:
    """The batch run's scoring grid (:func:`estimation.batch.score_grid` with its defaults): every ``step`` s from
    the first entry to the last exit."""
    return np.arange(float(trips.entry.min()), float(trips.exit.max()) + 1e-9, float(step))


@dataclass
class StreamingRun:
    """Streaming runs on S probe sets, scored on the grid like the batch run (:class:`estimation.batch.GridScore`).

    :param grid: the scores, with the estimates (S, G).
    :param positions: position reports given to each run's estimator (S,).
    """

    grid: GridScore
    positions: np.ndarray

    def summary(self) -> dict:
        """The grid scores as :meth:`estimation.batch.BatchResult.grid_summary` gives them (means over samples)."""
        rel = self.grid.rrmse()
        rel = rel[np.isfinite(rel)]
        empty = not len(self.grid.time)
        return {"samples": int(len(self.positions)),
                "grid_rrmse": float(np.mean(rel)) if rel.size else None,
                "grid_rmse": None if empty else float(np.mean(self.grid.rmse())),
                "grid_bias": None if empty else float(np.mean(self.grid.bias())),
                "grid_step_s": float(self.grid.time[1] - self.grid.time[0]) if len(self.grid.time) > 1 else None,
                "grid_points": int(len(self.grid.time)),
                "position_reports": float(np.mean(self.positions)),
                "grid_variance_mean": None if empty else float(np.mean(self.grid.variance)),
                "grid_calibration_pct": None if empty else float(np.mean(self.grid.calibration()))}


def run_streaming(trips: Trips, probes: np.ndarray, config: FilterConfig, trajectories: Trajectories | None,
                  stretch: Stretch, signal: SignalPlan | None = None) -> StreamingRun:
    """One streaming estimator per probe set (``make_estimator(config, t_0, stretch)``), fed :func:`messages`
    and read (``estimate()``) at every grid second after ``advance``; scored against ``trips.truth``.

    :param probes: (S, V) or (V,) bool, the probe sets.
    """
    probes = np.atleast_2d(np.asarray(probes, dtype=bool))
    grid = grid_times(trips)
    loop = None
    if config.rho_source != "fixed":
        loop = {"entrance": trips.entry, "middle": trips.middle, "exit": trips.exit}[config.rho_source]
        if loop is None:
            raise InputError(f"{trips.source}: rho source 'middle' needs the column 'middle_time'")
    t0 = float(trips.entry.min())
    estimates = np.zeros((probes.shape[0], len(grid)))
    variances = np.zeros((probes.shape[0], len(grid)))
    positions = np.zeros(probes.shape[0], dtype=int)
    for s, probe in enumerate(probes):
        est = make_estimator(config, t0, stretch)
        g = 0
        for name, *args in messages(trips, probe, trajectories, grid, signal, loop):
            getattr(est, name)(*args)
            if name == "advance":
                estimates[s, g] = est.estimate()
                variances[s, g] = est.variance()
                g += 1
            elif name == "probe_position":
                positions[s] += 1
    truth = trips.truth(grid)
    e = estimates - truth[None, :]
    score = GridScore(time=grid, truth=truth, sq_err=(e * e).sum(axis=1), err=e.sum(axis=1), estimate=estimates,
                      variance=variances)
    return StreamingRun(grid=score, positions=positions)
