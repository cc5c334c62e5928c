"""The SUMO simulation layer: network, known-time trips, signal plan, calibration, cache, seeds."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from estimation.sim import run as sim_run
from estimation.sim.approach import (
    CALIBRATED_VTYPE,
    CAPACITY_VEH_H,
    FEEDER_M,
    HETEROGENEOUS_DRIVERS,
    SATURATION_FLOW_VEH_H,
    SPEED_LIMIT_MS,
    DriverMix,
    build_network,
    downstream_timing,
)
from estimation.sim.calibrate import calibrate
from estimation.sim.demand import poisson_departures, routes_xml
from estimation.sim.headways import HeadwayStats, queue_headways
from estimation.sim.run import (
    Scenario,
    empirical_standin,
    load_meta,
    simulate_many,
    simulate_scenario,
    trips_path,
    vc_scenario,
)
from estimation.trips import InputError, read_trips_csv

ROOT = Path(__file__).resolve().parents[1]


def test_import_starts_nothing_and_reads_no_environment() -> None:
    code = (
        "import os, sys; before = dict(os.environ); import estimation.sim, estimation.sim.calibrate;"
        "loaded = [m for m in ('libsumo', 'traci', 'sumolib', 'sumo') if m in sys.modules];"
        "assert not loaded, loaded; assert dict(os.environ) == before"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
def test_network_has_the_papers_geometry_and_signals(tmp_path: Path) -> None:
    net = build_network(150, tmp_path, offset_s=90)
    root = ET.parse(net).getroot()
    lane = root.find("./edge[@id='approach']/lane")
    assert float(lane.get("length")) == pytest.approx(150.0)
    assert float(lane.get("speed")) == pytest.approx(40 / 3.6, abs=1e-3)
    internal = [float(l.get("length")) for l in root.findall("./edge[@function='internal']/lane")]
    assert internal and max(internal) <= 0.11  # the stop bar is the end of the approach lane
    plans = {t.get("id"): t for t in root.findall("tlLogic")}
    assert set(plans) == {"up", "down"}
    for plan in plans.values():
        assert [(float(p.get("duration")), p.get("state")) for p in plan.findall("phase")] == [(57, "G"), (3, "y"), (60, "r")]
    # the downstream green starts at 0, the upstream one 90 s earlier (SUMO's offset delays a program)
    assert float(plans["down"].get("offset")) == 0 and float(plans["up"].get("offset")) == 30
    mtime = net.stat().st_mtime_ns
    assert build_network(150, tmp_path, offset_s=90) == net and net.stat().st_mtime_ns == mtime


@pytest.mark.slow
def test_free_flow_trips_match_length_over_speed(tmp_path: Path) -> None:
    """Three vehicles released on green at 40 km/h: times are exactly L/v apart."""
    departures = (0.0, 4.0, 8.0)
    length = 150.0
    scenario = Scenario(length, 0, seed=1, duration_s=60, warmup_s=0, offset_s=0, drivers=None,
                        vtype=replace(CALIBRATED_VTYPE, sigma=0.0), departures=departures)
    trips = simulate_scenario(scenario, tmp_path)
    assert list(trips.vehicle_id) == ["v000000", "v000001", "v000002"]  # every vehicle, once
    step = scenario.step_s
    assert np.all(trips.entry <= trips.middle) and np.all(trips.middle <= trips.exit)
    # front leaves the feeder start (minus the car length) at the speed limit, one step after departing
    feeder_s = (FEEDER_M - CALIBRATED_VTYPE.length) / SPEED_LIMIT_MS
    assert np.abs(trips.entry - (np.array(departures) + feeder_s)) == pytest.approx(0, abs=2 * step)
    # E1 times are interpolated inside the step, so the known travel times come out to the ms
    half = length / 2 / SPEED_LIMIT_MS
    assert trips.middle - trips.entry == pytest.approx([half] * 3, abs=0.01)
    assert trips.exit - trips.middle == pytest.approx([half] * 3, abs=0.01)
    assert np.diff(trips.entry) == pytest.approx(np.diff(departures), abs=0.01)
    assert load_meta(scenario, tmp_path)["dropped_on_approach_at_end"] == 0


@pytest.mark.slow
def test_red_light_holds_vehicle_until_green(tmp_path: Path) -> None:
    """A vehicle reaching the stop bar on red crosses it only after the downstream green starts."""
    scenario = Scenario(150, 0, seed=1, duration_s=200, warmup_s=0, offset_s=0, drivers=None,
                        vtype=replace(CALIBRATED_VTYPE, sigma=0.0), departures=(25.0,))
    trips = simulate_scenario(scenario, tmp_path)
    # up: green until 57, so it enters at ~52 s; down: red 60-120, so it waits at the stop bar
    assert trips.entry[0] == pytest.approx(25 + (FEEDER_M - 5) / SPEED_LIMIT_MS, abs=1.0)
    assert 120.0 < trips.exit[0] < 124.0
    assert trips.middle[0] - trips.entry[0] == pytest.approx(75 / SPEED_LIMIT_MS, abs=0.01)


@pytest.mark.slow
def test_stop_bar_crossings_follow_the_reported_signal_plan(tmp_path: Path) -> None:
    scenario = vc_scenario(200, 0.9, seed=5, duration_s=1800, warmup_s=600)
    trips = simulate_scenario(scenario, tmp_path)
    timing = scenario.timing
    assert timing == downstream_timing(600) and timing.green_start_s == 0  # 600 s = 5 cycles
    assert (timing.cycle_s, timing.green_s, timing.yellow_s, timing.red_s) == (120, 57, 3, 60)
    phase = (trips.exit - timing.green_start_s) % timing.cycle_s
    # every crossing during green or the following yellow (a vehicle unable to stop), never on red
    assert np.all(phase <= timing.green_s + timing.yellow_s + scenario.step_s)
    assert np.mean(phase > timing.green_s) < 0.05
    # the window is [0, duration]; the warm-up's vehicles are kept (negative times), so the
    # approach is empty at the first entry and the truth is exact everywhere
    assert np.any(trips.exit < 0) and np.any((trips.entry < 0) & (trips.exit > 0))
    assert np.all(trips.entry < scenario.duration_s) and trips.entry.min() >= -scenario.warmup_s
    assert trips.truth([trips.entry.min() - 1e-9])[0] == 0
    assert np.all(np.diff(trips.entry) >= 0)
    counts = trips.truth(np.arange(0, scenario.duration_s, 1.0))
    assert counts.min() >= 0 and counts.max() <= 200 / 6.25 + 1  # jam density bounds the count


@pytest.mark.slow
def test_calibration_within_five_percent_on_a_short_run(tmp_path: Path) -> None:
    result = calibrate(duration_s=1200, seed=3, cache_dir=tmp_path)
    assert result.headways >= 50
    assert abs(result.saturation_flow_veh_h / SATURATION_FLOW_VEH_H - 1) <= 0.05, result.report()
    assert abs(result.capacity_veh_h / CAPACITY_VEH_H - 1) <= 0.05, result.report()


@pytest.mark.slow
def test_uncalibrated_krauss_default_is_outside_five_percent(tmp_path: Path) -> None:
    """The calibration check can fail: SUMO's default tau = 1 s discharges far faster than 1800 veh/h."""
    result = calibrate(duration_s=1200, seed=3, cache_dir=tmp_path, vtype=replace(CALIBRATED_VTYPE, tau=1.0))
    assert result.saturation_flow_veh_h > 1.05 * SATURATION_FLOW_VEH_H


