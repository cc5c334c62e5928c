"""Many signals of one network as a PettingZoo ``ParallelEnv``, each agent seeing probe-estimated counts.

:class:`ProbeCountNetworkEnv` owns one SUMO simulation and the clock; each signal of ``tls_ids``
is a :class:`SignalAgent`, the single-intersection env's per-signal part: its layout
(:func:`envs.network.read_layout`: an approach ends at the upstream signal), its
:class:`envs.signal.TrafficSignal`, its :class:`envs.monitor.ApproachMonitor` and its estimators
fed through their own :class:`envs.monitor.ProbeFeed`. Observation, action, reward and ``info``
of an agent are the single env's (the same code: :class:`SignalAgent` borrows the single env's
observation, reward and scenario facts), so a policy trained on one intersection of the same
layout runs on every signal of a network, and the controllers of :mod:`agents` run per signal
(``controller.reset(env.signal_agent(tls))``).

A probe is a probe across the network: every departing vehicle is drawn once, from the env's
``np_random`` (:class:`envs.monitor.ProbeDraws`, shared by the signals' monitors), and each
signal's estimators see the probes on its own approaches. Each simulation step costs what the
single env's costs per signal: loop readings and approach edges, and per-probe calls for the
probes on the approaches; nothing is read per vehicle over the network (the network totals of
``info`` are SUMO's counters and the monitors' sums).

Importing this module imports PettingZoo; importing :mod:`envs` does not (``envs.parallel_env``
and ``envs.env`` import it when called).
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from envs.arterial import ArterialConfig, build_arterial, signal_demand
from envs.config import EnvConfig, Estimator
from envs.intersection import ProbeCountIntersectionEnv, read_sumocfg
from envs.monitor import ApproachMonitor, ProbeDraws, ProbeFeed, loop_detectors_xml
from envs.network import Approach, IntersectionLayout, LaneGroup, read_layout
from envs.scenario import default_cache_dir
from envs.signal import TrafficSignal
from envs.sumo import SumoError, SumoSimulation, is_sumo_error  # noqa: F401  (SumoError: raised from step/reset)
from estimation.checks import InputError
from estimation.files import write_text

_SINGLE = ProbeCountIntersectionEnv
TILE_COLUMNS = 4  # signals per row of a rendered frame


class SignalAgent:
    """One signal of the network: what the single env does for its intersection, without the simulation.

    It exposes the scenario facts controllers read (``approach_ids``, ``jam_capacities``,
    ``phase_group_share``, ``timing`` ... as :class:`envs.intersection.ProbeCountIntersectionEnv`), and
    ``unwrapped`` is itself, so ``controller.reset(agent)`` works as with the single env.

    :param owner: the network environment.
    :param layout: the signal's intersection.
    :param draws: the network's probe draws.
    """

    # the single env's per-signal code, shared rather than copied
    approach_ids = _SINGLE.approach_ids
    approach_lengths = _SINGLE.approach_lengths
    granularity = _SINGLE.granularity
    count_names = _SINGLE.count_names
    jam_capacities = _SINGLE.jam_capacities
    approach_jam_capacities = _SINGLE.approach_jam_capacities
    phase_group_share = _SINGLE.phase_group_share
    green_states = _SINGLE.green_states
    phase_approaches = _SINGLE.phase_approaches
    phase_movements = _SINGLE.phase_movements
    phase_lane_share = _SINGLE.phase_lane_share
    saturation_flow_veh_h_per_lane = _SINGLE.saturation_flow_veh_h_per_lane
    timing = _SINGLE.timing
    estimators = _SINGLE.estimators
    probe_events = _SINGLE.probe_events
    stretch_of = _SINGLE.stretch_of
    unit_estimates = _SINGLE.unit_estimates
    estimated_counts = _SINGLE.estimated_counts
    feed_signal = _SINGLE._feed_signal
    observe = _SINGLE._observe
    reward = _SINGLE._reward
    summary = _SINGLE.episode_summary  # its network-wide keys are the network's (SUMO's trip statistics)
    frame = _SINGLE.render  # the single env's picture of the intersection
    _route_departs = _SINGLE._route_departs

    def __init__(self, owner: ProbeCountNetworkEnv, layout: IntersectionLayout, draws: ProbeDraws) -> None:
        config = owner.config
        self._owner = owner
        self.config = config
        self.scenario = None
        self.layout = layout
        self.tls_id = layout.tls_id
        self.lane_groups: tuple[LaneGroup, ...] = layout.lane_groups
        lane = config.granularity == "lane"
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
        self.filter_config = filter_config
        self.loop_prefix = f"pc_{layout.tls_id}"  # its own loops (another signal's stretch may share a lane)
        self.fusion = None if filter_config.rho_source == "fixed" else filter_config.rho_source
        self.signal = TrafficSignal(layout, config.signal_control, config.min_green, config.max_green,
                                    config.yellow_time, config.all_red_time, program=config.sumo_program,
                                    jam_capacities=[u.jam_capacity for u in self.units])
        self.monitor = ApproachMonitor(layout, config.lmp, self.fusion, track_teleports=config.time_to_teleport >= 0,
                                       due_edges=layout.upstream_edges if config.reward != "pressure" else None,
                                       lane_units=lane, draws=draws, loop_prefix=self.loop_prefix,
                                       outgoing_m=config.approach_length_m)
        self.n_approaches = len(layout.approaches)
        self.action_space = spaces.Discrete(self.signal.n_greens)
        low, high = self.signal.observation_bounds()
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self._feed: ProbeFeed | None = None
        self._signal_state = ""
        self._episode_summary: dict | None = None
        self.render_mode = config.render_mode
        self._renderer = None

    def __getattr__(self, name: str) -> Any:
        """Any other scenario fact the single env has as a property (one added there later too), read on this
        signal: the single env's property run on this object."""
        fact = getattr(_SINGLE, name, None) if not name.startswith("__") else None
        if isinstance(fact, property):
            return fact.fget(self)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def unwrapped(self) -> SignalAgent:
        return self

    @property
    def _sim(self) -> SumoSimulation | None:
        return self._owner._sim

    @property
    def route_files(self) -> tuple[str, ...]:
        return self._owner.route_files

    @property
    def net_file(self) -> str:
        return self._owner.net_file

    @property
    def _time(self) -> float:
        return self._owner.sim_time

    @property
    def sim_time(self) -> float:
        return self._owner.sim_time

    @property
    def demand_veh_h(self) -> dict[str, dict[str, float]] | None:
        """The default arterial: the episode-average demand on the signal's approaches ``{approach edge: {movement:
        veh/h}}`` (:func:`envs.arterial.signal_demand`); else ``None`` (a network's demand a controller knows of)."""
        periods = self.period_demand_veh_h
        if periods is None:
            return None
        return {edge: {m: sum(p["demand"][edge][m] for p in periods) / len(periods) for m in flows}
                for edge, flows in periods[0]["demand"].items()}

    @property
    def period_demand_veh_h(self) -> list[dict[str, Any]] | None:
        """The default arterial: each demand period's ``begin``, ``end`` and ``demand`` (as :attr:`demand_veh_h`)."""
        arterial = self._owner.arterial
        if arterial is None:
            return None
        return [{"begin": b, "end": e, "demand": d[self.tls_id]}
                for (b, e), d in zip(arterial.period_bounds(), signal_demand(arterial))]

    def start(self, api: Any, rng: np.random.Generator, subscribe: bool, begin: float) -> None:
        """A new episode: fresh estimators, the monitor's readers, the signal's first green.

        :param api: the libsumo module or a TraCI connection.
        :param rng: the network env's ``np_random``.
        :param subscribe: read through TraCI subscriptions.
        :param begin: the episode's start time (s).
        """
        from estimation.streaming import make_estimator

        factory = self.config.factory
        if factory is None:
            estimators = [make_estimator(self.filter_config, begin, self.stretch_of(u)) for u in self.units]
        else:
            estimators = [factory(begin, unit) for unit in self.units]
        if not all(isinstance(e, Estimator) for e in estimators):
            raise TypeError(f"estimator factory {factory!r} must return objects with probe_entered, probe_exited, "
                            "loop_passed, advance and estimate (envs.config.Estimator)")
        self._feed = ProbeFeed(estimators, self.monitor.unit_of_group, record=self._owner.record_events)
        self._signal_state = ""
        self.monitor.start(api, self._feed, rng, subscribe=subscribe)
        self.signal.reset(api)
        self.feed_signal(begin)


