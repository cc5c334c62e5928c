"""The estimator models by name: the one registry the streaming and batch runners share.

A model is three things (:class:`Model`): its :meth:`~Model.plan` of an interval (the
prediction's drift, Q and the measurements; the recursion is :func:`estimation.kalman.apply_plan`
for every model), the state a streaming estimator keeps for it (:meth:`~Model.stream`), and the
same interval fields computed for many probe samples at once (:meth:`~Model.batch_interval`).
Both runners compute the paper's :class:`~estimation.kalman.Interval`; a model that needs more
builds its own interval type from it. A model also checks its own parameters (:meth:`~Model.check`):
``FilterConfig`` checks only the fields every model reads, and :func:`check_config` the rest, where a
configuration meets its model (both runners call it; so can anything that takes a ``FilterConfig``
from a user, to refuse it before any work starts).

To add a model: write the methods of :class:`Model` (``estimation/improved/`` is the example), add it to
:data:`MODELS`, and the ``model=`` choice of ``FilterConfig``, the env and every command has it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from estimation.checks import choice
from estimation.improved import ImprovedModel
from estimation.kalman import Interval, Number, Plan, paper_plan, propagate
from estimation.trajectory import PlatoonModel, TrajectoryModel

if TYPE_CHECKING:
    from estimation.config import FilterConfig
    from estimation.counting import BatchData


class StreamState(Protocol):
    """What a model keeps of the probe events in a streaming estimator."""

    def entered(self, t: float) -> None:
        """A probe passed the upstream observer at ``t``."""

    def exited(self, t: float, entry: float, middle: float | None) -> None:
        """A probe that entered at ``entry`` crossed the stop bar at ``t`` (``middle``: its middle-observer time)."""

    def interval(self, base: Interval, t_k: float, last_boundary: float, on_approach: int) -> Interval:
        """The model's interval ending at ``t_k``, from the paper's aggregates ``base``."""


class Model(Protocol):
    """An estimator model (see the module docstring)."""

    name: str

    def check(self, config: FilterConfig) -> None:
        """Refuse a configuration this model cannot run: an :class:`~estimation.checks.InputError` naming the field,
        for the parameters the model reads beyond those ``FilterConfig`` checks itself."""

    def plan(self, config: FilterConfig, iv: Interval, rho: Number | None = None) -> Plan:
        """The state-independent part of one interval."""

    def predict(self, config: FilterConfig, n_post: Number, arrivals: Number, departures: Number,
                rho: Number | None = None, now: Number | None = None, since: Number | None = None,
                last: Interval | None = None) -> Number:
        """The estimate between instants (what a controller reads at a decision): the last posterior ``n_post``
        carried forward over the probe ``arrivals`` and ``departures`` since.

        :param now: the time of the read (s); arrays of the reads' shape in the batch grid.
        :param since: the time of the last instant t_k (t_0 before the first).
        :param last: the model's interval of that instant (:meth:`batch_interval`'s fields gathered per read in
            the batch grid, each 0 before the first instant; ``None`` in a streaming estimator before it).
        A model may ignore the three (``None``: the read's time is not known).
        """

    def reads_time(self, config: FilterConfig) -> bool:
        """Whether :meth:`predict` reads ``now``, ``since`` and ``last`` with this configuration (where they cost a
        runner work to gather, it passes ``None`` when the model does not read them)."""

    def stream(self, config: FilterConfig, start_time: float) -> StreamState:
        """A fresh streaming state."""

    def batch_interval(self, data: BatchData, base: Interval) -> Interval:
        """The model's interval fields for every sample and instant of a batch run."""


class PaperStream:
    """The paper's model keeps nothing beyond the runners' own counts."""

    def entered(self, t: float) -> None:
        """Nothing to keep."""

    def exited(self, t: float, entry: float, middle: float | None) -> None:
        """Nothing to keep."""

    def interval(self, base: Interval, t_k: float, last_boundary: float, on_approach: int) -> Interval:
        """The paper's aggregates as they are."""
        return base


class PaperModel:
    """Aljamal, Abdelghaffar and Rakha (2020) exactly (:mod:`estimation.kalman`)."""

    name = "paper"

    def check(self, config: FilterConfig) -> None:
        """Nothing beyond ``FilterConfig``'s own checks: the paper's filter reads only the fields every model reads."""

    def plan(self, config: FilterConfig, iv: Interval, rho: Number | None = None) -> Plan:
        """Eq. 15's drift and the travel-time measurement (:func:`estimation.kalman.paper_plan`)."""
        return paper_plan(config, iv, rho)

    def predict(self, config: FilterConfig, n_post: Number, arrivals: Number, departures: Number,
                rho: Number | None = None, now: Number | None = None, since: Number | None = None,
                last: Interval | None = None) -> Number:
        """Eq. 15 (:func:`estimation.kalman.propagate`); the read's time is not used."""
        return propagate(config, n_post, arrivals, departures, rho)

    def reads_time(self, config: FilterConfig) -> bool:
        """Never: Eq. 15 carries the posterior over the probe counts alone."""
        return False

    def stream(self, config: FilterConfig, start_time: float) -> PaperStream:
        """A state that keeps nothing."""
        return PaperStream()

    def batch_interval(self, data: BatchData, base: Interval) -> Interval:
        """The paper's aggregates as they are."""
        return base


MODELS: dict[str, Model] = {"paper": PaperModel(), "improved": ImprovedModel(), "trajectory": TrajectoryModel(),
                            "platoon": PlatoonModel()}


def get_model(name: str) -> Model:
    """The registered model called ``name``.

    :raises KeyError: no such model (:func:`check_config` checks the name first).
    """
    return MODELS[name]


def check_config(config: FilterConfig) -> Model:
    """Check ``config`` against its model, before any work starts: the name ``config.model``, then the model's own
    parameters (:meth:`Model.check`); the fields every model reads were checked when ``config`` was made.

    :param config: the filter configuration.
    :return: the model ``config.model`` names.
    :raises InputError: one line naming the field, e.g. ``"model must be one of 'paper', 'improved',
        'trajectory', 'platoon'; got 'kalman'"`` or ``"green_s must be a number in (0, 120], got 200.0"``.
    """
    model = MODELS[choice("model", config.model, tuple(MODELS))]
    model.check(config)
    return model
