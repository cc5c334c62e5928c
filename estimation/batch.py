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
from dataclasses import dataclass, field, fields

import numpy as np

from estimation.checks import InputError
from estimation.config import FilterConfig
from estimation.counting import BatchData, cumulative, cumulative_sum, first_at_or_after, forward_fill
from estimation.kalman import Interval, Plan, apply_plan
from estimation.models import Model, check_config
from estimation.trips import Trips

GRID_STEP_S = 1.0  # the time grid on which the estimate between instants is scored
GRID_ROWS = 16  # samples scored on the grid at a time (bounds the (rows, grid) arrays)


@dataclass
class GridScore:
    """The estimate scored on a time grid: what a controller reads at its decisions, between the
    filter's instants as well as at them (the last posterior carried forward by the model's state
    equation over the probe events since).

    :param time: the grid times (G,): every ``step`` seconds of [start, end].
    :param truth: the vehicles on the approach at each grid time (G,).
    :param sq_err: per sample, the summed squared error over the grid (S,).
    :param err: per sample, the summed error (estimate minus truth) over the grid (S,).
    :param estimate: the estimates (S, G), kept only when asked for (:func:`score_grid`'s ``keep``).
    """

    time: np.ndarray
    truth: np.ndarray
    sq_err: np.ndarray
    err: np.ndarray
    estimate: np.ndarray | None = None
    variance: np.ndarray | None = None  # the estimates' variances (S, G), where the runner reads them (streaming)

    def calibration(self) -> np.ndarray | None:
        """Per sample, the share (%) of grid times whose truth lies in the estimate's 95 % band (estimate +- 1.96 sd);
        ``None`` without variances."""
        if self.variance is None or self.estimate is None or not len(self.time):
            return None
        inside = np.abs(self.estimate - self.truth[None, :]) <= 1.959964 * np.sqrt(np.maximum(self.variance, 0.0)) + 1e-9
        return 100.0 * inside.mean(axis=1)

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
class BatchRun:
    """What scoring the estimate between instants reads of a batch run besides its results.

    :param data: the sorted vehicles, cumulative counts and instants the run computed.
    :param model: the model the run ran.
    :param interval: the model's interval fields of every sample and instant.
    :param rho: each sample's filter rho (S,).
    :param end: the run's last time (the grid's default end).
    """

    data: BatchData
    model: Model
    interval: Interval
    rho: np.ndarray
    end: float


