"""An evaluation's figures, typed: each signal's and the network-wide figures of an episode, and the means with 95%
confidence intervals over episodes; ``as_dict()`` gives the JSON the commands print and the sweep store keeps.

Figures per episode, from the environment's typed episode summary (:class:`envs.results.EpisodeSummary`): the
mean delay per vehicle over every vehicle due in the episode (``mean_delay_s``: a controller that never serves a
movement cannot hide the vehicles it keeps waiting; RESCO's definition on a network, a trip's timeLoss plus its
departure delay, the unfinished ones included), the same over completed trips only (SUMO's mean timeLoss), mean
travel time of the completed trips, the completed trips, the vehicles still waiting at the end (in the network
or not yet inserted), the share of probes and, with the env's ``tripinfo`` (RESCO's scenarios), RESCO's delay
(``resco_delay_s``; NaN otherwise); per signal, the vehicle-seconds of delay on its approaches per vehicle that
crossed its stop bars (``delay_per_served_s``), its time-averaged queue (halting vehicles on its approaches),
its throughput (vehicles that crossed its stop bars) and its longest standstill.

One intersection's figures (:meth:`EpisodeFigures.as_dict`) are those network-wide with its signal's queue,
throughput and standstill; a network's (:meth:`EpisodeFigures.network_dict`) count the completed trips as the
throughput and add the per-signal breakdown. Over episodes, each is the mean with a 95% confidence interval from
the t distribution (:class:`Evaluation`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from envs.results import EpisodeSummary, JunctionSummary
from train.stats import mean_ci

METRICS = ("mean_delay_s", "mean_delay_completed_s", "mean_travel_time_s", "mean_queue_veh", "throughput_veh",
           "unfinished_veh", "resco_delay_s")  # one intersection's, each with its interval
NETWORK_METRICS = ("mean_delay_s", "mean_delay_completed_s", "mean_travel_time_s", "throughput_veh", "unfinished_veh",
                   "resco_delay_s")  # a network's (throughput: completed trips)
SIGNAL_METRICS = ("delay_per_served_s", "mean_queue_veh", "throughput_veh")  # a network's per signal
STANDSTILL_S = 300.0  # an episode with a longer standstill (no stop-bar crossing while vehicles halt) is counted


@dataclass(frozen=True)
class SignalFigures:
    """One signal's figures of an episode.

    :param delay_per_served_s: vehicle-seconds of delay on its approaches per vehicle that crossed its stop bars
        (NaN when none did).
    :param mean_queue_veh: halting vehicles on its approaches, time-averaged.
    :param throughput_veh: vehicles that crossed its stop bars.
    :param longest_standstill_s: the longest stretch in which vehicles halted on its approaches and none crossed a
        stop bar.
    """

    delay_per_served_s: float
    mean_queue_veh: float
    throughput_veh: float
    longest_standstill_s: float

    @classmethod
    def of(cls, junction: JunctionSummary) -> SignalFigures:
        """The figures of a junction's episode summary."""
        served = junction.throughput_veh
        return cls(delay_per_served_s=junction.total_delay_s / served if served else math.nan,
                   mean_queue_veh=float(junction.mean_queue_veh), throughput_veh=float(served),
                   longest_standstill_s=float(junction.longest_standstill_s))


@dataclass(frozen=True)
class Trace:
    """One signal's counts at every decision of an episode (per approach).

    :param time: the decision's simulation time (s).
    :param true_counts: the true counts.
    :param estimated_counts: the estimated counts.
    """

    time: list[float]
    true_counts: list[list[float]]
    estimated_counts: list[list[float]]


