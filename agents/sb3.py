"""PPO and DQN policies from stable-baselines3 and MaskablePPO and RecurrentPPO ones from sb3-contrib, loaded from a
saved model, acting deterministically.

A MaskablePPO policy is given the action mask of every decision (:class:`agents.features.ActionMask`: the current
green only while it is younger than its minimum or in a transition), as in training; a RecurrentPPO policy keeps its
LSTM state across an episode (reset with the controller). A policy trained with its own decision interval or
observation (``decision_s``, ``observe`` of its run) asks the environment for them (``env_overrides``).

A policy trained on one intersection drives any signal whose spaces are its own (one intersection, or every
signal of a network of that layout). A policy shared by every signal of a network (``python -m train.ppo
--network``) saw each signal's observation padded with zeros at its end to the longest one, and chose among as
many actions as the signal with the most (an action past a signal's own counts as its action 0, SuperSuit's
rule): it drives any signal that fits in its spaces, padded the same way. Its run's ``config.json`` says which
(``"network": true``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from estimation.checks import InputError, choice

ALGORITHMS = ("ppo", "dqn", "maskable-ppo", "recurrent-ppo")


def resolve_model_path(path: str | os.PathLike) -> Path:
    """The model file for ``path``: a ``.zip``, or a training run folder (its ``model.zip``,
    else its latest checkpoint).

    :param path: a model file or a ``python -m train.ppo --out`` folder.
    :raises ValueError: nothing loadable there.
    """
    p = Path(path)
    if p.is_dir():
        for candidate in (p / "model.zip", p / "checkpoints" / "latest.zip"):
            if candidate.is_file():
                return candidate
        raise InputError(f"{path}: no model.zip or checkpoints/latest.zip in this folder")
    if p.is_file():
        return p
    if p.with_suffix(".zip").is_file():
        return p.with_suffix(".zip")
    raise InputError(f"{path}: no such model file")


def run_config(model_path: Path) -> dict[str, Any] | None:
    """The parsed ``config.json`` of a model's training run (the model's folder, or the run folder above
    ``checkpoints/``); ``None`` without a readable one.

    :param model_path: the model file.
    """
    import json

    for folder in (model_path.parent, model_path.parent.parent):
        cfg = folder / "config.json"
        if cfg.is_file():
            try:
                data = json.loads(cfg.read_text())
            except ValueError:
                return None
            return data if isinstance(data, dict) else None
    return None


def _ppo_entry(model_path: Path) -> dict[str, Any] | None:
    """The ``ppo`` entry of the run's ``config.json`` (a dict), or ``None``."""
    data = run_config(model_path)
    entry = data.get("ppo") if data is not None else None
    return entry if isinstance(entry, dict) else None


def run_interface(model_path: Path) -> tuple[str, str, str | None]:
    """The observation features, actions and count granularity a model was trained with, from its run's
    ``config.json`` (the model's folder, or the run folder above ``checkpoints/``): a run written before lane
    groups existed counted approaches. ``("none", "phase", None)`` (the environment's own spaces) without one.

    :param model_path: the model file.
    """
    ppo = _ppo_entry(model_path)
    if ppo is None:
        return "none", "phase", None
    env = ppo.get("env") if isinstance(ppo.get("env"), dict) else {}
    return str(ppo.get("features", "none")), str(ppo.get("actions", "phase")), str(env.get("granularity", "approach"))


def run_overrides(model_path: Path) -> dict[str, Any]:
    """The environment arguments a model's training run set for its policy (its ``decision_s`` as ``delta_time``,
    its ``observe``, with the ``near_m`` of its environment), from its run's ``config.json``; ``{}`` for a run
    that set neither (the environment's own then apply, as before these existed).

    :param model_path: the model file.
    """
    ppo = _ppo_entry(model_path)
    out: dict[str, Any] = {}
    try:
        if ppo is not None and ppo.get("decision_s") is not None:
            out["delta_time"] = float(ppo["decision_s"])
        if ppo is not None and ppo.get("observe") is not None:
            out["observe"] = tuple(str(x) for x in ppo["observe"])
            out["near_m"] = float((ppo.get("env") or {}).get("near_m", 50.0))
    except (ValueError, TypeError, AttributeError):
        return {}
    return out


