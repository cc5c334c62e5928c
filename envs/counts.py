"""What one junction's detectors and lanes count of every vehicle: loop passes, true counts, outgoing lanes.

The environment places SUMO E1 induction loops on the approaches: one at each upstream observer (where the
approach's stretch begins, :attr:`envs.layout.Approach.entries`) and one at the end of every stop-bar lane
(the stop-bar observer); in fusion mode the loops of ``rho_source`` (a middle loop is added for ``middle``) also
give the estimator the counts of all vehicles. A vehicle shows on a loop for one or more consecutive steps; it
passed the loop in the step where it first shows. The loop readings are compared with the last step's as a
whole first: a step in which no loop changed costs no more Python than that comparison.

The true counts are read when asked for (at a decision, or by an observer of every step): one getter per
stretch lane, and on a lane the stretch covers in part (cut by the approach length) the positions of a few of
its vehicles, found by bisection (SUMO keeps a lane's vehicles in order of position, back to front). The
outgoing lanes the links feed: one vehicle-id getter per lane (and, on a lane longer than ``outgoing_m``, a
bisection of its vehicles' positions).
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from typing import Any

import numpy as np

from envs.layout import IntersectionLayout
from envs.sumo import fast_getter

HALTING_MPS = 0.1  # SUMO's halting threshold (as envs.stopbar's)
FUSION_KIND = {"entrance": "ent", "middle": "mid", "exit": "out"}


def loop_detector_ids(layout: IntersectionLayout, kind: str, prefix: str) -> list[list[str]]:
    """Ids of the loops of one kind, per approach: ``in`` at its upstream observers, ``out``, ``mid`` and ``ent``
    on its stop-bar lanes; ``prefix`` starts every id (each junction its own: two junctions' stretches can share
    a lane, cut at different places)."""
    if kind == "in":
        return [[f"{prefix}_in_{lane}" for lane, _pos in ap.entries] for ap in layout.approaches]
    return [[f"{prefix}_{kind}_{lane}" for lane in ap.lanes] for ap in layout.approaches]


def loop_lanes(layout: IntersectionLayout, kind: str) -> list[list[str]]:
    """The lane of each loop of :func:`loop_detector_ids`."""
    if kind == "in":
        return [[lane for lane, _pos in ap.entries] for ap in layout.approaches]
    return [list(ap.lanes) for ap in layout.approaches]


def loop_detectors_xml(layout: IntersectionLayout, fusion: str | None, prefix: str) -> list[str]:
    """The ``inductionLoop`` elements of one junction: at the upstream observers and the stop bars.

    In fusion mode a loop is added at the middle of each stop-bar lane (``middle``) or 10 m past
    its start (``entrance``: past where vehicles departing on the approach appear, so that it counts
    them as a real loop near the entrance would); ``exit`` reuses the stop-bar loops.

    :param layout: the intersection.
    :param fusion: ``None``, ``entrance``, ``middle`` or ``exit``.
    :param prefix: the loops' id prefix (:func:`loop_detector_ids`).
    """
    lines = []
    for ap in layout.approaches:
        for lane, pos in ap.entries:
            lines.append(f'<inductionLoop id="{prefix}_in_{lane}" lane="{lane}" pos="{pos:.2f}" period="100000" '
                         'freq="100000" file="NUL"/>')
    kinds = ["out"] + ([FUSION_KIND[fusion]] if fusion in ("entrance", "middle") else [])
    for kind in kinds:
        for ids, ap in zip(loop_detector_ids(layout, kind, prefix), layout.approaches):
            for det, lane, length in zip(ids, ap.lanes, ap.lane_lengths):
                pos = {"out": length, "mid": length / 2, "ent": min(10.0, length / 4)}[kind]
                lines.append(f'<inductionLoop id="{det}" lane="{lane}" pos="{pos:.2f}" period="100000" freq="100000" file="NUL"/>')
    return lines


def loops_file_text(parts: list[list[str]]) -> str:
    """One additional file of the loops of several junctions (each junction's ids have its own prefix).

    A loop id given twice keeps its first definition: where two approaches of one junction reach the same lane
    (RESCO's ingolstadt21), cut at different places, the junction reads that lane's one loop for both (its ids
    are the same; :func:`loop_detector_ids`).

    :param parts: the junctions' loops (:func:`loop_detectors_xml`).
    """
    lines: dict[str, str] = {}
    for part in parts:
        for line in part:
            lines.setdefault(line.split('id="', 1)[1].split('"', 1)[0], line)
    return "<additional>\n" + "".join(f"  {line}\n" for line in lines.values()) + "</additional>\n"


class Counts:
    """One junction's loops, stretch lanes and outgoing lanes: what they count of every vehicle.

    :param layout: the intersection.
    :param fusion: ``None``, or where the estimator's loop counts come from (``entrance``, ``middle`` or ``exit``).
    :param lane_units: the estimators are one per lane group (else one per approach).
    :param outgoing_m: how far downstream of the stop bar the outgoing lanes are read (m, from each lane's start).
    :param prefix: the id prefix of its loops (:func:`loop_detector_ids`).
    """

    def __init__(self, layout: IntersectionLayout, fusion: str | None, lane_units: bool, outgoing_m: float,
                 prefix: str) -> None:
        self.layout = layout
        self.n = len(layout.approaches)
        self.n_groups = len(layout.lane_groups)
        self.fusion = fusion
        self.prefix = prefix
        self.unit_of_group = [g if lane_units else grp.approach for g, grp in enumerate(layout.lane_groups)]
        self.approach_of_group = [grp.approach for grp in layout.lane_groups]
        group_of = layout.group_of_lane
        fusion_kind = FUSION_KIND[fusion] if fusion in ("entrance", "middle") else None
        # loop id -> (kind, approach, group): kind 0 upstream observer, 1 stop bar, 2 fusion-only loop
        loops: dict[str, tuple[int, int, int]] = {}
        lane_of: dict[str, str] = {}
        for kind, name in ((0, "in"), (1, "out"), (2, fusion_kind)):
            if name is None:
                continue
            for i, (ids, lanes) in enumerate(zip(loop_detector_ids(layout, name, prefix), loop_lanes(layout, name))):
                for det, lane in zip(ids, lanes):
                    loops[det] = (kind, i, group_of[lane])
                    lane_of.setdefault(det, lane)
        self.loop_ids = list(loops)
        self._loop_meta = list(loops.values())
        self.loop_lanes = [lane_of[det] for det in self.loop_ids]
        self._fusion_kind = {None: -1, "exit": 1}.get(fusion, 2)
        # the true counts: the stretch lanes it covers whole, (lane, group); those it covers in part, (lane, start, group)
        self._truth_whole = [(sl.lane, sl.group) for ap in layout.approaches for sl in ap.stretch if sl.start == 0]
        self._truth_part = [(sl.lane, sl.start, sl.group) for ap in layout.approaches for sl in ap.stretch if sl.start > 0]
        # the outgoing lanes, read from their start up to outgoing_m: (lane, cut or None when read whole)
        self.out_lanes = [(lane, None if length <= outgoing_m + 1e-9 else float(outgoing_m))
                          for lane, length in layout.out_lanes]
        self.reset()

    def loops_xml(self) -> list[str]:
        """Its loops' ``inductionLoop`` elements (:func:`loop_detectors_xml`)."""
        return loop_detectors_xml(self.layout, self.fusion, self.prefix)

    def reset(self) -> None:
        """Start an episode."""
        self.served = 0  # vehicles that crossed a stop bar this episode
        self.crossed = [0] * self.n_groups  # vehicles that crossed each group's stop bar since take_crossings()
        self.arrived = [0] * self.n_groups  # vehicles that passed each group's upstream loops since take_crossings()
        self._loop_prev: list = [()] * len(self.loop_ids)  # the last step's vehicle ids, per loop
        self._lane_truth: np.ndarray | None = None
        self._outgoing: tuple[np.ndarray, np.ndarray] | None = None
        self._outgoing_halting: tuple[np.ndarray, np.ndarray] | None = None

    def start(self, api: Any) -> None:
        """Prepare the readers (after every start or reload of SUMO) and start an episode.

        :param api: the libsumo module or a TraCI connection.
        """
        self.reset()
        self._lane_number = fast_getter(api, "lane", "getLastStepVehicleNumber")
        self._lane_ids = fast_getter(api, "lane", "getLastStepVehicleIDs")
        self._lane_pos = fast_getter(api, "vehicle", "getLanePosition")
        self._speed = fast_getter(api, "vehicle", "getSpeed")

    def passes(self, now: list) -> list[tuple[int, int, int, str]]:
        """The new passes of a step from the loops' vehicle ids (in the order of :attr:`loop_ids`): counted, and
        returned as ``(kind, approach, group, vehicle)`` in the loops' order.

        :param now: each loop's vehicle ids after the step.
        """
        self._lane_truth = None
        self._outgoing = None
        self._outgoing_halting = None
        prev = self._loop_prev
        if now == prev:  # every loop empty, or showing the vehicles it showed the step before
            return []
        self._loop_prev = now
        out = []
        meta = self._loop_meta
        for j, ids in enumerate(now):
            before = prev[j]
            if ids == before:
                continue
            kind, i, g = meta[j]
            for vid in ids:
                if vid in before:
                    continue
                if kind == 1:  # stop bar
                    self.served += 1
                    self.crossed[g] += 1
                elif kind == 0:  # upstream observer
                    self.arrived[g] += 1
                out.append((kind, i, g, vid))
        return out

    def fusion_counts(self, passes: list[tuple[int, int, int, str]], probes: set[str]) -> dict[int, list[int]]:
        """Fusion mode: per unit, the vehicles and probes that passed the estimator's loops in the step.

        :param passes: the step's passes (:meth:`passes`).
        :param probes: the probes.
        """
        out: dict[int, list[int]] = {}
        kind, unit_of = self._fusion_kind, self.unit_of_group
        for k, _i, g, vid in passes:
            if k == kind:
                c = out.setdefault(unit_of[g], [0, 0])
                c[0] += 1
                c[1] += vid in probes
        return out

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
                ids = self._lane_ids(lane)  # back to front: SUMO keeps a lane's vehicles in order of position
                out[g] += len(ids) - bisect_left(ids, start, key=pos)
            self._lane_truth = out
        return self._lane_truth.copy()

    @property
    def counts(self) -> np.ndarray:
        """Vehicles on each approach's stretch after the last step (a fresh array)."""
        return self.approach_sums(self.lane_counts)

    def approach_sums(self, per_group: np.ndarray) -> np.ndarray:
        """Each approach's sum of a per-lane-group array (a fresh float array), added up in group order from 0.0
        (as ``np.bincount`` would; a Python loop costs less on arrays this small)."""
        out = [0.0] * self.n
        for a, value in zip(self.approach_of_group, per_group.tolist()):
            out[a] += value
        return np.array(out)

    def outgoing(self, probes: set[str]) -> tuple[np.ndarray, np.ndarray]:
        """Vehicles, and probes among them, on each outgoing lane (:attr:`IntersectionLayout.out_lanes`) after the
        last step, from the lane's start up to ``outgoing_m`` (fresh arrays).

        :param probes: the probes.
        """
        if self._outgoing is None:
            n = len(self.out_lanes)
            true, probe = np.zeros(n), np.zeros(n)
            ids_of, pos = self._lane_ids, self._lane_pos
            for k, (lane, cut) in enumerate(self.out_lanes):
                ids = ids_of(lane)
                if cut is not None:  # the vehicles up to the cut: a prefix, the lane's vehicles being in order
                    ids = ids[:bisect_right(ids, cut, key=pos)]
                true[k] = len(ids)
                probe[k] = len(probes.intersection(ids))
            self._outgoing = (true, probe)
        return self._outgoing[0].copy(), self._outgoing[1].copy()

    def outgoing_halting(self, probes: set[str]) -> tuple[np.ndarray, np.ndarray]:
        """Vehicles halting (below SUMO's 0.1 m/s), and probes among them, on each outgoing lane after the last
        step, over the part :meth:`outgoing` reads (fresh arrays): the queue downstream of the links, max
        pressure's downstream term. Read only when asked (the speeds of the vehicles on the outgoing lanes).

        :param probes: the probes.
        """
        if self._outgoing_halting is None:
            n = len(self.out_lanes)
            true, probe = np.zeros(n), np.zeros(n)
            ids_of, pos, speed = self._lane_ids, self._lane_pos, self._speed
            for k, (lane, cut) in enumerate(self.out_lanes):
                ids = ids_of(lane)
                if cut is not None:
                    ids = ids[:bisect_right(ids, cut, key=pos)]
                halted = [vid for vid in ids if speed(vid) < HALTING_MPS]
                true[k] = len(halted)
                probe[k] = len(probes.intersection(halted))
            self._outgoing_halting = (true, probe)
        return self._outgoing_halting[0].copy(), self._outgoing_halting[1].copy()

    def take_crossings(self) -> tuple[list[int], list[int]]:
        """Per lane group, since the last call: vehicles that crossed its stop bar, vehicles that passed its
        upstream loops."""
        out = self.crossed, self.arrived
        self.crossed = [0] * self.n_groups
        self.arrived = [0] * self.n_groups
        return out
