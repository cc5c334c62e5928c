"""The paper's filter: Table I, a hand-computed update, streaming == batch, no NaN, properties."""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimation.batch import draw_probes, run_batch, score_grid
from estimation.config import DEFAULT_FEATURES, FilterConfig, Stretch
from estimation.counting import first_at_or_after
from estimation.improved import FEATURES
from estimation.models import MODELS, check_config

# the models both runners run (a model with its own streaming class, built on probe positions, has no batch run)
BATCH_MODELS = [name for name, model in MODELS.items() if getattr(model, "streaming", None) is None]
from estimation.reproduce import table1
from estimation.streaming import StreamingEstimator, make_estimator
from estimation.tables import paper_tables
from estimation.trips import InputError, Trips

ROOT = Path(__file__).resolve().parents[1]


def test_table1_equals_the_paper_exactly():
    ours = table1()
    paper = paper_tables()["I"]
    cols = paper["columns"]
    for name in ("n_prior_eq9", "n_prior_eq15", "actual"):
        j = cols.index(name)
        assert [row[j] for row in ours["rows"]] == [row[j] for row in paper["rows"]], name


def hand_case() -> Trips:
    # a non-probe enters at t_0 = 0; probes p1..p5 enter at 1..5 and exit 20 s later, p6 stays
    entry = [0.0, 1, 2, 3, 4, 5, 6]
    exit_ = [100.0, 21, 22, 23, 24, 25, 200]
    probe = [False, True, True, True, True, True, True]
    return Trips(vehicle_id=np.array([f"v{i}" for i in range(7)]), entry=entry, exit=exit_, is_probe=probe)


def test_update_equations_against_a_hand_computed_case():
    cfg = FilterConfig(rho=0.5, sample_size=5)
    res = run_batch(hand_case(), hand_case().is_probe, cfg)
    assert res.estimates.tolist() == [1]
    # t_1 = 25 (the 5th probe exit); A = 6 probe entries in [0, 25], Dp = 5 exits, TT = 20 s
    rho, dt, a, d, tt = 0.5, 25.0, 6, 5, 20.0
    prior = 5 + (a - d) / max(rho, 0.5)
    h = 2 * rho / ((a + d) / dt)
    gain = 5 * h / (h * h * 5 + 5)
    post = prior + gain * (tt - h * prior)
    var = 5 * (1 - h * gain)
    assert prior == 7.0 and math.isclose(h, 25 / 11)
    assert res.time[0, 0] == 25.0
    assert res.prior[0, 0] == pytest.approx(prior, abs=1e-12)
    assert res.gain[0, 0] == pytest.approx(gain, abs=1e-12)
    assert res.posterior[0, 0] == pytest.approx(post, abs=1e-12)
    assert res.variance[0, 0] == pytest.approx(var, abs=1e-12)
    assert res.truth[0, 0] == 2  # 7 entered by t=25, 5 left
    # by hand: H = 25/11, G = 5H/(5H^2 + 5) = 0.36864, N+ = 7 + G (20 - 7H) = 8.50804
    assert res.posterior[0, 0] == pytest.approx(8.50804, abs=1e-5)


def feed_streaming(trips: Trips, probe: np.ndarray, cfg: FilterConfig, t0: float, t_end: float) -> StreamingEstimator:
    """Feed one probe set's events (and loop counts in fusion mode) in time order."""
    est = StreamingEstimator(cfg, start_time=t0)
    events: dict[float, list] = {}
    for i in np.flatnonzero(probe):
        if trips.entry[i] >= t0:
            events.setdefault(float(trips.entry[i]), []).append(("in", i))
        if trips.exit[i] >= t0:
            events.setdefault(float(trips.exit[i]), []).append(("out", i))
    if cfg.rho_source != "fixed":
        loc = {"entrance": trips.entry, "middle": trips.middle, "exit": trips.exit}[cfg.rho_source]
        for i in range(len(trips)):
            if loc[i] >= t0:
                events.setdefault(float(loc[i]), []).append(("loop", i))
    for t in sorted(events):
        for kind, i in events[t]:
            if kind == "in":
                est.probe_entered(t)
            elif kind == "out":
                est.probe_exited(t, trips.entry[i], None if trips.middle is None else trips.middle[i])
            else:
                est.loop_passed(t, 1, int(probe[i]))
        est.advance(t)
    est.advance(t_end)
    return est


