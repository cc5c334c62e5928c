"""Controllers on what actuated control sees: the queue at each stop bar and the vehicles about to reach it.

They read ``info["queue"]`` and ``info["arriving"]`` (per unit, in the observation mode: the truth with
``observation="true"``, the probes' estimates otherwise; :mod:`envs.stopbar`), ``info["outgoing_counts"]`` (the
pressure controllers' downstream term), the signal fields of ``info`` and the junction's static facts; their
``env_overrides`` ask the environment to observe the stop bar (``observe``) and to let them decide every
``decision_s`` seconds (``delta_time``). Each respects ``min_green``; the environment ends a green at ``max_green``.

- ``stop-bar-greedy`` (:class:`StopBarGreedy`): a green's score is the vehicles its links serve, queued or
  arriving; the current green is kept while it has some and no other green scores more than ``ratio`` times it
  plus ``margin``, else the best green is asked for.
- ``max-pressure-queue`` (:class:`QueuePressure`): Varaiya's (2013) max pressure on queues: a green's pressure is
  its links' queues upstream less the vehicles on the lanes they feed; the green of largest pressure.
- ``efficient-pressure`` (:class:`EfficientPressure`): Advanced-MP (Zhang et al. 2022, "Expression is Enough"):
  the current green is kept while the vehicles arriving on its links (the effective running vehicles) are at
  least the largest efficient pressure (queue upstream less vehicles downstream) of the others, else the green
  of largest efficient pressure.
- ``probe-actuated`` (:class:`StopBarActuated`): actuated control without detectors: the greens in plan order,
  each shown ``min_green``, then extended while vehicles are arriving near its stop bars (the estimated
  arrivals at least ``extend_at``), up to ``max_green``; a green with nothing queued or arriving is skipped.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.base import green_elapsed_s
from agents.pressure import downstream_weights, phase_weights
from estimation.checks import number


class _StopBarController:
    """What the stop-bar controllers share: their env arguments, the greens' weights, the timing.

    :param decision_s: seconds between decisions (the environment's ``delta_time``).
    :param near_m: the zone upstream of the stop bar where a moving vehicle counts as arriving (m).
    """

    name = "stop-bar"

    def __init__(self, decision_s: float = 1.0, near_m: float = 50.0) -> None:
        self.decision_s = number("decision_s", decision_s, 0.0, low_open=True)
        self.near_m = number("near_m", near_m, 0.0, low_open=True)
        self.weights = np.zeros((0, 0))
        self.downstream = np.zeros((0, 0))
        self._min_green = 0.0
        self._max_green = 60.0
        self._n = 0

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """The agent sets the greens, every ``decision_s`` seconds, and the stop bar is observed.

        :param config: the :class:`envs.config.EnvConfig` the environment would get.
        """
        observe = tuple(config.observe) + tuple(q for q in ("queue", "arriving") if q not in config.observe)
        return {"signal_control": "agent", "delta_time": self.decision_s, "observe": observe, "near_m": self.near_m}

    def reset(self, env: Any) -> None:
        """Read the greens' weights and the timing.

        :param env: the junction (or environment), right after ``reset()``.
        """
        u = env.unwrapped
        self.weights = phase_weights(u)
        self.downstream = downstream_weights(u)
        self._min_green = float(u.timing["min_green"])
        self._max_green = float(u.timing["max_green"])
        self._n = len(self.weights)

    def served(self, info: dict[str, Any], key: str) -> np.ndarray:
        """The vehicles of ``info[key]`` (``queue`` or ``arriving``) that each green's links serve."""
        return self.weights @ np.asarray(info[key], dtype=np.float64)

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        """The green to ask for, once the current one ``g`` has shown its minimum."""
        raise NotImplementedError

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """Keep the green during a transition and its minimum, else :meth:`choose`.

        :param obs: the observation (its time in green is read).
        :param info: the info (``phase``, ``in_transition``, ``queue``, ``arriving``, ``outgoing_counts``).
        """
        g = int(info["phase"])
        if info["in_transition"] or green_elapsed_s(obs, self._max_green) < self._min_green - 1e-6:
            return g
        return self.choose(g, obs, info)


class StopBarGreedy(_StopBarController):
    """The green whose links serve the most vehicles queued or arriving, with hysteresis.

    :param decision_s: seconds between decisions.
    :param near_m: the arrival zone (m).
    :param ratio: another green must score more than ``ratio`` times the current one plus ``margin``.
    :param margin: vehicles (see ``ratio``).
    """

    name = "stop-bar-greedy"

    def __init__(self, decision_s: float = 1.0, near_m: float = 50.0, ratio: float = 2.0, margin: float = 4.0) -> None:
        super().__init__(decision_s, near_m)
        self.ratio = number("ratio", ratio, 1.0)
        self.margin = number("margin", margin, 0.0)

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        score = self.served(info, "queue") + self.served(info, "arriving")
        best = int(np.argmax(score))
        if score[g] > 0 and score[best] <= self.ratio * score[g] + self.margin:
            return g
        return best


class QueuePressure(_StopBarController):
    """Max pressure on queues (Varaiya 2013): each green's queues upstream less the vehicles downstream.

    :param decision_s: seconds between decisions.
    :param near_m: the arrival zone (m).
    """

    name = "max-pressure-queue"

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        pressure = self.served(info, "queue") - self.downstream @ np.asarray(info["outgoing_counts"], dtype=np.float64)
        best = int(np.argmax(pressure))
        return g if pressure[best] <= pressure[g] else best


class EfficientPressure(_StopBarController):
    """Advanced-MP (Zhang et al. 2022): keep the green while its arriving vehicles are at least the others' best
    efficient pressure, else the green of largest efficient pressure.

    :param decision_s: seconds between decisions.
    :param near_m: the arrival zone (m): the effective running vehicles are those arriving in it.
    """

    name = "efficient-pressure"

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        pressure = self.served(info, "queue") - self.downstream @ np.asarray(info["outgoing_counts"], dtype=np.float64)
        running = self.served(info, "arriving")[g]
        others = [p for p in range(self._n) if p != g]
        if not others:
            return g
        best = max(others, key=lambda p: pressure[p])
        return g if running >= pressure[best] else best


class StopBarActuated(_StopBarController):
    """Actuated control on estimated arrivals: greens in plan order, extended while vehicles arrive.

    :param decision_s: seconds between decisions (1 s: actuated's tempo).
    :param near_m: the arrival zone (m), where actuated control's detectors would be.
    :param extend_at: the arrivals near the green's stop bars that extend it (vehicles).
    :param skip_below: a green whose links serve fewer vehicles queued or arriving is skipped.
    """

    name = "probe-actuated"

    def __init__(self, decision_s: float = 1.0, near_m: float = 50.0, extend_at: float = 0.5,
                 skip_below: float = 0.5) -> None:
        super().__init__(decision_s, near_m)
        self.extend_at = number("extend_at", extend_at, 0.0)
        self.skip_below = number("skip_below", skip_below, 0.0)

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        arriving = self.served(info, "arriving")
        if arriving[g] >= self.extend_at:  # vehicles still arrive: extend (the env ends it at max green)
            return g
        demand = self.served(info, "queue") + arriving
        for step in range(1, self._n):  # the next green in plan order that has a call
            nxt = (g + step) % self._n
            if demand[nxt] >= self.skip_below:
                return nxt
        return g if demand[g] >= self.skip_below else (g + 1) % self._n
