"""Learned control at actuated's tempo: MaskablePPO's action mask, RecurrentPPO's LSTM state, the policy's own decision
interval and observation, and one policy over random LMPs; through the one training path (checkpoints, --resume) and
the one evaluation path (the SB3 controller), and the sweeps; bad arguments are one line, exit 2, before SUMO starts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from envs.config import EnvConfig
from estimation.checks import InputError
from train.config import PPOConfig

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
SHORT = ["--episode-seconds", "60", "--no-progress", "--eval-episodes", "0"]


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([PY, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


# -- configuration (no SUMO) ---------------------------------------------------------------------------
def test_the_new_fields_round_trip_and_leave_an_old_runs_key_alone():
    from train.sweeps.cells import training_key

    cfg = PPOConfig(env=EnvConfig(observation="estimated"), algorithm="maskable-ppo", decision_s=1,
                    observe="counts", lmp_range=[0.1, 0.9])
    assert cfg.decision_s == 1.0 and cfg.observe == ("counts",) and cfg.lmp_range == (0.1, 0.9)
    assert cfg.train_env.delta_time == 1.0 and cfg.env.delta_time == 5.0
    assert PPOConfig.from_json(json.loads(json.dumps(cfg.to_json()))) == cfg
    # a run that sets none of them trains as before: the same key as a config without the fields
    plain = PPOConfig()
    data = plain.to_json()
    for name in ("decision_s", "observe", "lmp_range", "lstm_hidden_size"):
        data.pop(name)
    assert PPOConfig.from_json(data) == plain and training_key(PPOConfig.from_json(data)) == training_key(plain)
    # the LSTM's width is RecurrentPPO's alone: another algorithm's key ignores it
    assert training_key(PPOConfig(lstm_hidden_size=8)) == training_key(plain)
    assert training_key(PPOConfig(algorithm="recurrent-ppo", lstm_hidden_size=8)) != \
        training_key(PPOConfig(algorithm="recurrent-ppo"))


@pytest.mark.parametrize("kwargs,word", [
    ({"lmp_range": (0.1, 0.9), "env": EnvConfig(observation="true")}, "lmp_range: the policy observes true"),
    ({"lmp_range": (0.9, 0.1)}, "lmp_range"),
    ({"lmp_range": (0.0, 0.5)}, "lmp_range"),
    ({"decision_s": 0.5}, "decision_s: delta_time must be a multiple"),
    ({"observe": ("counts", "speed")}, "observe: observe"),
    ({"algorithm": "maskable-ppo", "network": True}, "algorithm maskable-ppo: one intersection only"),
    ({"algorithm": "recurrent-ppo", "lstm_hidden_size": 0}, "lstm_hidden_size"),
])
def test_bad_interface_fields_name_themselves(kwargs, word):
    with pytest.raises(InputError, match=word):
        PPOConfig(**kwargs)


class _Info(dict):
    pass


def _obs(elapsed_s: float, max_green: float = 60.0) -> np.ndarray:
    return np.array([0.5, 0.2, 1.0, 0.0, elapsed_s / max_green], dtype=np.float32)


def test_the_mask_holds_the_green_below_its_minimum_and_in_a_transition():
    from agents.features import ActionMask

    mask = ActionMask(4, min_green=10.0, max_green=60.0)
    young = mask(_obs(9.0), {"phase": 2, "in_transition": False})
    assert young.tolist() == [False, False, True, False]
    assert mask(_obs(10.0), {"phase": 2, "in_transition": False}).all()  # 10/60 in float32 still counts as 10 s
    assert mask(_obs(0.0), {"phase": 1, "in_transition": True}).tolist() == [False, True, False, False]
    cycle = ActionMask(4, 10.0, 60.0, actions="cycle")
    assert cycle(_obs(3.0), {"phase": 0, "in_transition": False}).tolist() == [True, False]
    assert cycle(_obs(30.0), {"phase": 0, "in_transition": False}).tolist() == [True, True]
    wide = ActionMask(2, 10.0, 60.0, width=4)  # a shared policy's extra actions are never allowed
    assert wide(_obs(30.0), {"phase": 0, "in_transition": False}).tolist() == [True, True, False, False]
    with pytest.raises(InputError, match="mask"):
        ActionMask(4, 10.0, 60.0, width=3)


def test_a_mask_on_continuous_actions_is_refused():
    from agents.features import ActionMaskWrapper

    class Continuous(gym.Env):
        observation_space = gym.spaces.Box(0.0, 1.0, (3,))
        action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    with pytest.raises(InputError, match="mask: an action mask needs discrete actions"):
        ActionMaskWrapper(Continuous())


def test_a_sweep_trains_one_policy_over_random_lmps_per_seed_and_evaluates_it_at_every_lmp():
    from train.sweeps.cells import expand
    from train.sweeps.spec import from_toml

    spec = from_toml({"sweep": {"controllers": ["maskable-ppo"], "observations": ["estimated"],
                                "lmps": [0.3, 0.1, 0.9], "models": ["trajectory"], "train_seeds": [0, 1],
                                "timesteps": 7200},
                      "ppo": {"lmp_range": [0.1, 0.9], "decision_s": 1, "n_steps": 1800, "batch_size": 600}})
    cells = expand(spec)
    trained = [c for c in cells if c.kind == "train"]
    assert [(c.lmp, c.train_seed) for c in trained] == [(0.3, 0), (0.3, 1)]
    assert all(c.training.algorithm == "maskable-ppo" and c.training.lmp_range == (0.1, 0.9) for c in trained)
    moved = [c for c in cells if c.kind == "transfer"]
    assert sorted((c.lmp, c.train_seed) for c in moved) == [(0.1, 0), (0.1, 1), (0.9, 0), (0.9, 1)]
    assert all(c.observation == "estimated" and c.source.train_seed == c.train_seed for c in moved)
    assert {c.group for c in cells} == {("maskable-ppo", "estimated", x, "trajectory") for x in (0.1, 0.3, 0.9)}
    with pytest.raises(InputError, match=r"lmp_range: a policy over random LMPs trains on the estimates"):
        from_toml({"sweep": {"controllers": ["ppo"], "observations": ["true", "estimated"]},
                   "ppo": {"lmp_range": [0.1, 0.9]}})


def test_command_line_options_that_do_not_fit_are_one_line_before_anything_runs(tmp_path):
    for args, word in ((["--algorithm", "ppo", "--lstm-hidden-size", "8"], "--lstm-hidden-size is not a PPO option"),
                       (["--lmp-range", "0.9,0.1"], "--lmp-range"),
                       (["--observation", "true", "--lmp-range", "0.1,0.9"], "lmp_range: the policy observes true"),
                       (["--observe", "counts,speed"], "--observe"),
                       (["--decision-s", "0.5"], "decision_s"),
                       (["--algorithm", "maskable-ppo", "--network"], "one intersection only")):
        out = tmp_path / "out"
        proc = run_cli("-m", "train.ppo", *args, "--out", str(out), timeout=120)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and word in lines[0], (args, proc.stderr)
        assert not out.exists()


# -- the environment (SUMO) -------------------------------------------------------------------------------
@pytest.mark.slow
def test_an_episode_at_its_own_lmp_draws_its_probes_and_sets_rho_then_the_next_returns(make_env):
    env = make_env(observation="estimated", lmp=0.3, episode_seconds=300.0)
    junction = env.junction
    env.reset(seed=5, options={"lmp": 0.9})
    assert env.core.draws.lmp == 0.9 and junction.filter_config.rho == 0.9
    for _ in range(60):
        env.step(0)
    share_high = env.core.draws.share()
    env.reset(seed=5)
    assert env.core.draws.lmp == 0.3 and junction.filter_config.rho == 0.3
    for _ in range(60):
        env.step(0)
    assert share_high > 0.75 and env.core.draws.share() < 0.45
    with pytest.raises(InputError, match="options lmp"):
        env.reset(seed=5, options={"lmp": 1.5})


@pytest.mark.slow
def test_random_lmps_follow_the_reset_seed(make_env):
    from train.vec import RandomLMP

    env = RandomLMP(make_env(observation="estimated", episode_seconds=10.0), 0.1, 0.9)
    draws = []
    for seed in (7, None, 7, None):
        env.reset(seed=seed)
        draws.append(env.lmp)
        assert env.unwrapped.core.draws.lmp == env.lmp == env.unwrapped.junction.filter_config.rho
    assert draws[0] == draws[2] and draws[1] == draws[3] and draws[0] != draws[1]
    assert all(0.1 <= x <= 0.9 for x in draws)


@pytest.mark.slow
def test_the_training_mask_follows_the_signal_every_second(make_env):
    from agents.features import wrap

    env = wrap(make_env(observation="true", delta_time=1.0, episode_seconds=120.0), "green-memory", mask=True)
    env.reset(seed=3)
    signal = env.unwrapped.junction.signal
    rng = np.random.default_rng(0)
    held = free = 0
    for _ in range(100):
        mask = env.get_wrapper_attr("action_masks")()
        if signal.in_transition or signal.elapsed < signal.min_green:
            assert mask.sum() == 1 and mask[signal.green]
            held += 1
        else:
            assert mask.all()
            free += 1
        env.step(int(rng.choice(np.flatnonzero(mask))))
    assert held and free


# -- training and evaluation (SUMO, a few hundred steps) --------------------------------------------------
@pytest.mark.slow
def test_maskable_ppo_at_one_second_trains_resumes_and_evaluates_with_its_mask_tempo_and_observation(tmp_path):
    from agents import make_controller
    from train.rollouts import evaluate

    out = tmp_path / "run"
    proc = run_cli("-m", "train.ppo", "--algorithm", "maskable-ppo", "--observation", "true", "--decision-s", "1",
                   "--observe", "counts,queue,arriving", "--actions", "phase", "--timesteps", "60", "--n-steps", "30",
                   "--batch-size", "30", "--n-epochs", "1", "--checkpoint-every", "30", "--n-envs", "2",
                   "--out", str(out), *SHORT)
    assert proc.returncode == 0, proc.stderr
    assert "MASKABLE-PPO on" in proc.stdout and "counts+queue+arriving every 1 s" in proc.stdout
    saved = json.loads((out / "config.json").read_text())
    assert saved["algorithm"] == "MASKABLE-PPO" and saved["ppo"]["decision_s"] == 1.0
    proc = run_cli("-m", "train.ppo", "--resume", str(out), "--timesteps", "120")
    assert proc.returncode == 0 and "at step 60" in proc.stdout, proc.stderr
    from sb3_contrib import MaskablePPO

    assert MaskablePPO.load(out / "model.zip", device="cpu").num_timesteps == 120
    controller = make_controller(f"maskable-ppo:{out}")
    assert controller.env_overrides(EnvConfig()) == {
        "signal_control": "agent", "granularity": "lane", "delta_time": 1.0,
        "observe": ("counts", "queue", "arriving"), "near_m": 50.0}
    # every action it takes is allowed by the mask, and no request is refused by the signal's minimum green
    env = gym.make("ProbeCountIntersection-v0", config=EnvConfig(observation="true", episode_seconds=60.0),
                   **controller.env_overrides(EnvConfig()))
    obs, info = env.reset(seed=10000)
    controller.reset(env)
    steps = 0
    while True:
        action = controller.act(obs, info)
        assert controller._mask(obs, info)[action]
        obs, _r, _t, truncated, info = env.step(action)
        steps += 1
        if truncated:
            break
    env.close()
    assert steps == 60
    figures = evaluate(f"maskable-ppo:{out}", EnvConfig(observation="true", episode_seconds=60.0), 1, 10000)
    assert figures["episodes"] == 1 and figures["mean_delay_s"] > 0
    # the wrong algorithm's name for a run: one line, exit 2, before SUMO starts
    proc = run_cli("-m", "train.evaluate", "--controller", f"ppo:{out}", "--observation", "true")
    assert proc.returncode == 2 and "the run trained MASKABLE-PPO" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_recurrent_ppo_over_random_lmps_keeps_its_lstm_state_within_an_episode(tmp_path):
    from agents import make_controller
    from train.rollouts import evaluate

    out = tmp_path / "run"
    proc = run_cli("-m", "train.ppo", "--algorithm", "recurrent-ppo", "--observation", "estimated", "--model",
                   "trajectory", "--lmp-range", "0.1,0.9", "--lstm-hidden-size", "16", "--timesteps", "48",
                   "--n-steps", "24", "--batch-size", "24", "--n-epochs", "1", "--n-envs", "2", "--out", str(out),
                   *SHORT)
    assert proc.returncode == 0, proc.stderr
    assert "LMP 0.1-0.9 drawn per episode" in proc.stdout
    controller = make_controller(f"recurrent-ppo:{out}")
    assert controller.model.policy.lstm_actor.hidden_size == 16
    env = gym.make("ProbeCountIntersection-v0", config=EnvConfig(observation="estimated", lmp=0.6,
                                                                 episode_seconds=30.0))
    obs, info = env.reset(seed=1)
    controller.reset(env)
    assert controller._state is None
    controller.act(obs, info)
    first = [s.copy() for s in controller._state[0]]
    controller.act(*env.step(0)[::4])
    assert not np.array_equal(first[0], controller._state[0][0])  # the state carries over within the episode
    env.reset(seed=1)
    controller.reset(env)
    assert controller._state is None and controller._episode_start.all()
    env.close()
    # the same policy at another LMP, twice: the state starts anew with each episode, so the figures repeat
    config = EnvConfig(observation="estimated", lmp=0.9, estimator={"model": "trajectory"}, episode_seconds=60.0)
    assert evaluate(f"recurrent-ppo:{out}", config, 1, 10000) == evaluate(f"recurrent-ppo:{out}", config, 1, 10000)


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray at a time (conftest)
def test_a_sweep_on_ray_trains_a_masked_policy_over_random_lmps_with_this_checkouts_code(tmp_path, capsys):
    from train.sweep import main

    spec = tmp_path / "spec.toml"
    spec.write_text('[sweep]\ncontrollers = ["maskable-ppo"]\nobservations = ["estimated"]\nlmps = [0.3, 0.9]\n'
                    'models = ["trajectory"]\ntrain_seeds = [0]\ntimesteps = 60\neval_episodes = 1\n'
                    '[scenario]\nepisode_seconds = 60\n'
                    '[ppo]\nactions = "phase"\nn_envs = 1\nn_steps = 60\nbatch_size = 60\nn_epochs = 1\n'
                    'decision_s = 1\nobserve = ["counts", "queue", "arriving"]\nlmp_range = [0.1, 0.9]\n')
    out = tmp_path / "out"
    assert main([str(spec), "--workers", "2", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["ran"] == 2 and summary["failed"] == 0
    assert {(g["controller"], g["lmp"]) for g in summary["groups"]} == {("maskable-ppo", 0.3), ("maskable-ppo", 0.9)}
    trained = next(p.parent for p in (out / "cells").glob("*/model.zip"))
    saved = json.loads((trained / "config.json").read_text())["ppo"]
    assert saved["algorithm"] == "maskable-ppo" and saved["lmp_range"] == [0.1, 0.9] and saved["decision_s"] == 1.0