@dataclass
class BatchResult:
    """Per-sample, per-instant results; arrays of shape (S, K), ``valid`` marks real instants.

    Entries where ``valid`` is False (a sample that ran out of probes before others) carry no
    meaning: they repeat the sample's last instant with an empty interval. ``grid`` scores the
    estimate between instants too (:class:`GridScore`), once a caller asks for it
    (``result.grid = score_grid(result)``); ``run`` is what that step reads.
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
    run: BatchRun | None = field(default=None, repr=False, compare=False)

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
            "variance_mean": float(self.variance[self.scored].mean()) if self.scored.any() else None,
            "calibration_pct": self.calibration(),
            **self.grid_summary(),
        }

    def calibration(self) -> float | None:
        """The share (%) of scored instants whose truth lies in the posterior's 95 % band (N+ +- 1.96 sqrt(P+))."""
        if not self.scored.any():
            return None
        err = np.abs(self.posterior - self.truth)[self.scored]
        return float(100.0 * np.mean(err <= 1.959964 * np.sqrt(np.maximum(self.variance[self.scored], 0.0)) + 1e-9))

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
) -> BatchResult:
    """Run the filter on every probe sample (the estimate between instants is a separate step: :func:`score_grid`).

    :param trips: the approach's vehicles.
    :param probes: boolean array (S, V), or (V,) for one sample: which vehicles are probes.
    :param config: the filter configuration (its ``rho`` unless ``rho`` is given).
    :param rho: per-sample filter rho, shape (S,), e.g. each sample's LMP.
    :param start: t_0 (default: earliest entry time); the first interval is [t_0, t_1], later
        ones (t_{k-1}, t_k], so a vehicle entering at t_0 is counted.
    :param end: last time a fixed interval may end (default: latest exit time).
    :param score_from: the metrics use only instants at or after this time (default: all),
        e.g. the end of a simulation's warm-up.
    :raises InputError: ``config`` fails its model's checks (before any work).
    """
    model = check_config(config)
    probes = np.atleast_2d(np.asarray(probes, dtype=bool))
    n_samples, n_veh = probes.shape
    if n_veh != len(trips):
        raise ValueError(f"probes has {n_veh} columns for {len(trips)} vehicles")
    rho_row = np.full(n_samples, float(config.rho)) if rho is None else np.broadcast_to(np.asarray(rho, dtype=float), (n_samples,)).copy()
    t0 = float(trips.entry.min()) if start is None else float(start)
    t_end = float(trips.exit.max()) if end is None else float(end)
    data, base, valid = _aggregates(trips, probes, config, t0, t_end, rho_row)
    iv = model.batch_interval(data, base)
    pl = model.plan(config, iv, rho_row[:, None])
    prior, posterior, gain, variance = _recursion(pl, valid, float(config.n0), float(config.p0))
    shape = data.times.shape
    return BatchResult(
        time=data.times, interval=data.dt, probe_arrivals=base.arrivals, probe_departures=base.departures,
        travel_time=np.broadcast_to(pl.travel_time, shape).astype(float), prior=prior, posterior=posterior,
        gain=gain, variance=variance, truth=(data.i_ent - data.i_ext).astype(float),  # entry <= t_k < exit
        updated=valid & np.broadcast_to(pl.measured, shape), rho_h=base.rho_h, valid=valid,
        score_from=-np.inf if score_from is None else float(score_from),
        run=BatchRun(data=data, model=model, interval=iv, rho=rho_row, end=t_end))


def _aggregates(trips: Trips, probes: np.ndarray, config: FilterConfig, t0: float, t_end: float,
                rho_row: np.ndarray) -> tuple[BatchData, Interval, np.ndarray]:
    """What the models read, the paper's aggregates of every interval ((S, K) arrays) and which instants are
    valid."""
    # vehicles ordered by entry and by exit; cumulative probe counts along those orders
    ent_order = np.argsort(trips.entry, kind="stable")
    ext_order = np.argsort(trips.exit, kind="stable")
    ent_sorted = trips.entry[ent_order]
    ext_sorted = trips.exit[ext_order]
    p_ext = np.take(probes, ext_order, axis=1)  # C-contiguous, as probes[:, order] is not
    cum_ent = cumulative(_in_order(probes, ent_order))
    cum_ext = cumulative(p_ext)
    tt_ext = (trips.exit - trips.entry)[ext_order]
    cum_tt = cumulative_sum(p_ext, tt_ext)

    # 1. the estimation instants t_k, shape (S, K); invalid ones repeat the last valid time
    ent_start = cum_ent[:, np.searchsorted(ent_sorted, t0, side="left")]
    ext_start = cum_ext[:, np.searchsorted(ext_sorted, t0, side="left")]
    if config.variable:
        at, valid = _variable_instants(p_ext, cum_ext, ext_sorted, ext_start, config.sample_size)
        # each instant is a vehicle's exit (a sample without an instant yet: t_0), so its searches are lookups;
        # the arrays keep the memory layouts of the searches they replace, which the metrics' sums depend on
        times = np.append(ext_sorted, t0)[at].T
        at = np.ascontiguousarray(at.T)
        i_ent = np.append(np.searchsorted(ent_sorted, ext_sorted, side="right"),
                          np.searchsorted(ent_sorted, t0, side="right"))[at]
        i_ext = np.append(np.searchsorted(ext_sorted, ext_sorted, side="right"),
                          np.searchsorted(ext_sorted, t0, side="right"))[at]
    else:
        k_max = _fixed_count(t0, t_end, float(config.interval))
        times = np.broadcast_to(t0 + np.arange(1, k_max + 1) * float(config.interval), (len(probes), k_max)).copy()
        valid = np.ones(times.shape, dtype=bool)
        i_ent = np.broadcast_to(np.searchsorted(ent_sorted, times[:1], side="right"), times.shape).copy()
        i_ext = np.broadcast_to(np.searchsorted(ext_sorted, times[:1], side="right"), times.shape).copy()

    # 2. every interval's aggregates at once, as (S, K) arrays
    ent_k = _gather_rows(cum_ent, i_ent)
    ext_k, tt_k = _gather_rows(cum_ext, i_ext), _gather_rows(cum_tt, i_ext)
    tt_start = cum_tt[:, np.searchsorted(ext_sorted, t0, side="left")]
    arrivals = np.diff(ent_k, axis=1, prepend=ent_start[:, None]).astype(float)
    departures = np.diff(ext_k, axis=1, prepend=ext_start[:, None]).astype(float)
    tt_sum = np.diff(tt_k, axis=1, prepend=tt_start[:, None])
    t_prev = np.concatenate([np.full((len(probes), 1), t0), times[:, :-1]], axis=1)
    dt = times - t_prev
    base = Interval(dt=dt, arrivals=arrivals, departures=departures, tt_sum=tt_sum,
                    rho_h=measurement_rho(trips, probes, config, times, t0, rho_row))
    data = BatchData(trips=trips, config=config, t0=t0, times=times, dt=dt, ent_sorted=ent_sorted,
                     ext_sorted=ext_sorted, p_ext=p_ext, tt_ext=tt_ext, cum_ent=cum_ent, cum_ext=cum_ext,
                     ent_start=ent_start, ext_start=ext_start, i_ent=i_ent, i_ext=i_ext, ent_k=ent_k, ext_k=ext_k)
    return data, base, valid