@pytest.mark.parametrize("model", BATCH_MODELS)
@pytest.mark.parametrize("interval", ["variable", 15.0, 60.0])
@pytest.mark.parametrize("rho_source", ["fixed", "entrance", "middle", "exit"])
def test_streaming_and_batch_give_identical_estimates(approach, interval, rho_source, model):
    probe = draw_probes(len(approach), 0.3, 1, np.random.default_rng(7))[0]
    cfg = FilterConfig(rho=0.3, sample_size=5, interval=interval, rho_source=rho_source, model=model, cycle_s=120.0,
                       green_s=57.0)
    t0, t_end = float(approach.entry.min()), float(approach.exit.max())
    batch = run_batch(approach, probe, cfg)
    stream = feed_streaming(approach, probe, cfg, t0, t_end)
    k = int(batch.estimates[0])
    assert k == len(stream.records) and k > 10
    for name in ("time", "prior", "posterior", "gain", "variance", "probe_arrivals", "probe_departures", "rho_h"):
        ours = np.array([getattr(r, name) for r in stream.records])
        np.testing.assert_allclose(ours, getattr(batch, name)[0, :k], rtol=0, atol=1e-9, err_msg=name)
    assert [r.updated for r in stream.records] == batch.updated[0, :k].tolist()


@pytest.mark.parametrize("lmp", [0.1, 0.3, 0.9])
@pytest.mark.parametrize("interval", ["variable", 15.0])
def test_the_queue_measurement_is_the_same_streaming_and_batch_and_is_used(approach, lmp, interval):
    probe = draw_probes(len(approach), lmp, 1, np.random.default_rng(11))[0]
    cfg = FilterConfig(rho=lmp, sample_size=5, interval=interval, model="improved", cycle_s=120.0, green_s=57.0)
    assert "queue" in cfg.features
    t0, t_end = float(approach.entry.min()), float(approach.exit.max())
    batch = run_batch(approach, probe, cfg)
    stream = feed_streaming(approach, probe, cfg, t0, t_end)
    k = int(batch.estimates[0])
    assert k == len(stream.records) and k > 5
    for name in ("posterior", "gain", "variance"):
        ours = np.array([getattr(r, name) for r in stream.records])
        np.testing.assert_allclose(ours, getattr(batch, name)[0, :k], rtol=0, atol=1e-9, err_msg=name)
    without = run_batch(approach, probe, FilterConfig(rho=lmp, sample_size=5, interval=interval, model="improved",
                                                      cycle_s=120.0, green_s=57.0,
                                                      features=tuple(f for f in cfg.features if f != "queue")))
    assert np.abs(without.posterior[0, :k] - batch.posterior[0, :k]).max() > 0.1  # the measurement is used
    # without middle times (no free-flow time) or without the green times it is off
    bare = Trips(vehicle_id=approach.vehicle_id, entry=approach.entry, exit=approach.exit)
    np.testing.assert_array_equal(run_batch(bare, probe, cfg).posterior, without.posterior)
    no_green = run_batch(approach, probe, FilterConfig(rho=lmp, sample_size=5, interval=interval, model="improved",
                                                       cycle_s=120.0))
    np.testing.assert_array_equal(no_green.posterior, without.posterior)


def test_learn_headway_finds_the_discharge_headway_and_streaming_equals_batch(synthetic):
    trips = synthetic(seed=2, headway_s=3.5, discharge_s=2.2, step=0.1)  # oversaturated, h = 2.2 s
    probe = draw_probes(len(trips), 0.3, 1, np.random.default_rng(4))[0]
    cfg = FilterConfig(rho=0.3, sample_size=5, model="improved", cycle_s=120.0, green_s=57.0, sat_headway_s=2.0)
    assert "learn_headway" in cfg.features
    batch = run_batch(trips, probe, cfg)
    stream = feed_streaming(trips, probe, cfg, float(trips.entry.min()), float(trips.exit.max()))
    assert stream.state.headway == pytest.approx(2.2, abs=0.03)
    k = int(batch.estimates[0])
    assert k == len(stream.records) and k > 10
    np.testing.assert_allclose([r.posterior for r in stream.records], batch.posterior[0, :k], rtol=0, atol=1e-9)
    fixed = run_batch(trips, probe, FilterConfig(rho=0.3, sample_size=5, model="improved", cycle_s=120.0, green_s=57.0,
                                                 features=tuple(f for f in cfg.features if f != "learn_headway")))
    assert np.abs(fixed.posterior[0, :k] - batch.posterior[0, :k]).max() > 0.1


