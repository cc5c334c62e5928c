"""The network env (envs.parallel_env): PettingZoo's API test, determinism, one probe draw per vehicle across the
network, per-agent info as the single env's plus network totals, controllers per signal, and its errors."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

import envs

ROOT = Path(__file__).resolve().parents[1]
# RESCO's maps come with sumo-rl in the benchmark venv (of this checkout, or of the main one beside a worktree)
def _resco_maps() -> Path:
    """RESCO's maps from the installed sumo-rl (the resco extra, which make install adds), else a missing folder."""
    from envs.resco import maps_folder
    from estimation.checks import InputError

    try:
        return maps_folder()
    except InputError:
        return ROOT / "missing"


RESCO = _resco_maps()


@pytest.fixture
def make_net(tmp_path_factory):
    """``make_net(**kwargs)``: a network env (the arterial cached per session), closed after the test."""
    made: list = []
    cache = tmp_path_factory.getbasetemp() / "env-cache"

    def factory(**kwargs):
        kwargs.setdefault("cache_dir", str(cache))
        kwargs.setdefault("episode_seconds", 120)
        env = envs.parallel_env(**kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


def run(env, seed: int, steps: int) -> list:
    out = [env.reset(seed=seed)]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        if not env.agents:
            break
        out.append(env.step({a: int(rng.integers(env.action_space(a).n)) for a in env.agents}))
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


@pytest.mark.slow
def test_parallel_api_test_passes_on_the_default_arterial_and_the_aec_form_runs(make_net):
    from pettingzoo.test import parallel_api_test
    from pettingzoo.utils.env import AECEnv

    env = make_net()
    assert env.possible_agents == ["J0", "J1", "J2", "J3"]  # at least 4 signals
    # every signal is the default intersection's layout: a single-intersection policy's spaces fit
    assert all(env.observation_space(a).shape == (8 + 4 + 1,) and env.action_space(a).n == 4 for a in env.possible_agents)
    parallel_api_test(env, num_cycles=1000)
    aec = envs.env(episode_seconds=20, cache_dir=env.config.cache_dir)
    try:
        assert isinstance(aec.unwrapped, AECEnv) or isinstance(aec, AECEnv)
        aec.reset(seed=0)
        for agent in aec.agent_iter():
            obs, reward, term, trunc, info = aec.last()
            aec.step(None if term or trunc else 0)
        assert aec.agents == []
    finally:
        aec.close()


@pytest.mark.slow
def test_the_same_seed_and_actions_give_the_same_trajectories(make_net):
    env = make_net(episode_seconds=200)
    first, second, other = run(env, 7, 40), run(env, 7, 40), run(env, 8, 40)
    assert same(first, second)
    assert not same(first, other)
    last = first[-1]
    assert all(last[3].values()) and env.agents == []  # truncated, every agent removed


@pytest.mark.slow
def test_a_vehicle_is_drawn_once_and_info_is_the_single_envs_plus_network_totals(make_net, tmp_path):
    env = make_net(episode_seconds=300)
    out = run(env, 3, 60)
    obs, rewards, _term, _trunc, infos = out[-1]
    trackers = [env.junction(a).tracker for a in env.possible_agents]
    assert all(m.probes is env.core.draws.probes for m in trackers)  # one draw, shared by every signal
    summary = infos["J0"]["episode_summary"]
    departed = summary["completed_trips"] + summary["vehicles_in_network"]
    assert env.core.draws.drawn == departed > 100  # each departing vehicle drawn once, not once per signal
    assert 0.2 < summary["probe_share"] < 0.4
    # a probe on two signals' approaches in turn: the probe set is the network's
    assert all(m.probes for m in trackers)
    from envs.intersection import ProbeCountIntersectionEnv

    one = ProbeCountIntersectionEnv(episode_seconds=10, cache_dir=str(tmp_path), backend="traci")
    try:
        _obs, single_info = one.reset(seed=0)
        _obs, _r, _te, _tr, single_info = one.step(0)
    finally:
        one.close()
    network = infos["J0"]["network"]
    for a, info in infos.items():
        assert set(single_info) - {"episode_summary"} <= set(info)
        assert info["network"] is network
    assert network["queue_veh"] == sum(i["queue_veh"] for i in infos.values())
    assert network["true_count"] == sum(float(i["true_counts"].sum()) for i in infos.values())
    assert set(summary["signals"]) == set(env.possible_agents)
    assert summary["signals"]["J1"]["throughput_veh"] > 0
    # the network's longest standstill is the longest of any signal's (each signal's in its own entry)
    assert summary["longest_standstill_s"] == max(s["longest_standstill_s"] for s in summary["signals"].values())
    assert np.isfinite(summary["mean_delay_all_s"]) and summary["mean_delay_all_s"] > 0


@pytest.mark.slow
def test_the_network_wide_readings_of_a_step_are_read_once_for_all_signals(make_net):
    env = make_net(episode_seconds=120)
    env.reset(seed=5)
    calls: dict[str, int] = {}
    readers = env.core.reads._readers
    for name, read in list(readers.items()):
        def counted(read=read, name=name):
            calls[name] = calls.get(name, 0) + 1
            return read()
        readers[name] = counted
    seconds = 0
    while env.agents:
        t0 = env.sim_time
        env.step({})
        seconds += round(env.sim_time - t0)
    assert len(env.possible_agents) == 4 and seconds == 120
    # every signal asks for the loaded vehicles every second (their routes' first edges read once for all): one
    # SUMO call per second in all; the new probes' lanes at most once a second
    assert calls["loaded"] == seconds and calls["new_probe_lanes"] <= seconds


@pytest.mark.slow
def test_max_pressure_runs_on_every_signal_from_its_own_observation(make_net):
    from agents import MaxPressureController

    env = make_net(episode_seconds=300, observation="true")
    observations, infos = env.reset(seed=1)
    controllers = {a: MaxPressureController() for a in env.agents}
    for a, c in controllers.items():
        c.reset(env.junction(a))
    switches = 0
    while env.agents:
        actions = {a: c.act(observations[a], infos[a]) for a, c in controllers.items() if a in env.agents}
        observations, _r, _te, _tr, infos = env.step(actions)
        switches += sum(bool(i["switched"]) for i in infos.values())
    assert switches > 4


def test_tls_ids_errors_list_the_valid_ids(tmp_path):
    with pytest.raises(ValueError, match=r"tls_ids: 'J9' is not a traffic light of the network; valid ids: J0, J1, J2, J3"):
        envs.parallel_env(tls_ids=["J0", "J9"], cache_dir=str(tmp_path))
    with pytest.raises(ValueError, match="given twice"):
        envs.parallel_env(tls_ids="J1,J1", cache_dir=str(tmp_path))
    with pytest.raises(ValueError, match="give tls_ids instead"):
        envs.parallel_env(tls_id="J1", cache_dir=str(tmp_path))
    env = envs.parallel_env(tls_ids="J2,J1", cache_dir=str(tmp_path))
    assert env.possible_agents == ["J2", "J1"]
    env.close()


def test_a_network_without_signals_is_a_clear_error(tmp_path):
    import sumolib

    (tmp_path / "n.nod.xml").write_text('<nodes><node id="a" x="0" y="0"/><node id="b" x="300" y="0"/></nodes>')
    (tmp_path / "n.edg.xml").write_text('<edges><edge id="ab" from="a" to="b" numLanes="1"/></edges>')
    net = tmp_path / "n.net.xml"
    subprocess.run([sumolib.checkBinary("netconvert"), "-n", str(tmp_path / "n.nod.xml"), "-e",
                    str(tmp_path / "n.edg.xml"), "-o", str(net)], check=True, capture_output=True)
    routes = tmp_path / "n.rou.xml"
    routes.write_text('<routes><flow id="f" from="ab" to="ab" begin="0" end="100" probability="0.1"/></routes>')
    with pytest.raises(ValueError, match="the network has no traffic light"):
        envs.parallel_env(net_file=str(net), route_file=str(routes), cache_dir=str(tmp_path))


@pytest.mark.slow
@pytest.mark.skipif(not (RESCO / "cologne3").is_dir(), reason="RESCO's maps come with sumo-rl (the resco extra)")
def test_parallel_api_test_passes_on_resco_cologne3_whose_signals_have_different_spaces(make_net):
    from pettingzoo.test import parallel_api_test

    d = RESCO / "cologne3"
    env = make_net(net_file=str(d / "cologne3.net.xml"), route_file=str(d / "cologne3.rou.xml"), begin_time=25200,
                   episode_seconds=60)
    assert len(env.possible_agents) == 3
    assert {env.action_space(a).n for a in env.possible_agents} == {3, 4}
    parallel_api_test(env, num_cycles=1000)


@pytest.mark.slow
def test_evaluate_network_reports_network_delay_with_a_per_signal_breakdown(tmp_path, capsys):
    from train.evaluate import main

    assert main(["--network", "--controller", "fixed", "--observation", "true", "--episode-seconds", "120",
                 "--episodes", "2", "--seed", "20000", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["network"] is True and result["episodes"] == 2
    assert set(result["signals"]) == {"J0", "J1", "J2", "J3"}
    assert all(row["throughput_veh"] > 0 and row["delay_per_served_s"] >= 0 for row in result["signals"].values())
    assert 0 < result["mean_delay_s"] < 300 and result["throughput_veh"] > 0
    # an unknown signal: one line, exit 2, the valid ids listed
    assert main(["--network", "--controller", "fixed", "--tls-ids", "J0,J9", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'J9'" in err and "J0, J1, J2, J3" in err


@pytest.mark.slow
@pytest.mark.skipif(not (RESCO / "cologne3").is_dir(), reason="RESCO's maps come with sumo-rl (the resco extra)")
def test_shared_ppo_trains_one_policy_over_signals_of_different_spaces_and_runs_it_per_signal(tmp_path):
    """cologne3: observations of 9, 11 and 13 entries and 3 or 4 greens, padded to one policy's spaces."""
    from stable_baselines3 import PPO

    from train.ppo import main

    d = RESCO / "cologne3"
    out = tmp_path / "run"
    assert main(["--net-file", str(d / "cologne3.net.xml"), "--route-file", str(d / "cologne3.rou.xml"), "--network",
                 "--begin-time", "25200", "--episode-seconds", "100", "--observation", "true", "--timesteps", "120",
                 "--n-envs", "1", "--n-steps", "40", "--batch-size", "40", "--n-epochs", "1", "--actions", "phase",
                 "--eval-episodes", "1", "--eval-seed", "20000", "--out", str(out), "--no-progress"]) == 0
    model = PPO.load(str(out / "model.zip"), device="cpu")
    assert model.observation_space.shape == (13 + 4,)  # the longest observation with its green memory
    assert model.action_space.n == 4  # the most greens
    result = json.loads((out / "eval.json").read_text())
    assert set(result["ppo"]["signals"]) == set(result["max_pressure"]["signals"]) and len(result["ppo"]["signals"]) == 3
    assert np.isfinite(result["ppo"]["mean_delay_s"])
    config = json.loads((out / "config.json").read_text())
    assert config["network"] is True and config["ppo"]["network"] is True


SHARED = ["--network", "--observation", "true", "--episode-seconds", "120", "--n-steps", "16", "--batch-size", "16",
          "--n-epochs", "1", "--eval-episodes", "0", "--no-progress"]


@pytest.mark.slow
def test_shared_ppo_checkpoints_and_resumes_as_one_intersections_run_does(tmp_path, capsys):
    """The arterial's 4 signals: 64 signal decisions per rollout of 16 steps; checkpoints, --resume with the saved
    configuration and new training seeds, and the policy evaluated per signal from the run folder."""
    from stable_baselines3 import PPO

    from train.config import SEED_SPACE
    from train.evaluate import main as evaluate_main
    from train.ppo import main

    out = tmp_path / "run"
    assert main([*SHARED, "--timesteps", "128", "--checkpoint-every", "64", "--n-envs", "1", "--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith("shared PPO on every signal of the default arterial")
    assert sorted(p.name for p in (out / "checkpoints").glob("ckpt_*")) == ["ckpt_128.zip", "ckpt_64.zip"]
    assert json.loads((out / "checkpoints" / "latest.json").read_text())["steps"] == 128
    first = json.loads((out / "summary.json").read_text())
    assert first["network"] is True and first["reset_seeds"] == [first["reset_seed"]]
    assert first["reset_seed"] >= SEED_SPACE
    assert main(["--resume", str(out), "--network"]) == 2 and "only --timesteps" in capsys.readouterr().err
    assert main(["--resume", str(out), "--timesteps", "256", "--no-progress"]) == 0
    assert "resuming from" in capsys.readouterr().out
    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == 256
    assert json.loads((out / "checkpoints" / "latest.json").read_text())["steps"] == 256
    config = json.loads((out / "config.json").read_text())
    assert config["ppo"]["network"] is True and config["ppo"]["timesteps"] == 256 and config["resumed"] is True
    resumed = json.loads((out / "summary.json").read_text())
    assert resumed["steps_this_run"] == 128 and resumed["reset_seed"] != first["reset_seed"]  # new traffic
    assert evaluate_main(["--network", "--controller", f"ppo:{out}", "--observation", "true", "--episode-seconds",
                          "120", "--episodes", "1", "--seed", "20000", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["signals"]) == {"J0", "J1", "J2", "J3"} and result["mean_delay_s"] > 0


@pytest.mark.slow
def test_ctrl_c_stops_a_shared_run_on_two_networks_with_a_checkpoint_and_it_resumes(tmp_path):
    """Two copies of the network in worker processes, which leave Ctrl-C to the main process."""
    import os
    import signal
    import sys
    import time

    out = tmp_path / "run"
    args = [sys.executable, "-m", "train.ppo", *SHARED, "--timesteps", "1000000", "--checkpoint-every", "1000000",
            "--n-envs", "2", "--out", str(out)]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env={**os.environ, "PYTHONFAULTHANDLER": "1"})
    deadline = time.time() + 180
    while time.time() < deadline and sum(f.stat().st_size for f in (out / "tb").rglob("events.out.tfevents.*")) < 2000:
        time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    try:
        stdout, stderr = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"the run hung after Ctrl-C: {proc.communicate()[1][-4000:]}")
    assert proc.returncode == 130 and "interrupted at step" in stdout and "--resume" in stderr, stderr
    assert "Traceback" not in stderr, stderr
    steps = json.loads((out / "checkpoints" / "latest.json").read_text())["steps"]
    assert 0 < steps < 1000000
    from train.ppo import main

    assert main(["--resume", str(out), "--timesteps", str(steps + 128), "--no-progress"]) == 0


@pytest.mark.slow
def test_shared_dqn_with_flows_trains_on_two_networks_keeps_its_replay_buffer_and_runs_per_signal(tmp_path, capsys):
    from stable_baselines3 import DQN

    from train.evaluate import main as evaluate_main
    from train.ppo import main

    out = tmp_path / "run"
    assert main(["--algorithm", "dqn", "--network", "--observation", "true", "--episode-seconds", "120",
                 "--features", "green-memory+flows", "--timesteps", "256", "--learning-starts", "32", "--n-envs", "2",
                 "--checkpoint-every", "128", "--eval-episodes", "0", "--out", str(out), "--no-progress"]) == 0
    assert capsys.readouterr().out.startswith("shared DQN on every signal")
    model = DQN.load(out / "model.zip", device="cpu")
    assert model.observation_space.shape == (8 + 4 + 1 + 4 + 2 * 8,)  # green memory, departures and arrivals
    assert model.num_timesteps == 256  # 4 steps (train_freq) x 8 entries (2 networks of 4 signals) at a time
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())
    assert latest["replay_buffer"] == "replay_buffer_256.pkl"
    assert main(["--resume", str(out), "--timesteps", "320", "--no-progress"]) == 0
    assert "at step 256" in capsys.readouterr().out
    assert evaluate_main(["--network", "--controller", f"dqn:{out}", "--observation", "true", "--episode-seconds",
                          "120", "--episodes", "1", "--seed", "20000", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mean_delay_s"] > 0


@pytest.mark.slow
def test_rgb_array_draws_every_signal_with_the_single_envs_graphics(make_net):
    pytest.importorskip("highway_env")
    from envs.render import PROBE_COLOR, VEHICLE_COLOR

    env = make_net(episode_seconds=300, render_mode="rgb_array")
    env.reset(seed=2)
    for _ in range(40):
        env.step({a: 0 for a in env.agents})
    frame = env.render()
    # one 600 px tile per signal, in a row, each with the single env's panel (clock, green, legend) below its map
    assert frame.shape[0] > 600 and frame.shape[1:] == (4 * 600, 3) and frame.dtype == np.uint8
    for k in range(4):  # the single env's frame of each intersection, vehicles in both colours across the network
        tile = frame[:, 600 * k:600 * (k + 1)]
        assert np.any(tile != tile[0, 0])
    colours = [int(np.all(frame == np.array(c, dtype=np.uint8), axis=-1).sum()) for c in (PROBE_COLOR, VEHICLE_COLOR)]
    assert min(colours) > 50


@pytest.mark.slow
@pytest.mark.skipif(not (RESCO / "ingolstadt21").is_dir(), reason="RESCO's maps come with sumo-rl (the resco extra)")
def test_ingolstadt21_runs_with_its_shared_and_cut_lanes(make_net):
    """Two approaches of one signal reach one lane there, and an internal lane takes a walk past the approach
    length: every loop is still on its lane (SUMO refuses to start otherwise)."""
    d = RESCO / "ingolstadt21"
    env = make_net(net_file=str(d / "ingolstadt21.net.xml"), route_file=str(d / "ingolstadt21.rou.xml"),
                   begin_time=57600, episode_seconds=20, approach_length_m=200)
    assert len(env.possible_agents) == 21
    observations, _ = env.reset(seed=0)
    assert set(observations) == set(env.possible_agents)
    while env.agents:
        env.step({a: 0 for a in env.agents})
