"""Measure the saturation flow and the capacity SUMO delivers at the downstream stop bar.

Both are measured on trips of a real run of the approach under oversaturated demand:

* **saturation flow**: 3600 / mean discharge headway of the standing queue at the stop bar.
  In each downstream green, the queue is the vehicles that would have reached the stop bar
  before the green started had they driven at the speed limit (``entry + L / v < onset``);
  they cross in order, and the headways from the 5th queued vehicle on (the first four carry
  the start-up lost time, as in the HCM) are averaged over all cycles.
* **capacity**: vehicles crossing the stop bar per hour over the whole window.

With the upstream signal on the same plan, the approach receives at most what the upstream
signal discharges, so the measured capacity is that of the pair of signals, as in the paper's
network.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from estimation.checks import InputError
from estimation.sim.approach import CAPACITY_VEH_H, SATURATION_FLOW_VEH_H
from estimation.sim.headways import QUEUE_SKIP, HeadwayStats, queue_headways
from estimation.sim.run import Scenario, simulate_scenario, vc_scenario
from estimation.trips import Trips


@dataclass(frozen=True)
class Calibration:
    """Measured saturation flow and capacity, next to the paper's."""

    saturation_flow_veh_h: float
    capacity_veh_h: float
    headways: int
    cycles: int
    mean_queue_at_onset: float

    @property
    def saturation_error(self) -> float:
        """Relative error of the saturation flow against the paper's 1800 veh/h."""
        return self.saturation_flow_veh_h / SATURATION_FLOW_VEH_H - 1.0

    @property
    def capacity_error(self) -> float:
        """Relative error of the capacity against the paper's 855 veh/h."""
        return self.capacity_veh_h / CAPACITY_VEH_H - 1.0

    def report(self) -> str:
        """A small table: measured, paper, relative error."""
        return "\n".join([
            f"{'':18s} {'SUMO':>8s} {'paper':>8s} {'error':>8s}",
            f"{'saturation flow':18s} {self.saturation_flow_veh_h:8.1f} {SATURATION_FLOW_VEH_H:8.1f} {100 * self.saturation_error:+7.1f}%"
            f"   veh/h/lane, {self.headways} queue headways",
            f"{'capacity':18s} {self.capacity_veh_h:8.1f} {CAPACITY_VEH_H:8.1f} {100 * self.capacity_error:+7.1f}%"
            f"   veh/h, {self.cycles} cycles, {self.mean_queue_at_onset:.1f} veh queued at green onset",
        ])


def measure(trips: Trips, scenario: Scenario) -> Calibration:
    """Saturation flow and capacity at the downstream stop bar from a run's trips."""
    return measure_with_headways(trips, scenario)[0]


def measure_with_headways(trips: Trips, scenario: Scenario) -> tuple[Calibration, HeadwayStats]:
    """:func:`measure` and the headways' statistics (:mod:`estimation.sim.headways`)."""
    timing = scenario.timing
    onsets = timing.green_starts(0.0, scenario.duration_s - timing.cycle_s)
    headways, queues = queue_headways(trips, scenario.length_m, onsets, timing.green_s + timing.yellow_s, QUEUE_SKIP)
    if len(headways) < 10:
        raise InputError(
            f"{scenario.label()}: only {len(headways)} queue discharge headways; "
            "use an oversaturated demand on a long approach"
        )
    served = np.count_nonzero((trips.exit >= 0) & (trips.exit < scenario.duration_s))
    calibration = Calibration(
        saturation_flow_veh_h=3600.0 / float(np.mean(headways)),
        capacity_veh_h=served * 3600.0 / scenario.duration_s,
        headways=len(headways),
        cycles=len(onsets),
        mean_queue_at_onset=float(np.mean(queues)),
    )
    return calibration, HeadwayStats.of(headways, len(onsets))


def calibration_scenario(duration_s: float = 3600.0, seed: int = 1, **kwargs: object) -> Scenario:
    """The run calibration uses: 400 m, v/c 1.2 (1026 veh/h), ``duration_s`` after warm-up."""
    return vc_scenario(400.0, 1.2, seed, duration_s=duration_s, **kwargs)


def calibrate(
    duration_s: float = 3600.0, seed: int = 1, cache_dir: str | os.PathLike | None = None, **kwargs: object
) -> Calibration:
    """Simulate (or load) the calibration scenario and measure it."""
    scenario = calibration_scenario(duration_s, seed, **kwargs)
    return measure(simulate_scenario(scenario, cache_dir), scenario)


def study_headways(
    duration_s: float = 3600.0, seed: int = 1, vc: float = 1.2, cache_dir: str | os.PathLike | None = None,
    **kwargs: object
) -> tuple[Calibration, HeadwayStats]:
    """Simulate (or load) 400 m at ``vc`` (the calibration run at 1.2) and measure its discharge headways."""
    scenario = vc_scenario(400.0, vc, seed, duration_s=duration_s, **kwargs)
    return measure_with_headways(simulate_scenario(scenario, cache_dir), scenario)
