"""The improved model: the paper's filter with what the literature says it lacks.

It uses probe events only (entry and stop-bar times, and for ``queue`` the middle observer's),
the fixed historic rho and what a controller knows of its own signal (the cycle, and for
``queue`` the green times). Each part can be switched off through
``FilterConfig.features`` (the ablation in docs/reproduction.md):

- ``unbounded_rho``: the state equation scales probe counts by rho itself, not by
  max(rho, rho_min), which is unbiased; the binomial process noise below keeps it honest.
- ``binomial_q``: process noise from the binomial thinning of the counts,
  ``Q = (A + Dp) (1 - rho) / rho^2`` (the variance of (A - Dp) / rho when each vehicle is a
  probe with probability rho), instead of Q = 0, so the filter keeps listening.
- ``travel_time``: the paper's travel-time measurement (Eq. 7), modified by the next two.
- ``cycle_flow``: the flow in H averaged over the whole signal cycles that cover the
  interval, not over the interval alone, which inside a cycle sees only green or red.
- ``tt_noise``: the travel-time measurement's variance from the spread of the n probes'
  travel times (their sample variance over n), not the paper's constant R = 5 s^2.
- ``fifo``: a second measurement of the count from queue order. On a lane vehicles leave in
  the order they came, so the vehicles on the approach at t_k are those that entered after
  e*, the entry time of the last probe to leave: the m probes still on it plus the
  non-probes that entered since e*. Their expected number is (1 - rho) Lambda, where
  Lambda, the expected arrivals in (e*, t_k], is read off the same stretch of the K previous
  signal cycles (probe entries there, over rho K), which follows platoons from an upstream
  signal as well as a steady rate. Its variance is the Poisson variance of those non-probes
  plus that of the estimate of Lambda.
- ``dispersion``: the fifo measurement learns how regular the arrivals are (platoons from
  an upstream signal are far from Poisson) from the spread of those per-cycle counts, and
  weighs the m probes seen against the profile accordingly (see :func:`fifo_measurement`).
- ``queue``: a third measurement from the probes' places in the queue, for a controller that knows
  its green times (``green_s``, ``green_start_s``) and its saturation headway h. A probe that was
  queued at the green onset (it entered earlier than the onset by more than the free-flow time,
  twice the fastest probe's time to the middle observer) leaves in discharge slot
  ``i = round((x - g) / h) - 1`` of that green: i vehicles left before it. If the green discharges
  at saturation to its end, the vehicles on the approach when a queued probe leaves at t_k are
  the slots of this green still to come, ``n - 1 - i(t_k)`` (n, the slots of a green, is learned
  as the largest slot a probe has used), plus Z, the vehicles that entered by t_k and leave in the
  next green. Z is read off the same phase of the previous cycles j >= 2 (whose greens are over):
  in the green after the one on at t_k - jC, the queued probes that entered just before and just
  after t_k - jC bracket the count by their slots (vehicles cannot enter closer than h apart).
  Its variance is the spread of those Z_j. It is used only where the previous greens look saturated
  to their end: at least half as many of them as expected had a queued probe leave in their last
  five slots. At 10 % LMP a probe's slot counts the nine non-probes ahead of it, where the probe
  counts of the ``fifo`` measurement only estimate them.
- ``learn_headway``: the ``queue`` measurement's headway is learned instead of taken as given:
  two consecutive probes that both left queued in one green, dx apart with dx <= 4.5 h, had
  round(dx / h) - 1 vehicles between them (h the configured prior), so the headway is the sum of
  their dx over the sum of round(dx / h), over the pairs seen so far (the prior before any).
- ``clip``: the posterior is kept >= 0.
- ``follow_signal``: between instants (what a controller reads at a decision) the estimate is not the
  posterior carried forward by the probe counts alone but a point queue that follows the signal: from
  N+ at t_k the count grows at the learned arrival rate in red and falls at the learned saturation flow in
  green while a queue remains, corrected by the probes seen since (:func:`~estimation.improved.measurements.signal_prediction`).
  Without the cycle and green times it is off (the state equation over the probe counts, as before).

The modules: :mod:`~estimation.improved.measurements` (the interval fields, the measurements and
the plan), :mod:`~estimation.improved.streaming` (the state the streaming estimator keeps),
:mod:`~estimation.improved.batch` (the same fields for many probe samples at once); the estimate between instants
is in measurements too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from estimation.checks import InputError, number
from estimation.improved.batch import improved_interval
from estimation.improved.measurements import (
    FEATURES,
    ImprovedInterval,
    follows_signal,
    improved_drift,
    improved_plan,
    signal_prediction,
)
from estimation.improved.streaming import ImprovedStream
from estimation.kalman import Interval, Number, Plan

if TYPE_CHECKING:
    from estimation.config import FilterConfig
    from estimation.counting import BatchData


class ImprovedModel:
    """The improved model as the runners use it (see :class:`estimation.models.Model`)."""

    name = "improved"

    def check(self, config: FilterConfig) -> None:
        """The signal a controller knows (``cycle_s``, ``green_s`` within the profile's period, ``green_start_s``),
        the headway prior, ``features`` (names of :data:`FEATURES`) and ``profile_cycles``.

        :raises InputError: one line naming the field.
        """
        number("green_start_s", config.green_start_s)
        if config.cycle_s is not None:
            number("cycle_s", config.cycle_s, 0.0, low_open=True)
        number("sat_headway_s", config.sat_headway_s, 0.0, low_open=True)
        if config.green_s is not None:
            number("green_s", config.green_s, 0.0, config.period, low_open=True)
        if isinstance(config.features, str) or any(f not in FEATURES for f in config.features):
            raise InputError(f"features must be a tuple of {', '.join(FEATURES)}, got {config.features!r}")
        number("profile_cycles", config.profile_cycles, 1, integer=True)

    def plan(self, config: FilterConfig, iv: ImprovedInterval, rho: Number | None = None) -> Plan:
        """The interval's drift, Q and measurements (:func:`improved_plan`)."""
        return improved_plan(config, iv, rho)

    def predict(self, config: FilterConfig, n_post: Number, arrivals: Number, departures: Number,
                rho: Number | None = None, now: Number | None = None, since: Number | None = None,
                last: ImprovedInterval | None = None) -> Number:
        """With ``follow_signal`` and the signal known, the point queue that follows it from the last instant
        ``since`` to ``now`` (:func:`signal_prediction`, where ``last`` has seen an instant: ``headway > 0``);
        else the improved state equation: the probe counts over rho (over max(rho, rho_min) without
        ``unbounded_rho``)."""
        carried = n_post + improved_drift(config, arrivals, departures, rho)
        if now is None or since is None or last is None or not follows_signal(config):
            return carried
        rho = float(config.rho) if rho is None else np.asarray(rho, dtype=float)
        return np.where(np.asarray(last.headway) > 0,
                        signal_prediction(config, n_post, arrivals, departures, rho, now, since, last), carried)

    def reads_time(self, config: FilterConfig) -> bool:
        """With ``follow_signal`` and the signal known (:func:`follows_signal`): the point queue runs from ``since``
        to ``now`` on ``last``'s profile and headway."""
        return follows_signal(config)

    def stream(self, config: FilterConfig, start_time: float) -> ImprovedStream:
        """The state a streaming estimator keeps for this model."""
        return ImprovedStream(config, start_time)

    def batch_interval(self, data: BatchData, base: Interval) -> ImprovedInterval:
        """The interval fields of a batch run (:func:`improved_interval`)."""
        return improved_interval(data, base)


__all__ = ["FEATURES", "ImprovedInterval", "ImprovedModel", "ImprovedStream", "improved_plan"]
