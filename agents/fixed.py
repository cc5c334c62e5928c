"""Fixed-time control: Webster's cycle and splits re-timed from measured flows (``fixed-detector``,
``fixed-probe``: :class:`MeasuredFixedTimeController`), or from the scenario's demand (the oracle,
``fixed-oracle``, also ``fixed``: :class:`FixedTimeController`), or given greens, or (with a user's
network) the network's own static program.

Webster (1958): with the critical flow ratio ``y_p`` of each phase (the highest lane flow
it serves over the lane's saturation flow), ``Y = sum(y_p)`` and the lost time ``L`` (per
phase, yellow + all-red), the optimal cycle is ``C0 = (1.5 L + 5) / (1 - Y)`` and the
effective green ``C - L`` is split in proportion to ``y_p``. Greens are then held to
``[min_green, max_green]`` (the excess or shortfall is shared by the other phases) and
rounded to the decision interval, since the controller can only switch at decisions.

Webster's optimum alone is not a plan an engineer would install where minimum greens bind: raising a
light phase to its minimum takes the green from the others, and the heaviest movement can end up at a
degree of saturation ``x_p = y_p C / g_p`` near 1. :func:`practical_plan` therefore lengthens the cycle a
decision interval at a time, up to ``max_cycle``, until every green's ``x_p`` is at most the target (0.9,
the textbook value; HCM's practical cycle): both the oracle and the measured plans are timed this way.

The oracle, on the default scenario, is a time-of-day plan by default: one plan per demand period
(``env.period_demand_veh_h``: the scenario's own demand, which no controller in the field knows), timed with
the saturation flow the scenario's drivers have (``env.saturation_flow_veh_h_per_lane``: 1,720 veh/h per lane
on the default intersection, measured by ``python -m train.headways``; HCM's nominal 1,800 where the scenario
does not know it). ``plan="average"`` times one plan on the episode-average demand instead.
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
                 step: float = 1.0, max_cycle: float = MAX_CYCLE_S,
                 cycle: float | None = None) -> tuple[float, tuple[float, ...]]:
    """Webster's cycle and greens for the given critical flow ratios.

    :param critical_ratios: ``y_p`` of each phase, in phase order (>= 0).
    :param lost_time_s: total lost time per cycle ``L`` (s).
    :param min_green: shortest green (s).
    :param max_green: longest green (s).
    :param step: greens are rounded to a multiple of this (the decision interval).
    :param max_cycle: cycle used when ``Y`` reaches :data:`Y_CAP`, and the cycle's upper bound.
    :param cycle: split this cycle instead of Webster's optimum (held to the same bounds).
    :return: the cycle (lost time plus the rounded greens) and the greens (s).
    """
    y = np.asarray(critical_ratios, dtype=np.float64)
    if y.ndim != 1 or len(y) == 0 or np.any(~np.isfinite(y)) or np.any(y < 0):
        raise InputError(f"critical_ratios must be a non-empty list of numbers >= 0; got {critical_ratios!r}")
    if min_green > max_green:
        raise InputError(f"min_green ({min_green}) must be <= max_green ({max_green})")
    total = float(y.sum())
    n = len(y)
    if cycle is None:
        cycle = max_cycle if total >= Y_CAP else (1.5 * lost_time_s + 5.0) / (1.0 - total)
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


def degree_of_saturation_ok(ratios: Sequence[float], cycle: float, greens: Sequence[float], target: float) -> bool:
    """Whether every green's degree of saturation ``y_p C / g_p`` is at most ``target``.

    :param ratios: ``y_p`` of each green.
    :param cycle: the cycle (s).
    :param greens: the greens (s).
    :param target: the highest degree of saturation allowed.
    """
    return all(yp * cycle <= target * g + 1e-9 for yp, g in zip(ratios, greens))


def practical_plan(ratios: Sequence[float], lost_time_s: float, min_green: float, max_green: float, step: float,
                   max_cycle: float = MAX_CYCLE_S, target: float = 0.9) -> tuple[float, tuple[float, ...]]:
    """Webster's cycle and greens (:func:`webster_plan`), the cycle lengthened ``step`` seconds at a time (up to
    ``max_cycle``) until no green is planned above the degree of saturation ``target``.

    :param ratios: ``y_p`` of each green, in phase order.
    :param lost_time_s: total lost time per cycle (s).
    :param min_green: shortest green (s).
    :param max_green: longest green (s).
    :param step: the decision interval (s): greens are multiples of it, the cycle grows by it.
    :param max_cycle: the longest cycle (s).
    :param target: the highest degree of saturation a green may be planned at, in (0, 1].
    :return: the cycle and the greens (s).
    """
    cycle, greens = webster_plan(ratios, lost_time_s, min_green, max_green, step=step, max_cycle=max_cycle)
    trial = cycle
    while not degree_of_saturation_ok(ratios, cycle, greens, target) and trial < max_cycle:
        trial = min(trial + step, max_cycle)
        cycle, greens = webster_plan(ratios, lost_time_s, min_green, max_green, step=step, max_cycle=max_cycle,
                                     cycle=trial)
    return cycle, greens


def critical_ratios(env: Any, demand: dict[str, dict[str, float]], saturation_flow_veh_h: float | None = None
                    ) -> list[float]:
    """``y_p`` of each green phase: the highest flow per lane it serves / saturation flow per lane.

    A movement's flow is shared equally by the lanes it can use; a lane's flow is the sum
    over its movements.

    :param env: the environment (``env.unwrapped`` is read).
    :param demand: ``{approach edge: {movement: veh/h}}`` (as ``env.demand_veh_h``).
    :param saturation_flow_veh_h: saturation flow per lane (veh/h); ``None``: the env's
        ``saturation_flow_veh_h_per_lane``.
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
    sat = float(u.saturation_flow_veh_h_per_lane if saturation_flow_veh_h is None else saturation_flow_veh_h)
    return [max((lane_flow[ln] for _a, _m, ln, _o in phase), default=0.0) / sat for phase in u.phase_movements]