def test_queue_share_counts_a_saturated_platoon_from_probe_slots():
    from estimation.improved.measurements import queue_share, queue_slot

    # vehicle v of a platoon enters at 10 + 2 v and leaves in slot v of the green (slot 0 at 1 s after the
    # onset, slot v at 2 v + 1 s); the probes are vehicles 3 (entry 16) and 9 (entry 28)
    assert queue_slot(np.array([1.0, 3.0, 7.0, 19.0]), 2.0).tolist() == [0.0, 1.0, 3.0, 9.0]
    for u in (9.0, 15.0, 17.0, 21.0, 27.0, 29.0, 33.0):
        truth = 0 if u < 10 else math.floor((u - 10) / 2) + 1  # vehicles entered by u
        has_prev, has_next = u >= 16.0, u < 28.0
        e_p, s_p = (28.0, 9.0) if u >= 28.0 else (16.0, 3.0)
        e_n, s_n = (16.0, 3.0) if u < 16.0 else (28.0, 9.0)
        z = float(queue_share(u, e_p, s_p, has_prev, e_n, s_n, has_next, 29.0, 2.0))
        assert abs(z - truth) <= 0.5, (u, z, truth)


@pytest.mark.parametrize("model", BATCH_MODELS)
@pytest.mark.parametrize("interval", ["variable", 30.0])
def test_the_grid_estimate_is_what_the_streaming_estimator_reports_at_every_second(approach, model, interval):
    """What a controller reads at a decision: the batch grid equals the streaming estimate() at each grid time."""
    cfg = FilterConfig(rho=0.3, model=model, interval=interval, cycle_s=120.0, green_s=60.0)
    probe = approach.is_probe
    t0, t_end = float(approach.entry.min()), float(approach.exit.max())
    res = run_batch(approach, probe, cfg, score_from=t0 + 300.0)
    grid = res.grid = score_grid(res, keep=True)
    assert grid.time[0] == t0 + 300.0 and np.all(np.diff(grid.time) == 1.0) and grid.time[-1] <= t_end
    est = StreamingEstimator(cfg, start_time=t0)
    events = sorted([(float(approach.entry[i]), 0, i) for i in np.flatnonzero(probe)]
                    + [(float(approach.exit[i]), 1, i) for i in np.flatnonzero(probe)])
    seen, k = [], 0
    for g in grid.time:
        while k < len(events) and events[k][0] <= g:
            t, kind, i = events[k]
            if kind == 0:
                est.probe_entered(t)
            else:
                est.probe_exited(t, approach.entry[i], approach.middle[i])
            k += 1
        est.advance(g)
        seen.append(est.estimate())
    np.testing.assert_allclose(grid.estimate[0], seen, rtol=1e-9, atol=1e-9)
    # the scores are those of these estimates against the truth at the grid times
    e = np.asarray(seen) - approach.truth(grid.time)
    assert res.grid.rmse()[0] == pytest.approx(np.sqrt(np.mean(e * e)))
    assert res.summary()["grid_rrmse"] == pytest.approx(100 * np.sqrt(np.mean(e * e)) / approach.truth(grid.time).mean())
    # at the instants the grid estimate is the posterior itself
    on_grid = np.isin(res.time[0][res.valid[0]], grid.time)
    posts = res.posterior[0][res.valid[0]][on_grid]
    idx = np.searchsorted(grid.time, res.time[0][res.valid[0]][on_grid])
    np.testing.assert_allclose(grid.estimate[0][idx], posts)


