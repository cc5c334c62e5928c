"""Per-step observation of the approaches: probe events for the estimators, truth and measures.

Observers are SUMO E1 induction loops the environment places on the approaches: one at each
upstream observer (where the approach's stretch begins, :attr:`envs.network.Approach.entries`)
and one at the end of every stop-bar lane (the stop-bar observer); in fusion mode the loops of
``rho_source`` (a middle loop is added for ``middle``) also give the estimator the counts of
all vehicles. A vehicle *enters* when it first shows on an upstream loop, or when it departs
on the stretch itself, and *crosses the stop bar* when it first shows on a stop-bar loop.

The estimators are one per *unit*: per lane group (``granularity="lane"``) or per approach. A
probe belongs to the lane group of the lane it is on (what it reports); while it is on the
stretch, its lane is read every simulated second (``getLaneID``) when lane groups are observed or
an approach has more than one edge, and a probe that changes group, or leaves the stretch
without crossing the stop bar, moves from one estimate to the other (``probe_left`` in the old
unit, ``probe_entered`` in the new). When an estimator uses positions, every probe on the stretch
also reports, every simulated second, its distance to the stop bar and its speed
(``getLanePosition`` and ``getSpeed``). Those are the probe trajectory feed's costs: proportional
to the probes on the approaches, never a call per vehicle over all vehicles.

The true counts are read when asked for (at a decision, or by an observer of every step): one
getter per stretch lane, and on a lane the stretch covers in part (cut by the approach length) its
vehicles' positions.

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

Probe draws come from the environment's ``np_random``, in blocks (:class:`ProbeDraws`; the signals of a
network share one, so a vehicle is drawn once).

Only probe data reach the estimators (:class:`ProbeFeed`), with an anonymous probe number instead
of the vehicle id; the set of probes and the entry times kept here are the probes' own reports. Non-probe vehicles only feed the truth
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


def _uses(estimator: Any, method: str) -> bool:
    """Whether ``estimator`` has ``method`` and wants it called (``uses_<method>``, default true)."""
    return callable(getattr(estimator, method, None)) and bool(getattr(estimator, f"uses_{method}", True))


class ProbeFeed:
    """What the estimators receive: probe data only, optionally recorded.

    :param estimators: one estimator per unit (lane group or approach).
    :param unit_of_group: the unit of each lane group.
    :param record: keep the event stream in :attr:`events` (for tests and audits).
    """

    def __init__(self, estimators: list, unit_of_group: list[int], record: bool = False) -> None:
        self.estimators = estimators
        self.unit_of_group = list(unit_of_group)
        self.record = record
        self.events: list[tuple] = []
        self.wants_positions = any(_uses(e, "probe_position") for e in estimators)
        self.wants_signal = any(_uses(e, "signal_changed") for e in estimators)
        self._left = [e.probe_left if callable(getattr(e, "probe_left", None)) else None for e in estimators]
        self._position = [e.probe_position if _uses(e, "probe_position") else None for e in estimators]
        self._positions = [getattr(e, "probe_positions", None) if fn is not None else None
                           for e, fn in zip(estimators, self._position)]
        self._signal = [e.signal_changed if _uses(e, "signal_changed") else None for e in estimators]
        self._green: list[bool | None] = [None] * len(estimators)

    def entered(self, group: int, t: float, vehicle: str) -> None:
        """A probe passed the upstream observer (or joined the unit from another).

        :param group: the lane group it is in.
        :param t: time of the event (s).
        :param vehicle: the probe's id (recorded only, never given to the estimator).
        """
        u = self.unit_of_group[group]
        self.estimators[u].probe_entered(t)
        if self.record:
            self.events.append(("entered", u, t, vehicle))

    def exited(self, group: int, t: float, entry_time: float, vehicle: str) -> None:
        """A probe crossed the stop bar.

        :param group: the lane group it crossed from.
        :param t: time of the event (s).
        :param entry_time: when the probe entered the approach (s).
        :param vehicle: the probe's id (recorded only).
        """
        u = self.unit_of_group[group]
        self.estimators[u].probe_exited(t, entry_time)
        if self.record:
            self.events.append(("exited", u, t, vehicle, entry_time))

    def moved(self, old: int, new: int | None, t: float, vehicle: str) -> None:
        """A probe changed lane group (``new``), or left the stretch without crossing the stop bar (``None``).

        :param old: the group it was in.
        :param new: the group it is in now, or ``None``.
        :param t: time of the event (s).
        :param vehicle: the probe's id (recorded only).
        """
        u = self.unit_of_group[old]
        if new is not None and self.unit_of_group[new] == u:
            return
        left = self._left[u]
        if left is not None:
            left(t)
            if self.record:
                self.events.append(("left", u, t, vehicle))
        if new is not None:
            self.entered(new, t, vehicle)

    def positions(self, t: float, reports: dict[int, list[tuple[int, float, float, int]]]) -> None:
        """The probes' reports at ``t``, by unit: ``(probe number, distance to the stop bar (m), speed (m/s),
        lane of the unit)`` each; one ``probe_positions(t, reports)`` call per unit for an estimator that has it,
        else one ``probe_position`` per report.

        :param t: time of the reports (s).
        :param reports: per unit, its probes' reports.
        """
        for u, unit_reports in reports.items():
            batch = self._positions[u]
            if batch is not None:
                batch(t, unit_reports)
            elif self._position[u] is not None:
                fn = self._position[u]
                for probe, distance, speed, lane in unit_reports:
                    fn(t, probe, distance, speed, lane)

    def signal(self, t: float, green: list[bool]) -> None:
        """The signal as each unit sees it: whether its stop bar discharges (a call per unit that changed).

        :param t: time (s).
        :param green: per unit, whether one of its links shows green or yellow.
        """
        for u, (fn, on) in enumerate(zip(self._signal, green)):
            if fn is not None and on != self._green[u]:
                fn(t, on)
                self._green[u] = on
                if self.record:
                    self.events.append(("signal", u, t, on))

    def loop(self, unit: int, t: float, vehicles: int, probes: int) -> None:
        """Fusion: the loop detector's counts (a detector sees every vehicle).

        :param unit: the unit the loop counts for.
        :param t: time of the passages (s).
        :param vehicles: vehicles that passed the loop at ``t``.
        :param probes: how many of them are probes.
        """
        self.estimators[unit].loop_passed(t, vehicles, probes)
        if self.record:
            self.events.append(("loop", unit, t, vehicles, probes))

    def advance(self, t: float) -> None:
        """Every event up to ``t`` has been fed: run the updates due. The environment calls it every simulated
        second when an estimator uses positions or the signal (a second's reports are complete then), else at
        each decision (and every second for an observer of every step).

        :param t: the current time (s).
        """
        for est in self.estimators:
            est.advance(t)


def loop_detector_ids(layout: IntersectionLayout, kind: str, prefix: str = "pc") -> list[list[str]]:
    """Ids of the loops of one kind, per approach: ``in`` at its upstream observers, ``out``, ``mid`` and ``ent``
    on its stop-bar lanes; ``prefix`` starts every id (a network's signals each have their own: their
    approaches' stretches can share a lane, cut at different places)."""
    if kind == "in":
        return [[f"{prefix}_in_{lane}" for lane, _pos in ap.entries] for ap in layout.approaches]
    return [[f"{prefix}_{kind}_{lane}" for lane in ap.lanes] for ap in layout.approaches]


def loop_lanes(layout: IntersectionLayout, kind: str) -> list[list[str]]:
    """The lane of each loop of :func:`loop_detector_ids`."""
    if kind == "in":
        return [[lane for lane, _pos in ap.entries] for ap in layout.approaches]
    return [list(ap.lanes) for ap in layout.approaches]


def loop_detectors_xml(layout: IntersectionLayout, fusion: str | None, prefix: str = "pc") -> str:
    """An additional file with E1 loops at the upstream observers and the stop bars of the approaches.

    In fusion mode a loop is added at the middle of each stop-bar lane (``middle``) or 10 m past
    its start (``entrance``: past where vehicles departing on the approach appear, so that it counts
    them as a real loop near the entrance would); ``exit`` reuses the stop-bar loops.

    :param layout: the intersection.
    :param fusion: ``None``, ``entrance``, ``middle`` or ``exit``.
    :param prefix: the loops' id prefix (:func:`loop_detector_ids`).
    """
    lines = ["<additional>"]
    for ap in layout.approaches:
        for lane, pos in ap.entries:
            lines.append(f'  <inductionLoop id="{prefix}_in_{lane}" lane="{lane}" pos="{pos:.2f}" period="100000" '
                         'freq="100000" file="NUL"/>')
    kinds = ["out"] + ([FUSION_KIND[fusion]] if fusion in ("entrance", "middle") else [])
    for kind in kinds:
        for ids, ap in zip(loop_detector_ids(layout, kind, prefix), layout.approaches):
            for det, lane, length in zip(ids, ap.lanes, ap.lane_lengths):
                pos = {"out": length, "mid": length / 2, "ent": min(10.0, length / 4)}[kind]
                lines.append(f'  <inductionLoop id="{det}" lane="{lane}" pos="{pos:.2f}" period="100000" freq="100000" file="NUL"/>')
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def _getter(api: Any, domain: str, name: str) -> Any:
    """``api.<domain>.<name>``; with libsumo, the SWIG function it wraps if there is one.

    libsumo's domain classes wrap each C++ getter in a Python function that only passes its
    argument on; calling the SWIG function saves that Python frame on every call.
    """
    raw = getattr(getattr(api, "_libsumo", None), f"{domain}_{name}", None)
    return raw if callable(raw) else getattr(getattr(api, domain), name)


class ProbeDraws:
    """Which vehicles are probes: each departing vehicle drawn once, with probability ``lmp``, from the
    environment's ``np_random`` in blocks of :data:`DRAW_BLOCK` (the same draws whatever the block size is:
    they are consumed in departure order). A monitor owns one, or shares one with the monitors of the other
    signals of a network (:class:`envs.multi.ProbeCountNetworkEnv`), which steps it once per simulation step.

    :param lmp: probability that a vehicle is a probe.
    """

    def __init__(self, lmp: float) -> None:
        self.lmp = float(lmp)
        self.reset(None)

    def reset(self, rng: np.random.Generator | None, api: Any = None) -> None:
        """Start an episode.

        :param rng: the environment's ``np_random``.
        :param api: the libsumo module or a TraCI connection (departures are read from it by :meth:`step`).
        """
        self.rng = rng
        self.probes: set[str] = set()
        self.drawn = 0
        self.drawn_probes = 0
        self.departed: list | tuple = ()
        self.new_probes: list | tuple = ()
        self.arrived: list | tuple = ()
        self._draws = np.empty(0)
        self._k = 0
        self._memo: dict[str, Any] = {}
        if api is None:
            self._departed = self._arrived = None
            return
        self._departed = _getter(api, "simulation", "getDepartedIDList")
        self._arrived = _getter(api, "simulation", "getArrivedIDList")
        lane = _getter(api, "vehicle", "getLaneID")
        parameter = _getter(api, "simulation", "getParameter")
        # the network-wide readings of a step, read once whatever the number of monitors asking for them
        self._readers: dict[str, Any] = {
            "loaded": _getter(api, "simulation", "getLoadedIDList"),
            "pending": api.simulation.getPendingVehicles,
            "teleported": api.simulation.getStartingTeleportIDList,
            "waiting": lambda: parameter("", "stats.vehicles.waiting"),
            "new_probe_lanes": lambda: list(map(lane, self.new_probes)),
        }

    def read(self, what: str) -> Any:
        """One of the step's network-wide readings, read from SUMO at the first call of the step.

        :param what: ``loaded`` (ids loaded this step), ``pending`` (waiting to be inserted), ``teleported``
            (starting a teleport), ``waiting`` (SUMO's ``stats.vehicles.waiting``, ``""`` where SUMO has none) or
            ``new_probe_lanes`` (the lane of each of :attr:`new_probes`).
        """
        memo = self._memo
        if what not in memo:
            memo[what] = self._readers[what]()
        return memo[what]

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

    def step(self) -> None:
        """Read the step's departures and draw them (:attr:`departed`, :attr:`new_probes`), and its arrivals
        (:attr:`arrived`)."""
        departed = self._departed()
        new_probes = ()
        if departed:
            self.drawn += len(departed)
            new_probes = [vid for vid, p in zip(departed, self.draw(len(departed))) if p]
            if new_probes:
                self.probes.update(new_probes)
                self.drawn_probes += len(new_probes)
        self.departed, self.new_probes = departed, new_probes
        self.arrived = self._arrived()
        if self._memo:
            self._memo = {}


class ApproachMonitor:
    """Reads the approaches every step and keeps truth, probe state and measures.

    :param layout: the intersection.
    :param lmp: probability that a vehicle is a probe.
    :param fusion: ``None``, or where the estimator's loop counts come from
        (``entrance``, ``middle`` or ``exit``).
    :param track_teleports: also watch for probes teleported off an approach.
    :param due_edges: the edges upstream of the approaches, whose halting vehicles and the vehicles not yet
        inserted onto them also count in :attr:`StepMeasures.due_waiting_s`; ``None``: not measured.
    :param lane_units: the estimators are one per lane group (else one per approach).
    :param outgoing_m: how far downstream of the stop bar the outgoing lanes are read (m, from each lane's start).
    :param loop_prefix: the id prefix of its loops (:func:`loop_detector_ids`).
    :param draws: the probe draws shared with the other signals of a network, stepped by their owner before
        :meth:`after_step`; ``None``: the monitor draws its own.
    """

    def __init__(self, layout: IntersectionLayout, lmp: float, fusion: str | None,
                 track_teleports: bool = False, due_edges: tuple[str, ...] | None = None,
                 lane_units: bool = True, outgoing_m: float = 400.0, draws: ProbeDraws | None = None,
                 loop_prefix: str = "pc") -> None:
        self.layout = layout
        self.lmp = float(lmp)
        self._own_draws = draws is None
        self.draws = ProbeDraws(lmp) if draws is None else draws
        self.n = len(layout.approaches)
        self.n_groups = len(layout.lane_groups)
        self.edges = [ap.edge for ap in layout.approaches]
        self.speed_limit = [ap.speed_limit for ap in layout.approaches]
        self.fusion = fusion
        self.track_teleports = track_teleports
        self.lane_units = bool(lane_units)
        self.unit_of_group = [g if lane_units else grp.approach for g, grp in enumerate(layout.lane_groups)]
        self.approach_of_group = [grp.approach for grp in layout.lane_groups]
        # every stretch lane: (approach, group, lane of the unit, distance to the stop bar at the lane's start, unit)
        self.stretch_lane: dict[str, tuple[int, int, int, float, int]] = {}
        for i, ap in enumerate(layout.approaches):
            for sl in ap.stretch:
                grp = layout.lane_groups[sl.group]
                stop_lane = grp.lanes[sl.group_lane]
                unit_lane = sl.group_lane if lane_units else ap.lanes.index(stop_lane)
                self.stretch_lane[sl.lane] = (i, sl.group, unit_lane, sl.offset + sl.length, self.unit_of_group[sl.group])
        self.edge_approach = {e: i for i, ap in enumerate(layout.approaches) for e in (ap.edges or (ap.edge,))}
        # a probe's lane is read every second when it can change unit or leave the stretch on its way
        self.track_lanes = self.lane_units or any(len(ap.edges) > 1 for ap in layout.approaches)
        self.in_ids = loop_detector_ids(layout, "in", loop_prefix)
        self.out_ids = loop_detector_ids(layout, "out", loop_prefix)
        fusion_kind = FUSION_KIND[fusion] if fusion in ("entrance", "middle") else None
        self.fusion_ids = loop_detector_ids(layout, fusion_kind, loop_prefix) if fusion_kind else []
        # loop id -> (kind, approach, group): kind 0 upstream observer, 1 stop bar, 2 fusion-only loop
        self._loop_of: dict[str, tuple[int, int, int]] = {}
        for kind, groups, lanes in ((0, self.in_ids, loop_lanes(layout, "in")), (1, self.out_ids, loop_lanes(layout, "out")),
                                    (2, self.fusion_ids, loop_lanes(layout, fusion_kind) if fusion_kind else [])):
            for i, (ids, lane_ids) in enumerate(zip(groups, lanes)):
                for det, lane in zip(ids, lane_ids):
                    self._loop_of[det] = (kind, i, self.stretch_lane[lane][1])
        # the true counts: the stretch lanes it covers whole, (lane, group); those it covers in part, (lane, start, group)
        self._truth_whole = [(sl.lane, sl.group) for ap in layout.approaches for sl in ap.stretch if sl.start == 0]
        self._truth_part = [(sl.lane, sl.start, sl.group) for ap in layout.approaches for sl in ap.stretch if sl.start > 0]
        self._cut_at = {lane: start for lane, start, _g in self._truth_part}  # a probe departing before it enters later
        self._fusion_kind = {None: -1, "exit": 1}.get(fusion, 2)
        # the outgoing lanes, read from their start up to outgoing_m: (lane, cut or None when read whole)
        self.out_lanes = [(lane, None if length <= outgoing_m + 1e-9 else float(outgoing_m))
                          for lane, length in layout.out_lanes]
        self.due = due_edges is not None
        self.upstream = tuple(due_edges or ())
        self._due_first_edges = set(self.edges) | set(self.upstream)
        self.api: Any = None
        self.feed: ProbeFeed | None = None
        self.reset_state()

    def reset_state(self) -> None:
        self._edge_rows: list = [(0, 0, 0.0)] * self.n  # the last step's (vehicles, halting, mean speed)
        self.on_stretch: dict[str, list] = {}  # probe id -> [approach, group, entry time, probe number]
        self.probe_count = np.zeros(self.n, dtype=np.int64)
        self.probe_group_count = np.zeros(self.n_groups, dtype=np.int64)
        self._numbers = 0
        self._track_ids: list[str] | None = None  # the probes on the stretches, in the order of _track_lanes
        self._track_lanes: list[str | None] = []  # their lanes at the last second (None: not read yet)
        self._track_last_ids: list[str] = []  # the probes those lanes are of
        self._lane_truth: np.ndarray | None = None
        self._outgoing: tuple[np.ndarray, np.ndarray] | None = None
        self.crossed = [0] * self.n_groups  # vehicles that crossed each group's stop bar since take_crossings()
        self.probe_crossed = [0] * self.n_groups  # probes among them
        self.arrived = [0] * self.n_groups  # vehicles that passed each group's upstream loops since take_crossings()
        self.probe_arrived = [0] * self.n_groups  # probes that entered each group's stretch (loop or departure)
        if self._own_draws:
            self.draws.reset(None)
        self.measures = StepMeasures()
        self.total = StepMeasures()
        self.seconds = 0.0
        self.standstill_s = 0.0  # seconds since a vehicle last crossed a stop bar while vehicles halted
        self.longest_standstill_s = 0.0  # the episode's longest such stretch
        self._loop_prev: list = [()] * len(self._loop_of)  # the last step's vehicle ids, per loop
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
        if self._own_draws:
            self.draws.reset(rng, api)
        self._lane = _getter(api, "vehicle", "getLaneID")
        self._lane_pos = _getter(api, "vehicle", "getLanePosition")
        self._speed = _getter(api, "vehicle", "getSpeed")
        self._lane_number = _getter(api, "lane", "getLastStepVehicleNumber")
        self._lane_ids = _getter(api, "lane", "getLastStepVehicleIDs")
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
        self._loaded = _getter(api, "simulation", "getLoadedIDList")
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

    @property
    def probes(self) -> set[str]:
        """The vehicles drawn as probes this episode (across the network, when the draws are shared)."""
        return self.draws.probes

    @property
    def drawn(self) -> int:
        """Vehicles drawn (departed) this episode."""
        return self.draws.drawn

    @property
    def drawn_probes(self) -> int:
        """Of them, the probes."""
        return self.draws.drawn_probes

    def after_step(self, t: float, dt: float) -> None:
        """Read one simulation step that ended at time ``t``.

        A vehicle shows on a loop for one or more consecutive steps; it passed the loop in
        the step where it first shows.

        :param t: the simulation time after the step (s).
        :param dt: the step length (s).
        """
        feed = self.feed
        probes = self.probes
        self._lane_truth = None
        self._outgoing = None
        draws = self.draws
        if self._own_draws:
            draws.step()
        departed, new_probes = draws.departed, draws.new_probes
        m = self.measures
        served_before = m.served
        prev = self._loop_prev
        fusion_counts = None
        now = self._read_loops()
        on_stretch = self.on_stretch
        if now != prev:  # else: every loop empty, or showing the vehicles it showed the step before
            self._loop_prev = now
            loop_meta, fusion_kind = self._loop_meta, self._fusion_kind
            for j, ids in enumerate(now):
                before = prev[j]
                if ids == before:
                    continue
                kind, i, g = loop_meta[j]
                for vid in ids:
                    if vid in before:
                        continue
                    if kind == 1:  # stop bar
                        m.served += 1
                        self.crossed[g] += 1
                        if vid in probes:
                            self.probe_crossed[g] += 1
                            rec = on_stretch.get(vid)
                            if rec is not None and rec[0] == i:
                                if rec[1] != g:  # it changed group since its lane was last read
                                    self._move(vid, rec, g, t)
                                self._remove(vid, rec)
                                feed.exited(g, t, rec[2], vid)
                    elif kind == 0:  # upstream observer
                        self.arrived[g] += 1
                        if vid in probes and vid not in on_stretch:
                            self._enter(i, g, t, vid)
                    if kind == fusion_kind:
                        if fusion_counts is None:
                            fusion_counts = {}
                        u = self.unit_of_group[g]
                        c = fusion_counts.setdefault(u, [0, 0])
                        c[0] += 1
                        c[1] += vid in probes
        if new_probes:  # a probe departing on a stretch enters it at its departure
            for vid, lane in zip(new_probes, draws.read("new_probe_lanes")):
                info = self.stretch_lane.get(lane)
                if info is not None and vid not in on_stretch:
                    cut = self._cut_at.get(lane)
                    if cut is None or self.api.vehicle.getLanePosition(vid) >= cut:
                        self._enter(info[0], info[1], t, vid)
        if fusion_counts is not None:
            for u, (vehicles, n_probes) in fusion_counts.items():
                feed.loop(u, t, vehicles, n_probes)
        arrived = draws.arrived
        if arrived:
            self._forget(arrived, t)
        if self.track_teleports:
            gone = draws.read("teleported")
            if gone:
                self._forget(gone, t)
        if on_stretch and (self.track_lanes or feed.wants_positions):  # after the arrived: they are gone from SUMO
            self._track(t)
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
        if m.served == served_before and any(r[1] for r in rows):  # vehicles halt, none crossed a stop bar
            self.standstill_s += dt
            self.longest_standstill_s = max(self.longest_standstill_s, self.standstill_s)
        else:
            self.standstill_s = 0.0
        if self.due:
            loaded = draws.read("loaded")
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
        draws = self.draws
        value = draws.read("waiting")
        waiting = int(float(value)) if value != "" else len(draws.read("pending"))  # "": SUMO 1.9 has none
        if not waiting or not self._not_due_loaded:
            return waiting
        return waiting - len(self._not_due_loaded.intersection(draws.read("pending")))

    def _track(self, t: float) -> None:
        """Every probe on a stretch: its lane (a change of group, or off the stretch), and its report.

        The lanes are read in one pass over the probes and compared with the last second's as a whole: a
        second in which no probe changed lane costs no more Python than that comparison (unless positions
        are reported).
        """
        if self._track_ids is None:  # a probe entered or left since: the lanes of the others are kept
            last = dict(zip(self._track_last_ids, self._track_lanes))
            self._track_ids = list(self.on_stretch)
            self._track_lanes = list(map(last.get, self._track_ids))
        ids = self._track_ids
        lanes = list(map(self._lane, ids))
        positions = self.feed.wants_positions
        if lanes == self._track_lanes and not positions:
            return
        before = self._track_lanes
        self._track_lanes, self._track_last_ids = lanes, ids
        stretch_lane, feed, on_stretch = self.stretch_lane, self.feed, self.on_stretch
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
        if reports:
            feed.positions(t, reports)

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
        self._track_ids = None
        self.probe_count[rec[0]] -= 1
        self.probe_group_count[rec[1]] -= 1

    def _forget(self, vehicles, t: float) -> None:
        """Probes that left the network from a stretch without crossing its stop bar (their trip ended there, or
        they were teleported): they leave their unit (``probe_left``)."""
        for vid in vehicles:
            rec = self.on_stretch.get(vid)
            if rec is not None:
                self._remove(vid, rec)
                self.feed.moved(rec[1], None, t, vid)

    @property
    def lane_counts(self) -> np.ndarray:
        """Vehicles in each lane group's part of the stretches after the last step (a fresh array)."""
        if self._lane_truth is None:
            out = np.zeros(self.n_groups)
            number = self._lane_number
            for lane, g in self._truth_whole:
                out[g] += number(lane)
            pos = self._lane_pos
            for lane, start, g in self._truth_part:  # a lane the stretch covers in part: the vehicles past its start
                out[g] += sum(1 for vid in self._lane_ids(lane) if pos(vid) >= start)
            self._lane_truth = out
        return self._lane_truth.copy()

    def outgoing(self) -> tuple[np.ndarray, np.ndarray]:
        """Vehicles, and probes among them, on each outgoing lane (:attr:`IntersectionLayout.out_lanes`) after the
        last step, from the lane's start up to ``outgoing_m`` (fresh arrays).

        One vehicle-id getter per outgoing lane (and, on a lane longer than that, its vehicles' positions).
        """
        if self._outgoing is None:
            n = len(self.out_lanes)
            true, probe = np.zeros(n), np.zeros(n)
            ids_of, pos, probes = self._lane_ids, self._lane_pos, self.probes
            for k, (lane, cut) in enumerate(self.out_lanes):
                ids = ids_of(lane)
                if cut is not None:
                    ids = [vid for vid in ids if pos(vid) <= cut]
                true[k] = len(ids)
                probe[k] = sum(1 for vid in ids if vid in probes)
            self._outgoing = (true, probe)
        return self._outgoing[0].copy(), self._outgoing[1].copy()

    def take_crossings(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per lane group, since the last call: vehicles that crossed its stop bar, probes among them, vehicles
        that passed its upstream loops, and probes that entered its stretch (at an upstream loop or departing
        on it)."""
        out = tuple(np.array(c, dtype=np.float64) for c in (self.crossed, self.probe_crossed, self.arrived,
                                                             self.probe_arrived))
        self.crossed = [0] * self.n_groups
        self.probe_crossed = [0] * self.n_groups
        self.arrived = [0] * self.n_groups
        self.probe_arrived = [0] * self.n_groups
        return out

    @property
    def counts(self) -> np.ndarray:
        """Vehicles on each approach's stretch after the last step (a fresh array)."""
        return self.approach_sums(self.lane_counts)

    def approach_sums(self, per_group: np.ndarray) -> np.ndarray:
        """Each approach's sum of a per-lane-group array (a fresh float array)."""
        return np.bincount(self.approach_of_group, weights=per_group, minlength=self.n).astype(np.float64)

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

