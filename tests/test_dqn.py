"""DQN beside PPO: the configuration's algorithm (old files read back as PPO), a short DQN run that trains,
saves, resumes with its replay buffer and evaluates through ``dqn:DIR``, and the command's bad arguments."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from envs.config import EnvConfig
from estimation.checks import InputError
from train.config import PPOConfig, TrainConfig

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([PY, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_the_algorithm_round_trips_and_a_config_written_before_it_reads_back_as_ppo():
    cfg = PPOConfig(env=EnvConfig(observation="true"), algorithm="dqn", buffer_size=5_000, learning_starts=0,
                    exploration_fraction=0.5, exploration_final_eps=0.0, target_update_interval=200, train_freq=2,
                    gradient_steps=3, net_arch=(128, 128), batch_size=32)
    again = PPOConfig.from_json(json.loads(json.dumps(cfg.to_json())))
    assert again == cfg and again.algorithm == "dqn" and TrainConfig is PPOConfig
    old = PPOConfig().to_json()
    for name in ("algorithm", "buffer_size", "learning_starts", "exploration_fraction", "exploration_final_eps",
                 "target_update_interval", "train_freq", "gradient_steps"):
        del old[name]  # what config.json held before DQN existed
    assert PPOConfig.from_json(old) == PPOConfig() and PPOConfig.from_json(old).algorithm == "ppo"
    # PPO's rollout/minibatch rule is PPO's only
    PPOConfig(algorithm="dqn", n_steps=100, batch_size=64)
    with pytest.raises(InputError, match="batch_size"):
        PPOConfig(n_steps=100, batch_size=64)
    for bad, word in (({"algorithm": "a2c"}, "algorithm"), ({"exploration_fraction": 0.0}, "exploration_fraction"),
                      ({"exploration_final_eps": 1.5}, "exploration_final_eps"), ({"train_freq": 0}, "train_freq"),
                      ({"learning_starts": -1}, "learning_starts"),
                      ({"algorithm": "dqn", "buffer_size": 100}, "buffer_size")):
        with pytest.raises(InputError, match=word):
            PPOConfig(**bad)


def test_a_network_run_round_trips_and_one_written_before_the_field_reads_back_as_a_network_run():
    from train.config import saved_config

    cfg = PPOConfig(network=True, tls_ids="J0, J2")
    assert cfg.tls_ids == ("J0", "J2")
    assert PPOConfig.from_json(json.loads(json.dumps(cfg.to_json()))) == cfg
    assert PPOConfig.from_json(PPOConfig().to_json()) == PPOConfig() and not PPOConfig().network
    old = {"network": True, "tls_ids": "J1", "ppo": PPOConfig().to_json()}  # config.json of a network run before
    for name in ("network", "tls_ids"):
        del old["ppo"][name]
    assert saved_config(old) == PPOConfig(network=True, tls_ids=("J1",))
    with pytest.raises(InputError, match="tls_ids: only for a network run"):
        PPOConfig(tls_ids=("J0",))
    with pytest.raises(InputError, match="network must be true or false"):
        PPOConfig(network="yes")


def test_a_controller_refuses_a_run_of_the_other_algorithm_and_reads_an_old_run_as_ppo(tmp_path):
    from agents.sb3 import run_algorithm

    model = tmp_path / "model.zip"
    assert run_algorithm(model) is None
    (tmp_path / "config.json").write_text(json.dumps({"ppo": {"env": {}}}))  # before DQN: a PPO run
    assert run_algorithm(model) == "ppo"
    (tmp_path / "config.json").write_text(json.dumps({"ppo": PPOConfig(algorithm="dqn").to_json()}))
    assert run_algorithm(tmp_path / "checkpoints" / "latest.zip") == "dqn"
    model.write_bytes(b"not a zip")
    from agents import make_controller

    with pytest.raises(InputError, match="trained DQN, not PPO"):
        make_controller(f"ppo:{tmp_path}")


@pytest.mark.slow
def test_short_dqn_run_trains_resumes_with_its_replay_buffer_and_evaluates_as_dqn_dir(tmp_path):
    from stable_baselines3 import DQN
    from stable_baselines3.common.save_util import load_from_pkl

    out = tmp_path / "run"
    proc = run_cli("-m", "train.dqn", "--observation", "true", "--n-envs", "2", "--out", str(out), "--seed", "3",
                   "--timesteps", "320", "--learning-starts", "50", "--net-arch", "32,16", "--checkpoint-every", "160",
                   "--episode-seconds", "300", "--eval-episodes", "0", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("DQN on")
    config = json.loads((out / "config.json").read_text())
    assert config["algorithm"] == "DQN" and config["ppo"]["algorithm"] == "dqn"
    saved = PPOConfig.from_json(config["ppo"])
    assert saved.net_arch == (32, 16) and saved.learning_starts == 50
    model = DQN.load(out / "model.zip", device="cpu")  # SB3 collects train_freq (4) x n_envs (2) steps at a time
    assert model.num_timesteps == 320 and model.policy.net_arch == [32, 16] and model._n_updates > 0
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())
    assert latest["steps"] == 320 and latest["replay_buffer"] == "replay_buffer_320.pkl"
    # resume: the step count and the replay buffer continue (SB3's buffer: pos rows of n_envs transitions)
    proc = run_cli("-m", "train.ppo", "--resume", str(out), "--timesteps", "480")
    assert proc.returncode == 0, proc.stderr
    assert "at step 320" in proc.stdout and proc.stdout.startswith("DQN on")
    assert DQN.load(out / "model.zip", device="cpu").num_timesteps == 480
    assert sorted(p.name for p in (out / "checkpoints").glob("replay_buffer_*")) == ["replay_buffer_480.pkl"]
    buffer = load_from_pkl(out / "checkpoints" / "replay_buffer_480.pkl")
    assert buffer.pos * buffer.n_envs == 480
    # the run folder evaluates as dqn:DIR
    proc = run_cli("-m", "train.evaluate", "--controller", f"dqn:{out}", "--observation", "true", "--episodes", "1",
                   "--seed", "20000", "--episode-seconds", "300", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["episodes"] == 1 and result["mean_delay_s"] > 0  # (ppo:DIR refuses it: the test above)


BAD = [
    ("-m train.ppo", ["--algorithm", "a2c"], "--algorithm"),
    ("-m train.dqn", ["--n-steps", "64"], "--n-steps is not a DQN option"),
    ("-m train.ppo", ["--buffer-size", "1000"], "--buffer-size is not a PPO option"),
    ("-m train.dqn", ["--net-arch", "64,0"], "--net-arch"),
    ("-m train.dqn", ["--exploration-fraction", "0"], "--exploration-fraction"),
    ("-m train.dqn", ["--buffer-size", "10"], "buffer_size"),
]


@pytest.mark.parametrize("script,args,word", BAD, ids=[f"{s.split('.')[-1]}:{' '.join(a)}" for s, a, _ in BAD])
def test_bad_arguments_exit_2_with_one_line_and_write_nothing(tmp_path, script, args, word):
    out = tmp_path / "out"
    proc = run_cli(*script.split(), *args, "--out", str(out), timeout=120)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert proc.stdout == "" and len(lines) == 1 and lines[0].startswith("error: ") and word in lines[0], proc.stderr
    assert not out.exists()
