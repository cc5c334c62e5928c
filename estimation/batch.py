"""The estimator run on S probe samples at once (the Monte Carlo of the paper's tables).

Each sample is a boolean row saying which vehicles are probes. The interval boundaries,
the per-interval aggregates and the filter run as numpy operations over all rows at once;
the only Python loop is over the estimation instants k, which the filter's recursion
needs. Rows may assume different rho (several LMPs in one batch).

Counting is exact: vehicles are sorted once by entry and by exit time, a row's count of
probe events up to time t is a cumulative sum over that order, gathered at the
position ``searchsorted(sorted_times, t, side="right")``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimation.config import FilterConfig
from estimation.kalman import Interval, _safe_div, step
from estimation.trips import InputError, Trips


@dataclass
class BatchResult:
    """Per-sample, per-instant results; arrays of shape (S, K), ``valid`` marks real instants.

    Invalid entries (a sample that ran out of probes before others) hold 0.
    """

    time: np.ndarray
    interval: np.ndarray
    probe_arrivals: np.ndarray
    probe_departures: np.ndarray
    travel_time: np.ndarray
    prior: np.ndarray
    posterior: np.ndarray
    gain: np.ndarray
    variance: np.ndarray
    truth: np.ndarray
    updated: np.ndarray
    rho_h: np.ndarray
    valid: np.ndarray
    score_from: float = -np.inf

    @property
    def scored(self) -> np.ndarray:
        """The instants the metrics use: valid ones at or after ``score_from``."""
        return self.valid & (self.time >= self.score_from)

    @property
    def estimates(self) -> np.ndarray:
        """Number of scored estimation instants of each sample."""
        return self.scored.sum(axis=1)

    def rmse(self) -> np.ndarray:
        """RMSE (Eq. 18) of each sample's posterior against the truth; NaN for a sample without estimates."""
        err2 = np.where(self.scored, (self.posterior - self.truth) ** 2, 0.0)
        count = self.estimates
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(err2.sum(axis=1) / count)

    def rrmse(self) -> np.ndarray:
        """RRMSE % (Eq. 17) = 100 RMSE / mean truth, per sample; NaN where the truth is 0 throughout."""
        truth_sum = np.where(self.scored, self.truth, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(truth_sum > 0, 100.0 * self.rmse() * self.estimates / np.where(truth_sum > 0, truth_sum, 1.0),
                            np.nan)

    def summary(self) -> dict:
        """Means over samples that have at least one estimate."""
        ok = self.estimates > 0
        rel = self.rrmse()[ok]
        rel = rel[np.isfinite(rel)]
        intervals = self.interval[self.scored]
        return {
            "samples": int(self.valid.shape[0]),
            "samples_with_estimates": int(ok.sum()),
            "rrmse": float(np.mean(rel)) if rel.size else None,
            "rmse": float(np.mean(self.rmse()[ok])) if ok.any() else None,
            "estimates": float(np.mean(self.estimates)),
            "mean_interval_s": float(intervals.mean()) if intervals.size else None,
            "max_interval_s": float(intervals.max()) if intervals.size else None,
            "updates_without_measurement": int((self.scored & ~self.updated).sum()),
        }


def draw_probes(n_vehicles: int, lmp: float, samples: int, rng: np.random.Generator) -> np.ndarray:
    """S independent probe samples: each vehicle a probe with probability ``lmp``."""
    if not 0.0 < lmp <= 1.0:
        raise InputError(f"LMP must be in (0, 1], got {lmp!r}")
    return rng.random((samples, n_vehicles)) < lmp


def run_batch(
    trips: Trips,
    probes: np.ndarray,
    config: FilterConfig,
    rho: np.ndarray | float | None = None,
    start: float | None = None,
    end: float | None = None,
    score_from: float | None = None,
) -> BatchResult:
    """Run the filter on every probe sample.

    :param trips: the approach's vehicles.
    :param probes: boolean array (S, V), or (V,) for one sample: which vehicles are probes.
    :param config: the filter configuration (its ``rho`` unless ``rho`` is given).
    :param rho: per-sample filter rho, shape (S,), e.g. each sample's LMP.
    :param start: t_0 (default: earliest entry time); the first interval is [t_0, t_1], later
        ones (t_{k-1}, t_k], so a vehicle entering at t_0 is counted.
    :param end: last time a fixed interval may end (default: latest exit time).
    :param score_from: the metrics use only instants at or after this time (default: all),
        e.g. the end of a simulation's warm-up.
    """
    probes = np.atleast_2d(np.asarray(probes, dtype=bool))
    n_samples, n_veh = probes.shape
    if n_veh != len(trips):
        raise ValueError(f"probes has {n_veh} columns for {len(trips)} vehicles")
    rho_row = np.full(n_samples, float(config.rho)) if rho is None else np.broadcast_to(np.asarray(rho, dtype=float), (n_samples,)).copy()
    t0 = float(trips.entry.min()) if start is None else float(start)
    t_end = float(trips.exit.max()) if end is None else float(end)

    # vehicles ordered by entry and by exit; cumulative probe counts along those orders
    ent_order = np.argsort(trips.entry, kind="stable")
    ext_order = np.argsort(trips.exit, kind="stable")
    ent_sorted = trips.entry[ent_order]
    ext_sorted = trips.exit[ext_order]
    zeros = np.zeros((n_samples, 1))
    p_ent = probes[:, ent_order]
    p_ext = probes[:, ext_order]
    cum_ent = np.concatenate([zeros, np.cumsum(p_ent, axis=1)], axis=1)
    cum_ext = np.concatenate([zeros, np.cumsum(p_ext, axis=1)], axis=1)
    tt_ext = (trips.exit - trips.entry)[ext_order]
    cum_tt = np.concatenate([zeros, np.cumsum(np.where(p_ext, tt_ext[None, :], 0.0), axis=1)], axis=1)
    rows = np.arange(n_samples)

    loop_times = None
    if config.rho_source != "fixed":
        loop_times = {"entrance": trips.entry, "exit": trips.exit, "middle": trips.middle}[config.rho_source]
        if loop_times is None:
            raise InputError(f"{trips.source}: rho source 'middle' needs the column 'middle_time'")
        loop_order = np.argsort(loop_times, kind="stable")
        loop_sorted = loop_times[loop_order]
        cum_loop_probe = np.concatenate([zeros, np.cumsum(probes[:, loop_order], axis=1)], axis=1)

    def count(sorted_times: np.ndarray, cum: np.ndarray, t: np.ndarray, side: str = "right") -> np.ndarray:
        idx = np.searchsorted(sorted_times, t, side=side)
        return cum[rows, idx]

    # variable intervals: the n-th probe exit after t_{k-1}, from each row's sorted probe exits
    n = config.sample_size
    n_probe_exits = cum_ext[:, -1].astype(int)
    if config.variable:
        probe_exit_times = np.sort(np.where(p_ext, ext_sorted[None, :], np.inf), axis=1)
        probe_exit_times = np.concatenate([probe_exit_times, np.full((n_samples, 1), np.inf)], axis=1)
        k_max = int(n_probe_exits.max() // n) if n_samples else 0
    else:
        k_max = max(0, int(math.floor((t_end - t0) / float(config.interval) + 1e-9)))

    shape = (n_samples, k_max)
    out = {name: np.zeros(shape) for name in ("time", "interval", "probe_arrivals", "probe_departures", "travel_time",
                                               "prior", "posterior", "gain", "variance", "truth", "rho_h")}
    out["updated"] = np.zeros(shape, dtype=bool)
    out["valid"] = np.zeros(shape, dtype=bool)

    n_post = np.full(n_samples, float(config.n0))
    p_post = np.full(n_samples, float(config.p0))
    rho_h = rho_row.copy()
    # the first interval is [t_0, t_1]: events at t_0 itself count in it
    t_prev = np.full(n_samples, t0)
    ent_prev = count(ent_sorted, cum_ent, t_prev, side="left")
    ext_prev = count(ext_sorted, cum_ext, t_prev, side="left")
    tt_prev = count(ext_sorted, cum_tt, t_prev, side="left")
    ent_start, ext_start = ent_prev.copy(), ext_prev.copy()
    if loop_times is not None:
        loop_all_prev = np.searchsorted(loop_sorted, t_prev, side="left")
        loop_probe_prev = count(loop_sorted, cum_loop_probe, t_prev, side="left")
    cycle = config.cycle_s
    improved = config.model == "improved"
    track_window = improved and cycle is not None
    if improved:
        cum_tt2 = np.concatenate([zeros, np.cumsum(np.where(p_ext, tt_ext[None, :] ** 2, 0.0), axis=1)], axis=1)
        ent_by_ext = trips.entry[ext_order]
        max_exited_entry = np.concatenate(
            [np.full((n_samples, 1), -np.inf),
             np.maximum.accumulate(np.where(p_ext & (ext_sorted >= t0)[None, :], ent_by_ext[None, :], -np.inf), axis=1)],
            axis=1)
        tt2_prev = count(ext_sorted, cum_tt2, t_prev)

    for k in range(k_max):
        if config.variable:
            idx = np.minimum(ext_prev.astype(int) + n - 1, probe_exit_times.shape[1] - 1)
            t_k = probe_exit_times[rows, idx]
            valid = np.isfinite(t_k)
            t_k = np.where(valid, t_k, t_prev)
        else:
            t_k = np.full(n_samples, t0 + (k + 1) * float(config.interval))
            valid = np.ones(n_samples, dtype=bool)
        ent_k = count(ent_sorted, cum_ent, t_k)
        ext_k = count(ext_sorted, cum_ext, t_k)
        tt_k = count(ext_sorted, cum_tt, t_k)
        arrivals = ent_k - ent_prev
        departures = ext_k - ext_prev
        dt = t_k - t_prev
        if loop_times is not None:
            loop_all = np.searchsorted(loop_sorted, t_k, side="right")
            loop_probe = count(loop_sorted, cum_loop_probe, t_k)
            passed = loop_all - loop_all_prev
            rho_h = np.where(passed > 0, (loop_probe - loop_probe_prev) / np.maximum(passed, 1), rho_h)
            loop_all_prev, loop_probe_prev = loop_all, loop_probe
        window_flow = 0.0
        if track_window:
            lo = np.maximum(t_k - cycle * np.maximum(1, np.ceil(dt / cycle)), t0)
            window_flow = _safe_div(ent_k - count(ent_sorted, cum_ent, lo) + ext_k - count(ext_sorted, cum_ext, lo), t_k - lo)
        iv = Interval(dt=dt, arrivals=arrivals, departures=departures, tt_sum=tt_k - tt_prev, rho_h=rho_h,
                      on_approach=(ent_k - ent_start) - (ext_k - ext_start), window_flow=window_flow)
        if improved:
            tt2_k = count(ext_sorted, cum_tt2, t_k)
            last_entry = count(ext_sorted, max_exited_entry, t_k)
            iv.tt_sq_sum = tt2_k - tt2_prev
            seen = np.isfinite(last_entry)
            e_star = np.where(seen, last_entry, t_k)
            iv.elapsed = t_k - e_star
            hist = np.zeros(n_samples)
            hist_sq = np.zeros(n_samples)
            cycles = np.zeros(n_samples)
            for j in range(1, config.profile_cycles + 1):
                lo, hi = e_star - j * config.period, t_k - j * config.period
                inside = seen & (lo >= t0)
                c_j = np.where(inside, count(ent_sorted, cum_ent, hi) - count(ent_sorted, cum_ent, lo), 0.0)
                hist += c_j
                hist_sq += c_j * c_j
                cycles += inside
            iv.hist_arrivals, iv.hist_cycles, iv.hist_sq = hist, cycles, hist_sq
            tt2_prev = tt2_k
        res = step(config, n_post, p_post, iv, rho_row)
        n_post = np.where(valid, res.posterior, n_post)
        p_post = np.where(valid, res.variance, p_post)
        for name, value in (("time", t_k), ("interval", dt), ("probe_arrivals", arrivals), ("probe_departures", departures),
                            ("travel_time", res.travel_time), ("prior", res.prior), ("posterior", res.posterior),
                            ("gain", res.gain), ("variance", res.variance), ("rho_h", rho_h)):
            out[name][:, k] = np.where(valid, value, 0.0)
        out["updated"][:, k] = valid & res.updated
        out["valid"][:, k] = valid
        t_prev = t_k
        ent_prev, ext_prev, tt_prev = ent_k, ext_k, tt_k

    out["truth"] = np.where(out["valid"], trips.truth(out["time"]), 0.0)
    return BatchResult(**out, score_from=-np.inf if score_from is None else float(score_from))
