"""Traffic-signal controllers behind one interface (:class:`agents.base.Controller`).

``make_controller(spec)`` builds one from a command-line name: ``fixed-oracle`` (Webster from the
scenario's demand; ``fixed`` is the same class, also for given greens or a user's network's program),
``fixed-detector`` and ``fixed-probe`` (Webster re-timed from measured flows), ``max-pressure``,
``longest-queue``, ``actuated``, ``ppo:PATH`` or ``dqn:PATH``. Importing this package starts
nothing and does not import torch (the SB3 controller imports it when it loads a model).
"""

from __future__ import annotations

from typing import Any

from agents.actuated import ActuatedController
from agents.base import Controller, counts_from_obs, green_elapsed_s
from agents.fixed import (
    DetectorFixedTimeController,
    FixedTimeController,
    MeasuredFixedTimeController,
    ProbeFixedTimeController,
    critical_ratios,
    measured_ratios,
    practical_plan,
    webster_plan,
)
from agents.pressure import LongestQueueController, MaxPressureController, downstream_weights, phase_weights
from agents.sb3 import ALGORITHMS
from agents.stopbar import EfficientPressure, QueuePressure, StopBarActuated, StopBarGreedy
from estimation.checks import InputError

# the one registry of rule-based controllers: name -> class (learned ones are "ppo:PATH" and "dqn:PATH")
CONTROLLER_CLASSES: dict[str, type] = {"fixed": FixedTimeController, "fixed-oracle": FixedTimeController,
                                       "fixed-detector": DetectorFixedTimeController,
                                       "fixed-probe": ProbeFixedTimeController, "max-pressure": MaxPressureController,
                                       "longest-queue": LongestQueueController, "actuated": ActuatedController,
                                       "stop-bar-greedy": StopBarGreedy, "max-pressure-queue": QueuePressure,
                                       "efficient-pressure": EfficientPressure, "probe-actuated": StopBarActuated}
LEARNED = ALGORITHMS  # "ppo:PATH", "dqn:PATH": a saved stable-baselines3 policy
CONTROLLERS = (*CONTROLLER_CLASSES, "NAME:{JSON arguments}", *(f"{algo}:PATH" for algo in LEARNED))


def controller_arguments(cls: type) -> tuple[str, ...]:
    """The keyword arguments a rule-based controller class takes (what ``NAME:{JSON}`` may give), in order.

    :param cls: a class of :data:`CONTROLLER_CLASSES`.
    """
    import inspect

    if cls.__init__ is object.__init__:
        return ()
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]  # without self
    return tuple(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


def make_controller(spec: str, **kwargs: Any) -> Controller:
    """A controller from its command-line name.

    :param spec: a name of :data:`CONTROLLER_CLASSES`, ``ppo:PATH`` or ``dqn:PATH``.
    :param kwargs: the controller class's arguments.
    :raises ValueError: an unknown name, or a model that cannot be loaded.
    """
    if spec in CONTROLLER_CLASSES:
        return CONTROLLER_CLASSES[spec](**kwargs)
    algo, sep, path = spec.partition(":")
    if sep and algo in CONTROLLER_CLASSES:  # "NAME:{json}": a rule-based controller with its arguments
        import json

        try:
            given = json.loads(path)
        except json.JSONDecodeError as exc:
            raise InputError(f"controller {spec!r}: expected a JSON object of {algo}'s arguments after "
                             f"'{algo}:' ({exc})") from None
        if not isinstance(given, dict):
            raise InputError(f"controller {spec!r}: expected a JSON object of {algo}'s arguments after '{algo}:'")
        cls = CONTROLLER_CLASSES[algo]
        takes = controller_arguments(cls)
        unknown = [k for k in given if k not in takes and k not in kwargs]
        if unknown:
            raise InputError(f"controller {spec!r}: {algo} takes no argument {unknown[0]!r} (its arguments: "
                             f"{', '.join(takes) or 'none'})")
        try:
            return cls(**{**given, **kwargs})
        except TypeError as exc:
            raise InputError(f"controller {spec!r}: {algo}: {exc}") from None
    if sep and algo in LEARNED:
        if not path:
            raise InputError(f"controller {spec!r}: give the model's path after '{algo}:'")
        from agents.sb3 import SB3Controller

        return SB3Controller(path, algo=algo, **kwargs)
    raise InputError(f"controller must be one of {', '.join(CONTROLLERS)}; got {spec!r}")


__all__ = [
    "CONTROLLERS", "CONTROLLER_CLASSES", "ActuatedController", "Controller", "DetectorFixedTimeController",
    "FixedTimeController", "LongestQueueController", "MaxPressureController", "MeasuredFixedTimeController",
    "EfficientPressure", "ProbeFixedTimeController", "QueuePressure", "StopBarActuated", "StopBarGreedy",
    "controller_arguments", "counts_from_obs", "critical_ratios", "downstream_weights", "green_elapsed_s",
    "make_controller", "measured_ratios", "phase_weights", "practical_plan", "webster_plan",
]
