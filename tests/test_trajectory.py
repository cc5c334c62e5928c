"""The trajectory model on synthetic probe streams (fast), and once in the environment (slow)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import pytest

from estimation.checks import InputError
from estimation.config import FilterConfig, Stretch
from estimation.models import MODELS
from estimation.streaming import make_estimator
from estimation.trajectory import STREAMING_ONLY, TrajectoryEstimator

V_FREE = 400.0 / 28.8  # m/s: 28.8 s over the 400 m stretch
JAM = 7.5
FIRST_STOP = 1.0  # where the first vehicle of a queue stands (m from the stop bar)


class Lane:
    """A one-lane stretch with simple kinematics: free speed, standing queues at jam spacing, discharge at
    one vehicle per ``headway`` while green. Probes are fed to the estimator as the environment does."""

    def __init__(self, est: TrajectoryEstimator, arrivals: list[float], is_probe: Callable[[int], bool],
                 green: Callable[[float], bool], headway: float = 2.0, length: float = 400.0) -> None:
        self.est, self.arrivals, self.is_probe, self.green = est, sorted(arrivals), is_probe, green
        self.headway, self.length = headway, length
        self.cars: list[dict] = []  # front first
        self.k = 0
        self.last_departure = -math.inf
        self.shown: bool | None = None

    def step(self, t: float) -> None:
        while self.k < len(self.arrivals) and self.arrivals[self.k] <= t:
            car = {"x": self.length, "v": V_FREE, "probe": self.is_probe(self.k), "id": self.k, "entry": t}
            self.cars.append(car)
            if car["probe"]:
                self.est.probe_entered(t)
            self.k += 1
        green = self.green(t)
        ahead = None
        kept = []
        for car in self.cars:
            x = car["x"] - V_FREE  # a second at free speed
            if ahead is not None:
                x = max(x, ahead["x"] + JAM)  # behind its leader
            elif not green or t - self.last_departure < self.headway:
                x = max(x, FIRST_STOP)  # the stop bar is closed, or the last car left less than h ago
            elif x < 0:
                self.last_departure = t  # it crosses
                if car["probe"]:
                    self.est.probe_exited(t, car["entry"])
                continue
            if ahead is None and green and x <= FIRST_STOP and t - self.last_departure >= self.headway:
                self.last_departure = t  # it was standing at the stop bar and leaves now
                if car["probe"]:
                    self.est.probe_exited(t, car["entry"])
                continue
            car["v"], car["x"] = car["x"] - x, x
            kept.append(car)
            ahead = car
        self.cars = kept
        for car in self.cars:
            if car["probe"]:
                self.est.probe_position(t, car["id"], car["x"], car["v"], 0)
        if green != self.shown:
            self.est.signal_changed(t, green)
            self.shown = green
        self.est.advance(t)

    def run(self, t0: int, t1: int, every: Callable[[float], None] | None = None) -> None:
        for t in range(t0, t1):
            self.step(float(t))
            if every is not None:
                every(float(t))


def estimator(rho: float, **kw) -> TrajectoryEstimator:
    return make_estimator(FilterConfig(rho=rho, model="trajectory"), 0.0, Stretch(400.0, 1, JAM, 13.89), **kw) \
        if not kw else TrajectoryEstimator(FilterConfig(rho=rho, model="trajectory"), 0.0, Stretch(400.0, 1, JAM, 13.89),
                                           **kw)


def test_the_model_is_registered_and_streaming_only():
    assert "trajectory" in MODELS
    cfg = FilterConfig(rho=0.3, model="trajectory")  # a valid configuration
    est = make_estimator(cfg, 0.0, Stretch(400.0))
    assert isinstance(est, TrajectoryEstimator) and est.estimate() == 0.0
    model = MODELS["trajectory"]
    for call in (lambda: model.plan(cfg, None), lambda: model.stream(cfg, 0.0), lambda: model.batch_interval(None, None),
                 lambda: model.predict(cfg, 0.0, 0, 0)):
        with pytest.raises(InputError, match="needs probe trajectories: run it streaming"):
            call()
    assert "trajectory" in STREAMING_ONLY


def test_a_standing_queue_is_counted_from_the_probes_in_it():
    """Red all along: 20 cars, every 4th and the last a probe; the queue's length is read off their places."""
    est = estimator(0.25)
    arrivals = [3.0 * i for i in range(20)]
    lane = Lane(est, arrivals, lambda k: k % 4 == 3 or k == 19, green=lambda t: False)
    lane.run(0, 160)
    assert len(lane.cars) == 20 and all(c["v"] == 0 for c in lane.cars)
    curves = est.lanes[0]
    last = curves.probes[-1]
    assert last.n - curves.d == pytest.approx(20.0, abs=0.01)  # the last probe and the 19 cars ahead of it
    # the probes' gaps were measured: three non-probes between consecutive probes
    assert [round(p.n - q.n - 1) for q, p in zip(curves.probes, curves.probes[1:])] == [3, 3, 3, 3]
    # behind the last probe: the non-probes expected at the learned rate since it entered (57 s)
    behind = curves.a - last.n
    assert est.estimate() == pytest.approx(20.0 + behind)
    assert 0.5 < behind / (est.mu(0, 159.0) * (159.0 - 57.0)) < 2.0


