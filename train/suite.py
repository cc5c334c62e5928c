"""The estimation suite's scenarios: which traffic, which controller, tuning or report (docs/estimation-in-env.md).

Each :class:`SuiteScenario` is an environment configuration the estimators are scored on: the default
intersection (its demand scaled), an intersection built from code (:class:`envs.testbed.Testbed`: lanes, turn
lanes, an upstream signal's platoons at an offset, v/c, an observed stretch shorter than the approach) or one of
RESCO's single-signal maps. A scenario's ``role`` says what it is for: ``"tune"`` scenarios, on the tuning seeds
(:data:`TUNE_SEED`, below 10000), are what the models were designed and tuned on; ``"report"`` scenarios, on the
held-out seeds (:data:`REPORT_SEED`, 10000 to 19999), are what the goals are measured on, and were never run
while the models were built. The default intersection is both: tuned on seeds 500 to 504, reported on 10000 to
10004.

Nothing here starts SUMO at import time; :meth:`SuiteScenario.env_config` builds a testbed's files when asked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from envs.testbed import Testbed
from estimation.checks import InputError, choice, number

ROLES = ("tune", "report")
CONTROLLERS = ("actuated", "fixed")
TUNE_SEED = 500  # the tuning scenarios' first reset seed (tuning seeds: below 10000 or from 20000)
REPORT_SEED = 10_000  # the report scenarios' first reset seed (held out: 10000 to 19999)


@dataclass(frozen=True)
class SuiteScenario:
    """One scenario of the suite.

    :param name: its name in the tables.
    :param role: ``"tune"`` or ``"report"``.
    :param what: one line saying what it is.
    :param testbed: an intersection built from code, or ``None``.
    :param resco: the name of a RESCO single-signal map (``"cologne1"``), or ``None``.
    :param demand_scale: the default intersection's demand factor (when neither of the two above is given).
    :param controller: ``"actuated"`` (SUMO's gap-based program on the plan's phases) or ``"fixed"`` (the
        network's own fixed-time program: the testbed's, coordinated with its upstream signals).
    :param observed_m: the stretch observed upstream of each stop bar (``EnvConfig.approach_length_m``); shorter
        than the approach, the queues spill past it (``None``: the whole approach).
    """

    name: str
    role: str
    what: str
    testbed: Testbed | None = None
    resco: str | None = None
    demand_scale: float = 1.0
    controller: str = "actuated"
    observed_m: float | None = None
    env: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        choice("role", self.role, ROLES)
        choice("controller", self.controller, CONTROLLERS)
        number("demand_scale", self.demand_scale, 0.0, 5.0, low_open=True)
        if self.testbed is not None and self.resco is not None:
            raise InputError(f"scenario {self.name!r}: a testbed or a RESCO map, not both")
        if self.observed_m is not None:
            number("observed_m", self.observed_m, 20.0, 5000.0)

    def make_controller(self) -> Any:
        """The controller the traffic runs under: SUMO's actuated program, or the network's own fixed-time one
        (:class:`NetworkProgram`). Neither reads the estimates, so every model and LMP meets the same traffic."""
        if self.controller == "fixed":
            return NetworkProgram()
        from agents import make_controller

        return make_controller(self.controller)

    @property
    def seed(self) -> int:
        """Its first reset seed: tuning seeds for a tuning scenario, held-out ones for a report scenario."""
        return TUNE_SEED if self.role == "tune" else REPORT_SEED

    def env_config(self, cache_dir: str | None = None, **overrides: Any) -> Any:
        """The :class:`envs.config.EnvConfig` of the scenario (a testbed's files built on first use).

        :param cache_dir: the cache of generated files.
        :param overrides: further ``EnvConfig`` fields (``lmp``, ``granularity``, ``estimator`` ...).
        """
        from envs.config import EnvConfig

        kwargs: dict[str, Any] = {"cache_dir": cache_dir, **self.env}
        if self.testbed is not None:
            from envs.testbed import build_testbed

            files = build_testbed(self.testbed, cache_dir)
            kwargs.update(net_file=str(files.net_file), route_file=str(files.route_file), tls_id="C",
                          approach_length_m=self.testbed.approach_m)
        elif self.resco is not None:
            kwargs["scenario"] = f"resco:{self.resco}"
        else:
            kwargs["demand_scale"] = self.demand_scale
        if self.observed_m is not None:
            kwargs["approach_length_m"] = self.observed_m
        return EnvConfig(**{**kwargs, **overrides})


class NetworkProgram:
    """The network's own signal program run by SUMO as it is (a testbed's fixed-time plan, coordinated with its
    upstream signals): the environment's actions are ignored."""

    name = "fixed"

    def env_overrides(self, config: Any) -> dict[str, Any]:
        """SUMO runs the network's program."""
        return {"signal_control": "sumo", "sumo_program": "network"}

    def reset(self, env: Any) -> None:
        """Nothing to reset."""

    def act(self, obs: Any, info: Any) -> int:
        """Ignored in ``sumo`` mode."""
        return 0


