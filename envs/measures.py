"""What one junction's traffic costs, integrated every simulated second: delay, waiting, standstill, due waiting.

From the approach edges (vehicles, halting vehicles, mean speed, read by :class:`envs.reads.StepReads`): the
vehicle-seconds of delay, sum of (1 - v / v_limit) * dt, and of waiting (halting: speed < 0.1 m/s). For the
waiting and queue rewards also the vehicles *due* at the intersection: halting on an approach or on an edge
upstream of one (back through unsignalized junctions, :attr:`envs.layout.IntersectionLayout.upstream_edges`),
or waiting to be inserted onto one (SUMO's count of the vehicles waiting to be inserted, and while there are
some, their number on each of those edges; on a SUMO without that count, 1.9, the first edge of each waiting
vehicle's route, read once per vehicle). And the *standstill*: the seconds in which vehicles halted on the
approaches and none crossed a stop bar.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from envs.layout import IntersectionLayout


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


class Measures:
    """One junction's measures: those of the decision interval under way (:attr:`step`), the episode's totals.

    :param layout: the intersection.
    :param due: also measure the vehicles due at the intersection (the waiting and queue rewards).
    """

    def __init__(self, layout: IntersectionLayout, due: bool) -> None:
        self.speed_limit = [ap.speed_limit for ap in layout.approaches]
        self.edges = [ap.edge for ap in layout.approaches]
        self.due = bool(due)
        self.upstream = tuple(layout.upstream_edges) if due else ()
        # where a vehicle waiting to be inserted is due here: its route starts on an approach or upstream of one
        self.due_edges = tuple(dict.fromkeys(self.edges + list(self.upstream))) if due else ()
        self._due_first = set(self.due_edges)
        self._due_index: list[int] = []
        self.reset()

    def reset(self) -> None:
        """Start an episode."""
        self.step = StepMeasures()
        self.total = StepMeasures()
        self.seconds = 0.0
        self.edge_rows: list = [(0, 0, 0.0)] * len(self.edges)  # the last step's (vehicles, halting, mean speed)
        self.standstill_s = 0.0  # seconds since a vehicle last crossed a stop bar while vehicles halted
        self.longest_standstill_s = 0.0  # the episode's longest such stretch
        self._first_edge: dict[str, str | None] = {}  # SUMO 1.9: each waiting vehicle's first route edge

    def place(self, due: list[int]) -> None:
        """Where its due edges are in :attr:`envs.reads.StepReads.due_ids`.

        :param due: their indices, in the order of :attr:`due_edges`.
        """
        self._due_index = list(due)

    def start(self, api: Any) -> None:
        """Start an episode (after every start or reload of SUMO).

        :param api: the libsumo module or a TraCI connection.
        """
        self.reset()
        self._route = api.vehicle.getRoute

    def after_second(self, dt: float, rows: list, served: int, upstream_halting: int, reads: Any) -> None:
        """Add one simulation step.

        :param dt: the step length (s).
        :param rows: the approach edges' ``(vehicles, halting, mean speed)`` after the step.
        :param served: vehicles that crossed a stop bar in the step.
        :param upstream_halting: halting vehicles on the edges upstream of the approaches.
        :param reads: the step's readings (the rarer ones are asked for through it).
        """
        self.edge_rows = rows
        m = self.step
        m.served += served
        waiting, delay, halting = m.waiting_s, m.delay_s, 0
        for (nveh, h, v), limit in zip(rows, self.speed_limit):
            if nveh:
                halting += h
                waiting += h * dt
                lost = nveh * (1.0 - v / limit)
                if lost > 0:
                    delay += lost * dt
        m.waiting_s, m.delay_s = waiting, delay
        if not served and halting:  # vehicles halt, none crossed a stop bar
            self.standstill_s += dt
            if self.standstill_s > self.longest_standstill_s:
                self.longest_standstill_s = self.standstill_s
        else:
            self.standstill_s = 0.0
        if self.due:
            m.due_queue = halting + upstream_halting + self._pending_due_count(reads)
            m.due_waiting_s += m.due_queue * dt
        self.seconds += dt

    def _pending_due_count(self, reads: Any) -> int:
        """Vehicles waiting to be inserted on an approach or an edge upstream of one."""
        value = reads.waiting
        if value == "":  # SUMO 1.9: no count; the waiting vehicles' first route edges
            return sum(1 for vid in reads.get("pending") if self._first(vid) in self._due_first | {None})
        if not int(float(value)):
            return 0
        pending = reads.get("due_pending")
        return sum(pending[i] for i in self._due_index)

    def _first(self, vid: str) -> str | None:
        """The first edge of a vehicle's route (read once per vehicle); ``None`` (counted as due) for a stale id."""
        if vid not in self._first_edge:
            try:
                self._first_edge[vid] = self._route(vid)[0]
            except Exception:  # noqa: BLE001 - a stale id (TraCI keeps the last run's list over a load)
                self._first_edge[vid] = None
        return self._first_edge[vid]

    def queue(self) -> float:
        """Halting vehicles on the approaches after the last step."""
        return float(sum(r[1] for r in self.edge_rows))

    def take(self) -> StepMeasures:
        """The measures since the last call (and add them to the episode totals)."""
        m = self.step
        self.total.delay_s += m.delay_s
        self.total.waiting_s += m.waiting_s
        self.total.served += m.served
        self.total.due_waiting_s += m.due_waiting_s
        self.step = StepMeasures()
        return m

    def episode(self) -> StepMeasures:
        """The episode's totals so far, the decision interval under way included."""
        t, m = self.total, self.step
        return StepMeasures(delay_s=t.delay_s + m.delay_s, waiting_s=t.waiting_s + m.waiting_s,
                            served=t.served + m.served, due_waiting_s=t.due_waiting_s + m.due_waiting_s)
