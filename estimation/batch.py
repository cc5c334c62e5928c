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
from dataclasses import dataclass, fields

import numpy as np

from estimation.checks import InputError
from estimation.config import FilterConfig
from estimation.counting import BatchData, cumulative, forward_fill
from estimation.kalman import Interval, Plan, apply_plan
from estimation.models import check_config
from estimation.trips import Trips

GRID_STEP_S = 1.0  # the time grid on which the estimate between instants is scored
GRID_ROWS = 64  # samples scored on the grid at a time (bounds the (rows, grid) arrays)


@dataclass
class GridScore:
    """The estimate scored on a time grid: what a controller reads at its decisions, between the
    filter's instants as well as at them (the last posterior carried forward by the model's state
    equation over the probe events since).

    :param time: the grid times (G,): every ``step`` seconds of [start, end].
    :param truth: the vehicles on the approach at each grid time (G,).
    :param sq_err: per sample, the summed squared error over the grid (S,).
    :param err: per sample, the summed error (estimate minus truth) over the grid (S,).
    :param estimate: the estimates (S, G), kept only when asked for (``keep_grid``).
    """

    time: np.ndarray
    truth: np.ndarray
    sq_err: np.ndarray
    err: np.ndarray
    estimate: np.ndarray | None = None

    def rmse(self) -> np.ndarray:
        """RMSE on the grid, per sample (veh); NaN on an empty grid."""
        if not len(self.time):
            return np.full(self.sq_err.shape, np.nan)
        return np.sqrt(self.sq_err / len(self.time))

    def rrmse(self) -> np.ndarray:
        """RRMSE % on the grid, per sample: 100 RMSE / mean truth over the grid (NaN if the truth is 0 throughout)."""
        mean = float(self.truth.mean()) if len(self.truth) else 0.0
        return 100.0 * self.rmse() / mean if mean > 0 else np.full(self.sq_err.shape, np.nan)

    def bias(self) -> np.ndarray:
        """Mean error on the grid, per sample (veh); NaN on an empty grid."""
        if not len(self.time):
            return np.full(self.err.shape, np.nan)
        return self.err / len(self.time)


@dataclass
class BatchResult:
    """Per-sample, per-instant results; arrays of shape (S, K), ``valid`` marks real instants.

    Entries where ``valid`` is False (a sample that ran out of probes before others) carry no
    meaning: they repeat the sample's last instant with an empty interval. ``grid`` scores the
    estimate between instants too (:class:`GridScore`).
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
    grid: GridScore | None = None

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
            **self.grid_summary(),
        }

    def grid_summary(self) -> dict:
        """Means over every sample of the grid scores (``grid_rrmse``, ``grid_rmse``, ``grid_bias``)."""
        if self.grid is None:
            return {}
        rel = self.grid.rrmse()
        rel = rel[np.isfinite(rel)]
        empty = not len(self.grid.time)
        return {"grid_rrmse": float(np.mean(rel)) if rel.size else None,
                "grid_rmse": None if empty else float(np.mean(self.grid.rmse())),
                "grid_bias": None if empty else float(np.mean(self.grid.bias())),
                "grid_step_s": float(self.grid.time[1] - self.grid.time[0]) if len(self.grid.time) > 1 else None,
                "grid_points": int(len(self.grid.time))}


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
    grid_step: float | None = GRID_STEP_S,
    grid_end: float | None = None,
    keep_grid: bool = False,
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
    :param grid_step: also score the estimate every ``grid_step`` seconds of [max(t_0, score_from),
        grid_end] (:class:`GridScore`); ``None``: only at the instants.
    :param grid_end: the grid's last time (default: ``end``).
    :param keep_grid: keep the grid estimates themselves (S x G floats), e.g. to plot them.
    """
    model = check_config(config)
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
    p_ext = probes[:, ext_order]
    cum_ent = cumulative(probes[:, ent_order])
    cum_ext = cumulative(p_ext)
    tt_ext = (trips.exit - trips.entry)[ext_order]
    cum_tt = cumulative(p_ext * tt_ext[None, :], dtype=float)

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
    base = Interval(dt=dt, arrivals=arrivals, departures=departures, tt_sum=tt_sum,
                    rho_h=measurement_rho(trips, probes, config, times, t0, rho_row))
    data = BatchData(trips=trips, config=config, t0=t0, times=times, dt=dt, ent_sorted=ent_sorted,
                     ext_sorted=ext_sorted, p_ext=p_ext, tt_ext=tt_ext, cum_ent=cum_ent, cum_ext=cum_ext,
                     ent_start=ent_start, ext_start=ext_start, i_ent=i_ent, i_ext=i_ext, ent_k=ent_k, ext_k=ext_k)
    iv = model.batch_interval(data, base)

    # 3. every interval's state-independent part at once, then the recursion over k
    pl = model.plan(config, iv, rho_row[:, None])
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

    posterior = out_t["posterior"].T
    grid = None
    if grid_step is not None:
        lo = t0 if score_from is None else max(t0, float(score_from))
        hi = t_end if grid_end is None else float(grid_end)
        grid = score_grid(data, model, iv, valid, posterior, rho_row, np.arange(lo, hi + 1e-9, float(grid_step)),
                          keep_grid)
    return BatchResult(
        time=times, interval=dt, probe_arrivals=arrivals, probe_departures=departures,
        travel_time=travel_time, prior=out_t["prior"].T, posterior=posterior,
        gain=out_t["gain"].T, variance=out_t["variance"].T, truth=truth, updated=valid & updated_all,
        rho_h=base.rho_h, valid=valid, score_from=-np.inf if score_from is None else float(score_from), grid=grid)


