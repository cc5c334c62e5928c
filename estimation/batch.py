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
from estimation.kalman import Interval, Plan, _safe_div, apply_plan, plan
from estimation.trips import InputError, Trips


@dataclass
class BatchResult:
    """Per-sample, per-instant results; arrays of shape (S, K), ``valid`` marks real instants.

    Entries where ``valid`` is False (a sample that ran out of probes before others) carry no
    meaning: they repeat the sample's last instant with an empty interval.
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


def _cumulative(values: np.ndarray, dtype=np.int32) -> np.ndarray:
    """Row-wise cumulative sums with a leading 0 column: (S, V) -> (S, V + 1)."""
    out = np.zeros((values.shape[0], values.shape[1] + 1), dtype=dtype)
    np.cumsum(values, axis=1, dtype=dtype, out=out[:, 1:])
    return out


def _forward_fill(values: np.ndarray, have: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Along axis 1, each entry where ``have`` is False takes the last one where it is True
    (``first`` before any)."""
    k = values.shape[1]
    idx = np.where(have, np.arange(1, k + 1), 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    padded = np.concatenate([first[:, None], values], axis=1)
    return np.take_along_axis(padded, idx, axis=1)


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
    rows = np.arange(n_samples)

    # vehicles ordered by entry and by exit; cumulative probe counts along those orders
    ent_order = np.argsort(trips.entry, kind="stable")
    ext_order = np.argsort(trips.exit, kind="stable")
    ent_sorted = trips.entry[ent_order]
    ext_sorted = trips.exit[ext_order]
    p_ext = probes[:, ext_order]
    cum_ent = _cumulative(probes[:, ent_order])
    cum_ext = _cumulative(p_ext)
    tt_ext = (trips.exit - trips.entry)[ext_order]
    cum_tt = _cumulative(p_ext * tt_ext[None, :], dtype=float)

    # 1. the estimation instants t_k, shape (S, K); invalid ones repeat the last valid time
    ent_start = cum_ent[:, np.searchsorted(ent_sorted, t0, side="left")]
    ext_start = cum_ext[:, np.searchsorted(ext_sorted, t0, side="left")]
    if config.variable:
        times, valid = _variable_instants(p_ext, ext_sorted, ext_start, t0, config.sample_size)
    else:
        k_max = _fixed_count(t0, t_end, float(config.interval))
        times = np.broadcast_to(t0 + np.arange(1, k_max + 1) * float(config.interval), (n_samples, k_max)).copy()
        valid = np.ones((n_samples, k_max), dtype=bool)
    k_max = times.shape[1]

    # 2. every interval's aggregates at once, as (S, K) arrays
    i_ent = np.searchsorted(ent_sorted, times, side="right")
    i_ext = np.searchsorted(ext_sorted, times, side="right")
    ent_k = np.take_along_axis(cum_ent, i_ent, axis=1)
    ext_k = np.take_along_axis(cum_ext, i_ext, axis=1)
    tt_k = np.take_along_axis(cum_tt, i_ext, axis=1)
    truth = (i_ent - i_ext).astype(float)  # all vehicles: entry <= t_k < exit
    tt_start = cum_tt[:, np.searchsorted(ext_sorted, t0, side="left")]
    arrivals = np.diff(ent_k, axis=1, prepend=ent_start[:, None]).astype(float)
    departures = np.diff(ext_k, axis=1, prepend=ext_start[:, None]).astype(float)
    tt_sum = np.diff(tt_k, axis=1, prepend=tt_start[:, None])
    t_prev = np.concatenate([np.full((n_samples, 1), t0), times[:, :-1]], axis=1)
    dt = times - t_prev
    fields = {"dt": dt, "arrivals": arrivals, "departures": departures, "tt_sum": tt_sum,
              "on_approach": ((ent_k - ent_start[:, None]) - (ext_k - ext_start[:, None])).astype(float)}
    fields["rho_h"] = _measurement_rho(trips, probes, config, times, t0, rho_row)
    if config.model == "improved":
        fields.update(_improved_aggregates(trips, probes, config, times, dt, t0, ent_sorted, ext_sorted, cum_ent,
                                           cum_ext, p_ext, tt_ext, i_ent, i_ext, ent_k, ext_k, ext_start))

    # 3. every interval's state-independent part at once, then the recursion over k
    pl = plan(config, Interval(**fields), rho_row[:, None])
    shape = times.shape

    def by_k(x) -> np.ndarray:  # (S, K) or a scalar -> contiguous (K, S)
        return np.ascontiguousarray(np.broadcast_to(x, shape).T)

    drift, q = by_k(pl.drift), by_k(pl.q)
    updates = [tuple(by_k(x) for x in u) for u in pl.updates]
    valid_t = np.ascontiguousarray(valid.T)
    out_t = {name: np.zeros((k_max, n_samples)) for name in ("prior", "posterior", "gain", "variance")}
    n_post = np.full(n_samples, float(config.n0))
    p_post = np.full(n_samples, float(config.p0))
    for k in range(k_max):
        step_k = Plan(drift[k], q[k], tuple((h[k], z[k], r[k]) for h, z, r in updates), 0.0, False, pl.clip)
        prior, posterior, gain, variance = apply_plan(step_k, n_post, p_post)
        ok = valid_t[k]
        n_post = np.where(ok, posterior, n_post)
        p_post = np.where(ok, variance, p_post)
        out_t["prior"][k], out_t["posterior"][k], out_t["gain"][k], out_t["variance"][k] = prior, posterior, gain, variance
    travel_time = np.broadcast_to(pl.travel_time, shape).astype(float)
    updated_all = np.broadcast_to(pl.measured, shape)

    return BatchResult(
        time=times, interval=dt, probe_arrivals=arrivals, probe_departures=departures,
        travel_time=travel_time, prior=out_t["prior"].T, posterior=out_t["posterior"].T,
        gain=out_t["gain"].T, variance=out_t["variance"].T, truth=truth, updated=valid & updated_all,
        rho_h=fields["rho_h"], valid=valid, score_from=-np.inf if score_from is None else float(score_from))


def _fixed_count(t0: float, t_end: float, length: float) -> int:
    """How many instants t0 + k length (k >= 1) are <= t_end, compared exactly as the streaming
    estimator compares them."""
    k = max(0, int(math.floor((t_end - t0) / length)))
    while t0 + (k + 1) * length <= t_end:
        k += 1
    while k > 0 and t0 + k * length > t_end:
        k -= 1
    return k


def _variable_instants(p_ext: np.ndarray, ext_sorted: np.ndarray, ext_start: np.ndarray,
                       t0: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """t_k = the n-th probe exit after t_{k-1} (ties at t_k included), per row.

    All rows' probe exits are laid end to end in one array, each row's in exit order. If
    ``i`` is the index of a row's first probe exit after t_{k-1}, t_k is the exit time at
    ``i + n - 1`` and the next interval starts one past the last probe exiting at that same
    time (``tie_end``), so that ties count in the interval. Each step of the loop over k is
    then two gathers for all rows.
    """
    n_samples, width = p_ext.shape
    flat = np.flatnonzero(p_ext)  # row-major: each row's probes in exit order
    exit_time = ext_sorted[flat % width]
    m = len(flat)
    row_end = np.cumsum(p_ext.sum(axis=1))
    row_start = row_end - p_ext.sum(axis=1)
    new_group = np.ones(m + 1, dtype=bool)  # a new (row, exit time) group starts here
    new_group[1:m] = exit_time[1:] != exit_time[:-1]
    new_group[row_start] = True
    group_start = np.flatnonzero(new_group)
    tie_end = group_start[np.cumsum(new_group[:m])]  # one past the end of each one's group
    first = row_start + ext_start.astype(np.int64)
    k_max = int(((row_end - first) // n).max()) if n_samples else 0
    times = np.zeros((k_max, n_samples))
    valid = np.zeros((k_max, n_samples), dtype=bool)
    t_prev = np.full(n_samples, t0)
    for k in range(k_max):
        last = first + (n - 1)
        ok = last < row_end
        g = np.minimum(last, m - 1)
        t_prev = times[k] = np.where(ok, exit_time[g], t_prev)
        first = np.where(ok, tie_end[g], first)
        valid[k] = ok
    return times.T, valid.T


def _measurement_rho(trips: Trips, probes: np.ndarray, config: FilterConfig, times: np.ndarray, t0: float,
                     rho_row: np.ndarray) -> np.ndarray:
    """The rho of the measurement equation per instant: fixed, or a loop's probe share (Eq. 16),
    kept from the previous interval when nobody passed the loop."""
    if config.rho_source == "fixed":
        return np.broadcast_to(rho_row[:, None], times.shape).copy()
    loop_times = {"entrance": trips.entry, "exit": trips.exit, "middle": trips.middle}[config.rho_source]
    if loop_times is None:
        raise InputError(f"{trips.source}: rho source 'middle' needs the column 'middle_time'")
    order = np.argsort(loop_times, kind="stable")
    loop_sorted = loop_times[order]
    cum_probe = _cumulative(probes[:, order])
    i0 = np.searchsorted(loop_sorted, t0, side="left")
    idx = np.searchsorted(loop_sorted, times, side="right")
    passed = np.diff(idx, axis=1, prepend=np.full((times.shape[0], 1), i0))
    probe_k = np.take_along_axis(cum_probe, idx, axis=1)
    probe_passed = np.diff(probe_k, axis=1, prepend=cum_probe[:, i0][:, None])
    share = probe_passed / np.maximum(passed, 1)
    return _forward_fill(share, passed > 0, rho_row)


def _improved_aggregates(trips, probes, config, times, dt, t0, ent_sorted, ext_sorted, cum_ent, cum_ext, p_ext,
                         tt_ext, i_ent, i_ext, ent_k, ext_k, ext_start) -> dict:
    """The extra aggregates of the improved model (see :class:`estimation.kalman.Interval`)."""
    n_samples = times.shape[0]
    out = {}

    def count(t: np.ndarray) -> np.ndarray:
        return np.take_along_axis(cum_ent, np.searchsorted(ent_sorted, t, side="right"), axis=1)

    if config.cycle_s is not None:
        lo = np.maximum(times - config.cycle_s * np.maximum(1, np.ceil(dt / config.cycle_s)), t0)
        ext_lo = np.take_along_axis(cum_ext, np.searchsorted(ext_sorted, lo, side="right"), axis=1)
        out["window_flow"] = _safe_div(ent_k - count(lo) + ext_k - ext_lo, times - lo)
    cum_tt2 = _cumulative(p_ext * (tt_ext ** 2)[None, :], dtype=float)
    tt2_start = cum_tt2[:, np.searchsorted(ext_sorted, t0, side="left")]
    out["tt_sq_sum"] = np.diff(np.take_along_axis(cum_tt2, i_ext, axis=1), axis=1, prepend=tt2_start[:, None])
    ent_by_ext = trips.entry[np.argsort(trips.exit, kind="stable")]
    latest = np.concatenate(
        [np.full((n_samples, 1), -np.inf),
         np.maximum.accumulate(np.where(p_ext & (ext_sorted >= t0)[None, :], ent_by_ext[None, :], -np.inf), axis=1)],
        axis=1)
    last_entry = np.take_along_axis(latest, i_ext, axis=1)
    seen = np.isfinite(last_entry)
    e_star = np.where(seen, last_entry, times)
    out["elapsed"] = times - e_star
    hist = np.zeros(times.shape)
    hist_sq = np.zeros(times.shape)
    cycles = np.zeros(times.shape)
    for j in range(1, config.profile_cycles + 1):
        lo, hi = e_star - j * config.period, times - j * config.period
        inside = seen & (lo >= t0)
        if not inside.any():
            break
        c_j = np.where(inside, count(hi) - count(lo), 0.0)
        hist += c_j
        hist_sq += c_j * c_j
        cycles += inside
    out.update(hist_arrivals=hist, hist_sq=hist_sq, hist_cycles=cycles)
    if "queue" in config.features and config.cycle_s is not None and config.green_s is not None \
            and trips.middle is not None:
        out.update(_queue_aggregates(trips, config, times, t0, ext_sorted, p_ext, i_ext))
    return out


def _queue_aggregates(trips, config, times, t0, ext_sorted, p_ext, i_ext) -> dict:
    """The ``queue`` measurement's aggregates (see estimation/improved.py and :class:`Interval`).

    Every probe's flags are fixed when it leaves (a free-flow time from the probes that left before
    and with it, its green and slot); the instants gather running minima and maxima along the exit
    order, and the previous greens' queued probes are found by one sorted search per cycle j.
    """
    from estimation.improved import (QUEUE_DELAY_HEADWAYS, QUEUE_LATE_SLOTS, QUEUE_PAIR_FROM_HEADWAYS,
                                     QUEUE_PAIR_HEADWAYS, queue_share, queue_slot)

    n_samples, n_veh = p_ext.shape
    cyc, g0, green, h = float(config.cycle_s), float(config.green_start_s), float(config.green_s), float(config.sat_headway_s)
    order = np.argsort(trips.exit, kind="stable")
    ent = trips.entry[order]
    mid = trips.middle[order]
    c_v = np.floor((ext_sorted - g0) / cyc)
    off_v = ext_sorted - g0 - c_v * cyc
    in_green = off_v < green
    seen = p_ext & (ext_sorted >= t0)[None, :]
    free_flow = np.minimum.accumulate(np.where(seen, 2.0 * (mid - ent)[None, :], np.inf), axis=1)
    queued = seen & in_green[None, :] & ((ext_sorted - ent)[None, :] - free_flow > QUEUE_DELAY_HEADWAYS * h)
    pad = np.full((n_samples, 1), -1.0)
    last = np.concatenate([pad, np.maximum.accumulate(np.where(seen, np.arange(n_veh, dtype=float)[None, :], -1.0),
                                                      axis=1)], axis=1)
    # the headway: the prior h, or learned from consecutive queued probes leaving in one green
    h_num = np.zeros((n_samples, n_veh + 1))
    h_den = np.zeros((n_samples, n_veh + 1))
    if "learn_headway" in config.features:
        prev = last[:, :n_veh].astype(np.int64)
        pv = np.maximum(prev, 0)
        dx = ext_sorted[None, :] - ext_sorted[pv]
        pair = queued & (prev >= 0) & np.take_along_axis(queued, pv, axis=1) & (c_v[pv] == c_v[None, :]) \
            & (off_v[pv] >= QUEUE_PAIR_FROM_HEADWAYS * h) & (dx > 0) & (dx <= QUEUE_PAIR_HEADWAYS * h)
        np.cumsum(np.where(pair, dx, 0.0), axis=1, out=h_num[:, 1:])
        np.cumsum(np.where(pair, np.floor(dx / h + 0.5), 0.0), axis=1, out=h_den[:, 1:])
    h_run = np.where(h_den > 0, h_num / np.where(h_den > 0, h_den, 1.0), h)
    h_v = h_run[:, 1:]
    slot_v = queue_slot(off_v[None, :], h_v)
    late = queued & (off_v[None, :] >= green - (QUEUE_LATE_SLOTS + 1) * h_v)
    slots_run = np.concatenate([np.zeros((n_samples, 1)), np.maximum.accumulate(
        np.where(seen & in_green[None, :], slot_v + 1.0, 0.0), axis=1)], axis=1)
    n_slots = np.take_along_axis(slots_run, i_ext, axis=1)
    h_k = np.take_along_axis(h_run, i_ext, axis=1)
    last_k = np.take_along_axis(last, i_ext, axis=1).astype(np.int64)
    has_last = last_k >= 0
    li = np.maximum(last_k, 0)
    c_t = np.floor((times - g0) / cyc)
    off_t = times - g0 - c_t * cyc
    now = has_last & np.take_along_axis(queued, li, axis=1) & (c_v[li] == c_t) & (off_t < green)
    left = np.maximum(n_slots - 1.0 - queue_slot(off_t, h_k), 0.0)

    # queued probes grouped by (sample, green), sorted by entry within a group
    c_min = float(c_v.min()) if n_veh else 0.0
    n_greens = int(c_v.max() - c_min) + 1 if n_veh else 1
    # exact integer keys: (group, rank of the entry time among all entry times)
    uniq = np.unique(trips.entry)
    span = np.int64(uniq.shape[0] + 1)
    rows, cols = np.nonzero(queued)
    group = rows * n_greens + (c_v[cols] - c_min).astype(np.int64)
    key = group * span + np.searchsorted(uniq, ent[cols], side="right")
    sort = np.argsort(key, kind="stable")
    key, group, q_ent, q_slot = key[sort], group[sort], ent[cols][sort], slot_v[rows, cols][sort]
    late_any = np.zeros(n_samples * n_greens, dtype=bool)
    late_r, late_c = np.nonzero(late)
    late_any[late_r * n_greens + (c_v[late_c] - c_min).astype(np.int64)] = True

    # the history sums only where the measurement applies: a shrinking flat subset of the instants
    sel = np.flatnonzero(now.ravel())
    t_sel, c_sel, h_sel = times.ravel()[sel], c_t.ravel()[sel], h_k.ravel()[sel]
    smp_sel, slots_sel = sel // times.shape[1], n_slots.ravel()[sel]
    acc = np.zeros((5, sel.shape[0]))  # hist, hist_sq, cycles, greens, late
    n_keys = key.shape[0]
    for j in range(2, config.profile_cycles + 2):
        live = np.flatnonzero(t_sel - j * cyc >= t0)
        if not live.size:
            break
        u = t_sel[live] - j * cyc
        c_g = c_sel[live] + 1 - j
        in_range = (c_g >= c_min) & (c_g < c_min + n_greens)
        g_id = smp_sel[live] * n_greens + np.clip(c_g - c_min, 0, n_greens - 1).astype(np.int64)
        acc[3, live] += 1.0
        acc[4, live] += in_range & late_any[g_id]
        if not n_keys:
            continue
        pos = np.searchsorted(key, g_id * span + np.searchsorted(uniq, u, side="right"), side="right")
        prev, nxt = np.clip(pos - 1, 0, n_keys - 1), np.clip(pos, 0, n_keys - 1)
        has_prev = (pos >= 1) & (group[prev] == g_id)
        has_next = (pos < n_keys) & (group[nxt] == g_id)
        z = queue_share(u, q_ent[prev], q_slot[prev], has_prev, q_ent[nxt], q_slot[nxt], has_next, slots_sel[live], h_sel[live])
        use = in_range & (has_prev | has_next)
        acc[0, live] += np.where(use, z, 0.0)
        acc[1, live] += np.where(use, z * z, 0.0)
        acc[2, live] += use
    hist, hist_sq, cycles, greens, late_n = (np.zeros(times.shape) for _ in range(5))
    for out, row in zip((hist, hist_sq, cycles, greens, late_n), acc):
        out.ravel()[sel] = row
    return {"queue_now": now.astype(float), "queue_left": left, "queue_hist": hist, "queue_sq": hist_sq,
            "queue_cycles": cycles, "queue_greens": greens, "queue_late": late_n}
