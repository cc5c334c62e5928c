"""Independent PPO with parameter sharing on the network env: one stable-baselines3 policy for every signal.

Each signal is an independent learner (its own observation, action and reward) whose experience trains
the one shared policy. The signals' observations get the policy's features (:mod:`agents.features`:
green memory, keep/advance actions, as on one intersection) in :class:`PolicyFeatures`, then SuperSuit
pads them to the longest (``pad_observations_v0``) and the actions to the most (``pad_action_space_v0``),
turns the agents into the entries of a vector env (``pettingzoo_env_to_vec_env_v1``) and concatenates
``n_envs`` copies (``concat_vec_envs_v1``: worker processes, one SUMO each, for more than one).

``python -m train.ppo --network ...`` (or a multi-signal ``--scenario``) trains with :func:`train_shared`;
:class:`agents.sb3.SB3Controller` runs the saved policy on each signal, padded the same way.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from estimation.checks import InputError
from estimation.files import atomic_path, write_json
from train.config import PPOConfig, training_seed


class PolicyFeatures(ParallelEnv):
    """The network env with, per agent, the policy's observation features and actions (:mod:`agents.features`).

    :param env: a :class:`envs.network.ProbeCountNetworkEnv`.
    :param features: ``"none"`` or ``"green-memory"`` (the flows are not built for a network's signals).
    :param actions: ``"phase"`` or ``"cycle"``.
    """

    def __init__(self, env: Any, features: str, actions: str) -> None:
        from agents.features import NETWORK_FEATURES, GreenMemory

        if features not in NETWORK_FEATURES:
            raise InputError(f"features: {features!r} are not supported on a network (use one of {NETWORK_FEATURES})")

        self.env = env
        self.features, self.actions = features, actions
        self.metadata = env.metadata
        self.render_mode = None
        self.possible_agents = list(env.possible_agents)
        self.agents: list[str] = []
        self._n = {a: int(env.action_space(a).n) for a in self.possible_agents}
        self._memory = {a: GreenMemory(n) for a, n in self._n.items()} if features == "green-memory" else None
        self.observation_spaces, self.action_spaces = {}, {}
        for a in self.possible_agents:
            space = env.observation_space(a)
            if self._memory is not None:
                n = self._n[a]
                space = spaces.Box(low=np.concatenate([space.low, np.zeros(n, dtype=np.float32)]),
                                   high=np.concatenate([space.high, np.ones(n, dtype=np.float32)]), dtype=np.float32)
            self.observation_spaces[a] = space
            self.action_spaces[a] = spaces.Discrete(2) if actions == "cycle" else env.action_space(a)
        self._infos: dict[str, dict] = {}

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def _obs(self, observations: dict, infos: dict, first: bool) -> dict:
        if self._memory is None:
            return observations
        out = {}
        for a, obs in observations.items():
            memory = self._memory[a]
            extra = memory.reset(infos[a]) if first else memory.update(infos[a])
            out[a] = np.concatenate([obs, extra]).astype(np.float32)
        return out

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        observations, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        self._infos = infos
        return self._obs(observations, infos, True), infos

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        if self.actions == "cycle":
            from agents.features import cycle_action

            actions = {a: cycle_action(int(act), self._infos[a], self._n[a]) for a, act in actions.items()}
        observations, rewards, terms, truncs, infos = self.env.step(actions)
        self.agents = list(self.env.agents)
        self._infos = infos
        return self._obs(observations, infos, False), rewards, terms, truncs, infos

    def close(self) -> None:
        self.env.close()

    def render(self) -> None:
        return None


def network_vec_env(cfg: PPOConfig, tls_ids: Any = None) -> Any:
    """The training vector env: every signal of ``cfg.n_envs`` networks, one SB3 env entry per signal.

    :param cfg: the training configuration (its ``env``, ``n_envs``, ``features``, ``actions``).
    :param tls_ids: the signals (``None``: every one).
    """
    import supersuit as ss
    from stable_baselines3.common.vec_env import VecMonitor

    import envs

    env = PolicyFeatures(envs.parallel_env(config=cfg.env, tls_ids=tls_ids), cfg.features, cfg.actions)
    env = ss.pad_action_space_v0(ss.pad_observations_v0(env))
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, cfg.n_envs, num_cpus=cfg.n_envs if cfg.n_envs > 1 else 0,
                                 base_class="gymnasium")
    return VecMonitor(seeded_sb3_vec_env(venv))


def seeded_sb3_vec_env(venv: Any) -> Any:
    """SuperSuit's stable-baselines3 wrapper of ``venv``, with SB3's ``seed``: the seed goes to the next reset
    (SuperSuit's concatenated envs take it there; their SB3 wrapper passes ``seed`` on to them, which have none).

    :param venv: SuperSuit's concatenated vector env.
    """
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    class Seeded(SB3VecEnvWrapper):
        def __init__(self, inner: Any) -> None:
            super().__init__(inner)
            self._next_seed: int | None = None

        def seed(self, seed: int | None = None) -> list:
            self._next_seed = seed
            return [seed] * self.num_envs

        def get_attr(self, attr_name: str, indices: Any = None) -> list:
            if attr_name == "render_mode":  # the network env does not render (SB3 asks every entry)
                return [None] * self.num_envs
            return super().get_attr(attr_name, indices)

        def reset(self) -> Any:
            seed, self._next_seed = self._next_seed, None
            observations, self.reset_infos = self.venv.reset(seed=seed)
            return observations

    return Seeded(venv)


def train_shared(cfg: PPOConfig, out: Path, tls_ids: Any = None, progress_bar: bool = True) -> dict[str, Any]:
    """Train the shared policy and save ``model.zip`` (and ``vecnormalize.pkl``); returns the run's summary.

    :param cfg: the configuration; ``timesteps`` counts signal decisions (every signal's step is one).
    :param out: the run folder.
    :param tls_ids: the signals (``None``: every one).
    :param progress_bar: show SB3's progress bar.
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from train.options import set_single_thread

    set_single_thread()
    out = Path(out)
    venv = network_vec_env(cfg, tls_ids)
    if cfg.normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=cfg.gamma)
    model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
                learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
                ent_coef=cfg.ent_coef, seed=cfg.seed, device="cpu", policy_kwargs={"net_arch": list(cfg.net_arch)},
                tensorboard_log=str(out / "tb"), verbose=0)
    first = training_seed(cfg.seed, 0)  # training reset seeds are never held-out ones
    venv.seed(first)
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=cfg.timesteps, tb_log_name="PPO", progress_bar=progress_bar)
    finally:
        train_s = time.perf_counter() - t0
    with atomic_path(out / "model.zip") as tmp:
        model.save(str(tmp))
    if isinstance(venv, VecNormalize):
        with atomic_path(out / "vecnormalize.pkl") as tmp:
            venv.save(str(tmp))
    venv.close()
    steps = int(model.num_timesteps)
    summary = {"timesteps": steps, "train_wall_s": train_s, "steps_per_s": steps / train_s if train_s > 0 else math.nan,
               "reset_seed": first, "network": True}
    write_json(out / "summary.json", summary)
    return summary