@pytest.mark.parametrize("storage, held", [(None, 16.0), (40.0, 40.0)])
def test_a_lane_holds_the_stretchs_storage(storage, held):
    """A 60 m two-lane stretch stores 2 x 60 / 7.5 = 16 cars unless it says it holds more (an approach that widens
    upstream, as the environment's layout knows): the expected arrivals are counted up to what it holds."""
    stretch = Stretch(60.0, 2, JAM, 13.89, storage_veh=storage)
    assert stretch.jam_capacity == held
    est = make_estimator(FilterConfig(rho=0.5, model="trajectory"), 0.0, stretch)
    for curves in est.lanes:
        assert curves.capacity == held / 2
        curves.arrive(30.0)  # more than either storage
        assert curves.count() == held / 2


def test_a_stretch_refuses_a_storage_that_is_not_positive():
    with pytest.raises(InputError, match="storage_veh"):
        Stretch(60.0, storage_veh=0.0)


def test_steady_arrivals_give_rate_times_travel_time():
    """Always green, a car every 5 s, every 5th a probe: the count is lambda T_f = 0.2 x 28.8 s."""
    est = estimator(0.2)
    seen = []
    lane = Lane(est, [5.0 * i for i in range(400)], lambda k: k % 5 == 0, green=lambda t: True)
    lane.run(0, 1800, lambda t: seen.append((est.estimate(), len(lane.cars))) if t >= 600 else None)
    mean_est = sum(e for e, _ in seen) / len(seen)
    mean_true = sum(n for _, n in seen) / len(seen)
    assert mean_true == pytest.approx(0.2 * 28.8, abs=0.5)
    assert mean_est == pytest.approx(mean_true, abs=0.6)
    assert est.rates[0].lam == pytest.approx(0.2, rel=0.25)
    assert est.free_time == pytest.approx(28.8, abs=1.5)


def test_a_seconds_reports_in_one_call_are_the_same_as_one_by_one():
    """probe_positions (the environment's one call per unit and second) feeds what probe_position does."""

    class Batched(TrajectoryEstimator):
        def probe_position(self, t, probe, distance_m, speed_mps, lane=0):
            self._pending.append((probe, distance_m, speed_mps, lane))

        def advance(self, now):
            if self._pending:
                self.probe_positions(now, self._pending)
            self._pending = []
            super().advance(now)

    cfg, stretch = FilterConfig(rho=0.3, model="trajectory"), Stretch(400.0, 1, JAM, 13.89)
    one, many = TrajectoryEstimator(cfg, 0.0, stretch), Batched(cfg, 0.0, stretch)
    many._pending = []
    green = lambda t: t % 90 < 40  # noqa: E731
    arrivals = [6.1 * i for i in range(300)]  # below capacity: the queue stays on the stretch
    a, b = Lane(one, arrivals, lambda k: k % 3 == 0, green), Lane(many, arrivals, lambda k: k % 3 == 0, green)
    seen = []
    for t in range(0, 1200):
        a.step(float(t))
        b.step(float(t))
        seen.append((one.estimate(), many.estimate()))
    assert all(x == y for x, y in seen) and max(x for x, _ in seen) > 5


