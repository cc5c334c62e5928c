"""Max pressure and greedy (longest queue) on the counts of the observation, in the lane-level form
of Varaiya (2013) and RESCO: no demand, no turning shares, no other scenario truth.

The observation carries one count ``x[u]`` per unit: a lane group (``granularity="lane"``, the
default) or an approach, estimated or true by the environment's ``observation`` mode; ``info``
carries ``y[k]``, the vehicles on each outgoing lane the signal's links feed
(``info["outgoing_counts"]``, in the same mode: docs/env.md), and ``env.unit_movements`` pairs the
two: each unit's links, each with its stop-bar lane and the outgoing lane it feeds.

Nothing tells a controller how a lane's vehicles split over its movements, so each unit's count is
shared equally by its stop-bar lanes and each lane's share equally by its links (the lane shares):
link ``i`` of unit ``u``, from a lane with ``k`` links, carries ``x[u] / (n_u k)`` of the unit's
``n_u`` lanes. Varaiya's weight of a movement is its queue minus the queue downstream of it; per
link, ``w_i = x[u] / n_u - y[out_i]`` (vehicles per stop-bar lane upstream, vehicles on the lane it
feeds), weighted by the link's share ``1 / k`` of its lane (Varaiya's saturation flow of the movement,
a lane's capacity split over its links). Summed over a green's links:

- Max pressure: ``pressure[p] = sum_u W[p][u] x[u] - sum_k D[p][k] y[k]`` with ``W[p][u]`` the share of
  unit ``u`` that green ``p`` serves (:func:`phase_weights`; with lane groups, all of a group's lanes
  share its greens) and ``D[p][k]`` the lane share of the links green in ``p`` that feed outgoing lane
  ``k`` (:func:`downstream_weights`); ask for the green of largest pressure. With every outgoing lane
  empty it is the upstream sum alone.
- Greedy, RESCO's "max wave": ``score[p] = sum_u W[p][u] x[u]``, the vehicles the green's links serve
  (no downstream term). RESCO reads its greedy's vehicles within 50 m of the stop bar and its max
  pressure's halted vehicles within 200 m; here both read the observation's counts, which cover each
  unit's whole stretch (``approach_length_m``).

Both respect the signal's constraints: no switch is asked before ``min_green`` (the environment
would refuse it anyway), ``max_green`` is enforced by the environment. Three guards, each can be
turned off: the current green is kept while at least ``hold_departures`` vehicles crossed its
stop bars in the last decision interval (``info["departures"]``, in the observation mode: the
green still discharges a queue; SUMO's actuated program ends a green at a gap in the same way),
a switch needs the other green's score to exceed the current one's by ``switch_threshold``
vehicles (a switch costs yellow + all-red of lost time), and a green not shown for ``max_red_s``
seconds that has at least ``min_waiting`` vehicles is served first. Their defaults (3 vehicles,
5 vehicles, 120 s) were chosen by measurement on traffic seeds 20000-20005 (true counts and the
paper estimates at LMP 0.3; ``python benchmarks/rule_controllers.py --seed 20000 --episodes 6
--observation true|estimated --variant 'max-pressure:{"switch_threshold": 5, "hold_departures": 3}'
...``): max pressure 41.8 / 50.6 s (true / estimated) with the three, 48.3 / 55.7 s without the
departures hold (its best threshold then, 10), 85.0 s on true counts with no guard at all.

What they read: the observation's counts and time in phase, ``info["outgoing_counts"]`` (max
pressure only), ``info["departures"]`` (the hold), the signal fields of ``info`` (``phase``,
``in_transition``, ``sim_time``) and the env's static ``unit_movements``, ``green_states``,
``jam_capacities`` and ``timing``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.base import counts_from_obs, green_elapsed_s
from estimation.checks import number

GREEN = "Gg"


def _link_shares(env: Any) -> list[list[tuple[int, int, float, int]]]:
    """Per unit, its links as ``(link index, outgoing lane index, share of the unit, lanes of the unit)``: each
    stop-bar lane an equal share of the unit, split equally over the lane's links."""
    out = []
    for links in env.unwrapped.unit_movements:
        per_lane: dict[str, int] = {}
        for _i, lane, _k in links:
            per_lane[lane] = per_lane.get(lane, 0) + 1
        n = len(per_lane)
        out.append([(i, k, 1.0 / (n * per_lane[lane]), n) for i, lane, k in links])
    return out