def _tb(**kw: Any) -> Testbed:
    return Testbed(**kw)


SUITE: tuple[SuiteScenario, ...] = (
    # -- tuning: what the models were built on (seeds 500 to 504) -----------------------------------------
    SuiteScenario("default", "tune", "the default intersection (2 lanes: through + right, left), actuated"),
    SuiteScenario("platoon-1-0", "tune", "1 lane, platoons released at the start of the green (offset 0), v/c 0.8",
                  _tb(lanes=1, left_lane=False, vc=0.8, cycle_s=120.0, upstream_signal=True, offset_s=0.0,
                      turns=(0.15, 0.85, 0.0)), controller="fixed"),
    SuiteScenario("platoon-2L-60", "tune", "2 lanes + left lane, platoons at offset 60 s of 90, v/c 0.9",
                  _tb(lanes=2, left_lane=True, vc=0.9, cycle_s=90.0, upstream_signal=True, offset_s=60.0),
                  controller="fixed"),
    SuiteScenario("shared-3-0.7", "tune", "3 shared lanes (split phasing), random arrivals, v/c 0.7, actuated",
                  _tb(lanes=3, left_lane=False, vc=0.7, cycle_s=90.0, turns=(0.15, 0.75, 0.1))),
    SuiteScenario("shared-2-1.0", "tune", "2 shared lanes, random arrivals, v/c 1.0, fixed-time",
                  _tb(lanes=2, left_lane=False, vc=1.0, cycle_s=90.0, turns=(0.15, 0.75, 0.1)), controller="fixed"),
    SuiteScenario("spill-2L-80m", "tune", "2 lanes + left lane, v/c 0.85, 80 m observed of 400 m: queues spill past it",
                  _tb(lanes=2, left_lane=True, vc=0.85, cycle_s=100.0), controller="fixed", observed_m=80.0),
    SuiteScenario("random-1L-0.5", "tune", "1 lane + left lane, random arrivals, v/c 0.5, fixed-time 90 s",
                  _tb(lanes=1, left_lane=True, vc=0.5, cycle_s=90.0, turns=(0.2, 0.6, 0.2)), controller="fixed"),
    # -- report: what the goals are measured on (held-out seeds 10000 to 10004) -----------------------------
    SuiteScenario("default", "report", "the default intersection (held-out seeds)"),
    SuiteScenario("default-x1.25", "report", "the default intersection with 25 % more demand", demand_scale=1.25),
    SuiteScenario("platoon-1-30", "report", "1 lane 400 m between two signals on one 120 s plan, offset 30 s, v/c 0.9",
                  _tb(lanes=1, left_lane=False, vc=0.9, cycle_s=120.0, upstream_signal=True, offset_s=30.0,
                      upstream_green=0.5, turns=(0.1, 0.9, 0.0)), controller="fixed"),
    SuiteScenario("platoon-1-90", "report", "the same with the platoons reaching the red (offset 90 s)",
                  _tb(lanes=1, left_lane=False, vc=0.9, cycle_s=120.0, upstream_signal=True, offset_s=90.0,
                      upstream_green=0.5, turns=(0.1, 0.9, 0.0)), controller="fixed"),
    SuiteScenario("platoon-shared-2-45", "report", "2 shared lanes, platoons at offset 45 s of 100, v/c 0.7",
                  _tb(lanes=2, left_lane=False, vc=0.7, cycle_s=100.0, upstream_signal=True, offset_s=45.0,
                      turns=(0.15, 0.75, 0.1)), controller="fixed"),
    SuiteScenario("random-3L-1.1", "report", "3 lanes + left lane, random arrivals, v/c 1.1, fixed-time 120 s",
                  _tb(lanes=3, left_lane=True, vc=1.1, cycle_s=120.0), controller="fixed"),
    SuiteScenario("random-2L-0.5", "report", "2 lanes + left lane, random arrivals, v/c 0.5, actuated",
                  _tb(lanes=2, left_lane=True, vc=0.5, cycle_s=80.0)),
    SuiteScenario("spill-1L-60m", "report", "1 lane + left lane, v/c 0.95, 60 m observed of 400 m",
                  _tb(lanes=1, left_lane=True, vc=0.95, cycle_s=100.0, turns=(0.2, 0.6, 0.2)), controller="fixed",
                  observed_m=60.0),
    SuiteScenario("cologne1", "report", "RESCO's cologne1, its one-hour window, actuated", resco="cologne1"),
    SuiteScenario("ingolstadt1", "report", "RESCO's ingolstadt1, its one-hour window, actuated", resco="ingolstadt1"),
)


def scenarios(role: str | None = None) -> list[SuiteScenario]:
    """The suite's scenarios of ``role`` (all of them with ``None``), in order.

    :param role: ``"tune"``, ``"report"`` or ``None``.
    """
    if role is not None:
        choice("role", role, ROLES)
    return [s for s in SUITE if role is None or s.role == role]
