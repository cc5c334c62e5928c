"""Controllers: Webster's plan, each controller running an episode and keeping to its rules,
max pressure beating fixed time where it should, estimated-count controllers blind to the
truth, SB3 policies loaded from a saved model."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from agents import (
    ActuatedController,
    FixedTimeController,
    LongestQueueController,
    MaxPressureController,
    critical_ratios,
    make_controller,
    phase_weights,
    practical_plan,
    webster_plan,
)
from agents.features import GreenMemory, GreenMemoryWrapper
from envs.config import EnvConfig
from estimation.checks import InputError
from train.rollouts import make_env as controller_env

SHORT = 300.0


def greens_shown(infos: list[dict]) -> list[tuple[int, float, float]]:
    """(green, start, seconds) of every complete green in a run of decisions, from the infos.

    A green runs from the first decision that shows it to the last one (where the switch
    was asked for): exact when transitions end on a decision, as with the default 5 s.
    The first and the last green of the run are left out (not seen whole).
    """
    segments: list[list] = []
    for info in infos:
        key = None if info["in_transition"] else info["phase"]
        if segments and segments[-1][0] == key:
            segments[-1][2] = info["sim_time"]
        else:
            segments.append([key, info["sim_time"], info["sim_time"]])
    greens = [(g, a, b - a) for g, a, b in segments if g is not None]
    return greens[1:-1]


def rollout(env, controller, seed: int) -> list[dict]:
    obs, info = env.reset(seed=seed)
    controller.reset(env)
    infos = [info]
    done = False
    while not done:
        obs, _r, term, trunc, info = env.step(controller.act(obs, info))
        infos.append(info)
        done = term or trunc
    return infos


# -- Webster ---------------------------------------------------------------------------------------
def test_webster_cycle_and_splits_follow_the_formula():
    y, lost = [0.3, 0.2], 10.0
    cycle, greens = webster_plan(y, lost, min_green=5, max_green=90, step=0.001)
    c0 = (1.5 * lost + 5) / (1 - sum(y))
    assert cycle == pytest.approx(c0, abs=0.01)
    assert greens[0] / greens[1] == pytest.approx(0.3 / 0.2, rel=1e-3)
    assert sum(greens) == pytest.approx(c0 - lost, abs=0.01)


def test_webster_holds_min_green_and_gives_the_rest_to_the_others_and_rounds_to_the_step():
    y, lost = [0.5, 0.02, 0.2], 15.0
    cycle, greens = webster_plan(y, lost, min_green=10, max_green=60, step=5)
    assert greens[1] == 10  # its share would be about 1 s
    assert all(g % 5 == 0 and 10 <= g <= 60 for g in greens)
    assert greens[0] > greens[2] > greens[1]
    assert cycle == lost + sum(greens)
    # unrounded, the phases off their bounds keep Webster's ratio
    _c, exact = webster_plan(y, lost, min_green=10, max_green=60, step=1e-6)
    assert exact[0] / exact[2] == pytest.approx(0.5 / 0.2, rel=1e-3)
    # oversaturated demand: the cycle is the cap, not a negative or infinite number
    cycle, greens = webster_plan([0.6, 0.5], 10, 10, 60, step=1)
    assert cycle <= 180 and all(10 <= g <= 60 for g in greens)
    with pytest.raises(ValueError, match="critical_ratios"):
        webster_plan([-0.1], 10, 10, 60)


@pytest.mark.slow
def test_critical_ratios_of_the_default_scenario_are_its_lane_flows_over_saturation(make_env):
    env = make_env(episode_seconds=SHORT)
    sat = env.saturation_flow_veh_h_per_lane
    assert sat == 1720.0  # the scenario's drivers' (python -m train.headways), not HCM's nominal 1,800
    period = env.period_demand_veh_h[0]["demand"]
    y = critical_ratios(env, period)
    n = period["N2C"]  # lane 0 carries through + right, lane 1 the left turn
    assert y[0] == pytest.approx((n["through"] + n["right"]) / sat)
    assert y[1] == pytest.approx(n["left"] / sat)
    e = period["E2C"]
    assert y[2] == pytest.approx((e["through"] + e["right"]) / sat)
    assert critical_ratios(env, period, saturation_flow_veh_h=1800.0)[0] == pytest.approx(y[0] * sat / 1800)


def test_the_practical_plan_lengthens_the_cycle_until_no_green_is_above_the_target():
    # Webster's optimum with the light phases raised to their minimum: the heavy ones above 0.9
    y, lost = [0.32, 0.03, 0.30, 0.03], 20.0
    cycle, greens = webster_plan(y, lost, 10, 60, step=5)
    assert max(yp * cycle / g for yp, g in zip(y, greens)) > 0.9
    practical, planned = practical_plan(y, lost, 10, 60, step=5, target=0.9)
    assert practical > cycle and practical == lost + sum(planned)
    assert all(yp * practical <= 0.9 * g + 1e-9 for yp, g in zip(y, planned))
    assert all(g % 5 == 0 and 10 <= g <= 60 for g in planned)
    # where no cycle up to the longest reaches the target, the longest is planned
    longest, _ = practical_plan([0.5, 0.45], 10.0, 10, 200, step=5, max_cycle=120, target=0.9)
    assert longest == 120


# -- each controller runs an episode and keeps to its rules ---------------------------------------
@pytest.mark.slow
def test_fixed_time_shows_its_webster_greens_for_each_period(make_env):
    controller = FixedTimeController()
    env = make_env(episode_seconds=900)
    infos = rollout(env, controller, seed=1)
    assert len(controller.schedule) == 2  # one plan per demand period
    first, second = controller.schedule[0][2], controller.schedule[1][2]
    assert first[0] > first[2] and second[2] > second[0]  # N-S heavy first, then E-W
    shown = greens_shown(infos)
    assert len(shown) >= 8
    half = env.period_demand_veh_h[0]["end"]
    checked = 0
    for g, start, seconds in shown:
        if start < half <= start + seconds + 5:  # the green the plan changed in
            continue
        plan = first if start < half else second
        assert seconds == pytest.approx(plan[g]), (g, start, seconds, plan)
        checked += 1
    assert checked >= len(shown) - 2
    assert infos[-1]["episode_summary"]["completed_trips"] > 50
    # each period's plan keeps every green at or below the degree of saturation 0.9 (the oracle's demand)
    timing = env.timing
    lost = 4 * (timing["yellow_time"] + timing["all_red_time"])
    for (_b, _e, greens), cycle, period in zip(controller.schedule, controller.cycles, env.period_demand_veh_h):
        assert cycle == lost + sum(greens)
        y = critical_ratios(env, period["demand"])
        assert all(yp * cycle <= 0.9 * g + 1e-9 for yp, g in zip(y, greens)), (y, greens, cycle)


@pytest.mark.slow
def test_given_greens_and_their_checks(make_env):
    env = make_env(episode_seconds=SHORT)
    infos = rollout(env, FixedTimeController(greens=(20, 10, 15, 10)), seed=2)
    assert {(g, s) for g, _t, s in greens_shown(infos)} <= {(0, 20), (1, 10), (2, 15), (3, 10)}
    with pytest.raises(ValueError, match="3 durations"):
        rollout(env, FixedTimeController(greens=(20, 10, 15)), seed=2)
    with pytest.raises(ValueError, match="greens"):
        FixedTimeController(greens=(20, -1))


@pytest.mark.slow
@pytest.mark.parametrize("cls", [MaxPressureController, LongestQueueController])
@pytest.mark.parametrize("observation,granularity", [("estimated", "lane"), ("true", "lane"), ("estimated", "approach"),
                                                     ("true", "approach")])
def test_count_controllers_run_respect_min_green_and_serve_every_green(make_env, cls, observation, granularity):
    env = make_env(episode_seconds=900, observation=observation, granularity=granularity)
    infos = rollout(env, cls(), seed=3)
    shown = greens_shown(infos)
    assert shown and all(seconds >= env.timing["min_green"] for _g, _t, seconds in shown)
    assert {g for g, _t, _s in shown} == {0, 1, 2, 3}  # the max-red guard reaches the left turns too
    assert infos[-1]["episode_summary"]["completed_trips"] > 100


@pytest.mark.slow
def test_phase_weights_give_each_lane_group_to_its_greens(make_env):
    env = make_env(episode_seconds=SHORT)
    w = phase_weights(env)
    assert w.shape == (4, 8)
    for g, group in enumerate(env.unwrapped.lane_groups):  # a group's lanes share their greens
        assert [p for p in range(4) if w[p, g] > 0] == list(group.greens)
    assert np.allclose(w.sum(axis=0), 1.0)


@pytest.mark.slow
def test_estimated_count_controllers_never_read_the_truth(make_env):
    """Scrambling every truth field of info changes nothing a max-pressure controller does."""
    env = make_env(episode_seconds=SHORT, observation="estimated", lmp=0.3)

    def actions(scramble: bool) -> list[int]:
        c = MaxPressureController()
        obs, info = env.reset(seed=4)
        c.reset(env)
        out = []
        rng = np.random.default_rng(0)
        for _ in range(60):
            seen = dict(info)
            if scramble:
                for key in ("true_counts", "probe_counts", "true_lane_counts", "probe_lane_counts", "queue_veh",
                            "delay_s", "waiting_time_s", "true_outgoing_counts", "probe_outgoing_counts",
                            "detector_departures", "detector_arrivals"):
                    seen[key] = rng.random(np.shape(info[key])) * 100 if np.ndim(info[key]) else 1e6
            a = c.act(obs, seen)
            out.append(a)
            obs, *_, info = env.step(a)
        return out

    assert actions(False) == actions(True)


@pytest.mark.slow
def test_actuated_runs_sumos_program_whatever_the_actions(make_env):
    controller = ActuatedController()
    env = make_env(episode_seconds=900, **controller.env_overrides(None))
    infos = rollout(env, controller, seed=5)
    durations = [s for _g, _t, s in greens_shown(infos)]
    assert len(set(durations)) > 2  # gap-based: the greens vary
    assert env.sumo_api.trafficlight.getAllProgramLogics("C")[0].type == 3
    env.close()
    with pytest.raises(ValueError, match="signal_control"):
        ActuatedController().reset(make_env(episode_seconds=SHORT, signal_control="agent"))


@pytest.mark.slow
def test_on_a_users_network_fixed_runs_its_static_program_and_actuated_an_actuated_copy(tmp_path, byo_network):
    net = byo_network(tmp_path / "byo", late_begin=0.0)
    kwargs = EnvConfig(net_file=net["net_file"], route_file=net["route_file"], tls_id="J", episode_seconds=600.0,
                       cache_dir=str(tmp_path / "cache"))
    fixed = FixedTimeController()
    env = controller_env(fixed, kwargs)
    try:
        assert env.unwrapped.config.signal_control == "sumo"
        infos = rollout(env, fixed, seed=0)
        api = env.unwrapped.sumo_api
        running = {lg.programID: lg for lg in api.trafficlight.getAllProgramLogics("J")}[api.trafficlight.getProgram("J")]
        assert running.type == 0  # static
        planned = {p.green: p.duration for p in env.unwrapped.layout.program if p.is_green}
        assert [ph.duration for ph in running.phases] == [p.duration for p in env.unwrapped.layout.program]
        shown = greens_shown(infos)  # seen at 5 s decisions: within two decisions of the plan
        assert len(shown) >= 4 and all(abs(sec - planned[g]) < 10 for g, _t, sec in shown)
        assert len({sec for _g, _t, sec in shown}) == 1
    finally:
        env.close()
    actuated = ActuatedController()
    env = controller_env(actuated, kwargs)
    try:
        infos = rollout(env, actuated, seed=0)
        api = env.unwrapped.sumo_api
        running = api.trafficlight.getProgram("J")
        assert {lg.programID: lg.type for lg in api.trafficlight.getAllProgramLogics("J")}[running] == 3
        assert len({s for _g, _t, s in greens_shown(infos)}) > 1
    finally:
        env.close()


def _one_lane_network(folder: Path, ns_prob: float, ew_prob: float) -> dict:
    """Four one-lane approaches, through traffic only: approach counts are the movement queues."""
    import sumolib

    folder.mkdir(parents=True, exist_ok=True)
    legs = {"n": (0, 270), "e": (270, 0), "s": (0, -270), "w": (-270, 0)}
    nodes = ['<nodes>', '  <node id="J" x="0" y="0" type="traffic_light"/>']
    edges = ["<edges>"]
    for leg, (x, y) in legs.items():
        nodes.append(f'  <node id="{leg}" x="{x}" y="{y}" type="priority"/>')
        edges.append(f'  <edge id="{leg}_in" from="{leg}" to="J" numLanes="1" speed="13.89"/>')
        edges.append(f'  <edge id="{leg}_out" from="J" to="{leg}" numLanes="1" speed="13.89"/>')
    (folder / "n.nod.xml").write_text("\n".join(nodes + ["</nodes>"]) + "\n")
    (folder / "n.edg.xml").write_text("\n".join(edges + ["</edges>"]) + "\n")
    net = folder / "n.net.xml"
    subprocess.run([sumolib.checkBinary("netconvert"), "-n", str(folder / "n.nod.xml"), "-e", str(folder / "n.edg.xml"),
                    "--no-turnarounds", "true", "--no-left-connections", "true", "--no-warnings", "true",
                    "-o", str(net)], check=True, capture_output=True)
    flows = ["<routes>"]
    for k, (a, b, p) in enumerate([("n", "s", ns_prob), ("s", "n", ns_prob), ("e", "w", ew_prob), ("w", "e", ew_prob)]):
        flows.append(f'  <flow id="f{k}" begin="0" end="3600" from="{a}_in" to="{b}_out" probability="{p}" '
                     f'departSpeed="max"/>')
    routes = folder / "n.rou.xml"
    routes.write_text("\n".join(flows + ["</routes>"]) + "\n")
    return {"net_file": str(net), "route_file": str(routes), "tls_id": "J"}


@pytest.mark.slow
def test_max_pressure_on_true_counts_beats_fixed_time_on_unbalanced_demand(tmp_path):
    """Heavy N-S, light E-W, one lane per approach: the network's equal-split plan wastes green."""
    from train.rollouts import evaluate

    net = _one_lane_network(tmp_path / "net", ns_prob=0.16, ew_prob=0.03)
    kwargs = EnvConfig(**net, episode_seconds=900.0, observation="true", cache_dir=str(tmp_path / "cache"))
    mp = evaluate(MaxPressureController(), kwargs, episodes=2, seed=0)
    fixed = evaluate(FixedTimeController(), kwargs, episodes=2, seed=0)
    assert mp["mean_delay_s"] < 0.8 * fixed["mean_delay_s"], (mp["mean_delay_s"], fixed["mean_delay_s"])
    assert mp["mean_queue_veh"] < fixed["mean_queue_veh"]


