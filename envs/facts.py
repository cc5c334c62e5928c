"""What a controller reads of a junction: its static facts, from its layout and the environment's arguments.

:class:`JunctionFacts` is the part of :class:`envs.junction.Junction` that says what the intersection is (its
approaches, lane groups, greens, movements, outgoing lanes, timing, the demand a scenario built from code knows);
nothing here reads SUMO. The single-intersection env exposes the same facts as its own
(:class:`envs.intersection.ProbeCountIntersectionEnv`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.config import EnvConfig
from envs.demand import Demand
from envs.layout import Approach, IntersectionLayout, LaneGroup

SATURATION_FLOW_VEH_H_PER_LANE = 1800.0


class JunctionFacts:
    """The static facts of one signal (the base of :class:`envs.junction.Junction`, which sets the attributes).

    :ivar layout: the intersection.
    :ivar config: the environment's arguments.
    :ivar units: the observed units (lane groups or approaches).
    """

    layout: IntersectionLayout
    config: EnvConfig
    units: tuple[LaneGroup | Approach, ...]
    _demand: Demand | None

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
        """The scenario's episode-average demand on the approaches ``{approach edge: {movement: veh/h}}`` where it
        is known (the default intersection and arterial), else ``None``."""
        return None if self._demand is None else self._demand.average

    @property
    def period_demand_veh_h(self) -> list[dict[str, Any]] | None:
        """Each demand period's ``begin``, ``end`` and ``demand`` (as :attr:`demand_veh_h`), where it is known."""
        return None if self._demand is None else self._demand.periods

    @property
    def saturation_flow_veh_h_per_lane(self) -> float:
        """Saturation flow per lane (veh/h) for Webster's method: the scenario's drivers' where it was measured
        (1,720 on the default intersection, ``python -m train.headways``), else HCM's nominal 1,800."""
        measured = None if self._demand is None else self._demand.saturation_flow_veh_h
        return SATURATION_FLOW_VEH_H_PER_LANE if measured is None else float(measured)

    @property
    def timing(self) -> dict[str, float]:
        """Signal timing constraints and the decision interval (s)."""
        c = self.config
        return {"delta_time": c.delta_time, "min_green": c.min_green, "max_green": c.max_green,
                "yellow_time": c.yellow_time, "all_red_time": c.all_red_time}

    def stretch_of(self, unit: LaneGroup | Approach) -> Any:
        """The :class:`estimation.config.Stretch` an estimator of ``unit`` (a lane group or an approach) covers."""
        from estimation.config import Stretch

        return Stretch(length_m=float(unit.length), lanes=len(unit.lanes), jam_spacing_m=float(self.config.jam_spacing_m),
                       speed_limit_mps=float(unit.speed_limit), storage_veh=float(unit.jam_capacity))
