"""The paper's filter: Aljamal, Abdelghaffar and Rakha (2020), on one page.

A scalar Kalman filter of N, the vehicles on one approach between its upstream observer and
its stop bar, fed by probe (connected) vehicles only. The estimation instants t_k are the
times at which n more probes have crossed the stop bar (the variable interval), or every
fixed number of seconds. Over an interval (t_{k-1}, t_k] of length dt:

- A: probes that entered the approach; Dp: probes that crossed the stop bar;
- rho: the market penetration rate (LMP) the filter assumes, rho_min its floor in Eq. 15.

Prediction (Eq. 15)::

    N-(k) = N+(k-1) + (A - Dp) / max(rho, rho_min)
    P-(k) = P+(k-1) + Q

Measurement (Eq. 8, with Eq. 16's rho_k in fusion mode)::

    z(k)  = TT, the mean travel time of the Dp probes that crossed in the interval
    H(k)  = 2 rho / ((A + Dp) / dt)

Update (Eq. 12-14)::

    G(k)  = P-(k) H(k) / (H(k)^2 P-(k) + R)
    N+(k) = N-(k) + G(k) (z(k) - H(k) N-(k))
    P+(k) = P-(k) (1 - H(k) G(k))

The paper's numbers are :class:`estimation.config.FilterConfig`'s defaults: N+(0) = 5 veh,
P+(0) = 5 veh^2, R = 5 s^2, Q = 0, rho_min = 0.5, n = 5. An interval without a probe exit
has no measurement: H = 0 there, so G = 0 and the posterior is the prior.

Every function works element-wise on floats or numpy arrays of one shape with no branch on
the values, so the streaming estimator (one probe set) and the batch estimator (many probe
samples at once) compute the same numbers. A step is split in two: a :class:`Plan`, what does
not depend on the filter's state (the prediction's drift, Q, and each measurement's H, z, R),
then :func:`apply_plan`, the recursion. Other models (estimation/models.py) change only the plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Union

import numpy as np

if TYPE_CHECKING:
    from estimation.config import FilterConfig

Number = Union[float, np.ndarray]


def safe_div(num: Number, den: Number) -> Number:
    """num / den where den > 0, else 0 (no warnings, no NaN)."""
    den = np.asarray(den, dtype=float)
    positive = den > 0
    return np.where(positive, np.asarray(num, dtype=float) / np.where(positive, den, 1.0), 0.0)


@dataclass
class Interval:
    """What the probes did in one estimation interval (t_{k-1}, t_k] (floats or arrays of one shape).

    :param dt: t_k - t_{k-1} (s).
    :param arrivals: A, probes that entered the approach in the interval.
    :param departures: Dp, probes that crossed the stop bar in the interval.
    :param tt_sum: summed travel time (s) of those departing probes.
    :param rho_h: the rho of the measurement equation (the fixed rho, or Eq. 16's rho_k).
    """

    dt: Number
    arrivals: Number
    departures: Number
    tt_sum: Number
    rho_h: Number


@dataclass
class Plan:
    """The state-independent part of one interval (floats or arrays of one shape).

    :param drift: what the prediction adds to N+, e.g. ``(A - Dp) / max(rho, rho_min)``.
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


def propagate(config: FilterConfig, n_post: Number, arrivals: Number, departures: Number,
              rho: Number | None = None) -> Number:
    """Eq. 15: ``N+ + (A - Dp) / max(rho, rho_min)``, the count after ``arrivals`` and ``departures`` probes.

    :param rho: per-sample rho (arrays of samples at several LMPs); default ``config.rho``.
    """
    state_rho = config.state_rho if rho is None else np.maximum(rho, config.rho_min)
    return n_post + (arrivals - departures) / state_rho


def paper_plan(config: FilterConfig, iv: Interval, rho: Number | None = None) -> Plan:
    """The paper's interval: Eq. 15's drift, Q, and the travel-time measurement of Eq. 8/16.

    :param rho: per-sample filter rho; default ``config.rho``.
    """
    drift = propagate(config, 0.0, iv.arrivals, iv.departures, rho)
    measured = np.asarray(iv.departures) > 0
    flow = safe_div(np.asarray(iv.arrivals) + np.asarray(iv.departures), iv.dt)
    h = np.where(measured, safe_div(2.0 * np.asarray(iv.rho_h, dtype=float), flow), 0.0)
    tt = np.where(measured, safe_div(iv.tt_sum, iv.departures), 0.0)
    return Plan(drift, config.q, ((h, tt, config.r),), tt, measured)


def apply_plan(plan: Plan, n_post: Number, p_post: Number) -> tuple[Number, Number, Number, Number]:
    """The recursion of one interval: the prediction, then each update (Eq. 12-14) in turn.

    :return: prior N-, posterior N+, gain G (summed over the updates), variance P+.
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
