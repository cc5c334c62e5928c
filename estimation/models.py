"""The estimator models by name: the one registry the streaming and batch runners share.

A model is three things (:class:`Model`): its :meth:`~Model.plan` of an interval (the
prediction's drift, Q and the measurements; the recursion is :func:`estimation.kalman.apply_plan`
for every model), the state a streaming estimator keeps for it (:meth:`~Model.stream`), and the
same interval fields computed for many probe samples at once (:meth:`~Model.batch_interval`).
Both runners compute the paper's :class:`~estimation.kalman.Interval`; a model that needs more
builds its own interval type from it.

To add a model: write those three (``estimation/improved/`` is the example), add it to
:data:`MODELS`, and the ``model=`` choice of ``FilterConfig``, the env and every command has it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from estimation.improved import ImprovedModel
from estimation.kalman import Interval, Number, Plan, paper_plan, propagate
from estimation.trajectory import TrajectoryModel

if TYPE_CHECKING:
    from estimation.batch import BatchData
    from estimation.config import FilterConfig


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

    def plan(self, config: FilterConfig, iv: Interval, rho: Number | None = None) -> Plan:
        """Eq. 15's drift and the travel-time measurement (:func:`estimation.kalman.paper_plan`)."""
        return paper_plan(config, iv, rho)

    def predict(self, config: FilterConfig, n_post: Number, arrivals: Number, departures: Number,
                rho: Number | None = None, now: Number | None = None, since: Number | None = None,
                last: Interval | None = None) -> Number:
        """Eq. 15 (:func:`estimation.kalman.propagate`); the read's time is not used."""
        return propagate(config, n_post, arrivals, departures, rho)

    def stream(self, config: FilterConfig, start_time: float) -> PaperStream:
        """A state that keeps nothing."""
        return PaperStream()

    def batch_interval(self, data: BatchData, base: Interval) -> Interval:
        """The paper's aggregates as they are."""
        return base


MODELS: dict[str, Model] = {"paper": PaperModel(), "improved": ImprovedModel(), "trajectory": TrajectoryModel()}


def get_model(name: str) -> Model:
    """The registered model called ``name``.

    :raises KeyError: no such model (``FilterConfig`` checks the name first).
    """
    return MODELS[name]
