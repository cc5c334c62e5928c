"""Random arrivals at the entrance of the network, written as explicit SUMO vehicles."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from estimation.checks import number
from estimation.sim.network import ROUTE_EDGES, VehicleType


def poisson_departures(flow_veh_h: float, horizon_s: float, seed: int) -> np.ndarray:
    """Departure times in ``[0, horizon_s)`` of a Poisson process of ``flow_veh_h``.

    Exponential headways drawn with ``numpy.random.default_rng(seed)``: the same seed gives
    the same times. The first headway is drawn too, so the first vehicle does not leave at 0.
    """
    number("flow (veh/h)", flow_veh_h, 0.0, low_open=True)
    number("horizon (s)", horizon_s, 0.0, low_open=True)
    rng = np.random.default_rng(seed)
    mean_headway = 3600.0 / float(flow_veh_h)
    expected = horizon_s / mean_headway
    chunk = int(expected + 6.0 * math.sqrt(expected) + 16)
    times = np.cumsum(rng.exponential(mean_headway, size=chunk))
    while times[-1] < horizon_s:  # practically never: the chunk covers 6 standard deviations
        times = np.concatenate([times, times[-1] + np.cumsum(rng.exponential(mean_headway, size=chunk))])
    return times[times < horizon_s]


def routes_xml(departures: Sequence[float], vtype: VehicleType) -> str:
    """A ``.rou.xml`` with one vehicle per departure time (sorted), ids ``v000000``..."""
    lines = ["<routes>", "  " + vtype.xml("car"), f'  <route id="through" edges="{" ".join(ROUTE_EDGES)}"/>']
    for i, t in enumerate(sorted(float(x) for x in departures)):
        lines.append(f'  <vehicle id="v{i:06d}" type="car" route="through" depart="{t:.2f}" departSpeed="max" departLane="0"/>')
    lines.append("</routes>")
    return "\n".join(lines) + "\n"