class FixedTimeController:
    """Fixed-time signal plan, cycling through the greens in plan order (``fixed-oracle``, ``fixed``).

    :param greens: green durations (s), one per green phase, in plan order; ``None``:
        Webster from the scenario's demand (default scenario: an oracle), or the network's own
        program (a user's network, which has no demand the controller knows of).
    :param plan: with Webster: ``"periods"`` (one plan per demand period, default) or
        ``"average"`` (one plan for the episode-average demand).
    :param max_cycle: upper bound of the cycle (s).
    :param target_saturation: the highest degree of saturation a green may be planned at (:func:`practical_plan`).
    :param saturation_flow_veh_h: saturation flow per lane (veh/h); ``None``: the scenario's
        (``env.saturation_flow_veh_h_per_lane``).
    """

    name = "fixed"

    def __init__(self, greens: Sequence[float] | None = None, plan: str = "periods",
                 max_cycle: float = MAX_CYCLE_S, target_saturation: float = 0.9,
                 saturation_flow_veh_h: float | None = None) -> None:
        choice("plan", plan, ("periods", "average"))
        number("max_cycle", max_cycle, 0.0, low_open=True)
        number("target_saturation", target_saturation, 0.0, 1.0, low_open=True)
        if saturation_flow_veh_h is not None:
            number("saturation_flow_veh_h", saturation_flow_veh_h, 0.0, low_open=True)
        self.target_saturation = float(target_saturation)
        self.saturation_flow = saturation_flow_veh_h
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
            cycle, greens = practical_plan(critical_ratios(u, demand, self.saturation_flow), lost, timing["min_green"],
                                           timing["max_green"], step=timing["delta_time"], max_cycle=self.max_cycle,
                                           target=self.target_saturation)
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


def measured_ratios(flows_veh_h: Sequence[float], unit_lanes: Sequence[int], served: np.ndarray,
                    saturation_flow_veh_h: float) -> list[float]:
    """``y_p`` of each green from measured flows: the highest flow per lane among the units it serves, over the
    saturation flow per lane.

    :param flows_veh_h: the flow measured at each unit's stop bar (veh/h).
    :param unit_lanes: each unit's stop-bar lanes (its flow is shared equally by them).
    :param served: ``served[p][u]`` > 0 where green ``p`` serves unit ``u`` (as :func:`agents.pressure.phase_weights`).
    :param saturation_flow_veh_h: saturation flow per lane (veh/h).
    """
    q = np.asarray(flows_veh_h, dtype=np.float64) / np.asarray(unit_lanes, dtype=np.float64)
    served = np.asarray(served)
    return [float(max((q[u] for u in range(len(q)) if served[p, u] > 0), default=0.0)) / saturation_flow_veh_h
            for p in range(served.shape[0])]


