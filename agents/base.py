"""The one interface every controller follows, and what controllers read from the environment.

A controller is built once, told which environment arguments it needs
(:meth:`Controller.env_overrides`: for instance SUMO's own program for the actuated
baseline), reset at the start of every episode with the environment, then asked for an
action at every decision with that decision's observation and info. Evaluation
(:mod:`train.evaluate`) treats every controller alike through this interface.

What a controller may read: the observation (in estimated mode it carries the KF
estimates, in true mode the true counts), the fields of ``info`` that follow the observation
mode (``outgoing_counts``, ``departures``, ``arrivals``), the probe fields (``probe_departures``,
``probe_arrivals``), the signal fields of ``info`` (``phase``, ``in_transition``, ``sim_time``)
and the environment's static facts (``approach_ids``, ``jam_capacities``, ``unit_movements``,
``outgoing_lanes``, ``green_states``, ``timing`` ...). A controller that declares it reads loop
detectors may read ``detector_departures`` and ``detector_arrivals`` (every vehicle, as a loop
counts); only ``fixed-oracle`` reads the scenario's demand (``demand_veh_h``), and says so in
its name. Never ``info["true_counts"]`` or the other truth fields: a controller fed estimated
counts must see estimated counts only (docs/env.md lists what each controller reads).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Controller(Protocol):
    """A traffic-signal controller: observation and info in, green phase out."""

    name: str

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """Environment arguments this controller needs (merged over the user's).

        :param config: the :class:`envs.config.EnvConfig` the environment would get.
        """
        ...

    def reset(self, env: Any) -> None:
        """Start an episode; called right after ``env.reset()``.

        :param env: the environment (possibly wrapped; use ``env.unwrapped`` for its facts).
        """
        ...

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """The green phase to ask for.

        :param obs: the observation of this decision.
        :param info: the info of this decision (signal fields only are used).
        """
        ...


def counts_from_obs(obs: np.ndarray, jam_capacities: np.ndarray) -> np.ndarray:
    """The vehicle counts carried by the observation, per observed unit (lane group or approach; count / jam
    capacity, clipped to 3).

    :param obs: an observation of ProbeCountIntersection-v0.
    :param jam_capacities: the units' jam capacities (``env.unwrapped.jam_capacities``).
    """
    n = len(jam_capacities)
    return np.asarray(obs[:n], dtype=np.float64) * np.asarray(jam_capacities, dtype=np.float64)


def green_elapsed_s(obs: np.ndarray, max_green: float) -> float:
    """Seconds the current green has been shown, from the observation's last entry (0 in a transition).

    :param obs: an observation of ProbeCountIntersection-v0.
    :param max_green: the environment's ``max_green`` (the entry's normaliser).
    """
    return float(obs[-1]) * float(max_green)
