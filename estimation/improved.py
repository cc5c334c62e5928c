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
    return Plan(drift, q, tuple(updates), tt, measured, clip="clip" in feats)


def improved_step(config: FilterConfig, n_post: Number, p_post: Number, iv: Interval, rho: Number | None = None) -> StepResult:
    """One prediction and the updates of the improved filter (floats or arrays)."""
    pl = improved_plan(config, iv, rho)
    return StepResult(*apply_plan(pl, n_post, p_post), pl.travel_time, pl.measured)
