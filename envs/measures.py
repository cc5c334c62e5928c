"""What one junction's traffic costs, integrated every simulated second: delay, waiting, standstill, due waiting.

From the approach edges (vehicles, halting vehicles, mean speed, read by :class:`envs.reads.StepReads`): the
vehicle-seconds of delay, sum of (1 - v / v_limit) * dt, and of waiting (halting: speed < 0.1 m/s). For the
waiting and queue rewards also the vehicles *due* at the intersection: halting on an approach or on an edge
upstream of one (back through unsignalized junctions, :attr:`envs.layout.IntersectionLayout.upstream_edges`),
or waiting to be inserted onto one: SUMO's count of the vehicles waiting to be inserted, less those whose route
starts away from the intersection (a loaded vehicle whose route starts elsewhere is remembered until it
departs, and only while there is one are the waiting vehicles' ids read: a backlog of hundreds costs a getter a
step, not a list of ids). And the *standstill*: the seconds in which vehicles halted on the approaches and none
crossed a stop bar.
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
        self._due_first_edges = set(self.edges) | set(self.upstream)
        self.reset()

    def reset(self) -> None:
        """Start an episode."""
        self.step = StepMeasures()
        self.total = StepMeasures()
        self.seconds = 0.0
        self.edge_rows: list = [(0, 0, 0.0)] * len(self.edges)  # the last step's (vehicles, halting, mean speed)
        self.standstill_s = 0.0  # seconds since a vehicle last crossed a stop bar while vehicles halted
        self.longest_standstill_s = 0.0  # the episode's longest such stretch
        self._not_due_loaded: set[str] = set()  # loaded, not departed, and their route starts away from here

    def start(self, reads: Any) -> None:
        """Start an episode (after every start or reload of SUMO, once the readings have started).

        :param reads: the simulation's :class:`envs.reads.StepReads`.
        """
        self.reset()
        if self.due:  # the first route chunk is loaded at the start, before any step reports it
            self._note_loaded(reads.loaded_at_start)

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
            loaded = reads.get("loaded")
            if loaded:
                self._note_loaded(loaded)
            if reads.departed and self._not_due_loaded:
                self._not_due_loaded.difference_update(reads.departed)
            m.due_queue = halting + upstream_halting + self._pending_due_count(reads)
            m.due_waiting_s += m.due_queue * dt
        self.seconds += dt

    def _note_loaded(self, loaded: list[tuple[str, str | None]]) -> None:
        """Remember the loaded vehicles whose route starts away from the intersection (not due here).

        :param loaded: ``(vehicle, first edge of its route)`` each (``None``: a stale id, left out).
        """
        due_first = self._due_first_edges
        for vid, first in loaded:
            if first is not None and first not in due_first:
                self._not_due_loaded.add(vid)

    def _pending_due_count(self, reads: Any) -> int:
        """Vehicles waiting to be inserted on an approach or an edge upstream of one."""
        value = reads.waiting
        waiting = int(float(value)) if value != "" else len(reads.get("pending"))  # "": SUMO 1.9 has none
        if not waiting or not self._not_due_loaded:
            return waiting
        return waiting - len(self._not_due_loaded.intersection(reads.get("pending")))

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
