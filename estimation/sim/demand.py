"""Random arrivals at the entrance of the network, written as explicit SUMO vehicles."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from estimation.checks import number
from estimation.sim.approach import ROUTE_EDGES, DriverMix, VehicleType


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


DRIVER_STREAM = 7  # the drivers' draws use default_rng([seed, DRIVER_STREAM]), apart from the arrivals'


def routes_xml(departures: Sequence[float], vtype: VehicleType, drivers: DriverMix | None = None,
               seed: int = 0) -> str:
    """A ``.rou.xml`` with one vehicle per departure time (sorted), ids ``v000000``...

    Without ``drivers`` every vehicle has ``vtype``; with a :class:`DriverMix` each vehicle
    ``v000123`` gets its own vType ``d000123`` drawn around ``vtype`` with
    ``numpy.random.default_rng([seed, DRIVER_STREAM])`` (the same seed, the same drivers).
    """
    times = sorted(float(x) for x in departures)
    lines = ["<routes>"]
    if drivers is None:
        lines.append("  " + vtype.xml("car"))
        types = ["car"] * len(times)
    else:
        drawn = drivers.draw(vtype, len(times), np.random.default_rng([seed, DRIVER_STREAM]))
        types = [f"d{i:06d}" for i in range(len(times))]
        lines += ["  " + t.xml(name) for t, name in zip(drawn, types)]
    lines.append(f'  <route id="through" edges="{" ".join(ROUTE_EDGES)}"/>')
    for i, (t, type_id) in enumerate(zip(times, types)):
        lines.append(f'  <vehicle id="v{i:06d}" type="{type_id}" route="through" depart="{t:.2f}" departSpeed="max" departLane="0"/>')
    lines.append("</routes>")
    return "\n".join(lines) + "\n"
