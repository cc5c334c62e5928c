"""Many signals of one network as a PettingZoo ``ParallelEnv``, each agent seeing probe-estimated counts.

:class:`ProbeCountNetworkEnv` is the PettingZoo face of :class:`envs.core.Core` with one
:class:`envs.junction.Junction` per signal of ``tls_ids``: the core owns the one SUMO simulation, the clock and
the probe draws; each junction its layout (:func:`envs.layout.read_layout`: an approach ends at the upstream
signal), signal, counts, probes, estimators and measures. Observation, action, reward and ``info`` of an agent
are those of the single-intersection env on that junction (the same code), so a policy trained on one
intersection of the same layout runs on every signal of a network, and the controllers of :mod:`agents` run per
signal (``controller.reset(env.junction(tls))``).

A probe is a probe across the network: every departing vehicle is drawn once, from the env's ``np_random``,
and each junction's estimators see the probes on its own approaches. Each simulated second the core reads every
junction's loops and approach edges together (:class:`envs.reads.StepReads`), plus per-probe calls for the
probes on the approaches; nothing is read per vehicle over the network (the network totals of ``info`` are
SUMO's counters and the junctions' sums).

Importing this module imports PettingZoo; importing :mod:`envs` does not (``envs.parallel_env`` and ``envs.env``
import it when called).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from envs.arterial import ArterialConfig, build_arterial
from envs.config import EnvConfig
from envs.core import Core
from envs.demand import arterial_demand
from envs.junction import Junction
from envs.layout_reader import read_layout
from envs.results import EpisodeSummary, NetworkTotals
from envs.sumo import SumoError, read_sumocfg  # noqa: F401  (SumoError: raised from step/reset)
from envs.window import Window
from estimation.checks import InputError

TILE_COLUMNS = 4  # signals per row of a rendered frame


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

    metadata = {"name": "probecount_network_v0", "render_modes": ["rgb_array", "human"], "render_fps": 4,
                "is_parallelizable": True}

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
        additional: tuple[str, ...] = ()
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
            net_file, route_files = str(files.net_file), (str(files.route_file),)
        elif arterial is not None:
            raise InputError("arterial: only for the default network (no net_file or sumocfg)")
        elif config.sumocfg is not None:
            net_file, route_files, additional = read_sumocfg(config.sumocfg)
        else:
            net_file, route_files = str(config.net_file), tuple(config.route_file)
        net, valid = read_network(net_file)
        if tls_ids is None and config.scenario is not None:  # the signals RESCO controls on the map
            from envs.resco import resco_map

            tls_ids = resco_map(config.scenario).lights or None
        self.tls_ids = choose_tls_ids(tls_ids, valid)
        layouts = [read_layout(net_file, tls, config.jam_spacing_m, config.approach_length_m, net=net)
                   for tls in self.tls_ids]
        self.core = Core(config, net_file, route_files, additional, layouts, arterial_demand(self.arterial),
                         owner=self)
        self.junctions: dict[str, Junction] = self.core.junctions
        self.possible_agents = list(self.tls_ids)
        self.agents: list[str] = []
        self.observation_spaces = {a: j.observation_space for a, j in self.junctions.items()}
        self.action_spaces = {a: j.action_space for a, j in self.junctions.items()}
        self.np_random, _ = seeding.np_random(None)
        self._started = False
        self._closed = False
        self.window = Window(f"probecount network: {', '.join(self.tls_ids)}", config.render_fps, self.metadata) \
            if config.render_mode == "human" else None  # render_mode="human": opened at the first frame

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
        if self.core.running:
            raise RuntimeError("a network env cannot be copied while its simulation runs")
        return dict(self.__dict__)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if not self._closed:
            self.core.renew(owner=self)

    def junction(self, agent: str) -> Junction:
        """The junction of ``agent``: its facts, what a controller is reset with.

        :param agent: a signal id.
        """
        return self.junctions[agent]

    @property
    def net_file(self) -> str:
        return self.core.net_file

    @property
    def route_files(self) -> tuple[str, ...]:
        return self.core.route_files

    @property
    def sim_time(self) -> float:
        return self.core.time

    @property
    def sumo_api(self) -> Any:
        """The running simulation's libsumo module or TraCI connection (``None`` when not running)."""
        return self.core.api

    @property
    def backend(self) -> str | None:
        """``"libsumo"`` or ``"traci"`` once started."""
        return self.core.sim.backend if self.core.sim is not None else None

    @property
    def loop_file(self) -> str:
        """The additional file of every junction's induction loops."""
        return self.core.loop_file

    @property
    def sumo_seed(self) -> int | None:
        """SUMO's ``--seed`` of the current episode, drawn from ``np_random``."""
        return self.core.sumo_seed

    @property
    def sumo_args(self) -> list[str]:
        """The options SUMO was last started (or reloaded) with."""
        return self.core.sumo_args

    @property
    def record_events(self) -> bool:
        """Set True before reset() to keep each junction's probe event stream."""
        return self.core.record_events

    @record_events.setter
    def record_events(self, value: bool) -> None:
        self.core.record_events = bool(value)

    @property
    def keep_tripinfo(self) -> bool:
        """With ``tripinfo``: keep the episodes' files (:attr:`tripinfo_path` names the last)."""
        return self.core.keep_tripinfo

    @keep_tripinfo.setter
    def keep_tripinfo(self, value: bool) -> None:
        self.core.keep_tripinfo = bool(value)

    @property
    def tripinfo_path(self) -> str | None:
        return self.core.tripinfo_path

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start (or reload) SUMO and begin an episode.

        :param seed: seeds ``np_random``, from which SUMO's ``--seed`` and the probe draws come.
        :param options: unused.
        """
        if self._closed:
            raise RuntimeError("the environment is closed")
        if seed is not None or not self._started:
            self.np_random, _ = seeding.np_random(seed)
        self._started = True
        if self.window is not None:  # no display: said before SUMO starts
            self.window.check()
        self.core.reset(self.np_random)
        self.agents = list(self.possible_agents)
        observations, infos, steps = {}, {}, []
        for a in self.agents:
            j = self.junctions[a]
            observations[a], step_info = j.observe(j.measures.step)
            infos[a] = step_info.as_dict()
            steps.append((j.measures.step, step_info))
        self._add_totals(infos, steps)
        if self.window is not None:
            self.window.show(self._frame())
        return observations, infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Every agent's requested green, ``delta_time`` simulated seconds, every agent's observation.

        :param actions: a green index per agent (an agent left out keeps its green).
        """
        if not self.core.running or not self.agents:
            raise RuntimeError("call reset() before step() (and after a SUMO error or the episode's end)")
        unknown = [a for a in actions if a not in self.junctions]
        if unknown:
            raise InputError(f"actions: {unknown[0]!r} is not an agent; agents: {', '.join(self.agents)}")
        requests = {}
        for a, value in actions.items():
            act = int(value)
            if not 0 <= act < self.action_spaces[a].n:
                raise InputError(f"action of {a!r} must be in [0, {self.action_spaces[a].n - 1}]; got {value!r}")
            requests[a] = act
        switched = self.core.run(requests)
        t = self.core.time
        observations, rewards, infos, steps = {}, {}, {}, []
        for a in self.agents:
            j = self.junctions[a]
            j.feed.advance(t)
            measures = j.measures.take()
            observations[a], step_info = j.observe(measures)
            infos[a] = step_info.as_dict()
            infos[a]["switched"] = bool(switched[a])
            rewards[a] = j.reward(measures, step_info)
            steps.append((measures, step_info))
        self._add_totals(infos, steps)
        done = self.core.done
        if self.window is not None:  # before the episode's end, which may close SUMO (tripinfo)
            self.window.show(self._frame())
        terminations = {a: False for a in self.agents}
        truncations = {a: bool(done) for a in self.agents}
        if done:
            summary = self.core.end().network_dict()
            for a in self.agents:
                infos[a]["episode_summary"] = summary
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _add_totals(self, infos: dict, steps: list) -> None:
        """The network's totals, in every agent's info (one dict shared by them)."""
        api = self.core.api
        totals = NetworkTotals(
            vehicles=int(api.vehicle.getIDCount()), waiting_to_depart=_statistic(api, "stats.vehicles.waiting"),
            completed_trips=_statistic(api, "device.tripinfo.count"),
            delay_s=float(sum(m.delay_s for m, _ in steps)), waiting_time_s=float(sum(m.waiting_s for m, _ in steps)),
            served_veh=int(sum(m.served for m, _ in steps)), queue_veh=float(sum(i.queue_veh for _, i in steps)),
            true_count=float(sum(i.true_counts.sum() for _, i in steps)), sim_time=float(self.core.time)).as_dict()
        for info in infos.values():
            info["network"] = totals

    def summary(self) -> EpisodeSummary:
        """The episode's measures so far (the last episode's after it ended or after close()), typed."""
        return self.core.episode()

    def episode_summary(self) -> dict[str, Any]:
        """:meth:`summary` as the network's dict (:meth:`envs.results.EpisodeSummary.network_dict`): the
        network-wide keys of the single env's summary (``mean_delay_all_s``, the delay of every vehicle of the
        episode, ``unfinished_veh``, ``unfinished_delay_s``, ``undeparted_veh``, ``undeparted_delay_s``,
        ``mean_delay_s``, ``mean_travel_time_s``, ``mean_waiting_time_s``, ``mean_depart_delay_s``,
        ``completed_trips``, ``vehicles_in_network``, ``vehicles_waiting_to_depart``, ``probe_share``,
        ``sim_seconds``); the junctions' sums of ``total_delay_s``, ``total_waiting_s``, ``throughput_veh`` and
        ``due_waiting_s``, the longest of its junctions' ``longest_standstill_s``; and ``signals``, per signal:
        ``total_delay_s`` and ``total_waiting_s`` (vehicle-seconds on its approaches), ``mean_queue_veh``,
        ``throughput_veh``, ``due_waiting_s`` and ``longest_standstill_s``. With ``tripinfo``
        (RESCO's scenarios) the last step's summary also has ``resco_delay_s``, RESCO's delay, from SUMO's
        tripinfo file."""
        return self.summary().network_dict()

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the signals' pictures side by side (row by row, in agent order, :data:`TILE_COLUMNS` at
        most per row; an empty tile where a row ends short), each the single env's frame of that intersection
        (:class:`envs.render.IntersectionRenderer`: probes in orange, the signal heads, each lane group's
        estimated and true count, the clock, the green, a legend). ``human``: shown in the window (as every reset and
        step does), and ``None`` returned."""
        if self.render_mode is None:
            return None
        if not self.core.running:
            raise RuntimeError("call reset() before render()")
        return self._frame() if self.window is None else self.window.show(self._frame())

    def _frame(self) -> np.ndarray:
        frames = [self.junctions[a].frame(self.core.api, self.core.net_file) for a in self.possible_agents]
        columns = min(len(frames), TILE_COLUMNS)
        rows = -(-len(frames) // columns)
        blank = np.zeros_like(frames[0])
        frames += [blank] * (rows * columns - len(frames))
        return np.ascontiguousarray(np.vstack([np.hstack(frames[r * columns:(r + 1) * columns]) for r in range(rows)]))

    def close(self) -> None:
        """Close SUMO and free the libsumo slot, and close the window. Safe to call more than once."""
        self.core.close()
        if self.window is not None:
            self.window.close()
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
