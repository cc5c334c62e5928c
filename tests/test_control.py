"""Rule-based controllers without scenario truth: max pressure's lane form on a hand-built case, no demand read,
Webster from measured flows, and the env's outgoing-lane and stop-bar fields they read (true = SUMO's lanes,
estimated = probes only)."""

from __future__ import annotations

import numpy as np
import pytest

from agents import (
    DetectorFixedTimeController,
    LongestQueueController,
    MaxPressureController,
    ProbeFixedTimeController,
    downstream_weights,
    make_controller,
    measured_ratios,
    phase_weights,
    webster_plan,
)
from envs.intersection import ProbeCountIntersectionEnv

SHORT = 300.0


def _obs(env, counts, green: int, elapsed_s: float) -> np.ndarray:
    u = env.unwrapped
    n, g = len(u.units), len(u.green_states)
    obs = np.zeros(n + g + 1, dtype=np.float32)
    obs[:n] = np.asarray(counts) / u.jam_capacities
    obs[n + green] = 1.0
    obs[-1] = elapsed_s / u.timing["max_green"]
    return obs


def test_pressure_is_each_groups_count_minus_the_lanes_it_feeds_on_a_hand_built_case(make_env):
    """N-S through groups hold 6 + 6, N-S left 7 + 7; the lefts' outgoing lanes hold 10 each: greedy (no
    downstream) picks the lefts, max pressure the through green (12 - 0 against 14 - 20)."""
    env = make_env(episode_seconds=SHORT)  # static facts only: SUMO is not started
    names = env.count_names
    counts = np.zeros(len(names))
    for name, value in (("N2C_0", 6), ("S2C_0", 6), ("N2C_1", 7), ("S2C_1", 7)):
        counts[names.index(name)] = value
    lanes = env.outgoing_lanes
    outgoing = np.zeros(len(lanes))
    outgoing[lanes.index("C2E_1")] = 10  # fed by the N left
    outgoing[lanes.index("C2W_1")] = 10  # fed by the S left
    departures = np.zeros(len(names))
    info = {"phase": 2, "in_transition": False, "sim_time": 100.0, "outgoing_counts": outgoing,
            "departures": departures}
    obs = _obs(env, counts, green=2, elapsed_s=30.0)
    mp = MaxPressureController(switch_threshold=0.0, max_red_s=None)
    lq = LongestQueueController(switch_threshold=0.0, max_red_s=None)
    for c in (mp, lq):
        c.reset(env)
    assert mp.scores(counts, outgoing) == pytest.approx([12.0, -6.0, 0.0, 0.0])
    assert lq.scores(counts, outgoing) == pytest.approx([12.0, 14.0, 0.0, 0.0])
    assert mp.act(obs, info) == 0
    assert lq.act(obs, info) == 1
    # a shared through + right lane: each of its two links subtracts half of the lane it feeds
    d = downstream_weights(env)
    assert d[0, lanes.index("C2S_0")] == pytest.approx(0.5 + 0.0)  # N through (W right is green in phase 2)
    assert d[2, lanes.index("C2S_0")] == pytest.approx(0.5)
    # the switch threshold holds the current green
    held = MaxPressureController(switch_threshold=15.0, max_red_s=None)
    held.reset(env)
    assert held.act(obs, info) == 2
    # so does a green that still discharges: 3 vehicles crossed the E-W through stop bars in the last step
    discharging = MaxPressureController(switch_threshold=0.0, max_red_s=None, hold_departures=3.0)
    discharging.reset(env)
    assert discharging.act(obs, info) == 0
    departures[names.index("E2C_0")] = 2
    departures[names.index("W2C_0")] = 1
    assert discharging.act(obs, info) == 2
    departures[names.index("N2C_1")] = 5  # not a stop bar of the current green
    departures[names.index("W2C_0")] = 0
    assert discharging.act(obs, info) == 0


def test_approach_counts_are_split_by_lane_shares_not_turning_shares(make_env):
    env = make_env(episode_seconds=SHORT, granularity="approach")
    w = phase_weights(env)
    assert w.shape == (4, 4)
    # N: lane 0 (right + through) green in phase 0, lane 1 (left) in phase 1: half each, whatever the demand
    assert w[0, 0] == pytest.approx(0.5) and w[1, 0] == pytest.approx(0.5)
    assert np.allclose(w.sum(axis=0), 1.0)


class _ScrambledDemandEnv(ProbeCountIntersectionEnv):
    """The default scenario with its demand facts replaced by nonsense (a controller must not read them)."""

    @property
    def demand_veh_h(self):
        return {edge: {"left": 3000.0, "through": 1.0, "right": 1.0} for edge in self.approach_ids}

    @property
    def period_demand_veh_h(self):
        return [{"begin": 0.0, "end": 1e9, "demand": self.demand_veh_h}]


@pytest.mark.slow
@pytest.mark.parametrize("granularity", ["lane", "approach"])
def test_no_demand_is_read_an_env_with_scrambled_demand_gets_the_same_actions(make_env, tmp_path, granularity):
    def actions(env) -> list[int]:
        out = []
        for c in (MaxPressureController(), LongestQueueController(), DetectorFixedTimeController(period_s=60.0)):
            obs, info = env.reset(seed=21000)
            c.reset(env)
            for _ in range(40):
                out.append(c.act(obs, info))
                obs, *_, info = env.step(out[-1])
        env.close()
        return out

    plain = actions(make_env(episode_seconds=SHORT, observation="true", granularity=granularity))
    scrambled = _ScrambledDemandEnv(episode_seconds=SHORT, observation="true", granularity=granularity,
                                    cache_dir=str(tmp_path / "cache"))
    try:
        assert actions(scrambled) == plain
    finally:
        scrambled.close()
    assert len(set(plain)) > 1


