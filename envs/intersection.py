"""ProbeCountIntersection-v0: a SUMO intersection whose observation is the probe-estimated vehicle counts.

The Gymnasium face of :class:`envs.core.Core` with one :class:`envs.junction.Junction`: the core owns SUMO, the
clock and the probe draws; the junction owns the signal, its counts, probes, estimators and measures, and
builds the observation, reward and info. The env validates actions, runs the core one decision at a time and
exposes the junction's static facts (``approach_ids``, ``jam_capacities`` ...) as its own.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from envs.config import EnvConfig
from envs.core import Core
from envs.demand import scenario_demand
from envs.junction import Junction
from envs.layout_reader import read_layout
from envs.results import EpisodeSummary
from envs.scenario import TLS_ID, ScenarioConfig, build_scenario
from envs.sumo import SumoError, read_sumocfg  # noqa: F401  (SumoError: raised from step/reset)
from envs.window import Window


class JunctionFact:
    """A read-only attribute of the env that is its junction's (a controller reads the facts of
    ``env.unwrapped``)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name
        self.__doc__ = f"The junction's ``{name}`` (:class:`envs.junction.Junction`)."

    def __get__(self, env: Any, owner: type | None = None) -> Any:
        return self if env is None else getattr(env.junction, self.name)


class ProbeCountIntersectionEnv(gym.Env):
    """
    ## Description

    One signalized intersection simulated by SUMO. The agent picks the next green phase;
    what it observes of the traffic is, by default, the number of vehicles in each lane
    group (the lanes of an approach that share the same greens) as estimated from probe
    vehicles only, by the streaming Kalman filter of Aljamal, Abdelghaffar and Rakha
    (2020) unless another estimator is chosen. Each vehicle is a probe with probability
    `lmp`, drawn from the environment's seed. A probe reports its entry, its stop-bar
    crossing, its lane group and, every simulated second, its distance to the stop bar
    and its speed; an approach reaches `approach_length_m` upstream of its stop bar, across
    short edges, up to an upstream signal.

    The default scenario is a four-leg intersection with 400 m approaches of two lanes
    (through + right, and a left-turn lane) and four greens (N-S through, N-S left, E-W
    through, E-W left); demand is N-S heavy in the first half of the episode and E-W
    heavy in the second. Any SUMO scenario can be brought instead (`net_file` +
    `route_file` or `sumocfg`, `tls_id`, `begin_time`).

    ## Action Space

    `Discrete(number of green phases)`: the green to show next. A switch is granted once
    the current green has lasted `min_green` seconds; yellow (`yellow_time`) and all-red
    (`all_red_time`) are inserted automatically; a green that reaches `max_green` ends
    and the signal moves on to the next green in plan order. With
    `signal_control="sumo"` the network's own program runs and actions are ignored.

    ## Observation Space

    `Box(float32)` of length `units + greens + 1`, the same in every mode; the units are the
    lane groups (`granularity="lane"`, default; `env.unwrapped.lane_groups`) or the approaches
    (`"approach"`):

    | index | observation |
    |-------|-------------|
    | 0 .. U-1 | vehicles in each unit / its jam capacity, clipped to [0, 3] |
    | U .. U+G-1 | one-hot of the current green (during a transition: the next green) |
    | U+G | seconds the current green has been shown / `max_green`, clipped to [0, 1] (0 during a transition) |

    The counts are, with `observation=`: `"estimated"` the unit's estimate (probe data only
    reach it), clamped at 0 here and in `info` (the paper's filter does not clip and can dip
    below zero); `"true"` the ground truth; `"probe"` probes in the unit / rho. `info` has
    them per approach (`true_counts`, `estimated_counts`, `probe_counts`) and per lane group
    (`true_lane_counts`, `probe_lane_counts`, and with lane groups `estimated_lane_counts`).
    It also has, in the same mode, the vehicles on each outgoing lane the links feed
    (`outgoing_counts`; `env.unwrapped.outgoing_lanes`, `unit_movements`) and each unit's stop-bar
    departures and stretch arrivals of the step (`departures`, `arrivals`), with their detector
    (every vehicle), probe and true versions (docs/env.md, "Outgoing lanes and departures").

    ## Rewards

    `reward="waiting"` (default): minus the vehicle-seconds of waiting accrued during the step
    by every vehicle due at the intersection: halting (speed < 0.1 m/s) on an approach or on
    an edge upstream of one (`layout.upstream_edges`: back through unsignalized junctions, up
    to 1 km), or waiting to be inserted onto one. `"queue"`: minus those waiting vehicles at
    the end of the step. `"pressure"`: minus |vehicles on the approaches - vehicles on the
    exit edges|. All are multiplied by `reward_scale` (default 0.01) and computed from the
    simulation's truth (a training signal, not an observation).

    ## Starting State

    The simulation starts empty at `begin_time` with the first green showing; SUMO's seed
    is drawn from `np_random`, so the traffic differs from episode to episode and is the
    same for the same seed.

    ## Episode End

    No termination. Truncation after `episode_seconds` simulated seconds; the last step's
    `info["episode_summary"]` (also `env.unwrapped.episode_summary()`) holds mean delay
    (of completed trips, and of every vehicle due including the unfinished ones), travel
    time, waiting time, queue, throughput and the vehicles still in the network.

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | `observation` | `"estimated"` | counts observed: `"estimated"`, `"true"` or `"probe"` |
    | `granularity` | `"lane"` | one count per lane group, or per `"approach"` |
    | `lmp` | `0.3` | probability that a vehicle is a probe |
    | `estimator` | `None` | the filter's `FilterConfig` (or a dict of its fields); `None`: the paper's filter, rho = `lmp`; or a factory `(start_time, unit) -> estimator` of your own |
    | `reward`, `reward_scale` | `"waiting"`, `0.01` | see Rewards |
    | `delta_time` | `5` | simulated seconds per step |
    | `min_green`, `max_green` | `10`, `60` | green limits (s) |
    | `yellow_time`, `all_red_time` | `3`, `2` | inserted between greens (s) |
    | `episode_seconds`, `begin_time` | `3600`, `0` | episode length and start (s) |
    | `net_file`, `route_file`, `sumocfg`, `tls_id` | `None` | bring your own scenario |
    | `signal_control` | `"agent"` | `"agent"` or `"sumo"` (a SUMO program runs, actions ignored) |
    | `sumo_program` | `"network"` | in `"sumo"` mode: the network's program, or its phases as `"static"` or `"actuated"` |
    | `backend` | `"auto"` | `"auto"`, `"libsumo"` or `"traci"` |
    | `step_length`, `time_to_teleport` | `1`, `-1` | SUMO's |
    | `approach_length_m` | `400` | how far upstream an approach reaches (m) |
    | `demand_scale` | `1` | default scenario |
    | `jam_spacing_m` | `7.5` | space per vehicle at jam density (m) |
    | `cache_dir`, `render_mode`, `sumo_options` | `None`, `None`, `()` | generated files, `"rgb_array"` or `"human"` (a window), extra SUMO options |
    | `render_fps`, `sumo_gui`, `initial_count` | `None`, `False`, `None` | the window's pace (4/s); sumo-gui; each unit's starting estimate (n0: 5) |
    | `scenario`, `scenario_overrides` | `None`, `()` | `"resco:NAME"`: one of RESCO's maps with RESCO's settings (docs/resco.md) |
    | `sumo_binary`, `tripinfo` | `None`, `False` | another `sumo` run over TraCI; RESCO's delay from SUMO's tripinfo (on for RESCO's maps) |

    All are fields of :class:`envs.config.EnvConfig`, checked before SUMO starts.

    ```python
    import gymnasium as gym
    import envs  # registers ProbeCountIntersection-v0
    env = gym.make("ProbeCountIntersection-v0", lmp=0.3, observation="estimated")
    ```

    libsumo (the default backend, `"auto"`) runs one simulation per process: use SubprocVecEnv
    for several environments at libsumo's speed; a second environment running in the same
    process uses TraCI.

    ## Version History

    * v0 (0.3.0): the stop bar (`observe`, `near_m`: queue and arriving per unit, info's `queue`, `arriving`,
      `outgoing_queue` and their `true_`/`probe_`/`estimated_` forms), `estimated_count_var`, `reset(options=
      {"lmp": x})`; `render_mode="human"`, `sumo_gui`, `initial_count`; frames with a panel and a legend; RESCO's
      maps (`scenario`), `sumo_binary`, `tripinfo`; counts per lane group by default (`granularity`); the probe
      feed for estimators that use it; `estimator` takes a factory of your own; `episode_summary` has
      `longest_standstill_s`; the env is one junction of the core the network env shares (`env.unwrapped.junction`).
    * v0 (0.2.0): the estimator's arguments in one `estimator` (a `FilterConfig`); the
      waiting and queue rewards count every vehicle due at the intersection, not only those
      on the approaches; `backend="auto"`; `sumo_program`; `episode_summary` reports the delay
      of unfinished vehicles.
    * v0 (0.1.0): initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    # the junction's static facts, read by controllers on env.unwrapped
    layout = JunctionFact()
    units = JunctionFact()
    lane_groups = JunctionFact()
    tls_id = JunctionFact()
    filter_config = JunctionFact()
    signal = JunctionFact()
    n_approaches = JunctionFact()
    approach_ids = JunctionFact()
    approach_lengths = JunctionFact()
    granularity = JunctionFact()
    count_names = JunctionFact()
    jam_capacities = JunctionFact()
    approach_jam_capacities = JunctionFact()
    phase_group_share = JunctionFact()
    green_states = JunctionFact()
    phase_approaches = JunctionFact()
    phase_movements = JunctionFact()
    phase_lane_share = JunctionFact()
    outgoing_lanes = JunctionFact()
    unit_movements = JunctionFact()
    demand_veh_h = JunctionFact()
    period_demand_veh_h = JunctionFact()
    saturation_flow_veh_h_per_lane = JunctionFact()
    timing = JunctionFact()
    estimators = JunctionFact()
    probe_events = JunctionFact()
    stretch_of = JunctionFact()

    def __init__(self, config: EnvConfig | None = None, **kwargs: Any) -> None:
        """Validate the arguments, build or read the scenario (no SUMO start).

        :param config: an :class:`EnvConfig`; keyword arguments override its fields.
        :param kwargs: :class:`EnvConfig` fields.
        """
        if config is None:
            config = EnvConfig(**kwargs)
        elif kwargs:
            config = replace(config, **kwargs)
        self.config = config
        self.render_mode = config.render_mode
        self.scenario: ScenarioConfig | None = None
        additional: tuple[str, ...] = ()
        demand = None
        if config.default_scenario:
            self.scenario = ScenarioConfig(
                approach_length_m=config.approach_length_m, episode_seconds=config.episode_seconds,
                begin_time=config.begin_time, demand_scale=config.demand_scale, min_green=config.min_green,
                max_green=config.max_green, yellow_time=config.yellow_time, all_red_time=config.all_red_time,
            )
            files = build_scenario(self.scenario, config.cache_dir)
            net_file, route_files = str(files.net_file), (str(files.route_file),)
            tls_id = config.tls_id if config.tls_id is not None else TLS_ID
            demand = scenario_demand(self.scenario)
        elif config.sumocfg is not None:
            net_file, route_files, additional = read_sumocfg(config.sumocfg)
            tls_id = config.tls_id
        else:
            net_file, route_files = str(config.net_file), tuple(config.route_file)
            tls_id = config.tls_id
        layout = read_layout(net_file, tls_id, config.jam_spacing_m, config.approach_length_m)
        self.core = Core(config, net_file, route_files, additional, [layout],
                         {layout.tls_id: demand} if demand is not None else None, owner=self)
        self.junction: Junction = self.core.junctions[layout.tls_id]
        self.action_space = self.junction.action_space
        self.observation_space = self.junction.observation_space
        self._observer: Callable[[ProbeCountIntersectionEnv, float], None] | None = None
        self._closed = False
        self.window = Window(f"ProbeCountIntersection-v0: {self.tls_id}", config.render_fps, self.metadata) \
            if config.render_mode == "human" else None  # render_mode="human": opened at the first frame

    # -- the simulation ------------------------------------------------------------------
    @property
    def net_file(self) -> str:
        return self.core.net_file

    @property
    def route_files(self) -> tuple[str, ...]:
        return self.core.route_files

    @property
    def loop_file(self) -> str:
        return self.core.loop_file

    @property
    def sim_time(self) -> float:
        return self.core.time

    @property
    def sumo_api(self) -> Any:
        """The running simulation's libsumo module or TraCI connection (``None`` when not running)."""
        return self.core.api

    @property
    def backend(self) -> str | None:
        """The backend SUMO runs on once started, ``"libsumo"`` or ``"traci"`` (with ``backend="auto"``,
        TraCI when another environment of this process was running libsumo)."""
        return self.core.sim.backend if self.core.sim is not None else None

    @property
    def sumo_seed(self) -> int | None:
        """SUMO's ``--seed`` of the current episode, drawn from ``np_random``."""
        return self.core.sumo_seed

    @property
    def sumo_args(self) -> list[str]:
        """The options SUMO was last started (or reloaded) with."""
        return self.core.sumo_args

    @property
    def tripinfo_path(self) -> str | None:
        """With ``tripinfo``: SUMO's tripinfo of the current episode (a temporary file, removed once read unless
        :attr:`keep_tripinfo`)."""
        return self.core.tripinfo_path

    @property
    def keep_tripinfo(self) -> bool:
        return self.core.keep_tripinfo

    @keep_tripinfo.setter
    def keep_tripinfo(self, value: bool) -> None:
        self.core.keep_tripinfo = bool(value)

    @property
    def record_events(self) -> bool:
        """Set True before reset() to keep the probe event stream (:attr:`probe_events`)."""
        return self.core.record_events

    @record_events.setter
    def record_events(self, value: bool) -> None:
        self.core.record_events = bool(value)

    @property
    def every_step(self) -> Callable[[ProbeCountIntersectionEnv, float], None] | None:
        """Called with ``(env, time)`` after every simulation step, the estimators' updates due by then run first."""
        return self._observer

    @every_step.setter
    def every_step(self, fn: Callable[[ProbeCountIntersectionEnv, float], None] | None) -> None:
        self._observer = fn
        self.core.every_step = None if fn is None else (lambda t: fn(self, t))

    def unit_estimates(self) -> np.ndarray:
        """The estimators' counts now, per observed unit, clamped at 0 (:meth:`Junction.unit_estimates`)."""
        return self.junction.unit_estimates()

    def estimated_counts(self) -> np.ndarray:
        """The estimated count of each approach now, clamped at 0 (:meth:`Junction.estimated_counts`)."""
        return self.junction.estimated_counts()

    # -- Gymnasium -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start (or reload) SUMO and begin an episode.

        :param seed: seeds ``np_random``, from which SUMO's ``--seed`` and the probe draws come.
        :param options: ``{"lmp": x}``: this episode's LMP, in (0, 1] (the probe draws' probability and the
            estimators' rho; the next reset without it returns to the configuration's); other keys are ignored.
        """
        super().reset(seed=seed)
        if self._closed:
            raise RuntimeError("the environment is closed")
        if self.window is not None:  # no display: said before SUMO starts
            self.window.check()
        self.core.reset(self.np_random, (options or {}).get("lmp"))
        obs, info = self.junction.observe(self.junction.measures.step)
        if self.window is not None:
            self.window.show(self._frame())
        return obs, info.as_dict()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Request a green, run ``delta_time`` simulated seconds, observe.

        :param action: index of the green phase to show next.
        """
        core, j = self.core, self.junction
        if not core.running or j.feed is None or self._closed:
            raise RuntimeError("call reset() before step() (and after a SUMO error)")
        a = int(action)
        if not 0 <= a < self.action_space.n:
            raise ValueError(f"action must be in [0, {self.action_space.n - 1}]; got {action!r}")
        switched = core.run({j.tls_id: a})[j.tls_id]
        t = core.time
        j.feed.advance(t)
        measures = j.measures.take()
        obs, step_info = j.observe(measures)
        info = step_info.as_dict()
        info["switched"] = bool(switched)
        reward = j.reward(measures, step_info)
        truncated = core.done
        if self.window is not None:  # before the episode's end, which may close SUMO (tripinfo)
            self.window.show(self._frame())
        if truncated:
            info["episode_summary"] = core.end().as_dict()
        return obs, reward, False, bool(truncated), info

    def summary(self) -> EpisodeSummary:
        """The episode's measures so far (the last episode's after it ended or after close()), typed."""
        return self.core.episode()

    def episode_summary(self) -> dict[str, float]:
        """:meth:`summary` as a dict: ``info["episode_summary"]`` (:class:`envs.results.EpisodeSummary`'s fields:
        ``mean_delay_s`` (SUMO timeLoss, mean over completed trips), ``mean_travel_time_s``, ``mean_waiting_time_s``,
        ``mean_depart_delay_s``, ``completed_trips``; ``mean_delay_all_s``, the mean delay of every vehicle of the
        episode, with ``unfinished_veh`` and ``unfinished_delay_s``, ``undeparted_veh`` and ``undeparted_delay_s``;
        the junction's ``mean_queue_veh``, ``throughput_veh``, ``total_delay_s``, ``total_waiting_s``,
        ``due_waiting_s`` and ``longest_standstill_s`` (:class:`envs.results.JunctionSummary`);
        ``vehicles_in_network``, ``vehicles_waiting_to_depart``, ``probe_share``, ``sim_seconds``; with
        ``tripinfo`` (on for RESCO's scenarios), the last step's also ``resco_delay_s``, ``tripinfo_delay_s`` and
        ``tripinfo_entries``). Means over no vehicle are NaN."""
        return self.summary().as_dict()

    def render(self) -> np.ndarray | None:
        """``rgb_array``: an HxWx3 uint8 picture (:class:`envs.render.IntersectionRenderer`: probes in orange, each
        unit's estimated and true count, the clock, the green, a legend); ``human``: it is shown in the window (as
        every reset and step does) and ``None`` returned."""
        if self.render_mode is None:
            return None
        if not self.core.running:
            raise RuntimeError("call reset() before render()")
        return self._frame() if self.window is None else self.window.show(self._frame())

    def _frame(self) -> np.ndarray:
        return self.junction.frame(self.core.api, self.core.net_file)

    def close(self) -> None:
        """Close SUMO and free the libsumo slot, and close the window. Safe to call more than once."""
        self.core.close()
        if self.window is not None:
            self.window.close()
        self._closed = True
