"""Filter configuration: a frozen dataclass validated on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass

from estimation.trips import InputError

MODELS = ("paper", "improved")
RHO_SOURCES = ("fixed", "entrance", "middle", "exit")
FEATURES = ("unbounded_rho", "binomial_q", "travel_time", "cycle_flow", "tt_noise", "fifo", "dispersion", "clip", "queue", "learn_headway")
# the improved model's parts that help on the simulated study (docs/reproduction.md has the ablation)
DEFAULT_FEATURES = ("binomial_q", "fifo", "dispersion", "queue", "learn_headway", "clip")


@dataclass(frozen=True)
class FilterConfig:
    """Parameters of the scalar Kalman filter (defaults: the paper's).

    :param rho: the historic market penetration rate (LMP) the filter assumes, in (0, 1].
    :param model: ``"paper"`` (Aljamal et al. 2020 exactly) or ``"improved"``.
    :param sample_size: n, probes crossing the stop bar per variable interval.
    :param interval: ``"variable"`` (the paper's) or a fixed interval length in seconds.
    :param n0: initial posterior count N+(0) (veh).
    :param p0: initial posterior variance P+(0) (veh^2).
    :param r: measurement noise variance R.
    :param q: process noise added to P at each prior (the paper: 0).
    :param rho_min: lower bound on rho in the state equation (Eq. 15).
    :param rho_source: ``"fixed"`` or the loop detector location of Eq. 16 fusion.
    :param cycle_s: signal cycle length (s), known to a controller; used by ``improved``.
    :param features: the parts of the ``improved`` model that are on (see estimation/improved.py).
    :param profile_cycles: the improved model's arrival history, in signal cycles.
    :param green_s: the part of each cycle in which the stop bar discharges (green plus yellow, s), known to a
        controller; with ``green_start_s`` it enables the improved model's ``queue`` measurement.
    :param green_start_s: the time of one green onset in the trips' clock (s); onsets repeat every ``cycle_s``.
    :param sat_headway_s: the saturation headway of the stop bar (s): 2.0 s is the paper's 1800 veh/h/lane; with
        ``learn_headway`` only the prior the probes refine.
    """

    rho: float
    model: str = "paper"
    sample_size: int = 5
    interval: str | float = "variable"
    n0: float = 5.0
    p0: float = 5.0
    r: float = 5.0
    q: float = 0.0
    rho_min: float = 0.5
    rho_source: str = "fixed"
    cycle_s: float | None = None
    features: tuple[str, ...] = DEFAULT_FEATURES
    profile_cycles: int = 30
    green_s: float | None = None
    green_start_s: float = 0.0
    sat_headway_s: float = 2.0

    def __post_init__(self) -> None:
        if not isinstance(self.rho, (int, float)) or not 0.0 < float(self.rho) <= 1.0:
            raise InputError(f"rho must be in (0, 1], got {self.rho!r}")
        if self.model not in MODELS:
            raise InputError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if not isinstance(self.sample_size, int) or isinstance(self.sample_size, bool) or self.sample_size < 1:
            raise InputError(f"sample_size must be an integer >= 1, got {self.sample_size!r}")
        if self.interval != "variable":
            if isinstance(self.interval, bool) or not isinstance(self.interval, (int, float)):
                raise InputError(f"interval must be 'variable' or a number of seconds, got {self.interval!r}")
            if not math.isfinite(self.interval) or self.interval <= 0:
                raise InputError(f"interval must be a positive number of seconds, got {self.interval!r}")
            object.__setattr__(self, "interval", float(self.interval))
        for name in ("n0", "p0", "r", "q", "rho_min"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"{name} must be a finite number, got {value!r}")
        if self.p0 < 0 or self.q < 0:
            raise InputError("p0 and q must be >= 0")
        if self.r <= 0:
            raise InputError(f"r must be > 0, got {self.r!r}")
        if not 0.0 <= self.rho_min <= 1.0:
            raise InputError(f"rho_min must be in [0, 1], got {self.rho_min!r}")
        if self.rho_source not in RHO_SOURCES:
            raise InputError(f"rho_source must be one of {', '.join(RHO_SOURCES)}, got {self.rho_source!r}")
        if self.cycle_s is not None and (not math.isfinite(self.cycle_s) or self.cycle_s <= 0):
            raise InputError(f"cycle_s must be a positive number of seconds, got {self.cycle_s!r}")

        for name in ("green_start_s", "sat_headway_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"{name} must be a finite number, got {value!r}")
        if self.sat_headway_s <= 0:
            raise InputError(f"sat_headway_s must be > 0, got {self.sat_headway_s!r}")
        if self.green_s is not None:
            if isinstance(self.green_s, bool) or not isinstance(self.green_s, (int, float)) or not math.isfinite(self.green_s):
                raise InputError(f"green_s must be a number of seconds, got {self.green_s!r}")
            if not 0 < self.green_s <= self.period:
                raise InputError(f"green_s must be in (0, cycle], got {self.green_s!r}")

        unknown = [f for f in self.features if f not in FEATURES]
        if unknown or isinstance(self.features, str):
            raise InputError(f"features must be a tuple of {', '.join(FEATURES)}, got {self.features!r}")
        object.__setattr__(self, "features", tuple(self.features))
        if isinstance(self.profile_cycles, bool) or not isinstance(self.profile_cycles, int) or self.profile_cycles < 1:
            raise InputError(f"profile_cycles must be an integer >= 1, got {self.profile_cycles!r}")

    @property
    def period(self) -> float:
        """The period of the improved model's arrival profile: the cycle, or 120 s if unknown."""
        return float(self.cycle_s) if self.cycle_s is not None else 120.0

    @property
    def variable(self) -> bool:
        return self.interval == "variable"

    @property
    def state_rho(self) -> float:
        """The rho of the state equation: max(rho, rho_min) (Eq. 15)."""
        return max(float(self.rho), float(self.rho_min))
