"""ProbeCountIntersection-v0 on the default scenario: checkers, determinism, signal timing,
probe-only observation, estimation quality, SUMO-program mode, episode summary."""

from __future__ import annotations

import subprocess
import sys
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from envs.config import EnvConfig
from envs.layout import GREEN
from estimation.streaming import StreamingEstimator

pytestmark = pytest.mark.slow  # every test here starts SUMO


def rollout(env, seed: int, actions) -> list:
    out = [env.reset(seed=seed)]
    for a in actions:
        out.append(env.step(a))
    return out


def same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and np.isnan(a):
        return isinstance(b, float) and np.isnan(b)
    return type(a) is type(b) and a == b


def test_gymnasium_and_sb3_checkers_pass_without_warnings(make_env):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make_env(episode_seconds=60)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
    ours = [str(w.message) for w in caught if "envs" in str(w.filename) or "env_checker" in str(w.filename)]
    assert ours == []
    obs, _ = env.reset(seed=3)
    obs2, reward, terminated, truncated, info = env.step(0)
    assert obs.dtype == np.float32 and obs2.dtype == np.float32 and obs2 is not obs
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert env.observation_space.shape == (8 + 4 + 1,)  # 8 lane groups, 4 greens, time in green
    assert env.action_space.n == 4


def test_the_full_gymnasium_checker_passes_on_a_gym_make_env(tmp_path, monkeypatch):
    """check_env builds a second env from the spec and resets it while the first runs (its render and
    close checks, once per render mode, "human" included: headless, SDL's dummy video driver): construction
    reserves nothing, and the second running env uses TraCI."""
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import envs

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gym.make(envs.ENV_ID, episode_seconds=60, cache_dir=str(tmp_path))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        ours = [str(w.message) for w in caught if "envs" in str(w.filename) or "env_checker" in str(w.filename)]
        assert ours == []
        assert env.unwrapped.backend == "libsumo"
        assert env.unwrapped.step(0)[4]["sim_time"] > 0  # the first env still runs its own simulation
    finally:
        env.close()


def test_same_seed_and_actions_give_identical_trajectories_and_other_seeds_do_not(make_env):
    env = make_env(episode_seconds=300)
    actions = [int(a) for a in np.random.default_rng(7).integers(0, 4, 60)]
    first = rollout(env, 11, actions)
    second = rollout(env, 11, actions)
    assert same(first, second)
    other = rollout(env, 12, actions)
    assert not same([s[0] for s in first], [s[0] for s in other])
    # the traffic really is there: vehicles were counted and served
    assert first[-1][4]["true_counts"].sum() > 5
    assert sum(s[4]["served_veh"] for s in first[1:]) > 20


def test_gym_make_by_module_name_in_a_fresh_interpreter_and_import_starts_nothing(tmp_path):
    code = (
        "import sys, os\n"
        "import envs\n"
        "assert not {'libsumo', 'traci', 'highway_env', 'pygame'} & set(sys.modules), 'import loaded SUMO or rendering machinery'\n"
        "import gymnasium as gym\n"
        f"env = gym.make('envs:ProbeCountIntersection-v0', episode_seconds=20, cache_dir={str(tmp_path)!r})\n"
        "assert 'libsumo' not in sys.modules, 'construction must not start SUMO'\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, r, term, trunc, info = env.step(1)\n"
        "print(type(env.unwrapped).__name__, obs.shape)\n"
        "env.close()\n"
    )
    # without `import envs` first: gym.make imports the module named before the colon
    code2 = code.replace("import envs\n", "").replace("assert not {'libsumo', 'traci', 'highway_env', 'pygame'} & set(sys.modules), 'import loaded SUMO or rendering machinery'\n", "")
    for c in (code, code2):
        proc = subprocess.run([sys.executable, "-c", c], capture_output=True, text=True, cwd=str(__import__("pathlib").Path(__file__).parents[1]))
        assert proc.returncode == 0, proc.stderr
        assert "ProbeCountIntersectionEnv (13,)" in proc.stdout


