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
- ``clip``: the posterior is kept >= 0.
"""

from __future__ import annotations

import numpy as np

from estimation.config import FilterConfig
from estimation.kalman import Interval, Number, StepResult, _safe_div


def improved_step(config: FilterConfig, n_post: Number, p_post: Number, iv: Interval, rho: Number | None = None) -> StepResult:
    """One prediction and the updates of the improved filter (floats or arrays)."""
    feats = config.features
    rho = float(config.rho) if rho is None else np.asarray(rho, dtype=float)
    arrivals = np.asarray(iv.arrivals, dtype=float)
    departures = np.asarray(iv.departures, dtype=float)
    state_rho = rho if "unbounded_rho" in feats else np.maximum(rho, config.rho_min)
    prior = n_post + (arrivals - departures) / state_rho
    q = config.q + ((arrivals + departures) * (1.0 - rho) / (rho * rho) if "binomial_q" in feats else 0.0)
    p_prior = p_post + q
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
    gain = p_prior * h / (h * h * p_prior + r_tt)
    n = prior + gain * (tt - h * prior)
    p = p_prior * (1.0 - h * gain)

    if "fifo" in feats:
        cycles = np.asarray(iv.hist_cycles, dtype=float)
        expected = _safe_div(iv.hist_arrivals, rho * cycles)  # Lambda
        z = np.asarray(iv.on_approach, dtype=float) + (1.0 - rho) * expected
        r_f = (1.0 - rho) * expected + (1.0 - rho) ** 2 * _safe_div(expected, rho * cycles) + 1.0
        g_f = np.where(measured & (cycles > 0), p / (p + r_f), 0.0)
        n = n + g_f * (z - n)
        p = p * (1.0 - g_f)
        gain = gain + g_f  # the reported gain sums both updates' gains
    if "clip" in feats:
        n = np.maximum(n, 0.0)
    return StepResult(prior, n, gain, p, tt, measured)
