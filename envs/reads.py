"""What is read from SUMO after each simulation step, for every junction of the simulation together.

:class:`StepReads` reads once per simulated second, whatever the number of junctions: the vehicles that
departed and arrived, every junction's induction loops (their vehicle ids), every approach edge (vehicles,
halting vehicles, mean speed; the last two only where the edge has vehicles), the halting vehicles of the
edges upstream of the approaches and, for the waiting and queue rewards, SUMO's count of the vehicles waiting
to be inserted. The junctions then take their own entries by index. The rarer readings
(:meth:`StepReads.get`: vehicles loaded, waiting to be inserted, starting a teleport, the lanes of new probes)
are read at the first junction that asks in a step, and kept for the others (the first edge of a loaded
vehicle's route is read once for all junctions).

With libsumo the readings are direct getters (one call per loop, per edge), cheaper there than
subscriptions; with TraCI they are subscriptions, one read per domain (they come with the step's reply), an
edge subscribed once with every variable any junction reads of it.
"""

from __future__ import annotations

from typing import Any, Callable

from envs.sumo import fast_getter

# TraCI variable ids (stable across SUMO versions; see traci/constants.py)
LAST_STEP_VEHICLE_NUMBER = 0x10
LAST_STEP_MEAN_SPEED = 0x11
LAST_STEP_VEHICLE_ID_LIST = 0x12
LAST_STEP_VEHICLE_HALTING_NUMBER = 0x14
EMPTY_EDGE = (0, 0, 0.0)


class IdIndex:
    """Ids in first-seen order, each once, and where each is (junctions ask for theirs by index)."""

    def __init__(self) -> None:
        self.ids: list[str] = []
        self._at: dict[str, int] = {}

    def add(self, ids: list[str] | tuple[str, ...]) -> list[int]:
        """Add ``ids`` (those already there are kept where they are); their indices.

        :param ids: the ids.
        """
        out = []
        for i in ids:
            if i not in self._at:
                self._at[i] = len(self.ids)
                self.ids.append(i)
            out.append(self._at[i])
        return out


