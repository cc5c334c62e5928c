"""The queue at the stop bar and the vehicles about to reach it (envs/stopbar.py), their estimates from probes, and
the controllers that read them (agents/stopbar.py)."""

from __future__ import annotations

import numpy as np
import pytest

from agents import make_controller
from agents.stopbar import EfficientPressure, QueuePressure, StopBarActuated, StopBarGreedy
from envs.config import EnvConfig
from estimation.checks import InputError
from estimation.trajectory.lane import LaneCurves

SHORT = 300.0
STOP_BAR = ("counts", "queue", "arriving")


def sumo_stop_bar(env, probes_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Each unit's halting vehicles on its stretch and moving vehicles within near_m of its stop bar, from SUMO's
    vehicles one by one (what envs/stopbar.py reads in a few calls)."""
    j = env.unwrapped.junction
    api = env.unwrapped.sumo_api
    near = env.unwrapped.config.near_m
    queue, arriving = np.zeros(len(j.units)), np.zeros(len(j.units))
    for ap in j.layout.approaches:
        for sl in ap.stretch:
            u = j.counts.unit_of_group[sl.group]
            for vid in api.lane.getLastStepVehicleIDs(sl.lane):
                if probes_only and not j.tracker.is_probe(vid):
                    continue
                pos = api.vehicle.getLanePosition(vid)
                if pos < sl.start:
                    continue
                speed = api.vehicle.getSpeed(vid)
                if speed < 0.1:
                    queue[u] += 1
                elif sl.offset + sl.length - pos <= near:
                    arriving[u] += 1
    return queue, arriving


def sumo_outgoing_queue(env) -> np.ndarray:
    """The vehicles halting on each outgoing lane, over the part the env reads, from SUMO's vehicles one by one."""
    j = env.unwrapped.junction
    api = env.unwrapped.sumo_api
    out = np.zeros(len(j.counts.out_lanes))
    for k, (lane, cut) in enumerate(j.counts.out_lanes):
        for vid in api.lane.getLastStepVehicleIDs(lane):
            if (cut is None or api.vehicle.getLanePosition(vid) <= cut) and api.vehicle.getSpeed(vid) < 0.1:
                out[k] += 1
    return out


def test_observe_names_what_the_observation_carries_and_is_checked():
    assert EnvConfig().observe == ("counts",) and not EnvConfig().stop_bar
    assert EnvConfig(observe=["queue", "arriving"]).stop_bar
    for bad, match in (((), "at least one"), (("counts", "nope"), "observe"), (("queue", "queue"), "twice")):
        with pytest.raises(InputError, match=match):
            EnvConfig(observe=bad)
    with pytest.raises(InputError, match="near_m"):
        EnvConfig(near_m=0)
    assert EnvConfig.from_dict(EnvConfig(observe=STOP_BAR).to_dict()).observe == STOP_BAR


@pytest.mark.slow
def test_the_true_stop_bar_is_sumos_halting_and_near_vehicles_and_the_observation_carries_it(make_env):
    env = make_env(episode_seconds=SHORT, observation="true", observe=STOP_BAR)
    obs, info = env.reset(seed=21003)
    j = env.unwrapped.junction
    n = len(j.units)
    assert env.observation_space.shape == (3 * n + len(j.green_states) + 1,)
    rng = np.random.default_rng(1)
    seen = 0.0
    for k in range(40):
        obs, _r, _te, _tr, info = env.step(int(rng.integers(0, env.action_space.n)) if k % 4 == 0 else info["phase"])
        queue, arriving = sumo_stop_bar(env)
        assert np.array_equal(info["true_queue"], queue) and np.array_equal(info["true_arriving"], arriving)
        assert np.array_equal(info["queue"], queue) and np.array_equal(info["arriving"], arriving)  # the mode's
        halted = sumo_outgoing_queue(env)  # the pressure controllers' downstream term
        assert np.array_equal(info["true_outgoing_queue"], halted) and np.array_equal(info["outgoing_queue"], halted)
        assert np.all(halted <= info["true_outgoing_counts"])
        norms = j.stop_bar.zone_capacities(j.units, env.unwrapped.config.jam_spacing_m)
        assert np.allclose(obs[n:2 * n], np.clip(queue / j.jam_capacities, 0, 3))
        assert np.allclose(obs[2 * n:3 * n], np.clip(arriving / norms, 0, 3))
        seen += queue.sum() + arriving.sum()
    assert seen > 50 and env.observation_space.contains(obs)


@pytest.mark.slow
def test_the_probe_stop_bar_is_the_probes_halting_or_near_over_rho_and_no_info_without_it(make_env):
    env = make_env(episode_seconds=SHORT, observation="estimated", lmp=0.5, observe=STOP_BAR)
    obs, info = env.reset(seed=21004)
    for k in range(40):
        obs, _r, _te, _tr, info = env.step(k % 4)
        queue, arriving = sumo_stop_bar(env, probes_only=True)
        assert np.allclose(info["probe_queue"], queue / 0.5) and np.allclose(info["probe_arriving"], arriving / 0.5)
        # the paper's filter keeps no queue: the estimate is the probes'
        assert np.array_equal(info["estimated_queue"], info["probe_queue"])
        assert np.array_equal(info["queue"], info["estimated_queue"])
        assert np.all(info["probe_outgoing_queue"] <= info["probe_outgoing_counts"])
        assert np.all(info["probe_outgoing_queue"] <= info["true_outgoing_queue"])
        assert np.allclose(info["outgoing_queue"], info["probe_outgoing_queue"] / 0.5)
    plain = make_env(episode_seconds=SHORT)
    _obs, info = plain.reset(seed=21004)
    assert not any("queue" in k and k != "queue_veh" for k in info) and "arriving" not in info


def test_the_trajectory_lane_puts_the_queue_behind_its_last_standing_probe_and_the_free_flow_arrivals_near():
    lane = LaneCurves(jam_spacing_m=7.5, length_m=400.0, start_time=0.0, rho=0.3)
    t_free = 40.0  # 10 m/s
    for t in range(1, 101):  # one vehicle every 2 s for 100 s, on red
        lane.arrive(0.5)
        lane.record(float(t), 1000.0)
    # on red every vehicle that drove to the back of the queue stands: the queue grows to q with
    # q = a(100 - (400 - 7.5 q) / 10), a(t) = t / 2: q = 30 + 0.375 q, 48 (a(t) kept second by second)
    queue, arriving = lane.stop_bar(100.0, t_free, near_m=50.0)
    assert queue == pytest.approx(30 / 0.625, abs=1.0) and arriving == 0.0  # the queue fills the 50 m zone
    # a probe standing further back than the free-flow queue: the queue reaches it
    probe = lane.add_probe(100.0, 390.0, 0.0, entering=False)
    probe.n = lane.a  # the last vehicle, standing 390 m back
    assert lane.stop_bar(100.0, t_free, near_m=50.0)[0] == pytest.approx(lane.a - lane.d)
    # early on, no queue: the vehicles that drove within 50 m of the stop bar arrive
    empty = LaneCurves(jam_spacing_m=7.5, length_m=400.0, start_time=0.0, rho=0.3)
    for t in range(1, 41):
        empty.arrive(0.5)
        empty.record(float(t), 1000.0)
    empty.d = empty.a_at(40.0 - 40.0)  # everyone who could cross has
    queue, arriving = empty.stop_bar(40.0, t_free, near_m=50.0, green_since=0.0)
    assert arriving == pytest.approx(empty.a_at(40.0 - 35.0) - empty.d, abs=1e-9) and arriving > 0


@pytest.mark.slow
def test_the_stop_bar_controllers_keep_the_minimum_green_ask_for_their_env_and_read_no_truth(make_env):
    base = EnvConfig(episode_seconds=SHORT, observation="estimated", lmp=0.3, estimator={"model": "trajectory"})
    greedy = StopBarGreedy()
    overrides = greedy.env_overrides(base)
    assert overrides["delta_time"] == 1.0 and set(overrides["observe"]) == set(STOP_BAR)
    env = make_env(**{**{k: getattr(base, k) for k in ("episode_seconds", "observation", "lmp", "estimator")},
                      **overrides})
    truth = [k for k in ("true_counts", "true_lane_counts", "true_outgoing_counts", "true_outgoing_queue",
                         "true_queue", "true_arriving",
                         "queue_veh", "delay_s", "waiting_time_s", "detector_departures", "detector_arrivals")]

    def run(controller, scramble: bool) -> list[int]:
        obs, info = env.reset(seed=21005)
        controller.reset(env)
        rng = np.random.default_rng(0)
        out, since, last = [], 0.0, None
        for _ in range(240):
            seen = dict(info)
            if scramble:
                for key in truth:
                    seen[key] = rng.random(np.shape(info[key])) * 100 if np.ndim(info[key]) else 1e6
            a = controller.act(obs, seen)
            if not info["in_transition"] and info["phase"] != last:
                since, last = info["sim_time"], info["phase"]
            if a != info["phase"] and not info["in_transition"]:
                assert info["sim_time"] - since >= env.unwrapped.config.min_green - 1e-9
            out.append(a)
            obs, *_, info = env.step(a)
        return out

    for make in (StopBarGreedy, StopBarActuated, lambda: make_controller("max-pressure-queue"),
                 lambda: make_controller("efficient-pressure")):
        plain = run(make(), False)
        assert plain == run(make(), True)
        assert len(set(plain)) > 1  # it switches


def test_probe_actuated_extends_while_vehicles_arrive_and_skips_a_green_with_no_call():
    c = StopBarActuated()
    c.weights = np.eye(4)  # green p serves unit p
    c._n, c._min_green, c._max_green = 4, 10.0, 60.0
    obs = np.zeros(5, dtype=np.float32)
    obs[-1] = 20.0 / 60.0  # 20 s shown
    info = {"phase": 0, "in_transition": False, "queue": np.array([0.0, 0.0, 3.0, 0.0]),
            "arriving": np.array([1.0, 0.0, 0.0, 0.0])}
    assert c.act(obs, info) == 0  # a vehicle arrives near green 0's stop bar: extend
    info["arriving"] = np.zeros(4)
    assert c.act(obs, info) == 2  # gap out: green 1 has no call, green 2 has a queue
    obs[-1] = 5.0 / 60.0
    assert c.act(obs, info) == 0  # before the minimum green


def test_the_pressure_controllers_decide_per_slot_on_what_a_green_can_serve_and_the_queues_downstream():
    base = EnvConfig(episode_seconds=SHORT)
    for cls in (QueuePressure, EfficientPressure):
        overrides = cls().env_overrides(base)
        assert overrides["delta_time"] == 10.0 and overrides["near_m"] == 140.0  # the slot and its effective range
    info = {"phase": 0, "in_transition": False, "queue": np.array([2.0, 5.0]), "arriving": np.array([4.0, 0.0]),
            "outgoing_queue": np.array([0.0, 0.0])}
    obs = np.zeros(4, dtype=np.float32)
    obs[-1] = 20.0 / 60.0  # 20 s shown

    def ready(c):
        c.weights, c.downstream = np.eye(2), np.eye(2)  # green p serves unit p and feeds outgoing lane p
        c._n, c._min_green, c._max_green = 2, 10.0, 60.0
        return c

    qp, ep = ready(QueuePressure()), ready(EfficientPressure())
    assert qp.act(obs, info) == 0  # 2 queued + 4 arriving on green 0 against 5 queued: the arrivals count
    info["outgoing_queue"] = np.array([2.0, 0.0])
    assert qp.act(obs, info) == 1  # a queue on the lane green 0 feeds takes its pressure below green 1's
    assert ep.act(obs, info) == 1  # 4 running < 5, green 1's efficient pressure
    info["queue"] = np.array([9.0, 5.0])
    assert ep.act(obs, info) == 0  # fewer running than the best pressure, but the best is the current green's
    info["outgoing_queue"] = np.array([0.0, 0.0])
    info["queue"], info["arriving"] = np.array([0.0, 3.0]), np.array([3.0, 0.0])
    assert ep.act(obs, info) == 0  # its running vehicles hold the green
    obs[-1] = 5.0 / 60.0
    info["arriving"] = np.zeros(2)
    assert ep.act(obs, info) == qp.act(obs, info) == 0  # before the minimum green


class _Junction:
    """Two greens on two single-lane units (green p serves unit p and feeds outgoing lane p): what a stop-bar
    controller reads at reset, with no SUMO."""

    def __init__(self, observation: str = "true", rho: float = 1.0, min_green: float = 0.0,
                 max_green: float = 3600.0) -> None:
        from types import SimpleNamespace

        self.green_states = ("Gr", "rG")
        self.unit_movements = (((0, "a_0", 0),), ((1, "b_0", 1),))
        self.outgoing_lanes = ("c_0", "d_0")
        self.timing = {"delta_time": 1.0, "min_green": min_green, "max_green": max_green, "yellow_time": 3.0,
                       "all_red_time": 0.0}
        self.sim_time = 0.0
        self.config = SimpleNamespace(observation=observation)
        self.filter_config = SimpleNamespace(rho=rho)

    @property
    def unwrapped(self) -> _Junction:
        return self


def _state(t: float, shown: float, queue, departures, arriving=(0.0, 0.0), max_green: float = 3600.0):
    obs = np.zeros(5, dtype=np.float32)
    obs[-1] = shown / max_green
    info = {"phase": 0, "in_transition": False, "sim_time": t, "queue": np.array(queue, dtype=np.float64),
            "arriving": np.array(arriving, dtype=np.float64), "departures": np.array(departures, dtype=np.float64),
            "outgoing_queue": np.zeros(2)}
    return obs, info


def test_a_green_whose_queue_has_not_crossed_for_the_stall_window_does_not_keep_winning():
    # the current green has the most vehicles (41 against 31): every form keeps it while its queue crosses the stop
    # bar, and gives it up once none has crossed for the window (10 s of this green)
    for make in (StopBarGreedy, lambda: QueuePressure(decision_s=1.0), lambda: EfficientPressure(decision_s=1.0),
                 lambda: StopBarActuated(stall_s=10.0)):
        c = make()
        c.reset(_Junction())
        queue, moving = [41, 31], (1.0, 0.0)  # probe-actuated extends on a vehicle arriving
        assert c.act(*_state(5.0, 5.0, queue, [1, 0], moving)) == 0  # green 0's queue crossed a moment ago
        assert not c.stalled.any()
        assert c.act(*_state(14.0, 14.0, queue, [0, 0], moving)) == 0  # 9 s of green without a crossing: not yet
        assert c.act(*_state(15.0, 15.0, queue, [0, 0], moving)) == 1, c.name  # 10 s: green 0 serves nobody
        assert c.stalled.tolist() == [True, False]
    # ingolstadt1's stall (seed 10000): 31 vehicles stood at a green that did not move them, 41 at the other;
    # greedy's hysteresis (41 <= 2 * 31 + 4) held the green for 40 minutes without the rule
    off = StopBarGreedy(stall_s=None)
    off.reset(_Junction())
    assert off.act(*_state(15.0, 15.0, [31, 41], [0, 0])) == 0
    on = StopBarGreedy()
    on.reset(_Junction())
    assert on.act(*_state(15.0, 15.0, [31, 41], [0, 0])) == 1
    # a queue that crossed recently is served, whatever the time in green; a unit with no vehicle standing never
    # stalls
    c = StopBarGreedy()
    c.reset(_Junction())
    c.act(*_state(20.0, 20.0, [31, 41], [2, 0]))
    assert not c.stalled.any()
    assert c.act(*_state(35.0, 35.0, [0.5, 0], [0, 0], arriving=(2.0, 0.0))) == 0 and not c.stalled.any()
    # the window starts with the green: a queue that waited through red is not stalled by its red time
    c.reset(_Junction())
    assert c.act(*_state(100.0, 3.0, [31, 41], [0, 0])) == 0 and not c.stalled.any()


def test_the_stall_window_on_estimates_is_stall_s_over_rho_and_the_current_green_alone_loses_the_unit():
    c = QueuePressure(decision_s=1.0)
    c.reset(_Junction(observation="estimated", rho=0.25))
    assert c._window == pytest.approx(40.0)  # the same expected probe crossings as 10 s of every vehicle
    assert c.act(*_state(39.0, 39.0, [30, 25], [0, 0])) == 0
    assert c.act(*_state(40.0, 40.0, [30, 25], [0, 0])) == 1
    c.reset(_Junction(observation="true", rho=0.25))
    assert c._window == 10.0  # every vehicle's crossing is seen on the true state
    # the other green keeps its own units: the stalled unit is taken out of the current green's pressure only
    w = c.weights.copy()
    assert np.array_equal(w, np.eye(2)) and c._eff_weights is None


def test_probe_actuated_holds_its_own_minimum_and_ends_a_green_at_its_own_maximum():
    c = StopBarActuated(min_green_s=10.0, max_green_s=60.0, stall_s=None)
    c.reset(_Junction())
    assert c.act(*_state(5.0, 5.0, [0, 4], [0, 0])) == 0  # nothing arrives, but the minimum holds
    assert c.act(*_state(20.0, 20.0, [0, 4], [0, 0], arriving=(1.0, 0.0))) == 0  # extended
    assert c.act(*_state(60.0, 60.0, [0, 4], [0, 0], arriving=(1.0, 0.0))) == 1  # max green: to the next call
    env_max = StopBarActuated(stall_s=None)  # the env's maximum (RESCO's: the window)
    env_max.reset(_Junction())
    assert env_max.act(*_state(60.0, 60.0, [0, 4], [0, 0], arriving=(1.0, 0.0))) == 0
    with pytest.raises(InputError, match="max_green_s"):
        StopBarActuated(min_green_s=20.0, max_green_s=10.0)