def test_signal_timing_yellow_all_red_min_and_max_green(make_env):
    env = make_env(episode_seconds=400, delta_time=1, min_green=10, max_green=30, yellow_time=3, all_red_time=2)
    u = env.unwrapped
    changes = []  # (time, state): the state SUMO shows from that time on
    u.signal.on_change = lambda state: changes.append((u.sim_time, state))
    env.reset(seed=5)
    greens = env.green_states
    rng = np.random.default_rng(1)
    phase = 0
    for _ in range(400):  # mostly hold the green, now and then ask for another
        a = int(rng.integers(0, 4)) if rng.random() < 0.08 else phase
        phase = env.step(a)[4]["phase"]
        assert u.sumo_api.trafficlight.getRedYellowGreenState("C") == changes[-1][1]  # what SUMO shows now
    times = [t for t, _ in changes]
    states = [changes[int(np.searchsorted(times, k, side="right")) - 1][1] for k in range(400)]  # during step k
    # run-length encode what SUMO actually showed
    runs = []
    for s in states:
        if runs and runs[-1][0] == s:
            runs[-1][1] += 1
        else:
            runs.append([s, 1])
    kinds = ["green" if s in greens else "yellow" if "y" in s else "red" for s, _ in runs]
    for (s, n), kind in zip(runs[1:-1], kinds[1:-1]):  # first and last runs are cut by the window
        if kind == "green":
            assert 10 <= n <= 30, (s, n)
        elif kind == "yellow":
            assert n == 3
        else:
            assert n == 2
    # every transition is green -> yellow -> all-red -> another green, and yellow only on links losing green
    for i in range(len(runs) - 3):
        if kinds[i] == "green" and i + 3 < len(runs):
            g, y, r, g2 = (runs[i + k][0] for k in range(4))
            assert kinds[i + 1 : i + 4] == ["yellow", "red", "green"]
            assert g2 != g
            for c_g, c_y, c_r, c_g2 in zip(g, y, r, g2):
                if c_g in GREEN and c_g2 not in GREEN:
                    assert c_y == "y" and c_r == "r"
    assert sum(k == "green" for k in kinds) >= 8
    # some green was cut by max_green (30 s), some ended on request before it
    lengths = [n for (s, n), k in zip(runs[1:-1], kinds[1:-1]) if k == "green"]
    assert 30 in lengths and min(lengths) < 30


def test_estimated_observation_depends_on_probe_events_only(make_env, monkeypatch):
    """Replay the recorded estimator input into fresh estimators: same observations; every
    vehicle in that input is a probe; and hiding every non-probe vehicle from the env's
    readings leaves the estimated observation unchanged while the truth changes."""
    kwargs = dict(episode_seconds=600, lmp=0.3, signal_control="sumo", granularity="approach")
    env = make_env(**kwargs)
    env.unwrapped.record_events = True
    actions = [0] * 120
    traj = rollout(env, 21, actions)
    events = env.unwrapped.probe_events
    probes = env.unwrapped.junction.draws.probes
    assert len(events) > 100
    assert {e[0] for e in events} == {"entered", "exited"}
    assert all(e[3] in probes for e in events)
    # each probe enters once and exits after it entered, with that entry time
    entered = {}
    for e in events:
        if e[0] == "entered":
            assert e[3] not in entered
            entered[e[3]] = e[2]
        else:
            assert entered[e[3]] == e[4] < e[2]
    # replay: observation counts are a function of this stream alone
    cfg = env.unwrapped.filter_config
    ests = [StreamingEstimator(cfg, start_time=0.0) for _ in range(4)]
    k = 0
    jam = env.unwrapped.jam_capacities
    for step_i, (obs, *_rest) in enumerate(traj[1:], start=1):
        t = 5.0 * step_i
        while k < len(events) and events[k][2] <= t:
            e = events[k]
            if e[0] == "entered":
                ests[e[1]].probe_entered(e[2])
            else:
                ests[e[1]].probe_exited(e[2], e[4])
            k += 1
        for est in ests:
            est.advance(t)
        expected = np.clip(np.array([est.estimate() for est in ests]) / jam, 0, 3).astype(np.float32)
        assert np.array_equal(obs[:4], expected)

    # hide the non-probe vehicles from the loop readings (the observers)
    from envs.counts import Counts

    original = Counts.passes
    env.close()
    env2 = make_env(**kwargs)

    def passes_hiding(self, now):
        probes = env2.unwrapped.junction.draws.probes
        return original(self, [tuple(v for v in ids if v in probes) for ids in now])

    monkeypatch.setattr(Counts, "passes", passes_hiding)
    hidden = rollout(env2, 21, actions)
    for (o1, *r1), (o2, *r2) in zip(traj[1:], hidden[1:]):
        assert np.array_equal(o1, o2)
    served_full = sum(s[4]["served_veh"] for s in traj[1:])
    served_hidden = sum(s[4]["served_veh"] for s in hidden[1:])
    assert served_hidden < 0.5 * served_full  # the hiding did hide most vehicles


