"""Filter configuration: a frozen dataclass of every model's parameters (the paper's numbers are its defaults).

It checks on construction what every model shares (the paper's filter and the runners' fields); the parameters of
one model are checked by that model (``Model.check``), where the configuration meets it:
:func:`estimation.models.check_config`, which ``make_estimator`` and ``run_batch`` call. This module imports no
model, so that the models can import it.
"""

from __future__ import annotations

from dataclasses import dataclass

from estimation.checks import InputError, choice, number

RHO_SOURCES = ("fixed", "entrance", "middle", "exit")
# the parts of the improved model on by default: those that help on the simulated study (docs/reproduction.md has
# the ablation); the model checks the names (estimation.improved.FEATURES)
DEFAULT_FEATURES = ("binomial_q", "fifo", "dispersion", "queue", "learn_headway", "clip", "follow_signal")


@dataclass(frozen=True)
class FilterConfig:
    """Parameters of the scalar Kalman filter (defaults: the paper's).

    Construction checks the fields every model reads (``rho`` to ``rho_source``); the model named by ``model``
    checks the name itself and the rest (:func:`estimation.models.check_config`).

    :param rho: the historic market penetration rate (LMP) the filter assumes, in (0, 1].
    :param model: a model of :data:`estimation.models.MODELS`: ``"paper"`` (Aljamal et al. 2020 exactly),
        ``"improved"``, ``"trajectory"`` or ``"platoon"`` (the trajectory model with the arrivals' shape over the
        cycle learned, for platoons from an upstream signal).
    :param sample_size: n, probes crossing the stop bar per variable interval.
    :param interval: ``"variable"`` (the paper's) or a fixed interval length in seconds.
    :param n0: initial posterior count N+(0) (veh).
    :param p0: initial posterior variance P+(0) (veh^2).
    :param r: measurement noise variance R.
    :param q: process noise added to P at each prior (the paper: 0).
    :param rho_min: lower bound on rho in the state equation (Eq. 15).
    :param rho_source: ``"fixed"`` or the loop detector location of Eq. 16 fusion.
    :param cycle_s: signal cycle length (s), known to a controller; used by ``improved``.
    :param features: the parts of the ``improved`` model that are on (see :mod:`estimation.improved`).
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
        """Check the fields every model reads; keep ``interval`` as a float and ``features`` as a tuple (a JSON
        list reads back as the tuple it was)."""
        number("rho", self.rho, 0.0, 1.0, low_open=True)
        number("sample_size", self.sample_size, 1, integer=True)
        if self.interval != "variable":
            if isinstance(self.interval, str):
                raise InputError(f"interval must be 'variable' or a number of seconds, got {self.interval!r}")
            object.__setattr__(self, "interval", number("interval", self.interval, 0.0, low_open=True))
        number("n0", self.n0)
        number("p0", self.p0, 0.0)
        number("q", self.q, 0.0)
        number("r", self.r, 0.0, low_open=True)
        number("rho_min", self.rho_min, 0.0, 1.0)
        choice("rho_source", self.rho_source, RHO_SOURCES)
        if not isinstance(self.features, str):  # a string is no tuple of names: the improved model refuses it
            object.__setattr__(self, "features", tuple(self.features))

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


@dataclass(frozen=True)
class Stretch:
    """The road one estimator covers (an approach, or one lane group of it): what a controller knows of its
    own intersection. Models that use probe positions need it; the paper's does not.

    :param length_m: from the upstream observer to the stop bar (m).
    :param lanes: lanes side by side at the stop bar.
    :param jam_spacing_m: space per vehicle in a standing queue (m), vehicle length plus gap.
    :param speed_limit_mps: the speed limit (m/s).
    :param storage_veh: the vehicles the stretch holds at jam density, where it is more than its stop-bar lanes
        over its length hold (an approach that widens upstream); ``None``: ``lanes * length_m / jam_spacing_m``.
    """

    length_m: float
    lanes: int = 1
    jam_spacing_m: float = 7.5
    speed_limit_mps: float = 13.89
    storage_veh: float | None = None

    def __post_init__(self) -> None:
        number("length_m", self.length_m, 0.0, low_open=True)
        number("lanes", self.lanes, 1, integer=True)
        number("jam_spacing_m", self.jam_spacing_m, 0.0, low_open=True)
        number("speed_limit_mps", self.speed_limit_mps, 0.0, low_open=True)
        if self.storage_veh is not None:
            number("storage_veh", self.storage_veh, 0.0, low_open=True)

    @property
    def jam_capacity(self) -> float:
        """Vehicles the stretch holds at jam density (``storage_veh`` if given)."""
        if self.storage_veh is not None:
            return float(self.storage_veh)
        return self.lanes * self.length_m / self.jam_spacing_m

