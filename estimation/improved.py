"""The improved estimator: the paper's filter with what the literature says it lacks.

It uses only what the paper's model may use: probe entry and exit times, the fixed
historic rho and the signal's cycle length. Each part can be switched off through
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
"""

from __future__ import annotations

import numpy as np

from estimation.config import FilterConfig
from estimation.kalman import Interval, Number, Plan, StepResult, _safe_div, apply_plan


DISPERSION_PRIOR_PROBES = 20.0


def fifo_measurement(iv: Interval, rho: Number, dispersion: bool) -> tuple[Number, Number]:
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
    c_mean = _safe_div(iv.hist_arrivals, cycles)
    mu = c_mean / rho
    if dispersion:
        c_var = _safe_div(np.asarray(iv.hist_sq) - cycles * c_mean * c_mean, np.maximum(cycles - 1.0, 0.0))
        s2_seen = np.where(cycles > 1, np.maximum(c_var - (1.0 - rho) * c_mean, 0.0) / (rho * rho), mu)
        # few probes make a noisy variance: shrink toward Poisson with the weight of 20 probes
        w = _safe_div(iv.hist_arrivals, np.asarray(iv.hist_arrivals, dtype=float) + DISPERSION_PRIOR_PROBES)
        s2 = w * s2_seen + (1.0 - w) * mu
    else:
        c_var = c_mean
        s2 = mu
    den = rho * s2 + (1.0 - rho) * mu
    coef = _safe_div(s2, den)
    z = mu + coef * (m - rho * mu)
    mse = _safe_div(s2 * (1.0 - rho) * mu, den)
    # uncertainty of mu itself: Var(c_mean) / rho^2, scaled by how much z leans on mu
    r_mu = (1.0 - coef * rho) ** 2 * _safe_div(np.maximum(c_var, c_mean), cycles) / (rho * rho)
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


def queue_measurement(iv: Interval, rho: Number) -> tuple[Number, Number, Number]:
    """The queue-position count at t_k, its variance, and where it applies (see the module's ``queue``)."""
    cycles = np.asarray(iv.queue_cycles, dtype=float)
    mean = _safe_div(iv.queue_hist, cycles)
    var = np.where(cycles > 1, _safe_div(np.asarray(iv.queue_sq) - cycles * mean * mean, cycles - 1.0), mean)
    var = np.maximum(var, 0.0)
    z = np.asarray(iv.queue_left, dtype=float) + mean
    r = var * (1.0 + _safe_div(1.0, cycles)) + 1.0
    # how many of the previous greens look saturated to their end, against what saturation would show
    p_late = 1.0 - (1.0 - rho) ** QUEUE_LATE_SLOTS
    expected = np.asarray(iv.queue_greens, dtype=float) * p_late
    seen_full = _safe_div(iv.queue_late, expected)
    # a green that was not saturated to its end leaves fewer vehicles than its slots: count that in the
    # variance, forgiving one standard deviation of the late count's sampling noise
    noise = np.sqrt(_safe_div(1.0 - p_late, expected))
    full = np.minimum(seen_full + noise, 1.0)
    r = r + (1.0 - full) * np.asarray(iv.queue_left, dtype=float) ** 2
    ok = (np.asarray(iv.queue_now) > 0) & (cycles >= 1) & (seen_full >= QUEUE_MIN_FULL) & (expected > 0)
    return z, r, ok


def improved_plan(config: FilterConfig, iv: Interval, rho: Number | None = None) -> Plan:
    """The state-independent part of one interval of the improved filter (floats or arrays)."""
    feats = config.features
    rho = float(config.rho) if rho is None else np.asarray(rho, dtype=float)
    arrivals = np.asarray(iv.arrivals, dtype=float)
    departures = np.asarray(iv.departures, dtype=float)
    state_rho = rho if "unbounded_rho" in feats else np.maximum(rho, config.rho_min)
    drift = (arrivals - departures) / state_rho
    q = config.q + ((arrivals + departures) * (1.0 - rho) / (rho * rho) if "binomial_q" in feats else 0.0)
    measured = departures > 0

    # travel-time measurement (Eq. 7), H from the flow over whole cycles
    flow = _safe_div(arrivals + departures, iv.dt)
    if "cycle_flow" in feats:
        flow = np.where(np.asarray(iv.window_flow) > 0, iv.window_flow, flow)
    h = np.where(measured & ("travel_time" in feats), _safe_div(2.0 * np.asarray(iv.rho_h, dtype=float), flow), 0.0)
    tt = np.where(measured, _safe_div(iv.tt_sum, departures), 0.0)
    r_tt = config.r
    if "tt_noise" in feats:
        spread = _safe_div(np.asarray(iv.tt_sq_sum) - departures * tt * tt, np.maximum(departures - 1.0, 0.0))
        r_tt = np.maximum(config.r, _safe_div(np.maximum(spread, 0.0), departures))
    updates = [(h, tt, r_tt)]
    if "fifo" in feats:  # a direct count measurement: H = 1 where it applies
        z, r_f = fifo_measurement(iv, rho, "dispersion" in feats)
        updates.append((np.where(measured & (np.asarray(iv.hist_cycles) > 0), 1.0, 0.0), z, r_f))
    if "queue" in feats:
        z, r_q, ok = queue_measurement(iv, rho)
        updates.append((np.where(measured & ok, 1.0, 0.0), z, r_q))
    return Plan(drift, q, tuple(updates), tt, measured, clip="clip" in feats)


def improved_step(config: FilterConfig, n_post: Number, p_post: Number, iv: Interval, rho: Number | None = None) -> StepResult:
    """One prediction and the updates of the improved filter (floats or arrays)."""
    pl = improved_plan(config, iv, rho)
    return StepResult(*apply_plan(pl, n_post, p_post), pl.travel_time, pl.measured)
