"""What a learned policy sees and does beyond the environment's own spaces.

Observation features (``features=``): ``"green-memory"``, how long ago each green was last shown;
``"green-memory+flows"``, that and the step's stop-bar departures and arrivals per unit; ``"green-memory+sd"``,
that and each unit's estimate's standard deviation.

The environment's observation holds the current green and its time in phase, but no
memory of the other greens: a reactive policy cannot tell a left turn that has waited
two minutes from one served ten seconds ago when both hide in the same approach count.
:class:`GreenMemory` adds, per green, the seconds since it was last shown divided by
``horizon_s`` (clipped to 1). It is signal state only (no traffic information), the same in
every observation mode, so it changes nothing in the estimated-vs-true comparison.

:class:`GreenMemoryWrapper` appends it to the observation during training; the SB3
controller computes it the same way from ``(obs, info)`` at evaluation.

:class:`Flows` adds, per observed unit (lane group or approach), the vehicles that crossed its stop
bar during the step and those that entered its stretch, each divided by what the unit's lanes pass
in a step at saturation flow (0.5 veh/s a lane), clipped to [0, 2]. They are the counts' rates of
change, what an actuated program's detectors see: whether the green is still discharging a queue
and whether vehicles are still coming. They are traffic information, so they follow the observation
mode as the counts do (``info["departures"]``, ``info["arrivals"]``: the truth on true counts,
probes / rho on the estimates). :class:`PolicyFeatures` builds the features a name stands for from
an environment; the wrapper and the SB3 controller both use it.

:class:`Uncertainty` adds, per observed unit, the standard deviation of its estimated count (the square root of
``info["estimated_lane_count_var"]``, or of ``info["estimated_count_var"]`` per approach) over the unit's jam
capacity (the counts' own scale), clipped to [0, 1]: how far a policy can trust each count. On true counts it is
0; an estimator without a variance gives 0. One policy trained over random LMPs sees the counts alone otherwise, and
cannot tell the good estimates of a high LMP from the poor ones of a low LMP.

Action masks (MaskablePPO): :class:`ActionMask`, only the current green while it is younger than its minimum or the
signal is in a transition; :class:`ActionMaskWrapper` exposes it in training as ``action_masks()``.

Actions (``actions=``): ``"phase"`` is the environment's own (the green to show next);
``"cycle"`` is a binary keep/advance choice, the greens following the plan's order
(:class:`CycleActionWrapper`), as a signal engineer's phase sequence: every green is
served each cycle, and a policy only learns how long to hold each one. The SB3
controller maps the policy's action back the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from estimation.checks import InputError, choice, number

FEATURES = ("none", "green-memory", "green-memory+flows", "green-memory+sd")
ACTIONS = ("phase", "cycle")
DEFAULT_HORIZON_S = 120.0
SATURATION_VEH_S_PER_LANE = 0.5
FLOW_HIGH = 2.0


class GreenMemory:
    """Seconds since each green was last shown, normalised.

    :param n_greens: number of green phases.
    :param horizon_s: the normaliser (s); the feature is clipped to 1 beyond it.
    """

    def __init__(self, n_greens: int, horizon_s: float = DEFAULT_HORIZON_S) -> None:
        number("n_greens", n_greens, 1, integer=True)
        number("horizon_s", horizon_s, 0.0, low_open=True)
        self.n = int(n_greens)
        self.horizon_s = float(horizon_s)
        self.last = np.zeros(self.n)

    def reset(self, info: dict[str, Any]) -> np.ndarray:
        """Start an episode (every green counts as just shown).

        :param info: the reset's info (``sim_time``).
        """
        self.last[:] = float(info["sim_time"])
        return self.update(info)

    def update(self, info: dict[str, Any]) -> np.ndarray:
        """The features at this decision.

        :param info: the decision's info (``phase``, ``in_transition``, ``sim_time``).
        """
        t = float(info["sim_time"])
        if not info["in_transition"]:
            self.last[int(info["phase"])] = t
        return np.clip((t - self.last) / self.horizon_s, 0.0, 1.0).astype(np.float32)


class Flows:
    """The step's stop-bar departures and stretch arrivals per unit, as shares of saturation flow.

    :param lanes: lanes of each observed unit.
    :param delta_time: simulated seconds per step.
    """

    def __init__(self, lanes: Sequence[int], delta_time: float) -> None:
        number("delta_time", delta_time, 0.0, low_open=True)
        if not lanes or min(lanes) < 1:
            raise InputError(f"lanes: every unit needs at least one lane, got {list(lanes)}")
        self.per_step = np.asarray(lanes, dtype=np.float64) * SATURATION_VEH_S_PER_LANE * float(delta_time)
        self.n = 2 * len(self.per_step)

    def update(self, info: dict[str, Any]) -> np.ndarray:
        """The features at this decision: departures of every unit, then arrivals.

        :param info: the decision's info (``departures``, ``arrivals``).
        """
        rates = np.concatenate([np.asarray(info["departures"]), np.asarray(info["arrivals"])]) / np.tile(self.per_step, 2)
        return np.clip(rates, 0.0, FLOW_HIGH).astype(np.float32)


class Uncertainty:
    """Each observed unit's estimate's standard deviation over its jam capacity.

    :param capacities: the jam capacity of each observed unit (veh).
    :param truth: whether the observation is the true counts (the feature is then 0).
    """

    def __init__(self, capacities: Sequence[float], truth: bool) -> None:
        if not len(capacities) or min(capacities) <= 0:
            raise InputError(f"capacities: every unit needs a jam capacity > 0, got {list(capacities)}")
        self.capacity = np.asarray(capacities, dtype=np.float64)
        self.truth = bool(truth)
        self.n = len(self.capacity)

    def update(self, info: dict[str, Any]) -> np.ndarray:
        """The features at this decision.

        :param info: the decision's info (``estimated_lane_count_var`` per lane group, else ``estimated_count_var``).
        """
        if self.truth:
            return np.zeros(self.n, dtype=np.float32)
        var = info.get("estimated_lane_count_var")
        var = info["estimated_count_var"] if var is None else var
        var = np.nan_to_num(np.asarray(var, dtype=np.float64), nan=0.0)
        return np.clip(np.sqrt(np.maximum(var, 0.0)) / self.capacity, 0.0, 1.0).astype(np.float32)


class PolicyFeatures:
    """The features ``name`` stands for, for one environment.

    :param name: one of :data:`FEATURES`.
    :param env: a ProbeCountIntersection-v0 environment (possibly wrapped) or a network's junction, for its greens,
        units and step.
    """

    def __init__(self, name: str, env: gym.Env) -> None:
        choice("features", name, FEATURES)
        self.name = name
        n = int(env.action_space.n)
        self.memory = GreenMemory(n) if name != "none" else None
        self.flows = self.sd = None
        base = env.unwrapped
        if name == "green-memory+flows":
            self.flows = Flows([len(u.lanes) for u in base.units], float(base.config.delta_time))
        if name == "green-memory+sd":
            self.sd = Uncertainty([float(u.jam_capacity) for u in base.units], base.config.observation == "true")
        self.size = (n if self.memory else 0) + (self.flows.n if self.flows else 0) + (self.sd.n if self.sd else 0)
        self.high = np.concatenate([np.ones(n if self.memory else 0), np.full(self.flows.n if self.flows else 0, FLOW_HIGH),
                                    np.ones(self.sd.n if self.sd else 0)])

    def reset(self, info: dict[str, Any]) -> np.ndarray:
        """Start an episode.

        :param info: the reset's info.
        """
        if self.memory is not None:
            self.memory.last[:] = float(info["sim_time"])
        return self.update(info)

    def update(self, info: dict[str, Any]) -> np.ndarray:
        """The features at this decision.

        :param info: the decision's info.
        """
        parts = [self.memory.update(info)] if self.memory is not None else []
        if self.flows is not None:
            parts.append(self.flows.update(info))
        if self.sd is not None:
            parts.append(self.sd.update(info))
        return np.concatenate(parts).astype(np.float32) if parts else np.zeros(0, dtype=np.float32)


class GreenMemoryWrapper(gym.Wrapper):
    """Appends :class:`PolicyFeatures` (by default :class:`GreenMemory`) to the observation.

    :param env: a ProbeCountIntersection-v0 environment.
    :param horizon_s: the green memory's normaliser (s).
    :param features: the features' name, one of :data:`FEATURES` but ``"none"``.
    """

    def __init__(self, env: gym.Env, horizon_s: float = DEFAULT_HORIZON_S, features: str = "green-memory") -> None:
        super().__init__(env)
        if features == "none":
            raise InputError("features: the wrapper appends features; 'none' has none")
        self.features = PolicyFeatures(features, env)
        self.features.memory.horizon_s = float(number("horizon_s", horizon_s, 0.0, low_open=True))
        self.memory = self.features.memory
        low = np.concatenate([env.observation_space.low, np.zeros(self.features.size, dtype=np.float32)])
        high = np.concatenate([env.observation_space.high, self.features.high.astype(np.float32)])
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(**kwargs)
        return np.concatenate([obs, self.features.reset(info)]).astype(np.float32), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return np.concatenate([obs, self.features.update(info)]).astype(np.float32), reward, terminated, truncated, info


def cycle_action(action: int, info: dict[str, Any], n_greens: int) -> int:
    """The environment's action for a keep (0) / advance (1) choice.

    :param action: 0 keeps the current green, 1 asks for the next one in plan order.
    :param info: the decision's info (``phase``).
    :param n_greens: number of green phases.
    """
    g = int(info["phase"])
    return (g + 1) % n_greens if int(action) == 1 else g


class CycleActionWrapper(gym.Wrapper):
    """``Discrete(2)``: keep the current green (0) or advance to the next in plan order (1).

    :param env: a ProbeCountIntersection-v0 environment (possibly wrapped).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.n_greens = int(env.action_space.n)
        self.action_space = gym.spaces.Discrete(2)
        self._info: dict[str, Any] = {"phase": 0}

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(**kwargs)
        self._info = info
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(cycle_action(action, self._info, self.n_greens))
        self._info = info
        return obs, reward, terminated, truncated, info