def phase_weights(env: Any) -> np.ndarray:
    """``W[p][u]``: the share of observed unit ``u`` (lane group or approach) that green ``p`` serves, from the
    lane shares (each stop-bar lane an equal share of its unit, each lane's share split equally over its
    links); no demand or turning share is read.

    :param env: the environment (``env.unwrapped`` is read).
    """
    u = env.unwrapped
    greens = u.green_states
    shares = _link_shares(u)
    w = np.zeros((len(greens), len(shares)))
    for p, state in enumerate(greens):
        for unit, links in enumerate(shares):
            w[p, unit] = sum(share for i, _k, share, _n in links if state[i] in GREEN)
    return w


def downstream_weights(env: Any) -> np.ndarray:
    """``D[p][k]``: how much of outgoing lane ``k``'s vehicles green ``p``'s pressure subtracts: the sum, over
    the links green in ``p`` that feed ``k``, of the link's share of its stop-bar lane (``1 / k`` of a lane
    with ``k`` links).

    :param env: the environment (``env.unwrapped`` is read).
    """
    u = env.unwrapped
    greens = u.green_states
    d = np.zeros((len(greens), len(u.outgoing_lanes)))
    for p, state in enumerate(greens):
        for links in _link_shares(u):
            for i, k, share, n in links:
                if state[i] in GREEN:
                    d[p, k] += share * n
    return d


def unit_downstream_weights(env: Any) -> np.ndarray:
    """``D[p][u][k]``: :func:`downstream_weights` split by the unit whose links feed outgoing lane ``k``
    (``D[p][k]`` is its sum over ``u``): what leaves green ``p``'s downstream term when unit ``u`` gets no flow.

    :param env: the environment (``env.unwrapped`` is read).
    """
    u = env.unwrapped
    greens = u.green_states
    shares = _link_shares(u)
    d = np.zeros((len(greens), len(shares), len(u.outgoing_lanes)))
    for p, state in enumerate(greens):
        for unit, links in enumerate(shares):
            for i, k, share, n in links:
                if state[i] in GREEN:
                    d[p, unit, k] += share * n
    return d


