"""A policy shared by every signal of a network (parameter sharing), run on one signal.

A policy trained on the network env through SuperSuit's padding (``python -m train.ppo --network``) saw
each signal's observation padded with zeros at its end to the longest one, and chose among as many
actions as the signal with the most (an action past a signal's own counts as its action 0, SuperSuit's
rule). :class:`SharedPolicyController` does the same for the signal it drives; on a signal whose spaces
are the policy's own it is :class:`agents.sb3.SB3Controller`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.sb3 import SB3Controller
from estimation.checks import InputError


class SharedPolicyController(SB3Controller):
    """A saved stable-baselines3 policy, observations padded and actions folded as SuperSuit's padding does.

    :param path: a model ``.zip`` or a training run folder.
    :param algo: ``"ppo"`` or ``"dqn"``.
    :param features: the observation features; ``None``: from the run's ``config.json``.
    :param actions: the policy's actions; ``None``: from the run's ``config.json``.
    """

    def reset(self, env: Any) -> None:
        """Check that the signal's observation fits in the policy's, and its actions among the policy's.

        :param env: the signal (:meth:`envs.network.ProbeCountNetworkEnv.junction`) or a single env, after reset.
        """
        from agents.features import NETWORK_FEATURES, PolicyFeatures

        if self.features not in NETWORK_FEATURES:
            raise InputError(f"{self.path}: features {self.features!r} are not supported on a network's signals")
        n = int(env.action_space.n)
        self._features = PolicyFeatures(self.features, env)
        if self._features.memory is not None:
            self._features.memory.last[:] = float(env.unwrapped.sim_time)
        self._n_greens = n
        ours = env.observation_space.shape[0] + self._features.size
        self._width = int(self.model.observation_space.shape[0])
        n_actions = 2 if self.actions == "cycle" else n
        if ours > self._width or n_actions > self.model.action_space.n:
            raise InputError(f"{self.path}: the model was trained on observations ({self._width},) and "
                             f"{self.model.action_space.n} actions; this signal gives ({ours},) and {n_actions}")

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """The policy's deterministic action for this signal.

        :param obs: the signal's observation.
        :param info: its info (signal fields).
        """
        if self._features is not None and self._features.size:
            obs = np.concatenate([obs, self._features.update(info)])
        obs = np.pad(np.asarray(obs, dtype=np.float32), (0, self._width - len(obs)))
        action, _ = self.model.predict(obs, deterministic=True)
        action = int(action)
        if self.actions == "cycle":
            from agents.features import cycle_action

            return cycle_action(action, info, self._n_greens)
        return action if action < self._n_greens else 0
