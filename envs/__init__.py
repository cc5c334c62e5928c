"""Gymnasium environments of this project. Importing registers them and starts nothing.

``ProbeCountIntersection-v0``: a SUMO signalized intersection whose observation is the
Kalman-filter estimate of the vehicles on each approach from probe vehicles only. Gymnasium
1.x does not load plugin entry points, hence the registration here; ``gym.make(
"envs:ProbeCountIntersection-v0")`` imports this package by name.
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

__all__ = ["ENV_ID", "SumoError"]
