"""The estimator fed probe events as they happen (used by the Gymnasium environment).

It sees probe events only: a probe entering the approach, a probe crossing the stop bar
(with its entry time), and in fusion mode the counts of one loop detector. Feed events in
non-decreasing time order and call :meth:`StreamingEstimator.advance` with the current
time once every event up to it has been fed; updates fall due there, so that an event at
exactly an interval's end still belongs to that interval, as in the batch estimator. The
first interval is [t_0, t_1]: events at ``start_time`` itself count.
"""

from __future__ import annotations

import math
from bisect import bisect_right, insort
from collections import deque
from dataclasses import dataclass

from estimation.config import FilterConfig
from estimation.kalman import Interval, propagate, step


@dataclass(frozen=True)
class UpdateRecord:
    """One estimation instant t_k."""

    time: float
    interval: float
    probe_arrivals: int
    probe_departures: int
    travel_time: float
    prior: float
    posterior: float
    gain: float
    variance: float
    rho_h: float
    updated: bool


class StreamingEstimator:
    """Streaming Kalman-filter count estimate for one approach.

    :param config: the filter configuration (model, rho, n, interval, ...).
    :param start_time: t_0, the time the estimation starts (s).
    """

    def __init__(self, config: FilterConfig, start_time: float = 0.0) -> None:
        self.config = config
        self.start_time = float(start_time)
        self.n_post = float(config.n0)
        self.p_post = float(config.p0)
        self.rho_h = float(config.rho)
        self.records: list[UpdateRecord] = []
        self.probes_on_approach = 0
        self._last_boundary = self.start_time
        self._last_event = -math.inf
        self._arrivals = 0
        self._departures = 0
        self._tt_total = 0.0  # cumulative travel time of every probe exit since t_0
        self._tt_at_boundary = 0.0
        self._loop_vehicles = 0
        self._loop_probes = 0
        self._pending: float | None = None  # variable interval: t_k found, not yet closed
        # probe entry and exit times inside the last cycles, kept for the improved model only
        self._window: deque[float] = deque()
        self._track_window = config.model == "improved" and config.cycle_s is not None
        self._improved = config.model == "improved"
        self._entries: list[float] = []  # probe entries of the last cycles (improved), sorted
        self._tt_sq_total = 0.0
        self._tt_sq_at_boundary = 0.0
        self._max_exited_entry = -math.inf
        self._k = 0
        # the queue measurement: queued probes of the last greens, by green, as sorted (entry, slot)
        self._queue = (self._improved and "queue" in config.features and config.cycle_s is not None
                       and config.green_s is not None)
        self._q_free = math.inf  # free-flow time: twice the fastest probe time to the middle observer
        self._q_slots = 0.0  # slots of a green: the largest slot a probe used, plus one
        self._q_last: tuple[float, bool] | None = None  # the last probe to leave: its green, queued or not
        self._q_greens: dict[float, list[tuple[float, float]]] = {}
        self._q_late: set[float] = set()
        self._q_prev: tuple[float, float, float, bool] | None = None  # last probe to leave: exit, green, offset, queued
        self._q_num = 0.0  # learn_headway: summed exit gaps of queued pairs, and the vehicles they span
        self._q_den = 0.0

    # -- events ---------------------------------------------------------------------------
    def _check_time(self, t: float) -> None:
        if t < self._last_event:
            raise ValueError(f"events must come in time order: {t} after {self._last_event}")
        if t < self._last_boundary or (t == self._last_boundary and self.records):
            raise ValueError(f"event at {t} is not after the last estimation instant {self._last_boundary}")
        self._close_before(t)
        self._last_event = t

    def probe_entered(self, t: float) -> None:
        """A probe passed the approach's upstream observer at time ``t`` (``>= start_time``)."""
        t = float(t)
        self._check_time(t)
        self._arrivals += 1
        self.probes_on_approach += 1
        if self._track_window:
            self._window.append(t)
        if self._improved:
            self._entries.append(t)

    def probe_exited(self, t: float, entry_time: float, middle_time: float | None = None) -> None:
        """A probe crossed the stop bar at time ``t``, having entered at ``entry_time``; ``middle_time``, when
        the approach reports it, is when it passed the middle observer (the improved ``queue`` measurement
        needs it to tell queued probes)."""
        t = float(t)
        self._check_time(t)
        if self._queue:
            self._queue_exit(t, float(entry_time), middle_time)
        self._departures += 1
        self.probes_on_approach -= 1
        self._tt_total += t - float(entry_time)
        if self._improved:
            self._tt_sq_total += (t - float(entry_time)) ** 2
            self._max_exited_entry = max(self._max_exited_entry, float(entry_time))
        if self._track_window:
            self._window.append(t)
        if self.config.variable and self._pending is None and self._departures >= self.config.sample_size:
            self._pending = t

    def _headway(self) -> float:
        return self._q_num / self._q_den if self._q_den > 0 else float(self.config.sat_headway_s)

    def _queue_exit(self, t: float, entry: float, middle: float | None) -> None:
        from estimation.improved import (QUEUE_DELAY_HEADWAYS, QUEUE_LATE_SLOTS, QUEUE_PAIR_FROM_HEADWAYS,
                                         QUEUE_PAIR_HEADWAYS, queue_slot)

        cfg = self.config
        cyc, h0 = float(cfg.cycle_s), float(cfg.sat_headway_s)
        if middle is not None:
            self._q_free = min(self._q_free, 2.0 * (float(middle) - entry))
        c = math.floor((t - cfg.green_start_s) / cyc)
        off = t - cfg.green_start_s - c * cyc
        in_green = off < cfg.green_s
        queued = in_green and (t - entry) - self._q_free > QUEUE_DELAY_HEADWAYS * h0
        if "learn_headway" in cfg.features and queued and self._q_prev is not None:
            x_p, c_p, off_p, queued_p = self._q_prev
            dx = t - x_p
            if queued_p and c_p == c and off_p >= QUEUE_PAIR_FROM_HEADWAYS * h0 and 0 < dx <= QUEUE_PAIR_HEADWAYS * h0:
                self._q_num += dx
                self._q_den += math.floor(dx / h0 + 0.5)
        self._q_prev = (t, c, off, queued)
        h = self._headway()
        slot = float(queue_slot(off, h))
        if in_green:
            self._q_slots = max(self._q_slots, slot + 1.0)
        if queued:
            insort(self._q_greens.setdefault(c, []), (entry, slot))
            if off >= cfg.green_s - (QUEUE_LATE_SLOTS + 1) * h:
                self._q_late.add(c)
        self._q_last = (c, queued)

    def _queue_fields(self, iv: Interval, t_k: float) -> None:
        from estimation.improved import queue_share, queue_slot

        cfg = self.config
        cyc, h = float(cfg.cycle_s), self._headway()
        c_t = math.floor((t_k - cfg.green_start_s) / cyc)
        off_t = t_k - cfg.green_start_s - c_t * cyc
        now = self._q_last is not None and self._q_last[1] and self._q_last[0] == c_t and off_t < cfg.green_s
        iv.queue_now = 1.0 if now else 0.0
        iv.queue_left = max(self._q_slots - 1.0 - float(queue_slot(off_t, h)), 0.0)
        hist, hist_sq, cycles, greens, late = 0.0, 0.0, 0.0, 0.0, 0.0
        for j in range(2, cfg.profile_cycles + 2):
            u = t_k - j * cyc
            if not (now and u >= self.start_time):
                break
            green = self._q_greens.get(c_t + 1 - j, [])
            pos = bisect_right(green, (u, math.inf))
            has_prev, has_next = pos >= 1, pos < len(green)
            if has_prev or has_next:
                e_p, s_p = green[pos - 1] if has_prev else (0.0, 0.0)
                e_n, s_n = green[pos] if has_next else (0.0, 0.0)
                z = float(queue_share(u, e_p, s_p, has_prev, e_n, s_n, has_next, self._q_slots, h))
                hist += z
                hist_sq += z * z
                cycles += 1.0
            greens += 1.0
            late += 1.0 if (c_t + 1 - j) in self._q_late else 0.0
        iv.queue_hist, iv.queue_sq, iv.queue_cycles, iv.queue_greens, iv.queue_late = hist, hist_sq, cycles, greens, late
        # greens before c_t - K are never looked at again
        for c in [c for c in self._q_greens if c < c_t - cfg.profile_cycles - 1]:
            del self._q_greens[c]
        self._q_late = {c for c in self._q_late if c >= c_t - cfg.profile_cycles - 1}

    def loop_passed(self, t: float, vehicles: int, probes: int) -> None:
        """Fusion mode: ``vehicles`` vehicles, ``probes`` of them probes, passed the loop at ``t``."""
        t = float(t)
        self._check_time(t)
        self._loop_vehicles += int(vehicles)
        self._loop_probes += int(probes)

    # -- clock ----------------------------------------------------------------------------
    def advance(self, now: float) -> list[UpdateRecord]:
        """Declare every event with time <= ``now`` fed; run the updates due by then."""
        now = float(now)
        before = len(self.records)
        if self.config.variable:
            if self._pending is not None and self._pending <= now:
                self._close(self._pending)
        else:
            while self._next_fixed() <= now:
                self._close(self._next_fixed())
        return self.records[before:]

    def estimate(self) -> float:
        """The current estimate: the last posterior carried forward by the state equation."""
        return float(propagate(self.config, self.n_post, self._arrivals, self._departures))

    # -- internals ------------------------------------------------------------------------
    def _next_fixed(self) -> float:
        return self.start_time + (self._k + 1) * float(self.config.interval)

    def _close_before(self, t: float) -> None:
        """Close every interval that ends strictly before an event at ``t``."""
        if self.config.variable:
            if self._pending is not None and self._pending < t:
                self._close(self._pending)
        else:
            while self._next_fixed() < t:
                self._close(self._next_fixed())

    def _window_flow(self, t_k: float) -> float:
        cycle = self.config.cycle_s
        if cycle is None:
            return 0.0
        lo = max(t_k - cycle * max(1, math.ceil((t_k - self._last_boundary) / cycle)), self.start_time)
        count = sum(1 for e in self._window if lo < e <= t_k)
        # a later window starts at or after t_k - cycle: older events are never needed again
        while self._window and self._window[0] <= t_k - cycle:
            self._window.popleft()
        return count / (t_k - lo) if t_k > lo else 0.0

    def _close(self, t_k: float) -> None:
        cfg = self.config
        if cfg.rho_source != "fixed" and self._loop_vehicles > 0:
            self.rho_h = self._loop_probes / self._loop_vehicles
        tt_sum = self._tt_total - self._tt_at_boundary
        iv = Interval(
            dt=t_k - self._last_boundary,
            arrivals=float(self._arrivals),
            departures=float(self._departures),
            tt_sum=tt_sum,
            rho_h=self.rho_h,
            on_approach=float(self.probes_on_approach),
            window_flow=self._window_flow(t_k) if self._track_window else 0.0,
        )
        if self._improved:
            iv.tt_sq_sum = self._tt_sq_total - self._tt_sq_at_boundary
            seen = math.isfinite(self._max_exited_entry)
            e_star = self._max_exited_entry if seen else t_k
            iv.elapsed = t_k - e_star
            hist, hist_sq, cycles = 0.0, 0.0, 0.0
            for j in range(1, cfg.profile_cycles + 1):
                lo, hi = e_star - j * cfg.period, t_k - j * cfg.period
                if seen and lo >= self.start_time:
                    c_j = float(bisect_right(self._entries, hi) - bisect_right(self._entries, lo))
                    hist += c_j
                    hist_sq += c_j * c_j
                    cycles += 1
            iv.hist_arrivals, iv.hist_cycles, iv.hist_sq = hist, cycles, hist_sq
            # later stretches start after e* - K C (e* never decreases): older entries are not needed
            if seen:
                del self._entries[: bisect_right(self._entries, e_star - cfg.profile_cycles * cfg.period)]
            self._tt_sq_at_boundary = self._tt_sq_total
        if self._queue:
            self._queue_fields(iv, t_k)
        res = step(cfg, self.n_post, self.p_post, iv)
        self.n_post = float(res.posterior)
        self.p_post = float(res.variance)
        self.records.append(
            UpdateRecord(
                time=t_k,
                interval=float(iv.dt),
                probe_arrivals=self._arrivals,
                probe_departures=self._departures,
                travel_time=float(res.travel_time),
                prior=float(res.prior),
                posterior=self.n_post,
                gain=float(res.gain),
                variance=self.p_post,
                rho_h=self.rho_h,
                updated=bool(res.updated),
            )
        )
        self._last_boundary = t_k
        self._tt_at_boundary = self._tt_total
        self._arrivals = 0
        self._departures = 0
        self._loop_vehicles = 0
        self._loop_probes = 0
        self._pending = None
        self._k += 1