def _rmse(env, seed: int) -> float:
    env.reset(seed=seed)
    err, n = 0.0, 0
    while True:
        _, _, _, truncated, info = env.step(0)
        if info["sim_time"] >= 300:  # past the fill-up from the wrong initial estimate
            err += float(((info["estimated_counts"] - info["true_counts"]) ** 2).sum())
            n += 4
        if truncated:
            return (err / n) ** 0.5


def test_estimation_error_in_the_env_is_lower_at_lmp_09_than_01(make_env):
    env = make_env(episode_seconds=1500, signal_control="sumo", lmp=0.1)
    low = [_rmse(env, s) for s in (1, 2)]
    env.close()
    env = make_env(episode_seconds=1500, signal_control="sumo", lmp=0.9)
    high = [_rmse(env, s) for s in (1, 2)]
    assert np.mean(high) < 0.7 * np.mean(low), (low, high)
    assert np.mean(high) < 6.0


def test_observation_modes_share_the_space_and_differ_in_counts(make_env):
    outs = {}
    for mode in ("estimated", "true", "probe"):
        env = make_env(episode_seconds=300, observation=mode, signal_control="sumo")
        traj = rollout(env, 4, [0] * 60)
        assert all(env.observation_space.contains(s[0]) for s in traj)
        outs[mode] = traj
        env.close()
    last = {m: t[-1] for m, t in outs.items()}
    info = last["true"][4]
    jam = 400 / 7.5  # one lane group: one 400 m lane
    assert np.allclose(last["true"][0][:8], np.clip(info["true_lane_counts"] / jam, 0, 3).astype(np.float32))
    assert np.allclose(last["probe"][0][:8], (info["probe_lane_counts"] / 0.3 / jam).astype(np.float32))
    est = last["estimated"][4]["estimated_lane_counts"]
    assert np.allclose(last["estimated"][0][:8], (est / jam).clip(0, 3).astype(np.float32))
    # the approach counts are the sums of their lane groups'
    for key in ("true", "probe", "estimated"):
        lane = last[key][4][f"{key}_lane_counts"]
        assert np.allclose(last[key][4][f"{key}_counts"], lane[0::2] + lane[1::2])
    # infos are the same whichever mode is observed (same seed, same traffic)
    assert np.array_equal(last["true"][4]["estimated_counts"], last["estimated"][4]["estimated_counts"])
    assert 0.2 < info["probe_share"] < 0.4


def test_a_negative_filter_estimate_is_reported_and_observed_as_zero(make_env):
    """The paper's filter does not clip and can dip below zero; the env reports a count >= 0."""
    env = make_env(episode_seconds=60, observation="estimated", signal_control="sumo")
    env.reset(seed=2)
    u = env.unwrapped
    u.estimators[0].estimate = lambda: -1.5  # what the filter can give after probes left faster than seen
    obs, _, _, _, info = env.step(0)
    assert u.estimators[0].estimate() == -1.5  # the filter's own value is untouched
    assert info["estimated_lane_counts"][0] == 0.0 and obs[0] == 0.0
    assert (info["estimated_lane_counts"] >= 0).all() and (info["estimated_counts"] >= 0).all()
    assert info["estimated_lane_counts"][1] == max(u.estimators[1].estimate(), 0.0)
    assert info["estimated_counts"][0] == info["estimated_lane_counts"][1]  # approach N: its two groups


def test_sumo_program_mode_ignores_actions_and_reports_its_green(make_env):
    env = make_env(episode_seconds=300, signal_control="sumo")
    a = rollout(env, 8, [0] * 60)
    b = rollout(env, 8, [int(x) for x in np.random.default_rng(0).integers(0, 4, 60)])
    assert same([s[0] for s in a], [s[0] for s in b])
    api = env.unwrapped.sumo_api
    state = api.trafficlight.getRedYellowGreenState("C")
    obs = b[-1][0]
    n = len(env.unwrapped.units)
    if state in env.green_states:
        assert obs[n + env.green_states.index(state)] == 1.0
    assert len({int(np.argmax(s[0][n:n + 4])) for s in a[1:]}) == 4  # the actuated program cycles through all greens


