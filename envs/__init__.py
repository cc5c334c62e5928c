"""Gymnasium environments of this project. Importing registers them and starts nothing.

``ProbeCountIntersection-v0``: a SUMO signalized intersection whose observation is the
Kalman-filter estimate of the vehicles on each approach from probe vehicles only. Gymnasium
1.x does not load plugin entry points, hence the registration here; ``gym.make(
"envs:ProbeCountIntersection-v0")`` imports this package by name.

``envs.parallel_env(**kwargs)``: every signal of a network as a PettingZoo ``ParallelEnv``
(:mod:`envs.network`); ``envs.env(**kwargs)``: its AEC form. PettingZoo is imported when they are called.
"""

import gymnasium as gym

from envs.sumo import SumoError  # stdlib-only module: importing it starts nothing

ENV_ID = "ProbeCountIntersection-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="envs.intersection:ProbeCountIntersectionEnv",
        disable_env_checker=False,
    )



def parallel_env(**kwargs):
    """Every signal of a network as a PettingZoo ``ParallelEnv`` (:class:`envs.network.ProbeCountNetworkEnv`).

    :param kwargs: the single env's arguments (:class:`envs.config.EnvConfig` fields), ``tls_ids`` and ``arterial``.
    """
    from envs.network import parallel_env as make

    return make(**kwargs)


def env(**kwargs):
    """:func:`parallel_env` in PettingZoo's AEC form (``pettingzoo.utils.parallel_to_aec``).

    :param kwargs: as :func:`parallel_env`.
    """
    from envs.network import env as make

    return make(**kwargs)


__all__ = ["ENV_ID", "SumoError", "env", "parallel_env"]