MASK_TOLERANCE_S = 1e-3  # the green's age is read from the float32 observation


class ActionMask:
    """Which actions a policy may take at a decision (MaskablePPO's ``action_masks()``): only the current green while
    it is younger than ``min_green`` or the signal is in a transition (the signal ignores a request then), every
    green otherwise; with keep/advance actions, keep only, or both.

    It reads the environment's own observation (its last entry: the green's age over ``max_green``) and the signal
    fields of ``info``, so training (:class:`ActionMaskWrapper`) and the SB3 controller compute the same mask.

    :param n_greens: the signal's greens.
    :param min_green: the shortest green (s).
    :param max_green: the longest green (s; the observation's normaliser of the green's age).
    :param actions: ``"phase"`` or ``"cycle"``.
    :param width: the mask's length (a policy shared over a network's signals has more actions than a signal: the
        others are masked); ``None``: the actions'.
    """

    def __init__(self, n_greens: int, min_green: float, max_green: float, actions: str = "phase",
                 width: int | None = None) -> None:
        choice("actions", actions, ACTIONS)
        self.n = int(number("n_greens", n_greens, 1, integer=True))
        self.min_green = float(min_green)
        self.max_green = float(max_green)
        self.actions = actions
        own = 2 if actions == "cycle" else self.n
        self.width = own if width is None else int(width)
        if self.width < own:
            raise InputError(f"mask: {self.width} actions cannot hold the signal's {own}")

    @classmethod
    def of(cls, env: Any, actions: str = "phase", width: int | None = None) -> ActionMask:
        """The mask of an environment's (or a junction's) signal.

        :param env: the environment (possibly wrapped) or a junction.
        :param actions: ``"phase"`` or ``"cycle"``.
        :param width: the policy's number of actions (``None``: the signal's).
        """
        timing = env.unwrapped.timing
        return cls(int(env.unwrapped.action_space.n), float(timing["min_green"]), float(timing["max_green"]),
                   actions, width)

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The mask at this decision (``True``: allowed).

        :param obs: the environment's observation (before any policy feature is appended).
        :param info: its info (``phase``, ``in_transition``).
        """
        young = bool(info["in_transition"]) or float(obs[-1]) * self.max_green < self.min_green - MASK_TOLERANCE_S
        mask = np.zeros(self.width, dtype=bool)
        if self.actions == "cycle":
            mask[0] = True
            mask[1] = not young
        elif young:
            mask[int(info["phase"])] = True
        else:
            mask[: self.n] = True
        return mask


class ActionMaskWrapper(gym.Wrapper):
    """Exposes :class:`ActionMask`'s mask of the latest observation as ``action_masks()`` (what sb3-contrib's
    MaskablePPO asks every environment for). It wraps the environment itself, before any feature is appended.

    :param env: a ProbeCountIntersection-v0 environment.
    :param actions: the policy's actions, ``"phase"`` or ``"cycle"`` (the mask is over them).
    """

    def __init__(self, env: gym.Env, actions: str = "phase") -> None:
        super().__init__(env)
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise InputError(f"mask: an action mask needs discrete actions, not {env.action_space}")
        self.mask = ActionMask.of(env, actions)
        self._mask = np.ones(self.mask.width, dtype=bool)

    def action_masks(self) -> np.ndarray:
        """The actions allowed at the coming decision."""
        return self._mask.copy()

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(**kwargs)
        self._mask = self.mask(obs, info)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._mask = self.mask(obs, info)
        return obs, reward, terminated, truncated, info


def wrap(env: gym.Env, features: str, actions: str = "phase", mask: bool = False) -> gym.Env:
    """``env`` with the observation features and actions a policy was trained with.

    :param env: the environment.
    :param features: one of :data:`FEATURES`.
    :param actions: one of :data:`ACTIONS`.
    :param mask: expose the action mask (:class:`ActionMaskWrapper`, innermost: it reads the environment's own
        observation).
    """
    choice("features", features, FEATURES)
    choice("actions", actions, ACTIONS)
    if mask:
        env = ActionMaskWrapper(env, actions)
    if features != "none":
        env = GreenMemoryWrapper(env, features=features)
    return CycleActionWrapper(env) if actions == "cycle" else env
