"""The training environments: one SUMO per worker process (libsumo runs one simulation per process)."""

from __future__ import annotations

import signal
from typing import Any

from envs.config import EnvConfig


def env_factory(config: EnvConfig, features: str, actions: str, in_worker: bool):
    """A function that builds one training environment, wrapped as the policy sees it.

    :param config: the environment's configuration.
    :param features: the policy's extra observation features (:mod:`agents.features`).
    :param actions: the policy's actions (:mod:`agents.features`).
    :param in_worker: the function runs in a worker process (Ctrl-C is left to the main process).
    """

    def make():
        if in_worker:
            # Ctrl-C is the main process's to handle (see train.checkpoints.StopRequest)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            from train.options import set_single_thread

            set_single_thread()
        import gymnasium as gym

        import envs
        from agents.features import wrap

        return wrap(gym.make(envs.ENV_ID, config=config), features, actions)

    return make


def make_vec_env(config: EnvConfig, n_envs: int, features: str, actions: str) -> Any:
    """``n_envs`` monitored training environments: a SubprocVecEnv of worker processes (DummyVecEnv for one).

    Seed them (``venv.seed``) after the model is built: SB3 reseeds its environments with the model's seed.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if n_envs == 1:
        venv = DummyVecEnv([env_factory(config, features, actions, in_worker=False)])
    else:
        # A worker ignores Ctrl-C only once its factory runs; one that arrives while its interpreter starts kills
        # it with a traceback. Blocked here, SIGINT stays blocked in the processes started meanwhile (the
        # forkserver and, forked from it, the workers); the main process receives it when the block ends. The
        # resource tracker is started first: starting it unblocks SIGINT in the calling thread.
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            venv = SubprocVecEnv([env_factory(config, features, actions, in_worker=True) for _ in range(n_envs)],
                                 start_method="forkserver")
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    return VecMonitor(venv)