# -- learned policies ----------------------------------------------------------------------------
@pytest.mark.slow
def test_green_memory_counts_seconds_since_each_green_was_shown(make_env):
    env = GreenMemoryWrapper(make_env(episode_seconds=SHORT))
    obs, info = env.reset(seed=0)
    assert obs.shape == (8 + 4 + 1 + 4,) and np.all(obs[-4:] == 0)
    for _ in range(6):  # 30 s on green 0
        obs, *_, info = env.step(0)
    assert obs[-4] == 0 and np.allclose(obs[-3:], 30 / 120)
    obs, *_, info = env.step(2)  # switch: 5 s transition
    assert info["in_transition"] or info["phase"] == 2
    m = GreenMemory(2, horizon_s=10)
    m.reset({"sim_time": 0.0, "phase": 0, "in_transition": False})
    assert np.allclose(m.update({"sim_time": 25.0, "phase": 0, "in_transition": False}), [0, 1])


@pytest.mark.slow
def test_cycle_actions_keep_or_advance_in_plan_order(make_env):
    from agents.features import CycleActionWrapper, cycle_action

    assert cycle_action(0, {"phase": 3}, 4) == 3 and cycle_action(1, {"phase": 3}, 4) == 0
    env = CycleActionWrapper(make_env(episode_seconds=SHORT))
    assert env.action_space.n == 2
    env.reset(seed=0)
    phases = []
    for a in [0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0]:
        *_, info = env.step(a)
        if not info["in_transition"]:
            phases.append(info["phase"])
    order = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    assert order == [0, 1, 2, 3, 0]


