"""Shared fixtures: a synthetic signalized approach built from a seed (no SUMO)."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.trips import Trips


def synthetic_approach(seed: int = 0, vehicles: int = 600, headway_s: float = 4.0, free_flow_s: float = 36.0,
                       cycle_s: float = 120.0, green_s: float = 57.0, discharge_s: float = 2.0,
                       step: float = 1.0) -> Trips:
    """Poisson arrivals to a signal with a queue discharging at ``discharge_s`` during green.

    Times are rounded to ``step`` like a simulator's records, so ties occur.
    """
    rng = np.random.default_rng(seed)
    entry = np.round(np.cumsum(rng.exponential(headway_s, vehicles)) / step) * step
    exit_ = np.empty(vehicles)
    last = -np.inf
    for i, t_in in enumerate(entry):
        t = max(t_in + free_flow_s, last + discharge_s)
        if t % cycle_s > green_s:
            t = (t // cycle_s + 1) * cycle_s
        exit_[i] = t
        last = t
    exit_ = np.round(exit_ / step) * step
    middle = np.round((entry + free_flow_s / 2) / step) * step
    middle = np.minimum(np.maximum(middle, entry), exit_)
    return Trips(vehicle_id=np.array([f"v{i}" for i in range(vehicles)]), entry=entry, exit=exit_,
                 is_probe=rng.random(vehicles) < 0.3, middle=middle)


@pytest.fixture(scope="session")
def approach() -> Trips:
    return synthetic_approach()