def _gather_rows(table: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``np.take_along_axis(table, index, axis=1)`` for a C-contiguous (S, W) ``table``, by one flat gather."""
    return np.take(table.ravel(), index + np.arange(0, table.size, table.shape[1])[:, None])


def _in_order(probes: np.ndarray, order: np.ndarray) -> np.ndarray:
    """The probe flags with the vehicles in ``order`` (the array itself when it is in that order already, as
    trips usually are by entry)."""
    return probes if np.array_equal(order, np.arange(len(order))) else np.take(probes, order, axis=1)


def _recursion(pl: Plan, valid: np.ndarray, n0: float, p0: float) -> tuple[np.ndarray, ...]:
    """The filter's recursion over the instants, all samples at once: :func:`apply_plan` of each instant's part of
    the plan ``pl`` ((S, K) arrays or scalars), the state kept where an instant is not ``valid``.

    :return: prior, posterior, gain and variance, (S, K) each.
    """
    shape = valid.shape
    k_max, n_samples = shape[1], shape[0]

    def by_k(x) -> np.ndarray:  # (S, K) -> contiguous (K, S); a scalar (R, a constant Q) is read, not copied
        return np.broadcast_to(x, shape[::-1]) if np.ndim(x) == 0 else np.ascontiguousarray(np.broadcast_to(x, shape).T)

    drift, q = by_k(pl.drift), by_k(pl.q)
    updates = [tuple(by_k(x) for x in u) for u in pl.updates]
    valid_t = np.ascontiguousarray(valid.T)
    every = valid_t.all(axis=1)  # instants valid in every sample: nothing to keep
    out: list[list[np.ndarray]] = [[], [], [], []]  # prior, posterior, gain, variance by instant
    n_post = np.full(n_samples, n0)
    p_post = np.full(n_samples, p0)
    for k in range(k_max):
        step_k = Plan(drift[k], q[k], tuple((h[k], z[k], r[k]) for h, z, r in updates), 0.0, False, pl.clip)
        prior, posterior, gain, variance = apply_plan(step_k, n_post, p_post)
        if every[k]:
            n_post, p_post = posterior, variance
        else:
            ok = valid_t[k]
            n_post = np.where(ok, posterior, n_post)
            p_post = np.where(ok, variance, p_post)
        out[0].append(prior)
        out[1].append(posterior)
        out[2].append(gain)
        out[3].append(variance)
    return tuple(_by_instant(part, shape).T for part in out)


def _by_instant(values: list, shape: tuple[int, int]) -> np.ndarray:
    """One (S,) array (or a scalar) per instant -> (K, S)."""
    if not values:
        return np.zeros(shape[::-1])
    return np.stack(values) if np.ndim(values[0]) else np.broadcast_to(np.asarray(values, dtype=float)[:, None],
                                                                       shape[::-1]).copy()


def score_grid(result: BatchResult, step: float = GRID_STEP_S, end: float | None = None,
               keep: bool = False) -> GridScore:
    """The estimate scored every ``step`` seconds of [max(t_0, ``score_from``), ``end``] (default: the run's end),
    what a controller reads at its decisions: the posterior of the sample's last instant at or before each grid
    time (``n0`` before the first) carried forward by the model's ``predict`` over the probe arrivals and departures
    since that instant (the interval semantics of the runners: an event at an instant belongs to the interval it
    closes; before the first instant, events from t_0 on count), given, for a model that reads them
    (``Model.reads_time``), the grid time, the instant's time (t_0 before the first) and the model's interval of
    that instant (each field 0 before the first).

    Each sample's valid instants are a prefix of its row, so the values of its last instant are constant over runs
    of the grid: they are repeated over those runs (``np.repeat``), ``GRID_ROWS`` samples at a time.

    :param result: a :func:`run_batch` result.
    :param step: the grid step (s).
    :param end: the grid's last time (default: the run's ``end``).
    :param keep: keep the grid estimates themselves (S x G floats), e.g. to plot them.
    """
    run = result.run
    if run is None:
        raise ValueError("score_grid scores a run_batch result: this one has no run (BatchResult.run)")
    data, cfg = run.data, run.data.config
    lo = data.t0 if not np.isfinite(result.score_from) else max(data.t0, result.score_from)
    grid = np.arange(lo, (run.end if end is None else float(end)) + 1e-9, float(step))
    g_ent = np.searchsorted(data.ent_sorted, grid, side="right")  # vehicles entered by each grid time
    g_ext = np.searchsorted(data.ext_sorted, grid, side="right")
    truth = (g_ent - g_ext).astype(float)  # data.trips.truth(grid)
    n_samples = len(result.valid)
    # how many grid times each instant's values hold: from the first grid time at or after it to the next one's
    runs = np.diff(_first_reads(data, result.valid, grid), axis=1, prepend=0, append=len(grid))  # (S, K + 1)
    reads_time = run.model.reads_time(cfg)
    # the probe counts in the smallest integer type that holds them: the passes over the grid move fewer bytes
    count = np.int16 if len(data.ent_sorted) <= np.iinfo(np.int16).max else np.int32
    cum_ent, cum_ext = data.cum_ent.astype(count), data.cum_ext.astype(count)
    # each sample's values before its first instant and at each one (S, K + 1)
    posterior = _before(result.posterior, float(cfg.n0))
    entered = _counts_before(data.ent_k.astype(count), data.ent_start)
    exited = _counts_before(data.ext_k.astype(count), data.ext_start)
    sq_err, err = np.zeros(n_samples), np.zeros(n_samples)
    estimates = np.zeros((n_samples, len(grid))) if keep else None
    for r0 in range(0, n_samples, GRID_ROWS):
        rows = slice(r0, min(r0 + GRID_ROWS, n_samples))
        reads = _Reads(runs[rows], len(grid))
        n_post = reads.of(posterior[rows])
        # the probe counts since the read's instant, as integers (what a model computes of them is exact in floats)
        arrivals = np.take(cum_ent[rows], g_ent, axis=1)
        arrivals -= reads.of(entered[rows])
        departures = np.take(cum_ext[rows], g_ext, axis=1)
        departures -= reads.of(exited[rows])
        since = last = now = None
        if reads_time:
            now, since = grid[None, :], reads.of(_before(data.times[rows], data.t0))
            last = reads.interval(run.interval, rows, data.times.shape)
        est = run.model.predict(cfg, n_post, arrivals, departures, run.rho[rows, None], now=now, since=since,
                                last=last)
        if keep:
            estimates[rows] = est
        e = _error(est, truth, n_post)
        err[rows] = e.sum(axis=1)
        sq_err[rows] = np.multiply(e, e, out=e).sum(axis=1)
    return GridScore(time=grid, truth=truth, sq_err=sq_err, err=err, estimate=estimates)


def _first_reads(data: BatchData, valid: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The first grid time at or after each valid instant, ``len(grid)`` for the others (S, K). A variable interval
    ends at a vehicle's exit, the last of its exit time's group (``i_ext - 1``), so it is looked up by vehicle; fixed
    intervals end at the same times in every sample."""
    if data.config.variable:
        by_vehicle = np.append(first_at_or_after(grid, data.ext_sorted), len(grid))
        return np.where(valid, by_vehicle[data.i_ext - 1], len(grid))
    return np.broadcast_to(first_at_or_after(grid, data.times[:1]), valid.shape)


class _Reads:
    """Values of each sample's last instant at every grid time of a block of samples: the row's values before the
    first instant and at each instant (``(rows, K + 1)``), each repeated over the grid times it holds for."""

    def __init__(self, runs: np.ndarray, n_grid: int) -> None:
        self.runs = runs.ravel()
        self.shape = (runs.shape[0], n_grid)

    def of(self, values: np.ndarray) -> np.ndarray:
        """(rows, K + 1) -> (rows, G)."""
        return np.repeat(values.ravel(), self.runs).reshape(self.shape)

    def interval(self, iv: Interval, rows: slice, shape: tuple[int, int]) -> Interval:
        """The model's interval fields at each read: (S, K) and (S, K, B) fields (0 before the first instant), other
        fields as they are."""
        read = {}
        for f in fields(iv):
            value = getattr(iv, f.name)
            if np.ndim(value) == 2:
                value = self.of(_before(np.broadcast_to(value, shape)[rows], 0.0))
            elif np.ndim(value) == 3:  # a vector per instant (the last axis)
                value = np.broadcast_to(value, shape + np.shape(value)[2:])[rows]
                lead = np.zeros((value.shape[0], 1, value.shape[2]))
                value = np.concatenate([lead, value], axis=1)
                value = np.repeat(value.reshape(-1, value.shape[2]), self.runs, axis=0).reshape(*self.shape, -1)
            read[f.name] = value
        return type(iv)(**read)


def _error(est: np.ndarray, truth: np.ndarray, n_post: np.ndarray) -> np.ndarray:
    """``est - truth``, written over ``est`` when the model made it afresh (a new float array, not ``n_post``)."""
    fresh = isinstance(est, np.ndarray) and est.dtype == np.float64 and est.base is None and est.flags.writeable \
        and est is not n_post
    return np.subtract(est, truth[None, :], out=est if fresh else None)


def _counts_before(counts: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Integer ``counts`` (rows, K) with a leading column ``first`` (one per row), in their own integer type."""
    return np.concatenate([np.asarray(first, dtype=counts.dtype)[:, None], counts], axis=1)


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


def _variable_instants(p_ext: np.ndarray, cum_ext: np.ndarray, ext_sorted: np.ndarray, ext_start: np.ndarray,
                       n: int) -> tuple[np.ndarray, np.ndarray]:
    """t_k = the n-th probe exit after t_{k-1} (ties at t_k included), per row, as the place in the exit order of
    the vehicle whose exit it is.

    All rows' probes are laid end to end in one array, each row's in exit order. If ``i`` is the index of a row's
    first probe exit after t_{k-1}, t_k is the exit of the probe at ``i + n - 1`` and the next interval starts one
    past the row's last probe exiting at that same time, so that ties count in the interval. In a row where no two
    probes exit at one time that is ``i + n``: its instants are every n-th probe exit, found at once; the rows with
    such ties walk the instants one by one (:func:`_tied_instants`).

    :param cum_ext: probes exited up to each vehicle in exit order (S, V + 1).
    :return: ``at``, each instant's place in the exit order (K, S): V (t_0) for an invalid instant before any valid
        one, else an invalid one repeats the last valid one's; and ``valid`` (S, K).
    """
    n_samples, width = p_ext.shape
    flat = np.flatnonzero(p_ext)  # row-major: each row's probes in exit order, at row * V + place
    row_end = np.cumsum(cum_ext[:, -1])
    row_start = row_end - cum_ext[:, -1]
    first = row_start + ext_start.astype(np.int64)
    k_max = int(((row_end - first) // n).max()) if n_samples else 0
    if not k_max:
        return np.zeros((0, n_samples), dtype=np.int64), np.zeros((n_samples, 0), dtype=bool)
    row_place = np.arange(n_samples) * width
    # every n-th probe exit from the first after t_0: valid while that probe is the row's
    last = first[None, :] + n * np.arange(1, k_max + 1)[:, None] - 1
    valid = last < row_end[None, :]
    place = np.take(flat, np.minimum(last, len(flat) - 1)) - row_place[None, :]
    count = valid.sum(axis=0)
    latest = np.where(count > 0, place[np.maximum(count - 1, 0), np.arange(n_samples)], width)
    at = np.where(valid, place, latest[None, :])
    tied = _rows_with_ties(cum_ext, ext_sorted)
    if tied.any():
        at[:, tied], valid[:, tied] = _tied_instants(flat, cum_ext[tied], ext_sorted, first[tied], row_start[tied],
                                                     row_end[tied], row_place[tied], n, k_max)
    return at, valid.T


def _rows_with_ties(cum_ext: np.ndarray, ext_sorted: np.ndarray) -> np.ndarray:
    """The rows two of whose probes exit at one time (S,)."""
    starts = np.flatnonzero(np.diff(ext_sorted, prepend=-np.inf) != 0)  # each exit time's group of vehicles
    ends = np.append(starts[1:], len(ext_sorted))
    shared = ends - starts > 1
    if not shared.any():
        return np.zeros(len(cum_ext), dtype=bool)
    return ((cum_ext[:, ends[shared]] - cum_ext[:, starts[shared]]) > 1).any(axis=1)


def _tied_instants(flat: np.ndarray, cum_ext: np.ndarray, ext_sorted: np.ndarray, first: np.ndarray,
                   row_start: np.ndarray, row_end: np.ndarray, row_place: np.ndarray, n: int,
                   k_max: int) -> tuple[np.ndarray, np.ndarray]:
    """The instants of some rows, one step of all of them at a time: the next interval starts at the row's start
    plus its probes that exited by t_k (``cum_ext`` of those rows at the end of the exit time's group of vehicles).

    :param flat: every row's probes, as in :func:`_variable_instants`; the other arrays are the rows'.
    :return: ``at`` (K, R) and ``valid`` (K, R), as :func:`_variable_instants` gives them.
    """
    rows, width = cum_ext.shape[0], cum_ext.shape[1] - 1
    # one past each vehicle's exit-time group, and for the place V (no instant yet) anything in range
    group_end = np.append(np.searchsorted(ext_sorted, ext_sorted, side="right"), 0)
    exited, row_offset = cum_ext.ravel(), np.arange(rows) * (width + 1)
    places, valids = [], []
    place = np.full(rows, width)
    for _ in range(k_max):
        last = first + (n - 1)
        ok = last < row_end
        place = np.where(ok, flat[np.minimum(last, len(flat) - 1)] - row_place, place)
        first = np.where(ok, row_start + exited[row_offset + group_end[place]], first)
        places.append(place)
        valids.append(ok)
    return np.stack(places), np.stack(valids)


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
    cum_probe = cumulative(np.take(probes, order, axis=1))
    i0 = np.searchsorted(loop_sorted, t0, side="left")
    idx = np.searchsorted(loop_sorted, times, side="right")
    passed = np.diff(idx, axis=1, prepend=np.full((times.shape[0], 1), i0))
    probe_k = np.take_along_axis(cum_probe, idx, axis=1)
    probe_passed = np.diff(probe_k, axis=1, prepend=cum_probe[:, i0][:, None])
    share = probe_passed / np.maximum(passed, 1)
    return forward_fill(share, passed > 0, rho_row)
