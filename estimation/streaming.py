"""The estimator fed probe events as they happen (used by the Gymnasium environment).

It sees probe events only: a probe entering the approach, a probe crossing the stop bar
(with its entry time), and in fusion mode the counts of one loop detector. Feed events in
non-decreasing time order and call :meth:`StreamingEstimator.advance` with the current
time once every event up to it has been fed; updates fall due there, so that an event at
exactly an interval's end still belongs to that interval, as in the batch estimator. The
first interval is [t_0, t_1]: events at ``start_time`` itself count.

Besides the events, a connected vehicle reports where it is: :meth:`StreamingEstimator.probe_position`
gives a probe's distance to the stop bar and speed (the environment gives every probe's, every
simulated second), and :meth:`StreamingEstimator.signal_changed` the stretch's own signal (a
controller knows its greens). The paper's and the improved model ignore both; a model built on
them (see :func:`make_estimator`) uses them. A probe identifier is an anonymous number, the same
for one probe while it is on the stretch (as a basic safety message's temporary id), never the
simulation's vehicle id.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from estimation.config import FilterConfig, Stretch
from estimation.kalman import Interval, apply_plan
from estimation.models import check_config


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
    :raises InputError: ``config`` fails its model's checks (:func:`estimation.models.check_config`).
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
        self._k = 0
        self._now = self.start_time  # the latest time the estimator has been told of (events, advance)
        self._last_interval: Interval | None = None  # the model's interval of the last instant
        self.model = check_config(config)
        self.state = self.model.stream(config, self.start_time)  # what the model keeps of the probe events

    # -- events ---------------------------------------------------------------------------
    def _check_time(self, t: float) -> None:
        if not math.isfinite(t):
            raise ValueError(f"event times must be finite, got {t}")
        if t < self._last_event:
            raise ValueError(f"events must come in time order: {t} after {self._last_event}")
        if t < self._last_boundary or (t == self._last_boundary and self.records):
            raise ValueError(f"event at {t} is not after the last estimation instant {self._last_boundary}")
        self._close_before(t)
        self._last_event = t
        self._now = max(self._now, t)

    def probe_entered(self, t: float) -> None:
        """A probe passed the approach's upstream observer at time ``t`` (``>= start_time``)."""
        t = float(t)
        self._check_time(t)
        self._arrivals += 1
        self.probes_on_approach += 1
        self.state.entered(t)

    def probe_exited(self, t: float, entry_time: float, middle_time: float | None = None) -> None:
        """A probe crossed the stop bar at time ``t``, having entered at ``entry_time``; ``middle_time``, when
        the approach reports it, is when it passed the middle observer (the improved ``queue`` measurement
        needs it to tell queued probes)."""
        t = float(t)
        if not math.isfinite(float(entry_time)):
            raise ValueError(f"entry times must be finite, got {entry_time}")
        self._check_time(t)
        self.state.exited(t, float(entry_time), middle_time)
        self._departures += 1
        self.probes_on_approach -= 1
        self._tt_total += t - float(entry_time)
        if self.config.variable and self._pending is None and self._departures >= self.config.sample_size:
            self._pending = t

    def probe_left(self, t: float) -> None:
        """A probe that entered left the stretch at ``t`` without crossing its stop bar (it moved to another lane
        group, or turned off): it is taken back from the arrivals counted, and gives no travel time."""
        t = float(t)
        self._check_time(t)
        self._arrivals -= 1
        self.probes_on_approach -= 1
        left = getattr(self.state, "left", None)
        if left is not None:
            left(t)

    @property
    def uses_probe_position(self) -> bool:
        """Whether the model uses probe positions (the environment reads them only for a model that does)."""
        return getattr(self.state, "position", None) is not None

    @property
    def uses_signal_changed(self) -> bool:
        """Whether the model uses the signal's state."""
        return getattr(self.state, "signal", None) is not None

    def probe_position(self, t: float, probe: int, distance_m: float, speed_mps: float, lane: int = 0) -> None:
        """Probe ``probe`` reported its distance to the stop bar (m) and speed (m/s) at ``t``, on lane ``lane`` of
        the stretch (0: rightmost). The paper's and the improved model do not use positions."""
        position = getattr(self.state, "position", None)
        if position is not None:
            t = float(t)
            self._check_time(t)
            position(t, probe, float(distance_m), float(speed_mps), int(lane))

    def signal_changed(self, t: float, green: bool) -> None:
        """The stretch's stop bar started (``green``) or stopped discharging at ``t`` (yellow counts as green).
        The paper's and the improved model do not use it."""
        signal = getattr(self.state, "signal", None)
        if signal is not None:
            t = float(t)
            self._check_time(t)
            signal(t, bool(green))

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
        self._now = max(self._now, now)
        before = len(self.records)
        if self.config.variable:
            if self._pending is not None and self._pending <= now:
                self._close(self._pending)
        else:
            while self._next_fixed() <= now:
                self._close(self._next_fixed())
        return self.records[before:]

    def estimate(self, now: float | None = None) -> float:
        """The estimate at ``now`` (default: the latest time fed, by an event or :meth:`advance`): the last
        posterior carried forward by the model's ``predict`` over the probe events since the last instant."""
        now = self._now if now is None else float(now)
        return float(self.model.predict(self.config, self.n_post, self._arrivals, self._departures, now=now,
                                        since=self._last_boundary, last=self._last_interval))

    def variance(self, now: float | None = None) -> float:
        """The variance of :meth:`estimate` (veh^2): the filter's own P+ of the last instant, plus the sampling
        variance of the probe events carried forward since (each of the ``A + Dp`` probes stands for
        ``1 / r`` vehicles, ``r = max(rho, rho_min)``: a binomial count's ``(1 - r) / r^2`` each).

        :param now: the time of the read (not used: the carried-forward part depends on the events alone).
        """
        r = self.config.state_rho
        return float(self.p_post + max(self._arrivals + self._departures, 0) * (1.0 - r) / (r * r))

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

    def _close(self, t_k: float) -> None:
        cfg = self.config
        if cfg.rho_source != "fixed" and self._loop_vehicles > 0:
            self.rho_h = self._loop_probes / self._loop_vehicles
        base = Interval(dt=t_k - self._last_boundary, arrivals=float(self._arrivals), departures=float(self._departures),
                        tt_sum=self._tt_total - self._tt_at_boundary, rho_h=self.rho_h)
        iv = self.state.interval(base, t_k, self._last_boundary, self.probes_on_approach)
        self._last_interval = iv
        plan = self.model.plan(cfg, iv)
        prior, posterior, gain, variance = apply_plan(plan, self.n_post, self.p_post)
        self.n_post = float(posterior)
        self.p_post = float(variance)
        self.records.append(
            UpdateRecord(
                time=t_k,
                interval=float(base.dt),
                probe_arrivals=self._arrivals,
                probe_departures=self._departures,
                travel_time=float(plan.travel_time),
                prior=float(prior),
                posterior=self.n_post,
                gain=float(gain),
                variance=self.p_post,
                rho_h=self.rho_h,
                updated=bool(plan.measured),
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


def make_estimator(config: FilterConfig, start_time: float = 0.0, stretch: Stretch | None = None) -> Any:
    """The streaming estimator of ``config.model``: a model that brings its own streaming class (one built on
    probe positions) names it with a ``streaming(config, start_time, stretch)`` method; every other model runs
    in :class:`StreamingEstimator`.

    :param config: the filter configuration.
    :param start_time: t_0 (s).
    :param stretch: the road the estimator covers (models built on positions need it).
    :raises InputError: ``config`` fails its model's checks (:func:`estimation.models.check_config`).
    """
    build = getattr(check_config(config), "streaming", None)
    if build is None:
        return StreamingEstimator(config, start_time)
    return build(config, start_time, stretch)