def run_is_shared(model_path: Path) -> bool:
    """Whether a model's training run shared one policy over a network's signals (its ``config.json`` says
    ``"network": true``, at the top or in its ``ppo`` entry): its observations were padded.

    :param model_path: the model file.
    """
    data = run_config(model_path)
    ppo = _ppo_entry(model_path)
    return data is not None and ppo is not None and bool(data.get("network") or ppo.get("network"))


def run_algorithm(model_path: Path) -> str | None:
    """The algorithm (one of :data:`ALGORITHMS`) a model's training run used, from its run's ``config.json`` (a run
    written before DQN existed is PPO); ``None`` without a readable one.

    :param model_path: the model file.
    """
    ppo = _ppo_entry(model_path)
    return str(ppo.get("algorithm", "ppo")) if ppo is not None else None


def algorithm_class(algo: str) -> Any:
    """The class that loads a model of ``algo`` (stable-baselines3's ``PPO``, ``DQN``; sb3-contrib's ``MaskablePPO``,
    ``RecurrentPPO``).

    :param algo: one of :data:`ALGORITHMS`.
    """
    if algo in ("maskable-ppo", "recurrent-ppo"):
        from sb3_contrib import MaskablePPO, RecurrentPPO

        return MaskablePPO if algo == "maskable-ppo" else RecurrentPPO
    from stable_baselines3 import DQN, PPO

    return PPO if algo == "ppo" else DQN


