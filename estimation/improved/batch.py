"""The improved model's interval fields for many probe samples at once (the batch runner's side;
:mod:`estimation.improved.streaming` builds the same fields event by event).

Everything is an (S, K) array: S probe samples, K instants. Counting is exact, as in
:mod:`estimation.batch`: cumulative probe counts along the vehicles sorted by entry or by exit
time, gathered where the instants fall.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from estimation.counting import cumulative
from estimation.improved.measurements import (
    PROFILE_BINS,
    QUEUE_DELAY_HEADWAYS,
    QUEUE_LATE_SLOTS,
    QUEUE_PAIR_FROM_HEADWAYS,
    QUEUE_PAIR_HEADWAYS,
    ImprovedInterval,
    bin_of,
    bin_start,
    follows_signal,
    profile_rates,
    queue_share,
    queue_slot,
)
from estimation.kalman import Interval, safe_div

if TYPE_CHECKING:
    from estimation.counting import BatchData


def improved_interval(data: BatchData, base: Interval) -> ImprovedInterval:
    """The improved model's fields for every sample and instant of a batch run.

    :param data: the batch run's sorted vehicles, cumulative counts and instants.
    :param base: the paper's aggregates, (S, K) arrays.
    """
    cfg, times, t0 = data.config, data.times, data.t0
    n_samples = times.shape[0]
    out = {f.name: getattr(base, f.name) for f in fields(Interval)}
    out["on_approach"] = ((data.ent_k - data.ent_start[:, None]) - (data.ext_k - data.ext_start[:, None])).astype(float)

    def count(t: np.ndarray) -> np.ndarray:
        return np.take_along_axis(data.cum_ent, np.searchsorted(data.ent_sorted, t, side="right"), axis=1)

    if cfg.cycle_s is not None:
        lo = np.maximum(times - cfg.cycle_s * np.maximum(1, np.ceil(data.dt / cfg.cycle_s)), t0)
        ext_lo = np.take_along_axis(data.cum_ext, np.searchsorted(data.ext_sorted, lo, side="right"), axis=1)
        out["window_flow"] = safe_div(data.ent_k - count(lo) + data.ext_k - ext_lo, times - lo)
    cum_tt2 = cumulative(data.p_ext * (data.tt_ext ** 2)[None, :], dtype=float)
    tt2_start = cum_tt2[:, np.searchsorted(data.ext_sorted, t0, side="left")]
    out["tt_sq_sum"] = np.diff(np.take_along_axis(cum_tt2, data.i_ext, axis=1), axis=1, prepend=tt2_start[:, None])
    ent_by_ext = data.trips.entry[np.argsort(data.trips.exit, kind="stable")]
    latest = np.concatenate(
        [np.full((n_samples, 1), -np.inf),
         np.maximum.accumulate(np.where(data.p_ext & (data.ext_sorted >= t0)[None, :], ent_by_ext[None, :], -np.inf),
                               axis=1)],
        axis=1)
    last_entry = np.take_along_axis(latest, data.i_ext, axis=1)
    seen = np.isfinite(last_entry)
    e_star = np.where(seen, last_entry, times)
    hist = np.zeros(times.shape)
    hist_sq = np.zeros(times.shape)
    cycles = np.zeros(times.shape)
    for j in range(1, cfg.profile_cycles + 1):
        lo, hi = e_star - j * cfg.period, times - j * cfg.period
        inside = seen & (lo >= t0)
        if not inside.any():
            break
        c_j = np.where(inside, count(hi) - count(lo), 0.0)
        hist += c_j
        hist_sq += c_j * c_j
        cycles += inside
    out.update(hist_arrivals=hist, hist_sq=hist_sq, hist_cycles=cycles)
    # follow_signal: the arrival profile, the headway and the fastest probe's travel time
    if follows_signal(cfg):
        out["arrival_profile"] = arrival_profile(data, count)
    out["headway"] = np.full(times.shape, float(cfg.sat_headway_s))
    fastest = np.minimum.accumulate(np.where(data.p_ext & (data.ext_sorted >= t0)[None, :], data.tt_ext[None, :], np.inf),
                                    axis=1)
    fastest = np.take_along_axis(np.concatenate([np.full((n_samples, 1), np.inf), fastest], axis=1), data.i_ext, axis=1)
    out["free_flow"] = np.where(np.isfinite(fastest), fastest, 0.0)
    if "queue" in cfg.features and cfg.cycle_s is not None and cfg.green_s is not None \
            and data.trips.middle is not None:
        out.update(queue_fields(data))
    return ImprovedInterval(**out)


def arrival_profile(data: BatchData, count) -> np.ndarray:
    """``follow_signal``'s probe arrival rate per phase bin (S, K, B): the probe entries of each bin of the K cycles
    before the bin holding t_k (only bins that start at or after t_0), over the time they cover.

    :param count: probes entered by each time, for (S, .) arrays of times.
    """
    cfg, times, t0 = data.config, data.times, data.t0
    n_bins, k_cyc = PROFILE_BINS, cfg.profile_cycles
    first = bin_of(t0, cfg) + 1  # the first bin that starts at or after t_0
    i_k = np.vectorize(lambda t: bin_of(t, cfg), otypes=[np.int64])(times)
    last = int(i_k.max()) if times.size else first
    bounds = bin_start(np.arange(first, max(last, first) + 1, dtype=float), cfg)
    per_bin = np.diff(count(np.broadcast_to(bounds, (times.shape[0], bounds.size))), axis=1)  # (S, bins), bin first + j
    # cum[:, j]: bin j's count plus those of the bins one, two, ... cycles before it
    cum = np.zeros(per_bin.shape)
    for r in range(n_bins):
        cum[:, r::n_bins] = np.cumsum(per_bin[:, r::n_bins], axis=1)
    cum = np.concatenate([np.zeros((cum.shape[0], 1)), cum], axis=1)  # column 0: before the first bin
    out = np.zeros(times.shape + (n_bins,))
    for d in range(1, n_bins + 1):
        j = i_k - d - first  # local index of the bin d before t_k's
        ok = j >= 0
        total = np.take_along_axis(cum, np.where(ok, j + 1, 0), axis=1) \
            - np.take_along_axis(cum, np.where(ok & (j - k_cyc * n_bins >= 0), j - k_cyc * n_bins + 1, 0), axis=1)
        cycles = np.where(ok, np.minimum(k_cyc, j // n_bins + 1), 0)
        np.put_along_axis(out, ((i_k - d) % n_bins)[..., None], profile_rates(total, cycles, cfg)[..., None], axis=2)
    return out


@dataclass
class QueuedProbes:
    """Each probe's part in the ``queue`` measurement, fixed when it leaves, along the exit order (S, V).

    :param green: index of the green (cycle) each vehicle left in.
    :param offset: its exit time after that green's onset (s).
    :param seen: a probe that left at or after t_0.
    :param queued: a probe that left in the queue's saturated discharge.
    :param slot: its discharge slot.
    :param late: a queued probe that left in one of its green's last slots.
    :param last: index of the last probe to leave, up to and including each vehicle (-1: none), (S, V + 1).
    :param headway: the running saturation headway, (S, V + 1).
    :param slots: the running slots per green (the largest slot used, plus one), (S, V + 1).
    """

    green: np.ndarray
    offset: np.ndarray
    seen: np.ndarray
    queued: np.ndarray
    slot: np.ndarray
    late: np.ndarray
    last: np.ndarray
    headway: np.ndarray
    slots: np.ndarray


def queued_probes(data: BatchData) -> QueuedProbes:
    """Every probe's flags: a free-flow time from the probes that left before and with it, its green,
    whether it left queued, its slot, and the headway learned from the queued pairs so far."""
    cfg, trips, ext_sorted, p_ext = data.config, data.trips, data.ext_sorted, data.p_ext
    n_samples, n_veh = p_ext.shape
    cyc, g0, green, h = float(cfg.cycle_s), float(cfg.green_start_s), float(cfg.green_s), float(cfg.sat_headway_s)
    order = np.argsort(trips.exit, kind="stable")
    ent = trips.entry[order]
    mid = trips.middle[order]
    c_v = np.floor((ext_sorted - g0) / cyc)
    off_v = ext_sorted - g0 - c_v * cyc
    in_green = off_v < green
    seen = p_ext & (ext_sorted >= data.t0)[None, :]
    free_flow = np.minimum.accumulate(np.where(seen, 2.0 * (mid - ent)[None, :], np.inf), axis=1)
    queued = seen & in_green[None, :] & ((ext_sorted - ent)[None, :] - free_flow > QUEUE_DELAY_HEADWAYS * h)
    pad = np.full((n_samples, 1), -1.0)
    last = np.concatenate([pad, np.maximum.accumulate(np.where(seen, np.arange(n_veh, dtype=float)[None, :], -1.0),
                                                      axis=1)], axis=1)
    # the headway: the prior h, or learned from consecutive queued probes leaving in one green
    h_num = np.zeros((n_samples, n_veh + 1))
    h_den = np.zeros((n_samples, n_veh + 1))
    if "learn_headway" in cfg.features:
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
    return QueuedProbes(green=c_v, offset=off_v, seen=seen, queued=queued, slot=slot_v, late=late, last=last,
                        headway=h_run, slots=slots_run)


def queue_fields(data: BatchData) -> dict[str, np.ndarray]:
    """The ``queue`` measurement's fields (see :class:`ImprovedInterval`).

    The instants gather running minima and maxima along the exit order (:func:`queued_probes`), and the
    previous greens' queued probes are found by one sorted search per cycle j.
    """
    cfg, trips, times, t0 = data.config, data.trips, data.times, data.t0
    n_samples, n_veh = data.p_ext.shape
    cyc, g0, green = float(cfg.cycle_s), float(cfg.green_start_s), float(cfg.green_s)
    qp = queued_probes(data)
    c_v, slot_v = qp.green, qp.slot
    n_slots = np.take_along_axis(qp.slots, data.i_ext, axis=1)
    h_k = np.take_along_axis(qp.headway, data.i_ext, axis=1)
    last_k = np.take_along_axis(qp.last, data.i_ext, axis=1).astype(np.int64)
    has_last = last_k >= 0
    li = np.maximum(last_k, 0)
    c_t = np.floor((times - g0) / cyc)
    off_t = times - g0 - c_t * cyc
    now = has_last & np.take_along_axis(qp.queued, li, axis=1) & (c_v[li] == c_t) & (off_t < green)
    left = np.maximum(n_slots - 1.0 - queue_slot(off_t, h_k), 0.0)

    # queued probes grouped by (sample, green), sorted by entry within a group
    ent = trips.entry[np.argsort(trips.exit, kind="stable")]
    c_min = float(c_v.min()) if n_veh else 0.0
    n_greens = int(c_v.max() - c_min) + 1 if n_veh else 1
    # exact integer keys: (group, rank of the entry time among all entry times)
    uniq = np.unique(trips.entry)
    span = np.int64(uniq.shape[0] + 1)
    rows, cols = np.nonzero(qp.queued)
    group = rows * n_greens + (c_v[cols] - c_min).astype(np.int64)
    key = group * span + np.searchsorted(uniq, ent[cols], side="right")
    sort = np.argsort(key, kind="stable")
    key, group, q_ent, q_slot = key[sort], group[sort], ent[cols][sort], slot_v[rows, cols][sort]
    late_any = np.zeros(n_samples * n_greens, dtype=bool)
    late_r, late_c = np.nonzero(qp.late)
    late_any[late_r * n_greens + (c_v[late_c] - c_min).astype(np.int64)] = True

    # the history sums only where the measurement applies: a shrinking flat subset of the instants
    sel = np.flatnonzero(now.ravel())
    t_sel, c_sel, h_sel = times.ravel()[sel], c_t.ravel()[sel], h_k.ravel()[sel]
    smp_sel, slots_sel = sel // times.shape[1], n_slots.ravel()[sel]
    acc = np.zeros((5, sel.shape[0]))  # hist, hist_sq, cycles, greens, late
    n_keys = key.shape[0]
    for j in range(2, cfg.profile_cycles + 2):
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
        z = queue_share(u, q_ent[prev], q_slot[prev], has_prev, q_ent[nxt], q_slot[nxt], has_next, slots_sel[live],
                        h_sel[live])
        use = in_range & (has_prev | has_next)
        acc[0, live] += np.where(use, z, 0.0)
        acc[1, live] += np.where(use, z * z, 0.0)
        acc[2, live] += use
    hist, hist_sq, cycles, greens, late_n = (np.zeros(times.shape) for _ in range(5))
    for arr, row in zip((hist, hist_sq, cycles, greens, late_n), acc):
        arr.ravel()[sel] = row
    return {"headway": h_k, "queue_now": now.astype(float), "queue_left": left, "queue_hist": hist, "queue_sq": hist_sq,
            "queue_cycles": cycles, "queue_greens": greens, "queue_late": late_n}