def test_streaming_estimate_between_updates_is_the_propagated_prior():
    cfg = FilterConfig(rho=0.25, sample_size=3)
    est = StreamingEstimator(cfg, start_time=0.0)
    assert est.estimate() == 5.0
    est.probe_entered(1.0)
    est.probe_entered(2.0)
    est.advance(2.0)
    assert est.estimate() == pytest.approx(5.0 + 2 / 0.5)
    assert est.probes_on_approach == 2 and not est.records
    with pytest.raises(ValueError, match="time order"):
        est.probe_entered(1.5)


def test_a_batch_of_several_lmps_equals_separate_runs(approach):
    rng = np.random.default_rng(3)
    lmps = np.repeat([0.2, 0.6], 4)
    probes = np.vstack([draw_probes(len(approach), p, 1, rng) for p in lmps])
    together = run_batch(approach, probes, FilterConfig(rho=0.5, sample_size=5), rho=lmps)
    for s in (0, 5):
        alone = run_batch(approach, probes[s], FilterConfig(rho=float(lmps[s]), sample_size=5))
        k = int(alone.estimates[0])
        np.testing.assert_array_equal(together.posterior[s, :k], alone.posterior[0, :k])


def test_samples_with_and_without_exits_at_one_time_in_one_batch_equal_the_streaming_estimator(approach):
    """Exits rounded up to 4 s make pairs of vehicles leave at one time: a sample with both of a pair as probes has
    intervals that stretch over the tie, one with at most one probe of each pair has none (the batch runner finds
    those instants at once and walks the others one by one)."""
    trips = Trips(vehicle_id=approach.vehicle_id, entry=approach.entry, exit=np.ceil(approach.exit / 4.0) * 4.0)
    rng = np.random.default_rng(3)
    _, group = np.unique(trips.exit, return_inverse=True)
    first_of_group = np.r_[True, np.diff(group[np.argsort(trips.exit, kind="stable")]) != 0]
    untied = np.zeros(len(trips), dtype=bool)
    untied[np.argsort(trips.exit, kind="stable")[first_of_group]] = True
    probes = np.stack([rng.random(len(trips)) < 0.8, untied & (rng.random(len(trips)) < 0.6),
                       rng.random(len(trips)) < 0.3])
    assert np.bincount(group[probes[0]]).max() > 1 and np.bincount(group[probes[1]]).max() == 1
    cfg = FilterConfig(rho=0.5, sample_size=3)
    batch = run_batch(trips, probes, cfg)
    t0, t_end = float(trips.entry.min()), float(trips.exit.max())
    for s, probe in enumerate(probes):
        stream = feed_streaming(trips, probe, cfg, t0, t_end)
        k = int(batch.estimates[s])
        assert k == len(stream.records) > 20
        for name in ("time", "posterior", "probe_departures"):
            np.testing.assert_allclose([getattr(r, name) for r in stream.records], getattr(batch, name)[s, :k],
                                       rtol=0, atol=1e-9, err_msg=name)


# the batch summary of a fixed case as the code of 0.2.0 gave it (commit 288be92): the paper's filter to the last bit
# (its arithmetic and numpy's pairwise sums are the same on every platform), the improved model to 1e-12
PINNED = {
    "paper": (FilterConfig(rho=0.5), 30.17291274041702, 5.654892678261927, 31.483988088986575, 6.130078887405698,
              -3.829731329074511),
    "paper-30s-exit": (FilterConfig(rho=0.5, interval=30.0, rho_source="exit"), 45.05982439775216, 8.84862301610858,
                       45.13540630803076, 8.788073496321902, -7.0879246079714),
    "improved": (FilterConfig(rho=0.5, model="improved", cycle_s=120.0, green_s=57.0), 24.128659994029878,
                 4.489575088217899, 26.863601539882453, 5.2304681406266305, -2.519079727370206),
}