class SB3Controller:
    """A saved policy (``PPO``, ``DQN``, ``MaskablePPO`` or ``RecurrentPPO``), deterministic actions, on one signal.

    The model is loaded on construction (on the CPU). If its training run used extra
    observation features (:mod:`agents.features`, named in the run's ``config.json``), the
    controller computes them the same way. The signal's spaces must be the policy's, or, for a policy
    shared over a network's signals, fit in them (checked at reset; the observation is then padded).

    :param path: a model ``.zip`` or a training run folder.
    :param algo: one of :data:`ALGORITHMS`.
    :param features: the observation features; ``None``: from the run's ``config.json``.
    :param actions: the policy's actions (``"phase"`` or ``"cycle"``); ``None``: from the run's ``config.json``.
    """

    def __init__(self, path: str | os.PathLike, algo: str = "ppo", features: str | None = None,
                 actions: str | None = None) -> None:
        choice("algo", algo, ALGORITHMS)
        self.algo = algo
        self.path = resolve_model_path(path)
        self.name = f"{algo}:{path}"
        from agents.features import ACTIONS, FEATURES

        saved_features, saved_actions, self.granularity = run_interface(self.path)
        self.features = saved_features if features is None else features
        self.actions = saved_actions if actions is None else actions
        choice("features", self.features, FEATURES)
        choice("actions", self.actions, ACTIONS)
        self.shared = run_is_shared(self.path)
        self._n_greens = 0
        self._width = 0
        self._features = None
        trained = run_algorithm(self.path)
        if trained is not None and trained != algo:
            raise InputError(f"{path}: the run trained {trained.upper()}, not {algo.upper()} (use {trained}:{path})")
        self.overrides = run_overrides(self.path)
        self.recurrent = algo == "recurrent-ppo"
        self._mask = None
        self._state: Any = None
        self._episode_start = np.ones((1,), dtype=bool)
        cls = algorithm_class(algo)
        try:
            self.model = cls.load(str(self.path), device="cpu")
        except Exception as exc:  # noqa: BLE001 - zip, pickle and shape errors alike
            raise InputError(f"{path}: cannot load a {algo.upper()} model ({type(exc).__name__}: {exc})") from None
        from gymnasium import spaces

        if not isinstance(self.model.action_space, spaces.Discrete):
            what = "mask: an action mask needs discrete actions" if algo == "maskable-ppo" else "discrete actions only"
            raise InputError(f"controller {self.name}: {what}, the model's are {self.model.action_space}")

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """The agent sets the greens, and the counts are those the policy was trained on (lane groups or
        approaches, from its run's ``config.json``), at its decision interval and with its observation where its run
        set them (``decision_s``, ``observe``).

        :param config: the :class:`envs.config.EnvConfig` the environment would get.
        """
        out: dict[str, Any] = {"signal_control": "agent"}
        if self.granularity is not None:
            out["granularity"] = self.granularity
        return {**out, **self.overrides}

    def check(self, env: Any) -> None:
        """Check that the policy fits the signal: its observation (with the policy's features) and actions are the
        model's, or fit in them for a policy shared over a network's signals. The evaluation calls it before the
        first reset (before SUMO starts); :meth:`reset` again.

        :param env: the environment or a network's junction.
        :raises InputError: it does not fit.
        """
        from agents.features import PolicyFeatures

        n = int(env.action_space.n)
        features = PolicyFeatures(self.features, env)
        ours = (env.observation_space.shape[0] + features.size,)
        theirs = self.model.observation_space.shape
        n_actions = 2 if self.actions == "cycle" else n
        fits = ours[0] <= theirs[0] and n_actions <= self.model.action_space.n if self.shared \
            else ours == theirs and n_actions == self.model.action_space.n
        if not fits:
            raise InputError(f"{self.path}: the model was trained on observations {theirs} and "
                             f"{self.model.action_space.n} actions; this signal gives {ours} and {n_actions}")

    def reset(self, env: Any) -> None:
        """Check that the policy fits the signal (:meth:`check`); a new episode (the LSTM state of a recurrent
        policy starts anew).

        :param env: the environment or the network's junction (:meth:`envs.network.ProbeCountNetworkEnv.junction`),
            right after ``reset()``.
        """
        from agents.features import PolicyFeatures

        self.check(env)
        self._n_greens = int(env.action_space.n)
        self._features = PolicyFeatures(self.features, env)
        if self._features.memory is not None:  # as the wrapper's reset: every green counts as just shown
            self._features.memory.last[:] = float(env.unwrapped.sim_time)
        self._width = int(self.model.observation_space.shape[0])
        if self.algo == "maskable-ppo":
            from agents.features import ActionMask

            self._mask = ActionMask.of(env, self.actions, int(self.model.action_space.n))
        self._state = None  # a recurrent policy's LSTM state: new at every episode
        self._episode_start = np.ones((1,), dtype=bool)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """The policy's deterministic action.

        :param obs: the observation.
        :param info: the info (signal fields and flows, for the policy's features).
        """
        mask = self._mask(obs, info) if self._mask is not None else None  # from the environment's own observation
        if self._features is not None and self._features.size:
            obs = np.concatenate([obs, self._features.update(info)]).astype(np.float32)
        if self.shared and len(obs) < self._width:  # padded with zeros at its end, as in training
            obs = np.pad(np.asarray(obs, dtype=np.float32), (0, self._width - len(obs)))
        if mask is not None:
            action, _ = self.model.predict(obs, deterministic=True, action_masks=mask)
        elif self.recurrent:
            action, self._state = self.model.predict(obs, state=self._state, episode_start=self._episode_start,
                                                     deterministic=True)
            self._episode_start = np.zeros((1,), dtype=bool)
        else:
            action, _ = self.model.predict(obs, deterministic=True)
        action = int(np.asarray(action).reshape(-1)[0])
        if self.actions == "cycle":
            from agents.features import cycle_action

            return cycle_action(action, info, self._n_greens)
        return action if action < self._n_greens else 0  # past the signal's own (a shared policy): its action 0