def score_grid(data: BatchData, model, iv: Interval, valid: np.ndarray, posterior: np.ndarray, rho_row: np.ndarray,
               grid: np.ndarray, keep: bool = False) -> GridScore:
    """The estimate at every grid time: the posterior of the sample's last instant at or before it
    (``n0`` before the first) carried forward by the model's ``predict`` over the probe arrivals
    and departures since that instant (the interval semantics of the runners: an event at an instant
    belongs to the interval it closes; before the first instant, events from t_0 on count), given the
    grid time, the instant's time (t_0 before the first) and the model's interval ``iv`` of that instant
    (each field 0 before the first).

    Computed ``GRID_ROWS`` samples at a time; each sample's valid instants are a prefix of its row.
    """
    cfg, times = data.config, data.times
    n_samples, k_max = times.shape
    truth = data.trips.truth(grid)
    n_valid = valid.sum(axis=1)
    g_ent = np.searchsorted(data.ent_sorted, grid, side="right")  # vehicles entered by each grid time
    g_ext = np.searchsorted(data.ext_sorted, grid, side="right")
    sq_err, err = np.zeros(n_samples), np.zeros(n_samples)
    estimates = np.zeros((n_samples, len(grid))) if keep else None
    for r0 in range(0, n_samples, GRID_ROWS):
        rows = slice(r0, min(r0 + GRID_ROWS, n_samples))
        t_rows = np.where(np.arange(k_max)[None, :] < n_valid[rows, None], times[rows], np.inf)
        # k: how many of the row's valid instants are at or before each grid time; column 0 is "before any"
        k = np.stack([np.searchsorted(t, grid, side="right") for t in t_rows])
        n_post = np.take_along_axis(_before(posterior[rows], float(cfg.n0)), k, axis=1)
        ent_since = np.take_along_axis(_before(data.ent_k[rows], data.ent_start[rows]), k, axis=1)
        ext_since = np.take_along_axis(_before(data.ext_k[rows], data.ext_start[rows]), k, axis=1)
        arrivals = data.cum_ent[rows][:, g_ent] - ent_since
        departures = data.cum_ext[rows][:, g_ext] - ext_since
        since = np.take_along_axis(_before(times[rows], data.t0), k, axis=1)
        est = model.predict(cfg, n_post, arrivals, departures, rho_row[rows, None], now=grid[None, :], since=since,
                            last=_at_reads(iv, rows, k))
        e = est - truth[None, :]
        sq_err[rows] = (e * e).sum(axis=1)
        err[rows] = e.sum(axis=1)
        if keep:
            estimates[rows] = est
    return GridScore(time=grid, truth=truth, sq_err=sq_err, err=err, estimate=estimates)


def _at_reads(iv: Interval, rows: slice, k: np.ndarray) -> Interval:
    """The interval fields of each read's last instant: (S, K) and (S, K, B) fields gathered at ``k`` (0 before the
    first instant), other fields as they are."""
    gathered = {}
    for f in fields(iv):
        value = getattr(iv, f.name)
        if np.ndim(value) == 2:
            value = np.take_along_axis(_before(np.asarray(value)[rows], 0.0), k, axis=1)
        elif np.ndim(value) == 3:  # a vector per instant (the last axis)
            value = np.asarray(value)[rows]
            lead = np.zeros((value.shape[0], 1, value.shape[2]))
            value = np.take_along_axis(np.concatenate([lead, value], axis=1), k[..., None], axis=1)
        gathered[f.name] = value
    return type(iv)(**gathered)


def _before(values: np.ndarray, first: float | np.ndarray) -> np.ndarray:
    """``values`` (rows, K) with a leading column ``first`` (a scalar or one per row)."""
    lead = np.broadcast_to(np.asarray(first, dtype=float).reshape(-1, 1), (values.shape[0], 1))
    return np.concatenate([lead, values.astype(float)], axis=1)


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


def measurement_rho(trips: Trips, probes: np.ndarray, config: FilterConfig, times: np.ndarray, t0: float,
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
    cum_probe = cumulative(probes[:, order])
    i0 = np.searchsorted(loop_sorted, t0, side="left")
    idx = np.searchsorted(loop_sorted, times, side="right")
    passed = np.diff(idx, axis=1, prepend=np.full((times.shape[0], 1), i0))
    probe_k = np.take_along_axis(cum_probe, idx, axis=1)
    probe_passed = np.diff(probe_k, axis=1, prepend=cum_probe[:, i0][:, None])
    share = probe_passed / np.maximum(passed, 1)
    return forward_fill(share, passed > 0, rho_row)