def test_episode_summary_matches_sumo_tripinfo_file(make_env, tmp_path):
    tripinfo = tmp_path / "tripinfo.xml"
    env = make_env(episode_seconds=600, signal_control="sumo", sumo_options=("--tripinfo-output", str(tripinfo)))
    traj = rollout(env, 2, [0] * 120)
    summary = traj[-1][4]["episode_summary"]
    assert traj[-1][3] is True and not any(s[3] for s in traj[1:-1])
    assert summary == env.unwrapped.episode_summary()
    vehicles_now = env.unwrapped.sumo_api.vehicle.getIDCount()
    env.close()
    trips = ET.parse(tripinfo).getroot().findall("tripinfo")
    assert summary["completed_trips"] == len(trips) > 50
    assert summary["mean_delay_s"] == pytest.approx(np.mean([float(t.get("timeLoss")) for t in trips]), abs=0.01)
    assert summary["mean_travel_time_s"] == pytest.approx(np.mean([float(t.get("duration")) for t in trips]), abs=0.01)
    assert summary["vehicles_in_network"] == vehicles_now > 0
    # every completed trip crossed a stop bar; vehicles that crossed but had not arrived are on exit edges
    assert summary["completed_trips"] <= summary["throughput_veh"] <= summary["completed_trips"] + vehicles_now
    queue = sum(s[4]["waiting_time_s"] for s in traj[1:]) / 600
    assert summary["mean_queue_veh"] == pytest.approx(queue)
    assert env.unwrapped.episode_summary() == summary  # kept after close


def test_longest_standstill_is_the_longest_stretch_with_vehicles_halted_and_none_crossing(make_env):
    """A fixed plan stands still at most a green on an empty approach and a transition; vehicles held still in
    SUMO stand it still while held."""
    env = make_env(episode_seconds=900, observation="true")
    env.reset(seed=3)
    plan = ([0] * 6 + [2] * 6) * 6  # 360 s alternating the through greens
    for a in plan:
        *_, info = env.step(a)
    normal = env.unwrapped.episode_summary()["longest_standstill_s"]
    assert 0 < normal <= 35  # a 30 s green while its approach is empty, then the transition, no more
    api = env.unwrapped.sumo_api
    for _ in range(24):  # 120 s with every vehicle stopped where it is, on a green as on a red
        for v in api.vehicle.getIDList():
            api.vehicle.setSpeed(v, 0.0)
        *_, info = env.step(0)
    for v in api.vehicle.getIDList():
        api.vehicle.setSpeed(v, -1.0)  # back to the driver model
    for _ in range(12):
        *_, info = env.step(0)
    held = env.unwrapped.episode_summary()["longest_standstill_s"]
    assert 110 <= held <= 125, held  # the 120 s held, less the seconds the vehicles took to come to a stop


def test_controller_facing_facts_of_the_default_scenario(make_env):
    env = make_env(episode_seconds=60)
    u = env.unwrapped
    assert u.approach_ids == ("N2C", "E2C", "S2C", "W2C")
    assert np.allclose(u.approach_lengths, 400.0)
    assert np.allclose(u.approach_jam_capacities, 800 / 7.5)
    assert np.allclose(u.jam_capacities, 400 / 7.5)  # the observed units: one lane each
    assert u.count_names == ("N2C_0", "N2C_1", "E2C_0", "E2C_1", "S2C_0", "S2C_1", "W2C_0", "W2C_1")
    assert [(g.approach, g.movements, g.greens) for g in u.lane_groups[:2]] == [(0, ("right", "through"), (0,)),
                                                                                  (0, ("left",), (1,))]
    assert u.phase_group_share[0] == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    assert u.phase_approaches == ((0, 2), (0, 2), (1, 3), (1, 3))
    moves = [sorted({m for _, m, _, _ in p}) for p in u.phase_movements]
    assert moves == [["right", "through"], ["left"], ["right", "through"], ["left"]]
    d = u.demand_veh_h
    assert set(d) == set(u.approach_ids) and d["N2C"]["through"] == pytest.approx((520 + 220) / 2)
    periods = u.period_demand_veh_h
    assert periods[0]["demand"]["N2C"]["through"] > periods[0]["demand"]["E2C"]["through"]
    assert periods[1]["demand"]["N2C"]["through"] < periods[1]["demand"]["E2C"]["through"]
    assert periods[0]["end"] == periods[1]["begin"] == 30.0


