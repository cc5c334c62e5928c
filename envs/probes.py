"""The probes: which vehicles are probes, where they are, and what their reports tell the estimators.

:class:`ProbeDraws` decides which vehicles are probes: each departing vehicle drawn once, from the
environment's ``np_random`` (one draw per vehicle across the simulation, whatever the number of junctions).

:class:`ProbeTracker` follows the probes on one junction's stretches. A probe *enters* when it first shows on
an upstream loop, or when it departs on the stretch itself, and *exits* when it first shows on a stop-bar loop
(:class:`envs.counts.Counts` turns the loops' readings into those passes). A probe belongs to the lane group
of the lane it is on (what it reports); while it is on the stretch, its lane is read every simulated second
(``getLaneID``) where it could change group or leave the stretch on its way (an edge whose lanes belong to
more than one group, or one upstream of the stop-bar edge), and a probe that changes group, or leaves the
stretch without crossing the stop bar, moves from one estimate to the other (``probe_left`` in the old unit,
``probe_entered`` in the new). When an estimator uses positions, every probe on the stretch also reports,
every simulated second, its distance to the stop bar and its speed (``getLanePosition`` and ``getSpeed``).
Those are the probe feed's costs: proportional to the probes on the approaches, never a call per vehicle
over all vehicles.

What reaches the estimators is :class:`envs.feed.ProbeFeed`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.feed import ProbeFeed
from envs.layout import IntersectionLayout
from envs.sumo import fast_getter

DRAW_BLOCK = 256


class ProbeDraws:
    """Which vehicles are probes: each departing vehicle drawn once, with probability ``lmp``, from the
    environment's ``np_random`` in blocks of :data:`DRAW_BLOCK` (the same draws whatever the block size is:
    they are consumed in departure order). The simulation has one, shared by its junctions.

    :param lmp: probability that a vehicle is a probe.
    """

    def __init__(self, lmp: float) -> None:
        self.lmp = float(lmp)
        self.reset(None)

    def reset(self, rng: np.random.Generator | None) -> None:
        """Start an episode.

        :param rng: the environment's ``np_random``.
        """
        self.rng = rng
        self.probes: set[str] = set()
        self.drawn = 0
        self.drawn_probes = 0
        self.new_probes: list | tuple = ()
        self._draws = np.empty(0)
        self._k = 0

    def draw(self, n: int) -> list[bool]:
        """The next ``n`` draws.

        :param n: how many.
        """
        out = []
        while n > 0:
            if self._k >= len(self._draws):
                self._draws = self.rng.random(DRAW_BLOCK) < self.lmp
                self._k = 0
            take = min(n, len(self._draws) - self._k)
            out.extend(self._draws[self._k : self._k + take].tolist())
            self._k += take
            n -= take
        return out

    def step(self, departed: list | tuple) -> list | tuple:
        """Draw the step's departures; the new probes among them (also :attr:`new_probes`).

        :param departed: the vehicles that departed in the step, in SUMO's order.
        """
        new_probes: list | tuple = ()
        if departed:
            self.drawn += len(departed)
            new_probes = [vid for vid, p in zip(departed, self.draw(len(departed))) if p]
            if new_probes:
                self.probes.update(new_probes)
                self.drawn_probes += len(new_probes)
        self.new_probes = new_probes
        return new_probes

    def is_probe(self, vehicle: str) -> bool:
        """Whether ``vehicle`` was drawn as a probe this episode.

        :param vehicle: a vehicle id.
        """
        return vehicle in self.probes

    def share(self) -> float:
        """Share of probes among the vehicles that departed this episode."""
        return self.drawn_probes / self.drawn if self.drawn else 0.0


class ProbeTracker:
    """The probes on one junction's stretches: their entries, exits, group changes and reports.

    :param layout: the intersection.
    :param lane_units: the estimators are one per lane group (else one per approach).
    :param draws: the simulation's probe draws.
    """

    def __init__(self, layout: IntersectionLayout, lane_units: bool, draws: ProbeDraws) -> None:
        self.draws = draws
        self.n = len(layout.approaches)
        self.n_groups = len(layout.lane_groups)
        self.unit_of_group = [g if lane_units else grp.approach for g, grp in enumerate(layout.lane_groups)]
        # every stretch lane: (approach, group, lane of the unit, distance to the stop bar at the lane's start, unit)
        self.stretch_lane: dict[str, tuple[int, int, int, float, int]] = {}
        for i, ap in enumerate(layout.approaches):
            for sl in ap.stretch:
                grp = layout.lane_groups[sl.group]
                stop_lane = grp.lanes[sl.group_lane]
                unit_lane = sl.group_lane if lane_units else ap.lanes.index(stop_lane)
                self.stretch_lane[sl.lane] = (i, sl.group, unit_lane, sl.offset + sl.length, self.unit_of_group[sl.group])
        # a probe's lane is read every second when it can change unit or leave the stretch on its way ...
        self.track_lanes = bool(lane_units) or any(len(ap.edges) > 1 for ap in layout.approaches)
        # ... but not once it is on a stop-bar edge whose every lane is of one group: from there it leaves only
        # across the stop bar (a loop), at its trip's end or by a teleport
        self._settling = {lane for ap in layout.approaches if ap.edge_lanes == len(ap.lanes)
                          and len({layout.group_of_lane[lane] for lane in ap.lanes}) == 1 for lane in ap.lanes}
        self._cut_at = {sl.lane: sl.start for ap in layout.approaches for sl in ap.stretch if sl.start > 0}
        self.feed: ProbeFeed | None = None
        self.reset()

    def reset(self) -> None:
        """Start an episode: no probe on the stretches."""
        self.on_stretch: dict[str, list] = {}  # probe id -> [approach, group, entry time, probe number]
        self.probe_count = np.zeros(self.n, dtype=np.int64)
        self.probe_group_count = np.zeros(self.n_groups, dtype=np.int64)
        self.probe_crossed = [0] * self.n_groups  # probes that crossed each group's stop bar since take_crossings()
        self.probe_arrived = [0] * self.n_groups  # probes that entered each group's stretch (loop or departure)
        self._numbers = 0
        self._settled: set[str] = set()  # probes on a lane of _settling: their lane is no longer read
        self._track_ids: list[str] | None = None  # the probes whose lane is read, in the order of _track_lanes
        self._track_lanes: list[str | None] = []  # their lanes at the last second (None: not read yet)
        self._track_last_ids: list[str] = []  # the probes those lanes are of
        self._reports: dict[int, list] = {}  # the last second's position reports, by unit (with positions)
        self._reports_time = -1.0

    def start(self, api: Any, feed: ProbeFeed) -> None:
        """Prepare the readers (after every start or reload of SUMO) and start an episode.

        :param api: the libsumo module or a TraCI connection.
        :param feed: where probe events go.
        """
        self.feed = feed
        self.reset()
        self._lane = fast_getter(api, "vehicle", "getLaneID")
        self._lane_pos = fast_getter(api, "vehicle", "getLanePosition")
        self._speed = fast_getter(api, "vehicle", "getSpeed")

    @property
    def probes(self) -> set[str]:
        """The vehicles drawn as probes this episode (across the simulation)."""
        return self.draws.probes

    def is_probe(self, vehicle: str) -> bool:
        """Whether ``vehicle`` was drawn as a probe this episode.

        :param vehicle: a vehicle id.
        """
        return vehicle in self.draws.probes

    def passes(self, passes: list[tuple[int, int, int, str]], t: float) -> None:
        """The loops' new passes of a second (:meth:`envs.counts.Counts.passes`): probes entering at an upstream
        loop, probes exiting at a stop-bar loop, in the order of the loops.

        :param passes: ``(kind, approach, group, vehicle)`` each, kind 0 upstream, 1 stop bar, 2 fusion only.
        :param t: the time (s).
        """
        probes, on_stretch, feed = self.draws.probes, self.on_stretch, self.feed
        for kind, i, g, vid in passes:
            if vid not in probes:
                continue
            if kind == 1:
                self.probe_crossed[g] += 1
                rec = on_stretch.get(vid)
                if rec is not None and rec[0] == i:
                    if rec[1] != g:  # it changed group since its lane was last read
                        self._move(vid, rec, g, t)
                    self._remove(vid, rec)
                    feed.exited(g, t, rec[2], vid)
            elif kind == 0 and vid not in on_stretch:
                self._enter(i, g, t, vid)

    def departed(self, new_probes: list | tuple, lanes: list[str], t: float) -> None:
        """Probes that departed on a stretch enter it at their departure (past the cut, on a lane cut by the
        approach length).

        :param new_probes: the step's new probes.
        :param lanes: their lanes.
        :param t: the time (s).
        """
        on_stretch = self.on_stretch
        for vid, lane in zip(new_probes, lanes):
            info = self.stretch_lane.get(lane)
            if info is not None and vid not in on_stretch:
                cut = self._cut_at.get(lane)
                if cut is None or self._lane_pos(vid) >= cut:
                    self._enter(info[0], info[1], t, vid)

    def forget(self, vehicles, t: float) -> None:
        """Probes that left the network from a stretch without crossing its stop bar (their trip ended there, or
        they were teleported): they leave their unit (``probe_left``).

        :param vehicles: vehicles gone from the network.
        :param t: the time (s).
        """
        on_stretch = self.on_stretch
        if not on_stretch:
            return
        for vid in vehicles:
            rec = on_stretch.get(vid)
            if rec is not None:
                self._remove(vid, rec)
                self.feed.moved(rec[1], None, t, vid)

    def track(self, t: float) -> None:
        """Every probe on a stretch: its lane (a change of group, or off the stretch), and its report.

        The lanes are read in one pass over the probes and compared with the last second's as a whole: a
        second in which no probe changed lane costs no more Python than that comparison (unless positions
        are reported).

        :param t: the time (s).
        """
        feed = self.feed
        positions = feed.wants_positions
        if not self.on_stretch or not (self.track_lanes or positions):
            return
        settled = self._settled
        if self._track_ids is None:  # a probe entered, left or settled since: the lanes of the others are kept
            last = dict(zip(self._track_last_ids, self._track_lanes))
            self._track_ids = list(self.on_stretch) if positions else [v for v in self.on_stretch if v not in settled]
            self._track_lanes = list(map(last.get, self._track_ids))
        ids = self._track_ids
        lanes = list(map(self._lane, ids))
        if lanes == self._track_lanes and not positions:
            return
        if not positions and self._settling:
            settling = self._settling
            now = [vid for vid, lane in zip(ids, lanes) if lane in settling]
            if now:
                settled.update(now)
                self._track_ids = None
        before = self._track_lanes
        self._track_lanes, self._track_last_ids = lanes, ids
        stretch_lane, on_stretch = self.stretch_lane, self.on_stretch
        reports: dict[int, list] = {}
        lane_pos, speed = self._lane_pos, self._speed
        gone = []
        for vid, lane, old in zip(ids, lanes, before):
            if lane == old and not positions:
                continue
            rec = on_stretch[vid]
            info = stretch_lane.get(lane)
            if info is None or info[0] != rec[0]:
                if not lane.startswith(":"):  # not crossing a junction inside the stretch: off it
                    gone.append((vid, rec))
                continue
            if info[1] != rec[1]:
                self._move(vid, rec, info[1], t)
            if positions:
                entry = (rec[3], info[3] - lane_pos(vid), speed(vid), info[2])
                unit_reports = reports.get(info[4])
                if unit_reports is None:
                    reports[info[4]] = [entry]
                else:
                    unit_reports.append(entry)
        for vid, rec in gone:
            self._remove(vid, rec)
            feed.moved(rec[1], None, t, vid)
        if positions:
            self._reports, self._reports_time = reports, t
        if reports:
            feed.positions(t, reports)

    def snapshot(self, t: float, n_units: int) -> list[list[tuple[float, float]]]:
        """Per unit, its probes' ``(distance to the stop bar (m), speed (m/s))`` at ``t``: the second's position
        reports where they were read (an estimator reads positions), else read now (three getters a probe).

        :param t: now (s).
        :param n_units: how many units.
        """
        out: list[list[tuple[float, float]]] = [[] for _ in range(n_units)]
        if self._reports_time == t:
            for u, unit_reports in self._reports.items():
                out[u] = [(distance, speed) for _n, distance, speed, _lane in unit_reports]
            return out
        stretch_lane, lane_of, lane_pos, speed = self.stretch_lane, self._lane, self._lane_pos, self._speed
        for vid, rec in self.on_stretch.items():
            info = stretch_lane.get(lane_of(vid))
            if info is not None and info[0] == rec[0]:  # on its stretch (not inside a junction of it)
                out[info[4]].append((info[3] - lane_pos(vid), speed(vid)))
        return out

    def take_crossings(self) -> tuple[list[int], list[int]]:
        """Per lane group, since the last call: probes that crossed its stop bar, probes that entered its stretch."""
        out = self.probe_crossed, self.probe_arrived
        self.probe_crossed = [0] * self.n_groups
        self.probe_arrived = [0] * self.n_groups
        return out

    def _enter(self, i: int, g: int, t: float, vid: str) -> None:
        self._numbers += 1
        self.probe_arrived[g] += 1
        self.on_stretch[vid] = [i, g, t, self._numbers]
        self._track_ids = None
        self.probe_count[i] += 1
        self.probe_group_count[g] += 1
        self.feed.entered(g, t, vid)

    def _move(self, vid: str, rec: list, g: int, t: float) -> None:
        self.probe_group_count[rec[1]] -= 1
        self.probe_group_count[g] += 1
        self.feed.moved(rec[1], g, t, vid)
        rec[1] = g

    def _remove(self, vid: str, rec: list) -> None:
        del self.on_stretch[vid]
        self._settled.discard(vid)
        self._track_ids = None
        self.probe_count[rec[0]] -= 1
        self.probe_group_count[rec[1]] -= 1
