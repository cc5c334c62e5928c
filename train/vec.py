"""The training environments, one intersection or every signal of a network: one SUMO per worker process
(libsumo runs one simulation per process).

One intersection: ``n_envs`` ProbeCountIntersection-v0 environments with the policy's features and actions
(:func:`agents.features.wrap`; MaskablePPO's action mask; each episode's LMP drawn from ``lmp_range``,
:class:`RandomLMP`), an SB3 ``SubprocVecEnv`` (``DummyVecEnv`` for one). A network (independent
learners with parameter sharing): each signal's observation gets the policy's features and actions
(:class:`SharedPolicyEnv`), SuperSuit pads the observations to the longest (``pad_observations_v0``) and the
actions to the most (``pad_action_space_v0``; an action past a signal's own counts as its action 0), turns the
signals into the entries of a vector env (``pettingzoo_env_to_vec_env_v1``) and concatenates ``n_envs`` copies of
the network (one worker process each, for more than one). Either way one SB3 policy learns from every entry, and
Ctrl-C is the main process's to handle (:class:`train.checkpoints.StopRequest`).
"""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from envs.config import EnvConfig


def worker_setup() -> None:
    """In a worker process: Ctrl-C is the main process's to handle, one torch thread."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from train.options import set_single_thread

    set_single_thread()


LMP_STREAM = 0x4C4D50  # the random LMPs' stream of a reset seed ("LMP"), apart from the env's own draws


class RandomLMP(gym.Wrapper):
    """Each episode at an LMP drawn uniformly from ``[low, high]`` (``env.reset(options={"lmp": ...})``: the probe
    draws and the estimators' rho follow it). The draws come from a generator seeded with the reset seed (its own
    stream, :data:`LMP_STREAM`), so a run's seed fixes them, and continue over the resets without one.

    :param env: a ProbeCountIntersection-v0 environment (possibly wrapped).
    :param low: the lowest LMP.
    :param high: the highest LMP.
    """

    def __init__(self, env: gym.Env, low: float, high: float) -> None:
        super().__init__(env)
        self.low, self.high = float(low), float(high)
        self._rng = np.random.default_rng(np.random.SeedSequence([0, LMP_STREAM]))
        self.lmp: float | None = None  # the current episode's

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), LMP_STREAM]))
        self.lmp = float(self._rng.uniform(self.low, self.high))
        return self.env.reset(seed=seed, options={**(options or {}), "lmp": self.lmp})


def env_factory(config: EnvConfig, features: str, actions: str, in_worker: bool, mask: bool = False,
                lmp_range: tuple[float, float] | None = None):
    """A function that builds one training environment of one intersection, wrapped as the policy sees it.

    :param config: the environment's configuration.
    :param features: the policy's extra observation features (:mod:`agents.features`).
    :param actions: the policy's actions (:mod:`agents.features`).
    :param in_worker: the function runs in a worker process (Ctrl-C is left to the main process).
    :param mask: expose the action mask (``action_masks()``, :class:`agents.features.ActionMaskWrapper`).
    :param lmp_range: each episode's LMP drawn from it (:class:`RandomLMP`); ``None``: the configuration's.
    """

    def make():
        if in_worker:
            worker_setup()
        import envs
        from agents.features import wrap

        env = wrap(gym.make(envs.ENV_ID, config=config), features, actions, mask=mask)
        return RandomLMP(env, *lmp_range) if lmp_range is not None else env

    return make


class SharedPolicyEnv(ParallelEnv):
    """The network env as the shared policy sees it: per signal, the policy's observation features and actions
    (:class:`agents.features.PolicyFeatures`, :func:`agents.features.cycle_action`), as on one intersection.

    :param env: a :class:`envs.network.ProbeCountNetworkEnv`.
    :param features: one of :data:`agents.features.FEATURES`.
    :param actions: ``"phase"`` or ``"cycle"``.
    """

    def __init__(self, env: Any, features: str, actions: str) -> None:
        from agents.features import PolicyFeatures

        self.env = env
        self.features, self.actions = features, actions
        self.metadata = env.metadata
        self.render_mode = None
        self.possible_agents = list(env.possible_agents)
        self.agents: list[str] = []
        self._n = {a: int(env.action_space(a).n) for a in self.possible_agents}
        self._features = {a: PolicyFeatures(features, env.junction(a)) for a in self.possible_agents}
        self.observation_spaces, self.action_spaces = {}, {}
        for a in self.possible_agents:
            space, extra = env.observation_space(a), self._features[a]
            self.observation_spaces[a] = space if not extra.size else spaces.Box(
                low=np.concatenate([space.low, np.zeros(extra.size, dtype=np.float32)]),
                high=np.concatenate([space.high, extra.high.astype(np.float32)]), dtype=np.float32)
            self.action_spaces[a] = spaces.Discrete(2) if actions == "cycle" else env.action_space(a)
        self._infos: dict[str, dict] = {}

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def _obs(self, observations: dict, infos: dict, first: bool) -> dict:
        out = {}
        for a, obs in observations.items():
            extra = self._features[a]
            if not extra.size:
                out[a] = obs
                continue
            features = extra.reset(infos[a]) if first else extra.update(infos[a])
            out[a] = np.concatenate([obs, features]).astype(np.float32)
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


def network_factory(config: EnvConfig, tls_ids: Any, features: str, actions: str, parent: int):
    """A function that builds one network's vector env (an entry per signal, padded as SuperSuit pads).

    :param config: the environment's configuration.
    :param tls_ids: the signals (``None``: every one).
    :param features: the policy's extra observation features.
    :param actions: the policy's actions.
    :param parent: the main process's id: built in another process (a worker), Ctrl-C is left to the main one.
    """

    def make():
        if os.getpid() != parent:
            worker_setup()
        import supersuit as ss

        import envs

        env = SharedPolicyEnv(envs.parallel_env(config=config, tls_ids=tls_ids), features, actions)
        return ss.pettingzoo_env_to_vec_env_v1(ss.pad_action_space_v0(ss.pad_observations_v0(env)))

    return make


def seeded_sb3_vec_env(venv: Any) -> Any:
    """SuperSuit's stable-baselines3 wrapper of ``venv``, with SB3's ``seed``: the seed goes to the next reset
    (SuperSuit's concatenated envs take it there, copy ``i`` with seed + ``i``; their SB3 wrapper passes ``seed`` on
    to them, which have none).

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


