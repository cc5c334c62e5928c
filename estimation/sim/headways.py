"""Saturated queue discharge headways at the stop bar, measured on SUMO output.

A green's standing queue is the vehicles that would have reached the stop bar before the
green started had they driven at the speed limit and that cross during that green (its
yellow included). They cross in order; the headway of queue position ``i`` is its stop-bar
time minus that of position ``i - 1``. The first :data:`QUEUE_SKIP` positions carry the
start-up lost time and are left out, as in the HCM: the headways counted are those of the
5th queued vehicle on, in every green, pooled.

* :func:`queue_headways` measures them on a study run's trips (the E1 loop at the stop bar);
* :func:`measure_sumo_headways` runs a network of your own (the env's default scenario, for
  instance) in libsumo with E1 loops at the ends of the given lanes and measures the same
  from the loops and the signal states, in the calling process.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from estimation.checks import InputError
from estimation.sim.approach import SPEED_LIMIT_MS, pypi_sumo_home
from estimation.trips import Trips

QUEUE_SKIP = 4  # headways counted from the 5th queued vehicle


@dataclass(frozen=True)
class HeadwayStats:
    """Summary of saturated discharge headways (s)."""

    mean_s: float
    sd_s: float
    median_s: float
    p10_s: float
    p90_s: float
    count: int
    greens: int

    @property
    def saturation_flow_veh_h(self) -> float:
        """3600 over the mean headway."""
        return 3600.0 / self.mean_s

    @classmethod
    def of(cls, headways: Sequence[float], greens: int) -> "HeadwayStats":
        """The statistics of ``headways`` (at least 10), measured over ``greens`` greens."""
        h = np.asarray(headways, dtype=float)
        if h.size < 10:
            raise InputError(f"only {h.size} saturated discharge headways; use an oversaturated demand")
        p10, median, p90 = np.percentile(h, [10, 50, 90])
        return cls(mean_s=float(h.mean()), sd_s=float(h.std(ddof=1)), median_s=float(median), p10_s=float(p10),
                   p90_s=float(p90), count=int(h.size), greens=int(greens))

    def to_dict(self) -> dict:
        """JSON-able form, with the saturation flow."""
        return {**asdict(self), "saturation_flow_veh_h": self.saturation_flow_veh_h}

    def line(self) -> str:
        """One line: mean, SD, count."""
        return (f"mean {self.mean_s:.3f} s, SD {self.sd_s:.3f} s (median {self.median_s:.2f}, 10-90 % "
                f"{self.p10_s:.2f}-{self.p90_s:.2f} s), {self.count} headways in {self.greens} greens, "
                f"saturation flow {self.saturation_flow_veh_h:.0f} veh/h/lane")


def queue_headways(trips: Trips, length_m: float, green_onsets: Sequence[float], discharge_s: float,
                   skip: int = QUEUE_SKIP) -> tuple[np.ndarray, list[int]]:
    """Headways from queue position ``skip + 1`` on in each green; and the queue length at each onset.

    :param trips: the approach's trips (stop-bar time ``exit``).
    :param length_m: approach length (m): a vehicle is queued at an onset if ``entry + L / v``
        is before it (``v`` the speed limit).
    :param green_onsets: the greens' onsets (s) in the trips' time frame.
    :param discharge_s: green plus yellow (s): a queued vehicle crosses within it after the onset.
    """
    free_flow_s = length_m / SPEED_LIMIT_MS
    order = np.argsort(trips.exit, kind="stable")
    exits = trips.exit[order]
    entries = trips.entry[order]
    headways: list[float] = []
    queues: list[int] = []
    for onset in green_onsets:
        in_green = (exits >= onset) & (exits < onset + discharge_s)
        idx = np.flatnonzero(in_green & ((entries + free_flow_s) < onset))
        queues.append(len(idx))
        if len(idx) > skip + 1:
            headways.extend(np.diff(exits[idx])[skip:].tolist())
    return np.asarray(headways, dtype=float), queues


def measure_sumo_headways(net_file: str | os.PathLike, route_file: str | os.PathLike, lanes: Sequence[str],
                          seed: int, end_s: float, begin_s: float = 0.0, step_s: float = 1.0,
                          skip: int = QUEUE_SKIP) -> tuple[HeadwayStats, dict]:
    """Run ``net_file`` with ``route_file`` in libsumo (``--seed seed``) and measure each lane's discharge.

    Each lane in ``lanes`` gets an E1 loop at its end (the stop bar). A lane's green onset is a step
    at which its link (the signal controlling the lane) turns green; its queue is the vehicles
    standing (speed below 0.1 m/s) on the lane then, in the order they cross the loop during that
    green. Runs in the calling process: libsumo allows one simulation per process.

    :return: the pooled statistics and, per lane, its own.
    """
    os.environ["SUMO_HOME"] = pypi_sumo_home()
    import libsumo

    if not lanes:
        raise InputError("give at least one lane")
    with tempfile.TemporaryDirectory(prefix="headways-") as tmp:
        loops = "".join(f'  <inductionLoop id="hw{i}" lane="{lane}" pos="-0.1" period="100000" file="NUL"/>\n'
                        for i, lane in enumerate(lanes))
        additional = Path(tmp, "loops.add.xml")
        additional.write_text(f"<additional>\n{loops}</additional>\n")
        libsumo.start(["sumo", "-n", str(net_file), "-r", str(route_file), "--additional-files", str(additional),
                       "--begin", f"{begin_s:g}", "--step-length", f"{step_s:g}", "--seed", str(seed),
                       "--time-to-teleport", "-1", "--no-step-log", "true", "--no-warnings", "true",
                       "--duration-log.disable", "true", "--xml-validation", "never"])
        try:
            links = {}
            for lane in lanes:
                found = [(tls, i) for tls in libsumo.trafficlight.getIDList()
                         for i, group in enumerate(libsumo.trafficlight.getControlledLinks(tls))
                         if any(link[0] == lane for link in group)]
                if not found:
                    raise InputError(f"lane {lane} is controlled by no traffic light")
                links[lane] = found[0]
            was_green = {lane: True for lane in lanes}
            queue: dict[str, list[str]] = {lane: [] for lane in lanes}  # the current green's queue, front first
            crossed: dict[str, list[tuple[str, float]]] = {lane: [] for lane in lanes}
            per_lane: dict[str, list[float]] = {lane: [] for lane in lanes}
            greens = {lane: 0 for lane in lanes}

            def close(lane: str) -> None:
                members = set(queue[lane])
                times = [t for vid, t in crossed[lane] if vid in members]
                if len(times) > skip + 1:
                    per_lane[lane].extend(np.diff(times)[skip:].tolist())

            while libsumo.simulation.getTime() < end_s and libsumo.simulation.getMinExpectedNumber() > 0:
                libsumo.simulationStep()
                for i, lane in enumerate(lanes):
                    tls, link = links[lane]
                    green = libsumo.trafficlight.getRedYellowGreenState(tls)[link] in "Gg"
                    if green and not was_green[lane]:
                        close(lane)
                        standing = [(libsumo.vehicle.getLanePosition(v), v) for v in libsumo.lane.getLastStepVehicleIDs(lane)
                                    if libsumo.vehicle.getSpeed(v) < 0.1]
                        queue[lane] = [v for _, v in sorted(standing, reverse=True)]
                        crossed[lane] = []
                        greens[lane] += 1
                    was_green[lane] = green
                    for vid, _length, t_front, _t_leave, _type in libsumo.inductionloop.getVehicleData(f"hw{i}"):
                        if not crossed[lane] or crossed[lane][-1][0] != vid:
                            crossed[lane].append((vid, float(t_front)))
            for lane in lanes:
                close(lane)
        finally:
            libsumo.close()
    pooled = [h for lane in lanes for h in per_lane[lane]]
    stats = HeadwayStats.of(pooled, sum(greens.values()))
    lanes_out = {}
    for lane in lanes:
        h = per_lane[lane]
        lanes_out[lane] = {"mean_s": float(np.mean(h)) if h else math.nan,
                           "sd_s": float(np.std(h, ddof=1)) if len(h) > 1 else math.nan, "count": len(h)}
    return stats, lanes_out
