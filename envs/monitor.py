"""Per-step observation of the approaches: probe events for the estimators, truth and measures.

Observers are SUMO E1 induction loops the environment places on every approach lane: one
at the upstream end (position 0, the upstream observer) and one at the stop bar (the lane
end, the stop-bar observer); in fusion mode the loops of ``rho_source`` (a middle loop is
added for ``middle``) also give the estimator the counts of all vehicles. A vehicle
*enters* when it first shows on an upstream loop, or when it departs on the approach
itself, and *crosses the stop bar* when it first shows on a stop-bar loop.

Each simulation step costs, whatever the traffic: ``getDepartedIDList`` and
``getArrivedIDList``, the loops' vehicle ids (zero, one or two per loop) and the approach
edges' vehicle number, halting number and mean speed, plus one ``vehicle.getRoadID`` per
departing *probe*. With libsumo these are getters (one per loop; one per approach edge, three
for an edge with vehicles on it), which cost less than subscriptions there; with TraCI, one
subscription read of the loops and one of the edges (they come with the step's reply). For
the waiting and queue rewards, also: one halting number per edge upstream of the approaches,
``getLoadedIDList`` (with one ``getRoute`` per newly loaded vehicle) and SUMO's count of the
vehicles waiting to be inserted (``stats.vehicles.waiting``); the ids of those waiting
(``getPendingVehicles``) are read only while a loaded vehicle whose route starts away from the
intersection has not departed. The loop readings are compared with the last step's as a
whole first: a step in which no loop changed costs no more Python than that comparison.

Probe draws come from the environment's ``np_random``, in blocks (the same draws whatever
the block size is: they are consumed in departure order).

Only probe events reach the estimators (:class:`ProbeFeed`); the set of probes and the
entry times kept here are the probes' own reports. Non-probe vehicles only feed the truth
and the measures that go to ``info``, and, in fusion mode, the loop counts (a real
detector counts every vehicle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.network import IntersectionLayout

# TraCI variable ids (stable across SUMO versions; see traci/constants.py)
LAST_STEP_VEHICLE_NUMBER = 0x10
LAST_STEP_MEAN_SPEED = 0x11
LAST_STEP_VEHICLE_ID_LIST = 0x12
LAST_STEP_VEHICLE_HALTING_NUMBER = 0x14
FUSION_KIND = {"entrance": "ent", "middle": "mid", "exit": "out"}
DRAW_BLOCK = 256


@dataclass
class StepMeasures:
    """Measures accumulated over one decision interval (all approaches together).

    :param delay_s: vehicle-seconds of delay on the approaches, sum of (1 - v / v_limit) * dt.
    :param waiting_s: vehicle-seconds spent halting (speed < 0.1 m/s) on the approaches.
    :param served: vehicles that crossed a stop bar.
    :param due_waiting_s: vehicle-seconds spent waiting by every vehicle due at the intersection: halting
        on the approaches or on the edges upstream of them, or not yet inserted into the network.
    :param due_queue: those waiting vehicles after the last step.
    """

    delay_s: float = 0.0
    waiting_s: float = 0.0
    served: int = 0
    due_waiting_s: float = 0.0
    due_queue: int = 0


class ProbeFeed:
    """What the estimators receive: probe events only, optionally recorded.

    :param estimators: one :class:`estimation.streaming.StreamingEstimator` per approach.
    :param record: keep the event stream in :attr:`events` (for tests and audits).
    """

    def __init__(self, estimators: list, record: bool = False) -> None:
        self.estimators = estimators
        self.record = record
        self.events: list[tuple] = []

    def entered(self, approach: int, t: float, vehicle: str) -> None:
        """A probe passed the upstream observer.

        :param approach: approach index.
        :param t: time of the event (s).
        :param vehicle: the probe's id (recorded only, never given to the estimator).
        """
        self.estimators[approach].probe_entered(t)
        if self.record:
            self.events.append(("entered", approach, t, vehicle))

    def exited(self, approach: int, t: float, entry_time: float, vehicle: str) -> None:
        """A probe crossed the stop bar.

        :param approach: approach index.
        :param t: time of the event (s).
        :param entry_time: when the probe entered the approach (s).
        :param vehicle: the probe's id (recorded only).
        """
        self.estimators[approach].probe_exited(t, entry_time)
        if self.record:
            self.events.append(("exited", approach, t, vehicle, entry_time))

    def loop(self, approach: int, t: float, vehicles: int, probes: int) -> None:
        """Fusion: the loop detector's counts (a detector sees every vehicle).

        :param approach: approach index.
        :param t: time of the passages (s).
        :param vehicles: vehicles that passed the loop at ``t``.
        :param probes: how many of them are probes.
        """
        self.estimators[approach].loop_passed(t, vehicles, probes)
        if self.record:
            self.events.append(("loop", approach, t, vehicles, probes))

    def advance(self, t: float) -> None:
        """Every event up to ``t`` has been fed: run the updates due.

        :param t: the current time (s).
        """
        for est in self.estimators:
            est.advance(t)


def loop_detector_ids(layout: IntersectionLayout, kind: str) -> list[list[str]]:
    """Ids of the loops of one kind (``in``, ``out`` or ``mid``), per approach and lane."""
    return [[f"pc_{kind}_{lane}" for lane in ap.lanes] for ap in layout.approaches]


def loop_detectors_xml(layout: IntersectionLayout, fusion: str | None) -> str:
    """An additional file with E1 loops at the start and end of every approach lane.

    In fusion mode a loop is added at the middle of each lane (``middle``) or 10 m past
    its start (``entrance``: past where vehicles departing on the approach appear, so
    that it counts them as a real loop near the entrance would); ``exit`` reuses the
    stop-bar loops.

    :param layout: the intersection.
    :param fusion: ``None``, ``entrance``, ``middle`` or ``exit``.
    """
    lines = ["<additional>"]
    kinds = ["in", "out"] + ([FUSION_KIND[fusion]] if fusion in ("entrance", "middle") else [])
    for kind in kinds:
        for ids, ap in zip(loop_detector_ids(layout, kind), layout.approaches):
            for det, lane, length in zip(ids, ap.lanes, ap.lane_lengths):
                pos = {"in": 0.0, "out": length, "mid": length / 2, "ent": min(10.0, length / 4)}[kind]
                lines.append(f'  <inductionLoop id="{det}" lane="{lane}" pos="{pos:.2f}" period="100000" file="NUL"/>')
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def _getter(api: Any, domain: str, name: str) -> Any:
    """``api.<domain>.<name>``; with libsumo, the SWIG function it wraps if there is one.

    libsumo's domain classes wrap each C++ getter in a Python function that only passes its
    argument on; calling the SWIG function saves that Python frame on every call.
    """
    raw = getattr(getattr(api, "_libsumo", None), f"{domain}_{name}", None)
    return raw if callable(raw) else getattr(getattr(api, domain), name)


class ApproachMonitor:
    """Reads the approaches every step and keeps truth, probe state and measures.

    :param layout: the intersection.
    :param lmp: probability that a vehicle is a probe.
    :param fusion: ``None``, or where the estimator's loop counts come from
        (``entrance``, ``middle`` or ``exit``).
    :param track_teleports: also watch for probes teleported off an approach.
    :param due_edges: the edges upstream of the approaches, whose halting vehicles and the vehicles not yet
        inserted onto them also count in :attr:`StepMeasures.due_waiting_s`; ``None``: not measured.
    """

    def __init__(self, layout: IntersectionLayout, lmp: float, fusion: str | None,
                 track_teleports: bool = False, due_edges: tuple[str, ...] | None = None) -> None:
        self.layout = layout
        self.lmp = float(lmp)
        self.n = len(layout.approaches)
        self.edges = [ap.edge for ap in layout.approaches]
        self.approach_of_edge = {e: i for i, e in enumerate(self.edges)}
        self.speed_limit = [ap.speed_limit for ap in layout.approaches]
        self.fusion = fusion
        self.track_teleports = track_teleports
        self.in_ids = loop_detector_ids(layout, "in")
        self.out_ids = loop_detector_ids(layout, "out")
        self.fusion_ids = loop_detector_ids(layout, FUSION_KIND[fusion]) if fusion in ("entrance", "middle") else []
        # loop id -> (kind, approach): 0 upstream end, 1 stop bar, 2 fusion-only loop
        self._loop_of: dict[str, tuple[int, int]] = {}
        for kind, groups in ((0, self.in_ids), (1, self.out_ids), (2, self.fusion_ids)):
            for i, ids in enumerate(groups):
                for det in ids:
                    self._loop_of[det] = (kind, i)
        self._fusion_kind = {None: -1, "exit": 1}.get(fusion, 2)
        self.due = due_edges is not None
        self.upstream = tuple(due_edges or ())
        self._due_first_edges = set(self.edges) | set(self.upstream)
        self.api: Any = None
        self.feed: ProbeFeed | None = None
        self.reset_state()

    def reset_state(self) -> None:
        self._edge_rows: list = [(0, 0, 0.0)] * self.n  # the last step's (vehicles, halting, mean speed)
        self.probe_entry: list[dict[str, float]] = [{} for _ in range(self.n)]
        self.probe_count = np.zeros(self.n, dtype=np.int64)
        self.probes: set[str] = set()
        self.drawn = 0
        self.drawn_probes = 0
        self.measures = StepMeasures()
        self.total = StepMeasures()
        self.seconds = 0.0
        self._loop_prev: list = [()] * len(self._loop_of)  # the last step's vehicle ids, per loop
        self._draws = np.empty(0)
        self._k = 0
        self._not_due_loaded: set[str] = set()  # loaded, not departed, and their route starts away from here

    def start(self, api: Any, feed: ProbeFeed, rng: np.random.Generator, subscribe: bool) -> None:
        """Prepare the readers (after every start or reload of SUMO).

        :param api: the libsumo module or a TraCI connection.
        :param feed: where probe events go.
        :param rng: the environment's ``np_random`` (probe draws).
        :param subscribe: read through subscriptions (TraCI: they come with the step's
            reply) instead of direct getters (libsumo: cheaper than subscriptions there).
        """
        self.api = api
        self.feed = feed
        self.rng = rng
        self.reset_state()
        self._departed = _getter(api, "simulation", "getDepartedIDList")
        self._arrived = _getter(api, "simulation", "getArrivedIDList")
        self._teleporting = api.simulation.getStartingTeleportIDList
        self._road = api.vehicle.getRoadID
        dets = list(self._loop_of)
        self._loop_meta = [self._loop_of[det] for det in dets]
        edges = self.edges
        if subscribe:
            for edge in edges:
                api.edge.subscribe(edge, [LAST_STEP_VEHICLE_NUMBER, LAST_STEP_VEHICLE_HALTING_NUMBER,
                                          LAST_STEP_MEAN_SPEED])
            edge_results = api.edge.getAllSubscriptionResults

            def read_edges() -> list:
                res = edge_results()
                return [(r[LAST_STEP_VEHICLE_NUMBER], r[LAST_STEP_VEHICLE_HALTING_NUMBER], r[LAST_STEP_MEAN_SPEED])
                        for r in map(res.__getitem__, edges)]
        else:
            # libsumo: getters, and the halting number and mean speed only of an edge with vehicles
            # (a subscription costs SUMO more every step than these calls, and its dicts cost more)
            number = _getter(api, "edge", "getLastStepVehicleNumber")
            halting = _getter(api, "edge", "getLastStepHaltingNumber")
            speed = _getter(api, "edge", "getLastStepMeanSpeed")
            empty = (0, 0, 0.0)

            def read_edges() -> list:
                return [(n, halting(e), speed(e)) if n else empty for e, n in zip(edges, map(number, edges))]

        if subscribe:
            for det in dets:
                api.inductionloop.subscribe(det, [LAST_STEP_VEHICLE_ID_LIST])
            loop_results = api.inductionloop.getAllSubscriptionResults
            ids = LAST_STEP_VEHICLE_ID_LIST

            def read_loops() -> list:
                res = loop_results()
                return [res[det][ids] for det in dets]
        else:
            get_ids = _getter(api, "inductionloop", "getLastStepVehicleIDs")

            def read_loops() -> list:
                return list(map(get_ids, dets))

        # both return one entry per loop, in the order of _loop_meta
        self._read_loops = read_loops
        self._read_edges = read_edges
        self._pending = api.simulation.getPendingVehicles
        self._loaded = _getter(api, "simulation", "getLoadedIDList")
        self._waiting_count = _getter(api, "simulation", "getParameter")
        self._first_edge = lambda vid: api.vehicle.getRoute(vid)[0]
        upstream = self.upstream
        if subscribe and upstream:
            for edge in upstream:
                api.edge.subscribe(edge, [LAST_STEP_VEHICLE_HALTING_NUMBER])

            def read_upstream_halting() -> int:
                res = edge_results()
                return sum(res[e][LAST_STEP_VEHICLE_HALTING_NUMBER] for e in upstream)
        else:
            up_halting = _getter(api, "edge", "getLastStepHaltingNumber")

            def read_upstream_halting() -> int:
                return sum(map(up_halting, upstream))

        self._read_upstream_halting = read_upstream_halting
        if self.due:  # the first route chunk is loaded at the start, before any step reports it
            self._note_loaded(self._loaded())

    def is_probe(self, vehicle: str) -> bool:
        """Whether ``vehicle`` was drawn as a probe this episode.

        :param vehicle: a vehicle id.
        """
        return vehicle in self.probes

    def _draw(self, n: int) -> list[bool]:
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

    def after_step(self, t: float, dt: float) -> None:
        """Read one simulation step that ended at time ``t``.

        A vehicle shows on a loop for one or more consecutive steps; it passed the loop in
        the step where it first shows.

        :param t: the simulation time after the step (s).
        :param dt: the step length (s).
        """
        feed = self.feed
        probes = self.probes
        departed = self._departed()
        new_probes = ()
        if departed:
            self.drawn += len(departed)
            new_probes = [vid for vid, p in zip(departed, self._draw(len(departed))) if p]
            if new_probes:
                probes.update(new_probes)
                self.drawn_probes += len(new_probes)
        m = self.measures
        prev = self._loop_prev
        fusion_counts = None
        now = self._read_loops()
        if now != prev:  # else: every loop empty, or showing the vehicles it showed the step before
            self._loop_prev = now
            loop_meta, fusion_kind, probe_entry = self._loop_meta, self._fusion_kind, self.probe_entry
            for j, ids in enumerate(now):
                before = prev[j]
                if ids == before:
                    continue
                kind, i = loop_meta[j]
                for vid in ids:
                    if vid in before:
                        continue
                    if kind == 1:  # stop bar
                        m.served += 1
                        if vid in probes:
                            t_in = probe_entry[i].pop(vid, None)
                            if t_in is not None:
                                self.probe_count[i] -= 1
                                feed.exited(i, t, t_in, vid)
                    elif kind == 0:  # upstream end
                        if vid in probes and vid not in probe_entry[i]:
                            self._enter(i, t, vid)
                    if kind == fusion_kind:
                        if fusion_counts is None:
                            fusion_counts = [[0, 0] for _ in range(self.n)]
                        fusion_counts[i][0] += 1
                        fusion_counts[i][1] += vid in probes
        for vid in new_probes:  # a probe departing on an approach enters it at its departure
            i = self.approach_of_edge.get(self._road(vid))
            if i is not None and vid not in self.probe_entry[i]:
                self._enter(i, t, vid)
        if fusion_counts is not None:
            for i, (vehicles, n_probes) in enumerate(fusion_counts):
                if vehicles:
                    feed.loop(i, t, vehicles, n_probes)
        arrived = self._arrived()
        if arrived:
            self._forget(arrived)
        if self.track_teleports:
            gone = self._teleporting()
            if gone:
                self._forget(gone)
        rows = self._read_edges()
        self._edge_rows = rows
        waiting, delay = m.waiting_s, m.delay_s
        for (nveh, h, v), limit in zip(rows, self.speed_limit):
            if nveh:
                waiting += h * dt
                lost = nveh * (1.0 - v / limit)
                if lost > 0:
                    delay += lost * dt
        m.waiting_s, m.delay_s = waiting, delay
        if self.due:
            loaded = self._loaded()
            if loaded:
                self._note_loaded(loaded)
            if departed and self._not_due_loaded:
                self._not_due_loaded.difference_update(departed)
            m.due_queue = sum(r[1] for r in rows) + self._read_upstream_halting() + self._pending_due_count()
            m.due_waiting_s += m.due_queue * dt
        self.seconds += dt

    def _note_loaded(self, loaded) -> None:
        """Remember the loaded vehicles whose route starts away from the intersection (not due here)."""
        due_first = self._due_first_edges
        for vid in loaded:
            try:
                first = self._first_edge(vid)
            except Exception:  # noqa: BLE001 - a stale id (TraCI keeps the last run's list over a load)
                continue
            if first not in due_first:
                self._not_due_loaded.add(vid)

    def _pending_due_count(self) -> int:
        """Vehicles waiting to be inserted on an approach or an edge upstream of one.

        SUMO's count of the vehicles waiting to be inserted, less those not due here: a loaded
        vehicle whose route starts elsewhere is remembered until it departs, and only while there is
        one are the waiting vehicles' ids read (a backlog of hundreds costs a getter a step, not a
        list of ids).
        """
        waiting = int(float(self._waiting_count("", "stats.vehicles.waiting")))
        if not waiting or not self._not_due_loaded:
            return waiting
        return waiting - len(self._not_due_loaded.intersection(self._pending()))

    def _enter(self, i: int, t: float, vid: str) -> None:
        self.probe_entry[i][vid] = t
        self.probe_count[i] += 1
        self.feed.entered(i, t, vid)

    def _forget(self, vehicles) -> None:
        """Probes that left the network without crossing a stop bar (arrived or teleported)."""
        for vid in vehicles:
            if vid in self.probes:
                for i in range(self.n):
                    if self.probe_entry[i].pop(vid, None) is not None:
                        self.probe_count[i] -= 1

    @property
    def counts(self) -> np.ndarray:
        """Vehicles on each approach after the last step (a fresh array)."""
        return np.array([r[0] for r in self._edge_rows], dtype=np.float64)

    def queue(self) -> float:
        """Halting vehicles on the approaches after the last step."""
        return float(sum(r[1] for r in self._edge_rows))

    def take_measures(self) -> StepMeasures:
        """The measures since the last call (and add them to the episode totals)."""
        m = self.measures
        self.total.delay_s += m.delay_s
        self.total.waiting_s += m.waiting_s
        self.total.served += m.served
        self.total.due_waiting_s += m.due_waiting_s
        self.measures = StepMeasures()
        return m

    def probe_share(self) -> float:
        """Share of probes among the vehicles that departed this episode."""
        return self.drawn_probes / self.drawn if self.drawn else 0.0

    def out_counts(self) -> float:
        """Vehicles on the edges leaving the intersection (pressure reward)."""
        get = self.api.edge.getLastStepVehicleNumber
        return float(sum(get(e) for e in self.layout.out_edges))

