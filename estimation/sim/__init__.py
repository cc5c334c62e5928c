"""SUMO simulation of the paper's signalized test approach.

Importing this package starts nothing and reads no environment variable; SUMO runs only
inside worker processes that :func:`simulate_many` spawns.
"""

from estimation.sim.approach import (
    CALIBRATED_VTYPE,
    CAPACITY_VEH_H,
    HETEROGENEOUS_DRIVERS,
    ONE_TYPE_VTYPE,
    PAPER_LENGTHS_M,
    SATURATION_FLOW_VEH_H,
    DriverMix,
    SignalTiming,
    VehicleType,
    build_network,
    downstream_timing,
    upstream_timing,
)
from estimation.sim.run import (
    Scenario,
    empirical_standin,
    load_meta,
    simulate_approach,
    simulate_many,
    simulate_scenario,
    simulate_vc,
    trips_path,
    vc_scenario,
)

__all__ = [
    "CALIBRATED_VTYPE",
    "CAPACITY_VEH_H",
    "DriverMix",
    "HETEROGENEOUS_DRIVERS",
    "ONE_TYPE_VTYPE",
    "PAPER_LENGTHS_M",
    "SATURATION_FLOW_VEH_H",
    "Scenario",
    "SignalTiming",
    "VehicleType",
    "build_network",
    "downstream_timing",
    "empirical_standin",
    "load_meta",
    "simulate_approach",
    "simulate_many",
    "simulate_scenario",
    "simulate_vc",
    "trips_path",
    "upstream_timing",
    "vc_scenario",
]