@pytest.mark.parametrize("case", sorted(PINNED))
def test_batch_and_grid_numbers_are_those_of_before(approach, case):
    """A refactoring of the runners must give the numbers ``estimate --json`` and ``reproduce`` printed before."""
    cfg, *expected = PINNED[case]
    lmps = (0.1, 0.5, 0.9)
    rng = np.random.default_rng(2024)
    probes = np.vstack([draw_probes(len(approach), p, 4, rng) for p in lmps])
    res = run_batch(approach, probes, cfg, rho=np.repeat(lmps, 4), score_from=300.0)
    res.grid = score_grid(res)
    summary = res.summary()
    got = [summary[k] for k in ("rrmse", "rmse", "grid_rrmse", "grid_rmse", "grid_bias")]
    assert got == (expected if cfg.model == "paper" else pytest.approx(expected, rel=1e-12, abs=0))


def test_fixed_interval_gaps_predict_only_and_never_nan(approach):
    probes = draw_probes(len(approach), 0.1, 20, np.random.default_rng(1))
    res = run_batch(approach, probes, FilterConfig(rho=0.1, interval=15.0))
    for name in ("prior", "posterior", "gain", "variance", "travel_time"):
        assert np.all(np.isfinite(getattr(res, name))), name
    gaps = res.valid & ~res.updated
    assert gaps.sum() > 100  # at 10 % LMP most 15 s intervals see no probe exit
    np.testing.assert_array_equal(res.posterior[gaps], res.prior[gaps])
    assert np.all(res.probe_departures[gaps] == 0)
    summary = res.summary()
    assert all(v is None or math.isfinite(v) for v in summary.values())


def test_rrmse_is_equation_17(approach):
    probes = draw_probes(len(approach), 0.5, 3, np.random.default_rng(2))
    res = run_batch(approach, probes, FilterConfig(rho=0.5))
    for s in range(3):
        k = int(res.estimates[s])
        est, truth = res.posterior[s, :k], res.truth[s, :k]
        eq17 = 100 * math.sqrt(k * np.sum((est - truth) ** 2)) / np.sum(truth)
        eq18 = math.sqrt(np.sum((est - truth) ** 2) / k)
        assert res.rrmse()[s] == pytest.approx(eq17)
        assert res.rmse()[s] == pytest.approx(eq18)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(start=st.floats(-1e5, 1e5), step=st.sampled_from([1.0, 0.1, 0.25, 1 / 3, 7.7]), n=st.integers(0, 400),
       offsets=st.lists(st.floats(-20.0, 450.0), max_size=60), on_grid=st.lists(st.integers(0, 399), max_size=20))
def test_first_grid_index_at_or_after_a_time_is_searchsorted(start, step, n, offsets, on_grid):
    grid = np.arange(start, start + n * step + 1e-9, step)
    exact = [grid[i] for i in on_grid if i < len(grid)]
    times = np.array([start + o * step for o in offsets] + exact + [np.nextafter(t, -np.inf) for t in exact]
                     + [np.nextafter(t, np.inf) for t in exact] + [np.inf, -np.inf])
    np.testing.assert_array_equal(first_at_or_after(grid, times), np.searchsorted(grid, times, side="left"))
    np.testing.assert_array_equal(first_at_or_after(grid, times.reshape(1, -1)),
                                  np.searchsorted(grid, times, side="left").reshape(1, -1))


def test_truth_counts_vehicles_with_entry_at_or_before_and_exit_after():
    trips = hand_case()
    np.testing.assert_array_equal(trips.truth([0.0, 1.0, 21.0, 24.9, 25.0, 100.0, 200.0]), [1, 2, 6, 3, 2, 1, 0])


def test_variable_interval_ends_at_every_nth_probe_exit_with_ties(approach):
    probe = draw_probes(len(approach), 0.5, 1, np.random.default_rng(5))[0]
    res = run_batch(approach, probe, FilterConfig(rho=0.5, sample_size=4))
    k = int(res.estimates[0])
    exits = np.sort(approach.exit[probe])
    t_prev = approach.entry.min()
    for j in range(k):
        after = exits[exits > t_prev]
        assert res.time[0, j] == after[3]
        assert res.probe_departures[0, j] == np.sum(after <= after[3]) >= 4
        t_prev = after[3]
    assert np.sum(exits > t_prev) < 4  # the last partial interval is not estimated


