"""SUMO's gap-based actuated control: the practitioner's baseline.

The environment runs a SUMO program with ``signal_control="sumo"`` (actions are ignored):
the network's phases as SUMO's actuated controller (``sumo_program="actuated"``: gap-based
extension of each green between the environment's ``min_green`` and ``max_green``, with
detectors SUMO places itself). The default scenario's own program already is one, and is
left as it is.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from estimation.checks import InputError


class ActuatedController:
    """SUMO's actuated program (the network's, or an actuated copy of its static one)."""

    name = "actuated"

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """SUMO runs the signal, as an actuated program.

        :param config: the :class:`envs.config.EnvConfig` the environment would get.
        """
        return {"signal_control": "sumo", "sumo_program": "actuated"}

    def reset(self, env: Any) -> None:
        """Check that the environment runs an actuated SUMO program.

        :param env: the environment, right after ``reset()``.
        """
        config = env.unwrapped.config
        if config.signal_control != "sumo" or config.sumo_program != "actuated":
            raise InputError("the actuated controller needs an environment with signal_control='sumo' and "
                             "sumo_program='actuated' (its env_overrides)")

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """Ignored by the environment in ``sumo`` mode; returns the green shown.

        :param obs: the observation.
        :param info: the info.
        """
        return int(info["phase"])