@pytest.mark.slow
def test_flows_are_the_steps_departures_and_arrivals_per_lane_at_saturation(make_env):
    from agents.features import FLOW_HIGH, Flows, wrap

    env = wrap(make_env(episode_seconds=SHORT, observation="true"), "green-memory+flows", "phase")
    units = env.unwrapped.units
    n = len(units)
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape == (n + 4 + 1 + 4 + 2 * n,)
    per_step = np.array([len(u.lanes) for u in units]) * 0.5 * env.unwrapped.config.delta_time
    moved = 0.0
    for a in [0] * 8 + [2] * 8:
        obs, *_, info = env.step(a)
        assert env.observation_space.contains(obs)
        expected = np.clip(np.concatenate([info["departures"], info["arrivals"]]) / np.tile(per_step, 2), 0, FLOW_HIGH)
        assert np.allclose(obs[-2 * n:], expected)
        moved += info["departures"].sum()
    assert moved > 0
    with pytest.raises(InputError, match="lanes"):
        Flows([1, 0], 5.0)


@pytest.mark.slow
def test_sd_is_each_units_estimate_sd_over_its_jam_capacity_and_zero_on_true_counts(make_env):
    from agents.features import Uncertainty, wrap

    env = wrap(make_env(episode_seconds=SHORT, observation="estimated", lmp=0.3), "green-memory+sd", "phase")
    units = env.unwrapped.units
    n = len(units)
    capacity = np.array([u.jam_capacity for u in units])
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape == (n + 4 + 1 + 4 + n,)
    seen = []
    for a in [0] * 8 + [2] * 8:
        obs, *_, info = env.step(a)
        assert env.observation_space.contains(obs)
        expected = np.clip(np.sqrt(info["estimated_lane_count_var"]) / capacity, 0.0, 1.0)
        assert np.allclose(obs[-n:], expected, atol=1e-6)
        seen.append(obs[-n:].copy())
    assert np.max(seen) > 0  # the estimates are uncertain at LMP 0.3
    truth = wrap(make_env(episode_seconds=SHORT, observation="true"), "green-memory+sd", "phase")
    obs, _ = truth.reset(seed=0)
    obs, *_ = truth.step(0)
    assert not obs[-n:].any()
    with pytest.raises(InputError, match="capacities"):
        Uncertainty([10.0, 0.0], truth=False)


