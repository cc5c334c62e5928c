"""SUMO's gap-based actuated control: the practitioner's baseline.

The environment runs the network's own program with ``signal_control="sumo"`` (actions are
ignored). The default scenario's program already is SUMO's actuated controller (``type=
"actuated"``, gap-based extension between each green's ``minDur`` and ``maxDur``). A
user's network usually ships a static program; at every reset this controller then
installs an actuated copy of it through TraCI (same phases, greens between the
environment's ``min_green`` and ``max_green``), for which SUMO places its own detectors.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.fixed import ACTUATED, _install_program


class ActuatedController:
    """SUMO's actuated program (the network's, or an actuated copy of its static one)."""

    name = "actuated"

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """SUMO runs the signal.

        :param config: the :class:`envs.config.EnvConfig` the environment would get.
        """
        return {"signal_control": "sumo"}

    def reset(self, env: Any) -> None:
        """Make sure the running program is an actuated one.

        :param env: the environment, right after ``reset()``.
        """
        u = env.unwrapped
        if u.config.signal_control != "sumo":
            raise ValueError("the actuated controller needs an environment with signal_control='sumo'")
        timing = u.timing
        _install_program(u, ACTUATED, timing["min_green"], timing["max_green"])

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """Ignored by the environment in ``sumo`` mode; returns the green shown.

        :param obs: the observation.
        :param info: the info.
        """
        return int(info["phase"])
