"""The filter's equations, written once for scalars and for arrays of Monte Carlo samples.

Both the streaming estimator (one probe set, events as they happen) and the batch
estimator (S probe samples at once) reduce each estimation interval (t_{k-1}, t_k] to an
:class:`Interval` of aggregates and call :func:`step`. Every function here works
element-wise on floats or numpy arrays of one shape, with no branch on the values, so
the two paths compute the same numbers.

Paper model (Aljamal, Abdelghaffar and Rakha 2020):

- prior (Eq. 15): ``N- = N+ + (A - Dp) / max(rho, rho_min)``, ``P- = P+ + Q``
- measurement (Eq. 8/16): ``TT = mean travel time of the probes that exited``,
  ``H = 2 rho / ((A + Dp) / dt)``
- update (Eq. 12-14): ``G = P- H / (H^2 P- + R)``, ``N+ = N- + G (TT - H N-)``,
  ``P+ = P- (1 - H G)``

An interval without a probe exit has no measurement: ``H = 0`` there, so ``G = 0`` and
the posterior is the prior (flagged ``updated = False``).

Each model splits a step in two: a :class:`Plan` of everything that does not depend on the
filter's state (the drift of the state equation, Q, and the measurements with their H and
R), then :func:`apply_plan`, the recursion. The batch estimator plans all instants of all
samples at once and runs only the recursion instant by instant.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np

from estimation.config import FilterConfig

Number = Union[float, np.ndarray]


@dataclass
class Interval:
    """Aggregates of one estimation interval (t_{k-1}, t_k] (floats or arrays of one shape).

    :param dt: t_k - t_{k-1} (s).
    :param arrivals: A, probes that entered the approach in the interval.
    :param departures: Dp, probes that crossed the stop bar in the interval.
    :param tt_sum: summed travel time (s) of those departing probes.
    :param rho_h: the rho of the measurement equation (fixed rho, or Eq. 16's rho_k).
    :param on_approach: probes on the approach at t_k (entered minus exited since t_0).
    :param window_flow: probe flow in+out (veh/s) averaged over the whole cycles ending at t_k.
    :param tt_sq_sum: summed squared travel times of the departing probes (s^2).
    :param elapsed: t_k minus the latest entry time among the probes exited by t_k (s); 0 before any exit.
    :param hist_arrivals: probes that entered in the same stretch of the previous cycles,
        ``sum_j #entries in (e* - jC, t_k - jC]`` over j = 1..K whose stretch starts after t_0
        (e* the latest entry time among exited probes, C the cycle).
    :param hist_cycles: how many cycles j entered that sum.
    :param hist_sq: the sum of the squares of those per-cycle counts (their spread).
    :param queue_now: 1 where the ``queue`` measurement applies at t_k (the last probe to leave was queued
        and left in the green that is on at t_k), else 0.
    :param queue_left: the discharge slots of that green still to come after t_k (its queue still to leave).
    :param queue_hist: the sum over the previous cycles j of Z_j, the vehicles that had entered by t_k - jC
        and left in the green after the one on at t_k - jC, read off the queued probes' discharge slots.
    :param queue_sq: the sum of the squares of the Z_j.
    :param queue_cycles: how many cycles gave a Z_j.
    :param queue_greens: how many previous greens were looked at.
    :param queue_late: how many of those greens had a queued probe leave in their last five slots.

    The fields after ``on_approach`` are used by the improved model only.
    """

    dt: Number
    arrivals: Number
    departures: Number
    tt_sum: Number
    rho_h: Number
    on_approach: Number = 0.0
    window_flow: Number = 0.0
    tt_sq_sum: Number = 0.0
    elapsed: Number = 0.0
    hist_arrivals: Number = 0.0
    hist_cycles: Number = 0.0
    hist_sq: Number = 0.0
    queue_now: Number = 0.0
    queue_left: Number = 0.0
    queue_hist: Number = 0.0
    queue_sq: Number = 0.0
    queue_cycles: Number = 0.0
    queue_greens: Number = 0.0
    queue_late: Number = 0.0


@dataclass
class StepResult:
    """What one interval does to the filter (floats or arrays)."""

    prior: Number
    posterior: Number
    gain: Number
    variance: Number
    travel_time: Number
    updated: Number


def propagate(config: FilterConfig, n_post: Number, arrivals: Number, departures: Number, rho: Number | None = None) -> Number:
    """The state equation (Eq. 15): the count after ``arrivals`` and ``departures`` probes."""
    state_rho = config.state_rho if rho is None else np.maximum(rho, config.rho_min)
    return n_post + (arrivals - departures) / state_rho


def _safe_div(num: Number, den: Number) -> Number:
    """num / den where den > 0, else 0 (no warnings, no NaN)."""
    den = np.asarray(den, dtype=float)
    positive = den > 0
    return np.where(positive, np.asarray(num, dtype=float) / np.where(positive, den, 1.0), 0.0)


@dataclass
class Plan:
    """The state-independent part of one interval (floats or arrays of one shape).

    :param drift: what the state equation adds to N+, e.g. ``(A - Dp) / max(rho, rho_min)``.
    :param q: the process noise added to P.
    :param updates: scalar measurements ``(H, z, R)`` applied in turn; ``H = 0`` skips one.
    :param travel_time: the measured mean travel time (0 without a measurement).
    :param measured: whether a probe exited in the interval.
    :param clip: keep the posterior >= 0.
    """

    drift: Number
    q: Number
    updates: tuple[tuple[Number, Number, Number], ...]
    travel_time: Number
    measured: Number
    clip: bool = False


def apply_plan(plan: Plan, n_post: Number, p_post: Number) -> tuple[Number, Number, Number, Number]:
    """The recursion of one interval: prior, then each update (Eq. 12-14) in turn.

    :return: prior, posterior, gain (summed over the updates), variance.
    """
    prior = n_post + plan.drift
    n, p = prior, p_post + plan.q
    gain = 0.0
    for h, z, r in plan.updates:
        g = p * h / (h * h * p + r)
        n = n + g * (z - h * n)
        p = p * (1.0 - h * g)
        gain = gain + g
    if plan.clip:
        n = np.maximum(n, 0.0)
    return prior, n, gain, p


def paper_plan(config: FilterConfig, iv: Interval, rho: Number | None = None) -> Plan:
    """The paper's filter: Eq. 15's drift, Q, and the travel-time measurement of Eq. 8/16.

    :param rho: per-sample filter rho (arrays of samples at different LMPs); default ``config.rho``.
    """
    drift = propagate(config, 0.0, iv.arrivals, iv.departures, rho)
    measured = np.asarray(iv.departures) > 0
    flow = _safe_div(np.asarray(iv.arrivals) + np.asarray(iv.departures), iv.dt)
    h = np.where(measured, _safe_div(2.0 * np.asarray(iv.rho_h, dtype=float), flow), 0.0)
    tt = np.where(measured, _safe_div(iv.tt_sum, iv.departures), 0.0)
    return Plan(drift, config.q, ((h, tt, config.r),), tt, measured)


def plan(config: FilterConfig, iv: Interval, rho: Number | None = None) -> Plan:
    """The :class:`Plan` of the configured model."""
    if config.model == "paper":
        return paper_plan(config, iv, rho)
    from estimation.improved import improved_plan

    return improved_plan(config, iv, rho)


def paper_step(config: FilterConfig, n_post: Number, p_post: Number, iv: Interval, rho: Number | None = None) -> StepResult:
    """One prediction and update of the paper's filter."""
    pl = paper_plan(config, iv, rho)
    return StepResult(*apply_plan(pl, n_post, p_post), pl.travel_time, pl.measured)


def step(config: FilterConfig, n_post: Number, p_post: Number, iv: Interval, rho: Number | None = None) -> StepResult:
    """One interval of the configured model."""
    pl = plan(config, iv, rho)
    return StepResult(*apply_plan(pl, n_post, p_post), pl.travel_time, pl.measured)