FEATURE_NAMES = ("unbounded_rho, binomial_q, travel_time, cycle_flow, tt_noise, fifo, dispersion, clip, queue, "
                 "learn_headway, follow_signal")
# a bad value of a field every model reads, and its one line, given on construction
COMMON_BAD = [
    ({"rho": 0.0}, "rho must be a number in (0, 1], got 0.0"),
    ({"rho": 1.5}, "rho must be a number in (0, 1], got 1.5"),
    ({"rho": 0.3, "sample_size": 0}, "sample_size must be an integer >= 1, got 0"),
    ({"rho": 0.3, "interval": -5.0}, "interval must be a number > 0, got -5.0"),
    ({"rho": 0.3, "interval": "fixed"}, "interval must be 'variable' or a number of seconds, got 'fixed'"),
    ({"rho": 0.3, "rho_source": "loop"}, "rho_source must be one of 'fixed', 'entrance', 'middle', 'exit'; got 'loop'"),
    ({"rho": 0.3, "r": 0.0}, "r must be a number > 0, got 0.0"),
    ({"rho": 0.3, "p0": -1.0}, "p0 must be a number >= 0, got -1.0"),
    ({"rho": 0.3, "q": -1.0}, "q must be a number >= 0, got -1.0"),
    ({"rho": 0.3, "n0": float("nan")}, "n0 must be a finite number, got nan"),
    ({"rho": 0.3, "rho_min": 2.0}, "rho_min must be a number in [0, 1], got 2.0"),
]
# a bad model name or a bad parameter of the model named, and its one line, given where the config meets the model
MODEL_BAD = [
    ({"model": "kalman"}, "model must be one of 'paper', 'improved', 'trajectory', 'platoon'; got 'kalman'"),
    ({"model": "improved", "cycle_s": 0.0}, "cycle_s must be a number > 0, got 0.0"),
    ({"model": "improved", "green_s": 200.0}, "green_s must be a number in (0, 120], got 200.0"),
    ({"model": "improved", "cycle_s": 90.0, "green_s": 100.0}, "green_s must be a number in (0, 90], got 100.0"),
    ({"model": "improved", "green_start_s": math.inf}, "green_start_s must be a finite number, got inf"),
    ({"model": "improved", "sat_headway_s": 0.0}, "sat_headway_s must be a number > 0, got 0.0"),
    ({"model": "improved", "features": ("fifo", "nope")},
     f"features must be a tuple of {FEATURE_NAMES}, got ('fifo', 'nope')"),
    ({"model": "improved", "features": "fifo"}, f"features must be a tuple of {FEATURE_NAMES}, got 'fifo'"),
    ({"model": "improved", "profile_cycles": 0}, "profile_cycles must be an integer >= 1, got 0"),
    ({"model": "trajectory", "sat_headway_s": -2.0}, "sat_headway_s must be a number > 0, got -2.0"),
]


@pytest.mark.parametrize("kwargs, message", COMMON_BAD)
def test_config_rejects_a_bad_common_value_on_construction(kwargs, message):
    with pytest.raises(InputError) as err:
        FilterConfig(**kwargs)
    assert str(err.value) == message


@pytest.mark.parametrize("kwargs, message", MODEL_BAD)
def test_a_model_rejects_its_bad_parameters_wherever_the_config_meets_it(approach, kwargs, message):
    config = FilterConfig(rho=0.3, **kwargs)  # construction checks only what every model reads
    meets = {"check_config": check_config, "make_estimator": lambda c: make_estimator(c, 0.0, Stretch(200.0)),
             "StreamingEstimator": StreamingEstimator, "run_batch": lambda c: run_batch(approach, approach.is_probe, c)}
    for where, meet in meets.items():
        with pytest.raises(InputError) as err:
            meet(config)
        assert str(err.value) == message, where