class StepReads:
    """The readings of one simulation step for every junction.

    :param loops: every junction's loop ids (:attr:`IdIndex.ids`).
    :param edges: every junction's approach edges.
    :param upstream: the edges upstream of the approaches whose halting vehicles some junction counts.
    :param due: some junction counts the vehicles due at it (the waiting and queue rewards): SUMO's count of the
        vehicles waiting to be inserted is read every step, and the loaded ones are asked for.
    :param begin: the simulation's start time (s): :attr:`time` is the time of the last step read.
    :param guards: for each loop, the index in ``edges`` of the edge whose vehicles it waits for (``-1``: read
        every step). A loop on a lane of an approach edge too long to be crossed in one step can show a vehicle it
        did not show the step before only if the edge has vehicles after the step or had some after the last one;
        in any other step its reading is the last step's (libsumo getters only).
    """

    def __init__(self, loops: list[str], edges: list[str], upstream: list[str], due: bool = False,
                 begin: float = 0.0, guards: list[int] | None = None) -> None:
        self.time = float(begin)
        self.loop_ids = list(loops)
        self.edge_ids = list(edges)
        self.upstream_ids = list(upstream)
        self.due = bool(due)
        guards = [-1] * len(self.loop_ids) if guards is None else list(guards)
        # runs of consecutive loops with the same guard: (start, stop, guard, their ids)
        self._runs: list[tuple[int, int, int, list[str]]] = []
        for k, g in enumerate(guards):
            if self._runs and self._runs[-1][2] == g and g >= 0:
                a, _b, _g, ids = self._runs[-1]
                self._runs[-1] = (a, k + 1, g, ids + [self.loop_ids[k]])
            else:
                self._runs.append((k, k + 1, g, [self.loop_ids[k]]))
        self.waiting: str = "0"  # SUMO's stats.vehicles.waiting after the step ("" where SUMO has none), with due edges
        self.departed: list | tuple = ()
        self.arrived: list | tuple = ()
        self.loops: list = [()] * len(self.loop_ids)
        self.edges: list = [EMPTY_EDGE] * len(self.edge_ids)
        self.upstream: list[int] = [0] * len(self.upstream_ids)
        self.new_probes: list | tuple = ()
        self._memo: dict[str, Any] = {}
        self._readers: dict[str, Callable[[], Any]] = {}

    def start(self, api: Any, subscribe: bool) -> None:
        """Prepare the readers (after every start or reload of SUMO).

        :param api: the libsumo module or a TraCI connection.
        :param subscribe: read through TraCI subscriptions instead of getters.
        """
        self.departed, self.arrived, self.new_probes = (), (), ()
        self.loops = [()] * len(self.loop_ids)
        self._numbers = self._numbers_before = [0] * len(self.edge_ids)
        self.edges = [EMPTY_EDGE] * len(self.edge_ids)
        self.upstream = [0] * len(self.upstream_ids)
        self._memo = {}
        self._departed = fast_getter(api, "simulation", "getDepartedIDList")
        self._arrived = fast_getter(api, "simulation", "getArrivedIDList")
        lane = fast_getter(api, "vehicle", "getLaneID")
        self._parameter = fast_getter(api, "simulation", "getParameter")
        self.waiting = "0"
        route = api.vehicle.getRoute
        loaded = fast_getter(api, "simulation", "getLoadedIDList")
        first: dict[str, str | None] = {}  # each loaded vehicle's first route edge, read once

        def first_edges(vehicles) -> list[tuple[str, str | None]]:
            for vid in vehicles:
                if vid not in first:
                    try:
                        first[vid] = route(vid)[0]
                    except Exception:  # noqa: BLE001 - a stale id (TraCI keeps the last run's list over a load)
                        first[vid] = None
            return [(vid, first[vid]) for vid in vehicles]

        self._readers = {
            "loaded": lambda: first_edges(loaded()),
            "pending": api.simulation.getPendingVehicles,
            "teleported": api.simulation.getStartingTeleportIDList,
            "new_probe_lanes": lambda: list(map(lane, self.new_probes)),
        }
        self.loaded_at_start = first_edges(loaded()) if self.due else []
        if subscribe:
            self._subscribe(api)
        else:
            self._getters(api)

    def _getters(self, api: Any) -> None:
        loop_ids, edge_ids, upstream_ids = self.loop_ids, self.edge_ids, self.upstream_ids
        get_ids = fast_getter(api, "inductionloop", "getLastStepVehicleIDs")
        number = fast_getter(api, "edge", "getLastStepVehicleNumber")
        halting = fast_getter(api, "edge", "getLastStepHaltingNumber")
        speed = fast_getter(api, "edge", "getLastStepMeanSpeed")
        empty = EMPTY_EDGE

        runs = self._runs
        if all(g < 0 for _a, _b, g, _ids in runs):
            def read_loops() -> list:
                return list(map(get_ids, loop_ids))
        else:
            def read_loops() -> list:
                loops = self.loops.copy()
                now, before = self._numbers, self._numbers_before
                for a, b, g, ids in runs:
                    if g < 0 or now[g] or before[g]:
                        loops[a:b] = map(get_ids, ids)
                return loops

        def read_edges() -> list:
            self._numbers_before, self._numbers = self._numbers, list(map(number, edge_ids))
            return [(n, halting(e), speed(e)) if n else empty for e, n in zip(edge_ids, self._numbers)]

        def read_upstream() -> list:
            return list(map(halting, upstream_ids))

        self._read_loops, self._read_edges, self._read_upstream = read_loops, read_edges, read_upstream

    def _subscribe(self, api: Any) -> None:
        loop_ids, edge_ids, upstream_ids = self.loop_ids, self.edge_ids, self.upstream_ids
        for det in loop_ids:
            api.inductionloop.subscribe(det, [LAST_STEP_VEHICLE_ID_LIST])
        variables: dict[str, list[int]] = {}
        for e in edge_ids:
            variables[e] = [LAST_STEP_VEHICLE_NUMBER, LAST_STEP_VEHICLE_HALTING_NUMBER, LAST_STEP_MEAN_SPEED]
        for e in upstream_ids:
            variables.setdefault(e, [LAST_STEP_VEHICLE_HALTING_NUMBER])
        for e, names in variables.items():
            api.edge.subscribe(e, names)
        loop_results = api.inductionloop.getAllSubscriptionResults
        edge_results = api.edge.getAllSubscriptionResults
        ids, n_, h_, v_ = LAST_STEP_VEHICLE_ID_LIST, LAST_STEP_VEHICLE_NUMBER, LAST_STEP_VEHICLE_HALTING_NUMBER, \
            LAST_STEP_MEAN_SPEED

        def read_loops() -> list:
            res = loop_results()
            return [res[det][ids] for det in loop_ids]

        def read_edges() -> list:
            res = edge_results()
            return [(r[n_], r[h_], r[v_]) for r in map(res.__getitem__, edge_ids)]

        def read_upstream() -> list:
            res = edge_results()
            return [res[e][h_] for e in upstream_ids]

        self._read_loops, self._read_edges, self._read_upstream = read_loops, read_edges, read_upstream

    def read(self) -> None:
        """Read the step that just ended (call once after every simulation step)."""
        self.departed = self._departed()
        self.arrived = self._arrived()
        self.edges = self._read_edges()  # first: the loops' guards are the edges' vehicles
        self.loops = self._read_loops()
        if self.upstream_ids:
            self.upstream = self._read_upstream()
        if self.due:
            self.waiting = self._parameter("", "stats.vehicles.waiting")
        if self._memo:
            self._memo = {}

    def get(self, what: str) -> Any:
        """One of the step's rarer readings, read from SUMO at the first call of the step.

        :param what: ``loaded`` (the vehicles loaded in the step, each with its route's first edge, read once per
            vehicle for every junction), ``pending`` (ids waiting to be inserted), ``teleported`` (starting a
            teleport) or ``new_probe_lanes`` (the lane of each of :attr:`new_probes`, set by the probe draws).
        """
        memo = self._memo
        if what not in memo:
            memo[what] = self._readers[what]()
        return memo[what]


class Take:
    """Takes a junction's entries from the simulation's readings: all of them, a slice, or by index (picklable:
    SuperSuit's vector envs copy a network env before its first reset)."""

    def __init__(self, indices: list[int], size: int) -> None:
        self.whole = indices == list(range(size))
        contiguous = bool(indices) and indices == list(range(indices[0], indices[0] + len(indices)))
        self.span = (indices[0], indices[0] + len(indices)) if contiguous else None
        self.indices = list(indices)

    def __call__(self, values: list) -> list:
        if self.whole:
            return values
        if self.span is not None:
            return values[self.span[0]:self.span[1]]
        return [values[i] for i in self.indices]
