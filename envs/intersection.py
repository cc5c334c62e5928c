"""ProbeCountIntersection-v0: a SUMO intersection whose observation is the probe-estimated vehicle counts."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.config import EnvConfig, Estimator
from envs.monitor import ApproachMonitor, ProbeFeed, loop_detectors_xml
from envs.network import DISCHARGING, Approach, IntersectionLayout, LaneGroup, read_layout
from envs.scenario import TLS_ID, ScenarioConfig, approach_edge, build_scenario, default_cache_dir
from envs.signal import TrafficSignal
from envs.sumo import SumoError, SumoSimulation, is_sumo_error  # noqa: F401  (SumoError: raised from step/reset)
from estimation.files import write_text

SATURATION_FLOW_VEH_H_PER_LANE = 1800.0


def read_sumocfg(path: str) -> tuple[str, tuple[str, ...], tuple[str, ...]]:
    """Network, route and additional files named by a SUMO configuration (absolute paths)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"sumocfg {path}: not a SUMO configuration ({exc})") from None
    base = os.path.dirname(os.path.abspath(path))

    def values(name: str) -> tuple[str, ...]:
        out = []
        for el in root.iter(name):
            for part in (el.get("value") or "").split(","):
                if part.strip():
                    p = part.strip()
                    out.append(p if os.path.isabs(p) else os.path.join(base, p))
        return tuple(out)

    nets = values("net-file")
    if len(nets) != 1:
        raise ValueError(f"sumocfg {path}: expected one net-file, found {len(nets)}")
    for p in nets + values("route-files") + values("additional-files"):
        if not os.path.isfile(p):
            raise ValueError(f"sumocfg {path}: no such file: {p}")
    return nets[0], values("route-files"), values("additional-files")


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
    | `cache_dir`, `render_mode`, `sumo_options` | `None`, `None`, `()` | generated files, `"rgb_array"`, extra SUMO options |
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

    * v0 (unreleased): RESCO's maps (`scenario`), `sumo_binary`, `tripinfo` and `resco_delay_s`; `info` has the
      outgoing lanes' occupancy and each unit's departures and arrivals; counts per lane group by default
      (`granularity`), lane-level `info`; approaches
      across short edges up to `approach_length_m`; the probe feed (lane-group moves, positions, speeds,
      the signal) for estimators that use it; `estimator` also takes a factory of your own; frames label
      each lane group with its estimated and true count; `every_step`, `estimated_counts()` and
      `unit_estimates()`; `episode_summary` has `longest_standstill_s`.
    * v0 (0.2.0): the estimator's arguments in one `estimator` (a `FilterConfig`); the
      waiting and queue rewards count every vehicle due at the intersection, not only those
      on the approaches; `backend="auto"`; `sumo_program`; `episode_summary` reports the delay
      of unfinished vehicles.
    * v0 (0.1.0): initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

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
        self._additional: tuple[str, ...] = ()
        self.scenario: ScenarioConfig | None = None
        if config.default_scenario:
            self.scenario = ScenarioConfig(
                approach_length_m=config.approach_length_m, episode_seconds=config.episode_seconds,
                begin_time=config.begin_time, demand_scale=config.demand_scale, min_green=config.min_green,
                max_green=config.max_green, yellow_time=config.yellow_time, all_red_time=config.all_red_time,
            )
            files = build_scenario(self.scenario, config.cache_dir)
            self.net_file, self.route_files = str(files.net_file), (str(files.route_file),)
            tls_id = config.tls_id if config.tls_id is not None else TLS_ID
        elif config.sumocfg is not None:
            self.net_file, self.route_files, self._additional = read_sumocfg(config.sumocfg)
            tls_id = config.tls_id
        else:
            self.net_file, self.route_files = str(config.net_file), tuple(config.route_file)
            tls_id = config.tls_id
        self.layout: IntersectionLayout = read_layout(self.net_file, tls_id, config.jam_spacing_m,
                                                      config.approach_length_m)
        self.tls_id = self.layout.tls_id
        self.lane_groups: tuple[LaneGroup, ...] = self.layout.lane_groups
        lane = config.granularity == "lane"
        # the units counted: one estimator and one observed count each
        self.units: tuple[LaneGroup | Approach, ...] = self.lane_groups if lane else self.layout.approaches
        group_links = self.layout.group_links
        if lane:
            self._unit_links = group_links
        else:
            self._unit_links = tuple(tuple(i for g, links in enumerate(group_links) if self.lane_groups[g].approach == a
                                           for i in links) for a in range(len(self.layout.approaches)))
        filter_config = config.filter_config
        if filter_config.cycle_s is None:  # the cycle a controller knows: its network program's
            cycle = sum(p.duration for p in self.layout.program)
            filter_config = replace(filter_config, cycle_s=cycle if cycle > 0 else None)
        self.filter_config = filter_config
        fusion = None if filter_config.rho_source == "fixed" else filter_config.rho_source
        self.loop_file = self._write_loops(fusion)
        self.signal = TrafficSignal(self.layout, config.signal_control, config.min_green, config.max_green,
                                    config.yellow_time, config.all_red_time, program=config.sumo_program,
                                    jam_capacities=[u.jam_capacity for u in self.units])
        self.monitor = ApproachMonitor(self.layout, config.lmp, fusion, track_teleports=config.time_to_teleport >= 0,
                                       due_edges=self.layout.upstream_edges if config.reward != "pressure" else None,
                                       lane_units=lane, outgoing_m=config.approach_length_m)
        self.n_approaches = len(self.layout.approaches)
        self.action_space = spaces.Discrete(self.signal.n_greens)
        low, high = self.signal.observation_bounds()
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.record_events = False  # set True before reset() to keep the probe event stream
        # called with (env, time) after every simulation step, the estimators' updates due by then run first
        self.every_step: Callable[[ProbeCountIntersectionEnv, float], None] | None = None
        self._sim: SumoSimulation | None = SumoSimulation(config.backend, self, binary=config.sumo_binary)
        # config.tripinfo: SUMO's tripinfo of the current episode (a temporary file), removed once read unless kept
        self.keep_tripinfo = False  # set True to keep the files (tripinfo_path names the last one)
        self.tripinfo_path: str | None = None
        self._steps_per_action = int(round(config.delta_time / config.step_length))
        self._dt = float(config.step_length)
        self._k = 0
        self._time = float(config.begin_time)
        self._end = float(config.begin_time) + float(config.episode_seconds)
        self._feed: ProbeFeed | None = None
        self._episode_summary: dict | None = None
        self.sumo_seed: int | None = None  # SUMO's --seed of the current episode, drawn from np_random
        self.sumo_args: list[str] = []  # the options SUMO was last started (or reloaded) with
        self._renderer = None
        self._closed = False

    # -- scenario facts for controllers ------------------------------------------------
    @property
    def approach_ids(self) -> tuple[str, ...]:
        """Edge id of each approach, in observation order."""
        return tuple(a.edge for a in self.layout.approaches)

    @property
    def approach_lengths(self) -> np.ndarray:
        """Length of each approach (m)."""
        return np.array([a.length for a in self.layout.approaches])

    @property
    def granularity(self) -> str:
        """``"lane"`` (the observation counts lane groups) or ``"approach"``."""
        return self.config.granularity

    @property
    def count_names(self) -> tuple[str, ...]:
        """The observation's counts, in order: lane group names (``edge_0+1``) or approach edge ids."""
        return tuple(u.name if isinstance(u, LaneGroup) else u.edge for u in self.units)

    @property
    def jam_capacities(self) -> np.ndarray:
        """Vehicles each observed unit (lane group or approach) holds at jam density (the observation's normaliser)."""
        return np.array([u.jam_capacity for u in self.units])

    @property
    def approach_jam_capacities(self) -> np.ndarray:
        """Vehicles each approach's stretch holds at jam density."""
        return np.array([a.jam_capacity for a in self.layout.approaches])

    @property
    def phase_group_share(self) -> tuple[tuple[float, ...], ...]:
        """``[phase][group]``: share of the lane group's links that phase shows green."""
        return self.layout.phase_group_share

    @property
    def green_states(self) -> tuple[str, ...]:
        """The green phases (SUMO state strings), indexed by action."""
        return self.layout.green_states

    @property
    def phase_approaches(self) -> tuple[tuple[int, ...], ...]:
        """For each green phase, the approaches it serves (indices into the observation)."""
        return self.layout.phase_approaches

    @property
    def phase_movements(self) -> tuple[tuple[tuple[int, str, str, str], ...], ...]:
        """For each green phase, its movements ``(approach, movement, in_lane, out_lane)``."""
        return self.layout.phase_movements

    @property
    def phase_lane_share(self) -> tuple[tuple[float, ...], ...]:
        """``[phase][approach]``: share of the approach's lanes that phase serves."""
        return self.layout.phase_lane_share

    @property
    def outgoing_lanes(self) -> tuple[str, ...]:
        """The outgoing lanes the signal's vehicle links feed, in the order of ``info["outgoing_counts"]``."""
        return tuple(lane for lane, _length in self.layout.out_lanes)

    @property
    def unit_movements(self) -> tuple[tuple[tuple[int, str, int], ...], ...]:
        """For each observed unit (lane group or approach, in observation order), its links as ``(link index in the
        signal state, stop-bar lane, index of the outgoing lane it feeds in`` :attr:`outgoing_lanes` ``)``: the
        static map that pairs ``info["outgoing_counts"]`` with the counts."""
        index = {lane: k for k, lane in enumerate(self.outgoing_lanes)}
        lanes = [set(u.lanes) for u in self.units]
        return tuple(tuple((lk.index, lk.in_lane, index[lk.out_lane]) for lk in self.layout.links
                           if lk.approach >= 0 and lk.in_lane in unit) for unit in lanes)

    @property
    def demand_veh_h(self) -> dict[str, dict[str, float]] | None:
        """Default scenario: episode-average demand ``{approach edge: {movement: veh/h}}``; else ``None``."""
        if self.scenario is None:
            return None
        return {approach_edge(a): flows for a, flows in self.scenario.demand_veh_h().items()}

    @property
    def period_demand_veh_h(self) -> list[dict[str, Any]] | None:
        """Default scenario: each demand period's ``begin``, ``end`` and ``demand`` (as :attr:`demand_veh_h`)."""
        if self.scenario is None:
            return None
        out = []
        for (b, e), d in zip(self.scenario.period_bounds(), self.scenario.period_demand_veh_h()):
            out.append({"begin": b, "end": e, "demand": {approach_edge(a): f for a, f in d.items()}})
        return out

    @property
    def saturation_flow_veh_h_per_lane(self) -> float:
        """Nominal saturation flow per lane (veh/h) for Webster's method."""
        return SATURATION_FLOW_VEH_H_PER_LANE

    @property
    def timing(self) -> dict[str, float]:
        """Signal timing constraints and the decision interval (s)."""
        c = self.config
        return {"delta_time": c.delta_time, "min_green": c.min_green, "max_green": c.max_green,
                "yellow_time": c.yellow_time, "all_red_time": c.all_red_time}

    @property
    def sumo_api(self) -> Any:
        """The running simulation's libsumo module or TraCI connection (``None`` when not running)."""
        return self._sim.api if self._sim is not None else None

    @property
    def backend(self) -> str | None:
        """The backend SUMO runs on once started, ``"libsumo"`` or ``"traci"`` (with ``backend="auto"``,
        TraCI when another environment of this process was running libsumo)."""
        return self._sim.backend if self._sim is not None else None

    @property
    def sim_time(self) -> float:
        return self._time

    @property
    def estimators(self) -> list:
        """The per-approach streaming estimators of the current episode."""
        return list(self._feed.estimators) if self._feed is not None else []

    @property
    def probe_events(self) -> list[tuple]:
        """The probe event stream fed to the estimators (when :attr:`record_events` was set)."""
        return list(self._feed.events) if self._feed is not None else []

    # -- simulation ----------------------------------------------------------------------
    def _write_loops(self, fusion: str | None) -> str:
        import hashlib

        text = loop_detectors_xml(self.layout, fusion)
        folder = Path(self.config.cache_dir) if self.config.cache_dir else default_cache_dir()
        folder = folder / "detectors"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"loops-{hashlib.sha256(text.encode()).hexdigest()[:16]}.add.xml"
        if not path.is_file():
            write_text(path, text)
        return str(path)

    def _sumo_args(self, seed: int) -> list[str]:
        c = self.config
        if c.sumocfg is not None:
            args = ["-c", c.sumocfg]
        else:
            args = ["-n", self.net_file, "-r", ",".join(self.route_files)]
        args += ["--additional-files", ",".join(list(self._additional) + [self.loop_file])]
        args += [
            "--begin", f"{c.begin_time:g}",
            "--step-length", f"{c.step_length:g}",
            "--seed", str(seed),
            "--time-to-teleport", f"{c.time_to_teleport:g}",
            "--device.tripinfo.probability", "1",
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--duration-log.disable", "true",
        ]
        if c.tripinfo and self.tripinfo_path is not None:
            args += ["--tripinfo-output", self.tripinfo_path, "--tripinfo-output.write-unfinished", "true"]
        return args + list(c.sumo_options)

    def _new_tripinfo(self) -> str | None:
        """A fresh temporary file for the coming episode's tripinfo (the previous one's path is returned)."""
        import tempfile

        previous = self.tripinfo_path
        if self.config.tripinfo:
            fd, path = tempfile.mkstemp(prefix="probecount-tripinfo-", suffix=".xml")
            os.close(fd)
            self.tripinfo_path = path
        return previous

    def _drop_tripinfo(self, path: str | None) -> None:
        if path is not None and not self.keep_tripinfo:
            try:
                os.unlink(path)
            except OSError:
                pass

    def _resco_delay(self, summary: dict[str, Any]) -> dict[str, float]:
        """RESCO's delay of the episode that just ended: SUMO is closed (it writes the unfinished vehicles'
        tripinfo then), the file read. RESCO (``utils/readXML.py``) averages ``timeLoss + departDelay`` over the
        tripinfo entries and the vehicles never inserted (each delayed from its departure time to the end); the
        same here, the latter the vehicles still waiting to be inserted at the end (``undeparted_*``)."""
        from envs.resco import read_tripinfo_delay

        self._sim.stop()
        mean, n = read_tripinfo_delay(self.tripinfo_path)
        total = mean * n if n else 0.0
        pending, pending_delay = summary["undeparted_veh"], summary["undeparted_delay_s"]
        self._drop_tripinfo(self.tripinfo_path)
        due = n + pending
        return {"resco_delay_s": (total + pending_delay) / due if due else math.nan,
                "tripinfo_delay_s": mean, "tripinfo_entries": int(n)}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start (or reload) SUMO and begin an episode.

        :param seed: seeds ``np_random``, from which SUMO's ``--seed`` and the probe draws come.
        :param options: unused.
        """
        super().reset(seed=seed)
        if self._closed or self._sim is None:
            raise RuntimeError("the environment is closed")
        self.sumo_seed = int(self.np_random.integers(0, 2**31 - 1))
        previous_tripinfo = self._new_tripinfo()
        self.sumo_args = self._sumo_args(self.sumo_seed)
        self._sim.start(self.sumo_args)
        if previous_tripinfo != self.tripinfo_path:  # a reload wrote the previous episode's file: not read
            self._drop_tripinfo(previous_tripinfo)
        api = self._sim.api
        from estimation.streaming import make_estimator

        begin = float(self.config.begin_time)
        factory = self.config.factory
        if factory is None:
            estimators = [make_estimator(self.filter_config, begin, self.stretch_of(u)) for u in self.units]
        else:  # bring your own: one per unit (lane group or approach), fed the same probe data
            estimators = [factory(begin, unit) for unit in self.units]
        if not all(isinstance(e, Estimator) for e in estimators):
            raise TypeError(f"estimator factory {factory!r} must return objects with probe_entered, probe_exited, "
                            "loop_passed, advance and estimate (envs.config.Estimator)")
        self._feed = ProbeFeed(estimators, self.monitor.unit_of_group, record=self.record_events)
        self._signal_state = ""
        try:
            self.monitor.start(api, self._feed, self.np_random, subscribe=self._sim.backend == "traci")
            self.signal.reset(api)
            self._feed_signal(begin)
        except Exception as exc:  # noqa: BLE001 - libsumo and TraCI raise their own exception classes
            if not is_sumo_error(exc):
                raise
            raise self._sim.wrap_error(exc, begin) from None
        self._time = begin
        self._k = 0
        self._episode_summary = None
        obs, info = self._observe(self.monitor.measures)
        return obs, info

    def stretch_of(self, unit: LaneGroup | Approach) -> Any:
        """The :class:`estimation.config.Stretch` an estimator of ``unit`` (a lane group or an approach) covers."""
        from estimation.config import Stretch

        return Stretch(length_m=float(unit.length), lanes=len(unit.lanes), jam_spacing_m=float(self.config.jam_spacing_m),
                       speed_limit_mps=float(unit.speed_limit))

    def _feed_signal(self, t: float) -> None:
        """Tell the estimators that use it which units' stop bars discharge, when the signal state changed."""
        if not self._feed.wants_signal:
            return
        state = self.signal.state()
        if state != self._signal_state:
            self._signal_state = state
            self._feed.signal(t, [any(state[i] in DISCHARGING for i in links) for links in self._unit_links])

    def unit_estimates(self) -> np.ndarray:
        """The estimators' counts now, per observed unit (lane group or approach), clamped at 0.

        The paper's filter can dip below zero (it does not clip, by design); a count can't.
        """
        return np.array([max(e.estimate(), 0.0) for e in self._feed.estimators], dtype=np.float64)

    def estimated_counts(self) -> np.ndarray:
        """The estimated count of each approach now, clamped at 0 (with lane groups: the sum of its groups')."""
        est = self.unit_estimates()
        return est if self.config.granularity == "approach" else self.monitor.approach_sums(est)

    def _observe(self, measures) -> tuple[np.ndarray, dict]:
        mon = self.monitor
        lane = self.config.granularity == "lane"
        true_lane = mon.lane_counts
        true = mon.counts
        unit_est = self.unit_estimates()
        est = mon.approach_sums(unit_est) if lane else unit_est
        probe = mon.probe_count.astype(np.float64)
        probe_lane = mon.probe_group_count.astype(np.float64)
        mode = self.config.observation
        if mode == "estimated":
            counts = unit_est
        elif mode == "true":
            counts = true_lane if lane else true
        else:
            counts = (probe_lane if lane else probe) / float(self.filter_config.rho)
        obs = self.signal.observation(counts)
        info = {
            "true_counts": true,
            "estimated_counts": est,
            "probe_counts": probe,
            "true_lane_counts": true_lane,
            "probe_lane_counts": probe_lane,
            "probe_share": mon.probe_share(),
            "delay_s": float(measures.delay_s),
            "waiting_time_s": float(measures.waiting_s),
            "queue_veh": mon.queue(),
            "served_veh": int(measures.served),
            "phase": int(self.signal.green),
            "in_transition": bool(self.signal.in_transition),
            "sim_time": float(self._time),
        }
        if lane:
            info["estimated_lane_counts"] = unit_est
        # downstream occupancy and stop-bar departures (docs/env.md: "Outgoing lanes and departures")
        out_true, out_probe = mon.outgoing()
        crossed, probe_crossed, arrived, probe_arrived = mon.take_crossings()
        if not lane:
            crossed, probe_crossed = mon.approach_sums(crossed), mon.approach_sums(probe_crossed)
            arrived, probe_arrived = mon.approach_sums(arrived), mon.approach_sums(probe_arrived)
        rho = float(self.filter_config.rho)
        info["true_outgoing_counts"] = out_true
        info["probe_outgoing_counts"] = out_probe
        info["outgoing_counts"] = out_true.copy() if mode == "true" else out_probe / rho
        info["detector_departures"] = crossed
        info["probe_departures"] = probe_crossed
        info["departures"] = crossed.copy() if mode == "true" else probe_crossed / rho
        info["detector_arrivals"] = arrived
        info["probe_arrivals"] = probe_arrived
        info["arrivals"] = arrived.copy() if mode == "true" else probe_arrived / rho
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Request a green, run ``delta_time`` simulated seconds, observe.

        :param action: index of the green phase to show next.
        """
        if self._sim is None or not self._sim.running or self._feed is None:
            raise RuntimeError("call reset() before step() (and after a SUMO error)")
        a = int(action)
        if not 0 <= a < self.action_space.n:
            raise ValueError(f"action must be in [0, {self.action_space.n - 1}]; got {action!r}")
        switched = self.signal.request(a)
        dt = self._dt
        begin = float(self.config.begin_time)
        sim_step, after_step, tick = self._sim.raw_step, self.monitor.after_step, self.signal.after_step
        every_second = self._feed.wants_positions or self._feed.wants_signal
        k = self._k
        t = self._time
        try:  # every SUMO call of the step: a SUMO error closes SUMO and becomes a SumoError
            for _ in range(self._steps_per_action):
                k += 1
                t = begin + k * dt
                sim_step()
                self._time = t
                after_step(t, dt)
                tick(dt)
                if every_second:
                    if self._feed.wants_signal:
                        self._feed_signal(t)
                    # a second's probe data are complete: estimators that read positions work through each second
                    self._feed.advance(t)
                if self.every_step is not None:  # an observer of every simulation step (accuracy, traces)
                    if not every_second:
                        self._feed.advance(t)
                    self.every_step(self, t)
            self.signal.sync()
        except Exception as exc:  # noqa: BLE001 - libsumo and TraCI raise their own exception classes
            if not is_sumo_error(exc):
                raise
            raise self._sim.wrap_error(exc, t) from None
        self._k = k
        self._feed.advance(t)
        measures = self.monitor.take_measures()
        obs, info = self._observe(measures)
        info["switched"] = bool(switched)
        reward = self._reward(measures, info)
        truncated = t >= self._end - 1e-9
        if truncated:
            summary = self.episode_summary()
            if self.config.tripinfo:
                summary.update(self._resco_delay(summary))
            self._episode_summary = summary
            info["episode_summary"] = dict(self._episode_summary)
        return obs, float(reward), False, bool(truncated), info

    def _reward(self, measures, info: dict) -> float:
        kind = self.config.reward
        if kind == "waiting":
            value = -measures.due_waiting_s
        elif kind == "queue":
            value = -measures.due_queue
        else:
            value = -abs(float(info["true_counts"].sum()) - self.monitor.out_counts())
        return float(self.config.reward_scale * value)

    def episode_summary(self) -> dict[str, float]:
        """Measures of the episode so far (the last episode's after it ended or after close()).

        Keys: ``mean_delay_s`` (SUMO timeLoss, mean over completed trips), ``mean_travel_time_s``,
        ``mean_waiting_time_s``, ``mean_depart_delay_s``, ``completed_trips``; ``mean_delay_all_s``, the
        mean delay of every vehicle of the episode (a completed trip's timeLoss plus its departure
        delay; a vehicle still in the network its time loss and departure delay so far; a vehicle not
        yet inserted its departure delay so far: on a network of one intersection, every vehicle due
        at it), with ``unfinished_veh`` and ``unfinished_delay_s``, those unfinished vehicles and their
        summed delay; ``due_waiting_s``, the vehicle-seconds waited by the vehicles due at the
        intersection (the waiting reward's sum, when the reward is ``waiting`` or ``queue``); ``mean_queue_veh`` (halting vehicles on the
        approaches, time-averaged), ``throughput_veh`` (vehicles that crossed a stop bar),
        ``total_delay_s`` and ``total_waiting_s`` (vehicle-seconds on the approaches, every vehicle
        including those still there), ``vehicles_in_network``, ``vehicles_waiting_to_depart``,
        ``probe_share``, ``sim_seconds``; ``undeparted_veh`` and ``undeparted_delay_s``, the vehicles not yet
        inserted and their summed departure delay; ``longest_standstill_s``, the longest stretch of simulated
        seconds in which vehicles halted on the approaches and none crossed a stop bar (under working control
        at most a green shown to an empty approach and the transition after it; the rest of the episode once
        the junction is deadlocked, vehicles blocking each other inside it with ``time_to_teleport`` -1).
        With ``tripinfo`` (on for RESCO's scenarios), the last
        step's summary also has ``resco_delay_s``, RESCO's delay (:meth:`_resco_delay`), ``tripinfo_delay_s``
        (the mean over the tripinfo entries alone) and ``tripinfo_entries``. Means over no vehicle are NaN.
        """
        if self._sim is None or not self._sim.running:
            if self._episode_summary is not None:
                return dict(self._episode_summary)
            raise RuntimeError("no episode to summarise: call reset() first")
        api = self._sim.api

        def param(key: str) -> float:
            value = api.simulation.getParameter("", key)
            return float(value) if value != "" else math.nan  # "": an older SUMO (1.9) without the statistic

        count = param("device.tripinfo.count")
        legacy = math.isnan(count)  # no trip statistics, nor vehicle.getTimeLoss: only tripinfo's figures
        completed = 0 if legacy else int(count)

        def mean(key: str) -> float:
            return param(key) if completed else math.nan

        # the vehicles not finished: one pass over them, once per summary (not per step)
        unfinished_delay, unfinished = (math.nan, api.vehicle.getIDCount()) if legacy else (0.0, 0)
        for vid in () if legacy else api.vehicle.getIDList():
            unfinished_delay += float(api.vehicle.getTimeLoss(vid)) + float(api.vehicle.getDepartDelay(vid))
            unfinished += 1
        undeparted_delay, undeparted = 0.0, 0
        now = float(api.simulation.getTime())
        for vid in api.simulation.getPendingVehicles():
            delay = now - self._route_departs().get(vid, math.nan) if legacy else float(api.vehicle.getDepartDelay(vid))
            undeparted_delay += max(0.0, delay) if not math.isnan(delay) else math.nan
            undeparted += 1
        unfinished_delay += undeparted_delay
        unfinished += undeparted
        completed_delay = completed * (mean("device.tripinfo.timeLoss") + mean("device.tripinfo.departDelay")) \
            if completed else 0.0
        due = completed + unfinished
        total = self.monitor.total
        pending = self.monitor.measures
        seconds = self.monitor.seconds
        waiting = total.waiting_s + pending.waiting_s
        out = {
            "mean_delay_s": mean("device.tripinfo.timeLoss"),
            "mean_travel_time_s": mean("device.tripinfo.duration"),
            "mean_waiting_time_s": mean("device.tripinfo.waitingTime"),
            "mean_depart_delay_s": mean("device.tripinfo.departDelay"),
            "completed_trips": completed,
            "mean_delay_all_s": (completed_delay + unfinished_delay) / due if due else math.nan,
            "unfinished_veh": unfinished,
            "unfinished_delay_s": unfinished_delay,
            "undeparted_veh": undeparted,
            "undeparted_delay_s": undeparted_delay,
            "mean_queue_veh": waiting / seconds if seconds > 0 else 0.0,
            "throughput_veh": int(total.served + pending.served),
            "total_delay_s": float(total.delay_s + pending.delay_s),
            "total_waiting_s": float(waiting),
            "due_waiting_s": float(total.due_waiting_s + pending.due_waiting_s),
            "vehicles_in_network": int(api.vehicle.getIDCount()),
            "vehicles_waiting_to_depart": undeparted if legacy else int(param("stats.vehicles.waiting")),
            "probe_share": float(self.monitor.probe_share()),
            "sim_seconds": float(seconds),
            "longest_standstill_s": float(self.monitor.longest_standstill_s),
        }
        if legacy:
            out["completed_trips"] = math.nan
        return out

    def _route_departs(self) -> dict[str, float]:
        """Each vehicle's and trip's departure time in the route files (read once; for a SUMO without
        ``vehicle.getDepartDelay`` of a vehicle not yet inserted: SUMO 1.9)."""
        if getattr(self, "_departs", None) is None:
            departs: dict[str, float] = {}
            for path in self.route_files:
                for _event, el in ET.iterparse(path):
                    if el.tag in ("vehicle", "trip") and el.get("depart", "").replace(".", "", 1).isdigit():
                        departs[el.get("id")] = float(el.get("depart"))
                    if el.tag in ("vehicle", "trip", "flow"):
                        el.clear()
            self._departs = departs
        return self._departs

    def render(self) -> np.ndarray | None:
        """``rgb_array``: an HxWx3 uint8 picture of the intersection (probes in orange), each observed unit (lane
        group, named by its movements, or approach) labelled with its estimated count and its true count."""
        if self.render_mode is None:
            return None
        if self._sim is None or not self._sim.running:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from envs.render import IntersectionRenderer

            short = {"through": "T", "left": "L", "right": "R", "uturn": "U"}
            units = [(g.approach, "+".join(short[m] for m in g.movements) + ": ") if isinstance(g, LaneGroup)
                     else (i, "") for i, g in enumerate(self.units)]
            self._renderer = IntersectionRenderer(self.layout, self.net_file, units=units)
        true = self.monitor.lane_counts if self.config.granularity == "lane" else self.monitor.counts
        counts = list(zip(self.unit_estimates().tolist(), true.tolist()))
        return self._renderer.frame(self._sim.api, self.monitor.is_probe, counts)

    def close(self) -> None:
        """Close SUMO and free the libsumo slot. Safe to call more than once."""
        if self._sim is not None and self._sim.running and self._episode_summary is None and self._feed is not None:
            try:
                self._episode_summary = self.episode_summary()
            except Exception:  # noqa: BLE001 - SUMO already gone
                pass
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._sim is not None:
            self._sim.close()
        self._drop_tripinfo(self.tripinfo_path if self.config.tripinfo else None)
        self._closed = True