@pytest.mark.slow
@pytest.mark.parametrize("features", ["green-memory", "green-memory+flows", "green-memory+sd"])
def test_sb3_controller_acts_as_the_policy_did_in_its_training_wrappers(make_env, tmp_path, features):
    """Features and keep/advance actions computed by the controller equal the training wrappers'."""
    import json

    from stable_baselines3 import PPO

    from agents.features import wrap

    env = make_env(episode_seconds=SHORT, observation="true")
    wrapped = wrap(env, features, "cycle")
    model = PPO("MlpPolicy", wrapped, n_steps=64, batch_size=64, seed=0, device="cpu")
    model.learn(64)
    run = tmp_path / "run"
    run.mkdir()
    model.save(run / "model.zip")
    (run / "config.json").write_text(json.dumps({"ppo": {"features": features, "actions": "cycle"}}))
    obs, info = wrapped.reset(seed=9)
    expected = []
    for _ in range(40):
        a, _ = model.predict(obs, deterministic=True)
        expected.append(info["phase"] if int(a) == 0 else (info["phase"] + 1) % 4)
        obs, *_, info = wrapped.step(int(a))
    controller = make_controller(f"ppo:{run}")
    assert (controller.features, controller.actions) == (features, "cycle")
    obs, info = env.reset(seed=9)
    controller.reset(env)
    got = []
    for _ in range(40):
        got.append(controller.act(obs, info))
        obs, *_, info = env.step(got[-1])
    assert got == expected and len(set(got)) > 1


