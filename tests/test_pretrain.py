"""Behaviour cloning before PPO (train/pretrain.py, ``PPOConfig.pretrain``): the cloned policy takes its teacher's
actions, the teacher's traffic is training traffic, a teacher that does not fit the policy's environment is refused
in one line before SUMO starts, and a sweep can keep the cloned policy alone (``timesteps = 0``)."""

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
from train.config import SEED_SPACE, PPOConfig, teacher_seeds, training_seed
from train.pretrain import Demonstrations, agreement, discounted_returns, fit, make_teacher

ROOT = Path(__file__).resolve().parents[1]
BC = {"algorithm": "maskable-ppo", "actions": "phase", "pretrain": "stop-bar-greedy", "decision_s": 1,
      "observe": ("counts", "queue", "arriving")}


# -- configuration (no SUMO) ---------------------------------------------------------------------------
def test_a_run_without_a_teacher_keeps_its_key_and_zero_steps_need_one():
    from train.sweeps.cells import training_key

    plain = PPOConfig()
    data = plain.to_json()
    for name in ("pretrain", "pretrain_episodes", "pretrain_epochs"):
        data.pop(name)
    assert training_key(PPOConfig.from_json(data)) == training_key(plain)
    cloned = PPOConfig(**BC, timesteps=0)
    assert cloned.timesteps == 0 and PPOConfig.from_json(json.loads(json.dumps(cloned.to_json()))) == cloned
    assert training_key(cloned) != training_key(PPOConfig(**{**BC, "pretrain": None}, timesteps=1))
    with pytest.raises(InputError, match="timesteps"):
        PPOConfig(timesteps=0)


@pytest.mark.parametrize("kwargs,word", [
    ({"pretrain": "oracle"}, "pretrain: must be a rule-based controller"),
    ({"actions": "cycle"}, "actions must be 'phase'"),
    ({"algorithm": "dqn"}, "not algorithm dqn"),
    ({"algorithm": "recurrent-ppo"}, "not algorithm recurrent-ppo"),
    ({"pretrain_episodes": 0}, "pretrain_episodes"),
])
def test_a_teacher_that_does_not_fit_the_run_is_named(kwargs, word):
    with pytest.raises(InputError, match=word):
        PPOConfig(**{**BC, **kwargs})


def test_the_teacher_must_decide_at_the_policys_tempo_on_what_it_observes():
    make_teacher("stop-bar-greedy", PPOConfig(**BC))  # fits
    with pytest.raises(InputError, match=r"delta_time = 1\.0.*\[ppo\] decision_s"):
        make_teacher("stop-bar-greedy", PPOConfig(**{**BC, "decision_s": None}))
    with pytest.raises(InputError, match=r"observe.*\[ppo\] observe"):
        make_teacher("stop-bar-greedy", PPOConfig(**{**BC, "observe": ("counts",)}))


def test_a_teacher_takes_its_arguments_as_json_after_its_name():
    cfg = PPOConfig(**{**BC, "pretrain": 'stop-bar-greedy:{"ratio": 4}'})
    teacher = make_teacher(cfg.pretrain, cfg)
    assert teacher.ratio == 4.0 and make_teacher("stop-bar-greedy", cfg).ratio == 2.0
    assert PPOConfig.from_json(json.loads(json.dumps(cfg.to_json()))) == cfg
    with pytest.raises(InputError, match=r"^pretrain: controller .*stop-bar-greedy takes no argument 'rate'"):
        PPOConfig(**{**BC, "pretrain": 'stop-bar-greedy:{"rate": 4}'})
    with pytest.raises(InputError, match="pretrain: must be a rule-based controller"):
        PPOConfig(**{**BC, "pretrain": 'oracle:{"ratio": 4}'})


def test_the_teachers_traffic_is_training_traffic_of_its_own():
    seeds = teacher_seeds(3, 4)
    assert seeds == teacher_seeds(3, 4) and len(set(seeds)) == 4
    assert min(seeds) >= SEED_SPACE and seeds != teacher_seeds(4, 4)
    assert training_seed(3, 0) not in seeds


def test_discounted_returns_restart_after_an_episode():
    r = np.array([1.0, 1.0, 1.0, 2.0, 2.0])
    done = np.array([False, False, True, False, True])
    assert discounted_returns(r, done, 0.5) == pytest.approx([1.75, 1.5, 1.0, 3.0, 2.0])


class _Toy(gym.Env):
    """A 4-green signal's shape: each green's demand and whether it is shown observed, four actions."""

    observation_space = gym.spaces.Box(0.0, 1.0, (8,), np.float32)
    action_space = gym.spaces.Discrete(4)

    def reset(self, *, seed=None, options=None):
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 0.0, True, False, {}