def test_fusion_loops_count_every_vehicle_passing_the_middle(make_env):
    env = make_env(episode_seconds=600, estimator={"rho_source": "middle"}, signal_control="sumo")
    env.unwrapped.record_events = True
    traj = rollout(env, 3, [0] * 120)
    events = env.unwrapped.probe_events
    loops = [e for e in events if e[0] == "loop"]
    assert loops and all(0 <= e[4] <= e[3] for e in loops)
    for a in range(4):
        passed = sum(e[3] for e in loops if e[1] == a)
        entered_probes = sum(1 for e in events if e[0] == "entered" and e[1] == a)
        probes_at_loop = sum(e[4] for e in loops if e[1] == a)
        assert probes_at_loop <= entered_probes
        assert passed > 0
    total_passed = sum(e[3] for e in loops)
    served = sum(s[4]["served_veh"] for s in traj[1:])
    on_now = traj[-1][4]["true_counts"].sum()
    # each vehicle that crossed a stop bar passed the middle first; those past the middle are still on
    assert served <= total_passed <= served + on_now


def waiting_due(env) -> int:
    """Vehicles due at the intersection that wait: halting on an approach or upstream of one, or not inserted."""
    u = env.unwrapped
    api = u.sumo_api
    edges = list(u.approach_ids) + list(u.layout.upstream_edges)
    pending = [v for v in api.simulation.getPendingVehicles() if api.vehicle.getRoute(v)[0] in edges]
    return sum(api.edge.getLastStepHaltingNumber(e) for e in edges) + len(pending)


@pytest.mark.parametrize("reward", ["waiting", "queue", "pressure"])
def test_rewards_are_the_documented_measures(make_env, reward):
    # one-second steps: the waiting accrued in a step is the waiting vehicles SUMO reports after it
    env = make_env(episode_seconds=200, reward=reward, reward_scale=0.5, signal_control="sumo", delta_time=1)
    env.reset(seed=6)
    assert env.unwrapped.layout.upstream_edges == ("EF", "NF", "SF", "WF")  # the feeders
    api = env.unwrapped.sumo_api
    rewards = []
    for _ in range(200):
        _, r, _, _, info = env.step(0)
        if reward in ("waiting", "queue"):
            expected = -0.5 * waiting_due(env)
        else:
            out = sum(api.edge.getLastStepVehicleNumber(e) for e in env.unwrapped.layout.out_edges)
            expected = -0.5 * abs(info["true_counts"].sum() - out)
        assert r == pytest.approx(expected)
        rewards.append(r)
    assert min(rewards) < 0


def test_the_waiting_reward_counts_vehicles_backed_up_onto_the_feeders_and_not_yet_inserted(make_env):
    """Starve the E-W approaches: their queues fill the approach, then the feeder, then the insertion
    backlog; the reward keeps counting all of them, where the approach edges alone stop at their capacity."""
    env = make_env(episode_seconds=1200, demand_scale=2.5, min_green=10, max_green=1200, delta_time=1)
    env.reset(seed=1)
    u = env.unwrapped
    api = u.sumo_api
    beyond = []  # waiting vehicles due at the intersection but not on an approach edge
    rewards = []
    for _ in range(1200):
        _, r, _, _, info = env.step(0)  # N-S through only
        due = waiting_due(env)
        assert r == pytest.approx(-0.01 * due)
        rewards.append(r)
        beyond.append(due - sum(api.edge.getLastStepHaltingNumber(e) for e in u.approach_ids))
    assert len(api.simulation.getPendingVehicles()) > 10 and max(beyond) > 30, max(beyond)
    assert info["episode_summary"]["due_waiting_s"] == pytest.approx(-sum(rewards) / 0.01)


def test_sumo_gets_a_seed_from_np_random_every_reset(make_env):
    env = make_env(episode_seconds=30)
    env.reset(seed=1)
    first = env.unwrapped.sumo_seed
    args = env.unwrapped.sumo_args
    assert args[args.index("--seed") + 1] == str(first)
    env.reset()
    second = env.unwrapped.sumo_seed
    env.reset(seed=1)
    assert env.unwrapped.sumo_seed == first != second