def test_a_model_checks_only_the_parameters_it_reads():
    # the paper's filter reads no signal, headway or feature; the trajectory model reads the headway prior only
    assert check_config(FilterConfig(rho=0.3, green_s=500.0, features=("nope",), profile_cycles=0)) is MODELS["paper"]
    assert check_config(FilterConfig(rho=0.3, model="trajectory", green_s=500.0)) is MODELS["trajectory"]
    assert set(DEFAULT_FEATURES) <= set(FEATURES)
    assert check_config(FilterConfig(rho=0.3, model="improved", features=["fifo", "clip"])).name == "improved"
    with pytest.raises(TypeError):
        FilterConfig(rho=0.3, sampel_size=5)  # a typo in a keyword is an error
    assert FilterConfig(rho=np.float64(0.3), sample_size=np.int64(5)).sample_size == 5  # numpy numbers are numbers


def test_committed_configs_read_back_to_the_same_fields_and_pass_their_models_checks():
    """Every policy of the library trained on estimates: its estimator's fields (every field, the improved model's
    too) read back to the same JSON and pass the checks of every model."""
    estimators = [(path, json.loads(path.read_text())["ppo"]["env"]["estimator"])
                  for path in sorted((ROOT / "results" / "models").glob("*/config.json"))]
    estimators = [(path, fields) for path, fields in estimators if fields is not None]
    assert len(estimators) >= 10
    for path, fields in estimators:
        config = FilterConfig(**fields)
        assert json.loads(json.dumps(asdict(config))) == fields, path
        assert isinstance(config.features, tuple) and len(fields) == len(asdict(config))
        for name in MODELS:
            assert check_config(replace(config, model=name)).name == name


def test_trips_and_event_streams_refuse_what_cannot_be_counted():
    for kwargs, message in ((dict(vehicle_id=[], entry=[], exit=[]), "no vehicles"),
                            (dict(vehicle_id=["a", "a"], entry=[0.0, 1.0], exit=[5.0, 6.0]), "unique"),
                            (dict(vehicle_id=["a"], entry=[0.0], exit=[5.0], middle=[9.0]), "between entry and exit"),
                            (dict(vehicle_id="a", entry=0.0, exit=5.0), "1-D")):
        with pytest.raises(InputError, match=message):
            Trips(**kwargs)
    est = StreamingEstimator(FilterConfig(rho=0.3), start_time=0.0)
    with pytest.raises(ValueError, match="finite"):
        est.probe_entered(float("nan"))
    with pytest.raises(ValueError, match="finite"):
        est.probe_exited(10.0, entry_time=float("inf"))


event_streams = st.lists(
    st.tuples(st.floats(0, 3000, allow_nan=False), st.floats(0, 400, allow_nan=False), st.booleans(),
              st.floats(0, 1)),
    min_size=1, max_size=120)


