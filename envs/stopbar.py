"""What actuated control sees, per observed unit: the queue at the stop bar and the vehicles about to reach it.

Per unit (lane group or approach) of a junction, at a decision:

* ``queue``: the vehicles halting (speed < 0.1 m/s, SUMO's halting threshold) on the unit's stretch;
* ``arriving``: the vehicles moving (speed >= 0.1 m/s) within ``near_m`` of the stop bar, the ones a loop
  detector ``near_m`` upstream would have seen or is about to see (actuated control's extension zone).

Three versions of each: ``true_*`` from SUMO (one halting getter per stretch lane; on a lane the stretch covers
in part, and on the lanes that end within ``near_m`` of the stop bar, the positions of a few vehicles found by
bisection and the speeds of those in range); ``probe_*``, the probes that halt or move near the stop bar
divided by rho (what the probes show, scaled); ``estimated_*``, the unit's estimator's own figures where it
keeps them (an estimator with ``stop_bar(near_m)``, such as the trajectory model), else the probe figures.
"""

from __future__ import annotations

from bisect import bisect_left
from typing import Any

import numpy as np

from envs.layout import IntersectionLayout
from envs.sumo import fast_getter

HALTING_MPS = 0.1  # SUMO's halting threshold
STOP_BAR_QUANTITIES = ("queue", "arriving")


class StopBar:
    """The queue and the arrivals near the stop bar of each unit of one junction.

    :param layout: the intersection.
    :param unit_of_group: the unit of each lane group.
    :param n_units: how many units.
    :param near_m: how far upstream of the stop bar a moving vehicle counts as arriving (m).
    """

    def __init__(self, layout: IntersectionLayout, unit_of_group: list[int], n_units: int, near_m: float) -> None:
        self.n = int(n_units)
        self.near_m = float(near_m)
        self._halting_whole: list[tuple[str, int]] = []  # (lane, unit): lanes the stretch covers whole
        self._halting_part: list[tuple[str, float, int]] = []  # (lane, start, unit): lanes it covers past start
        self._near: list[tuple[str, float, int]] = []  # (lane, first position within near_m, unit)
        for ap in layout.approaches:
            for sl in ap.stretch:
                u = unit_of_group[sl.group]
                if sl.start == 0:
                    self._halting_whole.append((sl.lane, u))
                else:
                    self._halting_part.append((sl.lane, sl.start, u))
                if sl.offset < self.near_m:  # the lane's end lies within near_m of the stop bar
                    self._near.append((sl.lane, max(sl.start, sl.offset + sl.length - self.near_m), u))

    def start(self, api: Any) -> None:
        """Prepare the readers (after every start or reload of SUMO).

        :param api: the libsumo module or a TraCI connection.
        """
        self._halting = fast_getter(api, "lane", "getLastStepHaltingNumber")
        self._ids = fast_getter(api, "lane", "getLastStepVehicleIDs")
        self._pos = fast_getter(api, "vehicle", "getLanePosition")
        self._speed = fast_getter(api, "vehicle", "getSpeed")

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """The true queue and arrivals of each unit after the last step."""
        queue, arriving = [0.0] * self.n, [0.0] * self.n
        halting, ids_of, pos, speed = self._halting, self._ids, self._pos, self._speed
        for lane, u in self._halting_whole:
            queue[u] += halting(lane)
        for lane, start, u in self._halting_part:
            ids = ids_of(lane)  # in order of position: the stretch's part is a suffix
            queue[u] += sum(1 for vid in ids[bisect_left(ids, start, key=pos):] if speed(vid) < HALTING_MPS)
        for lane, first, u in self._near:
            ids = ids_of(lane)
            arriving[u] += sum(1 for vid in ids[bisect_left(ids, first, key=pos):] if speed(vid) >= HALTING_MPS)
        return np.array(queue), np.array(arriving)

    def from_probes(self, reports: list[list[tuple[float, float]]], rho: float) -> tuple[np.ndarray, np.ndarray]:
        """The probes' queue and arrivals of each unit, divided by ``rho``.

        :param reports: per unit, its probes' ``(distance to the stop bar (m), speed (m/s))`` now.
        :param rho: the LMP the estimators assume.
        """
        queue, arriving = np.zeros(self.n), np.zeros(self.n)
        near = self.near_m
        for u, unit_reports in enumerate(reports):
            for distance, speed in unit_reports:
                if speed < HALTING_MPS:
                    queue[u] += 1.0
                elif distance <= near:
                    arriving[u] += 1.0
        return queue / rho, arriving / rho

    def estimated(self, estimators: list, probe_queue: np.ndarray, probe_arriving: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Each unit's estimator's queue and arrivals where it keeps them (``stop_bar(near_m)``), else the probes'.

        :param estimators: the units' estimators.
        :param probe_queue: the probes' queue per unit (the fallback).
        :param probe_arriving: the probes' arrivals per unit (the fallback).
        """
        queue, arriving = probe_queue.copy(), probe_arriving.copy()
        for u, est in enumerate(estimators):
            fn = getattr(est, "stop_bar", None)
            if callable(fn):
                queue[u], arriving[u] = fn(self.near_m)
        return queue, arriving

    def zone_capacities(self, units: tuple, jam_spacing_m: float) -> np.ndarray:
        """Vehicles each unit's ``near_m`` zone holds at jam density (the arrivals' normaliser).

        :param units: the units (lane groups or approaches: their ``lanes``).
        :param jam_spacing_m: space per vehicle at jam density (m).
        """
        return np.array([max(len(u.lanes) * self.near_m / jam_spacing_m, 1.0) for u in units])
