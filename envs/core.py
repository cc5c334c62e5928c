"""The simulation both environments run: one SUMO, its clock, the probe draws and a junction per signal.

:class:`Core` is what sumo-rl's ``SumoEnvironment`` is to its ``TrafficSignal``s: it starts (or reloads) SUMO,
runs the clock one decision interval at a time, draws which departing vehicles are probes (once per vehicle,
for every junction), reads every junction's detectors and edges once per simulated second
(:class:`envs.reads.StepReads`) and hands each :class:`envs.junction.Junction` its part. The single-intersection
env (:class:`envs.intersection.ProbeCountIntersectionEnv`) is the Gymnasium face of a core with one junction,
the network env (:class:`envs.network.ProbeCountNetworkEnv`) the PettingZoo face of one with a junction per
signal.

One simulated second, in order: SUMO's step; the readings; the new departures drawn; each junction takes in
the second (loop passes, probe entries, exits, moves and reports, measures) and its signal advances its clock
(yellow, all-red, max green); the estimators that read positions or the signal run their updates; an
observer of every step (:attr:`Core.every_step`) runs last.
"""

from __future__ import annotations

import hashlib
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Callable

import numpy as np

from envs.config import EnvConfig
from envs.counts import loops_file_text
from envs.demand import Demand
from envs.junction import Junction
from envs.layout import IntersectionLayout
from envs.probes import ProbeDraws
from envs.reads import IdIndex, StepReads
from envs.results import EpisodeSummary
from envs.scenario import default_cache_dir
from envs.sumo import SumoSimulation, is_sumo_error
from estimation.checks import number
from estimation.files import write_text


