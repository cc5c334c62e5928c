"""One lane of a stretch as two cumulative curves: the arrivals ``a`` and the departures ``d``.

Vehicles on one lane keep their order (no overtaking in a lane), so each has an index, its place in
the lane's arrival order, and the count on the lane is ``N(t) = a(t) - d(t)``, with ``a(t)`` the index
of the last vehicle that entered and ``d(t)`` that of the last that crossed the stop bar. Probes are
vehicles whose index the filter keeps (``n_i``, set to ``a`` when the probe enters); their reports pin
the curves down (see :class:`LaneCurves`):

- a probe ``i`` at distance ``x_i`` standing in the queue (speed below ``STOPPED_MPS``) on red has
  ``round(x_i / s_j)`` vehicles ahead of it (``s_j`` the jam spacing), so ``d = n_i - 1 - round(x_i / s_j)``;
- two probes standing in the queue together had ``round((x_j - x_i) / s_j) - 1`` vehicles between
  them since they entered: that fixes the gap ``n_j - n_i - 1``, and every later index with it;
- a probe still on the lane has not crossed the stop bar: ``d <= n_i - 1``; one that crosses it sets
  ``d = n_i``;
- a probe moving at speed ``v`` keeps at least ``s_j + v tau`` to its leader (the car-following gap of a
  driver with reaction time ``tau``), and the vehicles further ahead stand at least ``s_j`` apart, so it
  has at most ``(x_i - v tau) / s_j`` vehicles ahead: ``d >= n_i - 1 - (x_i - v tau) / s_j``; near the
  stop bar at speed this is the zero-queue evidence.

Between those, the curves follow a point-queue model with the learned rates: non-probes arrive at the
rate ``mu = lambda (1 - rho)`` (every non-probe arrival is unseen; each probe adds one), and the stop bar
discharges, while green, at one vehicle per saturation headway ``h`` from a start-up lost time after
the onset, but never a vehicle that entered less than the free travel time ``T_f`` ago
(``d(t) <= a(t - T_f)``: the flow through when there is no queue). At the end of a green, a residual
queue that no probe is seen in is thinned (:meth:`LaneCurves.red`).

The measured gaps, and the queue ahead of the first probe to stand after a green that emptied the queue,
are counts of non-probes over known spans of entry times: the arrival rate learns from them
(:class:`estimation.trajectory.streaming.RateEstimate`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

STOPPED_MPS = 0.3  # a probe slower than this stands in the queue (m/s)
FOLLOW_TAU_S = 1.0  # car-following reaction time in the moving-spacing bound (s): SUMO's default tau
GAP_SIGMAS = 3.0  # a measured gap further than this many Poisson sigmas from the curve's is two queues, not one
START_WAVE_MPS = 5.0  # how fast a green's start-up wave runs upstream through a standing queue (m/s)


@dataclass
class ProbeTrack:
    """A probe on one lane.

    :param n: its index in the lane's arrival order (the arrival curve's value when it entered).
    :param entry: when it was first reported on the lane (s).
    :param distance: its last reported distance to the stop bar (m).
    :param speed: its last reported speed (m/s).
    :param stopped: whether it has stood in a queue since it entered.
    :param gap_known: whether the gap to the probe ahead of it has been measured.
    :param stop_time: the last time it stood in a queue (s).
    """

    n: float
    entry: float
    distance: float
    speed: float
    stopped: bool = False
    gap_known: bool = False
    stop_time: float = -math.inf


class LaneCurves:
    """The arrival and departure curves of one lane and the probes on it, in their order.

    :param jam_spacing_m: s_j, space per vehicle in a standing queue (m).
    :param length_m: the lane's length from the upstream observer to the stop bar (m).
    :param start_time: t_0 (s); the lane starts empty.
    :param rho: the LMP assumed (bounds the residual queue no probe is seen in, see :meth:`red`).
    :param capacity: the vehicles the lane holds at jam density (default ``length_m / jam_spacing_m``; more where
        the road widens upstream of the stop bar).
    """

    def __init__(self, jam_spacing_m: float, length_m: float, start_time: float, rho: float = 1.0,
                 capacity: float | None = None) -> None:
        self.s_j = float(jam_spacing_m)
        # the longest queue that hides a probe at least as often as not: (1 - rho)^k = 1/2
        self.unseen_queue = math.log(0.5) / math.log(1.0 - rho) if rho < 1.0 else 0.0
        self.keep = 1.0 - rho
        self.length = float(length_m)
        # vehicles the lane holds at jam density: its share of the stretch's storage, or its length over s_j
        self.capacity = self.length / self.s_j if capacity is None else float(capacity)
        self.a = 0.0  # a(t): index of the last vehicle that entered
        self.d = 0.0  # d(t): index of the last vehicle that crossed the stop bar
        self.probes: list[ProbeTrack] = []  # the probes on the lane, downstream first (ascending n)
        self._history: deque[tuple[float, float]] = deque([(float(start_time), 0.0)])  # (t, a(t)) of late seconds
        self.gaps: list[tuple[float, float]] = []  # measured (vehicles between, seconds between entries), to take
        # the reports' surprises, to take: (measured - expected vehicles, the expected unseen vehicles measured)
        self.innovations: list[tuple[float, float]] = []
        self._anchor: ProbeTrack | None = None  # the probe whose queue position pinned d last step
        self._window: float | None = None  # this red: entries after it are all still on the lane (None: unknown)
        self._red_start = -math.inf  # the start of the last red
        self._last_exit: tuple[float, float, float, float, bool] | None = None  # n, entry, exit, red before, queued
        self._d_onset = 0.0  # d at the last green onset

    # -- the arrival curve ----------------------------------------------------------------
    def arrive(self, mu_dt: float) -> None:
        """Non-probe arrivals of one step: ``a += mu dt`` (their expectation).

        :param mu_dt: expected non-probe arrivals in the step (veh).
        """
        self.a += mu_dt  # a(t) = a(t - dt) + mu dt

    def record(self, t: float, horizon_s: float) -> None:
        """Keep ``a(t)`` for the free-flow cap ``a(t - T_f)``, forgetting what is older than ``horizon_s``.

        :param t: now (s).
        :param horizon_s: how far back the cap looks (s).
        """
        self._history.append((t, self.a))
        while len(self._history) > 1 and self._history[1][0] <= t - horizon_s:
            self._history.popleft()

    def a_at(self, t: float) -> float:
        """``a`` at time ``t`` (the last kept value at or before it; the oldest kept before that)."""
        value = self._history[0][1]
        for time, a in self._history:
            if time > t:
                break
            value = a
        return value

    def shift(self, delta: float, since_n: float, since_t: float) -> None:
        """Add ``delta`` to every index from ``since_n`` on (the probes', ``a`` and the kept ``a(t)`` from
        ``since_t``): a measured gap or a vehicle that left changes the count of vehicles behind a point.

        :param delta: the change (veh).
        :param since_n: probes with an index at or above this one move.
        :param since_t: kept arrival values from this time on move.
        """
        for p in self.probes:
            if p.n >= since_n:
                p.n += delta
        self.a += delta
        self._history = deque((time, a + delta if time >= since_t else a) for time, a in self._history)

    # -- probes ---------------------------------------------------------------------------
    def add_probe(self, t: float, distance: float, speed: float, entering: bool) -> ProbeTrack:
        """A probe appeared on the lane at ``t``: one more vehicle on it, whose index is kept.

        It takes its place in the lane's order by its distance: a probe that entered behind every other is the
        newest vehicle (``n = a + 1``); one that appears between two vehicles of known index (it changed lanes,
        or came in past a probe that did) is put among the vehicles between them in proportion to the
        distances, and every vehicle behind it moves one index up.

        :param t: now (s).
        :param distance: its distance to the stop bar (m).
        :param speed: its speed (m/s).
        :param entering: whether it entered the stretch at its upstream end (else it came from another lane).
        """
        ahead = [p for p in self.probes if p.distance < distance]  # downstream of it
        behind = [p for p in self.probes if p.distance >= distance]
        if not behind and entering:
            probe = ProbeTrack(n=max(self.a, self.d) + 1.0, entry=t, distance=distance, speed=speed)  # n = a + 1
            self.a = probe.n  # the newest vehicle
        else:
            lo_n, lo_x = (ahead[-1].n, ahead[-1].distance) if ahead else (self.d, 0.0)  # the known vehicle ahead
            hi_n, hi_x = (behind[0].n, behind[0].distance) if behind else (self.a + 1.0, self.length)  # and behind
            between = max(hi_n - lo_n - 1.0, 0.0)  # vehicles between the two
            share = min(max((distance - lo_x) / max(hi_x - lo_x, 1e-9), 0.0), 1.0)  # its place between them
            probe = ProbeTrack(n=lo_n + between * share + 1.0, entry=t, distance=distance, speed=speed)
            self.shift(1.0, probe.n, t)  # every vehicle behind it moves one index up, a with them
        self.probes.append(probe)
        self.probes.sort(key=lambda p: p.n)
        return probe

    def remove_probe(self, probe: ProbeTrack, crossed: bool, t: float | None = None, h_sat: float = 2.0) -> None:
        """A probe left the lane: across the stop bar (``d = n``), or sideways (one vehicle less behind it).

        Two probes that both stood in the queue since the last red and cross in the same green were
        discharged at saturation, ``dx / h`` vehicles apart: that measures the gap between them, as two probes
        standing together do (:meth:`constrain`).

        :param probe: the probe.
        :param crossed: whether it crossed the stop bar.
        :param t: when it crossed (s); with it the gap is measured.
        :param h_sat: saturation headway h (s/veh).
        """
        self.probes.remove(probe)
        if not crossed:
            self.shift(-1.0, probe.n, probe.entry)  # the vehicles behind it move one index down
            return
        queued = probe.stop_time >= self._red_start  # it stood in this green's queue
        last = self._last_exit
        if t is not None and queued and not probe.gap_known and last is not None and last[3] == self._red_start \
                and last[4] and last[0] < probe.n:
            between = max(round((t - last[2]) / h_sat) - 1, 0)  # vehicles discharged between the two
            expected = probe.n - last[0] - 1.0
            if abs(between - expected) <= GAP_SIGMAS * math.sqrt(expected + 1.0):
                self.gaps.append((float(between), probe.entry - last[1]))
                self.innovations.append((between - expected, max(expected, 0.0)))
                self.shift(last[0] + 1.0 + between - probe.n, probe.n, probe.entry)  # n_j = n_i + 1 + gap
        self.d = probe.n  # FIFO: every vehicle up to it has left
        for q in self.probes:  # a probe it overtook (a lane change) is behind it now
            q.n = max(q.n, probe.n + 0.5)
        if t is not None:
            self._last_exit = (probe.n, probe.entry, t, self._red_start, queued)

    # -- the departure curve --------------------------------------------------------------
    def discharge(self, t: float, dt: float, green_from: float | None, h_sat: float, t_free: float) -> None:
        """The point-queue discharge of one step ending at ``t``.

        :param t: now (s).
        :param dt: the step (s).
        :param green_from: when this green's discharge starts (onset + lost time - h), or None on red.
        :param h_sat: saturation headway h (s/veh).
        :param t_free: free travel time T_f (s).
        """
        if green_from is None:
            return  # red: nothing crosses
        active = min(dt, max(t - green_from, 0.0))  # seconds of the step in which the stop bar discharges
        cap = self.a_at(t - t_free)  # nobody who entered less than T_f ago can have crossed
        self.d = max(self.d, min(self.d + active / h_sat, cap))  # d += dt / h, not past a(t - T_f)

    def red(self, t: float, t_free: float) -> None:
        """The stop bar stopped discharging at ``t``.

        A residual queue in which no probe is seen (no probe on the lane entered before ``t - T_f``) is thinned
        as a Poisson count in which no probe was drawn, by ``1 - rho`` (its posterior mean), and cut to the
        length that hides every probe at least half the time, ``ln(1/2) / ln(1 - rho)``: a point queue driven
        by an arrival rate that lags the demand would otherwise grow cycle after cycle, unseen. If the point
        queue has then emptied (``d`` at its cap), every vehicle that entered before ``t - T_f`` has left and
        none after, so the vehicles standing ahead of the first probe to queue in this red are the arrivals
        since ``t - T_f``: a count of the arrival rate (see :meth:`constrain`).

        :param t: the end of the green (s).
        :param t_free: free travel time T_f (s).
        """
        self._red_start = t
        cap = self.a_at(t - t_free)  # the vehicles that could have left by now
        if not any(p.entry <= t - t_free for p in self.probes):  # no probe is seen left over in the queue
            residual = cap - self.d  # the point queue's residual, no probe seen among it: as a Poisson count thinned
            residual = min(residual * self.keep, self.unseen_queue)  # by 1 - rho, at most the median hiding length
            self.d = max(self.d, cap - residual)  # so the residual queue is at most what hides a probe
        cleared = self.d >= cap - 0.5  # no queue left at the end of the green
        self._window = t - t_free if cleared else None

    def green(self) -> None:
        """The stop bar started discharging: the red's count of arrivals is closed."""
        self._window = None
        self._d_onset = self.d

    def constrain(self, t: float, discharging: bool) -> None:
        """Pin the departure curve to the probes' reports (see the module docstring).

        :param t: now (s).
        :param discharging: whether the stop bar is discharging now (a standing probe's queue is then
            moving off ahead of it, and its distance only bounds the vehicles ahead).
        """
        probes = self.probes
        if not probes:
            self._anchor = None
            return
        anchored = False
        anchor = None
        for i, p in enumerate(probes):
            if p.speed >= STOPPED_MPS:
                continue
            p.stopped, p.stop_time = True, t
            ahead = round(p.distance / self.s_j)  # vehicles standing ahead of it
            if i > 0 and not p.gap_known and probes[i - 1].speed < STOPPED_MPS:
                prev = probes[i - 1]
                between = max(round((p.distance - prev.distance) / self.s_j) - 1, 0)  # vehicles between the two
                expected = p.n - prev.n - 1.0  # the gap as the arrival curve has it
                if abs(between - expected) <= GAP_SIGMAS * math.sqrt(expected + 1.0):  # one queue, not two
                    self.gaps.append((float(between), p.entry - prev.entry))
                    self.innovations.append((between - expected, max(expected, 0.0)))
                    self.shift(prev.n + 1.0 + between - p.n, p.n, p.entry)  # n_j = n_i + 1 + gap
                    p.gap_known = True
            if not anchored and not discharging:
                if p is not self._anchor:  # a new anchor: the vehicles ahead of it, measured against the curves
                    self.innovations.append((self.d - (p.n - 1.0 - ahead), max(p.n - 1.0 - self.d - i, 0.0)))
                self.d = p.n - 1.0 - ahead  # d = n_i - 1 - vehicles ahead
                anchored = True
                anchor = p
                if i == 0 and self._window is not None and p.entry > self._window:
                    self.gaps.append((float(ahead), p.entry - self._window))  # arrivals since the queue emptied
                    self._window = None
        self._anchor = anchor
        low = max(p.n - 1.0 - max(p.distance - p.speed * FOLLOW_TAU_S, 0.0) / self.s_j for p in probes)
        self.d = max(self.d, low)  # a probe at speed v has at most (x - v tau) / s_j vehicles ahead
        self.d = min(self.d, probes[0].n - 1.0)  # the first probe has not crossed yet

    def count(self) -> float:
        """``N = a - d``, at least the probes on the lane and at most its jam capacity (veh)."""
        return min(max(self.a - self.d, float(len(self.probes))), self.capacity)

    def unseen(self) -> float:
        """The vehicles of :meth:`count` that no probe report pins down (veh): those behind the last probe (arrived
        since it, at the learned rate), those between two probes whose gap has not been measured, and those ahead of
        the first probe unless it stands in the queue (its distance counts them). Each span is an expected count of
        non-probes, a Poisson count given the rate: its variance is its mean (the basis of
        :meth:`estimation.trajectory.streaming.TrajectoryEstimator.variance`)."""
        probes = self.probes
        if not probes:
            return min(max(self.a - self.d, 0.0), self.capacity)
        total = max(self.a - probes[-1].n, 0.0)  # behind the last probe
        for prev, p in zip(probes, probes[1:]):
            if not p.gap_known:
                total += max(p.n - prev.n - 1.0, 0.0)  # an unmeasured gap
        first = probes[0]
        if first.speed >= STOPPED_MPS:
            total += max(first.n - 1.0 - self.d, 0.0)  # ahead of a moving first probe
        return min(total, self.capacity)

    def stop_bar(self, t: float, t_free: float, near_m: float, green_since: float | None = None) -> tuple[float, float]:
        """The vehicles standing in the lane's queue, and those moving within ``near_m`` of the stop bar, at ``t``.

        The queue takes every vehicle that, driving at the free speed ``v_f = L / T_f`` since its entry, has reached
        its back, ``q = a(t - (L - q s_j) / v_f) - d`` (solved by iteration), and on red at least every
        vehicle up to the last probe standing in it. On green the queue's front moves off in a wave that travels
        upstream at :data:`START_WAVE_MPS`: the vehicles it has reached since the onset drive, the rest stand.
        Behind the queue, the vehicles that have come within ``near_m`` of the stop bar at the free speed are
        arriving, ``a(t - (L - near_m) / v_f) - d - q``; those the wave has set moving within the zone too.

        :param t: now (the last advance, s).
        :param t_free: T_f, the free travel time over the lane (s).
        :param near_m: the zone upstream of the stop bar (m).
        :param green_since: the onset of the green under way (s), or ``None`` on red.
        """
        v_free = self.length / max(t_free, 1e-9)
        anchor = 0.0 if green_since is not None else \
            max((p.n - self.d for p in self.probes if p.speed < STOPPED_MPS), default=0.0)
        queue = max(anchor, 0.0)
        for _ in range(12):  # a contraction (by s_j / (v_f h) per step): a dozen steps settle it
            reached = self.a_at(t - max(self.length - queue * self.s_j, 0.0) / v_free) - self.d
            last, queue = queue, min(max(anchor, reached, 0.0), self.capacity)
            if abs(queue - last) < 0.05:
                break
        moving = 0.0
        if green_since is not None:  # the start wave has set moving the queue's first vehicles since the onset
            started = max(t - green_since, 0.0) * START_WAVE_MPS / self.s_j - (self.d - self._d_onset)
            moving = min(max(started, 0.0), queue)
        standing = queue - moving
        near = self.a_at(t - max(self.length - near_m, 0.0) / v_free) - self.d - queue  # behind the queue
        zone = near_m / self.s_j
        arriving = min(max(near, 0.0), max(zone - queue, 0.0)) + min(moving, zone)
        return standing, arriving
