"""The improved model's measurements and its plan (see :mod:`estimation.improved` for what each part does)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from estimation.kalman import Interval, Number, Plan, safe_div

if TYPE_CHECKING:
    from estimation.config import FilterConfig


FEATURES = ("unbounded_rho", "binomial_q", "travel_time", "cycle_flow", "tt_noise", "fifo", "dispersion", "clip", "queue",
            "learn_headway", "follow_signal")


@dataclass
class ImprovedInterval(Interval):
    """The paper's interval aggregates plus what the improved model's measurements read.

    :param on_approach: m, probes on the approach at t_k (entered minus exited since t_0).
    :param window_flow: probe flow in+out (veh/s) averaged over the whole cycles ending at t_k.
    :param tt_sq_sum: summed squared travel times of the departing probes (s^2).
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
    :param arrival_profile: ``follow_signal``'s probe arrival rate (probes/s) in each phase bin of the cycle over the
        K cycles before the bin holding t_k (B values per instant: the last axis).
    :param headway: the saturation headway learned by t_k (the prior without ``learn_headway``); 0 before any
        instant (a read's interval in the batch grid).
    :param free_flow: T_ff, the fastest travel time of a probe that left by t_k (s; 0 before any).
    """

    on_approach: Number = 0.0
    window_flow: Number = 0.0
    tt_sq_sum: Number = 0.0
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
    arrival_profile: Number = 0.0
    headway: Number = 0.0
    free_flow: Number = 0.0


DISPERSION_PRIOR_PROBES = 20.0


def fifo_measurement(iv: ImprovedInterval, rho: Number, dispersion: bool) -> tuple[Number, Number]:
    """The queue-order count at t_k and its variance.

    X, the vehicles that entered in (e*, t_k], has mean mu and variance s2, read off the
    same stretch of the K previous cycles: each cycle's probe count c_j has mean rho mu and
    variance rho^2 s2 + rho (1 - rho) mu. Of X the m probes are seen (m | X ~ Bin(X, rho)),
    and the best linear estimate is ``mu + s2 / (rho s2 + (1 - rho) mu) (m - rho mu)``:
    ``m + (1 - rho) mu`` for Poisson arrivals (s2 = mu), ``mu`` for a platoon of fixed size
    (s2 = 0). Without ``dispersion``, s2 = mu (Poisson) is assumed; with it, s2 is
    estimated from the spread of the c_j and shrunk toward mu with the weight of
    :data:`DISPERSION_PRIOR_PROBES` probes.
    """
    cycles = np.asarray(iv.hist_cycles, dtype=float)
    m = np.asarray(iv.on_approach, dtype=float)
    c_mean = safe_div(iv.hist_arrivals, cycles)
    mu = c_mean / rho
    if dispersion:
        c_var = safe_div(np.asarray(iv.hist_sq) - cycles * c_mean * c_mean, np.maximum(cycles - 1.0, 0.0))
        s2_seen = np.where(cycles > 1, np.maximum(c_var - (1.0 - rho) * c_mean, 0.0) / (rho * rho), mu)
        # few probes make a noisy variance: shrink toward Poisson with the weight of 20 probes
        w = safe_div(iv.hist_arrivals, np.asarray(iv.hist_arrivals, dtype=float) + DISPERSION_PRIOR_PROBES)
        s2 = w * s2_seen + (1.0 - w) * mu
    else:
        c_var = c_mean
        s2 = mu
    den = rho * s2 + (1.0 - rho) * mu
    coef = safe_div(s2, den)
    z = mu + coef * (m - rho * mu)
    mse = safe_div(s2 * (1.0 - rho) * mu, den)
    # uncertainty of mu itself: Var(c_mean) / rho^2, scaled by how much z leans on mu
    r_mu = (1.0 - coef * rho) ** 2 * safe_div(np.maximum(c_var, c_mean), cycles) / (rho * rho)
    return z, mse + r_mu + 1.0


QUEUE_DELAY_HEADWAYS = 2.5  # a probe slower than free flow by 2.5 h left in the queue's saturated discharge
QUEUE_MIN_FULL = 0.5  # the queue measurement needs at least half the late-slot evidence a saturated green gives
QUEUE_PAIR_HEADWAYS = 4.5  # learn_headway: probe pairs at most 4 vehicles apart (round(dx / h) counts them)
QUEUE_PAIR_FROM_HEADWAYS = 2.0  # ... whose first probe left 2 h or more after the onset (not in the start-up)
QUEUE_LATE_SLOTS = 5  # a green is seen saturated to its end when a queued probe leaves in one of its last 5 slots


def queue_slot(offset: Number, headway: float) -> Number:
    """The discharge slot of a stop-bar crossing ``offset`` seconds after the green onset: how many
    vehicles crossed before it if the queue discharged at saturation (the first slot, 0, is early)."""
    return np.maximum(np.floor(np.asarray(offset, dtype=float) / headway + 0.5) - 1.0, 0.0)


def queue_share(u: Number, e_prev: Number, s_prev: Number, has_prev: Number, e_next: Number, s_next: Number,
                has_next: Number, slots: Number, headway: float) -> Number:
    """Z: the vehicles of one green's queue that had entered by ``u``, from its queued probes.

    ``e_prev``/``s_prev``: the entry time and slot of the last queued probe of that green that entered
    by u; ``e_next``/``s_next``: the first that entered after u. Vehicles enter at least ``headway``
    apart, so Z >= s_next - (e_next - u) / h and Z <= s_prev + 1 + (u - e_prev) / h; with both probes
    Z is the middle of the bounds, with one only its bound (capped by the green's ``slots``).
    """
    back = np.asarray(s_next, dtype=float) - (np.asarray(e_next, dtype=float) - u) / headway
    fwd = np.asarray(s_prev, dtype=float) + 1.0 + (u - np.asarray(e_prev, dtype=float)) / headway
    lower = np.maximum(np.asarray(s_prev, dtype=float) + 1.0, back)
    upper = np.minimum(np.asarray(s_next, dtype=float), fwd)
    both = 0.5 * (lower + upper)
    return np.where(np.asarray(has_prev, dtype=bool),
                    np.where(np.asarray(has_next, dtype=bool), both, np.minimum(slots, fwd)),
                    np.maximum(back, 0.0))


def queue_measurement(iv: ImprovedInterval, rho: Number) -> tuple[Number, Number, Number]:
    """The queue-position count at t_k, its variance, and where it applies (see the module's ``queue``)."""
    cycles = np.asarray(iv.queue_cycles, dtype=float)
    mean = safe_div(iv.queue_hist, cycles)
    var = np.where(cycles > 1, safe_div(np.asarray(iv.queue_sq) - cycles * mean * mean, cycles - 1.0), mean)
    var = np.maximum(var, 0.0)
    z = np.asarray(iv.queue_left, dtype=float) + mean
    r = var * (1.0 + safe_div(1.0, cycles)) + 1.0
    # how many of the previous greens look saturated to their end, against what saturation would show
    p_late = 1.0 - (1.0 - rho) ** QUEUE_LATE_SLOTS
    expected = np.asarray(iv.queue_greens, dtype=float) * p_late
    seen_full = safe_div(iv.queue_late, expected)
    # a green that was not saturated to its end leaves fewer vehicles than its slots: count that in the
    # variance, forgiving one standard deviation of the late count's sampling noise
    noise = np.sqrt(safe_div(1.0 - p_late, expected))
    full = np.minimum(seen_full + noise, 1.0)
    r = r + (1.0 - full) * np.asarray(iv.queue_left, dtype=float) ** 2
    ok = (np.asarray(iv.queue_now) > 0) & (cycles >= 1) & (seen_full >= QUEUE_MIN_FULL) & (expected > 0)
    return z, r, ok


def improved_drift(config: FilterConfig, arrivals: Number, departures: Number, rho: Number | None = None) -> Number:
    """The state equation's change over ``arrivals`` and ``departures`` probes: their difference over rho
    (over max(rho, rho_min) without ``unbounded_rho``)."""
    rho = float(config.rho) if rho is None else np.asarray(rho, dtype=float)
    state_rho = rho if "unbounded_rho" in config.features else np.maximum(rho, config.rho_min)
    return (np.asarray(arrivals, dtype=float) - np.asarray(departures, dtype=float)) / state_rho


def improved_plan(config: FilterConfig, iv: ImprovedInterval, rho: Number | None = None) -> Plan:
    """The state-independent part of one interval of the improved filter (floats or arrays)."""
    feats = config.features
    rho = float(config.rho) if rho is None else np.asarray(rho, dtype=float)
    arrivals = np.asarray(iv.arrivals, dtype=float)
    departures = np.asarray(iv.departures, dtype=float)
    drift = improved_drift(config, arrivals, departures, rho)
    q = config.q + ((arrivals + departures) * (1.0 - rho) / (rho * rho) if "binomial_q" in feats else 0.0)
    measured = departures > 0

    # travel-time measurement (Eq. 7), H from the flow over whole cycles
    flow = safe_div(arrivals + departures, iv.dt)
    if "cycle_flow" in feats:
        flow = np.where(np.asarray(iv.window_flow) > 0, iv.window_flow, flow)
    h = np.where(measured & ("travel_time" in feats), safe_div(2.0 * np.asarray(iv.rho_h, dtype=float), flow), 0.0)
    tt = np.where(measured, safe_div(iv.tt_sum, departures), 0.0)
    r_tt = config.r
    if "tt_noise" in feats:
        spread = safe_div(np.asarray(iv.tt_sq_sum) - departures * tt * tt, np.maximum(departures - 1.0, 0.0))
        r_tt = np.maximum(config.r, safe_div(np.maximum(spread, 0.0), departures))
    updates = [(h, tt, r_tt)]
    if "fifo" in feats:  # a direct count measurement: H = 1 where it applies
        z, r_f = fifo_measurement(iv, rho, "dispersion" in feats)
        updates.append((np.where(measured & (np.asarray(iv.hist_cycles) > 0), 1.0, 0.0), z, r_f))
    if "queue" in feats:
        z, r_q, ok = queue_measurement(iv, rho)
        updates.append((np.where(measured & ok, 1.0, 0.0), z, r_q))
    return Plan(drift, q, tuple(updates), tt, measured, clip="clip" in feats)

# -- follow_signal: the estimate between instants --------------------------------------------------
# The improved model's estimate between instants (``follow_signal``): a point queue that follows the signal.
#
# The paper's state equation carries the last posterior forward by the probe counts alone, 1 / rho vehicles
# per probe event. Between two instants (minutes apart at 10 % LMP) the count swings with the signal: the
# queue of a red grows with the arrivals, and discharges at the saturation flow in the next green. A
# controller knows its signal (cycle C, discharge time G per cycle from the onset g0), and the model has
# learned by the last instant t_k the arrival profile lambda_b (the probe entries in phase bin b, one of
# :data:`PROFILE_BINS` of the cycle, over the K previous cycles, over rho) and the saturation headway h.
# From N+(k) at t_k the expected count at t > t_k is, bin by bin::
#
#     dN/dt = lambda_b                 in red
#     dN/dt = lambda_b - 1 / h         in green, down to N_ff = lambda_b T_ff
#     dN/dt = 0                        in green once N <= N_ff (the queue is gone: departures equal arrivals)
#
# (N_ff: the vehicles still driving to the stop bar, T_ff the fastest probe's travel time). The probes seen
# since t_k are evidence of how the arrivals and departures differed from the expected Lambda and D: of X
# vehicles, each a probe with probability rho, A probes are seen, and for Poisson counts the best linear
# estimate of X is ``A + (1 - rho) Lambda``, the probes seen plus the non-probes expected
# (:func:`estimation.improved.measurements.fifo_measurement` with s2 = mu).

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
    """The expected count at ``now`` from N+ at ``since`` (t_k) and the probe counts since (the comment above :data:`PROFILE_BINS`).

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
