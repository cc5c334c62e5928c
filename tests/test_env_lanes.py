"""Lane groups and the probe trajectory feed of ProbeCountIntersection-v0 (real SUMO)."""

from __future__ import annotations

import numpy as np
import pytest

from envs.network import DISCHARGING

pytestmark = pytest.mark.slow


class Recorder:
    """A bring-your-own estimator that keeps every call, with positions and the signal."""

    def __init__(self, start_time, unit):
        self.unit = unit
        self.calls = []
        self.n = 0

    def probe_entered(self, t):
        self.calls.append(("entered", t))
        self.n += 1

    def probe_exited(self, t, entry_time, middle_time=None):
        self.calls.append(("exited", t, entry_time))
        self.n -= 1

    def probe_left(self, t):
        self.calls.append(("left", t))
        self.n -= 1

    def probe_position(self, t, probe, distance_m, speed_mps, lane):
        self.calls.append(("position", t, probe, distance_m, speed_mps, lane))

    def signal_changed(self, t, green):
        self.calls.append(("signal", t, green))

    def loop_passed(self, t, vehicles, probes):
        self.calls.append(("loop", t))

    def advance(self, now):
        pass

    def estimate(self):
        return float(self.n)


def _run(make_env, steps=120, seed=5, **kwargs):
    env = make_env(episode_seconds=5 * steps, lmp=0.3, estimator=Recorder, **kwargs)
    env.unwrapped.record_events = True
    env.reset(seed=seed)
    infos = []
    states = {}
    u = env.unwrapped

    def every(env_, t):
        states[t] = u.sumo_api.trafficlight.getRedYellowGreenState(u.tls_id)

    u.every_step = every
    for k in range(steps):
        infos.append(env.step(k // 6 % 4)[4])
    return env, infos, states


def test_a_probe_that_changes_lane_group_moves_from_one_estimate_to_the_other(make_env):
    env, infos, _ = _run(make_env)
    u = env.unwrapped
    events = u.probe_events
    assert any(e[0] == "left" for e in events)  # vehicles change lanes on the approaches
    unit_of = {}
    for e in events:
        if e[0] == "entered":
            assert e[3] not in unit_of or unit_of[e[3]] is None  # no probe is in two units at once
            unit_of[e[3]] = e[1]
        elif e[0] == "left":
            assert unit_of[e[3]] == e[1]
            unit_of[e[3]] = None
        elif e[0] == "exited":
            assert unit_of[e[3]] == e[1]
            unit_of[e[3]] = "out"
    # a lane group and its counter agree: each estimator counts the probes on its group
    assert np.array_equal([e.n for e in u.estimators], infos[-1]["probe_lane_counts"])
    assert np.array_equal(infos[-1]["estimated_lane_counts"], infos[-1]["probe_lane_counts"])
    # every probe exits from the group of the lane it crossed the stop bar on: its reports say so
    assert all(np.array_equal(i["probe_counts"], i["probe_lane_counts"][0::2] + i["probe_lane_counts"][1::2])
               for i in infos)
    assert all((i["true_lane_counts"] >= i["probe_lane_counts"]).all() for i in infos)
    env.close()


def test_probes_report_position_speed_and_lane_every_second_and_the_signal_its_greens(make_env):
    env, infos, states = _run(make_env, steps=60)
    u = env.unwrapped
    by_probe = {}
    for g, est in enumerate(u.estimators):
        group = u.lane_groups[g]
        positions = [c for c in est.calls if c[0] == "position"]
        for _, t, probe, distance, speed, lane in positions:
            assert isinstance(probe, int) and 0.0 <= distance <= group.length + 1e-6
            assert speed >= 0.0 and lane == 0  # one lane per group in the default scenario
            by_probe.setdefault(probe, []).append((t, distance))
    assert len(by_probe) > 20
    for track in by_probe.values():  # a probe's reports, whichever group it was in
        track.sort()
        times = [t for t, _ in track]
        assert np.all(np.diff(times) == 1.0)  # every second, once
        assert np.all(np.diff([d for _, d in track]) <= 1e-9)  # moving toward the stop bar
    for g, est in enumerate(u.estimators):
        # the signal: its first report at the start, then each change, as the state SUMO showed
        signal = [c for c in est.calls if c[0] == "signal"]
        assert signal[0][1] == float(u.config.begin_time)
        links = u.layout.group_links[g]
        for _, t, green in signal[1:]:
            assert green == any(states[t][i] in DISCHARGING for i in links)
        shown = [any(states[t][i] in DISCHARGING for i in links) for t in sorted(states)]
        assert len(signal) == 1 + sum(a != b for a, b in zip(shown, shown[1:])) + (shown[0] != signal[0][2])
    env.close()


def test_approach_granularity_keeps_one_count_per_approach_and_reports_lane_groups(make_env):
    env = make_env(episode_seconds=300, granularity="approach", signal_control="sumo")
    obs, info = env.reset(seed=3)
    assert obs.shape == (4 + 4 + 1,) and "estimated_lane_counts" not in info
    for _ in range(40):
        obs, _, _, _, info = env.step(0)
    assert len(env.unwrapped.estimators) == 4
    assert np.allclose(info["true_counts"], info["true_lane_counts"][0::2] + info["true_lane_counts"][1::2])
    api = env.unwrapped.sumo_api
    assert np.array_equal(info["true_counts"], [api.edge.getLastStepVehicleNumber(e) for e in env.unwrapped.approach_ids])
    env.close()
