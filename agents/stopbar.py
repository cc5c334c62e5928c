"""Controllers on what actuated control sees: the queue at each stop bar and the vehicles about to reach it.

They read ``info["queue"]`` and ``info["arriving"]`` (per unit, in the observation mode: the truth with
``observation="true"``, the probes' estimates otherwise; :mod:`envs.stopbar`), ``info["outgoing_queue"]`` (the
pressure controllers' downstream term: vehicles halting on the lanes the links feed), the signal fields of
``info`` and the junction's static facts; their ``env_overrides`` ask the environment to observe the stop bar
(``observe``, ``near_m``) and to let them decide every ``decision_s`` seconds (``delta_time``). Each respects
``min_green``; the environment ends a green at ``max_green``.

- ``stop-bar-greedy`` (:class:`StopBarGreedy`): a green's score is the vehicles its links serve, queued or
  arriving; the current green is kept while it has some and no other green scores more than ``ratio`` times it
  plus ``margin``, else the best green is asked for. Decides every second.
- ``max-pressure-queue`` (:class:`QueuePressure`): Varaiya's (2013) max pressure, once per slot (10 s): a green's
  pressure is what its links can serve in the slot (vehicles queued, and moving within the effective range
  ``near_m`` = 140 m) less the queues on the lanes they feed; the green of largest pressure.
- ``efficient-pressure`` (:class:`EfficientPressure`): Advanced-MP (Zhang et al. 2022, "Expression is Enough"),
  once per slot (10 s): the current green is kept while its effective running vehicles (moving within
  ``near_m``) are at least the largest efficient pressure (queue upstream less queue downstream) of all the
  greens, else the green of largest efficient pressure (the current one if it has it).

Why a slot and not a decision every second (measured on the tuning seeds 20000-20004, true state, with
``python -m train.evaluate --controller NAME:{json} --observation true --episodes 5 --seed 20000``): on halting
vehicles alone a green's pressure collapses once its queue starts moving while the red greens' queues grow, so at
a decision per second both ended nearly every green at its minimum (69-118 s of delay); the downstream term on
the outgoing lanes' moving vehicles also took pressure from the green that just discharged into them (a queue
downstream is what blocks a movement, not vehicles driving off). With the slot, its effective range and the
downstream queues: 36.8 s (max-pressure-queue) and 35.5 s (efficient-pressure), against 36.3 s for actuated.
- ``probe-actuated`` (:class:`StopBarActuated`): actuated control without detectors: the greens in plan order,
  each shown ``min_green``, then extended while vehicles are arriving near its stop bars (the estimated
  arrivals at least ``extend_at``), up to ``max_green``; a green with nothing queued or arriving is skipped.

The stall rule, all four (``stall_s``): a green counts only the vehicles it can actually serve. In Varaiya's form
a movement's weight is its queue difference times the flow the green gives it; a unit whose vehicles stand at a
green stop bar (a queue of at least one) while none of them has crossed it for ``stall_s`` seconds of that green
(``info["departures"]``, in the observation mode) is given no flow by the current green: its queue, its
arrivals and its links' downstream term leave the current green's score until one of its vehicles crosses
again (or the green ends: another green is scored with all its units). The green then wins only on what it does
serve, so a green that served nobody while its queue stayed cannot keep winning. Found on RESCO's ingolstadt1
(seed 10000): ``GGgGrGGG`` lists the right lane of ``164051413`` as green, but its 31 halted vehicles never
left under it, and stop-bar-greedy with its hysteresis (``ratio`` 2, ``margin`` 4) held that green for 40
minutes (507.9 s of delay). On estimates the departures are the probes' (divided by rho), so one crossing in
``stall_s`` seconds of discharge is seen with probability rho: the window is ``stall_s / rho`` there (the same
expected number of probe crossings as ``stall_s`` seconds of every vehicle).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.base import green_elapsed_s
from agents.pressure import downstream_weights, phase_weights, unit_downstream_weights
from estimation.checks import InputError, number


class _StopBarController:
    """What the stop-bar controllers share: their env arguments, the greens' weights, the timing.

    :param decision_s: seconds between decisions (the environment's ``delta_time``); ``None``: the environment's
        own (on RESCO's maps their default: the map's step).
    :param near_m: the zone upstream of the stop bar where a moving vehicle counts as arriving (m).
    :param stall_s: the stall rule's window (s; the module docstring): a unit queued at the current green with
        no crossing for this long of it is not served by it; ``None``: off.
    """

    name = "stop-bar"

    def __init__(self, decision_s: float | None = 1.0, near_m: float = 50.0, stall_s: float | None = 10.0) -> None:
        self.decision_s = None if decision_s is None else number("decision_s", decision_s, 0.0, low_open=True)
        self.near_m = number("near_m", near_m, 0.0, low_open=True)
        self.stall_s = None if stall_s is None else number("stall_s", stall_s, 0.0, low_open=True)
        self.weights = np.zeros((0, 0))
        self.downstream = np.zeros((0, 0))
        self.unit_downstream = np.zeros((0, 0, 0))  # [p][u][k]: downstream_weights, per unit
        self._window = np.inf if stall_s is None else float(stall_s)
        self._last_crossing = np.zeros(0)  # per unit: the sim time of its last observed crossing
        self._eff_weights: np.ndarray | None = None  # the weights of this decision, the stalled units taken out
        self._eff_downstream: np.ndarray | None = None
        self.stalled = np.zeros(0, dtype=bool)  # this decision's stalled units of the current green
        self._min_green = 0.0
        self._max_green = 60.0
        self._n = 0

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """The agent sets the greens, every ``decision_s`` seconds, and the stop bar is observed.

        :param config: the :class:`envs.config.EnvConfig` the environment would get.
        """
        observe = tuple(config.observe) + tuple(q for q in ("queue", "arriving") if q not in config.observe)
        out = {"signal_control": "agent", "observe": observe, "near_m": self.near_m}
        return out if self.decision_s is None else {**out, "delta_time": self.decision_s}

    def reset(self, env: Any) -> None:
        """Read the greens' weights and the timing.

        :param env: the junction (or environment), right after ``reset()``.
        """
        u = env.unwrapped
        self.weights = phase_weights(u)
        self.downstream = downstream_weights(u)
        self.unit_downstream = unit_downstream_weights(u)
        self._min_green = float(u.timing["min_green"])
        self._max_green = float(u.timing["max_green"])
        self._n = len(self.weights)
        self._last_crossing = np.full(self.weights.shape[1], float(u.sim_time))
        config = getattr(u, "config", None)
        truth = getattr(config, "observation", "true") == "true"
        rho = 1.0 if truth else float(getattr(getattr(u, "filter_config", None), "rho", 1.0))
        self._window = np.inf if self.stall_s is None else self.stall_s / rho

    def stalled_units(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The units the current green ``g`` does not serve (the stall rule): queued (at least one vehicle), served
        by ``g``'s links, and no crossing of theirs seen for the rule's window of this green.

        :param g: the current green.
        :param obs: the observation (its time in green is read).
        :param info: the info (``sim_time``, ``queue``).
        """
        n = self.weights.shape[1]
        if self.stall_s is None or len(self._last_crossing) != n or "sim_time" not in info:
            return np.zeros(n, dtype=bool)
        t = float(info["sim_time"])
        since = max(t - green_elapsed_s(obs, self._max_green), 0.0)  # the green's start
        idle = t - np.maximum(self._last_crossing, since)
        queued = np.asarray(info["queue"], dtype=np.float64) >= 1.0
        return (self.weights[g] > 0) & queued & (idle >= self._window - 1e-6)

    def served(self, info: dict[str, Any], key: str) -> np.ndarray:
        """The vehicles of ``info[key]`` (``queue`` or ``arriving``) that each green's links serve (this
        decision's: the current green without its stalled units)."""
        w = self.weights if self._eff_weights is None else self._eff_weights
        return w @ np.asarray(info[key], dtype=np.float64)

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        """The green to ask for, once the current one ``g`` has shown its minimum."""
        raise NotImplementedError

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """Keep the green during a transition and its minimum, else :meth:`choose`.

        :param obs: the observation (its time in green is read).
        :param info: the info (``phase``, ``in_transition``, ``queue``, ``arriving``, ``outgoing_counts``).
        """
        g = int(info["phase"])
        departures = info.get("departures")
        if departures is not None and len(self._last_crossing) == len(departures) and "sim_time" in info:
            self._last_crossing[np.asarray(departures, dtype=np.float64) > 0] = float(info["sim_time"])
        if info["in_transition"] or green_elapsed_s(obs, self._max_green) < self._min_green - 1e-6:
            return g
        self.stalled = self.stalled_units(g, obs, info)
        if self.stalled.any():
            self._eff_weights = self.weights.copy()
            self._eff_weights[g, self.stalled] = 0.0
            self._eff_downstream = self.downstream.copy()
            self._eff_downstream[g] -= self.unit_downstream[g, self.stalled].sum(axis=0)
        try:
            return self.choose(g, obs, info)
        finally:
            self._eff_weights = self._eff_downstream = None


class StopBarGreedy(_StopBarController):
    """The green whose links serve the most vehicles queued or arriving, with hysteresis.

    :param decision_s: seconds between decisions.
    :param near_m: the arrival zone (m).
    :param ratio: another green must score more than ``ratio`` times the current one plus ``margin``.
    :param margin: vehicles (see ``ratio``).
    :param stall_s: the stall rule's window (s); ``None``: off.
    """

    name = "stop-bar-greedy"

    def __init__(self, decision_s: float | None = 1.0, near_m: float = 50.0, ratio: float = 2.0,
                 margin: float = 4.0, stall_s: float | None = 10.0) -> None:
        super().__init__(decision_s, near_m, stall_s)
        self.ratio = number("ratio", ratio, 1.0)
        self.margin = number("margin", margin, 0.0)

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        score = self.served(info, "queue") + self.served(info, "arriving")
        best = int(np.argmax(score))
        if score[g] > 0 and score[best] <= self.ratio * score[g] + self.margin:
            return g
        return best


class _SlotPressure(_StopBarController):
    """What the two pressure controllers share: a decision per slot of ``decision_s`` seconds (10 s, RESCO's and
    Varaiya's fixed slot; Advanced-MP's is 15 s), the arrival zone its effective range (``near_m``, 140 m: what
    a vehicle covers at 50 km/h in one slot), and the downstream term on the outgoing lanes' queues
    (``info["outgoing_queue"]``: vehicles halting on the lanes the links feed).

    :param decision_s: seconds between decisions (the slot).
    :param near_m: the effective range (m): moving vehicles within it can cross the stop bar in one slot.
    :param stall_s: the stall rule's window (s); ``None``: off.
    """

    def __init__(self, decision_s: float | None = 10.0, near_m: float = 140.0, stall_s: float | None = 10.0) -> None:
        super().__init__(decision_s, near_m, stall_s)

    def downstream_queue(self, info: dict[str, Any]) -> np.ndarray:
        """Each green's downstream term: the queues on the outgoing lanes its links feed (lane shares; the current
        green's stalled units' links left out)."""
        d = self.downstream if self._eff_downstream is None else self._eff_downstream
        return d @ np.asarray(info["outgoing_queue"], dtype=np.float64)


class QueuePressure(_SlotPressure):
    """Max pressure (Varaiya 2013) on what a green can serve in one slot: each green's links' vehicles queued or
    arriving within the effective range upstream, less the queues on the lanes they feed; the green of largest
    pressure, decided once per slot (the current one kept on a tie).

    :param decision_s: seconds between decisions (the slot).
    :param near_m: the effective range (m).
    :param stall_s: the stall rule's window (s); ``None``: off.
    """

    name = "max-pressure-queue"

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        pressure = self.served(info, "queue") + self.served(info, "arriving") - self.downstream_queue(info)
        best = int(np.argmax(pressure))
        return g if pressure[best] <= pressure[g] else best


class EfficientPressure(_SlotPressure):
    """Advanced-MP (Zhang et al. 2022): a green's efficient pressure is its links' queues upstream less the queues
    downstream; the current green is kept while its effective running vehicles (moving within the effective
    range) are at least the largest efficient pressure, else the green of largest efficient pressure (which may
    be the current one).

    :param decision_s: seconds between decisions (the slot).
    :param near_m: the effective range (m).
    :param stall_s: the stall rule's window (s); ``None``: off.
    """

    name = "efficient-pressure"

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        pressure = self.served(info, "queue") - self.downstream_queue(info)
        running = self.served(info, "arriving")[g]
        best = int(np.argmax(pressure))
        return g if running >= pressure[best] else best


class StopBarActuated(_StopBarController):
    """Actuated control on estimated arrivals: greens in plan order, extended while vehicles arrive.

    :param decision_s: seconds between decisions (1 s: actuated's tempo).
    :param near_m: the arrival zone (m), where actuated control's detectors would be.
    :param extend_at: the arrivals near the green's stop bars that extend it (vehicles).
    :param skip_below: a green whose links serve fewer vehicles queued or arriving is skipped.
    :param stall_s: the stall rule's window (s); ``None``: off.
    :param min_green_s: actuated's minimum green (s), held by the controller; ``None``: the env's ``min_green``.
    :param max_green_s: actuated's maximum green (s): the green moves on to the next call once shown this long;
        ``None``: the env's ``max_green`` (which the env enforces itself).
    """

    name = "probe-actuated"

    def __init__(self, decision_s: float | None = 1.0, near_m: float = 50.0, extend_at: float = 0.5,
                 skip_below: float = 0.5, stall_s: float | None = 10.0, min_green_s: float | None = None,
                 max_green_s: float | None = None) -> None:
        super().__init__(decision_s, near_m, stall_s)
        self.extend_at = number("extend_at", extend_at, 0.0)
        self.skip_below = number("skip_below", skip_below, 0.0)
        self.min_green_s = None if min_green_s is None else number("min_green_s", min_green_s, 0.0)
        self.max_green_s = None if max_green_s is None else number("max_green_s", max_green_s, 0.0, low_open=True)
        if self.min_green_s is not None and self.max_green_s is not None and self.max_green_s < self.min_green_s:
            raise InputError(f"max_green_s ({max_green_s!r}) must be >= min_green_s ({min_green_s!r})")

    def choose(self, g: int, obs: np.ndarray, info: dict[str, Any]) -> int:
        elapsed = green_elapsed_s(obs, self._max_green)
        if self.min_green_s is not None and elapsed < self.min_green_s - 1e-6:
            return g
        maxed = self.max_green_s is not None and elapsed >= self.max_green_s - 1e-6
        arriving = self.served(info, "arriving")
        if arriving[g] >= self.extend_at and not maxed:  # vehicles still arrive: extend, up to the max green
            return g
        demand = self.served(info, "queue") + arriving
        for step in range(1, self._n):  # the next green in plan order that has a call
            nxt = (g + step) % self._n
            if demand[nxt] >= self.skip_below:
                return nxt
        return g if demand[g] >= self.skip_below else (g + 1) % self._n