def evaluate_shared(out: Path, cfg: PPOConfig, tls_ids: Any = None, log: Any = print) -> dict[str, Any]:
    """The shared policy and max pressure network-wide on the held-out seeds; writes ``eval.json``.

    :param out: the run folder.
    :param cfg: its configuration.
    :param tls_ids: the signals.
    :param log: where the result line goes.
    """
    from train.rollouts import evaluate

    ppo = evaluate(f"ppo:{Path(out) / 'model.zip'}", cfg.env, cfg.eval_episodes, cfg.eval_seed, True, tls_ids)
    mp = evaluate("max-pressure", cfg.env, cfg.eval_episodes, cfg.eval_seed, True, tls_ids)
    result = {"ppo": ppo, "max_pressure": mp, "seeds": list(range(cfg.eval_seed, cfg.eval_seed + cfg.eval_episodes))}
    write_json(Path(out) / "eval.json", result)
    log(f"held-out seeds {cfg.eval_seed}..{cfg.eval_seed + cfg.eval_episodes - 1}: shared PPO network delay "
        f"{ppo['mean_delay_s']:.1f} s [{ppo['mean_delay_s_ci_low']:.1f}, {ppo['mean_delay_s_ci_high']:.1f}], "
        f"max pressure {mp['mean_delay_s']:.1f} s [{mp['mean_delay_s_ci_low']:.1f}, {mp['mean_delay_s_ci_high']:.1f}]")
    return result
