"""Traffic-signal controllers behind one interface (:class:`agents.base.Controller`).

``make_controller(spec)`` builds one from a command-line name: ``fixed-oracle`` (Webster from the
scenario's demand; ``fixed`` is the same class, also for given greens or a user's network's program),
``fixed-detector`` and ``fixed-probe`` (Webster re-timed from measured flows), ``max-pressure``,
``longest-queue``, ``actuated``, ``ppo:PATH`` or ``dqn:PATH``. Importing this package starts
nothing and does not import torch (the SB3 controller imports it when it loads a model).

``make_controller(spec, scenario=...)`` takes the scenario's defaults first (:func:`scenario_defaults`, the one
registry of them): on RESCO's maps (``"resco:NAME"``) the rule-based controllers run in RESCO's guard-free form
(but stop-bar-greedy, in its own, and probe-actuated, with actuated's minimum and maximum green), the arguments
given (``NAME:{json}``, keyword arguments) over them; the default intersection keeps the classes' own defaults.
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
# RESCO's rule-based controllers (Ault and Sharon 2021) have no guard: the best green at every decision, a decision
# every step_length seconds (the env's delta_time, which the resco scenario sets), no minimum green beyond the env's
# (0 there). On those maps the count controllers' guards are off and the pressure controllers decide at the env's
# tempo (10 s, their own slot). Measured on cologne1, max pressure: 41.9 s with the default intersection's guards,
# 19.05 s guard-free (docs/resco.md, docs/comparison.md).
# Two stop-bar controllers keep a form of their own there, measured on RESCO's cologne1 and ingolstadt1 on seeds
# 20000-20002 (true state, one episode per process: `python -m train.evaluate --scenario resco:MAP --controller
# NAME --observation true --episodes 1 --seed S`; docs/comparison.md): stop-bar-greedy its own (a decision every
# second, ratio 2, margin 4; with the stall rule, agents/stopbar.py): 14.1 / 13.3 s against 17.2 / 13.9 s at the
# env's tempo without hysteresis; probe-actuated, actuated control, gets actuated's minimum and maximum green (the
# default intersection's 10 and 60 s), which RESCO's env has not (0 s and the window): 18.5 / 17.8 s, against
# 31.1 / 27.5 s at the env's tempo and 85.9 / 22.9 s every second with the env's 0 s and 3600 s.
_GUARD_FREE_COUNTS = {"switch_threshold": 0.0, "max_red_s": None, "hold_departures": None}
_AT_ENV_TEMPO = {"decision_s": None}  # the env's delta_time: the map's step_length, as the resco scenario sets it
RESCO_PREFIX = "resco:"  # envs.resco.PREFIX (a controller imports nothing of envs)
RESCO_DEFAULTS: dict[str, dict[str, Any]] = {
    "max-pressure": _GUARD_FREE_COUNTS, "longest-queue": _GUARD_FREE_COUNTS,
    "max-pressure-queue": _AT_ENV_TEMPO, "efficient-pressure": _AT_ENV_TEMPO,
    "probe-actuated": {"min_green_s": 10.0, "max_green_s": 60.0},
}


def scenario_defaults(name: str, scenario: str | None) -> dict[str, Any]:
    """The arguments controller ``name`` takes by default on ``scenario`` (over its class's own defaults).

    :param name: a name of :data:`CONTROLLER_CLASSES` (a ``NAME:{json}`` spec's name part is read).
    :param scenario: ``EnvConfig.scenario``: ``"resco:NAME"`` gives RESCO's guard-free form
        (:data:`RESCO_DEFAULTS`: the guards off, the pressure controllers' decision at the env's ``delta_time``,
        which the scenario sets to the map's ``step_length``, probe-actuated's own minimum and maximum green;
        stop-bar-greedy keeps its own); ``None`` (the default intersection, a user's network) gives none.
    """
    name = name.partition(":")[0]
    if not scenario or not scenario.startswith(RESCO_PREFIX) or name not in RESCO_DEFAULTS:
        return {}
    return dict(RESCO_DEFAULTS[name])


def controller_config(spec: str, scenario: str | None = None, **kwargs: Any) -> dict[str, Any]:
    """The arguments a rule-based controller of ``spec`` is built with: its class's defaults, the scenario's over
    them, then the given ones (``NAME:{json}``, ``kwargs``); empty for a learned one.

    :param spec: as :func:`make_controller` takes it.
    :param scenario: ``EnvConfig.scenario``.
    :param kwargs: the controller class's arguments.
    """
    import inspect
    import json

    name, _sep, given = spec.partition(":")
    cls = CONTROLLER_CLASSES.get(name)
    if cls is None:
        return {}
    out = {p.name: p.default for p in list(inspect.signature(cls.__init__).parameters.values())[1:]
           if p.default is not inspect.Parameter.empty} if cls.__init__ is not object.__init__ else {}
    out.update(scenario_defaults(name, scenario))
    if given:
        out.update(json.loads(given))
    out.update(kwargs)
    return out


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


def make_controller(spec: str, scenario: str | None = None, **kwargs: Any) -> Controller:
    """A controller from its command-line name.

    :param spec: a name of :data:`CONTROLLER_CLASSES` (``NAME:{json}`` with arguments), ``ppo:PATH`` or
        ``dqn:PATH``.
    :param scenario: ``EnvConfig.scenario`` of the run: its defaults (:func:`scenario_defaults`) come first, the
        given arguments over them.
    :param kwargs: the controller class's arguments.
    :raises ValueError: an unknown name, or a model that cannot be loaded.
    """
    if spec in CONTROLLER_CLASSES:
        return CONTROLLER_CLASSES[spec](**{**scenario_defaults(spec, scenario), **kwargs})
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
            return cls(**{**scenario_defaults(algo, scenario), **given, **kwargs})
        except TypeError as exc:
            raise InputError(f"controller {spec!r}: {algo}: {exc}") from None
    if sep and algo in LEARNED:
        if not path:
            raise InputError(f"controller {spec!r}: give the model's path after '{algo}:'")
        from agents.sb3 import SB3Controller

        return SB3Controller(path, algo=algo, **kwargs)
    raise InputError(f"controller must be one of {', '.join(CONTROLLERS)}; got {spec!r}")


__all__ = [
    "CONTROLLERS", "CONTROLLER_CLASSES", "RESCO_DEFAULTS", "RESCO_PREFIX", "ActuatedController", "Controller", "DetectorFixedTimeController",
    "FixedTimeController", "LongestQueueController", "MaxPressureController", "MeasuredFixedTimeController",
    "EfficientPressure", "ProbeFixedTimeController", "QueuePressure", "StopBarActuated", "StopBarGreedy",
    "controller_arguments", "controller_config", "counts_from_obs", "critical_ratios", "downstream_weights", "green_elapsed_s",
    "make_controller", "measured_ratios", "phase_weights", "practical_plan", "scenario_defaults", "webster_plan",
]