@settings(max_examples=int(os.environ.get("HYPOTHESIS_EXAMPLES", "150")), deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(events=event_streams, n=st.integers(1, 8), rho=st.floats(0.05, 1.0),
       interval=st.one_of(st.just("variable"), st.floats(1.0, 400.0)),
       rho_source=st.sampled_from(["fixed", "entrance", "middle", "exit"]),
       step=st.sampled_from([0.0, 1.0]), model=st.sampled_from(["paper", "improved"]))
def test_random_event_streams_give_finite_outputs_and_p_never_increases(events, n, rho, interval, rho_source, step,
                                                                        model):
    entry = np.array([e[0] for e in events])
    exit_ = entry + np.array([e[1] for e in events])
    if step:
        entry, exit_ = np.floor(entry), np.ceil(exit_)  # ties, as in a simulator's records
    middle = entry + (exit_ - entry) * np.array([e[3] for e in events])
    probe = np.array([e[2] for e in events])
    trips = Trips(vehicle_id=np.arange(len(events)).astype(str), entry=entry, exit=exit_, middle=middle)
    cfg = FilterConfig(rho=rho, sample_size=n, interval=interval, rho_source=rho_source, model=model,
                       cycle_s=120.0 if model == "improved" else None, green_s=60.0 if model == "improved" else None)
    res = run_batch(trips, probe, cfg)
    k = int(res.estimates[0])
    for name in ("prior", "posterior", "gain", "variance", "travel_time", "truth"):
        assert np.all(np.isfinite(getattr(res, name))), name
    var = np.concatenate([[cfg.p0], res.variance[0, :k]])
    if model == "paper":  # Q = 0: P never increases (the improved model adds process noise)
        assert np.all(np.diff(var) <= 1e-12)
    assert np.all(var >= 0)
    stream = feed_streaming(trips, probe, cfg, float(entry.min()), float(exit_.max()))
    assert len(stream.records) == k
    np.testing.assert_allclose([r.posterior for r in stream.records], res.posterior[0, :k], atol=1e-6, rtol=1e-9)


def test_a_probe_entering_at_t0_is_counted_in_the_first_interval():
    trips = Trips(vehicle_id=np.array(["a", "b"]), entry=[0.0, 5.0], exit=[30.0, 40.0], is_probe=[True, True])
    res = run_batch(trips, trips.is_probe, FilterConfig(rho=1.0, sample_size=2))
    assert res.probe_arrivals[0, 0] == 2 and res.probe_departures[0, 0] == 2
    assert res.prior[0, 0] == 5.0  # conservation: both came and both left
    est = StreamingEstimator(FilterConfig(rho=1.0, sample_size=2), start_time=0.0)
    est.probe_entered(0.0)
    est.advance(0.0)
    assert est.estimate() == 6.0


def test_the_improved_grid_follows_the_signal_and_falls_back_without_it(approach):
    """``follow_signal``: between instants the improved estimate depends on the read's time (streaming == batch is the
    grid test above); without the greens, or without the feature, it is the state equation over the probe counts."""
    probe = approach.is_probe
    t0 = float(approach.entry.min())
    cfg = FilterConfig(rho=0.3, model="improved", cycle_s=120.0, green_s=60.0)
    assert "follow_signal" in cfg.features
    follow = score_grid(run_batch(approach, probe, cfg, score_from=t0 + 300.0), keep=True).estimate[0]
    off = FilterConfig(rho=0.3, model="improved", cycle_s=120.0, green_s=60.0,
                       features=tuple(f for f in cfg.features if f != "follow_signal"))
    carried = score_grid(run_batch(approach, probe, off, score_from=t0 + 300.0), keep=True).estimate[0]
    assert np.abs(follow - carried).max() > 1.0
    # a streaming read between instants: the same counts, later in the signal, give another estimate
    est = StreamingEstimator(cfg, start_time=t0)
    for t, kind, i in sorted([(float(approach.entry[i]), 0, i) for i in np.flatnonzero(probe)]
                             + [(float(approach.exit[i]), 1, i) for i in np.flatnonzero(probe)]):
        if t > t0 + 1200.0:
            break
        if kind == 0:
            est.probe_entered(t)
        else:
            est.probe_exited(t, approach.entry[i], approach.middle[i])
        est.advance(t)
    reads = [est.estimate(t0 + 1200.0 + s) for s in (0.0, 30.0, 60.0, 90.0)]
    assert len(set(np.round(reads, 9))) > 1
    # the paper's model ignores the time: Eq. 15 at any read
    paper = StreamingEstimator(FilterConfig(rho=0.3, cycle_s=120.0, green_s=60.0), start_time=0.0)
    paper.probe_entered(1.0)
    assert paper.estimate(1.0) == paper.estimate(500.0) == pytest.approx(5.0 + 1 / 0.5)


def test_the_streaming_variance_is_p_plus_the_probe_events_carried_forward_since_the_last_instant():
    cfg = FilterConfig(rho=0.25, p0=3.0, rho_min=0.5, sample_size=2)  # the state's rho is max(0.25, 0.5)
    est = StreamingEstimator(cfg, 0.0)
    assert est.variance() == 3.0
    est.probe_entered(1.0)
    est.probe_entered(2.0)
    assert est.variance() == pytest.approx(3.0 + 2 * 0.5 / 0.25)  # two probes of 1 / 0.5 vehicles each, binomial
    est.probe_exited(10.0, 1.0)
    est.probe_exited(12.0, 2.0)
    (record,) = est.advance(12.0)
    assert record.updated and est.variance() == pytest.approx(record.variance)  # the filter's own P+ at t_k
    assert record.variance < 3.0 + 4 * 0.5 / 0.25  # the travel-time measurement took variance off
    for name in ("paper", "improved"):
        assert make_estimator(replace(cfg, model=name, cycle_s=90.0), 0.0).variance() == 3.0
