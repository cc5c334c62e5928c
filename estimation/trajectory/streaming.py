"""The trajectory model's streaming estimator: probe events and reports in, a count every second out."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Union

from estimation.adaptive import InnovationConsistency
from estimation.checks import InputError, number
from estimation.trajectory.lane import STOPPED_MPS, LaneCurves, ProbeTrack
from estimation.trajectory.profile import CycleProfile

if TYPE_CHECKING:
    from estimation.config import FilterConfig, Stretch

ArrivalRate = Union[float, Sequence[float], Callable[[float, int], float]]

COUNTS: float | None = 8.0  # the learned arrival rate forgets over about this many counted vehicles
MEMORY_MIN_S, MEMORY_MAX_S = 150.0, 2400.0  # within these time constants (s)
MEMORY_S = 600.0  # the time constant without COUNTS (s)
PRIOR_RATE = 0.05  # prior arrival rate of a lane (veh/s), worth PRIOR_S seconds of probe counts
PRIOR_S = 120.0
LOST_TIME_S = 2.0  # prior start-up lost time: onset to the first queued vehicle's crossing (s)
HEADWAY_PRIOR_PAIRS = 3.0  # the configured saturation headway counts as this many measured headways
FREE_PRIOR_PROBES = 3.0  # the free travel time length / speed limit counts as this many probes
VAR_SCALE = 1.0  # the variance's scale k over the Poisson figure times the innovation factor (tuning scenarios)
VAR_FLOOR = 0.5  # a lane's variance floor f (veh^2): the rounding of positions to vehicles
ADAPTIVE = True  # scale the variance by the reports' innovation-consistency factor (estimation.adaptive)
LEFT_NEAR_M = 15.0  # without an exit event, a probe that vanished this close to the stop bar crossed it


def check_parameters(config: FilterConfig) -> None:
    """The model's parameters beyond those ``FilterConfig`` checks itself: the headway prior ``sat_headway_s``.

    :raises InputError: one line naming the field.
    """
    number("sat_headway_s", config.sat_headway_s, 0.0, low_open=True)


class RateEstimate:
    """mu = lambda (1 - rho), the non-probe arrivals per second of one lane, learned online.

    Two observations of it, exponentially forgotten: P probes entered in W seconds (each probe stands for
    1/rho vehicles, so mu_1 = (1 - rho) P / (rho W)), and G non-probes counted (between queued probes, or
    ahead of the first probe queued after a green that emptied the queue) in E seconds of entries
    (mu_2 = G / E). Both are Poisson counts, so their inverse-variance combination is
    ``mu = (P + G) / X`` with ``X = rho W / (1 - rho) + E``.

    The memory adapts to the counts: its time constant holds about ``counts`` counted vehicles (P + G),
    within [MEMORY_MIN_S, MEMORY_MAX_S] (a busy lane follows a change of demand within minutes, a sparse one
    keeps what little it has), or is ``memory_s`` if ``counts`` is None.

    :param rho: the LMP assumed, in (0, 1].
    :param memory_s: forgetting time constant (s) without ``counts``.
    :param prior_rate: prior lambda (veh/s), counted as ``prior_s`` seconds of probe observation.
    :param prior_s: weight of the prior (s).
    :param counts: the memory in counted vehicles (None: ``memory_s``).
    """

    def __init__(self, rho: float, memory_s: float = MEMORY_S, prior_rate: float = PRIOR_RATE,
                 prior_s: float = PRIOR_S, counts: float | None = COUNTS) -> None:
        self.rho = float(rho)
        self.memory_s = float(memory_s)
        self.counts = counts
        self.w = float(prior_s)  # W: seconds observed
        self.p = prior_rate * self.rho * self.w  # P: probes entered in them (the prior's expectation)
        self.g = 0.0  # G: non-probes counted
        self.e = 0.0  # E: the seconds they were counted over

    @property
    def memory(self) -> float:
        """The forgetting time constant now (s)."""
        if self.counts is None:
            return self.memory_s
        return min(max(self.counts * self.w / max(self.p + self.g, 1e-9), MEMORY_MIN_S), MEMORY_MAX_S)

    def step(self, dt: float, probes: int) -> None:
        """One step of ``dt`` seconds in which ``probes`` probes entered the lane.

        :param dt: the step (s).
        :param probes: probes that entered in it.
        """
        k = math.exp(-dt / self.memory)  # forgetting factor of the step
        self.p = self.p * k + probes  # P <- k P + entries
        self.w = self.w * k + dt  # W <- k W + dt
        self.g *= k  # G <- k G
        self.e *= k  # E <- k E

    def gap(self, vehicles: float, seconds: float) -> None:
        """``vehicles`` non-probes entered in ``seconds`` seconds (between two probes, or after a cleared green)."""
        if seconds > 0:
            self.g += vehicles  # G += vehicles counted
            self.e += seconds  # E += their time span

    @property
    def mu(self) -> float:
        """Non-probe arrivals per second (veh/s)."""
        if self.rho >= 1.0:
            return 0.0  # every vehicle is a probe
        return (self.p + self.g) / (self.rho * self.w / (1.0 - self.rho) + self.e)  # (P + G) / X

    @property
    def lam(self) -> float:
        """lambda, every vehicle's arrivals per second (veh/s): mu / (1 - rho), or the probes' rate at rho = 1."""
        if self.rho >= 1.0:
            return self.p / self.w  # P / W
        return self.mu / (1.0 - self.rho)


class TrajectoryEstimator:
    """Vehicles on one stretch (a lane group) from probe reports: each lane's arrival and departure curves.

    Feed, every simulated second ``t``: the probe events at ``t`` (:meth:`probe_entered`,
    :meth:`probe_exited`, :meth:`probe_left`), :meth:`probe_position` for every probe on the stretch and
    :meth:`signal_changed` if the signal changed, in any order, then :meth:`advance` ``(t)``, which works
    through the second: a probe reported before and not now has left (across the stop bar if an exit event
    matches its entry time), a new one has entered (or changed lanes). :meth:`estimate` is the count after
    the last ``advance``, kept (O(1)); ``advance`` costs O(probes on the stretch + T_f).

    The model is in :mod:`estimation.trajectory.lane`; this class adds what every lane shares: the signal,
    the learned saturation headway, lost time and free travel time, and the arrival rate of each lane (or
    the true one, ``arrival_rate``, for the bound).

    :param config: the filter configuration (``rho``, the LMP assumed; ``sat_headway_s``, the headway prior).
    :param start_time: t_0 (s); the stretch starts empty.
    :param stretch: the road covered (its length, lanes and jam spacing).
    :param arrival_rate: the true arrival rate lambda per lane (veh/s), a number for every lane, one per lane,
        or ``rate(t, lane)``; default: learned from the probes.
    :param memory_counts: the learned arrival rate's memory in counted vehicles (None: ``memory_s``).
    :param memory_s: the learned arrival rate's time constant without ``memory_counts`` (s).
    :param prior_rate: prior arrival rate of a lane (veh/s).
    :param cycle_profile: spread the expected arrivals over the cycle by their learned shape
        (:class:`~estimation.trajectory.profile.CycleProfile`: platoons from an upstream signal), when
        ``config.cycle_s`` is known (the ``platoon`` model).
    :raises InputError: no stretch, or bad parameters.
    """

    def __init__(self, config: FilterConfig, start_time: float = 0.0, stretch: Stretch | None = None,
                 arrival_rate: ArrivalRate | None = None, *, memory_counts: float | None = COUNTS,
                 memory_s: float = MEMORY_S, prior_rate: float = PRIOR_RATE, cycle_profile: bool = False) -> None:
        check_parameters(config)
        if stretch is None:
            raise InputError("model 'trajectory' needs the stretch it covers (stretch=Stretch(length_m, lanes, ...))")
        if not (memory_s > 0 and prior_rate >= 0 and math.isfinite(memory_s) and math.isfinite(prior_rate)):
            raise InputError(f"memory_s must be > 0 and prior_rate >= 0, got {memory_s!r}, {prior_rate!r}")
        if memory_counts is not None and not (math.isfinite(memory_counts) and memory_counts > 0):
            raise InputError(f"memory_counts must be > 0 or None, got {memory_counts!r}")
        self.config = config
        self.stretch = stretch
        self.rho = float(config.rho)
        self.start_time = float(start_time)
        self.lanes = [LaneCurves(stretch.jam_spacing_m, stretch.length_m, self.start_time, self.rho,
                                 stretch.jam_capacity / stretch.lanes)
                      for _ in range(stretch.lanes)]
        self.rates = [RateEstimate(self.rho, memory_s, prior_rate, counts=memory_counts) for _ in range(stretch.lanes)]
        self._true_rate = self._rate_function(arrival_rate, stretch.lanes)
        # the arrivals' shape over the cycle (platoons), when asked for and the cycle is known
        self.profile = CycleProfile(float(config.cycle_s)) if cycle_profile and config.cycle_s and \
            self._true_rate is None else None
        # the signal: unknown until told, then green (discharging) or red; the onset of the green
        self.green: bool | None = None
        self._onset = self.start_time
        self._greens = 0  # greens begun
        # learned discharge: headway h from queued pairs, lost time l, free travel time T_f
        h0 = float(config.sat_headway_s)
        self._h_num = h0 * HEADWAY_PRIOR_PAIRS  # summed exit gaps of queued pairs (s)
        self._h_den = HEADWAY_PRIOR_PAIRS  # the vehicles they span
        self._lost_sum = LOST_TIME_S  # summed lost times of the probes queued at an onset (s), with the prior
        self._lost_n = 1.0
        self._free_sum = stretch.length_m / stretch.speed_limit_mps * FREE_PRIOR_PROBES
        self._free_n = FREE_PRIOR_PROBES
        self._last_queued: tuple[int, float, float] | None = None  # green, rank, exit of the last queued probe out
        self._onset_rank: dict[int, tuple[int, int]] = {}  # probe -> (green, vehicles ahead at the onset)
        # the step being fed
        self._t = self.start_time  # the last advance (or t_0)
        self._advanced = False  # whether advance(self._t) has run
        self._last_event = -math.inf
        self._reports: dict[int, tuple[float, float, int]] = {}  # probe -> (distance, speed, lane) this step
        self._exit_entries: list[float] = []
        self._lefts = 0
        self._tracks: dict[int, tuple[int, ProbeTrack]] = {}  # probe -> (lane, track)
        self._estimate = 0.0
        self._variance = VAR_FLOOR * stretch.lanes
        self.surprise = InnovationConsistency()  # how the reports' innovations compare with the variance

    @staticmethod
    def _rate_function(rate: ArrivalRate | None, lanes: int) -> Callable[[float, int], float] | None:
        if rate is None or callable(rate):
            return rate
        if isinstance(rate, (int, float)):
            values = [float(rate)] * lanes
        else:
            values = [float(r) for r in rate]
            if len(values) != lanes:
                raise InputError(f"arrival_rate needs one rate per lane ({lanes}), got {len(values)}")
        if not all(math.isfinite(v) and v >= 0 for v in values):
            raise InputError(f"arrival rates must be finite and >= 0, got {values}")
        return lambda t, lane: values[lane]

    # -- the learned discharge ------------------------------------------------------------
    @property
    def headway(self) -> float:
        """h, the saturation headway (s/veh): queued pairs' exit gaps over the vehicles between, with the prior."""
        return self._h_num / self._h_den

    @property
    def lost_time(self) -> float:
        """l, the onset to the first queued vehicle's crossing (s)."""
        return self._lost_sum / self._lost_n

    @property
    def free_time(self) -> float:
        """T_f, the mean travel time of the probes that never stood in a queue (s)."""
        return self._free_sum / self._free_n

    def mu(self, lane: int, t: float) -> float:
        """Non-probe arrivals per second on ``lane`` at ``t``: (1 - rho) lambda, lambda true or learned."""
        if self._true_rate is not None:
            return (1.0 - self.rho) * self._true_rate(t, lane)  # (1 - rho) lambda
        return self.rates[lane].mu

    # -- events ---------------------------------------------------------------------------
    def _check_time(self, t: float) -> float:
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"event times must be finite, got {t}")
        if t < self._last_event:
            raise ValueError(f"events must come in time order: {t} after {self._last_event}")
        if t < self._t or (t == self._t and self._advanced):
            raise ValueError(f"event at {t} is not after the last advance to {self._t}")
        self._last_event = t
        return t

    def probe_entered(self, t: float) -> None:
        """A probe entered the stretch at ``t``: its reports follow, and tell where it is."""
        self._check_time(t)

    def probe_exited(self, t: float, entry_time: float, middle_time: float | None = None) -> None:
        """A probe that entered at ``entry_time`` crossed the stop bar at ``t``."""
        if not math.isfinite(float(entry_time)):
            raise ValueError(f"entry times must be finite, got {entry_time}")
        self._check_time(t)
        self._exit_entries.append(float(entry_time))

    def probe_left(self, t: float) -> None:
        """A probe left the stretch at ``t`` without crossing its stop bar (it changed lane group)."""
        self._check_time(t)
        self._lefts += 1

    def loop_passed(self, t: float, vehicles: int, probes: int) -> None:
        """Loop counts: not used by this model."""
        self._check_time(t)

    def probe_position(self, t: float, probe: int, distance_m: float, speed_mps: float, lane: int = 0) -> None:
        """Probe ``probe`` is ``distance_m`` from the stop bar at ``speed_mps`` on ``lane`` at ``t``.

        :raises ValueError: a distance or speed that is negative or not finite, or a lane not on the stretch.
        """
        self._check_time(t)
        distance, speed, lane = float(distance_m), float(speed_mps), int(lane)
        if not (math.isfinite(distance) and distance >= 0 and math.isfinite(speed) and speed >= 0):
            raise ValueError(f"probe distance and speed must be finite and >= 0, got {distance_m}, {speed_mps}")
        if not 0 <= lane < len(self.lanes):
            raise ValueError(f"lane must be in 0..{len(self.lanes) - 1}, got {lane}")
        self._reports[probe] = (distance, speed, lane)

    def probe_positions(self, t: float, reports: list[tuple[int, float, float, int]]) -> None:
        """Every probe's report at ``t`` at once, ``(probe, distance_m, speed_mps, lane)`` each: the same as
        :meth:`probe_position` for each, at one time check (what the environment calls every second).

        :raises ValueError: as :meth:`probe_position`.
        """
        self._check_time(t)
        n_lanes = len(self.lanes)
        store = self._reports
        for probe, distance, speed, lane in reports:
            if not (0.0 <= distance < math.inf and 0.0 <= speed < math.inf and 0 <= lane < n_lanes):
                raise ValueError(f"probe distance and speed must be finite and >= 0 and the lane in 0..{n_lanes - 1}, "
                                 f"got {distance}, {speed}, {lane}")
            store[probe] = (float(distance), float(speed), int(lane))

    def signal_changed(self, t: float, green: bool) -> None:
        """The stop bar starts (``green``, yellow included) or stops discharging at ``t``."""
        t = self._check_time(t)
        green = bool(green)
        if not green and self.green is not False:
            for curves in self.lanes:
                curves.red(t, self.free_time)
        if green and self.green is not True:
            for curves in self.lanes:
                curves.green()
            self._onset = t
            self._greens += 1
            # the queue at the onset: each standing probe's vehicles ahead, for the headway
            self._onset_rank = {probe: (self._greens, round(x / self.stretch.jam_spacing_m))
                                for probe, (x, v, _) in self._reports.items() if v < STOPPED_MPS}
        self.green = green

    # -- the clock ------------------------------------------------------------------------
    def advance(self, now: float) -> None:
        """Every event up to ``now`` has been fed: move every lane's curves to ``now``.

        :param now: the current time (s).
        """
        now = float(now)
        if not math.isfinite(now) or now < self._t:
            raise ValueError(f"advance to {now} is before the last advance to {self._t}")
        if now == self._t and self._advanced and not self._reports:
            return
        dt = now - self._t
        shape = self.profile.factor(now) if self.profile is not None else 1.0  # the cycle's shape of the arrivals
        for lane, curves in enumerate(self.lanes):
            curves.arrive(self.mu(lane, now) * shape * dt)  # expected non-probe arrivals of the step
        self._gone(now)
        entered = self._appeared(now)
        if self.profile is not None:
            self.profile.step(now, sum(entered))
        for lane, curves in enumerate(self.lanes):
            self.rates[lane].step(dt, entered[lane])
        h, t_free = self.headway, self.free_time
        discharging = self.green is not False and now >= self._onset + self.lost_time - h
        green_from = self._onset + self.lost_time - h if self.green is not False else None
        total = variance = 0.0
        for lane, curves in enumerate(self.lanes):
            curves.discharge(now, dt, green_from, h, t_free)  # predict
            curves.constrain(now, discharging)  # update from the reports
            for vehicles, seconds in curves.gaps:
                self.rates[lane].gap(vehicles, seconds)
            curves.gaps.clear()
            for innovation, expected in curves.innovations:
                self._innovation(lane, innovation, expected)
            curves.innovations.clear()
            curves.record(now, t_free + 2.0 * max(dt, 1.0))
            total += curves.count()
            variance += self._lane_variance(lane, curves.unseen())
        self._estimate = total
        self._variance = VAR_SCALE * variance * (self.consistency if ADAPTIVE else 1.0) + VAR_FLOOR * len(self.lanes)
        self._t, self._advanced = now, True
        self._reports = {}
        self._exit_entries, self._lefts = [], 0

    def estimate(self, now: float | None = None) -> float:
        """The vehicles on the stretch after the last :meth:`advance` (veh).

        :param now: the time of the read (as :meth:`estimation.streaming.StreamingEstimator.estimate` takes it);
            the count is the one at the last ``advance``, which the environment calls every simulated second.
        """
        return self._estimate

    def variance(self, now: float | None = None) -> float:
        """The variance of :meth:`estimate` after the last :meth:`advance` (veh^2), summed over the lanes.

        A lane's vehicles that no probe report pins down (:meth:`LaneCurves.unseen`, ``U``) are non-probes expected
        at the learned rate: a Poisson count, variance ``U``, whose rate is itself learned from ``C`` counted
        vehicles (the rate's relative variance ``1 / C``), which adds ``U^2 / C``; with the true rate, nothing. Real
        arrivals are not Poisson (platoons are more regular within and burstier between; an oversaturated queue's
        point-queue discharge is off), so the Poisson part is scaled by ``s``, the reports' innovation-consistency
        factor (:attr:`consistency`, :mod:`estimation.adaptive`): each measured gap between two queued probes, and
        each new probe to pin the queue's front, is an innovation against the curves whose variance the same figure
        gives. So ``var = k s (U + U^2 / C) + f`` per lane, ``k`` (:data:`VAR_SCALE`, 1: the factor alone) and the
        floor ``f`` (:data:`VAR_FLOOR`, not scaled) chosen on the suite's tuning scenarios (replayed, seeds 500 and
        501: ``python -m train.replay``) among 1 and 1.25, 0.25 and 0.5.

        :param now: the time of the read (the variance is the one at the last ``advance``).
        """
        return self._variance

    @property
    def consistency(self) -> float:
        """The innovation-consistency factor ``s`` (:class:`estimation.adaptive.InnovationConsistency`): about 1 when
        the reports surprise the curves as much as their variance says, above when more, below when less."""
        return self.surprise.factor

    def _innovation(self, lane: int, innovation: float, expected: float) -> None:
        """A report measured ``expected`` unseen vehicles of the curves as ``expected + innovation``: its NIS is
        ``innovation^2`` over the variance the model gives such a span (:meth:`_lane_variance`)."""
        self.surprise.add(innovation, self._lane_variance(lane, expected) + VAR_FLOOR)

    def _lane_variance(self, lane: int, unseen: float) -> float:
        rate_var = 0.0
        if self._true_rate is None:
            counted = self.rates[lane].p + self.rates[lane].g
            rate_var = unseen * unseen / max(counted, 1.0)
        return unseen + rate_var

    def lane_counts(self) -> list[float]:
        """The count of each lane (veh)."""
        return [curves.count() for curves in self.lanes]

    def stop_bar(self, near_m: float) -> tuple[float, float]:
        """The vehicles standing in the stretch's queues and those moving within ``near_m`` of its stop bar, after
        the last :meth:`advance` (:meth:`LaneCurves.stop_bar`, summed over the lanes).

        :param near_m: the zone upstream of the stop bar (m).
        """
        queue = arriving = 0.0
        since = self._onset if self.green else None
        for curves in self.lanes:
            q, a = curves.stop_bar(self._t, self.free_time, near_m, since)
            queue += q
            arriving += a
        return queue, arriving

    # -- internals ------------------------------------------------------------------------
    def _gone(self, now: float) -> None:
        """Probes not reported this step left: those matching an exit event crossed the stop bar."""
        gone = [probe for probe in self._tracks if probe not in self._reports]
        crossed: set[int] = set()
        for entry in self._exit_entries:
            candidates = [p for p in gone if p not in crossed]
            if candidates:
                crossed.add(min(candidates, key=lambda p: abs(self._tracks[p][1].entry - entry)))
        if not self._exit_entries and not self._lefts:  # no events at all: tell by where it vanished
            crossed = {p for p in gone if self._tracks[p][1].distance <= LEFT_NEAR_M}
        for probe in gone:
            lane, track = self._tracks.pop(probe)
            self.lanes[lane].remove_probe(track, probe in crossed, now, self.headway)
            if probe in crossed:
                self._learn_exit(probe, track, now)
            self._onset_rank.pop(probe, None)

    def _learn_exit(self, probe: int, track: ProbeTrack, now: float) -> None:
        """A probe crossed at ``now``: its travel time if it never queued, its headway if it queued at the onset."""
        if not track.stopped:
            self._free_sum += now - track.entry  # T_f: mean of the unqueued probes' travel times
            self._free_n += 1.0
        queued = self._onset_rank.get(probe)
        if queued is None or queued[0] != self._greens or self.green is not True:
            return
        green, rank = queued
        if self._last_queued is not None and self._last_queued[0] == green and rank > self._last_queued[1]:
            self._h_num += now - self._last_queued[2]  # exit gap of the pair
            self._h_den += rank - self._last_queued[1]  # vehicles it spans
        self._lost_sum += now - self._onset - rank * self.headway  # l = x - onset - rank h
        self._lost_n += 1.0
        self._last_queued = (green, rank, now)

    def _appeared(self, now: float) -> list[int]:
        """New probes and lane changes; their reports kept. A new probe within a second's travel of the upstream
        end entered there; one further down came from another lane group (or departed on the stretch) and is
        put among the vehicles by its distance (:meth:`LaneCurves.add_probe`)."""
        entered = [0] * len(self.lanes)
        new = sorted((p for p in self._reports if p not in self._tracks), key=lambda p: -self._reports[p][0])
        for probe in new:
            x, v, lane = self._reports[probe]
            entering = x >= self.stretch.length_m - LEFT_NEAR_M - v  # at the upstream end, else mid-stretch
            track = self.lanes[lane].add_probe(now, x, v, entering)
            self._tracks[probe] = (lane, track)
            entered[lane] += int(entering)
        for probe, (x, v, lane) in self._reports.items():
            old_lane, track = self._tracks[probe]
            if lane != old_lane:  # a lane change inside the stretch
                self.lanes[old_lane].remove_probe(track, crossed=False)
                moved = self.lanes[lane].add_probe(now, x, v, entering=False)
                moved.entry, moved.stopped = track.entry, track.stopped  # the same probe: its entry and history
                track = moved
                self._tracks[probe] = (lane, track)
            track.distance, track.speed = x, v
        return entered