class Core:
    """One SUMO simulation, its clock (:attr:`StepReads.time`), the probe draws and a :class:`Junction` per controlled signal.

    :param config: the environment's configuration.
    :param net_file: the network.
    :param route_files: its routes.
    :param additional: additional files of the scenario (a ``sumocfg``'s), besides the loops.
    :param layouts: each controlled signal's layout, in the order of its junctions.
    :param demands: each signal's demand where the scenario knows it.
    :param owner: the environment (the process's libsumo slot is held for it).
    """

    def __init__(self, config: EnvConfig, net_file: str, route_files: tuple[str, ...], additional: tuple[str, ...],
                 layouts: list[IntersectionLayout], demands: dict[str, Demand] | None,
                 owner: object) -> None:
        self.config = config
        self.net_file = net_file
        self.route_files = tuple(route_files)
        self.additional = tuple(additional)
        self.draws = ProbeDraws(config.lmp)
        self.junctions: dict[str, Junction] = {
            lay.tls_id: Junction(lay, config, self.draws, (demands or {}).get(lay.tls_id)) for lay in layouts}
        self._list = list(self.junctions.values())
        loops, edges, upstream = IdIndex(), IdIndex(), IdIndex()
        places = [(loops.add(j.counts.loop_ids), edges.add(j.measures.edges), upstream.add(j.measures.upstream))
                  for j in self._list]
        self.reads = StepReads(loops.ids, edges.ids, upstream.ids, due=any(j.measures.due for j in self._list),
                               begin=config.begin_time, guards=self._loop_guards(loops.ids, edges.ids))
        for j, (lp, ed, up) in zip(self._list, places):
            j.place(self.reads, lp, ed, up)
        self.loop_file = self._write_loops()
        self.sim: SumoSimulation | None = SumoSimulation(config.backend, owner, binary=config.sumo_binary, gui=config.sumo_gui)
        self.record_events = False  # set True before reset() to keep each junction's probe event stream
        self.every_step: Callable[[float], None] | None = None  # called after every simulation step with its time
        self.keep_tripinfo = False  # with config.tripinfo: keep the episodes' files (tripinfo_path names the last)
        self.tripinfo_path: str | None = None
        self.sumo_seed: int | None = None  # SUMO's --seed of the current episode, drawn from np_random
        self.sumo_args: list[str] = []  # the options SUMO was last started (or reloaded) with
        self._steps_per_action = int(round(config.delta_time / config.step_length))
        self._dt = float(config.step_length)
        self._k = 0
        self.seconds = 0.0
        self.end_time = float(config.begin_time) + float(config.episode_seconds)
        self._departs: dict[str, float] | None = None
        self._last: EpisodeSummary | None = None  # the summary of the episode that ended (or was closed)
        self._started = False

    def _loop_guards(self, loop_ids: list[str], edge_ids: list[str]) -> list[int]:
        """For each loop, the approach edge whose vehicles it waits for (:class:`StepReads`'s ``guards``): the loop's
        lane is one of the edge's and longer than a vehicle at twice the speed limit drives in a step, plus 15 m of
        vehicle; ``-1`` (read every step) otherwise."""
        where = {e: i for i, e in enumerate(edge_ids)}
        guard: dict[str, int] = {}
        dt = float(self.config.step_length)
        for j in self._list:
            lengths = {lane: (length, ap.speed_limit, ap.edge) for ap in j.layout.approaches
                       for lane, length in zip(ap.lanes, ap.lane_lengths)}
            for det, lane in zip(j.counts.loop_ids, j.counts.loop_lanes):
                length, limit, edge = lengths.get(lane, (0.0, 0.0, None))
                guard.setdefault(det, where[edge] if edge is not None and length > 2 * limit * dt + 15.0 else -1)
        return [guard[det] for det in loop_ids]

    @property
    def time(self) -> float:
        """The simulation time (s): that of the last step read."""
        return self.reads.time

    @property
    def done(self) -> bool:
        """Whether the episode's time is up."""
        return self.reads.time >= self.end_time - 1e-9

    @property
    def api(self) -> Any:
        """The running simulation's libsumo module or TraCI connection (``None`` when not running)."""
        return self.sim.api if self.sim is not None else None

    def _write_loops(self) -> str:
        text = loops_file_text([j.counts.loops_xml() for j in self._list])
        folder = (Path(self.config.cache_dir) if self.config.cache_dir else default_cache_dir()) / "detectors"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"loops-{hashlib.sha256(text.encode()).hexdigest()[:16]}.add.xml"
        if not path.is_file():
            write_text(path, text)
        return str(path)

    def sumo_options(self, seed: int) -> list[str]:
        """SUMO's command line (without the binary) for an episode with SUMO's ``--seed`` ``seed``."""
        c = self.config
        if c.sumocfg is not None:
            args = ["-c", c.sumocfg]
        else:
            args = ["-n", self.net_file, "-r", ",".join(self.route_files)]
        args += ["--additional-files", ",".join(list(self.additional) + [self.loop_file])]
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

    # -- an episode ------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, lmp: float | None = None) -> None:
        """Start (or reload) SUMO and begin an episode: SUMO's seed and the probe draws come from ``rng``.

        :param rng: the environment's ``np_random``.
        :param lmp: this episode's LMP (the probe draws' and the estimators' rho); ``None``: the configuration's.
        :raises RuntimeError: the simulation was closed.
        """
        if self.sim is None:
            raise RuntimeError("the environment is closed")
        if lmp is not None:
            number("options lmp", lmp, 0.0, 1.0, low_open=True)
        for j in self._list:
            j.set_lmp(lmp)
        self.draws.lmp = float(self.config.lmp if lmp is None else lmp)
        self.sumo_seed = int(rng.integers(0, 2**31 - 1))
        previous_tripinfo = self._new_tripinfo()
        self.sumo_args = self.sumo_options(self.sumo_seed)
        self.sim.start(self.sumo_args)
        if previous_tripinfo != self.tripinfo_path:  # a reload wrote the previous episode's file: not read
            self._drop_tripinfo(previous_tripinfo)
        api = self.sim.api
        begin = float(self.config.begin_time)
        try:
            self.draws.reset(rng)
            self.reads.start(api, subscribe=self.sim.backend == "traci")
            for j in self._list:
                j.start(api, begin, record=self.record_events)
        except Exception as exc:  # noqa: BLE001 - libsumo and TraCI raise their own exception classes
            if not is_sumo_error(exc):
                raise
            raise self.sim.wrap_error(exc, begin) from None
        self.reads.time = begin
        self._k = 0
        self.seconds = 0.0
        self._last = None
        self._started = True

    def run(self, actions: dict[str, int]) -> dict[str, bool]:
        """Ask each junction's signal for its green (those left out keep theirs), run ``delta_time`` simulated
        seconds; whether each switch was granted.

        :param actions: a green index per signal id, checked by the caller.
        """
        switched = {tls: j.signal.request(actions[tls]) if tls in actions else False
                    for tls, j in self.junctions.items()}
        dt = self._dt
        begin = float(self.config.begin_time)
        sim_step, read, reads, draw = self.sim.raw_step, self.reads.read, self.reads, self.draws.step
        junctions = self._list
        ticks = [j.signal.after_step for j in junctions]
        every = [j for j in junctions if j.every_second]
        observer = self.every_step
        paint = self._paint if self.config.sumo_gui else None
        k = self._k
        t = reads.time
        try:  # every SUMO call of the interval: a SUMO error closes SUMO and becomes a SumoError
            for _ in range(self._steps_per_action):
                k += 1
                t = begin + k * dt
                sim_step()
                reads.time = t
                read()
                reads.new_probes = draw(reads.departed)
                if paint is not None and reads.departed:  # sumo-gui: each vehicle in its colour of the frames
                    paint(reads.departed, reads.new_probes)
                for j, tick in zip(junctions, ticks):
                    j.after_second(t, dt)
                    tick(dt)
                for j in every:
                    j.feed_signal(t)
                    j.feed.advance(t)
                self.seconds += dt
                if observer is not None:  # an observer of every simulation step (accuracy, traces)
                    for j in junctions:
                        if not j.every_second:
                            j.feed.advance(t)
                    observer(t)
            for j in junctions:
                j.signal.sync()
        except Exception as exc:  # noqa: BLE001 - libsumo and TraCI raise their own exception classes
            if not is_sumo_error(exc):
                raise
            raise self.sim.wrap_error(exc, t) from None
        self._k = k
        return switched

    def _paint(self, departed: list | tuple, probes: list | tuple) -> None:
        """sumo-gui: the departed vehicles coloured as the frames draw them (probes orange, the others blue); a
        colour changes nothing of the simulation."""
        from envs.render import PROBE_COLOR, VEHICLE_COLOR

        set_color = self.sim.api.vehicle.setColor
        probe = set(probes)
        for vid in departed:
            set_color(vid, (*(PROBE_COLOR if vid in probe else VEHICLE_COLOR), 255))

    # -- the episode's measures --------------------------------------------------------------
    def summary(self) -> EpisodeSummary:
        """The episode's measures so far: SUMO's trip statistics, the vehicles not finished, each junction's."""
        api = self.sim.api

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
        return EpisodeSummary(
            mean_delay_s=mean("device.tripinfo.timeLoss"), mean_travel_time_s=mean("device.tripinfo.duration"),
            mean_waiting_time_s=mean("device.tripinfo.waitingTime"),
            mean_depart_delay_s=mean("device.tripinfo.departDelay"),
            completed_trips=math.nan if legacy else completed,
            mean_delay_all_s=(completed_delay + unfinished_delay) / due if due else math.nan,
            unfinished_veh=unfinished, unfinished_delay_s=unfinished_delay, undeparted_veh=undeparted,
            undeparted_delay_s=undeparted_delay, vehicles_in_network=int(api.vehicle.getIDCount()),
            vehicles_waiting_to_depart=undeparted if legacy else int(param("stats.vehicles.waiting")),
            probe_share=float(self.draws.share()), sim_seconds=float(self.seconds),
            junctions={tls: j.summary() for tls, j in self.junctions.items()})

    def end(self) -> EpisodeSummary:
        """The summary of the episode whose time is up; with ``tripinfo``, SUMO closed and RESCO's delay read from
        its tripinfo file (:meth:`resco_delay`)."""
        summary = self.summary()
        if self.config.tripinfo:
            summary = self.resco_delay(summary)
        self._last = summary
        return summary

    def episode(self) -> EpisodeSummary:
        """The episode's measures so far, or the last episode's once it ended (or the simulation was closed)."""
        if self._last is not None and (not self.running or self.done):
            return self._last
        if not self.running:
            raise RuntimeError("no episode to summarise: call reset() first")
        return self.summary()

    def resco_delay(self, summary: EpisodeSummary) -> EpisodeSummary:
        """``summary`` with RESCO's delay of the episode that just ended: SUMO is closed (it writes the unfinished
        vehicles' tripinfo then), the file read. RESCO (``utils/readXML.py``) averages ``timeLoss + departDelay``
        over the tripinfo entries and the vehicles never inserted (each delayed from its departure time to the
        end); the same here, the latter the vehicles still waiting to be inserted at the end (``undeparted_*``)."""
        from dataclasses import replace

        from envs.resco import read_tripinfo_delay

        self.sim.stop()
        mean, n = read_tripinfo_delay(self.tripinfo_path)
        total = mean * n if n else 0.0
        self._drop_tripinfo(self.tripinfo_path)
        due = n + summary.undeparted_veh
        return replace(summary, resco_delay_s=(total + summary.undeparted_delay_s) / due if due else math.nan,
                       tripinfo_delay_s=mean, tripinfo_entries=int(n))

    def _route_departs(self) -> dict[str, float]:
        """Each vehicle's and trip's departure time in the route files (read once; for a SUMO without
        ``vehicle.getDepartDelay`` of a vehicle not yet inserted: SUMO 1.9)."""
        if self._departs is None:
            departs: dict[str, float] = {}
            for path in self.route_files:
                for _event, el in ET.iterparse(path):
                    if el.tag in ("vehicle", "trip") and el.get("depart", "").replace(".", "", 1).isdigit():
                        departs[el.get("id")] = float(el.get("depart"))
                    if el.tag in ("vehicle", "trip", "flow"):
                        el.clear()
            self._departs = departs
        return self._departs

    # -- files and closing ---------------------------------------------------------------------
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

    def __getstate__(self) -> dict[str, Any]:
        """A copy without its simulation (only made before the first reset): :meth:`renew` gives it one."""
        state = dict(self.__dict__)
        state["sim"] = None
        return state

    def renew(self, owner: object) -> None:
        """A simulation object of its own, after a copy.

        :param owner: the environment the copy belongs to.
        """
        self.sim = SumoSimulation(self.config.backend, owner, binary=self.config.sumo_binary,
                                  gui=self.config.sumo_gui)

    @property
    def running(self) -> bool:
        """Whether SUMO runs (an episode can be stepped)."""
        return self.sim is not None and self.sim.running

    def close(self) -> None:
        """Close SUMO and free the libsumo slot (the episode under way is summarised first). Safe to call more
        than once."""
        if self.running and self._started and self._last is None:
            try:
                self._last = self.summary()
            except Exception:  # noqa: BLE001 - SUMO already gone
                pass
        for j in self._list:
            j.close()
        if self.sim is not None:
            self.sim.close()
        self._drop_tripinfo(self.tripinfo_path if self.config.tripinfo else None)
