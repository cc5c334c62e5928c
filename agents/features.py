"""What a learned policy sees and does beyond the environment's own spaces.

Observation features (``features=``): signal memory, how long ago each green was last shown.

The environment's observation holds the current green and its time in phase, but no
memory of the other greens: a reactive policy cannot tell a left turn that has waited
two minutes from one served ten seconds ago when both hide in the same approach count.
:class:`GreenMemory` adds, per green, the seconds since it was last shown divided by
``horizon_s`` (clipped to 1). It is signal state only (no traffic information), the same in
every observation mode, so it changes nothing in the estimated-vs-true comparison.

:class:`GreenMemoryWrapper` appends it to the observation during training; the SB3
controller computes it the same way from ``(obs, info)`` at evaluation.

Actions (``actions=``): ``"phase"`` is the environment's own (the green to show next);
``"cycle"`` is a binary keep/advance choice, the greens following the plan's order
(:class:`CycleActionWrapper`), as a signal engineer's phase sequence: every green is
served each cycle, and a policy only learns how long to hold each one. The SB3
controller maps the policy's action back the same way.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from estimation.checks import choice, number

FEATURES = ("none", "green-memory")
ACTIONS = ("phase", "cycle")
DEFAULT_HORIZON_S = 120.0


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


class GreenMemoryWrapper(gym.Wrapper):
    """Appends :class:`GreenMemory` to the observation.

    :param env: a ProbeCountIntersection-v0 environment.
    :param horizon_s: the features' normaliser (s).
    """

    def __init__(self, env: gym.Env, horizon_s: float = DEFAULT_HORIZON_S) -> None:
        super().__init__(env)
        n = int(env.action_space.n)
        self.memory = GreenMemory(n, horizon_s)
        low = np.concatenate([env.observation_space.low, np.zeros(n, dtype=np.float32)])
        high = np.concatenate([env.observation_space.high, np.ones(n, dtype=np.float32)])
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(**kwargs)
        return np.concatenate([obs, self.memory.reset(info)]).astype(np.float32), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return np.concatenate([obs, self.memory.update(info)]).astype(np.float32), reward, terminated, truncated, info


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


def wrap(env: gym.Env, features: str, actions: str = "phase") -> gym.Env:
    """``env`` with the observation features and actions a policy was trained with.

    :param env: the environment.
    :param features: one of :data:`FEATURES`.
    :param actions: one of :data:`ACTIONS`.
    """
    choice("features", features, FEATURES)
    choice("actions", actions, ACTIONS)
    if features == "green-memory":
        env = GreenMemoryWrapper(env)
    return CycleActionWrapper(env) if actions == "cycle" else env