def _statistic(api: Any, key: str) -> int:
    """One of SUMO's integer statistics (0 where an older SUMO, 1.9, has none)."""
    value = api.simulation.getParameter("", key)
    return int(float(value)) if value != "" else 0


def read_network(net_file: str) -> tuple[Any, tuple[str, ...]]:
    """The network read once (sumolib, no SUMO start) and its signals, sorted.

    :param net_file: the ``.net.xml``.
    :raises ValueError: the network has no signal.
    """
    import sumolib

    net = sumolib.net.readNet(str(net_file), withPrograms=True, withInternal=True)
    ids = tuple(sorted(t.getID() for t in net.getTrafficLights()))
    if not ids:
        raise InputError(f"net_file {net_file}: the network has no traffic light (a network env needs at least one)")
    return net, ids


def choose_tls_ids(requested: str | list[str] | tuple[str, ...] | None, valid: tuple[str, ...]) -> tuple[str, ...]:
    """The signals to control: ``requested`` checked against the network's ``valid`` ones (all when ``None``).

    :param requested: signal ids (a sequence, or a comma-separated string), or ``None``.
    :param valid: the network's signals.
    :raises ValueError: an unknown id (the message lists the valid ones), a repeated one, or none.
    """
    if requested is None:
        return tuple(valid)
    items = [p.strip() for p in requested.split(",")] if isinstance(requested, str) else [str(p) for p in requested]
    items = [p for p in items if p]
    if not items:
        raise InputError("tls_ids: no signal given (None controls every signal of the network)")
    unknown = [p for p in items if p not in valid]
    if unknown:
        raise InputError(f"tls_ids: {unknown[0]!r} is not a traffic light of the network; valid ids: {', '.join(valid)}")
    if len(set(items)) != len(items):
        raise InputError(f"tls_ids: {next(p for p in items if items.count(p) > 1)!r} is given twice")
    return tuple(items)