def test_webster_from_measured_flows_on_known_counts(make_env):
    env = make_env(episode_seconds=SHORT)
    c = DetectorFixedTimeController(period_s=900.0)
    c.reset(env)
    names = env.count_names
    departures = np.zeros(len(names))
    # 900 s: through + right lanes N 150 (600 veh/h), S 120, E 75 (300 veh/h), W 60; lefts N 25 (100 veh/h), W 10
    for name, n in (("N2C_0", 150), ("S2C_0", 120), ("E2C_0", 75), ("W2C_0", 60), ("N2C_1", 25), ("W2C_1", 10)):
        departures[names.index(name)] = n
    y = measured_ratios(departures * 4, [1] * len(names), phase_weights(env), 1800.0)
    assert y == pytest.approx([600 / 1800, 100 / 1800, 300 / 1800, 40 / 1800])
    cycle, greens = c.plan_from(departures)
    assert cycle == 20 + sum(greens) and all(g % 5 == 0 and 10 <= g <= 60 for g in greens)
    assert greens[0] > greens[2] >= greens[1] >= greens[3]
    assert all(yp * cycle <= 0.9 * g + 1e-9 for yp, g in zip(y, greens))  # no green planned above 0.9
    webster_cycle, _ = webster_plan(y, 20, 10, 60, step=5)
    assert cycle >= webster_cycle
    # act() counts a period's detector arrivals and re-times at its end; the probe variant scales by 1 / rho
    for ctrl, key, scale in ((DetectorFixedTimeController(period_s=60.0), "detector_arrivals", 1.0),
                             (ProbeFixedTimeController(period_s=60.0), "probe_arrivals", 1 / env.filter_config.rho)):
        ctrl.reset(env)
        zero = np.zeros(len(names))
        per_step = np.arange(len(names), dtype=float)
        for k in range(1, 13):  # 12 decisions of 5 s: one period
            info = {"phase": 0, "in_transition": False, "sim_time": 5.0 * k, "detector_arrivals": zero,
                    "probe_arrivals": zero, "detector_departures": zero, "probe_departures": zero, key: per_step}
            ctrl.act(_obs(env, zero, 0, 5.0), info)
        assert len(ctrl.plans) == 2 and ctrl.plans[0][1] == (20.0,) * 4
        assert ctrl.plans[1][2] == pytest.approx(per_step * 12 * scale * 60)  # veh/h
    with pytest.raises(ValueError, match="measure"):
        make_controller("fixed-detector", measure="queues")


@pytest.mark.slow
def test_outgoing_counts_and_departures_are_sumos_in_true_mode_and_probes_only_in_estimated(make_env):
    env = make_env(episode_seconds=SHORT, observation="true")
    obs, info = env.reset(seed=21001)
    api = env.unwrapped.sumo_api
    lanes = env.outgoing_lanes
    seen = departed = 0.0
    for k in range(60):
        obs, _r, _t, trunc, info = env.step((k // 4) % 4)
        sumo = np.array([api.lane.getLastStepVehicleNumber(lane) for lane in lanes], dtype=float)
        assert np.array_equal(info["outgoing_counts"], sumo) and np.array_equal(info["true_outgoing_counts"], sumo)
        assert np.array_equal(info["departures"], info["detector_departures"])
        seen += sumo.sum()
        departed += info["detector_departures"].sum()
    assert seen > 50
    assert departed == info["episode_summary"]["throughput_veh"]  # every stop-bar crossing, once
    env.close()
    env = make_env(episode_seconds=SHORT, observation="estimated", lmp=0.3)
    obs, info = env.reset(seed=21001)
    api = env.unwrapped.sumo_api
    rho = env.filter_config.rho
    probes_seen = 0.0
    for k in range(60):
        obs, _r, _t, trunc, info = env.step((k // 4) % 4)
        probes = np.array([sum(env.unwrapped.junction.tracker.is_probe(v) for v in api.lane.getLastStepVehicleIDs(lane))
                           for lane in lanes], dtype=float)
        assert np.array_equal(info["probe_outgoing_counts"], probes)
        assert np.allclose(info["outgoing_counts"], probes / rho)
        assert np.allclose(info["departures"], info["probe_departures"] / rho)
        assert np.allclose(info["arrivals"], info["probe_arrivals"] / rho)
        assert np.all(info["probe_departures"] <= info["detector_departures"])
        probes_seen += probes.sum()
    assert probes_seen > 0


@pytest.mark.slow
def test_estimated_mode_controllers_read_no_truth_and_fixed_probe_no_detector(make_env):
    """Scrambling the truth (and, for fixed-probe, the detector) fields of info changes no action."""
    env = make_env(episode_seconds=SHORT, observation="estimated", lmp=0.3)
    truth = ("true_counts", "true_lane_counts", "true_outgoing_counts", "queue_veh", "delay_s", "waiting_time_s",
             "detector_departures", "detector_arrivals")

    def actions(controller, scramble: bool) -> list[int]:
        obs, info = env.reset(seed=21002)
        controller.reset(env)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(60):
            seen = dict(info)
            if scramble:
                for key in truth:
                    seen[key] = rng.random(np.shape(info[key])) * 100 if np.ndim(info[key]) else 1e6
            out.append(controller.act(obs, seen))
            obs, *_, info = env.step(out[-1])
        return out

    for make in (MaxPressureController, LongestQueueController, lambda: ProbeFixedTimeController(period_s=60.0)):
        assert actions(make(), False) == actions(make(), True)
