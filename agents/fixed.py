"""Fixed-time control: Webster's cycle and splits from the scenario's demand, or given greens,
or (with a user's network) the network's own static program.

Webster (1958): with the critical flow ratio ``y_p`` of each phase (the highest lane flow
it serves over the lane's saturation flow), ``Y = sum(y_p)`` and the lost time ``L`` (per
phase, yellow + all-red), the optimal cycle is ``C0 = (1.5 L + 5) / (1 - Y)`` and the
effective green ``C - L`` is split in proportion to ``y_p``. Greens are then held to
``[min_green, max_green]`` (the excess or shortfall is shared by the other phases) and
rounded to the decision interval, since the controller can only switch at decisions.

On the default scenario the plan is a time-of-day plan by default: one Webster plan per
demand period (``env.period_demand_veh_h``), as practitioners time a signal for its peak
periods. ``plan="average"`` times one plan on the episode-average demand instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.base import green_elapsed_s
from estimation.checks import InputError, choice, number

MAX_CYCLE_S = 180.0
Y_CAP = 0.95  # Webster's formula diverges as Y -> 1: beyond this the cycle is MAX_CYCLE_S


def webster_plan(critical_ratios: Sequence[float], lost_time_s: float, min_green: float, max_green: float,
                 step: float = 1.0, max_cycle: float = MAX_CYCLE_S) -> tuple[float, tuple[float, ...]]:
    """Webster's cycle and greens for the given critical flow ratios.

    :param critical_ratios: ``y_p`` of each phase, in phase order (>= 0).
    :param lost_time_s: total lost time per cycle ``L`` (s).
    :param min_green: shortest green (s).
    :param max_green: longest green (s).
    :param step: greens are rounded to a multiple of this (the decision interval).
    :param max_cycle: cycle used when ``Y`` reaches :data:`Y_CAP`, and the cycle's upper bound.
    :return: the cycle (lost time plus the rounded greens) and the greens (s).
    """
    y = np.asarray(critical_ratios, dtype=np.float64)
    if y.ndim != 1 or len(y) == 0 or np.any(~np.isfinite(y)) or np.any(y < 0):
        raise InputError(f"critical_ratios must be a non-empty list of numbers >= 0; got {critical_ratios!r}")
    if min_green > max_green:
        raise InputError(f"min_green ({min_green}) must be <= max_green ({max_green})")
    total = float(y.sum())
    n = len(y)
    if total >= Y_CAP:
        cycle = max_cycle
    else:
        cycle = (1.5 * lost_time_s + 5.0) / (1.0 - total)
    cycle = min(max(cycle, lost_time_s + n * min_green), max(max_cycle, lost_time_s + n * min_green))
    effective = cycle - lost_time_s
    weights = y if total > 0 else np.ones(n)
    greens = np.zeros(n)
    fixed = np.zeros(n, dtype=bool)
    for _ in range(n + 1):  # each pass fixes at least one phase at a bound, or ends
        free = ~fixed
        if not free.any():
            break
        left = effective - greens[fixed].sum()
        share = weights[free] / weights[free].sum() if weights[free].sum() > 0 else np.full(free.sum(), 1 / free.sum())
        greens[free] = left * share
        low, high = greens < min_green - 1e-9, greens > max_green + 1e-9
        if not ((low | high) & free).any():
            break
        greens[free & low] = min_green
        greens[free & high] = max_green
        fixed |= low | high
    greens = np.clip(greens, min_green, max_green)
    lo = math.ceil(min_green / step - 1e-9) * step
    hi = max(lo, math.floor(max_green / step + 1e-9) * step)
    rounded = tuple(float(min(max(round(g / step) * step, lo), hi)) for g in greens)
    return float(lost_time_s + sum(rounded)), rounded


def critical_ratios(env: Any, demand: dict[str, dict[str, float]]) -> list[float]:
    """``y_p`` of each green phase: the highest flow per lane it serves / saturation flow per lane.

    A movement's flow is shared equally by the lanes it can use; a lane's flow is the sum
    over its movements.

    :param env: the environment (``env.unwrapped`` is read).
    :param demand: ``{approach edge: {movement: veh/h}}`` (as ``env.demand_veh_h``).
    """
    u = env.unwrapped
    ids = u.approach_ids
    lanes_of: dict[tuple[int, str], set[str]] = {}
    for phase in u.phase_movements:
        for a, move, in_lane, _out in phase:
            lanes_of.setdefault((a, move), set()).add(in_lane)
    lane_flow: dict[str, float] = {}
    for (a, move), lanes in lanes_of.items():
        flow = float(demand.get(ids[a], {}).get(move, 0.0))
        for lane in lanes:
            lane_flow[lane] = lane_flow.get(lane, 0.0) + flow / len(lanes)
    sat = float(u.saturation_flow_veh_h_per_lane)
    return [max((lane_flow[ln] for _a, _m, ln, _o in phase), default=0.0) / sat for phase in u.phase_movements]


class FixedTimeController:
    """Fixed-time signal plan, cycling through the greens in plan order.

    :param greens: green durations (s), one per green phase, in plan order; ``None``:
        Webster from the scenario's demand (default scenario), or the network's own
        program (a user's network, which has no demand the controller knows of).
    :param plan: with Webster: ``"periods"`` (one plan per demand period, default) or
        ``"average"`` (one plan for the episode-average demand).
    :param max_cycle: upper bound of Webster's cycle (s).
    """

    name = "fixed"

    def __init__(self, greens: Sequence[float] | None = None, plan: str = "periods",
                 max_cycle: float = MAX_CYCLE_S) -> None:
        choice("plan", plan, ("periods", "average"))
        if greens is not None:
            greens = tuple(number("greens", g, 0.0, low_open=True) for g in greens)
            if not greens:
                raise InputError("greens must be positive durations in seconds; got none")
        self.greens = greens
        self.plan = plan
        self.max_cycle = float(max_cycle)
        self.schedule: list[tuple[float, float, tuple[float, ...]]] = []  # (begin, end, greens)
        self.cycles: list[float] = []
        self.uses_network_program = False
        self._max_green = 60.0
        self._n = 0

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """A user's network without given greens runs its own program's phases as a static program.

        :param config: the :class:`envs.config.EnvConfig` the environment would get.
        """
        if self.greens is None and not config.default_scenario:
            return {"signal_control": "sumo", "sumo_program": "static"}
        return {"signal_control": "agent"}

    def reset(self, env: Any) -> None:
        """Compute the plan (nothing to compute when the network's program runs).

        :param env: the environment, right after ``reset()``.
        """
        u = env.unwrapped
        timing = u.timing
        self._max_green = float(timing["max_green"])
        self._n = len(u.green_states)
        self.uses_network_program = u.config.signal_control == "sumo"
        if self.uses_network_program:  # the env runs the network's phases as a static program
            self.schedule = []
            return
        if self.greens is not None:
            if len(self.greens) != self._n:
                raise InputError(f"greens: {len(self.greens)} durations given for {self._n} green phases")
            self.schedule = [(-math.inf, math.inf, self.greens)]
            self.cycles = [sum(self.greens) + self._n * (timing["yellow_time"] + timing["all_red_time"])]
            return
        lost = self._n * (timing["yellow_time"] + timing["all_red_time"])
        if self.plan == "periods" and u.period_demand_veh_h:
            periods = [(p["begin"], p["end"], p["demand"]) for p in u.period_demand_veh_h]
        else:
            periods = [(-math.inf, math.inf, u.demand_veh_h)]
        self.schedule, self.cycles = [], []
        for begin, end, demand in periods:
            cycle, greens = webster_plan(critical_ratios(u, demand), lost, timing["min_green"], timing["max_green"],
                                         step=timing["delta_time"], max_cycle=self.max_cycle)
            self.schedule.append((begin, end, greens))
            self.cycles.append(cycle)
        self.schedule[0] = (-math.inf,) + self.schedule[0][1:]
        self.schedule[-1] = self.schedule[-1][:1] + (math.inf, self.schedule[-1][2])

    def greens_at(self, t: float) -> tuple[float, ...]:
        """The plan's greens in force at simulation time ``t``.

        :param t: simulation time (s).
        """
        for begin, end, greens in self.schedule:
            if begin <= t < end:
                return greens
        return self.schedule[-1][2]

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """Keep the green until its planned duration, then ask for the next green in plan order.

        :param obs: the observation (its time-in-phase entry is read).
        :param info: the info (``phase``, ``in_transition``, ``sim_time``).
        """
        g = int(info["phase"])
        if self.uses_network_program or info["in_transition"]:
            return g
        greens = self.greens_at(float(info["sim_time"]))
        if green_elapsed_s(obs, self._max_green) >= greens[g] - 1e-3 * self._max_green:
            return (g + 1) % self._n
        return g
