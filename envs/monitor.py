"""Per-step observation of the approaches: probe events for the estimators, truth and measures.

Each simulation step costs one ``getDepartedIDList`` call (probe draws for the vehicles
that just departed, from the environment's ``np_random``), one subscription read of the
approaches (vehicle ids, halting number and mean speed per approach edge) and, in fusion
mode, one of the loop detectors: O(approaches) work in SUMO, never a per-vehicle getter.

The upstream observer of an approach is its upstream end and the stop-bar observer its
stop bar: a vehicle *enters* when it first appears on the approach (including a vehicle
that departs on it) and *crosses the stop bar* when it leaves it. The true count is the
number of vehicles on the approach, which is exactly "entered and not yet exited".

Only probe events reach the estimators (:class:`ProbeFeed`); the set of probes and the
entry times kept here are the probes' own reports. Non-probe vehicles only feed the truth
and the measures that go to ``info``, and, in fusion mode, the loop detector counts (a
real detector counts every vehicle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.network import IntersectionLayout

# TraCI variable ids (stable across SUMO versions; see traci/constants.py)
LAST_STEP_MEAN_SPEED = 0x11
LAST_STEP_VEHICLE_ID_LIST = 0x12
LAST_STEP_VEHICLE_HALTING_NUMBER = 0x14
LAST_STEP_VEHICLE_NUMBER = 0x10
LOOP_POSITIONS = {"entrance": "start", "middle": "middle", "exit": "end"}


@dataclass
class StepMeasures:
    """Measures accumulated over one decision interval (all approaches together).

    :param delay_s: vehicle-seconds of delay, sum of (1 - v / v_limit) * dt.
    :param waiting_s: vehicle-seconds spent halting (speed < 0.1 m/s).
    :param served: vehicles that crossed a stop bar.
    """

    delay_s: float = 0.0
    waiting_s: float = 0.0
    served: int = 0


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
        """A probe passed the upstream observer."""
        self.estimators[approach].probe_entered(t)
        if self.record:
            self.events.append(("entered", approach, t, vehicle))

    def exited(self, approach: int, t: float, entry_time: float, vehicle: str) -> None:
        """A probe crossed the stop bar."""
        self.estimators[approach].probe_exited(t, entry_time)
        if self.record:
            self.events.append(("exited", approach, t, vehicle, entry_time))

    def loop(self, approach: int, t: float, vehicles: int, probes: int) -> None:
        """Fusion: the loop detector's counts (a detector sees every vehicle)."""
        self.estimators[approach].loop_passed(t, vehicles, probes)
        if self.record:
            self.events.append(("loop", approach, t, vehicles, probes))

    def advance(self, t: float) -> None:
        for est in self.estimators:
            est.advance(t)


def loop_detector_ids(layout: IntersectionLayout, where: str) -> list[list[str]]:
    """Ids of the fusion loops, per approach and lane."""
    return [[f"pc_{where}_{lane}" for lane in ap.lanes] for ap in layout.approaches]


def loop_detectors_xml(layout: IntersectionLayout, where: str) -> str:
    """An additional file with one E1 induction loop per approach lane at ``where``.

    :param layout: the intersection.
    :param where: ``entrance``, ``middle`` or ``exit``.
    """
    lines = ["<additional>"]
    for ids, ap in zip(loop_detector_ids(layout, where), layout.approaches):
        for det, lane, length in zip(ids, ap.lanes, ap.lane_lengths):
            pos = {"entrance": min(1.0, length / 2), "middle": length / 2, "exit": max(length - 1.0, length / 2)}[where]
            lines.append(f'  <inductionLoop id="{det}" lane="{lane}" pos="{pos:.2f}" period="100000" file="NUL"/>')
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