@pytest.mark.slow
def test_cache_returns_identical_trips_without_simulating(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = vc_scenario(74, 0.5, seed=2, duration_s=900, warmup_s=240)
    first = simulate_scenario(scenario, tmp_path)
    path = trips_path(scenario, tmp_path)
    mtime = path.stat().st_mtime_ns

    def no_sumo(*args: object, **kwargs: object) -> None:
        raise AssertionError("simulated although the scenario is cached")

    monkeypatch.setattr(sim_run, "_run_in_workers", no_sumo)
    second = simulate_scenario(scenario, tmp_path)
    assert path.stat().st_mtime_ns == mtime
    for name in ("vehicle_id", "entry", "exit", "middle"):
        assert np.array_equal(getattr(first, name), getattr(second, name))
    assert np.array_equal(read_trips_csv(path).exit, first.exit)
    # any parameter that changes the run changes the key
    assert trips_path(replace(scenario, seed=3), tmp_path) != path
    assert trips_path(replace(scenario, vtype=replace(scenario.vtype, tau=1.2)), tmp_path) != path
    assert trips_path(replace(scenario, step_s=1.0), tmp_path) != path
    assert trips_path(replace(scenario, drivers=None), tmp_path) != path
    assert trips_path(replace(scenario, upstream_signal=False), tmp_path) != path
    assert trips_path(replace(scenario, drivers=replace(scenario.drivers, tau_cv=0.4)), tmp_path) != path
    with pytest.raises(AssertionError):
        simulate_scenario(replace(scenario, seed=3), tmp_path)


@pytest.mark.slow
def test_same_seed_same_trips_different_seed_different(tmp_path: Path) -> None:
    a = vc_scenario(150, 0.7, seed=10, duration_s=900, warmup_s=240)
    b = replace(a, seed=11)
    trips_a, trips_b, repeat = simulate_many([a, b, a], workers=2, cache_dir=tmp_path / "one")
    again = simulate_scenario(a, tmp_path / "two")  # simulated afresh in another cache
    for name in ("vehicle_id", "entry", "exit", "middle"):
        assert np.array_equal(getattr(trips_a, name), getattr(again, name))
        assert np.array_equal(getattr(trips_a, name), getattr(repeat, name))
    assert len(trips_a) != len(trips_b) or not np.array_equal(trips_a.exit, trips_b.exit)
    assert load_meta(a, tmp_path / "one")["key"] == a.key()


def test_poisson_demand_is_seeded_and_at_the_requested_rate() -> None:
    a = poisson_departures(650, 36000, seed=4)
    assert np.array_equal(a, poisson_departures(650, 36000, seed=4))
    assert not np.array_equal(a[:50], poisson_departures(650, 36000, seed=5)[:50])
    assert len(a) == pytest.approx(6500, rel=0.04) and np.all(np.diff(a) > 0) and 0 < a[0] and a[-1] < 36000
    standin = empirical_standin(seed=1)
    assert (standin.length_m, standin.flow_veh_h, standin.duration_s) == (74, 650, 4500)
    expected = standin.flow_veh_h * standin.duration_s / 3600
    assert expected == pytest.approx(813, abs=1)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Scenario(5, 500, 1), "approach length"),
        (lambda: Scenario(400, -1, 1), "flow_veh_h"),
        (lambda: Scenario(400, 500, -1), "seed"),
        (lambda: Scenario(400, 500, 1, step_s=2), "step_s"),
        (lambda: Scenario(400, 500, 1, offset_s=120), "offset"),
        (lambda: vc_scenario(400, 3, 1), "v/c"),
        (lambda: replace(CALIBRATED_VTYPE, sigma=2), "sigma"),
        (lambda: DriverMix(tau_cv=-0.1), "tau_cv"),
        (lambda: DriverMix(startup_delay_sd=0.2), "startup_delay_sd"),
        (lambda: Scenario(400, 500, 1, drivers="mixed"), "drivers"),
        (lambda: simulate_many([Scenario(400, 500, 1)], workers=0), "workers"),
    ],
)
def test_bad_input_is_one_clear_line(make, message: str) -> None:
    with pytest.raises(InputError) as info:
        make()
    assert message in str(info.value) and "\n" not in str(info.value)


