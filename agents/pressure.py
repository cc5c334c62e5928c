"""Max pressure and longest-queue-first on the counts of the observation.

The observation carries one count per lane group (``granularity="lane"``, the default) or per
approach (estimated or true, by the environment's ``observation`` mode), and a green serves
movements. A lane group's lanes share the same greens, so a group's count goes to the greens that
serve its links: ``w[p][g]``, the share of group ``g``'s links green in ``p``
(``env.phase_group_share``). One approach can feed several greens (the default scenario's
left-turn lane and its through lane are one approach), so an approach count is split over the
greens by turning shares: ``w[p][a]``, the share of approach ``a``'s demand whose movements green
``p`` serves (from ``env.demand_veh_h``), or, when the scenario's demand is unknown (a user's
network), the share of ``a``'s lanes that ``p`` serves. Exit edges are not observed, so the
downstream term of the pressure is taken as zero (they are assumed not to be congested).

- Max pressure (Varaiya 2013): ``pressure[p] = sum_a w[p][a] * count[a]``; ask for the
  green of largest pressure.
- Longest queue first: ``queue[p] = max_a w[p][a] * count[a]``; ask for the green with the
  longest queue.

Both respect the signal's constraints: no switch is asked before ``min_green`` (the
environment would refuse it anyway), ``max_green`` is enforced by the environment. Two
practical guards, both on by default and both set by the default scenario's measurements
(docs/comparison.md): a switch needs the other green's score to exceed the current one's
by ``switch_threshold`` vehicles (a switch costs yellow + all-red of lost time), and a
green not shown for ``max_red_s`` seconds that has vehicles waiting is served first (with
counts split by fixed shares, a left turn's queue can hide behind its approach's through
traffic for ever).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.base import counts_from_obs, green_elapsed_s
from estimation.checks import number


def phase_weights(env: Any) -> np.ndarray:
    """``w[p][u]``: the share of observed unit ``u``'s traffic that green ``p`` serves.

    Lane groups: the share of the group's links green in ``p``. Approaches: from the scenario's
    demand where known (``env.demand_veh_h``), else the lane shares (``env.phase_lane_share``).

    :param env: the environment (``env.unwrapped`` is read).
    """
    u = env.unwrapped
    if getattr(u, "granularity", "approach") == "lane":
        return np.asarray(u.phase_group_share, dtype=np.float64)
    ids = u.approach_ids
    demand = u.demand_veh_h
    w = np.asarray(u.phase_lane_share, dtype=np.float64)
    if not demand:
        return w
    w = np.zeros((len(u.phase_movements), len(ids)))
    for p, phase in enumerate(u.phase_movements):
        moves: dict[int, set[str]] = {}
        for a, move, _in, _out in phase:
            moves.setdefault(a, set()).add(move)
        for a, served in moves.items():
            flows = demand.get(ids[a], {})
            total = sum(flows.values())
            if total > 0:
                w[p, a] = sum(flows.get(m, 0.0) for m in served) / total
            else:
                w[p, a] = float(u.phase_lane_share[p][a])
    return w


class _CountController:
    """Shared logic of the count-based controllers (see the module docstring).

    :param switch_threshold: vehicles by which another green's score must exceed the current one's.
    :param max_red_s: serve a green not shown for this long (s) if its score is at least
        ``min_waiting``; ``None`` turns the guard off.
    :param min_waiting: vehicles a starving green needs for the ``max_red_s`` guard.
    """

    name = "count"

    def __init__(self, switch_threshold: float = 5.0, max_red_s: float | None = 120.0, min_waiting: float = 0.5) -> None:
        number("switch_threshold", switch_threshold, 0.0)
        if max_red_s is not None:
            number("max_red_s", max_red_s, 0.0, low_open=True)
        number("min_waiting", min_waiting, 0.0)
        self.switch_threshold = float(switch_threshold)
        self.max_red_s = None if max_red_s is None else float(max_red_s)
        self.min_waiting = float(min_waiting)
        self.weights = np.zeros((0, 0))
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
        """Read the turning shares and the signal's timing.

        :param env: the environment, right after ``reset()``.
        """
        u = env.unwrapped
        self.weights = phase_weights(u)
        self._jam = np.asarray(u.jam_capacities, dtype=np.float64)
        self._min_green = float(u.timing["min_green"])
        self._max_green = float(u.timing["max_green"])
        self._last_shown = np.full(len(self.weights), float(u.sim_time))

    def scores(self, counts: np.ndarray) -> np.ndarray:
        """Score of each green (pressure or queue).

        :param counts: the observed counts, per lane group or approach.
        """
        raise NotImplementedError

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """Ask for the green with the highest score, within the guards.

        :param obs: the observation (counts and time in phase are read).
        :param info: the info (``phase``, ``in_transition``, ``sim_time``).
        """
        g = int(info["phase"])
        t = float(info["sim_time"])
        if info["in_transition"]:
            return g
        self._last_shown[g] = t
        if green_elapsed_s(obs, self._max_green) < self._min_green - 1e-6:
            return g
        s = self.scores(counts_from_obs(obs, self._jam))
        if self.max_red_s is not None:
            starving = [(t - self._last_shown[q], q) for q in range(len(s))
                        if q != g and t - self._last_shown[q] > self.max_red_s and s[q] >= self.min_waiting]
            if starving:
                return max(starving)[1]
        best = int(np.argmax(s))
        if best != g and s[best] - s[g] > self.switch_threshold:
            return best
        return g


class MaxPressureController(_CountController):
    """Max pressure on the observation's counts (lane groups or approaches, estimated or true).

    :param switch_threshold: vehicles by which another green's pressure must exceed the current one's.
    :param max_red_s: serve a green not shown for this long (s) that has vehicles; ``None``: off.
    :param min_waiting: vehicles a starving green needs for the ``max_red_s`` guard.
    """

    name = "max-pressure"

    def scores(self, counts: np.ndarray) -> np.ndarray:
        """``pressure[p] = sum_a w[p][a] * counts[a]`` (downstream taken as empty).

        :param counts: the observed counts, per lane group or approach.
        """
        return self.weights @ np.asarray(counts, dtype=np.float64)


class LongestQueueController(_CountController):
    """Longest queue first on the observation's counts (lane groups or approaches, estimated or true).

    :param switch_threshold: vehicles by which another green's queue must exceed the current one's.
    :param max_red_s: serve a green not shown for this long (s) that has vehicles; ``None``: off.
    :param min_waiting: vehicles a starving green needs for the ``max_red_s`` guard.
    """

    name = "longest-queue"

    def scores(self, counts: np.ndarray) -> np.ndarray:
        """``queue[p] = max_a w[p][a] * counts[a]``.

        :param counts: the observed counts, per lane group or approach.
        """
        return (self.weights * np.asarray(counts, dtype=np.float64)[None, :]).max(axis=1)