def make_vec_env(cfg: Any) -> Any:
    """The training environments of ``cfg`` (a :class:`train.config.PPOConfig`), monitored: ``n_envs``
    intersections, or ``n_envs`` copies of the network (``cfg.network``) with an entry per signal each.

    Seed them (``venv.seed``) after the model is built: SB3 reseeds its environments with the model's seed.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    with workers_starting(cfg.n_envs > 1):
        if cfg.network:
            from supersuit.vector import MakeCPUAsyncConstructor

            make = network_factory(cfg.train_env, cfg.tls_ids, cfg.features, cfg.actions, os.getpid())
            first = make()  # in this process: the spaces, and the one network's entries when n_envs is 1
            if cfg.n_envs == 1:
                fns = [lambda: first]
            else:
                first.close()
                fns = [make] * cfg.n_envs
            venv = MakeCPUAsyncConstructor(cfg.n_envs if cfg.n_envs > 1 else 0)(
                fns, first.observation_space, first.action_space)
            return VecMonitor(seeded_sb3_vec_env(venv))
        interface = {"mask": cfg.algorithm == "maskable-ppo", "lmp_range": cfg.lmp_range}
        if cfg.n_envs == 1:
            return VecMonitor(DummyVecEnv([env_factory(cfg.train_env, cfg.features, cfg.actions, in_worker=False,
                                                       **interface)]))
        venv = SubprocVecEnv([env_factory(cfg.train_env, cfg.features, cfg.actions, in_worker=True, **interface)
                              for _ in range(cfg.n_envs)], start_method="forkserver")
        return VecMonitor(venv)


@contextmanager
def workers_starting(workers: bool) -> Iterator[None]:
    """While worker processes start (``workers``: there are some to start), SIGINT is blocked.

    A worker ignores Ctrl-C only once its factory runs; one that arrives while its interpreter starts kills it with
    a traceback. Blocked here, SIGINT stays blocked in the processes started meanwhile (the forkserver and, forked
    from it, the workers); the main process receives it when the block ends. The resource tracker is started
    first: starting it unblocks SIGINT in the calling thread.
    """
    if not workers:
        yield
        return
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