@dataclass(frozen=True)
class EpisodeFigures:
    """An episode's figures: network-wide, and per signal (by signal id, in the env's agent order).

    :param seed: its reset seed.
    :param mean_delay_s: mean delay of every vehicle of the episode (the unfinished ones included).
    :param mean_delay_completed_s: SUMO's mean timeLoss of the completed trips.
    :param mean_travel_time_s: their mean travel time.
    :param completed_trips: trips completed (NaN on a SUMO without trip statistics).
    :param unfinished_veh: vehicles in the network or waiting to be inserted at the end.
    :param resco_delay_s: RESCO's delay from SUMO's tripinfo (NaN without the env's ``tripinfo``).
    :param probe_share: share of probes among the vehicles that departed.
    :param signals: each signal's figures.
    :param traces: each signal's counts at every decision, when traced.
    """

    seed: int
    mean_delay_s: float
    mean_delay_completed_s: float
    mean_travel_time_s: float
    completed_trips: float
    unfinished_veh: float
    resco_delay_s: float
    probe_share: float
    signals: dict[str, SignalFigures]
    traces: dict[str, Trace] | None = None

    @classmethod
    def of(cls, summary: EpisodeSummary, seed: int, traces: dict[str, Trace] | None = None) -> EpisodeFigures:
        """The figures of an episode's summary.

        :param summary: the env's summary after the episode's last step (with RESCO's delay where measured).
        :param seed: its reset seed.
        :param traces: the signals' traces, if recorded.
        """
        return cls(seed=int(seed), mean_delay_s=float(summary.mean_delay_all_s),
                   mean_delay_completed_s=float(summary.mean_delay_s),
                   mean_travel_time_s=float(summary.mean_travel_time_s),
                   completed_trips=float(summary.completed_trips),
                   unfinished_veh=float(summary.vehicles_in_network + summary.vehicles_waiting_to_depart),
                   resco_delay_s=math.nan if summary.resco_delay_s is None else float(summary.resco_delay_s),
                   probe_share=float(summary.probe_share),
                   signals={tls: SignalFigures.of(j) for tls, j in summary.junctions.items()}, traces=traces)

    def as_dict(self) -> dict[str, Any]:
        """One intersection's figures: the network-wide ones with its signal's ``mean_queue_veh``,
        ``throughput_veh`` (stop-bar crossings) and ``longest_standstill_s``, then ``seed`` and, when traced, its
        ``time``, ``true_counts`` and ``estimated_counts``.

        :raises ValueError: the episode had several signals (:meth:`network_dict`).
        """
        if len(self.signals) != 1:
            raise ValueError(f"one signal's figures: this episode has {len(self.signals)} signals (network_dict)")
        ((tls, signal),) = self.signals.items()
        out: dict[str, Any] = {
            "mean_delay_s": self.mean_delay_s, "mean_delay_completed_s": self.mean_delay_completed_s,
            "mean_travel_time_s": self.mean_travel_time_s, "mean_queue_veh": signal.mean_queue_veh,
            "throughput_veh": signal.throughput_veh, "unfinished_veh": self.unfinished_veh,
            "resco_delay_s": self.resco_delay_s, "completed_trips": self.completed_trips,
            "probe_share": self.probe_share, "longest_standstill_s": signal.longest_standstill_s, "seed": self.seed}
        if self.traces is not None:
            trace = self.traces[tls]
            out.update(time=trace.time, true_counts=trace.true_counts, estimated_counts=trace.estimated_counts)
        return out

    def network_dict(self) -> dict[str, Any]:
        """A network's figures: the network-wide ones, ``throughput_veh`` the completed trips, and ``signals``,
        each signal's ``delay_per_served_s``, ``mean_queue_veh`` and ``throughput_veh``."""
        return {"mean_delay_s": self.mean_delay_s, "mean_delay_completed_s": self.mean_delay_completed_s,
                "mean_travel_time_s": self.mean_travel_time_s, "throughput_veh": self.completed_trips,
                "unfinished_veh": self.unfinished_veh, "resco_delay_s": self.resco_delay_s,
                "probe_share": self.probe_share,
                "signals": {tls: {k: getattr(s, k) for k in SIGNAL_METRICS} for tls, s in self.signals.items()},
                "seed": self.seed}


def with_intervals(out: dict[str, Any], rows: list[dict[str, Any]], keys: tuple[str, ...]) -> None:
    """``out[key]``, ``out[key + "_ci_low"]`` and ``out[key + "_ci_high"]``: the mean over ``rows`` of each key and its
    95% interval."""
    for key in keys:
        m, lo, hi = mean_ci([r[key] for r in rows])
        out[key], out[f"{key}_ci_low"], out[f"{key}_ci_high"] = m, lo, hi


@dataclass(frozen=True)
class Evaluation:
    """The figures of K episodes of one controller (or one per signal).

    :param episodes: each episode's figures, in seed order.
    :param network: they ran on the network env: :meth:`as_dict` reports the network's figures with the
        per-signal breakdown (:meth:`EpisodeFigures.network_dict`), else one intersection's.
    """

    episodes: tuple[EpisodeFigures, ...]
    network: bool = False

    def as_dict(self) -> dict[str, Any]:
        """Means and 95% confidence intervals over the episodes.

        One intersection: each of :data:`METRICS`, ``<metric>_ci_low`` and ``<metric>_ci_high``, ``episodes`` (the
        count), ``seeds``, ``per_episode`` (those and ``completed_trips``, ``probe_share``,
        ``longest_standstill_s``), and ``standstill_episodes``: the episodes whose longest standstill passed
        :data:`STANDSTILL_S`, a junction deadlocked or an approach starved. A network: each of
        :data:`NETWORK_METRICS` the same way, ``signals`` (per signal each of :data:`SIGNAL_METRICS` the same
        way), ``episodes``, ``seeds`` and ``per_episode`` (the network's figures and ``probe_share``).
        """
        out: dict[str, Any] = {}
        if self.network:
            rows = [e.network_dict() for e in self.episodes]
            with_intervals(out, rows, NETWORK_METRICS)
            signals: dict[str, dict[str, float]] = {}
            for tls in rows[0]["signals"]:
                signals[tls] = {}
                with_intervals(signals[tls], [r["signals"][tls] for r in rows], SIGNAL_METRICS)
            out["signals"] = signals
            per_episode = NETWORK_METRICS + ("probe_share",)
        else:
            rows = [e.as_dict() for e in self.episodes]
            with_intervals(out, rows, METRICS)
            per_episode = METRICS + ("completed_trips", "probe_share", "longest_standstill_s")
        out["episodes"] = len(rows)
        out["seeds"] = [r["seed"] for r in rows]
        out["per_episode"] = {key: [r[key] for r in rows] for key in per_episode}
        if not self.network:
            out["standstill_episodes"] = sum(1 for r in rows if r["longest_standstill_s"] > STANDSTILL_S)
        return out
