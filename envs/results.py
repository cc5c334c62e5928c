"""What the environments return besides the observation, as typed records: a decision's info and an episode's
summary. Gymnasium and PettingZoo hand ``info`` on as a dict, and JSON needs dicts: each record's ``as_dict()``
gives that form (the keys of 0.2.0's dicts, in their order)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np


@dataclass(frozen=True)
class StepInfo:
    """One junction's info at a decision (docs/env.md lists what each field means).

    Counts are per approach (``true_counts``, ``estimated_counts``, ``probe_counts``) or per lane group
    (``*_lane_counts``); ``outgoing_counts``, ``departures`` and ``arrivals`` are per observed unit in the
    observation's mode (the truth with ``observation="true"``, the probes' scaled by 1 / rho otherwise), beside
    their ``true_``/``detector_`` (every vehicle) and ``probe_`` versions; ``stop_bar``, when the queue and the
    arrivals near the stop bar are observed (:mod:`envs.stopbar`), those per unit by name.
    """

    true_counts: np.ndarray
    estimated_counts: np.ndarray
    probe_counts: np.ndarray
    true_lane_counts: np.ndarray
    probe_lane_counts: np.ndarray
    probe_share: float
    delay_s: float
    waiting_time_s: float
    queue_veh: float
    served_veh: int
    phase: int
    in_transition: bool
    sim_time: float
    estimated_lane_counts: np.ndarray | None
    true_outgoing_counts: np.ndarray
    probe_outgoing_counts: np.ndarray
    outgoing_counts: np.ndarray
    detector_departures: np.ndarray
    probe_departures: np.ndarray
    departures: np.ndarray
    detector_arrivals: np.ndarray
    probe_arrivals: np.ndarray
    arrivals: np.ndarray
    stop_bar: dict[str, np.ndarray] | None = None
    estimated_count_var: np.ndarray | None = None
    estimated_lane_count_var: np.ndarray | None = None

    def as_dict(self) -> dict[str, Any]:
        """The env's ``info`` dict (``estimated_lane_counts`` only with lane groups; the stop bar's ``queue``,
        ``arriving`` and their ``true_``, ``estimated_``, ``probe_`` versions only when observed)."""
        out = {f: getattr(self, f) for f in _STEP_FIELDS}
        for name in ("estimated_lane_counts", "estimated_count_var", "estimated_lane_count_var"):
            if out[name] is None:
                del out[name]
        if self.stop_bar is not None:
            out.update(self.stop_bar)
        return out


_STEP_FIELDS = tuple(f.name for f in fields(StepInfo) if f.name != "stop_bar")


@dataclass(frozen=True)
class NetworkTotals:
    """The simulation's totals after a decision (the network env's ``info[agent]["network"]``).

    :param vehicles: vehicles in the network.
    :param waiting_to_depart: vehicles waiting to be inserted.
    :param completed_trips: trips completed this episode.
    :param delay_s: vehicle-seconds of delay on every junction's approaches in the interval.
    :param waiting_time_s: vehicle-seconds of halting there.
    :param served_veh: vehicles that crossed a stop bar.
    :param queue_veh: halting vehicles on the approaches now.
    :param true_count: vehicles on the approaches' stretches now.
    :param sim_time: the time (s).
    """

    vehicles: int
    waiting_to_depart: int
    completed_trips: int
    delay_s: float
    waiting_time_s: float
    served_veh: int
    queue_veh: float
    true_count: float
    sim_time: float

    def as_dict(self) -> dict[str, Any]:
        return {f: getattr(self, f) for f in _TOTAL_FIELDS}


_TOTAL_FIELDS = tuple(f.name for f in fields(NetworkTotals))


@dataclass(frozen=True)
class JunctionSummary:
    """One junction's measures of an episode.

    :param total_delay_s: vehicle-seconds of delay on its approaches, every vehicle included.
    :param total_waiting_s: vehicle-seconds of halting there.
    :param mean_queue_veh: halting vehicles on its approaches, time-averaged.
    :param throughput_veh: vehicles that crossed its stop bars.
    :param due_waiting_s: vehicle-seconds waited by the vehicles due at it (the waiting reward's sum, with the
        ``waiting`` or ``queue`` reward).
    :param longest_standstill_s: the longest stretch of seconds in which vehicles halted on its approaches and
        none crossed a stop bar.
    """

    total_delay_s: float
    total_waiting_s: float
    mean_queue_veh: float
    throughput_veh: int
    due_waiting_s: float
    longest_standstill_s: float

    def as_dict(self) -> dict[str, Any]:
        return {f: getattr(self, f) for f in _JUNCTION_FIELDS}


_JUNCTION_FIELDS = tuple(f.name for f in fields(JunctionSummary))


@dataclass(frozen=True)
class EpisodeSummary:
    """An episode's measures so far: the simulation's (SUMO's trip statistics, the vehicles left) and each
    junction's (:class:`JunctionSummary`). Means over no vehicle are NaN.

    :param mean_delay_s: SUMO's timeLoss, mean over completed trips.
    :param mean_travel_time_s: their mean duration.
    :param mean_waiting_time_s: their mean waiting time.
    :param mean_depart_delay_s: their mean departure delay.
    :param completed_trips: trips completed (NaN on a SUMO without trip statistics, 1.9).
    :param mean_delay_all_s: the mean delay of every vehicle of the episode: a completed trip's timeLoss plus its
        departure delay, a vehicle still in the network its time loss and departure delay so far, a vehicle not
        yet inserted its departure delay so far.
    :param unfinished_veh: the vehicles not finished (in the network or not yet inserted).
    :param unfinished_delay_s: their summed delay.
    :param undeparted_veh: the vehicles not yet inserted.
    :param undeparted_delay_s: their summed departure delay.
    :param vehicles_in_network: vehicles in the network.
    :param vehicles_waiting_to_depart: vehicles waiting to be inserted.
    :param probe_share: share of probes among the vehicles that departed.
    :param sim_seconds: simulated seconds.
    :param junctions: each junction's measures, by signal id.
    :param resco_delay_s: with ``tripinfo``, after the episode's end: RESCO's delay.
    :param tripinfo_delay_s: the mean over the tripinfo entries alone.
    :param tripinfo_entries: how many entries the tripinfo file has.
    """

    mean_delay_s: float
    mean_travel_time_s: float
    mean_waiting_time_s: float
    mean_depart_delay_s: float
    completed_trips: float
    mean_delay_all_s: float
    unfinished_veh: int
    unfinished_delay_s: float
    undeparted_veh: int
    undeparted_delay_s: float
    vehicles_in_network: int
    vehicles_waiting_to_depart: int
    probe_share: float
    sim_seconds: float
    junctions: dict[str, JunctionSummary]
    resco_delay_s: float | None = None
    tripinfo_delay_s: float | None = None
    tripinfo_entries: int | None = None

    def _head(self) -> dict[str, Any]:
        return {"mean_delay_s": self.mean_delay_s, "mean_travel_time_s": self.mean_travel_time_s,
                "mean_waiting_time_s": self.mean_waiting_time_s, "mean_depart_delay_s": self.mean_depart_delay_s,
                "completed_trips": self.completed_trips, "mean_delay_all_s": self.mean_delay_all_s,
                "unfinished_veh": self.unfinished_veh, "unfinished_delay_s": self.unfinished_delay_s,
                "undeparted_veh": self.undeparted_veh, "undeparted_delay_s": self.undeparted_delay_s}

    def _tail(self) -> dict[str, Any]:
        if self.resco_delay_s is None:
            return {}
        return {"resco_delay_s": self.resco_delay_s, "tripinfo_delay_s": self.tripinfo_delay_s,
                "tripinfo_entries": self.tripinfo_entries}

    def as_dict(self) -> dict[str, Any]:
        """One junction's episode summary, as the single-intersection env's ``info["episode_summary"]``."""
        (junction,) = self.junctions.values()
        return {**self._head(), "mean_queue_veh": junction.mean_queue_veh, "throughput_veh": junction.throughput_veh,
                "total_delay_s": junction.total_delay_s, "total_waiting_s": junction.total_waiting_s,
                "due_waiting_s": junction.due_waiting_s, "vehicles_in_network": self.vehicles_in_network,
                "vehicles_waiting_to_depart": self.vehicles_waiting_to_depart, "probe_share": self.probe_share,
                "sim_seconds": self.sim_seconds, "longest_standstill_s": junction.longest_standstill_s,
                **self._tail()}

    def network_dict(self) -> dict[str, Any]:
        """The network env's episode summary: the junctions' totals summed, the longest standstill the longest of
        any junction, and ``signals``, each junction's measures."""
        js = list(self.junctions.values())
        return {**self._head(), "throughput_veh": int(sum(j.throughput_veh for j in js)),
                "total_delay_s": float(sum(j.total_delay_s for j in js)),
                "total_waiting_s": float(sum(j.total_waiting_s for j in js)),
                "due_waiting_s": float(sum(j.due_waiting_s for j in js)),
                "vehicles_in_network": self.vehicles_in_network,
                "vehicles_waiting_to_depart": self.vehicles_waiting_to_depart, "probe_share": self.probe_share,
                "sim_seconds": self.sim_seconds,
                "longest_standstill_s": max(j.longest_standstill_s for j in js),
                **self._tail(),
                "signals": {tls: j.as_dict() for tls, j in self.junctions.items()}}