def test_red_accumulates_and_green_discharges():
    """60 s red, then green: the estimate rises through the red and falls back once the queue has gone."""
    est = estimator(0.2)
    counts: dict[float, float] = {}
    cycle = lambda t: (t % 90.0) >= 60.0  # noqa: E731 - red for 60 s, green for 30 s
    lane = Lane(est, [6.0 * i for i in range(500)], lambda k: k % 5 == 2, green=cycle)
    lane.run(0, 1800, lambda t: counts.__setitem__(t, est.estimate()))
    for c in range(10, 19):  # cycles after the learning
        t_red = 90.0 * c
        assert counts[t_red + 59] > counts[t_red + 30] + 3.0  # the queue grows through the red
        assert counts[t_red + 89] < counts[t_red + 59] - 3.0  # and the green discharges it
    truth: list[tuple[float, int]] = []
    lane.run(1800, 2700, lambda t: truth.append((est.estimate(), len(lane.cars))))
    rmse = math.sqrt(sum((e - n) ** 2 for e, n in truth) / len(truth))
    assert rmse < 2.0, rmse
    assert est.headway == pytest.approx(2.0, abs=0.25)


def test_a_probe_that_leaves_is_no_longer_counted():
    est = estimator(1.0)
    est.signal_changed(0.0, False)
    for t in range(0, 5):
        if t == 0:
            est.probe_entered(0.0)
        est.probe_position(float(t), 7, 400.0 - 13.0 * t, 13.0, 0)
        est.advance(float(t))
    assert est.estimate() == pytest.approx(1.0)
    est.probe_left(5.0)  # it moved to another lane group: no more reports
    est.advance(5.0)
    assert est.estimate() == pytest.approx(0.0)
    assert est.lanes[0].probes == []


def test_a_lane_change_inside_the_stretch_moves_the_probe():
    est = TrajectoryEstimator(FilterConfig(rho=1.0, model="trajectory"), 0.0, Stretch(400.0, lanes=2))
    est.probe_entered(0.0)
    est.probe_position(0.0, 1, 395.0, 13.0, 0)
    est.advance(0.0)
    est.probe_position(1.0, 1, 382.0, 13.0, 1)
    est.advance(1.0)
    assert est.lane_counts() == [0.0, 1.0] and est.estimate() == 1.0


def test_the_true_arrival_rate_overrides_the_learned_one():
    est = estimator(0.25, arrival_rate=0.4)
    assert est.mu(0, 10.0) == pytest.approx(0.75 * 0.4)
    est2 = TrajectoryEstimator(FilterConfig(rho=0.5, model="trajectory"), 0.0, Stretch(400.0, lanes=2),
                               arrival_rate=lambda t, lane: 0.1 * (lane + 1) * (2 if t > 100 else 1))
    assert est2.mu(1, 200.0) == pytest.approx(0.5 * 0.4)
    # no probes, green: the count is the arrivals at that rate over the free travel time
    for t in range(0, 300):
        est.advance(float(t))
    assert est.estimate() == pytest.approx(0.75 * 0.4 * 400 / 13.89, rel=0.1)


@pytest.mark.parametrize("bad", [
    lambda e: e.probe_position(1.0, 1, -3.0, 1.0, 0),
    lambda e: e.probe_position(1.0, 1, 3.0, math.nan, 0),
    lambda e: e.probe_position(1.0, 1, 3.0, 1.0, 1),  # one lane only
    lambda e: (e.advance(5.0), e.probe_entered(4.0)),
    lambda e: (e.advance(5.0), e.probe_entered(5.0)),  # after the advance to 5
    lambda e: (e.advance(5.0), e.advance(4.0)),
    lambda e: e.probe_exited(1.0, math.inf),
    lambda e: e.probe_positions(1.0, [(1, 3.0, 1.0, 0), (2, -1.0, 1.0, 0)]),
    lambda e: e.probe_positions(1.0, [(1, 3.0, math.inf, 0)]),
    lambda e: e.probe_positions(1.0, [(1, 3.0, 1.0, 1)]),
])
def test_invalid_input_raises(bad):
    with pytest.raises(ValueError):
        bad(estimator(0.3))


def test_invalid_construction_raises():
    cfg = FilterConfig(rho=0.3, model="trajectory")
    with pytest.raises(InputError, match="needs the stretch"):
        make_estimator(cfg, 0.0, None)
    with pytest.raises(InputError, match="one rate per lane"):
        TrajectoryEstimator(cfg, 0.0, Stretch(400.0, lanes=2), arrival_rate=[0.1])
    with pytest.raises(InputError):
        TrajectoryEstimator(cfg, 0.0, Stretch(400.0), arrival_rate=-1.0)
    with pytest.raises(InputError):
        TrajectoryEstimator(cfg, 0.0, Stretch(400.0), memory_s=0.0)