SOURCES = ("detector", "probe")
MEASURES = ("arrivals", "departures")


class MeasuredFixedTimeController:
    """Fixed time re-timed every period by Webster from the flows measured in the previous period.

    The flows are each unit's vehicles counted during the period, per hour. ``source="detector"`` counts
    every vehicle, as loop detectors do: ``measure="departures"``, those that crossed the stop bar
    (``info["detector_departures"]``), ``"arrivals"``, those that passed the loops where the unit's stretch
    begins, ``approach_length_m`` upstream (``info["detector_arrivals"]``; vehicles inserted on the stretch
    itself are not seen). ``"probe"`` counts the probes only, scaled by 1 / rho (``info["probe_departures"]``,
    or ``info["probe_arrivals"]``: probes entering the stretch; and the env's ``filter_config.rho``, the LMP
    the estimators assume). A unit's flow is shared equally by its stop-bar lanes; a green's critical ratio
    is the highest lane flow it serves over ``saturation_flow_veh_h`` (:func:`measured_ratios`), then
    :func:`webster_plan`. Departures at a green that cannot clear its queue measure its capacity, not its
    demand, and a plan timed on them shortens the greens of the saturated movements again (the next
    period's departures are smaller still): that is why ``arrivals`` is the default. The first period runs
    the starting plan (``start_greens``). Plans change at period boundaries (the green shown then is held
    to the new plan's duration). Reads no demand, no turning share and no count of the observation.

    :param source: ``"detector"`` or ``"probe"``.
    :param measure: ``"arrivals"`` (at the stretch's upstream end) or ``"departures"`` (at the stop bar).
    :param period_s: the re-timing period (s): 180 s by measurement on traffic seeds 20000-20003 (detector
        arrivals, estimated mode: 62 s mean delay at 180 s, 74 s at 300 s, 127 s at 450 s; the default scenario's
        demand turns at half time, and a longer period runs the last half-hour's plan longer),
        `python benchmarks/rule_controllers.py --seed 20000 --episodes 4 --observation estimated --variant
        'fixed-detector:{"period_s": 180}' ...`.
    :param start_greens: the first period's greens (s), one per green phase; ``None``: 20 s each.
    :param saturation_flow_veh_h: saturation flow per lane assumed (veh/h); ``None``: the scenario's
        (``env.saturation_flow_veh_h_per_lane``: the drivers' 1,720 on the default intersection, measured by
        ``python -m train.headways``; HCM's nominal 1,800 elsewhere).
    :param max_cycle: upper bound of the cycle (s).
    :param target_saturation: the highest degree of saturation ``y_p C / g_p`` a green may be planned at
        (:func:`practical_plan`; 0.9 is the textbook value, not tuned here).
    """

    def __init__(self, source: str = "detector", measure: str = "arrivals", period_s: float = 180.0,
                 start_greens: Sequence[float] | None = None, saturation_flow_veh_h: float | None = None,
                 max_cycle: float = MAX_CYCLE_S, target_saturation: float = 0.9) -> None:
        choice("source", source, SOURCES)
        choice("measure", measure, MEASURES)
        number("period_s", period_s, 0.0, low_open=True)
        if saturation_flow_veh_h is not None:
            number("saturation_flow_veh_h", saturation_flow_veh_h, 0.0, low_open=True)
        number("max_cycle", max_cycle, 0.0, low_open=True)
        number("target_saturation", target_saturation, 0.0, 1.0, low_open=True)
        self.target_saturation = float(target_saturation)
        if start_greens is not None:
            start_greens = tuple(number("start_greens", g, 0.0, low_open=True) for g in start_greens)
        self.source = source
        self.measure = measure
        self.name = f"fixed-{source}"
        self.period_s = float(period_s)
        self.start_greens = start_greens
        self.saturation_flow = None if saturation_flow_veh_h is None else float(saturation_flow_veh_h)
        self.max_cycle = float(max_cycle)
        self.plans: list[tuple[float, tuple[float, ...], tuple[float, ...]]] = []  # (begin, greens, flows veh/h)
        self._saturation = 1800.0
        self._greens: tuple[float, ...] = ()
        self._counted = np.zeros(0)
        self._next = math.inf
        self._scale = 1.0
        self._lanes: list[int] = []
        self._served = np.zeros((0, 0))
        self._timing: dict[str, float] = {}
        self._n = 0

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """The agent sets the greens.

        :param config: the :class:`envs.config.EnvConfig` the environment would get.
        """
        return {"signal_control": "agent"}

    def reset(self, env: Any) -> None:
        """Start on the starting plan; read the units' lanes, the greens' lane shares and the timing.

        :param env: the environment, right after ``reset()``.
        """
        from agents.pressure import phase_weights

        u = env.unwrapped
        self._timing = dict(u.timing)
        self._n = len(u.green_states)
        greens = self.start_greens if self.start_greens is not None else (20.0,) * self._n
        if len(greens) != self._n:
            raise InputError(f"start_greens: {len(greens)} durations given for {self._n} green phases")
        self._lanes = [len({lane for _i, lane, _k in links}) for links in u.unit_movements]
        self._served = phase_weights(u)
        self._scale = 1.0 if self.source == "detector" else 1.0 / float(u.filter_config.rho)
        self._counted = np.zeros(len(self._lanes))
        self._saturation = float(u.saturation_flow_veh_h_per_lane if self.saturation_flow is None
                                 else self.saturation_flow)
        t0 = float(u.sim_time)
        self._greens = tuple(float(g) for g in greens)
        self._next = t0 + self.period_s
        self.plans = [(t0, self._greens, ())]

    def plan_from(self, departures: np.ndarray) -> tuple[float, tuple[float, ...]]:
        """Webster's cycle and greens from one period's departures per unit.

        :param departures: vehicles (or probes / rho) that crossed each unit's stop bar in a period.
        """
        flows = np.asarray(departures, dtype=np.float64) * 3600.0 / self.period_s
        y = measured_ratios(flows, self._lanes, self._served, self._saturation)
        timing = self._timing
        lost = self._n * (timing["yellow_time"] + timing["all_red_time"])
        return practical_plan(y, lost, timing["min_green"], timing["max_green"], float(timing["delta_time"]),
                              max_cycle=self.max_cycle, target=self.target_saturation)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """Count the departures; at a period's end re-time; keep the green until its planned duration.

        :param obs: the observation (its time-in-phase entry is read).
        :param info: the info (``phase``, ``in_transition``, ``sim_time``, and ``<source>_<measure>``: one of
            ``detector_arrivals``, ``detector_departures``, ``probe_arrivals``, ``probe_departures``).
        """
        key = f"{self.source}_{self.measure}"
        self._counted += np.asarray(info[key], dtype=np.float64) * self._scale
        t = float(info["sim_time"])
        if t >= self._next - 1e-9:
            _cycle, self._greens = self.plan_from(self._counted)
            self.plans.append((t, self._greens, tuple((self._counted * 3600.0 / self.period_s).tolist())))
            self._counted[:] = 0.0
            self._next += self.period_s
        g = int(info["phase"])
        if info["in_transition"]:
            return g
        max_green = float(self._timing["max_green"])
        if green_elapsed_s(obs, max_green) >= self._greens[g] - 1e-3 * max_green:
            return (g + 1) % self._n
        return g


class DetectorFixedTimeController(MeasuredFixedTimeController):
    """``fixed-detector``: :class:`MeasuredFixedTimeController` on loop-detector counts (every vehicle)."""

    def __init__(self, measure: str = "arrivals", period_s: float = 180.0, start_greens: Sequence[float] | None = None,
                 saturation_flow_veh_h: float | None = None, max_cycle: float = MAX_CYCLE_S,
                 target_saturation: float = 0.9) -> None:
        super().__init__("detector", measure, period_s, start_greens, saturation_flow_veh_h, max_cycle, target_saturation)


class ProbeFixedTimeController(MeasuredFixedTimeController):
    """``fixed-probe``: :class:`MeasuredFixedTimeController` on the probes' counts / rho (whatever the observation
    mode: a sweep runs it on estimated cells only)."""

    probes_only = True  # reads probe data in every observation mode: no true-count cell

    def __init__(self, measure: str = "arrivals", period_s: float = 180.0, start_greens: Sequence[float] | None = None,
                 saturation_flow_veh_h: float | None = None, max_cycle: float = MAX_CYCLE_S,
                 target_saturation: float = 0.9) -> None:
        super().__init__("probe", measure, period_s, start_greens, saturation_flow_veh_h, max_cycle, target_saturation)