class ApproachMonitor:
    """Reads the approaches every step and keeps truth, probe state and measures.

    :param layout: the intersection.
    :param lmp: probability that a vehicle is a probe.
    :param loop_where: fusion loop location, or ``None``.
    """

    def __init__(self, layout: IntersectionLayout, lmp: float, loop_where: str | None) -> None:
        self.layout = layout
        self.lmp = float(lmp)
        self.n = len(layout.approaches)
        self.edges = [ap.edge for ap in layout.approaches]
        self.speed_limit = [ap.speed_limit for ap in layout.approaches]
        self.loop_where = loop_where
        self.loop_ids = loop_detector_ids(layout, loop_where) if loop_where else []
        self.api: Any = None
        self.feed: ProbeFeed | None = None
        self.reset_state()

    def reset_state(self) -> None:
        self.prev_ids: list[tuple] = [()] * self.n
        self.on: list[set] = [set() for _ in range(self.n)]
        self.probe_entry: list[dict[str, float]] = [{} for _ in range(self.n)]
        self.probe_count = np.zeros(self.n, dtype=np.int64)
        self.halting = np.zeros(self.n, dtype=np.int64)
        self.probes: set[str] = set()
        self.drawn = 0
        self.drawn_probes = 0
        self.measures = StepMeasures()
        self.total = StepMeasures()
        self.seconds = 0.0
        self._loop_prev: list[set] = [set() for _ in self.loop_ids]

    def start(self, api: Any, feed: ProbeFeed, rng: np.random.Generator) -> None:
        """Subscribe to the approaches (after every start or reload of SUMO).

        :param api: the libsumo module or a TraCI connection.
        :param feed: where probe events go.
        :param rng: the environment's ``np_random`` (probe draws).
        """
        self.api = api
        self.feed = feed
        self.rng = rng
        self.reset_state()
        variables = [LAST_STEP_VEHICLE_ID_LIST, LAST_STEP_VEHICLE_HALTING_NUMBER, LAST_STEP_MEAN_SPEED]
        for edge in self.edges:
            api.edge.subscribe(edge, variables)
        for ids in self.loop_ids:
            for det in ids:
                api.inductionloop.subscribe(det, [LAST_STEP_VEHICLE_ID_LIST])
        self._departed = api.simulation.getDepartedIDList
        self._edge_results = api.edge.getAllSubscriptionResults
        self._loop_results = api.inductionloop.getAllSubscriptionResults

    def is_probe(self, vehicle: str) -> bool:
        """Whether ``vehicle`` was drawn as a probe this episode."""
        return vehicle in self.probes

    def after_step(self, t: float, dt: float) -> None:
        """Read one simulation step that ended at time ``t``.

        :param t: the simulation time after the step (s).
        :param dt: the step length (s).
        """
        departed = self._departed()
        if departed:
            draws = self.rng.random(len(departed)) < self.lmp
            self.drawn += len(departed)
            for vid, is_probe in zip(departed, draws.tolist()):
                if is_probe:
                    self.probes.add(vid)
                    self.drawn_probes += 1
        results = self._edge_results()
        feed = self.feed
        probes = self.probes
        m = self.measures
        for i, edge in enumerate(self.edges):
            r = results[edge]
            ids = r[LAST_STEP_VEHICLE_ID_LIST]
            nveh = len(ids)
            if nveh:
                halting = r[LAST_STEP_VEHICLE_HALTING_NUMBER]
                self.halting[i] = halting
                m.waiting_s += halting * dt
                lost = nveh * (1.0 - r[LAST_STEP_MEAN_SPEED] / self.speed_limit[i])
                if lost > 0:
                    m.delay_s += lost * dt
            else:
                self.halting[i] = 0
            if ids == self.prev_ids[i]:
                continue
            self.prev_ids[i] = ids
            cur = set(ids)
            prev = self.on[i]
            exited = prev - cur
            entered = cur - prev
            self.on[i] = cur
            m.served += len(exited)
            if exited:
                entry = self.probe_entry[i]
                for vid in sorted(exited & probes):
                    t_in = entry.pop(vid, None)
                    if t_in is not None:
                        self.probe_count[i] -= 1
                        feed.exited(i, t, t_in, vid)
            if entered:
                for vid in sorted(entered & probes):
                    self.probe_entry[i][vid] = t
                    self.probe_count[i] += 1
                    feed.entered(i, t, vid)
        if self.loop_ids:
            self._read_loops(t)
        self.seconds += dt

    def _read_loops(self, t: float) -> None:
        # a vehicle is on a loop for one or more consecutive steps: it passed when it first shows
        results = self._loop_results()
        for i, ids in enumerate(self.loop_ids):
            on = set()
            for det in ids:
                on.update(results[det][LAST_STEP_VEHICLE_ID_LIST])
            new = on - self._loop_prev[i]
            self._loop_prev[i] = on
            if new:
                self.feed.loop(i, t, len(new), len(new & self.probes))

    def true_counts(self) -> np.ndarray:
        """Vehicles on each approach now (a fresh array)."""
        return np.array([len(s) for s in self.on], dtype=np.float64)

    def take_measures(self) -> StepMeasures:
        """The measures since the last call (and add them to the episode totals)."""
        m = self.measures
        self.total.delay_s += m.delay_s
        self.total.waiting_s += m.waiting_s
        self.total.served += m.served
        self.measures = StepMeasures()
        return m

    def probe_share(self) -> float:
        """Share of probes among the vehicles that departed this episode."""
        return self.drawn_probes / self.drawn if self.drawn else 0.0

    def out_counts(self) -> float:
        """Vehicles on the edges leaving the intersection (pressure reward)."""
        get = self.api.edge.getLastStepVehicleNumber
        return float(sum(get(e) for e in self.layout.out_edges))