@pytest.mark.slow
def test_dqn_and_ppo_load_from_a_saved_model_and_act_deterministically(make_env, tmp_path):
    import gymnasium as gym
    from stable_baselines3 import DQN

    import envs

    env = gym.make(envs.ENV_ID, episode_seconds=SHORT, observation="true", cache_dir=str(tmp_path / "c"))
    try:
        model = DQN("MlpPolicy", env, learning_starts=50, buffer_size=500, seed=0, device="cpu")
        model.learn(120)
        model.save(tmp_path / "dqn.zip")
        controller = make_controller(f"dqn:{tmp_path / 'dqn.zip'}")
        first = rollout(env, controller, seed=7)
        again = rollout(env, controller, seed=7)
        assert [i["phase"] for i in first] == [i["phase"] for i in again]
        assert first[-1]["episode_summary"]["completed_trips"] > 0
    finally:
        env.close()
    with pytest.raises(ValueError, match="no such model"):
        make_controller(f"ppo:{tmp_path / 'missing.zip'}")
    with pytest.raises(ValueError, match="cannot load"):
        (tmp_path / "junk.zip").write_bytes(b"not a zip")
        make_controller(f"ppo:{tmp_path / 'junk.zip'}")


def test_make_controller_names():
    assert isinstance(make_controller("fixed"), FixedTimeController)
    assert isinstance(make_controller("longest-queue"), LongestQueueController)
    assert isinstance(make_controller("fixed-oracle"), FixedTimeController)
    assert make_controller("fixed-detector").name == "fixed-detector"
    assert make_controller("fixed-probe", period_s=300).period_s == 300
    for bad in ("webster", "ppo:", "sac:x.zip"):
        with pytest.raises(ValueError, match="controller"):
            make_controller(bad)
    with pytest.raises(ValueError, match="switch_threshold"):
        MaxPressureController(switch_threshold=-1)