@pytest.mark.slow
def test_calibrate_command_prints_paper_next_to_sumo(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "estimation.sim", "calibrate", "--duration", "1200", "--cache-dir", str(tmp_path)],
        cwd=tmp_path, capture_output=True, text=True, env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert "1800.0" in proc.stdout and "855.0" in proc.stdout and "within 5%" in proc.stdout
    bad = subprocess.run([sys.executable, "-m", "estimation.sim", "simulate", "--length", "1", "--vc", "1"],
                         cwd=tmp_path, capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "approach length" in bad.stderr


def test_driver_mix_is_drawn_from_the_seed_and_keeps_the_jam_spacing() -> None:
    a = HETEROGENEOUS_DRIVERS.draw(CALIBRATED_VTYPE, 2000, np.random.default_rng([3, 7]))
    assert a == HETEROGENEOUS_DRIVERS.draw(CALIBRATED_VTYPE, 2000, np.random.default_rng([3, 7]))
    assert a != HETEROGENEOUS_DRIVERS.draw(CALIBRATED_VTYPE, 2000, np.random.default_rng([4, 7]))
    tau = np.array([t.tau for t in a])
    spacing = np.array([t.length + t.minGap for t in a])
    assert tau.min() >= HETEROGENEOUS_DRIVERS.tau_floor and tau.std() > 0.3
    assert tau.mean() == pytest.approx(CALIBRATED_VTYPE.tau, rel=0.05)
    assert spacing == pytest.approx(CALIBRATED_VTYPE.length + CALIBRATED_VTYPE.minGap, abs=2e-3)  # the jam density
    assert len({t.minGap for t in a}) > 100 and min(t.minGap for t in a) >= 0.5


def test_routes_give_each_vehicle_its_own_driver_or_one_type() -> None:
    one = ET.fromstring(routes_xml([1.0, 2.0, 3.0], CALIBRATED_VTYPE))
    assert [v.get("id") for v in one.iter("vType")] == ["car"]
    mixed = ET.fromstring(routes_xml([1.0, 2.0, 3.0], CALIBRATED_VTYPE, HETEROGENEOUS_DRIVERS, seed=5))
    types = {t.get("id"): t for t in mixed.iter("vType")}
    vehicles = list(mixed.iter("vehicle"))
    assert [v.get("type") for v in vehicles] == ["d000000", "d000001", "d000002"] and set(types) == {
        v.get("type") for v in vehicles}
    assert len({t.get("tau") for t in types.values()}) == 3
    again = routes_xml([1.0, 2.0, 3.0], CALIBRATED_VTYPE, HETEROGENEOUS_DRIVERS, seed=5)
    assert again == routes_xml([1.0, 2.0, 3.0], CALIBRATED_VTYPE, HETEROGENEOUS_DRIVERS, seed=5)
    assert again != routes_xml([1.0, 2.0, 3.0], CALIBRATED_VTYPE, HETEROGENEOUS_DRIVERS, seed=6)


def test_queue_headways_skip_the_start_up_and_pool_the_greens(synthetic) -> None:
    trips = synthetic(seed=3, vehicles=900, headway_s=2.2, discharge_s=2.0, step=0.001)  # oversaturated
    onsets = [k * 120.0 for k in range(1, 15)]
    h, queues = queue_headways(trips, 36.0 * SPEED_LIMIT_MS, onsets, 57.0)
    assert len(queues) == len(onsets) and min(queues) > 10
    assert len(h) == sum(q - 5 for q in queues)  # the first four queued vehicles' headways are left out
    stats = HeadwayStats.of(h, len(onsets))
    assert stats.mean_s == pytest.approx(2.0, abs=0.01) and stats.sd_s < 0.01 and stats.count == len(h)
    with pytest.raises(InputError, match="only 3"):
        HeadwayStats.of([2.0, 2.0, 2.0], 1)


@pytest.mark.parametrize("args, message", [
    (["--seed", "-1"], "--seed: must be an integer"),
    (["--vc", "0"], "--vc: must be"),
    (["--duration", "10"], "--duration: must be"),
    (["--scenario", "env"], "unrecognized arguments"),
    (["--drivers", "some"], "invalid choice"),
])
def test_headways_command_bad_arguments_are_one_line_exit_2(args, message) -> None:
    """``estimation.sim headways`` measures the study's approach only (the env's: ``train.headways``)."""
    proc = subprocess.run([sys.executable, "-m", "estimation.sim", "headways", *args], cwd=ROOT, capture_output=True,
                          text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and message in proc.stderr


def headways_json(tmp_path: Path, *args: str) -> dict:
    import json

    proc = subprocess.run([sys.executable, "-m", "estimation.sim", "headways", "--json", "--cache-dir", str(tmp_path),
                           *args], cwd=tmp_path, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.slow
def test_study_headways_spread_as_in_the_field_and_one_type_does_not(tmp_path: Path) -> None:
    mixed = headways_json(tmp_path, "--seed", "2", "--vc", "1.1", "--duration", "1800")
    assert mixed["count"] >= 200
    assert 0.4 <= mixed["sd_s"] <= 0.8, mixed
    assert 1.85 <= mixed["mean_s"] <= 2.15, mixed  # about 1800 veh/h/lane
    assert mixed["median_s"] < mixed["mean_s"]  # right-skewed, as field headways
    one = headways_json(tmp_path, "--seed", "2", "--vc", "1.1", "--duration", "1800", "--drivers", "one")
    assert one["sd_s"] < 0.1 and one["mean_s"] == pytest.approx(2.0, abs=0.05)


@pytest.mark.slow
def test_env_default_scenario_headways_spread_as_in_the_field(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "train.headways", "--json", "--cache-dir", str(tmp_path), "--seed", "3"],
                          cwd=tmp_path, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr
    env = __import__("json").loads(proc.stdout)
    assert env["count"] >= 200 and set(env["lanes"]) == {"N2C_0", "E2C_0", "S2C_0", "W2C_0"}
    assert 0.4 <= env["sd_s"] <= 0.8, env
    assert 1.85 <= env["mean_s"] <= 2.2, env