def test_fusion_at_the_exit_counts_exactly_the_vehicles_served(make_env):
    env = make_env(episode_seconds=300, estimator={"rho_source": "exit"}, signal_control="sumo", lmp=0.5)
    env.unwrapped.record_events = True
    traj = rollout(env, 5, [0] * 60)
    events = env.unwrapped.probe_events
    loops = [e for e in events if e[0] == "loop"]
    exits = [e for e in events if e[0] == "exited"]
    assert sum(e[3] for e in loops) == sum(s[4]["served_veh"] for s in traj[1:]) > 50
    assert sum(e[4] for e in loops) == len(exits)  # every probe crossing is a probe at that loop
    assert {e[2] for e in loops} >= {e[2] for e in exits}


def test_trajectories_do_not_depend_on_pythons_hash_seed(tmp_path):
    code = (
        "import hashlib, numpy as np\n"
        "from envs.intersection import ProbeCountIntersectionEnv\n"
        f"env = ProbeCountIntersectionEnv(episode_seconds=300, cache_dir={str(tmp_path)!r})\n"
        "env.unwrapped.record_events = True\n"
        "h = hashlib.sha256(env.reset(seed=3)[0].tobytes())\n"
        "for i in range(60):\n"
        "    obs, r, *_ , info = env.step(i % 4)\n"
        "    h.update(obs.tobytes()); h.update(np.float64(r).tobytes()); h.update(info['estimated_counts'].tobytes())\n"
        "h.update(repr(env.unwrapped.probe_events).encode())\n"
        "print(h.hexdigest())\n"
        "env.close()\n"
    )
    root = str(__import__("pathlib").Path(__file__).parents[1])
    digests = set()
    for hash_seed in ("1", "2"):
        env_vars = dict(__import__("os").environ, PYTHONHASHSEED=hash_seed)
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, env=env_vars)
        assert proc.returncode == 0, proc.stderr
        digests.add(proc.stdout.split()[-1])
    assert len(digests) == 1


class ProbeCounter:
    """A bring-your-own estimator: the probes on its approach over the LMP; it keeps every call it gets."""

    def __init__(self, start_time: float, approach) -> None:
        self.approach, self.calls, self.n = approach, [], 0

    def probe_entered(self, t):
        self.calls.append(("entered", t))
        self.n += 1

    def probe_exited(self, t, entry_time, middle_time=None):
        self.calls.append(("exited", t, entry_time))
        self.n -= 1

    def loop_passed(self, t, vehicles, probes):
        self.calls.append(("loop", t, vehicles, probes))

    def advance(self, now):
        pass

    def estimate(self):
        return self.n / 0.3


def test_a_bring_your_own_estimator_gets_probe_events_only_and_feeds_the_observation(make_env):
    env = make_env(episode_seconds=600, lmp=0.3, signal_control="sumo", estimator=ProbeCounter, granularity="approach")
    env.unwrapped.record_events = True
    traj = rollout(env, 21, [0] * 120)
    u = env.unwrapped
    ests = u.estimators
    assert all(isinstance(e, ProbeCounter) for e in ests) and tuple(e.approach.edge for e in ests) == u.approach_ids
    # each estimator got exactly its approach's probe events, as times (no vehicle ids), and nothing else
    events = u.probe_events
    assert events and all(ev[3] in u.junction.draws.probes for ev in events)
    for i, e in enumerate(ests):
        assert e.calls == [("entered", ev[2]) if ev[0] == "entered" else ("exited", ev[2], ev[4])
                           for ev in events if ev[1] == i]
    # its estimate is what info and the observation carry (clamped at 0)
    obs, info = traj[-1][0], traj[-1][4]
    assert np.allclose(info["estimated_counts"], [max(e.n / 0.3, 0.0) for e in ests])
    assert np.allclose(obs[:4], np.clip(info["estimated_counts"] / u.jam_capacities, 0, 3).astype(np.float32))
    # a config file keeps an importable factory by name; a lambda it cannot keep
    assert u.config.to_dict()["estimator"] == "test_env:ProbeCounter"
    assert EnvConfig.from_dict(u.config.to_dict()).estimator is ProbeCounter
    import functools

    for unnamed in (lambda t, a: ProbeCounter(t, a), functools.partial(ProbeCounter)):
        with pytest.raises(ValueError, match="importable"):
            EnvConfig(estimator=unnamed).to_dict()
    with pytest.raises(ValueError, match="cannot import"):
        EnvConfig(estimator="no_such_module:Factory")
