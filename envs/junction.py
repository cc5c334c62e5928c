"""One signal of the simulation: everything the environments do for one intersection.

A :class:`Junction` owns one signal's layout (:func:`envs.layout.read_layout`), its
:class:`envs.signal.TrafficSignal`, what its detectors and lanes count (:class:`envs.counts.Counts`), its
probes (:class:`envs.probes.ProbeTracker`) and the estimators they feed (:class:`envs.probes.ProbeFeed`), its
measures (:class:`envs.measures.Measures`), and what a controller gets of it: the observation, the reward, the
info (:class:`envs.results.StepInfo`) and the static facts (``approach_ids``, ``jam_capacities``,
``unit_movements``, ``green_states``, ``timing`` ...). The simulation around it (:class:`envs.core.Core`) owns
SUMO, the clock and the probe draws, and hands each junction the readings of every simulated second
(:meth:`Junction.after_second`).

The single-intersection env is one junction; the network env one per signal, so a policy trained on one
intersection runs on every signal of a network of the same layout, and the controllers of :mod:`agents` are
reset with a junction (``controller.reset(junction)``: its ``unwrapped`` is itself, as an env's is the env).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

from envs.config import EnvConfig
from envs.counts import Counts
from envs.demand import Demand
from envs.estimator import Estimator
from envs.facts import JunctionFacts
from envs.feed import ProbeFeed
from envs.layout import DISCHARGING, Approach, IntersectionLayout, LaneGroup
from envs.measures import Measures, StepMeasures
from envs.probes import ProbeDraws, ProbeTracker
from envs.reads import StepReads, Take
from envs.results import JunctionSummary, StepInfo
from envs.signal import OBS_COUNT_HIGH, TrafficSignal, scaled
from envs.stopbar import StopBar
from envs.sumo import fast_getter
from estimation.checks import InputError
from estimation.models import check_config

SHORT_MOVEMENTS = {"through": "T", "left": "L", "right": "R", "uturn": "U"}


class Junction(JunctionFacts):
    """One signal: its layout, signal, counts, probes, estimators and measures; its observation, reward and info.

    :param layout: the intersection.
    :param config: the environment's configuration.
    :param draws: the simulation's probe draws.
    :param demand: the demand on its approaches where the scenario knows it (the default intersection and
        arterial), else ``None``.
    """

    def __init__(self, layout: IntersectionLayout, config: EnvConfig, draws: ProbeDraws,
                 demand: Demand | None = None) -> None:
        self.layout = layout
        self.config = config
        self.tls_id = layout.tls_id
        self.lane_groups: tuple[LaneGroup, ...] = layout.lane_groups
        self._demand = demand
        lane = config.granularity == "lane"
        self._lane_units = lane
        # the units counted: one estimator and one observed count each
        self.units: tuple[LaneGroup | Approach, ...] = self.lane_groups if lane else layout.approaches
        group_links = layout.group_links
        if lane:
            self._unit_links = group_links
        else:
            self._unit_links = tuple(tuple(i for g, links in enumerate(group_links) if self.lane_groups[g].approach == a
                                           for i in links) for a in range(len(layout.approaches)))
        filter_config = config.filter_config
        if filter_config.cycle_s is None:  # the cycle a controller knows: its network program's
            cycle = sum(p.duration for p in layout.program)
            filter_config = replace(filter_config, cycle_s=cycle if cycle > 0 else None)
            check_config(filter_config)  # the improved model's green bound depends on the cycle
        self.filter_config = filter_config
        self._filter_config = filter_config  # the configured one (set_lmp changes rho for an episode)
        self.fusion = None if filter_config.rho_source == "fixed" else filter_config.rho_source
        self.signal = TrafficSignal(layout, config.signal_control, config.min_green, config.max_green,
                                    config.yellow_time, config.all_red_time, program=config.sumo_program,
                                    jam_capacities=[u.jam_capacity for u in self.units])
        self.draws = draws
        self.counts = Counts(layout, self.fusion, lane, config.approach_length_m, prefix=f"pc_{layout.tls_id}")
        self.tracker = ProbeTracker(layout, lane, draws)
        self.measures = Measures(layout, due=config.reward != "pressure")
        self.n_approaches = len(layout.approaches)
        self.action_space = spaces.Discrete(self.signal.n_greens)
        # the queue and the arrivals near the stop bar, when observed
        self.stop_bar = StopBar(layout, self.counts.unit_of_group, len(self.units), config.near_m) \
            if config.stop_bar else None
        self._norms = {"counts": [float(u.jam_capacity) for u in self.units],
                       "queue": [float(u.jam_capacity) for u in self.units],
                       "arriving": self.stop_bar.zone_capacities(self.units, config.jam_spacing_m).tolist()
                       if self.stop_bar is not None else []}
        low, high = self.signal.observation_bounds()
        if config.observe != ("counts",):
            n_values = len(config.observe) * len(self.units)
            low = np.concatenate([np.zeros(n_values, dtype=np.float32), low[len(self.units):]])
            high = np.concatenate([np.full(n_values, OBS_COUNT_HIGH, dtype=np.float32), high[len(self.units):]])
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.feed: ProbeFeed | None = None
        self.every_second = False  # an estimator reads positions or the signal: its feed advances every second
        self._signal_state = ""
        self._track_teleports = config.time_to_teleport >= 0
        self._renderer: Any = None
        # the simulation's readings, and where its own are in them (set by the core: place())
        self.reads = StepReads([], [], [], begin=config.begin_time)
        self._loops: Callable[[list], list] = Take([], 0)
        self._edges: Callable[[list], list] = Take([], 0)
        self._upstream: list[int] = []

    # -- what the simulation tells it --------------------------------------------------
    def place(self, reads: StepReads, loops: list[int], edges: list[int], upstream: list[int]) -> None:
        """The simulation's readings, and where its loops, approach edges and upstream edges are in them.

        :param reads: the simulation's readings (and clock).
        :param loops: indices of its loops (:attr:`Counts.loop_ids` order) in :attr:`StepReads.loops`.
        :param edges: indices of its approach edges in :attr:`StepReads.edges`.
        :param upstream: indices of its upstream edges in :attr:`StepReads.upstream`.
        """
        self.reads = reads
        self._loops = Take(loops, len(reads.loop_ids))
        self._edges = Take(edges, len(reads.edge_ids))
        self._upstream = list(upstream)

    def set_lmp(self, lmp: float | None) -> None:
        """The estimators' rho for the coming episode: ``lmp`` (the episode's LMP), or ``None``: the configured one.

        :param lmp: the episode's LMP, or ``None``.
        :raises InputError: ``lmp`` with an estimator factory of the user's (its rho is its own).
        """
        if lmp is not None and self.config.factory is not None:
            raise InputError("lmp: an episode's LMP sets the estimators' rho; an estimator factory keeps its own")
        self.filter_config = self._filter_config if lmp is None else replace(self._filter_config, rho=float(lmp))

    def start(self, api: Any, begin: float, record: bool = False) -> None:
        """A new episode: fresh estimators, its readers, the signal's first green.

        :param api: the libsumo module or a TraCI connection.
        :param begin: the episode's start time (s).
        :param record: keep the probe event stream (:attr:`probe_events`).
        """
        from estimation.streaming import make_estimator

        factory = self.config.factory
        if factory is None:
            estimators = [make_estimator(self.filter_config, begin, self.stretch_of(u)) for u in self.units]
        else:  # bring your own: one per unit (lane group or approach), fed the same probe data
            estimators = [factory(begin, unit) for unit in self.units]
        if not all(isinstance(e, Estimator) for e in estimators):
            raise TypeError(f"estimator factory {factory!r} must return objects with probe_entered, probe_exited, "
                            "loop_passed, advance and estimate (envs.estimator.Estimator)")
        self.feed = ProbeFeed(estimators, self.counts.unit_of_group, record=record)
        self.every_second = self.feed.wants_positions or self.feed.wants_signal
        self._signal_state = ""
        self.counts.start(api)
        if self.stop_bar is not None:
            self.stop_bar.start(api)
        self.tracker.start(api, self.feed)
        self.measures.start(self.reads)
        self._out_number = fast_getter(api, "edge", "getLastStepVehicleNumber")
        self.signal.reset(api)
        self.feed_signal(begin)

    def after_second(self, t: float, dt: float) -> None:
        """Take in one simulation step that ended at ``t``: the loops' passes, the probes' moves and reports, the
        measures (from the simulation's readings of the step).

        :param t: the simulation time after the step (s).
        :param dt: the step length (s).
        """
        counts, tracker, reads = self.counts, self.tracker, self.reads
        served = counts.served
        passes = counts.passes(self._loops(reads.loops))
        if passes:
            tracker.passes(passes, t)
        new_probes = reads.new_probes
        if new_probes:
            tracker.departed(new_probes, reads.get("new_probe_lanes"), t)
        if passes and self.fusion is not None:
            loop = self.feed.loop
            for u, (vehicles, probes) in counts.fusion_counts(passes, self.draws.probes).items():
                loop(u, t, vehicles, probes)
        if reads.arrived:
            tracker.forget(reads.arrived, t)
        if self._track_teleports:
            gone = reads.get("teleported")
            if gone:
                tracker.forget(gone, t)
        tracker.track(t)  # after the arrived: they are gone from SUMO
        upstream = reads.upstream
        halting = sum(upstream[i] for i in self._upstream) if self._upstream else 0
        self.measures.after_second(dt, self._edges(reads.edges), counts.served - served, halting, reads)

    def feed_signal(self, t: float) -> None:
        """Tell the estimators that use it which units' stop bars discharge, when the signal state changed."""
        if not self.feed.wants_signal:
            return
        state = self.signal.state()
        if state != self._signal_state:
            self._signal_state = state
            self.feed.signal(t, [any(state[i] in DISCHARGING for i in links) for links in self._unit_links])

    # -- what a controller gets ----------------------------------------------------------
    def unit_estimates(self) -> np.ndarray:
        """The estimators' counts now, per observed unit (lane group or approach), clamped at 0.

        The paper's filter can dip below zero (it does not clip, by design); a count can't.
        """
        return np.array([max(e.estimate(), 0.0) for e in self.feed.estimators], dtype=np.float64)

    def estimated_counts(self) -> np.ndarray:
        """The estimated count of each approach now, clamped at 0 (with lane groups: the sum of its groups')."""
        est = self.unit_estimates()
        return est if not self._lane_units else self.counts.approach_sums(est)

    def observe(self, measures: StepMeasures) -> tuple[np.ndarray, StepInfo]:
        """The observation and info now.

        :param measures: the measures of the decision interval that just ended.
        """
        counts, tracker = self.counts, self.tracker
        lane = self._lane_units
        true_lane = counts.lane_counts
        true = counts.approach_sums(true_lane)
        unit_est = self.unit_estimates()
        est = counts.approach_sums(unit_est) if lane else unit_est
        probe = tracker.probe_count.astype(np.float64)
        probe_lane = tracker.probe_group_count.astype(np.float64)
        mode = self.config.observation
        rho = float(self.filter_config.rho)
        if mode == "estimated":
            observed = unit_est
        elif mode == "true":
            observed = true_lane if lane else true
        else:
            observed = (probe_lane if lane else probe) / rho
        stop = self._stop_bar(mode, rho) if self.stop_bar is not None else None
        if stop is None:
            obs = self.signal.observation(observed)
        else:
            blocks = {"counts": observed.tolist(), "queue": stop["queue"].tolist(), "arriving": stop["arriving"].tolist()}
            values = [x for name in self.config.observe for x in scaled(blocks[name], self._norms[name])]
            obs = np.array(values + self.signal.phase_features(), dtype=np.float32)
        # downstream occupancy and stop-bar departures (docs/env.md: "Outgoing lanes and departures")
        probes = self.draws.probes
        out_true, out_probe = counts.outgoing(probes)
        crossed, arrived = (np.array(c, dtype=np.float64) for c in counts.take_crossings())
        probe_crossed, probe_arrived = (np.array(c, dtype=np.float64) for c in tracker.take_crossings())
        if not lane:
            crossed, probe_crossed = counts.approach_sums(crossed), counts.approach_sums(probe_crossed)
            arrived, probe_arrived = counts.approach_sums(arrived), counts.approach_sums(probe_arrived)
        truth = mode == "true"
        info = StepInfo(
            true_counts=true, estimated_counts=est, probe_counts=probe, true_lane_counts=true_lane,
            probe_lane_counts=probe_lane, probe_share=self.draws.share(), delay_s=float(measures.delay_s),
            waiting_time_s=float(measures.waiting_s), queue_veh=self.measures.queue(), served_veh=int(measures.served),
            phase=int(self.signal.green), in_transition=bool(self.signal.in_transition),
            sim_time=float(self.reads.time), estimated_lane_counts=unit_est if lane else None,
            true_outgoing_counts=out_true, probe_outgoing_counts=out_probe,
            outgoing_counts=out_true.copy() if truth else out_probe / rho,
            detector_departures=crossed, probe_departures=probe_crossed,
            departures=crossed.copy() if truth else probe_crossed / rho,
            detector_arrivals=arrived, probe_arrivals=probe_arrived,
            arrivals=arrived.copy() if truth else probe_arrived / rho, stop_bar=stop)
        return obs, info

    def _stop_bar(self, mode: str, rho: float) -> dict[str, np.ndarray]:
        """The queue and the arrivals near the stop bar now: true, the probes' (/ rho), the estimators', and in the
        observation mode (:mod:`envs.stopbar`)."""
        sb = self.stop_bar
        true_q, true_a = sb.truth()
        probe_q, probe_a = sb.from_probes(self.tracker.snapshot(self.reads.time, len(self.units)), rho)
        est_q, est_a = sb.estimated(self.feed.estimators, probe_q, probe_a)
        q, a = {"true": (true_q, true_a), "probe": (probe_q, probe_a)}.get(mode, (est_q, est_a))
        out_true, out_probe = self.counts.outgoing_halting(self.draws.probes)
        return {"queue": q.copy(), "true_queue": true_q, "estimated_queue": est_q, "probe_queue": probe_q,
                "arriving": a.copy(), "true_arriving": true_a, "estimated_arriving": est_a, "probe_arriving": probe_a,
                "outgoing_queue": out_true.copy() if mode == "true" else out_probe / rho,
                "true_outgoing_queue": out_true, "probe_outgoing_queue": out_probe}

    def reward(self, measures: StepMeasures, info: StepInfo) -> float:
        """The reward of the decision interval that just ended (docs/env.md, "Rewards").

        :param measures: its measures.
        :param info: the info observed at its end.
        """
        kind = self.config.reward
        if kind == "waiting":
            value = -measures.due_waiting_s
        elif kind == "queue":
            value = -measures.due_queue
        else:
            out = float(sum(map(self._out_number, self.layout.out_edges)))
            value = -abs(float(info.true_counts.sum()) - out)
        return float(self.config.reward_scale * value)

    def summary(self) -> JunctionSummary:
        """Its measures of the episode so far."""
        m = self.measures
        total = m.episode()
        return JunctionSummary(total_delay_s=float(total.delay_s), total_waiting_s=float(total.waiting_s),
                               mean_queue_veh=total.waiting_s / m.seconds if m.seconds > 0 else 0.0,
                               throughput_veh=int(total.served), due_waiting_s=float(total.due_waiting_s),
                               longest_standstill_s=float(m.longest_standstill_s))

    def frame(self, api: Any, net_file: str) -> np.ndarray:
        """An HxWx3 uint8 picture of the intersection (:class:`envs.render.IntersectionRenderer`): probes in orange,
        each observed unit labelled with its estimated count and its true count, the clock, the current green and a
        legend below."""
        if self._renderer is None:
            from envs.render import IntersectionRenderer, unit_labels

            self._renderer = IntersectionRenderer(self.layout, net_file, units=unit_labels(self.units))
        true = self.counts.lane_counts if self._lane_units else self.counts.counts
        counts = list(zip(self.unit_estimates().tolist(), true.tolist()))
        return self._renderer.frame(api, self.tracker.is_probe, counts, signal=self.signal)

    def close(self) -> None:
        """Close its picture's figure, if one was drawn."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- static facts (what controllers read) ---------------------------------------------
    @property
    def unwrapped(self) -> Junction:
        """Itself: a controller reads ``env.unwrapped``'s facts, and is reset with an env or a junction."""
        return self

    @property
    def sim_time(self) -> float:
        """The simulation's time now (s)."""
        return self.reads.time

    @property
    def estimators(self) -> list:
        """The streaming estimators of the current episode, one per observed unit."""
        return list(self.feed.estimators) if self.feed is not None else []

    @property
    def probe_events(self) -> list[tuple]:
        """The probe event stream fed to the estimators (when the simulation records it)."""
        return list(self.feed.events) if self.feed is not None else []

