"""What a scenario built from code knows at each junction: its demand, what ``fixed-oracle`` times its plan by,
and where it was measured, its drivers' saturation flow.

The default intersection (:mod:`envs.scenario`) and the default arterial (:mod:`envs.arterial`) know their flows;
a network brought by the user does not (its junctions' ``demand_veh_h`` is ``None``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from envs.arterial import ArterialConfig, signal_demand
from envs.scenario import ENV_DRIVERS, ENV_SATURATION_FLOW_VEH_H, ScenarioConfig, approach_edge


@dataclass(frozen=True)
class Demand:
    """The demand a scenario built from code knows on a junction's approaches (what ``fixed-oracle`` times by).

    :param average: the episode-average demand ``{approach edge: {movement: veh/h}}``.
    :param periods: each demand period's ``begin``, ``end`` and ``demand`` (as ``average``).
    :param saturation_flow_veh_h: the saturation flow per lane its drivers have (veh/h), where it was measured.
    """

    average: dict[str, dict[str, float]]
    periods: list[dict[str, Any]]
    saturation_flow_veh_h: float | None = None

    @classmethod
    def of_periods(cls, periods: list[dict[str, Any]]) -> Demand:
        """The demand of these periods, its average over them (each period weighs the same).

        :param periods: as :attr:`periods`.
        """
        average = {edge: {m: sum(p["demand"][edge][m] for p in periods) / len(periods) for m in flows}
                   for edge, flows in periods[0]["demand"].items()}
        return cls(average, periods)


def scenario_demand(scenario: ScenarioConfig) -> Demand:
    """The default intersection's demand, by approach edge (the scenario's own average and periods).

    :param scenario: the scenario.
    """
    periods = [{"begin": b, "end": e, "demand": {approach_edge(a): f for a, f in d.items()}}
               for (b, e), d in zip(scenario.period_bounds(), scenario.period_demand_veh_h())]
    average = {approach_edge(a): flows for a, flows in scenario.demand_veh_h().items()}
    measured = ENV_SATURATION_FLOW_VEH_H if scenario.drivers == ENV_DRIVERS else None
    return Demand(average, periods, measured)


def arterial_demand(arterial: ArterialConfig | None) -> dict[str, Demand] | None:
    """The default arterial's demand at each signal (:func:`envs.arterial.signal_demand`); ``None`` for a network
    brought by the user.

    :param arterial: the arterial, or ``None``.
    """
    if arterial is None:
        return None
    bounds, demands = arterial.period_bounds(), signal_demand(arterial)
    return {tls: Demand.of_periods([{"begin": b, "end": e, "demand": d[tls]} for (b, e), d in zip(bounds, demands)])
            for tls in arterial.tls_ids}