def test_estimate_and_reports_are_cheap():
    est = estimator(0.3)
    lane = Lane(est, [6.0 * i for i in range(150)], lambda k: k % 3 == 0, green=lambda t: (t % 60) < 30)
    lane.run(0, 600)
    start = time.perf_counter()
    for _ in range(10000):
        est.estimate()
    assert (time.perf_counter() - start) / 10000 < 20e-6


@pytest.mark.slow
def test_in_the_environment_it_beats_the_paper_model_every_second(capsys):
    import json

    from train.accuracy import main

    assert main(["--lmp", "0.3", "--model", "paper", "trajectory", "--episodes", "1", "--seed", "77",
                  "--episode-seconds", "1200", "--json"]) in (0, None)
    rows = json.loads(capsys.readouterr().out)
    rmse = {r["model"]: r["rmse_veh"] for r in rows if r["level"] == "approach"}
    assert rmse["trajectory"] < 0.8 * rmse["paper"], rmse


def test_the_variance_is_the_poisson_count_of_the_vehicles_no_probe_pins_down():
    """Red all along: with the standing queue's probes the cars ahead of the last probe are known (their gaps
    measured), so the variance is that of the cars behind it; with the true rate it is k s U + f exactly, s the
    reports' innovation-consistency factor (tests/test_adaptive.py)."""
    from estimation.trajectory.streaming import VAR_FLOOR, VAR_SCALE

    est = estimator(0.25, arrival_rate=1.0 / 3.0)
    assert est.variance() == pytest.approx(VAR_FLOOR)  # an empty lane: only the floor
    lane = Lane(est, [3.0 * i for i in range(20)], lambda k: k % 4 == 3 or k == 19, green=lambda t: False)
    lane.run(0, 160)
    curves = est.lanes[0]
    behind = curves.a - curves.probes[-1].n
    assert curves.unseen() == pytest.approx(behind) and behind > 1.0
    assert est.variance() == pytest.approx(VAR_SCALE * est.consistency * behind + VAR_FLOOR)
    # a learned rate adds its own uncertainty (U^2 / C), so the band is wider
    learned = estimator(0.25)
    Lane(learned, [3.0 * i for i in range(20)], lambda k: k % 4 == 3 or k == 19, green=lambda t: False).run(0, 160)
    u = learned.lanes[0].unseen()
    assert learned.variance() > VAR_SCALE * learned.consistency * u + VAR_FLOOR
    # a moving lane of non-probes (no probe at all, so no report to surprise it): every vehicle is unseen
    blind = estimator(0.25, arrival_rate=0.2)
    Lane(blind, [5.0 * i for i in range(100)], lambda k: False, green=lambda t: True).run(0, 300)
    assert blind.consistency == 1.0
    assert blind.variance() == pytest.approx(VAR_SCALE * blind.estimate() + VAR_FLOOR, rel=1e-6)


def test_the_cycle_profile_follows_platoons_and_stays_even_under_random_arrivals():
    import random

    from estimation.trajectory.profile import CycleProfile

    platoons, even = CycleProfile(120.0), CycleProfile(120.0)
    assert platoons.bins == 12 and platoons.factor(5.0) == 1.0  # nothing counted: an even spread
    rng = random.Random(3)
    for t in range(0, 3600):
        phase = t % 120
        platoons.step(float(t), int(rng.random() < (0.5 if 30 <= phase < 90 else 0.0)))
        even.step(float(t), int(rng.random() < 0.25))
    inside = [platoons.factor(float(t)) for t in range(30, 90, 10)]
    outside = [platoons.factor(float(t)) for t in (0, 10, 20, 90, 100, 110)]
    assert min(inside) > 1.6 and max(outside) < 0.2  # the platoon's half of the cycle holds the arrivals
    assert sum(platoons.shape) == pytest.approx(12.0)  # the mean rate is kept
    assert max(abs(f - 1.0) for f in even.shape) < 0.3  # random arrivals: shrunk to an even spread
    with pytest.raises(ValueError):
        CycleProfile(0.0)
