"""The trajectory model: the count of a stretch from where its probes are, every second.

Built for connected vehicles that report their position and speed (``probe_position``) and for a
controller that knows its own signal (``signal_changed``); see docs/trajectory-model.md for the design
and its measured accuracy. Each lane is a pair of cumulative curves, arrivals ``a(t)`` and departures
``d(t)``, with ``N = a - d`` (:mod:`estimation.trajectory.lane`): the probes are vehicles of known place
in the lane's order, their standing positions count the queue ahead of them, their exits fix the
departure curve, and between reports a point queue moves the curves with the arrival rate learned from
the probes and the saturation headway learned from their discharge
(:class:`~estimation.trajectory.streaming.TrajectoryEstimator`).

It needs the probes' positions, which the trips CSV of the batch runner has not: the model runs
streaming only, through :func:`estimation.streaming.make_estimator`; its interval methods raise.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NoReturn

from estimation.checks import InputError
from estimation.trajectory.lane import LaneCurves, ProbeTrack
from estimation.trajectory.streaming import RateEstimate, TrajectoryEstimator, check_parameters

if TYPE_CHECKING:
    from estimation.config import FilterConfig, Stretch

STREAMING_ONLY = "model 'trajectory' needs probe trajectories: run it streaming (estimation.streaming.make_estimator)"


class TrajectoryModel:
    """The trajectory model as the registry holds it (see :class:`estimation.models.Model`)."""

    name = "trajectory"

    def check(self, config: FilterConfig) -> None:
        """The headway prior (:func:`~estimation.trajectory.streaming.check_parameters`)."""
        check_parameters(config)

    def streaming(self, config: FilterConfig, start_time: float, stretch: Stretch | None) -> TrajectoryEstimator:
        """The model's own streaming estimator, for :func:`estimation.streaming.make_estimator`.

        :param config: the filter configuration.
        :param start_time: t_0 (s).
        :param stretch: the road it covers.
        """
        return TrajectoryEstimator(config, start_time, stretch)

    def _refuse(self, *args: object, **kwargs: object) -> NoReturn:
        raise InputError(STREAMING_ONLY)

    plan = predict = reads_time = stream = batch_interval = _refuse


class PlatoonModel(TrajectoryModel):
    """The trajectory model with the arrivals' shape over the signal cycle learned from the probes' entries
    (:class:`~estimation.trajectory.profile.CycleProfile`): platoons from an upstream signal on the same cycle
    are expected when they come, not spread evenly. Without a known cycle (``cycle_s``) it is the trajectory
    model."""

    name = "platoon"

    def streaming(self, config: FilterConfig, start_time: float, stretch: Stretch | None) -> TrajectoryEstimator:
        """The trajectory model's streaming estimator with the cycle's profile on."""
        return TrajectoryEstimator(config, start_time, stretch, cycle_profile=True)


__all__ = ["STREAMING_ONLY", "LaneCurves", "PlatoonModel", "ProbeTrack", "RateEstimate", "TrajectoryEstimator",
           "TrajectoryModel"]
