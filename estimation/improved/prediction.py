"""The improved model's estimate between instants (``follow_signal``): a point queue that follows the signal.

The paper's state equation carries the last posterior forward by the probe counts alone, 1 / rho vehicles
per probe event. Between two instants (minutes apart at 10 % LMP) the count swings with the signal: the
queue of a red grows with the arrivals, and discharges at the saturation flow in the next green. A
controller knows its signal (cycle C, discharge time G per cycle from the onset g0), and the model has
learned by the last instant t_k the arrival profile lambda_b (the probe entries in phase bin b, one of
:data:`PROFILE_BINS` of the cycle, over the K previous cycles, over rho) and the saturation headway h.
From N+(k) at t_k the expected count at t > t_k is, bin by bin::

    dN/dt = lambda_b                 in red
    dN/dt = lambda_b - 1 / h         in green, down to N_ff = lambda_b T_ff
    dN/dt = 0                        in green once N <= N_ff (the queue is gone: departures equal arrivals)

(N_ff: the vehicles still driving to the stop bar, T_ff the fastest probe's travel time). The probes seen
since t_k are evidence of how the arrivals and departures differed from the expected Lambda and D: of X
vehicles, each a probe with probability rho, A probes are seen, and for Poisson counts the best linear
estimate of X is ``A + (1 - rho) Lambda``, the probes seen plus the non-probes expected
(:func:`estimation.improved.measurements.fifo_measurement` with s2 = mu).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from estimation.kalman import Number

if TYPE_CHECKING:
    from estimation.config import FilterConfig
    from estimation.improved.measurements import ImprovedInterval

PROFILE_BINS = 12  # the arrival profile's bins per cycle (10 s of a 120 s cycle)


def follows_signal(config: FilterConfig) -> bool:
    """Whether the prediction between instants follows the signal: ``follow_signal`` on, cycle and greens known."""
    return "follow_signal" in config.features and config.cycle_s is not None and config.green_s is not None


def bin_width(config: FilterConfig) -> float:
    """w = C / B, the width of a profile bin (s)."""
    return float(config.cycle_s) / PROFILE_BINS


def bin_start(i: Number, config: FilterConfig) -> Number:
    """The start of global bin i, ``g0 + i w``: bin i holds the times in (start(i), start(i + 1)]."""
    return float(config.green_start_s) + i * bin_width(config)


def bin_of(t: float, config: FilterConfig) -> int:
    """The global bin holding time t (exactly as :func:`bin_start`'s bounds compare)."""
    i = math.ceil((t - float(config.green_start_s)) / bin_width(config)) - 1
    while bin_start(i + 1.0, config) < t:
        i += 1
    while bin_start(float(i), config) >= t:
        i -= 1
    return i


def profile_rates(total: Number, cycles: Number, config: FilterConfig) -> Number:
    """The probe arrival rate of a bin: its probe entries over the K cycles seen, over the time they cover."""
    cycles = np.asarray(cycles, dtype=float)
    return np.where(cycles > 0, np.asarray(total, dtype=float) / np.where(cycles > 0, cycles, 1.0) / bin_width(config),
                    0.0)


def point_queue(n0: Number, t_from: Number, t_to: Number, lam: np.ndarray, mu: Number, t_ff: Number,
                config: FilterConfig) -> tuple[np.ndarray, np.ndarray]:
    """N at ``t_to`` from ``n0`` at ``t_from`` by the point queue above, bin by bin, and the arrivals Lambda
    expected in between (arrays of one shape X; ``lam`` of shape X + (B,), the rates by phase bin).

    :param mu: the saturation flow 1 / h (veh/s).
    :param t_ff: T_ff, so that N_ff = lambda_b T_ff.
    """
    shape = np.shape(n0)
    n = np.array(n0, dtype=float).ravel()
    t_from, t_to = (np.broadcast_to(np.asarray(x, dtype=float), shape).ravel() for x in (t_from, t_to))
    mu, t_ff = (np.broadcast_to(np.asarray(x, dtype=float), shape).ravel() for x in (mu, t_ff))
    lam = np.asarray(lam, dtype=float).reshape(-1, PROFILE_BINS)
    cyc, green, g0, w = float(config.cycle_s), float(config.green_s), float(config.green_start_s), bin_width(config)
    arrived = np.zeros(n.shape)
    live = np.flatnonzero(t_to > t_from)
    i = np.floor((t_from[live] - g0) / w)  # the bin holding t_from (a start on a bound: the bin after it)
    while live.size:
        start, end = bin_start(i, config), bin_start(i + 1.0, config)
        c = np.floor(i / PROFILE_BINS)  # its cycle, and that cycle's green end
        green_end = g0 + c * cyc + green
        a = lam[live, (i - c * PROFILE_BINS).astype(np.int64)]  # lambda_b
        lo, hi = np.maximum(start, t_from[live]), np.minimum(end, t_to[live])
        tau_g = np.maximum(np.minimum(hi, green_end) - lo, 0.0)  # the bin's green part of (t_from, t_to]
        tau_r = np.maximum(hi - np.maximum(lo, green_end), 0.0)  # and its red part (after the green)
        n_l = n[live]
        n_l = np.maximum(n_l + (a - mu[live]) * tau_g, np.minimum(n_l, a * t_ff[live]))  # green: not below N_ff
        n[live] = n_l + a * tau_r  # red: N + lambda_b tau
        arrived[live] += a * (tau_g + tau_r)  # Lambda
        more = end < t_to[live]
        live, i = live[more], i[more] + 1.0
    return n.reshape(shape), arrived.reshape(shape)


def signal_prediction(config: FilterConfig, n_post: Number, arrivals: Number, departures: Number, rho: Number,
                      now: Number, since: Number, last: ImprovedInterval) -> Number:
    """The expected count at ``now`` from N+ at ``since`` (t_k) and the probe counts since (see the module).

    :param last: the model's interval of the instant t_k (its arrival profile, headway and free-flow time).
    """
    rho = np.asarray(rho, dtype=float)
    shape = np.broadcast_shapes(np.shape(n_post), np.shape(now), np.shape(since), np.shape(arrivals), np.shape(rho))
    lam = np.asarray(last.arrival_profile, dtype=float) / rho[..., None]  # lambda_b = probe rate of bin b / rho
    lam = np.broadcast_to(lam, shape + (PROFILE_BINS,))
    mu = 1.0 / np.where(np.asarray(last.headway) > 0, last.headway, config.sat_headway_s)  # mu = 1 / h
    n_model, expected_in = point_queue(np.broadcast_to(n_post, shape), since, now, lam, mu, last.free_flow, config)
    expected_out = n_post + expected_in - n_model  # D = N+ + Lambda - N(t)
    # X_in = A + (1 - rho) Lambda and X_out = Dp + (1 - rho) D: the probes seen and the non-probes expected
    return n_model + (arrivals - rho * expected_in) - (departures - rho * expected_out)
