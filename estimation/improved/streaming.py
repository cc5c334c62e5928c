"""The improved model's state in the streaming estimator: what it keeps of the probe events
to build each interval's :class:`ImprovedInterval` (the batch runner builds the same fields
for many probe samples at once, in :mod:`estimation.improved.batch`)."""

from __future__ import annotations

import math
from bisect import bisect_right, insort
from collections import deque
from dataclasses import fields
from typing import TYPE_CHECKING

import numpy as np

from estimation.improved.measurements import (
    PROFILE_BINS,
    QUEUE_DELAY_HEADWAYS,
    QUEUE_LATE_SLOTS,
    QUEUE_PAIR_FROM_HEADWAYS,
    QUEUE_PAIR_HEADWAYS,
    ImprovedInterval,
    bin_of,
    follows_signal,
    profile_rates,
    queue_share,
    queue_slot,
)
from estimation.kalman import Interval

if TYPE_CHECKING:
    from estimation.config import FilterConfig


class ImprovedStream:
    """Probe entry and exit times of the last signal cycles, and the queue measurement's probes.

    :param config: the filter configuration.
    :param start_time: t_0 (s).
    """

    def __init__(self, config: FilterConfig, start_time: float) -> None:
        self.config = config
        self.start_time = float(start_time)
        self._window: deque[float] = deque()  # probe entry and exit times inside the last cycles
        self._track_window = config.cycle_s is not None
        self._entries: list[float] = []  # probe entries of the last cycles, sorted
        self._tt_sq_total = 0.0
        self._tt_sq_at_boundary = 0.0
        self._max_exited_entry = -math.inf
        self._fastest = math.inf  # follow_signal: the fastest travel time of a probe that left
        self._profile = follows_signal(config)  # ... and the probe entries by global phase bin
        self._first_bin = bin_of(self.start_time, config) + 1 if self._profile else 0
        self._bins: dict[int, int] = {}
        # the queue measurement: queued probes of the last greens, by green, as sorted (entry, slot)
        self._queue = "queue" in config.features and config.cycle_s is not None and config.green_s is not None
        self._q_free = math.inf  # free-flow time: twice the fastest probe time to the middle observer
        self._q_slots = 0.0  # slots of a green: the largest slot a probe used, plus one
        self._q_last: tuple[float, bool] | None = None  # the last probe to leave: its green, queued or not
        self._q_greens: dict[float, list[tuple[float, float]]] = {}
        self._q_late: set[float] = set()
        self._q_prev: tuple[float, float, float, bool] | None = None  # last probe to leave: exit, green, offset, queued
        self._q_num = 0.0  # learn_headway: summed exit gaps of queued pairs, and the vehicles they span
        self._q_den = 0.0

    # -- events ---------------------------------------------------------------------------
    def entered(self, t: float) -> None:
        """A probe passed the upstream observer at ``t``."""
        if self._track_window:
            self._window.append(t)
        self._entries.append(t)
        if self._profile:
            i = bin_of(t, self.config)
            self._bins[i] = self._bins.get(i, 0) + 1

    def exited(self, t: float, entry: float, middle: float | None) -> None:
        """A probe that entered at ``entry`` (and passed the middle at ``middle``, if known) crossed the stop bar at ``t``."""
        if self._queue:
            self._queue_exit(t, entry, middle)
        self._tt_sq_total += (t - entry) ** 2
        self._max_exited_entry = max(self._max_exited_entry, entry)
        self._fastest = min(self._fastest, t - entry)
        if self._track_window:
            self._window.append(t)

    @property
    def headway(self) -> float:
        """The ``queue`` measurement's saturation headway (s): learned from queued probe pairs, else the prior."""
        return self._q_num / self._q_den if self._q_den > 0 else float(self.config.sat_headway_s)

    def _queue_exit(self, t: float, entry: float, middle: float | None) -> None:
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
        h = self.headway
        slot = float(queue_slot(off, h))
        if in_green:
            self._q_slots = max(self._q_slots, slot + 1.0)
        if queued:
            insort(self._q_greens.setdefault(c, []), (entry, slot))
            if off >= cfg.green_s - (QUEUE_LATE_SLOTS + 1) * h:
                self._q_late.add(c)
        self._q_last = (c, queued)

    # -- instants -------------------------------------------------------------------------
    def interval(self, base: Interval, t_k: float, last_boundary: float, on_approach: int) -> ImprovedInterval:
        """The interval ending at ``t_k``: the paper's aggregates ``base`` and the improved model's.

        :param base: the paper's aggregates of (``last_boundary``, t_k].
        :param t_k: the instant.
        :param last_boundary: t_{k-1}.
        :param on_approach: probes on the approach at t_k.
        """
        cfg = self.config
        iv = ImprovedInterval(**{f.name: getattr(base, f.name) for f in fields(Interval)},
                              on_approach=float(on_approach),
                              window_flow=self._window_flow(t_k, last_boundary) if self._track_window else 0.0)
        iv.tt_sq_sum = self._tt_sq_total - self._tt_sq_at_boundary
        seen = math.isfinite(self._max_exited_entry)
        e_star = self._max_exited_entry if seen else t_k
        hist, hist_sq, cycles = 0.0, 0.0, 0.0
        for j in range(1, cfg.profile_cycles + 1):
            lo, hi = e_star - j * cfg.period, t_k - j * cfg.period
            if seen and lo >= self.start_time:
                c_j = float(bisect_right(self._entries, hi) - bisect_right(self._entries, lo))
                hist += c_j
                hist_sq += c_j * c_j
                cycles += 1
        iv.hist_arrivals, iv.hist_cycles, iv.hist_sq = hist, cycles, hist_sq
        if self._profile:
            iv.arrival_profile = self._arrival_profile(t_k)
        iv.headway = self.headway
        iv.free_flow = self._fastest if math.isfinite(self._fastest) else 0.0
        # later stretches start after e* - K C (e* never decreases): older entries are not needed
        if seen:
            del self._entries[: bisect_right(self._entries, e_star - cfg.profile_cycles * cfg.period)]
        self._tt_sq_at_boundary = self._tt_sq_total
        if self._queue:
            self._queue_fields(iv, t_k)
        return iv

    def _arrival_profile(self, t_k: float) -> np.ndarray:
        """The probe arrival rate per phase bin over the K cycles before the bin holding t_k (as the batch's)."""
        cfg, n_bins, k_cyc = self.config, PROFILE_BINS, self.config.profile_cycles
        i_k = bin_of(t_k, cfg)
        out = np.zeros(n_bins)
        for d in range(1, n_bins + 1):
            i = i_k - d
            j = i - self._first_bin
            total = sum(self._bins.get(i - c * n_bins, 0) for c in range(k_cyc) if j - c * n_bins >= 0)
            cycles = min(k_cyc, j // n_bins + 1) if j >= 0 else 0
            out[i % n_bins] = profile_rates(float(total), cycles, cfg)
        for i in [i for i in self._bins if i < i_k - (k_cyc + 1) * n_bins]:  # never looked at again
            del self._bins[i]
        return out

    def _window_flow(self, t_k: float, last_boundary: float) -> float:
        cycle = self.config.cycle_s
        lo = max(t_k - cycle * max(1, math.ceil((t_k - last_boundary) / cycle)), self.start_time)
        count = sum(1 for e in self._window if lo < e <= t_k)
        # a later window starts at or after t_k - cycle: older events are never needed again
        while self._window and self._window[0] <= t_k - cycle:
            self._window.popleft()
        return count / (t_k - lo) if t_k > lo else 0.0

    def _queue_fields(self, iv: ImprovedInterval, t_k: float) -> None:
        cfg = self.config
        cyc, h = float(cfg.cycle_s), self.headway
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