def _toy_demonstrations(n: int, seed: int) -> Demonstrations:
    """A teacher that keeps the current green (one-hot in obs[4:]) unless another green's demand (obs[:4]) beats it
    by 0.3; a third of the decisions are masked to the current green."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(0, 1, (n, 8)).astype(np.float32)
    kept = rng.integers(0, 4, n)
    obs[:, 4:] = np.eye(4)[kept]
    masks = np.ones((n, 4), dtype=bool)
    young = rng.uniform(size=n) < 1 / 3
    masks[young] = False
    masks[young, kept[young]] = True
    best = np.argmax(obs[:, :4], axis=1)
    switch = obs[np.arange(n), best] > obs[np.arange(n), kept] + 0.3
    actions = np.where(switch & ~young, best, kept)
    return Demonstrations(obs=obs, masks=masks, actions=actions.astype(np.int64), rewards=-obs[:, :4].sum(axis=1),
                          dones=np.arange(n) % 100 == 99, kept=kept.astype(np.int64))


# without a mask, plain PPO's distribution must also learn which greens the minimum green holds: a looser bar
@pytest.mark.parametrize("algorithm,bar_seen,bar_unseen", [("maskable-ppo", 0.9, 0.85), ("ppo", 0.75, 0.7)])
def test_cloning_reproduces_the_teachers_decisions_on_samples_it_did_not_see(algorithm, bar_seen, bar_unseen):
    from agents.sb3 import algorithm_class

    model = algorithm_class(algorithm)("MlpPolicy", _Toy(), seed=0, device="cpu", policy_kwargs={"net_arch": [64, 64]})
    demos, unseen = _toy_demonstrations(600, 0), _toy_demonstrations(300, 1)
    before = agreement(model, unseen)
    returns = discounted_returns(demos.rewards, demos.dones, 0.9)
    figures = fit(model, demos, returns, epochs=60)
    after = agreement(model, unseen)
    assert before["agreement_free"] < 0.6
    assert figures["agreement_free"] > bar_seen and after["agreement_free"] > bar_unseen, (before, figures, after)
    assert after["agreement_switch"] > 0.5 and after["switch_decisions"] > 30
    assert figures["value_mse"] < 0.1 * np.mean(returns**2)  # the critic learned the returns' level


def test_a_sweep_keeps_the_cloned_policy_alone_only_with_a_teacher():
    from train.sweeps.cells import expand
    from train.sweeps.spec import from_toml

    ppo = {k: list(v) if isinstance(v, tuple) else v for k, v in BC.items() if k != "algorithm"}
    spec = from_toml({"sweep": {"controllers": ["maskable-ppo"], "observations": ["true"], "train_seeds": [0, 1],
                                "timesteps": 0},
                      "ppo": {**ppo, "n_steps": 900, "batch_size": 300}})
    trained = [c for c in expand(spec) if c.kind == "train"]
    assert [c.training.timesteps for c in trained] == [0, 0]
    assert all(c.training.pretrain == "stop-bar-greedy" for c in trained)
    with pytest.raises(InputError, match="timesteps"):
        from_toml({"sweep": {"controllers": ["maskable-ppo"], "observations": ["true"], "timesteps": 0}})


def test_a_teacher_that_does_not_fit_is_one_line_before_anything_runs(tmp_path):
    for args, word in ((["--pretrain", "oracle"], "pretrain: must be a rule-based controller"),
                       (["--pretrain", "stop-bar-greedy", "--actions", "cycle"], "actions must be 'phase'"),
                       (["--pretrain", "stop-bar-greedy", "--actions", "phase"], "the teacher needs"),
                       (["--timesteps", "0"], "timesteps")):
        out = tmp_path / "out"
        proc = subprocess.run([sys.executable, "-m", "train.ppo", "--algorithm", "maskable-ppo", *args, "--out",
                               str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and word in lines[0], (args, proc.stderr)
        assert not (out / "model.zip").exists()


# -- SUMO ----------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_stop_bar_greedy_cloned_on_a_few_hundred_decisions_takes_its_actions():
    from agents.sb3 import algorithm_class
    from train.pretrain import collect

    cfg = PPOConfig(**BC, env=EnvConfig(observation="true", episode_seconds=300), n_envs=1, n_steps=300,
                    batch_size=100)
    demos = collect(cfg, "stop-bar-greedy", teacher_seeds(0, 2))
    assert len(demos) == 600 and demos.obs.shape[1] == 33 and demos.dones.sum() == 2
    assert demos.masks[np.arange(len(demos)), demos.actions].all()  # the teacher respects the minimum green
    assert demos.switches.sum() > 5
    model = algorithm_class("maskable-ppo")("MlpPolicy", _Like(demos.obs.shape[1]), seed=0, device="cpu")
    figures = fit(model, demos, discounted_returns(demos.rewards, demos.dones, 0.99), epochs=60)
    assert figures["agreement_free"] > 0.9, figures


class _Like(_Toy):
    def __init__(self, width: int) -> None:
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (width,), np.float32)