def test_importing_the_controllers_and_commands_starts_nothing():
    import sys

    code = ("import sys, agents, agents.features, agents.sb3, train.ppo, train.evaluate, train.compare, train.trace, "
            "train.rollouts, train.training, train.report\n"
            "print(sorted(m for m in ('libsumo', 'traci', 'torch', 'stable_baselines3') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_a_policy_runs_on_the_counts_it_was_trained_on(tmp_path):
    """A run's config.json names its granularity; one written before lane groups counted approaches."""
    import json

    from agents.sb3 import run_interface

    model = tmp_path / "run" / "model.zip"
    model.parent.mkdir()
    assert run_interface(model) == ("none", "phase", None)  # no config: the environment's own
    (model.parent / "config.json").write_text(json.dumps({"ppo": {"features": "green-memory", "actions": "cycle",
                                                                   "env": {"lmp": 0.3}}}))
    assert run_interface(model) == ("green-memory", "cycle", "approach")
    (model.parent / "config.json").write_text(json.dumps({"ppo": {"env": {"granularity": "lane"}}}))
    assert run_interface(model) == ("none", "phase", "lane")


def test_a_rule_based_controller_takes_its_arguments_as_json_after_its_name():
    from agents import make_controller
    from estimation.checks import InputError

    mp = make_controller('max-pressure:{"switch_threshold": 0, "max_red_s": null}')
    assert mp.switch_threshold == 0.0 and mp.max_red_s is None
    assert make_controller("max-pressure").switch_threshold > 0  # the defaults otherwise
    for bad, word in (("max-pressure:{switch", "JSON"), ("max-pressure:[1]", "JSON object"),
                      ('max-pressure:{"speed": 3}', "speed"), ('max-pressure:{"switch_threshold": -1}', "switch")):
        with pytest.raises(InputError, match=word):
            make_controller(bad)


@pytest.mark.slow  # builds and saves a policy
def test_a_shared_policy_is_padded_onto_a_smaller_signal_and_any_other_policy_must_fit_exactly(tmp_path):
    """A run that shared one policy over a network's signals (config.json "network": true) saw padded observations;
    a policy trained on one intersection runs only where the spaces are its own."""
    import json
    from types import SimpleNamespace

    import gymnasium as gym
    from stable_baselines3 import PPO

    class Wide(gym.Env):  # the policy's spaces: 13 entries and a green memory of 4, keep/advance
        observation_space = gym.spaces.Box(0.0, 3.0, (13 + 4,), np.float32)
        action_space = gym.spaces.Discrete(2)

    run = tmp_path / "run"
    run.mkdir()
    PPO("MlpPolicy", Wide(), n_steps=64, batch_size=64, seed=0, device="cpu").save(run / "model.zip")

    def signal(entries: int, greens: int) -> SimpleNamespace:
        s = SimpleNamespace(observation_space=gym.spaces.Box(0.0, 3.0, (entries,), np.float32),
                            action_space=gym.spaces.Discrete(greens), sim_time=0.0)
        s.unwrapped = s
        return s

    interface = {"features": "green-memory", "actions": "cycle", "env": {"granularity": "lane"}}
    (run / "config.json").write_text(json.dumps({"network": True, "ppo": interface}))
    shared = make_controller(f"ppo:{run}")
    small = signal(9, 3)  # 9 + 3 entries, padded to 17
    shared.reset(small)
    info = {"phase": 2, "in_transition": False, "sim_time": 5.0}
    assert shared.act(np.zeros(9, np.float32), info) in (0, 2)  # keep, or advance past the last green to the first
    with pytest.raises(InputError, match=r"trained on observations \(17,\)"):
        shared.reset(signal(15, 4))  # 15 + 4 entries: wider than the policy's
    (run / "config.json").write_text(json.dumps({"ppo": interface}))  # trained on one intersection
    single = make_controller(f"ppo:{run}")
    single.reset(signal(13, 4))
    with pytest.raises(InputError, match=r"this signal gives \(12,\)"):
        single.reset(small)