class _CountController:
    """Shared logic of the count-based controllers (see the module docstring).

    :param switch_threshold: vehicles by which another green's score must exceed the current one's.
    :param max_red_s: serve a green not shown for this long (s) if its links' vehicles are at least
        ``min_waiting``; ``None`` turns the guard off.
    :param min_waiting: vehicles a starving green needs for the ``max_red_s`` guard.
    :param hold_departures: keep the current green while at least this many vehicles crossed its units' stop
        bars in the last step (``info["departures"]``, in the observation mode); ``None``: off.
    """

    name = "count"

    def __init__(self, switch_threshold: float = 5.0, max_red_s: float | None = 120.0, min_waiting: float = 0.5,
                 hold_departures: float | None = 3.0) -> None:
        if hold_departures is not None:
            number("hold_departures", hold_departures, 0.0, low_open=True)
        self.hold_departures = None if hold_departures is None else float(hold_departures)
        number("switch_threshold", switch_threshold, 0.0)
        if max_red_s is not None:
            number("max_red_s", max_red_s, 0.0, low_open=True)
        number("min_waiting", min_waiting, 0.0)
        self.switch_threshold = float(switch_threshold)
        self.max_red_s = None if max_red_s is None else float(max_red_s)
        self.min_waiting = float(min_waiting)
        self.weights = np.zeros((0, 0))
        self.downstream = np.zeros((0, 0))
        self._jam = np.zeros(0)
        self._last_shown = np.zeros(0)
        self._min_green = 0.0
        self._max_green = 60.0

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """The agent sets the greens.

        :param config: the :class:`envs.config.EnvConfig` the environment would get.
        """
        return {"signal_control": "agent"}

    def reset(self, env: Any) -> None:
        """Read the lane shares, the outgoing lanes and the signal's timing.

        :param env: the environment, right after ``reset()``.
        """
        u = env.unwrapped
        self.weights = phase_weights(u)
        self.downstream = downstream_weights(u)
        self._jam = np.asarray(u.jam_capacities, dtype=np.float64)
        self._min_green = float(u.timing["min_green"])
        self._max_green = float(u.timing["max_green"])
        self._last_shown = np.full(len(self.weights), float(u.sim_time))

    def scores(self, counts: np.ndarray, outgoing: np.ndarray) -> np.ndarray:
        """Score of each green (pressure or queue).

        :param counts: the observed counts, per lane group or approach.
        :param outgoing: the vehicles on each outgoing lane (``info["outgoing_counts"]``).
        """
        raise NotImplementedError

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """Ask for the green with the highest score, within the guards.

        :param obs: the observation (counts and time in phase are read).
        :param info: the info (``phase``, ``in_transition``, ``sim_time``, ``outgoing_counts``, ``departures``).
        """
        g = int(info["phase"])
        t = float(info["sim_time"])
        if info["in_transition"]:
            return g
        self._last_shown[g] = t
        if green_elapsed_s(obs, self._max_green) < self._min_green - 1e-6:
            return g
        if self.hold_departures is not None:  # the green still discharges: keep it (up to max_green)
            if float(np.asarray(info["departures"], dtype=np.float64) @ (self.weights[g] > 0)) >= self.hold_departures:
                return g
        counts = counts_from_obs(obs, self._jam)
        s = self.scores(counts, np.asarray(info["outgoing_counts"], dtype=np.float64))
        if self.max_red_s is not None:
            waiting = self.weights @ counts  # the vehicles each green would serve
            starving = [(t - self._last_shown[q], q) for q in range(len(s))
                        if q != g and t - self._last_shown[q] > self.max_red_s and waiting[q] >= self.min_waiting]
            if starving:
                return max(starving)[1]
        best = int(np.argmax(s))
        if best != g and s[best] - s[g] > self.switch_threshold:
            return best
        return g


class MaxPressureController(_CountController):
    """Max pressure (Varaiya 2013) on the observation's counts and the outgoing lanes' occupancy (lane groups or
    approaches, estimated or true).

    :param switch_threshold: vehicles by which another green's pressure must exceed the current one's.
    :param max_red_s: serve a green not shown for this long (s) that has vehicles; ``None``: off.
    :param min_waiting: vehicles a starving green needs for the ``max_red_s`` guard.
    :param hold_departures: keep the green while this many vehicles crossed its stop bars in the last step.
    """

    name = "max-pressure"

    def scores(self, counts: np.ndarray, outgoing: np.ndarray) -> np.ndarray:
        """``pressure[p] = sum_u W[p][u] counts[u] - sum_k D[p][k] outgoing[k]``.

        :param counts: the observed counts, per lane group or approach.
        :param outgoing: the vehicles on each outgoing lane.
        """
        return self.weights @ np.asarray(counts, dtype=np.float64) - self.downstream @ outgoing


class LongestQueueController(_CountController):
    """Greedy, RESCO's max wave: the green whose links serve the most vehicles, on the observation's counts
    (lane groups or approaches, estimated or true); no downstream term.

    :param switch_threshold: vehicles by which another green's score must exceed the current one's.
    :param max_red_s: serve a green not shown for this long (s) that has vehicles; ``None``: off.
    :param min_waiting: vehicles a starving green needs for the ``max_red_s`` guard.
    :param hold_departures: keep the green while this many vehicles crossed its stop bars in the last step.
    """

    name = "longest-queue"

    def scores(self, counts: np.ndarray, outgoing: np.ndarray) -> np.ndarray:
        """``score[p] = sum_u W[p][u] counts[u]``.

        :param counts: the observed counts, per lane group or approach.
        :param outgoing: unused (greedy has no downstream term).
        """
        return self.weights @ np.asarray(counts, dtype=np.float64)