def merged_loops_xml(parts: list[str]) -> str:
    """One additional file of the loops of several signals (each signal's ids have its own prefix).

    A loop id given twice keeps its first definition: where two approaches of one signal reach the same lane
    (RESCO's ingolstadt21), cut at different places, the signal's monitor reads that lane's one loop for both
    (its ids are the same; :func:`envs.monitor.loop_detector_ids`).

    :param parts: the signals' loop files (:func:`envs.monitor.loop_detectors_xml`).
    """
    lines: dict[str, str] = {}
    for text in parts:
        for line in text.splitlines():
            line = line.strip()
            if line.startswith("<inductionLoop"):
                lines.setdefault(line.split('id="', 1)[1].split('"', 1)[0], line)
    return "<additional>\n" + "".join(f"  {line}\n" for line in lines.values()) + "</additional>\n"


class ProbeCountNetworkEnv(ParallelEnv):
    """Every signal of a SUMO network (or those of ``tls_ids``) as the agents of a PettingZoo ``ParallelEnv``.

    Agents are signal ids. Each agent's observation, action and reward are the single-intersection env's
    (:class:`envs.intersection.ProbeCountIntersectionEnv`: lane-group counts, ``observation="estimated" |
    "true" | "probe"``, one-hot green and time in green; ``Discrete(greens)``; the waiting, queue or pressure
    reward of its own intersection). Agents may have different spaces (signals with 3 and 4 greens).
    ``info[agent]`` is the single env's info of that signal plus ``"network"``: the network's totals after
    the step (``vehicles`` in the network, ``waiting_to_depart``, ``completed_trips`` this episode, and the sums over
    the signals of ``delay_s``, ``waiting_time_s``, ``served_veh``, ``queue_veh``, ``true_count``). At the last
    step every agent's info has ``episode_summary``: :meth:`episode_summary`.

    The default network is the arterial of :mod:`envs.arterial` (``arterial=`` an
    :class:`envs.arterial.ArterialConfig` changes it; its ``episode_seconds``, ``begin_time``,
    ``demand_scale`` and signal timing follow the env's arguments). Bring your own with ``net_file`` +
    ``route_file`` or ``sumocfg``. Every agent decides every ``delta_time``; no termination, truncation of
    every agent after ``episode_seconds``.

    :param config: an :class:`envs.config.EnvConfig` (its ``tls_id`` must be ``None``: use ``tls_ids``);
        keyword arguments override its fields.
    :param tls_ids: the signals to control (a sequence or a comma-separated string); ``None``: every signal.
    :param arterial: the default network's parameters.
    :param kwargs: :class:`envs.config.EnvConfig` fields.
    """

    metadata = {"name": "probecount_network_v0", "render_modes": ["rgb_array"], "render_fps": 4,
                "is_parallelizable": True}

    # the single env's SUMO command line and RESCO's delay from SUMO's tripinfo, shared
    _sumo_args = _SINGLE._sumo_args
    _new_tripinfo = _SINGLE._new_tripinfo
    _drop_tripinfo = _SINGLE._drop_tripinfo
    _resco_delay = _SINGLE._resco_delay

    def __init__(self, config: EnvConfig | None = None, tls_ids: str | list[str] | tuple[str, ...] | None = None,
                 arterial: ArterialConfig | None = None, **kwargs: Any) -> None:
        if config is None:
            config = EnvConfig(**kwargs)
        elif kwargs:
            config = replace(config, **kwargs)
        if config.tls_id is not None:
            if config.scenario is None:
                raise InputError("tls_id: the network env controls several signals; give tls_ids instead")
            if tls_ids is None:  # a single-intersection map of RESCO's: its signal
                tls_ids = (config.tls_id,)
        self.config = config
        self.render_mode = config.render_mode
        self._additional: tuple[str, ...] = ()
        self.arterial: ArterialConfig | None = None
        if config.default_scenario:
            base = arterial if arterial is not None else ArterialConfig()
            if not isinstance(base, ArterialConfig):
                raise InputError(f"arterial must be an ArterialConfig; got {type(base).__name__}")
            self.arterial = replace(base, episode_seconds=config.episode_seconds, begin_time=config.begin_time,
                                    demand_scale=config.demand_scale, min_green=config.min_green,
                                    max_green=config.max_green, yellow_time=config.yellow_time,
                                    all_red_time=config.all_red_time)
            files = build_arterial(self.arterial, config.cache_dir)
            self.net_file, self.route_files = str(files.net_file), (str(files.route_file),)
        elif arterial is not None:
            raise InputError("arterial: only for the default network (no net_file or sumocfg)")
        elif config.sumocfg is not None:
            self.net_file, self.route_files, self._additional = read_sumocfg(config.sumocfg)
        else:
            self.net_file, self.route_files = str(config.net_file), tuple(config.route_file)
        net, valid = read_network(self.net_file)
        if tls_ids is None and config.scenario is not None:  # the signals RESCO controls on the map
            from envs.resco import resco_map

            tls_ids = resco_map(config.scenario).lights or None
        self.tls_ids = choose_tls_ids(tls_ids, valid)
        self.draws = ProbeDraws(config.lmp)
        self.record_events = False  # set True before reset() to keep each signal's probe event stream
        self.signals: dict[str, SignalAgent] = {}
        for tls in self.tls_ids:
            layout = read_layout(self.net_file, tls, config.jam_spacing_m, config.approach_length_m, net=net)
            self.signals[tls] = SignalAgent(self, layout, self.draws)
        self.loop_file = self._write_loops()
        self.possible_agents = list(self.tls_ids)
        self.agents: list[str] = []
        self.observation_spaces = {a: s.observation_space for a, s in self.signals.items()}
        self.action_spaces = {a: s.action_space for a, s in self.signals.items()}
        self._sim: SumoSimulation | None = SumoSimulation(config.backend, self, binary=config.sumo_binary)
        self.keep_tripinfo = False  # with config.tripinfo: keep the episodes' files (tripinfo_path names the last)
        self.tripinfo_path: str | None = None
        self._steps_per_action = int(round(config.delta_time / config.step_length))
        self._dt = float(config.step_length)
        self._k = 0
        self._time = float(config.begin_time)
        self._end = float(config.begin_time) + float(config.episode_seconds)
        self._episode_summary: dict | None = None
        self.np_random, _ = seeding.np_random(None)
        self.sumo_seed: int | None = None
        self.sumo_args: list[str] = []
        self._started = False
        self._closed = False

    # -- PettingZoo ------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the single env's for its intersection; the same object every call).

        :param agent: a signal id.
        """
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """The agent's action space: ``Discrete(its greens)``.

        :param agent: a signal id.
        """
        return self.action_spaces[agent]

    def __getstate__(self) -> dict[str, Any]:
        """A copy before the first reset (SuperSuit's vector envs copy the env they are given): no simulation."""
        if self._sim is not None and self._sim.running:
            raise RuntimeError("a network env cannot be copied while its simulation runs")
        state = dict(self.__dict__)
        state["_sim"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if not self._closed:
            self._sim = SumoSimulation(self.config.backend, self, binary=self.config.sumo_binary)

    def signal_agent(self, agent: str) -> SignalAgent:
        """The per-signal object of ``agent``: what a controller is reset with.

        :param agent: a signal id.
        """
        return self.signals[agent]

    @property
    def sim_time(self) -> float:
        return self._time

    @property
    def sumo_api(self) -> Any:
        """The running simulation's libsumo module or TraCI connection (``None`` when not running)."""
        return self._sim.api if self._sim is not None else None

    @property
    def backend(self) -> str | None:
        """``"libsumo"`` or ``"traci"`` once started."""
        return self._sim.backend if self._sim is not None else None

    def _write_loops(self) -> str:
        text = merged_loops_xml([loop_detectors_xml(s.layout, s.fusion, s.loop_prefix) for s in self.signals.values()])
        folder = (Path(self.config.cache_dir) if self.config.cache_dir else default_cache_dir()) / "detectors"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"loops-{hashlib.sha256(text.encode()).hexdigest()[:16]}.add.xml"
        if not path.is_file():
            write_text(path, text)
        return str(path)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start (or reload) SUMO and begin an episode.

        :param seed: seeds ``np_random``, from which SUMO's ``--seed`` and the probe draws come.
        :param options: unused.
        """
        if self._closed or self._sim is None:
            raise RuntimeError("the environment is closed")
        if seed is not None or not self._started:
            self.np_random, _ = seeding.np_random(seed)
        self._started = True
        self.sumo_seed = int(self.np_random.integers(0, 2**31 - 1))
        previous_tripinfo = self._new_tripinfo()
        self.sumo_args = self._sumo_args(self.sumo_seed)
        self._sim.start(self.sumo_args)
        if previous_tripinfo != self.tripinfo_path:  # a reload wrote the previous episode's file: not read
            self._drop_tripinfo(previous_tripinfo)
        api = self._sim.api
        begin = float(self.config.begin_time)
        subscribe = self._sim.backend == "traci"
        try:
            self.draws.reset(self.np_random, api)
            for s in self.signals.values():
                s.start(api, self.np_random, subscribe, begin)
        except Exception as exc:  # noqa: BLE001 - libsumo and TraCI raise their own exception classes
            if not is_sumo_error(exc):
                raise
            raise self._sim.wrap_error(exc, begin) from None
        self._time = begin
        self._k = 0
        self._episode_summary = None
        self.agents = list(self.possible_agents)
        observations, infos = {}, {}
        for a in self.agents:
            s = self.signals[a]
            observations[a], infos[a] = s.observe(s.monitor.measures)
        self._add_network(infos, [self.signals[a].monitor.measures for a in self.agents])
        return observations, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Every agent's requested green, ``delta_time`` simulated seconds, every agent's observation.

        :param actions: a green index per agent (an agent left out keeps its green).
        """
        if self._sim is None or not self._sim.running or not self.agents:
            raise RuntimeError("call reset() before step() (and after a SUMO error or the episode's end)")
        signals = [self.signals[a] for a in self.agents]
        switched = {}
        for a, s in zip(self.agents, signals):
            if a in actions:
                act = int(actions[a])
                if not 0 <= act < s.action_space.n:
                    raise InputError(f"action of {a!r} must be in [0, {s.action_space.n - 1}]; got {actions[a]!r}")
                switched[a] = s.signal.request(act)
            else:
                switched[a] = False
        unknown = [a for a in actions if a not in self.signals]
        if unknown:
            raise InputError(f"actions: {unknown[0]!r} is not an agent; agents: {', '.join(self.agents)}")
        dt = self._dt
        begin = float(self.config.begin_time)
        sim_step, draw = self._sim.raw_step, self.draws.step
        readers = [(s.monitor.after_step, s.signal.after_step) for s in signals]
        every_second = [s for s in signals if s._feed.wants_positions or s._feed.wants_signal]
        k, t = self._k, self._time
        try:
            for _ in range(self._steps_per_action):
                k += 1
                t = begin + k * dt
                sim_step()
                self._time = t
                draw()
                for after_step, tick in readers:
                    after_step(t, dt)
                    tick(dt)
                for s in every_second:
                    if s._feed.wants_signal:
                        s.feed_signal(t)
                    s._feed.advance(t)
            for s in signals:
                s.signal.sync()
        except Exception as exc:  # noqa: BLE001 - libsumo and TraCI raise their own exception classes
            if not is_sumo_error(exc):
                raise
            raise self._sim.wrap_error(exc, t) from None
        self._k = k
        observations, rewards, infos, all_measures = {}, {}, {}, []
        for a, s in zip(self.agents, signals):
            s._feed.advance(t)
            measures = s.monitor.take_measures()
            all_measures.append(measures)
            observations[a], infos[a] = s.observe(measures)
            infos[a]["switched"] = bool(switched[a])
            rewards[a] = float(s.reward(measures, infos[a]))
        self._add_network(infos, all_measures)
        done = t >= self._end - 1e-9
        terminations = {a: False for a in self.agents}
        truncations = {a: bool(done) for a in self.agents}
        if done:
            summary = self.episode_summary()
            if self.config.tripinfo:
                summary.update(self._resco_delay(summary))
            self._episode_summary = summary
            for a in self.agents:
                infos[a]["episode_summary"] = self._episode_summary
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _add_network(self, infos: dict, measures: list) -> None:
        """The network's totals, in every agent's info (one dict shared by them)."""
        api = self._sim.api
        network = {
            "vehicles": int(api.vehicle.getIDCount()),
            "waiting_to_depart": _statistic(api, "stats.vehicles.waiting"),
            "completed_trips": _statistic(api, "device.tripinfo.count"),
            "delay_s": float(sum(m.delay_s for m in measures)),
            "waiting_time_s": float(sum(m.waiting_s for m in measures)),
            "served_veh": int(sum(m.served for m in measures)),
            "queue_veh": float(sum(i["queue_veh"] for i in infos.values())),
            "true_count": float(sum(i["true_counts"].sum() for i in infos.values())),
            "sim_time": float(self._time),
        }
        for info in infos.values():
            info["network"] = network

    def episode_summary(self) -> dict[str, Any]:
        """The network's measures of the episode so far (the last episode's after it ended or after close()).

        The single env's network-wide keys (:meth:`envs.intersection.ProbeCountIntersectionEnv.episode_summary`,
        the same code): ``mean_delay_all_s``, the delay of every vehicle of the episode (a completed trip's
        timeLoss plus its departure delay, a vehicle still in the network its time loss and departure delay so
        far, a vehicle not yet inserted its departure delay so far), ``unfinished_veh``, ``unfinished_delay_s``,
        ``undeparted_veh``, ``undeparted_delay_s``, ``mean_delay_s``, ``mean_travel_time_s``,
        ``mean_waiting_time_s``, ``mean_depart_delay_s``, ``completed_trips``, ``vehicles_in_network``,
        ``vehicles_waiting_to_depart``, ``probe_share``, ``sim_seconds``; their sums over the signals of
        ``total_delay_s``, ``total_waiting_s``, ``throughput_veh`` and ``due_waiting_s``; and ``signals``, per
        signal: ``total_delay_s`` and ``total_waiting_s`` (vehicle-seconds on its approaches), ``mean_queue_veh``,
        ``throughput_veh`` and ``due_waiting_s``. With ``tripinfo`` (RESCO's scenarios) the last step's summary
        also has ``resco_delay_s``, RESCO's delay, from SUMO's tripinfo file.
        """
        if self._sim is None or not self._sim.running:
            if self._episode_summary is not None:
                return dict(self._episode_summary)
            raise RuntimeError("no episode to summarise: call reset() first")
        per_signal = {}
        for tls, s in self.signals.items():
            m, total, seconds = s.monitor.measures, s.monitor.total, s.monitor.seconds
            waiting = total.waiting_s + m.waiting_s
            per_signal[tls] = {
                "total_delay_s": float(total.delay_s + m.delay_s),
                "total_waiting_s": float(waiting),
                "mean_queue_veh": waiting / seconds if seconds > 0 else 0.0,
                "throughput_veh": int(total.served + m.served),
                "due_waiting_s": float(total.due_waiting_s + m.due_waiting_s),
            }
        out = self.signals[self.tls_ids[0]].summary()
        for key in ("total_delay_s", "total_waiting_s", "throughput_veh", "due_waiting_s"):
            out[key] = type(out[key])(sum(v[key] for v in per_signal.values()))
        out.pop("mean_queue_veh", None)  # a signal's (in signals)
        out["signals"] = per_signal
        return out

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the signals' pictures side by side (row by row, in agent order, :data:`TILE_COLUMNS` at
        most per row; an empty tile where a row ends short), each the single env's frame of that intersection
        (:class:`envs.render.IntersectionRenderer`: probes in orange, the signal heads, each lane group's
        estimated and true count)."""
        if self.render_mode is None:
            return None
        if self._sim is None or not self._sim.running:
            raise RuntimeError("call reset() before render()")
        frames = [self.signals[a].frame() for a in self.possible_agents]
        columns = min(len(frames), TILE_COLUMNS)
        rows = -(-len(frames) // columns)
        blank = np.zeros_like(frames[0])
        frames += [blank] * (rows * columns - len(frames))
        return np.ascontiguousarray(np.vstack([np.hstack(frames[r * columns:(r + 1) * columns]) for r in range(rows)]))

    def close(self) -> None:
        """Close SUMO and free the libsumo slot. Safe to call more than once."""
        if self._sim is not None and self._sim.running and self._episode_summary is None and self.agents:
            try:
                self._episode_summary = self.episode_summary()
            except Exception:  # noqa: BLE001 - SUMO already gone
                pass
        for s in self.signals.values():
            if s._renderer is not None:
                s._renderer.close()
                s._renderer = None
        if self._sim is not None:
            self._sim.close()
        self._drop_tripinfo(self.tripinfo_path if self.config.tripinfo else None)
        self._closed = True


def parallel_env(**kwargs: Any) -> ProbeCountNetworkEnv:
    """The network env (PettingZoo ``ParallelEnv``).

    :param kwargs: :class:`ProbeCountNetworkEnv`'s arguments.
    """
    return ProbeCountNetworkEnv(**kwargs)


def env(**kwargs: Any) -> Any:
    """The network env in PettingZoo's AEC form (``pettingzoo.utils.parallel_to_aec``).

    :param kwargs: :class:`ProbeCountNetworkEnv`'s arguments.
    """
    from pettingzoo.utils import parallel_to_aec

    return parallel_to_aec(ProbeCountNetworkEnv(**kwargs))
